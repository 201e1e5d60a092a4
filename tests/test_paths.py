"""Orientation paths, time laws and trajectories against closed forms and numerical
derivatives."""

from __future__ import annotations

import numpy as np
import pytest

from qverify.errors import PlanningError
from qverify.paths import (
    GeodesicPath,
    SquadPath,
    minimal_rotation,
    slerp,
    slerp_derivative,
    squad_control_points,
)
from qverify.quaternion import (
    angular_velocity_from_derivative,
    quaternion_distance,
    quaternion_from_axis_angle,
    quaternion_product,
)
from qverify.timelaw import QuinticTimeLaw, TrapezoidalTimeLaw, make_time_law
from qverify.trajectory import Trajectory, Waypoint
from tests.conftest import random_quaternions


def test_minimal_rotation_42_reaches_the_target(rng):
    for xi_o, xi_d in zip(random_quaternions(rng, 100), random_quaternions(rng, 100), strict=True):
        angle, axis = minimal_rotation(xi_o, xi_d)
        assert 0.0 <= angle <= np.pi + 1e-12
        reached = quaternion_product(quaternion_from_axis_angle(axis, angle), xi_o)
        assert quaternion_distance(reached, xi_d) < 1e-12
        assert angle == pytest.approx(float(quaternion_distance(xi_o, xi_d)), abs=1e-12)


def test_minimal_rotation_paper_formula_without_hemisphere_choice(rng):
    """shortest=False is (42) verbatim: theta = 2 acos(xi_o . xi_d) may exceed π."""
    xi_o = random_quaternions(rng, 1)[0]
    xi_d = -quaternion_product(quaternion_from_axis_angle([0, 1, 0], 0.5), xi_o)
    angle, axis = minimal_rotation(xi_o, xi_d, shortest=False)
    assert angle == pytest.approx(2 * np.arccos(np.clip(xi_o @ xi_d, -1, 1)))
    assert angle == pytest.approx(2 * np.pi - 0.5)
    reached = quaternion_product(quaternion_from_axis_angle(axis, angle), xi_o)
    assert np.allclose(reached, xi_d, atol=1e-12)  # the exact quaternion, not just the rotation


def test_minimal_rotation_zero_angle_case_is_explicit():
    xi = np.array([0.5, 0.5, 0.5, 0.5])
    angle, axis = minimal_rotation(xi, xi)
    assert angle == 0.0 and np.all(axis == 0.0)
    angle, axis = minimal_rotation(xi, -xi)  # same orientation, other sheet
    assert angle == 0.0


def test_slerp_43_on_s3_hits_ends_and_has_constant_speed(rng):
    xi_o, xi_d = random_quaternions(rng, 2)
    h = np.linspace(0.0, 1.0, 1001)
    path = slerp(xi_o, xi_d, h)
    assert np.allclose(np.linalg.norm(path, axis=1), 1.0, atol=1e-15)
    assert np.allclose(path[0], xi_o, atol=1e-15)
    assert quaternion_distance(path[-1], xi_d) < 1e-12
    angle, _ = minimal_rotation(xi_o, xi_d)
    speed = np.linalg.norm(
        angular_velocity_from_derivative(path, slerp_derivative(xi_o, xi_d, h)), axis=1
    )
    assert np.allclose(speed, angle, rtol=1e-12)
    # Equal steps in h give equal rotation angles.
    steps = quaternion_distance(path[:-1], path[1:])
    assert np.allclose(steps, angle / 1000, rtol=1e-6)


def test_slerp_takes_the_short_way_and_handles_tiny_angles(rng):
    xi_o = random_quaternions(rng, 1)[0]
    near = quaternion_product(quaternion_from_axis_angle([1, 2, 3], 1e-9), xi_o)
    mid = slerp(xi_o, -near, 0.5)  # -near: the same orientation through the other hemisphere
    assert quaternion_distance(mid, xi_o) < 1e-9
    assert np.all(np.isfinite(slerp(xi_o, xi_o, np.linspace(0, 1, 5))))


def test_slerp_and_angle_axis_paths_are_the_same_arc(rng):
    xi_o, xi_d = random_quaternions(rng, 2)
    h = np.linspace(0, 1, 101)
    by_slerp = GeodesicPath(xi_o, xi_d, "slerp").evaluate(h)[0]
    by_angle_axis = GeodesicPath(xi_o, xi_d, "angle_axis").evaluate(h)[0]
    assert np.allclose(by_slerp, by_angle_axis, atol=1e-12)


@pytest.mark.parametrize("law", [QuinticTimeLaw(2.0), TrapezoidalTimeLaw(2.0, 0.3)])
def test_time_laws_are_consistent_and_rest_to_rest(law):
    t = np.linspace(0.0, law.duration, 20001)
    s, s_dot, s_ddot = law.evaluate(t)
    assert s[0] == 0.0 and s[-1] == pytest.approx(1.0)
    assert s_dot[0] == 0.0 and s_dot[-1] == pytest.approx(0.0, abs=1e-12)
    dt = t[1] - t[0]
    # A central difference is exact on quadratics; at an acceleration jump it is off by <= a dt.
    assert np.allclose(np.gradient(s, dt)[1:-1], s_dot[1:-1], atol=law.peak_acceleration * dt)
    assert np.max(s_dot) == pytest.approx(law.peak_speed, rel=1e-6)
    assert np.max(np.abs(s_ddot)) == pytest.approx(law.peak_acceleration, rel=1e-4)
    outside = law.evaluate(np.array([-1.0, law.duration + 1.0]))
    assert (
        np.allclose(outside[0], [0.0, 1.0]) and np.all(outside[1] == 0) and np.all(outside[2] == 0)
    )


def test_quintic_acceleration_matches_derivative_of_speed():
    law = QuinticTimeLaw(1.5)
    t = np.linspace(0.01, 1.49, 500)
    step = 1e-6
    _, plus, _ = law.evaluate(t + step)
    _, minus, _ = law.evaluate(t - step)
    assert np.allclose((plus - minus) / (2 * step), law.evaluate(t)[2], atol=1e-7)


def test_time_law_rejects_bad_input():
    with pytest.raises(PlanningError, match="duration: expected a positive number"):
        QuinticTimeLaw(0.0)
    with pytest.raises(PlanningError, match="time_law: expected one of"):
        make_time_law("cubic_spline", 1.0)


def test_squad_passes_through_waypoints_with_continuous_velocity(rng):
    waypoints = random_quaternions(rng, 5)
    segments = SquadPath.segments(waypoints)
    aligned, _ = squad_control_points(waypoints)
    for index, segment in enumerate(segments):
        xi0, _, _ = segment.evaluate(np.array(0.0))
        xi1, _, _ = segment.evaluate(np.array(1.0))
        assert np.allclose(xi0, aligned[index], atol=1e-14)
        assert np.allclose(xi1, aligned[index + 1], atol=1e-14)
    # Squad's tangent construction makes the path C^1 in h across inner waypoints.
    for left, right in zip(segments[:-1], segments[1:], strict=True):
        end_rate = left.evaluate(np.array(1.0))[1]
        start_rate = right.evaluate(np.array(0.0))[1]
        assert np.allclose(end_rate, start_rate, atol=1e-10)


def test_squad_derivatives_match_central_differences(rng):
    for segment in SquadPath.segments(random_quaternions(rng, 4)):
        h = np.linspace(0.02, 0.98, 25)
        step = 1e-5
        xi, first, second = segment.evaluate(h)
        plus, first_plus, _ = segment.evaluate(h + step)
        minus, first_minus, _ = segment.evaluate(h - step)
        assert np.allclose((plus - minus) / (2 * step), first, atol=1e-8)
        assert np.allclose((first_plus - first_minus) / (2 * step), second, atol=1e-7)
        assert np.allclose(np.linalg.norm(xi, axis=1), 1.0, atol=1e-14)


def _trajectory(interpolation, rng):
    start = random_quaternions(rng, 1)[0]
    waypoints = []
    previous = start
    for k, (axis, angle) in enumerate([([0, 0, 1], 1.0), ([1, 1, 0], 0.8), ([0, 1, 0], -0.6)]):
        previous = quaternion_product(quaternion_from_axis_angle(axis, angle), previous)
        waypoints.append(Waypoint(np.array([0.1 * k, 0.2, 0.3]), previous, 1.0 + 0.5 * k))
    return Trajectory(np.zeros(3), start, waypoints, interpolation=interpolation)


@pytest.mark.parametrize("interpolation", ["slerp", "angle_axis", "squad"])
def test_trajectory_quantities_are_consistent(interpolation, rng):
    """w_d = 2 E^T xi_d_dot (19, 44) against a numerical derivative of xi_d, and likewise
    p_d_dot, p_d_ddot and w_d_dot."""
    trajectory = _trajectory(interpolation, rng)
    t = np.linspace(0.0, trajectory.end_time, 997)[1:-1]
    step = 1e-6
    now, plus, minus = (trajectory.evaluate(t + d) for d in (0.0, step, -step))
    xi_dot = (plus.xi - minus.xi) / (2 * step)
    assert np.allclose(angular_velocity_from_derivative(now.xi, xi_dot), now.w, atol=1e-7)
    assert np.allclose((plus.w - minus.w) / (2 * step), now.w_dot, atol=1e-6)
    assert np.allclose((plus.p - minus.p) / (2 * step), now.p_dot, atol=1e-7)
    assert np.allclose((plus.p_dot - minus.p_dot) / (2 * step), now.p_ddot, atol=1e-6)
    assert np.allclose(np.linalg.norm(now.xi, axis=1), 1.0, atol=1e-14)
    # Continuity of xi_d: no sign flips between samples.
    assert np.max(np.linalg.norm(np.diff(now.xi, axis=0), axis=1)) < 0.05
    start = trajectory.evaluate(np.array([0.0, -1.0]))
    assert np.allclose(start.xi, trajectory.start_quaternion)
    end = trajectory.evaluate(np.array([trajectory.end_time + 1.0]))
    assert np.allclose(end.p[0], trajectory.waypoints[-1].position)
    assert quaternion_distance(end.xi[0], trajectory.waypoints[-1].quaternion) < 1e-12
    assert np.allclose(end.w, 0.0)


@pytest.mark.parametrize("interpolation", ["slerp", "squad"])
def test_peak_angular_speed_bounds_dense_samples(interpolation, rng):
    trajectory = _trajectory(interpolation, rng)
    peak = trajectory.peak_angular_speed()
    samples = trajectory.evaluate(np.linspace(0.0, trajectory.end_time, 40001))
    sampled = np.max(np.linalg.norm(samples.w, axis=1))
    assert peak.value >= sampled - 1e-12
    assert peak.value == pytest.approx(sampled, rel=1e-4)
    assert peak.exact and peak.proved  # a closed form (slerp) or a proved bound (squad)


def test_trajectory_rejects_bad_input(rng):
    start = random_quaternions(rng, 1)[0]
    with pytest.raises(PlanningError, match="interpolation: expected one of"):
        Trajectory(np.zeros(3), start, [], interpolation="bezier")
    with pytest.raises(PlanningError, match="duration: expected a positive number"):
        Waypoint(np.zeros(3), start, -1.0)


@pytest.mark.parametrize("interpolation", ["slerp", "angle_axis", "squad"])
def test_public_segments_rebuild_the_desired_orientation(interpolation):
    """``time_laws`` and ``orientation_paths`` (what the preimage branch and bound and the
    compiled desired source read) rebuild ``evaluate``'s quaternion segment by segment; they
    are tuples, so no caller changes the trajectory through them."""
    rng = np.random.default_rng(7)
    trajectory = _trajectory(interpolation, rng)
    laws, paths = trajectory.time_laws, trajectory.orientation_paths
    assert len(laws) == len(paths) == len(trajectory.waypoints)
    for k, (law, path) in enumerate(zip(laws, paths, strict=True)):
        assert law.duration == pytest.approx(trajectory.waypoints[k].duration)
        for fraction in (0.1, 0.5, 0.9):
            tau = fraction * law.duration
            h = law.evaluate_scalar(tau)[0]
            expected = trajectory.evaluate(trajectory.boundaries[k] + tau).xi
            rebuilt = path.evaluate(h)[0]
            assert min(np.abs(rebuilt - expected).max(), np.abs(rebuilt + expected).max()) < 1e-12
    assert isinstance(laws, tuple) and isinstance(paths, tuple)
    assert trajectory.time_laws == laws and trajectory.orientation_paths == paths
