"""Planted faults for the falsification's verdict logic (tracker issue 22).

Each test plants a fault the falsification must see (or must not count), drives
``qverify.proofs.falsify`` into the branch that judges it, and asserts the verdict and the
counterexample. The planted figures come from an independent computation: the numpy
reference law (:func:`qverify.control_laws.rmrc_control`) and the compiled RNEA for the
torque, numpy's SVD of the numpy Jacobian for ``sigma_min``, Drake's placement
(:func:`qverify.systems.simulation.initial_state_from_error`) for a start's joint speed.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import replace

import numpy as np
import pytest
from qverify.proofs import falsify as falsify_module
from qverify.proofs.roa import Envelope
from qverify.proofs.status import Status

from qverify.config import parse_config
from qverify.control_laws import DesiredSample, rmrc_control
from qverify.gains import build_gains
from qverify.gate import envelope_of
from qverify.kernels.control import task_range
from qverify.kernels.dynamics import compiled_dynamics
from qverify.kernels.integrate import desired_grid, simulate_batch
from tests.test_falsify import EXAMPLES, _falsify, _proved


@pytest.fixture(scope="module")
def puma():
    return _proved("puma560_rmrc.yaml")


def _with_limits(config, *, effort=None, velocity=None):
    """``config`` on a copy of its arm whose effort or velocity limits are replaced."""
    joints = list(config.chain.joints)
    for i, joint in enumerate(joints):
        changes = {}
        if effort is not None:
            changes["effort"] = float(effort[i])
        if velocity is not None:
            changes["velocity"] = float(velocity[i])
        joints[i] = replace(joint, **changes)
    chain = replace(config.chain, joints=joints, named_poses=dict(config.chain.named_poses))
    return replace(config, chain=chain)


def _trace(config, gains, run: dict, horizon: float):
    """States on the grid of the run ``run`` (a ``worst_limits`` entry's run) at its step."""
    step = run["step_s"]
    result = simulate_batch(
        config.chain, config.controller, gains, config.trajectory, np.array(run["q0"]),
        np.array(run["q_dot0"]), horizon, step, task=config.task, record=True,
    )  # fmt: skip
    n = config.chain.dof
    return result.t, result.trace[0, :, :n], result.trace[0, :, n:]


def _reference_torque(config, gains, t, q, q_dot) -> np.ndarray:
    """``tau = M a + C q_dot + g`` with ``a`` of the numpy RMRC (52) at every grid point."""
    step = t[1] - t[0]
    desired = desired_grid(config.trajectory, t[-1], step)[::2]
    dynamics = compiled_dynamics(config.chain)
    rows = slice(*task_range(config.task))
    tau = np.empty_like(q)
    for k in range(t.size):
        kinematics = config.chain.kinematics_at(q[k], q_dot[k])
        law = rmrc_control(kinematics, q_dot[k], DesiredSample.from_vector(desired[k]), gains,
                           rows)
        tau[k] = dynamics.inverse_dynamics(q[k], q_dot[k], law.acceleration)
    return tau


def _reference_sigma(config, q) -> np.ndarray:
    rows = slice(*task_range(config.task))
    return np.array([np.linalg.svd(config.chain.jacobian(qk)[rows], compute_uv=False)[-1]
                     for qk in q])


def _horizon(config) -> float:
    req = config.requirements
    settle = req.settle_time_s or config.trajectory.end_time
    return max(settle, config.trajectory.end_time) + 1.0


# ------------------------------------------------------------------------------ effort limits
@pytest.mark.parametrize("factor", [1.01, 1.49])
def test_a_commanded_torque_just_above_and_well_above_the_limit_is_a_counterexample(puma,
                                                                                     factor):
    """One envelope run; the effort limits lowered so that its peak torque, computed by the
    numpy law and the RNEA on its states, is ``factor`` times the limit on every joint."""
    config, certificate, gains = puma
    first = _falsify(config, certificate, gains, runs=1)
    assert first.check().status is Status.PASS, first.check().reason
    worst = first.worst_limits["effort"]
    t, q, q_dot = _trace(config, gains, worst["run"], first.horizon_s)
    peak = np.max(np.abs(_reference_torque(config, gains, t, q, q_dot)), axis=0)
    # The kernel's figure is the reference's (the same grid, an independent law and RNEA).
    assert worst["ratio"] == pytest.approx(np.max(peak / config.chain.effort_limits), rel=1e-9)
    planted = _with_limits(config, effort=peak / factor)
    result = _falsify(planted, certificate, gains, runs=1)
    check = result.check()
    assert check.status is Status.FAIL, check.reason
    (example,) = result.counterexamples
    assert example["limit"]["kind"] == "effort"
    assert example["limit"]["ratio"] == pytest.approx(factor, rel=2e-3)
    assert f"{100 * factor:.0f}% of its effort limit" in example["what"]
    assert result.worst_limits["effort"]["exceeded"]


# -------------------------------------------------------------------------------- sigma_min
def test_sigma_min_at_six_tenths_of_the_margin_is_a_counterexample(puma):
    """The required margin set to the run's smallest sigma_min (numpy SVD of the numpy
    Jacobian on its states) over 0.6; and the wording tells a start below the margin from a
    run that falls below it."""
    config, certificate, gains = puma
    first = _falsify(config, certificate, gains, runs=1, min_singularity_margin=0.0)
    run = first.worst_limits["singularity"]["run"]
    t, q, _ = _trace(config, gains, run, first.horizon_s)
    sigma = _reference_sigma(config, q)
    smallest = float(np.min(sigma))
    margin = smallest / 0.6
    result = _falsify(config, certificate, gains, runs=1, min_singularity_margin=margin)
    check = result.check()
    assert check.status is Status.FAIL, check.reason
    (example,) = result.counterexamples
    assert example["limit"]["kind"] == "singularity"
    assert example["limit"]["sigma_min"] == pytest.approx(smallest, rel=1e-3)
    if sigma[0] < margin:
        assert example["what"].startswith(f"starts at sigma_min of J = {sigma[0]:.3g}")
    else:
        assert example["what"].startswith(f"sigma_min of J falls to {smallest:.3g}")
    # A margin above the start's own sigma_min: the start is reported as starting there.
    start = _falsify(config, certificate, gains, runs=1, min_singularity_margin=1.2 * sigma[0])
    (example,) = start.counterexamples
    assert example["what"].startswith(f"starts at sigma_min of J = {sigma[0]:.3g}, below")
    assert "falls to" not in example["what"]


# ------------------------------------------------------------------------------ confirmation
def _patched_integrate(monkeypatch, edit, horizons=None):
    """Wrap the falsification's integrator: ``edit(result, call)`` may change what a run of
    call ``call`` (0: the coarse step, then the re-runs) reports. Returns the steps of the
    calls; ``horizons`` (a list) receives their horizons."""
    real = falsify_module._integrate
    calls = []

    def wrapper(setup, q0, q_dot0, horizon, step, lift_signs=None, **options):
        result = real(setup, q0, q_dot0, horizon, step, lift_signs, **options)
        calls.append(step)
        if horizons is not None:
            horizons.append(horizon)
        return edit(result, len(calls) - 1)

    monkeypatch.setattr(falsify_module, "_integrate", wrapper)
    return calls


def test_a_candidate_the_finer_steps_do_not_reproduce_is_not_counted(puma, monkeypatch):
    """A coarse-step artefact: the coarse runs (only) report 200% of an effort limit."""
    config, certificate, gains = puma

    def artefact(result, call):
        if call:
            return result
        count = result.q.shape[0]
        return replace(
            result, torque_ratio=np.full(count, 2.0), torque_joint=np.zeros(count),
            torque_exceeded_at=np.full(count, 0.5), torque_peak_at=np.full(count, 0.5),
            torque_value=np.full(count, 2.0 * config.chain.effort_limits[0]),
        )  # fmt: skip

    horizons = []
    calls = _patched_integrate(monkeypatch, artefact, horizons)
    result = _falsify(config, certificate, gains, runs=10)
    check = result.check()
    # h/4 refuted them all, a batch at a time: per batch, a re-run up to just past the
    # violation at t = 0.5 s and then one over the whole horizon; none at h/16.
    from qverify.proofs.falsify import CONFIRMATION_BATCH

    batches = math.ceil(result.unconfirmed / CONFIRMATION_BATCH)
    assert len(calls) == 1 + 2 * batches
    assert all(c == pytest.approx(calls[0] / 4) for c in calls[1:])
    whole = horizons[0]
    assert all(0.5 < h < 0.75 * whole for h in horizons[1::2])
    assert horizons[2::2] == [whole] * batches
    assert result.counterexamples == []
    assert result.unconfirmed == result.placed["envelope"] > 0
    assert check.status is Status.PASS, check.reason
    assert f"{result.unconfirmed} candidate(s) not confirmed at a finer step" in check.reason


def test_one_confirmed_batch_decides_the_fail_and_the_rest_are_untested(puma, monkeypatch):
    """Every run of every step breaks an effort limit: the first batch of candidates is
    confirmed, and the other candidates are counted as not re-run rather than re-run at
    twenty times the cost."""
    config, certificate, gains = puma
    sizes = []

    def violation(result, call):
        count = result.q.shape[0]
        sizes.append(count)
        return replace(
            result, torque_ratio=np.full(count, 2.0), torque_joint=np.zeros(count),
            torque_exceeded_at=np.full(count, 0.5), torque_peak_at=np.full(count, 0.5),
            torque_value=np.full(count, 2.0 * config.chain.effort_limits[0]),
        )  # fmt: skip

    _patched_integrate(monkeypatch, violation)
    result = _falsify(config, certificate, gains, runs=40)
    check = result.check()
    candidates = result.placed["envelope"]
    assert candidates > falsify_module.CONFIRMATION_BATCH
    assert sizes[1:] == [falsify_module.CONFIRMATION_BATCH] * 2  # h/4 and h/16 of one batch
    assert len(result.counterexamples) == falsify_module.CONFIRMATION_BATCH
    assert result.untested == candidates - falsify_module.CONFIRMATION_BATCH
    assert result.unconfirmed == 0
    assert check.status is Status.FAIL
    assert f"{result.untested} more candidate runs were not re-run" in check.reason
    outcomes = result.samples["outcome"]
    assert outcomes.count("not re-run") == result.untested  # never drawn as clean runs
    assert outcomes.count("counterexample") == len(result.counterexamples)


def test_a_violation_the_finer_steps_show_only_later_is_still_confirmed(puma, monkeypatch):
    """The coarse step puts an effort violation at t = 0.5 s, the finer steps at t = 3 s: the
    short re-runs (up to just past 0.5 s) do not show it, so the candidates are re-run over
    the whole horizon, where both finer steps confirm it."""
    config, certificate, gains = puma
    limit = config.chain.effort_limits[0]

    def later(result, call):
        count = result.q.shape[0]
        at = 0.5 if call == 0 else 3.0
        if result.t[-1] < at:
            return result
        return replace(
            result, torque_ratio=np.full(count, 2.0), torque_joint=np.zeros(count),
            torque_exceeded_at=np.full(count, at), torque_peak_at=np.full(count, at),
            torque_value=np.full(count, 2.0 * limit),
        )  # fmt: skip

    horizons = []
    calls = _patched_integrate(monkeypatch, later, horizons)
    result = _falsify(config, certificate, gains, runs=8)
    whole = horizons[0]
    assert result.check().status is Status.FAIL
    assert len(result.counterexamples) == result.placed["envelope"] > 0
    assert all("at t = 3 s" in c["what"] for c in result.counterexamples)
    # Coarse, short h/4 (refuted), whole h/4, whole h/16.
    assert [h == whole for h in horizons] == [True, False, True, True]
    assert calls[1:] == pytest.approx([calls[0] / 4, calls[0] / 4, calls[0] / 16])


def test_short_re_runs_confirm_what_whole_ones_confirm(monkeypatch):
    """The wrist-singularity example's envelope starts break the margin within 0.03 s: the
    re-runs cut short there confirm the same counterexamples as re-runs over the whole horizon
    (the cut switched off), with the same figures for the limit they break."""
    config, certificate, gains = _proved("puma560_rmrc_wrist_singularity.yaml")
    short, horizons = [], []
    _patched_integrate(monkeypatch, lambda result, call: result, short)
    cut = _falsify(config, certificate, gains, runs=60, seed=3)
    assert max(short[1:]) < 0.2 * short[0]  # the re-runs stop just past the violations
    _patched_integrate(monkeypatch, lambda result, call: result, horizons)
    monkeypatch.setattr(falsify_module, "_violation_window", lambda *args: None)
    whole = _falsify(config, certificate, gains, runs=60, seed=3)
    assert set(horizons) == {horizons[0]}  # with the cut off, every re-run is whole
    assert cut.counterexamples, "the example must be refuted"
    assert [(c["index"], c["what"]) for c in cut.counterexamples] == \
        [(c["index"], c["what"]) for c in whole.counterexamples]
    for kind, entry in whole.worst_limits.items():
        assert json.dumps(cut.worst_limits[kind]) == json.dumps(entry), kind  # nan-safe


def test_a_limit_whose_closest_approach_is_after_the_cut_keeps_the_coarse_figures(
    puma, monkeypatch
):
    """Every run breaks an effort limit at t = 0.5 s (short re-runs cover it), and the coarse
    run puts each run's fastest joint speed at t = 3 s, after the cut: the envelope's worst
    effort figure comes from the h/16 short re-run, its worst speed from the coarse run."""
    config, certificate, gains = puma

    def planted(result, call):
        count = result.q.shape[0]
        edited = replace(
            result, torque_ratio=np.full(count, 2.0), torque_joint=np.zeros(count),
            torque_exceeded_at=np.full(count, 0.5), torque_peak_at=np.full(count, 0.5),
            torque_value=np.full(count, 2.0 * config.chain.effort_limits[0]),
        )  # fmt: skip
        return replace(edited, speed_at=np.full(count, 3.0)) if call == 0 else edited

    calls = _patched_integrate(monkeypatch, planted)
    result = _falsify(config, certificate, gains, runs=8)
    assert len(result.counterexamples) == result.placed["envelope"] > 0
    envelope = result.worst_limits_by_family["envelope"]
    assert envelope["effort"]["run"]["step_s"] == pytest.approx(calls[0] / 16)
    assert envelope["velocity"]["run"]["step_s"] == pytest.approx(calls[0])
    assert envelope["velocity"]["t"] == 3.0


# ------------------------------------------------------------------------------- Lyapunov rise
def test_a_rise_of_one_thousandth_of_v0_in_the_certified_set_is_counted(puma, monkeypatch):
    """Every step reports V rising by 1e-3 V(0) at t = 1 s: certified-set runs inside the
    joint box and clear of singularities are counterexamples."""
    config, certificate, gains = puma

    def rise(result, call):
        count = result.q.shape[0]
        return replace(
            result, v_rise=1e-3 * np.abs(result.v0), v_rise_at=np.ones(count),
            v_first_rise_at=np.ones(count),
        )  # fmt: skip

    _patched_integrate(monkeypatch, rise)
    result = _falsify(config, certificate, gains, runs=30)
    check = result.check()
    assert check.status is Status.FAIL, check.reason
    certified = [c for c in result.counterexamples if c["family"] == "certified_set"]
    assert certified, [c["what"] for c in result.counterexamples]
    assert all(re.match(r"V rose (by 0\.001 of V\(0\)|above V\(0\)) at t = 1 s", c["what"])
               for c in certified)


# ---------------------------------------------------------------------------- velocity limits
def test_a_start_beyond_a_joint_velocity_limit_is_a_counterexample(puma):
    """Velocity limits at half the largest joint speed that Drake's placement of an envelope
    corner demands at t = 0: the falsification finds a start beyond them and names the joint,
    its speed, the limit and the time."""
    from qverify.systems.simulation import InitialError, initial_state_from_error

    from qverify.gate import _closed_loop_spec

    config, certificate, gains = puma
    envelope = envelope_of(config)
    corner = InitialError(
        position=np.array([envelope.position_m, 0.0, 0.0]),
        orientation_angle=envelope.orientation_rad, orientation_axis=np.array([1.0, 0.0, 0.0]),
        velocity=np.zeros(config.chain.dof),
    )  # fmt: skip
    _, q_dot_corner = initial_state_from_error(_closed_loop_spec(config), corner)
    limit = 0.5 * float(np.max(np.abs(q_dot_corner)))
    planted = _with_limits(config, velocity=np.full(config.chain.dof, limit))
    result = _falsify(planted, certificate, gains, runs=20)
    check = result.check()
    assert check.status is Status.FAIL, check.reason
    examples = [c for c in result.counterexamples if (c["limit"] or {}).get("kind") == "velocity"]
    assert examples, [c["what"] for c in result.counterexamples]
    for example in examples:
        detail = example["limit"]
        assert detail["limit"] == pytest.approx(limit)
        assert abs(detail["value"]) > limit and detail["joint"] in config.chain.joint_names
        if detail["first_exceeded_at"] == 0.0:
            # Beyond the limit at the start: the speed reported is that of q_dot0.
            joint = config.chain.joint_names.index(detail["start_joint"])
            assert detail["start_value"] == example["q_dot0"][joint]
            assert abs(example["q_dot0"][joint]) > limit
            assert example["what"].startswith("starts beyond a joint velocity limit")
    worst = result.worst_limits["velocity"]
    assert worst["exceeded"] and worst["ratio"] > 1.0


def test_the_worst_velocity_and_position_figures_are_those_of_the_reported_run(puma):
    """``worst_limits`` over a passing run set: the reported run, re-integrated, has that
    largest joint speed over its velocity limit and that smallest position margin (numpy on
    its states), and the overall worst is the worst of the families'."""
    config, certificate, gains = puma
    result = _falsify(config, certificate, gains, runs=20)
    assert set(result.worst_limits) == {"position", "velocity", "effort", "singularity"}
    speed = result.worst_limits["velocity"]
    t, q, q_dot = _trace(config, gains, speed["run"], result.horizon_s)
    ratio = np.abs(q_dot) / config.chain.velocity_limits
    k, joint = np.unravel_index(np.argmax(ratio), ratio.shape)
    assert speed["ratio"] == pytest.approx(ratio[k, joint], rel=1e-12)
    assert speed["joint"] == config.chain.joint_names[joint] and speed["t"] == pytest.approx(t[k])
    position = result.worst_limits["position"]
    t, q, _ = _trace(config, gains, position["run"], result.horizon_s)
    margins = np.minimum(q - config.chain.lower_limits, config.chain.upper_limits - q)
    assert position["margin"] == pytest.approx(float(np.min(margins)), rel=1e-12)
    for kind in ("velocity", "effort"):
        by_family = [f[kind]["ratio"] for f in result.worst_limits_by_family.values()]
        assert result.worst_limits[kind]["ratio"] == max(by_family)
    details = result.as_dict()
    assert details["worst_limits"]["effort"]["run"]["family"] in result.placed


# ------------------------------------------------------------------------- singular starts
@pytest.mark.parametrize("name", ["puma560_rmrc.yaml", "puma560_rac.yaml"])
def test_a_start_exactly_at_the_wrist_singularity_is_reported_not_raised(name):
    """PUMA with q5 = 0 at the start and a zero envelope: every envelope start is the
    singular configuration itself; the falsification reports it and raises nothing."""
    path = EXAMPLES / name
    text = path.read_text()
    base = parse_config(text, str(path), path.parent)
    q = np.array(base.start_q, dtype=float)
    q[4] = 0.0
    edited = re.sub(r"start_q: .*", "start_q: [" + ", ".join(repr(float(v)) for v in q) + "]", text,
                    count=1)
    config = parse_config(edited, str(path), path.parent)
    assert abs(np.linalg.svd(config.chain.jacobian(config.start_q), compute_uv=False)[-1]) < 1e-6
    gains = build_gains(config.controller, config.task, config.gains, config.chain.dof)
    certificate = _proved(name)[1]
    result = falsify_module.falsify(
        config.chain, config.controller, gains, config.task, config.trajectory, config.start_q,
        certificate, Envelope(0.0, 0.0, 0.0), runs=6, horizon_s=_horizon(config),
        min_singularity_margin=0.02,
    )  # fmt: skip
    check = result.check()
    assert check.status is Status.FAIL, check.reason
    envelope = [c for c in result.counterexamples if c["family"] == "envelope"]
    assert envelope
    assert all("singularity" in c["what"] and c["what"].startswith("starts ") for c in envelope)
    assert all(math.isclose(c["q0"][4], 0.0, abs_tol=1e-12) for c in envelope)


def test_the_inconclusive_reason_counts_the_candidates_actually_re_run():
    """A Dask-merged result may have re-run 40 candidates per chunk: the reason gives the
    number re-run and the number left, each counted, not the per-call cap."""
    from qverify.proofs.falsify import MAX_CONFIRMATIONS, FalsificationResult

    merged = FalsificationResult(
        runs=500, requested=500, placed={"envelope": 500}, unplaced=0, judged=500,
        unjudged={}, counterexamples=[], unconfirmed=3 * MAX_CONFIRMATIONS, step_s=0.01,
        horizon_s=5.0, wall_s=1.0, max_relative_rise=0.0, max_decay_excess=0.0, unwound=0,
        untested=17,
    )  # fmt: skip
    check = merged.check()
    assert check.status is Status.INCONCLUSIVE
    assert f"{3 * MAX_CONFIRMATIONS + 17} candidate counterexamples" in check.reason
    assert f"the {3 * MAX_CONFIRMATIONS} re-run were not confirmed" in check.reason
    assert "17 were not re-run" in check.reason
