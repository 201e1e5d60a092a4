"""The CI stability gate: every check for one ``gains.yaml``, with stable ids.

Checks, in order: ``gains_valid``, ``condition_59`` (RMRC) or ``condition_63`` and
``condition_64`` (RAC), ``jacobian_bounds``, ``roa_envelope``, ``e2_unstable``,
``settle_time``, ``singularity_margin``, ``joint_limits``, ``sampled_data``, ``torque_limits``,
``simulation``, ``model_error``, ``falsification``. The proofs come from
:mod:`qverify.proofs.suite`; ``torque_limits`` and ``simulation`` from Drake runs
(:mod:`qverify.systems.simulation`, skipped by ``simulate=False``), ``model_error`` from
:mod:`qverify.proofs.model_error` (with the Drake runs as its evidence when they ran), and
``falsification`` from compiled full-arm runs (:mod:`qverify.proofs.falsify`, in every mode
unless ``falsify=False``). Last, the verdict rule (:mod:`qverify.proofs.verdict`) resolves
what each pass rests on (:func:`premises_of`): a pass with an open premise is inconclusive.

Exit codes of :func:`exit_code`: 0 every check passes (skipped ones do not count), 1 a check
fails in any file, 3 inconclusive with nothing failed. (2, invalid input, is the CLI's.)
"""

from __future__ import annotations

import datetime as _dt
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from qverify.config import GateConfig
from qverify.proofs.roa import Envelope
from qverify.proofs.status import CheckResult, Status, combine
from qverify.proofs.suite import ProofInputs, prove
from qverify.proofs.verdict import Premise, apply_rule

__all__ = [
    "GateResult",
    "run_gate",
    "exit_code",
    "EXIT_OK",
    "EXIT_FAIL",
    "EXIT_INVALID",
    "EXIT_INCONCLUSIVE",
]

EXIT_OK, EXIT_FAIL, EXIT_INVALID, EXIT_INCONCLUSIVE = 0, 1, 2, 3

Progress = Callable[[str], None]


@dataclass
class GateResult:
    file: str
    arm: str
    controller: str
    checks: list[CheckResult]
    certificate: dict[str, Any]
    evidence: dict[str, Any] = field(default_factory=dict)
    timing: dict[str, float] = field(default_factory=dict)
    config: GateConfig | None = None
    finished_utc: str = ""
    """When the check ended, ``YYYY-MM-DD HH:MM UTC``: a report of this result says it, so
    rendering the same result twice gives the same document."""

    @property
    def verdict(self) -> Status:
        return combine([c.status for c in self.checks])

    def __repr__(self) -> str:
        counts: dict[str, int] = {}
        for check in self.checks:
            counts[check.status.value] = counts.get(check.status.value, 0) + 1
        summary = ", ".join(f"{n} {status}" for status, n in counts.items())
        return (f"GateResult(file={self.file!r}, arm={self.arm!r}, "
                f"controller={self.controller!r}, verdict={self.verdict.value!r}: {summary})")

    def _repr_html_(self) -> str:
        """The HTML report, inline in a notebook (an iframe keeps its styles apart)."""
        import html as html_text

        from qverify.reports.html import render

        return ("<iframe style='width:100%;height:900px;border:1px solid #ddd' srcdoc=\""
                + html_text.escape(render(self), quote=True) + "\"></iframe>")

    def as_json(self) -> dict[str, Any]:
        return {
            "file": self.file,
            "arm": self.arm,
            "controller": self.controller,
            "verdict": self.verdict.value,
            "checks": [_jsonable(c.as_dict()) for c in self.checks],
            "certificate": _jsonable(self.certificate),
            "assumptions": _jsonable(self.assumptions()),
            "timing_s": self.timing,
        }

    def assumptions(self) -> list[dict[str, str]]:
        """Every premise a check rests on, once, with its state in this run (``proved``,
        ``covered`` by a named check of a stated kind, ``declared`` by the configuration,
        ``violated`` or ``open``) and the checks that rest on it
        (:mod:`qverify.proofs.verdict`)."""
        merged: dict[str, dict] = {}
        for check in self.checks:
            for record in check.details.get("rests_on", ()):
                item = merged.setdefault(record["name"], {**record, "checks": []})
                item["checks"].append(check.id)
        return [{**item, "checks": ", ".join(item["checks"])} for item in merged.values()]


def premises_of(
    config: GateConfig, certificate: dict, checks: list[CheckResult]
) -> dict[str, list[Premise]]:
    """What each check's pass rests on (:mod:`qverify.proofs.verdict`): the certificates of
    Section 5 hold for the reduced error dynamics, so on the arm they need the motion to stay
    in the joint box (where kJp and kJo are proved) and away from singularities, the torques
    unsaturated, the model exact and the law continuous (or its sampling checked)."""
    full_rank = certificate.get("full_rank") or {}
    by_id = {c.id: c for c in checks}
    simulated = by_id.get("simulation") is not None and by_id["simulation"].status.counts
    tube = (
        f"full-rank tube of radius {full_rank.get('tube_radius', 0):.3g} rad around the desired "
        f"path, every start within {full_rank.get('placement_joint_deviation_bound', 0):.3g} rad "
        "of start_q on its branch"
    )
    runs = "run the falsification (drop --no-falsify)"
    if config.payload_scale != 1.0:
        runs = "the compiled falsification assumes the ideal model; shrink the envelope"
    within_box = Premise(
        "within_joint_box",
        "the motion from every start stays within the joint position limits, where kJp and "
        "kJo are proved",
        proof=tube + ", clear of the joint limits" if full_rank.get("joint_box_covered") else "",
        covered_by=("falsification",) + (("joint_limits",) if simulated else ()),
        closes=f"{runs}, or shrink the envelope until the full-rank tube closes within the "
        "joint limits",
    )
    rank = Premise(
        "full_rank",
        "J stays full rank along the motion from every start of the envelope",
        proof=tube if full_rank.get("envelope_covered") else "",
        covered_by=("falsification",) + (("simulation",) if _runs_keep_rank(certificate, config)
                                         else ()),
        closes=f"{runs}, or shrink the envelope until the full-rank tube closes"
        + (f" (the sublevel-set tube closes up to {full_rank['tube_closes_up_to_scale']:.3g}x "
           "the envelope)" if full_rank.get("tube_closes_up_to_scale") is not None else ""),
    )
    limited = bool(np.any(np.isfinite(config.chain.effort_limits)))
    saturation = Premise(
        "no_saturation",
        "the commanded torques stay within the effort limits",
        declared=not limited,
        covered_by=("falsification", "torque_limits"),
        closes=f"{runs} or the Drake runs (drop --no-sim), which judge the commanded torque",
    )
    exact = config.payload_scale == 1.0
    model = Premise(
        "exact_model",
        "the controller's model is the plant (ideal inverse dynamics)" if exact else
        f"a payload mismatch of {config.payload_scale:g}x keeps the certificates' conclusions",
        declared=exact,
        covered_by=("model_error",),
        closes="a payload mismatch within the proved margin of model_error",
    )
    rate = config.requirements.control_rate_hz
    timing = Premise(
        "continuous_time",
        "the certificates are continuous-time" + (
            f"; the loop sampled at {rate:g} Hz is checked linearised at E1" if rate else
            ": the controller is continuous (no control_rate_hz)"),
        declared=not rate,
        covered_by=("sampled_data",),
        closes="a control rate that sampled_data proves stable",
    )
    jacobian = Premise(
        "jacobian_bounds", "kJp and kJo bound J over the joint box",
        covered_by=("jacobian_bounds",), closes="(always proved when the gains are valid)",
    )
    on_arm = [jacobian, within_box, rank, saturation, model, timing]
    if config.controller == "rac" and config.task != "position":
        exact_w = certificate.get("w_d_max_exact")
        w_d = Premise(
            "w_d_max", "sup ||w_d|| used in (64) bounds the desired angular velocity",
            proof="closed form or proved bound" if exact_w else "",
            closes="a trajectory whose peak angular speed is proved (slerp, angle_axis)",
        )
        on_arm.append(w_d)
    region = Premise(
        "certified_region", "the envelope lies in the certified region of attraction",
        covered_by=("roa_envelope",), closes="gains or an envelope that roa_envelope certifies",
    )
    speed = Premise(
        "joint_speed", "|q̇| stays within the joint velocity limits (the speed bound the "
        "disturbance bound uses)",
        covered_by=("falsification",) + (("joint_limits",) if simulated else ()),
        closes=f"{runs}, which judges the joint velocity limits",
    )
    premises = {
        "roa_envelope": on_arm,
        "settle_time": [region, *on_arm],
        "model_error": [speed, within_box, rank],
    }
    if config.controller == "rac" and config.task != "position":
        premises["condition_64"] = [on_arm[-1]]
    return premises


def _runs_keep_rank(certificate: dict, config: GateConfig) -> bool:
    """Whether every Drake run kept ``σ_min(J)`` above the required margin (at least 1e-3)."""
    sigma = certificate.get("min_singularity_margin_sim")
    floor = max(config.requirements.min_singularity_margin, 1e-3)
    return sigma is not None and bool(np.isfinite(sigma)) and sigma >= floor


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else (None if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.bool_,)):
        return bool(value)
    if isinstance(value, complex):
        return {"re": value.real, "im": value.imag}
    if isinstance(value, Status):
        return value.value
    return value


def envelope_of(config: GateConfig) -> Envelope | None:
    req = config.requirements
    if not req.has_initial_error:
        return None
    return Envelope(req.position_m, math.radians(req.orientation_deg), req.velocity)


def run_gate(
    config: GateConfig,
    *,
    simulate: bool = True,
    progress: Progress | None = None,
    empirical_samples: int = 10_000,
    falsify_runs: int | None = None,
    falsify: bool = True,
) -> GateResult:
    """Run every check for ``config``; never raises for a failed proof or run.

    ``simulate``: make the Drake runs (``simulation``, ``torque_limits``, the runs of
    ``joint_limits``). ``falsify``: make the compiled full-arm runs (``falsification``), in
    every mode. ``falsify_runs``: how many (``None``: its default). Whatever is not run leaves
    the premises it would cover open, so the passes resting on them are inconclusive
    (:mod:`qverify.proofs.verdict`).
    """
    say = progress or (lambda message: None)
    started = time.perf_counter()
    envelope = envelope_of(config)
    req = config.requirements
    say("proofs: gain conditions, Jacobian bounds, regions of attraction, E2, sampled data")
    report = prove(
        ProofInputs(
            chain=config.chain,
            controller=config.controller,
            gains=config.gains,
            trajectory=config.trajectory,
            start_q=config.start_q,
            task=config.task,
            control_rate_hz=req.control_rate_hz,
            envelope=envelope,
            min_singularity_margin=req.min_singularity_margin,
            settle_time_s=req.settle_time_s,
            tolerance_position_m=req.tolerance_position_m,
            tolerance_orientation_deg=req.tolerance_orientation_deg,
            empirical_samples=empirical_samples if envelope is not None else 0,
            computation_delay_samples=req.computation_delay_samples,
            payload_scale=config.payload_scale,
        )
    )
    checks = list(report.checks)
    evidence = dict(report.evidence)
    certificate = dict(report.certificate)
    timing = {"proofs_s": report.timing["total_s"], "sdp_s": report.timing["sdp_s"]}
    gains_ok = checks[0].status is Status.PASS
    if not gains_ok:
        checks += [
            CheckResult(check_id, Status.SKIPPED, "gains are invalid")
            for check_id in ("torque_limits", "simulation", "model_error", "falsification")
        ]
    else:
        simulation = None
        if simulate:
            sim_started = time.perf_counter()
            sim_checks, sim_evidence = _simulation_checks(config, envelope, say)
            for sim_check in sim_checks:
                sim_check.details["evidence_kind"] = "sampled"
                if sim_check.id == "joint_limits":
                    position = next(i for i, c in enumerate(checks) if c.id == "joint_limits")
                    checks[position] = merge_joint_limits(checks[position], sim_check)
                else:
                    checks.append(sim_check)
            timing["simulation_s"] = time.perf_counter() - sim_started
            simulation = next(c for c in sim_checks if c.id == "simulation")
            evidence.update(sim_evidence)
            certificate["peak_torque_ratio"] = sim_evidence.get("peak_torque_ratio")
            certificate["min_singularity_margin_sim"] = sim_evidence.get("min_sigma_min")
        else:
            checks += [
                CheckResult("torque_limits", Status.SKIPPED, "simulation disabled (--no-sim)"),
                CheckResult("simulation", Status.SKIPPED, "simulation disabled (--no-sim)"),
            ]
        checks.append(
            _timed(timing, "model_error_s", _model_error_check, config, simulation,
                   report.certificate, report.evidence)
        )  # fmt: skip
        if falsify:
            say("falsification: compiled full-arm runs from the envelope and the certified set")
            falsification, samples = _timed(
                timing, "falsification_s", _falsification_check, config, envelope,
                certificate, falsify_runs,
            )  # fmt: skip
            if samples:
                evidence["falsification_samples"] = samples
        else:
            falsification = CheckResult(
                "falsification", Status.SKIPPED, "falsification disabled (--no-falsify)"
            )
        falsification.details["evidence_kind"] = "sampled"
        checks.append(falsification)
        _merge_compiled_limits(checks, certificate.get("falsification") or {})
    for check in checks:
        if check.id == "joint_limits":
            check.details["evidence_kind"] = "sampled"
    apply_rule(checks, premises_of(config, certificate, checks))
    timing["total_s"] = time.perf_counter() - started
    return GateResult(
        config.file,
        config.chain.name,
        config.controller,
        checks,
        certificate,
        evidence,
        timing,
        config,
        _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
    )


def _closed_loop_spec(config: GateConfig):
    from qverify.gains import build_gains
    from qverify.systems.simulation import ClosedLoopSpec

    gains = build_gains(config.controller, config.task, config.gains, config.chain.dof)
    model = None
    if config.payload_scale != 1.0:
        model = config.chain.with_payload_scale(config.payload_scale)
    return ClosedLoopSpec(
        config.chain,
        config.controller,
        gains,
        config.trajectory,
        config.start_q,
        task=config.task,
        lift=config.lift,
        hysteresis=config.hysteresis,
        control_rate_hz=config.requirements.control_rate_hz,
        controller_chain=model,
        computation_delay_samples=config.requirements.computation_delay_samples,
    )


def _simulation_checks(config: GateConfig, envelope: Envelope | None, say: Progress):
    from qverify.proofs.evidence import detect_unwinding, envelope_corners
    from qverify.systems.simulation import InitialError, SimulationError, simulate

    req = config.requirements
    spec = _closed_loop_spec(config)
    settle = req.settle_time_s if req.settle_time_s is not None else config.trajectory.end_time
    duration = max(settle, config.trajectory.end_time) + 1.0
    task = config.task
    if envelope is not None and task != "pose":
        # A partial task imposes (and judges) only the error it controls.
        envelope = Envelope(
            envelope.position_m if task == "position" else 0.0,
            envelope.orientation_rad if task == "orientation" else 0.0,
            envelope.velocity,
        )
    # Spare corners stand in for those the joint limits make unreachable (not a failure of
    # the gains: such a start cannot happen on the arm).
    errors = (
        envelope_corners(envelope, config.chain.dof, 3 * config.simulation_runs)
        if envelope
        else [InitialError()]
    )
    wanted = config.simulation_runs if envelope else 1
    unreachable: list[str] = []
    judge_position = task != "orientation"
    judge_orientation = task != "position"
    runs, failures, labels = [], [], []
    attempted = 0
    for index, error in enumerate(errors):
        if attempted >= wanted:
            break
        say(f"simulation {len(runs) + 1}/{wanted}: Drake closed loop from the envelope's corner")
        try:
            result = simulate(spec, error, duration)
        except SimulationError as exc:
            # Only a corner the joint limits block cannot happen on the arm; a target out of
            # reach or behind a singularity is a finding about the envelope, and fails.
            if str(exc).startswith("initial_error:") and "at their limits" in str(exc):
                unreachable.append(f"corner {index + 1}: {exc}")
            else:
                attempted += 1
                failures.append(f"run {index + 1}: {exc}")
            continue
        attempted += 1
        runs.append(result)
        labels.append(_corner_label(index, error, task))
        if result.terminated_early:
            failures.append(f"run {index + 1}: stopped early: {result.terminated_early}")
            continue
        after = result.t >= settle
        position = np.max(np.linalg.norm(result.p_err[after], axis=1), initial=0)
        angle = np.max(np.degrees(result.orientation_error_angle[after]), initial=0)
        reached, allowed = [], []
        if judge_position:
            reached.append(f"{position:.3g} m")
            allowed.append(f"{req.tolerance_position_m:g} m")
        if judge_orientation:
            reached.append(f"{angle:.3g}°")
            allowed.append(f"{req.tolerance_orientation_deg:g}°")
        if (
            (not np.all(np.isfinite(result.q)))
            or (judge_position and position > req.tolerance_position_m)
            or (judge_orientation and angle > req.tolerance_orientation_deg)
        ):
            failures.append(
                f"run {index + 1}: after {settle:g} s the error reaches "
                f"{' and '.join(reached)} (tolerance {', '.join(allowed)})"
            )
    evidence: dict[str, Any] = {"simulation_runs": runs, "simulation_run_labels": labels}
    peak = max((r.peak_torque_ratio for r in runs), default=0.0)
    evidence["peak_torque_ratio"] = peak
    evidence["min_sigma_min"] = min((float(np.min(r.sigma_min)) for r in runs), default=np.nan)
    details = {
        "runs": len(runs),
        "settle_time_s": settle,
        "failures": failures,
        "unreachable_corners": unreachable,
        "task": task,
    }
    skipped_text = (
        f"; {len(unreachable)} corner(s) skipped: the joint limits make them unreachable"
        if unreachable else ""
    )
    tolerance_text = " and ".join(
        ([f"{req.tolerance_position_m:g} m"] if judge_position else [])
        + ([f"{req.tolerance_orientation_deg:g}°"] if judge_orientation else [])
    )
    if failures:
        simulation_check = CheckResult(
            "simulation",
            Status.FAIL,
            failures[0] + (f" (and {len(failures) - 1} more)" if len(failures) > 1 else "")
            + skipped_text,
            details,
        )
    elif not runs:
        simulation_check = CheckResult(
            "simulation",
            Status.INCONCLUSIVE,
            f"no corner of the envelope could be placed within the joint limits "
            f"({unreachable[0] if unreachable else 'no run'})",
            details,
        )
    else:
        simulation_check = CheckResult(
            "simulation",
            Status.PASS,
            f"{len(runs)} Drake run(s) from the envelope settle within "
            f"{tolerance_text} by {settle:g} s" + skipped_text,
            details,
        )
    torque_details = {"peak_torque_ratio": peak, "effort_limits": config.chain.effort_limits}
    if not runs:
        torque_check = CheckResult(
            "torque_limits", Status.INCONCLUSIVE, "no simulation completed", torque_details
        )
    elif not np.any(np.isfinite(config.chain.effort_limits)):
        torque_check = CheckResult(
            "torque_limits", Status.SKIPPED, "the arm declares no effort limits", torque_details
        )
    elif peak <= 1.0:
        torque_check = CheckResult(
            "torque_limits",
            Status.PASS,
            f"peak |tau| is {100 * peak:.0f}% of the effort limits",
            torque_details,
        )
    else:
        torque_check = CheckResult(
            "torque_limits",
            Status.FAIL,
            f"peak |tau| reaches {100 * peak:.0f}% of the effort limits",
            torque_details,
        )
    limit_checks = [_run_joint_limits(config.chain, runs)]
    if task == "position":
        evidence["e2_unwinding"] = {"not_applicable": "a position task has no E2"}
        return [torque_check, simulation_check, *limit_checks], evidence
    say("simulation: E2 unwinding run")
    try:
        e2_error = InitialError(
            orientation_angle=np.radians(350.0), orientation_axis=np.array([0.0, 0.3, 1.0])
        )
        # The E2 analysis is about the paper's controller (the continuous lift), a model
        # experiment: its start, a near-full turn away, may lie beyond the joint limits.
        e2_spec = replace(spec, lift="continuous", respect_joint_limits=False)
        e2_run = simulate(e2_spec, e2_error, max(4.0, duration))
        unwinding = detect_unwinding(e2_run.t, e2_run.eta_err)
        evidence["e2_run"] = e2_run
        evidence["e2_unwinding"] = unwinding.as_dict()
    except SimulationError as exc:
        evidence["e2_unwinding"] = {"error": str(exc)}
    return [torque_check, simulation_check, *limit_checks], evidence


def _timed(timing: dict, key: str, function, *args):
    started = time.perf_counter()
    try:
        return function(*args)
    finally:
        timing[key] = time.perf_counter() - started


def _falsification_check(
    config: GateConfig, envelope: Envelope | None, certificate: dict, runs: int | None
) -> tuple[CheckResult, dict]:
    """``falsification``: compiled full-arm runs that try to break the pass
    (:mod:`qverify.proofs.falsify`); sampled evidence, a fail only on a confirmed
    counterexample."""
    from qverify.errors import QverifyError
    from qverify.gains import build_gains
    from qverify.proofs.falsify import DEFAULT_RUNS, STEP_BUDGET
    from qverify.proofs.falsify_distributed import falsify  # on a Dask cluster under on_cluster

    req = config.requirements
    if config.payload_scale != 1.0:
        return CheckResult(
            "falsification", Status.SKIPPED,
            "the compiled runs assume ideal inverse dynamics; with a controller model that "
            "differs from the plant the Drake runs (simulation, model_error) judge instead",
        ), {}  # fmt: skip
    settle = req.settle_time_s if req.settle_time_s is not None else config.trajectory.end_time
    horizon = max(settle, config.trajectory.end_time) + 1.0
    try:
        result = falsify(
            config.chain, config.controller,
            build_gains(config.controller, config.task, config.gains, config.chain.dof),
            config.task, config.trajectory, config.start_q, certificate, envelope,
            runs=DEFAULT_RUNS if runs is None else runs, horizon_s=horizon,
            hysteresis=config.hysteresis if config.lift == "hybrid" else None,
            tolerance_position_m=req.tolerance_position_m,
            tolerance_orientation_deg=req.tolerance_orientation_deg,
            min_singularity_margin=req.min_singularity_margin,
            # The compute budget grows with a request beyond the default (--falsify N).
            step_budget=STEP_BUDGET * max(1.0, (runs or DEFAULT_RUNS) / DEFAULT_RUNS),
        )  # fmt: skip
    except (QverifyError, np.linalg.LinAlgError) as exc:  # evidence that could not be gathered
        return CheckResult(
            "falsification", Status.INCONCLUSIVE,
            f"the falsification runs could not be made: {type(exc).__name__}: {exc}",
        ), {}  # fmt: skip
    certificate["falsification"] = {
        k: v for k, v in result.as_dict().items() if k != "counterexamples"
    }
    return result.check(), result.samples


def _corner_label(index: int, error, task: str) -> str:
    """A run's name in the report: the envelope corner it starts from."""
    parts = []
    position = np.asarray(error.position, dtype=float).reshape(-1)
    if task != "orientation" and np.any(position):
        axis = "xyz"[int(np.argmax(np.abs(position)))]
        parts.append(f"p~ {1000 * np.linalg.norm(position):.3g} mm along ~{axis}")
    if task != "position" and error.orientation_angle:
        u = np.asarray(error.orientation_axis, dtype=float)
        axis = "xyz"[int(np.argmax(np.abs(u)))]
        parts.append(f"{math.degrees(error.orientation_angle):.3g}° about ~{axis}")
    if error.velocity is not None and np.any(error.velocity):
        parts.append(f"|v~| {np.linalg.norm(error.velocity):.3g} rad/s")
    return f"run {index + 1}: " + (", ".join(parts) if parts else "no initial error")


def _model_error_check(
    config: GateConfig,
    simulation: CheckResult | None,
    certificate: dict | None = None,
    evidence: dict | None = None,
) -> CheckResult:
    """``model_error``: the proved robustness margin under the payload mismatch
    (:mod:`qverify.proofs.model_error`); where the proof is inconclusive, the Drake runs with
    the mismatched model (``controller_model.payload_scale``) are sampled evidence, and a
    failed one is the counterexample."""
    from qverify.errors import QverifyError
    from qverify.gains import build_gains
    from qverify.proofs.model_error import prove_model_error_margin

    req = config.requirements
    scale = config.payload_scale
    path = (evidence or {}).get("path_q")
    try:
        margin = prove_model_error_margin(
            config.chain, config.controller,
            build_gains(config.controller, config.task, config.gains, config.chain.dof),
            config.task, config.trajectory, certificate,
            payload_scale=scale,
            tolerance_position_m=req.tolerance_position_m,
            tolerance_orientation_deg=req.tolerance_orientation_deg,
            envelope=envelope_of(config),
            final_q=None if path is None else path[-1],
        )  # fmt: skip
        check = margin.check()
    except (QverifyError, np.linalg.LinAlgError, ValueError) as exc:
        check = CheckResult("model_error", Status.INCONCLUSIVE, f"no margin proved: {exc}")
    if scale == 1.0:  # nothing to judge: the margin is information, not a pass
        return CheckResult(
            "model_error", Status.SKIPPED,
            "no model error requested (the controller's model is the plant; set "
            "controller_model.payload_scale to check a mismatch); "
            + check.reason.removeprefix("no mismatch requested; "),
            check.details,
        )  # fmt: skip
    if check.status is Status.PASS:
        return check
    if simulation is None or simulation.status is Status.SKIPPED:
        return check
    if simulation.status is Status.FAIL:
        return CheckResult(
            "model_error", Status.FAIL,
            f"Drake runs with the controller's model at {scale:g}x the flange payload: "
            f"{simulation.reason}; {check.reason}",
            check.details,
        )  # fmt: skip
    return CheckResult(
        "model_error", simulation.status,
        f"not proved ({check.reason}); the Drake runs with the controller's model at "
        f"{scale:g}x the flange payload: {simulation.status.value} (sampled evidence)",
        {**check.details, "sampled": True},
    )  # fmt: skip


def _run_joint_limits(chain, runs) -> CheckResult:
    """Joint position and velocity limits over every simulated run (a ``joint_limits``
    part, merged with the desired path's by :func:`merge_joint_limits`)."""
    from qverify.joint_limits import limit_report

    worst: list[tuple[int, Any]] = []
    for index, run in enumerate(runs):
        worst += [(index, r) for r in limit_report(chain, run.t, run.q, run.q_dot)]
    details = {"runs": [dict(run=i + 1, **r.as_dict()) for i, r in worst]}
    violated = [(i, r) for i, r in worst if r.violated]
    if not worst:
        return CheckResult("joint_limits", Status.PASS, "", details)
    if violated:
        shown = "; ".join(f"run {i + 1}: {r.describe()}" for i, r in violated[:2])
        more = f" (and {len(violated) - 2} more)" if len(violated) > 2 else ""
        return CheckResult("joint_limits", Status.FAIL, shown + more, details)
    i, closest = min(worst, key=lambda item: item[1].margin)
    return CheckResult(
        "joint_limits",
        Status.PASS,
        f"{len(runs)} simulated run(s) stay within the limits; run {i + 1}: {closest.describe()}",
        details,
    )


def _describe_limit(kind: str, entry: dict) -> str:
    run = entry.get("run", {})
    where = f"compiled {run.get('family', '?')} start {run.get('index', '?')}"
    if kind == "effort":
        return (f"{100 * entry['ratio']:.0f}% of joint {entry.get('joint_number')}'s effort "
                f"limit at t = {entry['t']:.3g} s ({where})")
    return (f"joint '{entry.get('joint')}' at {100 * entry['ratio']:.0f}% of its {kind} limit "
            f"({entry['value']:.4g} against {entry['limit']:.4g} {entry.get('unit', '')}) at "
            f"t = {entry['t']:.3g} s ({where})")


def _merge_compiled_limits(checks: list[CheckResult], falsification: dict) -> None:
    """``joint_limits`` and ``torque_limits`` report the worst over every run made: the
    compiled envelope runs of the falsification beside the Drake runs, naming the run. An
    envelope run beyond a limit fails ``joint_limits`` (the falsification confirms it)."""
    envelope = (falsification.get("worst_limits_by_family") or {}).get("envelope") or {}
    by_id = {c.id: c for c in checks}
    joint = by_id.get("joint_limits")
    if joint is not None:
        worst = [(k, envelope[k]) for k in ("position", "velocity") if k in envelope
                 and math.isfinite(envelope[k].get("ratio", math.nan))]
        if worst:
            kind, entry = max(worst, key=lambda item: item[1]["ratio"])
            joint.details["compiled_worst"] = {k: v for k, v in worst}
            text = "compiled runs' closest approach: " + _describe_limit(kind, entry)
            beyond = [(k, e) for k, e in worst if e.get("exceeded")]
            if beyond and joint.status is not Status.FAIL:
                joint.status = Status.FAIL
                joint.reason = ("compiled envelope run beyond a limit: "
                                + _describe_limit(*beyond[0]) + f"; {joint.reason}")
            else:
                joint.reason += f"; {text}"
    torque = by_id.get("torque_limits")
    effort = envelope.get("effort")
    if torque is not None and effort is not None and math.isfinite(effort.get("ratio", math.nan)):
        torque.details["compiled_peak_torque_ratio"] = effort["ratio"]
        drake = torque.details.get("peak_torque_ratio")
        text = "compiled runs' peak: " + _describe_limit("effort", effort)
        if torque.status is Status.SKIPPED:
            torque.reason += f"; {text} (judged by falsification)"
        elif drake is None or effort["ratio"] > drake:
            torque.reason = (f"worst over every run: {text}; the Drake runs reach "
                             f"{100 * (drake or 0):.0f}%")
            if effort.get("exceeded") and torque.status is Status.PASS:
                torque.status = Status.FAIL
        else:
            torque.reason += f"; {text}"


def merge_joint_limits(path: CheckResult, runs: CheckResult) -> CheckResult:
    """One ``joint_limits`` verdict from the desired path's and the simulated runs'."""
    status = combine([path.status, runs.status])
    if path.status is Status.FAIL or runs.status is not Status.FAIL:
        reason = path.reason + (f"; {runs.reason}" if runs.reason else "")
    else:
        reason = f"{runs.reason}; {path.reason}"
    return CheckResult(
        "joint_limits", status, reason, {**path.details, **runs.details}
    )


def exit_code(results: list[GateResult]) -> int:
    verdicts = [r.verdict for r in results]
    if Status.FAIL in verdicts:
        return EXIT_FAIL
    if Status.INCONCLUSIVE in verdicts:
        return EXIT_INCONCLUSIVE
    return EXIT_OK
