"""Full-arm falsification throughput, and the cost of its monitors, side by side in one run.

    .venv/bin/python benchmarks/bench_falsify.py [--runs 1000]

(a) ``qverify.proofs.falsify.falsify`` on bundled examples: starts placed, runs integrated,
    wall time and runs of the horizon per wall second (placement + RK4 + confirmations).
(b) The RK4 kernel alone from the same 200 starts, without monitors, with the Lyapunov
    monitors, and with the Lyapunov and sigma_min monitors (ratios to the bare kernel).
(c) ``qverify check`` in fresh processes: ``--no-sim`` against ``import cvxpy, control, numpy,
    scipy, yaml`` (the issue's reference), and the full check with simulation.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numba
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from qverify.proofs.falsify import _envelope_starts, _place, _Setup, choose_step  # noqa: E402
from test_falsify import _falsify, _proved  # noqa: E402

from qverify.kernels.integrate import LyapunovMonitor, simulate_batch  # noqa: E402
from qverify.kernels.kinematics import compiled_chain  # noqa: E402

EXAMPLES = ("puma560_rmrc.yaml", "puma560_rac.yaml", "panda_rmrc.yaml", "ur5e_rmrc.yaml")


def _best(function, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        started = time.perf_counter()
        function()
        times.append(time.perf_counter() - started)
    return min(times)


def falsification_table(runs: int) -> list[str]:
    lines = [
        "| example | runs placed / requested | horizon s | step ms | wall s | runs/s | verdict |",
        "|---|---:|---:|---:|---:|---:|---|",
    ]
    for name in EXAMPLES:
        config, certificate, gains = _proved(name)
        _falsify(config, certificate, gains, runs=20)  # compile / load the cached kernels
        result = _falsify(config, certificate, gains, runs=runs)
        lines.append(
            f"| {name} | {result.runs} / {runs} | {result.horizon_s:g} | "
            f"{1000 * result.step_s:g} | {result.wall_s:.2f} | {result.runs_per_s:.0f} | "
            f"{result.check().status.value} |"
        )
    return lines


def monitor_table(repeat: int) -> list[str]:
    config, certificate, gains = _proved("puma560_rmrc.yaml")
    envelope = __import__("qverify.gate", fromlist=["envelope_of"]).envelope_of(config)
    starts = _envelope_starts(envelope, 200, 6, "pose", np.random.default_rng(0))
    setup = _Setup(
        config.chain, "rmrc", gains, "pose", config.trajectory, config.start_q, None, None,
        None, 1e-3, 1e-3,
    )  # fmt: skip
    q0, q_dot0, _ = _place(setup, starts, compiled_chain(config.chain))
    horizon = 5.5
    step = choose_step(gains, config.trajectory, horizon)
    monitor = LyapunovMonitor(
        "rmrc", "pose", certificate["roa_alpha"], certificate["decay_parameter"],
        certificate["certified_decay_rate"],
    )  # fmt: skip

    def run(lyapunov, sigma):
        return lambda: simulate_batch(
            config.chain, "rmrc", gains, config.trajectory, q0, q_dot0, horizon, step,
            lyapunov=lyapunov, monitor_sigma=sigma,
        )  # fmt: skip

    cases = [("no monitors", run(None, False)), ("Lyapunov monitors", run(monitor, False)),
             ("Lyapunov + sigma_min monitors", run(monitor, True))]
    for _, function in cases:
        function()
    bare = None
    lines = [f"| 200 runs of 5.5 s, PUMA RMRC, h = {1000 * step:g} ms | wall s | runs/s | "
             "× bare |", "|---|---:|---:|---:|"]
    for label, function in cases:
        wall = _best(function, repeat)
        bare = bare or wall
        lines.append(f"| {label} | {wall:.3f} | {200 / wall:.0f} | {wall / bare:.2f} |")
    return lines


def cli_table(repeat: int) -> list[str]:
    python = sys.executable
    qverify = str(Path(python).with_name("qverify"))
    example = str(ROOT / "examples" / "puma560_rmrc.yaml")
    cases = [
        ("python -c 'import cvxpy, control, numpy, scipy, yaml'",
         [python, "-c", "import cvxpy, control, numpy, scipy, yaml"]),
        ("qverify check --no-sim", [qverify, "check", example, "--no-sim"]),
        ("qverify check (simulation + falsification)", [qverify, "check", example]),
    ]
    lines = [f"| process | wall s (best of {repeat}) | × imports |", "|---|---:|---:|"]
    reference = None
    for label, command in cases:
        wall = _best(lambda c=command: subprocess.run(c, capture_output=True, check=False), repeat)
        reference = reference or wall
        lines.append(f"| {label} | {wall:.2f} | {wall / reference:.2f} |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--parts", default="abc", help="which tables: a, b and/or c")
    args = parser.parse_args()
    print(
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, numba {numba.__version__} "
        f"({numba.get_num_threads()} threads), load average {os.getloadavg()[0]:.2f}\n"
    )
    if "a" in args.parts:
        print("(a) falsify()\n")
        print("\n".join(falsification_table(args.runs)))
    if "b" in args.parts:
        print("\n(b) the RK4 kernel and its monitors\n")
        print("\n".join(monitor_table(args.repeat)))
    if "c" in args.parts:
        print("\n(c) qverify check in fresh processes\n")
        print("\n".join(cli_table(args.repeat)))


if __name__ == "__main__":
    main()
