"""Proved bounds of sup ||w_d|| and sup ||w_d_dot|| on squad paths, against dense samples,
finite differences and the slerp closed form (a squad whose control points make it a slerp)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from qverify.errors import PlanningError
from qverify.paths import SquadPath, squad, upper_norm
from qverify.quaternion import quaternion_from_axis_angle, quaternion_product
from qverify.timelaw import QuinticTimeLaw, TrapezoidalTimeLaw
from qverify.trajectory import BOUND_SAFETY, Trajectory, Waypoint
from tests.conftest import random_quaternions

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "puma560_rac_squad.yaml"
DENSE = 100_001


def _dense_peaks(trajectory: Trajectory) -> tuple[float, float]:
    """Largest ``||w_d||`` and ``||w_d_dot||`` on 10^5 + 1 evenly spaced times."""
    samples = trajectory.evaluate(np.linspace(trajectory.start_time, trajectory.end_time, DENSE))
    return (
        float(np.max(np.linalg.norm(samples.w, axis=1))),
        float(np.max(np.linalg.norm(samples.w_dot, axis=1))),
    )


def _random_squad(rng: np.random.Generator, count: int, time_law: str) -> Trajectory:
    start = random_quaternions(rng, 1)[0]
    waypoints, previous = [], start
    for _ in range(count):
        axis = rng.normal(size=3)
        turn = quaternion_from_axis_angle(axis / np.linalg.norm(axis), rng.uniform(0.2, 1.5))
        previous = quaternion_product(turn, previous)
        waypoints.append(Waypoint(rng.normal(size=3) * 0.1, previous, rng.uniform(0.5, 3.0)))
    return Trajectory(
        np.zeros(3), start, waypoints, interpolation="squad", time_law=time_law
    )


def _check_against_dense(trajectory: Trajectory, speed_rtol: float, acc_rtol: float) -> None:
    speed = trajectory.peak_angular_speed(rtol=speed_rtol)
    acceleration = trajectory.peak_angular_acceleration(rtol=acc_rtol)
    dense_speed, dense_acceleration = _dense_peaks(trajectory)
    for peak, dense, rtol in (
        (speed, dense_speed, speed_rtol),
        (acceleration, dense_acceleration, acc_rtol),
    ):
        assert peak.exact and peak.proved, peak.method
        assert peak.value >= dense, (peak.value, dense)
        # Tight: within the stated tolerance of an independent dense maximum (the 1e-6 is
        # the sup the 10^5 samples may miss between two of them).
        assert peak.value <= dense * (1.0 + rtol) * BOUND_SAFETY * (1.0 + 1e-6), (peak, dense)
        assert peak.sampled is not None and peak.sampled <= peak.value
        assert "proved upper bound" in peak.method and "sampled max" in peak.method


def test_example_trajectory_bounds_and_cost():
    from qverify.config import load_config

    trajectory = load_config(EXAMPLE).trajectory
    trajectory.peak_angular_speed()  # warm the imports
    started = time.perf_counter()
    speed = trajectory.peak_angular_speed()
    elapsed = time.perf_counter() - started
    print(f"peak_angular_speed on {EXAMPLE.name}: {elapsed * 1e3:.0f} ms, {speed.method}")
    _check_against_dense(trajectory, 1e-4, 1e-3)


@pytest.mark.parametrize("count, time_law", [(3, "quintic"), (4, "trapezoidal"), (5, "quintic")])
def test_bounds_hold_on_random_squads(count, time_law, rng):
    for _ in range(2):
        _check_against_dense(_random_squad(rng, count, time_law), 1e-3, 1e-2)


def test_one_percent_tolerance_is_met(rng):
    trajectory = _random_squad(rng, 4, "quintic")
    dense_speed, _ = _dense_peaks(trajectory)
    peak = trajectory.peak_angular_speed(rtol=1e-2)
    assert dense_speed <= peak.value <= 1.01 * BOUND_SAFETY * (1.0 + 1e-6) * dense_speed


def test_acceleration_bound_covers_finite_differences_of_w(rng):
    """An independent derivative: central differences of the sampled ``w_d``."""
    for time_law in ("quintic", "trapezoidal"):
        trajectory = _random_squad(rng, 3, time_law)
        step = 1e-5
        t = np.linspace(trajectory.start_time + step, trajectory.end_time - step, 20001)
        plus, minus = trajectory.evaluate(t + step), trajectory.evaluate(t - step)
        differences = np.linalg.norm((plus.w - minus.w) / (2.0 * step), axis=1)
        # Away from the trapezoidal law's jumps the difference error is O(step^2) ~ 1e-9.
        bound = trajectory.peak_angular_acceleration(rtol=1e-2).value
        assert np.max(differences) <= bound + 1e-6
        assert np.max(differences) >= bound / (1.01 * BOUND_SAFETY) - 1e-3


def _great_circle_squad(time_law: str) -> tuple[Trajectory, float]:
    """Waypoints evenly spaced on one great circle: every control point s_i equals q_i
    (log(q_i^* q_{i+1}) = -log(q_i^* q_{i-1})), so each squad segment is the slerp."""
    tilt = np.array([0.3, -0.2, 0.9])
    start = quaternion_from_axis_angle(tilt / np.linalg.norm(tilt), 0.7)
    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    angle = 0.6
    waypoints, previous = [], start
    for k in range(3):
        previous = quaternion_product(quaternion_from_axis_angle(axis, angle), previous)
        waypoints.append(Waypoint(np.full(3, 0.1 * k), previous, 1.0 + 0.5 * k))
    trajectory = Trajectory(
        np.zeros(3), start, waypoints, interpolation="squad", time_law=time_law
    )
    points = trajectory.orientation_paths[0].points
    assert np.allclose(points[0], points[1], atol=1e-14)  # the degenerate case indeed
    return trajectory, angle


@pytest.mark.parametrize("time_law", ["quintic", "trapezoidal"])
def test_degenerate_squad_matches_slerp_closed_form(time_law):
    trajectory, angle = _great_circle_squad(time_law)
    law = QuinticTimeLaw if time_law == "quintic" else TrapezoidalTimeLaw
    durations = [w.duration for w in trajectory.waypoints]
    closed_speed = max(angle * law(d).peak_speed for d in durations)
    closed_acceleration = max(angle * law(d).peak_acceleration for d in durations)
    slerp_version = Trajectory(
        np.zeros(3), trajectory.start_quaternion, trajectory.waypoints, time_law=time_law
    )
    assert slerp_version.peak_angular_speed().value == pytest.approx(closed_speed, rel=1e-14)
    speed = trajectory.peak_angular_speed(rtol=1e-4)
    acceleration = trajectory.peak_angular_acceleration(rtol=1e-3)
    assert closed_speed * (1.0 - 1e-12) <= speed.value <= closed_speed * (1.0 + 1e-4 + 1e-8)
    assert (
        closed_acceleration * (1.0 - 1e-12)
        <= acceleration.value
        <= closed_acceleration * (1.0 + 1e-3 + 1e-8)
    )


def test_enclosure_boxes_contain_the_jets(rng):
    quaternions = random_quaternions(rng, 5)
    for path in SquadPath.segments(quaternions):
        edges = np.linspace(0.0, 1.0, 101)
        boxes = path.enclose(edges[:-1], edges[1:])
        assert boxes is not None
        h = np.linspace(0.0, 1.0, 5001)
        q, s = path.points
        jets = squad(q[path.index], q[path.index + 1], s[path.index], s[path.index + 1], h)
        cell = np.minimum((h * 100).astype(int), 99)
        for box, values in zip(boxes, jets, strict=True):
            assert np.all(box.lo[cell] <= values) and np.all(values <= box.hi[cell])
            # Each box is a proved bound on the norm, and not a vacuous one.
            assert np.all(np.linalg.norm(values, axis=1) <= upper_norm(box)[cell])
        assert np.max(boxes[0].hi - boxes[0].lo) < 0.1


@pytest.mark.parametrize("law", [QuinticTimeLaw(1.7), TrapezoidalTimeLaw(2.2, 0.3)])
def test_time_law_enclosure_contains_samples(law):
    edges = np.linspace(0.0, law.duration, 38)
    ranges = law.enclose(edges[:-1], edges[1:])
    t = np.linspace(0.0, law.duration, 20001)
    values = law.evaluate(t)
    cell = np.minimum(np.searchsorted(edges, t, side="right") - 1, 36)
    for box, value in zip(ranges, values, strict=True):
        assert np.all(box[cell, 0] <= value) and np.all(value <= box[cell, 1])
    # The ranges are tight: each one's ends are reached on its cell up to the grid spacing.
    speed = ranges[1]
    assert np.max(speed[:, 1]) == pytest.approx(law.peak_speed, rel=1e-12)


def test_bad_tolerance_is_rejected(rng):
    with pytest.raises(PlanningError, match="rtol: expected a positive tolerance"):
        _random_squad(rng, 3, "quintic").peak_angular_speed(rtol=0.0)
