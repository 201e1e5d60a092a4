"""Sweeps and tuning: local and Dask executors agree, failures become rows, tuned files pass."""

from __future__ import annotations

import io
import json
import pathlib
import re
import subprocess
import sys
from html.parser import HTMLParser

import pytest

import qverify.sweep as sweep_module
from qverify.cli import main
from qverify.config import ConfigError
from qverify.sweep import SweepProgress, SweepTable, parse_grid, run_sweep
from tests.conftest import chromium_dom, chromium_or_skip

ROOT = pathlib.Path(__file__).parents[1]
EXAMPLE = ROOT / "examples" / "puma560_rmrc.yaml"


def test_parse_grid_linear_and_log():
    axis = parse_grid("gains.Kv=10:50:5")
    assert axis.key == "gains.Kv" and axis.values == (10.0, 20.0, 30.0, 40.0, 50.0)
    log = parse_grid("gains.Ko=1:100:3:log")
    assert log.values == pytest.approx((1.0, 10.0, 100.0))
    for bad, message in (
        ("Kv=1:2:3", "cannot sweep"),
        ("gains.Kv=1:2", "START:STOP:N"),
        ("gains.Kv=a:b:3", "numbers"),
        ("gains.Kv=0:2:3:log", "positive"),
    ):
        with pytest.raises(ConfigError, match=message):
            parse_grid(bad)


def test_local_and_dask_local_cluster_give_the_same_table():
    # Points the falsification decides (at Kv 80, Ko 12 its coarse step leaves candidates
    # unconfirmed: an honest inconclusive, not a table difference).
    axes = [parse_grid("gains.Kv=20:60:2"), parse_grid("gains.Ko=4:8:2")]
    local = run_sweep(EXAMPLE, axes, executor="local", progress=None)
    dask = run_sweep(EXAMPLE, axes, executor="dask", workers=2, progress=None)
    assert dask.workers == 2 and dask.executor == "dask"
    assert local.to_csv() == dask.to_csv()
    assert len(local.rows) == 4 and not local.errors
    assert all(row["verdict"] == "pass" for row in local.rows)
    # The sweep re-runs the real gate: alpha_max grows with Kv as (59) says.
    by_point = {(r["gains.Kv"], r["gains.Ko"]): r for r in local.rows}
    assert by_point[(60.0, 4.0)]["alpha_max"] > by_point[(20.0, 4.0)]["alpha_max"]


def test_a_point_that_raises_is_an_error_row(monkeypatch):
    original_apply = sweep_module._apply

    def apply(config, overrides):
        if overrides.get("gains.Kv") == 60.0:
            raise RuntimeError("synthetic failure at Kv = 60")
        return original_apply(config, overrides)

    monkeypatch.setattr(sweep_module, "_apply", apply)
    table = run_sweep(EXAMPLE, [parse_grid("gains.Kv=20:60:2")], executor="local", progress=None)
    assert [r["verdict"] for r in table.rows] == ["pass", "error"]
    assert table.errors[0]["error"] == "RuntimeError: synthetic failure at Kv = 60"
    assert "synthetic failure" in table.to_csv()
    assert json.loads(table.to_json())["rows"][1]["verdict"] == "error"


def test_sweep_cli_writes_csv_json_and_heat_map(tmp_path):
    prefix = tmp_path / "out" / "sweep"
    report = tmp_path / "sweep.html"
    code = main(
        [
            "sweep",
            str(EXAMPLE),
            "--grid",
            "gains.Kv=20:60:2",
            "--grid",
            "gains.Kp=4:8:2",
            "--executor",
            "local",
            "-o",
            str(prefix),
            "--report",
            str(report),
        ]
    )
    assert code == 0
    header = (prefix.with_suffix(".csv")).read_text().splitlines()[0].split(",")
    assert header[:3] == ["gains.Kv", "gains.Kp", "verdict"]
    assert "alpha_max" in header and "largest_envelope_scale" in header
    assert json.loads(prefix.with_suffix(".json").read_text())["keys"] == ["gains.Kv", "gains.Kp"]
    text = report.read_text()
    assert text.count("<svg") >= 3 and 'id="verdict"' in text and "current gains" in text


def test_tune_writes_a_file_that_passes_the_full_check(tmp_path):
    tuned = tmp_path / "tuned.yaml"
    code = main(
        [
            "tune",
            str(EXAMPLE),
            "--grid",
            "gains.Kv=30:60:2",
            "--executor",
            "local",
            "--objective",
            "envelope",
            "-o",
            str(tuned),
            "--report",
            str(tmp_path / "tune.html"),
        ]
    )
    assert code == 0
    text = (tmp_path / "tune.html").read_text()
    assert 'id="comparison"' in text and "tuned" in text and "current" in text
    # The tuned Kv is a grid value whose every check (simulation and torque included) passed.
    assert re.search(r"\n  Kv: (30|60)\.0\n", tuned.read_text())
    check = subprocess.run(
        [
            str(pathlib.Path(sys.executable).parent / "qverify"),
            "check",
            str(tuned),
            "--json",
            "--samples",
            "1000",
        ],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=ROOT,
    )
    assert check.returncode == 0, check.stdout + check.stderr
    assert json.loads(check.stdout)["verdict"] == "pass"


def test_empirical_roa_sampling_on_the_dask_executor():
    """The same samples, integrated on a 2-worker LocalCluster, converge identically."""
    import numpy as np
    from distributed import Client, LocalCluster
    from qverify.proofs.gain_conditions import check_condition_59
    from qverify.proofs.jacobian_bounds import proved_jacobian_bounds
    from qverify.proofs.roa import Envelope, RmrcRegion, sample_rmrc_convergence

    from qverify.arms import load_arm
    from qverify.gains import RmrcGains

    puma = load_arm("puma560")
    gains = RmrcGains.from_values(8, 8, 40, 6)
    region = RmrcRegion(check_condition_59(gains, *proved_jacobian_bounds(puma)).chosen, "59")
    jacobian = puma.jacobian(puma.named_pose("qn"))
    envelope = Envelope(0.05, np.radians(45), 0.5)
    local = sample_rmrc_convergence(
        gains, region, envelope, jacobian[:3], jacobian[3:], 0.5, count=2000, workers=2
    )
    with (
        LocalCluster(
            n_workers=2, threads_per_worker=1, dashboard_address=None, silence_logs=40
        ) as cluster,
        Client(cluster) as client,
    ):
        remote = sample_rmrc_convergence(
            gains, region, envelope, jacobian[:3], jacobian[3:], 0.5, count=2000, client=client
        )
    assert np.array_equal(local.converged, remote.converged)
    assert remote.falsifications == 0


# Progress: a tqdm bar on a terminal, plain lines in a log.


class _Log(io.StringIO):
    def isatty(self):
        return False


class _Terminal(io.StringIO):
    def isatty(self):
        return True


LOG_LINE = re.compile(
    r"qverify sweep: (\d+)/(\d+) points \((\d+)%\), \d\d:\d\d elapsed, ETA (\d\d:\d\d|\?)"
)


@pytest.mark.parametrize(("total", "lines"), [(7, 7), (40, 20), (1000, 20)])
def test_progress_in_a_log_is_one_plain_line_per_step(total, lines):
    stream = _Log()
    progress = SweepProgress(stream)
    for done in range(1, total + 1):
        progress(done, total)
    text = stream.getvalue()
    assert "\r" not in text
    found = [LOG_LINE.fullmatch(line) for line in text.splitlines()]
    assert len(found) == lines and all(found)
    done = [int(m.group(1)) for m in found]
    assert done == sorted(done) and done[-1] == total and found[-1].group(3) == "100"
    assert all(int(m.group(2)) == total for m in found)
    # Each line's percentage is its own count over the total.
    assert all(int(m.group(3)) == round(100 * int(m.group(1)) / total) for m in found)


def test_progress_on_a_terminal_is_a_tqdm_bar_with_an_eta():
    stream = _Terminal()
    progress = SweepProgress(stream)
    for done in range(1, 6):
        progress(done, 5)
    text = stream.getvalue()
    assert "\r" in text and text.endswith("\n")
    assert re.search(r"qverify sweep: 100%\|.*\| 5/5 \[\d\d:\d\d<\d\d:\d\d", text)


def test_run_sweep_reports_progress_on_stderr(capsys):
    calls = []
    run_sweep(EXAMPLE, [parse_grid("gains.Kv=20:60:2")], executor="local",
              progress=lambda done, total: calls.append((done, total)))
    assert calls == [(1, 2), (2, 2)]
    run_sweep(EXAMPLE, [parse_grid("gains.Kv=20:60:2")], executor="local")
    err = capsys.readouterr().err  # not a terminal: plain lines
    assert "\r" not in err
    assert [m.group(1) for m in LOG_LINE.finditer(err)] == ["1", "2"]


# The report.


@pytest.fixture(scope="module")
def two_key_table():
    axes = [parse_grid("gains.Kv=20:60:2"), parse_grid("gains.Ko=2:12:2")]
    return run_sweep(EXAMPLE, axes, executor="local", progress=None)


class _Table(HTMLParser):
    """The rows of the report's table of points, as text, and its headings."""

    def __init__(self):
        super().__init__()
        self.head, self.rows, self.inside, self.cell = [], [], False, None

    def handle_starttag(self, tag, attrs):
        if tag == "table" and dict(attrs).get("id") == "points-table":
            self.inside = True
        elif self.inside and tag == "tr":
            self.rows.append([])
        elif self.inside and tag in ("td", "th"):
            self.cell = []

    def handle_endtag(self, tag):
        if tag == "table":
            self.inside = False
        elif self.inside and tag in ("td", "th") and self.cell is not None:
            self.rows[-1].append("".join(self.cell))
            self.cell = None

    def handle_data(self, data):
        if self.cell is not None:
            self.cell.append(data)


def _section(text: str, section: str) -> str:
    start = text.index(f'<section id="{section}">')
    return text[start : text.index("</section>", start)]


def test_sweep_report_prints_each_cell_and_tables_every_point(tmp_path, two_key_table):
    from qverify.reports.sweep_html import write_sweep_report

    table = two_key_table
    report = write_sweep_report(table, {"gains.Kv": 40.0, "gains.Ko": 8.0}, tmp_path / "s.html",
                                "sweep")
    text = report.read_text()
    # Every heat-map cell prints its value (SVG text, three significant digits).
    for column in ("largest_envelope_scale", "certified_decay_rate", "rate_margin"):
        printed = re.findall(r"<text[^>]*>([^<]*)</text>", _section(text, column))
        digits = ".3f" if column == "rate_margin" else ".3g"
        for row in table.rows:
            assert format(row[column], digits) in printed, (column, row[column])
    verdicts = re.findall(r"<text[^>]*>([^<]*)</text>", _section(text, "verdict"))
    colorbar = ["pass", "inconclusive", "fail"]  # its tick labels, besides the cells
    assert sorted(v for v in verdicts if v in colorbar) == sorted(
        [r["verdict"] for r in table.rows] + colorbar
    )
    # The table: one row per point, every column and every check's status.
    parser = _Table()
    parser.feed(text)
    head, *rows = parser.rows
    checks = list(table.rows[0]["checks"])
    assert head == [*table.keys, *sweep_module.COLUMNS, *checks]
    assert len(rows) == len(table.rows)
    for cells, row in zip(rows, table.rows, strict=True):
        assert float(cells[0]) == row["gains.Kv"] and float(cells[1]) == row["gains.Ko"]
        assert cells[head.index("verdict")] == row["verdict"]
        assert [cells[head.index(c)] for c in checks] == [row["checks"][c] for c in checks]
    # Self-contained: no external resource.
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", text)
    assert "<link" not in text and "<script src" not in text


def test_the_table_sorts_in_headless_chromium(tmp_path, two_key_table):
    """A click on a heading sorts by it, a second click reverses; blanks go last."""
    from qverify.reports.sweep_html import write_sweep_report

    chromium_or_skip()
    report = write_sweep_report(two_key_table, {}, tmp_path / "s.html", "sweep")
    column = 2 + sweep_module.COLUMNS.index("certified_decay_rate")
    clicks = (
        f"<script>var th = document.querySelectorAll('#points-table th')[{column}];"
        "th.click(); th.click();</script>"
    )
    report.write_text(report.read_text().replace("</body>", clicks + "</body>"))
    stdout, _ = chromium_dom(report, tmp_path / "profile")
    parser = _Table()
    parser.feed(stdout)
    shown = [float(cells[column]) for cells in parser.rows[1:]]
    expected = sorted((r["certified_decay_rate"] for r in two_key_table.rows), reverse=True)
    assert shown == pytest.approx(expected, rel=1e-2)
    assert 'aria-sort="descending"' in stdout


def test_tune_report_figures_verdict_markers_torque_limit_and_no_offset():
    """One key: the verdict as markers and bands on a categorical axis (no line through
    codes), the torque plot's 100 % line, plain tick labels (no offset)."""
    import matplotlib.pyplot as plt
    from matplotlib.ticker import PercentFormatter
    from qverify.reports.sweep_html import RC, VERDICT_COLORS, _plot

    rows = [
        {"gains.Kv": kv, "verdict": verdict, "peak_torque_ratio": peak, "spectral_radius": rho}
        for kv, verdict, peak, rho in (
            (30.0, "pass", 0.59, 0.998012), (40.0, "pass", 0.74, 0.998013),
            (50.0, "inconclusive", 0.88, 0.998014), (60.0, "fail", 1.03, 0.998015),
        )
    ]
    table = SweepTable(["gains.Kv"], rows, 0.0, "local", 1)
    with plt.rc_context(RC):
        verdict = _plot(table, "verdict", "verdict", {"gains.Kv": 40.0}).axes[0]
        verdict.figure.canvas.draw()
        points = [line for line in verdict.get_lines() if line.get_marker() == "o"]
        assert len(points) == 4 and all(len(line.get_xdata()) == 1 for line in points)
        assert [line.get_ydata()[0] for line in points] == [0, 0, 1, 2]
        labels = [t.get_text() for t in verdict.get_yticklabels()]
        assert labels == ["pass", "inconclusive", "fail", "error"]
        bands = [p for p in verdict.patches if p.get_alpha() == pytest.approx(0.18)]
        assert len(bands) == 4
        assert matplotlib_color(bands[3].get_facecolor()) == VERDICT_COLORS["fail"]

        torque = _plot(table, "peak_torque_ratio", "peak", {}).axes[0]
        torque.figure.canvas.draw()
        limits = [
            line for line in torque.get_lines()
            if list(line.get_ydata()) == [1.0, 1.0] and line.get_label().startswith("effort")
        ]
        assert len(limits) == 1
        assert isinstance(torque.yaxis.get_major_formatter(), PercentFormatter)

        radius = _plot(table, "spectral_radius", "rho", {}).axes[0]
        radius.figure.canvas.draw()
        assert radius.yaxis.get_offset_text().get_text() == ""
        assert all(t.get_text().startswith("0.998") for t in radius.get_yticklabels()
                   if t.get_text())
        plt.close("all")


def matplotlib_color(rgba) -> str:
    from matplotlib.colors import to_hex

    return to_hex(rgba[:3])
