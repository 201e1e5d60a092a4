"""The paper's pose-space model (Sections 3.2–3.3 of Campa & Camarillo (2008)).

Pose ``x = [p; xi] ∈ R^3 × S^3`` (xi wxyz), pose velocity ``x_dot = [p_dot; xi_dot]``.

* Analytic Jacobian ``J_A = [J_p; 1/2 E(xi) J_o]`` (7×n), Eq. (29), so ``x_dot = J_A q_dot``.
* Representation Jacobian ``J_R = blkdiag(I_3, 2 E(xi)^T)`` (6×7), Eq. (31); ``J = J_R J_A``.
* Pose-space dynamics (39) of a non-redundant arm (n ≤ 6), through the left pseudoinverse
  ``J_A^† = (J_A^T J_A)^{-1} J_A^T`` and ``†(J_A^T) = (J_A^†)^T``:
  ``M_x = †(J_A^T) M J_A^†``, ``g_x = †(J_A^T) g``, ``tau_x = †(J_A^T) tau``, and
  ``C_x x_dot = †(J_A^T) [C q_dot + M (d/dt J_A^†) x_dot]``.
  Then ``M_x x_ddot + C_x x_dot + g_x = tau_x`` and ``q_dot^T tau = x_dot^T tau_x`` (37).

Joint-space ``M``, ``C q_dot`` and ``g`` are inputs (from Drake in ``systems/``), so this
module stays free of pydrake.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from qverify.errors import ShapeError
from qverify.kinematics import SerialChain
from qverify.quaternion import _propagation

Array = NDArray[np.float64]

__all__ = [
    "analytic_jacobian",
    "analytic_jacobian_derivative",
    "representation_jacobian",
    "left_pseudoinverse",
    "left_pseudoinverse_derivative",
    "PoseDynamics",
    "pose_space_dynamics",
]


def analytic_jacobian(jacobian: ArrayLike, xi: ArrayLike) -> Array:
    """``J_A = [J_p; 1/2 E(xi) J_o]`` (Eq. (29)), shape (..., 7, n)."""
    jacobian = np.asarray(jacobian, dtype=float)
    xi = np.asarray(xi, dtype=float)
    if jacobian.shape[-2] != 6:
        raise ShapeError(f"jacobian: expected shape (..., 6, n), found {jacobian.shape}")
    orientation = 0.5 * _propagation(xi) @ jacobian[..., 3:, :]
    return np.concatenate([jacobian[..., :3, :], orientation], axis=-2)


def analytic_jacobian_derivative(
    jacobian: ArrayLike, jacobian_dot: ArrayLike, xi: ArrayLike, q_dot: ArrayLike
) -> Array:
    """``d/dt J_A = [J_p_dot; 1/2 (E(xi_dot) J_o + E(xi) J_o_dot)]``.

    ``xi_dot = 1/2 E(xi) J_o q_dot`` (17); E is linear in xi, so ``d/dt E(xi) = E(xi_dot)``.
    """
    jacobian = np.asarray(jacobian, dtype=float)
    jacobian_dot = np.asarray(jacobian_dot, dtype=float)
    xi = np.asarray(xi, dtype=float)
    e = _propagation(xi)
    omega = np.einsum("...ij,...j->...i", jacobian[..., 3:, :], np.asarray(q_dot, dtype=float))
    xi_dot = 0.5 * np.einsum("...ij,...j->...i", e, omega)
    # E is linear in xi, so d/dt E(xi) = E(xi_dot).
    orientation = 0.5 * (_propagation(xi_dot) @ jacobian[..., 3:, :] + e @ jacobian_dot[..., 3:, :])
    return np.concatenate([jacobian_dot[..., :3, :], orientation], axis=-2)


def representation_jacobian(xi: ArrayLike) -> Array:
    """``J_R = blkdiag(I_3, 2 E(xi)^T)`` (Eq. (31)), shape (..., 6, 7)."""
    xi = np.asarray(xi, dtype=float)
    out = np.zeros(xi.shape[:-1] + (6, 7))
    out[..., :3, :3] = np.eye(3)
    out[..., 3:, 3:] = 2.0 * np.swapaxes(_propagation(xi), -1, -2)
    return out


def left_pseudoinverse(matrix: ArrayLike) -> Array:
    """``A^† = (A^T A)^{-1} A^T`` of a full-column-rank (..., m, n) matrix, m >= n (Sec. 3.2)."""
    matrix = np.asarray(matrix, dtype=float)
    m, n = matrix.shape[-2:]
    if m < n:
        raise ShapeError(
            f"matrix: a left pseudoinverse needs at least as many rows as columns, found {m}x{n}"
        )
    transpose = np.swapaxes(matrix, -1, -2)
    return np.linalg.solve(transpose @ matrix, transpose)


def left_pseudoinverse_derivative(matrix: ArrayLike, matrix_dot: ArrayLike) -> Array:
    """Time derivative of ``A^†`` for full column rank:
    ``-(A^T A)^{-1} (A_dot^T A + A^T A_dot) A^† + (A^T A)^{-1} A_dot^T``."""
    a = np.asarray(matrix, dtype=float)
    a_dot = np.asarray(matrix_dot, dtype=float)
    at = np.swapaxes(a, -1, -2)
    at_dot = np.swapaxes(a_dot, -1, -2)
    gram = at @ a
    pinv = np.linalg.solve(gram, at)
    return np.linalg.solve(gram, -(at_dot @ a + at @ a_dot) @ pinv + at_dot)


@dataclass(frozen=True)
class PoseDynamics:
    """Pose-space quantities of (39) at one state; shapes (7, 7) and (7,)."""

    analytic_jacobian: Array
    pose_velocity: Array
    mass: Array
    coriolis_times_velocity: Array
    gravity: Array
    force_map: Array  # †(J_A^T), maps joint torques to pose-space forces

    def generalized_force(self, tau: ArrayLike) -> Array:
        """``tau_x = †(J_A^T) tau`` (39)."""
        return self.force_map @ np.asarray(tau, dtype=float)


def pose_space_dynamics(
    chain: SerialChain,
    q: ArrayLike,
    q_dot: ArrayLike,
    mass_matrix: ArrayLike,
    coriolis_times_velocity: ArrayLike,
    gravity: ArrayLike,
    frame: str | None = None,
) -> PoseDynamics:
    """``M_x``, ``C_x x_dot``, ``g_x`` of Eq. (39) from joint-space ``M``, ``C q_dot``, ``g``."""
    q = chain.check_q(q)
    q_dot = chain.check_q(q_dot, "q_dot")
    if chain.dof > 6:
        raise ShapeError(
            f"pose-space dynamics (39) needs a non-redundant arm (n <= 6), found n = {chain.dof}"
        )
    jacobian, jacobian_dot = chain.jacobian_and_derivative(q, q_dot, frame)
    _, xi = chain.forward_kinematics(q, frame)
    j_a = analytic_jacobian(jacobian, xi)
    j_a_dot = analytic_jacobian_derivative(jacobian, jacobian_dot, xi, q_dot)
    pinv = left_pseudoinverse(j_a)
    pinv_dot = left_pseudoinverse_derivative(j_a, j_a_dot)
    force_map = pinv.T
    mass_matrix = np.asarray(mass_matrix, dtype=float)
    x_dot = j_a @ q_dot
    return PoseDynamics(
        analytic_jacobian=j_a,
        pose_velocity=x_dot,
        mass=force_map @ mass_matrix @ pinv,
        coriolis_times_velocity=force_map
        @ (np.asarray(coriolis_times_velocity, dtype=float) + mass_matrix @ pinv_dot @ x_dot),
        gravity=force_map @ np.asarray(gravity, dtype=float),
        force_map=force_map,
    )
