"""The full-rank assumption, proved on a tube around the desired joint path.

Every certificate of Section 5 assumes that ``J`` stays full rank along the motion. Derivation
in ``docs/decay_and_settle_time.md`` (section "Full rank on a tube"). In short:

1. **Lipschitz bound** (proved from the geometry): ``‖J_r(q) − J_r(q')‖₂ <= L |q − q'|``, from
   bounds on every ``∂ col_i / ∂ q_k`` (a rigid rotation about axis ``k`` turns a column with
   it; a joint after ``i`` moves the tool point) and Cauchy–Schwarz.
2. **Along the desired path** ``q_d(t)`` (inverse kinematics at the samples ``t_k``): between
   samples the path moves at most ``v Δt / s`` while ``σ_min >= s`` (``v`` = the closed-form
   peak task speed), so ``s_k = (σ_k + sqrt(σ_k² − 2 L v Δt)) / 2`` bounds ``σ_min`` over each
   interval (continuity). ``σ_path = min_k s_k``.
3. **Tube.** On ``|q − q_d(t)| <= r``, ``σ_min >= σ_r = σ_path − L r``. The joint deviation
   ``δq = q − q_d`` obeys ``|δq'| <= μ L |x_d'| |δq| / (σ_r σ_path) + b(t)``, with
   ``μ = 1`` (square ``J``) or ``√2`` (Wedin's bound for the pseudoinverse), and
   ``∫ b <= B / σ_r + C``: RMRC ``B = ∫ |[Kp p~; Ko eps~]|``, ``C = ∫ |v~| <= |v~_0| / λ(Kv)``;
   RAC (square) ``B = ∫ |[p~'; w~]|``, ``C = 0`` — finite by the certified decay rates. By
   Grönwall, ``|δq(t)| <= (δ_0 + B/σ_r + C) exp(μ L S / (σ_r σ_path))``, ``S = ∫ |x_d'| dt``
   (closed form per segment). If that is ``< r``, the motion never leaves the tube.

The result is the largest initial joint deviation ``δ_0`` for which the tube closes, with its
radius and the proved ``σ_min`` on it. Whether a start in the envelope lies within ``δ_0`` of
``q_d(0)`` depends on which inverse-kinematics branch it is on; the gate compares ``δ_0`` with
the deviation of its own placements (an estimate, reported as such).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qverify.gains import RacGains, RmrcGains, smallest_eigenvalue
from qverify.kinematics import SerialChain, singularity_margin

__all__ = ["TubeResult", "jacobian_lipschitz", "lever_lipschitz", "lever_arm_bounds",
           "path_sigma_lower_bound", "full_rank_tube"]


@dataclass(frozen=True)
class TubeResult:
    """What the tube proof gives (``proved`` False when it does not close)."""

    proved: bool
    lipschitz: float  # L
    sigma_path: float  # proved lower bound of σ_min(J_r) along the desired path
    max_initial_deviation: float  # δ_0 (rad, joint-space 2-norm)
    radius: float  # r
    sigma_tube: float  # proved σ_min on the tube
    reason: str = ""

    def as_dict(self) -> dict:
        return {
            "proved": self.proved,
            "lipschitz_J": self.lipschitz,
            "sigma_path_proved": self.sigma_path,
            "max_initial_joint_deviation": self.max_initial_deviation,
            "tube_radius": self.radius,
            "sigma_min_tube": self.sigma_tube,
            "reason": self.reason,
        }


def lever_arm_bounds(chain: SerialChain) -> np.ndarray:
    """``R_i >= |p − o_i|`` for every ``q`` within the limits: the lengths of the fixed offsets
    from joint ``i`` to the tool plus the travel of the prismatic joints after it."""
    offsets = [float(np.linalg.norm(j.origin_position)) for j in chain.joints[1:]]
    offsets.append(float(np.linalg.norm(chain.tool_position)))
    travel = []
    for joint in chain.joints:
        if joint.kind == "prismatic":
            if not (np.isfinite(joint.lower) and np.isfinite(joint.upper)):
                travel.append(math.inf)
            else:
                travel.append(max(abs(joint.lower), abs(joint.upper)))
        else:
            travel.append(0.0)
    bounds = np.zeros(chain.dof)
    for i in range(chain.dof):
        bounds[i] = sum(offsets[i:]) + sum(travel[i:])
    return bounds


def jacobian_lipschitz(chain: SerialChain, rows: slice = slice(0, 6)) -> float:
    """Proved ``L`` with ``‖J_r(q) − J_r(q')‖₂ <= L |q − q'|₂`` (module docstring, item 1).

    **Where it holds:** for every angle of every revolute joint (the whole circle, not only
    the joint limits), with every prismatic joint within its limits, and for any segment
    between two such configurations (mean-value inequality). ``rows`` selects the task rows of
    ``J = [J_p; J_o]``. The smaller of two proved bounds: the vertex bound on
    ``sup_q sup_{|v|=1} ‖dJ_r(q)[v]‖₂`` of :func:`qverify.proofs.lipschitz.vertex_lipschitz_bound`
    (cached per geometry and rows) and the lever-arm bound :func:`lever_lipschitz`.
    ``tests/test_lipschitz_bound.py`` holds it above dense sampled difference quotients and
    derivative operator norms on the whole circle (``docs/decay_and_settle_time.md`` lists the
    ratios).
    """
    from qverify.proofs.lipschitz import vertex_lipschitz_bound

    return min(vertex_lipschitz_bound(chain, rows), lever_lipschitz(chain, rows))


def lever_lipschitz(chain: SerialChain, rows: slice = slice(0, 6)) -> float:
    """The lever-arm bound on ``L`` (the levers ``R_i`` of :func:`lever_arm_bounds` do not
    depend on ``q``): ``sqrt(Σ_k Σ_i b_ik²) >= sqrt(Σ_k ‖∂J/∂q_k‖_F²)``, ``b_ik`` a bound on
    ``|∂ col_i / ∂ q_k|``; about 2.2 times the sampled supremum."""
    n = chain.dof
    revolute = chain.revolute_mask
    lever = lever_arm_bounds(chain)
    use_p = rows.start == 0
    use_o = rows.stop == 6
    total = 0.0
    for k in range(n):  # ‖∂J/∂q_k‖_F^2 <= Σ_i (bound on ∂ col_i / ∂ q_k)^2
        column_squares = 0.0
        for i in range(n):
            linear = angular = 0.0
            if revolute[i]:
                if k < i:
                    linear = lever[i] if revolute[k] else 0.0  # u_k × col_i, or a translation
                    angular = 1.0 if revolute[k] else 0.0
                else:  # joint k at or after i moves the tool point
                    linear = lever[k] if revolute[k] else 1.0
            elif k < i and revolute[k]:  # a prismatic column u_i turned by joint k
                linear = 1.0
            column_squares += (linear**2 if use_p else 0.0) + (angular**2 if use_o else 0.0)
        total += column_squares
    return math.sqrt(total)


def _task_extents(trajectory, task: str):
    """Per segment ``(t0, t1, ∫|x_d'|, sup|x_d'|)`` in the task's rows (closed form), or None
    when an angle has no closed form (squad)."""
    extents = []
    for t0, t1, length, angle, peak in trajectory.segment_extents():
        if task != "position" and angle is None:
            return None
        total = (length if task != "orientation" else 0.0) + (
            (angle or 0.0) if task != "position" else 0.0
        )
        extents.append((t0, t1, total, total * peak))
    return extents


def path_sigma_lower_bound(t, sigmas, extents, lipschitz: float) -> float:
    """Proved lower bound of ``σ_min`` over the whole desired path from its samples (item 2):
    within ``h`` of a sample where ``σ = σ_k``, while ``σ >= s`` the path moves at most
    ``v h / s``, so ``σ >= σ_k − L v h / s``; the largest ``s`` with ``s <= σ_k − L v h / s``
    is ``(σ_k + sqrt(σ_k² − 4 L v h)) / 2``."""
    bound = math.inf
    for k in range(len(t) - 1):
        speed = _interval_speed(extents, t[k], t[k + 1])
        half = 0.5 * (t[k + 1] - t[k])
        for sigma in (sigmas[k], sigmas[k + 1]):
            disc = sigma**2 - 4.0 * lipschitz * speed * half
            if disc < 0:
                return 0.0
            bound = min(bound, 0.5 * (sigma + math.sqrt(disc)))
    return float(min(bound, float(np.min(sigmas))))


def _interval_speed(extents, t0: float, t1: float) -> float:
    return max((peak for a, b, _, peak in extents if a < t1 and b > t0), default=0.0)


def refine_path(chain, trajectory, rows, t, q, lipschitz: float, extents, depth: int = 10):
    """Insert inverse-kinematics samples (warm-started from the left end) where an interval is
    too long for :func:`path_sigma_lower_bound` to give at least 90% of its end samples'
    ``σ_min``. Each round's midpoints are solved together (:func:`newton_batch`); a midpoint
    the batch leaves unconverged gets the sequential solve, which raises when the path is not
    reachable there."""
    from qverify.inverse_kinematics import newton_batch, track_trajectory

    t, q = np.asarray(t, dtype=float), np.asarray(q, dtype=float)
    for _ in range(depth):
        sigmas = singularity_margin(chain.jacobian(q)[:, rows, :])
        speed = np.array([_interval_speed(extents, a, b) for a, b in zip(t[:-1], t[1:],
                                                                          strict=True)])
        sigma = np.minimum(sigmas[:-1], sigmas[1:])
        # s >= 0.9 σ needs 4 L v h <= 0.36 σ^2 (from s = (σ + sqrt(σ^2 - 4 L v h)) / 2).
        marked = np.flatnonzero(4.0 * lipschitz * speed * 0.5 * np.diff(t) > 0.09 * sigma**2)
        if marked.size == 0 or len(t) > 20000:
            break
        middle = 0.5 * (t[marked] + t[marked + 1])
        desired = trajectory.evaluate(middle)
        solved, residual = newton_batch(chain, q[marked], desired.p, desired.xi, rows)
        for j in np.flatnonzero(~(residual < 1e-8)):
            solved[j] = track_trajectory(chain, q[marked[j]], trajectory, middle[j:j + 1],
                                         rows)[0]
        t = np.insert(t, marked + 1, middle)
        q = np.insert(q, marked + 1, solved, axis=0)
    return t, q


def full_rank_tube(
    chain: SerialChain,
    task: str,
    rows: slice,
    path_t: np.ndarray,
    path_q: np.ndarray,
    trajectory,
    controller: str,
    gains: RmrcGains | RacGains,
    decay,
    velocity: float,
) -> TubeResult:
    """The largest initial joint deviation for which ``J`` provably stays full rank (module
    docstring). ``decay`` is the RMRC's :class:`~qverify.proofs.decay.DecayCertificate` or the
    RAC's pair ``(position, orientation)`` (either may be None for a partial task)."""
    lipschitz = jacobian_lipschitz(chain, rows)
    extents = _task_extents(trajectory, task)
    if extents is None:
        return TubeResult(False, lipschitz, 0.0, 0.0, 0.0, 0.0,
                          "squad has no closed-form path length; use slerp or angle_axis")
    m = len(range(6)[rows])
    mu = 1.0 if m == chain.dof else math.sqrt(2.0)
    length = sum(e[2] for e in extents)
    if controller == "rmrc":
        if decay is None:
            return TubeResult(False, lipschitz, 0.0, 0.0, 0.0, 0.0, "no decay rate")
        alpha, rate, level = decay.parameter, decay.rate, decay.initial_level
        gain = 0.0
        if task != "orientation":
            gain += float(np.linalg.eigvalsh(gains.Kp)[-1]) * math.sqrt(2.0)
        if task != "position":
            gain += float(np.linalg.eigvalsh(gains.Ko)[-1])
        # ∫ gain sqrt(V/α) dt with V <= V_0 e^{-γt}: 2 gain sqrt(V_0/α) / γ.
        task_integral = 2.0 * gain * math.sqrt(level / alpha) / rate
        velocity_integral = velocity / smallest_eigenvalue(gains.Kv)
    else:
        if m != chain.dof:
            return TubeResult(False, lipschitz, 0.0, 0.0, 0.0, 0.0,
                              "the RAC's self-motion is not covered by the tube proof")
        position, orientation = decay
        if position is None or orientation is None:
            return TubeResult(False, lipschitz, 0.0, 0.0, 0.0, 0.0, "no decay rate")
        task_integral = 0.0
        if position is not False:  # |x_p| <= sqrt(V_p / λ_min(P)), V_p <= V_0 e^{-2σt}
            task_integral += 2.0 * math.sqrt(
                position.initial_level / position.extra["lambda_min_P"]
            ) / position.rate
        if orientation is not False:  # |w~| <= sqrt(V_o / μ)
            task_integral += 2.0 * math.sqrt(
                orientation.initial_level / orientation.extra["mu"]
            ) / orientation.rate
        velocity_integral = 0.0

    def closes(sigma_path: float) -> tuple[float, float, float]:
        return _largest_start(
            sigma_path, lipschitz, mu, length, task_integral, velocity_integral
        )

    # The sampled minimum is an upper estimate of the path's σ_min: if the tube cannot close
    # even with it, no refinement can help (closure is monotone in σ_path).
    sampled = float(np.min(singularity_margin(chain.jacobian(path_q)[:, rows, :])))
    if closes(sampled)[0] <= 0:
        return TubeResult(False, lipschitz, 0.0, 0.0, 0.0, 0.0,
                          "the tube does not close for this envelope and path")
    from qverify.inverse_kinematics import IKError

    try:
        path_t, path_q = refine_path(chain, trajectory, rows, path_t, path_q, lipschitz, extents)
    except IKError as exc:
        return TubeResult(False, lipschitz, 0.0, 0.0, 0.0, 0.0, str(exc))
    sigmas = singularity_margin(chain.jacobian(path_q)[:, rows, :])
    sigma_path = path_sigma_lower_bound(path_t, sigmas, extents, lipschitz)
    if not sigma_path > 0:
        return TubeResult(False, lipschitz, 0.0, 0.0, 0.0, 0.0,
                          "no positive σ_min proved along the desired path")
    start, radius, sigma_tube = closes(sigma_path)
    if start <= 0:
        return TubeResult(False, lipschitz, sigma_path, 0.0, 0.0, 0.0,
                          "the tube does not close for this envelope and path")
    # Shrink the certified start by a relative 1e-9 so that "< r" holds strictly.
    return TubeResult(True, lipschitz, sigma_path, start * (1 - 1e-9), radius, sigma_tube)


def _largest_start(sigma_path, lipschitz, mu, length, task_integral, velocity_integral):
    """``max_r δ_0(r)`` with ``δ_0(r) = r e^{-μ L S / (σ_r σ_path)} − B/σ_r − C`` (grid)."""
    best = (0.0, 0.0, 0.0)
    for fraction in np.linspace(0.005, 0.995, 400):
        radius = fraction * sigma_path / lipschitz
        sigma_tube = sigma_path - lipschitz * radius
        exponent = mu * lipschitz * length / (sigma_tube * sigma_path)
        if exponent > 700.0:
            continue
        start = radius / math.exp(exponent) - task_integral / sigma_tube - velocity_integral
        if start > best[0]:
            best = (start, radius, sigma_tube)
    return best
