"""The model-error margin: the payload disturbance bound against Drake's M, C and g, the
ultimate bound against perturbed Drake runs, and the verdicts (a margin that shrinks as the
gains soften, a mismatch beyond it never a pass, an estimate never a proved pass).

Independent references: Drake's ``CalcMassMatrix``, ``CalcBiasTerm`` and gravity for the plant
and the mismatched model, dense sampling of the trajectory, Drake closed-loop runs with
``ClosedLoopSpec(controller_chain=chain.with_payload_scale(s))``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from qverify.proofs.model_error import (
    ModelErrorInputError,
    _desired_bounds,
    mass_matrix,
    payload_bounds,
    payload_disturbance_bound,
    payload_gravity,
    prove_model_error_margin,
    steady_error_estimate,
)
from qverify.proofs.roa import Envelope
from qverify.proofs.status import Status
from qverify.systems.plant import drake_dynamics, make_arm_plant
from qverify.systems.simulation import ClosedLoopSpec, InitialError, simulate

from qverify.arms import load_arm
from qverify.gains import RacGains, RmrcGains
from qverify.quaternion import quaternion_from_axis_angle, quaternion_product
from qverify.trajectory import Trajectory, Waypoint

RMRC = RmrcGains.from_values(8, 8, 40, 6)
RAC = RacGains.from_values([100, 100, 120], 20, 100, 20)
TOLERANCE = dict(tolerance_position_m=1e-3, tolerance_orientation_deg=0.1)


def _box(chain, rng, count):
    lower = np.where(np.isfinite(chain.lower_limits), chain.lower_limits, -np.pi)
    upper = np.where(np.isfinite(chain.upper_limits), chain.upper_limits, np.pi)
    return rng.uniform(lower, upper, size=(count, chain.dof))


def _drake(chain, q, q_dot):
    arm = make_arm_plant(chain)
    context = arm.plant.CreateDefaultContext()
    out = []
    for qk, vk in zip(q, q_dot, strict=True):
        arm.plant.SetPositions(context, qk)
        arm.plant.SetVelocities(context, vk)
        out.append(drake_dynamics(arm, context))
    return [np.array(x) for x in zip(*out, strict=True)]


def _motion(chain, q0, turn=0.3, duration=1.5):
    p, xi = chain.forward_kinematics(q0)
    target = quaternion_product(quaternion_from_axis_angle([0.0, 0.0, 1.0], turn), xi)
    return Trajectory(p, xi, [Waypoint(p + [0.0, 0.05, -0.05], target, duration)])


@pytest.fixture(scope="module")
def puma():
    return load_arm("puma560")


# ------------------------------------------------------------------- dynamics and bounds
@pytest.mark.parametrize("name", ["puma560", "ur5e", "panda", "spherical_wrist"])
def test_mass_matrix_and_payload_terms_match_drake(name):
    chain = load_arm(name)
    rng = np.random.default_rng(5)
    q = _box(chain, rng, 12)
    zero = np.zeros_like(q)
    mass, _, gravity = _drake(chain, q, zero)
    heavier, _, gravity2 = _drake(chain.with_payload_scale(2.0), q, zero)
    assert np.allclose(mass_matrix(chain, q), mass, rtol=1e-9, atol=1e-12)
    # The payload's share is what doubling it adds (Drake, two plants).
    assert np.allclose(mass_matrix(chain, q, links="payload"), heavier - mass, atol=1e-12)
    assert np.allclose(payload_gravity(chain, q), gravity2 - gravity, atol=1e-11)


@pytest.mark.parametrize("name", ["puma560", "spherical_wrist"])
def test_payload_disturbance_bound_holds_against_drake(name):
    """|M⁻¹ ((M̂ - M) a + ĥ - h)| from two Drake plants against the proved bound, at random
    states within the joint box and the velocity limits; and each ingredient on its own."""
    chain = load_arm(name)
    bounds = payload_bounds(chain)
    assert bounds.proved  # rotor inertias: ρ is proved
    rng = np.random.default_rng(11)
    count = 150
    q = _box(chain, rng, count)
    limits = chain.velocity_limits
    q_dot = rng.uniform(-1, 1, q.shape) * limits * rng.uniform(0, 1, (count, 1))
    q_dot = q_dot / np.maximum(1.0, np.linalg.norm(q_dot, axis=1) / bounds.speed)[:, None]
    accel = rng.normal(size=q.shape) * 10 ** rng.uniform(-2, 1.5, (count, 1))
    mass, bias, gravity = _drake(chain, q, q_dot)
    ratios = []
    for scale in (0.2, 1.7, 3.0):
        m_hat, bias_hat, gravity_hat = _drake(chain.with_payload_scale(scale), q, q_dot)
        for k in range(count):
            wrench = ((m_hat[k] - mass[k]) @ accel[k] + bias_hat[k] - bias[k]
                      + gravity_hat[k] - gravity[k])
            d = np.linalg.solve(mass[k], wrench)
            jac, jac_dot = chain.jacobian_and_derivative(q[k], q_dot[k])
            task = np.linalg.norm(jac @ accel[k] + jac_dot @ q_dot[k])
            omega = np.linalg.norm(jac[3:] @ q_dot[k])
            bound = payload_disturbance_bound(bounds, scale - 1.0, task, omega)
            assert np.linalg.norm(d) <= bound
            ratios.append(np.linalg.norm(d) / bound)
    assert max(ratios) > 0.01  # not vacuous
    # The ingredients: ‖J_c‖ <= kJc, m ‖M⁻¹ J_cᵀ‖ <= k_c, ‖M⁻¹ J_oᵀ‖ <= k_o, M - M_pay ⪰ ρ I.
    body = chain.joints[-1].inertia
    payload = mass_matrix(chain, q, links="payload")
    for k in range(count):
        jac = chain.jacobian(q[k])
        rotation = chain.forward_kinematics_homogeneous(q[k])[:3, :3]
        lever = rotation @ (body.com - chain.tool_position)
        j_c = jac[:3] + np.cross(jac[3:].T, lever).T
        assert np.linalg.norm(j_c, 2) <= bounds.kjc
        inverse = np.linalg.inv(mass[k])
        assert body.mass * np.linalg.norm(inverse @ j_c.T, 2) <= bounds.k_c
        assert np.linalg.norm(inverse @ jac[3:].T, 2) <= bounds.k_o
        assert np.linalg.eigvalsh(mass[k] - payload[k])[0] >= bounds.rho * (1 - 1e-9)


@pytest.mark.parametrize("interpolation", ["slerp", "angle_axis", "squad"])
@pytest.mark.parametrize("time_law", ["quintic", "trapezoidal"])
def test_desired_acceleration_bound_against_dense_sampling(puma, interpolation, time_law):
    q0 = puma.named_pose("qn")
    p, xi = puma.forward_kinematics(q0)
    turn = quaternion_product(quaternion_from_axis_angle([1.0, 0.0, 0.0], 0.4), xi)
    trajectory = Trajectory(
        p, xi, [Waypoint(p + [0.1, 0.0, 0.0], turn, 1.0), Waypoint(p, xi, 2.0)],
        interpolation=interpolation, time_law=time_law,
    )
    accel, w_d, exact = _desired_bounds(trajectory)
    samples = trajectory.evaluate(np.linspace(0.0, trajectory.end_time, 40001))
    sampled = np.max(np.linalg.norm(np.concatenate([samples.p_ddot, samples.w_dot], 1), axis=1))
    assert exact  # closed forms, or (squad) the proved bounds of the trajectory
    assert np.max(np.linalg.norm(samples.w, axis=1)) <= w_d
    if interpolation != "squad":
        assert sampled <= accel <= sampled * 1.001
    else:  # sup |p̈| and sup |ẇ| are bounded apart: within their hypot
        linear = np.max(np.linalg.norm(samples.p_ddot, axis=1))
        angular = np.max(np.linalg.norm(samples.w_dot, axis=1))
        assert sampled <= accel <= np.hypot(linear, angular) * 1.01


# ---------------------------------------------------------------------------- the verdicts
def test_no_mismatch_passes_and_reports_the_margin(puma):
    trajectory = _motion(puma, puma.named_pose("qn"))
    result = prove_model_error_margin(
        puma, "rmrc", RMRC, "pose", trajectory, None, payload_scale=1.0, **TOLERANCE
    )
    check = result.check()
    assert check.status is Status.PASS and check.id == "model_error"
    low, high = result.payload_range
    assert 0 < low < 1 < high and result.proved
    assert "stays invariant for a payload factor in" in check.reason
    assert f"{high:.4g}" in check.reason
    # The tolerance range sits inside the invariance range and is stated apart.
    low_t, high_t = check.details["tolerance_payload_range"]
    assert low <= low_t < 1 < high_t <= high and f"{high_t:.4g}" in check.reason


def test_small_mismatch_is_a_proved_pass_and_beyond_the_margin_is_not(puma):
    trajectory = _motion(puma, puma.named_pose("qn"))
    envelope = Envelope(0.01, math.radians(10), 0.1)
    small = prove_model_error_margin(
        puma, "rmrc", RMRC, "pose", trajectory, None, payload_scale=1.01, envelope=envelope,
        **TOLERANCE,
    )
    assert small.check().status is Status.PASS, small.check().reason
    assert small.ultimate_position_m <= 1e-3 and small.ultimate_orientation_deg <= 0.1
    # Beyond both ends; a payload factor is >= 0, so below 1 - margin the lower one is taken
    # halfway to 0 when 1.2 margin would reach it (PUMA: margin 0.866, lower edge 0.134).
    lower_edge = 1.0 - small.margin
    beyond_scales = [1.0 + 1.2 * small.margin] + (
        [1.0 - 1.2 * small.margin if 1.2 * small.margin < 1.0 else 0.5 * lower_edge]
        if lower_edge > 0 else [])
    for scale in beyond_scales:
        beyond = prove_model_error_margin(
            puma, "rmrc", RMRC, "pose", trajectory, None, payload_scale=scale,
            envelope=envelope, **TOLERANCE,
        )
        check = beyond.check()
        assert not beyond.invariant and check.status is Status.INCONCLUSIVE
        assert "exceeds the proved margin" in check.reason
        assert "not a counterexample" in check.reason


def test_an_envelope_beyond_the_certified_set_has_no_margin(puma):
    trajectory = _motion(puma, puma.named_pose("qn"))
    envelope = Envelope(0.0, 2 * math.pi, 0.0)  # contains E2: no set below V(E2) does
    for scale, status in ((1.0, Status.PASS), (1.2, Status.INCONCLUSIVE)):
        result = prove_model_error_margin(
            puma, "rmrc", RMRC, "pose", trajectory, None, payload_scale=scale,
            envelope=envelope, **TOLERANCE,
        )
        assert result.margin == 0.0 and result.payload_range == (1.0, 1.0)
        assert result.check().status is status
        assert "no robustness margin" in result.check().reason


def test_stiff_rac_small_mismatch_is_a_proved_pass(puma):
    """The RAC's bound through its local orientation certificate (no initial error)."""
    trajectory = _motion(puma, puma.named_pose("qn"))
    stiff = RacGains.from_values(400, 40, 400, 40)
    result = prove_model_error_margin(puma, "rac", stiff, "pose", trajectory, None,
                                      payload_scale=1.001, **TOLERANCE)
    assert result.check().status is Status.PASS, result.check().reason
    assert result.lyapunov["kind"] == "rac_local"


def test_margin_shrinks_as_gains_soften(puma):
    trajectory = _motion(puma, puma.named_pose("qn"))
    margins = []
    for factor in (1.0, 0.5, 0.25):
        gains = RmrcGains.from_values(8 * factor, 8 * factor, 40 * factor, 6)
        margins.append(prove_model_error_margin(
            puma, "rmrc", gains, "pose", trajectory, None, payload_scale=1.0, **TOLERANCE
        ).margin)
    assert margins[0] > margins[1] > margins[2] > 0
    soft = RacGains.from_values([50, 50, 60], 10, 50, 10)
    rac = [prove_model_error_margin(puma, "rac", g, "pose", trajectory, None, payload_scale=1.0,
                                    **TOLERANCE).margin for g in (RAC, soft)]
    assert rac[0] > rac[1] > 0


def test_an_estimated_ingredient_is_never_a_proved_pass():
    ur5e = load_arm("ur5e")  # no rotor inertia: λ_min(M) is only sampled
    trajectory = _motion(ur5e, ur5e.named_pose(next(iter(ur5e.named_poses))))
    result = prove_model_error_margin(
        ur5e, "rmrc", RmrcGains.from_values(8, 8, 40, 6), "pose", trajectory, None,
        payload_scale=1.001, **TOLERANCE,
    )
    assert "lambda_min_M" in result.estimated and not result.proved
    check = result.check()
    assert check.status is Status.INCONCLUSIVE and "estimate" in check.reason


def test_partial_task_and_bad_input(puma):
    trajectory = _motion(puma, puma.named_pose("qn"))
    gains = RmrcGains.from_values(8, 8, 40, 6)
    result = prove_model_error_margin(
        puma, "rmrc", gains, "position", trajectory, None, payload_scale=1.5, **TOLERANCE
    )
    assert result.unsupported and result.check().status is Status.INCONCLUSIVE
    with pytest.raises(ModelErrorInputError, match="payload_scale"):
        prove_model_error_margin(puma, "rmrc", gains, "pose", trajectory, None,
                                 payload_scale=-1.0, **TOLERANCE)
    with pytest.raises(ModelErrorInputError, match="controller"):
        prove_model_error_margin(puma, "pid", gains, "pose", trajectory, None,
                                 payload_scale=1.0, **TOLERANCE)
    with pytest.raises(ModelErrorInputError, match="certificate.kJp"):
        prove_model_error_margin(puma, "rmrc", gains, "pose", trajectory, {"kJp": 0.5},
                                 payload_scale=1.0, **TOLERANCE)


def test_orientation_task_at_the_wrist_centre_is_supported():
    wrist = load_arm("spherical_wrist")  # J_p ≡ 0: the tool point never moves
    q0 = np.array([0.3, 0.8, -0.2])
    trajectory = _motion(wrist, q0)
    trajectory = Trajectory(trajectory.start_position, trajectory.start_quaternion,
                            [Waypoint(trajectory.start_position,
                                      trajectory.final_quaternion, 1.5)])
    result = prove_model_error_margin(
        wrist, "rmrc", RmrcGains.from_values(8, 8, 40, 3), "orientation", trajectory, None,
        payload_scale=1.1, **TOLERANCE,
    )
    assert result.unsupported is None and result.margin > 0.1 and result.proved
    assert result.ultimate_position_m is None and result.ultimate_orientation_deg > 0


# ------------------------------------------------------------------------- Drake runs
@pytest.mark.parametrize(("controller", "kind"), [
    ("rmrc", "rmrc"), ("rac", "rac_global"), ("rac", "rac_local"), ("rac", "rac_chained")])
def test_ultimate_bound_holds_on_a_perturbed_drake_run(puma, controller, kind):
    """A Drake run whose controller model carries s x the payload stays in the certified set
    and settles below the proved ultimate bound, at the equilibrium the steady-error estimate
    predicts. ``rac_local``: no initial error and a small mismatch, where the local quadratic
    certificate of the orientation loop gives the bound; ``rac_chained``: the global
    certificate from the envelope, then the local one from its ultimate set."""
    q0 = puma.named_pose("qn")
    trajectory = _motion(puma, q0)
    gains = RMRC if controller == "rmrc" else RAC
    if kind == "rac_local":
        envelope, start, scale = None, InitialError(), 1.01
    else:
        probe = prove_model_error_margin(puma, controller, gains, "pose", trajectory, None,
                                         payload_scale=1.0, **TOLERANCE)
        scale = 1.001 if kind == "rac_chained" else 1.0 + 0.8 * probe.margin
        envelope = Envelope(0.01, math.radians(5.0), 0.05)
        start = InitialError(position=np.array([0.01, 0.0, 0.0]),
                             orientation_angle=math.radians(5.0),
                             orientation_axis=np.array([0.0, 1.0, 0.0]),
                             velocity=np.full(6, 0.05 / math.sqrt(6.0)) if controller == "rmrc"
                             else None)
    spec = ClosedLoopSpec(puma, controller, gains, trajectory, q0,
                          controller_chain=puma.with_payload_scale(scale))
    run = simulate(spec, start, 4.0)
    assert run.terminated_early is None
    # The proof's assumption: the motion stays within the velocity limits.
    assert np.all(np.abs(run.q_dot) <= puma.velocity_limits)
    result = prove_model_error_margin(
        puma, controller, gains, "pose", trajectory, None, payload_scale=scale,
        final_q=run.q[-1], envelope=envelope, **TOLERANCE,
    )
    assert result.invariant
    # The certified sublevel set is invariant along the run: V rebuilt from the reported
    # certificate (result.lyapunov) stays below its level.
    certificate, level = result.lyapunov, result.parameters["level"]
    assert certificate["kind"] == kind.replace("chained", "global")
    assert ("chained_local_level" in result.parameters) == (kind == "rac_chained")
    if certificate["kind"] == "rmrc":
        alpha = certificate["alpha"]
        v = alpha * (2 * (1 - run.eta_err) + 0.5 * np.sum(run.p_err**2, axis=1)) + 0.5 * np.sum(
            run.v_err**2, axis=1)
    else:
        x = np.concatenate([run.p_err, run.p_err_dot], axis=1)
        v = np.einsum("ti,ij,tj->t", x, np.array(certificate["P_x"]), x)
        if certificate["kind"] == "rac_global":
            beta = certificate["beta"]
            v_o = ((run.eta_err - 1) ** 2 + np.sum(run.eps_err**2, axis=1)
                   + 0.5 * np.einsum("ti,ij,tj->t", run.w_err, np.linalg.inv(gains.Kpo),
                                     run.w_err)
                   + beta * np.sum(run.eps_err * run.w_err, axis=1))
        else:
            z = np.concatenate([run.eps_err, run.w_err], axis=1)
            v_o = np.einsum("ti,ij,tj->t", z, np.array(certificate["P_q"]), z)
            assert np.all(run.eta_err > 0)  # the branch the local certificate is on
        v = v + certificate["mu"] * v_o
    assert v[0] <= level and np.max(v) <= level
    after = run.t >= 3.0
    position = np.max(np.linalg.norm(run.p_err[after], axis=1))
    angle = np.degrees(np.max(run.orientation_error_angle[after]))
    assert position <= result.ultimate_position_m
    assert angle <= result.ultimate_orientation_deg
    steady = steady_error_estimate(puma, controller, gains, run.q[-1], scale)
    assert steady == result.steady_error_estimate
    # (a tiny steady error is still settling at t = 4 s: absolute slack of a few percent of
    # the RMRC case's figures)
    assert steady["position_m"] == pytest.approx(np.linalg.norm(run.p_err[-1]), rel=0.02,
                                                 abs=1e-6)
    assert steady["orientation_deg"] == pytest.approx(
        np.degrees(run.orientation_error_angle[-1]), rel=0.02, abs=1e-4)
