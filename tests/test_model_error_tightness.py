"""The constants that make the RMRC's proved model-error ultimate bound tight
(``docs/model_error.md``, Sections 2b, 2c and 4), each against an independent computation:
Drake's ``CalcMassMatrix`` (a plant of the whole arm, and one of the arm links alone), dense
sampling of the joint box, planted cases that a wrong bound would let through, and the PUMA's
bound / steady-error ratios (the steady error is held to Drake runs in
``tests/test_model_error_margin.py``; one run here at the heavier-plant side).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from qverify.proofs.model_error import (
    _certify_arm_block,
    _fourier_mass_matrix,
    _fourier_terms,
    _partition_norm,
    _point_jacobian,
    _prefix_chain,
    arm_block_bound,
    mass_matrix,
    payload_bounds,
    prove_model_error_margin,
    steady_error_estimate,
)
from qverify.systems.plant import drake_dynamics, make_arm_plant
from qverify.systems.simulation import ClosedLoopSpec, InitialError, simulate

from qverify.arms import load_arm
from qverify.gains import build_gains
from qverify.inverse_kinematics import track_trajectory
from qverify.quaternion import _matrix, quaternion_from_axis_angle, quaternion_product
from qverify.trajectory import Trajectory, Waypoint
from tests.test_model_error_margin import _box, _drake

RMRC = build_gains("rmrc", "pose", {"Kp": 8, "Ko": 8, "Kv": 40}, 6)


@pytest.fixture(scope="module")
def puma():
    return load_arm("puma560")


def _drake_mass(chain, q):
    arm = make_arm_plant(chain)
    context = arm.plant.CreateDefaultContext()
    out = []
    for qk in q:
        arm.plant.SetPositions(context, qk)
        arm.plant.SetVelocities(context, np.zeros(chain.dof))
        out.append(drake_dynamics(arm, context)[0])
    return np.array(out)


def _payload_jacobians(chain, q):
    """``J_c`` and ``J_o`` of the payload (the last link), shape (m, 3, n) each."""
    body = chain.joints[-1].inertia
    poses = chain.frame_poses(q)
    rotation = _matrix(poses.link_quaternions[..., -1, :])
    com = poses.link_positions[..., -1, :] + np.einsum("...ij,j->...i", rotation, body.com)
    jac = _point_jacobian(chain, poses, chain.dof - 1, com)
    return jac[:, :3, :], jac[:, 3:, :]


def _motion(chain):
    q0 = chain.named_poses["qn"]
    p, xi = chain.forward_kinematics(q0)
    turn = quaternion_product(quaternion_from_axis_angle([0.0, 0.0, 1.0], 0.3), xi)
    trajectory = Trajectory(p, xi, [Waypoint(p + np.array([0.0, 0.05, -0.05]), turn, 1.5)])
    final = track_trajectory(chain, q0, trajectory, np.array([trajectory.end_time]),
                             slice(0, 6))[-1]
    return q0, trajectory, final


# ------------------------------------------------------------------ Section 2c: A_k ⪰ diag(c)
def test_fourier_series_of_the_arm_links_matches_drake(puma):
    """The series of ``A_3`` (exact DFT of a 5-point grid per variable) against Drake's mass
    matrix of links 1-3 alone, at random configurations (``q_1`` included: it never enters)."""
    prefix = _prefix_chain(puma, 3)
    alphas, coefficients = _fourier_mass_matrix(prefix)
    q = _box(prefix, np.random.default_rng(2), 40)
    series, _ = _fourier_terms(alphas, coefficients, q[:, 1:])
    drake = _drake_mass(prefix, q)
    assert np.allclose(series, drake, rtol=0, atol=1e-10)
    # and the whole arm (Drake) carries at least R + blkdiag(A_3, 0) + m J_cᵀ J_c
    full_q = np.concatenate([q, _box(puma, np.random.default_rng(3), 40)[:, 3:]], axis=1)
    whole = _drake_mass(puma, full_q)
    lower = np.zeros_like(whole)
    lower[:, :3, :3] = series
    lower += np.diag([j.reflected_inertia for j in puma.joints])
    j_c, _ = _payload_jacobians(puma, full_q)
    lower += puma.joints[-1].inertia.mass * np.swapaxes(j_c, 1, 2) @ j_c
    assert np.linalg.eigvalsh(whole - lower)[:, 0].min() >= -1e-12


def test_arm_block_bound_holds_on_a_dense_grid_and_is_near_tight(puma):
    """``A_3(q) ⪰ diag(c)`` on a 241 x 241 grid of (q2, q3) over the joint box, and ``c`` is
    not vacuous: 1.5 c already fails somewhere on the grid."""
    block = arm_block_bound(puma)
    assert block.joints == 3 and all(c > 0 for c in block.diagonal)
    prefix = _prefix_chain(puma, 3)
    axes = [np.linspace(puma.lower_limits[j], puma.upper_limits[j], 241) for j in (1, 2)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 2)
    q = np.concatenate([np.zeros((len(grid), 1)), grid], axis=1)
    a = mass_matrix(prefix, q)
    diagonal = np.diag(block.diagonal)
    assert np.linalg.eigvalsh(a - diagonal)[:, 0].min() >= 0.0
    assert np.linalg.eigvalsh(a - 1.5 * diagonal)[:, 0].min() < 0.0


def test_planted_diagonal_beyond_the_true_minimum_is_rejected(puma):
    """A candidate just above what the box allows (found on a dense grid, so it fails only
    between coarse sample points) must not be certified, while 0.95 of it is."""
    prefix = _prefix_chain(puma, 3)
    alphas, coefficients = _fourier_mass_matrix(prefix)
    lower, upper = puma.lower_limits[1:3], puma.upper_limits[1:3]
    axes = [np.linspace(lo, hi, 301) for lo, hi in zip(lower, upper, strict=True)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 2)
    values, _ = _fourier_terms(alphas, coefficients, grid)
    base = np.array(arm_block_bound(puma).diagonal)
    low, high = 0.0, 10.0  # the largest t with A ⪰ t diag(c) on the dense grid
    for _ in range(40):
        middle = 0.5 * (low + high)
        ok = np.linalg.eigvalsh(values - middle * np.diag(base))[:, 0].min() >= 0
        low, high = (middle, high) if ok else (low, middle)
    proved, _, _ = _certify_arm_block(alphas, coefficients, 1.01 * low * base, lower, upper)
    assert not proved
    proved, cells, margin = _certify_arm_block(alphas, coefficients, 0.95 * low * base, lower,
                                               upper)
    assert proved and cells > 0 and margin >= 0


# ------------------------------------------------------- Section 2b: the weighted constants
def test_weighted_constants_hold_against_drake_and_dense_sampling(puma):
    """``M ⪰ S² + m J_cᵀ J_c`` (Drake's M), ``m ||S M⁻¹ J_cᵀ|| <= k_c^S``,
    ``||S M⁻¹ J_oᵀ|| <= k_o^S`` and the three ``||X S⁻¹||`` bounds at random configurations;
    each bound within a small factor of its sampled supremum (not vacuous)."""
    bounds = payload_bounds(puma)
    w = bounds.weighted
    assert w is not None and bounds.proved
    s = np.array(w.weights)
    rng = np.random.default_rng(4)
    q = _box(puma, rng, 20000)
    jac = puma.jacobian(q)
    j_c, j_o = _payload_jacobians(puma, q)
    sampled = {
        "kjp": np.linalg.norm(jac[:, :3] / s, 2, axis=(1, 2)).max(),
        "kjo": np.linalg.norm(jac[:, 3:] / s, 2, axis=(1, 2)).max(),
        "kjc": np.linalg.norm(j_c / s, 2, axis=(1, 2)).max(),
    }
    for name, value in sampled.items():
        assert value <= getattr(w, name), name
        assert value >= 0.6 * getattr(w, name), name
    m = bounds.mass
    mass = mass_matrix(puma, q)
    k_c = m * np.linalg.norm(s[:, None] * np.linalg.solve(mass, np.swapaxes(j_c, 1, 2)), 2,
                             axis=(1, 2))
    k_o = np.linalg.norm(s[:, None] * np.linalg.solve(mass, np.swapaxes(j_o, 1, 2)), 2,
                         axis=(1, 2))
    assert k_c.max() <= w.k_c and k_o.max() <= w.k_o
    assert k_c.max() >= 0.3 * w.k_c  # the slack is ||N^-½|| <= 1 on the arm block
    # (2b) with Drake's mass matrix
    drake = _drake_mass(puma, q[:200])
    gram = m * np.swapaxes(j_c[:200], 1, 2) @ j_c[:200]
    assert np.linalg.eigvalsh(drake - np.diag(s**2) - gram)[:, 0].min() >= -1e-12
    # and S is not the old ρ_min I: the arm joints' weights are several times the wrist's
    assert s[:3].min() > 1.5 * s.min()


def test_planted_missing_columns_would_be_caught(puma):
    """The sampling above is sensitive: a column-group bound that forgot the wrist columns of
    ``J_o`` (a zero suffix bound) is below the sampled ``sup ||J_o S⁻¹||``."""
    w = payload_bounds(puma).weighted
    s = np.array(w.weights)
    wrong, _ = _partition_norm({0: payload_bounds(puma).kjo, 3: 0.0}, s)
    q = _box(puma, np.random.default_rng(6), 5000)
    sampled = np.linalg.norm(puma.jacobian(q)[:, 3:] / s, 2, axis=(1, 2)).max()
    assert sampled > wrong
    assert sampled <= w.kjo


def test_weighted_disturbance_bound_holds_against_drake(puma):
    """``|S d| <= |δ| [k_c^S (sqrt(1 + |r|²) |J b + J̇ q̇| + σ_c |S z| + |r| |ω|² + |g0|)
    + k_o^S (Λ(I) (|J b + J̇ q̇| + σ_o |S z|) + ½ (Λ(I) - λ(I)) |ω|²)]`` for ``a = b + z``
    (``z`` the ``Kv v~`` term of Section 3, kept exact), ``d`` from two Drake plants."""
    bounds = payload_bounds(puma)
    w = bounds.weighted
    s = np.array(w.weights)
    rng = np.random.default_rng(9)
    count = 120
    q = _box(puma, rng, count)
    q_dot = rng.uniform(-1, 1, q.shape) * puma.velocity_limits * rng.uniform(0, 1, (count, 1))
    b_acc = rng.normal(size=q.shape) * 10 ** rng.uniform(-2, 1, (count, 1))
    z_acc = rng.normal(size=q.shape) * 10 ** rng.uniform(-2, 1.5, (count, 1))

    mass, bias, gravity = _drake(puma, q, q_dot)
    # the weighted frame, and S = I with the unweighted constants (Section 3's g_v)
    frames = [(s, w.k_c, w.kjc, w.k_o, w.kjo),
              (np.ones(6), bounds.k_c, bounds.kjc, bounds.k_o, bounds.kjo)]
    for weights, k_c, kjc, k_o, kjo in frames:
        ratios = []
        for scale in (0.5, 1.5):
            m_hat, bias_hat, gravity_hat = _drake(puma.with_payload_scale(scale), q, q_dot)
            for k in range(count):
                a = b_acc[k] + z_acc[k]
                wrench = ((m_hat[k] - mass[k]) @ a + bias_hat[k] - bias[k] + gravity_hat[k]
                          - gravity[k])
                d = np.linalg.solve(mass[k], wrench)
                jac, jac_dot = puma.jacobian_and_derivative(q[k], q_dot[k])
                task = np.linalg.norm(jac @ b_acc[k] + jac_dot @ q_dot[k])
                omega = np.linalg.norm(jac[3:] @ q_dot[k])
                weighted_z = np.linalg.norm(weights * z_acc[k])
                bound = abs(scale - 1.0) * (
                    k_c * (math.sqrt(1 + bounds.lever**2) * task + kjc * weighted_z
                           + bounds.lever * omega**2 + bounds.gravity)
                    + k_o * (bounds.inertia_max * (task + kjo * weighted_z)
                             + 0.5 * (bounds.inertia_max - bounds.inertia_min) * omega**2))
                assert np.linalg.norm(weights * d) <= bound
                ratios.append(np.linalg.norm(weights * d) / bound)
        assert max(ratios) > 0.05  # not vacuous


# -------------------------------------------------------------------- the PUMA's tightness
@pytest.mark.parametrize("scale", [0.5, 1.5])
def test_puma_ultimate_bound_within_10x_of_the_steady_error(puma, scale):
    """The issue's target: proved ultimate bound / steady error <= 10 on both the position and
    the angle, with every constant proved (a premise for the velocity limits), and never
    below the steady error (which would contradict the Drake runs)."""
    _, trajectory, final = _motion(puma)
    result = prove_model_error_margin(
        puma, "rmrc", RMRC, "pose", trajectory, payload_scale=scale,
        tolerance_position_m=1e-3, tolerance_orientation_deg=0.1, final_q=final)
    assert result.proved and result.invariant
    steady = result.steady_error_estimate
    position = result.ultimate_position_m / steady["position_m"]
    angle = result.ultimate_orientation_deg / steady["orientation_deg"]
    assert 1.0 < position <= 10.0
    assert 1.0 < angle <= 10.0


def test_tight_bound_holds_on_a_drake_run_with_a_heavier_plant(puma):
    """Payload factor 0.5 (the plant carries twice the model's payload), no initial error: the
    Drake run's error after the motion stays below the proved ultimate bound and settles at
    the steady-error estimate."""
    q0, trajectory, _ = _motion(puma)
    scale = 0.5
    spec = ClosedLoopSpec(puma, "rmrc", RMRC, trajectory, q0,
                          controller_chain=puma.with_payload_scale(scale))
    run = simulate(spec, InitialError(), 4.0)
    assert run.terminated_early is None
    assert np.all(np.abs(run.q_dot) <= puma.velocity_limits)
    result = prove_model_error_margin(
        puma, "rmrc", RMRC, "pose", trajectory, payload_scale=scale,
        tolerance_position_m=1e-3, tolerance_orientation_deg=0.1, final_q=run.q[-1])
    after = run.t >= 2.5
    assert np.max(np.linalg.norm(run.p_err[after], axis=1)) <= result.ultimate_position_m
    assert (np.degrees(np.max(run.orientation_error_angle[after]))
            <= result.ultimate_orientation_deg)
    steady = steady_error_estimate(puma, "rmrc", RMRC, run.q[-1], scale)
    assert steady["position_m"] == pytest.approx(np.linalg.norm(run.p_err[-1]), rel=0.02)


def test_non_diagonal_kv_keeps_only_the_unweighted_frame(puma):
    """``S v~' = -Kv S v~ - S d`` needs ``S Kv = Kv S``: with a ``Kv`` that couples joints the
    weighted frame is not used, and the bound is the unweighted cascade's (looser, still
    above the steady error)."""
    from qverify.proofs.model_error import _desired_bounds, _RmrcAnalysis

    coupled = 40.0 * np.eye(6)
    coupled[0, 1] = coupled[1, 0] = 5.0
    gains = build_gains("rmrc", "pose", {"Kp": 8, "Ko": 8, "Kv": coupled.tolist()}, 6)
    _, trajectory, final = _motion(puma)
    bounds = payload_bounds(puma)
    accel, w_d, _ = _desired_bounds(trajectory)
    assert len(_RmrcAnalysis(gains, bounds, accel, w_d, None, "pose").frames) == 1
    assert len(_RmrcAnalysis(RMRC, bounds, accel, w_d, None, "pose").frames) == 2
    result = prove_model_error_margin(
        puma, "rmrc", gains, "pose", trajectory, payload_scale=1.5,
        tolerance_position_m=1e-3, tolerance_orientation_deg=0.1, final_q=final)
    diagonal = prove_model_error_margin(
        puma, "rmrc", RMRC, "pose", trajectory, payload_scale=1.5,
        tolerance_position_m=1e-3, tolerance_orientation_deg=0.1, final_q=final)
    assert result.ultimate_position_m > diagonal.ultimate_position_m
    assert result.ultimate_position_m > result.steady_error_estimate["position_m"]
