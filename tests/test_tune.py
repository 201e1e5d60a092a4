"""Tune: the balanced objective (torque and sampled-data margins besides envelope and decay),
its terms per point, and a tuned gains.yaml that differs from its source only in the tuned
values."""

from __future__ import annotations

import difflib
import math
import os
import pathlib

import numpy as np
import pytest
import yaml

import qverify.sweep as sweep_module
from qverify.cli import main
from qverify.config import ConfigError, apply_overrides, load_config, parse_config
from qverify.gains import TASK_GAINS
from qverify.sweep import (
    DEFAULT_TIE_TOLERANCE,
    OBJECTIVES,
    SweepTable,
    balanced_score,
    best_row,
    edge_axes,
    evaluate_point,
    objective_terms,
    parse_grid,
    relative_improvement,
    tune,
    tuned_yaml_text,
    write_tuned_yaml,
)

ROOT = pathlib.Path(__file__).parents[1]
EXAMPLES = ROOT / "examples"
PUMA = EXAMPLES / "puma560_rmrc.yaml"


def _row(kv, scale, rate, peak, lowest=24.0, control_rate=1000.0, verdict="pass"):
    """A sweep row as evaluate_point writes it, with the figures the objectives read."""
    row = {
        "gains.Kv": kv,
        "verdict": verdict,
        "largest_envelope_scale": scale,
        "certified_decay_rate": rate,
        "decay_margin": rate / 2,
        "peak_torque_ratio": peak,
        "torque_margin": None if peak is None else 1.0 - peak,
        "lowest_stable_rate_hz": lowest,
        "rate_margin": 1.0 - lowest / control_rate,
    }
    row["balanced"] = balanced_score(row)
    return row


def _tune_on(monkeypatch, rows, objective, incumbent=None, grid="gains.Kv=1:2:2", **options):
    """tune() over a fixed table (the ranking alone, no gate runs; no tie tolerance unless
    given). The PUMA file's Kv is 40: a row at Kv = 40 is the incumbent; without one, the
    current gains evaluate as ``incumbent`` (an error row, i.e. none, by default)."""
    table = SweepTable(["gains.Kv"], rows, 0.0, "local", 1)
    monkeypatch.setattr(sweep_module, "run_sweep", lambda *args, **kwargs: table)
    evaluated = []

    def evaluate(text, file, base, overrides, *args):
        evaluated.append(overrides)
        return dict(incumbent) if incumbent is not None else {"verdict": "error"}

    monkeypatch.setattr(sweep_module, "evaluate_point", evaluate)
    options.setdefault("tie_tolerance", 0.0)
    best = tune(PUMA, [parse_grid(grid)], objective, **options)[1]
    on_grid = any(r["gains.Kv"] == 40.0 for r in rows if r["verdict"] != "error")
    assert evaluated == ([] if on_grid else [{}])  # the current gains run once, off the grid
    return best


def test_objective_terms_are_the_logarithms_of_the_documented_factors():
    row = _row(40.0, scale=2.0, rate=3.0, peak=0.75, lowest=20.0)
    terms = objective_terms(row)
    assert terms == pytest.approx(
        {"envelope": math.log(2.0), "decay": math.log(3.0), "torque": math.log(0.25),
         "sampled": math.log(0.98)}
    )
    assert balanced_score(row) == pytest.approx(math.log(2.0 * 3.0 * 0.25 * 0.98))
    # An infinite (global) envelope counts as 1e6; a margin at zero is -inf; no figure, no term.
    capped = objective_terms({**row, "largest_envelope_scale": math.inf, "torque_margin": 0.0})
    assert capped["envelope"] == pytest.approx(math.log(1e6)) and capped["torque"] == -math.inf
    assert objective_terms({**row, "torque_margin": None})["torque"] is None
    weighted = balanced_score(row, {"torque": 2.0, "sampled": 0.0})
    assert weighted == pytest.approx(math.log(2.0) + math.log(3.0) + 2 * math.log(0.25))


def test_balanced_keeps_the_torque_margin_that_envelope_gives_away(monkeypatch):
    """The issue's case: +0.4 % envelope for a torque peak from 74 % to 88 %."""
    rows = [_row(40.0, 7.20, 7.53, 0.74), _row(50.0, 7.2288, 7.55, 0.88, lowest=30.0)]
    assert _tune_on(monkeypatch, rows, "envelope")["gains.Kv"] == 50.0
    best = _tune_on(monkeypatch, rows, "balanced")
    assert best["gains.Kv"] == 40.0 and best["objective"] == "balanced"
    assert best["objective_terms"]["torque"] == pytest.approx(math.log(0.26))
    assert sum(best["objective_terms"].values()) == pytest.approx(best["balanced"])
    # With the torque weighed at zero the larger envelope and decay win again.
    zero = _tune_on(monkeypatch, rows, "balanced", weights={"torque": 0.0})
    assert zero["gains.Kv"] == 50.0 and zero["objective_terms"]["torque"] == 0.0


def test_a_point_without_a_torque_figure_ranks_below_a_measured_one(monkeypatch):
    rows = [_row(40.0, 7.2, 7.5, 0.9), _row(50.0, 9.0, 9.0, None), _row(60.0, 99.0, 99.0, 0.1,
                                                                       verdict="fail")]
    assert _tune_on(monkeypatch, rows, "balanced")["gains.Kv"] == 40.0
    only_unmeasured = [_row(40.0, 7.2, 7.5, None), _row(50.0, 9.0, 9.0, None)]
    best = _tune_on(monkeypatch, only_unmeasured, "balanced")
    assert best["gains.Kv"] == 50.0 and best["objective_terms"]["torque"] is None


def _product(row):
    """The balanced objective's product of factors, from the columns (not from its log)."""
    factors = [row["largest_envelope_scale"], row["certified_decay_rate"], row["rate_margin"]]
    if row["torque_margin"] is not None:
        factors.append(row["torque_margin"])
    return math.prod(factors)


def test_relative_improvement_is_that_of_the_ranked_quantity():
    a, b = _row(40.0, 7.2, 7.5, 0.7), _row(50.0, 7.3, 7.4, 0.72, lowest=30.0)
    assert relative_improvement("balanced", b, a) == pytest.approx(_product(b) / _product(a) - 1)
    assert relative_improvement("envelope", b, a) == pytest.approx(7.3 / 7.2 - 1)
    assert relative_improvement("decay", b, a) == pytest.approx(7.4 / 7.5 - 1)
    assert relative_improvement("envelope", a, a) == 0.0
    infinite = {**a, "largest_envelope_scale": math.inf}
    assert relative_improvement("envelope", infinite, dict(infinite)) == 0.0
    assert relative_improvement("envelope", infinite, a) == math.inf


def test_the_issues_case_keeps_the_current_gains_within_the_tie_tolerance(monkeypatch):
    """``tune --grid gains.Kv=20:80:4 --no-sim`` on the PUMA: Kv = 20 scored 4.7339 against
    the current Kv = 40's 4.7338 (a product of factors larger by 0.0074 %): the incumbent
    stays, and the best grid point, at the grid's lowest Kv, is flagged as on its edge."""
    rows = [_row(20.0, 14.8134, 7.7871, None, lowest=14.0),
            _row(40.0, 14.8746, 7.8339, None, lowest=24.0),
            _row(60.0, 14.8954, 7.8533, None, lowest=34.0),
            _row(80.0, 14.9059, 7.8646, None, lowest=44.0, verdict="inconclusive")]  # fmt: skip
    ratio = _product(rows[0]) / _product(rows[1]) - 1
    assert 0 < ratio < DEFAULT_TIE_TOLERANCE  # the figures are a tie at the default
    grid = "gains.Kv=20:80:4"
    kept = _tune_on(monkeypatch, [dict(r) for r in rows], "balanced", grid=grid,
                    tie_tolerance=DEFAULT_TIE_TOLERANCE)  # fmt: skip
    assert kept["kept_incumbent"] and kept["gains.Kv"] == 40.0
    assert kept["improvement"] == pytest.approx(ratio)
    assert kept["grid_best"]["gains.Kv"] == 20.0
    assert kept["grid_best"]["edges"] == [("gains.Kv", 20.0, "lowest")]
    # Without a tolerance the noise wins, as before; a tolerance below the gain lets it win.
    for tolerance in (0.0, ratio / 2):
        moved = _tune_on(monkeypatch, [dict(r) for r in rows], "balanced", grid=grid,
                         tie_tolerance=tolerance)  # fmt: skip
        assert not moved["kept_incumbent"] and moved["gains.Kv"] == 20.0
    # A real gain (1 % on the envelope) beats the default tolerance.
    better = [dict(r) for r in rows]
    better[2] = _row(60.0, 14.8746 * 1.01, 7.8339, None, lowest=24.0)
    best = _tune_on(monkeypatch, better, "balanced", grid=grid,
                    tie_tolerance=DEFAULT_TIE_TOLERANCE)  # fmt: skip
    assert best["gains.Kv"] == 60.0 and not best["kept_incumbent"]
    assert best["improvement"] == pytest.approx(0.01)
    assert best["grid_best"]["edges"] == []  # 60 lies inside 20..80


def test_current_gains_off_the_grid_are_evaluated_and_can_win(monkeypatch):
    rows = [_row(30.0, 7.2, 7.5, None), _row(50.0, 7.201, 7.5, None)]
    incumbent = _row(40.0, 7.2, 7.5, None)
    incumbent.pop("gains.Kv")  # an evaluation of the file as it is has no override columns
    best = _tune_on(monkeypatch, rows, "envelope", incumbent=incumbent, grid="gains.Kv=30:50:2",
                    tie_tolerance=DEFAULT_TIE_TOLERANCE)  # fmt: skip
    assert best["kept_incumbent"] and "gains.Kv" not in best
    assert best["improvement"] == pytest.approx(7.201 / 7.2 - 1)
    # No passing grid point: the current gains, if they pass, are kept.
    failing = [_row(30.0, 7.2, 7.5, None, verdict="fail")]
    kept = _tune_on(monkeypatch, failing, "envelope", incumbent=incumbent, grid="gains.Kv=30:50:2")
    assert kept["kept_incumbent"] and kept["grid_best"] is None


def test_edge_axes_name_the_side_of_each_axis():
    axes = [parse_grid("gains.Kv=20:80:4"), parse_grid("gains.Kp=1:4:4:log"),
            parse_grid("gains.Ko=8:8:1")]  # fmt: skip
    kp = axes[1].values
    assert edge_axes({"gains.Kv": 40.0, "gains.Kp": kp[1], "gains.Ko": 8.0}, axes) == []
    assert edge_axes({"gains.Kv": 80.0, "gains.Kp": kp[0], "gains.Ko": 8.0}, axes) == [
        ("gains.Kv", 80.0, "highest"), ("gains.Kp", 1.0, "lowest")
    ]  # a one-value axis has no edge to warn about


def test_tie_tolerance_is_validated():
    for bad in (-1e-3, 1.5, math.nan, math.inf, True, "0.1"):
        with pytest.raises(ConfigError, match="--tie-tolerance"):
            best_row([_row(40.0, 7.2, 7.5, None)], tie_tolerance=bad)
    assert main(["tune", str(PUMA), "--grid", "gains.Kv=20:40:2", "-o", "x.yaml",
                 "--tie-tolerance", "-0.5"]) == 2  # fmt: skip


def test_cli_keeps_the_file_byte_for_byte_and_warns_on_the_edge(monkeypatch, tmp_path, capsys):
    rows = [_row(20.0, 14.8134, 7.7871, None, lowest=14.0),
            _row(40.0, 14.8746, 7.8339, None, lowest=24.0)]  # fmt: skip
    table = SweepTable(["gains.Kv"], rows, 0.0, "local", 1)
    monkeypatch.setattr(sweep_module, "run_sweep", lambda *args, **kwargs: table)
    source = tmp_path / "gains.yaml"
    source.write_bytes(PUMA.read_bytes().replace(b"\n", b"\r\n"))  # CRLF kept as it was
    output = tmp_path / "tuned.yaml"
    argv = ["tune", str(source), "--grid", "gains.Kv=20:40:2", "--no-sim", "--executor",
            "local", "-o", str(output)]  # fmt: skip
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert output.read_bytes() == source.read_bytes()
    ratio = _product(rows[0]) / _product(rows[1]) - 1
    assert f"beats them by {100 * ratio:.2g} %" in captured.out
    assert "kept the current gains" in captured.out and "tie tolerance 0.1 %" in captured.out
    assert "grid's edge: gains.Kv = 20 is the lowest value swept" in captured.err
    assert main([*argv, "--tie-tolerance", "0"]) == 0
    assert yaml.safe_load(output.read_text())["gains"]["Kv"] == 20.0
    assert "best point {'gains.Kv': 20.0}" in capsys.readouterr().out


def test_objective_and_weights_are_validated():
    with pytest.raises(ConfigError, match="--objective.*expected one of"):
        tune(PUMA, [parse_grid("gains.Kv=30:40:2")], "margin", progress=None)
    for weights, key in (({"torq": 1.0}, "weights"), ({"torque": -1.0}, "weights.torque"),
                         ({"decay": math.nan}, "weights.decay")):
        with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
            tune(PUMA, [parse_grid("gains.Kv=30:40:2")], weights=weights, progress=None)


@pytest.fixture(scope="module")
def no_sim_table():
    """A real two-key sweep without simulation: 4 gate runs."""
    axes = [parse_grid("gains.Kv=20:60:2"), parse_grid("gains.Ko=4:12:2")]
    return sweep_module.run_sweep(PUMA, axes, executor="local", simulate=False, progress=None)


@pytest.mark.parametrize("objective", sorted(OBJECTIVES))
def test_each_objective_picks_the_best_passing_point_of_a_real_sweep(
    monkeypatch, no_sim_table, objective
):
    rows = no_sim_table.rows
    assert all(r["verdict"] == "pass" and r["torque_margin"] is None for r in rows)
    # The balanced score recomputed here from the columns, without simulation: no torque term.
    for r in rows:
        expected = math.log(r["largest_envelope_scale"]) + math.log(r["certified_decay_rate"])
        expected += math.log(1.0 - r["lowest_stable_rate_hz"] / 1000.0)
        assert r["balanced"] == pytest.approx(expected)
    best = _tune_on(monkeypatch, [dict(r) for r in rows], objective)
    column = OBJECTIVES[objective][0]
    top = max(r[column] for r in rows)
    ties = [r for r in rows if r[column] == top]
    assert best[column] == top
    assert best["certified_decay_rate"] == max(r["certified_decay_rate"] for r in ties)


def test_rate_margin_is_the_distance_to_the_lowest_stable_rate(no_sim_table):
    """Just above f_min the sampled loop is stable, just below it is not; the margin at the
    file's 1 kHz is 1 - f_min / 1 kHz."""
    row = no_sim_table.rows[-1]
    lowest = row["lowest_stable_rate_hz"]
    assert row["rate_margin"] == pytest.approx(1.0 - lowest / 1000.0)
    text, point = PUMA.read_text(), {"gains.Kv": row["gains.Kv"], "gains.Ko": row["gains.Ko"]}
    for factor, status in ((1.01, "pass"), (0.99, "fail")):
        near = {**point, "requirements.control_rate_hz": lowest * factor}
        result = evaluate_point(text, str(PUMA), str(EXAMPLES), near, False, 0)
        assert result["sampled_data"] == status
        assert result["rate_margin"] == pytest.approx(1.0 - 1.0 / factor, rel=1e-6)
        assert (result["spectral_radius"] < 1.0) == (status == "pass")


def test_with_simulation_the_torque_margin_is_measured_and_balanced_keeps_it():
    """Kv = 30 and 50 on the PUMA example with Drake runs: every check but the full-arm
    falsification (cut to one run here for time, which leaves it inconclusive) passes at both;
    the envelope objective takes 50 (a larger envelope, a higher torque peak), the balanced
    one 30."""
    text = PUMA.read_text()
    rows = {}
    for kv in (30.0, 50.0):
        row = evaluate_point(text, str(PUMA), str(EXAMPLES), {"gains.Kv": kv}, True, 0, 1)
        others = {c: s for c, s in row["checks"].items() if c != "falsification"}
        assert set(others.values()) <= {"pass", "skipped"} and others["torque_limits"] == "pass"
        assert row["torque_margin"] == pytest.approx(1.0 - row["peak_torque_ratio"])
        assert 0.0 < row["torque_margin"] < 1.0
        rows[kv] = {**row, "verdict": "pass"}
    assert rows[50.0]["largest_envelope_scale"] > rows[30.0]["largest_envelope_scale"]
    assert rows[50.0]["peak_torque_ratio"] > rows[30.0]["peak_torque_ratio"]
    assert best_row(list(rows.values()), "envelope")["gains.Kv"] == 50.0
    best = best_row(list(rows.values()), "balanced")
    assert best["gains.Kv"] == 30.0
    assert best["objective_terms"]["torque"] == pytest.approx(
        math.log(rows[30.0]["torque_margin"])
    )


# The tuned YAML.

LAID_OUT = """\
# PUMA 560, laid out by hand: comments, odd indentation, an anchor and blank lines.
arm: puma560          # bundled
end_effector: 'link6'
controller: rmrc

gains:
    Kp: &stiff 8      # position gain; Ko's middle entry shares it
    Ko:               # a block list
      - 8
      - *stiff   # the anchor's other use
      - 8
    Kv: [40, 40, 40,   40, 40, 40]   # a flow list, odd spacing
trajectory:
  start_q: qn
  interpolation: slerp
  time_law: quintic
  waypoints:
      - delta_position: [0.0, 0.10, -0.05]   # base frame, m
        delta_orientation: {axis_angle_deg: [0, 0, 1, 30]}
        duration: 2.0
requirements:
  initial_error: {position_m: 0.05, orientation_deg: 45, velocity: 0.5}
  control_rate_hz: 1000     # Hz
  settle_time_s: 4.5
  tolerance: {position_m: 0.001, orientation_deg: 0.1}
"""

LAID_OUT_TUNED = """\
# PUMA 560, laid out by hand: comments, odd indentation, an anchor and blank lines.
arm: puma560          # bundled
end_effector: 'link6'
controller: rmrc

gains:
    Kp: 12.5      # position gain; Ko's middle entry shares it
    Ko:               # a block list
      - 8
      - &stiff 8   # the anchor's other use
      - 8
    Kv: [30.0, 30.0, 30.0,   30.0, 30.0, 30.0]   # a flow list, odd spacing
trajectory:
  start_q: qn
  interpolation: slerp
  time_law: quintic
  waypoints:
      - delta_position: [0.0, 0.10, -0.05]   # base frame, m
        delta_orientation: {axis_angle_deg: [0, 0, 1, 30]}
        duration: 2.0
requirements:
  initial_error: {position_m: 0.05, orientation_deg: 45, velocity: 0.5}
  control_rate_hz: 2000.0     # Hz
  settle_time_s: 4.5
  tolerance: {position_m: 0.001, orientation_deg: 0.1}
"""


def _body(text: str) -> str:
    """The tuned text without its header comment."""
    lines = text.splitlines(keepends=True)
    assert lines[0].startswith("# Tuned by `qverify tune` from ")
    assert lines[1].startswith("# Tuned values: ")
    return "".join(lines[2:])


def _expected_gains(text, file, point):
    return apply_overrides(parse_config(text, file, EXAMPLES), point).gains


def test_tuned_yaml_changes_only_the_tuned_values_byte_for_byte():
    point = {"gains.Kp": 12.5, "gains.Kv": 30.0, "requirements.control_rate_hz": 2000.0}
    tuned = tuned_yaml_text(LAID_OUT, "laid_out.yaml", point, list(point))
    assert _body(tuned) == LAID_OUT_TUNED
    assert "gains.Kp = 12.5, gains.Kv = 30.0, requirements.control_rate_hz = 2000.0" in tuned
    config = parse_config(tuned, "tuned.yaml", EXAMPLES)
    for name, value in _expected_gains(LAID_OUT, "laid_out.yaml", point).items():
        np.testing.assert_array_equal(config.gains[name], value)
    np.testing.assert_array_equal(config.gains["Ko"], 8.0 * np.eye(3))  # the anchor moved
    assert config.requirements.control_rate_hz == 2000.0


def test_tuned_yaml_matrix_merge_and_missing_keys():
    text = (
        "arm: puma560\ncontroller: rmrc\ngains:\n"
        "  <<: {Kp: 8}          # a merge\n"
        "  Ko: [[8, 0, 0], [0, 8, 0], [0, 0, 8]]  # a full matrix\n"
        "  Kv: 40\n"
        + LAID_OUT[LAID_OUT.index("trajectory:") : LAID_OUT.index("requirements:")]
    )
    point = {"gains.Kp": 9.0, "gains.Ko": 6.0, "requirements.control_rate_hz": 500.0}
    body = _body(tuned_yaml_text(text, "m.yaml", point, list(point)))
    expected = text.replace(
        "[[8, 0, 0], [0, 8, 0], [0, 0, 8]]", "[[6.0, 0.0, 0.0], [0.0, 6.0, 0.0], [0.0, 0.0, 6.0]]"
    ).replace("  Kv: 40\n", "  Kv: 40\n  Kp: 9.0\n")
    expected = expected[:-1] + "\nrequirements: {control_rate_hz: 500.0}\n"
    assert body == expected
    config = parse_config(body, "m.yaml", EXAMPLES)
    np.testing.assert_array_equal(config.gains["Kp"], 9.0 * np.eye(3))
    np.testing.assert_array_equal(config.gains["Ko"], 6.0 * np.eye(3))
    assert config.requirements.control_rate_hz == 500.0


@pytest.mark.parametrize("example", sorted(p.name for p in EXAMPLES.glob("*.yaml")))
def test_every_example_keeps_its_text_outside_the_tuned_value(example):
    path = EXAMPLES / example
    text = path.read_text()
    config = load_config(path)
    written = yaml.safe_load(text)["gains"]
    name = next(n for n in TASK_GAINS[(config.controller, config.task)] if n in written)
    value = 1.5 * float(np.min(np.linalg.eigvalsh(np.atleast_2d(config.gains[name]))))
    point = {f"gains.{name}": value}
    output = EXAMPLES / "tuned.yaml"  # beside the source: nothing but the value changes
    body = _body(tuned_yaml_text(text, path, point, list(point), output=output))
    before, after = text.splitlines(), body.splitlines()
    changed = [
        op for op in difflib.SequenceMatcher(None, before, after, autojunk=False).get_opcodes()
        if op[0] != "equal"
    ]
    assert len(changed) == 1 and changed[0][0] == "replace"
    old, new = before[changed[0][1] : changed[0][2]], after[changed[0][3] : changed[0][4]]
    assert len(old) == len(new) == 1 and old[0].split(":")[0] == new[0].split(":")[0]
    assert old[0].lstrip().startswith(f"{name}:")
    assert config.gains[name].ndim == 0 or _number(value) in new[0]
    retuned = parse_config(body, str(path), path.parent)
    for gain, expected in apply_overrides(config, point).gains.items():
        np.testing.assert_array_equal(retuned.gains[gain], expected)


def _number(value: float) -> str:
    return repr(float(value))


def test_a_relative_urdf_path_follows_the_output_folder(tmp_path):
    source = EXAMPLES / "rrr_position.yaml"
    text = source.read_text()
    urdf = (EXAMPLES / "urdf" / "rrr_position_arm.urdf").resolve()
    elsewhere = tmp_path / "tuned" / "rrr.yaml"
    elsewhere.parent.mkdir()
    written = write_tuned_yaml(source, {"gains.Kv": 30.0}, ["gains.Kv"], elsewhere)
    arm = yaml.safe_load(written.read_text())["arm"]
    assert not os.path.isabs(arm) and (elsewhere.parent / arm).resolve() == urdf
    assert "arm: the URDF path" in written.read_text()
    assert load_config(written).gains["Kv"][0, 0] == 30.0
    # Without an output the path becomes absolute (the old behaviour); beside it, unchanged.
    absolute = tuned_yaml_text(text, source, {"gains.Kv": 30.0}, ["gains.Kv"])
    assert yaml.safe_load(absolute)["arm"] == str(urdf)
    beside = tuned_yaml_text(text, source, {"gains.Kv": 30.0}, ["gains.Kv"], output=source)
    assert "arm: urdf/rrr_position_arm.urdf\n" in beside


def test_small_and_large_values_are_written_as_yaml_floats():
    for value in (1e-05, 2.5e20, 0.1, 40.0):
        tuned = tuned_yaml_text(PUMA.read_text(), PUMA, {"gains.Kp": value}, ["gains.Kp"])
        assert yaml.safe_load(tuned)["gains"]["Kp"] == value


def test_a_key_added_to_a_flow_mapping_stays_in_it():
    trajectory = LAID_OUT[LAID_OUT.index("trajectory:") :]
    for gains, tuned in (
        ("{Kpp: 40, Kvp: 12, Kpo: 40, kv: 12}", "{Kpp: 40, Kvp: 12, Kpo: 40, kv: 12, Kn: 2.5}"),
        ("{Kpp: 40, Kvp: 12, Kpo: 40, kv: 12,}", "{Kpp: 40, Kvp: 12, Kpo: 40, kv: 12, Kn: 2.5}"),
    ):
        # a position task leaves the 6-joint PUMA 3 joints of self-motion, where Kn acts
        text = f"arm: puma560\ncontroller: rac\ntask: position\ngains: {gains}\n{trajectory}"
        body = _body(tuned_yaml_text(text, "rac.yaml", {"gains.Kn": 2.5}, ["gains.Kn"]))
        assert body == text.replace(gains, tuned)
        np.testing.assert_array_equal(
            parse_config(body, "rac.yaml", EXAMPLES).gains["Kn"], 2.5 * np.eye(6)
        )
