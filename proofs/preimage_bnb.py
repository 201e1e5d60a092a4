"""Full rank and joint limits along the motion, by a branch and bound over the certified
error set's preimage in space-time (issue 17 item 3).

The RMRC certificate keeps ``V <= c`` along the motion from every start of the envelope
(``c`` the envelope's level, as in :func:`qverify.proofs.sublevel_tube.task_error_bound`), so
at every time ``t`` the pose error to the desired pose ``x_d(t)`` satisfies

.. math:: W(q, t) = 2 (1 - |η~|) + |p~|² / 2 <= ℓ = c / α

(``V = α (2 (1 − η~) + |p~|²/2) + |v~|²/2`` of the RMRC, Eq. (53)–(55) of Campa & Camarillo
(2008); ``|η~| >= η~`` on any sheet of the lift, so the set below is a superset whatever the
sheet). Let ``A = {(t, q) : t ∈ [t_0, t_1], W(q, t) <= ℓ}`` (``x_d`` rests at its last pose
after ``t_1``, so every later slice equals the slice at ``t_1``).

**Moving frame.** The desired pose moves, so the cells are boxes in ``(t, δ)`` with
``q = q_r(t) + δ``: ``q_r`` is a continuous reference (inverse kinematics of ``x_d`` on the
branch of ``start_q`` at ``2^b + 1`` equal time steps, joined by straight lines, ``q_r(t_0) =
start_q``; any continuous ``q_r`` keeps the proof sound, a close one keeps it cheap).
``(t, q) ↦ (t, q − q_r(t))`` is a homeomorphism, so the connectivity argument below holds in
either coordinates. The box ``[t_0, t_1] × [−reach, reach]^n`` is split in halves, one
coordinate at a time (a cell first in time until it lies within one step of ``q_r``). On a
cell, ``q = c + δ + q_r' s`` with ``|δ_j| <= h_j``, ``|s| <= τ`` (``c = q_r(t_m) + δ_c``,
``t = t_m + s``), so joint ``j`` ranges over ``c_j ± H_j``, ``H_j = h_j + |q_r'_j| τ``. Every
leaf cell is

* *excluded*: a proved lower bound of ``W`` on the cell exceeds ``ℓ`` (no point of ``A``);
* *good*: a proved lower bound of ``σ_min(J)`` on the cell is at least the margin, the joint
  ranges ``c ± H`` lie inside the joint limits, and the cell does not touch a face of the
  ``δ`` box;
* *bad*: neither, at the smallest cell size.

**Bounds local to each cell** (revolute joints; ``z_j``, ``o_j`` the world axis and origin of
joint ``j`` at ``c``, ``r_j = p − o_j``, ``v_j = z_j × r_j``):

* *Position.* ``p(c + Δ) = p(c) + J_p(c) Δ + R`` with ``|R| <= ½ Σ_jk λ_max(j,k) H_j H_k``
  (``∂_j ∂_k p = z_j × (z_k × r_k)`` for ``j <= k``, so ``|∂_j∂_k p| <= |r_max(j,k)|``;
  ``λ_m = |r_m(c)| + Σ_{k>m} Λ_k H_k >= |r_m|`` on the cell, ``Λ`` the proved lever arms of
  :func:`qverify.proofs.full_rank.lever_arm_bounds`), and ``p_d(t_m + s) = p_d + p_d' s +
  R_d``, ``|R_d| <= ½ a s²`` (``a = |Δp| s''_max``, the closed-form peak ``|p_d''|`` of the
  segments the interval meets; ``p_d`` is C¹ and piecewise C²). With ``a = p(c) − p_d(t_m)``,
  every point of the cell has ``|p~| >= â·(p − p_d) >= |a| − Σ_j |â·v_j| h_j
  − |â·(J_p q_r' − p_d')| τ − |R| − ½ a τ²``: the first-order motion along the path cancels.
* *Orientation.* ``ξ(q) = Π_i (ξ_origin_i ⊗ [cos(q_i/2), sin(q_i/2) a_i])`` (Section 3.1),
  ``∂_j ξ = ½ [0, z_j] ⊗ ξ`` and every second partial has norm ``¼`` (remainder at most
  ``(Σ_j H_j)²/8``); ``ξ_d' = ½ [0, w_d] ⊗ ξ_d`` and ``|ξ_d''| <= ½|w_d'| + ¼|w_d|²``
  (``w_d = angle · s' · u`` on a geodesic segment). With ``g_j = ⟨ξ_d, ∂_jξ(c)⟩``,
  ``|η~| = |⟨ξ_d(t), ξ(q)⟩| <= |⟨ξ_d, ξ(c)⟩| + Σ_j |g_j| h_j + |Σ_j g_j q_r'_j + ⟨ξ_d', ξ(c)⟩| τ
  + |ξ_d'| τ ΣH / 2 + (1 + |ξ_d'| τ) (ΣH)² / 8 + ½ κ τ²`` with ``κ`` bounding
  ``|⟨ξ_d'', ξ⟩|``: ``|ξ_d''|``, or, since ``ξ_d'' = ½ [0, w_d'] ⊗ ξ_d − ¼ |w_d|² ξ_d`` and the
  first part is orthogonal to ``ξ_d``, ``¼ |w_d|² + ½ |w_d'| sqrt(1 − η_low²)`` where the same
  expansion (with ``|ξ_d''|``) gives ``|η~| >= η_low > 0`` on the cell.
* *σ_min* (on the joint ranges ``c ± H``). ``σ_min(J)`` does not depend on a revolute first
  joint (it turns every column by one rotation) nor on a revolute last joint whose axis
  passes through the tool point (no column moves), so those ``H`` are set to zero. Weyl:
  ``σ_min(J(c + Δ)) >= σ_min(J(c)) − ‖Σ_k ∂_kJ(c) Δ_k‖_F − ½ sup ‖d²J[Δ, Δ]‖_F`` with
  ``‖Σ_k ∂_kJ Δ_k‖_F² <= Σ_kl |⟨∂_kJ, ∂_lJ⟩| H_k H_l`` and column ``i`` of ``d²J[Δ,Δ]`` at
  most ``(Σ_kl λ_max(i,k,l) H_k H_l, (Σ_{k<i} H_k)²)`` in its linear and angular parts
  (``∂_k col_i = [z_k × v_i; z_k × z_i]`` for ``k <= i``, ``[z_i × (z_k × r_k); 0]`` after,
  and each second partial is a double cross product of unit axes with one ``r``).

Round-off: the bounds are evaluated in floating point at the centre; the half-widths are
widened by ``1e-12 (1 + |c|)`` and the tests carry an absolute ``1e-9`` slack, far above the
relative ``1e-15`` error of a six-joint forward kinematics.

**Connectivity** (why only the cells joined to the start count). Cells are closed; two cells
are adjacent when they intersect. Let ``N`` be the union of the non-excluded leaves (it holds
``A``) and ``C`` the union of those joined to the leaves that contain ``(t_0, start_q)``
through adjacent non-excluded leaves. ``C`` is closed and also open in ``N`` (a leaf outside
``C`` meets no leaf of ``C``); in ``(t, δ)`` the start is ``(t_0, 0)``. The starts of the
envelope are the connected set of configurations reached from ``start_q`` by continuation
inside the envelope's error, which lies inside the slice ``t = t_0`` of ``A`` and contains
``start_q``, so they lie in ``C``.
Suppose every leaf of ``C`` is good. Along a motion ``q(t)`` (continuous), let ``s`` be the
supremum of the times up to which ``(min(t, t_1), q(t)) ∈ C``. ``C`` is closed, so
``(min(s, t_1), q(s)) ∈ C``, where ``σ_min >= margin > 0`` (so, by continuity, ``J`` is full
rank a little beyond ``s``) and the joints are inside their limits. The certificate then keeps
``V <= c`` a little beyond ``s``, so the curve stays in ``A ⊂ N``; it is connected and meets
``C``, which is open and closed in ``N``, so it stays in ``C`` beyond ``s``: a contradiction
unless ``s = ∞``. Hence along every motion from the envelope ``σ_min(J) >= margin`` (indeed
``>=`` the smallest proved cell bound of ``C``) and the joints stay inside their limits, for
all time. A non-excluded cell touching a face of the ``δ`` box is never good, so ``C`` cannot
reach past the searched box unnoticed.

**Search order.** Cells are refined breadth-first; after each doubling of the cell count a
flood from the start drops the open cells no longer joined to it (unclassified cells count as
non-excluded, so this only removes cells that cannot matter), and the search stops as soon as
a bad cell is joined to the start.

Assumptions: an RMRC pose task with a square ``J`` (six revolute joints), slerp or
angle-axis interpolation (closed-form peak speeds, :meth:`Trajectory.segment_extents`), the
envelope inside the certified level (``V(0) <= c``). The peak accelerations of the time laws
are read from ``trajectory.time_laws`` (``segment_extents`` gives only the peak speeds).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from numba import njit

__all__ = ["PreimageResult", "envelope_level", "preimage_bnb", "largest_closing_scale"]

_K = 30  # lattice bits per coordinate: a cell's faces are integers in [0, 2^30]
_SIDE = 1 << _K
_TIME_BITS = 15  # time centres are precomputed on a 2^15 grid: time depth <= 14
_SLACK = 1e-9

EXCLUDED, GOOD, BAD, SPLIT, UNCLASSIFIED = 0, 1, 2, 3, 4


@dataclass(frozen=True)
class PreimageResult:
    """What the branch and bound over the preimage gives."""

    proved: bool
    status: str  # "pass", "fail" or "inconclusive" (proofs/status.py)
    level: float  # ℓ = c / α, the bound on W = 2(1 − |η~|) + |p~|²/2
    margin: float
    sigma_lower_bound: float  # proved on the connected component, when proved
    cells: int  # leaves of the partition
    component_cells: int  # non-excluded leaves joined to the start
    bad_cells: int  # bad leaves in that component
    seconds: float
    reason: str = ""
    worst_cell: dict | None = None  # the bad cell of the component closest to the start
    leaves: dict | None = field(default=None, repr=False)  # lattice boxes, for tests

    def as_dict(self) -> dict:
        return {
            "proved": self.proved,
            "status": self.status,
            "error_level": self.level,
            "min_singularity_margin": self.margin,
            "sigma_min_lower_bound": self.sigma_lower_bound,
            "cells": self.cells,
            "component_cells": self.component_cells,
            "bad_cells": self.bad_cells,
            "seconds": self.seconds,
            "reason": self.reason,
            "worst_cell": self.worst_cell,
        }


def envelope_level(alpha: float, envelope, scale: float = 1.0) -> float:
    """``c`` of the envelope scaled by ``scale``: ``α (2 − 2 cos(θ/2) + P²/2) + v²/2``, the
    RMRC's ``V`` at the worst start (as :func:`qverify.proofs.sublevel_tube.task_error_bound`)."""
    theta = min(envelope.orientation_rad * scale, 2 * math.pi)
    position = envelope.position_m * scale
    return alpha * (2.0 - 2.0 * math.cos(theta / 2.0) + 0.5 * position**2) \
        + 0.5 * (envelope.velocity * scale) ** 2


# ----------------------------------------------------------------------------- kernels
@njit(cache=True)
def _qmul(a, b, out):
    out[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3]
    out[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2]
    out[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1]
    out[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]


@njit(cache=True)
def _rotate(xi, v, out):
    w, x, y, z = xi[0], xi[1], xi[2], xi[3]
    tx = 2.0 * (y * v[2] - z * v[1])
    ty = 2.0 * (z * v[0] - x * v[2])
    tz = 2.0 * (x * v[1] - y * v[0])
    out[0] = v[0] + w * tx + (y * tz - z * ty)
    out[1] = v[1] + w * ty + (z * tx - x * tz)
    out[2] = v[2] + w * tz + (x * ty - y * tx)


@njit(cache=True)
def _cross(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit(cache=True)
def _fk(q, op, oq, ax, tp, tq, origins, axes, p, xi):
    """Joint origins and world axes, tool position and quaternion (as
    ``SerialChain.frame_poses``, revolute joints)."""
    n = q.shape[0]
    p[:] = 0.0
    xi[0], xi[1], xi[2], xi[3] = 1.0, 0.0, 0.0, 0.0
    tmp3 = np.empty(3)
    tmp4 = np.empty(4)
    e = np.empty(4)
    for i in range(n):
        _rotate(xi, op[i], tmp3)
        p += tmp3
        _qmul(xi, oq[i], tmp4)
        xi[:] = tmp4
        _rotate(xi, ax[i], tmp3)
        axes[i] = tmp3
        origins[i] = p
        s = math.sin(0.5 * q[i])
        e[0], e[1], e[2], e[3] = math.cos(0.5 * q[i]), s * ax[i, 0], s * ax[i, 1], s * ax[i, 2]
        _qmul(xi, e, tmp4)
        xi[:] = tmp4
    _rotate(xi, tp, tmp3)
    p += tmp3
    _qmul(xi, tq, tmp4)
    xi[:] = tmp4


@njit(cache=True)
def _jacobian_parts(origins, axes, p, jac, levers, columns_v):
    n = origins.shape[0]
    r = np.empty(3)
    v = np.empty(3)
    for i in range(n):
        r[:] = p - origins[i]
        levers[i] = math.sqrt(r[0] ** 2 + r[1] ** 2 + r[2] ** 2)
        _cross(axes[i], r, v)
        columns_v[i] = v
        jac[0:3, i] = v
        jac[3:6, i] = axes[i]


@njit(cache=True)
def _dj(origins, axes, p, columns_v, k, out):
    """``∂J/∂q_k`` (6 × n) at the configuration (module docstring)."""
    n = origins.shape[0]
    out[:, :] = 0.0
    t = np.empty(3)
    u = np.empty(3)
    rk = p - origins[k]
    zk_rk = np.empty(3)
    _cross(axes[k], rk, zk_rk)
    for i in range(n):
        if k <= i:
            _cross(axes[k], columns_v[i], t)
            out[0:3, i] = t
            _cross(axes[k], axes[i], u)
            out[3:6, i] = u
        else:
            _cross(axes[i], zk_rk, t)
            out[0:3, i] = t


@njit(cache=True)
def _classify(
    c, h, qdot, t_index, tau, alin, aang, wpeak, wdot, level, margin, active, touches,
    limit_lo, limit_hi,
    op, oq, ax, tp, tq, global_levers, pd, xid, pd_dot, wd, scores, origins, axes, columns_v,
    jac, derivs, work,
):  # fmt: skip
    """Status of one cell (EXCLUDED, GOOD or BAD = undecided) and its σ lower bound;
    ``scores[d]`` ranks the coordinates for the split (joints, then time). The cell is
    ``q = c + δ + qdot s``, ``|δ_j| <= h_j``, ``|s| <= τ`` (the moving frame). ``origins``,
    ``axes``, ``columns_v``, ``jac``, ``derivs``, ``work`` are scratch."""
    n = c.shape[0]
    p = work[0, 0:3]
    xi = work[0, 3:7]
    _fk(c, op, oq, ax, tp, tq, origins, axes, p, xi)
    levers = work[1, 0:n]
    local = work[2, 0:n]
    first_p = work[3, 0:n]
    first_o = work[4, 0:n]
    big = work[7, 0:n]  # H_j = h_j + |qdot_j| τ: the joint's whole range on the cell
    for j in range(n):
        big[j] = h[j] + abs(qdot[j]) * tau
    _jacobian_parts(origins, axes, p, jac, levers, columns_v)
    # Local lever bounds λ_m >= |r_m| on the cell.
    for m in range(n):
        extra = 0.0
        for k in range(m + 1, n):
            extra += global_levers[k] * big[k]
        local[m] = min(levers[m] + extra, global_levers[m])
    # ---------------------------------------------------------------- exclusion
    a0, a1, a2 = p[0] - pd[t_index, 0], p[1] - pd[t_index, 1], p[2] - pd[t_index, 2]
    distance = math.sqrt(a0**2 + a1**2 + a2**2)
    first_p[:] = 0.0
    if distance > 0:
        for j in range(n):
            first_p[j] = abs(a0 * columns_v[j, 0] + a1 * columns_v[j, 1]
                             + a2 * columns_v[j, 2]) / distance * h[j]
    remainder_p = 0.0
    for j in range(n):
        for k in range(n):
            remainder_p += local[max(j, k)] * big[j] * big[k]
    remainder_p *= 0.5
    # The s-coefficient: â·(J_p qdot − p_d').
    time_p = 0.0
    if distance > 0:
        m0, m1, m2 = -pd_dot[t_index, 0], -pd_dot[t_index, 1], -pd_dot[t_index, 2]
        for j in range(n):
            m0 += columns_v[j, 0] * qdot[j]
            m1 += columns_v[j, 1] * qdot[j]
            m2 += columns_v[j, 2] * qdot[j]
        time_p = abs(a0 * m0 + a1 * m1 + a2 * m2) / distance * tau
    position_low = distance - np.sum(first_p) - remainder_p - time_p - 0.5 * alin * tau * tau
    eta = xid[t_index, 0] * xi[0] + xid[t_index, 1] * xi[1] + xid[t_index, 2] * xi[2] \
        + xid[t_index, 3] * xi[3]
    dxi = work[5, 0:4]
    zq = work[5, 4:8]
    sum_h = 0.0
    joint_rate = 0.0
    for j in range(n):
        zq[0], zq[1], zq[2], zq[3] = 0.0, 0.5 * axes[j, 0], 0.5 * axes[j, 1], 0.5 * axes[j, 2]
        _qmul(zq, xi, dxi)
        g = xid[t_index, 0] * dxi[0] + xid[t_index, 1] * dxi[1] + xid[t_index, 2] * dxi[2] \
            + xid[t_index, 3] * dxi[3]
        first_o[j] = abs(g) * h[j]
        joint_rate += g * qdot[j]
        sum_h += big[j]
    # ξ_d(t) = ξ_d + ξ_d' s + R, ξ_d' = ½ [0, w_d] ⊗ ξ_d, |R| <= ½ (½|w_d'| + ¼|w_d|²) τ².
    zq[0], zq[1], zq[2], zq[3] = 0.0, 0.5 * wd[t_index, 0], 0.5 * wd[t_index, 1], \
        0.5 * wd[t_index, 2]
    _qmul(zq, xid[t_index], dxi)
    time_o = abs(dxi[0] * xi[0] + dxi[1] * xi[1] + dxi[2] * xi[2] + dxi[3] * xi[3]
                 + joint_rate) * tau
    speed_xi = math.sqrt(dxi[0] ** 2 + dxi[1] ** 2 + dxi[2] ** 2 + dxi[3] ** 2)
    spread = np.sum(first_o) + time_o + 0.5 * speed_xi * tau * sum_h \
        + (1.0 + speed_xi * tau) * 0.125 * sum_h * sum_h
    # ⟨ξ_d'', ξ⟩ = ½ ⟨[0, w_d'] ⊗ ξ_d, ξ⟩ − ¼ |w_d|² ⟨ξ_d, ξ⟩, and [0, w_d'] ⊗ ξ_d is
    # orthogonal to ξ_d: its part is at most |w_d'| sqrt(1 − ⟨ξ_d, ξ⟩²) <= |w_d'| sqrt(1 − η_low²)
    # with η_low a lower bound of |η~| on the cell (from the cruder bound aang).
    eta_low = abs(eta) - spread - 0.5 * aang * tau * tau
    curvature = aang
    if eta_low > 0.0:
        curvature = min(aang, 0.25 * wpeak * wpeak
                        + 0.5 * wdot * math.sqrt(max(1.0 - eta_low * eta_low, 0.0)))
    eta_high = min(abs(eta) + spread + 0.5 * curvature * tau * tau, 1.0)
    w_low = 2.0 * (1.0 - eta_high) + 0.5 * max(position_low, 0.0) ** 2
    w_centre = 2.0 * (1.0 - min(abs(eta), 1.0)) + 0.5 * distance**2
    if w_low > level + _SLACK:
        return EXCLUDED, 0.0, False
    # ---------------------------------------------------------------- σ_min
    # σ_min² = λ_min(JᵀJ); its round-off (~1e-15 ‖J‖²) is far inside _SLACK for σ > 1e-5.
    sigma_centre = math.sqrt(max(np.linalg.eigvalsh(jac.T @ jac)[0], 0.0))
    ha = work[6, 0:n]
    for k in range(n):
        ha[k] = big[k] * active[k]
    for k in range(n):
        if active[k] > 0:
            _dj(origins, axes, p, columns_v, k, derivs[k])
        else:
            derivs[k, :, :] = 0.0
    quad = 0.0
    for k in range(n):
        if active[k] == 0:
            continue
        for m in range(n):
            if active[m] == 0:
                continue
            quad += abs(np.sum(derivs[k] * derivs[m])) * ha[k] * ha[m]
    first_sigma = math.sqrt(quad)
    second_sq = 0.0
    for i in range(n):
        lin = 0.0
        for k in range(n):
            for m in range(n):
                lin += local[max(i, max(k, m))] * ha[k] * ha[m]
        ang = 0.0
        for k in range(i):
            ang += ha[k]
        second_sq += lin * lin + ang**4
    sigma_low = sigma_centre - first_sigma - 0.5 * math.sqrt(second_sq) - _SLACK
    inside = True
    for j in range(n):
        if c[j] - big[j] < limit_lo[j] or c[j] + big[j] > limit_hi[j]:
            inside = False
    good = sigma_low >= margin and not touches and inside
    # ---------------------------------------------------------------- split scores
    excl_gap = max(level - w_low, 1e-300)
    sig_gap = max(margin - sigma_low, 1e-300)
    can_exclude = w_centre > level
    centre_inside = True
    for j in range(n):
        if c[j] < limit_lo[j] or c[j] > limit_hi[j]:
            centre_inside = False
    can_good = sigma_centre > margin and not touches and centre_inside
    for d in range(n):
        e = (distance * (first_p[d] + local[0] * h[d] * h[d])
             + 2.0 * (first_o[d] + 0.25 * sum_h * h[d]))
        s = 0.0
        if active[d] > 0:
            s = (math.sqrt(abs(np.sum(derivs[d] * derivs[d]))) + local[0] * h[d]) * h[d]
        score = 0.0
        if can_exclude:
            score += e / excl_gap
        if can_good:
            score += s / sig_gap
        if not can_exclude and not can_good:
            score = e + s
        scores[d] = score
    et = distance * (time_p + alin * tau * tau) + 2.0 * (time_o + curvature * tau * tau)
    st = 0.0
    for k in range(n):
        if active[k] > 0:
            st += math.sqrt(abs(np.sum(derivs[k] * derivs[k]))) * abs(qdot[k]) * tau
    score = 0.0
    if can_exclude:
        score += et / excl_gap
    if can_good:
        score += st / sig_gap
    if not can_exclude and not can_good:
        score = et + st
    scores[n] = score
    if good:
        return GOOD, sigma_low, False
    # A witness: the centre is a point of A where σ_min < margin or a joint is out of limits.
    witness = w_centre <= level and (sigma_centre < margin or not centre_inside)
    return BAD, sigma_low, witness


@njit(cache=True)
def _speed(t0, t1, seg_t0, seg_t1, seg_speed):
    best = 0.0
    for s in range(seg_t0.shape[0]):
        if seg_t0[s] < t1 and seg_t1[s] > t0:
            best = max(best, seg_speed[s])
    return best


@njit(cache=True)
def _refine(
    lo, hi, child, status, sigma, depth, carry, count, queue, head, tail, budget, lower, upper,
    face_lower, face_upper, limit_lo, limit_hi, t_start, t_end, level, margin, active, op, oq,
    ax, tp, tq, global_levers, pd, xid, pd_dot, wd, reference, reference_bits, seg_t0, seg_t1,
    seg_lin, seg_ang, seg_w, seg_wdot, max_depth, witness_depth,
):  # fmt: skip
    """Breadth-first branch and bound: classify the unclassified leaves ``queue[head:tail]``
    in turn, splitting each undecided one and queueing its halves, until the queue is empty
    or ``budget`` nodes exist. The joint coordinates are ``δ = q − q_r(t)``, ``q_r`` the
    piecewise-linear ``reference`` on ``2^reference_bits`` equal time steps; a cell wider in
    time than one step is split in time first. Returns ``(count, head, tail)``."""
    n = lower.shape[0]
    dims = n + 1
    capacity = lo.shape[0]
    c = np.empty(n)
    h = np.empty(n)
    scores = np.empty(dims)
    origins = np.empty((n, 3))
    axes = np.empty((n, 3))
    jac = np.empty((6, n))
    derivs = np.zeros((n, 6, n))
    columns_v = np.empty((n, 3))
    work = np.zeros((8, max(n, 8)))
    span = upper - lower
    t_span = t_end - t_start
    time_shift = _K - _TIME_BITS
    step_shift = _K - reference_bits
    steps = 1 << reference_bits
    qc = np.empty(n)
    qdot = np.empty(n)
    while head < tail and count + 2 <= min(budget, capacity):
        node = queue[head]
        head += 1
        touches = False
        for d in range(n):
            a = lower[d] + span[d] * (lo[node, d] / _SIDE)
            b = lower[d] + span[d] * (hi[node, d] / _SIDE)
            c[d] = 0.5 * (a + b)
            h[d] = 0.5 * (b - a) + 1e-12 * (1.0 + abs(c[d]))
            if (lo[node, d] == 0 and face_lower[d]) or (hi[node, d] == _SIDE and face_upper[d]):
                touches = True
        ta = t_start + t_span * (lo[node, n] / _SIDE)
        tb = t_start + t_span * (hi[node, n] / _SIDE)
        mid = (lo[node, n] + hi[node, n]) // 2
        t_index = mid >> time_shift
        tau = 0.5 * (tb - ta) + 1e-12 * (1.0 + abs(tb))
        alin = _speed(ta, tb, seg_t0, seg_t1, seg_lin)
        aang = _speed(ta, tb, seg_t0, seg_t1, seg_ang)
        wpeak = _speed(ta, tb, seg_t0, seg_t1, seg_w)
        wdot = _speed(ta, tb, seg_t0, seg_t1, seg_wdot)
        piece = lo[node, n] >> step_shift
        if piece != (hi[node, n] - 1) >> step_shift:  # spans two steps of q_r: split in t
            state, bound, witness = BAD, 0.0, False
            scores[:] = 0.0
            scores[n] = 1.0
        else:
            duration = t_span / steps
            fraction = ((ta + tb) * 0.5 - (t_start + piece * duration)) / duration \
                if duration > 0 else 0.0
            for d in range(n):
                qdot[d] = (reference[piece + 1, d] - reference[piece, d]) / duration \
                    if duration > 0 else 0.0
                qc[d] = reference[piece, d] + fraction * (reference[piece + 1, d]
                                                          - reference[piece, d]) + c[d]
                h[d] += 1e-12 * (1.0 + abs(qc[d]))
            state, bound, witness = _classify(qc, h, qdot, t_index, tau, alin, aang, wpeak, wdot,
                                     level, margin,
                                     active, touches, limit_lo, limit_hi, op, oq, ax, tp, tq,
                                     global_levers, pd, xid, pd_dot, wd, scores, origins,
                                     axes, columns_v, jac, derivs, work)
        sigma[node] = bound
        # The centre of a witness cell is a bad point of A; it lies on the face its halves
        # share, so both halves carry it on.
        witness = state == BAD and (witness or carry[node])
        if state != BAD or depth[node] >= max_depth or (
            witness and depth[node] >= witness_depth
        ):
            status[node] = state
            continue
        # Split the best-scoring coordinate that can still be halved.
        best = -1
        best_score = -1.0
        for d in range(dims):
            width = hi[node, d] - lo[node, d]
            if width < 2 or (d == n and width <= (1 << (time_shift + 1))):
                continue
            if scores[d] > best_score:
                best_score = scores[d]
                best = d
        if best < 0:
            status[node] = BAD
            continue
        middle = (lo[node, best] + hi[node, best]) // 2
        for k in range(2):
            new = count + k
            lo[new, :] = lo[node, :]
            hi[new, :] = hi[node, :]
            depth[new] = depth[node] + 1
            if k == 0:
                hi[new, best] = middle
            else:
                lo[new, best] = middle
            status[new] = UNCLASSIFIED
            carry[new] = witness
            if witness and head >= 2:  # dive on a witness first (the slots before head)
                head -= 1
                queue[head] = new
            else:
                queue[tail] = new
                tail += 1
        child[node] = count
        status[node] = SPLIT
        count += 2
    return count, head, tail


@njit(cache=True)
def _enqueue_meeting(box_lo, box_hi, lo, hi, child, status, reached, queue, tail, walk):
    """Append to ``queue`` every non-excluded leaf not yet ``reached`` that meets the closed
    box ``box_lo..box_hi`` (a walk down the tree from the root); returns the new tail."""
    dims = lo.shape[1]
    walk[0] = 0
    depth = 1
    while depth > 0:
        depth -= 1
        node = walk[depth]
        meets = True
        for d in range(dims):
            if lo[node, d] > box_hi[d] or hi[node, d] < box_lo[d]:
                meets = False
                break
        if not meets:
            continue
        if status[node] == SPLIT:
            walk[depth] = child[node]
            walk[depth + 1] = child[node] + 1
            depth += 2
        elif status[node] != EXCLUDED and not reached[node]:
            reached[node] = True
            queue[tail] = node
            tail += 1
    return tail


@njit(cache=True)
def _flood(lo, hi, child, status, count, seed_lo, seed_hi):
    """Leaves joined to the seed box through intersecting non-excluded leaves (closed
    boxes). Returns a mask over the nodes."""
    reached = np.zeros(count, dtype=np.bool_)
    queue = np.empty(count, dtype=np.int32)
    walk = np.empty(4096, dtype=np.int32)
    # Seeds: the leaves meeting the seed box; then breadth first through meeting leaves.
    tail = _enqueue_meeting(seed_lo, seed_hi, lo, hi, child, status, reached, queue, 0, walk)
    head = 0
    while head < tail:
        leaf = queue[head]
        head += 1
        tail = _enqueue_meeting(lo[leaf], hi[leaf], lo, hi, child, status, reached, queue,
                                tail, walk)  # fmt: skip
    return reached


# ----------------------------------------------------------------------------- API
def _chain_arrays(chain):
    ops = np.ascontiguousarray(np.stack([j.origin_position for j in chain.joints]), float)
    oqs = np.ascontiguousarray(np.stack([j.origin_quaternion for j in chain.joints]), float)
    axes = np.ascontiguousarray(np.stack([j.axis for j in chain.joints]), float)
    return ops, oqs, axes, np.asarray(chain.tool_position, float), \
        np.asarray(chain.tool_quaternion, float)


def preimage_bnb(
    chain,
    trajectory,
    start_q,
    level: float,
    margin: float,
    *,
    task: str = "pose",
    reach: float = 3.0,
    max_depth: int = 80,
    reference_bits: int = 3,
    witness_depth: int = 21,
    capacity: int = 6_000_000,
    keep_leaves: bool = False,
) -> PreimageResult:
    """Branch and bound of the module docstring for the error level ``ℓ = level`` (``c/α``)
    and the singularity margin ``margin``. The cells' joint coordinates are ``δ = q − q_r(t)``
    in ``[−reach, reach]`` (rad), ``q_r`` on ``2^reference_bits`` time steps; ``max_depth``
    bounds the halvings of a cell, ``capacity`` the cells; an undecided cell whose centre is
    itself a point of the error set with ``σ_min < margin`` (or out of the limits) is left bad
    from ``witness_depth`` halvings on. ``keep_leaves`` returns the leaves'
    lattice boxes (for tests)."""
    from qverify.proofs.full_rank import lever_arm_bounds

    started = time.perf_counter()
    n = chain.dof

    def refuse(reason, status="inconclusive"):
        return PreimageResult(False, status, level, margin, 0.0, 0, 0, 0,
                              time.perf_counter() - started, reason)

    if task != "pose" or n != 6:
        return refuse("only a pose task on a six-joint arm (square J) is covered")
    if not all(j.kind == "revolute" for j in chain.joints):
        return refuse("prismatic joints are not covered by the cell bounds")
    if not (math.isfinite(level) and level > 0):
        raise ValueError(f"level: expected a positive finite c/α, found {level}")
    if not level < 4.0:
        return refuse("the level allows every orientation (c/α >= 4)")
    if not (math.isfinite(margin) and margin > 0):
        raise ValueError(f"margin: expected a positive finite σ_min margin, found {margin}")
    for name, value, low in (("reach", reach, 0.0), ("capacity", capacity, 2),
                             ("max_depth", max_depth, 1)):
        whole = name != "reach"
        if isinstance(value, bool) or not isinstance(value, int | float) or not (
                math.isfinite(value) and value > low) or (whole and value != int(value)):
            kind = "an integer" if whole else "a number"
            raise ValueError(f"{name}: expected {kind} above {low}, found {value!r}")
    capacity, max_depth = int(capacity), int(max_depth)
    extents = trajectory.segment_extents()
    if any(angle is None for *_, angle, _ in extents):
        return refuse("squad has no closed-form angular speed; use slerp or angle_axis")
    start_q = np.asarray(start_q, dtype=float).reshape(n)
    limits_lo = np.asarray(chain.lower_limits, float)
    limits_hi = np.asarray(chain.upper_limits, float)
    if np.any(start_q < limits_lo) or np.any(start_q > limits_hi):
        return refuse("start_q lies outside the joint limits", "fail")
    # The joint coordinates of the cells are δ = q − q_r(t) in [−reach, reach]: a cell on a
    # face of that box is never good, and a good cell lies inside the joint limits.
    lower = np.full(n, -float(reach))
    upper = np.full(n, float(reach))
    face = np.ones(n, dtype=np.bool_)
    ops, oqs, axes, tp, tq = _chain_arrays(chain)
    levers = np.asarray(lever_arm_bounds(chain), float)
    active = np.ones(n)
    active[0] = 0.0  # σ_min does not depend on a revolute first joint
    tool_lever = np.cross(axes[-1], tp)
    if np.all(tool_lever == 0.0):
        active[-1] = 0.0  # the tool point on the last axis: no column moves with it
    t_start, t_end = float(trajectory.start_time), float(trajectory.end_time)
    if not 0 <= reference_bits <= _TIME_BITS - 2:
        raise ValueError(f"reference_bits: expected 0..{_TIME_BITS - 2}, found {reference_bits}")
    if t_end == t_start:
        reference_bits = 0  # a resting x_d: one step, no time splits
    steps = 1 << int(reference_bits)
    grid = t_start + (t_end - t_start) * np.arange((1 << _TIME_BITS) + 1) / (1 << _TIME_BITS)
    desired = trajectory.evaluate(grid)
    pd = np.ascontiguousarray(desired.p, float)
    xid = np.ascontiguousarray(desired.xi, float)
    seg_t0 = np.array([e[0] for e in extents], float)
    seg_t1 = np.array([e[1] for e in extents], float)
    # Peak accelerations of the segments: |p_d''| = |Δp| s'', |w_d'| = angle s'' (a fixed
    # axis per geodesic segment), and the ξ_d'' bound ½|w_d'| + ¼|w_d|².
    accelerations = [float(law.peak_acceleration) for law in trajectory.time_laws]
    seg_lin = np.array([e[2] * a for e, a in zip(extents, accelerations, strict=True)], float)
    seg_ang = np.array([0.5 * e[3] * a + 0.25 * (e[3] * e[4]) ** 2
                        for e, a in zip(extents, accelerations, strict=True)], float)
    seg_w = np.array([e[3] * e[4] for e in extents], float)
    seg_wdot = np.array([e[3] * a for e, a in zip(extents, accelerations, strict=True)], float)
    pd_dot = np.ascontiguousarray(desired.p_dot, float)
    wd = np.ascontiguousarray(desired.w, float)
    span = upper - lower
    # The reference q_r: inverse kinematics of x_d on the branch of start_q at 2^bits + 1
    # times, joined by straight lines (any continuous q_r is sound; a close one is cheap).
    times = t_start + (t_end - t_start) * np.arange(steps + 1) / steps
    if t_end > t_start:
        from qverify.inverse_kinematics import IKError, track_trajectory

        try:
            reference = track_trajectory(chain, start_q, trajectory, times, slice(0, 6))
        except IKError as exc:
            return refuse(f"no reference path: {exc}")
    else:
        reference = np.repeat(start_q[None, :], steps + 1, axis=0)
    reference = np.ascontiguousarray(reference, dtype=float)
    reference[0] = start_q  # δ = 0 is start_q at t_0
    seed_lo = np.concatenate([np.full(n, _SIDE // 2), [0]]).astype(np.int32)
    seed_hi = seed_lo.copy()
    dims = n + 1
    lo = np.zeros((capacity, dims), dtype=np.int32)
    hi = np.zeros((capacity, dims), dtype=np.int32)
    hi[0, :] = _SIDE
    child = np.full(capacity, -1, dtype=np.int32)
    status = np.full(capacity, UNCLASSIFIED, dtype=np.int8)
    sigma = np.zeros(capacity)
    depth = np.zeros(capacity, dtype=np.int16)
    carry = np.zeros(capacity, dtype=np.bool_)
    queue = np.zeros(capacity, dtype=np.int32)
    count, head, tail = 1, 0, 1
    budget = 4096
    while head < tail:
        count, head, tail = _refine(
            lo, hi, child, status, sigma, depth, carry, count, queue, head, tail, budget,
            lower, upper, face, face, limits_lo, limits_hi, t_start, t_end, float(level),
            float(margin), active, ops, oqs, axes, tp, tq, levers, pd, xid, pd_dot, wd,
            reference, int(reference_bits), seg_t0, seg_t1, seg_lin, seg_ang, seg_w,
            seg_wdot, int(max_depth), int(witness_depth),
        )  # fmt: skip
        if head < tail and count + 2 > capacity:
            return refuse(f"more than {capacity} cells: the partition did not finish "
                          f"({tail - head} cells joined to the start still open)")
        # Drop the open cells no longer joined to the start (unclassified cells count as
        # non-excluded, so the component only shrinks as cells are decided).
        reached = _flood(lo, hi, child, status, count, seed_lo, seed_hi)
        if np.any(reached & (status[:count] == BAD)):
            break  # a cell joined to the start is undecided at the smallest size: not proved
        pending = queue[head:tail]
        pending = pending[reached[pending]]
        head, tail = 0, len(pending)
        queue[:tail] = pending
        budget = min(2 * count, capacity)
    reached = _flood(lo, hi, child, status, count, seed_lo, seed_hi)
    leaf = status[:count] != SPLIT
    component = reached & leaf
    bad = component & (status[:count] == BAD)
    cells = int(np.count_nonzero(leaf))
    seconds = time.perf_counter() - started
    leaves = None
    if keep_leaves:
        index = np.flatnonzero(leaf)
        leaves = {
            "lower": lower, "upper": upper, "t_start": t_start, "t_end": t_end,
            "reference_times": times, "reference": reference,
            "lo": lo[index], "hi": hi[index], "status": status[index].copy(),
            "sigma": sigma[index].copy(), "in_component": component[index],
        }  # fmt: skip
    if not np.any(component):
        return PreimageResult(False, "inconclusive", level, margin, 0.0, cells, 0, 0, seconds,
                              "no cell holds the start (start_q outside the error set)",
                              leaves=leaves)
    if np.any(bad):
        index = np.flatnonzero(bad)
        boxes_lo = lo[index, :n] / _SIDE * span + lower
        boxes_hi = hi[index, :n] / _SIDE * span + lower
        centres = 0.5 * (boxes_lo + boxes_hi)
        nearest = int(np.argmin(np.linalg.norm(centres, axis=1)))
        k = index[nearest]
        t_box = t_start + (t_end - t_start) * np.array([lo[k, n], hi[k, n]]) / _SIDE
        t_mid = float(np.mean(t_box))
        q_ref = np.array([np.interp(t_mid, times, reference[:, j]) for j in range(n)])
        worst = {
            "delta_lower": boxes_lo[nearest].tolist(), "delta_upper": boxes_hi[nearest].tolist(),
            "t": t_box.tolist(), "q_centre": (q_ref + centres[nearest]).tolist(),
            "sigma_lower_bound": float(sigma[k]),
            "touches_search_face": bool(np.any(lo[k, :n] == 0) or np.any(hi[k, :n] == _SIDE)),
        }  # fmt: skip
        sigma_at = float(np.linalg.svd(chain.jacobian(q_ref + centres[nearest]),
                                       compute_uv=False)[-1])
        worst["sigma_min_at_centre"] = sigma_at
        return PreimageResult(
            False, "inconclusive", level, margin, 0.0, cells,
            int(np.count_nonzero(component)), int(np.count_nonzero(bad)), seconds,
            f"{int(np.count_nonzero(bad))} cells joined to the start are neither outside the "
            f"error set nor proved σ_min >= {margin:g} inside the limits",
            worst, leaves,
        )  # fmt: skip
    bound = float(np.min(sigma[:count][component]))
    return PreimageResult(True, "pass", level, margin, bound, cells,
                          int(np.count_nonzero(component)), 0, seconds, "", None, leaves)


def largest_closing_scale(chain, trajectory, start_q, alpha, envelope, margin, *,
                          steps: int = 8, **options) -> tuple[float, PreimageResult | None]:
    """Bisection on the envelope's scale ``s ∈ (0, 1]``: the largest ``s`` (to ``2^-steps``)
    for which :func:`preimage_bnb` proves the envelope ``s ×`` (position, angle, velocity),
    with its result (``0.0, None`` when none of the tried scales closes)."""
    low, high, best = 0.0, 1.0, None
    result = preimage_bnb(chain, trajectory, start_q, envelope_level(alpha, envelope) / alpha,
                          margin, **options)
    if result.proved:
        return 1.0, result
    for _ in range(steps):
        middle = 0.5 * (low + high)
        result = preimage_bnb(chain, trajectory, start_q,
                              envelope_level(alpha, envelope, middle) / alpha, margin, **options)
        if result.proved:
            low, best = middle, result
        else:
            high = middle
    return low, best
