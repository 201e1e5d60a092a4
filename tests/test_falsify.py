"""Full-arm falsification (qverify.proofs.falsify): placement against the reference IK, the
Lyapunov monitors against closed forms, planted and real counterexamples, and a counterexample
re-run in Drake."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from qverify.proofs.falsify import _envelope_starts, _place, _Setup, choose_step, falsify
from qverify.proofs.status import Status
from qverify.proofs.suite import ProofInputs, prove

from qverify.config import load_config
from qverify.gains import build_gains
from qverify.gate import envelope_of, run_gate
from qverify.kernels.kinematics import compiled_chain

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _proved(name: str):
    config = load_config(EXAMPLES / name)
    req = config.requirements
    report = prove(
        ProofInputs(
            chain=config.chain, controller=config.controller, gains=config.gains,
            trajectory=config.trajectory, start_q=config.start_q, task=config.task,
            control_rate_hz=req.control_rate_hz, envelope=envelope_of(config),
            min_singularity_margin=req.min_singularity_margin,
            settle_time_s=req.settle_time_s, tolerance_position_m=req.tolerance_position_m,
            tolerance_orientation_deg=req.tolerance_orientation_deg, empirical_samples=0,
        )
    )  # fmt: skip
    gains = build_gains(config.controller, config.task, config.gains, config.chain.dof)
    return config, report.certificate, gains


def _falsify(config, certificate, gains, runs, **overrides):
    req = config.requirements
    settle = req.settle_time_s or config.trajectory.end_time
    options = dict(
        runs=runs,
        horizon_s=max(settle, config.trajectory.end_time) + 1.0,
        tolerance_position_m=req.tolerance_position_m,
        tolerance_orientation_deg=req.tolerance_orientation_deg,
        min_singularity_margin=req.min_singularity_margin,
    )
    options.update(overrides)
    return falsify(
        config.chain, config.controller, gains, config.task, config.trajectory, config.start_q,
        certificate, envelope_of(config), **options,
    )  # fmt: skip


@pytest.fixture(scope="module")
def puma():
    return _proved("puma560_rmrc.yaml")


def test_placement_matches_the_reference_ik(puma):
    """The compiled continuation IK lands where systems.simulation's does (same sheet)."""
    from qverify.systems.simulation import InitialError, initial_state_from_error

    from qverify.gate import _closed_loop_spec

    config, _, gains = puma
    starts = _envelope_starts(envelope_of(config), 5, 6, "pose", np.random.default_rng(3))
    setup = _Setup(
        config.chain, "rmrc", gains, "pose", config.trajectory, config.start_q, None, None,
        None, 1e-3, 1e-3,
    )  # fmt: skip
    q0, q_dot0, residual = _place(setup, starts, compiled_chain(config.chain))
    spec = _closed_loop_spec(config)
    for b in range(5):
        error = InitialError(
            position=starts.p_err[b], orientation_angle=starts.angle[b],
            orientation_axis=starts.axis[b], velocity=starts.joint_velocity_err[b],
        )  # fmt: skip
        q_ref, q_dot_ref = initial_state_from_error(spec, error)
        assert residual[b] < 1e-12
        np.testing.assert_allclose(q0[b], q_ref, atol=1e-10)
        np.testing.assert_allclose(q_dot0[b], q_dot_ref, atol=1e-9)


def test_a_pass_where_the_certificates_hold(puma):
    """From 300 starts no run rises above its certified V(0) e^(-γ t)."""
    config, certificate, gains = puma
    result = _falsify(config, certificate, gains, runs=300)
    check = result.check()
    assert check.status is Status.PASS, check.reason
    assert result.placed["envelope"] > 100 and result.placed["certified_set"] > 10
    assert result.max_relative_rise <= 1e-7
    assert result.max_decay_excess <= 1e-6
    assert "not a proof" in check.reason


def test_the_monitored_v0_is_the_closed_form_of_the_placed_errors(puma):
    """The kernel's V(0) at placed envelope starts equals
    α [2 - 2cos(θ/2) + |p~|²/2] + |v~|²/2 of the errors asked for (placement and monitor
    against the closed form of Section 5.2)."""
    from qverify.kernels.integrate import LyapunovMonitor, simulate_batch

    config, certificate, gains = puma
    starts = _envelope_starts(envelope_of(config), 40, 6, "pose", np.random.default_rng(7))
    setup = _Setup(
        config.chain, "rmrc", gains, "pose", config.trajectory, config.start_q, None, None,
        None, 1e-3, 1e-3,
    )  # fmt: skip
    q0, q_dot0, residual = _place(setup, starts, compiled_chain(config.chain))
    alpha = certificate["roa_alpha"]
    monitor = LyapunovMonitor("rmrc", "pose", invariance_parameter=alpha)
    run = simulate_batch(
        config.chain, "rmrc", gains, config.trajectory, q0, q_dot0, 0.01, 0.01,
        lyapunov=monitor,
    )  # fmt: skip
    expected = alpha * (
        2.0 - 2.0 * np.cos(starts.angle / 2.0) + 0.5 * np.sum(starts.p_err**2, axis=1)
    ) + 0.5 * np.sum(starts.joint_velocity_err**2, axis=1)
    placed = residual < 1e-9
    assert placed.sum() >= 30
    np.testing.assert_allclose(run.v0[placed], expected[placed], rtol=1e-8)


def test_a_planted_false_decay_rate_is_found(puma):
    """A certificate claiming 3x the certified decay rate is refuted by the envelope runs."""
    config, certificate, gains = puma
    bogus = dict(certificate, certified_decay_rate=3.0 * certificate["certified_decay_rate"])
    result = _falsify(config, bogus, gains, runs=60)
    check = result.check()
    assert check.status is Status.FAIL
    assert "certified V(0) e^(-γt)" in check.reason
    first = result.counterexamples[0]
    assert first["family"] == "envelope" and len(first["q0"]) == 6


@pytest.fixture(scope="module")
def wrist_singularity():
    return _proved("puma560_rmrc_wrist_singularity.yaml")


def test_the_wrist_singularity_example_is_refuted_and_drake_agrees(wrist_singularity):
    """The 45° envelope: every proof passes, but envelope starts run into the wrist
    singularity; a Drake run from the reported initial state sees sigma_min fall too."""
    from qverify.systems.simulation import simulate

    from qverify.gate import _closed_loop_spec

    config, certificate, gains = wrist_singularity
    assert certificate["largest_envelope_scale"] > 1.0  # the proofs pass
    result = _falsify(config, certificate, gains, runs=400)
    check = result.check()
    assert check.status is Status.FAIL, check.reason
    example = next(c for c in result.counterexamples if "sigma_min" in c["what"])
    spec = _closed_loop_spec(config)
    run = simulate(
        spec, initial_state=(np.array(example["q0"]), np.array(example["q_dot0"])), duration=1.0
    )
    assert float(np.min(run.sigma_min)) < config.requirements.min_singularity_margin


def test_the_gate_fails_on_a_confirmed_counterexample(wrist_singularity):
    config, _, _ = wrist_singularity
    result = run_gate(replace(config, simulation_runs=1), empirical_samples=0, falsify_runs=400)
    by_id = {c.id: c for c in result.checks}
    # The certificate's pass does not stand on the premise the counterexample contradicts.
    assert by_id["roa_envelope"].status is Status.INCONCLUSIVE
    assert "falsification, which fails" in by_id["roa_envelope"].reason
    assert by_id["falsification"].status is Status.FAIL
    assert result.verdict is Status.FAIL
    assert result.certificate["falsification"]["counterexample_count"] >= 1


def test_no_sim_keeps_the_falsification_and_no_falsify_skips_it(puma):
    config, _, _ = puma
    kept = run_gate(config, simulate=False, empirical_samples=0, falsify_runs=100)
    assert {c.id: c.status for c in kept.checks}["falsification"] is Status.PASS
    dropped = run_gate(config, simulate=False, empirical_samples=0, falsify=False)
    assert {c.id: c.status for c in dropped.checks}["falsification"] is Status.SKIPPED


def test_the_step_puts_segment_boundaries_on_the_grid(puma):
    config, _, gains = puma
    step = choose_step(gains, config.trajectory, 5.5)
    times = [t for extent in config.trajectory.segment_extents() for t in extent[:2]]
    assert all(math.isclose(t / step, round(t / step), abs_tol=1e-6) for t in times)
    assert step * 40.0 <= 1.0  # λ_max h <= 1 with Kv = 40


@pytest.mark.parametrize("name", ["puma560_rac.yaml", "panda_rac.yaml", "rrr_position.yaml"])
def test_rac_and_position_tasks_run_and_hold_their_certificates(name):
    """Every family is placed and judged for the RAC (its certified set is in task-space
    velocity) and for a position task; the certified decay holds on the clean runs."""
    config, certificate, gains = _proved(name)
    result = _falsify(config, certificate, gains, runs=120)
    check = result.check()
    assert check.status is Status.PASS, check.reason
    assert result.runs == 120
    if config.controller == "rac":
        assert result.placed["certified_set"] > 0
    if np.isfinite(result.max_decay_excess):
        assert result.max_decay_excess <= 1e-6


def _variant(name: str, edit) -> tuple:
    """A bundled example with its YAML text edited, proved as :func:`_proved` does."""
    from qverify.config import parse_config

    path = EXAMPLES / name
    config = parse_config(edit(path.read_text()), str(path), path.parent)
    req = config.requirements
    report = prove(
        ProofInputs(
            chain=config.chain, controller=config.controller, gains=config.gains,
            trajectory=config.trajectory, start_q=config.start_q, task=config.task,
            envelope=envelope_of(config), settle_time_s=req.settle_time_s,
            tolerance_position_m=req.tolerance_position_m,
            tolerance_orientation_deg=req.tolerance_orientation_deg, empirical_samples=0,
        )
    )  # fmt: skip
    gains = build_gains(config.controller, config.task, config.gains, config.chain.dof)
    return config, report.certificate, gains


def test_hybrid_lift_starts_near_2pi_settle_the_short_way_without_a_false_fail():
    """With the hybrid lift a start a near-full turn along the lift begins on the sheet the
    switch picks (h = -1); it is judged on settling, not on joints a turn away (review)."""
    def hybrid(text: str) -> str:
        return text.replace("arm: ur5e", "arm: ur5e\norientation_lift: hybrid", 1)

    config, certificate, gains = _variant("ur5e_rmrc.yaml", hybrid)
    assert config.lift == "hybrid"
    result = _falsify(config, certificate, gains, runs=100,
                      hysteresis=config.hysteresis)
    check = result.check()
    assert check.status is Status.PASS, check.reason
    assert result.placed["near_2pi"] > 0 and result.unwound == 0


def test_nothing_to_falsify_is_skipped_and_one_run_is_one_run(puma):
    config, certificate, gains = puma
    position_only = dict(certificate, roa_level=math.inf)
    result = falsify(
        config.chain, config.controller, gains, "position", config.trajectory, config.start_q,
        position_only, None, runs=10, horizon_s=4.0,
    )  # fmt: skip
    assert result.check().status is Status.SKIPPED
    one = _falsify(config, certificate, gains, runs=1)
    assert one.runs == 1


def test_a_horizon_off_the_step_grid_is_rounded_up(puma):
    config, certificate, gains = puma
    result = _falsify(config, certificate, gains, runs=20, horizon_s=5.51234)
    assert result.runs == 20 and result.step_s == 0.01
    assert result.horizon_s == pytest.approx(5.52)
    assert result.check().status is Status.PASS


def test_a_family_the_limits_block_stops_drawing_and_hands_its_runs_on(puma, monkeypatch):
    """Near 2π the PUMA's joint limits place about 1% of the draws: that family stops after
    one draw and its runs go to the certified set, so every requested run is still made."""
    import qverify.proofs.falsify as module

    config, certificate, gains = puma
    drawn: dict[str, list[tuple[int, int]]] = {}
    place = module._place

    def counted(setup, starts, compiled):
        q0, q_dot0, residual = place(setup, starts, compiled)
        placed = int(np.sum(residual < module.PLACEMENT_TOLERANCE))
        drawn.setdefault(starts.family[0], []).append((len(residual), placed))
        return q0, q_dot0, residual

    monkeypatch.setattr(module, "_place", counted)
    result = _falsify(config, certificate, gains, runs=200)
    rounds = drawn["near_2pi"]
    assert len(rounds) == 1 and rounds[0][0] == 40, rounds  # 20% of 200, drawn once
    assert rounds[0][1] < module.PLACEMENT_MIN_RATE * rounds[0][0]
    assert result.runs == 200
    assert result.placed["certified_set"] == 60 + 40 - rounds[0][1]
    assert result.unplaced == sum(n - k for f in drawn.values() for n, k in f)
