"""CI formats read by a JUnit consumer (junitparser) and GitHub's annotation syntax: one
suite per file without colliding cases, a file, line and time on every case, totals at the
root, an invalid file as error cases at its lines; the progress estimate weighted by cost."""

from __future__ import annotations

import pathlib
import re
import shutil

import pytest
from junitparser import Error, Failure, JUnitXml, Skipped
from qverify.proofs.status import Status

from qverify import output
from qverify.config import ConfigError, load_config
from qverify.gate import run_gate

ROOT = pathlib.Path(__file__).parents[1]
EXAMPLES = ROOT / "examples"


def _key_line(path: pathlib.Path, key_path: str) -> int | None:
    """The line of ``a.b`` in ``path``, found by indentation in the text (not by YAML)."""
    wanted, depth, line_no = key_path.split("."), 0, None
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        stripped = line.split("#")[0].rstrip()
        if not stripped.strip():
            continue
        indent = len(line) - len(line.lstrip())
        if depth and indent <= 2 * (depth - 1):
            return None  # left the parent mapping
        if indent == 2 * depth and stripped.strip().startswith(f"{wanted[depth]}:"):
            depth += 1
            line_no = number
            if depth == len(wanted):
                return line_no
    return None


@pytest.fixture(scope="module")
def two_rmrc_results(tmp_path_factory):
    """The same RMRC file in two folders (same arm, same controller) and the too-stiff PUMA,
    through the proofs (no Drake run, no falsification: the CI format is under test)."""
    base = tmp_path_factory.mktemp("ci")
    files = []
    for folder in ("cell_a", "cell_b"):
        (base / folder).mkdir()
        target = base / folder / "gains.yaml"
        shutil.copy(EXAMPLES / "puma560_rmrc.yaml", target)
        files.append(target)
    stiff = base / "cell_b" / "stiff.yaml"
    shutil.copy(EXAMPLES / "puma560_rmrc_too_stiff.yaml", stiff)
    files.append(stiff)
    return [
        run_gate(load_config(f), simulate=False, empirical_samples=0, falsify=False)
        for f in files
    ]


def test_junit_has_one_suite_per_file_and_no_colliding_cases(two_rmrc_results):
    results = two_rmrc_results
    xml = JUnitXml.fromstring(output.junit_xml(results))
    suites = list(xml)
    assert [s.name for s in suites] == [r.file for r in results]
    seen = set()
    for suite, result in zip(suites, results, strict=True):
        cases = list(suite)
        assert [c.name for c in cases] == [c.id for c in result.checks]
        for case, check in zip(cases, result.checks, strict=True):
            key = (case.classname, case.name)
            assert key not in seen, key  # two files with the same controller stay apart
            seen.add(key)
            assert case._elem.get("file") == result.file
            assert case.time >= 0 and case._elem.get("time") is not None
            kinds = {type(r) for r in case.result}
            expected = {Status.FAIL: {Failure}, Status.INCONCLUSIVE: {Error},
                        Status.SKIPPED: {Skipped}, Status.NOT_APPLICABLE: {Skipped}}
            assert kinds == expected.get(check.status, set()), (check.id, check.status)
        statuses = [c.status for c in result.checks]
        assert suite.tests == len(statuses)
        assert suite.failures == statuses.count(Status.FAIL)
        assert suite.errors == statuses.count(Status.INCONCLUSIVE)
        assert suite.skipped == statuses.count(Status.SKIPPED) + statuses.count(
            Status.NOT_APPLICABLE
        )
    # The classname comes from the path: the two gains.yaml differ by their folder.
    names = {suite.name: list(suite)[0].classname for suite in suites}
    assert names[results[0].file].endswith("cell_a.gains")
    assert names[results[1].file].endswith("cell_b.gains")
    # The root carries the totals over every file.
    root = xml._elem
    for key in ("tests", "failures", "errors", "skipped"):
        assert int(root.get(key)) == sum(getattr(s, key) for s in suites), key
    assert int(root.get("failures")) >= 1  # the too-stiff PUMA fails sampled_data


def test_junit_lines_and_times_point_at_the_yaml_and_the_measured_stage(two_rmrc_results):
    result = two_rmrc_results[2]  # the too-stiff PUMA: sampled_data fails
    path = pathlib.Path(result.file)
    cases = {c.name: c for c in next(iter(JUnitXml.fromstring(output.junit_xml([result]))))}
    assert cases["sampled_data"].is_failure
    assert int(cases["sampled_data"]._elem.get("line")) == _key_line(
        path, "requirements.control_rate_hz"
    )
    assert int(cases["condition_59"]._elem.get("line")) == _key_line(path, "gains")
    assert int(cases["settle_time"]._elem.get("line")) == _key_line(
        path, "requirements.settle_time_s"
    )
    # model_error has its own measured stage; a proof inside the suite has none (0).
    assert cases["model_error"].time == pytest.approx(result.timing["model_error_s"], abs=1e-3)
    assert cases["condition_59"].time == 0.0
    assert cases["jacobian_bounds"].time == pytest.approx(
        result.certificate["jacobian_bounds_s"], abs=1e-3
    )


def test_junit_for_an_invalid_file_has_an_error_per_problem(tmp_path):
    bad = tmp_path / "bad.yaml"
    text = (EXAMPLES / "puma560_rmrc.yaml").read_text()
    text = text.replace("control_rate_hz: 1000", "control_rate_hz: -5")
    text = text.replace("settle_time_s: 4.5", "settle_time_s: soon")
    bad.write_text(text)
    with pytest.raises(ConfigError) as caught:
        load_config(bad)
    errors = caught.value.errors
    assert len(errors) >= 2
    for given in ([(e.file, e.line, e.detail) for e in errors], errors):
        xml = JUnitXml.fromstring(output.junit_invalid(given))
        (suite,) = list(xml)
        cases = list(suite)
        assert suite.name == str(bad) and suite.errors == len(errors) == len(cases)
        assert int(xml._elem.get("errors")) == len(errors)
        assert len({c.name for c in cases}) == len(cases)
        lines = sorted(int(c._elem.get("line")) for c in cases)
        expected = sorted(
            _key_line(bad, k) for k in ("requirements.control_rate_hz",
                                        "requirements.settle_time_s")
        )
        assert set(expected) <= set(lines)
        for case in cases:
            (problem,) = case.result
            assert isinstance(problem, Error) and problem.type == "invalid"
            assert case._elem.get("file") == str(bad)
            assert f"{bad}:{case._elem.get('line')}" in problem.text


def test_github_annotations_for_failing_checks_and_invalid_input(two_rmrc_results, tmp_path,
                                                                  monkeypatch):
    result = two_rmrc_results[2]
    lines = output.github_annotations(result)
    failing = [c for c in result.checks if c.status is Status.FAIL]
    errors = [line for line in lines if line.startswith("::error ")]
    assert len(errors) == len(failing) >= 1
    pattern = re.compile(r"^::error file=([^,]+),line=(\d+),title=([^:]+)::(.+)$")
    for line in errors:
        match = pattern.match(line)
        assert match, line
        assert match.group(1) == result.file.replace(":", "%3A")
        assert "\n" not in line
    by_title = {pattern.match(line).group(3): int(pattern.match(line).group(2)) for line in errors}
    assert by_title["qverify sampled_data%3A fail"] == _key_line(
        pathlib.Path(result.file), "requirements.control_rate_hz"
    )
    # Escaping: a newline or % in a message cannot end or break the command.
    (one,) = output.github_invalid([("a,b:c.yaml", None, "50% off\nnext")])
    assert one == (
        "::error file=a%2Cb%3Ac.yaml,line=1,title=qverify%3A invalid input::50%25 off next"
    )
    # Automatic under GITHUB_ACTIONS=true, absent otherwise.
    monkeypatch.setenv("GITHUB_ACTIONS", "true")
    assert errors[0] in output.human_table(result)
    monkeypatch.setenv("GITHUB_ACTIONS", "false")
    assert "::error" not in output.human_table(result)
    assert output.in_github_actions({"GITHUB_ACTIONS": "true"})


class _Clock:
    def __init__(self):
        self.now = 1000.0

    def __call__(self):
        return self.now


def test_eta_weights_the_falsification_by_its_expected_cost(monkeypatch):
    """After a measured proofs step, the estimate at the falsification step is its RK4 work
    (runs × horizon / step, computed here from the falsification's own step rule) over the
    prior rate, rescaled by how the measured step compared with its prior: not one mean
    step, which said "00:10 left" before a 2-minute falsification."""
    import io

    from qverify.proofs.falsify import STEP_BUDGET, choose_step

    from qverify.gains import build_gains

    config = load_config(EXAMPLES / "puma560_rmrc.yaml")
    clock = _Clock()
    monkeypatch.setattr(output.time, "perf_counter", clock)
    runs = 20_000
    stream = io.StringIO()
    progress = output.CheckProgress([config], simulate=False, stream=stream, falsify_runs=runs)
    progress.step(0, "proofs: gain conditions")
    clock.now += 2 * output.PRIOR_PROOFS_S  # the proofs take twice their prior
    progress.step(0, "falsification: compiled full-arm runs")
    line = stream.getvalue().splitlines()[-1]
    horizon = max(config.requirements.settle_time_s, config.trajectory.end_time) + 1.0
    gains = build_gains(config.controller, config.task, config.gains, config.chain.dof)
    work = min(runs * horizon / choose_step(gains, config.trajectory, horizon),
               STEP_BUDGET * runs / 1000)
    expected = 2 * work / output.PRIOR_FALSIFY_STEPS_PER_S
    assert progress.seconds_left() == pytest.approx(expected, rel=1e-9)
    assert expected > 60  # a long falsification: not "00:10 left"
    assert f"about {output._interval(expected)} left" in line
    clock.now += expected / 2
    assert progress.seconds_left() == pytest.approx(expected / 2, rel=1e-9)
    clock.now += expected  # overrun: the estimate never goes negative
    assert progress.seconds_left() == 0.0
