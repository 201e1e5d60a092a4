"""Falsification spread over Dask workers: 1 against 2 LocalCluster workers, side by side.

    .venv/bin/python benchmarks/bench_falsify_distributed.py [--runs 20000] [--repeat 1]
        [--chunk-runs 1000] [--no-in-process]

The PUMA 560 RMRC example (``examples/puma560_rmrc.yaml``, proved once here):
``qverify.proofs.falsify_distributed.falsify_distributed`` of ``--runs`` runs in chunks of
``--chunk-runs`` on a fresh LocalCluster of 1 and then 2 worker processes (one thread each;
each task's numba threads the machine's cores shared out among the workers, as the gate runs
them, or one with ``--one-thread``, which measures how the chunks themselves scale),
alternated ``--repeat`` times. Cluster start-up and the workers'
warm-up (imports and a 20-run chunk that loads the compiled kernels) are reported apart from
the spread itself. CPU seconds are the workers' own (``time.process_time`` in each worker),
steadier than wall time on a shared machine. Unless ``--no-in-process``, the same runs as one
``falsify`` call in this process (numba's default threads) for reference.

The kernels are compiled (or loaded) in this process first; the script says so if a kernel
source changed while it ran (another checkout's edit makes every worker compile again).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from qverify.proofs.falsify import falsify  # noqa: E402
from qverify.proofs.falsify_distributed import falsify_distributed  # noqa: E402
from test_falsify_distributed import puma_problem  # noqa: E402

from qverify.sweep import dask_client  # noqa: E402

KERNELS = ROOT / "qverify" / "kernels"


def _kernel_stamps() -> dict[str, int]:
    return {path.name: path.stat().st_mtime_ns for path in KERNELS.glob("*.py")}


def _problem():
    return puma_problem()


def _warm_worker(arguments, options) -> None:
    from qverify.proofs.falsify_distributed import _run_chunk

    _run_chunk(arguments, options, 20, 0)


def _workers_cpu(client) -> float:
    return sum(client.run(time.process_time).values())


def _spread(workers: int, arguments, options, runs: int, chunk_runs: int,
            threads: int | None) -> dict:
    started = time.perf_counter()
    with dask_client(None, workers, 5.0) as client:
        start_s = time.perf_counter() - started
        warm = time.perf_counter()
        client.run(_warm_worker, arguments, options)
        warm_s = time.perf_counter() - warm
        cpu = _workers_cpu(client)
        result = falsify_distributed(*arguments, **options, runs=runs, client=client,
                                     chunk_runs=chunk_runs, step_budget=math.inf,
                                     threads=threads)  # fmt: skip
        cpu = _workers_cpu(client) - cpu
    return dict(start_s=start_s, warm_s=warm_s, wall_s=result.wall_s, cpu_s=cpu,
                runs=result.runs, rate=result.runs_per_s,
                status=result.check().status.value)  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=int, default=20_000)
    parser.add_argument("--chunk-runs", type=int, default=1000)
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--no-in-process", action="store_true")
    parser.add_argument("--one-thread", action="store_true",
                        help="one numba thread per task (the chunks' own scaling)")
    options_ = parser.parse_args()
    arguments, options = _problem()
    falsify(*arguments, **options, runs=20)  # compile or load the kernels here first
    stamps = _kernel_stamps()
    runs = options_.runs
    threads = "one numba thread per task" if options_.one_thread else (
        "numba threads per task: the cores shared out among the workers")
    print(f"# Falsification of the PUMA 560 RMRC example, {runs} runs in chunks of "
          f"{options_.chunk_runs}; {threads}\n")
    print("| where | workers | cluster start (s) | warm-up (s) | wall (s) | workers' CPU (s) "
          "| runs | runs/s | verdict |")
    print("|---|---|---|---|---|---|---|---|---|")
    best: dict[int, float] = {}
    for _ in range(options_.repeat):
        for workers in (1, 2):
            row = _spread(workers, arguments, options, runs, options_.chunk_runs,
                          1 if options_.one_thread else None)
            best[workers] = min(best.get(workers, math.inf), row["wall_s"])
            print(f"| dask LocalCluster | {workers} | {row['start_s']:.2f} | {row['warm_s']:.2f} "
                  f"| {row['wall_s']:.1f} | {row['cpu_s']:.1f} | {row['runs']} "
                  f"| {row['rate']:.0f} | {row['status']} |", flush=True)
    if not options_.no_in_process:
        cpu = time.process_time()
        single = falsify(*arguments, **options, runs=runs, step_budget=math.inf)
        cpu = time.process_time() - cpu
        print(f"| this process, one call (numba's default threads) | - | - | - "
              f"| {single.wall_s:.1f} | {cpu:.1f} (this process) | {single.runs} "
              f"| {single.runs_per_s:.0f} | {single.check().status.value} |")
    print(f"\nspeed-up from 1 to 2 workers (best wall of {options_.repeat}): "
          f"{best[1] / best[2]:.2f}x")
    if _kernel_stamps() != stamps:
        print("\nWARNING: a kernel source changed during the run: the workers compiled again, "
              "and the figures include that compilation")


if __name__ == "__main__":
    main()
