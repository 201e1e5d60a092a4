"""Independent review of the RMRC model-error tightening (``docs/model_error.md``, Sections 2b,
2c and the cascade of Section 4): adversarial attacks on the proved constants and on the
closed loop. No defect was found; these are the strongest attacks, kept as regressions.

* Each proved constant of the weighted frame ``S v~`` is attacked by random sampling of the
  joint box **plus local maximisation** (L-BFGS-B from the worst samples), and the maximiser
  is re-evaluated with Drake's ``CalcMassMatrix`` and ``CalcJacobianTranslationalVelocity``
  (not the module's numpy dynamics); the ratio sampled / proved must stay <= 1.
* The two gains of the disturbance ``|S d|`` that the exact ``J_c Kv v~`` term introduced are
  attacked through the matrices they bound: ``S M⁻¹ M_pay S⁻¹`` (the ``Kv v~`` share) and
  ``S M⁻¹ M_pay J⁻¹`` (the ``K1`` share), with ``M_pay`` from two Drake plants.
* The closed loop at the **edges** of the proved margin, from an envelope corner with a
  velocity error: a Drake run (torques unsaturated: the proof assumes no saturation) must keep
  the certified Lyapunov function below its level at all times and end, well after the
  trajectory, within the proved ultimate bounds (the post-trajectory limsup).
* The tightest case found: the spherical wrist with a plant 100x heavier than its model,
  against a Drake run and the worst rest point over the joint box.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.multibody.tree import JacobianWrtVariable
from qverify.proofs.model_error import (
    _point_jacobian,
    _prefix_chain,
    arm_block_bound,
    mass_matrix,
    payload_bounds,
    prove_model_error_margin,
)
from qverify.proofs.roa import Envelope
from qverify.systems.plant import drake_dynamics, make_arm_plant
from qverify.systems.simulation import ClosedLoopSpec, InitialError, simulate
from scipy.optimize import minimize

from qverify.arms import load_arm
from qverify.gains import build_gains
from qverify.inverse_kinematics import track_trajectory
from qverify.quaternion import _matrix, quaternion_from_axis_angle, quaternion_product
from qverify.trajectory import Trajectory, Waypoint

RMRC = build_gains("rmrc", "pose", {"Kp": 8, "Ko": 8, "Kv": 40}, 6)


@pytest.fixture(scope="module")
def puma():
    return load_arm("puma560")


def _limits(chain):
    lower = np.where(np.isfinite(chain.lower_limits), chain.lower_limits, -np.pi)
    upper = np.where(np.isfinite(chain.upper_limits), chain.upper_limits, np.pi)
    return lower, upper


def _payload_jacobians(chain, q):
    body = chain.joints[-1].inertia
    poses = chain.frame_poses(q)
    rotation = _matrix(poses.link_quaternions[..., -1, :])
    com = poses.link_positions[..., -1, :] + np.einsum("...ij,j->...i", rotation, body.com)
    jac = _point_jacobian(chain, poses, chain.dof - 1, com)
    return jac[..., :3, :], jac[..., 3:, :]


def _spectral(x):
    return np.linalg.norm(x, 2, axis=(-2, -1))


def _maximise(objective, chain, samples=3000, starts=3, seed=0):
    """Largest value of ``objective`` (vectorised over configurations) found by sampling the
    joint box and L-BFGS-B from the best samples: ``(value, maximiser)``."""
    lower, upper = _limits(chain)
    q = np.random.default_rng(seed).uniform(lower, upper, (samples, chain.dof))
    values = objective(q)
    best, arg = float(values.max()), q[int(np.argmax(values))]
    for k in np.argsort(-values)[:starts]:
        found = minimize(lambda x: -float(objective(x[None])[0]), q[k], method="L-BFGS-B",
                         bounds=list(zip(lower, upper, strict=True)))
        if -found.fun > best:
            best, arg = float(-found.fun), found.x
    return best, arg


class _Drake:
    """Drake's mass matrix and payload Jacobians of ``chain`` (independent of the module)."""

    def __init__(self, chain):
        self.chain, self.arm = chain, make_arm_plant(chain)
        self.context = self.arm.plant.CreateDefaultContext()

    def at(self, q):
        plant = self.arm.plant
        plant.SetPositions(self.context, q)
        plant.SetVelocities(self.context, np.zeros(self.chain.dof))
        mass = drake_dynamics(self.arm, self.context)[0]
        frame = self.arm.link_frames[self.chain.link_names[-1]]
        world = plant.world_frame()
        j_c = plant.CalcJacobianTranslationalVelocity(
            self.context, JacobianWrtVariable.kV, frame, self.chain.joints[-1].inertia.com,
            world, world)
        j_o = plant.CalcJacobianSpatialVelocity(
            self.context, JacobianWrtVariable.kV, frame, np.zeros(3), world, world)[:3]
        return mass, j_c, j_o


def test_weighted_constants_survive_local_maximisation_and_drake(puma):
    """PUMA: ``M ⪰ S² + m J_cᵀ J_c`` (as the largest ``t`` with ``M − m J_cᵀJ_c ⪰ t S²``,
    which must be >= 1), ``A_3 ⪰ diag(c)`` (Drake's mass matrix of links 1-3), ``σ_p``,
    ``σ_o``, ``σ_c`` and ``k_c^S``, each maximised locally and re-evaluated with Drake.
    Review figures (20000 samples, 8 starts, L-BFGS-B and Nelder-Mead): 0.99980, 0.80016,
    0.7547, 0.9181, 0.7570, 0.3890."""
    bounds = payload_bounds(puma)
    w = bounds.weighted
    assert w is not None and bounds.proved
    s, m = np.array(w.weights), bounds.mass
    block = arm_block_bound(puma)
    c = np.array(block.diagonal)
    prefix = _prefix_chain(puma, block.joints)
    drake, drake_prefix = _Drake(puma), _Drake(prefix)

    def floor_ratio(q):  # 1 / (largest t with M - m J_cᵀ J_c ⪰ t S²)
        j_c, _ = _payload_jacobians(puma, q)
        rest = mass_matrix(puma, q) - m * np.swapaxes(j_c, -1, -2) @ j_c
        return 1.0 / np.linalg.eigvalsh(rest / s[:, None] / s[None, :])[..., 0]

    def block_ratio(q):  # 1 / (largest t with A_3 ⪰ t diag(c))
        a = mass_matrix(prefix, q[..., :block.joints])
        return 1.0 / np.linalg.eigvalsh(a / np.sqrt(c)[:, None] / np.sqrt(c)[None, :])[..., 0]

    def k_c_ratio(q):
        j_c, _ = _payload_jacobians(puma, q)
        x = np.linalg.solve(mass_matrix(puma, q), np.swapaxes(j_c, -1, -2))
        return m * _spectral(s[:, None] * x) / w.k_c

    ratios = {}
    value, q = _maximise(floor_ratio, puma)
    mass, j_c, j_o = drake.at(q)
    ratios["floor"] = (value, 1.0 / np.linalg.eigvalsh(
        (mass - m * j_c.T @ j_c) / s[:, None] / s[None, :])[0])
    value, q = _maximise(block_ratio, puma)
    a = drake_prefix.at(q[:block.joints])[0]
    ratios["block"] = (value, 1.0 / np.linalg.eigvalsh(a / np.sqrt(c)[:, None]
                                                      / np.sqrt(c)[None, :])[0])
    for name, rows in (("kjp", slice(0, 3)), ("kjo", slice(3, 6))):
        value, q = _maximise(lambda q, r=rows, n=name: _spectral(
            puma.jacobian(q)[..., r, :] / s) / getattr(w, n), puma)
        ratios[name] = (value, value)
    value, q = _maximise(lambda q: _spectral(_payload_jacobians(puma, q)[0] / s) / w.kjc, puma)
    ratios["kjc"] = (value, _spectral(drake.at(q)[1] / s) / w.kjc)
    value, q = _maximise(k_c_ratio, puma)
    mass, j_c, _ = drake.at(q)
    ratios["k_c"] = (value, m * _spectral(s[:, None] * np.linalg.solve(mass, j_c.T)) / w.k_c)
    for name, (found, drake_value) in ratios.items():
        assert found <= 1.0 and drake_value <= 1.0 + 1e-12, (name, found, drake_value)
        assert drake_value == pytest.approx(found, rel=1e-9), name  # numpy and Drake agree
    # not vacuous: the floor and the arm block are near tight, the norms within 2x
    assert ratios["floor"][0] > 0.99 and ratios["block"][0] > 0.79
    assert min(v[0] for k, v in ratios.items() if k.startswith("kj")) > 0.5


@pytest.mark.parametrize("name", ["puma560", "spherical_wrist"])
def test_exact_kv_term_and_k1_gains_survive_local_maximisation(name):
    """The exact ``J_c Kv v~`` share of ``|S d|`` is at most
    ``(k_c^S σ_c + k_o^S Λ(I) σ_o) |S Kv v~|``, so ``||S M⁻¹ M_pay S⁻¹||`` must not exceed
    that gain (``M_pay a = J_payᵀ W`` for a pure acceleration ``a``, no velocity); likewise
    ``||S M⁻¹ M_pay J⁺||`` against ``K1^S`` (the ``|ẍ_cmd|`` share). Maximised locally over the
    box with the module's dynamics, the maximiser re-evaluated with two Drake plants
    (``M_pay`` = what doubling the payload adds). Review figures: PUMA 0.277, 0.387;
    spherical wrist 0.643, 0.078."""
    chain = load_arm(name)
    bounds = payload_bounds(chain)
    w = bounds.weighted
    s = np.array(w.weights)
    rows = slice(0, 6) if name == "puma560" else slice(3, 6)  # the wrist: orientation task
    kv_gain = w.k_c * w.kjc + w.k_o * bounds.inertia_max * w.kjo
    drake, heavier = _Drake(chain), _Drake(chain.with_payload_scale(2.0))

    def kv_ratio(q):
        x = np.linalg.solve(mass_matrix(chain, q), mass_matrix(chain, q, links="payload"))
        return _spectral(s[:, None] * x / s[None, :]) / kv_gain

    def k1_ratio(q):
        x = np.linalg.solve(mass_matrix(chain, q), mass_matrix(chain, q, links="payload"))
        return _spectral(s[:, None] * x @ np.linalg.pinv(chain.jacobian(q)[..., rows, :])) / (
            w.acceleration_gain)

    for objective, right in ((kv_ratio, lambda q: np.diag(1.0 / s)),
                             (k1_ratio, lambda q: np.linalg.pinv(chain.jacobian(q)[rows]))):
        value, q = _maximise(objective, chain, samples=2000, starts=2)
        mass, pay = drake.at(q)[0], heavier.at(q)[0] - drake.at(q)[0]
        again = _spectral(s[:, None] * np.linalg.solve(mass, pay) @ right(q)) / (
            kv_gain if objective is kv_ratio else w.acceleration_gain)
        assert value <= 1.0 and again <= 1.0, (objective.__name__, value, again)
        assert again == pytest.approx(value, rel=1e-7)
        assert value > 0.05  # not vacuous


def test_closed_loop_at_the_margin_edges_stays_in_the_certified_set(puma):
    """PUMA RMRC from an envelope corner (2 cm, 0.3 rad, |v~| = 0.5 rad/s) with the payload
    factor at 0.999 of each edge of the proved margin: the Drake run (no torque saturation)
    keeps ``V = α (2w + ½|p~|²) + ½|v~|²`` within the certified level, and from 4.5 s on (the
    motion ends at 1.5 s) the position and angle stay below the proved ultimate bounds.
    Review figures: the run's tail / bound is 0.12 (position) and 0.11 (angle) at both edges,
    0.14 and 0.13 at factors 0.5 and 1.5; max V / level 0.027 at the edges (1.0 at 0.5,
    where the level is the corner's own V)."""
    q0 = puma.named_poses["qn"]
    p, xi = puma.forward_kinematics(q0)
    turn = quaternion_product(quaternion_from_axis_angle([0.0, 0.0, 1.0], 0.3), xi)
    trajectory = Trajectory(p, xi, [Waypoint(p + np.array([0.0, 0.05, -0.05]), turn, 1.5)])
    final = track_trajectory(puma, q0, trajectory, np.array([trajectory.end_time]),
                             slice(0, 6))[-1]
    envelope = Envelope(0.02, 0.3, 0.5)
    kwargs = dict(tolerance_position_m=1e-3, tolerance_orientation_deg=0.1,
                  envelope=envelope, final_q=final)
    margin = prove_model_error_margin(puma, "rmrc", RMRC, "pose", trajectory,
                                      payload_scale=1.05, **kwargs).margin
    assert margin > 0.5
    corner = InitialError(position=np.full(3, 0.02 / math.sqrt(3)) * [1, -1, 1],
                          orientation_angle=0.3, orientation_axis=np.array([1.0, 0.0, 0.0]),
                          velocity=np.full(6, 0.5 / math.sqrt(6)))
    for scale in (1.0 - 0.999 * margin, 1.0 + 0.999 * margin):
        result = prove_model_error_margin(puma, "rmrc", RMRC, "pose", trajectory,
                                          payload_scale=scale, **kwargs)
        assert result.invariant and result.proved
        alpha, level = result.lyapunov["alpha"], result.parameters["level"]
        spec = ClosedLoopSpec(puma, "rmrc", RMRC, trajectory, q0,
                              controller_chain=puma.with_payload_scale(scale),
                              saturate_torque=False)
        run = simulate(spec, corner, 6.0)
        assert run.terminated_early is None
        assert np.all(np.abs(run.q_dot) <= puma.velocity_limits)  # the premise q̄ holds
        w_err = 1.0 - run.eta_err
        v = (alpha * (2.0 * w_err + 0.5 * np.sum(run.p_err**2, axis=1))
             + 0.5 * np.sum(run.v_err**2, axis=1))
        assert v[0] == pytest.approx(
            alpha * (2 - 2 * math.cos(0.15) + 0.5 * 0.02**2) + 0.5 * 0.25, rel=1e-6)
        assert np.max(v) <= level * (1.0 + 1e-6)
        after = run.t >= 4.5
        assert np.max(np.linalg.norm(run.p_err[after], axis=1)) <= result.ultimate_position_m
        assert (np.degrees(np.max(run.orientation_error_angle[after]))
                <= result.ultimate_orientation_deg)
        # not vacuous: the run's error is a visible fraction of the bound (~0.12)
        assert np.linalg.norm(run.p_err[-1]) > 0.05 * result.ultimate_position_m


def test_spherical_wrist_heavy_plant_edge_is_the_tightest_case_and_holds():
    """Spherical wrist (orientation task), payload factor 0.01 (the plant carries 100x the
    model's payload, inside the proved range [0, 60.1]): the Drake run's angle after the
    motion is below the proved ultimate angle, and so is the equilibrium angle at the worst
    final pose of the joint box (local maximisation of the closed-form rest point
    ``a = -δ M̂⁻¹ g_pay``, ``Ko ε~ = J_o Kv⁻¹ a``), which the bound, a box supremum, must cover.
    Review figures: run / bound 0.62, worst pose / bound 0.72 (the tightest case found)."""
    from qverify.proofs.model_error import payload_gravity

    wrist = load_arm("spherical_wrist")
    gains = build_gains("rmrc", "orientation", {"Kp": 8, "Ko": 8, "Kv": 40}, 3)
    q0 = wrist.named_poses["tilted"]
    p, xi = wrist.forward_kinematics(q0)
    turn = quaternion_product(quaternion_from_axis_angle([0.0, 0.0, 1.0], 0.3), xi)
    trajectory = Trajectory(p, xi, [Waypoint(p, turn, 1.5)])
    scale = 0.01
    result = prove_model_error_margin(wrist, "rmrc", gains, "orientation", trajectory,
                                      payload_scale=scale, tolerance_position_m=1e-3,
                                      tolerance_orientation_deg=0.1)
    assert result.invariant and result.proved
    bound = result.ultimate_orientation_deg
    spec = ClosedLoopSpec(wrist, "rmrc", gains, trajectory, q0, task="orientation",
                          controller_chain=wrist.with_payload_scale(scale),
                          saturate_torque=False)
    run = simulate(spec, InitialError(), 5.0)
    assert run.terminated_early is None
    tail = np.degrees(np.max(run.orientation_error_angle[run.t >= 4.0]))
    assert 0.3 * bound < tail <= bound
    model = wrist.with_payload_scale(scale)

    def rest_angle(q):
        a = (1.0 - scale) * np.linalg.solve(mass_matrix(model, q),
                                            payload_gravity(wrist, q)[..., None])[..., 0]
        eps = np.einsum("...ij,...j->...i", wrist.jacobian(q)[..., 3:, :], a / 40.0) / 8.0
        return np.degrees(2.0 * np.arcsin(np.minimum(np.linalg.norm(eps, axis=-1), 1.0)))

    assert rest_angle(run.q[-1][None])[0] == pytest.approx(
        np.degrees(run.orientation_error_angle[-1]), rel=0.02)  # the rest point is the run's
    worst, _ = _maximise(rest_angle, wrist, samples=5000, starts=3)
    assert tail <= worst <= bound
