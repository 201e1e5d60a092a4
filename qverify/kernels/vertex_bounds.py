"""Certified ``||J(w)||_2^2`` at the vertex tuples of the Jacobian branch and bound, compiled.

The reference is :func:`qverify.proofs.jacobian_bounds._vertex_norms_squared` (numpy,
``certified=True``): the same multi-affine extension evaluated by the same operations, box by
box instead of vectorised over boxes, so that no (boxes × tuples × 3 × 3) temporaries are
formed. Per box:

* **suffix pass** (joints ``m-1 .. 0``): the tool point ``ℓ_i`` in joint ``i``'s frame for
  every option tuple of the joints ``>= i`` and, for a revolute joint, the local column
  ``a_i × ℓ_i``; the motion ``M(w) v = a(a·v) + c (v - a(a·v)) + s a × v`` is applied as
  ``fl(a aᵀ) v``, ``S(a) v`` like the reference;
* **prefix pass** (joints ``0 .. m-1``): the products ``A_i = M_0 R_1 M_1 ⋯ R_i`` for every
  option tuple of the joints ``< i``; the Gram matrix ``J Jᵀ`` is accumulated column by column;
* **certified λ_max**: the closed-form estimate raised by ``1e-11, 1e-8, 1e-5, 1e-3 tr G``
  until Sylvester's criterion with the round-off guard ``64 u`` certifies ``μ I - G ≻ 0``,
  else Gershgorin's bound (the reference's :func:`_lambda_max_upper`).

The a-priori round-off bound of the search (``_search_error_bound``) bounds every operation
by worst-case magnitudes, so it covers this evaluation order as it covers numpy's; the
interval confirmation that follows is independent of both. ``tests/test_kernels.py`` holds
the kernel to the reference on every bundled arm.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from qverify.kernels import signals_held

__all__ = ["vertex_norm_bounds", "vertex_norm_bounds_serial"]

_UNIT_ROUNDOFF = float(np.finfo(float).eps) / 2.0


@njit(cache=True, error_model="numpy")
def _sylvester_positive(m00, m11, m22, g01, g02, g12):
    """``[[m00, -g01, -g02], [-g01, m11, -g12], [-g02, -g12, m22]]`` provably positive
    definite: every leading minor above its round-off bound."""
    threshold = 64.0 * _UNIT_ROUNDOFF
    minor2 = m00 * m11 - g01 * g01
    size2 = abs(m00 * m11) + g01 * g01
    cofactor0 = m11 * m22 - g12 * g12
    cofactor1 = -g01 * m22 - g12 * g02
    cofactor2 = g01 * g12 + m11 * g02
    minor3 = m00 * cofactor0 + g01 * cofactor1 - g02 * cofactor2
    size3 = (
        abs(m00) * (abs(m11 * m22) + g12 * g12)
        + abs(g01) * (abs(g01 * m22) + abs(g12 * g02))
        + abs(g02) * (abs(g01 * g12) + abs(m11 * g02))
    )
    return m00 > 0 and minor2 > threshold * size2 and minor3 > threshold * size3


@njit(cache=True, error_model="numpy")
def _lambda_max_upper(g00, g11, g22, g01, g02, g12):
    """Certified upper bound on ``λ_max`` of one symmetric 3×3 matrix (module docstring)."""
    trace = g00 + g11 + g22
    q = trace / 3.0
    d0, d1, d2 = g00 - q, g11 - q, g22 - q
    p = np.sqrt((d0 * d0 + d1 * d1 + d2 * d2 + 2.0 * (g01 * g01 + g02 * g02 + g12 * g12)) / 6.0)
    safe = p if p > 0 else 1.0
    b00, b11, b22 = d0 / safe, d1 / safe, d2 / safe
    b01, b02, b12 = g01 / safe, g02 / safe, g12 / safe
    det = (
        b00 * (b11 * b22 - b12 * b12)
        - b01 * (b01 * b22 - b12 * b02)
        + b02 * (b01 * b12 - b11 * b02)
    )
    half = min(max(0.5 * det, -1.0), 1.0)
    estimate = q + 2.0 * p * np.cos(np.arccos(half) / 3.0)
    for slack in (1e-11, 1e-8, 1e-5, 1e-3):
        mu = estimate + slack * abs(trace) + 1e-300
        if _sylvester_positive(mu - g00, mu - g11, mu - g22, g01, g02, g12):
            return mu
    gershgorin = max(
        g00 + abs(g01) + abs(g02), g11 + abs(g01) + abs(g12), g22 + abs(g02) + abs(g12)
    )
    return gershgorin * (1.0 + 8.0 * _UNIT_ROUNDOFF)


@njit(cache=True, error_model="numpy")
def _box(b, position_columns, axes, revolute, tool, positions, rotations, options, counts,
         out):  # fmt: skip
    """Row ``b`` of :func:`vertex_norm_bounds`."""
    m = axes.shape[0]
    total = out.shape[1]
    outers = np.empty((m, 3, 3))
    for i in range(m):
        for r in range(3):
            for c in range(3):
                outers[i, r, c] = axes[i, r] * axes[i, c]
    # Suffix pass: local[i, s] for the suffix tuples s < S_i of joints >= i.
    local = np.zeros((m, total, 3))
    ell = np.empty((total, 3))
    moved = np.empty((total, 3))
    size = 1
    if position_columns:
        for r in range(3):
            ell[0, r] = tool[r]
        for i in range(m - 1, -1, -1):
            k = counts[i]
            a = axes[i]
            for d in range(k):
                c = options[i, b, d, 0]
                sn = options[i, b, d, 1]
                for s in range(size):
                    v0, v1, v2 = ell[s, 0], ell[s, 1], ell[s, 2]
                    target = d * size + s
                    if revolute[i]:
                        par0 = v0 * outers[i, 0, 0] + v1 * outers[i, 1, 0] + v2 * outers[i, 2, 0]
                        par1 = v0 * outers[i, 0, 1] + v1 * outers[i, 1, 1] + v2 * outers[i, 2, 1]
                        par2 = v0 * outers[i, 0, 2] + v1 * outers[i, 1, 2] + v2 * outers[i, 2, 2]
                        per0, per1, per2 = v0 - par0, v1 - par1, v2 - par2
                        # a × v as ``v @ S(a)ᵀ``: S(a) = [[0, -a2, a1], [a2, 0, -a0], [-a1, a0, 0]]
                        x0 = v0 * 0.0 + v1 * -a[2] + v2 * a[1]
                        x1 = v0 * a[2] + v1 * 0.0 + v2 * -a[0]
                        x2 = v0 * -a[1] + v1 * a[0] + v2 * 0.0
                        moved[target, 0] = par0 + c * per0 + sn * x0
                        moved[target, 1] = par1 + c * per1 + sn * x1
                        moved[target, 2] = par2 + c * per2 + sn * x2
                        local[i, target, 0] = c * x0 - sn * per0
                        local[i, target, 1] = c * x1 - sn * per1
                        local[i, target, 2] = c * x2 - sn * per2
                    else:
                        moved[target, 0] = v0 + c * a[0]
                        moved[target, 1] = v1 + c * a[1]
                        moved[target, 2] = v2 + c * a[2]
            size *= k
            rot = rotations[i]
            for s in range(size):
                v0, v1, v2 = moved[s, 0], moved[s, 1], moved[s, 2]
                for r in range(3):
                    ell[s, r] = positions[i, r] + (
                        v0 * rot[r, 0] + v1 * rot[r, 1] + v2 * rot[r, 2]
                    )
    # Prefix pass with the Gram entries [g00, g11, g22, g01, g02, g12] per tuple.
    gram = np.zeros((total, 6))
    prefix = np.empty((total, 3, 3))
    turned = np.empty((total, 3, 3))
    for r in range(3):
        for c in range(3):
            prefix[0, r, c] = 1.0 if r == c else 0.0
    p_count = 1
    for i in range(m):
        s_count = total // p_count
        a = axes[i]
        if position_columns and revolute[i]:
            for p in range(p_count):
                for s in range(s_count):
                    l0, l1, l2 = local[i, s, 0], local[i, s, 1], local[i, s, 2]
                    x = prefix[p, 0, 0] * l0 + prefix[p, 0, 1] * l1 + prefix[p, 0, 2] * l2
                    y = prefix[p, 1, 0] * l0 + prefix[p, 1, 1] * l1 + prefix[p, 1, 2] * l2
                    z = prefix[p, 2, 0] * l0 + prefix[p, 2, 1] * l1 + prefix[p, 2, 2] * l2
                    t = p * s_count + s
                    gram[t, 0] += x * x
                    gram[t, 1] += y * y
                    gram[t, 2] += z * z
                    gram[t, 3] += x * y
                    gram[t, 4] += x * z
                    gram[t, 5] += y * z
        elif position_columns or revolute[i]:
            for p in range(p_count):
                x = prefix[p, 0, 0] * a[0] + prefix[p, 0, 1] * a[1] + prefix[p, 0, 2] * a[2]
                y = prefix[p, 1, 0] * a[0] + prefix[p, 1, 1] * a[1] + prefix[p, 1, 2] * a[2]
                z = prefix[p, 2, 0] * a[0] + prefix[p, 2, 1] * a[1] + prefix[p, 2, 2] * a[2]
                xx, yy, zz, xy, xz, yz = x * x, y * y, z * z, x * y, x * z, y * z
                for s in range(s_count):
                    t = p * s_count + s
                    gram[t, 0] += xx
                    gram[t, 1] += yy
                    gram[t, 2] += zz
                    gram[t, 3] += xy
                    gram[t, 4] += xz
                    gram[t, 5] += yz
        if i + 1 < m:
            k = counts[i]
            nxt = rotations[i + 1]
            for p in range(p_count):
                for d in range(k):
                    target = p * k + d
                    if revolute[i]:
                        c = options[i, b, d, 0]
                        sn = options[i, b, d, 1]
                        for r in range(3):
                            for col in range(3):
                                outer = (prefix[p, r, 0] * outers[i, 0, col]
                                         + prefix[p, r, 1] * outers[i, 1, col]
                                         + prefix[p, r, 2] * outers[i, 2, col])  # fmt: skip
                                # (A S(a))[r, col] with S(a) as in the suffix pass
                                if col == 0:
                                    cross = (prefix[p, r, 0] * 0.0 + prefix[p, r, 1] * a[2]
                                             + prefix[p, r, 2] * -a[1])  # fmt: skip
                                elif col == 1:
                                    cross = (prefix[p, r, 0] * -a[2] + prefix[p, r, 1] * 0.0
                                             + prefix[p, r, 2] * a[0])  # fmt: skip
                                else:
                                    cross = (prefix[p, r, 0] * a[1] + prefix[p, r, 1] * -a[0]
                                             + prefix[p, r, 2] * 0.0)  # fmt: skip
                                turned[target, r, col] = (
                                    outer + c * (prefix[p, r, col] - outer) + sn * cross
                                )
                    else:
                        for r in range(3):
                            for col in range(3):
                                turned[target, r, col] = prefix[p, r, col]
            p_count *= k
            for p in range(p_count):
                for r in range(3):
                    for col in range(3):
                        prefix[p, r, col] = (turned[p, r, 0] * nxt[0, col]
                                             + turned[p, r, 1] * nxt[1, col]
                                             + turned[p, r, 2] * nxt[2, col])  # fmt: skip
    for t in range(total):
        out[b, t] = _lambda_max_upper(
            gram[t, 0], gram[t, 1], gram[t, 2], gram[t, 3], gram[t, 4], gram[t, 5]
        )


@njit(cache=True, parallel=True, error_model="numpy")
def vertex_norm_bounds(position_columns, axes, revolute, tool, positions, rotations, options,
                       counts, out):  # fmt: skip
    """Certified ``||J(w)||^2`` into ``out`` (B, K) for B boxes (module docstring).

    ``options`` (m, B, 3, 2): joint ``i``'s ``counts[i]`` options per box, ``(cos, sin)`` of
    a revolute joint or ``(q, 0)`` of a prismatic one; tuples are enumerated with joint 0 as the
    most significant digit, ``K = Π counts``."""
    for b in prange(out.shape[0]):
        _box(b, position_columns, axes, revolute, tool, positions, rotations, options, counts,
             out)  # fmt: skip


@njit(cache=True, error_model="numpy")
def vertex_norm_bounds_serial(position_columns, axes, revolute, tool, positions, rotations,
                              options, counts, out):  # fmt: skip
    """:func:`vertex_norm_bounds` on the calling thread: for the small batches of a search's
    levels, where waking the worker threads costs more than the work (and a loaded machine
    may not schedule them for milliseconds)."""
    for b in range(out.shape[0]):
        _box(b, position_columns, axes, revolute, tool, positions, rotations, options, counts,
             out)  # fmt: skip


# Signals wait for these kernels (see qverify.kernels.signals_held).
vertex_norm_bounds = signals_held(vertex_norm_bounds)
vertex_norm_bounds_serial = signals_held(vertex_norm_bounds_serial)
