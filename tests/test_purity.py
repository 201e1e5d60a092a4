"""The core package is pure numpy: importing it must not load pydrake."""

from __future__ import annotations

import subprocess
import sys

CORE_MODULES = [
    "qverify",
    "qverify.quaternion",
    "qverify.kinematics",
    "qverify.paths",
    "qverify.timelaw",
    "qverify.trajectory",
    "qverify.pose_dynamics",
    "qverify.urdf",
    "qverify.arms",
    "qverify.arms.puma560",
    "qverify.arms.spherical_wrist",
    "qverify.arms.ur5e",
    "qverify.arms.panda",
    "qverify.joint_limits",
    "qverify.linearize",
    "qverify.proofs.falsify",
    "qverify.proofs.model_error",
    "qverify.kernels.placement",
    "qverify.kernels.error_dynamics",
    "qverify.kernels.dynamics",
    "qverify.proofs.roa",
    "qverify.cli",
]


def test_importing_core_leaves_pydrake_out():
    code = (
        "import sys, importlib\n"
        f"for name in {CORE_MODULES!r}: importlib.import_module(name)\n"
        "from qverify.arms import BUNDLED_ARMS, load_arm\n"
        "for arm in BUNDLED_ARMS: load_arm(arm)\n"
        "bad = sorted(m for m in sys.modules if m.startswith('pydrake'))\n"
        "print(','.join(bad))\n"
        "sys.exit(1 if bad else 0)\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, f"pydrake modules imported: {result.stdout} {result.stderr}"


def test_core_sources_do_not_mention_pydrake_imports():
    import pathlib

    import qverify

    root = pathlib.Path(qverify.__file__).parent
    offenders = [
        str(path)
        for path in root.rglob("*.py")
        if any(
            line.lstrip().startswith(("import pydrake", "from pydrake"))
            for line in path.read_text().splitlines()
        )
    ]
    assert offenders == []
