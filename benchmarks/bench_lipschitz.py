"""The proved Lipschitz constant of J per bundled arm and task: the lever bound, the vertex
bound of ``proofs/lipschitz.py`` with the unfolding norms only (previous round, ``min`` with
the lever bound; what the gate uses, ``full_rank.jacobian_lipschitz``) and with the sphere
covers (new, off in the gate: ``sphere_cover=True``), each timed uncached; the best proved of
them, the sampled supremum of
``sup_{|v|=1} ||dJ(q)[v]||_2`` over the whole circle (a
lower estimate of the best possible L), new / sampled, and the seconds of the first (uncached)
vertex bound.

Run:  .venv/bin/python benchmarks/bench_lipschitz.py [--samples 2000]
"""

from __future__ import annotations

import argparse
import time

from bench_jacobian_bounds import _sampled_derivative_norm
from qverify.proofs.full_rank import jacobian_lipschitz, lever_lipschitz
from qverify.proofs.lipschitz import clear_lipschitz_cache, vertex_lipschitz_bound

from qverify.arms import BUNDLED_ARMS, load_arm
from qverify.kinematics import task_rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--samples", type=int, default=2000)
    args = parser.parse_args()
    vertex_lipschitz_bound(load_arm("spherical_wrist"))  # imports and LAPACK warm-up
    print("| arm | rows | lever | vertex, unfoldings (previous) | s | vertex + sphere cover (new) "
          "| s | proved (min) | sampled | previous / sampled | new / sampled |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name in BUNDLED_ARMS:
        chain = load_arm(name)
        for task in ("pose", "position", "orientation"):
            rows = task_rows(task)
            clear_lipschitz_cache()
            started = time.perf_counter()
            previous = min(vertex_lipschitz_bound(chain, rows, sphere_cover=False),
                           lever_lipschitz(chain, rows))
            spent_previous = time.perf_counter() - started
            started = time.perf_counter()
            vertex = vertex_lipschitz_bound(chain, rows, sphere_cover=True)
            spent = time.perf_counter() - started
            lever, proved = lever_lipschitz(chain, rows), jacobian_lipschitz(chain, rows)
            sampled = _sampled_derivative_norm(chain, rows, args.samples)
            proved = min(proved, vertex)
            assert sampled <= proved <= previous, (name, task, sampled, proved, previous)

            def ratio(value: float, sampled: float = sampled) -> str:
                return f"{value / sampled:.3f}" if sampled > 0 else "—"

            print(f"| {name} | {task} | {lever:.3f} | {previous:.3f} | {spent_previous:.2f} "
                  f"| {vertex:.3f} | {spent:.2f} | {proved:.3f} | {sampled:.3f} "
                  f"| {ratio(previous)} | {ratio(proved)} |")


if __name__ == "__main__":
    main()
