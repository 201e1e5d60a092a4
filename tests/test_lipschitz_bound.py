"""The proved Lipschitz constant of J (``full_rank.jacobian_lipschitz``) against dense sampling
over the whole circle of every revolute joint (the set ``model_error`` and the tube rely on),
on every bundled arm and task.

References, independent of the bound's derivation: difference quotients
``||J(q) - J(q')||_2 / |q - q'|`` of the kinematics module's Jacobian at random pairs (near
and far), and the operator norm ``sup_{|v|=1} ||dJ(q)[v]||_2`` of the derivative, from the
closed-form ``J_dot`` (held to central finite differences of ``J``) maximised over ``v`` by
a higher-order power iteration.
"""

from __future__ import annotations

import numpy as np
import pytest
from qverify.proofs.full_rank import jacobian_lipschitz

from qverify.arms import BUNDLED_ARMS, load_arm
from qverify.kinematics import task_rows

TASKS = ["pose", "position", "orientation"]


def _circle(chain, rng, count):
    """Configurations with every revolute joint anywhere on its circle (prismatic joints
    within their limits: nothing else bounds J_p)."""
    lower = np.where(chain.revolute_mask, -np.pi, chain.lower_limits)
    upper = np.where(chain.revolute_mask, np.pi, chain.upper_limits)
    return rng.uniform(lower, upper, size=(count, chain.dof))


def _derivative_tensor(chain, q, rows):
    """``T[b, k] = ∂J/∂q_k`` at each configuration, (B, n, rows, n): ``J_dot(q, e_k)``."""
    n = chain.dof
    batch = q.shape[0]
    q_rep = np.repeat(q, n, axis=0)
    rates = np.tile(np.eye(n), (batch, 1))
    return chain.jacobian_derivative(q_rep, rates)[:, rows, :].reshape(batch, n, -1, n)


def _operator_norms(tensor, iterations=40, seed=0):
    """``max_{|v|=1} ||Σ_k v_k T_k||_2`` per configuration (a lower estimate: the best of
    three power-iteration starts)."""
    rng = np.random.default_rng(seed)
    batch, n = tensor.shape[:2]
    best = np.zeros(batch)
    for _ in range(3):
        v = rng.normal(size=(batch, n))
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        for _ in range(iterations):
            matrix = np.einsum("bk,bkrj->brj", v, tensor)
            u, _, vt = np.linalg.svd(matrix)
            step = np.einsum("bkrj,br,bj->bk", tensor, u[:, :, 0], vt[:, 0, :])
            size = np.linalg.norm(step, axis=1, keepdims=True)
            v = np.where(size > 0, step / np.where(size > 0, size, 1.0), v)
        matrix = np.einsum("bk,bkrj->brj", v, tensor)
        best = np.maximum(best, np.linalg.norm(matrix, 2, axis=(1, 2)))
    return best


@pytest.mark.parametrize("name", BUNDLED_ARMS)
@pytest.mark.parametrize("task", TASKS)
def test_lipschitz_bound_dominates_difference_quotients_on_the_whole_circle(name, task):
    chain = load_arm(name)
    rows = task_rows(task)
    bound = jacobian_lipschitz(chain, rows)
    rng = np.random.default_rng(11)
    q = _circle(chain, rng, 4000)
    step = rng.normal(size=q.shape) * 10 ** rng.uniform(-5, 0.5, (q.shape[0], 1))
    q2 = q + step  # may leave [-π, π] and the joint limits: the bound holds everywhere
    jac, jac2 = chain.jacobian(q)[:, rows], chain.jacobian(q2)[:, rows]
    quotient = np.linalg.norm(jac - jac2, 2, axis=(1, 2)) / np.linalg.norm(step, axis=1)
    assert np.max(quotient) <= bound


@pytest.mark.parametrize("name", BUNDLED_ARMS)
@pytest.mark.parametrize("task", TASKS)
def test_lipschitz_bound_dominates_the_derivative_operator_norm(name, task):
    chain = load_arm(name)
    rows = task_rows(task)
    bound = jacobian_lipschitz(chain, rows)
    rng = np.random.default_rng(12)
    q = _circle(chain, rng, 1500)
    tensor = _derivative_tensor(chain, q, rows)
    # The closed-form derivative is the derivative: central differences of J agree.
    h = 1e-6
    for k in range(chain.dof):
        shift = np.zeros(chain.dof)
        shift[k] = h
        difference = (chain.jacobian(q[:50] + shift) - chain.jacobian(q[:50] - shift))[:, rows]
        np.testing.assert_allclose(tensor[:50, k], difference / (2 * h), atol=1e-8)
    norms = _operator_norms(tensor)
    top = np.argsort(norms)[-20:]
    # Local refinement: small random moves around the largest configurations.
    for _ in range(30):
        trial = q[top] + rng.normal(size=(top.size, chain.dof)) * 0.05
        trial_norms = _operator_norms(_derivative_tensor(chain, trial, rows), 25)
        better = trial_norms > norms[top]
        q[top[better]], norms[top[better]] = trial[better], trial_norms[better]
    sampled = float(np.max(norms))
    assert sampled <= bound
    # Not vacuous: the geometric bound is about 2.2x the sampled supremum (docs).
    assert sampled >= bound / 3.0
