"""Sweep throughput against the number of Dask workers, and a cluster-time estimate.

Run:  .venv/bin/python benchmarks/bench_sweep.py [--axis 4] [--no-estimate] [--repeat 1]

An N×N grid (``--axis``, default 4) of the PUMA 560 RMRC example (proofs and the gate's
falsification, no simulation) on a Dask LocalCluster with 1 and then 2 worker processes,
side by side in one run (``--repeat`` alternates them), cluster start-up reported separately.
Each cluster's workers first import ``qverify.gate`` so the table measures the work. Two rows
per worker count: the sweep as ``run_sweep`` runs it (each task on one numba thread) and the
same points submitted as plain ``evaluate_point`` tasks (numba's default of one thread per
core in every worker, how sweeps ran before issue 19). CPU seconds are the workers' own
(``time.process_time`` in each worker process), steadier than wall time on a shared machine.
The script says so if a kernel source changed while it ran (every worker then compiles
again). Then (unless ``--no-estimate``) the measured per-point cost of the full check with
simulation, from which the wall time of a 10^4-point sweep on 64 workers is estimated.
"""

from __future__ import annotations

import argparse
import pathlib
import time

from distributed import Client, LocalCluster

from qverify.sweep import (
    DEFAULT_TASK_TIMEOUT_S,
    _points,
    collect_rows,
    evaluate_point,
    parse_grid,
    run_sweep,
)

ROOT = pathlib.Path(__file__).parents[1]
EXAMPLE = ROOT / "examples" / "puma560_rmrc.yaml"
KERNELS = ROOT / "qverify" / "kernels"


def _kernel_stamps() -> dict[str, int]:
    return {path.name: path.stat().st_mtime_ns for path in KERNELS.glob("*.py")}


def _worker_cpu(client) -> float:
    return sum(client.run(time.process_time).values())


def _plain_tasks(address: str, axes) -> float:
    """The grid as plain ``evaluate_point`` tasks (numba's default thread count)."""
    text = EXAMPLE.read_text()
    grid = _points(axes)
    rows = [None] * len(grid)
    started = time.perf_counter()
    with Client(address) as client:
        futures = {
            client.submit(
                evaluate_point, text, str(EXAMPLE), str(EXAMPLE.parent), point, False, 0,
                None, pure=False,
            ): index
            for index, point in enumerate(grid)
        }
        collect_rows(futures, grid, rows, None, DEFAULT_TASK_TIMEOUT_S)
    return time.perf_counter() - started


def _one(workers: int, axes, points: int, plain: bool) -> tuple[float, float, float]:
    """(cluster start s, sweep wall s, workers' CPU s) on a fresh LocalCluster."""
    started = time.perf_counter()
    cluster = LocalCluster(
        n_workers=workers, threads_per_worker=1, dashboard_address=None, silence_logs=40
    )
    start_s = time.perf_counter() - started
    address = cluster.scheduler_address
    try:
        with Client(address) as client:  # warm the workers (imports)
            client.run(lambda: __import__("qverify.gate"))
            cpu_before = _worker_cpu(client)
        if plain:
            wall = _plain_tasks(address, axes)
        else:
            table = run_sweep(EXAMPLE, axes, executor="dask", scheduler=address, progress=None)
            assert not table.errors, table.errors
            wall = table.wall_s
        with Client(address) as client:
            cpu = _worker_cpu(client) - cpu_before
    finally:
        cluster.close()
    return start_s, wall, cpu


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--axis", type=int, default=4, help="grid points per axis (N×N grid)")
    parser.add_argument("--repeat", type=int, default=1, help="alternate 1 and 2 workers")
    parser.add_argument("--no-estimate", action="store_true", help="skip the simulated points")
    options = parser.parse_args()
    n = options.axis
    axes = [parse_grid(f"gains.Kv=20:80:{n}"), parse_grid(f"gains.Ko=4:16:{n}")]
    points = n * n
    print(f"# Sweep throughput, {points} points ({n}×{n}; proofs and falsification, no "
          "simulation)\n")
    print("| executor | tasks | workers | cluster start (s) | sweep wall (s) | workers' CPU (s) "
          "| points/s |")
    print("|---|---|---|---|---|---|---|")
    local = run_sweep(EXAMPLE, axes, executor="local", progress=None)  # compiles, if need be
    stamps = _kernel_stamps()
    print(f"| local (this process) | - | 1 | - | {local.wall_s:.2f} | - "
          f"| {points / local.wall_s:.2f} |")
    best: dict[tuple, float] = {}
    for _ in range(options.repeat):
        for plain in (False, True):
            for workers in (1, 2):
                start_s, wall, cpu = _one(workers, axes, points, plain)
                key = (plain, workers)
                best[key] = min(best.get(key, float("inf")), wall)
                label = "evaluate_point (numba default threads)" if plain else \
                    "run_sweep on a given scheduler (one numba thread per task)"
                print(f"| dask LocalCluster | {label} | {workers} | {start_s:.2f} | {wall:.2f} "
                      f"| {cpu:.1f} | {points / wall:.2f} |", flush=True)
    for _ in range(options.repeat):
        for workers in (1, 2):  # as `qverify sweep --workers K` runs: its own LocalCluster
            started = time.perf_counter()
            table = run_sweep(EXAMPLE, axes, executor="dask", workers=workers, progress=None)
            wall = time.perf_counter() - started
            key = ("cli", workers)
            best[key] = min(best.get(key, float("inf")), wall)
            print(f"| `sweep --workers {workers}` (its LocalCluster; numba threads = cores / "
                  f"workers) | run_sweep | {workers} | in the wall | {wall:.2f} | - "
                  f"| {points / wall:.2f} |", flush=True)
            assert len(table.rows) == points
    print(f"\nspeed-up with 2 workers, `sweep --workers K` (best of {options.repeat}, cluster "
          f"start included): {best[('cli', 1)] / best[('cli', 2)]:.2f}x")
    for plain, label in ((False, "run_sweep"), (True, "plain evaluate_point tasks")):
        print(f"\nspeed-up with 2 workers, {label} (best of {options.repeat}): "
              f"{best[(plain, 1)] / best[(plain, 2)]:.2f}x")
    if _kernel_stamps() != stamps:
        print("\nWARNING: a kernel source changed during the run: the workers compiled again, "
              "and the figures include that compilation")
    if options.no_estimate:
        return
    text = EXAMPLE.read_text()
    started = time.perf_counter()
    for kv in (30.0, 50.0):
        evaluate_point(text, str(EXAMPLE), str(ROOT / "examples"), {"gains.Kv": kv}, True, 10_000)
    per_point = (time.perf_counter() - started) / 2
    no_sim = best[(False, 1)] / points
    print(
        f"\nper point, one worker: {no_sim:.2f} s without simulation, {per_point:.1f} s with "
        "simulation (4 envelope runs + E2 run, 10^4 ROA samples)"
    )
    for label, cost in (("without simulation", no_sim), ("with simulation", per_point)):
        hours = 1e4 * cost / 64 / 0.9 / 3600
        print(
            f"estimate, 10^4 points on 64 workers {label}: {hours * 60:.1f} min "
            "(assuming 90% efficiency)"
        )


if __name__ == "__main__":
    main()
