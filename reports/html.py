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


def render(result: GateResult) -> str:
    """The report's HTML text."""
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
        + "</p><p class='note'>A <b>pass</b> is proved (certificate re-checked independently of "
        "the solver) or, for torque_limits and simulation, observed in Drake runs; figures "
        "marked <i>sampled</i> or <i>estimate</i> are estimates and are never used to certify."
        "</p>" + _not_applicable_note(result) + "</section>"
    )
    rows = []
    for check in result.checks:
        details = dict(check.details or {})
        # default=str: a newer check's evidence may hold types this report does not know.
        evidence_text = json.dumps(_jsonable(details), indent=1, default=str) if details else ""
        rows.append(
            f"<tr><td><code>{html.escape(check.id)}</code></td><td>{_badge(check.status)}</td>"
            f"<td>{html.escape(str(check.reason or ''))}"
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
    assumption_rows = "".join(
        f"<tr><td><code>{html.escape(item['name'])}</code></td>"
        f"<td>{html.escape(item['state'])}</td>"
        f"<td>{html.escape(item.get('by', ''))}"
        + (f" ({html.escape(item['status'])})" if item.get("status") else "")
        + f"</td><td>{html.escape(item.get('detail', ''))}</td></tr>"
        for item in result.assumptions()
    )
    parts.append(
        '<section id="assumptions"><h2>Assumptions every proved pass rests on</h2>'
        "<p class='note'>Each is <b>proved</b>, <b>covered</b> by a named check (whose status "
        "is shown; a sampled check is evidence, not a proof), <b>estimated</b>, or "
        "<b>assumed</b> (nothing checks it).</p><table><tr><th>assumption</th><th>state</th>"
        f"<th>covered by</th><th>what</th></tr>{assumption_rows}</table></section>"
    )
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
    parts += _figure_sections(result)
    parts.append(_timing_footer(result))
    parts.append("</body></html>")
    return "".join(parts)


def _checks_for(result: GateResult, ids: tuple[str, ...]) -> str:
    """The verdict of each check a figure comes from, shown next to it."""
    by_id = {c.id: c for c in result.checks}
    items = []
    for check_id in ids:
        check = by_id.get(check_id)
        if check is None:
            continue
        items.append(
            f'<li data-check="{html.escape(check_id)}">{_badge(check.status)} '
            f"<code>{html.escape(check_id)}</code>: {html.escape(str(check.reason or ''))}</li>"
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
        f"{_checks_for(result, checks)}{body}</section>"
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


def _figure_sections(result: GateResult) -> list[str]:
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
    sections.append(
        _figure(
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
        _figure(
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
        _figure(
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
        _figure(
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
        _figure(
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
                    )
                    if isinstance(region, (RmrcRegion, RacRegion))
                    else None,
                )
            ],
            "Black: boundary of the certified sublevel set V = V(E2) in a slice (a proof). "
            "Dots: sampled initial states of the error dynamics (an estimate), each at its own "
            "magnitudes, projected onto the slice; dotted grey: how far the samples reach. Blue "
            "box: the requested envelope; purple: the largest certified envelope; diamonds "
            "(when the gate gives them): the starts of the full-arm falsification runs. Right: the "
            "converged and certified fractions by envelope scale, with the certified scale."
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
        _figure(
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
        _figure(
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
        _figure(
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
        _figure(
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
    stamp = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    table = (
        "<table class='numbers' style='width:auto'><tr><th>stage</th><th>key</th>"
        f"<th>wall time</th><th>share of total</th></tr>{''.join(rows)}</table>"
        if rows
        else "<p class='note'>No timings were recorded.</p>"
    )
    return (
        f'<footer id="timing"><h2>Timing</h2>{table}'
        f"<p class='note'>Generated by qverify {__version__} on {stamp}.</p></footer>"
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
