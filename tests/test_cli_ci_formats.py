"""The CI formats through the command line: an invalid file with ``--junit`` writes an error
case per problem at its file and line (read back with junitparser); ``--format github`` and
``GITHUB_ACTIONS=true`` print ``::error`` annotations, for invalid input and for a failing
check; ``--falsify N`` reaches the progress estimate; ``qverify replay``'s arguments."""

from __future__ import annotations

import pathlib
import re

import pytest
from junitparser import Error, JUnitXml

import qverify.output as output_module
from qverify import cli
from qverify.cli import main

ROOT = pathlib.Path(__file__).parents[1]
EXAMPLES = ROOT / "examples"

INVALID = """\
arm: puma560
end_effector: link6
controller: rmrc
task: pose
gains:
  Kp: 8
  Ko: [8, 8, 8]
  Kv: fast
trajectory:
  start_q: qn
  waypoints:
    - delta_position: [0.0, 0.10, -0.05]
      duration: -2.0
"""
"""Two problems: ``Kv`` (line 8) is text, the duration (line 13) is negative."""
PROBLEMS = {8: "gains.Kv", 13: "trajectory.waypoints[0].duration"}

ANNOTATION = re.compile(
    r"^::(error|warning) file=(?P<file>[^,]+),line=(?P<line>\d+),title=[^:]*::.+$"
)


def _line_of(text: str, needle: str) -> int:
    """The 1-based line of the first line of ``text`` holding ``needle`` (read from the text,
    not from the validator)."""
    return next(i for i, line in enumerate(text.splitlines(), 1) if needle in line)


@pytest.fixture
def invalid_file(tmp_path) -> pathlib.Path:
    path = tmp_path / "cell" / "gains.yaml"
    path.parent.mkdir()
    path.write_text(INVALID, encoding="utf-8")
    # The lines PROBLEMS names are where the text puts those keys.
    assert _line_of(INVALID, "Kv: fast") == 8 and _line_of(INVALID, "duration: -2.0") == 13
    return path


def test_invalid_file_with_junit_writes_an_error_case_per_problem(invalid_file, tmp_path,
                                                                   capsys, monkeypatch):
    monkeypatch.delenv("GITHUB_ACTIONS", raising=False)
    report = tmp_path / "out" / "junit.xml"
    report.parent.mkdir()
    assert main(["check", str(invalid_file), "--junit", str(report)]) == 2
    captured = capsys.readouterr()
    assert "::error" not in captured.out  # no annotations outside GitHub Actions
    assert captured.err.count("qverify: error:") == len(PROBLEMS)
    xml = JUnitXml.fromfile(str(report))
    suites = list(xml)
    assert len(suites) == 1 and suites[0].errors == len(PROBLEMS) and xml.errors == len(PROBLEMS)
    cases = list(suites[0])
    assert len(cases) == len(PROBLEMS)
    for case in cases:
        line = int(case._elem.get("line"))
        assert case._elem.get("file") == str(invalid_file)
        assert line in PROBLEMS
        (error,) = case.result
        assert isinstance(error, Error)
        assert error.message.startswith(PROBLEMS[line] + ":")
        assert error.text.startswith(f"{invalid_file}:{line}: ")
    assert {int(c._elem.get("line")) for c in cases} == set(PROBLEMS)


def test_invalid_junit_path_is_still_refused_like_any_output(invalid_file, capsys):
    """The JUnit path of an invalid run is validated as every output is: the input file
    itself is refused (it is never overwritten with XML), and the errors are still said."""
    before = invalid_file.read_bytes()
    assert main(["check", str(invalid_file), "--junit", str(invalid_file)]) == 2
    assert invalid_file.read_bytes() == before
    err = capsys.readouterr().err
    assert "--junit" in err and "gains.Kv" in err


@pytest.mark.parametrize("how", ["--format github", "GITHUB_ACTIONS=true"])
def test_invalid_file_prints_annotations_under_github(how, invalid_file, capsys, monkeypatch):
    argv = ["check", str(invalid_file)]
    if how.startswith("--"):
        monkeypatch.delenv("GITHUB_ACTIONS", raising=False)
        argv += how.split()
    else:
        monkeypatch.setenv("GITHUB_ACTIONS", "true")
    assert main(argv) == 2
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("::")]
    assert len(lines) == len(PROBLEMS)
    for line in lines:
        match = ANNOTATION.match(line)
        assert match and match.group(1) == "error", line
        assert match.group("file") == str(invalid_file)
        assert line.split("::")[2].startswith(PROBLEMS[int(match.group("line"))] + ":")


def test_json_output_stays_json_under_github_actions(invalid_file, capsys, monkeypatch):
    import json

    monkeypatch.setenv("GITHUB_ACTIONS", "true")
    assert main(["check", str(invalid_file), "--json"]) == 2
    (line,) = capsys.readouterr().out.splitlines()
    assert json.loads(line)["verdict"] == "invalid"


def test_failing_check_annotated_and_falsify_runs_reach_the_progress(capsys, monkeypatch):
    """The too-stiff PUMA fails sampled_data (its rate) and the falsification (torque):
    ``--format github`` prints one ``::error`` per failing check, at the line of the key the
    check is about, and ``--falsify 7`` is the run count the progress estimate weighs."""
    monkeypatch.delenv("GITHUB_ACTIONS", raising=False)
    seen = {}
    real = output_module.CheckProgress

    def recording(*args, **kwargs):
        seen.update(kwargs)
        return real(*args, **kwargs)

    monkeypatch.setattr(output_module, "CheckProgress", recording)
    path = EXAMPLES / "puma560_rmrc_too_stiff.yaml"
    code = main(["check", str(path), "--no-sim", "--samples", "0", "--falsify", "7",
                 "--format", "github"])  # fmt: skip
    assert code == 1
    assert seen["falsify_runs"] == 7 and seen["falsify"] is True
    out = capsys.readouterr().out
    table = [line for line in out.splitlines() if re.match(r"^  \w+\s+FAIL", line)]
    failing = {line.split()[0] for line in table}
    errors = [ANNOTATION.match(line) for line in out.splitlines() if line.startswith("::error")]
    assert failing and {m.group(0).split("title=qverify ")[1].split("%3A")[0]
                        for m in errors} == failing  # fmt: skip
    text = path.read_text(encoding="utf-8")
    rate_line = _line_of(text, "control_rate_hz:")
    sampled = next(m for m in errors if "sampled_data" in m.group(0))
    assert int(sampled.group("line")) == rate_line
    assert all(m.group("file") == str(path) for m in errors)


def test_replay_arguments(monkeypatch, capsys):
    parser = cli.build_parser()
    args = parser.parse_args(["replay", "result.json", "--run", "envelope-3", "--port", "7001"])
    assert (args.command, args.result, args.run, args.port) == (
        "replay", "result.json", "envelope-3", 7001,
    )  # fmt: skip
    args = parser.parse_args(["replay", "result.json"])
    assert args.run is None and args.port is None
    for port in ("0", "65536", "http"):
        assert main(["replay", "result.json", "--port", port]) == 2
        assert "--port" in capsys.readouterr().err
    calls = []
    import sys
    import types

    fake = types.ModuleType("qverify.replay")
    fake.replay_command = lambda result, run, port: calls.append((result, run, port)) or 0
    monkeypatch.setitem(sys.modules, "qverify.replay", fake)
    assert main(["replay", "r.json", "--port", "7002"]) == 0
    assert calls == [("r.json", None, 7002)]
    monkeypatch.setitem(sys.modules, "qverify.replay", None)  # a build without it
    assert main(["replay", "r.json"]) == 2
    assert "replay is not available in this build" in capsys.readouterr().err
