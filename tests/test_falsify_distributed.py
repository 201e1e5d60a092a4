"""Falsification in chunks (qverify.proofs.falsify_distributed): one chunk is the single call,
K chunks merge as the chunks' own results add up (counted by hand here), a counterexample
planted in one chunk keeps its run through the merge, the compute budget is cut as one call
cuts it, and a LocalCluster of 2 workers returns what the same chunks return in-process."""

from __future__ import annotations

import dataclasses
import math
import os
import sys
from pathlib import Path

import numpy as np
import pytest
from qverify.proofs.falsify import choose_step, falsify
from qverify.proofs.falsify_distributed import (
    chunk_plan,
    falsify_distributed,
    merge_results,
    numba_threads,
    on_cluster,
    task_threads,
)
from qverify.proofs.falsify_distributed import falsify as gate_falsify
from qverify.proofs.status import Status

from qverify.gate import envelope_of

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_falsify import _proved  # noqa: E402


@pytest.fixture(scope="module")
def puma():
    return puma_problem()


def puma_problem():
    """``(arguments, options)`` of ``falsify`` for the PUMA RMRC example (proved here)."""
    config, certificate, gains = _proved("puma560_rmrc.yaml")
    req = config.requirements
    settle = req.settle_time_s or config.trajectory.end_time
    arguments = (config.chain, config.controller, gains, config.task, config.trajectory,
                 config.start_q, certificate, envelope_of(config))  # fmt: skip
    options = dict(
        horizon_s=max(settle, config.trajectory.end_time) + 1.0,
        tolerance_position_m=req.tolerance_position_m,
        tolerance_orientation_deg=req.tolerance_orientation_deg,
        min_singularity_margin=req.min_singularity_margin,
    )
    return arguments, options


def _fields(result) -> dict:
    fields = dataclasses.asdict(result)
    fields.pop("wall_s")
    return fields


def _assert_same(a, b) -> None:
    """Every field but the wall time equal (NaN equal to NaN, nested dicts and lists)."""
    np.testing.assert_equal(_fields(a), _fields(b))


def _chunks_in_process(puma, runs: int, seed: int, chunk_runs: int):
    arguments, options = puma
    plan = chunk_plan(runs, seed, chunk_runs=chunk_runs)
    return plan, [
        falsify(*arguments, **options, runs=n, seed=s, step_budget=math.inf) for n, s in plan
    ]


def test_the_plan_splits_evenly_with_independent_reproducible_seeds():
    plan = chunk_plan(1050, 7, chunk_runs=500)
    assert [n for n, _ in plan] == [350, 350, 350]
    assert plan == chunk_plan(1050, 7, chunk_runs=500)  # deterministic from the seed
    assert len({s for _, s in plan}) == 3 and 7 not in {s for _, s in plan}
    assert plan != chunk_plan(1050, 8, chunk_runs=500)
    # One chunk per worker while each keeps MIN_CHUNK_RUNS (100), else fewer.
    assert [n for n, _ in chunk_plan(1000, 0, workers=4)] == [250] * 4
    assert [n for n, _ in chunk_plan(150, 0, workers=4)] == [150]
    assert chunk_plan(150, 3) == [(150, 3)]  # one chunk keeps the user's seed
    for bad, field in ((dict(runs=0), "runs"), (dict(runs=10, chunk_runs=0), "chunk_runs"),
                       (dict(runs=10, workers=1.5), "workers"), (dict(runs=10, seed=-1), "seed")):
        with pytest.raises(ValueError, match=field):
            chunk_plan(**{"seed": 0, **bad})


def test_one_chunk_is_the_single_call(puma):
    arguments, options = puma
    single = falsify(*arguments, **options, runs=80, seed=5)
    spread = falsify_distributed(*arguments, **options, runs=80, seed=5, chunk_runs=1000)
    _assert_same(spread, single)
    assert spread.check().reason.split("runs/s")[1] == single.check().reason.split("runs/s")[1]


def test_chunks_merge_into_their_sums_with_offset_runs(puma):
    arguments, options = puma
    plan, parts = _chunks_in_process(puma, 300, 11, 100)
    assert len(parts) == 3
    merged = falsify_distributed(*arguments, **options, runs=300, seed=11, chunk_runs=100)
    _assert_same(merged, merge_results(parts, requested=300, wall_s=1.0))
    # The merge, counted by hand from the chunks.
    assert merged.runs == sum(p.runs for p in parts) == len(merged.samples["family"])
    assert merged.requested == 300
    for family in ("envelope", "certified_set", "near_2pi"):
        assert merged.placed[family] == sum(p.placed[family] for p in parts)
    assert merged.judged == sum(p.judged for p in parts)
    assert merged.unplaced == sum(p.unplaced for p in parts)
    assert sum(merged.unjudged.values()) == sum(sum(p.unjudged.values()) for p in parts)
    assert merged.max_relative_rise == max(p.max_relative_rise for p in parts)
    assert merged.peak_torque_ratio == max(p.peak_torque_ratio for p in parts)
    assert merged.samples["theta_rad"] == sum((p.samples["theta_rad"] for p in parts), [])
    # Independent seeds: the chunks draw different starts.
    assert parts[0].samples["theta_rad"][40:60] != parts[1].samples["theta_rad"][40:60]
    # The worst velocity over all runs, and the merged run index naming the chunk's run.
    starts = np.cumsum([0] + [p.runs for p in parts])
    ratios = [p.worst_limits["velocity"]["ratio"] for p in parts]
    worst = merged.worst_limits["velocity"]
    chunk = int(np.argmax(ratios))
    assert worst["ratio"] == max(ratios)
    own = parts[chunk].worst_limits["velocity"]["run"]
    assert worst["run"]["index"] == own["index"] + starts[chunk]
    assert worst["run"]["q0"] == own["q0"]
    envelope = [p.worst_limits_by_family["envelope"]["effort"]["ratio"] for p in parts]
    assert merged.worst_limits_by_family["envelope"]["effort"]["ratio"] == max(envelope)
    assert merged.check().status is Status.PASS
    assert f"{merged.runs} full-arm runs" in merged.check().reason


def test_a_counterexample_planted_in_one_chunk_survives_the_merge(puma):
    """The middle chunk runs against a certificate claiming 3x the certified decay rate:
    the merge fails, with that chunk's counterexamples at its offset in the merged runs."""
    arguments, options = puma
    certificate = arguments[6]
    bogus = dict(certificate, certified_decay_rate=3.0 * certificate["certified_decay_rate"])
    planted = arguments[:6] + (bogus,) + arguments[7:]
    parts = [
        falsify(*arguments, **options, runs=60, seed=1),
        falsify(*planted, **options, runs=60, seed=2),
        falsify(*arguments, **options, runs=60, seed=3),
    ]
    assert not parts[0].counterexamples and not parts[2].counterexamples
    assert parts[1].counterexamples
    merged = merge_results(parts, requested=180, wall_s=2.0)
    check = merged.check()
    assert check.status is Status.FAIL
    assert "certified V(0) e^(-γt)" in check.reason
    assert len(merged.counterexamples) == len(parts[1].counterexamples)
    for example, own in zip(merged.counterexamples, parts[1].counterexamples, strict=True):
        index = example["index"]
        assert index == own["index"] + parts[0].runs
        assert example["q0"] == own["q0"]
        assert merged.samples["outcome"][index] == "counterexample"
        assert merged.samples["theta_rad"][index] == parts[1].samples["theta_rad"][own["index"]]
    assert merged.runs_per_s == merged.runs / 2.0


def test_the_budget_is_cut_once_as_one_call_cuts_it(puma):
    arguments, options = puma
    step = choose_step(arguments[2], arguments[4], options["horizon_s"])
    budget = 150.5 * math.ceil(options["horizon_s"] / step - 1e-9)  # 150 runs' steps
    single = falsify(*arguments, **options, runs=300, step_budget=budget)
    spread = falsify_distributed(*arguments, **options, runs=300, step_budget=budget,
                                 chunk_runs=100)  # fmt: skip
    assert single.notes[0].startswith("300 runs requested; 150 fit the compute budget")
    assert spread.notes[0] == single.notes[0]
    assert spread.notes.count(single.notes[0]) == 1
    assert spread.requested == single.requested == 300
    assert sum(spread.placed.values()) == sum(single.placed.values()) == 150


def test_one_numba_thread_in_the_block_and_back_after():
    import numba

    from qverify.kernels import launch_worker_threads

    before = launch_worker_threads()
    with numba_threads(1):
        assert numba.get_num_threads() == 1
    assert numba.get_num_threads() == before


def test_threads_per_task_share_a_local_machine_and_are_one_elsewhere():
    """A client without a LocalCluster of its own (a remote scheduler) runs one numba thread
    per task; numba_threads never asks for more threads than numba has."""
    import numba

    from qverify.kernels import launch_worker_threads

    class RemoteClient:
        cluster = None

    assert task_threads(RemoteClient()) == 1
    before = launch_worker_threads()
    with numba_threads(before + 5):
        assert numba.get_num_threads() == before
    with numba_threads(0):
        assert numba.get_num_threads() == 1
    assert numba.get_num_threads() == before


def test_a_local_cluster_of_two_returns_the_in_process_chunks(puma):
    """300 runs in 3 chunks on 2 single-threaded workers: the gate's entry point, inside
    on_cluster, returns field by field what the same chunks return run here."""
    from qverify.sweep import dask_client

    arguments, options = puma
    _, parts = _chunks_in_process(puma, 300, 4, 100)
    with dask_client(None, 2, 5.0) as client:
        assert len(client.scheduler_info()["workers"]) == 2
        # The machine's cores shared out between the two local workers.
        assert task_threads(client) == max(1, (os.cpu_count() or 1) // 2)
        with on_cluster(client, chunk_runs=100):
            spread = gate_falsify(*arguments, **options, runs=300, seed=4)
    _assert_same(spread, merge_results(parts, requested=300, wall_s=1.0))
    assert spread.wall_s > 0 and spread.check().status is Status.PASS


def test_a_chunk_that_raises_re_raises_its_own_error_not_missing_evidence(monkeypatch):
    """A bug in a chunk is the bug (exit 4 in the CLI, as in-process), not "the cluster could
    not run it"; every future is cancelled."""
    import qverify.proofs.falsify_distributed as module
    from distributed import Client, LocalCluster

    planted = {"error": ValueError("planted bug in a chunk")}

    def broken(*_):
        raise planted["error"]

    monkeypatch.setattr(module, "_run_chunk", broken)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        with pytest.raises(ValueError, match="planted bug"):
            module._gather(client, (), {}, [(10, 1), (10, 2)], threads=1)
        # An OSError of the chunk's own code is its error too, not a lost connection.
        planted["error"] = FileNotFoundError("planted: a chunk's own file")
        with pytest.raises(FileNotFoundError, match="planted"):
            module._gather(client, (), {}, [(10, 3)], threads=1)


def test_ctrl_c_to_the_process_group_during_a_dask_falsification(tmp_path):
    """A terminal's Ctrl-C reaches the command and its LocalCluster's workers alike: the
    command exits 130 with nothing written, the workers print no traceback of their own, and
    none outlives the command."""
    import signal
    import subprocess
    import time

    def terminal_foreground_job():
        signal.signal(signal.SIGINT, signal.SIG_DFL)  # xdist workers ignore it
        os.setpgrp()

    junit = tmp_path / "j.xml"
    example = Path(__file__).resolve().parent.parent / "examples" / "puma560_rmrc.yaml"
    process = subprocess.Popen(
        [sys.executable, "-m", "qverify.cli", "check", str(example), "--no-sim", "--falsify",
         "8000", "--workers", "2", "--junit", str(junit)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=terminal_foreground_job,
    )
    seen = []
    for line in process.stderr:
        seen.append(line)
        if "falsification:" in line:
            time.sleep(2.0)  # the chunks are running on the workers
            os.killpg(process.pid, signal.SIGINT)
            break
    _, err = process.communicate(timeout=90)
    err = "".join(seen) + err
    assert process.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert "no output of this run was written" in err
    assert not junit.exists()
    import psutil  # a dependency of distributed

    def alive_in_group():  # dead children reparented to init may wait to be reaped
        return [p for p in psutil.process_iter(["status"]) if _group(p) == process.pid
                and p.info["status"] != psutil.STATUS_ZOMBIE]

    deadline = time.monotonic() + 2.0
    while alive_in_group() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert alive_in_group() == [], "a worker process outlived the command"


def _group(process) -> int | None:
    try:
        return os.getpgid(process.pid)
    except (ProcessLookupError, PermissionError):
        return None


def test_check_with_workers_spreads_the_falsification_and_reports_every_run(tmp_path):
    """`qverify check --falsify N --workers 2`: exit 0 on the passing example, the JSON's
    falsification made the N runs (merged from the chunks) and passes; `--workers` with a
    scheduler too is exit 2, naming both."""
    import json
    import subprocess

    example = Path(__file__).resolve().parent.parent / "examples" / "puma560_rmrc.yaml"
    command = [sys.executable, "-m", "qverify.cli", "check", str(example), "--no-sim", "--json"]
    spread = subprocess.run([*command, "--falsify", "1500", "--workers", "2"],
                            capture_output=True, text=True, timeout=300)
    assert spread.returncode == 0, spread.stderr
    check = next(c for c in json.loads(spread.stdout)["checks"] if c["id"] == "falsification")
    assert check["status"] == "pass" and check["runs"] == check["requested"] == 1500
    assert "chunks on 2 Dask worker(s)" in spread.stderr
    both = subprocess.run([*command, "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"],
                          capture_output=True, text=True, timeout=120)
    assert both.returncode == 2, both.stderr
    assert "--workers" in both.stderr and "--scheduler" in both.stderr


def test_interrupted_cluster_kills_every_worker_before_any_nanny(monkeypatch):
    """Killed nanny by nanny, a worker still running logged "failed during get data" with a
    traceback about its killed peer (CI, Ctrl-C to the process group). Every worker of every
    nanny now dies in one sweep first, then the nannies."""
    import multiprocessing
    import types

    import psutil

    from qverify import sweep

    killed = []

    class Nanny:
        def __init__(self, pid):
            self.pid = pid

        def kill(self):
            killed.append(("nanny", self.pid))

        def join(self, timeout):
            killed.append(("joined", self.pid))

    def process(pid):
        if pid == 1:  # a nanny that exited on the same Ctrl-C: its lookup fails
            raise psutil.NoSuchProcess(pid)
        workers = [types.SimpleNamespace(kill=lambda w=w: killed.append(("worker", w)))
                   for w in (pid * 10, pid * 10 + 1)]
        return types.SimpleNamespace(children=lambda recursive: workers)

    nannies = [Nanny(1), Nanny(2), Nanny(3)]
    monkeypatch.setattr(multiprocessing, "active_children", lambda: nannies)
    monkeypatch.setattr(psutil, "Process", process)
    sweep._kill_local_workers()
    kinds = [kind for kind, _ in killed]
    assert kinds == ["worker"] * 4 + ["nanny"] * 3 + ["joined"] * 3, killed
    # The gone nanny does not stop the others' workers from being found and killed.
    assert {pid for kind, pid in killed if kind == "worker"} == {20, 21, 30, 31}
