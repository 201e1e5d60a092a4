"""Batched placement of initial errors: joint states ``(q0, q_dot0)`` realising task errors.

A start is given by its errors at ``t = 0``: ``p~`` (m), an orientation error of angle ``θ``
about a unit axis ``u`` (``xi~ = [cos(θ/2), sin(θ/2) u]``, Section 4, so ``θ`` up to 2π
tells apart the two ends of the double cover) and a joint-velocity error ``δq_dot``. With
``xi~ = xi_d ⊗ xi^*`` (46), the tool must reach ``xi = xi~^* ⊗ xi_d`` *on the chain's
continuous lift*, so the angle is reached by continuation: ``θ`` (and ``p~``) are stepped from
zero in pieces of at most :data:`CONTINUATION_STEP` (5°, and 1 cm), as
:func:`qverify.inverse_kinematics.solve_ik_continuation` does, each solved by Gauss-Newton
``q += J_t^+ e`` on the task rows and projected onto the joint limits, from the nominal start
``q_seed`` (zero error). Every run of :func:`place_batch` reports its final residual; a start
that the limits or a singularity block is left with a large residual for the caller to drop.

The velocity follows as in :func:`qverify.systems.simulation.initial_state_from_error`:
``q_dot0 = v_d(q0) - δq_dot`` for the RMRC (``v_d = J^+ u`` of (50), so ``v~ = δq_dot``
exactly) and ``q_dot0 = J_t^+ x_d_dot - δq_dot`` for the RAC.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from qverify.kernels import signals_held
from qverify.kernels.control import RMRC, _rmrc_into, _scratch, _task_matrix, _task_solve
from qverify.kernels.kinematics import _kinematics_into

__all__ = ["CONTINUATION_STEP", "place_batch", "nominal_velocity_batch"]

CONTINUATION_STEP = np.radians(5.0)  # rad of orientation error per continuation piece
POSITION_STEP = 0.01  # m of position error per piece
_NEWTON_ITERATIONS = 12


@njit(cache=True, error_model="numpy")
def _place_one(
    q, desired, p_err, angle, axis, r0, r1, lower, upper, op, oq, axes, revolute, tp, tq,
    frames, pose, jac, mats, vecs,
):  # fmt: skip
    """Continuation + Gauss-Newton for one start, in place on ``q``; returns the residual."""
    n = q.shape[0]
    m = r1 - r0
    gram, lu = mats[0], mats[1]
    rhs, y, step = vecs[0], vecs[1], vecs[2]
    error = np.empty(6)
    distance = np.sqrt(p_err[0] ** 2 + p_err[1] ** 2 + p_err[2] ** 2)
    pieces = max(
        1, int(np.ceil(angle / CONTINUATION_STEP)), int(np.ceil(distance / POSITION_STEP))
    )
    ed, xd, yd, zd = desired[9], desired[10], desired[11], desired[12]
    residual = np.inf
    for piece in range(1, pieces + 1):
        fraction = piece / pieces
        half = 0.5 * fraction * angle
        # xi_target = xi~^* ⊗ xi_d with xi~^* = [cos, -sin u].
        c, s = np.cos(half), np.sin(half)
        aw, ax, ay, az = c, -s * axis[0], -s * axis[1], -s * axis[2]
        tw = aw * ed - ax * xd - ay * yd - az * zd
        tx = aw * xd + ax * ed + ay * zd - az * yd
        ty = aw * yd - ax * zd + ay * ed + az * xd
        tz = aw * zd + ax * yd - ay * xd + az * ed
        for _ in range(_NEWTON_ITERATIONS):
            _kinematics_into(
                q, q, n + 1, op, oq, axes, revolute, tp, tq, frames[0], frames[1], pose, jac,
                jac, False,
            )  # fmt: skip
            for k in range(3):
                error[k] = desired[k] - fraction * p_err[k] - pose[k]
            # e = xi_target ⊗ xi^*: its vector part, doubled, is the base-frame rotation
            # still to make (small once the continuation keeps e's scalar part near 1).
            w, x, yq, z = pose[3], pose[4], pose[5], pose[6]
            ew = tw * w + tx * x + ty * yq + tz * z
            ex = -tw * x + tx * w - ty * z + tz * yq
            ey = -tw * yq + ty * w - tz * x + tx * z
            ez = -tw * z + tz * w - tx * yq + ty * x
            sign = 1.0 if ew >= 0.0 else -1.0
            error[3], error[4], error[5] = 2.0 * sign * ex, 2.0 * sign * ey, 2.0 * sign * ez
            residual = 0.0
            for i in range(m):
                rhs[i] = error[r0 + i]
                residual = max(residual, abs(rhs[i]))
            if ew < 0.0 and r1 > 3:
                residual = np.inf  # on the other sheet of the cover: not this start
            if residual < 1e-13:
                break
            _task_matrix(jac, r0, m, gram)
            _task_solve(jac, r0, m, gram, rhs, lu, y, step)
            for j in range(n):
                q[j] = min(max(q[j] + step[j], lower[j]), upper[j])
    return residual


@njit(cache=True, parallel=True, error_model="numpy")
def place_batch(
    q_seed, desired, p_err, angle, axis, r0, r1, lower, upper, op, oq, axes, revolute, tp, tq,
):  # fmt: skip
    """Joint positions (B, n) realising the errors ``p_err`` (B, 3), ``angle`` (B,) and
    ``axis`` (B, 3) at the desired 19-vector ``desired``, and each start's residual (B,)."""
    batch = p_err.shape[0]
    n = q_seed.shape[0]
    q_out = np.empty((batch, n))
    residual = np.empty(batch)
    for b in prange(batch):
        frames = np.empty((2, n, 3))
        pose = np.empty(7)
        jac = np.empty((6, n))
        mats, vecs = _scratch(n)
        q = q_seed.copy()
        residual[b] = _place_one(
            q, desired, p_err[b], angle[b], axis[b], r0, r1, lower, upper, op, oq, axes,
            revolute, tp, tq, frames, pose, jac, mats, vecs,
        )  # fmt: skip
        for j in range(n):
            q_out[b, j] = q[j]
    return q_out, residual


@njit(cache=True, parallel=True, error_model="numpy")
def nominal_velocity_batch(
    controller, q0, desired, g1, g2, r0, r1, op, oq, axes, revolute, tp, tq, lift_signs,
):  # fmt: skip
    """The zero-velocity-error joint velocity at each ``q0`` (B, n): ``v_d = J^+ u`` (50)
    for the RMRC (``g1 = Kp``, ``g2 = Ko``; ``u`` with the run's initial lift sign
    ``lift_signs`` (B,)), ``J_t^+ x_d_dot`` for the RAC."""
    batch, n = q0.shape
    out = np.empty((batch, n))
    for b in prange(batch):
        frames = np.empty((2, n, 3))
        pose = np.empty(7)
        jac = np.empty((6, n))
        jac_dot = np.zeros((6, n))
        mats, vecs = _scratch(n)
        zero = np.zeros(n)
        q = q0[b].copy()
        _kinematics_into(
            q, zero, n + 1, op, oq, axes, revolute, tp, tq, frames[0], frames[1], pose, jac,
            jac_dot, False,
        )  # fmt: skip
        if controller == RMRC:
            acc = np.empty(n)
            errors = np.empty(7 + n)
            _rmrc_into(
                pose, jac, jac_dot, zero, desired, g1, g2, np.eye(n), r0, r1, lift_signs[b],
                mats, vecs, acc, errors,
            )  # fmt: skip
            for j in range(n):
                out[b, j] = errors[7 + j]  # v~ = v_d - 0
        else:
            m = r1 - r0
            rhs = np.empty(6)
            for k in range(3):
                rhs[k] = desired[3 + k]
                rhs[3 + k] = desired[13 + k]
            task = np.empty(6)
            for i in range(m):
                task[i] = rhs[r0 + i]
            y = np.empty(6)
            result = np.empty(n)
            _task_matrix(jac, r0, m, mats[0])
            _task_solve(jac, r0, m, mats[0], task, mats[1], y, result)
            for j in range(n):
                out[b, j] = result[j]
    return out

# Signals wait for these parallel kernels (see qverify.kernels.signals_held).
place_batch = signals_held(place_batch)
nominal_velocity_batch = signals_held(nominal_velocity_batch)
