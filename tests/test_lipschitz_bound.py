"""The proved Lipschitz constant of J (``full_rank.jacobian_lipschitz``) against dense sampling
over the whole circle of every revolute joint (the set ``model_error`` and the tube rely on),
on every bundled arm and task.

References, independent of the bound's derivation: difference quotients
``||J(q) - J(q')||_2 / |q - q'|`` of the kinematics module's Jacobian at random pairs (near
and far), and the operator norm ``sup_{|v|=1} ||dJ(q)[v]||_2`` of the derivative, from the
closed-form ``J_dot`` (held to central finite differences of ``J``) maximised over ``v`` by
a higher-order power iteration. The multi-affine tensor of ``proofs/lipschitz.py`` is held to
the kinematics module's ``J_dot`` on the circles and to exact affinity in each ``(cos, sin)``
pair off them (what the vertex argument needs), its evaluation on the vertex grid (Lagrange
weights at the cube roots of unity) to the direct evaluation at the same vertices, the
polygon to containing the circle (with a planted polygon that does not), and a planted
missing term is caught.
"""

from __future__ import annotations

import numpy as np
import pytest
from qverify.proofs import lipschitz
from qverify.proofs.full_rank import jacobian_lipschitz, lever_lipschitz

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
    # Tight: within 1.3x of the sampled supremum on every bundled arm and rows.
    assert bound <= 1.3 * sampled
    if task == "pose" and not name.endswith("_urdf"):
        # The sphere-cover variant (off in the gate: it costs ~1 s per arm for 2-4%) is a
        # bound too, and no looser.
        cover = lipschitz.vertex_lipschitz_bound(chain, rows, sphere_cover=True)
        assert sampled <= cover <= lipschitz.vertex_lipschitz_bound(chain, rows) * (1 + 1e-12)


def _circle_values(chain, q):
    return [np.stack([np.cos(q[:, i]), np.sin(q[:, i])], 1) if chain.revolute_mask[i]
            else q[:, i] for i in range(chain.dof)]


@pytest.mark.parametrize("name", BUNDLED_ARMS)
def test_multiaffine_tensor_is_the_derivative_on_the_circles_and_affine_off_them(name):
    chain = load_arm(name)
    n = chain.dof
    rng = np.random.default_rng(13)
    q = _circle(chain, rng, 64)
    tensor = lipschitz.derivative_tensor_multiaffine(chain, _circle_values(chain, q))
    np.testing.assert_allclose(tensor, _derivative_tensor(chain, q, slice(0, 6)), atol=1e-12)
    # Off the circles: affine in each w_k (the others held anywhere in the plane).
    values = [rng.normal(size=(64, 2)) * 1.5 for _ in range(n)]
    for k in range(n):
        w0, w1, t = rng.normal(size=(64, 2)), rng.normal(size=(64, 2)), rng.normal(size=(64, 1))
        at = [list(values) for _ in range(3)]
        at[0][k], at[1][k], at[2][k] = w0, w1, (1 - t) * w0 + t * w1
        t0, t1, tt = (lipschitz.derivative_tensor_multiaffine(chain, v) for v in at)
        np.testing.assert_allclose(tt, (1 - t[:, :, None, None]) * t0 + t[:, :, None, None] * t1,
                                   atol=1e-9)


@pytest.mark.parametrize("name", ["puma560", "ur5e", "panda"])
def test_vertex_bound_improves_on_the_lever_bound(name):
    chain = load_arm(name)
    for task in TASKS:
        rows = task_rows(task)
        assert jacobian_lipschitz(chain, rows) <= lever_lipschitz(chain, rows)
    # Where the vertex bound is designed to help, it does (docs: PUMA pose 2.94 vs 4.70).
    assert lipschitz.vertex_lipschitz_bound(chain) < 0.85 * lever_lipschitz(chain)


def test_a_missing_term_is_caught(monkeypatch):
    """Drop the suffix term ``A_j (a_j x d_k l_j)`` (a joint at or after column j moving the
    tool point): the bound then falls below sampled derivative norms."""
    chain = load_arm("puma560")
    exact = lipschitz.derivative_tensor_multiaffine

    def planted(chain, values):
        tensor = exact(chain, values).copy()
        n = chain.dof
        upper = np.triu(np.ones((n, n), dtype=bool))  # [j, k] with k >= j
        tensor[:, :, :3, :] *= ~upper.T[None, :, None, :]
        return tensor

    lipschitz.clear_lipschitz_cache()
    monkeypatch.setattr(lipschitz, "derivative_tensor_multiaffine", planted)
    try:
        wrong = lipschitz.vertex_lipschitz_bound(chain, slice(0, 3))
    finally:
        lipschitz.clear_lipschitz_cache()
    rng = np.random.default_rng(14)
    q = _circle(chain, rng, 1500)
    sampled = float(np.max(_operator_norms(_derivative_tensor(chain, q, slice(0, 3)), 20)))
    assert sampled > wrong


@pytest.mark.parametrize("level", [1, 2])
def test_sphere_cover_bounds_the_injective_norm_of_random_tensors(level):
    """The cover bounds of item 4 are >= the power-iteration norm (a lower estimate) and >=
    ``||M(y)||_2`` at random unit directions, for three rows and for the pose rows."""
    rng = np.random.default_rng(15 + level)
    tensor = rng.normal(size=(6, 6, 6, 6))  # (B, n, rows, n)
    pose = lipschitz._cover_bound_pose(tensor, level)
    rows3 = lipschitz._cover_bound_rows3(tensor[:, :, 3:], level)
    for bound, part in ((pose, tensor), (rows3, tensor[:, :, 3:])):
        assert np.all(_operator_norms(part, 80) <= bound)
        y = rng.normal(size=(4000, part.shape[2]))
        y /= np.linalg.norm(y, axis=1, keepdims=True)
        sampled = np.linalg.norm(np.einsum("ur,bkrj->bukj", y, part), 2, axis=(2, 3)).max(1)
        assert np.all(sampled <= bound)


@pytest.mark.parametrize("name", ["puma560", "ur5e", "panda", "spherical_wrist"])
@pytest.mark.parametrize("task", TASKS)
def test_vertex_grid_interpolation_equals_the_direct_multiaffine_tensor(name, task):
    """The grid values (node tensors at the cube roots of unity, combined with Lagrange
    weights) equal ``derivative_tensor_multiaffine`` evaluated directly at the same vertices,
    off the circles, both through the chunked grid and through single tuples."""
    chain = load_arm(name)
    rows = task_rows(task)
    variables = lipschitz._variables(chain, rows)
    if not variables:
        pytest.skip("no variable joint")
    grid = lipschitz._node_grid(chain, rows, variables)
    rng = np.random.default_rng(21)
    sides = [int(s) for s in rng.integers(3, 7, len(variables))]
    points, weights = [], []
    for count in sides:
        angles = 2 * np.pi * np.arange(count) / count + rng.uniform(0, 1)
        vertices = np.stack([np.cos(angles), np.sin(angles)], 1) * rng.uniform(1.0, 1.5)
        points.append(vertices)
        weights.append(lipschitz.lagrange_weights(vertices))
    every = np.concatenate(list(lipschitz._grid_chunks(grid, weights)))
    assert every.shape[0] == np.prod(sides)
    flat = rng.integers(0, every.shape[0], 40)
    digits = np.unravel_index(flat, sides)
    values = [np.tile([1.0, 0.0], (flat.size, 1)) for _ in range(chain.dof)]
    for column, i in enumerate(variables):
        values[i] = points[column][digits[column]]
    direct = lipschitz.derivative_tensor_multiaffine(chain, values)[:, :, rows, :]
    scale = np.max(np.abs(direct))
    np.testing.assert_allclose(every[flat], direct, atol=1e-12 * scale)
    np.testing.assert_allclose(lipschitz._tuple_tensors(grid, weights, flat), direct,
                               atol=1e-12 * scale)


def test_lagrange_weights_reproduce_affine_functions():
    rng = np.random.default_rng(22)
    points = rng.normal(size=(200, 2)) * 2
    weights = lipschitz.lagrange_weights(points)
    angles = 2 * np.pi * np.arange(3) / 3
    nodes = np.stack([np.cos(angles), np.sin(angles)], 1)
    for _ in range(5):
        offset, slope = rng.normal(), rng.normal(size=2)
        np.testing.assert_allclose(weights @ (offset + nodes @ slope), offset + points @ slope,
                                   atol=1e-12)


@pytest.mark.parametrize("count", [4, 5, 9, 16])
def test_polygon_contains_the_circle_and_a_planted_inscribed_one_does_not(count):
    """Every point of the unit circle is a convex combination of the polygon's vertices at
    radius ``1/cos(π/N)`` (inside the triangle of the origin and the two nearest vertices,
    the origin being their centroid); with the vertices on the circle the points between
    them are not."""
    theta = np.linspace(0, 2 * np.pi, 4001)
    circle = np.stack([np.cos(theta), np.sin(theta)], 1)
    for radius, contains in ((1 / np.cos(np.pi / count), True), (1.0, False)):
        angles = 2 * np.pi * np.arange(count + 1) / count
        vertices = np.stack([np.cos(angles), np.sin(angles)], 1) * radius
        sector = np.minimum((theta // (2 * np.pi / count)).astype(int), count - 1)
        corner = np.stack([vertices[sector], vertices[sector + 1]], 2)  # (P, 2, 2)
        weights = np.linalg.solve(corner, circle[:, :, None])[:, :, 0]  # a P_i + b P_{i+1}
        inside = np.all(weights >= -1e-12, axis=1) & (weights.sum(axis=1) <= 1 + 1e-12)
        assert np.all(inside) if contains else not np.all(inside)


def test_polygon_sizes_fit_the_budget_and_follow_the_weights():
    chain = load_arm("panda")
    variables = lipschitz._variables(chain, slice(0, 6))
    assert lipschitz._sides(chain, variables, budget=500) == [4] * 5  # the floor, 4^5 > 500
    for budget in (2000, 6000, lipschitz.MAX_TUPLES):
        uniform = lipschitz._sides(chain, variables, budget=budget)
        weighted = lipschitz._sides(chain, variables, [16.0, 9.0, 4.0, 1.0, 1.0], budget)
        for sides in (uniform, weighted):
            assert np.prod(sides) <= budget and min(sides) >= 4
            assert np.prod(sides) * (1 + 1 / max(sides)) > budget * 0.5  # the budget is used
        assert max(uniform) - min(uniform) <= 1
        assert weighted == sorted(weighted, reverse=True) and weighted[0] > weighted[-1]


def test_quartic_bound_bounds_the_injective_norm_of_random_tensors():
    """The quartic bound of item 4 is >= the power-iteration norm (a lower estimate) and
    >= ``||M(y)||_2`` at random unit row directions, for three and six rows; its eigenvalue
    bound ``||S^4||_F^(1/4)`` is >= LAPACK's largest eigenvalue."""
    rng = np.random.default_rng(23)
    for rows in (3, 6):
        tensor = rng.normal(size=(40, 7, rows, 7)) * rng.uniform(0.1, 3.0, (40, 1, 1, 1))
        k, r, j = (rng.normal(size=(8, size)) for size in (7, rows, 7))
        tensor[:8] = np.einsum("bk,br,bj->bkrj", k, r, j) + 1e-3 * tensor[:8]
        # nearly rank one: ||T|| is |k||r||j| and the bound is near it
        bound = lipschitz.quartic_bound(tensor)
        norms = _operator_norms(tensor, 80)
        assert np.all(norms <= bound)
        assert np.all(bound[:8] <= 1.05 * norms[:8])
        y = rng.normal(size=(3000, rows))
        y /= np.linalg.norm(y, axis=1, keepdims=True)
        sampled = np.linalg.norm(np.einsum("ur,bkrj->bukj", y, tensor), 2, axis=(2, 3)).max(1)
        assert np.all(sampled <= bound)
    matrices = rng.normal(size=(200, 21, 21))
    gram = matrices @ matrices.transpose(0, 2, 1)
    top = np.linalg.eigvalsh(gram)[:, -1]
    bound = lipschitz._top_eigenvalue_bound(gram)
    assert np.all(top <= bound) and np.all(bound <= 21 ** 0.125 * top * (1 + 1e-12))


def test_eigenvalue_bound_stages_bound_lapack_and_stop_only_below_the_floor():
    """The staged eigenvalue bound (``||G||_F``, ``||S²||_F^(1/2)``, ``||S⁴||_F^(1/4)``) plus
    its margin ``1e-9 tr G`` is >= LAPACK's largest eigenvalue of random PSD matrices (the
    sizes of the unfoldings and the quartic forms) whatever the floor, and a matrix left at
    a cheaper stage has its bound at or below the floor. Planted: rank-one matrices, where
    ``||G||_F = λ_max`` exactly, so the first stage without the margin falls below LAPACK's
    value in floating point (it is found here) while with the margin it never does."""
    rng = np.random.default_rng(31)
    for size, rank in ((3, 3), (6, 4), (7, 7), (21, 21), (21, 5)):
        factors = rng.normal(size=(300, size, rank)) * rng.uniform(0.01, 10.0, (300, 1, 1))
        gram = factors @ factors.transpose(0, 2, 1)
        top = np.linalg.eigvalsh(gram)[:, -1]
        margin = 1e-9 * np.trace(gram, axis1=1, axis2=2)
        full = lipschitz._top_eigenvalue_bound(gram, margin)
        assert np.all(top <= full + margin)
        assert np.all(full <= lipschitz._top_eigenvalue_bound(gram) * (1 + 1e-12))
        for floor in np.quantile(top, [0.1, 0.5, 0.9]) * np.array([1.0, 1.02, 1.1]):
            staged = lipschitz._top_eigenvalue_bound(gram, margin, floor)
            assert np.all(top <= staged + margin)
            cheaper = staged > full
            assert np.all(staged[cheaper] + margin[cheaper] <= floor)
            assert np.array_equal(staged[~cheaper], full[~cheaper])
    vectors = rng.normal(size=(2000, 21)) * rng.uniform(0.1, 10.0, (2000, 1))
    gram = vectors[:, :, None] * vectors[:, None, :]
    top = np.linalg.eigvalsh(gram)[:, -1]
    margin = 1e-9 * np.trace(gram, axis1=1, axis2=2)
    first = lipschitz._top_eigenvalue_bound(gram, margin, np.inf)  # Frobenius stage only
    assert np.any(first < top), "no planted case: the margin would not be tested"
    assert np.all(top <= first + margin)


def test_unfolding_and_quartic_bounds_left_at_a_cheap_stage_are_below_the_floor():
    """The unfolding bound (the ``k`` unfolding first) is >= the least of the three
    unfoldings' squared spectral norms (LAPACK's SVD of the explicit matrices) and within
    ``7^(1/8)`` of it; with a floor, every bound is still >= those norms (the quartic one >=
    the power-iteration norm), and a tuple left at a cheaper stage is at or below the floor
    (the property the streamed maximum relies on), while some tuples are."""
    rng = np.random.default_rng(37)
    for rows in (3, 6):
        tensor = rng.normal(size=(200, 7, rows, 7)) * rng.uniform(0.1, 3.0, (200, 1, 1, 1))
        batch = tensor.shape[0]
        exact = np.min([np.linalg.norm(m, 2, axis=(1, 2)) ** 2 for m in (
            tensor.transpose(0, 2, 1, 3).reshape(batch, rows, -1),
            tensor.reshape(batch, 7, -1),
            tensor.transpose(0, 3, 1, 2).reshape(batch, 7, -1))], axis=0)
        bound = lipschitz._unfolding_bound_squared(tensor)
        assert np.all(exact <= bound) and np.all(bound <= exact * 7 ** 0.125 * (1 + 1e-9))
        quartic = lipschitz.quartic_bound(tensor)
        norms = _operator_norms(tensor, 40)
        for quantile in (0.3, 0.7, 0.9):
            floor = float(np.quantile(bound, quantile))
            staged = lipschitz._unfolding_bound_squared(tensor, floor)
            assert np.all(exact <= staged)
            assert np.all(staged[staged > bound] <= floor)
            assert np.any(staged > bound) or quantile < 0.5  # most above: all get every stage
            floor = float(np.quantile(quartic, quantile))
            staged = lipschitz.quartic_bound(tensor, floor)
            assert np.all(norms <= staged)
            assert np.all(staged[staged > quartic] <= floor)
            assert np.any(staged > quartic) or quantile < 0.5
