"""Sweep throughput against the number of Dask workers, and a cluster-time estimate.

Run:  .venv/bin/python benchmarks/bench_sweep.py

A 4×4 grid of the PUMA 560 RMRC example (proofs only, no simulation) on a Dask LocalCluster
with 1 and then 2 worker processes (cluster start-up reported separately), plus the measured
per-point cost of the full check with simulation, from which the wall time of a 10^4-point
sweep on 64 workers is estimated.
"""

from __future__ import annotations

import pathlib
import time

from distributed import Client, LocalCluster

from qverify.sweep import evaluate_point, parse_grid, run_sweep

ROOT = pathlib.Path(__file__).parents[1]
EXAMPLE = ROOT / "examples" / "puma560_rmrc.yaml"


def main() -> None:
    axes = [parse_grid("gains.Kv=20:80:4"), parse_grid("gains.Ko=4:16:4")]
    print("# Sweep throughput, 16 points (proofs, no simulation)\n")
    print("| executor | workers | cluster start (s) | sweep wall (s) | points/s |")
    print("|---|---|---|---|---|")
    local = run_sweep(EXAMPLE, axes, executor="local", progress=None)
    print(f"| local (this process) | 1 | - | {local.wall_s:.2f} | {16 / local.wall_s:.2f} |")
    rates = {}
    for workers in (1, 2):
        started = time.perf_counter()
        cluster = LocalCluster(
            n_workers=workers, threads_per_worker=1, dashboard_address=None, silence_logs=40
        )
        start_s = time.perf_counter() - started
        address = cluster.scheduler_address
        # Warm the workers (imports) so the table measures the work itself.
        with Client(address) as client:
            client.run(lambda: __import__("qverify.gate"))
        table = run_sweep(EXAMPLE, axes, executor="dask", scheduler=address, progress=None)
        cluster.close()
        rates[workers] = 16 / table.wall_s
        print(
            f"| dask LocalCluster | {workers} | {start_s:.2f} | {table.wall_s:.2f} "
            f"| {rates[workers]:.2f} |"
        )
    print(f"\nspeed-up with 2 workers: {rates[2] / rates[1]:.2f}x")
    text = EXAMPLE.read_text()
    started = time.perf_counter()
    for kv in (30.0, 50.0):
        evaluate_point(text, str(EXAMPLE), str(ROOT / "examples"), {"gains.Kv": kv}, True, 10_000)
    per_point = (time.perf_counter() - started) / 2
    no_sim = 1 / rates[1]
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
