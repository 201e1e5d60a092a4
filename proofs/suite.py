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
from dataclasses import dataclass, field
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
from qverify.proofs.sampled_data import check_sampled_data
from qverify.proofs.status import CheckResult, Status, combine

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
from qverify.inverse_kinematics import IKError, solve_ik_continuation, track_trajectory
from qverify.joint_limits import limit_report
from qverify.kinematics import SerialChain, singularity_margin, task_rows
from qverify.quaternion import quaternion_from_axis_angle, quaternion_product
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


def _placement_deviation(inputs, rows) -> float | None:
    """Largest joint deviation from ``start_q`` of the states the gate simulates (initial
    errors at the envelope's corners placed by continuation IK): an estimate, not a bound."""
    envelope = inputs.envelope
    chain = inputs.chain
    q0 = chain.check_q(inputs.start_q, "start_q")
    p_d, xi_d = chain.forward_kinematics(q0)
    worst = None
    for k in range(6):
        position = np.eye(3)[k % 3] * (envelope.position_m if inputs.task != "orientation" else 0)
        angle = envelope.orientation_rad if inputs.task != "position" else 0.0
        error = quaternion_from_axis_angle(np.eye(3)[(k + 1) % 3], angle)
        target = quaternion_product(error * np.array([1.0, -1.0, -1.0, -1.0]), xi_d)
        try:
            q = solve_ik_continuation(chain, q0, p_d - position, target, rows)
        except IKError:
            continue
        deviation = float(np.linalg.norm(q - q0))
        worst = deviation if worst is None else max(worst, deviation)
    return worst


def _full_rank(inputs, gains, certificate, path, times, rows, evidence) -> str:
    """The full-rank assumption: the tube proof (:mod:`qverify.proofs.full_rank`) and how it
    compares with the envelope's placements; returns a phrase for singularity_margin."""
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
    placement = _placement_deviation(inputs, rows)
    covered = tube.proved and placement is not None and placement <= tube.max_initial_deviation
    record = {**tube.as_dict(), "placement_joint_deviation_estimate": placement,
              "envelope_covered": covered}
    evidence["full_rank"] = record
    certificate["full_rank"] = record
    if not tube.proved:
        return f"full rank along the motion not proved ({tube.reason}): the runs cover it"
    text = (
        f"J proved full rank (σ_min ≥ {tube.sigma_tube:.3g}) on a tube of radius "
        f"{tube.radius:.3g} rad for starts within {tube.max_initial_deviation:.3g} rad of "
        "start_q"
    )
    if placement is None:
        return text
    return text + (
        f"; the envelope's placements start {placement:.3g} rad away (estimate): "
        + ("covered" if covered else "not covered, the runs cover it")
    )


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
        f"error is within tolerance from t = {decay.settle_time_s:.3g} s on (proved, ideal "
        "model, continuous time)"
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
        e2_check, _ = check_e2_unstable_rmrc(gains, jacobian0[:3], jacobian0[3:], w_d_direction)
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
        e2_check, _ = check_e2_unstable_rac(gains, np.zeros(3))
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
                    f"max V over the envelope is {worst:.4g} < {region.level:.4g} = V(E2); "
                    f"certified up to {scale:.3g}x the requested envelope",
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

    # Singularity margin along the desired path.
    times = np.linspace(inputs.trajectory.start_time, inputs.trajectory.end_time, 201)
    try:
        path = track_trajectory(chain, q0, inputs.trajectory, times, rows)
        margins = singularity_margin(chain.jacobian(path)[:, rows, :])
        worst_margin = float(np.min(margins))
        certificate["min_singularity_margin"] = worst_margin
        evidence["path_q"] = path
        evidence["path_t"] = times
        evidence["path_sigma_min"] = margins
        tube = _full_rank(inputs, gains, certificate, path, times, rows, evidence)
        if worst_margin >= inputs.min_singularity_margin and worst_margin > 0:
            checks.append(
                CheckResult(
                    "singularity_margin",
                    Status.PASS,
                    f"min sigma_min(J) along the desired path is {worst_margin:.4g} "
                    f"(required {inputs.min_singularity_margin:g}); {tube}",
                    {"min_sigma_min": worst_margin, **evidence.get("full_rank", {})},
                )
            )
        else:
            checks.append(
                CheckResult(
                    "singularity_margin",
                    Status.FAIL,
                    f"min sigma_min(J) along the desired path is {worst_margin:.4g} < required "
                    f"{inputs.min_singularity_margin:g}",
                    {"min_sigma_min": worst_margin},
                )
            )
    except (IKError, QverifyError) as exc:
        checks.append(CheckResult("singularity_margin", Status.FAIL, str(exc)))

    checks.append(_path_joint_limits(chain, evidence, inputs.trajectory, rows))
    sampled = check_sampled_data(gains, jacobian0, rows, inputs.control_rate_hz, task)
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
