"""Audit of the gain conditions on random gain sets: how many come back pass / fail /
inconclusive, by which certificate, and how often the SDP cross-check disagrees.

The sets are seeded and deliberately hostile: matrix eigenvalues 10^-4 … 10^4 with condition
numbers up to 10^8 (random orientation), kv in 10^-4 … 10^4, arm bounds kJp, kJo in
10^-3 … 10^3 and ||w_d||_M in 10^-3 … 10. Every set is valid (positive definite gains), so
every condition has a positive bound and the target is 0 inconclusive.

Run:  .venv/bin/python benchmarks/bench_gain_audit.py [--sets 200] [--seed 2008]
"""

from __future__ import annotations

import argparse
import time
from collections import Counter

import numpy as np
from qverify.proofs.gain_conditions import (
    check_condition_59,
    check_condition_63,
    check_condition_64,
    check_full_matrix_rmrc,
)
from qverify.proofs.sdp import reset_solve_time, solve_time

from qverify.gains import RacGains, RmrcGains

CONDITIONS = ("condition_59", "full_matrix_N", "condition_63", "condition_64")


def random_spd(rng: np.random.Generator, size: int) -> np.ndarray:
    """A symmetric positive-definite matrix with eigenvalues in 10^-4 … 10^4 and a condition
    number 10^c, c uniform in [0, 8] (its extreme eigenvalues are exactly the range's ends)."""
    spread = rng.uniform(0.0, 8.0)
    low = rng.uniform(-4.0, 4.0 - spread)
    exponents = low + spread * np.concatenate([[0.0, 1.0], rng.uniform(0, 1, size - 2)])
    basis, _ = np.linalg.qr(rng.normal(size=(size, size)))
    matrix = basis @ np.diag(10.0**exponents) @ basis.T
    return 0.5 * (matrix + matrix.T)


def random_gain_set(rng: np.random.Generator, dof: int = 6) -> dict:
    """One audit case: RMRC and RAC gains, arm bounds and a peak angular speed."""
    return {
        "rmrc": RmrcGains(random_spd(rng, 3), random_spd(rng, 3), random_spd(rng, dof)),
        "rac": RacGains(
            random_spd(rng, 3), random_spd(rng, 3), random_spd(rng, 3), 10 ** rng.uniform(-4, 4)
        ),
        "kjp": 10 ** rng.uniform(-3, 3),
        "kjo": 10 ** rng.uniform(-3, 3),
        "w_d_max": 10 ** rng.uniform(-3, 1),
    }


def check_gain_set(case: dict) -> dict:
    """The four conditions of one case, by check id."""
    results = (
        check_condition_59(case["rmrc"], case["kjp"], case["kjo"]),
        check_full_matrix_rmrc(case["rmrc"], case["kjp"], case["kjo"]),
        check_condition_63(case["rac"]),
        check_condition_64(case["rac"], case["w_d_max"]),
    )
    return {result.check.id: result for result in results}


def audit(sets: int, seed: int) -> dict:
    """Counts per condition of status, certificate kind and SDP cross-check summary."""
    rng = np.random.default_rng(seed)
    counts = {
        name: {"status": Counter(), "kind": Counter(), "sdp": Counter()} for name in CONDITIONS
    }
    undecided = []
    for index in range(sets):
        for name, result in check_gain_set(random_gain_set(rng)).items():
            details = result.check.details
            counts[name]["status"][result.check.status.value] += 1
            counts[name]["kind"][str(details.get("certificate_kind"))] += 1
            counts[name]["sdp"][str(details.get("sdp_cross_check"))] += 1
            if result.check.status.value != "pass":
                undecided.append((index, name, result.check.status.value, result.check.reason))
    return {"counts": counts, "undecided": undecided}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sets", type=int, default=200)
    parser.add_argument("--seed", type=int, default=2008)
    args = parser.parse_args()
    reset_solve_time()
    started = time.perf_counter()
    report = audit(args.sets, args.seed)
    elapsed = time.perf_counter() - started
    print(f"# Gain-condition audit: {args.sets} random sets, seed {args.seed}\n")
    print("| condition | pass | fail | inconclusive | exact_rational | sdp only | "
          "SDP agrees | SDP disagrees | SDP rejected | SDP undecided | SDP not exact |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, c in report["counts"].items():
        print(
            f"| {name} | {c['status']['pass']} | {c['status']['fail']} | "
            f"{c['status']['inconclusive']} | {c['kind']['exact_rational']} | {c['kind']['sdp']} | "
            f"{c['sdp']['agrees']} | {c['sdp']['disagrees']} | {c['sdp']['rejected']} | "
            f"{c['sdp']['undecided']} | {c['sdp']['not_exact']} |"
        )
    print(f"\ntotal {elapsed:.1f} s, of which SDP solves {solve_time():.1f} s "
          f"({1000 * elapsed / (args.sets * len(CONDITIONS)):.0f} ms per condition)")
    for index, name, status, reason in report["undecided"]:
        print(f"set {index} {name}: {status}: {reason}")


if __name__ == "__main__":
    main()
