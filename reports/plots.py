"""Figures of a gate result, as inline SVG strings (matplotlib, no network, no files).

Every plot has labelled axes with units, a legend, and the limit or tolerance it is judged
against. The artists a reader (or a test) looks for carry stable SVG ids (``gid``), listed in
:data:`GIDS`: ``torque-limit-<joint>-upper``, ``poles-inset`` and so on.
"""

from __future__ import annotations

import io
import math
import re

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from qverify.proofs.gain_conditions import rac_q_matrix, rmrc_q_matrix  # noqa: E402
from qverify.proofs.roa import RacRegion, RmrcRegion  # noqa: E402

plt.rcParams.update(
    {
        "figure.dpi": 96,
        "font.size": 9,
        "axes.grid": True,
        "grid.alpha": 0.3,
        "svg.fonttype": "none",
        "svg.hashsalt": "qverify",
        "axes.formatter.useoffset": False,  # no "+9.96e-1" offsets on zoomed axes
    }
)

# The ids each figure gives its key artists (``{i}``: 1-based joint number, ``{c}``: x/y/z,
# ``{k}``: 1-based run number, ``{row}``: position/orientation/velocity, ``{along}``:
# velocity/position, the slice of the region).
GIDS = {
    "tracking": ("tracking-tolerance-{row}", "tracking-band-{row}", "tracking-settle-{row}",
                 "tracking-legend-{row}", "tracking-legend-runs"),
    "path": ("path-desired-{c}", "path-actual-{c}-{k}", "path-legend"),
    "torque": ("torque-limit-{i}-upper", "torque-limit-{i}-lower", "torque-peak-{i}",
               "torque-legend"),
    "torque-peaks": ("torque-peaks-bar-{i}", "torque-peaks-limit", "torque-peaks-legend"),
    "joints": ("joints-limit-{i}-lower", "joints-limit-{i}-upper", "joints-margin-{i}",
               "joints-legend"),
    "roa": ("roa-boundary-{along}", "roa-shadow-velocity", "roa-envelope-{along}",
            "roa-largest-{along}", "roa-sampled-extent-{along}", "roa-samples-stop-{along}",
            "roa-counterexamples-{along}",
            "roa-full-arm-{outcome}-{along}", "roa-reach-{along}", "roa-certified-scale",
            "roa-samples-stop-scale", "roa-legend"),
    "lyapunov": ("lyapunov-curve", "lyapunov-zero", "lyapunov-bound", "lyapunov-chosen",
                 "lyapunov-legend"),
    "unwinding": ("unwinding-e1", "unwinding-e2", "unwinding-turn", "unwinding-legend-eta",
                  "unwinding-legend-turn"),
    "singularity": ("singularity-required", "singularity-legend"),
    "poles": ("poles-zoom", "poles-unit-circle", "poles-inset", "poles-splane",
              "poles-s-boundary", "poles-legend-z", "poles-legend-s"),
}

RUN_COLORS = [f"C{k}" for k in range(10)]
LIMIT_STYLE = dict(color="tab:red", ls="--", lw=1.1, zorder=3)  # drawn over the runs


def _svg(figure, rect=None) -> str:
    buffer = io.StringIO()
    if rect is None:
        figure.tight_layout()
    else:
        figure.tight_layout(rect=rect)
    figure.savefig(buffer, format="svg")
    plt.close(figure)
    text = buffer.getvalue()
    text = re.sub(r"<metadata>.*?</metadata>", "", text[text.index("<svg") :], flags=re.S)
    return text


def _thin(t: np.ndarray, *series: np.ndarray, limit: int = 1200):
    """Every k-th sample so that a line has at most ``limit`` points (keeps the file small)."""
    step = max(1, int(np.ceil(len(t) / limit)))
    index = np.r_[np.arange(0, len(t), step), len(t) - 1] if len(t) else np.arange(0)
    return (t[index], *(np.asarray(x)[index] for x in series))


def _peaks_kept(t: np.ndarray, y: np.ndarray, limit: int = 800):
    """At most about ``limit`` samples of ``y(t)`` keeping each bucket's minimum and maximum,
    so that a peak or an oscillation's envelope survives thinning (``_thin`` would alias)."""
    t, y = np.asarray(t), np.asarray(y)
    n = len(t)
    bucket = int(np.ceil(2 * n / limit)) if n else 1
    if bucket <= 1:
        return t, y
    padded = np.pad(y, (0, (-n) % bucket), mode="edge").reshape(-1, bucket)
    offsets = np.arange(padded.shape[0]) * bucket
    index = np.concatenate(
        [offsets + np.argmin(padded, axis=1), offsets + np.argmax(padded, axis=1), [0, n - 1]]
    )
    index = np.unique(np.minimum(index, n - 1))
    return t[index], y[index]


def _sample_indices(count: int, limit: int = 2500, seed: int = 0) -> np.ndarray:
    if count <= limit:
        return np.arange(count)
    return np.sort(np.random.default_rng(seed).choice(count, limit, replace=False))


def run_labels(runs: list, labels: list | None) -> list[str]:
    """The gate's labels of the runs (the envelope corner each starts from), or ``run k``."""
    if (
        isinstance(labels, (list, tuple))
        and len(labels) == len(runs)
        and all(isinstance(label, str) and label for label in labels)
    ):
        return list(labels)
    return [f"run {k + 1}" for k in range(len(runs))]


def _legend(axis, gid: str, outside: bool = False, **options):
    options.setdefault("fontsize", 7)
    if outside:
        options.update(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    legend = axis.legend(**options)
    if legend is not None:
        legend.set_gid(gid)
    return legend


def _runs_legend(figure, axis, only: list[str] | None, gid: str) -> tuple:
    """One legend under the title for the whole figure (``only``: these labels); returns the
    ``tight_layout`` rectangle that leaves room for it."""
    handles, names = axis.get_legend_handles_labels()
    if only is not None:
        pairs = [(h, n) for h, n in zip(handles, names, strict=True) if n in only]
        handles, names = [h for h, _ in pairs], [n for _, n in pairs]
    if not handles:
        return (0, 0, 1, 0.96)
    longest = max(len(n) for n in names)
    columns = min(len(names), 7 if longest <= 14 else 4 if longest <= 26 else 2)
    legend = figure.legend(handles, names, loc="upper center", ncol=columns, fontsize=7,
                           bbox_to_anchor=(0.5, 0.96))
    legend.set_gid(gid)
    rows = math.ceil(len(names) / columns)
    height_px = figure.get_figheight() * figure.dpi
    top = 0.955 - (rows * 13 + 10) / height_px
    return (0, 0, 1, top)


def _short(label: str) -> str:
    """``run 3`` of ``run 3: p~ 50 mm along ~y, ...`` (a corner label is long for a title)."""
    return label.split(":")[0]


def _grid(count: int, height: float = 2.5):
    columns = 3 if count <= 6 else 4
    rows = int(math.ceil(count / columns))
    figure, axes = plt.subplots(
        rows, columns, figsize=(10, height * rows + 1.0), sharex=True, squeeze=False
    )
    flat = list(axes.flat)
    for index, axis in enumerate(flat):
        if index >= count:
            axis.set_visible(False)
        elif index + columns >= count:  # the lowest panel of its column: the time axis
            axis.set_xlabel("time (s)")
            axis.xaxis.set_tick_params(labelbottom=True)
    return figure, flat[:count]


# ------------------------------------------------------------------------------ tracking


def tracking_errors(
    runs: list,
    controller: str,
    *,
    labels: list[str] | None = None,
    task: str = "pose",
    settle_time_s: float | None = None,
    tolerance_position_m: float | None = None,
    tolerance_orientation_deg: float | None = None,
) -> str:
    """``|p~|`` (m), the orientation error angle ``θ~ = 2 acos|η~|`` (deg) and ``|v~|`` (or
    ``|w~|``) against time, on log axes, with the tolerance band after ``settle_time_s``."""
    labels = run_labels(runs, labels)
    rows = (["position"] if task != "orientation" else []) + (
        ["orientation"] if task != "position" else []
    )
    rows.append("velocity")
    figure, axes = plt.subplots(
        len(rows), 1, figsize=(10, 2.3 * len(rows) + 0.7), sharex=True, squeeze=False
    )
    velocity_name = "|v~| (rad/s)" if controller == "rmrc" else "|w~| (rad/s)"
    meta = {
        "position": ("|p~| (m)", tolerance_position_m, "m"),
        "orientation": ("θ~ = 2 acos|η~| (deg)", tolerance_orientation_deg, "°"),
        "velocity": (velocity_name, None, "rad/s"),
    }
    t_end = max((float(run.t[-1]) for run in runs if len(run.t)), default=1.0)
    for axis, row in zip(axes[:, 0], rows, strict=True):
        ylabel, tolerance, unit = meta[row]
        lowest, highest = np.inf, 0.0
        worst_after = (0.0, None)
        for index, run in enumerate(runs):
            if row == "position":
                values = np.linalg.norm(run.p_err, axis=1)
            elif row == "orientation":
                values = np.degrees(run.orientation_error_angle)
            else:
                velocity = run.v_err if controller == "rmrc" else run.w_err
                if velocity is None:
                    continue
                values = np.linalg.norm(velocity, axis=1)
            if settle_time_s is not None and len(values):
                after = values[run.t >= settle_time_s]
                if after.size and np.nanmax(after) >= worst_after[0]:
                    worst_after = (float(np.nanmax(after)), labels[index])
            t, y = _thin(run.t, values)
            y = np.maximum(y, 1e-12)
            finite = y[np.isfinite(y)]
            if finite.size:
                lowest, highest = min(lowest, finite.min()), max(highest, finite.max())
            axis.semilogy(t, y, color=RUN_COLORS[index % 10], lw=0.9, label=labels[index])
        if tolerance is not None and tolerance > 0:
            lowest, highest = min(lowest, tolerance / 10), max(highest, tolerance * 10)
        if not np.isfinite(lowest):
            lowest, highest = 1e-12, 1.0
        bottom = max(lowest / 3, 1e-12)
        axis.set_ylim(bottom, highest * 3)
        axis.set_xlim(0.0, t_end)
        if tolerance is not None and tolerance > 0:
            axis.axhline(
                tolerance, **LIMIT_STYLE, label=f"tolerance {tolerance:g} {unit}",
                gid=f"tracking-tolerance-{row}",
            )
            if settle_time_s is not None:
                axis.fill_between(
                    [settle_time_s, max(t_end, settle_time_s)], [bottom] * 2, [tolerance] * 2,
                    color="tab:green", alpha=0.12, lw=0,
                    label="band the error must stay in after settle_time_s",
                    gid=f"tracking-band-{row}",
                )
                if worst_after[1] is not None:
                    axis.annotate(
                        f"max after {settle_time_s:g} s: {worst_after[0]:.3g} {unit} "
                        f"({_short(worst_after[1])})",
                        xy=(0.99, 0.96), xycoords="axes fraction", ha="right", va="top",
                        fontsize=7, color="tab:red" if worst_after[0] > tolerance else "k",
                    )
        if settle_time_s is not None:
            axis.axvline(
                settle_time_s, color="k", ls=":", lw=1.2,
                label=f"settle_time_s = {settle_time_s:g} s", gid=f"tracking-settle-{row}",
            )
        axis.set_ylabel(ylabel)
        handles = [h for h in axis.get_lines() + axis.collections if h.get_label() not in labels]
        if handles:
            _legend(axis, f"tracking-legend-{row}", handles=handles, loc="lower left")
    axes[-1, 0].set_xlabel("time (s)")
    rect = _runs_legend(figure, axes[0, 0], labels, "tracking-legend-runs")
    figure.suptitle("Tracking errors of the Drake closed loop from the envelope's corners")
    return _svg(figure, rect=rect)


def path_tracking(runs: list, trajectory, chain, labels: list[str] | None = None) -> str:
    """End-effector position components against time: the desired path (dashed) and each
    run's forward kinematics of its joint motion."""
    labels = run_labels(runs, labels)
    figure, axes = plt.subplots(3, 1, figsize=(10, 6.2), sharex=True)
    t_end = max([trajectory.end_time] + [float(run.t[-1]) for run in runs if len(run.t)])
    grid = np.linspace(trajectory.start_time, t_end, 600)
    desired = trajectory.evaluate(grid).p
    for index, run in enumerate(runs):
        t, q = _thin(run.t, run.q)
        actual = chain.forward_kinematics(q)[0]
        for c, axis in enumerate(axes):
            axis.plot(
                t, actual[:, c], color=RUN_COLORS[index % 10], lw=0.9, label=labels[index],
                gid=f"path-actual-{'xyz'[c]}-{index + 1}",
            )
    for c, axis in enumerate(axes):
        axis.plot(
            grid, desired[:, c], "k--", lw=1.6, label="desired p_d (config.trajectory)",
            gid=f"path-desired-{'xyz'[c]}",
        )
        axis.set_ylabel(f"{'xyz'[c]} (m)")
    axes[-1].set_xlabel("time (s)")
    rect = _runs_legend(figure, axes[0], None, "path-legend")
    figure.suptitle("End-effector position (base frame): desired against actual")
    return _svg(figure, rect=rect)


# ------------------------------------------------------------------------ torque, joints


def _joint_unit(revolute, index: int, rotary: str, linear: str) -> str:
    if revolute is None or bool(np.asarray(revolute)[index]):
        return rotary
    return linear


def torque(
    runs: list,
    effort_limits: np.ndarray,
    joint_names: list[str],
    *,
    labels: list[str] | None = None,
    revolute=None,
) -> str:
    """Commanded torque per joint against its ``±`` effort limit, the peak marked."""
    labels = run_labels(runs, labels)
    limits = np.asarray(effort_limits, dtype=float)
    figure, axes = _grid(len(joint_names))
    worst = (0.0, "")
    for i, (axis, name) in enumerate(zip(axes, joint_names, strict=False)):
        unit = _joint_unit(revolute, i, "N·m", "N")
        peak = (-1.0, 0.0, 0.0, "")
        for index, run in enumerate(runs):
            t, tau = _peaks_kept(run.t, run.torque[:, i])
            axis.plot(t, tau, color=RUN_COLORS[index % 10], lw=0.8, label=labels[index])
            if len(run.t):
                k = int(np.nanargmax(np.abs(run.torque[:, i])))
                if abs(run.torque[k, i]) > peak[0]:
                    peak = (abs(float(run.torque[k, i])), float(run.t[k]),
                            float(run.torque[k, i]), labels[index])
        limit = limits[i] if i < limits.size else np.inf
        has_limit = bool(np.isfinite(limit) and limit > 0)
        if has_limit:
            axis.axhline(
                limit, **LIMIT_STYLE, label="effort limit ±", gid=f"torque-limit-{i + 1}-upper"
            )
            axis.axhline(-limit, **LIMIT_STYLE, gid=f"torque-limit-{i + 1}-lower")
        title = f"{name}\n" + (f"limit {limit:.4g} {unit}" if has_limit else "no effort limit")
        if peak[0] >= 0:
            ratio = peak[0] / limit if has_limit else None
            axis.plot(
                [peak[1]], [peak[2]], "v" if peak[2] >= 0 else "^", color="k", ms=6,
                label="peak |τ|", gid=f"torque-peak-{i + 1}",
            )
            text = f"{100 * ratio:.0f}%" if ratio is not None else f"{peak[0]:.3g} {unit}"
            axis.annotate(
                text, xy=(peak[1], peak[2]), xytext=(6, -10 if peak[2] >= 0 else 4),
                textcoords="offset points", fontsize=7,
                color="tab:red" if ratio is not None and ratio > 1 else "k",
            )
            title += f", peak {text}" + (f" at {peak[1]:.3g} s" if ratio is not None else "")
            if ratio is not None and ratio > worst[0]:
                worst = (ratio, f"{name}, {_short(peak[3])}")
        axis.set_title(title, fontsize=8)
        axis.set_ylabel(f"τ ({unit})")
    rect = _runs_legend(figure, axes[0], None, "torque-legend")
    figure.suptitle(
        "Commanded joint torques against the effort limits"
        + (f" — peak {100 * worst[0]:.0f}% ({worst[1]})" if worst[0] > 0 else "")
    )
    return _svg(figure, rect=rect)


def torque_peaks(runs: list, effort_limits: np.ndarray, joint_names: list[str]) -> str | None:
    """Peak ``|τ_i| / limit_i`` (%) per joint over every run, with the 100% line."""
    limits = np.asarray(effort_limits, dtype=float)
    usable = np.isfinite(limits) & (limits > 0)
    if not runs or not np.any(usable):
        return None
    peaks = np.zeros(len(joint_names))
    for run in runs:
        if len(run.t):
            peaks = np.maximum(peaks, np.nanmax(np.abs(run.torque), axis=0)[: len(peaks)])
    ratio = np.where(usable, 100 * peaks / np.where(usable, limits, 1.0), np.nan)
    figure, axis = plt.subplots(figsize=(7, 3.0))
    colors = ["tab:red" if r > 100 else "tab:blue" for r in np.nan_to_num(ratio)]
    bars = axis.bar(joint_names, np.nan_to_num(ratio), color=colors, label="peak |τ_i| / limit_i")
    for index, (bar, value) in enumerate(zip(bars, ratio, strict=True)):
        bar.set_gid(f"torque-peaks-bar-{index + 1}")
        axis.annotate(
            "no limit" if np.isnan(value) else f"{value:.0f}%",
            xy=(bar.get_x() + bar.get_width() / 2, bar.get_height()), xytext=(0, 2),
            textcoords="offset points", ha="center", fontsize=7,
        )
    axis.axhline(100, **LIMIT_STYLE, label="effort limit (100%)", gid="torque-peaks-limit")
    axis.set_ylabel("peak |τ| / effort limit (%)")
    if len(joint_names) > 6 or max(len(n) for n in joint_names) > 8:
        axis.tick_params(axis="x", labelrotation=30)
        for tick in axis.get_xticklabels():
            tick.set_horizontalalignment("right")
    axis.set_ylim(0, max(110, np.nanmax(ratio) * 1.15))
    axis.set_title("Peak commanded torque per joint, over every run")
    _legend(axis, "torque-peaks-legend", outside=True)
    return _svg(figure)


def joint_positions(
    runs: list,
    lower: np.ndarray,
    upper: np.ndarray,
    joint_names: list[str],
    *,
    labels: list[str] | None = None,
    revolute=None,
    path_t=None,
    path_q=None,
) -> str:
    """Each joint's motion between its position limits, the closest approach marked."""
    labels = run_labels(runs, labels)
    lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    figure, axes = _grid(len(joint_names))
    motions = [(labels[k], run.t, run.q, RUN_COLORS[k % 10], "-") for k, run in enumerate(runs)]
    if path_t is not None and path_q is not None:
        motions.append(("desired path (IK)", np.asarray(path_t), np.asarray(path_q), "k", "--"))
    closest = (np.inf, "")
    for i, (axis, name) in enumerate(zip(axes, joint_names, strict=False)):
        unit = _joint_unit(revolute, i, "rad", "m")
        margin = (np.inf, 0.0, 0.0, "")
        for label, t, q, color, style in motions:
            t_kept, q_kept = _peaks_kept(t, q[:, i])
            axis.plot(t_kept, q_kept, color=color, ls=style, lw=0.9, label=label)
            distance = np.minimum(q[:, i] - lower[i], upper[i] - q[:, i])
            distance = np.where(np.isfinite(distance), distance, np.inf)
            if distance.size and np.min(distance) < margin[0]:
                k = int(np.argmin(distance))
                margin = (float(distance[k]), float(t[k]), float(q[k, i]), label)
        for bound, side in ((lower[i], "lower"), (upper[i], "upper")):
            if np.isfinite(bound):
                axis.axhline(
                    bound, **LIMIT_STYLE, label="joint limit" if side == "lower" else None,
                    gid=f"joints-limit-{i + 1}-{side}",
                )
        title = name + "\n"
        if np.isfinite(margin[0]):
            axis.plot(
                [margin[1]], [margin[2]], "o", mfc="none", color="k", ms=7,
                label="closest approach", gid=f"joints-margin-{i + 1}",
            )
            word = "margin" if margin[0] >= 0 else "beyond by"
            title += f"{word} {abs(margin[0]):.3g} {unit}"
            if margin[0] < closest[0]:
                closest = (margin[0], f"{name}, {_short(margin[3])}, t = {margin[1]:.3g} s")
        else:
            title += "no position limits"
        axis.set_title(title, fontsize=8, color="tab:red" if margin[0] < 0 else "k")
        axis.set_ylabel(f"q ({unit})")
    rect = _runs_legend(figure, axes[0], None, "joints-legend")
    figure.suptitle(
        "Joint positions against their limits"
        + (f" — closest: {closest[0]:.3g} ({closest[1]})" if np.isfinite(closest[0]) else "")
    )
    return _svg(figure, rect=rect)


# ---------------------------------------------------------------------------- the region


def _rmrc_boundary(region: RmrcRegion, theta: np.ndarray, along: str) -> np.ndarray:
    """``V = 4α`` with ``p~ = 0`` (``along="velocity"``: ``|v~|``) or ``v~ = 0`` (``|p~|``).

    ``V = α (|p~|²/2 + 2 - 2 cos(θ/2)) + |v~|²/2``."""
    orientation = 2 - 2 * np.cos(theta / 2)
    if along == "velocity":
        return np.sqrt(np.maximum(2 * (region.level - region.alpha * orientation), 0.0))
    return np.sqrt(np.maximum(2 * (region.level / region.alpha - orientation), 0.0))


def _rac_boundary(region: RacRegion, theta: np.ndarray, best: bool = False) -> np.ndarray:
    """``|w~|`` where ``V_o = level`` at orientation angle θ, for the worst or the best directions.

    ``V_o = 2 - 2cos(θ/2) + w~^T Kpo⁻¹ w~ / 2 + β eps~^T w~`` with ``|eps~| = |sin(θ/2)|``
    depends on the directions of the axis and of ``w~``, not only on ``θ`` and ``|w~|``.

    * ``best=False``: ``w~`` along ``eps~`` and along Kpo's softest axis (``λ = λmax(Kpo⁻¹)``,
      cross term ``+β |sin(θ/2)| |w~|``): the largest ``V_o`` of all states with this ``θ`` and
      ``|w~|``. It is the boundary of the certified set on that slice, and below it every state
      with these magnitudes is certified.
    * ``best=True``: ``w~`` against ``eps~`` and along Kpo's stiffest axis (``λ = λmin(Kpo⁻¹)``,
      cross term ``-β |sin(θ/2)| |w~|``): the smallest ``V_o``. Below it some state with these
      magnitudes is certified, above it none: the boundary of the certified set's projection
      (its shadow) onto ``(θ, |w~|)``.

    Each solves ``2 - 2cos(θ/2) + λ r²/2 ± β |sin(θ/2)| r = level`` for its root ``r >= 0``."""
    eigenvalues = np.linalg.eigvalsh(region.Kpo)
    lam = 1.0 / float(eigenvalues[-1] if best else eigenvalues[0])
    s = np.abs(np.sin(theta / 2)) * (-1.0 if best else 1.0)
    c = 2 - 2 * np.cos(theta / 2)
    disc = (region.beta * s) ** 2 + 2 * lam * np.maximum(region.level - c, 0)
    return (-region.beta * s + np.sqrt(disc)) / lam


def error_reach(chain, samples: int = 4000, seed: int = 0) -> dict[str, float]:
    """How large the errors of the reduced model can be on this arm: ``|v~| <= 2 ||q_dot_max||``
    (the desired and the actual joint velocity each within the limits; inf without limits)
    and ``|p~| <= 2 max |p(q)|`` over ``samples`` joint configurations in the joint box
    (revolute joints without limits: ±π), a sampled estimate of the workspace's radius."""
    limits = np.asarray(chain.velocity_limits, dtype=float)
    velocity = 2.0 * float(np.linalg.norm(limits)) if np.all(np.isfinite(limits)) else np.inf
    lower = np.where(np.isfinite(chain.lower_limits), chain.lower_limits, -np.pi)
    upper = np.where(np.isfinite(chain.upper_limits), chain.upper_limits, np.pi)
    q = np.random.default_rng(seed).uniform(lower, upper, size=(samples, chain.dof))
    position = 2.0 * float(np.max(np.linalg.norm(chain.forward_kinematics(q)[0], axis=1)))
    return {"velocity": velocity, "position_m": position}


def roa_slices(
    region, empirical, envelope, controller: str, certified_scale=None, full_arm=None,
    reach=None,
) -> str:
    """The region of attraction figure of :func:`roa_figure`, as SVG."""
    figure, rect = roa_figure(
        region, empirical, envelope, controller, certified_scale, full_arm, reach
    )
    return _svg(figure, rect=rect)


# The scatter of each group of samples carries the matplotlib gid ``roa-samples-<group>-<along>``
# in :func:`roa_figure` (rasterized, it has no id in the SVG).
ROA_SAMPLE_GROUPS = ("certified", "not-certified", "not-converged")


def roa_figure(
    region, empirical, envelope, controller: str, certified_scale=None, full_arm=None,
    reach=None,
):
    """Certified boundary ``V = V(E2)`` against the sampled initial states, and the converged
    fraction by envelope scale out to (and past) the certified scale; returns the figure and
    the ``tight_layout`` rectangle that leaves room for the legend.

    The axes are the reduced model's error coordinates in a user's units (θ in degrees,
    ``|p~|`` in mm, velocities in rad/s); ``reach`` (:func:`error_reach`) limits the vertical
    axes to errors the arm can have.

    **RMRC**: ``V = α (|p~|²/2 + 2 - 2cos(θ/2)) + |v~|²/2`` depends on the magnitudes only, so
    each sample is drawn *on the slice* at its own θ and its own ``V``: at ``|v~|_eq =
    sqrt(|v~|² + α |p~|²)`` on the ``p~ = 0`` slice, at ``|p~|_eq = sqrt(|p~|² + |v~|²/α)`` on
    the ``v~ = 0`` one. The slice state drawn has the sample's ``V``, so a point is inside the
    drawn boundary exactly when its sample is certified. The envelope boxes use the same
    coordinate for their worst corner.

    **RAC**: ``V_o`` depends on the directions of the rotation axis and of ``w~`` as well
    (:func:`_rac_boundary`), which the samples' record (θ and ``|w~|``) does not keep, so a
    sample cannot be put on a slice with its own ``V_o``. Each is drawn at its **projection**
    ``(θ, |w~(0)|)``, with the two curves that bound what a projection can say: solid, ``V_o =
    4`` for the worst directions (a slice; below it every state is certified) and dashed, the
    boundary of the certified set's projection (its shadow; above it no state is certified).
    A certified sample is drawn below the dashed curve, an uncertified one above the solid
    curve; between them certification depends on the directions.

    On a log axis, samples below its floor (a tenth of a per cent of the axis' top or less)
    are drawn on the floor; a sample the floor would lift past its group's curve is left out
    and counted in the legend.

    ``full_arm``: the starts of the full-arm falsification runs, if the gate gives them: a dict
    of equal-length sequences ``theta_rad``, ``position_m`` (``|p~(0)|``), ``velocity``
    (``|v~(0)|`` or ``|w~(0)|``), ``family`` and ``outcome`` (``"ok"``, ``"counterexample"``,
    ``"not re-run"``: a candidate left once another was confirmed, or ``"not judged"``); drawn
    at the same coordinates as the samples."""
    is_rmrc = isinstance(region, RmrcRegion)
    panels = 3 if is_rmrc else 2
    figure, axes = plt.subplots(1, panels, figsize=(11 if is_rmrc else 9, 5.6))
    theta = np.linspace(0.0, 2 * np.pi, 721)
    velocity_name = "|v~(0)| (rad/s)" if controller == "rmrc" else "|w~(0)| (rad/s)"
    velocity_factor = region.kJo if isinstance(region, RacRegion) else 1.0
    shown = _sample_indices(empirical.samples) if empirical is not None else np.arange(0)
    scale_max = None
    if empirical is not None:
        scale_max = (
            float(empirical.bins[-1]["scale_high"]) if empirical.bins
            else float(np.max(empirical.scale, initial=0.0))
        )
    counterexample_ids = (
        np.array([c.get("sample", -1) for c in empirical.counterexamples], dtype=int)
        if empirical is not None and empirical.counterexamples else np.arange(0)
    )
    if is_rmrc:
        velocity_name = "|v~(0)|_eq = sqrt(|v~|² + α|p~|²) (rad/s)"
    slices = [("velocity", velocity_name)] + (
        [("position", "|p~(0)|_eq = sqrt(|p~|² + |v~|²/α) (mm)")] if is_rmrc else []
    )
    arm_reach = reach or {}

    def to_slice(along: str, position_m, velocity):
        """A state's coordinate on the slice ``along`` (rad/s, or mm for the position)."""
        position_m = np.asarray(position_m, dtype=float)
        velocity = np.asarray(velocity, dtype=float)
        if not is_rmrc:
            return velocity
        if along == "velocity":
            return np.sqrt(velocity**2 + region.alpha * position_m**2)
        return 1000.0 * np.sqrt(position_m**2 + velocity**2 / region.alpha)

    def curve(along: str, angle: np.ndarray, best: bool = False) -> np.ndarray:
        """The certified boundary (RAC, ``best``: of the projection) in the plotted units."""
        if not is_rmrc:
            return _rac_boundary(region, angle, best=best)
        radius = _rmrc_boundary(region, angle, along)
        return 1000.0 * radius if along == "position" else radius

    for axis, (along, ylabel) in zip(axes, slices, strict=False):
        boundary = curve(along, theta)
        if is_rmrc:
            other = "p~ = 0" if along == "velocity" else "v~ = 0"
            name = f"certified boundary V = V(E2) on the {other} slice"
        else:  # the RAC's position loop is global and decoupled: the orientation part alone
            name = ("V_o = 4 for the worst directions (w~ along eps~ and Kpo's softest axis, "
                    "a slice): below it every state is certified")
        axis.plot(np.degrees(theta), boundary, "k-", lw=1.6, label=name,
                  gid=f"roa-boundary-{along}")
        top = float(np.max(boundary))
        if not is_rmrc:
            shadow = curve(along, theta, best=True)
            axis.plot(np.degrees(theta), shadow, "k--", lw=1.3,
                      label="boundary of the certified set's projection onto (θ, |w~|) (best "
                            "directions): above it no state is certified",
                      gid=f"roa-shadow-{along}")
            top = max(top, float(np.max(shadow)))
        values = None
        if empirical is not None and empirical.velocity is not None and (
            empirical.position is not None or not is_rmrc
        ):
            values = to_slice(
                along,
                empirical.position if empirical.position is not None else 0.0,
                empirical.velocity,
            )
        # Samples far inside the boundary would be a flat smear on a linear axis: use a log one.
        reach = float(np.max(values, initial=0.0)) if values is not None else 0.0
        positive = values[values > 0] if values is not None else np.arange(0)
        log_axis = bool(positive.size) and 0 < reach < 0.15 * top
        floor = max(float(np.min(positive)), top * 1e-4) / 2 if log_axis else 0.0
        if values is not None and shown.size:
            where = "" if is_rmrc else " at its (θ, |w~|)"
            level = "V(E2)" if is_rmrc else "4"
            v_name = "V" if is_rmrc else "V_o"
            groups = (
                (empirical.converged & empirical.certified, "tab:green", "certified",
                 f"converged, certified ({v_name} < {level})"),
                (empirical.converged & ~empirical.certified, "tab:blue", "not-certified",
                 f"converged, not certified ({v_name} ≥ {level})"),
                (~empirical.converged, "tab:red", "not-converged",
                 "not converged in the horizon (certified or not)"),
            )
            for mask, color, group, name in groups:
                chosen = shown[mask[shown]]
                drawn = np.maximum(values[chosen], floor)
                # The floor must not lift a certified sample past the curve that bounds it
                # (the boundary; the projection's for the RAC) — leave those out, and say so.
                if group == "certified" and log_axis:
                    keep = drawn < curve(along, empirical.theta[chosen], best=not is_rmrc)
                    lifted = int(np.count_nonzero(~keep))
                    chosen, drawn = chosen[keep], drawn[keep]
                else:
                    lifted = 0
                if chosen.size:
                    axis.scatter(
                        np.degrees(empirical.theta[chosen]), drawn,
                        s=3 if color != "tab:red" else 8, c=color, alpha=0.5, rasterized=True,
                        label=f"sampled{where}: {name} ({chosen.size}"
                              + (f"; {lifted} below the axis left out" if lifted else "")
                              + ")",
                        gid=f"roa-samples-{group}-{along}",
                    )
            if counterexample_ids.size:
                axis.scatter(
                    np.degrees(empirical.theta[counterexample_ids]),
                    np.maximum(values[counterexample_ids], floor),
                    s=40, marker="X", c="k", label=f"confirmed counterexample{where}",
                    gid=f"roa-counterexamples-{along}",
                )
            reach_theta = float(np.degrees(np.max(empirical.theta, initial=0.0)))
            reach_value = float(np.max(values, initial=0.0))
            axis.add_patch(
                plt.Rectangle(
                    (0, floor), reach_theta, reach_value - floor, fill=False, ec="0.45", ls=":",
                    lw=1.2,
                    label=f"extent of the samples ({scale_max:.3g}× envelope)",
                    gid=f"roa-sampled-extent-{along}",
                )
            )
            if reach_value < top * 0.98 or reach_theta < 359:
                stops = []
                if reach_value < top * 0.98:
                    stops.append(f"{ylabel.split(' (')[0]} ≤ {reach_value:.3g}")
                if reach_theta < 359:
                    stops.append(f"θ ≤ {reach_theta:.0f}°")
                axis.annotate(
                    "samples stop at " + ", ".join(stops)
                    + f"\n(the certified set reaches {top:.3g})",
                    xy=(reach_theta, reach_value), xytext=(0.97, 0.62),
                    textcoords="axes fraction", ha="right", fontsize=7, color="0.25",
                    arrowprops=dict(arrowstyle="->", color="0.45"), gid=f"roa-samples-stop-{along}",
                )
        _full_arm_starts(axis, full_arm, along, floor, to_slice)
        if envelope is not None:
            extent = float(to_slice(along, envelope.position_m, envelope.velocity)) if is_rmrc \
                else envelope.velocity * velocity_factor
            axis.add_patch(
                plt.Rectangle(
                    (0, floor), math.degrees(envelope.orientation_rad), extent - floor,
                    fill=False,
                    ec="tab:blue", lw=1.6, label="requested envelope",
                    gid=f"roa-envelope-{along}",
                )
            )
            if certified_scale is not None and np.isfinite(certified_scale):
                axis.add_patch(
                    plt.Rectangle(
                        (0, floor),
                        min(360.0, math.degrees(envelope.orientation_rad) * certified_scale),
                        extent * certified_scale - floor, fill=False, ec="tab:purple", lw=1.2,
                        ls="--",
                        label=f"largest certified envelope ({certified_scale:.3g}×)",
                        gid=f"roa-largest-{along}",
                    )
                )
        axis.set_xlabel("orientation error angle θ (deg)")
        axis.set_ylabel(ylabel)
        axis.set_xlim(0, 360)
        cap = _slice_cap(along, arm_reach, is_rmrc, region, velocity_factor)
        ceiling = min(top * 2 if log_axis else top * 1.08 if top > 0 else 1.0, cap)
        if log_axis:
            axis.set_yscale("log")
            axis.set_ylim(floor, max(ceiling, floor * 10))
        else:
            axis.set_ylim(0, ceiling)
        clipped = cap < (top * 2 if log_axis else top * 1.08)
        if clipped:
            axis.axhline(cap, color="0.3", lw=0.8, ls="-", gid=f"roa-reach-{along}",
                         label="largest error the arm can have")
            axis.annotate(f"axis ends at the arm's largest error {cap:.3g}\n(the certified "
                          f"set reaches {top:.3g})", xy=(0.02, 0.985),
                          xycoords="axes fraction", va="top", fontsize=6.5, color="0.3")
        axis.set_title(
            "reduced model: "
            + (f"{other} slice,\neach sample at its own θ and V" if is_rmrc
               else "orientation part V_o (the position loop is global);\nsamples projected "
                    "onto (θ, |w~|)")
            + (", log axis" if log_axis else ""), fontsize=8
        )
    # Last panel: the fraction by envelope scale, against the certified scale.
    axis = axes[-1]
    if empirical is not None and empirical.bins:
        middle = [0.5 * (b["scale_low"] + b["scale_high"]) for b in empirical.bins]
        axis.plot(middle, [b["converged_fraction"] for b in empirical.bins], "o-",
                  color="tab:green", label="converged fraction (sampled)")
        axis.plot(middle, [b["certified_fraction"] for b in empirical.bins], "s--",
                  color="k", label="certified fraction")
    axis.axvline(1.0, color="tab:blue", lw=1.2, label="requested envelope (1×)")
    if certified_scale is not None and np.isfinite(certified_scale):
        axis.axvline(certified_scale, color="tab:purple", ls="--",
                     label=f"largest certified envelope {certified_scale:.3g}×",
                     gid="roa-certified-scale")
    if scale_max is not None:
        axis.axvline(scale_max, color="0.45", ls=":", label=f"samples stop at {scale_max:.3g}×",
                     gid="roa-samples-stop-scale")
        if certified_scale is not None and scale_max < certified_scale:
            axis.annotate(
                f"samples stop short of the\ncertified scale ({scale_max:.3g}× < "
                f"{certified_scale:.3g}×)", xy=(0.03, 0.3), xycoords="axes fraction",
                fontsize=7, color="tab:red",
            )
    right = max(v for v in (scale_max or 1.0, certified_scale or 1.0, 1.0) if np.isfinite(v))
    axis.set_xlim(0, right * 1.08)
    axis.set_xlabel("scale of the requested envelope (-)")
    axis.set_ylabel("fraction of samples (-)")
    axis.set_ylim(-0.05, 1.05)
    axis.set_title("by error magnitude (max of the three scales)", fontsize=8)
    # One legend under the panels: the slices share their entries (a boundary per slice).
    handles, names = [], []
    for panel in axes:
        for handle, name in zip(*panel.get_legend_handles_labels(), strict=True):
            if name not in names:
                handles.append(handle)
                names.append(name)
    columns = 3 if is_rmrc else 2
    rows = math.ceil(len(names) / columns)
    legend = figure.legend(handles, names, loc="lower center", ncol=columns, fontsize=7)
    legend.set_gid("roa-legend")
    height_px = figure.get_figheight() * figure.dpi
    figure.suptitle("Region of attraction around E1: certified against sampled")
    return figure, (0, (rows * 13 + 14) / height_px, 1, 0.97)


def _slice_cap(along: str, reach: dict, is_rmrc: bool, region, velocity_factor: float) -> float:
    """The largest slice coordinate the arm's errors can have (inf if unknown): the
    largest ``|v~|`` and ``|p~|`` of :func:`error_reach` combined as the slice combines them."""
    velocity = float(reach.get("velocity", np.inf))
    position = float(reach.get("position_m", np.inf))
    if not is_rmrc:
        return velocity * velocity_factor if along == "velocity" else np.inf
    if along == "velocity":
        return math.sqrt(velocity**2 + region.alpha * position**2)
    return 1000.0 * math.sqrt(position**2 + velocity**2 / region.alpha)


def _full_arm_starts(axis, full_arm, along: str, floor: float, to_slice=None) -> None:
    """The falsification runs' starts on a slice, by outcome (skipped if malformed)."""
    if not isinstance(full_arm, dict):
        return
    try:
        theta = np.asarray(full_arm["theta_rad"], dtype=float)
        position = np.asarray(full_arm["position_m"], dtype=float)
        velocity = np.asarray(full_arm["velocity"], dtype=float)
        if to_slice is not None:
            values = np.asarray(to_slice(along, position, velocity), dtype=float)
        else:
            values = velocity if along == "velocity" else position
        outcome = np.asarray(full_arm.get("outcome", ["ok"] * theta.size), dtype=str)
    except (KeyError, TypeError, ValueError):
        return
    if theta.shape != values.shape or outcome.shape != theta.shape or not theta.size:
        return
    styles = (
        ("ok", dict(marker="D", s=14, facecolors="none", edgecolors="tab:orange", lw=0.8),
         "full-arm run start: no counterexample"),
        ("not judged", dict(marker="D", s=10, facecolors="none", edgecolors="0.6", lw=0.6),
         "full-arm run start: not judged"),
        ("not re-run", dict(marker="x", s=24, c="0.35", lw=0.8),
         "full-arm run: violation at the coarse step, not re-run"),
        ("counterexample", dict(marker="X", s=50, c="k"), "full-arm run: counterexample"),
    )
    for name, style, label in styles:
        mask = outcome == name
        if np.any(mask):
            axis.scatter(np.degrees(theta[mask]), np.maximum(values[mask], floor), **style,
                         label=f"{label} ({int(mask.sum())})", zorder=4,
                         gid=f"roa-full-arm-{name.replace(' ', '-')}-{along}")


# ------------------------------------------------------------------ Lyapunov, E2, sigma


def lyapunov_margin(certificate: dict, gains, controller: str) -> str:
    """``λ_min(Q)`` against α (RMRC) or β (RAC), with the chosen value marked."""
    figure, axis = plt.subplots(figsize=(6.5, 3.6))
    if controller == "rmrc":
        maximum = certificate["alpha_max"]
        lm = [float(np.linalg.eigvalsh(g)[0]) for g in (gains.Kp, gains.Ko, gains.Kv)]
        values = np.linspace(0.0, 1.3 * maximum, 300)
        curve = [
            np.linalg.eigvalsh(
                rmrc_q_matrix(a, *lm, certificate["kJp_used"], certificate["kJo_used"])
            )[0]
            for a in values
        ]
        chosen, name = certificate.get("alpha"), "α"
        limit_label = "(59) bound"
    else:
        maximum = certificate["beta_max"]
        values = np.linspace(0.0, 1.3 * maximum, 300)
        curve = [
            np.linalg.eigvalsh(rac_q_matrix(b, gains, certificate["w_d_max"]))[0] for b in values
        ]
        chosen, name = certificate.get("beta"), "β"
        limit_label = "(64) bound"
    axis.plot(values, curve, label=f"λ_min(Q) as a function of {name}", gid="lyapunov-curve")
    axis.axhline(0.0, color="k", lw=0.8, label="λ_min(Q) = 0", gid="lyapunov-zero")
    axis.axvline(maximum, **LIMIT_STYLE, label=f"{limit_label} = {maximum:.4g}",
                 gid="lyapunov-bound")
    if chosen is not None:
        axis.plot(
            [chosen], [np.interp(chosen, values, curve)], "o", color="tab:green",
            label=f"chosen {name} = {chosen:.4g}", gid="lyapunov-chosen",
        )
    axis.set_xlabel(f"{name} (-)")
    axis.set_ylabel("λ_min(Q) (-)")
    axis.set_title("Positive definiteness of the Lyapunov matrix")
    _legend(axis, "lyapunov-legend")
    return _svg(figure)


def unwinding(run, chain) -> str:
    """The E2 run: ``eta~`` and the rotation travelled by the end-effector."""
    figure, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    t_eta, eta = _thin(run.t, run.eta_err)
    axes[0].plot(t_eta, eta, label="eta~(t)")
    axes[0].axhline(-1, color="tab:red", ls=":", label="E2 (eta~ = -1)", gid="unwinding-e2")
    axes[0].axhline(1, color="tab:green", ls=":", label="E1 (eta~ = +1)", gid="unwinding-e1")
    axes[0].set_xlabel("time (s)")
    axes[0].set_ylabel("eta~ (-)")
    _legend(axes[0], "unwinding-legend-eta")
    w = np.einsum("nij,nj->ni", chain.jacobian(run.q)[:, 3:], run.q_dot)
    speed = np.linalg.norm(w, axis=1)
    travelled = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(run.t))])
    t_thin, travelled_thin = _thin(run.t, travelled)
    axes[1].plot(t_thin, np.degrees(travelled_thin), label="∫|w| dt")
    axes[1].axhline(360, color="k", ls=":", label="one full turn", gid="unwinding-turn")
    axes[1].set_xlabel("time (s)")
    axes[1].set_ylabel("rotation travelled (deg)")
    _legend(axes[1], "unwinding-legend-turn")
    figure.suptitle("Started 10° from E2 with the continuous lift: E2 repels (unwinding)")
    return _svg(figure)


def singularity(path_t, path_sigma, runs, required: float, labels=None) -> str:
    labels = run_labels(runs, labels)
    figure, axis = plt.subplots(figsize=(8, 3.6))
    if path_t is not None:
        axis.plot(path_t, path_sigma, "k-", lw=2, label="desired path (IK)")
    for index, run in enumerate(runs):
        t, sigma = _thin(run.t, run.sigma_min)
        axis.plot(t, sigma, lw=0.8, color=RUN_COLORS[index % 10], label=labels[index])
    if required > 0:
        axis.axhline(required, **LIMIT_STYLE, label=f"required {required:g}",
                     gid="singularity-required")
    axis.set_xlabel("time (s)")
    axis.set_ylabel("sigma_min(J) (-)")
    axis.set_title("Singularity margin along the motion")
    _legend(axis, "singularity-legend", outside=True)
    return _svg(figure)


# --------------------------------------------------------------------------------- poles


def pole_damping(z: np.ndarray, period: float) -> list[dict]:
    """Each sampled pole's s-plane equivalent ``s = ln z / T``, natural frequency
    ``ωn = |s|`` (rad/s) and damping ``ζ = -Re s / ωn`` (python-control's ``damp``), largest
    ``|z|`` first; identical poles (within 1e-9) are one row with their multiplicity."""
    rows: list[dict] = []
    for pole in sorted(_real_where_round_off(z), key=lambda p: (-abs(p), -p.imag)):
        pole = complex(pole)
        for row in rows:
            if abs(row["z"] - pole) < 1e-9:
                row["count"] += 1
                break
        else:
            with np.errstate(divide="ignore"):
                s = complex(np.log(pole)) / period if pole != 0 else complex(-np.inf, 0.0)
            wn = abs(s)
            zeta = -s.real / wn if np.isfinite(wn) and wn > 0 else (1.0 if wn > 0 else np.nan)
            rows.append(
                dict(
                    z=pole, count=1, magnitude=abs(pole), s=s, wn=wn, fn_hz=wn / (2 * np.pi),
                    zeta=zeta, time_constant_s=-1.0 / s.real if s.real != 0 else np.inf,
                )
            )
    return rows


def _real_where_round_off(z) -> np.ndarray:
    """``z`` with imaginary parts at round-off level (``< 1e-10 max(1, |z|)``) set to zero:
    a real pole of a real matrix comes out of ``eig`` with ``±1e-15j``."""
    z = np.asarray(z, dtype=complex).ravel()
    tiny = np.abs(z.imag) < 1e-10 * np.maximum(1.0, np.abs(z))
    return np.where(tiny, z.real + 0j, z)


def _zoom_box(z: np.ndarray) -> tuple[float, float, float]:
    """Centre and half-width of a square holding every pole and the point of the unit circle
    nearest the outermost pole (so the margin to the circle is visible)."""
    outer = z[np.argmax(np.abs(z))]
    nearest = outer / abs(outer) if abs(outer) > 0 else 1.0 + 0j
    xs = np.r_[z.real, nearest.real]
    ys = np.r_[z.imag, nearest.imag]
    half = 0.5 * max(np.ptp(xs), np.ptp(ys)) * 1.3
    half = max(half, 2e-4)
    return 0.5 * (xs.min() + xs.max()), 0.5 * (ys.min() + ys.max()), half


def _circle_arc(cx: float, cy: float, half: float) -> np.ndarray:
    """Points of the unit circle covering the square ``[cx ± half] × [cy ± half]``."""
    corners = np.array([complex(cx + a * half, cy + b * half) for a in (-1, 1) for b in (-1, 1)])
    if np.all(np.abs(corners) > 0) and not (abs(cx) < half and abs(cy) < half):
        centre = math.atan2(cy, cx)
        angles = np.angle(corners * np.exp(-1j * centre))
        phi = centre + np.linspace(angles.min(), angles.max(), 4000)
    else:
        phi = np.linspace(0, 2 * np.pi, 4000)
    return np.exp(1j * phi)


def poles(z: np.ndarray, rate_hz: float) -> str:
    """Sampled-data poles: a z-plane map zoomed where they are (the full unit circle as an
    inset) and their s-plane equivalents ``s = ln z / T``."""
    z = _real_where_round_off(z)
    period = 1.0 / rate_hz
    figure, (ax_z, ax_s) = plt.subplots(1, 2, figsize=(10, 4.4))
    cx, cy, half = _zoom_box(z)
    zoomed = half < 0.45
    arc = _circle_arc(cx, cy, half) if zoomed else np.exp(1j * np.linspace(0, 2 * np.pi, 400))
    ax_z.plot(arc.real, arc.imag, "k-", lw=1.0, label="unit circle |z| = 1",
              gid="poles-unit-circle")
    radius = float(np.max(np.abs(z)))
    ax_z.plot(
        z.real, z.imag, "x", color="tab:red" if radius >= 1 else "tab:blue", ms=8, mew=1.5,
        label=f"closed-loop poles at {rate_hz:g} Hz (max |z| = {radius:.6f})", gid="poles-zoom",
    )
    if zoomed:
        ax_z.set_xlim(cx - half, cx + half)
        ax_z.set_ylim(cy - half, cy + half)
        inset = ax_z.inset_axes([0.03, 0.03, 0.34, 0.34])
        inset.set_gid("poles-inset")
        full = np.exp(1j * np.linspace(0, 2 * np.pi, 400))
        inset.plot(full.real, full.imag, "k-", lw=0.7)
        inset.plot(z.real, z.imag, "x", color="tab:blue", ms=4)
        inset.add_patch(plt.Rectangle((cx - half, cy - half), 2 * half, 2 * half, fill=False,
                                      ec="tab:red", lw=1.0))
        inset.set_xlim(-1.15, 1.15)
        inset.set_ylim(-1.15, 1.15)
        inset.set_aspect("equal")
        inset.set_xticks([])
        inset.set_yticks([])
        inset.set_title("full unit circle", fontsize=6, pad=2)
        inset.grid(False)
        title = f"z-plane, zoomed (box half-width {half:.2g})"
    else:
        reach = max(1.1, float(np.max(np.abs(z))) * 1.1)
        ax_z.set_xlim(-reach, reach)
        ax_z.set_ylim(-reach, reach)
        title = "z-plane (poles spread: full view)"
    ax_z.set_aspect("equal", adjustable="box")
    ax_z.set_xlabel("Re z (-)")
    ax_z.set_ylabel("Im z (-)")
    ax_z.set_title(title + f"; margin 1 - max|z| = {1 - radius:.3g}", fontsize=8)
    _legend(ax_z, "poles-legend-z", loc="upper left", fontsize=7)
    with np.errstate(divide="ignore"):
        s = np.log(z[z != 0]) / period
    s = s[np.isfinite(s)]
    if s.size and np.max(np.abs(s.imag)) < 1e-9 * max(1.0, np.max(np.abs(s.real))):
        spread = max(1.0, float(np.max(np.abs(s.real))))
        ax_s.set_ylim(-0.3 * spread, 0.3 * spread)  # all real: no round-off scale on Im s
    ax_s.plot(s.real, s.imag, "x", color="tab:blue", ms=8, mew=1.5,
              label="s = ln z / T", gid="poles-splane")
    ax_s.axvline(0.0, **LIMIT_STYLE, label="stability boundary Re s = 0", gid="poles-s-boundary")
    nyquist = np.pi / period
    if s.size and np.max(np.abs(s.imag)) > 0.3 * nyquist:
        for sign in (1, -1):
            ax_s.axhline(sign * nyquist, color="0.4", ls=":",
                         label="Nyquist ±π/T" if sign > 0 else None)
    ax_s.set_xlabel("Re s (1/s)")
    ax_s.set_ylabel("Im s (rad/s)")
    ax_s.set_title(f"s-plane equivalent (T = {period:.3g} s; Nyquist π/T = {nyquist:.4g} rad/s)",
                   fontsize=8)
    _legend(ax_s, "poles-legend-s", loc="best", fontsize=7)
    figure.suptitle("Sampled-data closed-loop poles (zero-order hold)")
    return _svg(figure)


# ------------------------------------------------------------------- joint velocities


def joint_velocities(
    runs: list,
    velocity_limits: np.ndarray,
    joint_names: list[str],
    *,
    labels: list[str] | None = None,
    revolute=None,
    path_t=None,
    path_q_dot=None,
) -> str:
    """Each joint's velocity ``q_dot_i(t)`` in the runs and along the desired path (dashed)
    against its ``±`` velocity limit; the peak ``|q_dot_i|`` is marked and given as a share of
    the limit in the panel's title."""
    labels = run_labels(runs, labels)
    limits = np.asarray(velocity_limits, dtype=float)
    figure, axes = _grid(len(joint_names))
    motions = [(labels[k], run.t, run.q_dot, RUN_COLORS[k % 10], "-")
               for k, run in enumerate(runs)]
    if path_t is not None and path_q_dot is not None:
        motions.append(("desired path (IK)", np.asarray(path_t), np.asarray(path_q_dot), "k",
                        "--"))
    worst = (0.0, "")
    for i, (axis, name) in enumerate(zip(axes, joint_names, strict=False)):
        unit = _joint_unit(revolute, i, "rad/s", "m/s")
        peak = (-1.0, 0.0, 0.0, "")
        for label, t, q_dot, color, style in motions:
            t_kept, v_kept = _peaks_kept(t, q_dot[:, i])
            axis.plot(t_kept, v_kept, color=color, ls=style, lw=0.9, label=label)
            if len(t):
                k = int(np.nanargmax(np.abs(q_dot[:, i])))
                if abs(q_dot[k, i]) > peak[0]:
                    peak = (abs(float(q_dot[k, i])), float(t[k]), float(q_dot[k, i]), label)
        limit = limits[i] if i < limits.size else np.inf
        has_limit = bool(np.isfinite(limit) and limit > 0)
        if has_limit:
            axis.axhline(limit, **LIMIT_STYLE, label="velocity limit ±",
                         gid=f"velocities-limit-{i + 1}-upper")
            axis.axhline(-limit, **LIMIT_STYLE, gid=f"velocities-limit-{i + 1}-lower")
        title = f"{name}\n" + (f"limit {limit:.4g} {unit}" if has_limit else "no velocity limit")
        if peak[0] >= 0:
            ratio = peak[0] / limit if has_limit else None
            axis.plot([peak[1]], [peak[2]], "v" if peak[2] >= 0 else "^", color="k", ms=6,
                      label="peak |q_dot|", gid=f"velocities-peak-{i + 1}")
            text = f"{100 * ratio:.0f}%" if ratio is not None else f"{peak[0]:.3g} {unit}"
            title += f", peak {peak[0]:.3g} {unit}" + (f" ({text})" if ratio is not None else "")
            if ratio is not None and ratio > worst[0]:
                worst = (ratio, f"{name}, {_short(peak[3])}, t = {peak[1]:.3g} s")
            axis.set_title(title, fontsize=8,
                           color="tab:red" if ratio is not None and ratio > 1 else "k")
        else:
            axis.set_title(title, fontsize=8)
        axis.set_ylabel(f"q_dot ({unit})")
    rect = _runs_legend(figure, axes[0], None, "velocities-legend")
    figure.suptitle(
        "Joint velocities against their limits"
        + (f" — peak {100 * worst[0]:.0f}% of a limit ({worst[1]})" if worst[0] > 0 else "")
    )
    return _svg(figure, rect=rect)


# ------------------------------------------------------------------- V(t) and its decay


def run_lyapunov(run, controller: str, task: str, parameter: float, kpo=None) -> np.ndarray:
    """``V(t)`` of a run rebuilt from its logged errors, with the decay certificate's
    parameter: the RMRC's ``V = α [eps~^T eps~ + (eta~ - 1)^2 + 1/2 p~^T p~] + 1/2 v~^T v~``
    (Section 5.2; a partial task keeps its own rows), or the RAC's orientation part
    ``V_o`` with β (Section 5.3). The hybrid lift's sign multiplies ``eta~`` and ``eps~``."""
    from qverify.error_dynamics import rac_orientation_lyapunov, rmrc_lyapunov

    sign = np.asarray(getattr(run, "lift_sign", None) if getattr(run, "lift_sign", None)
                      is not None else np.ones(len(run.t)), dtype=float).reshape(-1)
    eta = sign * np.asarray(run.eta_err, dtype=float)
    eps = sign[:, None] * np.asarray(run.eps_err, dtype=float)
    if controller == "rmrc":
        p = np.asarray(run.p_err, dtype=float)
        if task == "position":
            eta, eps = np.ones_like(eta), np.zeros_like(eps)
        elif task == "orientation":
            p = np.zeros_like(p)
        return rmrc_lyapunov(parameter, p, eta, eps, np.asarray(run.v_err, dtype=float))
    return rac_orientation_lyapunov(parameter, eta, eps, np.asarray(run.w_err, dtype=float),
                                    np.linalg.inv(np.asarray(kpo, dtype=float)))


def lyapunov_decay(
    runs: list,
    controller: str,
    task: str,
    *,
    rate: float,
    parameter: float,
    initial_level: float,
    target_level: float | None,
    settle_time_s: float | None,
    required_settle_s: float | None = None,
    kpo=None,
    labels: list[str] | None = None,
) -> str:
    """``V(t)`` of every run (log axis) against its certified bound ``V(0) e^(-γt)`` (dashed,
    same colour), the envelope's worst ``V_0 e^(-γt)`` (black), the level below which the
    tolerance holds and the proved settle time."""
    labels = run_labels(runs, labels)
    figure, axis = plt.subplots(figsize=(10, 4.4))
    t_end = max((float(run.t[-1]) for run in runs if len(run.t)), default=1.0)
    lowest = np.inf
    worst_ratio = (0.0, "")
    # Where the bound has fallen far below the tolerance level the runs sit at round-off;
    # the ratio is taken while the bound is above 1% of that level.
    judged_floor = 0.01 * target_level if target_level else 0.0
    for index, run in enumerate(runs):
        value = run_lyapunov(run, controller, task, parameter, kpo)
        t = np.asarray(run.t, dtype=float)
        bound = value[0] * np.exp(-rate * (t - t[0]))
        judged = bound >= judged_floor  # above the integrator's noise: see the title
        ratio = float(np.max(value[judged] / bound[judged])) if np.any(judged) else 0.0
        if ratio > worst_ratio[0]:
            worst_ratio = (ratio, labels[index])
        color = RUN_COLORS[index % 10]
        t_kept, v_kept = _thin(t, np.maximum(value, 1e-14))
        axis.semilogy(t_kept, v_kept, color=color, lw=1.0, label=labels[index],
                      gid=f"decay-run-{index + 1}")
        t_kept, b_kept = _thin(t, np.maximum(bound, 1e-14))
        axis.semilogy(t_kept, b_kept, color=color, lw=0.9, ls="--",
                      gid=f"decay-bound-{index + 1}")
        lowest = min(lowest, float(np.min(np.maximum(value, 1e-14))))
    grid = np.linspace(0.0, t_end, 400)
    axis.semilogy(grid, initial_level * np.exp(-rate * grid), "k-", lw=1.6,
                  label=f"envelope's worst V_0 e^(-γt), γ = {rate:.4g} 1/s (proved)",
                  gid="decay-envelope-bound")
    axis.plot([], [], color="0.4", ls="--", label="each run's V(0) e^(-γt) (its bound)")
    if target_level is not None and target_level > 0:
        axis.axhline(target_level, color="tab:green", ls="-.", lw=1.2,
                     label=f"V = {target_level:.3g}: the tolerance holds below it",
                     gid="decay-target")
        lowest = min(lowest, target_level)
    if settle_time_s is not None and np.isfinite(settle_time_s):
        axis.axvline(settle_time_s, color="tab:purple", ls=":", lw=1.4,
                     label=f"proved settle time {settle_time_s:.3g} s", gid="decay-settle")
    if required_settle_s is not None:
        axis.axvline(required_settle_s, color="k", ls=":", lw=1.0,
                     label=f"settle_time_s = {required_settle_s:g} s (required)",
                     gid="decay-required")
    floor = max(lowest / 3, 1e-14, 1e-4 * target_level if target_level else 0.0)
    axis.set_ylim(floor, max(initial_level, 1e-12) * 3)
    axis.set_xlim(0.0, t_end)
    axis.set_xlabel("time (s)")
    name = "V" if controller == "rmrc" else "V_o"
    axis.set_ylabel(f"{name}(t) (-)")
    worst = (f"; max V(t) / (V(0) e^(-γt)) = {worst_ratio[0]:.4g} ({_short(worst_ratio[1])}) "
             "while the bound is above 1% of the tolerance level" if runs else "")
    axis.set_title(
        f"{name} of each Drake run (rebuilt from its errors) against the certified decay"
        + worst, fontsize=8)
    _legend(axis, "decay-legend", outside=True)
    figure.suptitle("Lyapunov function against its proved bound V(0) e^(-γt) "
                    "(proved for the reduced error dynamics; the runs are the full arm)")
    return _svg(figure)
