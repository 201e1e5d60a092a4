"""The proved Lipschitz constant of J per bundled arm and task: the lever bound, the vertex
bound of ``proofs/lipschitz.py`` in the gate's default path (``sphere_cover=False``: the
polygon grid with the unfolding and quartic bounds; ``min`` with the lever bound is
``full_rank.jacobian_lipschitz``) and with the opt-in sphere covers (``sphere_cover=True``),
each timed uncached (wall and CPU seconds of this process); the best proved of them, the
sampled supremum of ``sup_{|v|=1} ||dJ(q)[v]||_2`` over the whole circle (a lower estimate of
the best possible L), and the ratios to it (target: at most 1.3).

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


def _timed(chain, rows: slice, sphere_cover: bool) -> tuple[float, float, float]:
    wall, cpu = time.perf_counter(), time.process_time()
    value = vertex_lipschitz_bound(chain, rows, sphere_cover=sphere_cover)
    return value, time.perf_counter() - wall, time.process_time() - cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--samples", type=int, default=2000)
    args = parser.parse_args()
    vertex_lipschitz_bound(load_arm("spherical_wrist"))  # imports and LAPACK warm-up
    print("| arm | rows | lever | vertex, gate default | s (CPU s) | vertex + sphere cover "
          "| s (CPU s) | proved (min) | sampled | default / sampled | proved / sampled |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name in BUNDLED_ARMS:
        chain = load_arm(name)
        for task in ("pose", "position", "orientation"):
            rows = task_rows(task)
            clear_lipschitz_cache()
            default, wall, cpu = _timed(chain, rows, False)
            cover, cover_wall, cover_cpu = _timed(chain, rows, True)
            lever, gate = lever_lipschitz(chain, rows), jacobian_lipschitz(chain, rows)
            assert gate == min(default, lever), (name, task)
            sampled = _sampled_derivative_norm(chain, rows, args.samples)
            proved = min(gate, cover)
            assert sampled <= proved <= gate, (name, task, sampled, proved, gate)

            def ratio(value: float, sampled: float = sampled) -> str:
                return f"{value / sampled:.3f}" if sampled > 0 else "—"

            print(f"| {name} | {task} | {lever:.3f} | {default:.3f} | {wall:.2f} ({cpu:.2f}) "
                  f"| {cover:.3f} | {cover_wall:.2f} ({cover_cpu:.2f}) | {proved:.3f} "
                  f"| {sampled:.3f} | {ratio(gate)} | {ratio(proved)} |")


if __name__ == "__main__":
    main()
