"""Closed-loop error dynamics and the paper's Lyapunov functions (Sections 5.2–5.3).

Pure numpy, vectorised over leading batch dimensions. Quaternion errors are wxyz:
``xi~ = [eta~, eps~]``; angular velocities are in the base frame.

* RMRC closed loop (57) on ``D_rr = R^3 × S^3 × R^n`` with state ``(p~, eta~, eps~, v~)``:
  ``p~' = -Kp p~ + J_p v~``, ``eta~' = 1/2 eps~^T (Ko eps~ - J_o v~)``,
  ``eps~' = -1/2 (eta~ I + S(eps~)) (Ko eps~ - J_o v~) - S(eps~) w_d``, ``v~' = -Kv v~``.
* RAC orientation closed loop (61)/(62) with state ``(eta~, eps~, w~)``:
  ``eta~' = -1/2 eps~^T w~``, ``eps~' = 1/2 (eta~ I + S(eps~)) w~ - S(eps~) w_d``,
  ``w~' = -kv w~ - Kpo eps~``; and the position part ``p~'' + Kvp p~' + Kpp p~ = 0``.
* ``V = α [eps~^T eps~ + (eta~ - 1)^2 + 1/2 p~^T p~] + 1/2 v~^T v~`` (RMRC), ``V(E2) = 4α``.
* ``V_o = (eta~ - 1)^2 + eps~^T eps~ + 1/2 w~^T Kpo^{-1} w~ + β eps~^T w~`` (RAC), ``V_o(E2) = 4``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

__all__ = [
    "rmrc_error_rates",
    "rac_orientation_rates",
    "rmrc_lyapunov",
    "rmrc_lyapunov_rate",
    "rac_orientation_lyapunov",
    "rac_orientation_lyapunov_rate",
]


def _matvec(matrix: Array, vectors: Array) -> Array:
    return np.einsum("...ij,...j->...i", matrix, vectors)


def rmrc_error_rates(
    p_err: Array,
    eta_err: Array,
    eps_err: Array,
    v_err: Array,
    Kp: Array,
    Ko: Array,
    Kv: Array,
    J_p: Array,
    J_o: Array,
    w_d: Array,  # noqa: N803
) -> tuple[Array, Array, Array, Array]:
    """Right-hand side of the RMRC closed loop (57), corrected layout (MATH.md)."""
    y = _matvec(Ko, eps_err) - _matvec(J_o, v_err)
    p_rate = -_matvec(Kp, p_err) + _matvec(J_p, v_err)
    eta_rate = 0.5 * np.sum(eps_err * y, axis=-1)
    eps_rate = -0.5 * (eta_err[..., None] * y + np.cross(eps_err, y)) - np.cross(eps_err, w_d)
    v_rate = -_matvec(Kv, v_err)
    return p_rate, eta_rate, eps_rate, v_rate


def rac_orientation_rates(
    eta_err: Array,
    eps_err: Array,
    w_err: Array,
    Kpo: Array,
    kv: float,
    w_d: Array,  # noqa: N803
) -> tuple[Array, Array, Array]:
    """Right-hand side of the RAC orientation closed loop (61)/(62) with (47)."""
    eta_rate = -0.5 * np.sum(eps_err * w_err, axis=-1)
    eps_rate = 0.5 * (eta_err[..., None] * w_err + np.cross(eps_err, w_err)) - np.cross(
        eps_err, w_d
    )
    w_rate = -kv * w_err - _matvec(Kpo, eps_err)
    return eta_rate, eps_rate, w_rate


def rmrc_lyapunov(alpha: float, p_err: Array, eta_err: Array, eps_err: Array, v_err: Array):
    """``V = α [eps~^T eps~ + (eta~ - 1)^2 + 1/2 p~^T p~] + 1/2 v~^T v~`` (Section 5.2)."""
    return alpha * (
        np.sum(eps_err**2, axis=-1) + (eta_err - 1.0) ** 2 + 0.5 * np.sum(p_err**2, axis=-1)
    ) + 0.5 * np.sum(v_err**2, axis=-1)


def rmrc_lyapunov_rate(
    alpha: float,
    p_err,
    eta_err,
    eps_err,
    v_err,
    Kp,
    Ko,
    Kv,
    J_p,
    J_o,
    w_d,  # noqa: N803
) -> Array:
    """``V_dot`` along (57), by the chain rule on the exact right-hand side."""
    p_rate, eta_rate, eps_rate, v_rate = rmrc_error_rates(
        p_err, eta_err, eps_err, v_err, Kp, Ko, Kv, J_p, J_o, w_d
    )
    return alpha * (
        2.0 * np.sum(eps_err * eps_rate, axis=-1)
        + 2.0 * (eta_err - 1.0) * eta_rate
        + np.sum(p_err * p_rate, axis=-1)
    ) + np.sum(v_err * v_rate, axis=-1)


def rac_orientation_lyapunov(beta: float, eta_err, eps_err, w_err, Kpo_inverse: Array):  # noqa: N803
    """``V_o = (eta~-1)^2 + eps~^T eps~ + 1/2 w~^T Kpo^{-1} w~ + β eps~^T w~`` (Section 5.3)."""
    return (
        (eta_err - 1.0) ** 2
        + np.sum(eps_err**2, axis=-1)
        + 0.5 * np.sum(w_err * _matvec(Kpo_inverse, w_err), axis=-1)
        + beta * np.sum(eps_err * w_err, axis=-1)
    )


def rac_orientation_lyapunov_rate(
    beta: float,
    eta_err,
    eps_err,
    w_err,
    Kpo: Array,
    kv: float,
    w_d,  # noqa: N803
) -> Array:
    """``V_o_dot`` along (62), by the chain rule on the exact right-hand side."""
    kpo_inverse = np.linalg.inv(Kpo)
    eta_rate, eps_rate, w_rate = rac_orientation_rates(eta_err, eps_err, w_err, Kpo, kv, w_d)
    return (
        2.0 * (eta_err - 1.0) * eta_rate
        + 2.0 * np.sum(eps_err * eps_rate, axis=-1)
        + np.sum(w_err * _matvec(kpo_inverse, w_rate), axis=-1)
        + beta * (np.sum(eps_rate * w_err, axis=-1) + np.sum(eps_err * w_rate, axis=-1))
    )
