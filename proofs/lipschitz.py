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
4. **Vertex value.** At each tuple, ``||T|| <= min`` of the spectral norms of its three
   unfoldings (rows × (j, k), k × (r, j), j × (r, k)): each relaxes two of the rank-one
   factors ``y ⊗ x ⊗ v`` to an arbitrary unit matrix. Each is ``sqrt(λ_max)`` of a Gram
   matrix (at most 7×7 here) from LAPACK's ``eigvalsh``.
5. **Round-off.** ``eigvalsh`` is backward stable (the computed eigenvalues are those of
   ``G + E`` with ``||E||_2`` a modest multiple of ``u ||G||_2``, ``u`` the unit round-off;
   Weyl's theorem moves ``λ_max`` by at most ``||E||_2``); a relative margin of ``1e-9 tr G``
   (``tr G = ||T||_F² >= ||G||_2``) covers it and the forming of ``G`` by many orders of
   magnitude. The entries of ``T`` are products of at most ``2n`` factors of norm at most
   ``ρ = 1/cos(π/N)`` times the arm scale; an absolute margin ``1e-10 n ρ^n (scale + 1)``
   covers their round-off. The result is rounded up.

The vertex count is capped by :data:`MAX_TUPLES` (a fixed count, so the number is
reproducible): ``N`` is the largest that fits, per joint. The bound is proved whatever ``N``;
a larger ``N`` only makes it tighter (the gap at the polygon's vertices is ``1/cos(π/N) - 1``
of the part of ``T`` that depends on the joint).
"""

from __future__ import annotations

import itertools
import math
import threading

import numpy as np
from numpy.typing import NDArray

from qverify.errors import ModelError
from qverify.kinematics import SerialChain
from qverify.quaternion import _matrix
from qverify.quaternion import skew as skew_matrix

Array = NDArray[np.float64]

__all__ = ["MAX_TUPLES", "derivative_tensor_multiaffine", "vertex_lipschitz_bound",
           "clear_lipschitz_cache"]

#: Vertex tuples evaluated at most per arm and rows (about 40 µs each).
MAX_TUPLES = 6000
#: Smallest and largest polygon size per revolute variable.
_MIN_SIDES, _MAX_SIDES = 4, 64
_UNIT_ROUNDOFF = float(np.finfo(float).eps) / 2.0
_RELATIVE_MARGIN = 1e-9
_ABSOLUTE_MARGIN = 1e-10
_CHUNK = 2048
_METHOD_VERSION = "polygon-vertex-unfolding-1"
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


def _sides(chain: SerialChain, variables: list[int]) -> list[int]:
    """Polygon sizes (revolute) or 2 (prismatic) with a product at most :data:`MAX_TUPLES`."""
    revolute = [i for i in variables if chain.revolute_mask[i]]
    fixed = 2 ** (len(variables) - len(revolute))
    if not revolute:
        return [2] * len(variables)
    per = _MIN_SIDES
    while per < _MAX_SIDES and fixed * (per + 1) ** len(revolute) <= MAX_TUPLES:
        per += 1
    sides = {i: per for i in revolute}
    for i in revolute:  # spend what is left one joint at a time
        if per < _MAX_SIDES and fixed * math.prod(sides.values()) // per * (per + 1) <= MAX_TUPLES:
            sides[i] = per + 1
    return [sides.get(i, 2) for i in variables]


def _unfolding_bound_squared(tensor: Array) -> Array:
    """Per tuple, ``min`` over the three unfoldings of ``λ_max`` (Gram) plus ``1e-9 tr G``."""
    batch, n, rows, _ = tensor.shape
    flat = tensor.reshape(batch, -1)
    trace = np.einsum("bi,bi->b", flat, flat)
    best = np.full(batch, np.inf)
    for matrix in (
        tensor.transpose(0, 2, 1, 3).reshape(batch, rows, n * n),
        tensor.reshape(batch, n, rows * n),
        tensor.transpose(0, 3, 1, 2).reshape(batch, n, n * rows),
    ):
        gram = matrix @ matrix.transpose(0, 2, 1)
        top = np.linalg.eigvalsh(gram)[:, -1]
        best = np.minimum(best, np.maximum(top, 0.0) + _RELATIVE_MARGIN * trace)
    return best


def _arm_scale(chain: SerialChain) -> float:
    scale = sum(float(np.linalg.norm(j.origin_position)) for j in chain.joints)
    scale += float(np.linalg.norm(chain.tool_position))
    for joint in chain.joints:
        if joint.kind == "prismatic":
            scale += max(abs(joint.lower), abs(joint.upper))
    return scale


def vertex_lipschitz_bound(chain: SerialChain, rows: slice = slice(0, 6)) -> float:
    """Proved ``L >= sup ||dJ_r(q)[v]||_2`` over ``|v| = 1`` and the region of the module
    docstring (every revolute angle, prismatic joints within limits), hence
    ``||J_r(q) - J_r(q')||_2 <= L |q - q'|_2``. ``inf`` when a prismatic joint the bound depends
    on has an infinite limit. Cached in-process by geometry, limits and rows."""
    from qverify.proofs.jacobian_bounds import chain_geometry_key

    if rows.start not in (0, 3) or rows.stop not in (3, 6) or rows.start >= rows.stop:
        raise ModelError(f"rows: expected slice(0, 6), (0, 3) or (3, 6), found {rows}")
    key = (_METHOD_VERSION + chain_geometry_key(chain), rows.start, rows.stop)
    with _lock:
        if key in _cache:
            return _cache[key]
    variables = _variables(chain, rows)
    for i in variables:
        joint = chain.joints[i]
        finite = np.isfinite(joint.lower) and np.isfinite(joint.upper)
        if joint.kind == "prismatic" and not finite:
            return math.inf
    sides = _sides(chain, variables)
    n = chain.dof
    options: list[Array] = []
    radius = 1.0
    for i, count in zip(variables, sides, strict=True):
        joint = chain.joints[i]
        if joint.kind == "revolute":
            apex = (1.0 + 8.0 * _UNIT_ROUNDOFF) / math.cos(math.pi / count)
            angles = 2.0 * np.pi * np.arange(count) / count
            options.append(np.stack([np.cos(angles), np.sin(angles)], axis=1) * apex)
            radius = max(radius, apex)
        else:
            options.append(np.array([joint.lower, joint.upper], dtype=float))
    tuples = list(itertools.product(*[range(s) for s in sides]))
    index = np.array(tuples, dtype=np.intp).reshape(len(tuples), len(variables))
    largest = 0.0
    for start in range(0, index.shape[0], _CHUNK):
        chunk = index[start : start + _CHUNK]
        batch = chunk.shape[0]
        values: list[Array] = []
        for i in range(n):
            if chain.revolute_mask[i]:
                values.append(np.tile([1.0, 0.0], (batch, 1)))
            else:
                values.append(np.zeros(batch))
        for column, i in enumerate(variables):
            values[i] = options[column][chunk[:, column]]
        tensor = derivative_tensor_multiaffine(chain, values)[:, :, rows, :]
        largest = max(largest, float(np.max(_unfolding_bound_squared(tensor))))
    margin = _ABSOLUTE_MARGIN * n * radius**n * (_arm_scale(chain) + 1.0)
    bound = math.sqrt(largest) * (1.0 + _RELATIVE_MARGIN) + margin
    bound = float(np.nextafter(bound, np.inf))
    with _lock:
        _cache[key] = bound
    return bound
