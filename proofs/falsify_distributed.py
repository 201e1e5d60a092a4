"""Full-arm falsification spread over a Dask cluster in chunks.

The requested runs are split into chunks of at most ``chunk_runs`` (and at least one per
worker while each keeps :data:`MIN_CHUNK_RUNS`). Chunk ``i`` is one call of
:func:`qverify.proofs.falsify.falsify` with its own seed, the ``i``-th child of
``numpy.random.SeedSequence(seed)`` (``spawn``), so the chunks draw independent starts and a
run is reproducible from the user's seed and the chunk count; a single chunk keeps the
user's seed, so it is exactly the one call. Each chunk runs numba on the cores its worker
owns (:func:`task_threads`: on a LocalCluster the machine's cores shared out among its
workers, elsewhere one thread per task), so workers do not oversubscribe the cores.

The chunk results are merged into one :class:`~qverify.proofs.falsify.FalsificationResult`
as one call reports its runs: counts summed (runs, placed per family, unplaced, judged, not
judged per reason, unconfirmed and untested candidates, unwound), the counterexamples
concatenated with their run index offset by the runs of the chunks before (so ``index``
points into the merged ``samples``), the per-kind worst limits the worst over the chunks by
the score the single call ranks them by (ties: the earlier run), naming the merged run, the
maxima of the monitored figures, and the wall time of the whole spread (so ``runs_per_s`` is
the throughput the user saw). The compute budget (``step_budget``) is applied once to the
total before the split, with the note the single call would write.

A chunk confirms its own candidates: each tries up to ``MAX_CONFIRMATIONS`` and stops at its
first confirmed counterexample, so a failing loop may report one counterexample per chunk.
Sampled evidence, never a proof.
"""

from __future__ import annotations

import contextlib
import contextvars
import math
import os
import time
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np
from qverify.proofs.falsify import (
    DEFAULT_RUNS,
    LIMIT_KINDS,
    STEP_BUDGET,
    FalsificationResult,
    budgeted_runs,
)
from qverify.proofs.falsify import falsify as falsify_here

from qverify.errors import QverifyError

__all__ = [
    "DEFAULT_CHUNK_RUNS",
    "MIN_CHUNK_RUNS",
    "DistributedFalsificationError",
    "chunk_plan",
    "falsify",
    "falsify_distributed",
    "merge_results",
    "on_cluster",
    "numba_threads",
    "task_threads",
]

DEFAULT_CHUNK_RUNS = 1000
"""Runs per chunk: about 5 s of one core for the PUMA (≈ 200 runs/s single-threaded), long
against Dask's per-task cost (milliseconds) and short enough to balance 2 workers."""
MIN_CHUNK_RUNS = 100
"""A chunk is not split below this to give every worker one."""


class DistributedFalsificationError(QverifyError, RuntimeError):
    """The chunks could not be run on the cluster (a lost worker, a task that raised)."""


# ---------------------------------------------------------------------- the split
def chunk_plan(
    runs: int, seed: int = 0, *, chunk_runs: int = DEFAULT_CHUNK_RUNS, workers: int = 1
) -> list[tuple[int, int]]:
    """``(runs, seed)`` of each chunk: ``runs`` split as evenly as possible into
    ``max(ceil(runs / chunk_runs), min(workers, runs // MIN_CHUNK_RUNS))`` chunks (at least
    one), seeded by the children of ``SeedSequence(seed)``; one chunk keeps ``seed``."""
    for name, value, low in (("runs", runs, 1), ("chunk_runs", chunk_runs, 1),
                             ("workers", workers, 1)):  # fmt: skip
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            raise ValueError(f"{name}: expected a whole number >= {low}, found {value!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed: expected a whole number >= 0, found {seed!r}")
    count = max(math.ceil(runs / chunk_runs), min(workers, runs // MIN_CHUNK_RUNS), 1)
    sizes = [runs // count + (1 if i < runs % count else 0) for i in range(count)]
    if count == 1:
        return [(runs, int(seed))]
    children = np.random.SeedSequence(int(seed)).spawn(count)
    seeds = [int(child.generate_state(1, dtype=np.uint64)[0]) for child in children]
    return list(zip(sizes, seeds, strict=True))


# ---------------------------------------------------------------------- the merge
def _entry_score(kind: str, entry: dict) -> float:
    """The score :func:`qverify.proofs.falsify._limit_score` ranks a run by, from its entry."""
    if kind == "position":
        return -float(entry["margin"])
    if kind == "singularity":
        return -float(entry["sigma_min"])
    return float(entry["ratio"])


def _offset_entry(entry: dict, offset: int) -> dict:
    moved = dict(entry)
    moved["run"] = {**entry["run"], "index": int(entry["run"]["index"]) + offset}
    return moved


def _merge_worst(groups: Sequence[tuple[dict[str, dict], int]]) -> dict[str, dict]:
    """Per kind, the worst entry over ``(worst_limits, offset)`` pairs in run order."""
    best: dict[str, tuple[float, dict]] = {}
    for limits, offset in groups:
        for kind in LIMIT_KINDS:
            entry = limits.get(kind)
            if entry is None:
                continue
            score = _entry_score(kind, entry)
            if kind not in best or score > best[kind][0]:  # strictly: the earlier run on a tie
                best[kind] = (score, _offset_entry(entry, offset))
    return {kind: best[kind][1] for kind in LIMIT_KINDS if kind in best}


def _add_counts(parts: Sequence[dict[str, int]]) -> dict[str, int]:
    total: dict[str, int] = {}
    for part in parts:
        for key, count in part.items():
            total[key] = total.get(key, 0) + int(count)
    return total


def _nanmax(values: Sequence[float]) -> float:
    finite = [float(v) for v in values if math.isfinite(v)]
    return max(finite) if finite else math.nan


def merge_results(
    parts: Sequence[FalsificationResult],
    *,
    requested: int,
    wall_s: float,
    notes: Sequence[str] = (),
) -> FalsificationResult:
    """One :class:`FalsificationResult` from the chunk results ``parts`` (in chunk order), as
    one call of ``requested`` runs taking ``wall_s`` seconds reports them (see the module
    docstring). ``notes`` come first; the chunks' notes follow, each text once."""
    if not parts:
        raise ValueError("parts: expected at least one chunk result, found none")
    steps = {(p.step_s, p.horizon_s) for p in parts}
    if len(steps) != 1:
        raise AssertionError(f"chunks ran on different grids (step, horizon): {sorted(steps)}")
    offsets = np.cumsum([0] + [p.runs for p in parts[:-1]]).tolist()
    counterexamples = [
        {**example, "index": int(example["index"]) + offset}
        for part, offset in zip(parts, offsets, strict=True)
        for example in part.counterexamples
    ]
    samples: dict[str, list] = {}
    for part in parts:
        for key, values in part.samples.items():
            samples.setdefault(key, []).extend(values)
    families = list(dict.fromkeys(f for p in parts for f in p.worst_limits_by_family))
    merged_notes = list(dict.fromkeys([*notes, *(n for p in parts for n in p.notes)]))
    return FalsificationResult(
        runs=sum(p.runs for p in parts),
        requested=requested,
        placed=_add_counts([p.placed for p in parts]),
        unplaced=sum(p.unplaced for p in parts),
        judged=sum(p.judged for p in parts),
        unjudged=_add_counts([p.unjudged for p in parts]),
        counterexamples=counterexamples,
        unconfirmed=sum(p.unconfirmed for p in parts),
        untested=sum(p.untested for p in parts),
        step_s=parts[0].step_s,
        horizon_s=parts[0].horizon_s,
        wall_s=wall_s,
        max_relative_rise=max(p.max_relative_rise for p in parts),
        max_decay_excess=_nanmax([p.max_decay_excess for p in parts]),
        unwound=sum(p.unwound for p in parts),
        notes=merged_notes,
        samples=samples,
        peak_torque_ratio=_nanmax([p.peak_torque_ratio for p in parts]),
        worst_limits=_merge_worst(
            [(p.worst_limits, o) for p, o in zip(parts, offsets, strict=True)]
        ),
        worst_limits_by_family={
            family: _merge_worst([
                (p.worst_limits_by_family.get(family, {}), o)
                for p, o in zip(parts, offsets, strict=True)
            ])
            for family in families
        },  # fmt: skip
    )


# ---------------------------------------------------------------------- the runs
@contextlib.contextmanager
def numba_threads(count: int) -> Iterator[None]:
    """numba's parallel kernels use ``count`` threads in the block (the calling thread's
    setting, as a Dask task sets it; at most numba's own count), and the previous count
    after it."""
    import numba

    from qverify.kernels import launch_worker_threads

    previous = launch_worker_threads()
    numba.set_num_threads(max(1, min(int(count), previous)))
    try:
        yield
    finally:
        numba.set_num_threads(previous)


def task_threads(client) -> int:
    """numba threads per task on ``client``'s cluster: on a ``LocalCluster`` (one thread per
    worker process, all on this machine) the cores shared out among its workers, so one
    worker still uses every core; on another cluster one, as each task is a worker thread."""
    from distributed import LocalCluster

    if isinstance(getattr(client, "cluster", None), LocalCluster):
        workers = max(1, len(client.scheduler_info()["workers"]))
        return max(1, (os.cpu_count() or 1) // workers)
    return 1


def _run_chunk(arguments: tuple, options: dict, runs: int, seed: int,
               threads: int = 1) -> FalsificationResult:
    """One chunk (a Dask task): :func:`~qverify.proofs.falsify.falsify` on ``threads``
    numba threads (:func:`task_threads`)."""
    with numba_threads(threads):
        return falsify_here(*arguments, **options, runs=runs, seed=seed, step_budget=math.inf)


def falsify_distributed(
    chain,
    controller: str,
    gains,
    task: str,
    trajectory,
    start_q,
    certificate: dict,
    envelope,
    *,
    runs: int = DEFAULT_RUNS,
    horizon_s: float,
    seed: int = 0,
    step_budget: float = STEP_BUDGET,
    client=None,
    chunk_runs: int = DEFAULT_CHUNK_RUNS,
    threads: int | None = None,
    **options: Any,
) -> FalsificationResult:
    """:func:`qverify.proofs.falsify.falsify` in chunks (:func:`chunk_plan`), on the Dask
    ``client``'s workers, or one after another in this process when ``client`` is None, and
    merged (:func:`merge_results`). ``options``: the other keywords of ``falsify``;
    ``threads``: numba threads per chunk on the cluster (default :func:`task_threads`).
    A chunk that cannot be run raises :class:`DistributedFalsificationError`."""
    started = time.perf_counter()
    _, _, total, note = budgeted_runs(gains, trajectory, horizon_s, runs, step_budget)
    workers = 1 if client is None else max(1, len(client.scheduler_info()["workers"]))
    plan = chunk_plan(total, seed, chunk_runs=chunk_runs, workers=workers)
    arguments = (chain, controller, gains, task, trajectory, start_q, certificate, envelope)
    chunk_options = {**options, "horizon_s": horizon_s}
    if client is None:
        parts = [_run_chunk(arguments, chunk_options, n, s) for n, s in plan]
    else:
        parts = _gather(client, arguments, chunk_options, plan, threads)
    return merge_results(
        parts, requested=runs, wall_s=time.perf_counter() - started,
        notes=[note] if note else [],
    )  # fmt: skip


def _gather(client, arguments, options, plan, threads=None) -> list[FalsificationResult]:
    """The chunk results in plan order; the inputs are sent to the cluster once. A lost
    worker or connection is :class:`DistributedFalsificationError` (missing evidence); a
    chunk that raised re-raises its own exception, as the in-process call would. The
    futures are awaited a second at a time, so Ctrl-C and SIGTERM are handled at once, and
    every future is cancelled whatever ends the wait."""
    from distributed import wait
    from distributed.scheduler import KilledWorker

    futures = []
    try:
        shared = client.scatter([arguments, options], broadcast=True, hash=False)
        threads = task_threads(client) if threads is None else threads
        futures = [
            client.submit(_run_chunk, shared[0], shared[1], n, s, threads, pure=False)
            for n, s in plan
        ]
        pending = list(futures)
        while pending:
            with contextlib.suppress(TimeoutError):
                pending = list(wait(pending, timeout=1.0, return_when="FIRST_COMPLETED").not_done)
    except OSError as exc:  # the connection: CommClosedError and other comm failures
        _cancel(futures)
        raise _lost(exc) from exc
    except BaseException:
        _cancel(futures)
        raise
    for future in futures:  # every one is done: a task's own error is its exception
        if future.status == "error":
            error = future.exception()
            if isinstance(error, KilledWorker):  # the worker died under it
                raise _lost(error) from error
            raise error
    return [future.result() for future in futures]


def _lost(error: BaseException) -> DistributedFalsificationError:
    return DistributedFalsificationError(
        f"a falsification chunk could not be run on the Dask cluster: "
        f"{type(error).__name__}: {error}"
    )


def _cancel(futures) -> None:
    for future in futures:
        with contextlib.suppress(Exception):
            future.cancel()


# -------------------------------------------------------------- the gate's entry
_ACTIVE: contextvars.ContextVar[tuple[Any, int] | None] = contextvars.ContextVar(
    "qverify_falsify_cluster", default=None
)


@contextlib.contextmanager
def on_cluster(client, chunk_runs: int = DEFAULT_CHUNK_RUNS) -> Iterator[None]:
    """In the block, :func:`falsify` (the gate's) spreads its runs over ``client``'s
    workers in chunks of at most ``chunk_runs``."""
    token = _ACTIVE.set((client, chunk_runs))
    try:
        yield
    finally:
        _ACTIVE.reset(token)


def falsify(*arguments, **options) -> FalsificationResult:
    """:func:`qverify.proofs.falsify.falsify`, with the same arguments; inside
    :func:`on_cluster`, :func:`falsify_distributed` on that cluster."""
    active = _ACTIVE.get()
    if active is None:
        return falsify_here(*arguments, **options)
    client, chunk_runs = active
    return falsify_distributed(*arguments, client=client, chunk_runs=chunk_runs, **options)
