"""Wall time of `qverify check` against a bare `import pydrake.all`, side by side.

Run:  .venv/bin/python benchmarks/bench_check.py [--repeat 3]

Each command is run as a fresh process, ``--repeat`` times, interleaved; the best time of
each is reported, and its ratio to ``import pydrake.all`` and to importing the proofs'
dependencies (``import cvxpy, control, numpy, scipy, yaml``, issue 13's reference). The real
arms (UR5e, the 7-joint Panda, a 3-joint position-only arm) are measured beside the PUMA 560.

``--failing`` times the bundled failing examples instead (``check --no-sim`` and the full
check): a gate that fails should say so as fast as one that passes.
"""

from __future__ import annotations

import argparse
import pathlib
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).parents[1]
QVERIFY = str(pathlib.Path(sys.executable).parent / "qverify")
EXAMPLE = "examples/puma560_rmrc.yaml"

REAL_ARMS = ["examples/ur5e_rmrc.yaml", "examples/panda_rac.yaml", "examples/rrr_position.yaml"]

# The proof path no longer imports python-control (qverify.lti); the reference is kept as it
# was, so figures compare across rounds.
IMPORTS = "import cvxpy, control, numpy, scipy, yaml"
COMMANDS = {
    "python -c 'import pydrake.all'": [sys.executable, "-c", "import pydrake.all"],
    f"python -c '{IMPORTS}'": [sys.executable, "-c", IMPORTS],
    f"qverify check {EXAMPLE} --no-sim --no-falsify": [
        QVERIFY, "check", EXAMPLE, "--no-sim", "--no-falsify"
    ],
    f"qverify check {EXAMPLE} --no-sim": [QVERIFY, "check", EXAMPLE, "--no-sim"],
    f"qverify check {EXAMPLE} (with simulation)": [QVERIFY, "check", EXAMPLE],
}
for _example in REAL_ARMS:
    COMMANDS[f"qverify check {_example} --no-sim"] = [QVERIFY, "check", _example, "--no-sim"]
    COMMANDS[f"qverify check {_example} (with simulation)"] = [QVERIFY, "check", _example]

FAILING = ["examples/ur5e_rmrc_too_fast_velocity_loop.yaml", "examples/puma560_rmrc_too_stiff.yaml",
           "examples/puma560_rmrc_wrist_singularity.yaml", "examples/panda_joint_limit.yaml"]
FAILING_COMMANDS = {name: command for name, command in list(COMMANDS.items())[:2]}
for _example in FAILING:
    FAILING_COMMANDS[f"qverify check {_example} --no-sim"] = [QVERIFY, "check", _example,
                                                             "--no-sim"]
    FAILING_COMMANDS[f"qverify check {_example} (with simulation)"] = [QVERIFY, "check",
                                                                      _example]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--failing", action="store_true", help="the failing examples")
    args = parser.parse_args()
    commands = FAILING_COMMANDS if args.failing else COMMANDS
    best = {name: float("inf") for name in commands}
    for _ in range(args.repeat):
        for name, command in commands.items():
            started = time.perf_counter()
            subprocess.run(command, cwd=ROOT, capture_output=True, check=False)
            best[name] = min(best[name], time.perf_counter() - started)
    print(f"# qverify check, best of {args.repeat} (fresh processes)\n")
    print("| command | wall (s) | × `import pydrake.all` | × the proofs' imports |")
    print("|---|---|---|---|")
    reference = best["python -c 'import pydrake.all'"]
    imports = best[f"python -c '{IMPORTS}'"]
    for name, wall in best.items():
        print(f"| `{name}` | {wall:.2f} | {wall / reference:.2f} | {wall / imports:.2f} |")


if __name__ == "__main__":
    main()
