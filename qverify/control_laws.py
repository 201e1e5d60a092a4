"""The paper's task-space control laws, as pure functions of one state (Section 5).

* RMRC with its inverse-dynamics velocity loop (Section 5.2): (50), (52), (53), and the
  corrected (54).
* Resolved acceleration control, RAC (Section 5.3): the corrected (60).

Conventions: quaternions wxyz, angular velocities in the base frame, ``J = [J_p; J_o]``
(paper order). ``lift_sign`` is the hybrid lift's ``h ∈ {+1, -1}`` (Mayhew, Sanfelice & Teel,
IEEE TAC 56(11), 2011): the laws use ``h eps~`` in place of ``eps~``, so that with ``h = -1``
they stabilise ``eta~ = -1``, the same orientation. ``h = +1`` is the paper's controller.
A task selects the rows of ``J`` and of the task vector: ``pose`` (6), ``position`` (3) or
``orientation`` (3). ``J J^+ = I`` holds for the selected rows (Section 3.2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from qverify.gains import RacGains, RmrcGains
from qverify.kinematics import KinematicsSample

Array = NDArray[np.float64]

__all__ = [
    "DesiredSample",
    "RmrcResult",
    "RacResult",
    "orientation_error",
    "rmrc_control",
    "rac_control",
    "solve_task",
]


@dataclass(frozen=True)
class DesiredSample:
    """Desired pose quantities at one instant (Sections 4 and 5.1)."""

    p: Array
    p_dot: Array
    p_ddot: Array
    xi: Array
    w: Array
    w_dot: Array

    @classmethod
    def from_vector(cls, vector: Array) -> DesiredSample:
        """From the 19-vector ``[p, p_dot, p_ddot, xi, w, w_dot]``."""
        return cls(
            vector[0:3], vector[3:6], vector[6:9], vector[9:13], vector[13:16], vector[16:19]
        )


def _cross(a: Array, b: Array) -> Array:
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def orientation_error(xi_desired: Array, xi: Array) -> tuple[float, Array]:
    """``eta~ = eta_d eta + eps_d^T eps``, ``eps~ = eta eps_d - eta_d eps - S(eps_d) eps`` (46)."""
    eta_d, eps_d = xi_desired[0], xi_desired[1:]
    eta, eps = xi[0], xi[1:]
    return float(eta_d * eta + eps_d @ eps), eta * eps_d - eta_d * eps - _cross(eps_d, eps)


def orientation_error_rate(eta_err: float, eps_err: Array, w_err: Array, w_d: Array) -> Array:
    """``eps~' = 1/2 (eta~ I + S(eps~)) w~ - S(eps~) w_d`` (47, corrected layout)."""
    return 0.5 * (eta_err * w_err + _cross(eps_err, w_err)) - _cross(eps_err, w_d)


def task_pseudoinverse(jacobian: Array) -> Array:
    """``J^+ = J^{-1}`` (square) or ``J^T (J J^T)^{-1}`` (more joints than task rows)."""
    rows, cols = jacobian.shape
    if rows == cols:
        return np.linalg.inv(jacobian)
    return jacobian.T @ np.linalg.inv(jacobian @ jacobian.T)


def solve_task(jacobian: Array, rhs: Array) -> Array:
    """``J^+ rhs`` with ``J^+ = J^{-1}`` (square) or ``J^T (J J^T)^{-1}`` (more joints)."""
    rows, cols = jacobian.shape
    if rows == cols:
        return np.linalg.solve(jacobian, rhs)
    return jacobian.T @ np.linalg.solve(jacobian @ jacobian.T, rhs)


@dataclass(frozen=True)
class RmrcResult:
    """Commanded joint acceleration and errors of the RMRC at one state."""

    acceleration: Array  # v_d_dot + Kv v~; the torque is M a + C q_dot + g (52)
    p_err: Array
    eta_err: float
    eps_err: Array
    v_err: Array
    v_desired: Array
    v_desired_dot: Array


def rmrc_control(
    kinematics: KinematicsSample,
    q_dot: Array,
    desired: DesiredSample,
    gains: RmrcGains,
    rows: slice,
    lift_sign: float = 1.0,
) -> RmrcResult:
    """RMRC torque, Eqs. (50), (52)-(54) of Campa & Camarillo (2008).

    ``v_d = J^+ u``, ``u = [p_d_dot + Kp p~; w_d + Ko eps~]`` (50);
    ``v_d_dot = d/dt (J^+ u) = J^+ (u_dot - J_dot(q, q_dot) v_d)`` (plus, for a redundant
    task, the self-motion part ``(I - J^+ J) J_dot^T (J J^T)^-1 u``) with
    ``u_dot = [p_d_ddot + Kp (p_d_dot - J_p q_dot); w_d_dot + Ko eps~']`` (54, corrected);
    ``tau = M (v_d_dot + Kv v~) + C q_dot + g`` with ``v~ = v_d - q_dot`` (52, 53); this
    returns ``a = v_d_dot + Kv v~`` and :func:`computed_torque` forms ``tau``.
    ``kinematics`` must carry ``J_dot(q, q_dot)``.
    """
    jacobian = kinematics.jacobian
    jacobian_dot = kinematics.jacobian_dot
    p_err = desired.p - kinematics.position
    eta_err, eps_err = orientation_error(desired.xi, kinematics.quaternion)
    lifted = lift_sign * eps_err
    w = jacobian[3:] @ q_dot
    eps_err_dot = lift_sign * orientation_error_rate(eta_err, eps_err, desired.w - w, desired.w)
    u = np.concatenate([desired.p_dot + gains.Kp @ p_err, desired.w + gains.Ko @ lifted])
    u_dot = np.concatenate(
        [
            desired.p_ddot + gains.Kp @ (desired.p_dot - jacobian[:3] @ q_dot),
            desired.w_dot + gains.Ko @ eps_err_dot,
        ]
    )
    task_jacobian = jacobian[rows]
    pseudoinverse = task_pseudoinverse(task_jacobian)
    v_desired = pseudoinverse @ u[rows]
    v_desired_dot = pseudoinverse @ (u_dot[rows] - jacobian_dot[rows] @ v_desired)
    if task_jacobian.shape[0] < task_jacobian.shape[1]:
        # Redundant task: d/dt J^+ = -J^+ J_dot J^+ + (I - J^+ J) J_dot^T (J J^T)^-1, so the
        # exact v_d_dot has a self-motion part as well; without it v~' = -Kv v~ fails off the
        # task rows and the Lyapunov function (57) can rise (found by the falsification).
        extra = jacobian_dot[rows].T @ np.linalg.solve(task_jacobian @ task_jacobian.T, u[rows])
        v_desired_dot = v_desired_dot + extra - pseudoinverse @ (task_jacobian @ extra)
    v_err = v_desired - q_dot
    acceleration = v_desired_dot + gains.Kv @ v_err
    return RmrcResult(acceleration, p_err, eta_err, eps_err, v_err, v_desired, v_desired_dot)


@dataclass(frozen=True)
class RacResult:
    """Commanded joint acceleration and errors of the RAC at one state."""

    acceleration: Array  # J^+ (a_task - J_dot q_dot); the torque is M a + C q_dot + g (60)
    p_err: Array
    p_err_dot: Array
    eta_err: float
    eps_err: Array
    w_err: Array


def rac_control(
    kinematics: KinematicsSample,
    q_dot: Array,
    desired: DesiredSample,
    gains: RacGains,
    rows: slice,
    lift_sign: float = 1.0,
    bias_acceleration: Array | None = None,
    null_damping: Array | None = None,
) -> RacResult:
    """RAC torque, Eq. (60) of Campa & Camarillo (2008), corrected (``w_d_dot``, not ``w_d``).

    ``tau = M J^+ ([p_d_ddot + Kvp p~_dot + Kpp p~; w_d_dot + kv w~ + Kpo eps~] - J_dot q_dot)
    + C q_dot + g``. ``bias_acceleration`` is ``J_dot q_dot`` (Drake's bias acceleration);
    when omitted it is taken from ``kinematics.jacobian_dot``.

    Redundant arm (more joints than task rows): ``null_damping`` ``Kn`` adds the self-motion
    damping ``-(I - J^+ J) Kn q_dot`` (our extension; (60) is for square ``J``). It lies in the
    null space of the task rows, so ``J q_ddot`` and hence the task error dynamics (61), (62)
    are unchanged, while the joint velocity along the self-motion decays instead of drifting.
    """
    jacobian = kinematics.jacobian
    p_err = desired.p - kinematics.position
    p_err_dot = desired.p_dot - jacobian[:3] @ q_dot
    eta_err, eps_err = orientation_error(desired.xi, kinematics.quaternion)
    w_err = desired.w - jacobian[3:] @ q_dot
    acceleration = np.concatenate(
        [
            desired.p_ddot + gains.Kvp @ p_err_dot + gains.Kpp @ p_err,
            desired.w_dot + gains.kv * w_err + gains.Kpo @ (lift_sign * eps_err),
        ]
    )
    if bias_acceleration is None:
        bias_acceleration = kinematics.jacobian_dot @ q_dot
    task_jacobian = jacobian[rows]
    q_ddot = solve_task(task_jacobian, acceleration[rows] - bias_acceleration[rows])
    if null_damping is not None and task_jacobian.shape[0] < task_jacobian.shape[1]:
        damping = null_damping @ q_dot
        q_ddot = q_ddot - (damping - solve_task(task_jacobian, task_jacobian @ damping))
    return RacResult(q_ddot, p_err, p_err_dot, eta_err, eps_err, w_err)


def computed_torque(mass: Array, coriolis: Array, gravity: Array, acceleration: Array) -> Array:
    """``tau = M(q) a + C(q, q_dot) q_dot + g(q)`` (38) for a commanded acceleration ``a``;
    ``coriolis`` is the vector ``C q_dot``."""
    return mass @ acceleration + coriolis + gravity


def hybrid_lift_update(lift_sign: float, eta_err: float, hysteresis: float) -> float:
    """Mayhew–Sanfelice–Teel switch: jump ``h -> -h`` when ``h eta~ <= -delta``.

    ``delta ∈ (0, 1)`` is the hysteresis half-width; between jumps ``h`` is constant, so noise
    on ``eta~`` smaller than ``delta`` cannot make the lift chatter around ``eta~ = 0``.
    """
    if lift_sign * eta_err <= -hysteresis:
        return -lift_sign
    return lift_sign


__all__ += ["task_pseudoinverse", "computed_torque", "hybrid_lift_update", "orientation_error_rate"]
