"""The model-error margin (``qverify.proofs.model_error``) on every bundled arm: the margin, the
proved ultimate bound for a small mismatch against the perturbed equilibrium, and the time of
the first call (empty Jacobian-bound cache) and of a second, cached one.

Run:  .venv/bin/python benchmarks/bench_model_error.py [--scale 1.05]

Gains: RMRC ``Kp = Ko = 8, Kv = 40``; RAC ``Kpp = diag(100, 100, 120), Kvp = 20, Kpo = 100,
kv = 20``. Trajectory: 5 cm and 0.3 rad from a named pose in 1.5 s, no initial error. The
spherical wrist runs the orientation task (its tool point is the wrist centre). "steady" is
the equilibrium of the perturbed loop at the final pose (an estimate, 6-joint arms only), the
figure a Drake run settles to; "bound / steady" is how conservative the proof is (position;
angle). ``--scale 0.5`` and ``--scale 1.5`` are the tightness figures of issue 17.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
from qverify.proofs.jacobian_bounds import clear_jacobian_bounds_cache
from qverify.proofs.model_error import prove_model_error_margin

from qverify.arms import load_arm
from qverify.gains import RacGains, RmrcGains
from qverify.inverse_kinematics import track_trajectory
from qverify.kinematics import task_rows
from qverify.quaternion import quaternion_from_axis_angle, quaternion_product
from qverify.trajectory import Trajectory, Waypoint

ARMS = [("puma560", "qn", "pose"), ("ur5e", "ready", "pose"), ("panda", "ready", "pose"),
        ("spherical_wrist", "tilted", "orientation")]


def _trajectory(chain, q0, task):
    p, xi = chain.forward_kinematics(q0)
    turn = quaternion_product(quaternion_from_axis_angle([0.0, 0.0, 1.0], 0.3), xi)
    offset = np.array([0.0, 0.05, -0.05]) if task == "pose" else np.zeros(3)
    return Trajectory(p, xi, [Waypoint(p + offset, turn, 1.5)])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--scale", type=float, default=1.05)
    args = parser.parse_args()
    print(f"# Model-error margin, {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} cores, payload_scale {args.scale:g}\n")
    print("| arm | law | margin (factor range) | proved | ultimate |p~| | ultimate angle | "
          "steady |p~| (estimate) | bound / steady | angle bound / steady | status | first (s) | "
          "cached (s) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name, pose, task in ARMS:
        chain = load_arm(name)
        q0 = chain.named_pose(pose)
        trajectory = _trajectory(chain, q0, task)
        times_ik = np.linspace(trajectory.start_time, trajectory.end_time, 61)
        final_q = track_trajectory(chain, q0, trajectory, times_ik, task_rows(task))[-1]
        for law in ("rmrc", "rac"):
            if law == "rmrc":
                gains = RmrcGains.from_values(8, 8, 40, chain.dof)
            else:
                gains = RacGains.from_values([100, 100, 120], 20, 100, 20)
            clear_jacobian_bounds_cache()
            times = []
            for _ in range(2):
                started = time.perf_counter()
                result = prove_model_error_margin(
                    chain, law, gains, task, trajectory, None, payload_scale=args.scale,
                    tolerance_position_m=1e-3, tolerance_orientation_deg=0.1, final_q=final_q,
                )
                times.append(time.perf_counter() - started)
            low, high = result.payload_range
            steady = result.steady_error_estimate
            position = result.ultimate_position_m
            angle = result.ultimate_orientation_deg
            ratio = (f"{position / steady['position_m']:.3g}"
                     if steady and position and steady["position_m"] > 0 else "—")
            angle_ratio = (f"{angle / steady['orientation_deg']:.3g}"
                           if steady and angle and steady["orientation_deg"] > 0 else "—")
            proved = "yes" if result.proved else (
                f"no ({', '.join(result.estimated) or result.unsupported})")
            print(
                f"| {name} | {law} | {result.margin:.3g} ([{low:.3g}, {high:.3g}]) | {proved} | "
                + (f"{position:.3g} m" if position is not None else "—") + " | "
                + (f"{angle:.3g}°" if angle is not None else "—") + " | "
                + (f"{steady['position_m']:.3g} m" if steady else "—")
                + f" | {ratio} | {angle_ratio} | {result.check().status.value} | {times[0]:.2f} | "
                f"{times[1]:.2f} |"
            )


if __name__ == "__main__":
    main()
