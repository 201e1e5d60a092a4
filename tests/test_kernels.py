"""The compiled kernels (qverify.kernels) against the numpy references they mirror, against an
independent integration, and against a Drake run from the same state."""

from __future__ import annotations

import functools
import subprocess
import sys

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicHermiteSpline

from qverify.arms import BUNDLED_ARMS, load_arm
from qverify.control_laws import DesiredSample, rac_control, rmrc_control
from qverify.errors import ModelError
from qverify.gains import RacGains, RmrcGains
from qverify.kernels import control as kc
from qverify.kernels import kinematics as kk
from qverify.kernels.integrate import simulate_batch
from qverify.kinematics import DHRow, SerialChain, task_rows
from qverify.quaternion import (
    matrix_from_quaternion,
    quaternion_from_axis_angle,
    quaternion_product,
)
from qverify.trajectory import Trajectory, Waypoint
from tests.conftest import random_quaternions

TOL = 1e-12
SAMPLES = 40


@pytest.fixture(scope="module", params=BUNDLED_ARMS)
def arm(request):
    chain = load_arm(request.param)
    return chain, kk.compiled_chain(chain)


def _prismatic_chain() -> SerialChain:
    """A synthetic RPRRP chain: the bundled arms have no prismatic joint."""
    dh = [
        DHRow(0.1, np.pi / 2, 0.3),
        DHRow(0.0, -np.pi / 2, 0.2, kind="prismatic"),
        DHRow(0.25, 0.3, 0.05, theta_offset=0.4),
        DHRow(0.0, np.pi / 2, 0.1),
        DHRow(0.05, 0.0, 0.1, kind="prismatic"),
    ]
    return SerialChain.from_dh("rprrp", dh)


def _random_q(chain, rng, count):
    lower = np.where(np.isfinite(chain.lower_limits), chain.lower_limits, -np.pi)
    upper = np.where(np.isfinite(chain.upper_limits), chain.upper_limits, np.pi)
    return rng.uniform(lower, upper, size=(count, chain.dof))


def _tasks(chain):
    """Tasks the arm can do: pose needs 6 joints; the wrist's position is fixed."""
    tasks = ["orientation"]
    if chain.dof >= 6:
        tasks += ["pose", "position"]
    return tasks


def _spd(rng, size):
    a = rng.normal(size=(size, size))
    return a @ a.T + size * np.eye(size)


def _well_conditioned(chain, rng, rows, count, limit=100.0):
    """Random ``(q, q_dot)`` with ``cond(J_task) <= limit``: both sides solve by pivoted
    elimination, so they may differ by about cond · eps, and the 1e-12 test needs cond small."""
    found = []
    while len(found) < count:
        q = _random_q(chain, rng, 1)[0]
        if np.linalg.cond(chain.jacobian(q)[rows]) <= limit:
            found.append((q, rng.normal(size=chain.dof)))
    return found


def _close(actual, expected, tol=TOL):
    expected = np.asarray(expected)
    scale = max(1.0, float(np.max(np.abs(expected))))
    return float(np.max(np.abs(np.asarray(actual) - expected))) <= tol * scale


# ----------------------------------------------------------------------------- packaging
def test_importing_qverify_and_the_kernels_package_leaves_numba_out():
    code = (
        "import sys, qverify, qverify.kinematics, qverify.control_laws, qverify.kernels\n"
        "sys.exit(1 if 'numba' in sys.modules else 0)\n"
    )
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


# ---------------------------------------------------------------------------- kinematics
def _check_kinematics(chain, compiled, rng):
    rates = rng.normal(size=(SAMPLES, chain.dof))
    for q, q_dot in zip(_random_q(chain, rng, SAMPLES), rates, strict=True):
        scalar = chain.kinematics_at(q, q_dot)
        jac_ref, jac_dot_ref = chain.jacobian_and_derivative(q[None], q_dot[None])
        p, xi = compiled.forward_kinematics(q)
        p_j, xi_j, jac = compiled.jacobian(q)
        p_k, xi_k, jac_k, jac_dot = compiled.kinematics(q, q_dot)
        for position in (p, p_j, p_k):
            assert _close(position, scalar.position)
        for quaternion in (xi, xi_j, xi_k):  # the continuous lift: the same sign, not ±
            assert _close(quaternion, scalar.quaternion)
        for jacobian in (jac, jac_k):
            assert _close(jacobian, scalar.jacobian)
            assert _close(jacobian, jac_ref[0])
        assert _close(jac_dot, scalar.jacobian_dot)
        assert _close(jac_dot, jac_dot_ref[0])  # the vectorised closed form, a second method
        for link in chain.link_names:
            p_l, xi_l, jac_l, jac_dot_l = compiled.kinematics(q, q_dot, frame=link)
            link_ref = chain.kinematics_at(q, q_dot, frame=link)
            jac_l_ref, jac_dot_l_ref = chain.jacobian_and_derivative(
                q[None], q_dot[None], frame=link
            )
            assert _close(p_l, link_ref.position) and _close(xi_l, link_ref.quaternion)
            assert _close(jac_l, jac_l_ref[0]) and _close(jac_dot_l, jac_dot_l_ref[0])


def test_kinematics_kernels_match_the_numpy_reference(arm, rng):
    chain, compiled = arm
    _check_kinematics(chain, compiled, rng)


def test_kinematics_kernels_match_on_a_chain_with_prismatic_joints(rng):
    chain = _prismatic_chain()
    _check_kinematics(chain, kk.compiled_chain(chain), rng)


def test_jacobian_dot_is_the_time_derivative_of_the_kernel_jacobian(rng):
    """A residual independent of the reference: J(q + q_dot dt) - J(q - q_dot dt) ≈ 2 dt J_dot."""
    chain = load_arm("panda")
    compiled = kk.compiled_chain(chain)
    q, q_dot = _random_q(chain, rng, 1)[0], rng.normal(size=chain.dof)
    dt = 1e-6
    jac_dot = compiled.kinematics(q, q_dot)[3]
    difference = (compiled.jacobian(q + dt * q_dot)[2] - compiled.jacobian(q - dt * q_dot)[2]) / (
        2 * dt
    )
    assert np.max(np.abs(difference - jac_dot)) < 1e-8


def test_batched_forward_kinematics_matches_both_representations(arm, rng):
    chain, compiled = arm
    q = _random_q(chain, rng, 2000)
    positions, quaternions = compiled.forward_kinematics_batch(q)
    p_ref, xi_ref = chain.forward_kinematics(q)
    assert _close(positions, p_ref) and _close(quaternions, xi_ref)
    homogeneous = chain.forward_kinematics_homogeneous(q)
    assert np.max(np.abs(positions - homogeneous[:, :3, 3])) < TOL
    assert np.max(np.abs(matrix_from_quaternion(quaternions) - homogeneous[:, :3, :3])) < TOL


# ------------------------------------------------------------------------------- the laws
def _random_desired(rng):
    xi = random_quaternions(rng, 1)[0]
    vector = np.concatenate([rng.normal(size=9), xi, rng.normal(size=6)])
    return vector, DesiredSample.from_vector(vector)


def test_rmrc_kernel_matches_rmrc_control(arm, rng):
    chain, compiled = arm
    n = chain.dof
    for task in _tasks(chain):
        rows = task_rows(task)
        for q, q_dot in _well_conditioned(chain, rng, rows, SAMPLES // 2):
            sample = chain.kinematics_at(q, q_dot)
            vector, desired = _random_desired(rng)
            gains = RmrcGains(_spd(rng, 3), _spd(rng, 3), _spd(rng, n))
            lift = float(rng.choice([-1.0, 1.0]))
            ref = rmrc_control(sample, q_dot, desired, gains, rows, lift)
            pose = np.concatenate([sample.position, sample.quaternion])
            acc, errors, v_d, v_d_dot = kc.rmrc(
                pose, sample.jacobian, sample.jacobian_dot, q_dot, vector,
                gains.Kp, gains.Ko, gains.Kv, rows.start, rows.stop, lift,
            )  # fmt: skip
            assert _close(acc, ref.acceleration)
            assert _close(v_d, ref.v_desired) and _close(v_d_dot, ref.v_desired_dot)
            expected = np.concatenate([ref.p_err, [ref.eta_err], ref.eps_err, ref.v_err])
            assert _close(errors, expected)
            # The fused call (kinematics + law, as a LeafSystem would make it).
            pack = kc.gain_pack(gains, n, task)
            fused, fused_errors = kc.closed_loop_acceleration(
                pack[0], q, q_dot, vector, *pack[1:], rows.start, rows.stop, lift,
                *compiled.arrays,
            )  # fmt: skip
            assert _close(fused, ref.acceleration) and _close(fused_errors, expected)


def test_rac_kernel_matches_rac_control_with_self_motion_damping(arm, rng):
    chain, compiled = arm
    n = chain.dof
    for task in _tasks(chain):
        rows = task_rows(task)
        redundant = n > rows.stop - rows.start
        for q, q_dot in _well_conditioned(chain, rng, rows, SAMPLES // 2):
            sample = chain.kinematics_at(q, q_dot)
            vector, desired = _random_desired(rng)
            gains = RacGains(_spd(rng, 3), _spd(rng, 3), _spd(rng, 3), 7.0, _spd(rng, n))
            lift = float(rng.choice([-1.0, 1.0]))
            null = gains.Kn if redundant else None
            ref = rac_control(sample, q_dot, desired, gains, rows, lift, null_damping=null)
            pose = np.concatenate([sample.position, sample.quaternion])
            acc, errors = kc.rac(
                pose, sample.jacobian, sample.jacobian_dot, q_dot, vector, gains.Kpp,
                gains.Kvp, gains.Kpo, gains.kv, gains.Kn, rows.start, rows.stop, lift,
                redundant,
            )  # fmt: skip
            assert _close(acc, ref.acceleration)
            expected = np.concatenate(
                [ref.p_err, ref.p_err_dot, [ref.eta_err], ref.eps_err, ref.w_err]
            )
            assert _close(errors, expected)
            if redundant:  # the damping term is really there and lies in the task null space
                undamped = rac_control(sample, q_dot, desired, gains, rows, lift)
                assert np.max(np.abs(undamped.acceleration - ref.acceleration)) > 1e-6
                assert _close(
                    sample.jacobian[rows] @ acc,
                    sample.jacobian[rows] @ undamped.acceleration,
                    1e-10,
                )
            pack = kc.gain_pack(gains, n, task)
            fused, fused_errors = kc.closed_loop_acceleration(
                pack[0], q, q_dot, vector, *pack[1:], rows.start, rows.stop, lift,
                *compiled.arrays,
            )  # fmt: skip
            assert _close(fused, ref.acceleration) and _close(fused_errors, expected)


# --------------------------------------------------------------------------- integration
def _waypoint_trajectory(chain, q0, duration=0.8):
    p, xi = chain.forward_kinematics(q0)
    turn = quaternion_product(quaternion_from_axis_angle([0.0, 0.0, 1.0], 0.5), xi)
    return Trajectory(
        p,
        xi,
        [
            Waypoint(p + [0.0, 0.08, -0.06], turn, duration),
            Waypoint(p + [0.04, 0.04, 0.0], xi, duration),
        ],
    )


def _reference_run(chain, controller, gains, trajectory, task, q0, q_dot0, duration):
    """``q_ddot = a`` from the numpy laws and the float kinematics, by scipy's DOP853."""
    n = chain.dof
    rows = task_rows(task)
    null = (
        gains.null_damping(n, task) if controller == "rac" and n > rows.stop - rows.start else None
    )

    def rate(t, x):
        q, q_dot = x[:n], x[n:]
        sample = chain.kinematics_at(q, q_dot)
        desired = DesiredSample.from_vector(trajectory.sample(t))
        if controller == "rmrc":
            acc = rmrc_control(sample, q_dot, desired, gains, rows).acceleration
        else:
            acc = rac_control(sample, q_dot, desired, gains, rows, null_damping=null).acceleration
        return np.concatenate([q_dot, acc])

    # Stop at the segment boundaries, where the quintic's jerk jumps.
    edges = sorted({0.0, *[b for b in trajectory.boundaries if 0 < b < duration], duration})
    x = np.concatenate([q0, q_dot0])
    for begin, end in zip(edges[:-1], edges[1:], strict=True):
        x = solve_ivp(rate, (begin, end), x, method="DOP853", rtol=1e-11, atol=1e-12).y[:, -1]
    return x[:n], x[n:]


CASES = [
    ("puma560", "rmrc", "pose", RmrcGains.from_values(8, 8, 40, 6)),
    ("panda", "rac", "pose", RacGains.from_values(100, 20, 100, 20)),  # Kn = kv I, redundant
    ("ur5e", "rac", "position", RacGains.from_values([90, 100, 110], [19, 20, 21], 1, 1)),
    ("panda_urdf", "rmrc", "orientation", RmrcGains.from_values(1, 10, 30, 7)),
]


@pytest.mark.parametrize(("name", "controller", "task", "gains"), CASES)
def test_batched_rk4_matches_an_independent_integration(name, controller, task, gains, rng):
    chain = load_arm(name)
    n = chain.dof
    q_start = chain.named_pose(sorted(chain.named_poses)[0])
    if np.linalg.cond(chain.jacobian(q_start)[task_rows(task)]) > 100:
        q_start = _well_conditioned(chain, rng, task_rows(task), 1, 100.0)[0][0]
    trajectory = _waypoint_trajectory(chain, q_start)
    q0 = q_start + 0.03 * rng.normal(size=(3, n))
    q_dot0 = 0.2 * rng.normal(size=(3, n))
    duration = 2.0
    result = simulate_batch(
        chain, controller, gains, trajectory, q0, q_dot0, duration, 1e-3, task=task,
        monitor_sigma=True, record=True,
    )  # fmt: skip
    assert not np.any(result.diverged)
    rows = task_rows(task)
    for b in range(q0.shape[0]):
        q_ref, q_dot_ref = _reference_run(
            chain, controller, gains, trajectory, task, q0[b], q_dot0[b], duration
        )
        assert np.max(np.abs(result.q[b] - q_ref)) < 1e-7
        assert np.max(np.abs(result.q_dot[b] - q_dot_ref)) < 1e-7
        # The monitors, recomputed from the recorded trace with the numpy code.
        trace = result.trace[b]
        q_path = trace[:, :n]
        violation = np.max(np.maximum(chain.lower_limits - q_path, q_path - chain.upper_limits))
        assert result.joint_limit_violation[b] == pytest.approx(max(violation, 0.0), abs=1e-15)
        sigma = np.linalg.svd(chain.jacobian(q_path)[:, rows, :], compute_uv=False)[:, -1]
        assert result.sigma_min[b] == pytest.approx(sigma.min(), rel=1e-7)
        final = chain.kinematics_at(result.q[b], result.q_dot[b])
        desired = DesiredSample.from_vector(trajectory.sample(duration))
        if controller == "rmrc":
            ref = rmrc_control(final, result.q_dot[b], desired, gains, rows)
            velocity = np.linalg.norm(ref.v_err)
        else:
            ref = rac_control(final, result.q_dot[b], desired, gains, rows)
            velocity = np.linalg.norm(ref.w_err)
            assert result.p_err_dot[b] == pytest.approx(np.linalg.norm(ref.p_err_dot), abs=1e-12)
        assert result.p_err[b] == pytest.approx(np.linalg.norm(ref.p_err), abs=1e-12)
        assert result.eta_err[b] == pytest.approx(ref.eta_err, abs=1e-12)
        assert result.eps_err[b] == pytest.approx(np.linalg.norm(ref.eps_err), abs=1e-12)
        assert result.velocity_err[b] == pytest.approx(velocity, abs=1e-12)


def test_monitors_flag_divergence_and_joint_limit_violations():
    chain = load_arm("puma560")
    q0 = chain.named_pose("qn")
    trajectory = _waypoint_trajectory(chain, q0)
    gains = RmrcGains.from_values(8, 8, 40, 6)
    starts = np.stack([q0, q0])
    speeds = np.zeros((2, 6))
    speeds[1, 0] = 150.0  # above max_joint_speed
    result = simulate_batch(chain, "rmrc", gains, trajectory, starts, speeds, 0.5, 1e-3)
    assert list(result.diverged) == [False, True] and result.diverged_at[1] == 0.0
    assert np.isnan(result.p_err[1]) and result.p_err[0] < 1e-3
    assert result.joint_limit_violation[0] == 0.0
    upper = chain.upper_limits.copy()
    upper[0] = q0[0] - 0.1  # the start is 0.1 rad past this limit
    tight = simulate_batch(
        chain, "rmrc", gains, trajectory, starts[:1], speeds[:1], 0.5, 1e-3, joint_upper=upper
    )
    assert tight.joint_limit_violation[0] >= 0.1 - 1e-12


# ----------------------------------------------------------------------------------- Drake
def test_compiled_run_matches_a_drake_run_from_the_same_state():
    """PUMA 560, RMRC (Kp = Ko = 8, Kv = 40), two waypoints, 5 s, from an explicit state.

    Drake integrates the diagram (MultibodyPlant + the Python RmrcController with Drake's
    RNEA inverse dynamics) with its error-controlled RK5 at accuracy 1e-10 (RK3 at 1e-10
    agrees just as well but takes 10x longer). The kernel takes fixed RK4 steps of 1 ms,
    which land on the trajectory's segment boundaries (1.5 s, 3 s). Drake logs at its own
    variable step times; the kernel's q is interpolated there by the cubic Hermite spline
    through its grid values of q and q_dot (interpolation error O(h^4), about 1e-10 here).
    """
    from qverify.systems.simulation import ClosedLoopSpec, simulate

    chain = load_arm("puma560")
    q_start = chain.named_pose("qn")
    p, xi = chain.forward_kinematics(q_start)
    turn = quaternion_product(quaternion_from_axis_angle([0.0, 0.0, 1.0], 0.5), xi)
    trajectory = Trajectory(
        p, xi, [Waypoint(p + [0.0, 0.1, -0.1], turn, 1.5), Waypoint(p + [0.05, 0.05, 0.0], xi, 1.5)]
    )
    gains = RmrcGains.from_values(8, 8, 40, 6)
    q0 = q_start + np.array([0.03, -0.02, 0.02, 0.05, -0.04, 0.03])
    q_dot0 = np.array([0.1, -0.2, 0.1, 0.3, -0.2, 0.1])
    spec = ClosedLoopSpec(
        chain, "rmrc", gains, trajectory, q_start, accuracy=1e-10, saturate_torque=False,
        integrator="runge_kutta5",
    )  # fmt: skip
    drake = simulate(spec, initial_state=(q0, q_dot0), duration=5.0)
    assert drake.terminated_early is None and drake.t[-1] == pytest.approx(5.0)
    compiled = simulate_batch(chain, "rmrc", gains, trajectory, q0, q_dot0, 5.0, 1e-3, record=True)
    trace = compiled.trace[0]
    q_at_drake_times = CubicHermiteSpline(compiled.t, trace[:, :6], trace[:, 6:])(drake.t)
    assert np.max(np.abs(q_at_drake_times - drake.q)) < 1e-6
    assert np.max(np.abs(compiled.q_dot[0] - drake.q_dot[-1])) < 1e-6
    # The run really moves: the comparison is not between two resting arms.
    assert np.max(np.abs(drake.q - q0)) > 0.1


@pytest.mark.parametrize("name, task", [("panda", "pose"), ("ur5e", "position")])
def test_v_d_dot_is_the_time_derivative_of_v_d_on_redundant_tasks(name, task, rng):
    """For more joints than task rows, ``v_d = J^+ u`` changes in the self-motion directions
    too; the law's ``v_d_dot`` (reference and kernel) is its exact time derivative, checked by
    central differences along a smooth joint motion and a desired trajectory."""
    chain = load_arm(name)
    rows = task_rows(task)
    gains = RmrcGains(_spd(rng, 3), _spd(rng, 3), _spd(rng, chain.dof))
    q_mid = 0.5 * (chain.lower_limits + chain.upper_limits)
    trajectory = _waypoint_trajectory(chain, q_mid)
    q_dot0 = rng.normal(size=chain.dof)
    q_ddot = rng.normal(size=chain.dof)

    def state(t):
        q = q_mid + q_dot0 * t + 0.5 * q_ddot * t * t
        return q, q_dot0 + q_ddot * t

    def law(t):
        q, q_dot = state(t)
        desired = DesiredSample.from_vector(trajectory.sample(t))
        return rmrc_control(chain.kinematics_at(q, q_dot), q_dot, desired, gains, rows)

    t, h = 0.3, 1e-5
    numeric = (law(t + h).v_desired - law(t - h).v_desired) / (2 * h)
    analytic = law(t).v_desired_dot
    assert np.max(np.abs(numeric - analytic)) < 1e-6 * max(1.0, np.max(np.abs(analytic)))
    q, q_dot = state(t)
    sample = chain.kinematics_at(q, q_dot)
    pose = np.concatenate([sample.position, sample.quaternion])
    _, _, _, kernel_v_d_dot = kc.rmrc(
        pose, sample.jacobian, sample.jacobian_dot, q_dot, trajectory.sample(t),
        gains.Kp, gains.Ko, gains.Kv, rows.start, rows.stop, 1.0,
    )  # fmt: skip
    assert _close(kernel_v_d_dot, analytic)


def test_sigma_lower_bound_is_below_the_smallest_singular_value(rng):
    """The AM–GM bound that lets the integrator skip most eigenvalue calls never exceeds
    sigma_min (numpy's SVD), on random and nearly singular task Jacobians."""
    from qverify.kernels.integrate import _sigma_lower_bound

    gram, lu = np.empty((6, 6)), np.empty((6, 6))
    order, column = np.empty(6, dtype=np.int64), np.empty(6)
    for n, (r0, r1) in [(6, (0, 6)), (7, (0, 6)), (6, (0, 3)), (3, (3, 6))]:
        for scale in (1.0, 1e-4):
            jac = rng.normal(size=(6, n))
            jac[r0] = jac[r0 + 1] + scale * rng.normal(size=n)  # near-dependent rows
            values = np.linalg.svd(jac[r0:r1], compute_uv=False)
            exact = values[-1]
            bound = _sigma_lower_bound(jac, r0, r1, gram, lu, order, column)
            # Forming G = J J^T costs ~eps ||J||^2 in lambda, so ~eps ||J||^2 / sigma in sigma.
            round_off = 1e-15 * values[0] ** 2 / exact
            assert 0.0 <= bound <= exact * (1 + 1e-12) + round_off
            assert bound >= exact * (r1 - r0) ** -0.25 * (1 - 1e-9) - round_off


def test_sigma_monitor_is_exact_below_its_threshold():
    chain = load_arm("puma560")
    q0 = chain.named_pose("qn")
    trajectory = _waypoint_trajectory(chain, q0)
    gains = RmrcGains.from_values(8, 8, 40, 6)
    common = dict(monitor_sigma=True)
    exact = simulate_batch(chain, "rmrc", gains, trajectory, q0, np.zeros(6), 1.6, 0.01, **common)
    value = float(exact.sigma_min[0])
    above = simulate_batch(
        chain, "rmrc", gains, trajectory, q0, np.zeros(6), 1.6, 0.01, **common,
        sigma_exact_below=2 * value,
    )  # fmt: skip
    below = simulate_batch(
        chain, "rmrc", gains, trajectory, q0, np.zeros(6), 1.6, 0.01, **common,
        sigma_exact_below=0.5 * value,
    )  # fmt: skip
    assert above.sigma_min[0] == pytest.approx(value, rel=1e-12)
    assert 0.5 * value <= below.sigma_min[0] <= value * (1 + 1e-12)


def test_lyapunov_monitor_reports_the_first_rise_before_the_largest():
    """A start with only a velocity error under a huge α: the α ½|p~|² term grows from zero,
    so V rises; the first time above the tolerance comes no later than the largest rise, and
    V(0) is the closed form ½|v~(0)|²."""
    from qverify.kernels.integrate import LyapunovMonitor

    chain = load_arm("puma560")
    q0 = chain.named_pose("qn")
    trajectory = _waypoint_trajectory(chain, q0)
    gains = RmrcGains.from_values(8, 8, 40, 6)
    sample = chain.kinematics_at(q0, np.zeros(6))
    desired = DesiredSample.from_vector(trajectory.sample(0.0))
    v_d = rmrc_control(sample, np.zeros(6), desired, gains, task_rows("pose")).v_desired
    velocity_error = np.array([0.0, 0.3, 0.0, 0.0, 0.0, 0.0])
    monitor = LyapunovMonitor("rmrc", "pose", invariance_parameter=1e6)
    run = simulate_batch(
        chain, "rmrc", gains, trajectory, q0, v_d - velocity_error, 1.0, 0.01,
        lyapunov=monitor,
    )  # fmt: skip
    p_err0, _ = chain.forward_kinematics(q0)
    expected_v0 = 1e6 * 0.5 * float(np.sum((desired.p - p_err0) ** 2)) + 0.5 * 0.09
    assert run.v0[0] == pytest.approx(expected_v0, rel=1e-6, abs=1e-9)
    assert run.v_rise[0] > 0
    assert 0 < run.v_first_rise_at[0] <= run.v_rise_at[0]


# ------------------------------------------------------------- Jacobian branch-and-bound vertices
def _vertex_problems():
    from qverify.proofs import jacobian_bounds as jb

    for name in [*BUNDLED_ARMS, "rprrp"]:
        chain = _prismatic_chain() if name == "rprrp" else load_arm(name)
        for make in (jb._position_problem, jb._orientation_problem):
            try:
                problem = make(chain)
            except ModelError:  # the spherical wrist's tool point is on every axis
                continue
            if problem.variables.size and jb._has_columns(problem):
                yield name, problem


@pytest.mark.parametrize("split", [False, True])
def test_compiled_vertex_bounds_match_the_numpy_reference(rng, split):
    """The compiled certified ||J(w)||^2 at every vertex tuple equals the numpy reference to
    round-off (the same operations in another order), on every bundled arm and a chain with
    prismatic joints, for both Jacobian blocks (the serial kernel for small batches, the
    parallel one for the Panda's 160 × 243 tuples); with ``split`` the options a bisection
    adds."""
    from qverify.proofs import jacobian_bounds as jb

    for name, problem in _vertex_problems():
        variables = problem.variables
        low_limit, high_limit = problem.lower[variables], problem.upper[variables]
        start = rng.uniform(low_limit, high_limit, size=(160, variables.size))  # both kernels
        width = rng.uniform(0.0, 0.5, size=start.shape) * (high_limit - low_limit)
        lower, upper = start, np.minimum(start + width, high_limit)
        if split:
            choice = rng.integers(0, variables.size, size=lower.shape[0])
            compiled = jb._vertex_values(problem, lower, upper, choice)
            with pytest.MonkeyPatch.context() as patch:
                patch.setattr(jb, "_vertex_norms_squared", functools.partial(
                    jb._vertex_norms_squared, compiled=False))
                reference = jb._vertex_values(problem, lower, upper, choice)
        else:
            options = jb._options(problem, lower, upper, False)
            compiled = jb._vertex_norms_squared(problem, options)
            reference = jb._vertex_norms_squared(problem, options, compiled=False)
        assert compiled.shape == reference.shape, name
        assert np.all(np.abs(compiled - reference) <= 1e-13 * np.maximum(reference, 1e-300)), name


def test_compiled_vertex_bounds_are_upper_bounds_of_lapack_at_the_vertices(rng):
    """At box centres (one option per joint) the compiled certified value must bound LAPACK's
    largest eigenvalue of the same Gram matrix ``J Jᵀ`` and lie within 1e-9 of it: the
    Sylvester certificate and its Gershgorin fallback, checked by an eigenvalue solver."""
    from qverify.proofs import jacobian_bounds as jb

    for name, problem in _vertex_problems():
        variables = problem.variables
        point = rng.uniform(problem.lower[variables], problem.upper[variables],
                            size=(32, variables.size))  # fmt: skip
        values = jb._vertex_norms_squared(problem, jb._options(problem, point, point, True))
        exact = jb._vertex_norms_squared(
            problem, jb._options(problem, point, point, True), certified=False, compiled=False
        )
        assert np.all(values[:, 0] >= exact[:, 0]), name
        assert np.all(values[:, 0] <= exact[:, 0] * (1 + 1e-9) + 1e-300), name
