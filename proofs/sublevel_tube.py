"""Full rank along the motion from the certified sublevel set, without Grönwall.

The certificates of Section 5 keep the Lyapunov function below its value at the start, so the
task error stays bounded for all time: ``|p~(t)| <= P`` and the orientation error angle
``θ(t) <= Θ``, ``E = sqrt(P² + Θ²)`` (the pose distance on the controlled rows). The joint
deviation from the desired path ``q_d(t)`` (the inverse-kinematics branch of ``start_q``)
then follows from a local inverse, not from integrating its growth:

* **Local inverse.** On the ball ``|q − q_d| <= r``, ``‖J_r(q) − J_r(q_d)‖ <= L r`` (``L`` the
  proved Lipschitz constant of :func:`qverify.proofs.full_rank.jacobian_lipschitz`). Along
  the segment from ``q_d`` to ``q``, the position moves by ``∫ J_p Δ`` and the rotation's
  angular velocity is ``J_o(q_d) Δ`` plus at most ``L r |Δ|``, so (Minkowski, and the
  triangle inequality on SO(3) while ``kJo r <= π``) the pose distance obeys
  ``D(q, q_d) >= (σ − L r) |q − q_d|`` with ``σ = σ_min(J_r(q_d)) >= σ_path`` (square
  ``J_r``).
* **Trap.** If ``E / (σ_path − L r) < r`` and the start lies within ``r`` of ``q_d(0)``, the
  deviation can never reach ``r``: up to the first time it would, ``J`` is full rank and the
  arm is in the joint box (when the tube clears the limits), so the certificate holds and
  ``|q − q_d| <= E / (σ_path − L r) < r``. The smallest such ``r`` is
  ``2E / (σ_path + sqrt(σ_path² − 4 L E))``: the tube closes exactly when
  ``E < σ_path² / (4 L)``.

Redundant arms (``J_r`` wider than tall) are not covered: the self-motion is not trapped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qverify.gains import RacGains, RmrcGains

__all__ = ["SublevelTube", "task_error_bound", "sublevel_tube"]

_GRID = 2000  # cells of the w-interval for the RMRC's joint bound on (P, Θ)


@dataclass(frozen=True)
class SublevelTube:
    proved: bool
    error_bound: float  # E (m and rad combined, on the controlled rows)
    closing_error: float  # σ_path² / (4L): the largest E for which the tube closes
    radius: float  # r (rad), when proved
    sigma_tube: float  # σ_path − L r, when proved
    reason: str = ""

    def as_dict(self) -> dict:
        return {
            "proved": self.proved,
            "task_error_bound": self.error_bound,
            "closing_task_error": self.closing_error,
            "shortfall": (self.error_bound / self.closing_error
                          if self.closing_error > 0 else math.inf),
            "tube_radius": self.radius,
            "sigma_min_tube": self.sigma_tube,
            "reason": self.reason,
        }


def _angle(w: float) -> float:
    """Rotation angle (folded to ``[0, π]``) of an error quaternion with ``1 − η~ = w``."""
    w = min(max(w, 0.0), 2.0)
    return min(2.0 * math.acos(1.0 - w), math.pi) if w <= 1.0 else math.pi


def _rmrc_error_bound(level_over_alpha: float, task: str) -> float:
    """``max sqrt(P² + Θ²)`` over ``2w + P²/2 <= c`` (the RMRC's ``V/α`` without ``|v~|``):
    ``P² = 2(c − 2w)`` falls and ``Θ(w)`` rises with ``w``, so on each grid cell
    ``[w_i, w_{i+1}]`` the value is at most ``2(c − 2 w_i) + Θ(w_{i+1})²``."""
    c = level_over_alpha
    if task == "position":
        return math.sqrt(2.0 * c)
    if task == "orientation":
        return _angle(c / 2.0)
    top = min(c / 2.0, 2.0)
    grid = np.linspace(0.0, top, _GRID + 1)
    worst = 0.0
    for low, high in zip(grid[:-1], grid[1:], strict=True):
        worst = max(worst, 2.0 * max(c - 2.0 * low, 0.0) + _angle(high) ** 2)
    return math.sqrt(worst) * (1 + 1e-12)


def task_error_bound(controller, task, gains, certificate, envelope, decay_parts=None) -> float:
    """Proved ``sup_t sqrt(|p~|² + θ²)`` along the motion from every start of the envelope
    (``inf`` when the certificates give none). ``certificate``: the proofs' figures
    (``roa_alpha`` of the RMRC); ``decay_parts``: the RAC's ``(position, orientation)``
    decay certificates (:func:`qverify.proofs.decay.rac_decay_parts`)."""
    if controller == "rmrc":
        assert isinstance(gains, RmrcGains)
        alpha = certificate.get("roa_alpha")
        if alpha is None:
            alpha = certificate.get("alpha")
        if not (alpha and alpha > 0):
            return math.inf
        theta = min(envelope.orientation_rad, 2 * math.pi) if task != "position" else 0.0
        position = envelope.position_m if task != "orientation" else 0.0
        level = alpha * (2.0 - 2.0 * math.cos(theta / 2.0) + 0.5 * position**2) \
            + 0.5 * envelope.velocity**2
        if not level < 4.0 * alpha:
            return math.inf
        return _rmrc_error_bound(level / alpha, task)
    assert isinstance(gains, RacGains)
    if decay_parts is None:
        return math.inf
    position, orientation = decay_parts
    squares = 0.0
    if position is not False:
        if position is None:
            return math.inf
        squares += position.initial_level / position.extra["lambda_min_P"]
    if orientation is not False:
        if orientation is None:
            return math.inf
        ell = 1.0 / float(np.linalg.eigvalsh(gains.Kpo)[-1])
        lower = 1.0 - orientation.parameter**2 / (2.0 * ell)
        if not lower > 0:
            return math.inf
        squares += _angle(orientation.initial_level / (2.0 * lower)) ** 2
    return math.sqrt(squares) * (1 + 1e-12)


def sublevel_tube(
    error_bound: float, sigma_path: float, lipschitz: float, kjo: float, square: bool
) -> SublevelTube:
    """The trap of the module docstring for a task error bound ``E``."""
    closing = sigma_path**2 / (4.0 * lipschitz) if lipschitz > 0 else math.inf
    if not square:
        return SublevelTube(False, error_bound, closing, 0.0, 0.0,
                            "a redundant arm's self-motion is not trapped by the task error")
    if not math.isfinite(error_bound):
        return SublevelTube(False, error_bound, closing, 0.0, 0.0,
                            "no bound on the task error (the envelope is not certified)")
    if not sigma_path > 0:
        return SublevelTube(False, error_bound, closing, 0.0, 0.0,
                            "no positive σ_min proved along the desired path")
    if not error_bound < closing:
        return SublevelTube(
            False, error_bound, closing, 0.0, 0.0,
            f"the task error bound E = {error_bound:.3g} exceeds σ_path²/(4L) = {closing:.3g} "
            f"({error_bound / closing:.3g}x too large)",
        )
    root = math.sqrt(sigma_path**2 - 4.0 * lipschitz * error_bound)
    smallest = 2.0 * error_bound / (sigma_path + root)
    largest = (sigma_path + root) / (2.0 * lipschitz)
    radius = min(smallest * (1 + 1e-6) + 1e-15, 0.5 * (smallest + largest))
    if kjo * radius > math.pi:
        return SublevelTube(False, error_bound, closing, 0.0, 0.0,
                            "the tube is too wide for the rotation's local inverse (kJo r > π)")
    return SublevelTube(True, error_bound, closing, radius, sigma_path - lipschitz * radius)
