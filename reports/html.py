"""One self-contained HTML report of a gate result: no CDN, no external files, plots inline.

Sections (stable ids, so tools and tests can find them): see :data:`SECTIONS`. Each figure
section opens with the verdicts of the checks its figures come from; each figure is a
``<figure id="fig-<name>">`` holding one inline SVG whose key artists carry the ids that
:mod:`qverify.reports.plots` gives them. Checks the report does not know (a newer gate) are
listed in the checks table like any other.
"""

from __future__ import annotations

import datetime as _dt
import html
import json
import math
from pathlib import Path

import numpy as np
from qverify.proofs.roa import RacRegion, RmrcRegion
from qverify.proofs.status import Status
from qverify.reports import plots

from qverify import __version__
from qverify.gate import GateResult, _jsonable

SECTIONS = (
    "verdict",
    "checks",
    "assumptions",
    "gains",
    "tracking",
    "path",
    "torque",
    "joints",
    "velocities",
    "decay",
    "roa",
    "lyapunov",
    "unwinding",
    "singularity",
    "poles",
    "timing",
)
# The figure ids (``<figure id="fig-...">``) a full report with a simulation holds.
FIGURES = (
    "tracking",
    "path",
    "torque",
    "torque-peaks",
    "joints",
    "velocities",
    "decay",
    "roa",
    "lyapunov",
    "unwinding",
    "singularity",
    "poles",
)

_STYLE = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:2rem auto;
max-width:1000px;color:#1d2330;line-height:1.45;padding:0 1rem}
h1{font-size:1.5rem;margin-bottom:.2rem} h2{border-bottom:1px solid #d8dde6;padding-bottom:.2rem;
margin-top:2.2rem;font-size:1.15rem}
.badge{display:inline-block;padding:.15rem .6rem;border-radius:.4rem;font-weight:700;color:#fff;
background:#57606a}
.pass{background:#1a7f37}.fail{background:#cf222e}.inconclusive{background:#bf8700}
.skipped{background:#6e7781}.not_applicable{background:#8c959f}
table{border-collapse:collapse;width:100%;font-size:.9rem}
td,th{border:1px solid #d8dde6;padding:.3rem .45rem;vertical-align:top;text-align:left}
th{background:#f3f5f8} code,pre{font-family:ui-monospace,Menlo,Consolas,monospace;font-size:.8rem}
details pre{white-space:pre-wrap;max-height:18rem;overflow:auto;background:#f6f8fa;padding:.5rem}
figure{margin:1rem 0} figcaption{font-size:.85rem;color:#57606a} svg{max-width:100%;height:auto}
.note{color:#57606a;font-style:italic} .caption{font-size:.85rem;color:#57606a}
ul.verdicts{list-style:none;padding:0;margin:.4rem 0;font-size:.88rem}
ul.verdicts li{margin:.2rem 0} table.numbers td{font-variant-numeric:tabular-nums}
.remedy{margin:.3rem 0 0;padding:.3rem .5rem;border-left:3px solid #cf222e;background:#fff5f5;
font-size:.85rem}
.premise-proved{color:#1a7f37}.premise-covered{color:#0969da}.premise-declared{color:#57606a}
.premise-open,.premise-check_failed{color:#cf222e;font-weight:600}
"""


def _badge(status: Status) -> str:
    label = status.value.replace("_", " ").upper()
    return f'<span class="badge {status.value}">{label}</span>'


def _matrix(value) -> str:
    array = np.atleast_2d(np.asarray(value, dtype=float))
    if array.shape == (1, 1):
        return f"{array[0, 0]:.6g}"
    rows = "".join("<tr>" + "".join(f"<td>{v:.4g}</td>" for v in row) + "</tr>" for row in array)
    return f"<table style='width:auto'>{rows}</table>"


def _not_applicable_note(result: GateResult) -> str:
    """The checks that do not apply to this configuration, and why."""
    items = [c for c in result.checks if c.status is Status.NOT_APPLICABLE]
    if not items:
        return ""
    listed = "".join(
        f"<li><code>{c.id}</code>: {html.escape(c.reason)}</li>" for c in items
    )
    return f"<p>Checks that do not apply here (neither pass nor fail):</p><ul>{listed}</ul>"


def _recording_link(recording: str | None, note: str) -> str:
    if recording:
        name = html.escape(recording, quote=True)
        return (f"<p id='recording'>3D replay of the failing run (or the worst corner when "
                f"everything passes): <a href='{name}'>{name}</a> (MeshCat, offline, written "
                "next to this report)</p>")
    return f"<p id='recording' class='note'>{html.escape(note)}</p>" if note else ""


def render(result: GateResult, recording: str | None = None, recording_note: str = "") -> str:
    """The report's HTML text; ``recording``: the file name of the MeshCat recording written
    next to it (linked from the verdict), or ``recording_note`` saying why there is none."""
    config = result.config
    certificate = result.certificate
    controller = result.controller
    title = f"qverify report: {Path(result.file).name}"
    parts = [
        f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
        f"<meta name='viewport' content='width=device-width,initial-scale=1'>"
        f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head><body>"
    ]
    parts.append(
        f'<section id="verdict"><h1>{html.escape(title)}</h1>'
        f"<p>Verdict: {_badge(result.verdict)} &nbsp; arm <b>{html.escape(result.arm)}</b>, "
        f"controller <b>{controller.upper()}</b>"
        + (f", task <b>{config.task}</b>, orientation lift <b>{config.lift}</b>" if config else "")
        + "</p><p class='note'>A <b>pass</b> of a proof is a certificate re-checked independently "
        "of the solver, standing on premises that hold in this run; where a premise is covered "
        "only by sampled evidence (the falsification, the Drake runs) its basis says "
        "<i>sampled</i>, and <a href='#assumptions'>What each result rests on</a> names it. "
        "torque_limits, simulation and falsification are observed in runs. Figures marked "
        "<i>sampled</i> or <i>estimate</i> are estimates and are never used to certify.</p>"
        + _not_applicable_note(result) + _recording_link(recording, recording_note)
        + "</section>"
    )
    remedies = what_to_change(result)
    rows = []
    for check in result.checks:
        details = dict(check.details or {})
        # default=str: a newer check's evidence may hold types this report does not know.
        evidence_text = json.dumps(_jsonable(details), indent=1, default=str) if details else ""
        rows.append(
            f"<tr><td><code>{html.escape(check.id)}</code></td><td>{_badge(check.status)}</td>"
            f"<td>{html.escape(str(check.reason or ''))}"
            + _remedy(check.id, remedies)
            + (
                f"<details><summary>evidence</summary><pre>{html.escape(evidence_text)}</pre>"
                "</details>"
                if evidence_text
                else ""
            )
            + "</td></tr>"
        )
    parts.append(
        '<section id="checks"><h2>Checks</h2><table><tr><th>check</th><th>status</th>'
        f"<th>reason and evidence</th></tr>{''.join(rows)}</table></section>"
    )
    parts.append(_assumption_chain(result))
    gain_rows = "".join(
        f"<tr><td><code>{html.escape(name)}</code></td><td>{_matrix(value)}</td></tr>"
        for name, value in (config.gains.items() if config else [])
    )
    labels = {
        "alpha": "α chosen (Q ⪰ δI, re-checked)",
        "alpha_max": "α bound (59) or (63)",
        "alpha_full": "α from the full-matrix form N ≻ 0",
        "roa_alpha": "α of the certified region",
        "roa_certificate": "certificate of the region",
        "beta": "β chosen",
        "beta_max": "β bound (64)",
        "kJp": "kJp (proved)",
        "kJo": "kJo (proved)",
        "kJp_sampled": "max ‖J_p‖ sampled (estimate)",
        "kJo_sampled": "max ‖J_o‖ sampled (estimate)",
        "w_d_max": "‖w_d‖_M (rad/s)",
        "w_d_max_exact": "‖w_d‖_M proved (closed form or proved bound)",
        "roa_level": "certified level V(E2)",
        "largest_envelope_scale": "largest certified envelope (× requested)",
        "min_singularity_margin": "min sigma_min(J), desired path",
        "e2_max_real_eigenvalue": "E2: max Re λ (1/s)",
        "lowest_stable_rate_hz": "lowest stable control rate (Hz)",
        "max_stable_kv_T": "λmax(Kv) T at the lowest stable rate",
        "peak_torque_ratio": "peak |τ| / effort limit (simulation)",
    }
    derived = "".join(
        f"<tr><td>{html.escape(label)}</td><td>{html.escape(_fmt(certificate.get(key)))}</td></tr>"
        for key, label in labels.items()
        if key in certificate
    )
    parts.append(
        '<section id="gains"><h2>Gains and derived bounds</h2><table><tr><th>gain</th>'
        f"<th>value</th></tr>{gain_rows}</table><h3>Certificate</h3><table>{derived}"
        "</table></section>"
    )
    parts += _figure_sections(result, remedies)
    parts.append(_timing_footer(result))
    parts.append("</body></html>")
    return "".join(parts)


def _remedy(check_id: str, remedies: dict[str, str]) -> str:
    text = remedies.get(check_id)
    if not text:
        return ""
    return f'<p class="remedy" data-remedy="{html.escape(check_id)}">{html.escape(text)}</p>'


_PREMISE_WORDS = {
    "proved": "proved",
    "covered": "covered",
    "declared": "declared",
    "check_failed": "check failed",
    "open": "open",
}


def _premise_state(record: dict) -> str:
    """How one premise stands, in words: proved (by what), covered by a check (its kind),
    declared by gains.yaml, or open / check failed with what closes it."""
    state = str(record.get("state", "open"))
    by = html.escape(str(record.get("by", "")))
    if state == "proved":
        text = f"proved: {by}"
    elif state == "covered":
        kind = str(record.get("kind", "proved"))
        text = f"covered by <code>{by}</code> ({html.escape(kind)}" + (
            ", evidence, not a proof)" if kind != "proved" else ")")
    elif state == "declared":
        text = f"declared by {by or 'gains.yaml'} (nothing checks it)"
    else:
        word = _PREMISE_WORDS.get(state, state)
        text = f"{html.escape(word)}" + (f" ({by})" if by else "")
        if record.get("closes"):
            text += f": closes it: {html.escape(str(record['closes']))}"
    return f'<span class="premise-{html.escape(state)}">{text}</span>'


def _assumption_chain(result: GateResult) -> str:
    """For every check with premises: what its result rests on and how each premise stands
    in this run (the verdict rule's ``rests_on`` and ``basis``)."""
    rows = []
    for check in result.checks:
        chain = list((check.details or {}).get("rests_on") or ())
        if not chain:
            continue
        basis = str(check.details.get("basis", ""))
        for number, record in enumerate(chain):
            head = (
                f'<td rowspan="{len(chain)}"><code>{html.escape(check.id)}</code><br>'
                f"{_badge(check.status)}<br><span class='caption'>basis: "
                f"{html.escape(basis)}</span></td>"
                if number == 0 else ""
            )
            rows.append(
                f'<tr data-check="{html.escape(check.id)}" '
                f'data-premise="{html.escape(str(record.get("name", "")))}" '
                f'data-state="{html.escape(str(record.get("state", "")))}">{head}'
                f"<td><code>{html.escape(str(record.get('name', '')))}</code>: "
                f"{html.escape(str(record.get('detail', '')))}</td>"
                f"<td>{_premise_state(record)}</td></tr>"
            )
    table = (
        "<table><tr><th>check</th><th>rests on</th><th>how it stands in this run</th></tr>"
        f"{''.join(rows)}</table>" if rows
        else "<p class='note'>No check of this run lists premises.</p>"
    )
    return (
        '<section id="assumptions"><h2>What each result rests on</h2>'
        "<p class='note'>A pass stands only on premises that hold in this run: each is "
        "<b>proved</b> here, <b>covered</b> by a named check that ran and passed (a "
        "<i>sampled</i> check is evidence, not a proof, and makes the pass's basis "
        "<i>sampled</i>), <b>declared</b> by gains.yaml, or <b>open</b> (the pass becomes "
        f"inconclusive; what closes it is said).</p>{table}</section>"
    )


def _checks_for(result: GateResult, ids: tuple[str, ...], remedies=None) -> str:
    """The verdict of each check a figure comes from, shown next to it."""
    by_id = {c.id: c for c in result.checks}
    items = []
    for check_id in ids:
        check = by_id.get(check_id)
        if check is None:
            continue
        items.append(
            f'<li data-check="{html.escape(check_id)}">{_badge(check.status)} '
            f"<code>{html.escape(check_id)}</code>: {html.escape(str(check.reason or ''))}"
            f"{_remedy(check_id, remedies or {})}</li>"
        )
    if not items:
        return '<p class="note">No check of this run judges this figure.</p>'
    return f'<ul class="verdicts">{"".join(items)}</ul>'


def _figure(
    result: GateResult,
    section: str,
    title: str,
    figures: list[tuple[str, str | None]],
    caption: str,
    missing: str,
    checks: tuple[str, ...],
    extra: str = "",
    remedies: dict | None = None,
) -> str:
    """A report section: the verdicts of ``checks``, then each ``(id, svg)`` figure."""
    shown = [(name, svg) for name, svg in figures if svg]
    if shown:
        body = "".join(
            f'<figure id="fig-{name}">{svg}</figure>' for name, svg in shown
        ) + f"<p class='caption'>{html.escape(caption)}</p>{extra}"
    else:
        body = f'<p class="note">{html.escape(missing)}</p>'
    return (
        f'<section id="{section}"><h2>{html.escape(title)}</h2>'
        f"{_checks_for(result, checks, remedies)}{body}</section>"
    )


def _safe_plot(function, *args, **kwargs) -> str | None:
    """A figure, or an inline note when its data cannot be drawn (never a crashed report)."""
    try:
        return function(*args, **kwargs)
    except Exception as exc:  # noqa: BLE001 - a report shows what it can
        import matplotlib.pyplot as plt

        plt.close("all")
        return (
            f'<p class="note">This figure could not be drawn: {html.escape(type(exc).__name__)}: '
            f"{html.escape(str(exc))}</p>"
        )


def _pole_table(z: np.ndarray, rate_hz: float) -> str:
    rows = []
    for row in plots.pole_damping(z, 1.0 / rate_hz):
        pole, s = row["z"], row["s"]
        rows.append(
            "<tr>"
            f"<td>{_complex(pole, '.6f')}</td><td>{row['count']}</td>"
            f"<td>{row['magnitude']:.6f}</td><td>{_complex(s, '.4g')}</td>"
            f"<td>{row['wn']:.4g}</td><td>{row['fn_hz']:.4g}</td><td>{row['zeta']:.4g}</td>"
            f"<td>{row['time_constant_s']:.4g}</td></tr>"
        )
    return (
        "<table id='pole-table' class='numbers'><tr><th>pole z</th><th>×</th><th>|z|</th>"
        "<th>s = ln z / T (1/s)</th><th>ωn (rad/s)</th><th>fn (Hz)</th><th>ζ</th>"
        f"<th>τ = -1/Re s (s)</th></tr>{''.join(rows)}</table>"
        "<p class='note'>ωn = |s| and ζ = -Re s / |s|, as python-control's <code>damp</code> "
        "computes them for a discrete system; ζ &lt; 0 is an unstable pole, and a pole on the "
        "negative real axis maps to Im s = π/T (it oscillates at the Nyquist frequency).</p>"
    )


def _complex(value: complex, spec: str) -> str:
    if not np.isfinite(value.real):
        return "-∞"
    if value.imag == 0:
        return format(value.real, spec)
    sign = "+" if value.imag >= 0 else "−"
    return f"{format(value.real, spec)} {sign} {format(abs(value.imag), spec)}j"


def _figure_sections(result: GateResult, remedies: dict | None = None) -> list[str]:
    config = result.config
    evidence = result.evidence
    certificate = result.certificate
    controller = result.controller
    runs = list(evidence.get("simulation_runs") or [])
    labels = plots.run_labels(runs, evidence.get("simulation_run_labels"))
    requirements = config.requirements if config else None
    chain = config.chain if config else None
    no_runs = "Not available: the simulation was disabled (--no-sim) or did not run."
    position_task = config is not None and config.task == "position"
    settle = None
    if config is not None:
        settle = (
            requirements.settle_time_s
            if requirements.settle_time_s is not None
            else config.trajectory.end_time
        )
    sections = []

    def figure(*args, **kwargs) -> str:
        return _figure(*args, remedies=remedies, **kwargs)

    sections.append(
        figure(
            result,
            "tracking",
            "Tracking errors in simulation",
            [
                (
                    "tracking",
                    _safe_plot(
                        plots.tracking_errors,
                        runs,
                        controller,
                        labels=labels,
                        task=config.task if config else "pose",
                        settle_time_s=settle,
                        tolerance_position_m=requirements.tolerance_position_m
                        if requirements
                        else None,
                        tolerance_orientation_deg=requirements.tolerance_orientation_deg
                        if requirements
                        else None,
                    )
                    if runs
                    else None,
                )
            ],
            "Errors of the Drake closed loop started from the corners of the requested envelope, "
            "on log axes. The orientation error is the rotation angle θ~ = 2·acos|η~| between "
            "the actual and the desired orientation (the angle the simulation check judges; it "
            "does not depend on the lift's sign). Green: the tolerance band every run must stay "
            "in after settle_time_s (dotted line).",
            no_runs,
            ("simulation", "settle_time", "model_error"),
        )
    )
    sections.append(
        figure(
            result,
            "path",
            "Desired against actual end-effector path",
            [
                (
                    "path",
                    _safe_plot(plots.path_tracking, runs, config.trajectory, chain, labels)
                    if runs and config
                    else None,
                )
            ],
            "Position of the end-effector frame in the base frame: the desired path "
            "(config.trajectory, dashed) and the forward kinematics of each run's joint motion.",
            no_runs,
            ("simulation",),
        )
    )
    effort = chain.effort_limits if chain is not None else None
    names = chain.joint_names if chain is not None else []
    revolute = chain.revolute_mask if chain is not None else None
    sections.append(
        figure(
            result,
            "torque",
            "Joint torques against the effort limits",
            [
                (
                    "torque",
                    _safe_plot(plots.torque, runs, effort, names, labels=labels,
                               revolute=revolute)
                    if runs and chain is not None
                    else None,
                ),
                (
                    "torque-peaks",
                    _safe_plot(plots.torque_peaks, runs, effort, names)
                    if runs and chain is not None
                    else None,
                ),
            ],
            "The torque the controller commands (logged before the drives' saturation, which "
            "clips it at the effort limits, red dashed); the peak of each joint is marked and "
            "given as a share of its limit.",
            no_runs,
            ("torque_limits",),
        )
    )
    path_q = evidence.get("path_q")
    sections.append(
        figure(
            result,
            "joints",
            "Joint positions against their limits",
            [
                (
                    "joints",
                    _safe_plot(
                        plots.joint_positions,
                        runs,
                        chain.lower_limits,
                        chain.upper_limits,
                        names,
                        labels=labels,
                        revolute=revolute,
                        path_t=evidence.get("path_t") if path_q is not None else None,
                        path_q=path_q,
                    )
                    if chain is not None and (runs or path_q is not None)
                    else None,
                )
            ],
            "Each joint's motion in the runs and along the desired path (inverse kinematics, "
            "dashed) between its position limits (red dashed); the circle marks the closest "
            "approach and the title gives the margin.",
            "Not available: neither a simulation nor a desired joint path.",
            ("joint_limits",),
        )
    )
    path_q_dot = evidence.get("path_q_dot")
    velocity_limits = chain.velocity_limits if chain is not None else None
    has_velocity_limits = velocity_limits is not None and bool(
        np.any(np.isfinite(velocity_limits))
    )
    sections.append(
        figure(
            result,
            "velocities",
            "Joint velocities against their limits",
            [
                (
                    "velocities",
                    _safe_plot(
                        plots.joint_velocities,
                        runs,
                        velocity_limits,
                        names,
                        labels=labels,
                        revolute=revolute,
                        path_t=evidence.get("path_t") if path_q_dot is not None else None,
                        path_q_dot=path_q_dot,
                    )
                    if chain is not None and (runs or path_q_dot is not None)
                    else None,
                )
            ],
            "Each joint's velocity q_dot in the Drake runs and along the desired path (inverse "
            "kinematics, dashed) between its ± velocity limits (red dashed); the triangle marks "
            "the peak |q_dot| and the title gives it as a share of the limit."
            + ("" if has_velocity_limits else " The model gives no velocity limits."),
            "Not available: neither a simulation nor a desired joint path.",
            ("joint_limits", "falsification"),
        )
    )
    sections.append(_decay_section(result, runs, labels, figure))
    region = evidence.get("region")
    if position_task:
        region = None  # global: nothing to draw
    envelope = None
    if config is not None and config.requirements.has_initial_error:
        from qverify.gate import envelope_of

        envelope = envelope_of(config)
    empirical = evidence.get("empirical_samples")
    skipped = (evidence.get("empirical_roa") or {}).get("skipped")
    sections.append(
        figure(
            result,
            "roa",
            "Region of attraction: certified against empirical",
            [
                (
                    "roa",
                    _safe_plot(
                        plots.roa_slices,
                        region,
                        empirical,
                        envelope,
                        controller,
                        certificate.get("largest_envelope_scale"),
                        evidence.get("falsification_samples"),
                        _error_reach(chain),
                    )
                    if isinstance(region, (RmrcRegion, RacRegion))
                    else None,
                )
            ],
            "The reduced error model's coordinates (not joint space), in degrees, mm and rad/s; "
            "the vertical axes end at the largest error the arm can have (twice its sampled "
            "workspace radius, twice the norm of its velocity limits). "
            "Dots: sampled initial states of the error dynamics (an estimate), coloured by "
            "whether they converged and whether they are certified (inside the certified "
            "sublevel set). RMRC: black is the boundary of the certified set V = V(E2) on a "
            "slice (p~ = 0, or v~ = 0; a proof); V depends on the magnitudes only, so each dot "
            "is drawn on the slice at its own θ and its own V (|v~|_eq = sqrt(|v~|² + α|p~|²), "
            "|p~|_eq = sqrt(|p~|² + |v~|²/α)) and lies inside the boundary exactly when it is "
            "certified. RAC: V_o also depends on the directions of the rotation axis and of "
            "w~, so no slice holds the samples; each dot is its state's projection onto "
            "(θ, |w~(0)|). Solid black: V_o = 4 for the worst directions (a slice): below it "
            "every state is certified. Dashed black: the boundary of the certified set's "
            "projection (its shadow): above it no state is certified. Certified dots lie below "
            "the dashed curve and uncertified ones above the solid curve; between the two, "
            "whether a state is certified depends on its directions. On a log axis, dots below "
            "its floor are drawn on it (a certified one the floor would lift past its curve is "
            "left out, and the legend counts it). Dotted grey: how far the samples reach. "
            "Blue box: the requested envelope; purple: the largest certified envelope; "
            "diamonds (when the gate gives them): the starts of the full-arm falsification "
            "runs, at the same coordinates as the dots. Right: the converged and certified "
            "fractions by envelope scale, with the certified scale."
            + (f" Sampling was skipped: {skipped}" if skipped else "")
            + ("" if empirical is not None or skipped else " No samples were drawn."),
            "Not applicable: a position task has no E2, and its certified region is the "
            "whole error space (see roa_envelope)."
            if position_task
            else "Not available: no certified region (the gain condition did not pass).",
            ("roa_envelope", "falsification"),
        )
    )
    gains = evidence.get("gains_object")
    has_lyapunov = gains is not None and (
        "alpha_max" in certificate if controller == "rmrc" else "beta_max" in certificate
    )
    sections.append(
        figure(
            result,
            "lyapunov",
            "λ_min(Q) against " + ("α" if controller == "rmrc" else "β"),
            [
                (
                    "lyapunov",
                    _safe_plot(plots.lyapunov_margin, certificate, gains, controller)
                    if has_lyapunov
                    else None,
                )
            ],
            "Q is positive definite where the curve is above zero; the chosen value keeps "
            "the margin δ.",
            "Not available: the gains are invalid.",
            ("condition_59",) if controller == "rmrc" else ("condition_63", "condition_64"),
        )
    )
    e2_run = evidence.get("e2_run")
    sections.append(
        figure(
            result,
            "unwinding",
            "E2 is unstable: the unwinding run",
            [
                (
                    "unwinding",
                    _safe_plot(plots.unwinding, e2_run, chain)
                    if e2_run is not None and chain is not None
                    else None,
                )
            ],
            "A run started 10° from E2 with the continuous lift leaves E2 and turns the "
            "end-effector through about 350° to reach E1.",
            "Not applicable: a position task has no E2."
            if position_task
            else "Not available: the simulation was disabled (--no-sim).",
            ("e2_unstable",),
        )
    )
    path_t = evidence.get("path_t")
    sections.append(
        figure(
            result,
            "singularity",
            "Singularity margin sigma_min(J) along the motion",
            [
                (
                    "singularity",
                    _safe_plot(
                        plots.singularity,
                        path_t,
                        evidence.get("path_sigma_min"),
                        runs,
                        requirements.min_singularity_margin if requirements else 0.0,
                        labels,
                    )
                    if path_t is not None
                    else None,
                )
            ],
            "Smallest singular value of the task Jacobian along the desired path and the runs.",
            "Not available: the desired path could not be followed.",
            ("singularity_margin",),
        )
    )
    z = evidence.get("sampled_poles")
    rate = requirements.control_rate_hz if requirements else None
    has_poles = z is not None and np.size(z) > 0 and rate
    sections.append(
        figure(
            result,
            "poles",
            "Sampled-data pole locations",
            [("poles", _safe_plot(plots.poles, np.asarray(z), rate) if has_poles else None)],
            "Poles of the loop linearised at E1 and discretised with a zero-order hold at the "
            "control rate: stable when all lie inside the unit circle (left: zoomed where they "
            "are, the full circle in the inset; right: s = ln z / T, stable left of Re s = 0).",
            "Not available: no control_rate_hz was given (continuous-time controller).",
            ("sampled_data",),
            extra=_pole_table(np.asarray(z), rate) if has_poles else "",
        )
    )
    return sections


def _error_reach(chain) -> dict | None:
    if chain is None:
        return None
    try:
        return plots.error_reach(chain)
    except Exception:  # noqa: BLE001 - the axes are then not limited
        return None


def _decay_section(result: GateResult, runs, labels, figure) -> str:
    """V(t) of every run against the certified V(0) e^(-γt), the proved settle time and the
    tolerance level (the settle_time check's certificate)."""
    config = result.config
    certificate = result.certificate
    by_id = {c.id: c for c in result.checks}
    settle = by_id.get("settle_time")
    details = dict(settle.details or {}) if settle is not None else {}
    loop = certificate.get("decay_loop")
    rate = certificate.get("certified_decay_rate")
    parameter = certificate.get("decay_parameter")
    region = result.evidence.get("region")
    svg = None
    missing = "Not available: no decay rate was certified (settle_time did not run or pass)."
    if loop == "rac_position":
        missing = ("Not drawn: the slowest certified loop is the RAC's linear position loop, "
                   "whose Lyapunov matrix the report does not hold.")
    elif rate and parameter and loop in ("rmrc", "rac_orientation"):
        if not runs:
            missing = "Not available: the simulation was disabled (--no-sim) or did not run."
        else:
            svg = _safe_plot(
                plots.lyapunov_decay,
                runs,
                result.controller,
                config.task if config else "pose",
                rate=float(rate),
                parameter=float(parameter),
                initial_level=float(certificate.get("decay_initial_level")
                                    or details.get("initial_level") or 1.0),
                target_level=details.get("target_level"),
                settle_time_s=certificate.get("proved_settle_time_s"),
                required_settle_s=config.requirements.settle_time_s if config else None,
                kpo=getattr(region, "Kpo", None),
                labels=labels,
            )
    return figure(
        result,
        "decay",
        "V(t) against its certified decay V(0) e^(−γt)",
        [("decay", svg)],
        "The settle_time certificate: V(t) ≤ V(0) e^(−γt) from every state of the envelope, "
        "for the reduced error dynamics (ideal model, continuous time). Each solid line is V "
        "rebuilt from a Drake run's logged errors with the certificate's parameter "
        f"({'α' if result.controller == 'rmrc' else 'β'}); its dashed line is that run's own "
        "bound. Green: the level of V below which the tolerance holds; purple: the proved "
        "settle time. A run above its bound is the full arm departing from the reduced model.",
        missing,
        ("settle_time", "simulation"),
    )


_TIMING_LABELS = {
    "proofs_s": "proofs (gain conditions, bounds, regions, sampling)",
    "sdp_s": "of which SDP solves",
    "simulation_s": "Drake simulation",
    "total_s": "total",
}


def _timing_footer(result: GateResult) -> str:
    """Wall times of the gate's stages as a table (seconds, and share of the total)."""
    timing = dict(result.timing or {})
    total = timing.get("total_s")
    rows = []
    for key, value in timing.items():
        label = _TIMING_LABELS.get(key, key.removesuffix("_s").replace("_", " "))
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            seconds = f"{value:.3g} s"
            share = (
                f"{100 * value / total:.0f}%"
                if isinstance(total, (int, float)) and total > 0 and key != "total_s"
                else ""
            )
        else:
            seconds, share = html.escape(str(value)), ""
        rows.append(
            f"<tr><td>{html.escape(label)}</td><td><code>{html.escape(key)}</code></td>"
            f"<td class='num'>{seconds}</td><td class='num'>{share}</td></tr>"
        )
    # A result built without run_gate (a test's, a user's own) has no stamp: now, then.
    stamp = result.finished_utc or _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    table = (
        "<table class='numbers' style='width:auto'><tr><th>stage</th><th>key</th>"
        f"<th>wall time</th><th>share of total</th></tr>{''.join(rows)}</table>"
        if rows
        else "<p class='note'>No timings were recorded.</p>"
    )
    return (
        f'<footer id="timing"><h2>Timing</h2>{table}'
        f"<p class='note'>Checked by qverify {__version__} on {stamp}.</p></footer>"
    )


def _fmt(value) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.6g}"
    if value is None:
        return "—"
    return str(value)


def write_report(result: GateResult, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(render(result), encoding="utf-8")
    return path


# ------------------------------------------------------------------- why, and what to change


def velocity_demand(config, gains, q, q_dot, t: float, lift_sign: float = 1.0) -> dict:
    """The RMRC's joint velocity split into its terms, Eq. (50) of Campa & Camarillo (2008):
    ``q_dot = J^+ [p_d_dot; w_d] + J^+ [Kp p~; 0] + J^+ [0; Ko h eps~] - v~`` at one state
    (``v~ = v_d - q_dot``). Returns the four terms (arrays, one entry per joint)."""
    from qverify.control_laws import orientation_error, task_pseudoinverse
    from qverify.kinematics import TASK_ROWS

    q, q_dot = np.asarray(q, dtype=float), np.asarray(q_dot, dtype=float)
    rows = TASK_ROWS[config.task]
    desired = config.trajectory.evaluate(np.array([float(t)]))
    p, xi = config.chain.forward_kinematics(q)
    p_err = desired.p[0] - p
    _, eps_err = orientation_error(desired.xi[0], xi)
    inverse = task_pseudoinverse(config.chain.jacobian(q)[rows])
    zero = np.zeros(3)

    def joint(position_part, orientation_part):
        return inverse @ np.concatenate([position_part, orientation_part])[rows]

    feedforward = joint(desired.p_dot[0], desired.w[0])
    kp_term = joint(gains.Kp @ p_err, zero)
    ko_term = joint(zero, gains.Ko @ (lift_sign * eps_err))
    v_err = feedforward + kp_term + ko_term - q_dot
    return {"feedforward": feedforward, "Kp p~": kp_term, "Ko eps~": ko_term, "-v~": -v_err}


def _largest_factor(fixed: float, scaled: float, limit: float) -> float | None:
    """Largest ``s`` in [0, 1] with ``|fixed + s scaled| <= limit`` (None if ``s = 0`` fails)."""
    if abs(fixed) > limit:
        return None
    if scaled == 0 or abs(fixed + scaled) <= limit:
        return 1.0
    side = math.copysign(limit, fixed + scaled)
    return max(0.0, min(1.0, (side - fixed) / scaled))


def _gain_text(value, factor: float) -> str:
    array = np.atleast_1d(np.asarray(value, dtype=float))
    diagonal = np.diag(array) if array.ndim == 2 else array
    shown = ", ".join(f"{v * factor:.3g}" for v in np.unique(np.round(diagonal, 12)))
    return shown


def _velocity_remedy(result, joint: str, limit: float, q, q_dot, t: float, lift: float,
                     near_start: bool) -> str | None:
    """Why a joint velocity limit broke (the dominant term of (50)) and by how much to lower
    the gains or the envelope so that it holds at that instant (a linear estimate)."""
    config = result.config
    gains = result.evidence.get("gains_object")
    if config is None or config.controller != "rmrc" or gains is None:
        return None
    names = list(config.chain.joint_names)
    if joint not in names:
        return None
    i = names.index(joint)
    terms = velocity_demand(config, gains, q, q_dot, t, lift)
    parts = {name: float(value[i]) for name, value in terms.items()}
    total = sum(parts.values())
    limit = abs(float(limit))
    driver = max(parts, key=lambda name: abs(parts[name]))
    listed = ", ".join(f"{name} {value:+.3g}" for name, value in parts.items())
    text = (f"why: at t = {t:.3g} s joint {joint!r} moves at {total:+.3g} rad/s against its limit "
            f"{limit:.3g}; by Eq. (50) that is {listed} rad/s, driven by the {driver} term")
    feedback = parts["Kp p~"] + parts["Ko eps~"]
    fix = []
    gain_factor = _largest_factor(parts["feedforward"] + parts["-v~"], feedback, limit)
    if driver in ("Kp p~", "Ko eps~") and gain_factor is not None and gain_factor < 1:
        gain = "Ko" if driver == "Ko eps~" else "Kp"
        fix.append(f"scale Kp and Ko by {gain_factor:.3g} ({gain} "
                   f"{_gain_text(config.gains[gain], 1)} → "
                   f"{_gain_text(config.gains[gain], gain_factor)})")
    if near_start and driver != "feedforward":
        envelope_factor = _largest_factor(parts["feedforward"], feedback + parts["-v~"], limit)
        if envelope_factor is not None and envelope_factor < 1:
            req = config.requirements
            fix.append(
                f"shrink initial_error by {envelope_factor:.3g} (position_m ≤ "
                f"{req.position_m * envelope_factor:.3g}, orientation_deg ≤ "
                f"{req.orientation_deg * envelope_factor:.3g}, velocity ≤ "
                f"{req.velocity * envelope_factor:.3g})"
            )
    if driver == "feedforward" and abs(parts["feedforward"]) > 0:
        fix.append(f"slow the path: lengthen the waypoint durations by at least "
                   f"{abs(parts['feedforward']) / limit:.3g}× (the feed-forward alone is "
                   f"{abs(parts['feedforward']):.3g} rad/s)")
    change = ("what to change: " + " or ".join(fix) +
              " (holds at that instant with the rest of the motion unchanged; re-run the check)"
              ) if fix else "what to change: no single gain scale closes it at that instant"
    return f"{text}. {change}."


def _joint_limits_remedy(result, check) -> str | None:
    details = check.details or {}
    runs = list(result.evidence.get("simulation_runs") or [])
    for record in details.get("path") or []:
        if record.get("violated"):
            if record["kind"] == "velocity":
                return (f"why: the desired path alone (inverse kinematics) moves joint "
                        f"{record['joint']!r} at {record['value']:.3g} rad/s at t = "
                        f"{record['time']:.3g} s, beyond its limit {record['limit']:.3g}. what to "
                        f"change: lengthen the waypoint durations by at least "
                        f"{abs(record['value'] / record['limit']):.3g}×.")
            return (f"why: the desired path alone takes joint {record['joint']!r} to "
                    f"{record['value']:.4g} rad at t = {record['time']:.3g} s, "
                    f"{-record['margin']:.3g} rad beyond its limit {record['limit']:.4g}. what to "
                    "change: the waypoints or start_q (no gain changes the desired path).")
    for record in details.get("runs") or []:
        if not record.get("violated"):
            continue
        index = int(record.get("run", 0)) - 1
        if record["kind"] == "velocity" and 0 <= index < len(runs):
            run = runs[index]
            k = int(np.argmin(np.abs(np.asarray(run.t) - record["time"])))
            lift = float(run.lift_sign[k]) if run.lift_sign is not None else 1.0
            text = _velocity_remedy(result, record["joint"], record["limit"], run.q[k],
                                    run.q_dot[k], float(run.t[k]), lift,
                                    near_start=record["time"] <= 0.05 * float(run.t[-1]))
            if text:
                return f"run {index + 1}: {text}"
        if record["kind"] == "position":
            return (f"why: run {index + 1} overshoots joint {record['joint']!r} to "
                    f"{record['value']:.4g} rad, {-record['margin']:.3g} rad beyond its limit "
                    f"{record['limit']:.4g}, while the desired path stays inside. what to "
                    "change: shrink initial_error (the overshoot comes from the start's error).")
    return None


def _falsification_remedy(result, check) -> str | None:
    details = check.details or {}
    worst = details.get("worst_limits") or {}
    envelope_worst = (details.get("worst_limits_by_family") or {}).get("envelope") or {}
    velocity = envelope_worst.get("velocity") or worst.get("velocity")
    if velocity and velocity.get("exceeded") and velocity.get("run"):
        run = velocity["run"]
        if float(velocity.get("t", 1.0)) == 0.0 and run.get("q0") is not None:
            # Only a start drawn from the envelope is moved by shrinking the envelope.
            text = _velocity_remedy(result, velocity["joint"], velocity["limit"], run["q0"],
                                    run["q_dot0"], 0.0, 1.0,
                                    near_start=run.get("family") == "envelope")
            if text:
                return f"{run.get('family', '')} start {run.get('index', '')}: {text}"
    effort = envelope_worst.get("effort") or worst.get("effort")
    if effort and effort.get("exceeded"):
        family = (effort.get("run") or {}).get("family", "")
        if family != "envelope":
            return (f"why: a full-arm run started from the {family or 'certified'} set, beyond "
                    f"the requested envelope, commands {effort['ratio']:.3g}× the effort limit "
                    f"of joint {effort['joint']!r} at t = {effort['t']:.3g} s. what to "
                    "change: the envelope's own runs stay within the limits; the certified "
                    "set is larger than the torques allow, which the envelope does not need.")
        return (f"why: a run from the envelope commands {effort['ratio']:.3g}× the effort "
                f"limit of joint {effort['joint']!r} at t = {effort['t']:.3g} s. what to change: "
                "the feedback torque grows with the start's error; shrink initial_error by "
                f"about {1 / effort['ratio']:.3g} (a linear estimate).")
    return None


def what_to_change(result) -> dict[str, str]:
    """For each failing check, a line computed from its evidence: why it failed (the term
    that drove it) and what to change, by how much."""
    found: dict[str, str] = {}
    certificate = result.certificate or {}
    config = result.config
    for check in result.checks:
        if check.status is not Status.FAIL:
            continue
        details = check.details or {}
        text = None
        try:
            if check.id == "sampled_data":
                lowest = details.get("lowest_stable_rate_hz",
                                     certificate.get("lowest_stable_rate_hz"))
                rate = details.get("control_rate_hz")
                if lowest is not None and np.isfinite(lowest):
                    text = (f"why: sampled with a zero-order hold at {rate or '?'} Hz the loop "
                            f"linearised at E1 has a pole of radius "
                            f"{details.get('spectral_radius', float('nan')):.4g} > 1. what to "
                            f"change: control_rate_hz ≥ {math.ceil(lowest)} Hz (the lowest "
                            "stable rate), or softer gains.")
            elif check.id == "roa_envelope":
                scale = details.get("scale", certificate.get("largest_envelope_scale"))
                largest = details.get("largest_envelope") or {}
                if scale is not None:
                    text = (f"why: the worst V over the envelope, {details.get('worst_V', 0):.4g}, "
                            f"is not below the certified level {details.get('level', 0):.4g}. "
                            f"what to change: shrink initial_error to {scale:.3g}× (position_m ≤ "
                            f"{largest.get('position_m', 0):.3g}, orientation_deg ≤ "
                            f"{largest.get('orientation_deg', 0):.3g}, velocity ≤ "
                            f"{largest.get('velocity', 0):.3g}).")
            elif check.id == "settle_time":
                rate, v0 = details.get("rate"), details.get("initial_level")
                target, proved = details.get("target_level"), details.get("settle_time_s")
                required = config.requirements.settle_time_s if config else None
                if rate and v0 and target and required:
                    needed = math.log(v0 / target) / required
                    text = (f"why: V falls from {v0:.3g} to the tolerance level {target:.3g} at "
                            f"the certified rate {rate:.4g} 1/s, which takes {proved:.3g} s > "
                            f"{required:g} s. what to change: settle_time_s ≥ {proved:.3g} s, "
                            f"or gains whose certified rate is ≥ {needed:.4g} 1/s, or an "
                            f"envelope with V_0 ≤ {target * math.exp(rate * required):.3g}.")
            elif check.id == "singularity_margin":
                sigma = details.get("min_sigma_min")
                required = config.requirements.min_singularity_margin if config else None
                if sigma is not None and required:
                    text = (f"why: σ_min(J) along the desired path falls to {sigma:.3g} < the "
                            f"required {required:g}. what to change: min_singularity_margin ≤ "
                            f"{sigma:.3g}, or waypoints that keep the arm away from the "
                            "singular configuration.")
            elif check.id == "joint_limits":
                text = _joint_limits_remedy(result, check)
            elif check.id == "falsification":
                text = _falsification_remedy(result, check)
            elif check.id == "torque_limits":
                ratio = details.get("peak_torque_ratio")
                if ratio:
                    text = (f"why: the commanded torque peaks at {ratio:.3g}× an effort limit. "
                            f"what to change: shrink initial_error by about {1 / ratio:.3g} or "
                            "lower Kv (the feedback torque grows with the start's error; a "
                            "linear estimate).")
        except Exception as exc:  # noqa: BLE001 - a report shows what it can
            text = f"(the cause could not be computed: {type(exc).__name__}: {exc})"
        if text:
            found[check.id] = text
    return found
