"""Proved Jacobian bounds (51) against dense sampling, closed forms and an explicit reference.

Each proved bound must dominate the largest norm that dense sampling plus local maximisation
finds within the joint limits (on every bundled arm and on random chains), be within 2 % of
it on the bundled arms, and stay sound where the invariances do not apply.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from qverify.proofs import jacobian_bounds as jb
from qverify.proofs.jacobian_bounds import (
    JacobianBoundsError,
    certify_jacobian_bounds,
    chain_geometry_key,
    jacobian_bounds,
    proved_jacobian_bounds,
    sampled_jacobian_norms,
)

from qverify.arms import BUNDLED_ARMS, load_arm
from qverify.errors import ModelError
from qverify.kinematics import DHRow, Joint, SerialChain

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "urdf"
ARMS = [(name, None) for name in BUNDLED_ARMS] + [
    (str(EXAMPLES / "rrpr_arm.urdf"), "tool_flange"),
    (str(EXAMPLES / "rrr_position_arm.urdf"), "tool"),
]
SAMPLES = 20000


@pytest.fixture(scope="module", autouse=True)
def _private_partition_cache(tmp_path_factory):
    """Stored partitions go to a directory of this module's own (never the user's cache)."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("QVERIFY_CACHE_DIR", str(tmp_path_factory.mktemp("partitions")))
        yield


def _arm(name: str, end_effector: str | None) -> SerialChain:
    return load_arm(name, end_effector) if end_effector else load_arm(name)


def _box(chain: SerialChain) -> tuple[np.ndarray, np.ndarray]:
    lower = np.where(np.isfinite(chain.lower_limits), chain.lower_limits, -np.pi)
    upper = np.where(np.isfinite(chain.upper_limits), chain.upper_limits, np.pi)
    return lower, upper


def _dense_sup(chain: SerialChain, seed: int = 7) -> tuple[float, float]:
    """Independent dense estimate: 2·10^4 uniform samples within the limits (norms by SVD of
    the kinematics module's Jacobian), then L-BFGS-B from the best 8."""
    return sampled_jacobian_norms(chain, SAMPLES, refine=8, seed=seed)


def _random_quaternion(rng: np.random.Generator) -> np.ndarray:
    raw = rng.normal(size=4)
    return raw / np.linalg.norm(raw)


def _random_dh_chain(rng: np.random.Generator, dof: int, index: int) -> SerialChain:
    rows, lower, upper = [], [], []
    for i in range(dof):
        prismatic = i > 0 and rng.random() < 0.25
        alpha = rng.choice([0.0, np.pi / 2, -np.pi / 2, rng.uniform(-np.pi, np.pi)])
        rows.append(
            DHRow(
                a=float(rng.uniform(0.0, 0.5)),
                alpha=float(alpha),
                d=float(rng.uniform(-0.2, 0.4)),
                theta_offset=float(rng.uniform(-np.pi, np.pi)),
                kind="prismatic" if prismatic else "revolute",
            )
        )
        if prismatic:
            low = float(rng.uniform(-0.3, 0.1))
            lower.append(low)
            upper.append(low + float(rng.uniform(0.05, 0.4)))
        elif rng.random() < 0.25:
            lower.append(-np.inf)
            upper.append(np.inf)
        else:
            low = float(rng.uniform(-np.pi, np.pi))
            lower.append(low)
            upper.append(low + float(rng.uniform(0.3, 2 * np.pi)))
    return SerialChain.from_dh(f"random_dh_{index}", rows, lower=lower, upper=upper)


def _random_urdf_chain(rng: np.random.Generator, dof: int, index: int) -> SerialChain:
    """Arbitrary joint origins and axes: no DH structure, no perpendicular axes."""
    joints = []
    for i in range(dof):
        prismatic = rng.random() < 0.2
        if prismatic:
            low = float(rng.uniform(-0.25, 0.0))
            limits = (low, low + float(rng.uniform(0.05, 0.4)))
        else:
            low = float(rng.uniform(-np.pi, np.pi))
            limits = (low, low + float(rng.uniform(0.3, 6.0)))
        joints.append(
            Joint(
                name=f"j{i}",
                kind="prismatic" if prismatic else "revolute",
                origin_position=rng.normal(0.0, 0.2, 3),
                origin_quaternion=_random_quaternion(rng),
                axis=rng.normal(size=3),
                child_link=f"link{i}",
                lower=limits[0],
                upper=limits[1],
            )
        )
    return SerialChain(f"random_urdf_{index}", joints, tool_position=rng.normal(0.0, 0.15, 3))


def _random_chains() -> list[SerialChain]:
    rng = np.random.default_rng(51)
    chains = [_random_dh_chain(rng, int(rng.integers(2, 6)), i) for i in range(12)]
    chains += [_random_urdf_chain(rng, int(rng.integers(2, 5)), i) for i in range(8)]
    return chains


# ------------------------------------------------------------------ bundled arms
@pytest.fixture(scope="module")
def bundled() -> dict[str, tuple[SerialChain, jb.JacobianCertificate, tuple[float, float]]]:
    out = {}
    for name, end_effector in ARMS:
        chain = _arm(name, end_effector)
        out[name] = (chain, certify_jacobian_bounds(chain), _dense_sup(chain))
    return out


@pytest.mark.parametrize("name", [name for name, _ in ARMS])
def test_bound_dominates_dense_sampling_on_each_bundled_arm(bundled, name):
    chain, certificate, (kjp_sampled, kjo_sampled) = bundled[name]
    assert kjp_sampled <= certificate.kJp.bound
    assert kjo_sampled <= certificate.kJo.bound
    # The proof's own best configuration is a real configuration: a lower bound too.
    assert certificate.kJp.lower <= certificate.kJp.bound
    assert certificate.kJo.lower <= certificate.kJo.bound
    assert certificate.kJp.converged and certificate.kJo.converged


@pytest.mark.parametrize("name", [name for name, _ in ARMS])
def test_bound_is_within_two_percent_of_the_sampled_sup_on_each_bundled_arm(bundled, name):
    chain, certificate, (kjp_sampled, kjo_sampled) = bundled[name]
    assert certificate.kJo.bound <= 1.02 * kjo_sampled
    if kjp_sampled > 0:
        assert certificate.kJp.bound <= 1.02 * kjp_sampled
    else:  # the spherical wrist: the tool point is on every axis, J_p ≡ 0
        assert certificate.kJp.bound == 0.0 and certificate.kJp.method == "zero"


def test_closed_form_suprema_of_the_puma_and_the_wrist(bundled):
    """PUMA: axes 2 and 3 parallel and the pairs (1,2), (3,4), (5,6) perpendicular give
    sup ||J_o|| = √3 exactly; the wrist's pairs give √2. The PUMA's J_p supremum 0.97776 is
    reached at q2 = ±π/2, q3 ≈ -1.527 (the issue's audit); the proof is within 0.1 %."""
    puma = bundled["puma560"][1]
    wrist = bundled["spherical_wrist"][1]
    assert puma.kJo.bound == pytest.approx(math.sqrt(3), rel=1e-9)
    assert wrist.kJo.bound == pytest.approx(math.sqrt(2), rel=1e-9)
    assert puma.kJo.method == wrist.kJo.method == "axis_partition"
    assert 0.97775 <= puma.kJp.lower <= puma.kJp.bound <= 0.9811
    assert puma.kJp.variables == ("joint2", "joint3")  # base and wrist removed by invariance
    q = np.array([0.3, np.pi / 2, -1.527, 0.2, -0.4, 1.0])
    assert np.linalg.norm(bundled["puma560"][0].jacobian(q)[:3], 2) == pytest.approx(
        0.97776, abs=2e-5
    )


def test_the_urdf_copy_of_an_arm_gets_the_same_bounds(bundled):
    for name in ("puma560", "ur5e", "panda"):
        python, urdf = bundled[name][1], bundled[f"{name}_urdf"][1]
        assert urdf.kJp.bound == pytest.approx(python.kJp.bound, rel=2e-3)
        assert urdf.kJo.bound == pytest.approx(python.kJo.bound, rel=1e-9)


# ----------------------------------------------------------------- random chains
@pytest.mark.parametrize("index", range(20))
def test_bound_dominates_dense_sampling_on_random_chains(index):
    chain = _random_chains()[index]
    certificate = certify_jacobian_bounds(chain, tolerance=0.03, max_evaluations=2_000_000)
    kjp_sampled, kjo_sampled = _dense_sup(chain, seed=index)
    assert kjp_sampled <= certificate.kJp.bound, certificate.kJp
    assert kjo_sampled <= certificate.kJo.bound, certificate.kJo
    # Never looser than the geometric bounds it replaces.
    assert certificate.kJp.bound <= jb._lever_bound(chain)
    assert certificate.kJo.bound <= jb._axis_partition_bound(chain)


def test_box_bound_dominates_samples_inside_random_boxes():
    """The lemma the search rests on: on any box, the max over the triangle vertices is at
    least ||J|| at every configuration inside the box (2000 samples per box)."""
    rng = np.random.default_rng(3)
    for chain in _random_chains()[:10]:
        for build in (jb._position_problem, jb._orientation_problem):
            problem = build(chain)
            variables = problem.variables
            if variables.size == 0:
                continue
            for _ in range(4):
                width = rng.uniform(0.05, 1.0, variables.size) * (
                    problem.upper[variables] - problem.lower[variables]
                )
                width = np.minimum(width, np.pi / 2)
                low = rng.uniform(problem.lower[variables], problem.upper[variables] - width)
                high = low + width
                bound = math.sqrt(jb._box_bounds(problem, low[None], high[None])[0][0])
                inside = rng.uniform(low, high, (2000, variables.size))
                values = np.sqrt(jb._centre_values(problem, inside, inside))
                assert np.max(values) <= bound * (1 + 1e-12)


# ------------------------------------------------------------- planted cases
def test_a_prismatic_base_keeps_the_first_revolute_joint_and_stays_sound():
    """The base-rotation invariance needs joint 1 first; here a slide comes first, so the
    revolute joint after it is searched over, and the slide itself is dropped."""
    rows = [
        DHRow(a=0.0, alpha=np.pi / 2, d=0.1, kind="prismatic"),
        DHRow(a=0.4, alpha=0.3, d=0.05),
        DHRow(a=0.3, alpha=-np.pi / 2, d=0.0),
    ]
    chain = SerialChain.from_dh(
        "slide_then_arm", rows, lower=[-0.3, -1.0, -2.0], upper=[0.5, 1.2, 0.5]
    )
    certificate = certify_jacobian_bounds(chain)
    assert certificate.kJp.variables == ("joint2", "joint3")
    kjp, kjo = _dense_sup(chain)
    assert kjp <= certificate.kJp.bound <= 1.02 * kjp
    assert kjo <= certificate.kJo.bound


@pytest.mark.parametrize("offset", [0.0, 1e-12, 1e-6])
def test_a_tool_point_near_the_last_axis(offset):
    """On the axis (up to round-off) the last joint is dropped with a √n ε charge; 1e-6 off it
    the joint stays a variable. Both bounds dominate sampling."""
    rows = [
        DHRow(a=0.0, alpha=np.pi / 2, d=0.3),
        DHRow(a=0.5, alpha=0.0, d=0.0),
        DHRow(a=0.0, alpha=np.pi / 2, d=0.0),
    ]
    chain = SerialChain.from_dh("near_axis", rows, lower=[-3, -1.5, -3], upper=[3, 1.5, 3])
    chain = replace(chain, tool_position=np.array([offset, 0.0, 0.2]), named_poses={})
    certificate = certify_jacobian_bounds(chain)
    dropped = "joint3" not in certificate.kJp.variables
    assert dropped == (offset < 1e-9)
    kjp, _ = _dense_sup(chain)
    assert kjp <= certificate.kJp.bound <= 1.02 * kjp


def test_an_exhausted_budget_still_gives_a_proved_bound():
    """With no budget for the search the geometric fallbacks certify; with a tiny one the
    search stops early (converged False) and its bound is still above every sample."""
    chain = load_arm("ur5e")
    kjp, kjo = _dense_sup(chain)
    nothing = certify_jacobian_bounds(chain, max_evaluations=1, use_cache=False)
    assert nothing.kJp.method == "lever" and nothing.kJp.bound == jb._lever_bound(chain)
    assert nothing.kJo.method == "axis_partition"
    assert kjp <= nothing.kJp.bound and kjo <= nothing.kJo.bound
    early = certify_jacobian_bounds(chain, max_evaluations=200_000, use_cache=False)
    assert not early.kJp.converged
    assert kjp <= early.kJp.bound < jb._lever_bound(chain)


def test_orientation_search_when_the_axis_partition_is_loose():
    """Consecutive axes at 60°: the pair bound is sqrt(1.5 + 1) = 1.581, while the true
    supremum (u3 = u1, reached at q2 = 0) is sqrt(λ_max([[1, .5, 1], [.5, 1, .5], [1, .5, 1]]))
    = 1.539; the search proves it, still above sampling."""
    rows = [DHRow(a=0.2, alpha=np.pi / 3, d=0.1) for _ in range(3)]
    chain = SerialChain.from_dh("skewed", rows, lower=[-2.5] * 3, upper=[2.5] * 3)
    gram = np.array([[1, 0.5, 1], [0.5, 1, 0.5], [1, 0.5, 1]])
    assert math.sqrt(np.linalg.eigvalsh(gram)[-1]) <= jb._axis_partition_bound(chain) / 1.02
    certificate = certify_jacobian_bounds(chain)
    _, kjo = _dense_sup(chain)
    assert kjo <= certificate.kJo.bound <= 1.02 * kjo
    assert certificate.kJo.method == "branch_and_bound"
    assert certificate.kJo.bound < jb._axis_partition_bound(chain)


def test_limits_matter_and_the_full_circle_is_covered():
    """Narrow limits lower the bound (the PUMA's elbow kept near straight), and limits of
    ±2π are the full circle."""
    puma = load_arm("puma560")
    narrow = replace(
        puma,
        joints=[
            replace(j, lower=-0.2, upper=0.2) if j.name == "joint3" else j for j in puma.joints
        ],
        named_poses={},
    )
    certificate = certify_jacobian_bounds(narrow)
    kjp, _ = _dense_sup(narrow)
    assert kjp <= certificate.kJp.bound <= 1.02 * kjp
    assert certificate.kJp.bound < 0.97
    full = replace(
        puma, joints=[replace(j, lower=-np.inf, upper=np.inf) for j in puma.joints], named_poses={}
    )
    wide = replace(
        puma,
        joints=[replace(j, lower=-2 * np.pi, upper=2 * np.pi) for j in puma.joints],
        named_poses={},
    )
    assert certify_jacobian_bounds(full).kJp.bound == certify_jacobian_bounds(wide).kJp.bound


def test_bounds_for_every_angle_dominate_full_circle_sampling():
    """``within_limits=False``: every revolute joint turns through the full circle."""
    chain = load_arm(str(EXAMPLES / "rrpr_arm.urdf"), "tool_flange")
    free = replace(
        chain,
        joints=[
            replace(j, lower=-np.inf, upper=np.inf) if j.kind == "revolute" else j
            for j in chain.joints
        ],
        named_poses={},
    )
    certificate = certify_jacobian_bounds(chain, within_limits=False)
    kjp, kjo = _dense_sup(free)
    assert kjp <= certificate.kJp.bound <= 1.02 * kjp
    assert kjo <= certificate.kJo.bound <= 1.02 * kjo
    assert certificate.kJp.bound == certify_jacobian_bounds(free).kJp.bound


def test_an_unbounded_slide_after_a_revolute_joint_is_refused():
    rows = [DHRow(a=0.3, alpha=np.pi / 2, d=0.0), DHRow(a=0.0, alpha=0.0, d=0.0, kind="prismatic")]
    chain = SerialChain.from_dh("unbounded", rows)
    with pytest.raises(ModelError, match="joint2.*finite limits"):
        certify_jacobian_bounds(chain)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"tolerance": 0.0}, "tolerance"),
        ({"tolerance": 1.5}, "tolerance"),
        ({"max_evaluations": 0}, "max_evaluations"),
        ({"max_evaluations": 2.5}, "max_evaluations"),
    ],
)
def test_bad_parameters_name_the_field(kwargs, field):
    with pytest.raises(JacobianBoundsError, match=field):
        certify_jacobian_bounds(load_arm("spherical_wrist"), **kwargs)


# ---------------------------------------------------- the pieces, independently
def _explicit_extension(problem, choice):
    """||J(w)||_2 of the multi-affine extension, written out with explicit 3×3 matrices:
    column i = R_0 M_0 R_1 ⋯ R_i (a_i × ℓ_i), ℓ_i = M_i (P_{i+1} + R_{i+1} ℓ_{i+1})."""

    def motion(i):
        a = problem.axes[i]
        if not problem.revolute[i]:
            return np.eye(3), choice[i] * a
        c, s = choice[i]
        skew = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0.0]])
        return np.outer(a, a) + c * (np.eye(3) - np.outer(a, a)) + s * skew, np.zeros(3)

    m = problem.size
    columns = []
    for i in range(m):
        frame = problem.rotations[0].copy()
        for j in range(i):
            frame = frame @ motion(j)[0] @ problem.rotations[j + 1]
        if problem.columns == "o":
            if problem.revolute[i]:
                columns.append(frame @ problem.axes[i])
            continue
        if not problem.revolute[i]:
            columns.append(frame @ problem.axes[i])
            continue
        point = problem.tool.copy()
        for j in range(m - 1, i - 1, -1):
            rotation, shift = motion(j)
            point = rotation @ point + shift
            if j > i:
                point = problem.positions[j] + problem.rotations[j] @ point
        columns.append(frame @ np.cross(problem.axes[i], point))
    return np.linalg.norm(np.array(columns).T, 2)


def test_vectorised_vertex_evaluation_matches_the_explicit_extension():
    rng = np.random.default_rng(11)
    chains = [load_arm("panda"), load_arm(str(EXAMPLES / "rrpr_arm.urdf"), "tool_flange")]
    for chain in chains + _random_chains()[12:16]:
        for build in (jb._position_problem, jb._orientation_problem):
            problem = build(chain)
            variables = problem.variables
            if variables.size == 0:
                continue
            span = problem.upper[variables] - problem.lower[variables]
            width = np.minimum(0.5, span)
            low = problem.lower[variables] + rng.random(variables.size) * (span - width)
            high = low + width
            options = jb._options(problem, low[None], high[None], centre=False)
            values = jb._vertex_norms_squared(problem, options)[0]
            counts = [o.shape[1] for o in options]
            for flat in rng.choice(values.size, size=min(values.size, 12), replace=False):
                digits = np.unravel_index(flat, counts)
                choice = [options[i][0, digits[i]] for i in range(problem.size)]
                reference = _explicit_extension(problem, choice) ** 2
                assert values[flat] >= reference * (1 - 1e-12)
                assert values[flat] <= reference * (1 + 1e-6) + 1e-12


def test_children_reuse_the_parent_vertices_exactly():
    """A split evaluates only the new points; the assembled halves equal a fresh evaluation."""
    rng = np.random.default_rng(17)
    for chain in (load_arm("panda"), load_arm(str(EXAMPLES / "rrpr_arm.urdf"), "tool_flange")):
        problem = jb._position_problem(chain)
        lower, upper = jb._initial_boxes(problem)
        parent = jb._vertex_values(problem, lower, upper)
        revolute_columns = np.flatnonzero(problem.revolute[problem.variables])
        split = rng.choice(revolute_columns, size=lower.shape[0])
        added = jb._vertex_values(problem, lower, upper, split)
        left, right = jb._children_values(problem, parent, added, split)
        rows = np.arange(lower.shape[0])
        middle = 0.5 * (lower[rows, split] + upper[rows, split])
        left_upper, right_lower = upper.copy(), lower.copy()
        left_upper[rows, split] = middle
        right_lower[rows, split] = middle
        np.testing.assert_array_equal(left, jb._vertex_values(problem, lower, left_upper))
        np.testing.assert_array_equal(right, jb._vertex_values(problem, right_lower, upper))


def test_on_the_circle_the_extension_is_the_jacobian():
    """At w = (cos q, sin q) the explicit extension equals ||J_p||, ||J_o|| of the kinematics
    module (after the invariances: joint 1 at 0, peeled wrist joints irrelevant)."""
    rng = np.random.default_rng(5)
    for chain in (load_arm("puma560"), load_arm("panda"), _random_chains()[13]):
        for build, rows in (
            (jb._position_problem, slice(0, 3)),
            (jb._orientation_problem, slice(3, 6)),
        ):
            problem = build(chain)
            for _ in range(10):
                q = rng.uniform(*_box(chain))
                q_reduced = q.copy()
                q_reduced[0] = 0.0
                choice = [
                    np.array([np.cos(q_reduced[i]), np.sin(q_reduced[i])])
                    if problem.revolute[i]
                    else q_reduced[i]
                    for i in range(problem.size)
                ]
                for i in range(problem.size):
                    if not problem.variable[i]:
                        choice[i] = np.array([1.0, 0.0]) if problem.revolute[i] else 0.0
                expected = np.linalg.norm(chain.jacobian(q)[rows], 2)
                assert _explicit_extension(problem, choice) == pytest.approx(
                    expected, rel=1e-9, abs=1e-12
                )


def test_certified_largest_eigenvalue_against_lapack():
    rng = np.random.default_rng(2)
    matrices = []
    for _ in range(3000):
        j = rng.normal(size=(3, int(rng.integers(1, 7)))) * rng.uniform(1e-3, 10)
        matrices.append(j @ j.T)
    # Degenerate spectra: a double top eigenvalue, a multiple of I, rank one, zero.
    basis, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    for spectrum in (
        [2.0, 2.0, 0.5],
        [1.0, 1.0, 1.0],
        [3.0, 0.0, 0.0],
        [0.0, 0.0, 0.0],
        [5.0, 5.0, 5.0 - 1e-9],
    ):
        matrices.append(basis @ np.diag(spectrum) @ basis.T)
    stack = np.array(matrices)
    entries = [
        stack[:, 0, 0],
        stack[:, 1, 1],
        stack[:, 2, 2],
        stack[:, 0, 1],
        stack[:, 0, 2],
        stack[:, 1, 2],
    ]
    upper = jb._lambda_max_upper(entries)
    exact = np.linalg.eigvalsh(stack)[:, -1]
    scale = np.trace(stack, axis1=1, axis2=2)
    assert np.all(upper >= exact)
    assert np.all(upper <= exact + 2e-3 * scale + 1e-300)
    assert np.mean(upper <= exact + 2e-7 * scale + 1e-300) > 0.99  # nearly always the tight rung


# -------------------------------------------------------------------- the cache
def test_cache_is_per_arm_model_and_keyed_by_geometry_and_limits():
    puma = load_arm("puma560")
    renamed = replace(
        puma,
        name="another_name",
        joints=[replace(j, name=j.name + "_x") for j in puma.joints],
        named_poses={},
    )
    assert chain_geometry_key(renamed) == chain_geometry_key(puma)
    moved = replace(
        puma, joints=[replace(puma.joints[0], upper=2.0), *puma.joints[1:]], named_poses={}
    )
    assert chain_geometry_key(moved) != chain_geometry_key(puma)
    first = certify_jacobian_bounds(puma)
    started = time.perf_counter()
    again = certify_jacobian_bounds(load_arm("puma560"))
    assert again is first and time.perf_counter() - started < 0.05
    fresh = certify_jacobian_bounds(puma, use_cache=False)
    assert fresh is not first and fresh.kJp.bound == first.kJp.bound


def test_jacobian_bounds_keeps_its_fields_and_proved_bounds_match():
    puma = load_arm("puma560")
    bounds = jacobian_bounds(puma, samples=3000)
    assert (bounds.kJp, bounds.kJo) == proved_jacobian_bounds(puma)
    assert bounds.kJp_sampled <= bounds.kJp and bounds.kJo_sampled <= bounds.kJo
    assert bounds.samples == 3000
    record = bounds.as_dict()
    for key in (
        "kJp",
        "kJo",
        "kJp_sampled",
        "kJo_sampled",
        "kJp_gap",
        "kJo_gap",
        "jacobian_samples",
    ):
        assert key in record
    assert record["jacobian_bounds_method"] == "kJp: branch_and_bound, kJo: axis_partition"
    assert record["kJp_lower"] <= record["kJp"]
    assert jacobian_bounds(puma, samples=3000) == bounds  # sampled estimate cached too


def test_sampled_figure_is_the_largest_of_the_samples_and_the_certificate_maxima():
    """``refine=0`` takes the uniform samples alone (their SVD norms, recomputed here), and
    ``jacobian_bounds`` reports the larger of those and the certificate's ``lower`` (norms at
    real configurations), never above the proved bound."""
    chain = load_arm("puma560")
    samples = 300
    found = jb.sampled_jacobian_norms(chain, samples, refine=0, seed=4)
    rng = np.random.default_rng(4)
    lower, upper = _box(chain)
    q = rng.uniform(lower, upper, size=(samples, chain.dof))
    jacobian = chain.jacobian(q)
    expected = [float(np.max(np.linalg.svd(jacobian[:, rows], compute_uv=False)[:, 0]))
                for rows in (slice(0, 3), slice(3, 6))]
    assert found == pytest.approx(expected, rel=1e-12)
    bounds = jb.jacobian_bounds(chain, samples, seed=4)
    certificate = jb.certify_jacobian_bounds(chain)
    assert bounds.kJp_sampled == max(found[0], certificate.kJp.lower) <= bounds.kJp
    assert bounds.kJo_sampled == max(found[1], certificate.kJo.lower) <= bounds.kJo
