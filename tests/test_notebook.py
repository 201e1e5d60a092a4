"""qverify.check for notebooks: the gate's result, its short repr and its inline report."""

from __future__ import annotations

import dataclasses
import html
import pathlib
import re

import pytest

import qverify
from qverify.config import ConfigError, load_config
from qverify.gate import run_gate

EXAMPLE = pathlib.Path(__file__).parents[1] / "examples" / "rrr_position.yaml"


@pytest.fixture(scope="module")
def result():
    return qverify.check(EXAMPLE, simulate=False, falsify_runs=50, samples=0)


def test_check_from_a_path_is_the_gates_result(result):
    direct = run_gate(load_config(EXAMPLE), simulate=False, falsify_runs=50,
                      empirical_samples=0)
    assert [(c.id, c.status) for c in result.checks] == [
        (c.id, c.status) for c in direct.checks
    ]
    assert result.verdict is direct.verdict


def test_check_from_text_and_from_a_config():
    text = EXAMPLE.read_text(encoding="utf-8")
    from_text = qverify.check(text, simulate=False, falsify=False, samples=0,
                              base=EXAMPLE.parent)
    from_config = qverify.check(load_config(EXAMPLE), simulate=False, falsify=False, samples=0)
    assert [c.status for c in from_text.checks] == [c.status for c in from_config.checks]


def test_bad_sources_are_named():
    with pytest.raises(TypeError, match="source: expected a path"):
        qverify.check(42)
    with pytest.raises(ConfigError):
        qverify.check("arm: puma560\ncontroller: nope\n", simulate=False)


def test_repr_is_one_line_with_the_verdict(result):
    text = repr(result)
    assert "\n" not in text and f"verdict={result.verdict.value!r}" in text
    total = sum(int(n) for n in re.findall(r"(\d+) (?:pass|fail|inconclusive|skipped|"
                                           r"not_applicable)", text))
    assert total == len(result.checks)


def test_inline_report_is_the_html_report(result):
    from qverify.reports.html import render

    inline = result._repr_html_()
    assert inline.startswith("<iframe") and "srcdoc=" in inline
    document = html.unescape(inline.split('srcdoc="', 1)[1].rsplit('"></iframe>', 1)[0])
    assert document == render(result)
    # Stamped with the check's own time, not the rendering's: the same result, the same page
    # (this test once failed when the two renderings straddled a minute).
    assert re.fullmatch(r"\d{4}-\d\d-\d\d \d\d:\d\d UTC", result.finished_utc)
    checked = dataclasses.replace(result, finished_utc="2001-02-03 04:05 UTC")
    assert f"Checked by qverify {qverify.__version__} on 2001-02-03 04:05 UTC." in render(checked)
