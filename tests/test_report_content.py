"""What the report tells an engineer, against independent computations: joint velocities
against their limits, V(t) of every run against V(0) e^(-γt), the region in user units with
every point where its label says, a computed "why, and what to change" for a failing check,
and the chain each pass rests on; checked in headless Chromium."""

from __future__ import annotations

import pathlib
import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from qverify.reports import html as report_html
from qverify.reports import plots

from qverify.config import load_config
from qverify.gate import run_gate
from tests.conftest import chromium_dom

ROOT = pathlib.Path(__file__).parents[1]
SVG = "{http://www.w3.org/2000/svg}"

# The PUMA with a stiff orientation gain and a 30° envelope: at the start the kinematic demand
# Ko·eps~ (40 · sin 15° on the wrist) breaks joint 6's 5.74 rad/s velocity limit.
STIFF_KO = (ROOT / "examples" / "puma560_rmrc.yaml").read_text().replace(
    "Ko: [8, 8, 8]", "Ko: [40, 40, 40]"
).replace(
    "initial_error: {position_m: 0.05, orientation_deg: 20, velocity: 0.2}",
    "initial_error: {position_m: 0.01, orientation_deg: 30, velocity: 0.1}",
)


@pytest.fixture(scope="module")
def stiff_ko(tmp_path_factory):
    path = tmp_path_factory.mktemp("report") / "puma_stiff_ko.yaml"
    path.write_text(STIFF_KO)
    assert "Ko: [40, 40, 40]" in STIFF_KO and "orientation_deg: 30" in STIFF_KO
    result = run_gate(load_config(path), simulate=True, empirical_samples=300, falsify_runs=8)
    return result, report_html.render(result)


def _figure(text: str, name: str) -> ET.Element:
    match = re.search(rf'<figure id="fig-{name}">(.*?)</figure>', text, re.S)
    assert match, name
    return ET.fromstring(match.group(1))


def _texts(svg: ET.Element) -> str:
    return " ".join("".join(e.itertext()) for e in svg.iter(f"{SVG}text"))


def _ids(svg: ET.Element) -> set[str]:
    return {e.get("id") for e in svg.iter() if e.get("id")}


def test_joint_velocities_against_their_limits(stiff_ko):
    result, text = stiff_ko
    chain = result.config.chain
    runs = result.evidence["simulation_runs"]
    svg = _figure(text, "velocities")
    ids = _ids(svg)
    for i in range(1, chain.dof + 1):
        assert {f"velocities-limit-{i}-upper", f"velocities-limit-{i}-lower",
                f"velocities-peak-{i}"} <= ids
    words = _texts(svg)
    motions = [run.q_dot for run in runs] + [result.evidence["path_q_dot"]]
    for i, limit in enumerate(chain.velocity_limits):
        peak = max(float(np.max(np.abs(q_dot[:, i]))) for q_dot in motions)
        assert f"peak {peak:.3g} rad/s ({100 * peak / limit:.0f}%)" in words, i
    # joint 6 breaks its limit: the figure says so, the positions' figure cannot.
    peak6 = max(float(np.max(np.abs(run.q_dot[:, 5]))) for run in runs)
    assert peak6 > chain.velocity_limits[5]


def test_velocity_terms_of_eq_50_add_up_to_the_logged_joint_velocity(stiff_ko):
    """The decomposition the remedy uses reproduces each run's logged q_dot (its -v~ term is
    v~ recomputed from the law, so the residual compares the law with Drake's log)."""
    result, _ = stiff_ko
    gains = result.evidence["gains_object"]
    for run in result.evidence["simulation_runs"]:
        for k in (0, len(run.t) // 3):
            terms = report_html.velocity_demand(result.config, gains, run.q[k], run.q_dot[k],
                                                float(run.t[k]), float(run.lift_sign[k]))
            assert np.allclose(sum(terms.values()), run.q_dot[k], atol=1e-9)
            # The law's v~ against the v~ Drake logged (the same error, two computations).
            assert np.allclose(-terms["-v~"], run.v_err[k], atol=1e-6 * (1 + np.abs(
                run.v_err[k]).max()))


def test_failing_velocity_limit_says_why_and_by_how_much(stiff_ko):
    result, text = stiff_ko
    by_id = {c.id: c for c in result.checks}
    assert by_id["joint_limits"].status.value == "fail"
    remedy = report_html.what_to_change(result)["joint_limits"]
    assert "driven by the Ko eps~ term" in remedy
    match = re.search(r"scale Kp and Ko by ([0-9.]+) \(Ko 40 → ([0-9.]+)\)", remedy)
    assert match, remedy
    factor = float(match.group(1))
    assert float(match.group(2)) == pytest.approx(40 * factor, rel=2e-3)
    # Independently: at the worst sample, Ko scaled by the factor puts joint 6 on its limit.
    record = next(r for r in by_id["joint_limits"].details["runs"] if r["violated"])
    run = result.evidence["simulation_runs"][record["run"] - 1]
    k = int(np.argmin(np.abs(run.t - record["time"])))
    gains = result.evidence["gains_object"]
    i = result.config.chain.joint_names.index(record["joint"])
    terms = report_html.velocity_demand(result.config, gains, run.q[k], run.q_dot[k],
                                        float(run.t[k]), float(run.lift_sign[k]))
    scaled = (terms["feedforward"][i] + terms["-v~"][i]
              + factor * (terms["Kp p~"][i] + terms["Ko eps~"][i]))
    assert abs(scaled) == pytest.approx(abs(record["limit"]), rel=2e-3)
    assert 'data-remedy="joint_limits"' in text


def test_decay_figure_rebuilds_v_from_the_runs(stiff_ko):
    result, text = stiff_ko
    cert = result.certificate
    runs = result.evidence["simulation_runs"]
    alpha = cert["decay_parameter"]
    for run in runs:
        v = plots.run_lyapunov(run, "rmrc", "pose", alpha)
        # Independent form: α (2 - 2 η~) + α |p~|²/2 + |v~|²/2, since |ε~|² + η~² = 1.
        h = run.lift_sign
        independent = alpha * (2 - 2 * h * run.eta_err + 0.5 * np.sum(run.p_err**2, axis=1)) \
            + 0.5 * np.sum(run.v_err**2, axis=1)
        assert np.allclose(v, independent, rtol=1e-9, atol=1e-12)
    svg = _figure(text, "decay")
    ids = _ids(svg)
    assert {"decay-envelope-bound", "decay-target", "decay-settle"} <= ids
    assert {f"decay-run-{k}" for k in range(1, len(runs) + 1)} <= ids
    words = _texts(svg)
    assert f"proved settle time {cert['proved_settle_time_s']:.3g} s" in words
    assert f"γ = {cert['certified_decay_rate']:.4g} 1/s" in words
    target = {c.id: c for c in result.checks}["settle_time"].details["target_level"]
    assert f"V = {target:.3g}" in words


def test_roa_points_are_inside_the_boundary_exactly_when_certified(stiff_ko):
    """On the RMRC's slices each sample sits at the coordinate with its own V, so its height
    is below the drawn boundary at its θ exactly when the certified flag says so."""
    result, text = stiff_ko
    region, samples = result.evidence["region"], result.evidence["empirical_samples"]
    for along in ("velocity", "position"):
        boundary = plots._rmrc_boundary(region, samples.theta, along)
        if along == "velocity":
            height = np.sqrt(samples.velocity**2 + region.alpha * samples.position**2)
        else:
            height = np.sqrt(samples.position**2 + samples.velocity**2 / region.alpha)
        clear = np.abs(height - boundary) > 1e-9 * (1 + boundary)
        assert np.array_equal((height < boundary)[clear], samples.certified[clear]), along
    words = _texts(_figure(text, "roa"))
    assert "reduced model" in words and "(mm)" in words and "(deg)" in words
    reach = plots.error_reach(result.config.chain)
    assert reach["velocity"] == pytest.approx(
        2 * np.linalg.norm(result.config.chain.velocity_limits)
    )


def test_assumption_chain_shows_how_each_premise_stands(stiff_ko):
    result, text = stiff_ko
    section = re.search(r'<section id="assumptions">(.*?)</section>', text, re.S).group(1)
    for check in result.checks:
        for record in check.details.get("rests_on", ()):
            row = re.search(
                rf'<tr data-check="{check.id}" data-premise="{record["name"]}" '
                rf'data-state="{record["state"]}">(.*?)</tr>', section, re.S)
            assert row, (check.id, record["name"])
            if record["state"] == "covered":
                assert f"covered by <code>{record['by']}</code> ({record['kind']}" in row.group(1)
            if record["state"] in ("open", "check_failed") and record.get("closes"):
                assert "closes it" in row.group(1)


def test_report_content_in_headless_chromium(stiff_ko, tmp_path):
    _, text = stiff_ko
    page = tmp_path / "report.html"
    page.write_text(text, encoding="utf-8")
    dom, console = chromium_dom(page, tmp_path / "profile")
    assert not [line for line in console if "rror" in line], console
    for gid in ("fig-velocities", "velocities-limit-6-upper", "fig-decay", "decay-settle",
                "decay-envelope-bound", "roa-boundary-position", "assumptions"):
        assert f'id="{gid}"' in dom, gid
    assert 'data-remedy="joint_limits"' in dom


def test_sampled_data_failure_names_the_rate_it_needs():
    """The too-stiff PUMA at 500 Hz: the line gives the check's own lowest stable rate."""
    result = run_gate(load_config(ROOT / "examples" / "puma560_rmrc_too_stiff.yaml"),
                      simulate=False, empirical_samples=0, falsify=False)
    check = {c.id: c for c in result.checks}["sampled_data"]
    assert check.status.value == "fail"
    lowest = check.details["lowest_stable_rate_hz"]
    remedy = report_html.what_to_change(result)["sampled_data"]
    assert f"control_rate_hz ≥ {int(np.ceil(lowest))} Hz" in remedy
    assert f"{check.details['spectral_radius']:.4g} > 1" in remedy
