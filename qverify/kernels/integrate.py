"""Batched fixed-step RK4 of the full-arm closed loop under ideal inverse dynamics.

With the controller's model equal to the plant, ``tau = M(q) a + C(q, q_dot) q_dot + g(q)``
(Eq. (52) for the RMRC, (60) for the RAC, Campa & Camarillo (2008)) makes the arm's
acceleration exactly the commanded one, ``q_ddot = a(t, q, q_dot)``. This module integrates
that second-order system for the actual arm: ``q`` evolves, and the continuous-lift pose,
``J(q)`` and ``J_dot(q, q_dot)`` are evaluated along the motion (not frozen), over ``B``
initial states in parallel (``numba.prange``, one run per thread at a time).

The step is fixed (classical RK4, local error O(h^5)). The desired trajectory is sampled
beforehand on the 2×-fine grid ``t = k h / 2`` that RK4's stages use
(:func:`desired_grid`, by :meth:`Trajectory.evaluate`), so the kernel never calls Python.
Choose ``h`` so that segment boundaries of the trajectory fall on the grid: the quintic time
law's jerk jumps there, and RK4 keeps its order only if no step straddles a jump.

Per run it reports the final state and monitors (:class:`BatchResult`): the largest
joint-limit violation over the grid and the smallest margin to a position limit (which joint,
when), the largest joint speed relative to its velocity limit (which joint, when, and the first
time a limit is exceeded), optionally the smallest ``sigma_min`` of the task Jacobian (and its
value at ``t = 0``) and the largest commanded torque relative to the effort limits, the final
task errors, and whether (and when) the run diverged: a non-finite state or a joint speed above
``max_joint_speed`` (a guard against blow-ups, not a limit of the arm), after which that run
stops.

Hybrid lift (``hysteresis`` given): ``h -> -h`` when ``h eta~ <= -delta``, checked at the start
of every step (Mayhew, Sanfelice & Teel, IEEE TAC 56(11), 2011). Drake's continuous-time
controller checks it at every (variable) integrator step, so switching times can differ by
up to one step between the two.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import ceil

import numpy as np
from numba import njit, prange

from qverify.errors import ModelError, ShapeError
from qverify.gains import RacGains, RmrcGains
from qverify.kernels import launch_worker_threads, signals_held
from qverify.kernels.control import RMRC, _acceleration_into, _scratch, gain_pack, task_range
from qverify.kernels.dynamics import dynamics_pack, inverse_dynamics_into
from qverify.kernels.kinematics import CompiledChain, compiled_chain, jacobian_into
from qverify.kinematics import SerialChain
from qverify.trajectory import Trajectory

__all__ = ["BatchResult", "LyapunovMonitor", "desired_grid", "rk4_batch", "simulate_batch"]

# Columns of the kernel's ``monitors`` output.
_LIMIT, _SIGMA, _P_ERR, _ETA_ERR, _EPS_ERR, _VEL_ERR, _P_ERR_DOT, _DIVERGED_AT = range(8)
_V0, _V_RISE, _V_RISE_AT, _DECAY0, _DECAY_EXCESS, _DECAY_AT, _LIMIT_AT = range(8, 15)
_TORQUE, _TORQUE_JOINT, _TORQUE_AT, _V_FIRST_RISE_AT = range(15, 19)
_TORQUE_PEAK_AT, _TORQUE_VALUE, _SPEED, _SPEED_JOINT, _SPEED_AT, _SPEED_VALUE = range(19, 25)
_SPEED_EXCEEDED_AT, _MARGIN, _MARGIN_JOINT, _MARGIN_AT, _MARGIN_VALUE = range(25, 30)
_SIGMA0, _SIGMA_AT = range(30, 32)
RUNS_PER_THREAD_PER_CALL = 64
"""Runs per thread in one kernel call of :func:`simulate_batch`: a signal waits for the call
to end (a second or so for 5 s runs), and the call overhead stays negligible."""
_MONITORS = 32

# Entries of the ``lyapunov`` parameter vector of :func:`rk4_batch` (0 turns a monitor off).
LYAPUNOV_SIZE = 8  # [invariance on, its α/β, decay on, its α/β, decay rate γ, position on,
#                    orientation on, relative rise of V that counts]


@njit(cache=True, error_model="numpy")
def _lyapunov(controller, errors, h, parameter, position_on, orientation_on, kpo_inverse):
    """The Lyapunov function of the paper at the error vector ``errors`` (lift sign ``h``).

    RMRC (Section 5.2): ``V = α [eps~^T eps~ + (h eta~ - 1)^2 + 1/2 p~^T p~] + 1/2 v~^T v~``,
    with only the terms of the task's loops. RAC orientation (Section 5.3):
    ``V_o = (h eta~ - 1)^2 + eps~^T eps~ + 1/2 w~^T Kpo^-1 w~ + β h eps~^T w~``.
    """
    if controller == RMRC:
        value = 0.0
        if position_on:
            value += 0.5 * (errors[0] ** 2 + errors[1] ** 2 + errors[2] ** 2)
        if orientation_on:
            value += (h * errors[3] - 1.0) ** 2 + errors[4] ** 2 + errors[5] ** 2 + errors[6] ** 2
        value *= parameter
        for j in range(7, errors.shape[0]):
            value += 0.5 * errors[j] ** 2
        return value
    value = (h * errors[6] - 1.0) ** 2 + errors[7] ** 2 + errors[8] ** 2 + errors[9] ** 2
    cross = 0.0
    for i in range(3):
        cross += errors[7 + i] * errors[10 + i]
        for j in range(3):
            value += 0.5 * errors[10 + i] * kpo_inverse[i, j] * errors[10 + j]
    return value + parameter * h * cross


@njit(cache=True, error_model="numpy")
def _sigma_min_of_gram(gram, m):
    """``sigma_min(J_t) = sqrt(lambda_min(G))`` from ``G = J_t J_t^T`` (m × m, as
    :func:`_sigma_lower_bound` leaves it)."""
    for i in range(m):
        for j in range(m):
            if not np.isfinite(gram[i, j]):
                return 0.0  # a state that overflowed: as singular as it gets, never a raise
    smallest = np.linalg.eigvalsh(gram[:m, :m].copy())[0]
    return np.sqrt(max(smallest, 0.0))


@njit(cache=True, error_model="numpy")
def _gram_into(jac, r0, r1, gram):
    """``G = J_t J_t^T`` (m × m) of the task rows ``r0:r1`` into ``gram``; returns it."""
    m = r1 - r0
    n = jac.shape[1]
    for i in range(m):
        for j in range(m):
            total = 0.0
            for k in range(n):
                total += jac[r0 + i, k] * jac[r0 + j, k]
            gram[i, j] = total
    return gram


@njit(cache=True, error_model="numpy")
def _sigma_lower_bound(jac, r0, r1, gram, lu, order, column):
    """``sigma_min(J_t) >= ||G^-1||_F^(-1/2)``, ``G = J_t J_t^T`` (m × m), since the Frobenius
    norm bounds the spectral one, ``||G^-1||_F <= sqrt(m) / lambda_min(G)``: within a factor
    ``m^(1/4)`` of sigma_min, by one LU of G and m solves (no eigenvalue call). Like the
    exact monitor, it inherits the round-off of forming G (~eps ||J||^2 / sigma in sigma).
    ``order`` (int) and ``column`` (at least m) are scratch."""
    m = r1 - r0
    _gram_into(jac, r0, r1, gram)
    for i in range(m):
        for j in range(m):
            lu[i, j] = gram[i, j]
    for i in range(m):
        order[i] = i
    for k in range(m):
        pivot = k
        for i in range(k + 1, m):
            if abs(lu[i, k]) > abs(lu[pivot, k]):
                pivot = i
        if lu[pivot, k] == 0.0:
            return 0.0
        if pivot != k:
            for j in range(m):
                lu[k, j], lu[pivot, j] = lu[pivot, j], lu[k, j]
            order[k], order[pivot] = order[pivot], order[k]
        for i in range(k + 1, m):
            lu[i, k] /= lu[k, k]
            for j in range(k + 1, m):
                lu[i, j] -= lu[i, k] * lu[k, j]
    total = 0.0
    for e in range(m):
        for i in range(m):  # forward substitution of the permuted unit vector
            value = 1.0 if order[i] == e else 0.0
            for j in range(i):
                value -= lu[i, j] * column[j]
            column[i] = value
        for i in range(m - 1, -1, -1):
            value = column[i]
            for j in range(i + 1, m):
                value -= lu[i, j] * column[j]
            column[i] = value / lu[i, i]
        for i in range(m):
            total += column[i] * column[i]
    if not (total > 0.0 and np.isfinite(total)):
        return 0.0
    return total ** -0.25


@njit(cache=True, error_model="numpy")
def _run(
    b, controller, g1, g2, g3, gn, kv, null_damping, r0, r1, op, oq, axes, revolute, tp, tq,
    desired, step, q0, q_dot0, lift_signs, hysteresis, lower, upper, max_joint_speed,
    monitor_sigma, sigma_exact_below, lyapunov, kpo_inverse, monitor_torque, mass, com,
    inertia, reflected, gravity, effort, speed_limit, speed_tolerance, trace, q_out, q_dot_out,
    h_out, monitors,
):  # fmt: skip
    """Run ``b`` of :func:`rk4_batch`, writing row ``b`` of the outputs."""
    n = q0.shape[1]
    steps = (desired.shape[0] - 1) // 2
    record = trace.shape[1] > 0
    frames = np.empty((2, n, 3))
    pose = np.empty(7)
    jac = np.empty((6, n))
    jac_dot = np.empty((6, n))
    mats, vecs = _scratch(n)
    order, column = np.empty(6, dtype=np.int64), np.empty(6)  # the sigma monitor's scratch
    errors = np.empty(7 + n if controller == RMRC else 13)
    x = np.empty(2 * n)
    stage = np.empty(2 * n)
    slopes = np.empty((4, n))  # accelerations of the four stages
    rates = np.empty((4, n))  # joint velocities of the four stages
    for i in range(n):
        x[i] = q0[b, i]
        x[n + i] = q_dot0[b, i]
    h = lift_signs[b]
    violation = 0.0
    limit_at = np.nan
    sigma = np.inf if monitor_sigma else np.nan
    diverged_at = np.nan
    half = 0.5 * step
    invariance_on = lyapunov[0] != 0.0
    decay_on = lyapunov[2] != 0.0
    rate = lyapunov[4]
    position_on = lyapunov[5] != 0.0
    orientation_on = lyapunov[6] != 0.0
    v0 = rise = rise_at = first_rise_at = np.nan
    rise_tolerance = lyapunov[7]
    decay0 = excess = excess_at = np.nan
    links = np.empty((5, n, 3))
    tau = np.empty(n)
    limited = False
    for i in range(n):
        if effort[i] > 0.0 and np.isfinite(effort[i]):
            limited = True
    torque = 0.0 if monitor_torque and limited else np.nan
    torque_joint = -1.0
    torque_at = torque_peak_at = torque_value = np.nan
    speed_on = False
    for i in range(n):
        if speed_limit[i] > 0.0 and np.isfinite(speed_limit[i]):
            speed_on = True
    speed_ratio = 0.0 if speed_on else np.nan  # max_t max_i |q_dot_i| / speed_limit_i
    speed_joint = -1.0
    speed_at = speed_value = speed_exceeded_at = np.nan
    margin_on = False
    for i in range(n):
        if np.isfinite(lower[i]) or np.isfinite(upper[i]):
            margin_on = True
    worst_beyond = -np.inf if margin_on else np.nan  # max_t max_i (lower - q, q - upper)
    margin_joint = -1.0
    margin_at = margin_value = np.nan
    sigma0 = sigma_at = np.nan
    for k in range(steps + 1):
        # Monitors at the grid point t_k.
        for i in range(n):
            beyond = max(lower[i] - x[i], x[i] - upper[i])
            if beyond > 0.0 and np.isnan(limit_at):
                limit_at = k * step
            violation = max(violation, beyond)
            if margin_on and beyond > worst_beyond:
                worst_beyond, margin_joint, margin_at = beyond, float(i), k * step
                margin_value = x[i]
        if speed_on:
            for i in range(n):
                if speed_limit[i] > 0.0 and np.isfinite(speed_limit[i]):
                    ratio = abs(x[n + i]) / speed_limit[i]
                    if ratio > speed_ratio:
                        speed_ratio, speed_joint, speed_at = ratio, float(i), k * step
                        speed_value = x[n + i]
                    over = abs(x[n + i]) - speed_limit[i] > speed_tolerance
                    if over and np.isnan(speed_exceeded_at):
                        speed_exceeded_at = k * step
        if record:
            for i in range(2 * n):
                trace[b, k, i] = x[i]
        finite = True
        speed = 0.0
        for i in range(2 * n):
            if not np.isfinite(x[i]):
                finite = False
        for i in range(n):
            speed = max(speed, abs(x[n + i]))
        if not finite or speed > max_joint_speed:
            diverged_at = k * step
            if monitor_sigma:
                # Where the joints are still finite, sigma_min there says why (a start exactly
                # at a singularity commands a non-finite joint speed at t = 0).
                q_finite = True
                for i in range(n):
                    if not np.isfinite(x[i]):
                        q_finite = False
                if q_finite:
                    jacobian_into(x[:n], op, oq, axes, revolute, tp, tq, frames, pose, jac)
                    value = _sigma_min_of_gram(_gram_into(jac, r0, r1, mats[0]), r1 - r0)
                    if value < sigma:
                        sigma, sigma_at = value, k * step
                    if k == 0:
                        sigma0 = value
            break
        # Stage 1 at t_k (also gives eta~ for the lift and J for sigma_min).
        _acceleration_into(
            controller, x[:n], x[n:], desired[2 * k], g1, g2, g3, gn, kv, null_damping,
            r0, r1, h, op, oq, axes, revolute, tp, tq, frames, pose, jac, jac_dot, mats,
            vecs, slopes[0], errors,
        )  # fmt: skip
        eta_index = 3 if controller == RMRC else 6
        if hysteresis > 0.0 and h * errors[eta_index] <= -hysteresis:
            h = -h
            _acceleration_into(
                controller, x[:n], x[n:], desired[2 * k], g1, g2, g3, gn, kv,
                null_damping, r0, r1, h, op, oq, axes, revolute, tp, tq, frames, pose,
                jac, jac_dot, mats, vecs, slopes[0], errors,
            )  # fmt: skip
        if monitor_torque:
            # The torque the inverse dynamics commands for a(t_k, x_k), (38) with (52)/(60).
            inverse_dynamics_into(
                x[:n], x[n:], slopes[0], op, oq, axes, revolute, mass, com, inertia,
                reflected, gravity, links, tau,
            )  # fmt: skip
            for i in range(n):
                if effort[i] > 0.0 and np.isfinite(effort[i]):
                    ratio = abs(tau[i]) / effort[i]
                    if ratio > torque:
                        torque, torque_joint = ratio, float(i)
                        torque_peak_at, torque_value = k * step, tau[i]
                    if ratio > 1.0 and np.isnan(torque_at):
                        torque_at = k * step
        if monitor_sigma:
            bound = _sigma_lower_bound(jac, r0, r1, mats[0], mats[1], order, column)  # fills G
            if bound < sigma_exact_below:
                value = _sigma_min_of_gram(mats[0], r1 - r0)
            else:
                value = bound
            if k == 0:
                sigma0 = value
            if value < sigma:
                sigma, sigma_at = value, k * step
        if invariance_on:
            value = _lyapunov(
                controller, errors, h, lyapunov[1], position_on, orientation_on, kpo_inverse
            )
            if k == 0:
                v0, rise, rise_at = value, -np.inf, 0.0
            else:
                if value - v0 > rise:
                    rise, rise_at = value - v0, k * step
                if np.isnan(first_rise_at) and value - v0 > rise_tolerance * abs(v0):
                    first_rise_at = k * step
        if decay_on:
            value = _lyapunov(
                controller, errors, h, lyapunov[3], position_on, orientation_on, kpo_inverse
            )
            if k == 0:
                decay0, excess, excess_at = value, -np.inf, 0.0
            elif decay0 > 0.0:
                # V(t) <= V(0) e^{-γ t} is the certificate's claim; the excess is how far
                # a run rises above it, relative to V(0).
                # V below 1e-10 V(0) is round-off, where e^{γ t} would only amplify noise.
                over = max(value - 1e-10 * decay0, 0.0) * np.exp(rate * k * step) / decay0 - 1.0
                if over > excess:
                    excess, excess_at = over, k * step
        if k == steps:
            break  # errors hold those of the final state
        for i in range(n):
            rates[0, i] = x[n + i]
        # Stages 2 and 3 at t_k + h/2, stage 4 at t_k + h.
        for s in range(1, 4):
            scale = half if s < 3 else step
            for i in range(n):
                stage[i] = x[i] + scale * rates[s - 1, i]
                stage[n + i] = x[n + i] + scale * slopes[s - 1, i]
                rates[s, i] = stage[n + i]
            index = 2 * k + 1 if s < 3 else 2 * k + 2
            _acceleration_into(
                controller, stage[:n], stage[n:], desired[index], g1, g2, g3, gn, kv,
                null_damping, r0, r1, h, op, oq, axes, revolute, tp, tq, frames, pose,
                jac, jac_dot, mats, vecs, slopes[s], errors,
            )  # fmt: skip
        sixth = step / 6.0
        for i in range(n):
            x[i] += sixth * (rates[0, i] + 2.0 * rates[1, i] + 2.0 * rates[2, i] + rates[3, i])
            x[n + i] += sixth * (
                slopes[0, i] + 2.0 * slopes[1, i] + 2.0 * slopes[2, i] + slopes[3, i]
            )
    for i in range(n):
        q_out[b, i] = x[i]
        q_dot_out[b, i] = x[n + i]
    h_out[b] = h
    monitors[b, _LIMIT] = violation
    monitors[b, _SIGMA] = sigma
    monitors[b, _DIVERGED_AT] = diverged_at
    monitors[b, _V0], monitors[b, _V_RISE], monitors[b, _V_RISE_AT] = v0, rise, rise_at
    monitors[b, _DECAY0], monitors[b, _DECAY_EXCESS] = decay0, excess
    monitors[b, _DECAY_AT], monitors[b, _LIMIT_AT] = excess_at, limit_at
    monitors[b, _TORQUE], monitors[b, _TORQUE_JOINT] = torque, torque_joint
    monitors[b, _TORQUE_AT] = torque_at
    monitors[b, _V_FIRST_RISE_AT] = first_rise_at
    monitors[b, _TORQUE_PEAK_AT], monitors[b, _TORQUE_VALUE] = torque_peak_at, torque_value
    monitors[b, _SPEED], monitors[b, _SPEED_JOINT] = speed_ratio, speed_joint
    monitors[b, _SPEED_AT], monitors[b, _SPEED_VALUE] = speed_at, speed_value
    monitors[b, _SPEED_EXCEEDED_AT] = speed_exceeded_at
    monitors[b, _MARGIN], monitors[b, _MARGIN_JOINT] = -worst_beyond, margin_joint
    monitors[b, _MARGIN_AT], monitors[b, _MARGIN_VALUE] = margin_at, margin_value
    monitors[b, _SIGMA0], monitors[b, _SIGMA_AT] = sigma0, sigma_at
    if np.isnan(diverged_at):
        if controller == RMRC:
            p_norm = np.sqrt(errors[0] ** 2 + errors[1] ** 2 + errors[2] ** 2)
            eta = errors[3]
            eps_norm = np.sqrt(errors[4] ** 2 + errors[5] ** 2 + errors[6] ** 2)
            vel = 0.0
            for i in range(n):
                vel += errors[7 + i] ** 2
            monitors[b, _VEL_ERR] = np.sqrt(vel)
            monitors[b, _P_ERR_DOT] = np.nan
        else:
            p_norm = np.sqrt(errors[0] ** 2 + errors[1] ** 2 + errors[2] ** 2)
            monitors[b, _P_ERR_DOT] = np.sqrt(errors[3] ** 2 + errors[4] ** 2 + errors[5] ** 2)
            eta = errors[6]
            eps_norm = np.sqrt(errors[7] ** 2 + errors[8] ** 2 + errors[9] ** 2)
            monitors[b, _VEL_ERR] = np.sqrt(errors[10] ** 2 + errors[11] ** 2 + errors[12] ** 2)
        monitors[b, _P_ERR] = p_norm
        monitors[b, _ETA_ERR] = eta
        monitors[b, _EPS_ERR] = eps_norm
    else:
        for c in range(_P_ERR, _DIVERGED_AT):
            monitors[b, c] = np.nan


@njit(cache=True, parallel=True, error_model="numpy")
def rk4_batch(
    controller, g1, g2, g3, gn, kv, null_damping, r0, r1, op, oq, axes, revolute, tp, tq,
    desired, step, q0, q_dot0, lift_signs, hysteresis, lower, upper, max_joint_speed,
    monitor_sigma, sigma_exact_below, lyapunov, kpo_inverse, monitor_torque, mass, com,
    inertia, reflected, gravity, effort, speed_limit, speed_tolerance, trace, threads,
):  # fmt: skip
    """Integrate ``q_ddot = a(t, q, q_dot)`` by RK4 from each of ``B`` initial states.

    ``desired`` is (2N + 1, 19): the desired 19-vector at ``t = k step / 2``; the runs take N
    steps. ``q0``, ``q_dot0`` are (B, n), ``lift_signs`` (B,). ``hysteresis <= 0`` keeps each
    run's ``h`` fixed (continuous lift). ``lyapunov`` (:data:`LYAPUNOV_SIZE`) and
    ``kpo_inverse`` (3, 3; the RAC's ``Kpo^-1``) set the Lyapunov monitors: the largest rise of
    ``V`` above its initial value (invariance of a sublevel set) and the largest excess of
    ``V(t) e^{γ t} / V(0)`` over 1 (a certified decay rate γ). ``trace`` is (B, N + 1, 2n) to
    record the state at every grid point, or (B, 0, 2n) to record nothing. ``threads`` is the
    number of chunks the runs are split into (``launch_worker_threads()``; passed in so the
    kernel can be cached).

    Returns ``(q, q_dot, lift_signs, monitors)``: final states (B, n), final ``h`` (B,), and
    (B, 19) monitors ``[max joint-limit violation, min sigma_min (nan if not monitored),
    |p~|, eta~, |eps~|, |v~| (RMRC) or |w~| (RAC), |p~_dot| (RAC; nan for RMRC),
    time of divergence (nan if none), V(0), max rise of V, its time, V_c(0), max decay
    excess, its time, first time beyond a joint limit, max |tau_i| / effort_i, its joint, first
    time above 1, first time V rose by more than the tolerance, time of the torque maximum,
    tau_i there, max |q_dot_i| / speed_limit_i, its joint, its time, q_dot_i there, first time
    |q_dot_i| exceeds its limit by more than ``speed_tolerance``, smallest margin
    min(q_i - lower_i, upper_i - q_i), its joint, its time, q_i there, sigma_min at t = 0, time
    of the smallest sigma_min]`` (the errors at the final state; the Lyapunov entries nan when
    off; the speed and margin entries nan where no joint has such a limit). The joint
    positions and speeds are monitored at every grid point, before the divergence check.
    With ``monitor_torque`` the inverse dynamics
    (:mod:`qverify.kernels.dynamics`, the arrays of
    :func:`~qverify.kernels.dynamics.dynamics_pack`) give the torque the law commands at every
    grid point, against ``effort`` (n; inf or 0 where a joint has no limit).
    """
    batch, n = q0.shape
    q_out = np.empty((batch, n))
    q_dot_out = np.empty((batch, n))
    h_out = np.empty(batch)
    monitors = np.empty((batch, _MONITORS))
    # One chunk per thread, each with its own copies of the read-only inputs: runs that share
    # an array contend for its reference count across cores, which halved throughput.
    chunks = max(1, min(batch, threads))
    for c in prange(chunks):
        g1c, g2c, g3c, gnc = g1.copy(), g2.copy(), g3.copy(), gn.copy()
        opc, oqc, axc, rvc, tpc, tqc = (
            op.copy(),
            oq.copy(),
            axes.copy(),
            revolute.copy(),
            tp.copy(),
            tq.copy(),
        )
        desired_c, lower_c, upper_c = desired.copy(), lower.copy(), upper.copy()
        lyapunov_c, kpo_inverse_c = lyapunov.copy(), kpo_inverse.copy()
        mass_c, com_c, inertia_c = mass.copy(), com.copy(), inertia.copy()
        reflected_c, gravity_c, effort_c = reflected.copy(), gravity.copy(), effort.copy()
        speed_limit_c = speed_limit.copy()
        for b in range(c, batch, chunks):
            _run(
                b, controller, g1c, g2c, g3c, gnc, kv, null_damping, r0, r1, opc, oqc, axc,
                rvc, tpc, tqc, desired_c, step, q0, q_dot0, lift_signs, hysteresis, lower_c,
                upper_c, max_joint_speed, monitor_sigma, sigma_exact_below, lyapunov_c,
                kpo_inverse_c, monitor_torque, mass_c, com_c, inertia_c, reflected_c,
                gravity_c, effort_c, speed_limit_c, speed_tolerance, trace, q_out, q_dot_out,
                h_out, monitors,
            )  # fmt: skip
    return q_out, q_dot_out, h_out, monitors


# ----------------------------------------------------------------------------- Python side
def desired_grid(trajectory: Trajectory, duration: float, step: float) -> np.ndarray:
    """The desired 19-vectors ``[p, p_dot, p_ddot, xi, w, w_dot]`` at ``t = k step / 2``,
    ``k = 0 .. 2N`` with ``N = duration / step`` (which must be a whole number), shape
    (2N + 1, 19), by :meth:`Trajectory.evaluate`."""
    steps = _step_count(duration, step)
    t = np.arange(2 * steps + 1) * (0.5 * step)
    state = trajectory.evaluate(t)
    return np.ascontiguousarray(
        np.concatenate([state.p, state.p_dot, state.p_ddot, state.xi, state.w, state.w_dot], axis=1)
    )


def _step_count(duration: float, step: float) -> int:
    if not (np.isfinite(duration) and duration > 0 and np.isfinite(step) and step > 0):
        raise ModelError(
            f"duration, step: expected positive numbers of seconds, found {duration}, {step}"
        )
    steps = round(duration / step)
    if abs(steps * step - duration) > 1e-9 * max(1.0, duration) or steps < 1:
        raise ModelError(
            f"step: expected a divisor of duration {duration} s, found {step} s "
            f"(try {duration / max(1, ceil(duration / step)):.6g} s)"
        )
    return steps


@dataclass(frozen=True)
class LyapunovMonitor:
    """What :func:`simulate_batch` watches along each run (Section 5 of the paper).

    ``invariance_parameter``: the α (RMRC) or β (RAC) of a certified sublevel set; the run
    reports how far ``V`` rises above ``V(0)``. ``decay_parameter`` and ``decay_rate``: a
    certified ``V(t) <= V(0) e^{-γ t}`` (:mod:`qverify.proofs.decay`); the run reports the
    excess of ``V(t) e^{γ t} / V(0)`` over 1. The RAC's functions are those of its orientation
    loop (``kpo`` needed); its position loop is linear and is judged by convergence.
    """

    controller: str
    task: str = "pose"
    invariance_parameter: float | None = None
    decay_parameter: float | None = None
    decay_rate: float = 0.0
    kpo: np.ndarray | None = None
    rise_tolerance: float = 1e-7  # relative rise of V above V(0) whose first time is reported

    def packed(self) -> tuple[np.ndarray, np.ndarray]:
        vector = np.zeros(LYAPUNOV_SIZE)
        if self.invariance_parameter is not None:
            vector[0], vector[1] = 1.0, float(self.invariance_parameter)
        if self.decay_parameter is not None:
            vector[2], vector[3] = 1.0, float(self.decay_parameter)
            vector[4] = float(self.decay_rate)
        vector[5] = float(self.task != "orientation")
        vector[6] = float(self.task != "position")
        vector[7] = float(self.rise_tolerance)
        kpo_inverse = np.eye(3)
        if self.controller == "rac":
            if self.task == "position":
                vector[0] = vector[2] = 0.0  # no orientation loop, no V_o
            elif self.kpo is None:
                raise ModelError("LyapunovMonitor: the RAC's V_o needs kpo (3, 3)")
            else:
                kpo_inverse = np.linalg.inv(np.asarray(self.kpo, dtype=float))
        return vector, np.ascontiguousarray(kpo_inverse)


_NO_LYAPUNOV = (np.zeros(LYAPUNOV_SIZE), np.eye(3))


@dataclass(frozen=True)
class BatchResult:
    """Final states and per-run monitors of :func:`simulate_batch` (``B`` runs)."""

    q: np.ndarray  # (B, n) final joint positions
    q_dot: np.ndarray  # (B, n) final joint velocities
    lift_sign: np.ndarray  # (B,) final h
    joint_limit_violation: np.ndarray  # (B,) max over the grid of max_i (lower - q, q - upper)+
    sigma_min: np.ndarray  # (B,) min over the grid of sigma_min(J_task); nan if not monitored
    p_err: np.ndarray  # (B,) |p~| at the end
    eta_err: np.ndarray  # (B,) eta~ at the end
    eps_err: np.ndarray  # (B,) |eps~| at the end
    velocity_err: np.ndarray  # (B,) |v~| (RMRC) or |w~| (RAC) at the end
    p_err_dot: np.ndarray  # (B,) |p~_dot| at the end (RAC; nan for RMRC)
    diverged_at: np.ndarray  # (B,) time (s) the run was stopped as diverging; nan if not
    t: np.ndarray  # (N + 1,) the grid
    trace: np.ndarray | None  # (B, N + 1, 2n) states [q, q_dot] on the grid, if recorded
    joint_limit_at: np.ndarray | None = None  # (B,) first time beyond a limit; nan if never
    v0: np.ndarray | None = None  # (B,) V(0) of the invariance monitor (nan if off)
    v_rise: np.ndarray | None = None  # (B,) max_t V(t) - V(0)
    v_rise_at: np.ndarray | None = None  # (B,) when
    v_first_rise_at: np.ndarray | None = None  # (B,) first time the rise exceeds its tolerance
    decay_v0: np.ndarray | None = None  # (B,) V_c(0) of the decay monitor (nan if off)
    decay_excess: np.ndarray | None = None  # (B,) max_t V_c(t) e^{γ t} / V_c(0) - 1
    decay_excess_at: np.ndarray | None = None  # (B,) when
    torque_ratio: np.ndarray | None = None  # (B,) max_t max_i |tau_i| / effort_i (nan if off)
    torque_joint: np.ndarray | None = None  # (B,) the joint of that maximum (-1: none)
    torque_exceeded_at: np.ndarray | None = None  # (B,) first time above 1; nan if never
    torque_peak_at: np.ndarray | None = None  # (B,) time of the torque maximum
    torque_value: np.ndarray | None = None  # (B,) tau of that joint there (N m or N)
    speed_ratio: np.ndarray | None = None  # (B,) max_t max_i |q_dot_i| / speed_limit_i (nan:
    #                                        no joint has a speed limit)
    speed_joint: np.ndarray | None = None  # (B,) the joint of that maximum (-1: none)
    speed_at: np.ndarray | None = None  # (B,) its time
    speed_value: np.ndarray | None = None  # (B,) q_dot of that joint there
    speed_exceeded_at: np.ndarray | None = None  # (B,) first time beyond a speed limit (by more
    #                                              than the tolerance); nan if never
    joint_margin: np.ndarray | None = None  # (B,) min_t min_i (q_i - lower_i, upper_i - q_i);
    #                                         negative beyond a limit, nan with no limits
    margin_joint: np.ndarray | None = None  # (B,) the joint of that minimum (-1: none)
    margin_at: np.ndarray | None = None  # (B,) its time
    margin_value: np.ndarray | None = None  # (B,) q of that joint there
    sigma_min_start: np.ndarray | None = None  # (B,) sigma_min at t = 0 (nan if not monitored)
    sigma_min_at: np.ndarray | None = None  # (B,) time of the smallest sigma_min

    @property
    def diverged(self) -> np.ndarray:
        return ~np.isnan(self.diverged_at)


def simulate_batch(
    chain: SerialChain | CompiledChain,
    controller: str,
    gains: RmrcGains | RacGains,
    trajectory: Trajectory,
    q0,
    q_dot0,
    duration: float,
    step: float = 1e-3,
    *,
    task: str = "pose",
    lift_signs=None,
    hysteresis: float | None = None,
    joint_lower=None,
    joint_upper=None,
    max_joint_speed: float = 100.0,
    monitor_sigma: bool = False,
    sigma_exact_below: float = np.inf,
    monitor_torque: bool = False,
    record: bool = False,
    lyapunov: LyapunovMonitor | None = None,
    velocity_limits=None,
    velocity_tolerance: float = 1e-9,
) -> BatchResult:
    """Run :func:`rk4_batch` from ``B`` initial states ``(q0, q_dot0)``, each (B, n) or (n,).

    ``controller`` is ``rmrc`` or ``rac``; ``lift_signs`` defaults to ``+1`` for every run;
    ``hysteresis`` (in (0, 1)) turns on the hybrid lift. The joint limits default to the
    chain's. The desired trajectory is sampled at ``t = k step / 2`` from ``t = 0``, as the
    Drake simulation's trajectory source is. ``lyapunov`` turns on the Lyapunov monitors.
    ``monitor_torque`` computes the commanded torque at every grid point (the arm's effort
    limits; ``torque_ratio``). With ``monitor_sigma``, ``sigma_min`` is exact wherever a cheap
    lower bound (:func:`_sigma_lower_bound`) is below ``sigma_exact_below`` (default:
    everywhere), and that lower bound elsewhere: so it is exact whenever it is below
    ``sigma_exact_below``. ``velocity_limits`` (n; inf where a joint has none) default to
    the chain's; ``speed_exceeded_at`` is the first grid time a joint speed exceeds its limit
    by more than ``velocity_tolerance`` (rad/s or m/s).
    """
    compiled = chain if isinstance(chain, CompiledChain) else compiled_chain(chain)
    source = compiled.source
    n = compiled.dof
    if controller not in ("rmrc", "rac"):
        raise ModelError(f"controller: expected 'rmrc' or 'rac', found {controller!r}")
    if (controller == "rmrc") != isinstance(gains, RmrcGains):
        raise ModelError(f"gains: controller {controller!r} got {type(gains).__name__}")
    q0 = np.ascontiguousarray(np.atleast_2d(np.asarray(q0, dtype=np.float64)))
    q_dot0 = np.ascontiguousarray(np.atleast_2d(np.asarray(q_dot0, dtype=np.float64)))
    if q0.ndim != 2 or q0.shape[1] != n or q_dot0.shape != q0.shape:
        raise ShapeError(
            f"q0, q_dot0: expected two arrays of shape (B, {n}), found {q0.shape}, {q_dot0.shape}"
        )
    batch = q0.shape[0]
    signs = np.ones(batch) if lift_signs is None else np.asarray(lift_signs, dtype=np.float64)
    signs = np.ascontiguousarray(np.broadcast_to(signs, (batch,)))
    lower = source.lower_limits if joint_lower is None else np.asarray(joint_lower, float)
    upper = source.upper_limits if joint_upper is None else np.asarray(joint_upper, float)
    start, stop = task_range(task)
    if stop - start > n:
        raise ModelError(
            f"task: {task!r} needs {stop - start} rows but arm {compiled.name!r} has {n} joints"
        )
    code, g1, g2, g3, gn, kv, null = gain_pack(gains, n, task)
    desired = desired_grid(trajectory, duration, step)
    steps = (desired.shape[0] - 1) // 2
    trace = np.empty((batch, steps + 1 if record else 0, 2 * n))
    lyapunov_vector, kpo_inverse = _NO_LYAPUNOV if lyapunov is None else lyapunov.packed()
    mass, com, inertia, reflected, gravity = dynamics_pack(source)
    effort = np.ascontiguousarray(source.effort_limits, dtype=float)
    speed_limit = source.velocity_limits if velocity_limits is None else velocity_limits
    speed_limit = np.ascontiguousarray(np.broadcast_to(np.asarray(speed_limit, float), (n,)))
    if not (np.isfinite(velocity_tolerance) and velocity_tolerance >= 0.0):
        raise ModelError(
            f"velocity_tolerance: expected a non-negative number, found {velocity_tolerance}"
        )
    threads = launch_worker_threads()
    q = np.empty((batch, n))
    q_dot = np.empty((batch, n))
    h = np.empty(batch)
    monitors = np.empty((batch, _MONITORS))
    per_call = RUNS_PER_THREAD_PER_CALL * threads
    for first in range(0, batch, per_call):  # Ctrl-C waits for one call (see signals_held)
        part = slice(first, min(batch, first + per_call))
        q[part], q_dot[part], h[part], monitors[part] = rk4_batch(
            code, g1, g2, g3, gn, kv, null, start, stop, *compiled.arrays, desired, float(step),
            q0[part], q_dot0[part], signs[part], float(hysteresis or 0.0),
            np.ascontiguousarray(lower, dtype=float), np.ascontiguousarray(upper, dtype=float),
            float(max_joint_speed), bool(monitor_sigma), float(sigma_exact_below),
            lyapunov_vector, kpo_inverse, bool(monitor_torque), mass, com, inertia, reflected,
            gravity, effort, speed_limit, float(velocity_tolerance), trace[part], threads,
        )  # fmt: skip
    return BatchResult(
        q=q,
        q_dot=q_dot,
        lift_sign=h,
        joint_limit_violation=np.maximum(monitors[:, _LIMIT], 0.0),
        sigma_min=monitors[:, _SIGMA],
        p_err=monitors[:, _P_ERR],
        eta_err=monitors[:, _ETA_ERR],
        eps_err=monitors[:, _EPS_ERR],
        velocity_err=monitors[:, _VEL_ERR],
        p_err_dot=monitors[:, _P_ERR_DOT],
        diverged_at=monitors[:, _DIVERGED_AT],
        t=np.arange(steps + 1) * float(step),
        trace=trace if record else None,
        joint_limit_at=monitors[:, _LIMIT_AT],
        v0=monitors[:, _V0],
        v_rise=monitors[:, _V_RISE],
        v_rise_at=monitors[:, _V_RISE_AT],
        v_first_rise_at=monitors[:, _V_FIRST_RISE_AT],
        decay_v0=monitors[:, _DECAY0],
        decay_excess=monitors[:, _DECAY_EXCESS],
        decay_excess_at=monitors[:, _DECAY_AT],
        torque_ratio=monitors[:, _TORQUE],
        torque_joint=monitors[:, _TORQUE_JOINT],
        torque_exceeded_at=monitors[:, _TORQUE_AT],
        torque_peak_at=monitors[:, _TORQUE_PEAK_AT],
        torque_value=monitors[:, _TORQUE_VALUE],
        speed_ratio=monitors[:, _SPEED],
        speed_joint=monitors[:, _SPEED_JOINT],
        speed_at=monitors[:, _SPEED_AT],
        speed_value=monitors[:, _SPEED_VALUE],
        speed_exceeded_at=monitors[:, _SPEED_EXCEEDED_AT],
        joint_margin=monitors[:, _MARGIN],
        margin_joint=monitors[:, _MARGIN_JOINT],
        margin_at=monitors[:, _MARGIN_AT],
        margin_value=monitors[:, _MARGIN_VALUE],
        sigma_min_start=monitors[:, _SIGMA0],
        sigma_min_at=monitors[:, _SIGMA_AT],
    )

# Signals wait for these parallel kernels (see qverify.kernels.signals_held).
rk4_batch = signals_held(rk4_batch)
