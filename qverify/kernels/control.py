"""Compiled task-space control laws of Campa & Camarillo (2008), Section 5.

* RMRC with its inverse-dynamics velocity loop: Eqs. (50), (52), (53) and the corrected (54).
* Resolved acceleration control (RAC): the corrected Eq. (60), with the self-motion damping
  ``-(I - J^+ J) Kn q_dot`` of a redundant arm (our extension).

The readable reference is :mod:`qverify.control_laws` (:func:`~qverify.control_laws.rmrc_control`,
:func:`~qverify.control_laws.rac_control`); these kernels mirror it and
``tests/test_kernels.py`` holds them to it. Each returns the commanded joint acceleration
``a``; the torque is ``tau = M(q) a + C(q, q_dot) q_dot + g(q)`` (38), so under ideal inverse
dynamics ``q_ddot = a``.

CONVENTIONS: quaternions wxyz; angular velocities in the base frame; ``J = [J_p; J_o]``
(paper order). The desired state is the 19-vector ``[p, p_dot, p_ddot, xi, w, w_dot]`` of
:meth:`qverify.control_laws.DesiredSample.from_vector`. A task is its row range of ``J``:
``pose`` 0:6, ``position`` 0:3, ``orientation`` 3:6 (:func:`task_range`). ``lift_sign`` is the
hybrid lift's ``h ∈ {+1, -1}`` (Mayhew, Sanfelice & Teel, IEEE TAC 56(11), 2011): the laws use
``h eps~`` in place of ``eps~``. ``J^+`` is ``J^{-1}`` for a square task Jacobian and
``J^T (J J^T)^{-1}`` with more joints than task rows, so ``J J^+ = I`` (Section 3.2); both are
applied by Gaussian elimination with partial pivoting, never by forming an inverse.

For the Drake LeafSystems (:mod:`qverify.systems.controllers`): :func:`controller_output_into`
(state in; kinematics and law in one call, packed arguments, written in place) and
:func:`desired_state_into` (the desired 19-vector of a geodesic/quintic trajectory), with their
packers :func:`controller_pack` and :func:`desired_pack`.

Error vectors, in the layout of the Drake controllers' ``errors`` port (without ``h``):
RMRC ``[p~ (3), eta~, eps~ (3), v~ (n)]``; RAC ``[p~ (3), p~_dot (3), eta~, eps~ (3), w~ (3)]``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from qverify.gains import RacGains, RmrcGains
from qverify.kernels.kinematics import _kinematics_into
from qverify.kinematics import SerialChain, task_rows

__all__ = [
    "RAC",
    "RMRC",
    "closed_loop_acceleration",
    "controller_output_into",
    "controller_pack",
    "desired_pack",
    "desired_state_into",
    "gain_pack",
    "rac",
    "rmrc",
    "task_range",
]

RMRC = 0
RAC = 1
CONTROLLER_CODES = {"rmrc": RMRC, "rac": RAC}


def task_range(task: str) -> tuple[int, int]:
    """``(start, stop)`` rows of ``J = [J_p; J_o]``: ``pose``, ``position`` or ``orientation``."""
    rows = task_rows(task)
    return rows.start, rows.stop


# ----------------------------------------------------------------------- small linear algebra
@njit(cache=True, error_model="numpy")
def _factor(a, m, lu, pivots):
    """LU of ``a[:m, :m]`` with partial pivoting into ``lu``: the multipliers below the
    diagonal, the row swapped in at step k in ``pivots[k]`` (as a float). A zero pivot makes
    :func:`_substitute` give non-finite values, which the divergence monitor reports."""
    for i in range(m):
        for j in range(m):
            lu[i, j] = a[i, j]
    for k in range(m):
        pivot = k
        best = abs(lu[k, k])
        for i in range(k + 1, m):
            if abs(lu[i, k]) > best:
                best = abs(lu[i, k])
                pivot = i
        pivots[k] = pivot
        if pivot != k:
            for j in range(k, m):  # columns left of k keep their multipliers in place
                lu[k, j], lu[pivot, j] = lu[pivot, j], lu[k, j]
        for i in range(k + 1, m):
            factor = lu[i, k] / lu[k, k]
            lu[i, k] = factor
            for j in range(k + 1, m):
                lu[i, j] -= factor * lu[k, j]


@njit(cache=True, error_model="numpy")
def _substitute(lu, m, pivots, b, x):
    """``x[:m] = a^{-1} b[:m]`` from :func:`_factor`'s ``lu`` and ``pivots``: the swaps and
    eliminations in the order the factorisation made them, so the result is bit for bit
    that of eliminating ``b`` alongside ``a``."""
    for i in range(m):
        x[i] = b[i]
    for k in range(m):
        pivot = int(pivots[k])
        if pivot != k:
            x[k], x[pivot] = x[pivot], x[k]
        for i in range(k + 1, m):
            x[i] -= lu[i, k] * x[k]
    for k in range(m - 1, -1, -1):
        total = x[k]
        for j in range(k + 1, m):
            total -= lu[k, j] * x[j]
        x[k] = total / lu[k, k]


@njit(cache=True, error_model="numpy")
def _solve(a, m, b, lu, x):
    """``x[:m] = a[:m, :m]^{-1} b[:m]`` by Gaussian elimination with partial pivoting
    (:func:`_factor` then :func:`_substitute`). ``lu`` (at least m × m) is scratch."""
    pivots = np.empty(m)
    _factor(a, m, lu, pivots)
    _substitute(lu, m, pivots, b, x)


@njit(cache=True, error_model="numpy")
def _task_matrix(jac, r0, m, gram):
    """The m × m matrix the task solve eliminates: ``J_t`` (square) or ``J_t J_t^T``."""
    n = jac.shape[1]
    if m == n:
        for i in range(m):
            for j in range(m):
                gram[i, j] = jac[r0 + i, j]
    else:
        for i in range(m):
            for j in range(i, m):
                total = 0.0
                for k in range(n):
                    total += jac[r0 + i, k] * jac[r0 + j, k]
                gram[i, j] = total
                gram[j, i] = total


@njit(cache=True, error_model="numpy")
def _task_factor(jac, r0, m, gram, lu, pivots):
    """Form the task matrix (:func:`_task_matrix`) and factor it, for :func:`_task_apply`."""
    _task_matrix(jac, r0, m, gram)
    _factor(gram, m, lu, pivots)


@njit(cache=True, error_model="numpy")
def _task_apply(jac, r0, m, lu, pivots, rhs, y, out):
    """``out = J_t^+ rhs`` (n,) from :func:`_task_factor`'s factors."""
    n = jac.shape[1]
    if m == n:
        _substitute(lu, m, pivots, rhs, out)
        return
    _substitute(lu, m, pivots, rhs, y)
    for j in range(n):
        total = 0.0
        for i in range(m):
            total += jac[r0 + i, j] * y[i]
        out[j] = total


@njit(cache=True, error_model="numpy")
def _task_solve(jac, r0, m, gram, rhs, lu, y, out):
    """``out = J_t^+ rhs`` (n,) for the task rows ``J_t = J[r0:r0+m]`` (``gram`` already holds
    :func:`_task_matrix`); one factorisation per call."""
    pivots = np.empty(m)
    _factor(gram, m, lu, pivots)
    _task_apply(jac, r0, m, lu, pivots, rhs, y, out)


@njit(cache=True, error_model="numpy")
def _twist(jac, q_dot):
    """``J q_dot = [v; w]`` as six scalars (the tool's linear and angular velocity)."""
    lin0 = lin1 = lin2 = w0 = w1 = w2 = 0.0
    for j in range(jac.shape[1]):
        lin0 += jac[0, j] * q_dot[j]
        lin1 += jac[1, j] * q_dot[j]
        lin2 += jac[2, j] * q_dot[j]
        w0 += jac[3, j] * q_dot[j]
        w1 += jac[4, j] * q_dot[j]
        w2 += jac[5, j] * q_dot[j]
    return lin0, lin1, lin2, w0, w1, w2


@njit(cache=True, error_model="numpy")
def _orientation_error(desired, pose):
    """``eta~, eps~`` of ``xi~ = xi_d ⊗ xi^*`` (46): ``eta~ = eta_d eta + eps_d^T eps``,
    ``eps~ = eta eps_d - eta_d eps - S(eps_d) eps``."""
    ed, xd, yd, zd = desired[9], desired[10], desired[11], desired[12]
    e, x, y, z = pose[3], pose[4], pose[5], pose[6]
    eta_err = ed * e + xd * x + yd * y + zd * z
    ex = e * xd - ed * x - (yd * z - zd * y)
    ey = e * yd - ed * y - (zd * x - xd * z)
    ez = e * zd - ed * z - (xd * y - yd * x)
    return eta_err, ex, ey, ez


# ------------------------------------------------------------------------------ the laws
@njit(cache=True, error_model="numpy")
def _rmrc_into(
    pose, jac, jac_dot, q_dot, desired, kp, ko, kv, r0, r1, lift_sign, mats, vecs, acc, errors
):
    """RMRC acceleration ``a = v_d_dot + Kv v~`` (50), (52)-(54); see :func:`rmrc`.

    Writes ``acc`` (n) and ``errors`` (7 + n); ``v_d`` and ``v_d_dot`` are left in
    ``vecs[4]`` and ``vecs[5]``. ``mats`` (2, 6, 6) and ``vecs`` (>= 9, max(6, n)) are scratch.
    """
    n = jac.shape[1]
    m = r1 - r0
    gram, lu = mats[0], mats[1]
    u, u_dot, rhs, y = vecs[0], vecs[1], vecs[2], vecs[3]
    v_d, v_d_dot = vecs[4], vecs[5]
    p_err = vecs[6]
    eta_err, ex, ey, ez = _orientation_error(desired, pose)
    for k in range(3):
        p_err[k] = desired[k] - pose[k]
    # Task velocities J q_dot.
    lin0, lin1, lin2, w0, w1, w2 = _twist(jac, q_dot)
    # eps~' = 1/2 (eta~ I + S(eps~)) w~ - S(eps~) w_d (47), times h.
    we0, we1, we2 = desired[13] - w0, desired[14] - w1, desired[15] - w2
    wd0, wd1, wd2 = desired[13], desired[14], desired[15]
    ed0 = lift_sign * (0.5 * (eta_err * we0 + (ey * we2 - ez * we1)) - (ey * wd2 - ez * wd1))
    ed1 = lift_sign * (0.5 * (eta_err * we1 + (ez * we0 - ex * we2)) - (ez * wd0 - ex * wd2))
    ed2 = lift_sign * (0.5 * (eta_err * we2 + (ex * we1 - ey * we0)) - (ex * wd1 - ey * wd0))
    hx, hy, hz = lift_sign * ex, lift_sign * ey, lift_sign * ez
    pd0, pd1, pd2 = desired[3] - lin0, desired[4] - lin1, desired[5] - lin2
    for k in range(3):
        # u = [p_d_dot + Kp p~; w_d + Ko h eps~] (50)
        u[k] = desired[3 + k] + kp[k, 0] * p_err[0] + kp[k, 1] * p_err[1] + kp[k, 2] * p_err[2]
        u[3 + k] = desired[13 + k] + ko[k, 0] * hx + ko[k, 1] * hy + ko[k, 2] * hz
        # u_dot = [p_d_ddot + Kp (p_d_dot - J_p q_dot); w_d_dot + Ko h eps~'] (54, corrected)
        u_dot[k] = desired[6 + k] + kp[k, 0] * pd0 + kp[k, 1] * pd1 + kp[k, 2] * pd2
        u_dot[3 + k] = desired[16 + k] + ko[k, 0] * ed0 + ko[k, 1] * ed1 + ko[k, 2] * ed2
    pivots = vecs[8]
    _task_factor(jac, r0, m, gram, lu, pivots)  # one factorisation for every solve below
    for i in range(m):
        rhs[i] = u[r0 + i]
    _task_apply(jac, r0, m, lu, pivots, rhs, y, v_d)  # v_d = J^+ u (50)
    saved = vecs[7]  # y = (J J^T)^-1 u, kept for the redundant term below
    for i in range(m):
        saved[i] = y[i]
    for i in range(m):
        total = u_dot[r0 + i]
        for j in range(n):
            total -= jac_dot[r0 + i, j] * v_d[j]
        rhs[i] = total
    _task_apply(jac, r0, m, lu, pivots, rhs, y, v_d_dot)  # v_d_dot = J^+ (u_dot - J_dot v_d)
    if m < n:
        # The exact d/dt (J^+ u) of a redundant task adds (I - J^+ J) J_dot^T (J J^T)^-1 u,
        # so that v~' = -Kv v~ holds exactly (see control_laws.rmrc_control).
        extra = acc  # scratch until acc is written below
        for j in range(n):
            total = 0.0
            for i in range(m):
                total += jac_dot[r0 + i, j] * saved[i]
            extra[j] = total
        for i in range(m):
            total = 0.0
            for j in range(n):
                total += jac[r0 + i, j] * extra[j]
            rhs[i] = total
        _task_apply(jac, r0, m, lu, pivots, rhs, y, u)  # u no longer needed: J^+ J extra
        for j in range(n):
            v_d_dot[j] += extra[j] - u[j]
    errors[0], errors[1], errors[2] = p_err[0], p_err[1], p_err[2]
    errors[3], errors[4], errors[5], errors[6] = eta_err, ex, ey, ez
    for j in range(n):
        errors[7 + j] = v_d[j] - q_dot[j]  # v~ = v_d - q_dot (53)
    for i in range(n):
        total = v_d_dot[i]
        for j in range(n):
            total += kv[i, j] * errors[7 + j]
        acc[i] = total  # a = v_d_dot + Kv v~ (52)


@njit(cache=True, error_model="numpy")
def _rac_into(
    pose, jac, jac_dot, q_dot, desired, kpp, kvp, kpo, kv, kn, r0, r1, lift_sign, null_damping,
    mats, vecs, acc, errors,
):  # fmt: skip
    """RAC acceleration (60), corrected, plus the self-motion damping; see :func:`rac`.

    Writes ``acc`` (n) and ``errors`` (13). ``mats`` (2, 6, 6) and ``vecs`` (>= 9,
    max(6, n)) are scratch.
    """
    n = jac.shape[1]
    m = r1 - r0
    gram, lu = mats[0], mats[1]
    task, rhs, y, damping, correction = vecs[0], vecs[1], vecs[2], vecs[3], vecs[4]
    eta_err, ex, ey, ez = _orientation_error(desired, pose)
    lin0, lin1, lin2, w0, w1, w2 = _twist(jac, q_dot)
    pe0, pe1, pe2 = desired[0] - pose[0], desired[1] - pose[1], desired[2] - pose[2]
    pd0, pd1, pd2 = desired[3] - lin0, desired[4] - lin1, desired[5] - lin2
    we0, we1, we2 = desired[13] - w0, desired[14] - w1, desired[15] - w2
    hx, hy, hz = lift_sign * ex, lift_sign * ey, lift_sign * ez
    wes = (we0, we1, we2)
    for k in range(3):
        # [p_d_ddot + Kvp p~_dot + Kpp p~; w_d_dot + kv w~ + Kpo h eps~] (60, corrected)
        task[k] = (
            desired[6 + k]
            + (kvp[k, 0] * pd0 + kvp[k, 1] * pd1 + kvp[k, 2] * pd2)
            + (kpp[k, 0] * pe0 + kpp[k, 1] * pe1 + kpp[k, 2] * pe2)
        )
        task[3 + k] = (
            desired[16 + k] + kv * wes[k] + (kpo[k, 0] * hx + kpo[k, 1] * hy + kpo[k, 2] * hz)
        )
    for i in range(m):
        bias = 0.0  # (J_dot q_dot)_i, Drake's bias acceleration
        for j in range(n):
            bias += jac_dot[r0 + i, j] * q_dot[j]
        rhs[i] = task[r0 + i] - bias
    pivots = vecs[8]
    _task_factor(jac, r0, m, gram, lu, pivots)
    _task_apply(jac, r0, m, lu, pivots, rhs, y, acc)
    if null_damping and m < n:
        # a -= (I - J^+ J) Kn q_dot
        for i in range(n):
            total = 0.0
            for j in range(n):
                total += kn[i, j] * q_dot[j]
            damping[i] = total
        for i in range(m):
            total = 0.0
            for j in range(n):
                total += jac[r0 + i, j] * damping[j]
            rhs[i] = total
        _task_apply(jac, r0, m, lu, pivots, rhs, y, correction)
        for i in range(n):
            acc[i] -= damping[i] - correction[i]
    errors[0], errors[1], errors[2] = pe0, pe1, pe2
    errors[3], errors[4], errors[5] = pd0, pd1, pd2
    errors[6], errors[7], errors[8], errors[9] = eta_err, ex, ey, ez
    errors[10], errors[11], errors[12] = we0, we1, we2


@njit(cache=True, error_model="numpy")
def _scratch(n):
    return np.empty((2, 6, 6)), np.empty((9, max(6, n)))  # vecs[8]: the LU's pivots


# -------------------------------------------------------------------- kernels called from Python
@njit(cache=True, error_model="numpy")
def rmrc(pose, jac, jac_dot, q_dot, desired, kp, ko, kv, row_start, row_stop, lift_sign):
    """RMRC of Eqs. (50), (52)-(54) (corrected) at one state.

    ``pose`` is ``[p (3), xi (4)]``; ``jac`` and ``jac_dot`` are ``J`` and ``J_dot(q, q_dot)``
    (6, n). Returns ``(a, errors, v_d, v_d_dot)``: the commanded acceleration
    ``a = v_d_dot + Kv v~`` (n), ``[p~, eta~, eps~, v~]`` (7 + n), ``v_d = J^+ u`` and
    ``v_d_dot = J^+ (u_dot - J_dot v_d)``.
    """
    n = jac.shape[1]
    mats, vecs = _scratch(n)
    acc = np.empty(n)
    errors = np.empty(7 + n)
    _rmrc_into(
        pose, jac, jac_dot, q_dot, desired, kp, ko, kv, row_start, row_stop, lift_sign, mats,
        vecs, acc, errors,
    )  # fmt: skip
    return acc, errors, vecs[4][:n].copy(), vecs[5][:n].copy()


@njit(cache=True, error_model="numpy")
def rac(
    pose, jac, jac_dot, q_dot, desired, kpp, kvp, kpo, kv, kn, row_start, row_stop, lift_sign,
    null_damping,
):  # fmt: skip
    """RAC of Eq. (60) (corrected) at one state, with ``-(I - J^+ J) Kn q_dot`` when
    ``null_damping`` is true and the task has fewer rows than joints.

    Returns ``(a, errors)``: ``a = J^+ (a_task - J_dot q_dot) [- (I - J^+ J) Kn q_dot]`` (n)
    and ``[p~, p~_dot, eta~, eps~, w~]`` (13).
    """
    n = jac.shape[1]
    mats, vecs = _scratch(n)
    acc = np.empty(n)
    errors = np.empty(13)
    _rac_into(
        pose, jac, jac_dot, q_dot, desired, kpp, kvp, kpo, kv, kn, row_start, row_stop,
        lift_sign, null_damping, mats, vecs, acc, errors,
    )  # fmt: skip
    return acc, errors


@njit(cache=True, error_model="numpy")
def _acceleration_into(
    controller, q, q_dot, desired, g1, g2, g3, gn, kv, null_damping, r0, r1, lift_sign,
    op, oq, axes, revolute, tp, tq, frames, pose, jac, jac_dot, mats, vecs, acc, errors,
):  # fmt: skip
    """Kinematics then the law, in place: the closed-loop joint acceleration at ``(q, q_dot)``.

    ``frames`` (2, n, 3) is scratch for the joint origins and axes. The gains are packed as
    :func:`gain_pack` makes them.
    """
    n = q.shape[0]
    _kinematics_into(
        q, q_dot, n + 1, op, oq, axes, revolute, tp, tq, frames[0], frames[1], pose, jac,
        jac_dot, True,
    )  # fmt: skip
    if controller == RMRC:
        _rmrc_into(
            pose, jac, jac_dot, q_dot, desired, g1, g2, gn, r0, r1, lift_sign, mats, vecs,
            acc, errors,
        )  # fmt: skip
    else:
        _rac_into(
            pose, jac, jac_dot, q_dot, desired, g1, g2, g3, kv, gn, r0, r1, lift_sign,
            null_damping, mats, vecs, acc, errors,
        )  # fmt: skip


@njit(cache=True, error_model="numpy")
def closed_loop_acceleration(
    controller, q, q_dot, desired, g1, g2, g3, gn, kv, null_damping, r0, r1, lift_sign,
    op, oq, axes, revolute, tp, tq,
):  # fmt: skip
    """One call per evaluation: kinematics of the chain arrays and the law of ``controller``
    (:data:`RMRC` or :data:`RAC`). Returns ``(a, errors)``; see :func:`rmrc` and :func:`rac`."""
    n = q.shape[0]
    frames = np.empty((2, n, 3))
    pose = np.empty(7)
    jac = np.empty((6, n))
    jac_dot = np.empty((6, n))
    mats, vecs = _scratch(n)
    acc = np.empty(n)
    errors = np.empty(7 + n if controller == RMRC else 13)
    _acceleration_into(
        controller, q, q_dot, desired, g1, g2, g3, gn, kv, null_damping, r0, r1, lift_sign,
        op, oq, axes, revolute, tp, tq, frames, pose, jac, jac_dot, mats, vecs, acc, errors,
    )  # fmt: skip
    return acc, errors


def gain_pack(gains: RmrcGains | RacGains, dof: int, task: str = "pose") -> tuple:
    """Gains as the kernels take them: ``(controller, g1, g2, g3, gn, kv, null_damping)``.

    RMRC: ``g1 = Kp``, ``g2 = Ko``, ``gn = Kv`` (``g3`` unused). RAC: ``g1 = Kpp``,
    ``g2 = Kvp``, ``g3 = Kpo``, ``kv``, and ``gn = Kn`` from :meth:`RacGains.null_damping`,
    applied when the task has fewer rows than joints (as the Drake controller does).
    """
    eye3 = np.eye(3)
    if isinstance(gains, RmrcGains):
        return (RMRC, gains.Kp, gains.Ko, eye3, np.ascontiguousarray(gains.Kv), 1.0, False)
    start, stop = task_range(task)
    redundant = dof > stop - start
    kn = gains.null_damping(dof, task) if redundant else np.eye(dof)
    return (
        RAC,
        np.ascontiguousarray(gains.Kpp),
        np.ascontiguousarray(gains.Kvp),
        np.ascontiguousarray(gains.Kpo),
        np.ascontiguousarray(kn),
        float(gains.kv),
        bool(redundant),
    )


# ------------------------------------------------------------------ one call per evaluation
@njit(cache=True, error_model="numpy")
def controller_output_into(
    state, desired, lift_sign, setup, chain_data, revolute, gains3, gn, kv, out
):  # fmt: skip
    """The Drake controllers' one kernel call per evaluation: ``state = [q; q_dot]`` in,
    commanded acceleration and errors out, written in place.

    Arguments are packed to keep the dispatcher's per-argument cost low (see
    :func:`controller_pack`): ``setup = [controller, row_start, row_stop, null_damping]``
    (int64); ``chain_data`` (n + 1, 10) holds rows ``[origin_position, origin_quaternion,
    axis]`` per joint and ``[tool_position, tool_quaternion, 0, 0, 0]`` last; ``gains3``
    (3, 3, 3) is ``(g1, g2, g3)`` of :func:`gain_pack`, ``gn`` its ``gn`` and ``kv`` its ``kv``.
    Writes ``out[:n] = a``, ``out[n:n + e] = errors`` (``e = 7 + n`` for the RMRC, 13 for
    the RAC; see :func:`rmrc` and :func:`rac`) and ``out[n + e] = lift_sign``.
    """
    n = revolute.shape[0]
    if state.shape[0] != 2 * n or out.shape[0] < n + (7 + n if setup[0] == RMRC else 13) + 1:
        raise ValueError("controller_output_into: expected state (2n,) and out (>= n + e + 1,)")
    q = state[:n]
    q_dot = state[n : 2 * n]
    frames = np.empty((2, n, 3))
    pose = np.empty(7)
    jac = np.empty((6, n))
    jac_dot = np.empty((6, n))
    mats, vecs = _scratch(n)
    acc = np.empty(n)
    errors = np.empty(7 + n if setup[0] == RMRC else 13)
    _acceleration_into(
        setup[0], q, q_dot, desired, gains3[0], gains3[1], gains3[2], gn, kv, setup[3] != 0,
        setup[1], setup[2], lift_sign, chain_data[:n, 0:3], chain_data[:n, 3:7],
        chain_data[:n, 7:10], revolute, chain_data[n, 0:3], chain_data[n, 3:7], frames, pose,
        jac, jac_dot, mats, vecs, acc, errors,
    )  # fmt: skip
    for i in range(n):
        out[i] = acc[i]
    for i in range(errors.shape[0]):
        out[n + i] = errors[i]
    out[n + errors.shape[0]] = lift_sign


def controller_pack(chain: SerialChain, gains: RmrcGains | RacGains, task: str = "pose"):
    """The constant arguments of :func:`controller_output_into`, built once per controller:
    ``(setup, chain_data, revolute, gains3, gn, kv)``."""
    n = chain.dof
    controller, g1, g2, g3, gn, kv, null_damping = gain_pack(gains, n, task)
    start, stop = task_range(task)
    setup = np.array([controller, start, stop, int(null_damping)], dtype=np.int64)
    chain_data = np.zeros((n + 1, 10))
    chain_data[:n, 0:3] = chain._origin_positions
    chain_data[:n, 3:7] = chain._origin_quaternions
    chain_data[:n, 7:10] = chain._axes
    chain_data[n, 0:3] = chain.tool_position
    chain_data[n, 3:7] = chain.tool_quaternion
    revolute = np.ascontiguousarray(chain._revolute, dtype=np.bool_)
    gains3 = np.ascontiguousarray(np.stack([g1, g2, g3]), dtype=np.float64)
    return setup, chain_data, revolute, gains3, np.ascontiguousarray(gn, dtype=np.float64), kv


# ------------------------------------------------------------ the desired state, compiled
@njit(cache=True, error_model="numpy")
def desired_state_into(t, boundaries, segments, rest, out):
    """The 19-vector ``[p, p_dot, p_ddot, xi, w, w_dot]`` of a rest-to-rest trajectory at
    time ``t``, written into ``out``; mirrors :meth:`qverify.trajectory.Trajectory.sample`.

    Each segment moves on a straight line and on the geodesic of Eq. (42),
    ``xi(h) = [cos(h θ/2), sin(h θ/2) u] ⊗ xi_start`` (the arc slerp (43) traces), with
    ``w = θ u h_dot`` and ``w_dot = θ u h_ddot`` (base frame), driven by the quintic time law
    ``h = 10 τ^3 - 15 τ^4 + 6 τ^5``, ``τ = (t - t_k) / T_k`` (Section 4 of Campa & Camarillo
    (2008)). ``boundaries`` (S + 1,) are the segment times; ``segments`` (S, 16) hold per
    segment ``[T, p_start (3), delta (3), θ, u (3), xi_start (4), 0]``; ``rest`` (2, 7) the
    start and final ``[p, xi]``, held before the first and after the last boundary.
    """
    for i in range(19):
        out[i] = 0.0
    count = segments.shape[0]
    if count == 0 or t < boundaries[0] or t >= boundaries[count]:
        row = 0 if count == 0 or t < boundaries[0] else 1
        for i in range(3):
            out[i] = rest[row, i]
        for i in range(4):
            out[9 + i] = rest[row, 3 + i]
        return
    index = 0
    while index + 1 < count and boundaries[index + 1] <= t:
        index += 1
    seg = segments[index]
    big_t = seg[0]
    tau = min(max((t - boundaries[index]) / big_t, 0.0), 1.0)
    h = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
    h_dot = 30.0 * tau**2 * (1.0 - tau) ** 2 / big_t
    h_ddot = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / big_t**2
    for i in range(3):
        delta = seg[4 + i]
        out[i] = seg[1 + i] + h * delta
        out[3 + i] = h_dot * delta
        out[6 + i] = h_ddot * delta
    angle = seg[7]
    half = 0.5 * angle * h
    c, s = np.cos(half), np.sin(half)
    aw, ax, ay, az = c, s * seg[8], s * seg[9], s * seg[10]
    bw, bx, by, bz = seg[11], seg[12], seg[13], seg[14]
    out[9] = aw * bw - ax * bx - ay * by - az * bz
    out[10] = aw * bx + bw * ax + ay * bz - az * by
    out[11] = aw * by + bw * ay + az * bx - ax * bz
    out[12] = aw * bz + bw * az + ax * by - ay * bx
    for i in range(3):
        out[13 + i] = (angle * h_dot) * seg[8 + i]
        out[16 + i] = (angle * h_ddot) * seg[8 + i]


def desired_pack(trajectory) -> tuple | None:
    """``(boundaries, segments, rest)`` of :func:`desired_state_into` for a
    :class:`~qverify.trajectory.Trajectory` whose segments are geodesic (``slerp`` or
    ``angle_axis``) under the quintic time law; ``None`` for any other (squad, trapezoidal),
    which then stays on the numpy/float path."""
    from qverify.paths import GeodesicPath
    from qverify.timelaw import QuinticTimeLaw

    paths, laws = trajectory.orientation_paths, trajectory.time_laws
    if not all(isinstance(path, GeodesicPath) for path in paths) or not all(
        type(law) is QuinticTimeLaw for law in laws
    ):
        return None
    count = len(paths)
    segments = np.zeros((count, 16))
    for k, (path, law) in enumerate(zip(paths, laws, strict=True)):
        segments[k, 0] = law.duration
        segments[k, 1:4] = trajectory._positions[k]
        segments[k, 4:7] = trajectory._deltas[k]
        segments[k, 7] = path.angle
        segments[k, 8:11] = path.axis
        segments[k, 11:15] = path.start
    rest = np.zeros((2, 7))
    rest[0, :3], rest[0, 3:] = trajectory.start_position, trajectory.start_quaternion
    rest[1, :3], rest[1, 3:] = trajectory._positions[-1], trajectory.final_quaternion
    boundaries = np.ascontiguousarray(trajectory.boundaries, dtype=np.float64)
    return boundaries, segments, rest
