"""The full proof set for one controller configuration, without simulation.

:func:`prove` runs, in order: ``gains_valid``, the gain conditions (``condition_59`` and the
full-matrix form for the RMRC; ``condition_63`` and ``condition_64`` for the RAC),
``jacobian_bounds``, ``roa_envelope``, ``e2_unstable``, ``singularity_margin`` and
``sampled_data``. Each returns a :class:`~qverify.proofs.status.CheckResult`; the figures a
reviewer needs are collected in ``certificate``. Proved quantities and estimates are kept
apart: the certificate uses only proved bounds; sampled figures carry ``_sampled``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from qverify.proofs import sdp
from qverify.proofs.decay import rac_decay, rac_decay_parts, rmrc_decay
from qverify.proofs.full_rank import full_rank_tube
from qverify.proofs.gain_conditions import (
    check_condition_59,
    check_condition_63,
    check_condition_64,
    check_full_matrix_rmrc,
    sampled_workspace_alpha,
)
from qverify.proofs.instability import check_e2_unstable_rac, check_e2_unstable_rmrc
from qverify.proofs.jacobian_bounds import jacobian_bounds
from qverify.proofs.roa import (
    Envelope,
    RacRegion,
    RmrcRegion,
    SamplingTooCostly,
    sample_rac_convergence,
    sample_rmrc_convergence,
)
from qverify.proofs.sampled_data import check_computation_delay, check_sampled_data
from qverify.proofs.status import CheckResult, Status, combine
from qverify.proofs.sublevel_tube import sublevel_tube, task_error_bound

from qverify.control_laws import solve_task
from qverify.errors import QverifyError
from qverify.gains import (
    ALL_GAINS,
    TASK_GAINS,
    GainError,
    RacGains,
    RmrcGains,
    build_gains,
    unused_gains,
)
from qverify.inverse_kinematics import IKError, track_trajectory
from qverify.joint_limits import limit_report
from qverify.kinematics import SerialChain, singularity_margin, task_rows
from qverify.trajectory import Trajectory

__all__ = ["ProofInputs", "ProofReport", "prove", "validate_gains"]


@dataclass
class ProofInputs:
    """What the proofs need to know about one closed loop."""

    chain: SerialChain
    controller: str
    gains: dict[str, Any] | RmrcGains | RacGains
    trajectory: Trajectory
    start_q: np.ndarray
    task: str = "pose"
    control_rate_hz: float | None = None
    envelope: Envelope | None = None
    min_singularity_margin: float = 0.0
    settle_time_s: float | None = None  # required settle time, for the settle_time check
    tolerance_position_m: float = 1e-3
    tolerance_orientation_deg: float = 0.1
    margin: float = 1e-6
    empirical_samples: int = 0
    jacobian_samples: int = 8000
    computation_delay_samples: int = 0  # torque applied this many periods late
    payload_scale: float = 1.0  # the controller's model carries this x the flange payload


@dataclass
class ProofReport:
    checks: list[CheckResult]
    certificate: dict[str, Any]
    evidence: dict[str, Any] = field(default_factory=dict)
    timing: dict[str, float] = field(default_factory=dict)

    @property
    def verdict(self) -> Status:
        return combine([c.status for c in self.checks])

    def check(self, check_id: str) -> CheckResult:
        for c in self.checks:
            if c.id == check_id:
                return c
        raise KeyError(check_id)


def validate_gains(
    controller: str, gains: Any, dof: int, task: str = "pose"
) -> tuple[CheckResult, Any]:
    """``gains_valid``: SPD gains of the right size (and ``Kvo = kv I`` for the RAC); a
    partial task needs only the gains it reads (:data:`qverify.gains.TASK_GAINS`)."""
    if isinstance(gains, (RmrcGains, RacGains)):
        return CheckResult(
            "gains_valid", Status.PASS, "gains are symmetric positive definite"
        ), gains
    required = TASK_GAINS[(controller, task)]
    accepted = ALL_GAINS[controller]
    missing = [k for k in required if k not in gains]
    unknown = [k for k in gains if k not in accepted]
    if missing or unknown:
        parts = []
        if missing:
            parts.append(f"missing {missing}")
        if unknown:
            parts.append(f"unexpected {unknown}")
        return CheckResult(
            "gains_valid",
            Status.FAIL,
            f"gains for {controller} ({task} task): expected {list(required)}, "
            f"{'; '.join(parts)}",
        ), None
    try:
        built = build_gains(controller, task, dict(gains), dof)
    except GainError as exc:
        return CheckResult("gains_valid", Status.FAIL, str(exc)), None
    unused = [k for k in unused_gains(controller, task) if k in gains]
    reason = "gains are symmetric positive definite"
    if unused:
        reason += f"; {', '.join(unused)} not used by the {task} task"
    return CheckResult("gains_valid", Status.PASS, reason, {"unused_gains": unused}), built


def _skipped(check_id: str, why: str) -> CheckResult:
    return CheckResult(check_id, Status.SKIPPED, why)


def _not_applicable(check_id: str, why: str) -> CheckResult:
    return CheckResult(check_id, Status.NOT_APPLICABLE, why)


# Marks the position task's region of attraction: the whole space (no E2, a linear cascade).
GLOBAL_POSITION_REGION = object()


def placement_deviation_bound(
    sigma_start: float, lipschitz: float, position_m: float, orientation_rad: float
) -> float:
    """Proved ``|q(0) − start_q|`` for every start of the envelope on ``start_q``'s branch.

    A start with task error ``(p~, θ)`` is reached from ``start_q`` by the least-norm
    continuation ``q' = J_r^+ x'`` along the straight line and the geodesic
    (``|x'| = D = sqrt(|p~|² + θ²)`` on the controlled rows). With ``ℓ(s)`` the joint path
    length, ``σ_min(J_r) >= σ_0 − L ℓ`` (Weyl, ``L`` the proved Lipschitz constant of
    ``J_r``), so ``ℓ' <= D / (σ_0 − L ℓ)``, i.e. ``σ_0 ℓ − L ℓ²/2 <= D s``: while
    ``D < σ_0² / (2L)`` the length stays below ``(σ_0 − sqrt(σ_0² − 2 L D)) / L``, and the
    continuation never meets a singularity. ``inf`` when the envelope is too large for that.
    """
    distance = math.hypot(position_m, orientation_rad)
    if distance == 0.0:
        return 0.0
    if not (sigma_start > 0 and lipschitz > 0):
        return math.inf
    discriminant = sigma_start**2 - 2.0 * lipschitz * distance
    if discriminant <= 0:
        return math.inf
    # Rationalised form (no cancellation for small D), rounded up by a relative 1e-12.
    return 2.0 * distance / (sigma_start + math.sqrt(discriminant)) * (1 + 1e-12)


def _path_limit_clearance(chain, path, times, extents, sigma_path) -> float:
    """Proved smallest distance of the desired joint path to a joint position limit: the
    samples' distance less what the path can move between samples (``|q_d'| <= |x_d'| /
    σ_path``). ``inf`` for an arm without position limits."""
    lower, upper = chain.lower_limits, chain.upper_limits
    if not (np.any(np.isfinite(lower)) or np.any(np.isfinite(upper))):
        return math.inf
    if extents is None or not sigma_path > 0:
        return -math.inf
    clearance = np.minimum(path - lower, upper - path)  # inf where a joint is unlimited
    per_sample = np.min(clearance, axis=1)
    travel = 0.0
    for k in range(len(times) - 1):
        speed = max((peak for a, b, _, peak in extents if a < times[k + 1] and b > times[k]),
                    default=0.0)
        travel = max(travel, speed * 0.5 * (times[k + 1] - times[k]) / sigma_path)
    return float(np.min(per_sample) - travel)


def _squad_extents(trajectory, task):
    """Per segment ``(t0, t1, ∫|x_d'| bound, sup |x_d'| bound)`` of a squad path from the
    proved ``sup ||w_d||`` (:meth:`qverify.trajectory.Trajectory.peak_angular_speed`) and the
    straight position segments; None when that bound is only an estimate."""
    peak = trajectory.peak_angular_speed()
    if not (peak.exact and math.isfinite(peak.value)):
        return None
    extents = []
    for t0, t1, length, _, speed in trajectory.segment_extents():
        linear = length * speed if task != "orientation" else 0.0
        angular = peak.value if task != "position" else 0.0
        top = math.hypot(linear, angular)
        extents.append((t0, t1, top * (t1 - t0), top))
    return extents


def proved_path_sigma(chain, trajectory, task, rows, times, path):
    """Proved lower bound of ``σ_min(J_r)`` along the whole desired path
    (:func:`qverify.proofs.full_rank.path_sigma_lower_bound` on a refined sampling), with the
    refined samples; ``(0, reason)`` when no bound can be proved."""
    from qverify.proofs.full_rank import (
        _task_extents,
        jacobian_lipschitz,
        path_sigma_lower_bound,
        refine_path,
    )

    lipschitz = jacobian_lipschitz(chain, rows)
    extents = _task_extents(trajectory, task)
    if extents is None:
        extents = _squad_extents(trajectory, task)
    if extents is None:
        return 0.0, "no proved bound on the path's angular speed", lipschitz, extents
    try:
        t, q = refine_path(chain, trajectory, rows, times, path, lipschitz, extents)
    except IKError as exc:
        return 0.0, str(exc), lipschitz, extents
    sigmas = singularity_margin(chain.jacobian(q)[:, rows, :])
    bound = path_sigma_lower_bound(t, sigmas, extents, lipschitz)
    return bound, f"Lipschitz bound L = {lipschitz:.3g} over {len(t)} samples", lipschitz, extents


def _full_rank(inputs, gains, certificate, path, times, rows, evidence, path_proof) -> str:
    """The full-rank and joint-box premises: the tube proof (:mod:`qverify.proofs.full_rank`),
    the proved distance of the envelope's starts from ``start_q``
    (:func:`placement_deviation_bound`) and the path's clearance of the joint limits; returns
    a phrase for singularity_margin."""
    envelope = inputs.envelope
    if envelope is None:
        return "full rank along the motion: no envelope, the motion is the desired path"
    decay = _decay(
        inputs, gains, certificate, certificate.get("kJp_used", 0.0),
        certificate.get("kJo_used", 0.0), certificate.get("w_d_max", 0.0), for_tube=True,
    )
    tube = full_rank_tube(
        inputs.chain, inputs.task, rows, times, path, inputs.trajectory, inputs.controller,
        gains, decay, envelope.velocity,
    )
    sigma_path, _, lipschitz, extents = path_proof
    position = envelope.position_m if inputs.task != "orientation" else 0.0
    angle = envelope.orientation_rad if inputs.task != "position" else 0.0
    sigma_start = float(singularity_margin(inputs.chain.jacobian(path[0])[rows]))
    placement = placement_deviation_bound(sigma_start, lipschitz, position, angle)
    square = len(range(6)[rows]) == inputs.chain.dof
    error_bound = task_error_bound(
        inputs.controller, inputs.task, gains, certificate, envelope,
        decay if inputs.controller == "rac" else None,
    )  # fmt: skip
    trap = sublevel_tube(error_bound, sigma_path, lipschitz,
                         certificate.get("kJo_used", 0.0), square)
    # Either proof will do; the trap (no exponential growth) is tried first.
    candidates = [
        ("sublevel set", trap.proved, trap.radius, trap.sigma_tube, trap.radius),
        ("Grönwall", tube.proved, tube.radius, tube.sigma_tube, tube.max_initial_deviation),
    ]
    method, proved, radius, sigma_tube, allowed = next(
        (c for c in candidates if c[1] and placement < c[4]), candidates[0] if trap.proved
        else candidates[1],
    )
    covered = bool(proved and placement < allowed)
    clearance = _path_limit_clearance(inputs.chain, path, times, extents, sigma_path)
    box_covered = bool(covered and clearance >= radius)
    tube_record = tube.as_dict()
    tube_record["tube_reason"] = tube_record.pop("reason")  # not the check's own reason
    record = {**tube_record, "method": method, "tube_radius": radius,
              "sigma_min_tube": sigma_tube, "proved": bool(proved),
              "sublevel_tube": trap.as_dict(),
              "placement_joint_deviation_bound": placement,
              "envelope_covered": covered, "path_limit_clearance": clearance,
              "joint_box_covered": box_covered}
    if not covered and math.isfinite(trap.closing_error) and trap.closing_error > 0:
        record["tube_closes_up_to_scale"] = _closing_scale(
            inputs, gains, certificate, decay, sigma_path, lipschitz, square
        )
    evidence["full_rank"] = record
    certificate["full_rank"] = record
    if not proved:
        return (f"full rank along the motion not proved: {trap.reason}; Grönwall tube: "
                f"{tube.reason}")
    text = (
        f"J proved full rank (σ_min ≥ {sigma_tube:.3g}) on a tube of radius {radius:.3g} rad "
        f"around the desired path ({method}); the envelope's starts on start_q's branch lie "
        f"within {placement:.3g} rad (proved): " + ("covered" if covered else "not covered")
    )
    if covered:
        text += ("; the tube clears the joint limits" if box_covered else
                 f"; the tube reaches the joint limits (clearance {clearance:.3g} rad)")
    return text


def _closing_scale(inputs, gains, certificate, decay, sigma_path, lipschitz, square) -> float:
    """Largest factor on the envelope for which the sublevel-set tube closes (bisection)."""
    kjo = certificate.get("kJo_used", 0.0)

    def closes(factor: float) -> bool:
        scaled = inputs.envelope.scaled(factor)
        parts = None
        if inputs.controller == "rac":
            parts = _decay(replace(inputs, envelope=scaled), gains, certificate,
                           certificate.get("kJp_used", 0.0), kjo,
                           certificate.get("w_d_max", 0.0), for_tube=True)
        bound = task_error_bound(inputs.controller, inputs.task, gains, certificate, scaled,
                                 parts)
        return sublevel_tube(bound, sigma_path, lipschitz, kjo, square).proved

    # Geometric bisection (the scale that closes is often far below 1): 2^-20 .. 1.
    low, high = -20.0, 0.0
    if not closes(2.0**low):
        return 0.0
    for _ in range(12 if inputs.controller == "rac" else 30):
        middle = 0.5 * (low + high)
        low, high = (middle, high) if closes(2.0**middle) else (low, middle)
    return 2.0**low


def _decay(inputs, gains, certificate, kjp, kjo, w_d_max, for_tube: bool = False):
    """The certified decay (:mod:`qverify.proofs.decay`) from the worst state of the envelope:
    for the settle time, or (``for_tube``) what the full-rank tube needs (the RMRC's α that
    minimises ``∫ sqrt(V/α)``, the RAC's two loops)."""
    envelope = inputs.envelope
    common = (
        envelope.position_m,
        envelope.orientation_rad,
        envelope.velocity,
        inputs.tolerance_position_m,
        math.radians(inputs.tolerance_orientation_deg),
        inputs.task,
    )
    if inputs.controller == "rmrc":
        alpha_max = certificate.get("alpha_max", math.nan)
        objective = "integral" if for_tube else "settle"
        return rmrc_decay(gains, kjp, kjo, alpha_max, *common, objective=objective)
    # A position task has no orientation loop, hence no β.
    beta_max = certificate.get("beta_max", math.inf if inputs.task == "position" else math.nan)
    rac = rac_decay_parts if for_tube else rac_decay
    return rac(gains, kjp, kjo, beta_max, w_d_max, *common)


def _settle_time(inputs, gains, certificate, kjp, kjo, w_d_max) -> CheckResult:
    """``settle_time``: a proved bound on the time to reach the tolerance from the worst state
    of the envelope (:mod:`qverify.proofs.decay`), against ``settle_time_s``."""
    envelope = inputs.envelope
    if envelope is None:
        return _skipped("settle_time", "no initial_error envelope requested")
    decay = _decay(inputs, gains, certificate, kjp, kjo, w_d_max)
    if decay is None:
        return CheckResult(
            "settle_time",
            Status.INCONCLUSIVE,
            "no decay rate certified for this envelope (the gain condition or the envelope "
            "check did not pass)",
        )
    certificate.update(
        certified_decay_rate=decay.rate,
        proved_settle_time_s=decay.settle_time_s,
        decay_loop=decay.loop,
        decay_parameter=decay.parameter,
        decay_initial_level=decay.initial_level,
    )
    details = decay.as_dict()
    proved = (
        f"V decays at least as e^(-{decay.rate:.4g} t) from every state of the envelope, so the "
        f"error is within tolerance from t = {decay.settle_time_s:.3g} s on (certificate of the "
        "reduced error dynamics: ideal model, continuous time)"
    )
    required = inputs.settle_time_s
    if required is None:
        return CheckResult(
            "settle_time", Status.SKIPPED, f"no settle_time_s requested; {proved}", details
        )
    if decay.settle_time_s <= required:
        return CheckResult(
            "settle_time", Status.PASS, f"{proved} ≤ required {required:g} s", details
        )
    return CheckResult(
        "settle_time",
        Status.INCONCLUSIVE,
        f"the proved bound {decay.settle_time_s:.3g} s exceeds the required {required:g} s; "
        "a loose bound is not a disproof (the simulation check judges the observed settling)",
        details,
    )


def _sample(inputs, gains, region, envelope, jacobian0, peak, scale):
    """Empirical ROA sampling of the error dynamics (evidence, :mod:`qverify.proofs.roa`),
    stratified out to 1.2x the certified set's reach along each error axis (capped at 1e3 so
    the log-uniform third keeps ~370 samples per doubling of scale at 10^4 samples)."""
    scale_max = min(max(2.0, 1.2 * scale, 1.2 * region.reach(envelope)), 1e3)
    if inputs.controller == "rmrc":
        return sample_rmrc_convergence(
            gains, region, envelope, jacobian0[:3], jacobian0[3:], peak.value,
            count=inputs.empirical_samples, scale_max=scale_max, density="stratified",
        )
    return sample_rac_convergence(
        gains, region, envelope, peak.value, count=inputs.empirical_samples,
        scale_max=scale_max, density="stratified",
    )


def _path_joint_limits(chain, evidence, trajectory, rows) -> CheckResult:
    """``joint_limits`` for the desired path: the nominal joint motion (``q_dot = J^+ x_d_dot``,
    what both controllers do at zero error) within the position and velocity limits."""
    path = evidence.get("path_q")
    if path is None:
        return CheckResult(
            "joint_limits",
            Status.INCONCLUSIVE,
            "the desired path could not be followed by inverse kinematics (see "
            "singularity_margin)",
        )
    times = evidence["path_t"]
    samples = trajectory.evaluate(times)
    task_velocity = np.concatenate([samples.p_dot, samples.w], axis=1)[:, rows]
    jacobians = chain.jacobian(path)[:, rows, :]
    path_velocity = np.stack(
        [solve_task(j, v) for j, v in zip(jacobians, task_velocity, strict=True)]
    )
    evidence["path_q_dot"] = path_velocity
    reports = limit_report(chain, times, path, path_velocity)
    details = {"path": [r.as_dict() for r in reports]}
    if not reports:
        return CheckResult(
            "joint_limits", Status.PASS, "the arm declares no joint limits", details
        )
    violated = [r for r in reports if r.violated]
    if violated:
        return CheckResult(
            "joint_limits",
            Status.FAIL,
            "desired path: " + "; ".join(r.describe() for r in violated),
            details,
        )
    worst = min(reports, key=lambda r: r.margin)
    return CheckResult(
        "joint_limits",
        Status.PASS,
        "the desired path stays within the joint "
        + " and ".join(r.kind for r in reports)
        + " limits; "
        + worst.describe(),
        details,
    )


def _singularity_check(inputs, gains, certificate, evidence, q0, times, rows) -> CheckResult:
    """``singularity_margin``: the proved ``σ_min(J_r)`` along the desired path against
    ``min_singularity_margin``; a singular start or path fails, naming the configuration."""
    chain = inputs.chain
    required = inputs.min_singularity_margin
    sigma_start = float(singularity_margin(chain.jacobian(q0)[rows]))
    if not sigma_start > max(required, 0.0):
        return CheckResult(
            "singularity_margin", Status.FAIL,
            f"the start configuration q = {np.array2string(q0, precision=4)} has "
            f"σ_min(J) = {sigma_start:.4g}" + (f" < required {required:g}" if required > 0
                                              else ": J is singular there"),
            {"min_sigma_min": sigma_start, "configuration": q0.tolist()},
        )  # fmt: skip
    try:
        path = track_trajectory(chain, q0, inputs.trajectory, times, rows)
    except (IKError, QverifyError) as exc:
        return CheckResult("singularity_margin", Status.FAIL, str(exc))
    margins = singularity_margin(chain.jacobian(path)[:, rows, :])
    worst = int(np.argmin(margins))
    sampled = float(margins[worst])
    certificate["min_singularity_margin_sampled"] = sampled
    evidence["path_q"] = path
    evidence["path_t"] = times
    evidence["path_sigma_min"] = margins
    if sampled < required or not sampled > 0:
        certificate["min_singularity_margin"] = sampled
        return CheckResult(
            "singularity_margin", Status.FAIL,
            f"σ_min(J) along the desired path falls to {sampled:.4g} < required {required:g} "
            f"at t = {times[worst]:.3g} s, q = {np.array2string(path[worst], precision=4)}",
            {"min_sigma_min": sampled, "t": float(times[worst]),
             "configuration": path[worst].tolist(), "evidence_kind": "sampled"},
        )  # fmt: skip
    path_proof = proved_path_sigma(chain, inputs.trajectory, inputs.task, rows, times, path)
    proved, how = path_proof[0], path_proof[1]
    certificate["min_singularity_margin"] = proved
    certificate["sigma_path_proved"] = proved
    tube = _full_rank(inputs, gains, certificate, path, times, rows, evidence, path_proof)
    details = {"min_sigma_min": proved, "min_sigma_min_sampled": sampled,
               **evidence.get("full_rank", {})}
    if proved > 0 and proved >= required:
        return CheckResult(
            "singularity_margin", Status.PASS,
            f"σ_min(J) ≥ {proved:.4g} along the whole desired path (proved: {how}; sampled "
            f"minimum {sampled:.4g}; required {required:g}); {tube}",
            details,
        )  # fmt: skip
    return CheckResult(
        "singularity_margin", Status.INCONCLUSIVE,
        f"the sampled σ_min along the desired path is {sampled:.4g} (required {required:g}) "
        f"but the proved lower bound is only {proved:.4g} ({how}); closes it: a path with a "
        f"closed-form speed (slerp, angle_axis) or a smaller required margin; {tube}",
        details,
    )  # fmt: skip


def prove(inputs: ProofInputs) -> ProofReport:
    """Run every proof for ``inputs``; never raises on a failed or inconclusive proof."""
    timer = time.perf_counter()
    sdp.reset_solve_time()
    chain = inputs.chain
    rows = task_rows(inputs.task)
    checks: list[CheckResult] = []
    certificate: dict[str, Any] = {}
    evidence: dict[str, Any] = {}

    task = inputs.task
    gains_check, gains = validate_gains(inputs.controller, inputs.gains, chain.dof, task)
    checks.append(gains_check)
    condition_ids = (
        ("condition_59",) if inputs.controller == "rmrc" else ("condition_63", "condition_64")
    )
    later = (
        *condition_ids,
        "jacobian_bounds",
        "roa_envelope",
        "settle_time",
        "e2_unstable",
        "singularity_margin",
        "joint_limits",
        "sampled_data",
    )
    if gains is None:
        checks += [_skipped(i, "gains are invalid") for i in later]
        return ProofReport(
            checks,
            certificate,
            evidence,
            {"total_s": time.perf_counter() - timer, "sdp_s": sdp.solve_time()},
        )

    bounds = jacobian_bounds(chain, inputs.jacobian_samples)
    certificate.update(bounds.as_dict())
    checks.append(
        CheckResult(
            "jacobian_bounds",
            Status.PASS,
            f"proved kJp = {bounds.kJp:.4g} (sampled {bounds.kJp_sampled:.4g}, gap "
            f"{100 * bounds.kJp_gap:.0f}%), kJo = {bounds.kJo:.4g} (sampled "
            f"{bounds.kJo_sampled:.4g}, gap {100 * bounds.kJo_gap:.0f}%) over the joint "
            "limits; proofs use the proved values",
            bounds.as_dict(),
        )
    )
    peak = inputs.trajectory.peak_angular_speed()
    certificate.update(w_d_max=peak.value, w_d_max_exact=peak.exact)
    # A reduced task only feels the Jacobian rows it controls (Section 3.2, J J^+ = I on them).
    kjp = 0.0 if inputs.task == "orientation" else bounds.kJp
    kjo = 0.0 if inputs.task == "position" else bounds.kJo
    certificate.update(kJp_used=kjp, kJo_used=kjo)
    q0 = chain.check_q(inputs.start_q, "start_q")
    jacobian0 = chain.jacobian(q0)
    w_d_direction = np.array([0.0, 0.0, peak.value])

    envelope = inputs.envelope
    if inputs.controller == "rmrc":
        condition = check_condition_59(gains, kjp, kjo, inputs.margin)
        full = (
            check_full_matrix_rmrc(gains, kjp, kjo, inputs.margin)
            if (inputs.task == "pose")
            else None
        )
        checks.append(condition.check)
        certificate.update(
            alpha=condition.chosen,
            alpha_max=condition.closed_form_max,
            alpha_max_sdp=condition.sdp_max,
            lambda_min_Q=condition.lambda_min_q,
            alpha_full=None if full is None else full.chosen,
            alpha_max_full=None if full is None else full.closed_form_max,
            alpha_max_workspace_sampled=sampled_workspace_alpha(
                gains, chain.jacobian(_workspace_samples(chain))
            ),
        )
        if full is not None:
            evidence["full_matrix_N"] = full.check.as_dict()
        candidates = []
        if condition.check.status is Status.PASS:
            candidates.append((condition.chosen, "condition_59"))
        if full is not None and full.check.status is Status.PASS:
            candidates.append((full.chosen, "full_matrix_N"))
        region = RmrcRegion(*max(candidates)) if candidates else None
        if region is not None and task == "position":
            region = GLOBAL_POSITION_REGION
        elif region is not None:
            certificate.update(
                roa_level=region.level, roa_alpha=region.alpha, roa_certificate=region.source
            )
        e2_check, _ = check_e2_unstable_rmrc(
            gains, jacobian0[:3], jacobian0[3:], w_d_direction, task=task
        )
    else:
        c63 = check_condition_63(gains, inputs.margin)
        c64 = check_condition_64(gains, peak.value, inputs.margin)
        if task == "orientation":
            c63.check = _not_applicable(
                "condition_63", "an orientation task has no position loop (61)"
            )
        if task == "position":
            c64.check = _not_applicable(
                "condition_64", "a position task has no orientation loop (62)"
            )
        checks += [c63.check, c64.check]
        if not peak.exact and c64.check.status is Status.PASS:
            c64.check.status = Status.INCONCLUSIVE
            c64.check.reason += (
                "; ||w_d||_M is a numerical estimate (squad), not a proved bound — use slerp "
                "or angle_axis for a proof"
            )
        if task != "orientation":
            certificate.update(alpha=c63.chosen, alpha_max=c63.closed_form_max)
        if task != "position":
            certificate.update(
                beta=c64.chosen, beta_max=c64.closed_form_max, lambda_min_Q=c64.lambda_min_q
            )
        region = None
        if task == "position" and c63.check.status is Status.PASS:
            region = GLOBAL_POSITION_REGION
        elif c64.check.status is Status.PASS:
            region = RacRegion(c64.chosen, gains.Kpo, kjo)
            certificate.update(roa_level=region.level, roa_beta=region.beta)
        e2_check, _ = check_e2_unstable_rac(gains, np.zeros(3), task=task, jacobian=jacobian0)
    if task == "position":
        e2_check = _not_applicable(
            "e2_unstable",
            "a position task does not control orientation, so it has no E2 equilibrium",
        )
    checks.append(e2_check)
    certificate["e2_max_real_eigenvalue"] = e2_check.details.get("e2_max_real_eigenvalue")

    evidence["region"] = region
    evidence["gains_object"] = gains
    # ROA envelope membership.
    if region is None:
        checks.append(
            CheckResult(
                "roa_envelope",
                Status.INCONCLUSIVE,
                "no certified region: the gain condition did not pass",
            )
        )
    elif envelope is None:
        checks.append(_skipped("roa_envelope", "no initial_error envelope requested"))
    elif region is GLOBAL_POSITION_REGION:
        ignored = (
            f"; the envelope's orientation ({math.degrees(envelope.orientation_rad):g}°) does "
            "not apply: a position task does not control orientation"
            if envelope.orientation_rad > 0
            else ""
        )
        certificate.update(largest_envelope_scale=math.inf, roa_level=math.inf)
        checks.append(
            CheckResult(
                "roa_envelope",
                Status.PASS,
                "global for a position task: with "
                + ("(59)" if inputs.controller == "rmrc" else "(63)")
                + " the Lyapunov function of the position loop decreases everywhere and is "
                "radially unbounded, and there is no E2, so every initial error converges"
                + ignored,
                {"requested": envelope.as_dict(), "level": math.inf, "scale": math.inf},
            )
        )
    else:
        worst = region.worst_value(envelope)
        scale = region.largest_scale(envelope)
        largest = envelope.scaled(min(scale, 1e6)).as_dict() if math.isfinite(scale) else None
        certificate.update(
            largest_envelope=largest, largest_envelope_scale=scale, envelope_worst_V=worst
        )
        details = {
            "requested": envelope.as_dict(),
            "worst_V": worst,
            "level": region.level,
            "largest_envelope": largest,
            "scale": scale,
        }
        if region.contains(envelope):
            checks.append(
                CheckResult(
                    "roa_envelope",
                    Status.PASS,
                    f"max V over the envelope is {worst:.4g} < {region.level:.4g} = V(E2); the "
                    f"reduced error dynamics' certified set reaches {scale:.3g}x the requested "
                    "envelope (the arm's joint limits and full rank are premises, not part of "
                    "that figure)",
                    details,
                )
            )
        else:
            checks.append(
                CheckResult(
                    "roa_envelope",
                    Status.FAIL,
                    f"max V over the envelope is {worst:.4g} ≥ {region.level:.4g} = V(E2); only "
                    f"{scale:.3g}x the requested envelope is certified",
                    details,
                )
            )
        if inputs.empirical_samples:
            try:
                empirical = _sample(inputs, gains, region, envelope, jacobian0, peak, scale)
            except SamplingTooCostly as exc:
                empirical = None
                evidence["empirical_roa"] = {"skipped": str(exc), "kind": "estimate"}
        if inputs.empirical_samples and empirical is not None:
            evidence["empirical_roa"] = empirical.summary()
            evidence["empirical_samples"] = empirical
            if empirical.falsifications:
                first = empirical.counterexamples[0]
                checks[-1] = CheckResult(
                    "roa_envelope",
                    Status.FAIL,
                    f"FALSIFIED: {empirical.falsifications} certified initial state(s) confirmed "
                    "not to converge by a tight-tolerance re-integration of the error dynamics "
                    f"(first: sample {first['sample']}, θ = {first['theta_deg']:.4g}°)",
                    {**details, "counterexamples": empirical.counterexamples[:10]},
                )

    checks.append(_settle_time(inputs, gains, certificate, kjp, kjo, peak.value))

    # Singularity margin along the desired path: judged on the proved lower bound of σ_min.
    times = np.linspace(inputs.trajectory.start_time, inputs.trajectory.end_time, 201)
    checks.append(_singularity_check(inputs, gains, certificate, evidence, q0, times, rows))

    checks.append(_path_joint_limits(chain, evidence, inputs.trajectory, rows))
    sampled = check_sampled_data(gains, jacobian0, rows, inputs.control_rate_hz, task)
    delay = inputs.computation_delay_samples
    if delay and inputs.control_rate_hz and sampled.check.status is not Status.INCONCLUSIVE:
        model = chain.with_payload_scale(inputs.payload_scale) \
            if inputs.payload_scale != 1.0 else None
        sampled = check_computation_delay(sampled, chain, gains, q0, task,
                                          inputs.control_rate_hz, delay, model)
    checks.append(sampled.check)
    certificate["lowest_stable_rate_hz"] = sampled.lowest_stable_rate_hz
    certificate["max_stable_kv_T"] = sampled.check.details.get("max_stable_kv_T")
    evidence["sampled_poles"] = sampled.poles
    order = {cid: i for i, cid in enumerate(("gains_valid", *later))}
    checks.sort(key=lambda c: order.get(c.id, len(order)))
    total = time.perf_counter() - timer
    return ProofReport(
        checks,
        certificate,
        evidence,
        {"total_s": total, "sdp_s": sdp.solve_time(), "other_s": total - sdp.solve_time()},
    )


def _workspace_samples(chain: SerialChain, count: int = 2000, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lower = np.where(np.isfinite(chain.lower_limits), chain.lower_limits, -np.pi)
    upper = np.where(np.isfinite(chain.upper_limits), chain.upper_limits, np.pi)
    return rng.uniform(lower, upper, size=(count, chain.dof))
