"""The full-rank tube: a proved Lipschitz constant of J, a proved σ_min along the desired
path, and a tube that closes for small envelopes. References: finite differences of J at
random pairs, dense inverse kinematics along the path, a Drake run."""

from __future__ import annotations

import numpy as np
import pytest
from qverify.proofs.full_rank import (
    _task_extents,
    jacobian_lipschitz,
    path_sigma_lower_bound,
    refine_path,
)
from qverify.proofs.roa import Envelope
from qverify.proofs.suite import ProofInputs, prove

from qverify.arms import BUNDLED_ARMS, load_arm
from qverify.inverse_kinematics import _newton, newton_batch, track_trajectory
from qverify.kinematics import singularity_margin, task_rows
from qverify.quaternion import quaternion_from_axis_angle, quaternion_product
from qverify.trajectory import Trajectory, Waypoint


def _box(chain):
    lower = np.where(np.isfinite(chain.lower_limits), chain.lower_limits, -np.pi)
    upper = np.where(np.isfinite(chain.upper_limits), chain.upper_limits, np.pi)
    return lower, upper


@pytest.mark.parametrize("name", [a for a in BUNDLED_ARMS if not a.endswith("_urdf")])
@pytest.mark.parametrize("task", ["pose", "position", "orientation"])
def test_jacobian_lipschitz_bound_holds_at_random_pairs(name, task):
    chain = load_arm(name)
    rows = task_rows(task)
    bound = jacobian_lipschitz(chain, rows)
    rng = np.random.default_rng(1)
    lower, upper = _box(chain)
    q = rng.uniform(lower, upper, size=(3000, chain.dof))
    q2 = q + rng.normal(size=q.shape) * 10 ** rng.uniform(-4, 0, (3000, 1))
    difference = np.linalg.norm(chain.jacobian(q)[:, rows] - chain.jacobian(q2)[:, rows], 2,
                                axis=(1, 2))
    ratio = difference / np.linalg.norm(q - q2, axis=1)
    assert np.max(ratio) <= bound
    assert np.max(ratio) >= 0.2 * bound  # not vacuous


def _turning_path(puma):
    """``(q0, trajectory, rows, lipschitz, extents)``: 10 cm and 0.6 rad from ``qn`` in 2 s."""
    q0 = puma.named_pose("qn")
    p, xi = puma.forward_kinematics(q0)
    turn = quaternion_product(quaternion_from_axis_angle([1, 0, 0], 0.6), xi)
    trajectory = Trajectory(p, xi, [Waypoint(p + [0.05, 0.1, 0.0], turn, 2.0)])
    rows = slice(0, 6)
    return q0, trajectory, rows, jacobian_lipschitz(puma, rows), _task_extents(trajectory, "pose")


def test_path_sigma_bound_is_below_a_dense_path(puma):
    q0, trajectory, rows, lipschitz, extents = _turning_path(puma)
    coarse = np.linspace(0, 2, 801)
    path = track_trajectory(puma, q0, trajectory, coarse, rows)
    bound = path_sigma_lower_bound(coarse, singularity_margin(puma.jacobian(path)), extents,
                                   lipschitz)
    dense = np.linspace(0, 2, 8001)
    dense_sigma = singularity_margin(puma.jacobian(track_trajectory(puma, q0, trajectory, dense,
                                                                    rows)))
    assert 0 < bound <= np.min(dense_sigma)
    assert bound > 0.9 * np.min(dense_sigma)


@pytest.mark.parametrize("name", ["puma560", "panda"])
def test_batched_newton_matches_one_solve_per_row(name):
    """The batch takes each row's own damped steps: it lands where a lone solve lands, on the
    same branch, for a square and a redundant arm."""
    chain = load_arm(name)
    rng = np.random.default_rng(4)
    lower, upper = _box(chain)
    start = rng.uniform(0.7 * lower, 0.7 * upper, size=(200, chain.dof))
    start = start[singularity_margin(chain.jacobian(start)) > 0.1][:12]  # Newton converges
    goal_q = start + rng.normal(scale=0.05, size=start.shape)
    p_goal, xi_goal = chain.forward_kinematics(goal_q)
    rows = slice(0, 6)
    batch, residual = newton_batch(chain, start, p_goal, xi_goal, rows)
    for k in range(len(start)):
        alone, alone_residual = _newton(chain, start[k], p_goal[k], xi_goal[k], rows)
        assert np.allclose(batch[k], alone, atol=1e-10)
        assert residual[k] < 1e-10 and alone_residual < 1e-10
    p, xi = chain.forward_kinematics(batch)
    assert np.allclose(p, p_goal, atol=1e-11) and np.allclose(xi, xi_goal, atol=1e-11)


def test_refined_path_solves_the_path_and_meets_its_interval_rule(puma):
    """Every refined sample reaches the desired pose at its time, stays on the continuation
    branch of a sequential solve, and every interval satisfies the refinement's rule."""
    q0, trajectory, rows, lipschitz, extents = _turning_path(puma)
    coarse = np.linspace(0, 2, 41)
    t, q = refine_path(puma, trajectory, rows, coarse,
                       track_trajectory(puma, q0, trajectory, coarse, rows), lipschitz, extents)
    assert len(t) > 4 * len(coarse) and np.all(np.diff(t) > 0)
    desired = trajectory.evaluate(t)
    position, quaternion = puma.forward_kinematics(q)
    assert np.allclose(position, desired.p, atol=1e-10)
    assert np.allclose(quaternion, desired.xi, atol=1e-10)
    sequential = track_trajectory(puma, q0, trajectory, t, rows)
    assert np.allclose(q, sequential, atol=1e-8)
    sigma = singularity_margin(puma.jacobian(q))
    speed = max(peak for *_, peak in extents)
    assert np.all(4 * lipschitz * speed * 0.5 * np.diff(t)
                  <= 0.09 * np.minimum(sigma[:-1], sigma[1:]) ** 2)


@pytest.fixture(scope="module")
def puma():
    return load_arm("puma560")


def test_tube_closes_for_a_small_envelope_and_a_drake_run_stays_inside(puma):
    from qverify.systems.simulation import ClosedLoopSpec, InitialError, simulate

    from qverify.gains import RmrcGains

    q0 = puma.named_pose("qn")
    p, xi = puma.forward_kinematics(q0)
    trajectory = Trajectory(p, xi, [Waypoint(p + [0.0, 0.02, 0.0], xi, 2.0)])
    envelope = Envelope(1e-5, 1e-5, 1e-5)  # the tube closes only for small envelopes
    gains = {"Kp": 20, "Ko": 20, "Kv": 80}
    report = prove(ProofInputs(puma, "rmrc", gains, trajectory, q0, envelope=envelope))
    tube = report.certificate["full_rank"]
    assert tube["proved"], tube
    assert tube["sigma_min_tube"] > 0
    spec = ClosedLoopSpec(puma, "rmrc", RmrcGains.from_values(20, 20, 80, 6), trajectory, q0)
    run = simulate(spec, InitialError(position=np.array([1e-5, 0, 0]), velocity=np.full(6, 4e-6)),
                   duration=2.5)
    desired = track_trajectory(puma, q0, trajectory, run.t, slice(0, 6))
    deviation = np.linalg.norm(run.q - desired, axis=1)
    assert deviation[0] <= tube["max_initial_joint_deviation"]
    assert np.max(deviation) < tube["tube_radius"]
    assert np.min(run.sigma_min) >= tube["sigma_min_tube"]
