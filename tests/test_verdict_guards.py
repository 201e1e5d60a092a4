"""Planted faults for the guards that turn checks into a verdict and an exit code: mixed
verdicts within a file and across files, and what JSON and JUnit say about each file."""

from __future__ import annotations

import itertools
import json
import xml.etree.ElementTree as ET

import pytest
from qverify.proofs.status import CheckResult, Status, combine

from qverify.cli import main
from qverify.gate import EXIT_FAIL, EXIT_INCONCLUSIVE, EXIT_OK, GateResult, exit_code

COUNTED = (Status.PASS, Status.FAIL, Status.INCONCLUSIVE)


def _expected(statuses) -> Status:
    """The verdict written out from its definition: fail beats inconclusive beats pass;
    skipped and not applicable do not count."""
    counted = [s for s in statuses if s in COUNTED]
    if any(s is Status.FAIL for s in counted):
        return Status.FAIL
    if any(s is Status.INCONCLUSIVE for s in counted):
        return Status.INCONCLUSIVE
    return Status.PASS


@pytest.mark.parametrize("statuses", list(itertools.product(list(Status), repeat=3)))
def test_combine_every_mix_of_three(statuses):
    assert combine(list(statuses)) is _expected(statuses)


def _result(name: str, *statuses: Status) -> GateResult:
    checks = [CheckResult(f"c{i}", s, "r") for i, s in enumerate(statuses)]
    return GateResult(name, "arm", "rmrc", checks, {})


@pytest.mark.parametrize(
    "verdicts, code",
    [
        ((Status.FAIL, Status.INCONCLUSIVE), EXIT_FAIL),
        ((Status.INCONCLUSIVE, Status.FAIL), EXIT_FAIL),
        ((Status.INCONCLUSIVE, Status.PASS), EXIT_INCONCLUSIVE),
        ((Status.PASS, Status.SKIPPED), EXIT_OK),
        ((Status.PASS, Status.FAIL, Status.INCONCLUSIVE), EXIT_FAIL),
    ],
)
def test_exit_code_across_files_fail_first(verdicts, code):
    results = [_result(f"f{i}.yaml", v) for i, v in enumerate(verdicts)]
    assert exit_code(results) == code


def test_mixed_files_on_the_cli_exit_1_and_name_the_failing_file(tmp_path, capsys):
    """An inconclusive file beside a failing one: a CI job treating 3 as a warning must not
    let the failing file through."""
    junit = tmp_path / "j.xml"
    files = ["examples/puma560_rmrc.yaml", "examples/puma560_rmrc_too_stiff.yaml"]
    # Without the falsification the passing file is inconclusive (its premises are open).
    code = main(["check", *files, "--no-sim", "--no-falsify", "--samples", "0", "--json",
                 "--junit", str(junit)])
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines() if line]
    verdicts = {r["file"]: r["verdict"] for r in lines}
    assert verdicts == {files[0]: "inconclusive", files[1]: "fail"}
    assert code == EXIT_FAIL
    suites = {s.get("name"): s for s in ET.parse(junit).getroot().iter("testsuite")}
    assert int(suites[files[1]].get("failures")) >= 1
    assert int(suites[files[0]].get("failures")) == 0
    assert int(suites[files[0]].get("errors")) >= 1
    failing = [c for c in suites[files[1]].iter("testcase") if c.find("failure") is not None]
    assert {c.get("file") for c in failing} == {files[1]}
    assert "sampled_data" in {c.get("name") for c in failing}
