"""The console script, end to end through a subprocess."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import numpy as np

from qverify.arms import load_arm
from qverify.cli import main


def _qverify(*args):
    executable = shutil.which("qverify")
    command = [executable] if executable else [sys.executable, "-m", "qverify.cli"]
    return subprocess.run(command + list(args), capture_output=True, text=True, timeout=120)


def test_arm_command_json_matches_homogeneous_fk():
    result = _qverify("arm", "puma560", "--json")
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    chain = load_arm("puma560")
    assert {row["pose"] for row in summary["poses"]} == {"zero", "qz", "qr", "qs", "qn"}
    for row in summary["poses"]:
        transform = chain.forward_kinematics_homogeneous(np.array(row["q"]))
        assert np.allclose(row["position"], transform[:3, 3], atol=1e-12)
        assert np.array(row["jacobian"]).shape == (6, 6)


def test_arm_command_human_output_and_errors():
    result = _qverify("arm", "spherical_wrist", "--pose", "ready")
    assert result.returncode == 0
    assert "pose ready" in result.stdout and "sigma_min(J)" in result.stdout
    bad = _qverify("arm", "abb_irb")
    assert bad.returncode == 2
    assert "arm: expected one of" in bad.stderr and "Traceback" not in bad.stderr
    assert main(["arm", "puma560", "--pose", "home"]) == 2
    assert main(["no-such-command"]) == 2
