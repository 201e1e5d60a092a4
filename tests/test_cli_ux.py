"""The command line as a user meets it (issue 12): whole reasons wrapped to the width,
``--version``, every validation error of a file in one run, progress for a terminal and for a
CI log, ``arm`` poses, ``check --falsify`` and ``tune --in-place``."""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.metadata
import io
import json
import pathlib
import re
import shutil

import numpy as np
import pytest
import yaml
from qverify.proofs.status import CheckResult, Status

import qverify.gate
from qverify.arms import load_arm
from qverify.cli import EXIT_INVALID, EXIT_OK, MAX_FALSIFY_RUNS, main
from qverify.config import ConfigError, ConfigErrors, load_config, parse_config
from qverify.gate import GateResult
from qverify.output import LOG_WIDTH, MIN_WIDTH, CheckProgress, human_table, output_width
from qverify.safe_io import OutputError, OutputPlan
from tests.test_gate_cli import BASE

ROOT = pathlib.Path(__file__).parents[1]
EXAMPLES = ROOT / "examples"
QUICK = ["--no-sim", "--samples", "0", "--falsify", "20"]  # a few compiled runs: seconds

# The small file of tests/test_gate_cli.py (BASE, imported), and single edits of it that are
# each invalid.
INDEPENDENT_EDITS = [
    ("Kp: 8", "Kp: eight"),
    ("Ko: [8, 8, 8]", "Ko: [8, 8]"),
    ("start_q: qn", "start_q: home"),
    ("duration: 2.0", "duration: -2.0"),
    ("controller: rmrc\n", "controller: rmrc\norientation_lift: smooth\n"),
]


def _run(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _words(text: str) -> list[str]:
    return text.split()


class _Terminal(io.StringIO):
    """A stream that says it is a terminal."""

    def isatty(self) -> bool:
        return True


def _result(reasons: list[str], file: str = "gains.yaml") -> GateResult:
    checks = [
        CheckResult(f"check_{i}", status, reason)
        for i, (reason, status) in enumerate(
            zip(reasons, [Status.PASS, Status.FAIL, Status.INCONCLUSIVE] * 9, strict=False)
        )
    ]
    return GateResult(file, "arm", "rmrc", checks, {"alpha": 12.5}, timing={"total_s": 1.0})


LONG = (
    "max V over the envelope is 24.58 < 1440 = V(E2); certified up to 11.5x the requested "
    "envelope (tolerance 0.001 m, 0.1 deg) within /a/very/long/path/that/cannot/be/broken/"
    "anywhere/because/it/is/one/word.yaml, and then some more words to make it wrap twice"
)


# --------------------------------------------------------------------- reasons, wrapped


@pytest.mark.parametrize("width", [60, 80, 100, 160])
def test_human_table_keeps_every_reason_whole_under_its_column(width):
    reasons = [LONG, "short", "x " * 120]
    table = human_table(_result(reasons), width=width).splitlines()
    column = table[1].index("pass") + len("pass".ljust(12)) + 2  # where the reason starts
    rows: list[list[str]] = []
    for line in table[1:]:
        if line.startswith("  check_"):
            rows.append([line[column:]])
        elif rows and line.startswith(" " * column) and line.strip():
            rows[-1].append(line[column:])  # a continuation under the reason column
        else:
            break
    assert len(rows) == len(reasons)
    for row, reason in zip(rows, reasons, strict=True):
        assert _words(" ".join(row)) == _words(reason)  # nothing lost, nothing added
    for line in table:
        longest = max(_words(line), key=len)
        assert len(line) <= width or len(longest) > width - column, (width, line)
    assert "…" not in "\n".join(table)


def test_output_width_follows_the_terminal_and_is_fixed_in_a_log(monkeypatch):
    monkeypatch.setenv("COLUMNS", "137")
    assert output_width(_Terminal()) == 137
    assert output_width(io.StringIO()) == LOG_WIDTH == 100
    monkeypatch.setenv("COLUMNS", "20")
    assert output_width(_Terminal()) == MIN_WIDTH


@pytest.fixture(scope="module")
def real_result():
    """One real gate result (no Drake runs), shared by the CLI tests below."""
    config = load_config(EXAMPLES / "rrr_position.yaml")
    return qverify.gate.run_gate(config, simulate=False, empirical_samples=0)


def test_check_prints_every_reason_of_the_json_whole(real_result, capsys, monkeypatch):
    long_reason = real_result.checks[1].reason + " " + LONG
    checks = [dataclasses.replace(real_result.checks[1], reason=long_reason)]
    result = dataclasses.replace(real_result, checks=real_result.checks[:1] + checks)
    monkeypatch.setattr(qverify.gate, "run_gate", lambda config, **options: result)
    path = EXAMPLES / "rrr_position.yaml"
    code, out, _ = _run(capsys, "check", path, *QUICK, "--json")
    reasons = {c["id"]: c["reason"] for c in json.loads(out)["checks"]}
    code_text, text, _ = _run(capsys, "check", path, *QUICK)
    assert code == code_text
    for line in text.splitlines()[1:]:  # a log: 100 columns, unless a word is longer
        assert len(line) <= LOG_WIDTH or len(max(_words(line), key=len)) > 50, line
    for check_id, reason in reasons.items():
        start = text.index(f"  {check_id} ")
        following = [m.start() for m in re.finditer(r"^  \S", text[start + 1 :], re.M)]
        block = text[start : start + 1 + following[0]] if following else text[start:]
        status_and_reason = _words(block)[2:]  # id, mark, then the reason
        assert status_and_reason == _words(reason), check_id


# ---------------------------------------------------------------------------- --version


def test_version_shows_qverify_and_the_libraries_from_their_metadata(capsys):
    code, out, err = _run(capsys, "--version")
    assert code == EXIT_OK and err == ""
    lines = out.splitlines()
    assert lines[0] == f"qverify {importlib.metadata.version('qverify')}"
    shown = dict(line.split() for line in lines[1:])
    assert shown["numpy"] == np.__version__  # the imported module agrees with the metadata
    for name in ("drake", "cvxpy", "clarabel", "control", "scipy"):
        assert shown[name] == importlib.metadata.version(name), name
    import platform

    assert shown["python"] == platform.python_version()


# ----------------------------------------------------------- every error of a file at once


def _single_errors(tmp_path) -> list[ConfigError]:
    """The error each edit gives on its own."""
    errors = []
    for old, new in INDEPENDENT_EDITS:
        with pytest.raises(ConfigError) as info:
            parse_config(BASE.replace(old, new), "g.yaml")
        assert len(info.value.errors) == 1, str(info.value)
        errors.append(info.value)
    return errors


def _all_edits() -> str:
    text = BASE
    for old, new in INDEPENDENT_EDITS:
        assert old in text
        text = text.replace(old, new)
    return text


def test_every_independent_error_is_reported_with_its_key_and_line(tmp_path):
    singles = _single_errors(tmp_path)
    with pytest.raises(ConfigErrors) as info:
        parse_config(_all_edits(), "g.yaml")
    combined = info.value
    # Each error found alone is among those found together, at its own key and line (the
    # orientation_lift line moves every later line down by one).
    moved = [(e.key, e.line + (e.line > 2 and e.key != "orientation_lift")) for e in singles]
    assert sorted((e.key, e.line) for e in combined.errors) == sorted(moved)
    assert {e.detail for e in combined.errors} == {e.detail for e in singles}
    # The first error is the one a first-error reader gives: .key, .line and the message.
    first = combined.errors[0]
    assert (combined.key, combined.line, combined.detail) == (first.key, first.line, first.detail)
    assert str(first) in str(combined) and isinstance(combined, ConfigError)
    for error in combined.errors:
        assert error.expected and error.found, error
        assert error.found in error.detail, error
        if error.detail.startswith("expected"):
            assert error.detail.startswith(f"expected {error.expected}, found {error.found}")


def test_config_errors_survive_pickling_as_from_a_dask_worker():
    import pickle

    with pytest.raises(ConfigErrors) as info:
        parse_config(_all_edits(), "g.yaml")
    copy = pickle.loads(pickle.dumps(info.value))
    assert str(copy) == str(info.value) and (copy.key, copy.line) == (
        info.value.key,
        info.value.line,
    )
    assert [e.as_json() for e in copy.errors] == [e.as_json() for e in info.value.errors]


def test_a_wrong_arm_stops_the_gains_and_trajectory_but_not_the_rest():
    text = _all_edits().replace("arm: puma560", "arm: puma561")
    with pytest.raises(ConfigErrors) as info:
        parse_config(text, "g.yaml")
    keys = [e.key for e in info.value.errors]
    assert keys[0] == "arm" and "did you mean 'puma560'" in info.value.errors[0].detail
    assert "orientation_lift" in keys  # independent of the arm: still checked
    assert not [k for k in keys if k.startswith(("gains", "trajectory"))]  # meaningless now


def test_a_file_that_is_not_a_mapping_is_one_error():
    with pytest.raises(ConfigError) as info:
        parse_config("- just\n- a list\n", "g.yaml")
    assert len(info.value.errors) == 1 and "expected a mapping" in str(info.value)


@pytest.fixture
def no_checks_may_run(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("a check ran before the input was refused")

    monkeypatch.setattr(qverify.gate, "run_gate", refuse)


def test_check_reports_every_error_of_every_file_and_runs_nothing(
    tmp_path, capsys, no_checks_may_run
):
    first, second = tmp_path / "a.yaml", tmp_path / "b.yaml"
    first.write_text(_all_edits())
    second.write_text(BASE.replace("Kv: 40", "Kv: fast"))
    code, out, err = _run(capsys, "check", first, second, *QUICK)
    assert code == EXIT_INVALID and out == ""
    lines = [line for line in err.splitlines() if line.startswith("qverify: error:")]
    expected = len(INDEPENDENT_EDITS) + 1
    assert len(lines) == expected, err
    assert sum(str(first) in line for line in lines) == len(INDEPENDENT_EDITS)
    assert f"qverify: error: {second}:6: gains.Kv: expected" in err
    assert f"qverify: {expected} errors in {first}, {second}; nothing was run" in err


@pytest.mark.parametrize("option", [["--json"], ["--format", "json"]])
def test_json_output_lists_the_errors_of_each_invalid_file(
    option, tmp_path, capsys, no_checks_may_run
):
    bad, good = tmp_path / "bad.yaml", EXAMPLES / "puma560_rmrc.yaml"
    bad.write_text(_all_edits())
    code, out, err = _run(capsys, "check", good, bad, *QUICK, *option)
    assert code == EXIT_INVALID
    (line,) = out.splitlines()  # one object: the valid file did not run
    report = json.loads(line)
    assert report["file"] == str(bad) and report["verdict"] == "invalid"
    with pytest.raises(ConfigErrors) as info:
        load_config(bad)
    assert report["errors"] == [e.as_json() for e in info.value.errors]
    for entry in report["errors"]:
        assert set(entry) == {"file", "line", "key", "message", "expected", "found"}
        assert f"{entry['file']}:{entry['line']}: {entry['key']}: {entry['message']}" in err


def test_format_and_json_are_exclusive(capsys):
    code, _, err = _run(
        capsys, "check", EXAMPLES / "puma560_rmrc.yaml", *QUICK, "--json", "--format", "text"
    )
    assert code == EXIT_INVALID and "not allowed with" in err


# ------------------------------------------------------------------------------ progress


def _configs(*names):
    return [load_config(EXAMPLES / name) for name in names]


def test_progress_in_a_log_is_one_plain_line_per_step():
    configs = _configs("puma560_rmrc.yaml", "rrr_position.yaml")
    stream = io.StringIO()
    messages = ["proofs: x", "simulation 1/4: y", "simulation 2/4: y"]
    with CheckProgress(configs, simulate=True, stream=stream) as progress:
        for index in range(2):
            for message in messages:
                progress.step(index, message)
            progress.done(index)
    text = stream.getvalue()
    assert "\r" not in text and "\x1b" not in text
    lines = text.splitlines()
    assert len(lines) == 2 * len(messages)
    # The estimate: proofs, the runs from the envelope's corners, the E2 run for a pose task
    # (not for rrr_position's position task) and the falsification step.
    expected = [1 + c.simulation_runs + (c.task != "position") + 1 for c in configs]
    assert progress.total == sum(expected)
    for number, line in enumerate(lines, start=1):
        index = (number - 1) // len(messages)
        assert line.startswith(f"qverify [{index + 1}/2] {configs[index].file}: ")
        assert f"(step {number if index == 0 else expected[0] + number - 3} of " in line
    assert "left)" in lines[-1] and "left" not in lines[0]  # no estimate before a step ends


def test_progress_counts_steps_beyond_the_estimate():
    (config,) = _configs("rrr_position.yaml")
    with CheckProgress([config], simulate=False, stream=io.StringIO()) as progress:
        for message in ("proofs", "more", "still more"):
            progress.step(0, message)
        assert progress.total == 3
        progress.done(0)
        assert progress.completed == [3]


def test_progress_on_a_terminal_is_a_tqdm_bar_with_an_estimate(monkeypatch):
    monkeypatch.setenv("COLUMNS", "120")
    (config,) = _configs("puma560_rmrc.yaml")
    stream = _Terminal()
    with CheckProgress([config], simulate=False, stream=stream, falsify=False) as progress:
        assert progress.bar is not None
        progress.step(0, "proofs: gain conditions")
        progress.done(0)
        progress.write("result table", stream=stream)
    text = stream.getvalue()
    assert "\r" in text  # redrawn in place
    assert re.search(r"proofs:\s+100%\|.*\| 1/1 \[\d\d:\d\d<\d\d:\d\d\]", text), text
    assert "result table\n" in text


def test_check_progress_goes_to_stderr_without_carriage_returns(
    real_result, tmp_path, capsys, monkeypatch
):
    def gate(config, *, progress, **options):
        for message in ("proofs: a", "simulation 1/1: b"):
            progress(message)
        return dataclasses.replace(real_result, file=config.file)

    monkeypatch.setattr(qverify.gate, "run_gate", gate)
    code, out, err = _run(capsys, "check", EXAMPLES / "rrr_position.yaml", "--samples", "0")
    assert code == EXIT_OK
    assert "\r" not in err
    lines = err.splitlines()
    assert len(lines) == 2 and "-> pass" in out
    assert all(
        line.startswith(f"qverify [1/1] {EXAMPLES / 'rrr_position.yaml'}: ") for line in lines
    )
    code, out, err = _run(capsys, "check", EXAMPLES / "rrr_position.yaml", "--json")
    assert err == ""  # JSON mode: no progress


# ----------------------------------------------------------------------------- arm poses


def test_arm_lists_zero_for_a_urdf_with_its_forward_kinematics(capsys):
    urdf = EXAMPLES / "urdf" / "rrr_position_arm.urdf"
    code, out, _ = _run(capsys, "arm", urdf, "--end-effector", "tool", "--json")
    assert code == EXIT_OK
    summary = json.loads(out)
    chain = load_arm(str(urdf), "tool")
    assert [row["pose"] for row in summary["poses"]] == ["zero", *chain.named_poses]
    zero = summary["poses"][0]
    assert zero["q"] == [0.0] * chain.dof
    transform = chain.forward_kinematics_homogeneous(np.zeros(chain.dof))
    np.testing.assert_allclose(zero["position"], transform[:3, 3], atol=1e-12)
    inside = bool(np.all(chain.lower_limits <= 0) and np.all(chain.upper_limits >= 0))
    assert zero["within_limits"] is inside
    code, out, _ = _run(capsys, "arm", urdf, "--end-effector", "tool")
    assert "pose zero: q = [0. 0. 0.] rad" in out


def test_arm_pose_zero_of_a_bundled_arm_and_an_unknown_pose(capsys):
    code, out, _ = _run(capsys, "arm", "panda", "--pose", "zero", "--json")
    row = json.loads(out)["poses"][0]
    assert code == EXIT_OK and row["pose"] == "zero"
    assert row["within_limits"] is False  # the Panda's fourth joint lies in [-3.07, -0.07]
    code, out, err = _run(capsys, "arm", "panda", "--pose", "home")
    assert code == EXIT_INVALID and "'home'" in err and "['zero', 'ready', 'dextrous']" in err


# -------------------------------------------------------------------------- --falsify N


def test_falsify_is_passed_to_the_gate(real_result, capsys, monkeypatch):
    seen = []

    def gate(config, **options):
        seen.append(options.get("falsify_runs"))
        return dataclasses.replace(real_result, file=config.file)

    monkeypatch.setattr(qverify.gate, "run_gate", gate)
    path = EXAMPLES / "rrr_position.yaml"
    bare = ["--no-sim", "--samples", "0"]
    assert _run(capsys, "check", path, *bare, "--falsify", "7")[0] == EXIT_OK
    assert _run(capsys, "check", path, *bare)[0] == EXIT_OK
    assert seen == [7, None]


@pytest.mark.parametrize("value", ["0", "-3", "x", "1.5", str(MAX_FALSIFY_RUNS + 1), ""])
def test_falsify_takes_a_positive_whole_number(value, capsys, no_checks_may_run):
    code, out, err = _run(capsys, "check", EXAMPLES / "rrr_position.yaml", "--falsify", value)
    assert code == EXIT_INVALID and out == ""
    assert "--falsify" in err and "Traceback" not in err
    assert f"expected a whole number of runs from 1 to {MAX_FALSIFY_RUNS}" in err


def test_falsify_is_only_for_check(tmp_path, capsys, no_checks_may_run):
    code, _, err = _run(
        capsys,
        "report",
        EXAMPLES / "rrr_position.yaml",
        "-o",
        tmp_path / "r.html",
        "--falsify",
        "3",
    )
    assert code == EXIT_INVALID and "unrecognized arguments: --falsify" in err


# ---------------------------------------------------------------------- tune --in-place


def _digest(path: pathlib.Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_tune_in_place_excludes_output_and_one_is_required(tmp_path, capsys, no_checks_may_run):
    gains = tmp_path / "gains.yaml"
    shutil.copy(EXAMPLES / "puma560_rmrc.yaml", gains)
    before = _digest(gains)
    grid = ["--grid", "gains.Kv=30:60:2", "--executor", "local", "--no-sim"]
    code, _, err = _run(capsys, "tune", gains, *grid, "--in-place", "-o", tmp_path / "t.yaml")
    assert code == EXIT_INVALID and "not allowed with" in err
    code, _, err = _run(capsys, "tune", gains, *grid)
    assert code == EXIT_INVALID and "one of the arguments -o/--output --in-place is required" in err
    assert _digest(gains) == before


def test_tune_in_place_rewrites_the_input_with_the_best_point(tmp_path, capsys):
    gains = tmp_path / "gains.yaml"
    shutil.copy(EXAMPLES / "puma560_rmrc.yaml", gains)
    original = gains.read_text()
    code, out, err = _run(
        capsys,
        "tune",
        gains,
        "--grid",
        "gains.Kv=30:60:2",
        "--executor",
        "local",
        "--no-sim",
        "--samples",
        "0",
        "--in-place",
    )
    assert code == EXIT_OK, err
    assert f"wrote {gains} in place" in out
    assert [p.name for p in tmp_path.iterdir()] == ["gains.yaml"]  # no temporary left
    tuned = load_config(gains)  # still a valid gains file
    best = float(re.search(r"'gains.Kv': ([0-9.]+)", out)[1])
    np.testing.assert_allclose(np.diag(tuned.gains["Kv"]), best)
    untouched = yaml.safe_load(original)
    assert yaml.safe_load(gains.read_text())["trajectory"] == untouched["trajectory"]


def test_tune_in_place_keeps_a_relative_urdf_path(tmp_path, capsys):
    shutil.copytree(EXAMPLES / "urdf", tmp_path / "urdf")
    gains = tmp_path / "rrr.yaml"
    shutil.copy(EXAMPLES / "rrr_position.yaml", gains)
    urdf = tmp_path / "urdf" / "rrr_position_arm.urdf"
    before = _digest(urdf)
    code, out, err = _run(
        capsys,
        "tune",
        gains,
        "--grid",
        "gains.Kv=30:60:2",
        "--executor",
        "local",
        "--no-sim",
        "--samples",
        "0",
        "--in-place",
    )
    assert code == EXIT_OK, err
    assert yaml.safe_load(gains.read_text())["arm"] == "urdf/rrr_position_arm.urdf"
    assert load_config(gains).chain.dof == 3 and _digest(urdf) == before


def test_output_plan_replaces_only_the_named_input(tmp_path):
    gains, urdf = tmp_path / "gains.yaml", tmp_path / "arm.urdf"
    gains.write_text("a")
    urdf.write_text("b")
    (tmp_path / "alias.yaml").symlink_to(gains)
    plan = OutputPlan([gains, urdf])
    assert plan.add(gains, "--in-place", replaces_input=gains) == gains
    plan = OutputPlan([gains, urdf])
    assert plan.add(tmp_path / "alias.yaml", "--in-place", replaces_input=gains)
    with pytest.raises(OutputError, match="expected the input file"):
        OutputPlan([gains, urdf]).add(urdf, "--in-place", replaces_input=gains)
    with pytest.raises(OutputError, match="never writes onto an input"):
        OutputPlan([gains, urdf]).add(gains, "-o/--output")
