"""Proofs: closed forms against SDPs, certificates against the exact dynamics, brackets."""

from __future__ import annotations

import numpy as np
import pytest
from qverify.proofs.gain_conditions import (
    check_condition_59,
    check_condition_63,
    check_condition_64,
    check_full_matrix_rmrc,
    condition_59_bound,
    rac_q_matrix,
    rmrc_q_matrix,
    sampled_workspace_alpha,
)
from qverify.proofs.instability import (
    check_e2_unstable_rac,
    check_e2_unstable_rmrc,
    chetaev_certificate,
    rac_linearization,
    rmrc_linearization,
)
from qverify.proofs.jacobian_bounds import jacobian_bounds, proved_jacobian_bounds
from qverify.proofs.roa import (
    EmpiricalRoa,
    Envelope,
    RacRegion,
    RmrcRegion,
    sample_rac_convergence,
    sample_rmrc_convergence,
)
from qverify.proofs.sampled_data import check_sampled_data, velocity_loop_poles
from qverify.proofs.status import Status
from qverify.proofs.suite import ProofInputs, prove

from qverify.arms import load_arm
from qverify.error_dynamics import (
    rac_orientation_lyapunov,
    rac_orientation_lyapunov_rate,
    rac_orientation_rates,
    rmrc_error_rates,
    rmrc_lyapunov,
    rmrc_lyapunov_rate,
)
from qverify.gains import RacGains, RmrcGains
from qverify.kinematics import DHRow, SerialChain
from qverify.quaternion import quaternion_from_axis_angle, quaternion_product
from qverify.trajectory import Trajectory, Waypoint


def _random_spd(rng, size, low=1.0, high=60.0):
    basis, _ = np.linalg.qr(rng.normal(size=(size, size)))
    return basis @ np.diag(rng.uniform(low, high, size)) @ basis.T


@pytest.fixture(scope="module")
def puma():
    return load_arm("puma560")


@pytest.fixture(scope="module")
def puma_bounds(puma):
    return jacobian_bounds(puma, samples=4000)


def test_condition_59_sdp_matches_closed_form_on_120_random_gain_sets():
    rng = np.random.default_rng(59)
    for _ in range(120):
        gains = RmrcGains(_random_spd(rng, 3), _random_spd(rng, 3), _random_spd(rng, 6))
        kjp, kjo = rng.uniform(0.2, 3.0), rng.uniform(0.5, 3.0)
        result = check_condition_59(gains, kjp, kjo)
        assert result.check.status is Status.PASS, result.check.reason
        assert result.sdp_max == pytest.approx(result.closed_form_max, rel=1e-6)
        lm = [np.linalg.eigvalsh(g)[0] for g in (gains.Kp, gains.Ko, gains.Kv)]
        # Independent re-check: Q is singular exactly at the closed-form bound, PD below it.
        at = np.linalg.eigvalsh(rmrc_q_matrix(result.closed_form_max, *lm, kjp, kjo))[0]
        below = np.linalg.eigvalsh(rmrc_q_matrix(0.999 * result.closed_form_max, *lm, kjp, kjo))[0]
        above = np.linalg.eigvalsh(rmrc_q_matrix(1.001 * result.closed_form_max, *lm, kjp, kjo))[0]
        assert abs(at) < 1e-9 * max(lm) and below > 0 and above < 0
        assert result.lambda_min_q > 0  # Q(chosen α) ≻ 0, re-checked by numpy


def test_full_matrix_form_matches_closed_form_and_beats_59():
    rng = np.random.default_rng(60)
    for _ in range(100):
        gains = RmrcGains(_random_spd(rng, 3), _random_spd(rng, 3), _random_spd(rng, 6))
        kjp, kjo = rng.uniform(0.2, 3.0), rng.uniform(0.5, 3.0)
        full = check_full_matrix_rmrc(gains, kjp, kjo)
        assert full.check.status is Status.PASS, full.check.reason
        assert full.sdp_max == pytest.approx(full.closed_form_max, rel=1e-5)
        lm = [np.linalg.eigvalsh(g)[0] for g in (gains.Kp, gains.Ko, gains.Kv)]
        assert full.closed_form_max >= condition_59_bound(*lm, kjp, kjo)
        # Sampled N(J) at the chosen α is positive definite for random norm-bounded J.
        alpha = full.chosen
        for _ in range(20):
            j_p = rng.normal(size=(3, 6))
            j_o = rng.normal(size=(3, 6))
            j_p *= kjp / np.linalg.norm(j_p, 2)
            j_o *= kjo / np.linalg.norm(j_o, 2)
            n = np.block(
                [
                    [alpha * gains.Kp, np.zeros((3, 3)), -alpha / 2 * j_p],
                    [np.zeros((3, 3)), alpha * gains.Ko, -alpha / 2 * j_o],
                    [-alpha / 2 * j_p.T, -alpha / 2 * j_o.T, gains.Kv],
                ]
            )
            assert np.linalg.eigvalsh(n)[0] > 0


def test_rac_conditions_63_64_sdp_match_closed_form_on_100_random_gain_sets():
    rng = np.random.default_rng(64)
    for _ in range(100):
        gains = RacGains(
            _random_spd(rng, 3),
            _random_spd(rng, 3),
            _random_spd(rng, 3, 5, 200),
            float(rng.uniform(2, 40)),
        )
        w_d_max = float(rng.uniform(0.0, 3.0))
        c63, c64 = check_condition_63(gains), check_condition_64(gains, w_d_max)
        assert c63.check.status is Status.PASS and c64.check.status is Status.PASS
        assert c63.sdp_max == pytest.approx(np.linalg.eigvalsh(gains.Kvp)[0], rel=1e-6)
        assert c64.sdp_max == pytest.approx(c64.closed_form_max, rel=1e-6)
        # Q_o is singular or V_o is semidefinite exactly at β_max.
        lam_inverse = 1 / np.linalg.eigvalsh(gains.Kpo)[-1]
        beta = c64.closed_form_max
        q_min = np.linalg.eigvalsh(rac_q_matrix(beta, gains, w_d_max))[0]
        assert min(abs(q_min), abs(beta**2 - 2 * lam_inverse)) < 1e-7 * (1 + gains.kv)


def test_invalid_gains_are_failed_checks_not_crashes(puma):
    p, xi = puma.forward_kinematics(puma.named_pose("qn"))
    trajectory = Trajectory(p, xi, [])
    cases = [
        ({"Kp": 8, "Ko": [8, -1, 8], "Kv": 40}, "rmrc", "Ko: expected a positive-definite"),
        ({"Kp": 8, "Ko": 8, "Kv": [[40, 1], [1, 40]]}, "rmrc", "Kv: expected a 6x6 matrix"),
        ({"Kp": [[8, 1, 0], [0, 8, 0], [0, 0, 8]], "Ko": 8, "Kv": 40}, "rmrc", "symmetric"),
        ({"Kpp": 100, "Kvp": 20, "Kpo": 100, "kv": [10, 20, 30]}, "rac", "Kvo = kv I"),
        ({"Kpp": 100, "Kvp": 20, "Kpo": 100}, "rac", "missing ['kv']"),
    ]
    for gains, controller, message in cases:
        report = prove(ProofInputs(puma, controller, gains, trajectory, puma.named_pose("qn")))
        assert report.verdict is Status.FAIL
        assert report.check("gains_valid").status is Status.FAIL
        assert message in report.check("gains_valid").reason
        assert all(c.status is Status.SKIPPED for c in report.checks[1:])


def test_proved_jacobian_bounds_dominate_samples(puma, rng):
    for chain in (puma, load_arm("spherical_wrist")):
        kjp, kjo = proved_jacobian_bounds(chain)
        lower = np.where(np.isfinite(chain.lower_limits), chain.lower_limits, -np.pi)
        upper = np.where(np.isfinite(chain.upper_limits), chain.upper_limits, np.pi)
        q = rng.uniform(lower, upper, size=(20000, chain.dof))  # the bounds hold within limits
        jacobian = chain.jacobian(q)
        assert np.max(np.linalg.norm(jacobian[:, :3], 2, axis=(1, 2))) <= kjp * (1 + 1e-12)
        assert np.max(np.linalg.norm(jacobian[:, 3:], 2, axis=(1, 2))) <= kjo * (1 + 1e-12)
    bounds = jacobian_bounds(puma, samples=3000)
    assert bounds.kJp_sampled <= bounds.kJp and bounds.kJo_sampled <= bounds.kJo
    assert bounds.kJo_sampled == pytest.approx(np.sqrt(3), rel=1e-6)  # axes 2 and 3 parallel


def test_jacobian_bound_is_tight_for_a_planar_arm_with_one_link():
    """One revolute joint and a link of length 0.7: ||J_p|| = 0.7 exactly for every q."""
    chain = SerialChain.from_dh("pendulum", [DHRow(a=0.7, alpha=0.0, d=0.0)])
    kjp, kjo = proved_jacobian_bounds(chain)
    assert kjp == pytest.approx(0.7) and kjo == pytest.approx(1.0)
    assert np.linalg.norm(chain.jacobian(np.array([0.3]))[:3], 2) == pytest.approx(0.7)


def test_vdot_negative_at_1e5_states_in_rmrc_certified_set(puma, puma_bounds, rng):
    """V_dot < 0 under the exact (57) at 10^5 random states with V < 4α, with J drawn from
    the arm's configurations (which obey the proved bounds) and |w_d| <= its bound."""
    gains = RmrcGains(
        _random_spd(rng, 3, 2, 20), _random_spd(rng, 3, 2, 20), _random_spd(rng, 6, 10, 60)
    )
    result = check_condition_59(gains, puma_bounds.kJp, puma_bounds.kJo)
    region = RmrcRegion(result.chosen, "condition_59")
    count = 100_000
    q = rng.uniform(puma.lower_limits, puma.upper_limits, size=(count, 6))
    jacobian = puma.jacobian(q)
    axis = rng.normal(size=(count, 3))
    theta = rng.uniform(0.0, 2 * np.pi, count)
    xi = quaternion_from_axis_angle(axis, theta)
    v_err = rng.normal(size=(count, 6)) * rng.uniform(0, 1, (count, 1)) * np.sqrt(region.level)
    p_err = rng.normal(size=(count, 3)) * rng.uniform(0, 1, (count, 1))
    w_d = rng.normal(size=(count, 3)) * 0.5
    inside = region.contains_states(p_err, xi[:, 0], xi[:, 1:], v_err)
    assert inside.sum() > 20000
    v_dot = rmrc_lyapunov_rate(
        region.alpha,
        p_err,
        xi[:, 0],
        xi[:, 1:],
        v_err,
        gains.Kp,
        gains.Ko,
        gains.Kv,
        jacobian[:, :3],
        jacobian[:, 3:],
        w_d,
    )
    assert np.all(v_dot[inside] < 0)
    # The scalar bound of the paper holds at every state, inside or not.
    z = np.stack(
        [
            np.linalg.norm(p_err, axis=1),
            np.linalg.norm(xi[:, 1:], axis=1),
            np.linalg.norm(v_err, axis=1),
        ],
        axis=1,
    )
    lm = [np.linalg.eigvalsh(g)[0] for g in (gains.Kp, gains.Ko, gains.Kv)]
    q_matrix = rmrc_q_matrix(region.alpha, *lm, puma_bounds.kJp, puma_bounds.kJo)
    bound = -np.einsum("ni,ij,nj->n", z, q_matrix, z) - 0.5 * region.alpha * lm[1] * (
        1 - xi[:, 0] ** 2
    )
    assert np.all(v_dot <= bound + 1e-9 * (1 + np.abs(bound)))


def test_vdot_negative_at_1e5_states_in_rac_certified_set(rng):
    gains = RacGains(_random_spd(rng, 3), _random_spd(rng, 3), _random_spd(rng, 3, 10, 80), 12.0)
    w_d_max = 0.8
    beta = check_condition_64(gains, w_d_max).chosen
    region = RacRegion(beta, gains.Kpo, kJo=1.0)
    count = 100_000
    xi = quaternion_from_axis_angle(rng.normal(size=(count, 3)), rng.uniform(0, 2 * np.pi, count))
    w_err = rng.normal(size=(count, 3)) * rng.uniform(0, 1, (count, 1)) * 20
    w_d = rng.normal(size=(count, 3))
    w_d *= (rng.uniform(0, w_d_max, count) / np.linalg.norm(w_d, axis=1))[:, None]
    inside = region.contains_states(xi[:, 0], xi[:, 1:], w_err)
    assert inside.sum() > 20000
    v_dot = rac_orientation_lyapunov_rate(
        beta, xi[:, 0], xi[:, 1:], w_err, gains.Kpo, gains.kv, w_d
    )
    assert np.all(v_dot[inside] < 0)


def test_lyapunov_rates_match_numerical_derivatives(rng):
    gains = RmrcGains(_random_spd(rng, 3), _random_spd(rng, 3), _random_spd(rng, 6))
    p, v = rng.normal(size=3), rng.normal(size=6)
    xi = quaternion_from_axis_angle(rng.normal(size=3), 2.0)
    j_p, j_o, w_d = rng.normal(size=(3, 6)), rng.normal(size=(3, 6)), rng.normal(size=3)
    rates = rmrc_error_rates(p, xi[0], xi[1:], v, gains.Kp, gains.Ko, gains.Kv, j_p, j_o, w_d)
    step = 1e-6

    def value(sign):
        return rmrc_lyapunov(
            3.0,
            p + sign * step * rates[0],
            xi[0] + sign * step * rates[1],
            xi[1:] + sign * step * rates[2],
            v + sign * step * rates[3],
        )

    numerical = (value(1) - value(-1)) / (2 * step)
    exact = rmrc_lyapunov_rate(
        3.0, p, xi[0], xi[1:], v, gains.Kp, gains.Ko, gains.Kv, j_p, j_o, w_d
    )
    assert exact == pytest.approx(numerical, rel=1e-6)
    # (57) keeps |xi~| = 1: d/dt (eta^2 + |eps|^2) = 0.
    assert xi[0] * rates[1] + xi[1:] @ rates[2] == pytest.approx(0.0, abs=1e-12)
    rac = RacGains(_random_spd(rng, 3), _random_spd(rng, 3), _random_spd(rng, 3), 7.0)
    w = rng.normal(size=3)
    eta_rate, eps_rate, w_rate = rac_orientation_rates(xi[0], xi[1:], w, rac.Kpo, rac.kv, w_d)

    def rac_value(sign):
        return rac_orientation_lyapunov(
            0.05,
            xi[0] + sign * step * eta_rate,
            xi[1:] + sign * step * eps_rate,
            w + sign * step * w_rate,
            np.linalg.inv(rac.Kpo),
        )

    numerical = (rac_value(1) - rac_value(-1)) / (2 * step)
    exact = rac_orientation_lyapunov_rate(0.05, xi[0], xi[1:], w, rac.Kpo, rac.kv, w_d)
    assert exact == pytest.approx(numerical, rel=1e-6)


def test_roa_level_is_bracketed_by_e2(puma_bounds):
    """c = V(E2) = 4α is certified; any larger level contains E2, an equilibrium of (57)
    that never reaches E1: V(E2) is the obstruction."""
    gains = RmrcGains.from_values(8, 8, 40, 6)
    alpha = check_condition_59(gains, puma_bounds.kJp, puma_bounds.kJo).chosen
    region = RmrcRegion(alpha, "condition_59")
    e2 = (np.zeros(3), np.array(-1.0), np.zeros(3), np.zeros(6))
    assert rmrc_lyapunov(alpha, *e2) == pytest.approx(region.level)
    assert not region.contains_states(*e2)
    assert rmrc_lyapunov(alpha, *e2) < region.level * (1 + 1e-3)  # inside any larger level
    rates = rmrc_error_rates(
        *e2,
        gains.Kp,
        gains.Ko,
        gains.Kv,
        np.ones((3, 6)),
        np.ones((3, 6)),
        np.array([0.0, 0.3, 0.0]),
    )
    assert all(np.allclose(r, 0.0) for r in rates)  # E2 is an equilibrium
    # Along the orientation axis the certified set ends exactly at E2's angle, 2π.
    assert region.contains(Envelope(0.0, 2 * np.pi - 1e-3, 0.0))
    assert not region.contains(Envelope(0.0, 2 * np.pi, 0.0))


def test_envelope_membership_and_largest_envelope(puma_bounds):
    gains = RmrcGains.from_values(8, 8, 40, 6)
    alpha = check_condition_59(gains, puma_bounds.kJp, puma_bounds.kJo).chosen
    region = RmrcRegion(alpha, "condition_59")
    envelope = Envelope(0.05, np.radians(45), 0.5)
    scale = region.largest_scale(envelope)
    assert region.contains(envelope.scaled(scale * 0.999))
    assert not region.contains(envelope.scaled(scale * 1.001))
    # Closed form along the velocity axis: v^2 / 2 < 4α.
    assert region.largest_scale(Envelope(0, 0, 1.0)) == pytest.approx(np.sqrt(8 * alpha), rel=1e-9)


def test_e2_eigenvalues_match_closed_form_and_chetaev_rechecks(puma, rng):
    gains = RmrcGains(_random_spd(rng, 3), _random_spd(rng, 3), _random_spd(rng, 6))
    jacobian = puma.jacobian(puma.named_pose("qn"))
    w_d = np.array([0.3, -0.2, 0.5])
    check, certificate = check_e2_unstable_rmrc(gains, jacobian[:3], jacobian[3:], w_d)
    assert check.status is Status.PASS, check.reason
    block = 0.5 * gains.Ko + np.array(
        [[0, -w_d[2], w_d[1]], [w_d[2], 0, -w_d[0]], [-w_d[1], w_d[0], 0]]
    )
    expected = np.sort_complex(np.linalg.eigvals(block))
    assert np.allclose(
        np.sort_complex(np.array(check.details["e2_unstable_eigenvalues"])), expected, atol=1e-9
    )
    assert np.min(expected.real) >= 0.5 * np.linalg.eigvalsh(gains.Ko)[0] - 1e-12
    a = rmrc_linearization(gains, jacobian[:3], jacobian[3:], w_d, -1.0)
    p = certificate.p
    assert np.linalg.eigvalsh(a.T @ p + p @ a)[0] > 0 and np.linalg.eigvalsh(p)[-1] > 0
    at_e1 = rmrc_linearization(gains, jacobian[:3], jacobian[3:], w_d, +1.0)
    assert np.max(np.linalg.eigvals(at_e1).real) < 0
    # RAC with w_d = 0: the saddle root of λ^2 + kv λ - λ(Kpo)/2 = 0.
    rac = RacGains.from_values(100, 20, [25, 36, 49], 10)
    check, _ = check_e2_unstable_rac(rac, np.zeros(3))
    roots = [(-10 + np.sqrt(100 + 2 * k)) / 2 for k in (25, 36, 49)]
    assert np.allclose(np.sort(np.real(check.details["e2_unstable_eigenvalues"])), np.sort(roots))
    chetaev, sdp_cert, lyap_cert = chetaev_certificate(rac_linearization(rac, np.zeros(3), -1.0))
    assert chetaev.status is Status.PASS
    assert lyap_cert is not None and lyap_cert.valid


def test_sampled_velocity_loop_kv_t_threshold_is_two():
    for kv_t, stable in ((1.99, True), (2.01, False), (1.0, True), (2.5, False)):
        radius = np.max(np.abs(velocity_loop_poles(np.eye(6) * kv_t * 1000.0, 1e-3)))
        assert bool(radius < 1.0) is stable
        assert radius == pytest.approx(abs(1 - kv_t), abs=1e-12)


def test_sampled_data_check_and_lowest_rate(puma):
    jacobian = puma.jacobian(puma.named_pose("qn"))
    gains = RmrcGains.from_values(8, 8, 40, 6)
    result = check_sampled_data(gains, jacobian, slice(0, 6), 1000.0)
    assert result.check.status is Status.PASS
    lowest = result.lowest_stable_rate_hz
    assert 20.0 < lowest < 1000.0  # at least the velocity loop's Kv / 2
    assert check_sampled_data(gains, jacobian, slice(0, 6), lowest * 1.01).check.status is (
        Status.PASS
    )
    assert check_sampled_data(gains, jacobian, slice(0, 6), lowest * 0.99).check.status is (
        Status.FAIL
    )


def test_empirical_roa_reports_and_finds_no_falsification(puma, puma_bounds):
    gains = RmrcGains.from_values(8, 8, 40, 6)
    alpha = check_condition_59(gains, puma_bounds.kJp, puma_bounds.kJo).chosen
    region = RmrcRegion(alpha, "condition_59")
    jacobian = puma.jacobian(puma.named_pose("qn"))
    empirical = sample_rmrc_convergence(
        gains,
        region,
        Envelope(0.05, np.radians(45), 0.5),
        jacobian[:3],
        jacobian[3:],
        0.5,
        count=10_000,
        scale_max=8.0,
        workers=2,
    )
    assert empirical.samples == 10_000 and empirical.falsifications == 0
    assert empirical.summary()["converged_fraction"] > 0.99
    assert empirical.bins and sum(b["count"] for b in empirical.bins) == 10_000
    rac = RacGains.from_values(100, 20, 100, 20)
    rac_region = RacRegion(check_condition_64(rac, 0.5).chosen, rac.Kpo, puma_bounds.kJo)
    rac_empirical = sample_rac_convergence(
        rac, rac_region, Envelope(0.05, np.radians(45), 0.5), 0.5, count=10_000, workers=2
    )
    assert rac_empirical.falsifications == 0
    # A falsification is a confirmed counterexample, never merely a slow sample.
    fake = EmpiricalRoa(
        3, np.array([True, False, False]), np.array([True, True, False]), np.zeros(3), np.zeros(3)
    )
    assert fake.falsifications == 0
    fake.counterexamples.append({"sample": 1, "converged": False})
    assert fake.falsifications == 1


def test_prove_suite_on_puma_with_squad_decides_condition_64(puma):
    q0 = puma.named_pose("qn")
    p, xi = puma.forward_kinematics(q0)
    turn = quaternion_product(quaternion_from_axis_angle([0, 0, 1], 0.5), xi)
    waypoints = [Waypoint(p + [0, 0.05, 0], turn, 1.5), Waypoint(p, xi, 1.5)]
    envelope = Envelope(0.05, np.radians(45), 0.5)
    rmrc = prove(
        ProofInputs(
            puma,
            "rmrc",
            {"Kp": 8, "Ko": 8, "Kv": 40},
            Trajectory(p, xi, waypoints),
            q0,
            control_rate_hz=1000,
            envelope=envelope,
            min_singularity_margin=0.02,
        )
    )
    assert rmrc.verdict is Status.PASS, [c.as_dict() for c in rmrc.checks]
    assert rmrc.certificate["alpha"] < rmrc.certificate["alpha_max"]
    assert rmrc.certificate["kJp_sampled"] <= rmrc.certificate["kJp"]
    rac = prove(
        ProofInputs(
            puma,
            "rac",
            {"Kpp": 100, "Kvp": 20, "Kpo": 100, "kv": 20},
            Trajectory(p, xi, waypoints, interpolation="squad"),
            q0,
            envelope=envelope,
        )
    )
    # The squad's sup ||w_d|| is a proved bound, so (64) is decided; its value is held to
    # the closed form of (64) at that bound.
    c64 = rac.check("condition_64")
    assert c64.status is Status.PASS, c64.reason
    from qverify.proofs.gain_conditions import condition_64_bound

    from qverify.gains import build_gains

    gains = build_gains("rac", "pose", {"Kpp": 100, "Kvp": 20, "Kpo": 100, "kv": 20}, 6)
    assert rac.certificate["beta_max"] == pytest.approx(
        condition_64_bound(gains, rac.certificate["w_d_max"]), rel=1e-12
    )
    assert rac.certificate["w_d_max_exact"] is True
    assert rac.check("sampled_data").status is Status.SKIPPED


def test_sampled_workspace_alpha_is_an_estimate_above_the_proof(puma, puma_bounds):
    gains = RmrcGains.from_values([5, 20, 40], [4, 30, 10], np.diag([20, 60, 30, 40, 80, 50]), 6)
    q = np.random.default_rng(3).uniform(puma.lower_limits, puma.upper_limits, (3000, 6))
    estimate = sampled_workspace_alpha(gains, puma.jacobian(q))
    proved = check_full_matrix_rmrc(gains, puma_bounds.kJp, puma_bounds.kJo).closed_form_max
    assert estimate > proved  # the sampled value may be too optimistic: never used to certify


def test_sos_bracket_at_v_e2_and_the_false_pass_trap():
    """MATH.md's measured case: Kpo = 25, kv = 10, β = 0.1, w_d = 0."""
    from qverify.proofs.sos import rac_sos_certificate

    gains = RacGains.from_values(100, 20, 25, 10)
    below = rac_sos_certificate(gains, 0.1, 3.99)
    above = rac_sos_certificate(gains, 0.1, 4.01)
    assert below.verified and below.min_gram_eigenvalue > -1e-7 and below.identity_residual < 1e-6
    assert not above.verified
    # The strict term that also vanishes at E2 "certifies" a level beyond V(E2): the trap.
    trap = rac_sos_certificate(gains, 0.1, 4.1, vanishing_only_at_e1=False)
    assert trap.verified
    # CSDP cross-check below the bracket.
    assert rac_sos_certificate(gains, 0.1, 3.9, solver="csdp").verified


def test_e2_unwinding_detected_from_logged_eta(puma):
    from qverify.proofs.evidence import detect_unwinding, e2_unwinding_run
    from qverify.systems.simulation import ClosedLoopSpec

    q0 = puma.named_pose("qn")
    p, xi = puma.forward_kinematics(q0)
    spec = ClosedLoopSpec(
        puma, "rmrc", RmrcGains.from_values(8, 8, 40, 6), Trajectory(p, xi, []), q0
    )
    evidence = e2_unwinding_run(spec)
    assert evidence.started_near_e2 and evidence.left_e2 and evidence.reached_e1
    assert 0.0 < evidence.leave_time_s < 6.0
    staying = detect_unwinding(np.array([0.0, 1.0]), np.array([-0.99, -0.999]))
    assert staying.started_near_e2 and not staying.left_e2
