"""The sublevel-set tube (qverify.proofs.sublevel_tube) against sampling and closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest
from qverify.proofs.full_rank import jacobian_lipschitz
from qverify.proofs.roa import Envelope
from qverify.proofs.sublevel_tube import _rmrc_error_bound, sublevel_tube, task_error_bound

from qverify.arms import load_arm
from qverify.gains import build_gains
from qverify.quaternion import quaternion_conjugate, quaternion_product


def _angle_between(xi_a, xi_b) -> float:
    turn = quaternion_product(xi_a, quaternion_conjugate(xi_b))
    return 2.0 * math.atan2(np.linalg.norm(turn[1:]), abs(turn[0]))


@pytest.mark.parametrize("c", [1e-4, 0.03, 0.7, 3.0])
def test_rmrc_error_bound_covers_the_constraint_set(c):
    """max sqrt(P² + Θ²) over 2w + P²/2 <= c, by dense sampling of the boundary."""
    w = np.linspace(0.0, min(c / 2.0, 2.0), 200001)
    p_squared = 2.0 * np.maximum(c - 2.0 * w, 0.0)
    theta = np.minimum(2.0 * np.arccos(np.clip(1.0 - w, -1.0, 1.0)), np.pi)
    sampled = float(np.max(np.sqrt(p_squared + theta**2)))
    bound = _rmrc_error_bound(c, "pose")
    assert sampled <= bound <= sampled * (1 + 2e-3) + 1e-12


def test_task_error_bound_rmrc_from_the_lyapunov_function():
    """Every state of the certified sublevel set {V <= V_0} has |(p~, θ)| <= E."""
    gains = build_gains("rmrc", "pose", {"Kp": 8, "Ko": 8, "Kv": 40}, 6)
    envelope = Envelope(0.05, math.radians(20), 0.2)
    alpha = 150.0
    bound = task_error_bound("rmrc", "pose", gains, {"roa_alpha": alpha}, envelope)
    level = alpha * (2 - 2 * math.cos(envelope.orientation_rad / 2)
                     + 0.5 * envelope.position_m**2) + 0.5 * envelope.velocity**2
    rng = np.random.default_rng(3)
    theta = rng.uniform(0, np.pi, 200000)
    p = rng.uniform(0, 1.0, 200000)
    v = alpha * (2 - 2 * np.cos(theta / 2) + 0.5 * p**2)
    inside = v <= level
    assert inside.sum() > 1000
    assert float(np.max(np.hypot(p[inside], theta[inside]))) <= bound


def test_local_inverse_inequality_on_the_puma():
    """D(q, q_d) >= (σ − L r) |q − q_d| on the ball |q − q_d| <= r (sampled on the PUMA)."""
    chain = load_arm("puma560")
    q_d = chain.named_pose("qn")
    sigma = float(np.linalg.svd(chain.jacobian(q_d), compute_uv=False)[-1])
    lipschitz = jacobian_lipschitz(chain)
    radius = 0.5 * sigma / lipschitz
    p_d, xi_d = chain.forward_kinematics(q_d)
    rng = np.random.default_rng(11)
    for _ in range(300):
        direction = rng.normal(size=6)
        q = q_d + radius * rng.uniform(0, 1) * direction / np.linalg.norm(direction)
        p, xi = chain.forward_kinematics(q)
        distance = math.hypot(np.linalg.norm(p - p_d), _angle_between(xi, xi_d))
        assert distance >= (sigma - lipschitz * radius) * np.linalg.norm(q - q_d) - 1e-12


def test_trap_closes_exactly_below_the_closing_error():
    sigma, lipschitz = 0.3, 2.0
    closing = sigma**2 / (4 * lipschitz)
    tube = sublevel_tube(0.99 * closing, sigma, lipschitz, 1.0, True)
    assert tube.proved
    r = tube.radius
    # The trap's inequality holds strictly at the radius it reports.
    assert 0.99 * closing / (sigma - lipschitz * r) < r
    assert tube.sigma_tube == pytest.approx(sigma - lipschitz * r)
    assert not sublevel_tube(1.01 * closing, sigma, lipschitz, 1.0, True).proved
    assert "1.01x too large" in sublevel_tube(1.01 * closing, sigma, lipschitz, 1.0, True).reason
    assert not sublevel_tube(0.5 * closing, sigma, lipschitz, 1.0, False).proved
