"""Review of the round's Dask merge: ties go to the earlier run (as one call ranks them), and
every index of the merged result points at the merged samples of that run."""

from __future__ import annotations

from qverify.proofs.falsify import FalsificationResult
from qverify.proofs.falsify_distributed import merge_results


def _part(runs: int, velocity_ratio: float, worst_run: int, tag: str) -> FalsificationResult:
    entry = {"ratio": velocity_ratio, "joint": "j1", "run": {"family": "envelope",
                                                            "index": worst_run, "q0": [tag]}}
    return FalsificationResult(
        runs=runs, requested=runs, placed={"envelope": runs, "certified_set": 0, "near_2pi": 0},
        unplaced=0, judged=runs, unjudged={}, counterexamples=[], unconfirmed=0, step_s=0.01,
        horizon_s=1.0, wall_s=1.0, max_relative_rise=0.0, max_decay_excess=float("nan"),
        unwound=0, samples={"family": ["envelope"] * runs, "outcome": [tag] * runs},
        worst_limits={"velocity": entry},
        worst_limits_by_family={"envelope": {"velocity": entry}},
    )  # fmt: skip


def test_a_tie_names_the_earlier_run_and_indices_point_into_the_merged_samples():
    parts = [_part(5, 0.5, 2, "a"), _part(7, 0.8, 3, "b"), _part(4, 0.8, 1, "c")]
    merged = merge_results(parts, requested=16, wall_s=2.0)
    worst = merged.worst_limits["velocity"]
    assert worst["run"]["q0"] == ["b"]  # the tie between chunks 1 and 2: the earlier run
    assert worst["run"]["index"] == 5 + 3
    assert merged.samples["outcome"][worst["run"]["index"]] == "b"
    assert merged.worst_limits_by_family["envelope"]["velocity"] == worst
    assert merged.placed == {"envelope": 16, "certified_set": 0, "near_2pi": 0}
    assert merged.runs_per_s == 8.0
    # The chunks' own entries are left as they were (the merge copies what it moves).
    assert parts[1].worst_limits["velocity"]["run"]["index"] == 3
