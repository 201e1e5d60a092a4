"""The report's plots: each figure present, with its limit or tolerance lines, legends and the
verdict of the check it comes from; numbers on the plots against independent computations."""

from __future__ import annotations

import dataclasses
import pathlib
import re
import xml.etree.ElementTree as ET

import control
import matplotlib.pyplot as plt
import numpy as np
import pytest
from qverify.proofs.roa import RmrcRegion
from qverify.proofs.status import CheckResult, Status
from qverify.reports import html as report_html
from qverify.reports import plots

from qverify.config import load_config
from qverify.gate import run_gate
from tests.conftest import chromium_dom

ROOT = pathlib.Path(__file__).parents[1]
SVG = "{http://www.w3.org/2000/svg}"


@pytest.fixture(scope="module")
def passing():
    """The passing PUMA example, simulated (the one Drake run of this module)."""
    config = load_config(ROOT / "examples" / "puma560_rmrc.yaml")
    return run_gate(config, simulate=True, empirical_samples=400, falsify_runs=8)


@pytest.fixture(scope="module")
def failing():
    """The too-stiff PUMA example without simulation: sampled_data fails (poles outside)."""
    config = load_config(ROOT / "examples" / "puma560_rmrc_too_stiff.yaml")
    return run_gate(config, simulate=False, empirical_samples=400)


@pytest.fixture(scope="module")
def passing_html(passing):
    return report_html.render(passing)


@pytest.fixture(scope="module")
def failing_html(failing):
    return report_html.render(failing)


def _sections(text: str) -> dict[str, str]:
    """Each ``<section id=...>`` (and the footer) of a report, by id."""
    found = {}
    for match in re.finditer(r'<(section|footer) id="([^"]+)">', text):
        end = text.index(f"</{match.group(1)}>", match.end())
        found[match.group(2)] = text[match.end() : end]
    return found


def _figures(text: str) -> dict[str, ET.Element]:
    """Each ``<figure id="fig-...">``'s SVG, parsed as XML."""
    found = {}
    for match in re.finditer(r'<figure id="fig-([^"]+)">', text):
        end = text.index("</figure>", match.end())
        body = text[match.end() : end]
        assert body.startswith("<svg"), (match.group(1), body[:300])
        found[match.group(1)] = ET.fromstring(body)
    return found


def _ids(svg: ET.Element) -> set[str]:
    return {element.get("id") for element in svg.iter() if element.get("id")}


def _texts(svg: ET.Element) -> str:
    return " ".join("".join(element.itertext()) for element in svg.iter(f"{SVG}text"))


def _finite_limit_joints(values) -> list[int]:
    return [i + 1 for i, v in enumerate(values) if np.isfinite(v) and v > 0]


def test_every_listed_plot_is_present_with_its_lines_and_legend(passing, passing_html):
    figures = _figures(passing_html)
    assert set(report_html.FIGURES) <= set(figures), sorted(figures)
    chain = passing.config.chain
    required = {
        "tracking": [f"tracking-{kind}-{row}" for kind in ("tolerance", "band", "settle")
                     for row in ("position", "orientation")] + ["tracking-settle-velocity"],
        "path": [f"path-desired-{c}" for c in "xyz"] + [f"path-actual-{c}-1" for c in "xyz"],
        "torque": [f"torque-limit-{i}-{side}" for i in _finite_limit_joints(chain.effort_limits)
                   for side in ("upper", "lower")]
        + [f"torque-peak-{i}" for i in range(1, chain.dof + 1)],
        "torque-peaks": ["torque-peaks-limit"]
        + [f"torque-peaks-bar-{i}" for i in range(1, chain.dof + 1)],
        "joints": [f"joints-limit-{i}-{side}" for i in range(1, chain.dof + 1)
                   for side in ("lower", "upper")]
        + [f"joints-margin-{i}" for i in range(1, chain.dof + 1)],
        "roa": ["roa-boundary-velocity", "roa-boundary-position", "roa-envelope-velocity",
                "roa-largest-velocity", "roa-sampled-extent-velocity", "roa-certified-scale",
                "roa-samples-stop-scale"],
        "lyapunov": ["lyapunov-bound", "lyapunov-zero", "lyapunov-chosen"],
        "unwinding": ["unwinding-e1", "unwinding-e2"],
        "singularity": ["singularity-required"],
        "poles": ["poles-zoom", "poles-unit-circle", "poles-inset", "poles-splane",
                  "poles-s-boundary"],
    }
    for name, ids in required.items():
        present = _ids(figures[name])
        missing = [i for i in ids if i not in present]
        assert not missing, (name, missing)
        assert any("legend" in i for i in present), (name, "no legend")
    # Axes carry units.
    units = {
        "tracking": ["(m)", "(deg)", "(rad/s)", "time (s)"],
        "path": ["x (m)", "y (m)", "z (m)", "time (s)"],
        "torque": ["(N·m)", "time (s)"],
        "joints": ["(rad)", "time (s)"],
        "poles": ["Re z", "Im z", "Re s (1/s)", "Im s (rad/s)"],
        "roa": ["(deg)", "(rad/s)", "(mm)"],
    }
    for name, words in units.items():
        text = _texts(figures[name])
        assert all(word in text for word in words), (name, [w for w in words if w not in text])


def test_tolerance_and_settle_lines_carry_the_required_values(passing, passing_html):
    requirements = passing.config.requirements
    text = _texts(_figures(passing_html)["tracking"])
    assert f"tolerance {requirements.tolerance_position_m:g} m" in text
    assert f"tolerance {requirements.tolerance_orientation_deg:g} °" in text
    assert f"settle_time_s = {requirements.settle_time_s:g} s" in text
    assert "2 acos|η~|" in text  # the orientation error is an angle in degrees, and says which


def test_torque_peaks_are_annotated_as_shares_of_the_limits(passing, passing_html):
    runs = passing.evidence["simulation_runs"]
    limits = passing.config.chain.effort_limits
    text = _texts(_figures(passing_html)["torque"])
    bars = _texts(_figures(passing_html)["torque-peaks"])
    for i, limit in enumerate(limits):
        peak = max(float(np.max(np.abs(run.torque[:, i]))) for run in runs)
        assert f"{100 * peak / limit:.0f}%" in text, i
        assert f"{100 * peak / limit:.0f}%" in bars, i
    overall = max(run.peak_torque_ratio for run in runs)
    assert f"peak {100 * overall:.0f}%" in text


def test_joint_margin_in_titles_matches_the_limits(passing, passing_html):
    chain = passing.config.chain
    runs = passing.evidence["simulation_runs"]
    motions = [run.q for run in runs] + [passing.evidence["path_q"]]
    text = _texts(_figures(passing_html)["joints"])
    for i in range(chain.dof):
        lower, upper = chain.lower_limits[i], chain.upper_limits[i]
        margin = min(float(np.min(np.minimum(q[:, i] - lower, upper - q[:, i]))) for q in motions)
        assert f"margin {margin:.3g} rad" in text, (i, margin)


def test_each_plot_has_the_verdict_of_its_check_next_to_it(passing, passing_html, failing,
                                                             failing_html):
    expected = {
        "tracking": "simulation",
        "path": "simulation",
        "torque": "torque_limits",
        "joints": "joint_limits",
        "roa": "roa_envelope",
        "lyapunov": "condition_59",
        "unwinding": "e2_unstable",
        "singularity": "singularity_margin",
        "poles": "sampled_data",
    }
    for result, text in ((passing, passing_html), (failing, failing_html)):
        sections = _sections(text)
        assert set(report_html.SECTIONS) <= set(sections)
        status = {c.id: c.status for c in result.checks}
        for section, check_id in expected.items():
            match = re.search(
                rf'<li data-check="{check_id}"><span class="badge ([a-z_]+)">', sections[section]
            )
            assert match, (section, check_id)
            assert match.group(1) == status[check_id].value, (section, check_id)
    # The failing example: no runs, so the simulation plots say why; the poles say FAIL.
    sections = _sections(failing_html)
    assert "Not available: the simulation was disabled" in sections["torque"]
    assert 'class="badge fail"' in sections["poles"]
    assert "fig-poles" in sections["poles"] and "fig-roa" in sections["roa"]


def test_pole_table_matches_python_control_damp(failing, failing_html):
    """ζ and ωn per pole against ``control.damp`` of a discrete system with those poles."""
    z = np.asarray(failing.evidence["sampled_poles"])
    period = 1.0 / failing.config.requirements.control_rate_hz
    blocks = []
    for pole in z:  # a real matrix with the same eigenvalues: 2x2 blocks for complex pairs
        if abs(pole.imag) < 1e-10:
            blocks.append(np.array([[pole.real]]))
        elif pole.imag > 0:
            blocks.append(np.array([[pole.real, pole.imag], [-pole.imag, pole.real]]))
    size = sum(b.shape[0] for b in blocks)
    a = np.zeros((size, size))
    k = 0
    for block in blocks:
        a[k : k + block.shape[0], k : k + block.shape[0]] = block
        k += block.shape[0]
    wn, zeta, _ = control.damp(control.ss(a, np.eye(size)[:, :1], np.eye(size)[:1], 0, period),
                               doprint=False)
    rows = plots.pole_damping(z, period)
    assert sum(row["count"] for row in rows) == z.size
    pairs = sorted(zip(np.round(wn, 6), np.round(zeta, 6), strict=True))
    ours = sorted(
        (round(row["wn"], 6), round(row["zeta"], 6))
        for row in rows
        for _ in range(row["count"])
    )
    # control.damp reports each pole of a conjugate pair; so does the table's multiplicity.
    assert np.allclose(np.array(ours), np.array(pairs), rtol=1e-6, atol=1e-9)
    assert any(row["zeta"] < 0 for row in rows)  # unstable: negative damping
    table = _sections(failing_html)["poles"]
    assert table.count("<tr>") == len(rows) + 1  # header + one row per distinct pole
    assert "ωn (rad/s)" in table and "ζ" in table


def test_roa_boundary_is_the_certified_level():
    """Just inside the drawn boundary is certified, just outside is not (RmrcRegion)."""
    region = RmrcRegion(alpha=3.0, source="condition_59")
    theta = np.linspace(0.0, 2 * np.pi - 0.05, 50)
    for along in ("velocity", "position"):
        radius = plots._rmrc_boundary(region, theta, along)
        axis = np.array([0.0, 0.0, 1.0])
        for factor, inside in ((0.999, True), (1.001, False)):
            p = np.zeros((theta.size, 3))
            v = np.zeros((theta.size, 6))
            if along == "velocity":
                v[:, 0] = factor * radius
            else:
                p[:, 0] = factor * radius
            eta = np.cos(theta / 2)
            eps = np.sin(theta / 2)[:, None] * axis
            certified = region.contains_states(p, eta, eps, v)
            assert np.all(certified == inside), (along, factor)


def test_roa_plot_says_where_samples_stop(passing, passing_html, failing, failing_html):
    """The too-stiff region is certified to ~31x the envelope, beyond the sampler's reach: the
    plot says so exactly when the samples stop short of the certified scale."""
    for result, text in ((passing, passing_html), (failing, failing_html)):
        scale = result.certificate["largest_envelope_scale"]
        stop = result.evidence["empirical_samples"].bins[-1]["scale_high"]
        words = _texts(_figures(text)["roa"])
        assert ("samples stop short" in words) == (stop < scale), (stop, scale)
        assert f"samples stop at {stop:.3g}×" in words
        assert f"largest certified envelope {scale:.3g}×" in words


def test_runs_are_labelled_by_their_corner(passing, passing_html):
    runs = passing.evidence["simulation_runs"]
    given = passing.evidence.get("simulation_run_labels")
    if given:  # the gate's labels reach every per-run figure
        for name in ("tracking", "path", "torque", "joints", "singularity"):
            text = _texts(_figures(passing_html)[name])
            assert all(label in text for label in given), name
    names = [f"corner {k + 1}: +p +θ" for k in range(len(runs))]
    svg = ET.fromstring(plots.tracking_errors(runs, "rmrc", labels=names))
    text = _texts(svg)
    assert all(name in text for name in names)
    fallback = _texts(ET.fromstring(plots.tracking_errors(runs, "rmrc", labels=names[:-1])))
    assert "run 1" in fallback and names[0] not in fallback  # misaligned labels: run k


def test_timing_footer_is_a_table(passing, passing_html):
    footer = _sections(passing_html)["timing"]
    assert "<table" in footer and "{" not in footer
    for key, value in passing.timing.items():
        assert f"<code>{key}</code>" in footer
        assert f"{value:.3g} s" in footer


def test_unknown_checks_render_generically(passing):
    """A newer gate's checks (and evidence of types the report does not know) do not crash."""
    extra = [
        CheckResult("future_check", Status.FAIL, "a run left the region", {"run": object()}),
        CheckResult("model_error_margin", Status.PASS, "proved 12% payload", {"m": np.eye(2)}),
    ]
    checks = [c for c in passing.checks if c.id != "falsification"]
    checks.append(CheckResult("falsification", Status.INCONCLUSIVE, "budget", {}))
    result = dataclasses.replace(passing, checks=[*checks, *extra])
    text = report_html.render(result)
    sections = _sections(text)
    assert "<code>future_check</code>" in sections["checks"]
    assert "<code>model_error_margin</code>" in sections["checks"]
    assert '<li data-check="falsification"><span class="badge inconclusive">' in sections["roa"]
    assert set(_figures(text)) >= set(report_html.FIGURES)


def test_report_is_self_contained(passing_html):
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", passing_html)
    assert "<link" not in passing_html and "<script" not in passing_html


def test_peak_preserving_thinning_keeps_the_extremes(rng):
    t = np.linspace(0, 1, 50_001)
    y = rng.normal(size=t.size)
    kept_t, kept_y = plots._peaks_kept(t, y, limit=400)
    assert kept_t.size <= 420
    assert kept_y.max() == y.max() and kept_y.min() == y.min()
    assert np.all(np.diff(kept_t) > 0) and kept_t[0] == t[0] and kept_t[-1] == t[-1]


def test_report_plots_in_headless_chromium(passing_html, tmp_path):
    """The report loads in a real browser without script errors, with every figure and its
    limit lines in the DOM."""
    report = tmp_path / "report.html"
    report.write_text(passing_html, encoding="utf-8")
    stdout, console = chromium_dom(report, tmp_path / "profile")
    assert not [line for line in console if "rror" in line], console
    for name in report_html.FIGURES:
        start = stdout.index(f'id="fig-{name}"')
        assert "<svg" in stdout[start : stdout.index("</figure>", start)], name
    for gid in ("torque-limit-1-upper", "joints-limit-1-lower", "tracking-tolerance-position",
                "tracking-settle-position", "path-desired-x", "poles-inset", "poles-splane",
                "roa-boundary-velocity", "roa-samples-stop-scale", "pole-table", "timing"):
        assert f'id="{gid}"' in stdout, gid


def test_full_arm_starts_drawn_out_to_the_boundary(passing):
    """Falsification starts near the certified level (as the gate may give them) are drawn;
    a malformed record is ignored rather than crashing the report."""
    region = passing.evidence["region"]
    theta = np.linspace(0.1, 2 * np.pi - 0.1, 30)
    starts = {
        "theta_rad": theta,
        "position_m": np.zeros(theta.size),
        "velocity": 0.97 * plots._rmrc_boundary(region, theta, "velocity"),
        "family": ["certified_set"] * theta.size,
        "outcome": ["ok"] * (theta.size - 1) + ["counterexample"],
    }
    svg = ET.fromstring(plots.roa_slices(region, passing.evidence["empirical_samples"],
                                         None, "rmrc", 7.0, starts))
    ids = _ids(svg)
    assert {"roa-full-arm-ok-velocity", "roa-full-arm-counterexample-velocity",
            "roa-full-arm-ok-position"} <= ids
    assert f"no counterexample ({theta.size - 1})" in _texts(svg)
    broken = ET.fromstring(plots.roa_slices(region, None, None, "rmrc", 7.0, {"theta_rad": [1]}))
    assert not any(i.startswith("roa-full-arm") for i in _ids(broken))


def test_sweep_axes_show_how_small_a_spread_is():
    """A 0.6 % spread fills about a third of an axis spanning ±1 % of its median."""
    import numpy as np
    from qverify.reports.sweep_html import MIN_SPAN, _spread

    values = np.array([4.7339, 4.7338, 4.7200, np.nan])
    low, high, text = _spread(values)
    median = float(np.nanmedian(values))
    assert high - low >= 2 * MIN_SPAN * median * (1 - 1e-12)
    assert low <= 4.7200 and high >= 4.7339
    assert text == f"spread {100 * (4.7339 - 4.72) / median:.2g} % of the median"
    # A wide spread keeps its own range (with a margin).
    low, high, _ = _spread(np.array([1.0, 3.0]))
    assert low < 1.0 and high > 3.0 and high - low < 2.5


# ------------------------------------------------- the ROA figure: every point where its label says


def _panda_rac_samples(kpo=None):
    """The Panda RAC example's gains, β of (64), envelope and ``||w_d||_M``, sampled directly
    (not through the gate): ``kJo`` is a sampled ``max ||J_o(q)||`` (it only sizes the
    envelope's ``|w~|``); ``kpo`` replaces Kpo (an anisotropic one tells the directions apart)."""
    from qverify.proofs.gain_conditions import check_condition_64
    from qverify.proofs.roa import RacRegion, sample_rac_convergence

    from qverify.gains import RacGains
    from qverify.gate import envelope_of

    config = load_config(ROOT / "examples" / "panda_rac.yaml")
    chain = config.chain
    values = [config.gains[k] for k in ("Kpp", "Kvp", "Kpo", "kv")]
    if kpo is not None:
        values[2] = kpo
    gains = RacGains.from_values(*values)
    w_d_max = config.trajectory.peak_angular_speed().value
    q = np.random.default_rng(0).uniform(chain.lower_limits, chain.upper_limits, (60, chain.dof))
    kjo = max(np.linalg.norm(chain.jacobian(row)[3:], 2) for row in q)
    region = RacRegion(check_condition_64(gains, w_d_max).chosen, gains.Kpo, float(kjo))
    envelope = envelope_of(config)
    empirical = sample_rac_convergence(
        gains, region, envelope, w_d_max, count=900, scale_max=1.2 * region.reach(envelope),
        density="stratified",
    )
    return region, empirical, envelope, plots.error_reach(chain, samples=500)


@pytest.fixture(scope="module")
def panda_rac():
    return _panda_rac_samples()


@pytest.fixture(scope="module")
def anisotropic_rac():
    return _panda_rac_samples(np.diag([9.0, 25.0, 64.0]))


def _artist(figure, gid: str):
    found = [a for axis in figure.axes for a in (*axis.collections, *axis.lines)
             if a.get_gid() == gid]
    return found[0] if found else None


def _drawn(figure, gid: str) -> np.ndarray:
    """The (θ in degrees, height) of a scatter's points, as drawn (no points: 0 rows)."""
    artist = _artist(figure, gid)
    return np.zeros((0, 2)) if artist is None else np.asarray(artist.get_offsets(), float)


def _below_line(figure, gid: str, points: np.ndarray) -> np.ndarray:
    """Whether each point is below the drawn line ``gid`` at its θ (linear interpolation)."""
    x, y = _artist(figure, gid).get_data()
    return points[:, 1] < np.interp(points[:, 0], x, y)


def _on_axis(theta: np.ndarray, axis: np.ndarray, rows: int = 1):
    """``eta~``, ``eps~`` of rotations by θ about a unit axis (one or per row)."""
    return np.cos(theta / 2), np.sin(theta / 2)[:, None] * np.broadcast_to(axis, (rows, 3))


def _check_groups_drawn(figure, empirical, along: str) -> None:
    """Every shown sample of each group is drawn, or counted in the legend as left out."""
    shown = plots._sample_indices(empirical.samples)
    masks = {"certified": empirical.converged & empirical.certified,
             "not-certified": empirical.converged & ~empirical.certified,
             "not-converged": ~empirical.converged}
    for group, mask in masks.items():
        artist = _artist(figure, f"roa-samples-{group}-{along}")
        drawn = 0 if artist is None else len(artist.get_offsets())
        left = 0
        if artist is not None:
            match = re.search(r"; (\d+) below the axis left out\)", artist.get_label())
            left = int(match.group(1)) if match else 0
        assert drawn + left == int(mask[shown].sum()), (group, along)


def test_rmrc_roa_points_sit_where_their_labels_say(passing):
    """On each RMRC slice, a point labelled certified is a slice state with V < 4α at the
    coordinates it is drawn at (V of Section 5.2, recomputed), and one labelled not certified has
    V >= 4α there; each lies on its side of the drawn boundary."""
    from qverify.error_dynamics import rmrc_lyapunov
    from qverify.gate import envelope_of

    evidence = passing.evidence
    region, empirical = evidence["region"], evidence["empirical_samples"]
    figure, _ = plots.roa_figure(
        region, empirical, envelope_of(passing.config), "rmrc",
        passing.certificate["largest_envelope_scale"], evidence.get("falsification_samples"),
        plots.error_reach(passing.config.chain, samples=500),
    )
    try:
        dof = passing.config.chain.dof
        counted = 0
        for along in ("velocity", "position"):
            _check_groups_drawn(figure, empirical, along)
            for group, inside in (("certified", True), ("not-certified", False)):
                points = _drawn(figure, f"roa-samples-{group}-{along}")
                theta, height = np.radians(points[:, 0]), points[:, 1]
                p, v = np.zeros((theta.size, 3)), np.zeros((theta.size, dof))
                if along == "velocity":
                    v[:, 0] = height
                else:
                    p[:, 0] = height / 1000.0
                eta, eps = _on_axis(theta, np.array([0.0, 0.0, 1.0]), theta.size)
                value = rmrc_lyapunov(region.alpha, p, eta, eps, v)
                assert np.all(value < region.level if inside else value >= region.level), (
                    along, group)
                below = _below_line(figure, f"roa-boundary-{along}", points)
                assert np.all(below == inside), (along, group)
                counted += theta.size
        assert counted > 500
    finally:
        plt.close(figure)


@pytest.mark.parametrize("example", ["panda_rac", "anisotropic_rac"])
def test_rac_roa_points_sit_where_their_labels_say(example, request):
    """The RAC's samples are drawn at their projection (θ, |w~|). A point labelled certified has
    a state at those coordinates with V_o < 4 (w~ against eps~ along Kpo's stiffest axis) and lies
    below the dashed projection boundary; one labelled not certified has a state there with
    V_o >= 4 (w~ along eps~ and the softest axis) and lies above the solid curve. The curves
    themselves: just below the solid one every direction is certified, just above the dashed one
    none is (V_o of Section 5.3 recomputed, 400 random directions per point)."""
    from qverify.error_dynamics import rac_orientation_lyapunov

    region, empirical, envelope, reach = request.getfixturevalue(example)
    figure, _ = plots.roa_figure(region, empirical, envelope, "rac", 2.0, None, reach)
    try:
        kpo_inverse = np.linalg.inv(region.Kpo)
        _, vectors = np.linalg.eigh(region.Kpo)
        soft, stiff = vectors[:, 0], vectors[:, -1]

        def v_o(theta, axis, w):
            eta, eps = _on_axis(theta, axis, theta.size)
            return rac_orientation_lyapunov(region.beta, eta, eps, w, kpo_inverse)

        _check_groups_drawn(figure, empirical, "velocity")
        certified = _drawn(figure, "roa-samples-certified-velocity")
        uncertified = _drawn(figure, "roa-samples-not-certified-velocity")
        assert len(certified) > 100 and len(uncertified) > 20
        theta, speed = np.radians(certified[:, 0]), certified[:, 1]
        assert np.all(v_o(theta, stiff, -speed[:, None] * stiff) < region.level)
        assert np.all(_below_line(figure, "roa-shadow-velocity", certified))
        theta, speed = np.radians(uncertified[:, 0]), uncertified[:, 1]
        assert np.all(v_o(theta, soft, speed[:, None] * soft) >= region.level)
        assert not np.any(_below_line(figure, "roa-boundary-velocity", uncertified))
        # With a direction-dependent V_o some certified samples are past the solid curve: the
        # reason the projection's boundary is drawn.
        assert np.any(~_below_line(figure, "roa-boundary-velocity", certified))

        rng = np.random.default_rng(1)
        directions = rng.normal(size=(2, 400, 3))
        directions /= np.linalg.norm(directions, axis=-1, keepdims=True)
        for gid, axis, sign, factor in (("roa-boundary-velocity", soft, 1.0, 0.999),
                                         ("roa-shadow-velocity", stiff, -1.0, 1.001)):
            x, y = _artist(figure, gid).get_data()
            for angle, height in zip(np.radians(x[10:-10:40]), y[10:-10:40], strict=True):
                angles = np.full(400, angle)
                # The curve's own directions put V_o = 4 on it: certified just below, not above.
                witness = v_o(angles[:2], axis, sign * np.outer([0.999, 1.001], axis) * height)
                assert witness[0] < region.level <= witness[1], (gid, angle)
                # Every other direction: certified below the solid curve, nowhere certified
                # above the dashed one.
                values = v_o(angles, directions[0], directions[1] * height * factor)
                if gid == "roa-boundary-velocity":
                    assert np.all(values < region.level), angle
                else:
                    assert np.all(values >= region.level), angle
        words = " ".join(t.get_text() for t in figure.legends[0].get_texts())
        assert "at its (θ, |w~|)" in words and "projection" in words
        assert "below it every state is certified" in words
        assert "above it no state is certified" in words
    finally:
        plt.close(figure)
