"""The outward-rounded interval confirmation of the Jacobian bounds, against mpmath.

References: mpmath at 60 significant digits (as good as exact here) for the interval
operations, the trigonometric enclosures and the vertex Gram matrices of real final boxes
(recomputed by a plain loop over the multi-affine formula, not the vectorised code), and the
kinematics module's Jacobian on the circle.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from qverify.proofs import jacobian_bounds as jb

from qverify.arms import BUNDLED_ARMS, load_arm

mpmath = pytest.importorskip("mpmath")
mp = mpmath.mp


@pytest.fixture(scope="module", autouse=True)
def _private_partition_cache(tmp_path_factory):
    """Stored partitions go to a directory of this module's own (never the user's cache)."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("QVERIFY_CACHE_DIR", str(tmp_path_factory.mktemp("partitions")))
        yield


@pytest.fixture(scope="module", autouse=True)
def _precision():
    old = mp.dps
    mp.dps = 60
    yield
    mp.dps = old


def _exact(x: float):
    return mpmath.mpf(float(x))


def _contains(interval: jb._Interval, value, index=()) -> bool:
    return _exact(interval.lo[index]) <= value <= _exact(interval.hi[index])


def test_interval_operations_enclose_the_exact_results():
    rng = np.random.default_rng(3)
    scale = 10.0 ** rng.uniform(-165, 150, (4, 500))
    ends = np.sort(rng.normal(size=(4, 2, 500)), axis=1) * scale[:, None, :]
    ends[0, :, :5] = 0.0  # exact zeros stay exact
    a = jb._Interval(ends[0, 0], ends[0, 1])
    b = jb._Interval(ends[1, 0], ends[1, 1])
    low = np.abs(ends[2, 0]) + 1e-150
    positive = jb._Interval(low, low + np.abs(ends[2, 1]))
    results = {
        "add": a + b,
        "sub": a - b,
        "mul": a * b,
        "square": a.square(),
        "div": a.divide_positive(positive),
        "sqrt": positive.sqrt(),
    }
    for k in range(500):
        for x in (_exact(a.lo[k]), _exact(a.hi[k])):
            for y in (_exact(b.lo[k]), _exact(b.hi[k])):
                assert _contains(results["add"], x + y, k)
                assert _contains(results["sub"], x - y, k)
                assert _contains(results["mul"], x * y, k)
            assert _contains(results["square"], x * x, k)
            for z in (_exact(positive.lo[k]), _exact(positive.hi[k])):
                assert _contains(results["div"], x / z, k)
        for z in (_exact(positive.lo[k]), _exact(positive.hi[k])):
            assert _contains(results["sqrt"], mpmath.sqrt(z), k)
    exact_zero = a.times_exact_zero_aware(b)
    assert np.all(exact_zero.lo[:5] == 0) and np.all(exact_zero.hi[:5] == 0)
    assert np.array_equal(exact_zero.lo[5:], results["mul"].lo[5:])
    # Outward by about one ulp, not more: the enclosures are tight.
    near_lo, near_hi = a.lo + b.lo, a.hi + b.hi
    assert np.all(results["add"].lo >= near_lo - 4 * np.spacing(np.abs(near_lo)))
    assert np.all(results["add"].hi <= near_hi + 4 * np.spacing(np.abs(near_hi)))


def test_trigonometric_enclosures_contain_mpmath_and_are_tight():
    x = np.concatenate([np.linspace(-np.pi, np.pi, 4097), [np.pi / 2, -np.pi / 2, 0.0]])
    wide = jb._Interval(x, x + 1e-9)
    for box in (jb._Interval(x), wide):
        cos, sin = jb._interval_trig(box)
        for k in range(0, x.size, 7):
            for end in (_exact(box.lo[k]), _exact(box.hi[k])):
                assert _contains(cos, mpmath.cos(end), k)
                assert _contains(sin, mpmath.sin(end), k)
    cos, _ = jb._interval_trig(jb._Interval(x))
    assert np.max(cos.hi - cos.lo) < 1e-14


def _mp_unit(v):
    v = [_exact(c) for c in v]
    n = mpmath.sqrt(sum(c * c for c in v))
    return mpmath.matrix([c / n for c in v])


def _mp_rotation(q):
    w, x, y, z = (_exact(c) for c in q)
    n = w * w + x * x + y * y + z * z
    return mpmath.matrix(
        [
            [w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z],
        ]
    ) / n


def _mp_gram(problem, ws):
    """``J Jᵀ`` of the multi-affine extension at one tuple ``ws`` (per joint ``(c, s)`` or a
    prismatic ``q``), by a plain loop: ``A_i = M_0 R_1 M_1 ⋯ R_i``, ``ℓ_i`` the tool point in
    joint ``i``'s frame, columns ``A_i (a_i × ℓ_i)`` / ``A_i a_i``."""
    m = problem.size
    axes = [_mp_unit(a) for a in problem.axes]
    rotations = [_mp_rotation(q) for q in problem.quaternions]
    eye = mpmath.eye(3)

    def motion(i):
        a = axes[i]
        c, s = ws[i]
        skew = mpmath.matrix([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
        return a * a.T + c * (eye - a * a.T) + s * skew

    ell = [None] * m
    point = mpmath.matrix([_exact(v) for v in problem.tool])
    for i in range(m - 1, -1, -1):
        if problem.revolute[i]:
            ell[i] = point
            point = motion(i) * point
        else:
            point = point + ws[i] * axes[i]
            ell[i] = point
        point = mpmath.matrix([_exact(v) for v in problem.positions[i]]) + rotations[i] * point
    prefix = eye
    gram = mpmath.zeros(3, 3)
    for i in range(m):
        a = axes[i]
        column = None
        if problem.columns == "p" and problem.revolute[i]:
            local = motion(i) * ell[i]
            cross = mpmath.matrix(
                [a[1] * local[2] - a[2] * local[1], a[2] * local[0] - a[0] * local[2],
                 a[0] * local[1] - a[1] * local[0]]
            )
            column = prefix * cross
        elif problem.columns == "p" or problem.revolute[i]:
            column = prefix * a
        if column is not None:
            gram += column * column.T
        if i + 1 < m:
            if problem.revolute[i]:
                prefix = prefix * motion(i)
            prefix = prefix * rotations[i + 1]
    return gram


def _exact_triangle(a: float, b: float):
    a, b = _exact(a), _exact(b)
    if a == _exact(-np.pi):
        a = -mpmath.pi
    if b == _exact(np.pi):
        b = mpmath.pi
    middle, half = (a + b) / 2, (b - a) / 2
    return [(mpmath.cos(a), mpmath.sin(a)), (mpmath.cos(b), mpmath.sin(b)),
            (mpmath.cos(middle) / mpmath.cos(half), mpmath.sin(middle) / mpmath.cos(half))]


@pytest.mark.parametrize("name", ["puma560", "ur5e"])
def test_interval_gram_of_final_boxes_contains_the_mpmath_gram(name):
    chain = load_arm(name)
    problem = jb._position_problem(chain)
    search = jb._branch_and_bound(problem, 0.05, 2_000_000, math.inf)
    lower, upper = search.leaves_lower, search.leaves_upper
    rng = np.random.default_rng(0)
    rows = rng.choice(lower.shape[0], size=3, replace=False)
    interval_chain = jb._interval_chain(problem, problem.quaternions)
    gram = jb._interval_gram(
        problem, interval_chain, jb._interval_options(problem, lower[rows], upper[rows])
    )
    shape = jb._tensor_shape(problem)
    pairs = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
    checked = 0
    for b, row in enumerate(rows):
        options, column = [], 0
        for i in range(problem.size):
            if problem.variable[i]:
                options.append(_exact_triangle(lower[row, column], upper[row, column]))
                column += 1
            else:
                options.append([(mpmath.mpf(1), mpmath.mpf(0))])
        for flat in rng.choice(int(np.prod(shape)), size=4, replace=False):
            digits = np.unravel_index(flat, shape)
            exact = _mp_gram(problem, [options[i][d] for i, d in enumerate(digits)])
            for index, (r, t) in enumerate(pairs):
                assert _contains(gram[index], exact[r, t], (b, flat))
                assert gram[index].hi[b, flat] - gram[index].lo[b, flat] < 1e-12
            checked += 1
    assert checked == 12


def test_circle_points_agree_with_the_kinematics_jacobian():
    """A box of width 0 is one configuration: its enclosure holds the float Gram of the
    kinematics module's Jacobian, to the latter's round-off."""
    chain = load_arm("ur5e")
    problem = jb._position_problem(chain)
    rng = np.random.default_rng(5)
    q = rng.uniform(-np.pi, np.pi, (20, chain.dof))
    q[:, ~np.isin(np.arange(chain.dof), problem.variables)] = 0.0
    q[:, problem.size :] = rng.uniform(-np.pi, np.pi, (20, chain.dof - problem.size))
    boxes = q[:, problem.variables]
    gram = jb._interval_gram(
        problem,
        jb._interval_chain(problem, problem.quaternions),
        jb._interval_options(problem, boxes, boxes),
    )
    jacobian = chain.jacobian(q)[:, 0:3, :]
    reference = jacobian @ np.swapaxes(jacobian, 1, 2)
    # A box of width 0 has all three triangle vertices at w(q): every tuple is q itself.
    # J_p is J_p of the reduced chain up to a rotation (q_1 fixed): compare the trace.
    lo = np.stack([gram[k].lo[:, 0] for k in range(3)], 1).sum(1)
    hi = np.stack([gram[k].hi[:, 0] for k in range(3)], 1).sum(1)
    trace = np.trace(reference, axis1=1, axis2=2)
    assert np.all(lo - 1e-12 <= trace) and np.all(trace <= hi + 1e-12)
    assert np.all(hi - lo < 1e-12)


def test_confirmation_rejects_a_bound_below_the_supremum_and_raises_it():
    chain = load_arm("puma560")
    problem = jb._position_problem(chain)
    search = jb._branch_and_bound(problem, 0.012, 2_000_000, math.inf)
    true_bound = math.sqrt(search.bound_squared)
    lower, upper, values = search.leaves_lower, search.leaves_upper, search.leaves_values
    good = jb._confirm_boxes(problem, lower, upper, values, true_bound * (1 + 1e-9), 0.0, 10**6)
    assert good.confirmed and good.boxes == lower.shape[0] and good.slack == 1.0
    low = 0.99 * search.lower_squared**0.5  # below a configuration's norm: must fail
    bad = jb._confirm_boxes(problem, lower, upper, values, low, 0.0, 10**6)
    assert not bad.confirmed
    assert bad.bound >= search.lower_squared**0.5  # raised to at least the true supremum
    partial = jb._confirm_boxes(problem, lower, upper, values, true_bound * 1.001, 0.0, 90)
    assert not partial.confirmed and partial.boxes == 10 and 0.0 < partial.slack < 1.0


@pytest.mark.parametrize("name", ["puma560", "spherical_wrist"])
def test_certificates_are_interval_confirmed_and_reported(name):
    chain = load_arm(name)
    certificate = jb.certify_jacobian_bounds(chain, use_cache=False)
    for norm in (certificate.kJp, certificate.kJo):
        assert norm.interval_confirmed, norm
        assert norm.interval_slack == 1.0
        assert norm.interval_seconds >= 0.0  # its cost is measured in the benchmark
    if name == "puma560":
        assert certificate.kJp.interval_leaves == certificate.kJp.interval_leaves_total > 100
    record = jb.jacobian_bounds(chain, samples=2000).as_dict()
    assert record["interval_confirmed"] is True
    assert record["interval_leaves"] == certificate.kJp.interval_leaves
    assert record["interval_s"] >= 0 and "kJp" in record and "jacobian_bounds_s" in record


def test_fallback_bounds_recomputed_in_intervals_agree():
    for name in ("puma560", "ur5e", "panda", "spherical_wrist"):
        chain = load_arm(name)
        for float_bound, interval_bound in (
            (jb._axis_partition_bound(chain), jb._interval_axis_partition_bound(chain)),
            (jb._lever_bound(chain), jb._interval_lever_bound(chain)),
        ):
            assert interval_bound <= float_bound <= interval_bound * (1 + 1e-11) + 1e-11


# ------------------------------------------------ the a-priori round-off bound of the search
EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "urdf"
_ARMS = [(name, None) for name in BUNDLED_ARMS] + [
    (str(EXAMPLES / "rrpr_arm.urdf"), "tool_flange"),
    (str(EXAMPLES / "rrr_position_arm.urdf"), "tool"),
]


def _load(path, end_effector):
    return load_arm(path, end_effector) if end_effector else load_arm(path)


def _mp_spectral_gap(computed, exact):
    """Frobenius norm of ``computed - exact`` (an upper bound on the spectral norm), and the
    gap of the largest eigenvalues, in mpmath."""
    difference = mpmath.matrix([[_exact(computed[r, t]) - exact[r, t] for t in range(3)]
                                for r in range(3)])
    frobenius = mpmath.sqrt(sum(difference[r, t] ** 2 for r in range(3) for t in range(3)))
    top = max(mpmath.eigsy(mpmath.matrix([[exact[r, t] for t in range(3)] for r in range(3)]),
                           eigvals_only=True))
    return frobenius, abs(_exact(np.linalg.eigvalsh(computed)[-1]) - top)


def _check_error_bound_at_vertices(problem, lower, upper, rng, boxes=3, tuples=4):
    error = jb._search_error_bound(problem, lower, upper)
    shape = jb._tensor_shape(problem)
    rows = rng.choice(lower.shape[0], size=min(boxes, lower.shape[0]), replace=False)
    gram = jb._vertex_norms_squared(
        problem, jb._options(problem, lower[rows], upper[rows], False), gram=True
    )
    worst = mpmath.mpf(0)
    for b, row in enumerate(rows):
        options, column = [], 0
        for i in range(problem.size):
            if problem.variable[i] and problem.revolute[i]:
                options.append(_exact_triangle(lower[row, column], upper[row, column]))
            elif problem.variable[i]:
                options.append([_exact(lower[row, column]), _exact(upper[row, column])])
            else:
                options.append([(mpmath.mpf(1), mpmath.mpf(0))] if problem.revolute[i]
                               else [mpmath.mpf(0)])
            column += bool(problem.variable[i])
        for flat in rng.choice(int(np.prod(shape)), size=tuples, replace=False):
            digits = np.unravel_index(flat, shape)
            exact = _mp_gram(problem, [options[i][d] for i, d in enumerate(digits)])
            frobenius, eigen_gap = _mp_spectral_gap(gram[b, flat], exact)
            assert frobenius <= error and eigen_gap <= error, (frobenius, eigen_gap, error)
            worst = max(worst, frobenius)
    return error, float(worst)


@pytest.mark.parametrize("path,end_effector", _ARMS[:1] + _ARMS[3:4] + _ARMS[5:6] + _ARMS[7:8])
def test_search_error_bound_covers_the_round_off_of_real_vertices(path, end_effector):
    """At vertices of real final boxes, the float Gram matrix the search computed is within
    the a-priori bound of the exact one (mpmath), and the bound is far below the 1e-9
    margin it must fit in (so every box is confirmed by it)."""
    chain = _load(path, end_effector)
    problem = jb._position_problem(chain)
    search = jb._branch_and_bound(problem, 0.05, 2_000_000, math.inf)
    error, worst = _check_error_bound_at_vertices(
        problem, search.leaves_lower, search.leaves_upper, np.random.default_rng(7)
    )
    assert 0 < worst <= error < 1e-10 * max(search.bound_squared, 1.0)


def test_search_error_bound_grows_with_a_float_model_that_is_off():
    """Axes 1e-9 longer than unit and rotations 1e-9 from orthogonal (the search uses the
    float data, the exact reference their normalisations): the bound must cover a round-off
    of order 1e-9, which it can only do through its geometry terms."""
    import dataclasses

    chain = load_arm("ur5e")
    problem = jb._position_problem(chain)
    skewed = dataclasses.replace(
        problem, axes=problem.axes * (1 + 1e-9), rotations=problem.rotations * (1 + 1e-9)
    )
    search = jb._branch_and_bound(problem, 0.05, 2_000_000, math.inf)
    error, worst = _check_error_bound_at_vertices(
        skewed, search.leaves_lower, search.leaves_upper, np.random.default_rng(8)
    )
    assert worst > 1e-10 and error >= worst
    assert error > 100 * jb._search_error_bound(problem, search.leaves_lower,
                                                search.leaves_upper)


@pytest.mark.parametrize("path,end_effector", _ARMS)
def test_every_final_box_of_every_bundled_arm_is_confirmed(path, end_effector):
    """Goal: no box left to the margin argument. Fails if any final box of either norm is
    confirmed neither by the a-priori bound nor vertex by vertex."""
    chain = _load(path, end_effector)
    certificate = jb.certify_jacobian_bounds(chain, use_cache=False)
    for norm in (certificate.kJp, certificate.kJo):
        assert norm.interval_confirmed, (path, norm)
        assert norm.interval_slack == 1.0
        if norm.method == "branch_and_bound":
            assert norm.interval_covered == norm.interval_leaves_total > 0
            assert 0 < norm.float_error_bound < 1e-9 * norm.bound**2
            assert norm.interval_leaves > 0  # the leading boxes also vertex by vertex
        assert norm.interval_seconds >= 0.0  # cost: benchmarks/bench_jacobian_bounds.py


def test_without_the_a_priori_bound_a_small_budget_leaves_boxes_unconfirmed(monkeypatch):
    """The confirmation flag is not vacuous: with the a-priori bound disabled, the UR5e's
    6 000 boxes do not fit a 60 000-tuple budget and the norm is reported unconfirmed."""
    chain = load_arm("ur5e")
    problem = jb._position_problem(chain)
    search = jb._branch_and_bound(problem, 0.012, 4_000_000, math.inf)
    bound = jb._outward(math.sqrt(search.bound_squared), problem)
    args = (problem, search.leaves_lower, search.leaves_upper, search.leaves_values, bound,
            jb._interval_reduction_charge(problem), 60_000)
    without = jb._confirm_boxes(*args)
    assert not without.confirmed and without.covered == 0 and without.slack < 1.0
    error = jb._search_error_bound(problem, search.leaves_lower, search.leaves_upper)
    with_bound = jb._confirm_boxes(*args, error)
    assert with_bound.confirmed and with_bound.covered == search.leaves_lower.shape[0]
    # A bound of the wrong size confirms nothing by itself.
    wrong = jb._confirm_boxes(*args[:-1], 900, 1.0)
    assert not wrong.confirmed and wrong.covered == 0
