"""Inverse kinematics on the continuous lift, by continuation (pure numpy).

Quaternions are wxyz. Solutions stay on the sheet of S^3 that the continuation reaches, so a
target quaternion ``-xi`` is reached as ``-xi`` (through a full turn), not folded back to
``xi``: this is what lets a simulation start next to E2.
"""

from __future__ import annotations

import numpy as np

from qverify.errors import QverifyError
from qverify.kinematics import SerialChain
from qverify.quaternion import _product, quaternion_from_axis_angle
from qverify.trajectory import Trajectory

__all__ = ["IKError", "solve_ik_continuation", "track_trajectory", "newton_batch"]

_CONJ = np.array([1.0, -1.0, -1.0, -1.0])


class IKError(QverifyError, RuntimeError):
    """Inverse kinematics did not converge."""


def _newton(chain, q, p_goal, xi_goal, rows, iterations=50, tolerance=1e-13, bounds=None):
    """Damped least-squares Newton steps to (p_goal, xi_goal) on the current sheet; with
    ``bounds = (lower, upper)`` each iterate is projected onto the joint-limit box."""
    residual = np.zeros(6)[rows]
    for _ in range(iterations):
        sample = chain.kinematics_at(q)
        error_q = _product(xi_goal, sample.quaternion * _CONJ)
        residual = np.concatenate([p_goal - sample.position, 2.0 * error_q[1:]])[rows]
        if np.linalg.norm(residual) < tolerance:
            break
        jac = sample.jacobian[rows]
        q = q + jac.T @ np.linalg.solve(jac @ jac.T + 1e-6 * np.eye(jac.shape[0]), residual)
        if bounds is not None:
            q = np.clip(q, bounds[0], bounds[1])
    return q, float(np.linalg.norm(residual))


def newton_batch(chain, q, p_goal, xi_goal, rows, iterations=50, tolerance=1e-13):
    """:func:`_newton` on a batch: ``q`` (B, n) warm starts to ``(p_goal, xi_goal)`` (B, 3),
    (B, 4), each on its own sheet. Returns ``(q, residual norms)``; every row takes the same
    damped steps as a lone call would (a converged row stops moving)."""
    q = np.array(q, dtype=float, copy=True)
    residual_norm = np.full(len(q), np.inf)

    def residuals(active):
        p, xi = chain.forward_kinematics(q[active])
        error_q = _product(xi_goal[active], xi * _CONJ)
        value = np.concatenate([p_goal[active] - p, 2.0 * error_q[:, 1:]], axis=1)[:, rows]
        residual_norm[active] = np.linalg.norm(value, axis=1)
        return value

    active = np.arange(len(q))
    for _ in range(iterations):
        residual = residuals(active)
        moving = residual_norm[active] >= tolerance
        active, residual = active[moving], residual[moving]
        if active.size == 0:
            return q, residual_norm
        jac = chain.jacobian(q[active])[:, rows, :]
        gram = jac @ np.swapaxes(jac, 1, 2) + 1e-6 * np.eye(jac.shape[1])
        step = np.linalg.solve(gram, residual[..., None])[..., 0]
        q[active] += np.einsum("bji,bj->bi", jac, step)
    residuals(active)  # after the last step
    return q, residual_norm


def solve_ik_continuation(
    chain: SerialChain,
    q_start: np.ndarray,
    p_target: np.ndarray,
    xi_target: np.ndarray,
    rows: slice,
    step_angle: float = np.radians(5.0),
    respect_limits: bool = True,
) -> np.ndarray:
    """Joint configuration reaching (p_target, xi_target) on the *same sheet* of S^3.

    Walks from ``q_start`` along a straight line in position and a rotation about a fixed
    axis in orientation (through the full requested angle, which may exceed π), in steps of
    at most ``step_angle``, with damped least-squares Newton corrections at each step. The
    continuous lift is carried along, so a target next to ``-xi_d`` is reached as ``-xi_d``'s
    sheet (E2), not folded back to E1. With ``respect_limits`` every iterate stays within
    the joint position limits, and a target that needs a joint beyond them is an error.
    """
    p_start, xi_start = chain.forward_kinematics(q_start)
    relative = _product(xi_target, xi_start * _CONJ)
    eps_norm = float(np.linalg.norm(relative[1:]))
    angle = 2.0 * float(np.arctan2(eps_norm, relative[0]))  # in [0, 2π]: no folding
    axis = relative[1:] / eps_norm if eps_norm > 1e-15 else np.array([0.0, 0.0, 1.0])
    steps = max(
        1, int(np.ceil(angle / step_angle)), int(np.ceil(np.linalg.norm(p_target - p_start) / 0.01))
    )
    q = q_start.astype(float).copy()
    bounds = (chain.lower_limits, chain.upper_limits) if respect_limits else None
    for k in range(1, steps + 1):
        fraction = k / steps
        p_goal = p_start + fraction * (p_target - p_start)
        xi_goal = _product(quaternion_from_axis_angle(axis, fraction * angle), xi_start)
        q, residual_norm = _newton(chain, q, p_goal, xi_goal, rows, bounds=bounds)
        if residual_norm > 1e-9:
            at_limit = []
            if bounds is not None:
                at_limit = [
                    name
                    for name, value, low, high in zip(
                        chain.joint_names, q, bounds[0], bounds[1], strict=True
                    )
                    if value <= low or value >= high
                ]
            where = (
                f"; joint(s) {at_limit} at their limits" if at_limit else ""
            )
            raise IKError(
                "inverse kinematics did not converge near the desired pose "
                f"(residual {residual_norm:.2e}){where}; the target may be out of reach, "
                "behind a singularity or beyond the joint limits"
            )
    return q


def track_trajectory(
    chain: SerialChain, q_start: np.ndarray, trajectory: Trajectory, times: np.ndarray, rows: slice
) -> np.ndarray:
    """Joint configurations following the desired pose at ``times`` (warm-started)."""
    q = np.asarray(q_start, dtype=float).copy()
    out = np.empty((len(times), chain.dof))
    for k, t in enumerate(times):
        sample = trajectory.sample(float(t))
        q, residual = _newton(chain, q, sample[0:3], sample[9:13], rows)
        if residual > 1e-8:
            raise IKError(
                f"the desired path is not reachable near t = {t:.3g} s "
                f"(inverse kinematics residual {residual:.2e})"
            )
        out[k] = q
    return out
