"""HTML report of a gain sweep or a tune: heat maps with each cell's value (two keys) or
curves (one key), the current (and tuned) gains marked, limit lines, and a sortable table of
every point with its per-check statuses. Self-contained: inline SVG, CSS and a few lines of
inline JavaScript (the table's sorting), nothing fetched."""

from __future__ import annotations

import html
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import BoundaryNorm, ListedColormap  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402
from matplotlib.ticker import NullLocator, PercentFormatter  # noqa: E402
from qverify.reports.html import _STYLE  # noqa: E402
from qverify.reports.plots import _svg  # noqa: E402

from qverify.sweep import COLUMNS, objective_terms  # noqa: E402

VERDICTS = ("pass", "inconclusive", "fail", "error")
VERDICT_COLORS = {
    "pass": "#1a7f37",
    "inconclusive": "#bf8700",
    "fail": "#cf222e",
    "error": "#6e7781",
}
VERDICT_CODE = {verdict: index for index, verdict in enumerate(VERDICTS)}
METRICS = (
    ("largest_envelope_scale", "largest certified envelope (× requested)"),
    ("certified_decay_rate", "V's certified decay rate γ over the envelope (1/s)"),
    ("decay_margin", "linearised loop's slowest decay rate at E1, −max Re λ (1/s)"),
    ("peak_torque_ratio", "peak |τ| / effort limit"),
    ("spectral_radius", "sampled-data spectral radius"),
    ("rate_margin", "control-rate margin 1 − f_min / f"),
    ("balanced", "balanced objective J"),
)
LIMITS = {"peak_torque_ratio": (1.0, "effort limit (100 %)")}
"""A column's limit line: the value and its legend label."""
PERCENT = {"peak_torque_ratio"}
FORMATS = {"spectral_radius": ".5f", "rate_margin": ".3f", "balanced": ".3f"}
MAX_ANNOTATED_CELLS = 400
"""Heat maps with more cells print no values in them (the table below has every value)."""
RC = {"axes.formatter.useoffset": False, "svg.fonttype": "none"}
"""No offset notation on any axis; SVG text kept as text (searchable, smaller)."""

_EXTRA_STYLE = """
table.sortable th{cursor:pointer;white-space:nowrap} table.sortable th[aria-sort]::after{
content:" ▲"} table.sortable th[aria-sort=descending]::after{content:" ▼"}
td.s-pass{background:#dafbe1} td.s-fail{background:#ffebe9} td.s-inconclusive{
background:#fff8c5} td.s-error{background:#eaeef2} td.s-skipped,td.s-not_applicable{
color:#57606a} tr.chosen td{font-weight:700} .wide{overflow-x:auto}
"""

_SORT_SCRIPT = """
document.querySelectorAll("table.sortable").forEach(function (table) {
  var heads = table.tHead.rows[0].cells;
  Array.prototype.forEach.call(heads, function (head, index) {
    head.addEventListener("click", function () {
      var ascending = head.getAttribute("aria-sort") !== "ascending";
      Array.prototype.forEach.call(heads, function (h) { h.removeAttribute("aria-sort"); });
      head.setAttribute("aria-sort", ascending ? "ascending" : "descending");
      var body = table.tBodies[0];
      var rows = Array.prototype.slice.call(body.rows);
      rows.sort(function (a, b) {
        var x = a.cells[index].getAttribute("data-sort");
        var y = b.cells[index].getAttribute("data-sort");
        if (x === "" || y === "") { return (x === "") - (y === ""); }  /* blanks last */
        var nx = Number(x), ny = Number(y), order;
        if (isNaN(nx) || isNaN(ny)) { order = x.localeCompare(y); }
        else { order = nx < ny ? -1 : (nx > ny ? 1 : 0); }
        return ascending ? order : -order;
      });
      rows.forEach(function (row) { body.appendChild(row); });
    });
  });
});
"""


def _values(table, key):
    return sorted({row[key] for row in table.rows})


def _geometric(values) -> bool:
    """A grid made with ``:log``: positive, equal ratios and unequal steps."""
    v = np.asarray(values, dtype=float)
    if len(v) < 3 or np.any(v <= 0):
        return False
    return bool(
        np.allclose(np.diff(np.log(v)), np.log(v[1] / v[0]), rtol=1e-6)
        and not np.allclose(np.diff(v), v[1] - v[0], rtol=1e-6)
    )


def _edges(values, log: bool) -> np.ndarray:
    """Cell edges halfway between grid values (in log space for a geometric grid)."""
    v = np.log(values) if log else np.asarray(values, dtype=float)
    if len(v) == 1:
        half = math.log(2.0) / 2 if log else max(0.5, abs(v[0]) * 0.05)
        edges = np.array([v[0] - half, v[0] + half])
    else:
        middles = (v[1:] + v[:-1]) / 2
        edges = np.concatenate([[2 * v[0] - middles[0]], middles, [2 * v[-1] - middles[-1]]])
    return np.exp(edges) if log else edges


def _number(value) -> float:
    if value is None:
        return np.nan
    return float(value)


def _text(value, column: str) -> str:
    """A cell's printed value."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "—"
    if isinstance(value, str):
        return value
    value = float(value)
    if math.isinf(value):
        return "∞" if value > 0 else "−∞"
    if column in PERCENT:
        return f"{100 * value:.0f}%"
    return format(value, FORMATS.get(column, ".3g"))


def _ink(rgba) -> str:
    """Black or white text, whichever reads on the cell colour ``rgba``."""
    red, green, blue = rgba[:3]
    return "black" if 0.299 * red + 0.587 * green + 0.114 * blue > 0.55 else "white"


def _markers(axis, keys, current, chosen):
    """Hollow markers, so that a cell's printed value stays readable under them."""
    for point, marker, size, color, label in (
        (current, "*", 16, "black", "current gains"),
        (chosen, "D", 22, "#d63384", "tuned gains"),
    ):
        if point and all(point.get(k) is not None for k in keys[:2]):
            axis.plot(
                [point[keys[0]]], [point[keys[1]]], marker, ms=size, mfc="none", mec=color,
                mew=2, label=label,
            )


MIN_SPAN = 0.01  # an axis spans at least ±1 % of its median, so a tiny spread looks tiny
ABSOLUTE = {"spectral_radius"}  # read against 1, not against its median: its own range


def _spread(values: np.ndarray) -> tuple[float, float, str]:
    """Axis limits that show how small a spread is: at least ``±MIN_SPAN`` of the median
    (a 0.6 % spread then fills a third of the axis, not all of it), and a label such as
    "spread 0.6 %"."""
    finite = values[np.isfinite(values)]
    if not finite.size:
        return 0.0, 1.0, ""
    low, high = float(finite.min()), float(finite.max())
    middle = float(np.median(finite))
    scale = abs(middle) if middle != 0 else max(abs(low), abs(high), 1.0)
    spread = (high - low) / scale
    half = max(0.5 * (high - low) * 1.15, MIN_SPAN * scale)
    centre = 0.5 * (low + high)
    return centre - half, centre + half, f"spread {100 * spread:.2g} % of the median"


def _heat_map(figure, axis, table, column, title, current, chosen):
    keys = table.keys
    xs, ys = _values(table, keys[0]), _values(table, keys[1])
    log_x, log_y = _geometric(xs), _geometric(ys)
    grid = np.full((len(ys), len(xs)), np.nan)
    texts = np.full((len(ys), len(xs)), "—", dtype=object)
    for row in table.rows:
        i, j = ys.index(row[keys[1]]), xs.index(row[keys[0]])
        if column == "verdict":
            grid[i, j] = VERDICT_CODE.get(row["verdict"], VERDICT_CODE["error"])
            texts[i, j] = row["verdict"]
        else:
            grid[i, j] = _number(row.get(column))
            texts[i, j] = _text(row.get(column), column)
    shown = np.where(np.isfinite(grid), grid, np.nan)
    if column == "verdict":
        cmap = ListedColormap([VERDICT_COLORS[v] for v in VERDICTS])
        norm = BoundaryNorm(np.arange(-0.5, len(VERDICTS)), cmap.N)
    else:
        cmap = plt.get_cmap("viridis")
        low, high, spread_text = _spread(shown.ravel())
        if column in ABSOLUTE:
            finite = shown[np.isfinite(shown)]
            low, high = (finite.min(), finite.max()) if finite.size else (0.0, 1.0)
            if low == high:
                low, high = low - 0.5, high + 0.5
        norm = matplotlib.colors.Normalize(low, high)
    mesh = axis.pcolormesh(
        _edges(xs, log_x), _edges(ys, log_y), np.ma.masked_invalid(shown), cmap=cmap, norm=norm
    )
    if column == "verdict":
        bar = figure.colorbar(mesh, ticks=range(len(VERDICTS)))
        bar.ax.set_yticklabels(VERDICTS)
    else:
        bar = figure.colorbar(mesh, label=f"{title} ({spread_text})" if spread_text else title)
        if column in PERCENT:
            bar.ax.yaxis.set_major_formatter(PercentFormatter(xmax=1.0))
    handles = []
    if column in LIMITS and np.isfinite(shown).sum() >= 4:
        level, label = LIMITS[column]
        if np.nanmin(shown) < level < np.nanmax(shown) and len(xs) > 1 and len(ys) > 1:
            axis.contour(xs, ys, shown, levels=[level], colors="k", linewidths=1.5)
            handles.append(Line2D([], [], color="k", lw=1.5, label=f"{label} contour"))
        if column in LIMITS:
            bar.ax.axhline(level, color="k", lw=1.5)
    if grid.size <= MAX_ANNOTATED_CELLS:
        size = 8 if grid.size <= 36 else (6.5 if grid.size <= 144 else 5)
        for i, y in enumerate(ys):
            for j, x in enumerate(xs):
                value = shown[i, j]
                ink = _ink(cmap(norm(value))) if np.isfinite(value) else "black"
                axis.text(x, y, texts[i, j], ha="center", va="center", fontsize=size, color=ink)
    _markers(axis, keys, current, chosen)
    _grid_ticks(axis, "x", xs, log_x)
    _grid_ticks(axis, "y", ys, log_y)
    axis.set_xlabel(keys[0])
    axis.set_ylabel(keys[1])
    handles += axis.get_legend_handles_labels()[0]
    if handles:  # below the map, clear of the cells
        axis.legend(
            handles=handles, fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14),
            ncol=3, markerscale=0.5, frameon=False,
        )


def _grid_ticks(axes, which: str, values, log: bool) -> None:
    """A log scale for a geometric grid; ticks at the grid values when they are few."""
    if log:
        getattr(axes, f"set_{which}scale")("log")
    if len(values) <= 12:
        axis = getattr(axes, f"{which}axis")
        axis.set_ticks(values, [f"{v:.4g}" for v in values])
        axis.set_minor_locator(NullLocator())


def _curve(axis, table, column, title, current, chosen):
    key = table.keys[0]
    rows = sorted(table.rows, key=lambda row: row[key])
    xs = np.array([row[key] for row in rows], dtype=float)
    log_x = _geometric(xs)
    if column == "verdict":
        # Categories, not numbers: a coloured band and a marker per point, no line.
        edges = _edges(list(xs), log_x)
        for index, row in enumerate(rows):
            verdict = row["verdict"] if row["verdict"] in VERDICT_CODE else "error"
            color = VERDICT_COLORS[verdict]
            axis.axvspan(edges[index], edges[index + 1], color=color, alpha=0.18, lw=0)
            axis.plot([xs[index]], [VERDICT_CODE[verdict]], "o", color=color, ms=8, mec="k")
        axis.set_yticks(range(len(VERDICTS)), VERDICTS)
        axis.set_ylim(-0.6, len(VERDICTS) - 0.4)
        axis.set_ylabel("verdict")
    else:
        ys = np.array([_number(row.get(column)) for row in rows])
        finite = np.isfinite(ys)
        axis.plot(xs[finite], ys[finite], "o-", label=title)
        for x, y, row in zip(xs[finite], ys[finite], np.array(rows)[finite], strict=True):
            axis.annotate(
                _text(row.get(column), column), (x, y), textcoords="offset points",
                xytext=(0, 6), ha="center", fontsize=7,
            )
        if column in LIMITS:
            level, label = LIMITS[column]
            axis.axhline(level, color="tab:red", lw=1.5, label=label)
        if column in PERCENT:
            axis.yaxis.set_major_formatter(PercentFormatter(xmax=1.0))
        low, high, spread_text = _spread(ys)
        if column not in LIMITS and column not in ABSOLUTE and spread_text:
            axis.set_ylim(low, high)
        axis.set_ylabel(title)
        if spread_text:
            axis.set_title(spread_text, fontsize=8)
    if current.get(key) is not None:
        axis.axvline(current[key], color="tab:red", ls="--", label="current gains")
    if chosen and chosen.get(key) is not None:
        axis.axvline(chosen[key], color="tab:green", ls=":", lw=2, label="tuned gains")
    handles = axis.get_legend_handles_labels()[0]
    if column == "verdict":
        handles += [Patch(color=VERDICT_COLORS[v], alpha=0.6, label=v) for v in VERDICTS]
    axis.legend(handles=handles, fontsize=7, loc="best")
    _grid_ticks(axis, "x", list(xs), log_x)
    axis.set_xlabel(key)


def _plot(table, column, title, current, chosen=None):
    """The figure of ``column``: a heat map over the first two keys, else a curve (call
    inside ``plt.rc_context(RC)``)."""
    figure, axis = plt.subplots(figsize=(6.6, 4.6))
    if len(table.keys) >= 2:
        _heat_map(figure, axis, table, column, title, current, chosen)
    else:
        _curve(axis, table, column, title, current, chosen)
    axis.set_title(title)
    return figure


def _figure(table, column, title, current, chosen=None) -> str:
    with plt.rc_context(RC):
        return _svg(_plot(table, column, title, current, chosen))


COMPARED = tuple(column for column in COLUMNS if column != "error")


def _comparison(old: dict, new: dict, keys: list[str], current: dict) -> str:
    rows = "".join(
        f"<tr><td><code>{html.escape(k)}</code></td><td>{_fmt(current.get(k))}</td>"
        f"<td>{_fmt(new.get(k))}</td></tr>"
        for k in keys
    ) + "".join(
        f"<tr><td>{html.escape(c)}</td><td>{_fmt(old.get(c))}</td><td>{_fmt(new.get(c))}</td></tr>"
        for c in COMPARED
    )
    old_terms, new_terms = objective_terms(old), new.get("objective_terms") or objective_terms(new)
    terms = "".join(
        f"<tr><td>{name}</td><td>{_fmt(old_terms.get(name))}</td>"
        f"<td>{_fmt(new_terms.get(name))}</td></tr>"
        for name in old_terms
    )
    objective = html.escape(str(new.get("objective", "—")))
    return (
        '<section id="comparison"><h2>Tuned against current gains</h2>'
        f"<p>Objective: <b>{objective}</b>.</p><table class='numbers'><tr><th></th>"
        f"<th>current</th><th>tuned</th></tr>{rows}</table>"
        "<h3>Terms of the balanced objective</h3><p class='caption'>J = ln min(s, 10⁶) + "
        "ln σ + ln(1 − τ_peak) + ln(1 − f_min / f), each weighted (docs/sweeps.md); a blank "
        "term has no figure (no simulation, no control rate) and is left out.</p>"
        f"<table class='numbers' id='terms'><tr><th>term</th><th>current</th><th>tuned</th>"
        f"</tr>{terms}</table></section>"
    )


def _fmt(value) -> str:
    if value is None:
        return "—"
    if isinstance(value, float):
        return html.escape(_text(value, "") if math.isinf(value) else f"{value:.5g}")
    return html.escape(str(value))


def _sort_key(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, (int, float)):
        value = float(value)
        if math.isnan(value):
            return ""
        return repr(value) if math.isfinite(value) else ("Infinity" if value > 0 else "-Infinity")
    return html.escape(str(value))


def _points_table(table, chosen: dict | None) -> str:
    """Every point: its grid values, every column and every check's status; sortable."""
    checks: list[str] = []
    for row in table.rows:
        for check in row.get("checks") or {}:
            if check not in checks:
                checks.append(check)
    columns = [*table.keys, *COLUMNS]
    head = "".join(f"<th scope='col'>{html.escape(c)}</th>" for c in columns) + "".join(
        f"<th scope='col'>{html.escape(c)}</th>" for c in checks
    )
    body = []
    for row in table.rows:
        cells = []
        for column in columns:
            value = row.get(column)
            status = value if column in ("verdict", "sampled_data") else None
            css = f" class='s-{html.escape(str(status))}'" if status else ""
            if column in table.keys:
                text = html.escape(f"{value:.6g}" if isinstance(value, float) else str(value))
            elif column == "error":
                text = _fmt(value)
            else:
                text = html.escape(_text(value, column))
            cells.append(f"<td{css} data-sort='{_sort_key(value)}'>{text}</td>")
        statuses = row.get("checks") or {}
        for check in checks:
            status = statuses.get(check)
            css = f" class='s-{html.escape(status)}'" if status else ""
            cells.append(f"<td{css} data-sort='{_sort_key(status)}'>{_fmt(status)}</td>")
        is_chosen = chosen is not None and all(row.get(k) == chosen.get(k) for k in table.keys)
        body.append(f"<tr{' class=chosen' if is_chosen else ''}>{''.join(cells)}</tr>")
    return (
        '<section id="points"><h2>Every point</h2><p class="caption">Click a heading to '
        "sort by it (again to reverse); blanks sort last."
        + (" The tuned point is in bold." if chosen is not None else "")
        + '</p><div class="wide"><table class="sortable numbers" id="points-table">'
        f"<thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table></div>"
        f"<script>{_SORT_SCRIPT}</script></section>"
    )


def write_sweep_report(
    table, current: dict, path: str | Path, title: str, comparison: tuple[dict, dict] | None = None
) -> Path:
    """The report of ``table`` at ``path``; ``comparison`` is (current row, tuned row) for a
    tune."""
    chosen = comparison[1] if comparison is not None else None
    parts = [
        f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>"
        f"{html.escape(title)}</title><style>{_STYLE}{_EXTRA_STYLE}</style></head><body>"
        f"<h1>{html.escape(title)}</h1><p>{len(table.rows)} points on {table.executor} "
        f"({table.workers} worker(s)) in {table.wall_s:.1f} s; "
        f"{len(table.errors)} error row(s).</p>"
    ]
    if comparison is not None:
        parts.append(_comparison(comparison[0], comparison[1], table.keys, current))
    if len(table.keys) > 2:
        parts.append(
            f"<p class='note'>{len(table.keys)} swept keys: the plots need one or two, so "
            "every point is in the table below.</p>"
        )
    else:
        parts.append(
            f'<section id="verdict"><h2>Verdict</h2>'
            f"{_figure(table, 'verdict', 'verdict of the gate', current, chosen)}</section>"
        )
    for column, label in METRICS if len(table.keys) <= 2 else ():
        values = [row.get(column) for row in table.rows]
        if any(v is not None and math.isfinite(float(v)) for v in values):
            parts.append(
                f'<section id="{column}"><h2>{html.escape(label)}</h2>'
                f"{_figure(table, column, label, current, chosen)}</section>"
            )
    parts.append(_points_table(table, chosen))
    if table.errors:
        items = "".join(
            f"<li><code>{html.escape(str({k: r[k] for k in table.keys}))}</code>: "
            f"{html.escape(r['error'])}</li>"
            for r in table.errors
        )
        parts.append(f'<section id="errors"><h2>Error rows</h2><ul>{items}</ul></section>')
    parts.append("</body></html>")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(parts), encoding="utf-8")
    return path
