"""`qverify check` end to end: examples, exit codes, JSON, JUnit, invalid input, the report."""

from __future__ import annotations

import json
import pathlib
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

from qverify.cli import main
from qverify.config import ConfigError, parse_config
from tests.conftest import CHROMIUM_FLAGS, chromium_dom, chromium_or_skip

ROOT = pathlib.Path(__file__).parents[1]
EXAMPLES = ROOT / "examples"

EXPECTED = {
    "puma560_rmrc.yaml": (0, {}),
    # The falsification (in every mode) finds the wrist singularity; the passes that rest on
    # full rank along the motion do not stand.
    "puma560_rmrc_wrist_singularity.yaml": (
        1, {"falsification": "fail", "settle_time": "inconclusive", "roa_envelope": "inconclusive"}
    ),
    "puma560_rmrc_too_stiff.yaml": (1, {"sampled_data": "fail"}),
    "puma560_rac.yaml": (0, {}),
    "puma560_rac_unreachable_envelope.yaml": (1, {"roa_envelope": "fail"}),
    # squad's sup ||w_d|| is a proved bound, so (64) is decided.
    "puma560_rac_squad.yaml": (0, {"condition_64": "pass"}),
    "spherical_wrist.yaml": (0, {}),
    "spherical_wrist_singular.yaml": (1, {"singularity_margin": "fail"}),
    "panda_rmrc.yaml": (0, {}),
    "panda_rac.yaml": (0, {}),
    "panda_joint_limit.yaml": (1, {"joint_limits": "fail"}),
    "ur5e_rmrc.yaml": (0, {}),
    "ur5e_rmrc_too_fast_velocity_loop.yaml": (1, {"sampled_data": "fail"}),
    "rrr_position.yaml": (0, {"e2_unstable": "not_applicable"}),
}
RMRC_IDS = [
    "gains_valid",
    "condition_59",
    "jacobian_bounds",
    "roa_envelope",
    "settle_time",
    "e2_unstable",
    "singularity_margin",
    "joint_limits",
    "sampled_data",
    "torque_limits",
    "simulation",
    "model_error",
    "falsification",
]
RAC_IDS = [
    "gains_valid",
    "condition_63",
    "condition_64",
    "jacobian_bounds",
    "roa_envelope",
    "settle_time",
    "e2_unstable",
    "singularity_margin",
    "joint_limits",
    "sampled_data",
    "torque_limits",
    "simulation",
    "model_error",
    "falsification",
]


def _qverify(*args, timeout=600):
    executable = shutil.which("qverify") or str(pathlib.Path(sys.executable).parent / "qverify")
    return subprocess.run(
        [executable, *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT
    )


def test_every_example_has_an_expectation():
    assert sorted(p.name for p in EXAMPLES.glob("*.yaml")) == sorted(EXPECTED)


def _qverify_in_process(monkeypatch, capsys, *args):
    """``main(args)`` in this process, as the command run from the repository root would be:
    the same exit code and output, without a fresh interpreter's imports per example (the
    installed command itself is run by the tests with simulation, the signal tests and the
    docs' shell blocks)."""
    monkeypatch.chdir(ROOT)
    capsys.readouterr()
    code = main(list(args))
    out, err = capsys.readouterr()
    return subprocess.CompletedProcess(["qverify", *args], code, out, err)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_example_exit_code_and_json_without_simulation(name, monkeypatch, capsys):
    code, statuses = EXPECTED[name]
    result = _qverify_in_process(
        monkeypatch, capsys,
        "check", f"examples/{name}", "--json", "--no-sim", "--samples", "2000", "--falsify", "300",
    )
    report = json.loads(result.stdout)
    assert result.returncode == code, (result.stdout, result.stderr)
    assert report["file"] == f"examples/{name}"
    ids = [c["id"] for c in report["checks"]]
    assert ids == (RMRC_IDS if report["controller"] == "rmrc" else RAC_IDS)
    by_id = {c["id"]: c for c in report["checks"]}
    for check_id, status in statuses.items():
        assert by_id[check_id]["status"] == status, by_id[check_id]
    assert by_id["simulation"]["status"] == "skipped"
    assert all(c["reason"] for c in report["checks"])
    cert = report["certificate"]
    for key in (
        "kJp",
        "kJo",
        "kJp_sampled",
        "kJo_sampled",
        "w_d_max",
        "min_singularity_margin",
        "e2_max_real_eigenvalue",
        "max_stable_kv_T" if report["controller"] == "rmrc" else "beta_max",
    ):
        assert key in cert, key
    assert cert["kJp_sampled"] <= cert["kJp"] + 1e-12
    if report["controller"] == "rmrc":
        assert cert["alpha"] < cert["alpha_max"] * (1 + 1e-9)
    else:
        assert cert["beta"] is None or cert["beta"] <= cert["beta_max"] * (1 + 1e-9)


@pytest.mark.parametrize("name", ["puma560_rmrc.yaml", "puma560_rmrc_too_stiff.yaml"])
def test_full_check_with_simulation(name, tmp_path):
    code, _ = EXPECTED[name]
    junit = tmp_path / "junit.xml"
    result = _qverify(
        "check", f"examples/{name}", "--json", "--samples", "2000", "--junit", str(junit)
    )
    assert result.returncode == code, result.stderr
    report = json.loads(result.stdout)
    by_id = {c["id"]: c for c in report["checks"]}
    if code == 0:
        assert by_id["simulation"]["status"] == "pass"
        assert by_id["torque_limits"]["status"] == "pass"
        assert report["verdict"] == "pass"
    else:
        assert by_id["torque_limits"]["status"] == "fail"
        assert report["verdict"] == "fail"
    suite = ET.parse(junit).getroot().find("testsuite")
    cases = {case.get("name"): case for case in suite.findall("testcase")}
    assert list(cases) == RMRC_IDS
    failing = [name for name, case in cases.items() if case.find("failure") is not None]
    assert failing == [c["id"] for c in report["checks"] if c["status"] == "fail"]
    assert int(suite.get("failures")) == len(failing)


BASE = """\
arm: puma560
controller: rmrc
gains:
  Kp: 8
  Ko: [8, 8, 8]
  Kv: 40
trajectory:
  start_q: qn
  waypoints:
    - delta_position: [0, 0.05, 0]
      duration: 2.0
"""


# Single edits of BASE that are invalid input: (edit, key, line, message). tests/test_schema.py
# checks that the JSON Schema refuses them too.
INVALID_EDITS = [
    (lambda t: t.replace("Kv: 40", "Kv: [40, 40"), None, None, "invalid YAML"),
    (lambda t: t.replace("gains:", "gain:"), "gain", 3, "did you mean 'gains'"),
    (lambda t: t.replace("Kp: 8", "Kp: eight"), "gains.Kp", 4, "found the text 'eight'"),
    (
        lambda t: t.replace("Ko: [8, 8, 8]", "Ko: [8, 8]"),
        "gains.Ko",
        5,
        "expected a list of 3 numbers, found a list of 2",
    ),
    (
        lambda t: t.replace("Kv: 40", "Kv: [[40, 0], [0, 40]]"),
        "gains.Kv",
        6,
        "expected a 6x6 matrix",
    ),
    (lambda t: t.replace("arm: puma560", "arm: puma561"), "arm", 1, "did you mean 'puma560'"),
    (
        lambda t: t.replace("arm: puma560", "arm: puma560\nend_effector: link7"),
        "end_effector",
        2,
        "'link7' is not a frame",
    ),
    (
        lambda t: t.replace("duration: 2.0", "duration: -2.0"),
        "trajectory.waypoints[0].duration",
        11,
        "expected a number in [0.001, 600] s, found -2.0",
    ),
    (
        lambda t: t.replace("controller: rmrc", "controller: pid"),
        "controller",
        2,
        "expected one of ['rmrc', 'rac']",
    ),
    (
        lambda t: t.replace("  start_q: qn", "  start_q: [0, 1, 2]"),
        "trajectory.start_q",
        8,
        "expected a list of 6 numbers, found a list of 3",
    ),
    (
        lambda t: t.replace("  start_q: qn", "  start_q: home"),
        "trajectory.start_q",
        8,
        "unknown named pose 'home'",
    ),
    (
        lambda t: t.replace("delta_position", "delta_positon"),
        "trajectory.waypoints[0].delta_positon",
        10,
        "did you mean 'delta_position'",
    ),
    (
        lambda t: t + "requirements:\n  control_rate_hz: fast\n",
        "requirements.control_rate_hz",
        13,
        "expected a number",
    ),
    (lambda t: t.replace("  Kv: 40\n", ""), "gains", 3, "missing required key 'Kv'"),
]


@pytest.mark.parametrize(("edit", "key", "line", "message"), INVALID_EDITS)
def test_invalid_input_names_key_and_line(edit, key, line, message, tmp_path, capsys):
    path = tmp_path / "gains.yaml"
    path.write_text(edit(BASE))
    with pytest.raises(ConfigError) as info:
        parse_config(path.read_text(), str(path))
    error = info.value
    assert message in str(error)
    if key is not None:
        assert error.key == key
    if line is not None:
        assert error.line == line, str(error)
    assert main(["check", str(path), "--no-sim"]) == 2
    captured = capsys.readouterr()
    assert message in captured.err and "Traceback" not in captured.err
    assert captured.out == ""  # nothing half-runs


def test_invalid_second_file_stops_before_anything_runs(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(BASE.replace("Kp: 8", "Kp: {}"))
    result = _qverify("check", "examples/puma560_rmrc.yaml", str(bad), "--no-sim")
    assert result.returncode == 2
    assert result.stdout == ""
    assert f"{bad}:4: gains.Kp" in result.stderr


def test_non_spd_gain_is_a_failed_check_not_invalid_input(tmp_path, capsys):
    path = tmp_path / "gains.yaml"
    path.write_text(BASE.replace("Ko: [8, 8, 8]", "Ko: [8, -1, 8]"))
    assert main(["check", str(path), "--no-sim", "--json"]) == 1
    report = json.loads(capsys.readouterr().out)
    gains_valid = report["checks"][0]
    assert gains_valid["id"] == "gains_valid" and gains_valid["status"] == "fail"
    assert "Ko: expected a positive-definite matrix" in gains_valid["reason"]


def test_user_urdf_relative_to_the_yaml_file(tmp_path, capsys):
    path = tmp_path / "gains.yaml"
    urdf = shutil.copy(ROOT / "examples" / "urdf" / "rrpr_arm.urdf", tmp_path / "arm.urdf")
    assert pathlib.Path(urdf).exists()
    path.write_text(
        "arm: arm.urdf\nend_effector: tool_flange\ncontroller: rmrc\ntask: position\n"
        "gains: {Kp: 5, Ko: 5, Kv: 30}\n"
        "trajectory:\n  start_q: [0.2, 0.4, 0.1, 0.3]\n  waypoints:\n"
        "    - {delta_position: [0.0, 0.02, 0.01], duration: 2.0}\n"
    )
    code = main(["check", str(path), "--no-sim", "--json", "--samples", "500"])
    report = json.loads(capsys.readouterr().out)
    assert report["arm"] == "rrpr_arm"
    assert code in (0, 1, 3)
    assert report["checks"][0]["status"] == "pass"


def test_report_in_headless_chromium(tmp_path):
    """The report renders offline in a real browser: no console errors, every section and
    plot present; a screenshot is kept next to it."""
    browser = chromium_or_skip()
    report = tmp_path / "report.html"
    result = _qverify(
        "report", "examples/puma560_rmrc.yaml", "-o", str(report), "--samples", "2000"
    )
    assert result.returncode == 0, result.stderr
    text = report.read_text()
    # Self-contained: nothing is fetched (XML namespace URIs are names, not requests).
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", text)
    assert "<link" not in text and "<script src" not in text
    stdout, console = chromium_dom(report, tmp_path / "profile")
    assert not [line for line in console if "rror" in line], console
    from qverify.reports.html import SECTIONS

    for section in SECTIONS:
        assert f'id="{section}"' in stdout, section
    for section in ("tracking", "roa", "lyapunov", "unwinding", "singularity", "poles"):
        start = stdout.index(f'id="{section}"')
        following = stdout.find("<section", start + 1)
        assert "<svg" in stdout[start : following if following > 0 else None], section
    shot = tmp_path / "report.png"
    subprocess.run(
        [browser, *CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'profile'}",
         "--window-size=1100,5200", f"--screenshot={shot}", report.as_uri()],
        capture_output=True,
        timeout=120,
        check=True,
    )
    assert shot.stat().st_size > 50_000
