"""Empirical ROA sampling: the numpy reference path against the compiled kernels.

Run:  .venv/bin/python benchmarks/bench_roa.py [--count 80000] [--numpy-count 8000] [--repeat 3]

On the PUMA 560 example gains (``examples/puma560_rmrc.yaml``, ``examples/puma560_rac.yaml``,
loaded with :func:`qverify.config.load_config`, gains by :func:`qverify.gains.build_gains`,
certified regions from the proved Jacobian bounds as ``qverify check`` builds them), side by
side in one process, repeats interleaved:

1. ``numpy, 1 process`` / ``numpy, 2 processes``: ``sample_*_convergence(engine="numpy")``,
   the vectorised numpy RK4 (``_rmrc_chunk``, ``_rac_chunk``), in-process or in a pool.
2. ``compiled, 1 thread`` / ``compiled, 2 threads``: ``engine="compiled"``
   (:mod:`qverify.kernels.error_dynamics`) on that many numba threads.

Reported: states per second of the fast pass (``EmpiricalRoa.states_per_second``, wall time,
best of ``--repeat``; the compiled rows exclude the first call's compilation or cache load,
measured apart), the ratio to ``numpy, 1 process``, and the largest difference between the
compiled and numpy final states on the same initial states. Then one stratified pass out to
``1.2 ×`` the regions' reach (what the suite would run), end to end, and the start-up of the
kernels in fresh processes: with an empty numba cache (compiles) and with that cache.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numba
import numpy as np
from qverify.proofs import roa
from qverify.proofs.gain_conditions import check_condition_59, check_condition_64
from qverify.proofs.jacobian_bounds import proved_jacobian_bounds

from qverify.config import load_config
from qverify.gains import build_gains
from qverify.gate import envelope_of

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def example(name: str) -> dict:
    """Gains, certified region, envelope, frozen Jacobian and ``||w_d||_M`` of an example."""
    config = load_config(EXAMPLES / name)
    gains = build_gains(config.controller, config.task, config.gains, config.chain.dof)
    kjp, kjo = proved_jacobian_bounds(config.chain)
    peak = config.trajectory.peak_angular_speed().value
    if config.controller == "rmrc":
        region = roa.RmrcRegion(check_condition_59(gains, kjp, kjo).chosen, "condition_59")
    else:
        region = roa.RacRegion(check_condition_64(gains, peak).chosen, gains.Kpo, kjo)
    return {
        "name": name,
        "controller": config.controller,
        "gains": gains,
        "region": region,
        "envelope": envelope_of(config),
        "jacobian": config.chain.jacobian(config.start_q),
        "w_d_max": peak,
    }


def sample(case: dict, count: int, engine: str, workers: int, **options) -> roa.EmpiricalRoa:
    if case["controller"] == "rmrc":
        jacobian = case["jacobian"]
        return roa.sample_rmrc_convergence(
            case["gains"], case["region"], case["envelope"], jacobian[:3], jacobian[3:],
            case["w_d_max"], count=count, workers=workers, engine=engine, **options,
        )  # fmt: skip
    return roa.sample_rac_convergence(
        case["gains"], case["region"], case["envelope"], case["w_d_max"], count=count,
        workers=workers, engine=engine, **options,
    )  # fmt: skip


def final_difference(case: dict, count: int) -> float:
    """Largest |compiled - numpy| over the final states of the same ``count`` initial states."""
    envelope, gains = case["envelope"], case["gains"]
    dof = gains.dof if case["controller"] == "rmrc" else 3
    _, _, p, eta, eps, v = roa.sample_initial_states(envelope, count, dof, 0, 2.0)
    w_d = roa._random_unit(np.random.default_rng(1), count, 3) * case["w_d_max"]
    if case["controller"] == "rmrc":
        jacobian = case["jacobian"]
        args = (p, eta, eps, v, gains, jacobian[:3], jacobian[3:], w_d, 5.0, 1.25e-3, 0.0625)
        pair = roa._rmrc_chunk(args), roa._rmrc_chunk_compiled(args)
    else:
        args = (eta, eps, v * case["region"].kJo, gains.Kpo, gains.kv, w_d, 10.0, 0.025)
        pair = roa._rac_chunk(args), roa._rac_chunk_compiled(args)
    return max(float(np.max(np.abs(a - b))) for a, b in zip(*pair, strict=True))


ROWS = (
    ("numpy, 1 process", "numpy", 1),
    ("numpy, 2 processes", "numpy", 2),
    ("compiled, 1 thread", "compiled", 1),
    ("compiled, 2 threads", "compiled", 2),
)

STARTUP = """
import json, sys, time
t0 = time.perf_counter()
import numpy as np
from qverify.kernels import error_dynamics as ked
t1 = time.perf_counter()
one = np.zeros((1, 3)); eta = np.ones(1); steps = np.full(4, 0.01)
ked.integrate_rmrc(one, eta, one, np.zeros((1, 6)), np.eye(3), np.eye(3), np.eye(6),
                   np.zeros((3, 6)), np.zeros((3, 6)), one, steps)
t2 = time.perf_counter()
ked.integrate_rac(eta, one, one, np.eye(3), 1.0, one, 0.04, 0.01)
t3 = time.perf_counter()
print(json.dumps({"import": t1 - t0, "rmrc": t2 - t1, "rac": t3 - t2}))
"""


def startup() -> list[tuple[str, dict]]:
    """Kernel start-up in fresh processes: an empty numba cache, then that cache."""
    rows = []
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for label in ("cold (empty cache: compiles)", "cached (second process)"):
            out = subprocess.run(
                [sys.executable, "-c", STARTUP], env=env, capture_output=True, text=True,
                check=True,
            )  # fmt: skip
            rows.append((label, json.loads(out.stdout.strip().splitlines()[-1])))
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=80_000, help="states, compiled rows")
    parser.add_argument("--numpy-count", type=int, default=8_000, help="states, numpy rows")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)
    print(
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, load average "
        f"{', '.join(f'{x:.2f}' for x in os.getloadavg())}, numba {numba.__version__} "
        f"({numba.config.NUMBA_NUM_THREADS} threads), numpy {np.__version__}\n"
    )
    cases = [example("puma560_rmrc.yaml"), example("puma560_rac.yaml")]
    for case in cases:  # load (or compile) the kernels before any timing
        sample(case, 50, "compiled", 1)
    best = {(c["name"], r[0]): 0.0 for c in cases for r in ROWS}
    per_cpu = dict(best)
    passes = {}
    for _ in range(args.repeat):
        for case in cases:
            for label, engine, workers in ROWS:
                count = args.count if engine == "compiled" else args.numpy_count
                cpu = time.process_time()
                empirical = sample(case, count, engine, workers)
                cpu = time.process_time() - cpu
                key = (case["name"], label)
                best[key] = max(best[key], empirical.states_per_second)
                per_cpu[key] = max(per_cpu[key], empirical.samples / max(cpu, 1e-9))
                passes[case["name"]] = (empirical.horizon_s, empirical.samples)
    print("(a) Fast pass, uniform density to 2x the envelope: states per second (wall, best of "
          f"{args.repeat})\n")
    print("| example | path | states | states/s (wall) | × numpy 1 process | states per CPU s "
          "(whole call, this process) |")
    print("|---|---|---:|---:|---:|---:|")
    for case in cases:
        base = best[(case["name"], ROWS[0][0])]
        for label, engine, workers in ROWS:
            value = best[(case["name"], label)]
            count = args.count if engine == "compiled" else args.numpy_count
            cpu = (f"{per_cpu[(case['name'], label)]:,.0f}" if engine == "compiled" or
                   workers == 1 else "— (children)")  # fmt: skip
            print(f"| {case['name']} | {label} | {count} | {value:,.0f} | {value / base:.1f} | "
                  f"{cpu} |")
    print()
    for case in cases:
        horizon, _ = passes[case["name"]]
        print(f"{case['name']}: horizon {horizon:.3g} s; max |compiled - numpy| over the final "
              f"states of 2000 initial states: {final_difference(case, 2000):.1e}")
    print("\n(b) One stratified pass to 1.2x the certified reach, compiled, 2 threads "
          f"({args.count // 8} states), end to end\n")
    print("| example | certified scale | reach | scale_max | wall s | fast pass states/s | "
          "certified | converged | falsifications |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for case in cases:
        region, envelope = case["region"], case["envelope"]
        scale_max = 1.2 * region.reach(envelope)
        started = time.perf_counter()
        empirical = sample(case, args.count // 8, "compiled", 2, scale_max=scale_max,
                           density="stratified")  # fmt: skip
        wall = time.perf_counter() - started
        print(f"| {case['name']} | {region.largest_scale(envelope):.3g} | "
              f"{region.reach(envelope):.3g} | {scale_max:.3g} | {wall:.2f} | "
              f"{empirical.states_per_second:,.0f} | {np.mean(empirical.certified):.3f} | "
              f"{np.mean(empirical.converged):.4f} | {empirical.falsifications} |")
    print("\n(c) Kernel start-up in a fresh process (s)\n")
    print("| process | import numpy + kernels (numba) | RMRC kernel, first call | "
          "RAC kernel, first call |")
    print("|---|---:|---:|---:|")
    for label, times in startup():
        print(f"| {label} | {times['import']:.3f} | {times['rmrc']:.3f} | {times['rac']:.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
