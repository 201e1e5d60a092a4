"""A proved Lipschitz constant of the geometric Jacobian from a vertex bound on ``dJ``.

``full_rank.jacobian_lipschitz`` returns the smaller of this bound and the lever-arm bound.
Derivation in ``docs/decay_and_settle_time.md`` (section 5, item 1); in brief:

1. **Mean value.** ``J(q) - J(q') = ∫_0^1 dJ(q' + t (q - q'))[q - q'] dt``, so
   ``||J(q) - J(q')||_2 <= L |q - q'|`` with ``L = sup_ξ ||T(ξ)||``, where
   ``T(ξ)[v, x] = dJ(ξ)[v] x`` is the derivative tensor ``T[r, j, k] = ∂_k J[r, j]`` and
   ``||T|| = sup_{|y| = |x| = |v| = 1} Σ y_r x_j v_k T[r, j, k]`` its injective norm
   (``= sup_{|v|=1} ||dJ[v]||_2``). The region is every angle of every revolute joint (``J``
   is 2π-periodic in it, so ``ξ`` may be anywhere) and every prismatic joint within its
   limits (an interval: the segment between two such configurations stays in it).
2. **Invariances** (exact). Turning joint 1 rotates every column of ``J`` and of each
   ``∂_k J`` by one rotation in both row blocks, and sliding it changes nothing: ``||T||``
   does not depend on ``q_1``. The last joint moves no axis of ``J_o``: with the orientation
   rows only it never matters. A trailing revolute joint whose axis passes through the tool
   point (distance exactly zero in floating point) moves neither the point nor, with the
   position rows, any column; with the position rows only, such joints are peeled towards the
   base with the point carried into the previous link frame (for the PUMA, joints 4–6 go).
3. **Multi-affine extension.** Written with the prefix rotation ``A_j = R_0 M_0 R_1 ⋯ R_j``
   and the tool point ``ℓ_j`` in joint ``j``'s frame (suffix), column ``j`` is
   ``[A_j (a_j × ℓ_j); A_j a_j]`` (revolute) or ``[A_j a_j; 0]`` (prismatic), with joint
   ``k``'s motion ``M_k(w) = a aᵀ + c (I - a aᵀ) + s S(a)`` affine in ``w_k = (c, s)``. Its
   derivative in ``q_k`` replaces ``M_k`` by ``M_k' = S(a) M_k = c S(a) - s (I - a aᵀ)``
   (again affine in ``w_k``) in the one factor it occurs in, so every entry of ``T`` is
   multi-affine in ``(w_k)`` and equals ``∂_k J`` on the unit circles. ``||T(w)||`` is a norm
   of a function affine in each ``w_k``, hence convex in each ``w_k`` separately. The unit
   circle lies in the regular ``N``-gon with vertices at radius ``1 / cos(π/N)`` (enlarged by
   a few units of round-off), so the supremum over the circles is at most the maximum over
   the ``Π N_k`` vertex tuples (a prismatic joint: the two ends of its interval).
   **Evaluation at the vertices.** An affine ``f`` on R² is fixed by its values at the cube
   roots of unity ``n_i``: ``f(w) = Σ_i ℓ_i(w) f(n_i)`` with ``ℓ_i(w) = (1 + 2 w·n_i) / 3``
   (``Σ n_i = 0`` and ``Σ n_i n_iᵀ = (3/2) I``). Applied in each variable, ``T`` at any tuple
   is ``Σ Π_k ℓ_{i_k}(w_k) T(n_{i_1}, …, n_{i_m})``: ``3^m`` tensors at real configurations,
   computed once (``m <= 6`` here: at most 729), then one small matrix product per variable
   for the whole vertex grid. This is an identity of multi-affine functions, not an
   approximation; ``tests/test_lipschitz_bound.py`` holds it to the direct evaluation.
   **Polygon sizes.** The gap at joint ``k``'s vertices is about ``(1/cos(π/N_k) - 1)`` of
   the part of ``T`` that moves with it, so ``N_k`` is taken proportional to the square root
   of that part's Frobenius norm over the node grid (its ``(c, s)`` coefficients), within
   :data:`MAX_TUPLES` tuples (:data:`MAX_TUPLES_THREE_ROWS` for three rows); any sizes give
   a valid bound.
4. **Vertex value.** At each tuple, ``||T|| <= min`` of the spectral norms of its three
   unfoldings (rows × (j, k), k × (r, j), j × (r, k)): each relaxes two of the rank-one
   factors ``y ⊗ x ⊗ v`` to an arbitrary unit matrix. Each is ``sqrt(λ_max)`` of a Gram
   matrix ``G`` (at most 7×7 here), bounded by ``λ_max(G) <= ||S⁴||_F^{1/4} = (Σ λ_i⁸)^{1/8}``
   (``S`` the symmetric part of the computed ``G``; three matrix products instead of an
   eigensolver, at most ``rank^{1/8}`` and in practice well under 1% above ``λ_max``; the
   sphere covers below use LAPACK's ``eigvalsh``). **Stages.** ``λ_max(S) <= ||S||_F <=
   ||G||_F`` (no product) and ``λ_max(S) <= ||S²||_F^{1/2} = (Σ λ_i⁴)^{1/4}`` (one) come
   first, and each dearer stage is formed only where the smallest bound so far exceeds the
   largest bound found so far (the floor below); a tuple left at a cheaper stage is then at
   or below the floor, so the maximum over the tuples is the same. Likewise the
   ``k × (r, j)`` unfolding (its Gram ``C Cᵀ`` needs no copy) comes first, and the other
   two only where it exceeds the floor (or for every tuple of a chunk where most do). The
   unfoldings are 1.1–1.3 times ``||T||``; where that matters a **quartic bound** is taken
   too and the smaller kept. With ``M(y) = Σ_r y_r T[r]`` (``T[r]`` the ``k × j`` slice of
   row ``r``) and ``|y| = 1``,
   ``||M(y)||_2⁴ = λ_max(M(y)ᵀ M(y))² <= ||M(y)ᵀ M(y)||_F² = ||Σ_{r,s} y_r y_s H_rs||_F²``
   with ``H_rs = T[r]ᵀ T[s]``; in the orthonormal basis ``e_rr``, ``(e_rs + e_sr)/√2`` of the
   symmetric matrices ``y yᵀ`` has unit coordinates ``(y_r², √2 y_r y_s)``, so the last is
   ``zᵀ Q z <= λ_max(Q)`` with ``Q`` the Gram matrix of ``H_rr`` and ``(H_rs + H_sr)/√2``
   (6×6 for three rows, 21×21 for six), and ``||T|| <= λ_max(Q)^{1/4}`` (1.05–1.15 times
   ``||T||`` at the largest sampled configurations, against 1.1–1.25 for the unfoldings),
   ``λ_max(Q)`` bounded as above. It is taken for every tuple whose unfolding bound exceeds
   the largest bound so far (grid order, the floor seeded by :data:`_SEED_COUNT` evenly
   spaced tuples), so the maximum is that of the smaller of the two over every tuple. For
   the pose rows, ``||T|| <= sqrt(||T_p||² + ||T_o||²)`` (``T(y, x, v) = T_p(y_p, x, v) +
   T_o(y_o, x, v)`` and Cauchy–Schwarz over ``(|y_p|, |y_o|)``) with the two three-row quartic
   bounds comes first, and the six-row one only where that still exceeds the floor.
   With ``sphere_cover=True`` (opt-in), the tuples whose bound still exceeds the largest
   tighter bound found so far, taken in decreasing order, get a **sphere cover** too:
   ``||T|| = sup_{|y|=1} f(y)`` with ``f(y) = ||Σ_r y_r T[r]||_2`` convex, even and
   positively homogeneous. The unit sphere of three rows lies in the union of the cones over
   the faces of a geodesic polyhedron (an icosahedron subdivided ``l`` times, antipodal
   vertices exact negatives); the part of the sphere in the cone over a face lies in
   ``conv{0, a/h, b/h, c/h}`` (``a, b, c`` its vertices, ``h`` the least distance of a face
   plane from the origin), so ``sup f <= max_vertex f / h`` (``1/h`` = 1.070, 1.018, 1.0045
   for ``l`` = 1, 2, 3; each level is tried only where the previous one exceeds the best so
   far). For the six pose rows ``y = (cos θ u, sin θ w)`` with ``u, w`` unit, and
   ``||cos θ P(u) + sin θ O(w)||_2 <= g(u, w) = ||[P(u); O(w)]||_2`` (also ``||[P(u), O(w)]||``:
   each is a valid bound, the smaller is kept); ``g`` is convex in ``u`` and in ``w``
   separately, ``g(0, w) <= g(u, w)``, and ``g(su, sw) = s g(u, w)``, so the same cover of
   each factor gives ``sup <= max_{vertex pairs} g / h``. A cheap filter comes first:
   ``||T|| <= sqrt(||T_p||² + ||T_o||²)`` with the three-row covers.
5. **Round-off.** The computed Gram matrix is ``G + E`` with ``||E||_2`` a modest multiple
   of ``u tr G`` (``u`` the unit round-off); Weyl's theorem moves ``λ_max`` by at most
   ``||E||_2``. ``eigvalsh`` is backward stable (the same kind of ``E`` again). The two
   products of ``||S⁴||_F`` err by at most ``3 γ_d ||S||_F⁴`` (``γ_d ≈ d u``, ``d <= 21``),
   and ``||S||_F⁴ <= d² λ_max⁴ <= d² ||S⁴||_F``, so the computed value is within
   ``3 γ_d d²`` (below ``1e-11``) relative of the exact one, and its fourth root within a
   quarter of that; the one product of ``||S²||_F`` errs by at most ``γ_d ||S||_F²`` (``<=
   γ_d d ||S²||_F``), and ``||G||_F`` (``d²`` squares summed) by ``γ_{d²}`` relative
   (``d² <= 441``: below ``1e-13``), with ``||G||_F <= tr G`` for the PSD ``G``.
   A relative margin of ``1e-9 tr G`` (``tr G = ||T||_F² >= ||G||_2``)
   covers all of it. The entries of ``T`` are products of at most ``2n`` factors of norm at most
   ``ρ = 1/cos(π/N)`` times the arm scale, each computed to a few ``n u`` of that at the
   nodes; the interpolation sums them with weights of absolute sum at most
   ``Λ = Π_k max_vertex Σ_i |ℓ_i|`` (at most ``(1 + 4ρ/3)^m``), adding ``(m + 2) u Λ`` relative.
   An absolute margin ``1e-10 n Λ ρ^n (scale + 1)`` covers the error of every entry, and of
   the Frobenius norm of the error over the ``<= 6 n²`` entries (which bounds its effect on
   ``||T||``), by orders of magnitude. The quartic bound takes the same relative margin on
   ``λ_max(Q)`` (``tr Q >= ||Q||_2``; forming ``Q`` and ``S⁴`` adds a few hundred ``u``
   relative), then ``1e-9`` on its fourth root. The result is rounded up.

The vertex count is capped by :data:`MAX_TUPLES` (fixed counts, so the number is
reproducible; so is :data:`MAX_QUARTIC`, past which tuples keep their unfolding bound). The
bound is proved whatever the ``N_k``; larger ones only make it tighter. The grid is first
built with a quarter of the count (:data:`_LADDER`); the full count is spent only while the
bound exceeds :data:`_ENOUGH` (1.25) times a lower estimate (the power iteration at the real
configurations of the largest tuples), and the smaller proved bound is kept. The quarter
grid is abandoned (its work discarded, the full grid built) as soon as its running maximum,
a lower bound on its result, exceeds :data:`_ABANDON` (1.375) times the power iteration at
the real configurations of its first :data:`_SEED_PROBES` seed tuples (computed only once
the maximum exceeds 1.375 times the iteration's first two steps, at most its result):
the Panda's quarter grids end at 1.34-1.60 times that estimate, the other arms' at
1.11-1.21. The rules
only choose how much work to do, from fixed counts: the result is reproducible and proved
either way.

**Why not a branch and bound over arcs.** An arc of half-angle ``φ`` lies in the triangle
``e^{i(θ0 ± φ)}``, ``e^{iθ0}/cos φ``, and a product of arcs could be bounded by its ``3^m``
triangle-vertex tuples, split where the bound is high. The landscape is too flat for it to
pay: over uniform random angles, 59% (PUMA pose) and 42% (Panda pose) of the configurations
have ``||T||`` within 10% of the largest sampled value, so almost every box must be split to
the same width, and a uniform grid of polygons needs one tuple per cell where boxes need
``3^m`` (``2^m`` with shared vertices).
"""

from __future__ import annotations

import itertools
import math
import threading
from collections.abc import Callable, Iterator

import numpy as np
from numpy.typing import NDArray

from qverify.errors import ModelError
from qverify.kinematics import SerialChain
from qverify.quaternion import _matrix
from qverify.quaternion import skew as skew_matrix

Array = NDArray[np.float64]

__all__ = ["MAX_TUPLES", "MAX_TUPLES_THREE_ROWS", "quartic_bound", "lagrange_weights",
           "derivative_tensor_multiaffine", "vertex_lipschitz_bound",
           "clear_lipschitz_cache"]

#: Vertex tuples evaluated at most per arm, for the pose rows (about 20 µs each, mostly the
#: unfoldings' eigenvalues, plus the quartic bound for about a third of them).
MAX_TUPLES = 48000
#: The same for three rows (position or orientation: about half the cost per tuple).
MAX_TUPLES_THREE_ROWS = 100000
#: Tuples given the finest pose cover at most (about 2 ms each); a fixed count.
MAX_TIGHTENED = 64
#: Tuples given the pose filter or a three-row cover at most (0.1-1 ms each); a fixed count.
MAX_LAZY = 1024
#: Tuples given the quartic bound at most (10-60 µs each); a fixed count.
MAX_QUARTIC = 60000
#: Smallest and largest polygon size per revolute variable.
_MIN_SIDES, _MAX_SIDES = 4, 64
_UNIT_ROUNDOFF = float(np.finfo(float).eps) / 2.0
_RELATIVE_MARGIN = 1e-9
_ABSOLUTE_MARGIN = 1e-10
_CHUNK = 8192
_METHOD_VERSION = "polygon-lagrange-quartic-ladder-5-staged"
#: Subdivision levels of the geodesic sphere cover, tried in turn (module docstring, item 4).
_SPHERE_LEVELS = (1, 2)
_POSE_LEVELS = (1,)
_LAZY_CHUNK = 128
#: Shares of the tuple budget tried in turn; the next is tried only while the bound exceeds
#: :data:`_ENOUGH` times the lower estimate (fixed counts: the result is reproducible).
_LADDER = (1 / 4, 1.0)
_ENOUGH = 1.25
#: Tuples whose real configurations give the lower estimate, per level.
_PROBES = 128
#: Tuples whose quartic bound seeds the floor of :func:`_streamed_bounds`.
_SEED_COUNT = 256
#: A level before the last is abandoned once its running maximum exceeds this times the
#: power iteration (:data:`_SEED_ITERATIONS` steps) at the real configurations of its first
#: :data:`_SEED_PROBES` seeds
#: (:data:`_ENOUGH` with room for that estimate being below the probes' one).
_ABANDON = 1.1 * _ENOUGH
_SEED_PROBES = 64
_SEED_ITERATIONS = 8
_cache: dict[tuple[str, int, int], float] = {}
_lock = threading.Lock()


def clear_lipschitz_cache() -> None:
    """Forget the bounds computed in this process."""
    with _lock:
        _cache.clear()


def _geometry(chain: SerialChain) -> tuple[Array, Array, Array, NDArray[np.bool_], Array]:
    rotations = np.stack([_matrix(j.origin_quaternion) for j in chain.joints])
    positions = np.stack([j.origin_position for j in chain.joints])
    axes = np.stack([j.axis for j in chain.joints])
    return rotations, positions, axes, chain.revolute_mask, np.array(chain.tool_position, float)


def derivative_tensor_multiaffine(chain: SerialChain, values: list[Array]) -> Array:
    """The multi-affine extension of ``T[b, k, r, j] = ∂_k J[r, j]`` (module docstring, item 3).

    ``values[i]`` is joint ``i``'s variable for each of B tuples: shape (B, 2) of
    ``w = (c, s)`` for a revolute joint (``(cos q, sin q)`` on the circle, anything in the
    extension) or (B,) of ``q`` for a prismatic one. Returns (B, n, 6, n); on the circles it
    equals ``chain.jacobian_derivative(q, e_k)``.
    """
    rotations, positions, axes, revolute, tool = _geometry(chain)
    n = chain.dof
    if len(values) != n:
        raise ModelError(f"values: expected one entry per joint ({n}), found {len(values)}")
    batch = int(np.shape(values[0])[0])
    eye = np.eye(3)
    motions: list[tuple[Array, Array] | None] = []
    for i in range(n):
        if revolute[i]:
            w = np.asarray(values[i], dtype=float)
            if w.shape != (batch, 2):
                raise ModelError(f"values[{i}]: expected shape ({batch}, 2), found {w.shape}")
            outer, skew = np.outer(axes[i], axes[i]), skew_matrix(axes[i])
            c, s = w[:, 0, None, None], w[:, 1, None, None]
            motions.append((outer + c * (eye - outer) + s * skew, c * skew - s * (eye - outer)))
        else:
            motions.append(None)
    # Prefix: A_j and ∂_k A_j (k < j), stacked (B, n, 3, 3) with zeros for k >= j.
    prefix = np.empty((n, batch, 3, 3))
    d_prefix = np.zeros((n, batch, n, 3, 3))
    current = np.broadcast_to(rotations[0], (batch, 3, 3)).copy()
    d_current = np.zeros((batch, n, 3, 3))
    for j in range(n):
        if j > 0:
            motion = motions[j - 1]
            if motion is not None:
                d_current = d_current @ motion[0][:, None]
                d_current[:, j - 1] = current @ motion[1]
                current = current @ motion[0]
            current = current @ rotations[j]
            d_current = d_current @ rotations[j]
        prefix[j], d_prefix[j] = current, d_current
    # Suffix: ℓ_j and ∂_k ℓ_j (k >= j), (B, 3) and (B, n, 3) with zeros for k < j.
    ell = np.empty((n, batch, 3))
    d_ell = np.zeros((n, batch, n, 3))
    point = np.broadcast_to(tool, (batch, 3)).copy()
    d_point = np.zeros((batch, n, 3))
    for j in range(n - 1, -1, -1):
        motion = motions[j]
        if motion is not None:
            local = np.einsum("bij,bj->bi", motion[0], point)
            d_local = np.einsum("bij,bkj->bki", motion[0], d_point)
            d_local[:, j] = np.einsum("bij,bj->bi", motion[1], point)
        else:
            q = np.asarray(values[j], dtype=float).reshape(batch)
            local = point + q[:, None] * axes[j]
            d_local = d_point.copy()
            d_local[:, j] = axes[j]
        ell[j], d_ell[j] = local, d_local
        point = positions[j] + local @ rotations[j].T
        d_point = d_local @ rotations[j].T
    tensor = np.zeros((batch, n, 6, n))
    for j in range(n):
        if revolute[j]:
            skew = skew_matrix(axes[j])
            # k < j: ∂_k A_j (a_j × ℓ_j) and ∂_k A_j a_j; k >= j: A_j (a_j × ∂_k ℓ_j).
            tensor[:, :, :3, j] = np.einsum("bkij,bj->bki", d_prefix[j], ell[j] @ skew.T)
            tensor[:, :, 3:, j] = d_prefix[j] @ axes[j]
            tensor[:, j:, :3, j] += np.einsum(
                "bij,bkj->bki", prefix[j] @ skew, d_ell[j][:, j:]
            )
        else:
            tensor[:, :, :3, j] = d_prefix[j] @ axes[j]
    return tensor


def _variables(chain: SerialChain, rows: slice) -> list[int]:
    """The joints ``||T||`` depends on after the invariances (module docstring, item 2)."""
    n = chain.dof
    variables = list(range(1, n))
    if rows.start == 3:  # orientation rows: the last joint moves no axis
        if n > 1:
            variables.remove(n - 1)
        return variables
    # Peel trailing revolute joints whose axis passes through the tool point (exactly, in
    # floating point); with the position rows only, keep peeling towards the base, each time
    # with the point carried into the previous link frame (it does not move with the joint).
    point = np.array(chain.tool_position, dtype=float)
    m = n - 1
    while m >= 1 and chain.revolute_mask[m]:
        axis = chain.joints[m].axis
        if np.any(point - float(point @ axis) * axis):
            break
        variables.remove(m)
        if rows.stop == 6:  # the pose rows: J_o still turns with the joints before
            break
        point = chain.joints[m].origin_position + _matrix(chain.joints[m].origin_quaternion) @ point
        m -= 1
    return variables


def _sides(chain: SerialChain, variables: list[int], weights: list[float] | None = None,
           budget: int | None = None) -> list[int]:
    """Polygon sizes (revolute) or 2 (prismatic) with a product at most ``budget``
    (:data:`MAX_TUPLES`). Without ``weights`` every revolute variable gets the same size (up to
    one); with them, joint ``k`` gets about ``sqrt(weights[k])`` times a common factor (the
    gap at its vertices is about ``weight_k (1/cos(π/N_k) - 1) ≈ weight_k π²/(2 N_k²)``), each
    at least :data:`_MIN_SIDES`. A deterministic function of its arguments."""
    budget = MAX_TUPLES if budget is None else budget
    revolute = [i for i in variables if chain.revolute_mask[i]]
    fixed = 2 ** (len(variables) - len(revolute))
    if not revolute:
        return [2] * len(variables)
    if weights is None:
        relative = {i: 1.0 for i in revolute}
    else:
        given = dict(zip(variables, weights, strict=True))
        top = max(given[i] for i in revolute)
        relative = {i: math.sqrt(max(given[i], 1e-6 * top) / top) if top > 0 else 1.0
                    for i in revolute}

    def sizes(scale: float) -> dict[int, int]:
        return {i: min(_MAX_SIDES, max(_MIN_SIDES, int(scale * relative[i]))) for i in revolute}

    low, high = 0.0, float(_MAX_SIDES) / min(relative.values()) + 1.0
    for _ in range(60):  # the largest common factor whose sizes fit the budget
        middle = (low + high) / 2.0
        if fixed * math.prod(sizes(middle).values()) <= budget:
            low = middle
        else:
            high = middle
    sides = sizes(low)
    for i in sorted(revolute, key=lambda i: -relative[i]):  # spend what is left, one at a time
        if sides[i] < _MAX_SIDES and fixed * math.prod(sides.values()) // sides[i] * (
                sides[i] + 1) <= budget:
            sides[i] += 1
    return [sides.get(i, 2) for i in variables]


def _unfolding_bound_squared(tensor: Array, floor: float = -math.inf) -> Array:
    """Per tuple, ``min`` over the three unfoldings of ``λ_max`` (Gram) plus ``1e-9 tr G``;
    where the ``k × (r, j)`` unfolding's (formed first, without a copy) is at most ``floor``,
    that one alone may be returned (a valid bound too: module docstring, item 4)."""
    batch, n, rows, _ = tensor.shape
    flat = tensor.reshape(batch, -1)
    margin = _RELATIVE_MARGIN * np.einsum("bi,bi->b", flat, flat)
    first = tensor.reshape(batch, n, rows * n)
    best = _top_eigenvalue_bound(first @ first.transpose(0, 2, 1), margin, floor) + margin
    above = _where_above(best, floor)
    part = tensor[above]
    count = part.shape[0]
    for matrix in (part.transpose(0, 2, 1, 3).reshape(count, rows, n * n),
                   part.transpose(0, 3, 1, 2).reshape(count, n, n * rows)):
        top = _top_eigenvalue_bound(matrix @ matrix.transpose(0, 2, 1))
        best[above] = np.minimum(best[above], top + margin[above])
    return best


def _where_above(values: Array, floor: float) -> NDArray[np.intp] | slice:
    """The entries above ``floor``, or all of them when most are (no copy: an entry at or
    below the floor may get a dearer bound too)."""
    above = np.flatnonzero(values > floor)
    return slice(None) if 2 * above.size > values.size else above


def _top_eigenvalue_bound(gram: Array, margin: Array | None = None,
                          floor: float = -math.inf) -> Array:
    """``λ_max <= (Σ λ_i⁸)^{1/8} = ||S⁴||_F^{1/4}`` of the symmetric part ``S`` of each
    (positive semidefinite up to round-off) matrix: three matrix products instead of an
    eigensolver, at most ``rank^{1/8}`` above ``λ_max`` and about ``1 + (λ_2/λ_1)⁸/8`` in
    practice (module docstring, item 5). With ``margin`` (per matrix), the cheaper
    ``||S||_F <= ||G||_F`` and ``||S²||_F^{1/2} = (Σ λ_i⁴)^{1/4}`` come first, and each
    further product is formed only where the smallest so far plus ``margin`` exceeds
    ``floor``; elsewhere that smaller bound is returned (also an upper bound)."""
    if margin is None:
        symmetric = (gram + gram.transpose(0, 2, 1)) / 2.0
        square = symmetric @ symmetric
        fourth = square @ square
        return np.sqrt(np.sqrt(np.sqrt(np.einsum("bij,bij->b", fourth, fourth))))
    top = np.sqrt(np.einsum("bij,bij->b", gram, gram))
    selected = _where_above(top + margin, floor)
    part = gram[selected]
    symmetric = (part + part.transpose(0, 2, 1)) / 2.0
    square = symmetric @ symmetric
    top[selected] = np.minimum(top[selected],
                               np.sqrt(np.sqrt(np.einsum("bij,bij->b", square, square))))
    index = np.arange(top.size)[selected]
    keep = _where_above(top[index] + margin[index], floor)
    fourth = square[keep] @ square[keep]
    top[index[keep]] = np.minimum(top[index[keep]], np.sqrt(np.sqrt(np.sqrt(
        np.einsum("bij,bij->b", fourth, fourth)))))
    return top


def _icosphere(level: int) -> tuple[Array, NDArray[np.intp]]:
    """Vertices (unit up to round-off) and faces of the icosahedron subdivided ``level`` times."""
    t = (1.0 + math.sqrt(5.0)) / 2.0
    points = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t),
              (0, -1, -t), (0, 1, -t), (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    faces = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4),
             (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8),
             (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    vertices = [np.array(p, dtype=float) / np.linalg.norm(p) for p in points]
    for _ in range(level):
        middle: dict[tuple[int, int], int] = {}
        finer = []
        for a, b, c in faces:
            index = []
            for i, j in ((a, b), (b, c), (c, a)):
                key = (min(i, j), max(i, j))
                if key not in middle:
                    point = vertices[i] + vertices[j]
                    vertices.append(point / np.linalg.norm(point))
                    middle[key] = len(vertices) - 1
                index.append(middle[key])
            ab, bc, ca = index
            finer += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        faces = finer
    return np.array(vertices), np.array(faces, dtype=np.intp)


_covers: dict[int, tuple[Array, float]] = {}


def sphere_cover(level: int) -> tuple[Array, float]:
    """``(U, h)``: one vertex of each antipodal pair of the geodesic polyhedron of ``level``
    (the other is exactly ``-u``) and a lower bound on the distance of every face plane from
    the origin (module docstring, item 4): for ``f`` convex, even and positively homogeneous
    on R³, ``sup_{|y|=1} f(y) <= max_u f(u) / h``."""
    with _lock:
        if level in _covers:
            return _covers[level]
    vertices, faces = _icosphere(level)
    keep: list[int] = []
    partner = np.full(len(vertices), -1)
    for i in range(len(vertices)):
        if partner[i] >= 0:
            continue
        j = int(np.argmin(np.linalg.norm(vertices + vertices[i], axis=1)))
        if j == i or partner[j] >= 0 or np.linalg.norm(vertices[j] + vertices[i]) > 1e-9:
            raise AssertionError("geodesic polyhedron is not centrally symmetric")
        vertices[j] = -vertices[i]  # exact negation: f(-u) = f(u) in floating point too
        partner[i], partner[j] = j, i
        keep.append(i)
    a, b, c = (vertices[faces[:, m]] for m in range(3))
    normal = np.cross(b - a, c - a)
    distance = np.einsum("fi,fi->f", normal, a) / np.linalg.norm(normal, axis=1)
    if np.any(distance <= 0.5):
        raise AssertionError("geodesic polyhedron faces must face away from the origin")
    # Round-off of the plane distance: a few units in 1; 1e-12 covers it.
    cover = (vertices[keep], float(np.min(distance)) * (1.0 - 1e-12))
    with _lock:
        _covers[level] = cover
    return cover


def _spectral_squared(matrices: Array) -> Array:
    """Upper bound on ``||M||_2²`` per matrix over the last two axes (item 5 margins)."""
    gram = np.einsum("...kj,...ki->...ji", matrices, matrices)
    trace = np.einsum("...kj,...kj->...", matrices, matrices)
    top = np.linalg.eigvalsh(gram)[..., -1]
    return np.maximum(top, 0.0) + _RELATIVE_MARGIN * trace


def _cover_bound_rows3(tensor: Array, level: int) -> Array:
    """Per tuple, an upper bound on ``||T||`` for three rows, (B, n, 3, n), from the sphere
    cover of ``level`` (module docstring, item 4)."""
    directions, distance = sphere_cover(level)
    matrices = np.einsum("ur,bkrj->bukj", directions, tensor)
    largest = np.max(_spectral_squared(matrices), axis=1)
    return np.sqrt(largest) * (1.0 + _RELATIVE_MARGIN) / distance


def _cover_bound_pose(tensor: Array, level: int) -> Array:
    """Per tuple, an upper bound on ``||T||`` for the six pose rows, (B, n, 6, n):
    ``max g(u, w) / h`` over vertex pairs, ``g`` the smaller of the stacked norms (item 4)."""
    directions, distance = sphere_cover(level)
    p = np.einsum("ur,bkrj->bukj", directions, tensor[:, :, :3])
    o = np.einsum("ur,bkrj->bukj", directions, tensor[:, :, 3:])
    result = np.empty(tensor.shape[0])
    for b in range(tensor.shape[0]):
        best = np.inf
        for first, second in ((p[b], o[b]), (p[b].transpose(0, 2, 1), o[b].transpose(0, 2, 1))):
            u_count, rows, cols = first.shape
            stacked = np.empty((u_count, u_count, 2 * rows, cols))
            stacked[:, :, :rows] = first[:, None]
            stacked[:, :, rows:] = second[None, :]
            best = min(best, float(np.max(_spectral_squared(stacked))))
        result[b] = best
    return np.sqrt(result) * (1.0 + _RELATIVE_MARGIN) / distance


def _pose_filter(tensor: Array) -> Array:
    """``||T|| <= sqrt(||T_p||² + ||T_o||²)``, each from its three-row cover (item 4)."""
    parts = []
    for block in (tensor[:, :, :3], tensor[:, :, 3:]):
        parts.append(np.minimum(np.sqrt(_unfolding_bound_squared(block)),
                                _cover_bound_rows3(block, _SPHERE_LEVELS[-1])))
    return np.sqrt(parts[0] ** 2 + parts[1] ** 2) * (1.0 + _RELATIVE_MARGIN)


_symmetrizers: dict[int, Array] = {}


def _symmetrizer(rows: int) -> Array:
    """(r(r+1)/2, r²): rows ``e_rr`` and ``(e_rs + e_sr)/√2`` (r < s), an orthonormal basis of
    the symmetric ``r × r`` matrices, flattened."""
    if rows not in _symmetrizers:
        basis = []
        for r, s in zip(*np.triu_indices(rows), strict=True):
            row = np.zeros((rows, rows))
            row[r, s] += 1.0 if r == s else 1.0 / math.sqrt(2.0)
            row[s, r] += 0.0 if r == s else 1.0 / math.sqrt(2.0)
            basis.append(row.ravel())
        _symmetrizers[rows] = np.array(basis)
    return _symmetrizers[rows]


def quartic_bound(tensor: Array, floor: float = -math.inf) -> Array:
    """Per tuple, an upper bound on ``||T||`` for ``tensor`` (B, n, r, n) from the rows'
    quartic form (module docstring, item 4): ``(λ + 1e-9 tr Q)^{1/4}``, ``λ`` the eigenvalue
    bound of :func:`_top_eigenvalue_bound` (its dearer stages only where the bound so far
    exceeds ``floor``)."""
    batch, n, rows, _ = tensor.shape
    columns = tensor.reshape(batch, n, rows * n)  # k × (r, j)
    products = columns.transpose(0, 2, 1) @ columns  # [(r, j), (s, l)] = (T_rᵀ T_s)[j, l]
    blocks = products.reshape(batch, rows, n, rows, n).transpose(0, 1, 3, 2, 4)
    vectors = _symmetrizer(rows) @ blocks.reshape(batch, rows * rows, n * n)
    margin = _RELATIVE_MARGIN * np.einsum("bij,bij->b", vectors, vectors)
    # (x + margin)^{1/4} (1 + m) > floor needs x + margin > floor⁴ / (1 + m)⁴: room to spare.
    threshold = floor**4 * (1.0 - 1e-6) if floor > 0 else -math.inf
    top = _top_eigenvalue_bound(vectors @ vectors.transpose(0, 2, 1), margin, threshold)
    return (top + margin) ** 0.25 * (1.0 + _RELATIVE_MARGIN)


def _seeds(total: int) -> NDArray[np.intp]:
    """The :data:`_SEED_COUNT` evenly spaced flat indices of a grid of ``total`` tuples."""
    return np.arange(0, total, max(1, total // _SEED_COUNT))


def _streamed_bounds(grid: Array, weights: list[Array],
                     fetch: Callable[[NDArray[np.intp]], Array],
                     give_up: Callable[[float], bool] | None = None,
                     staged: bool = True) -> Array | None:
    """Per vertex tuple, an upper bound on ``||T||`` (module docstring, item 4): the unfolding
    bound, and the smaller of it and the quartic bound for every tuple whose unfolding bound
    exceeds the largest bound so far (seeded by the quartic bound of
    :data:`_SEED_COUNT` evenly spaced tuples), while :data:`MAX_QUARTIC` lasts. Each stage's
    cheap part (one unfolding; ``||Q||_F``) decides whether its dearer part is formed: a
    tuple left at a cheap bound is at most the floor. The maximum over the tuples is that of
    the smaller bounds whichever tuples get the quartic one. ``None`` as soon as
    ``give_up(largest bound so far)`` (the level's maximum is at least that bound).
    ``staged=False`` (the sphere covers, which start from every tuple's bound) forms every
    stage for every tuple that reaches it."""
    total = math.prod(w.shape[0] for w in weights)
    seed = _seeds(total)
    seeded = fetch(seed)
    floor = float(np.max(np.minimum(
        np.sqrt(_unfolding_bound_squared(seeded)) * (1.0 + _RELATIVE_MARGIN),
        quartic_bound(seeded))))
    spent = seed.size
    rows = grid.shape[-2]
    bounds = []
    for tensor in _grid_chunks(grid, weights):
        if give_up is not None and give_up(floor):
            return None
        # sqrt(x) (1 + m) > floor needs x > floor² / (1 + m)²: 1e-6 of room to spare.
        stage_floor = floor if staged else -math.inf
        bound = np.sqrt(_unfolding_bound_squared(tensor, stage_floor**2 * (1.0 - 1e-6)
                                                 if staged else -math.inf))
        bound *= 1.0 + _RELATIVE_MARGIN
        above = np.flatnonzero(bound > floor)[: max(0, MAX_QUARTIC - spent)]
        spent += above.size
        if above.size and rows == 6:  # the pose: the blocks' quartic bounds first
            part = tensor[above]
            blocks = np.hypot(quartic_bound(part[:, :, :3]), quartic_bound(part[:, :, 3:]))
            bound[above] = np.minimum(bound[above], blocks * (1.0 + _RELATIVE_MARGIN))
            above = above[bound[above] > floor]
        if above.size:
            bound[above] = np.minimum(bound[above], quartic_bound(tensor[above], stage_floor))
        floor = max(floor, float(np.max(bound)))
        bounds.append(bound)
    return np.concatenate(bounds)


def _tight_bounds(fetch: Callable[[NDArray[np.intp]], Array], rows: slice,
                  start: Array) -> float:
    """``max_b`` of an upper bound on ``||T_b||`` over the tuples with the sphere covers of
    item 4; ``fetch(indices)`` returns the tensors of those tuples.

    Every tuple starts at its bound ``start``; the tuples above every tuple already at the
    last stage are tightened one stage at a time, the largest first, :data:`_LAZY_CHUNK` at a
    time, until none is or a stage has spent its fixed count (:data:`MAX_LAZY` for the pose
    filter and three-row covers, :data:`MAX_TIGHTENED` for the pose cover). Each stage gives a
    valid bound and a tuple keeps the smallest, so the maximum is one whenever it stops."""
    pose = rows.stop - rows.start == 6
    stages: list[tuple[Callable[[Array], Array], int]]
    if pose:
        stages = [(_pose_filter, MAX_LAZY)] + [
            ((lambda t, level=level: _cover_bound_pose(t, level)), MAX_TIGHTENED)
            for level in _POSE_LEVELS]
    else:
        stages = [((lambda t, level=level: _cover_bound_rows3(t, level)), MAX_LAZY)
                  for level in _SPHERE_LEVELS]
    bound = start.copy()
    stage = np.zeros(bound.size, dtype=np.intp)
    final = len(stages)
    spent = [0] * final
    while True:
        finished = bound[stage == final]
        floor = float(np.max(finished)) if finished.size else 0.0
        candidates = np.flatnonzero((bound > floor) & (stage < final))
        if candidates.size == 0:
            break
        chunk = candidates[np.argsort(-bound[candidates], kind="stable")[:_LAZY_CHUNK]]
        for level in np.unique(stage[chunk]):
            selected = chunk[stage[chunk] == level]
            function, cap = stages[level]
            if spent[level] >= cap:
                return float(np.max(bound))
            selected = selected[: cap - spent[level]]
            spent[level] += selected.size
            bound[selected] = np.minimum(bound[selected], function(fetch(selected)))
            stage[selected] += 1
    return float(np.max(bound))


def _arm_scale(chain: SerialChain) -> float:
    scale = sum(float(np.linalg.norm(j.origin_position)) for j in chain.joints)
    scale += float(np.linalg.norm(chain.tool_position))
    for joint in chain.joints:
        if joint.kind == "prismatic":
            scale += max(abs(joint.lower), abs(joint.upper))
    return scale


#: Interpolation nodes of a revolute variable: the cube roots of unity (module docstring, item 3).
_NODES = np.stack([np.cos(2.0 * np.pi * np.arange(3) / 3.0),
                   np.sin(2.0 * np.pi * np.arange(3) / 3.0)], axis=1)


def lagrange_weights(points: Array) -> Array:
    """(P, 3): ``ℓ_i(w) = (1 + 2 w·n_i) / 3`` at each point ``w`` of ``points`` (P, 2), the
    weights with ``f(w) = Σ_i ℓ_i(w) f(n_i)`` for every affine ``f`` on R², ``n_i`` the cube
    roots of unity (module docstring, item 3)."""
    return (1.0 + 2.0 * np.asarray(points, dtype=float) @ _NODES.T) / 3.0


def _node_grid(chain: SerialChain, rows: slice, variables: list[int]) -> Array:
    """``T`` at every tuple of nodes, shape ``(*p, n, r, n)`` with ``p_k`` = 3 (revolute: the
    cube roots of unity, real configurations) or 2 (prismatic: the two limits); the joints
    outside ``variables`` at angle or offset 0."""
    n = chain.dof
    choices = [_NODES if chain.revolute_mask[i] else
               np.array([chain.joints[i].lower, chain.joints[i].upper], dtype=float)
               for i in variables]
    counts = [len(c) for c in choices]
    tuples = list(itertools.product(*[range(c) for c in counts]))
    index = np.array(tuples, dtype=np.intp).reshape(len(tuples), len(variables))
    batch = index.shape[0]
    values: list[Array] = [np.tile([1.0, 0.0], (batch, 1)) if chain.revolute_mask[i]
                           else np.zeros(batch) for i in range(n)]
    for column, i in enumerate(variables):
        values[i] = choices[column][index[:, column]]
    tensor = derivative_tensor_multiaffine(chain, values)[:, :, rows, :]
    return tensor.reshape(*counts, *tensor.shape[1:])


def _amplitudes(grid: Array) -> list[float]:
    """Per variable, the Frobenius norm of the part of ``T`` that moves with it (its ``(c, s)``
    coefficients over the node grid; 1 for a prismatic variable): the polygon sizes' weights."""
    result = []
    for k in range(grid.ndim - 3):
        moved = np.moveaxis(grid, k, 0)
        if moved.shape[0] == 3:
            part = np.tensordot(2.0 / 3.0 * _NODES.T, moved, axes=(1, 0))
            result.append(float(np.linalg.norm(part)))
        else:
            result.append(1.0)
    return result


def _tuple_tensors(grid: Array, weights: list[Array], flat: NDArray[np.intp]) -> Array:
    """``T`` at the vertex tuples of flat (C-order) indices ``flat``: ``Σ Π_k W_k[i_k, ·] G``."""
    counts = [w.shape[0] for w in weights]
    digits = np.unravel_index(flat, counts) if counts else ()
    combined = np.ones((flat.size, 1))
    for w, d in zip(weights, digits, strict=True):
        combined = (combined[:, :, None] * w[d][:, None, :]).reshape(flat.size, -1)
    nodes = grid.reshape(combined.shape[1], -1)
    return (combined @ nodes).reshape(flat.size, *grid.shape[-3:])


def _grid_chunks(grid: Array, weights: list[Array]) -> Iterator[Array]:
    """``T`` at every vertex tuple (C order of the index grid), a chunk at a time: the last
    variables' weights are applied to the node grid once, the first ones per chunk (one matrix
    product each)."""
    m = len(weights)
    counts = [w.shape[0] for w in weights]
    head = m
    while head > 0 and math.prod(counts[head - 1:]) <= _CHUNK:
        head -= 1
    tail = grid
    for k in range(m - 1, head - 1, -1):
        tail = np.moveaxis(np.tensordot(weights[k], tail, axes=(1, k)), 0, k)
    tail_count = math.prod(counts[head:])
    nodes = tail.reshape(math.prod(grid.shape[:head]), -1)
    per = max(1, _CHUNK // tail_count)
    head_tuples = math.prod(counts[:head])
    for start in range(0, head_tuples, per):
        flat = np.arange(start, min(start + per, head_tuples))
        digits = np.unravel_index(flat, counts[:head]) if head else ()
        combined = np.ones((flat.size, 1))
        for w, d in zip(weights[:head], digits, strict=True):
            combined = (combined[:, :, None] * w[d][:, None, :]).reshape(flat.size, -1)
        yield (combined @ nodes).reshape(flat.size * tail_count, *grid.shape[-3:])


def vertex_lipschitz_bound(chain: SerialChain, rows: slice = slice(0, 6), *,
                           sphere_cover: bool = False) -> float:
    """Proved ``L >= sup ||dJ_r(q)[v]||_2`` over ``|v| = 1`` and the region of the module
    docstring (every revolute angle, prismatic joints within limits), hence
    ``||J_r(q) - J_r(q')||_2 <= L |q - q'|_2``. ``inf`` when a prismatic joint the bound depends
    on has an infinite limit. Cached in-process by geometry, limits and rows.
    ``sphere_cover=True`` adds the sphere cover of item 4 (a few percent tighter, about a
    second more per arm and rows: off in the gate, which runs this in every check)."""
    from qverify.proofs.jacobian_bounds import chain_geometry_key

    if rows.start not in (0, 3) or rows.stop not in (3, 6) or rows.start >= rows.stop:
        raise ModelError(f"rows: expected slice(0, 6), (0, 3) or (3, 6), found {rows}")
    key = (_METHOD_VERSION + str(sphere_cover) + chain_geometry_key(chain), rows.start,
           rows.stop)
    with _lock:
        if key in _cache:
            return _cache[key]
    variables = _variables(chain, rows)
    for i in variables:
        joint = chain.joints[i]
        finite = np.isfinite(joint.lower) and np.isfinite(joint.upper)
        if joint.kind == "prismatic" and not finite:
            return math.inf
    grid = _node_grid(chain, rows, variables)
    amplitudes = _amplitudes(grid)
    budget = MAX_TUPLES if rows.stop - rows.start == 6 else MAX_TUPLES_THREE_ROWS
    bound = math.inf
    for index, share in enumerate(_LADDER):  # coarse to fine; each level is a proved bound,
        # the least is kept; a level before the last may be abandoned (``None``)
        sides = _sides(chain, variables, amplitudes, max(1, int(budget * share)))
        result = _grid_bound(chain, rows, variables, grid, sides, sphere_cover,
                             abandon=index < len(_LADDER) - 1)
        if result is None:
            continue
        level, lower = result
        bound = min(bound, level)
        if bound <= _ENOUGH * lower:
            break
    if sphere_cover:  # the ladder may stop at another level: never above the default
        bound = min(bound, vertex_lipschitz_bound(chain, rows))
    with _lock:
        _cache[key] = bound
    return bound


def _grid_bound(chain: SerialChain, rows: slice, variables: list[int], grid: Array,
                sides: list[int], sphere_cover: bool,
                abandon: bool = False) -> tuple[float, float] | None:
    """The proved bound from the polygons of ``sides`` (module docstring, items 3-5), and a
    lower estimate of ``||T||`` (not proved: the stopping rule's yardstick) from the power
    iteration at the real configurations of the :data:`_PROBES` tuples with the largest
    bounds (their angles on the unit circles). With ``abandon``, ``None`` as soon as the
    largest bound so far exceeds :data:`_ABANDON` times the power iteration at the real
    configurations of the first :data:`_SEED_PROBES` seeds (the next level is then built)."""
    n = chain.dof
    weights: list[Array] = []
    circle: list[Array] = []
    radius, lebesgue = 1.0, 1.0
    for i, count in zip(variables, sides, strict=True):
        if chain.revolute_mask[i]:
            apex = (1.0 + 8.0 * _UNIT_ROUNDOFF) / math.cos(math.pi / count)
            angles = 2.0 * np.pi * np.arange(count) / count
            unit = np.stack([np.cos(angles), np.sin(angles)], axis=1)
            weight = lagrange_weights(unit * apex)
            circle.append(lagrange_weights(unit))
            radius = max(radius, apex)
            lebesgue *= float(np.max(np.sum(np.abs(weight), axis=1)))
        else:
            weight = np.eye(2)
            circle.append(weight)
        weights.append(weight)

    def fetch(flat: NDArray[np.intp]) -> Array:
        return _tuple_tensors(grid, weights, flat)

    give_up = _abandon_rule(grid, circle, weights) if abandon else None
    bounds = _streamed_bounds(grid, weights, fetch, give_up, staged=not sphere_cover)
    if bounds is None:
        return None
    if sphere_cover:
        largest = _tight_bounds(fetch, rows, bounds) ** 2
    else:
        largest = float(np.max(bounds)) ** 2
    margin = _ABSOLUTE_MARGIN * n * lebesgue * radius**n * (_arm_scale(chain) + 1.0)
    bound = math.sqrt(largest) * (1.0 + _RELATIVE_MARGIN) + margin
    probes = np.argsort(-bounds, kind="stable")[:_PROBES]
    lower = float(np.max(_power_norms(_tuple_tensors(grid, circle, probes))))
    return float(np.nextafter(bound, np.inf)), lower


def _abandon_rule(grid: Array, circle: list[Array],
                  weights: list[Array]) -> Callable[[float], bool]:
    """``floor > _ABANDON * e`` with ``e`` the power iteration (:data:`_SEED_ITERATIONS`
    steps) at the real configurations of the first :data:`_SEED_PROBES` seeds, computed
    only once ``floor`` exceeds :data:`_ABANDON` times its first two steps' value (which is
    at most ``e``: the same iterates): the same rule, mostly without the iteration."""
    seed = _seeds(math.prod(w.shape[0] for w in weights))[:_SEED_PROBES]
    tensor = _tuple_tensors(grid, circle, seed)
    estimate: list[float] = []

    def give_up(floor: float) -> bool:
        if not estimate:
            estimate.append(float(np.max(_power_norms(tensor, 2))))
        if floor <= _ABANDON * estimate[-1] or len(estimate) > 1:
            return floor > _ABANDON * estimate[-1]
        estimate.append(float(np.max(_power_norms(tensor, _SEED_ITERATIONS))))
        return floor > _ABANDON * estimate[-1]

    return give_up


def _power_norms(tensor: Array, iterations: int = 20) -> Array:
    """``Σ y_r x_j v_k T[k, r, j]`` at the unit vectors reached by alternating power iteration
    from a fixed start: a lower estimate of ``||T||`` per tuple (no claim of optimality)."""
    batch, n = tensor.shape[:2]
    v = np.ones((batch, n)) / math.sqrt(n)
    value = np.zeros(batch)
    for _ in range(iterations):
        matrix = np.einsum("bk,bkrj->brj", v, tensor)
        left, singular, right = np.linalg.svd(matrix)
        value = np.maximum(value, singular[:, 0])
        step = np.einsum("bkrj,br,bj->bk", tensor, left[:, :, 0], right[:, 0, :])
        size = np.linalg.norm(step, axis=1, keepdims=True)
        v = np.where(size > 0, step / np.where(size > 0, size, 1.0), v)
    return value

