"""The preimage branch and bound (qverify.proofs.preimage_bnb) against independent figures:
the chain's own kinematics, finite differences, and dense sampling inside the cells it
classified."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from qverify.proofs import preimage_bnb as bnb

from qverify.config import load_config
from qverify.kinematics import elementary_quaternion
from qverify.trajectory import Trajectory, Waypoint

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
MARGIN = 0.02


@pytest.fixture(scope="module")
def puma():
    config = load_config(EXAMPLES / "puma560_rmrc.yaml")
    return config.chain, np.asarray(config.start_q, dtype=float), config.trajectory


def _product(a, b):
    w1, v1, w2, v2 = a[..., :1], a[..., 1:], b[..., :1], b[..., 1:]
    return np.concatenate([w1 * w2 - np.sum(v1 * v2, -1, keepdims=True),
                           w1 * v2 + w2 * v1 + np.cross(v1, v2)], axis=-1)


def _moving(chain, q0, duration=1.0):
    """A short move from the start pose: 3 mm along y and 0.5° about z."""
    p0, xi0 = chain.forward_kinematics(q0)
    turn = elementary_quaternion([0.0, 0.0, 1.0], math.radians(0.5))
    return Trajectory(p0, xi0, [Waypoint(p0 + [0.0, 0.003, 0.0], _product(xi0, turn), duration)])


def _samples(leaves, index, count, rng):
    lower, upper = leaves["lower"], leaves["upper"]
    span = upper - lower
    side = float(bnb._SIDE)
    lo, hi = leaves["lo"][index] / side, leaves["hi"][index] / side
    u = rng.uniform(size=(len(index), count, lo.shape[1]))
    point = lo[:, None, :] + u * (hi - lo)[:, None, :]
    delta = lower + point[..., :-1] * span
    t = leaves["t_start"] + point[..., -1] * (leaves["t_end"] - leaves["t_start"])
    t, delta = t.reshape(-1), delta.reshape(-1, len(lower))
    times, reference = leaves["reference_times"], leaves["reference"]
    if times[-1] > times[0]:  # q = q_r(t) + δ, q_r piecewise linear
        q_r = np.stack([np.interp(t, times, reference[:, j]) for j in range(len(lower))], 1)
    else:
        q_r = reference[0][None, :]
    return q_r + delta, t


def _error_level(chain, trajectory, q, t):
    """``W = 2 (1 - |η~|) + |p~|²/2`` from the chain's kinematics (not the module's kernel)."""
    p, xi = chain.forward_kinematics(q)
    desired = trajectory.evaluate(t)
    eta = np.abs(np.sum(desired.xi * xi, axis=1))
    return 2.0 * (1.0 - np.minimum(eta, 1.0)) + 0.5 * np.sum((p - desired.p) ** 2, axis=1)


def test_cell_kernel_matches_the_chain(puma):
    chain, _, _ = puma
    ops, oqs, axes, tp, tq = bnb._chain_arrays(chain)
    rng = np.random.default_rng(0)
    n = chain.dof
    for q in rng.uniform(-2.5, 2.5, size=(20, n)):
        origins, world_axes = np.empty((n, 3)), np.empty((n, 3))
        p, xi = np.empty(3), np.empty(4)
        bnb._fk(q, ops, oqs, axes, tp, tq, origins, world_axes, p, xi)
        p_ref, xi_ref = chain.forward_kinematics(q)
        np.testing.assert_allclose(p, p_ref, atol=1e-12)
        assert min(np.abs(xi - xi_ref).max(), np.abs(xi + xi_ref).max()) < 1e-12
        jac, levers, columns = np.empty((6, n)), np.empty(n), np.empty((n, 3))
        bnb._jacobian_parts(origins, world_axes, p, jac, levers, columns)
        np.testing.assert_allclose(jac, chain.jacobian(q), atol=1e-12)
        for k in range(n):  # ∂J/∂q_k against a central difference of the chain's Jacobian
            out = np.empty((6, n))
            bnb._dj(origins, world_axes, p, columns, k, out)
            step = np.zeros(n)
            step[k] = 1e-6
            numeric = (chain.jacobian(q + step) - chain.jacobian(q - step)) / 2e-6
            np.testing.assert_allclose(out, numeric, atol=1e-7)


def test_desired_quaternion_rate_is_half_w_times_xi(puma):
    """The time expansion uses ξ_d' = ½ [0, w_d] ⊗ ξ_d (w_d in the base frame)."""
    _, _, trajectory = puma
    t = np.linspace(0.1, 3.4, 15)
    h = 1e-6
    rate = (trajectory.evaluate(t + h).xi - trajectory.evaluate(t - h).xi) / (2 * h)
    desired = trajectory.evaluate(t)
    w = np.concatenate([np.zeros((len(t), 1)), desired.w], axis=1)
    np.testing.assert_allclose(rate, 0.5 * _product(w, desired.xi), atol=1e-6)


@pytest.mark.parametrize("moving", [False, pytest.param(True, marks=pytest.mark.slow)])
def test_classified_cells_hold_under_dense_sampling(puma, moving):
    chain, q0, _ = puma
    p0, xi0 = chain.forward_kinematics(q0)
    trajectory = _moving(chain, q0) if moving else Trajectory(p0, xi0, [])
    level = 2e-4
    result = bnb.preimage_bnb(chain, trajectory, q0, level, MARGIN, reach=0.6,
                              keep_leaves=True)
    assert result.proved, result.reason
    assert result.sigma_lower_bound >= MARGIN
    leaves = result.leaves
    rng = np.random.default_rng(1)
    excluded = np.flatnonzero(leaves["status"] == bnb.EXCLUDED)
    pick = rng.choice(excluded, size=min(400, len(excluded)), replace=False)
    q, t = _samples(leaves, pick, 25, rng)
    assert np.all(_error_level(chain, trajectory, q, t) > level)
    good = np.flatnonzero(leaves["status"] == bnb.GOOD)
    pick = rng.choice(good, size=min(400, len(good)), replace=False)
    q, _ = _samples(leaves, pick, 25, rng)
    sigma = np.linalg.svd(chain.jacobian(q), compute_uv=False)[:, -1]
    assert np.all(sigma >= MARGIN)
    assert np.all(q >= chain.lower_limits) and np.all(q <= chain.upper_limits)
    # The component holds the start and only decided cells.
    component = leaves["in_component"]
    assert np.all(leaves["status"][component] == bnb.GOOD)
    # The true error set near the start (rays from start_q) lies in non-excluded cells.
    directions = rng.normal(size=(40, chain.dof))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    for u in directions:
        ray = q0 + np.linspace(0.0, 0.3, 61)[:, None] * u
        inside = _error_level(chain, trajectory, ray, np.zeros(len(ray))) <= level
        stop = np.flatnonzero(~inside)
        last = ray[: stop[0] if stop.size else len(ray)][-1:]  # the farthest point joined
        for q_in in last:
            delta = q_in - q0  # q_r(t_0) = start_q
            point = (delta - leaves["lower"]) / (leaves["upper"] - leaves["lower"]) * bnb._SIDE
            holds = np.all((leaves["lo"][:, :-1] <= point) & (leaves["hi"][:, :-1] >= point),
                           axis=1) & (leaves["lo"][:, -1] == 0)
            assert np.any(holds & component)


def test_a_margin_above_the_start_is_not_proved(puma):
    """Planted fault: the margin above σ_min at start_q itself, a point of the set."""
    chain, q0, _ = puma
    p0, xi0 = chain.forward_kinematics(q0)
    start_sigma = float(np.linalg.svd(chain.jacobian(q0), compute_uv=False)[-1])
    result = bnb.preimage_bnb(chain, Trajectory(p0, xi0, []), q0, 2e-4, start_sigma + 0.005,
                              reach=0.6, max_depth=40, capacity=400_000)
    assert not result.proved
    assert result.bad_cells > 0
    assert result.worst_cell["sigma_min_at_centre"] < start_sigma + 0.05


def test_a_margin_just_above_the_sets_sampled_minimum_is_not_proved(puma):
    """Planted fault inside the set (not at the start): sample the set, put the margin just
    above the smallest σ_min found there, and the proof must not pass."""
    chain, q0, _ = puma
    p0, xi0 = chain.forward_kinematics(q0)
    trajectory = Trajectory(p0, xi0, [])
    level = 2e-3
    rng = np.random.default_rng(3)
    worst = math.inf
    for u in rng.normal(size=(400, chain.dof)):
        u /= np.linalg.norm(u)
        ray = q0 + np.linspace(0.0, 0.8, 161)[:, None] * u
        inside = _error_level(chain, trajectory, ray, np.zeros(len(ray))) <= level
        stop = np.flatnonzero(~inside)
        ray = ray[: stop[0] if stop.size else len(ray)]
        if len(ray):
            worst = min(worst, float(np.min(
                np.linalg.svd(chain.jacobian(ray), compute_uv=False)[:, -1])))
    result = bnb.preimage_bnb(chain, trajectory, q0, level, worst + 1e-3, reach=0.8,
                              max_depth=45, capacity=2_000_000)
    assert not result.proved
    assert result.bad_cells > 0, result.reason  # stopped at a bad cell, not out of room


def test_bad_input_names_the_field(puma):
    chain, q0, trajectory = puma
    with pytest.raises(ValueError, match="level"):
        bnb.preimage_bnb(chain, trajectory, q0, -1.0, MARGIN)
    with pytest.raises(ValueError, match="margin"):
        bnb.preimage_bnb(chain, trajectory, q0, 1e-3, 0.0)
    refused = bnb.preimage_bnb(chain, trajectory, q0, 1e-3, MARGIN, task="position")
    assert not refused.proved and refused.status == "inconclusive" and "pose" in refused.reason
    # A whole-number float is taken; a fraction, a bool or a non-positive size is refused.
    with pytest.raises(ValueError, match="capacity: expected an integer above 2, found 2.5"):
        bnb.preimage_bnb(chain, trajectory, q0, 1e-3, MARGIN, capacity=2.5)
    with pytest.raises(ValueError, match="reach"):
        bnb.preimage_bnb(chain, trajectory, q0, 1e-3, MARGIN, reach=0.0)
    with pytest.raises(ValueError, match="max_depth"):
        bnb.preimage_bnb(chain, trajectory, q0, 1e-3, MARGIN, max_depth=True)
