"""Proved Jacobian bounds (51) on every bundled arm: proved, sampled, ratio, and the time of the
first call and of a cached call.

Run:  .venv/bin/python benchmarks/bench_jacobian_bounds.py [--samples 20000]

"proved" is ``certify_jacobian_bounds`` (branch and bound / axis partition, within the joint
limits); "sampled" is ``sampled_jacobian_norms`` (uniform samples plus local maximisation), a
lower estimate; "ratio" is proved / sampled (the target is <= 1.02). Each arm's first call
starts from an empty cache and searches (``stored_partitions=False``); the cached call is a
second ``certify_jacobian_bounds`` on a freshly
loaded copy of the arm (the cache is keyed by geometry and limits, not by object). The table
ends with the arms whose cache entries coincide (bit-identical geometry and limits), then the
interval confirmation of every norm (boxes confirmed by the a-priori round-off bound / vertex by
vertex / in all, and its time). The Lipschitz constant of J is tabled by
``benchmarks/bench_lipschitz.py``, with the sampler :func:`_sampled_derivative_norm` defined
here (random configurations, power iteration over ``v``, local moves: a lower estimate).

The first table is the re-verification of a stored partition against a fresh search, side by
side, per bundled arm (the tool point, and the payload's centre of mass with model_error's
budget of 4·10⁶ evaluations, the second bound a ``qverify check`` pays for): "fresh" is a
``certify_jacobian_bounds`` with no stored file (it searches and stores the partition),
"re-verified" the next call in the same process with the in-process cache bypassed (it replays
the partition and recomputes every bound and the interval confirmation); the best of
``--repeats`` of each. The benchmark uses a temporary ``QVERIFY_CACHE_DIR`` of its own.

``--vertex-ab`` prints only the compiled vertex kernel against its numpy reference
(``qverify.kernels.vertex_bounds`` vs ``_vertex_norms_squared(compiled=False)``): the same
searches and re-verifications, alternately with each, the best of ``--repeats``, and the bounds
of both (they must agree).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from qverify.proofs.jacobian_bounds import (
    certify_jacobian_bounds,
    chain_geometry_key,
    clear_jacobian_bounds_cache,
    partition_cache_path,
    sampled_jacobian_norms,
)

from qverify.arms import BUNDLED_ARMS, load_arm

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "urdf"
ARMS = [(name, None, name) for name in BUNDLED_ARMS] + [
    (str(EXAMPLES / "rrpr_arm.urdf"), "tool_flange", "examples/urdf/rrpr_arm.urdf"),
    (str(EXAMPLES / "rrr_position_arm.urdf"), "tool", "examples/urdf/rrr_position_arm.urdf"),
]


def _ratio(proved: float, sampled: float) -> str:
    if sampled > 0:
        return f"{proved / sampled:.4f}"
    return "— (both 0)" if proved == 0 else "inf"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--samples", type=int, default=20000)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--vertex-ab", action="store_true",
                        help="only the compiled vertex kernel against its numpy reference")
    args = parser.parse_args()
    os.environ["QVERIFY_CACHE_DIR"] = tempfile.mkdtemp(prefix="qverify-bench-")
    if args.vertex_ab:
        _vertex_kernel_table(args.repeats)
        return
    print(
        f"# Proved Jacobian bounds, {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores, {args.samples} samples + local maximisation\n"
    )
    _reverification_table(args.repeats)
    print(
        "| arm | norm | proved | sampled | ratio | method | joints searched | boxes "
        "| first call (s) | cached call (s) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    worst = 0.0
    keys: dict[str, list[str]] = {}
    for path, end_effector, label in ARMS:
        chain = load_arm(path, end_effector) if end_effector else load_arm(path)
        keys.setdefault(chain_geometry_key(chain), []).append(label)
        clear_jacobian_bounds_cache()
        started = time.perf_counter()
        certificate = certify_jacobian_bounds(chain, stored_partitions=False)  # a search
        first = time.perf_counter() - started
        copy = load_arm(path, end_effector) if end_effector else load_arm(path)
        started = time.perf_counter()
        cached = certify_jacobian_bounds(copy, stored_partitions=False)
        again = time.perf_counter() - started
        assert cached is certificate
        sampled = sampled_jacobian_norms(chain, args.samples)
        for norm, proved, estimate in (
            ("‖J_p‖", certificate.kJp, sampled[0]),
            ("‖J_o‖", certificate.kJo, sampled[1]),
        ):
            assert estimate <= proved.bound, (label, norm, estimate, proved.bound)
            if estimate > 0:
                worst = max(worst, proved.bound / estimate)
            searched = len(proved.variables)
            print(
                f"| {label} | {norm} | {proved.bound:.5f} | {estimate:.5f} "
                f"| {_ratio(proved.bound, estimate)} | {proved.method} | {searched} "
                f"| {proved.boxes} | {first:.2f} | {again:.1e} |"
            )
    print(f"\nworst proved/sampled ratio: {worst:.4f} (target <= 1.02)")
    shared = [" = ".join(labels) for labels in keys.values() if len(labels) > 1]
    print(f"arms sharing one cache entry: {'; '.join(shared) or 'none'}")
    _interval_table()


def _payload_chain(chain):
    body = chain.joints[-1].inertia
    if body is None or body.mass <= 0.0:
        return None
    return replace(chain, tool_position=body.com, tool_quaternion=np.array([1.0, 0.0, 0.0, 0.0]),
                   named_poses=dict(chain.named_poses))


def _bound_points():
    """``(arm, point, chain, options, partition file)`` of the two bounds a check proves per
    bundled arm: the tool point, and the payload's centre of mass with model_error's budget."""
    for name in BUNDLED_ARMS:
        arm = load_arm(name)
        for point, chain, budget in (("tool", arm, None), ("payload COM", _payload_chain(arm),
                                                              4_000_000)):
            if chain is None:
                continue
            options = {} if budget is None else {"max_evaluations": budget}
            yield name, point, chain, options, partition_cache_path(chain, **options)


def _reverification_table(repeats: int) -> None:
    print("| arm | point | kJp | kJo | leaves | fresh search (s) | re-verified (s) | speed-up |")
    print("|---|---|---|---|---|---|---|---|")
    totals = [0.0, 0.0]
    for name, point, chain, options, path in _bound_points():
        fresh_s, again_s = math.inf, math.inf
        for _ in range(max(repeats, 1)):
            if path is not None:
                path.unlink(missing_ok=True)
            started = time.perf_counter()
            fresh = certify_jacobian_bounds(chain, use_cache=False, **options)
            fresh_s = min(fresh_s, time.perf_counter() - started)
            started = time.perf_counter()
            again = certify_jacobian_bounds(chain, use_cache=False, **options)
            again_s = min(again_s, time.perf_counter() - started)
            for searched, replayed in ((fresh.kJp, again.kJp), (fresh.kJo, again.kJo)):
                assert searched.source == "search" or searched.method in ("zero", "exact")
                assert replayed.source == "stored_partition" or replayed.method in (
                    "zero", "exact"), (name, point, replayed.source)
                assert math.isclose(replayed.bound, searched.bound, rel_tol=1e-12), name
        totals[0] += fresh_s
        totals[1] += again_s
        leaves = again.kJp.boxes if again.kJp.source == "stored_partition" else 0
        print(
            f"| {name} | {point} | {again.kJp.bound:.6f} | {again.kJo.bound:.6f} | {leaves} "
            f"| {fresh_s:.3f} | {again_s:.3f} | {fresh_s / again_s:.1f}× |"
        )
    print(f"| all | | | | | {totals[0]:.2f} | {totals[1]:.2f} | {totals[0] / totals[1]:.1f}× |\n")


def _vertex_kernel_table(repeats: int) -> None:
    import functools

    from qverify.proofs import jacobian_bounds as jb

    compiled = jb._vertex_norms_squared
    variants = {"numpy": functools.partial(compiled, compiled=False), "compiled": compiled}
    print(f"load average {os.getloadavg()[0]:.2f}; best of {repeats}, variants alternating\n")
    print("| arm | point | call | numpy (s) | compiled (s) | speed-up | kJp numpy = compiled |")
    print("|---|---|---|---:|---:|---:|---|")
    totals = {"numpy": 0.0, "compiled": 0.0}
    for name, point, chain, options, path in _bound_points():
        times = {(v, c): math.inf for v in variants for c in ("search", "re-verify")}
        bounds = {}
        for _ in range(max(repeats, 1)):
            for label, function in variants.items():
                jb._vertex_norms_squared = function
                try:
                    if path is not None:
                        path.unlink(missing_ok=True)
                    for call in ("search", "re-verify"):
                        started = time.perf_counter()
                        result = certify_jacobian_bounds(chain, use_cache=False, **options)
                        elapsed = time.perf_counter() - started
                        times[label, call] = min(times[label, call], elapsed)
                        bounds[label, call] = result.kJp.bound
                finally:
                    jb._vertex_norms_squared = compiled
        for call in ("search", "re-verify"):
            old, new = times["numpy", call], times["compiled", call]
            totals["numpy"] += old
            totals["compiled"] += new
            same = bounds["numpy", call] == bounds["compiled", call]
            print(f"| {name} | {point} | {call} | {old:.3f} | {new:.3f} | {old / new:.1f}× "
                  f"| {same} ({bounds['compiled', call]:.9f}) |")
    print(f"| all | | | {totals['numpy']:.2f} | {totals['compiled']:.2f} "
          f"| {totals['numpy'] / totals['compiled']:.1f}× | |\n")


def _interval_table() -> None:
    print("\n| arm | norm | confirmed | a-priori / vertex-wise / boxes | error bound | time (s) |")
    print("|---|---|---|---|---|---|")
    for path, end_effector, label in ARMS:
        chain = load_arm(path, end_effector) if end_effector else load_arm(path)
        certificate = certify_jacobian_bounds(chain, use_cache=False, stored_partitions=False)
        for norm, proved in (("‖J_p‖", certificate.kJp), ("‖J_o‖", certificate.kJo)):
            print(
                f"| {label} | {norm} | {proved.interval_confirmed} | {proved.interval_covered} / "
                f"{proved.interval_leaves} / {proved.interval_leaves_total} "
                f"| {proved.float_error_bound:.1e} | {proved.interval_seconds:.3f} |"
            )


def _sampled_derivative_norm(chain, rows: slice, samples: int, seed: int = 0) -> float:
    import numpy as np

    rng = np.random.default_rng(seed)
    n = chain.dof
    lower = np.where(chain.revolute_mask, -np.pi, chain.lower_limits)
    upper = np.where(chain.revolute_mask, np.pi, chain.upper_limits)

    def norms(q: np.ndarray, iterations: int = 30) -> np.ndarray:
        tensor = chain.jacobian_derivative(np.repeat(q, n, 0), np.tile(np.eye(n), (len(q), 1)))
        tensor = tensor[:, rows, :].reshape(len(q), n, -1, n)
        v = rng.normal(size=(len(q), n))
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        for _ in range(iterations):
            u, _, vt = np.linalg.svd(np.einsum("bk,bkrj->brj", v, tensor))
            step = np.einsum("bkrj,br,bj->bk", tensor, u[:, :, 0], vt[:, 0, :])
            size = np.linalg.norm(step, axis=1, keepdims=True)
            v = np.where(size > 0, step / np.where(size > 0, size, 1.0), v)
        return np.linalg.norm(np.einsum("bk,bkrj->brj", v, tensor), 2, axis=(1, 2))

    q = rng.uniform(lower, upper, size=(samples, n))
    values = norms(q)
    top = np.argsort(values)[-32:]
    q, values = q[top], values[top]
    for scale in (0.2, 0.05, 0.01, 0.002):
        for _ in range(15):
            trial = q + rng.normal(size=q.shape) * scale
            trial_values = norms(trial)
            better = trial_values > values
            q[better], values[better] = trial[better], trial_values[better]
    return float(values.max())


if __name__ == "__main__":
    main()
