"""Tight proved bounds ``kJp >= sup_q ||J_p(q)||_2`` and ``kJo >= sup_q ||J_o(q)||_2`` (51).

The supremum is over the arm's **joint box** (``SerialChain.lower_limits`` / ``upper_limits``;
a revolute joint whose limits are infinite or span 2π or more turns through the full circle).
The bounds enter (59), the full-matrix form of RMRC, and the RAC region through ``kJo``. Every
step of the soundness argument is derived in ``docs/jacobian_bounds.md``; in brief:

**Invariances** (exact, so the search space shrinks at no cost in tightness):

* the first joint never matters: turning it rotates every column of ``J`` by one rotation
  (``||R J|| = ||J||``), and sliding it translates the arm, which changes no column;
* a prismatic joint with only prismatic joints before it never matters (a translation);
* for ``J_p``, a trailing revolute joint whose axis passes through the tool point never
  matters and its column is zero; peeling such joints from the tool end leaves the *wrist
  centre* as the tool point (for the PUMA, joints 4–6 go, and ``J_p`` depends on ``q2, q3``
  only). A distance ``ε`` from the axis left by round-off is charged as ``sqrt(n) ε``;
* for ``J_o``, prismatic joints and the last revolute joint never matter.

**Branch and bound** over the box of the joints left, with a box bound that needs no
Lipschitz constant. Written as ``A_i (a_i × ℓ_i)``, with the cross product taken in joint
``i``'s own frame, column ``i`` of ``J`` depends on every revolute joint ``k`` *affinely*
through ``w_k = (cos q_k, sin q_k)``, and on every prismatic joint affinely through ``q_k``.
So ``J`` extends to a multi-affine function of ``w_k ∈ R^2``, and ``||J||_2`` is convex in each
``w_k`` separately. On a box, the arc ``{w(t): t ∈ [a, b]}`` lies in the triangle with vertices
``w(a)``, ``w(b)`` and ``w((a+b)/2) / cos((b-a)/2)``, and a function convex in each block is
maximised over a product of polytopes at a product of vertices:

    sup_{q ∈ box} ||J(q)||  <=  max over the 3^r 2^s vertex tuples of ||J(w)||

(``r`` revolute, ``s`` prismatic variables); the gap shrinks as the square of the box width.
``λ_max`` of each 3×3 Gram matrix ``J Jᵀ`` is certified by Sylvester's criterion on
``μ I - J Jᵀ`` with forward-error thresholds. Boxes are split until every box bound is within
``tolerance`` of the best configuration evaluated (``lower``: a proved *lower* bound on the
supremum). A relative ``1e-9`` and an absolute ``1e-10 × (arm scale)`` margin cover the
round-off of forming ``J``.

**Axis partition** (``J_o``): ``||J_o||^2 <= Σ_groups ||J_o[group]||^2`` for any partition of
the columns. Consecutive revolute axes (only prismatic joints between them) keep a constant
angle ``θ``, so such a pair contributes exactly ``1 + |cos θ|``; the best partition into pairs
and singletons gives ``√3`` for the PUMA and ``√2`` for the spherical wrist, their true suprema.
``kJo`` is the smaller of this and the branch-and-bound value. The geometric *lever* bound
``||J_p||_F <= sqrt(Σ_i r_i^2)`` (``r_i`` the longest lever of joint ``i``) is kept as a
fallback for ``kJp``.

The **sampled** estimate (dense random sampling within the limits, then local maximisation)
is a lower estimate of the supremum: it is reported next to the bound and never certifies.

Results are cached in-process per arm model, keyed by :func:`chain_geometry_key` (a hash of the
kinematic geometry and the joint limits), so a sweep pays once per process.

**Stored partitions** (across processes). No proved number is ever read back from a file. What a
search leaves on disk (:func:`partition_cache_path`, under ``$QVERIFY_CACHE_DIR``, else
``$XDG_CACHE_HOME/qverify`` or ``~/.cache/qverify``; nothing is stored when it is unwritable) is
the *shape* of its final partition: one split code per box per generation (leaf, or halve at
the midpoint of variable ``v``), replayed from :func:`_initial_boxes` by
:func:`_partition_leaves`. A box is only ever replaced by its two halves, so whatever the file
holds, the replayed leaves partition the joint box by construction; codes that end while boxes
are open, run on after the tree closes, or grow past the search budget are refused. Every
leaf's vertex bound (B), the margins, the fallback comparison and the interval confirmation
are then recomputed exactly as after a search, and the bound is their result: the file only
decides which boxes are evaluated, which affects tightness and time, never soundness (the
bound over any partition is proved). A missing, corrupt or foreign file, or a replay whose
bound exceeds the figure the file records (beyond round-off), means a fresh search, whose
partition replaces the file. ``ProvedNorm.source`` says which ran.
"""

from __future__ import annotations

import base64
import contextlib
import hashlib
import json
import math
import os
import tempfile
import threading
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize

from qverify.errors import ModelError, QverifyError
from qverify.kinematics import SerialChain
from qverify.quaternion import _matrix

Array = NDArray[np.float64]

__all__ = [
    "JacobianBounds",
    "JacobianBoundsError",
    "ProvedNorm",
    "JacobianCertificate",
    "certify_jacobian_bounds",
    "proved_jacobian_bounds",
    "sampled_jacobian_norms",
    "jacobian_bounds",
    "chain_geometry_key",
    "clear_jacobian_bounds_cache",
]

#: Version of the method; part of the cache key.
METHOD_VERSION = "multiaffine-bnb-3-apriori"
#: Default relative tolerance of the branch and bound: it stops when every box bound is within
#: this fraction of the best configuration evaluated.
DEFAULT_TOLERANCE = 0.012
#: Default budget of vertex evaluations per norm (about 0.4 µs each). When it runs out the
#: bound stays proved (the largest box bound left), only looser, and ``converged`` is False.
DEFAULT_MAX_EVALUATIONS = 40_000_000
#: Vertex tuples the interval confirmation evaluates at most per norm (about 5 µs each).
#: Every final box is first tested against the a-priori round-off bound of the float search
#: (:func:`_search_error_bound`, microseconds for all boxes); vertex-by-vertex intervals then
#: go to the boxes that test leaves open and to the boxes with the largest float values (an
#: independent check where the bound is decided). A box confirmed by neither leaves the norm
#: unconfirmed, with the relative slack of the largest such box.
DEFAULT_INTERVAL_BUDGET = 20_000
_RELATIVE_MARGIN = 1e-9
_ABSOLUTE_MARGIN = 1e-10
#: While a norm's search has cost fewer vertex evaluations than this, its tolerance is halved
#: and the search rerun, down to the finest tolerance.
_REFINE_EVALUATIONS = 1_000_000
_FINEST_TOLERANCE = 0.001
_ON_AXIS = 1e-9  # a tool point this close to an axis (relative to the arm scale) is on it
_UNIT_ROUNDOFF = float(np.finfo(float).eps) / 2.0
_CHUNK = 1 << 14  # vertex evaluations per vectorised batch (fits the caches)
_COMPILED_CHUNK = 1 << 20  # vertex evaluations per call of the compiled kernel
_PARALLEL_EVALUATIONS = 1 << 15  # smaller batches run on the calling thread
_MAX_PARTITION_BYTES = 1 << 26  # a stored partition's split codes, decompressed, at most


class JacobianBoundsError(QverifyError, ValueError):
    """A parameter of the Jacobian-bound computation is out of range."""


# ----------------------------------------------------------------------------- results
@dataclass(frozen=True)
class ProvedNorm:
    """A proved bound on ``sup ||J_x(q)||_2`` over the joint box, and how it was obtained.

    ``bound`` is proved; ``lower`` is ``||J_x(q)||`` at the best configuration evaluated, so
    the supremum lies in ``[lower, bound]``. ``method`` is ``zero`` (``J_x ≡ 0`` up to the
    round-off charge), ``exact`` (no joint left after the invariances: the singular values are
    constant), ``branch_and_bound``, ``axis_partition`` or ``lever``. ``variables`` are the
    joints the norm still depends on after the invariances; ``evaluations`` counts vertex
    evaluations.
    """

    bound: float
    lower: float
    method: str
    variables: tuple[str, ...]
    boxes: int
    evaluations: int
    converged: bool
    seconds: float
    #: Whether outward-rounded interval arithmetic confirmed ``bound`` (on every final box of
    #: the branch and bound, or by recomputing the fallback); when it did not, ``bound`` was
    #: raised to what the intervals prove.
    interval_confirmed: bool = False
    interval_leaves: int = 0
    interval_seconds: float = 0.0
    #: Final boxes in all, and ``1 - sqrt(largest float box value not evaluated in intervals)
    #: / bound`` (1 when every box was): how far round-off would have to go to matter there.
    interval_leaves_total: int = 0
    interval_slack: float = 1.0
    #: Final boxes confirmed by the a-priori round-off bound of the float search (their float
    #: value plus ``float_error_bound``, an absolute bound on ``||J||^2``, proved in interval
    #: arithmetic, below ``bound²``) rather than vertex by vertex; the two sets may overlap.
    interval_covered: int = 0
    float_error_bound: float = 0.0
    #: ``search`` (the branch and bound ran in this process) or ``stored_partition`` (the
    #: final boxes were replayed from a stored partition and every bound recomputed on them:
    #: :func:`certify_jacobian_bounds`); the bound is proved the same way in both.
    source: str = "search"

    @property
    def ratio(self) -> float:
        """``bound / lower``: how far the proof can be from the truth (1 when both are 0)."""
        if self.lower > 0:
            return self.bound / self.lower
        return 1.0 if self.bound == 0 else math.inf

    def as_dict(self) -> dict[str, Any]:
        return {
            "bound": self.bound,
            "lower": self.lower,
            "method": self.method,
            "variables": list(self.variables),
            "boxes": self.boxes,
            "evaluations": self.evaluations,
            "converged": self.converged,
            "seconds": self.seconds,
            "interval_confirmed": self.interval_confirmed,
            "interval_leaves": self.interval_leaves,
            "interval_s": self.interval_seconds,
            "interval_leaves_total": self.interval_leaves_total,
            "interval_slack": self.interval_slack,
            "interval_covered": self.interval_covered,
            "float_error_bound": self.float_error_bound,
            "source": self.source,
        }


@dataclass(frozen=True)
class JacobianCertificate:
    """Proved ``kJp`` and ``kJo`` of one arm model, and the cache key they are stored under."""

    kJp: ProvedNorm
    kJo: ProvedNorm
    key: str
    tolerance: float
    seconds: float


@dataclass(frozen=True)
class JacobianBounds:
    """Proved bounds (used in certificates) and sampled estimates (reported only).

    ``kJp_lower`` and ``kJo_lower`` are the norms at the best configurations the proof
    evaluated; ``method`` names the proof of each bound, and ``seconds`` is how long the proof
    took when it was computed (a cached call returns the same numbers at no cost).
    """

    kJp: float
    kJo: float
    kJp_sampled: float
    kJo_sampled: float
    samples: int
    kJp_lower: float = 0.0
    kJo_lower: float = 0.0
    method: str = ""
    seconds: float = 0.0
    #: Both bounds confirmed in outward-rounded interval arithmetic (every final box of each
    #: branch and bound, or the recomputed fallback); boxes so evaluated; seconds it took.
    interval_confirmed: bool = False
    interval_leaves: int = 0
    interval_seconds: float = 0.0

    @property
    def kJp_gap(self) -> float:
        """Relative gap ``(bound - estimate) / bound``."""
        return (self.kJp - self.kJp_sampled) / self.kJp if self.kJp > 0 else 0.0

    @property
    def kJo_gap(self) -> float:
        return (self.kJo - self.kJo_sampled) / self.kJo if self.kJo > 0 else 0.0

    def as_dict(self) -> dict[str, Any]:
        return {
            "kJp": self.kJp,
            "kJo": self.kJo,
            "kJp_sampled": self.kJp_sampled,
            "kJo_sampled": self.kJo_sampled,
            "kJp_gap": self.kJp_gap,
            "kJo_gap": self.kJo_gap,
            "jacobian_samples": self.samples,
            "kJp_lower": self.kJp_lower,
            "kJo_lower": self.kJo_lower,
            "jacobian_bounds_method": self.method,
            "jacobian_bounds_s": self.seconds,
            "interval_confirmed": self.interval_confirmed,
            "interval_leaves": self.interval_leaves,
            "interval_s": self.interval_seconds,
        }


# ------------------------------------------------------------------------ joint box
def _joint_box(chain: SerialChain, within_limits: bool = True) -> tuple[Array, Array]:
    """The box the bounds hold on: the limits, and the full circle ``[-π, π]`` for a revolute
    joint whose limits are infinite or span ``2π`` or more (``J`` is 2π-periodic in it). With
    ``within_limits=False`` every revolute joint turns through the full circle (prismatic
    joints keep their limits: nothing bounds ``J_p`` otherwise)."""
    lower = np.array(chain.lower_limits, dtype=float)
    upper = np.array(chain.upper_limits, dtype=float)
    revolute = chain.revolute_mask
    full = revolute & (~np.isfinite(lower) | ~np.isfinite(upper) | (upper - lower >= 2 * np.pi))
    if not within_limits:
        full = revolute.copy()
    lower[full], upper[full] = -np.pi, np.pi
    return lower, upper


def _arm_scale(chain: SerialChain) -> float:
    """An upper bound on every lever ``|p - o_i|``: the fixed offsets plus prismatic travel."""
    scale = sum(float(np.linalg.norm(j.origin_position)) for j in chain.joints)
    scale += float(np.linalg.norm(chain.tool_position))
    for joint in chain.joints:
        if joint.kind == "prismatic":
            travel = max(abs(joint.lower), abs(joint.upper))
            scale += travel if np.isfinite(travel) else 0.0
    return scale


def chain_geometry_key(chain: SerialChain) -> str:
    """SHA-256 (hex) of everything ``J(q)`` and the joint box depend on: the joint kinds,
    origins, axes and limits and the tool transform, plus :data:`METHOD_VERSION`. Names,
    inertias and gravity do not enter."""
    digest = hashlib.sha256(METHOD_VERSION.encode())
    for joint in chain.joints:
        digest.update(joint.kind.encode())
        for value in (joint.origin_position, joint.origin_quaternion, joint.axis):
            digest.update(np.ascontiguousarray(value, dtype=np.float64).tobytes())
        digest.update(np.array([joint.lower, joint.upper], dtype=np.float64).tobytes())
    digest.update(np.ascontiguousarray(chain.tool_position, dtype=np.float64).tobytes())
    digest.update(np.ascontiguousarray(chain.tool_quaternion, dtype=np.float64).tobytes())
    return digest.hexdigest()


# ------------------------------------------------------------------ reduced problem
@dataclass
class _Problem:
    """``||J_x||`` of a (reduced) chain as a function of its variable joints.

    Joints ``0..m-1`` of the chain, with the tool point ``tool`` in link frame ``L_{m-1}``.
    ``variable[i]`` marks the joints searched over (box ``lower..upper``); the others are held
    at ``fixed[i]``, as the invariances allow. ``columns`` is ``"p"`` (``J_p``) or ``"o"``
    (``J_o``). ``weight[i]`` is the lever joint ``i`` swings; it only steers the splitting.
    ``margin`` is added to the final bound (the charge for tool points on an axis up to
    round-off); ``scale`` sets the absolute round-off margin.
    """

    rotations: Array  # (m, 3, 3) joint-origin rotations
    positions: Array  # (m, 3) joint-origin positions
    axes: Array  # (m, 3) unit axes in the joint frames
    revolute: NDArray[np.bool_]
    tool: Array
    columns: str
    variable: NDArray[np.bool_]
    lower: Array
    upper: Array
    fixed: Array
    weight: Array
    margin: float
    scale: float
    names: tuple[str, ...]
    #: Joint-origin quaternions (wxyz) of the joints kept, for the interval confirmation.
    quaternions: Array = field(default_factory=lambda: np.zeros((0, 4)))
    #: Per peeled joint ``(axis, origin quaternion, origin position, point, projection in the
    #: parent frame)``, and the revolute count the charge is multiplied by (its square root).
    peeled: tuple[tuple[Array, Array, Array, Array, Array], ...] = ()
    charge_count: int = 0

    @property
    def size(self) -> int:
        return len(self.axes)

    @property
    def variables(self) -> NDArray[np.intp]:
        return np.flatnonzero(self.variable)


def _chain_arrays(chain: SerialChain) -> tuple[Array, Array, Array, NDArray[np.bool_]]:
    rotations = np.stack([_matrix(j.origin_quaternion) for j in chain.joints])
    positions = np.stack([j.origin_position for j in chain.joints])
    axes = np.stack([j.axis for j in chain.joints])
    return rotations, positions, axes, chain.revolute_mask


def _position_problem(chain: SerialChain, within_limits: bool = True) -> _Problem:
    """``sup ||J_p||`` reduced by the invariances of the module docstring."""
    rotations, positions, axes, revolute = _chain_arrays(chain)
    lower, upper = _joint_box(chain, within_limits)
    scale = _arm_scale(chain)
    # Peel trailing revolute joints whose axis passes through the tool point.
    m, point, distance = chain.dof, np.array(chain.tool_position, dtype=float), 0.0
    quaternions = np.stack([j.origin_quaternion for j in chain.joints])
    peeled = []
    while m > 0 and revolute[m - 1]:
        axis = axes[m - 1]
        along = float(point @ axis)
        off = float(np.linalg.norm(point - along * axis))
        if off > _ON_AXIS * max(scale, 1.0):
            break
        distance += off
        # The projection on the axis does not move with q_m; express it in L_{m-1}.
        projected = positions[m - 1] + rotations[m - 1] @ (along * axis)
        peeled.append((axis, quaternions[m - 1], positions[m - 1], point, projected))
        point = projected
        m -= 1
    margin = math.sqrt(int(np.count_nonzero(revolute))) * distance
    variable = np.zeros(m, dtype=bool)
    seen_revolute = bool(m > 0 and revolute[0])
    for i in range(1, m):
        # A prismatic joint with no revolute joint before it translates the rest: no effect.
        variable[i] = bool(revolute[i] or seen_revolute)
        seen_revolute = seen_revolute or bool(revolute[i])
    for i in np.flatnonzero(variable):
        if not revolute[i] and not (np.isfinite(lower[i]) and np.isfinite(upper[i])):
            raise ModelError(
                f"joint {chain.joints[i].name!r}: ||J_p|| is unbounded unless this prismatic "
                f"joint has finite limits (found [{lower[i]}, {upper[i]}]); give it lower and "
                "upper limits"
            )
    lengths = [float(np.linalg.norm(positions[i])) for i in range(m)]
    lengths.append(float(np.linalg.norm(point)))
    travel = [
        max(abs(lower[i]), abs(upper[i])) if (variable[i] and not revolute[i]) else 0.0
        for i in range(m)
    ]
    weight = np.array([sum(lengths[i + 1 :]) + sum(travel[i:]) for i in range(m)])
    return _Problem(
        rotations[:m],
        positions[:m],
        axes[:m],
        revolute[:m].copy(),
        point,
        "p",
        variable,
        lower[:m].copy(),
        upper[:m].copy(),
        np.zeros(m),
        np.maximum(weight, 1e-9),
        margin,
        scale,
        tuple(j.name for j in chain.joints[:m]),
        quaternions=quaternions[:m],
        peeled=tuple(peeled),
        charge_count=int(np.count_nonzero(revolute)),
    )


def _orientation_problem(chain: SerialChain, within_limits: bool = True) -> _Problem:
    """``sup ||J_o||`` reduced: only the revolute joints strictly between the first joint and
    the last revolute joint matter."""
    rotations, positions, axes, revolute = _chain_arrays(chain)
    lower, upper = _joint_box(chain, within_limits)
    revolute_indices = np.flatnonzero(revolute)
    m = int(revolute_indices[-1]) + 1 if revolute_indices.size else 0
    variable = np.zeros(m, dtype=bool)
    for i in range(1, m - 1):
        variable[i] = bool(revolute[i])
    downstream = np.array([np.count_nonzero(revolute[i + 1 : m]) for i in range(m)], dtype=float)
    return _Problem(
        rotations[:m],
        positions[:m],
        axes[:m],
        revolute[:m].copy(),
        np.zeros(3),
        "o",
        variable,
        lower[:m].copy(),
        upper[:m].copy(),
        np.zeros(m),
        np.sqrt(np.maximum(downstream, 1e-9)),
        0.0,
        math.sqrt(max(len(revolute_indices), 1)),
        tuple(j.name for j in chain.joints[:m]),
        quaternions=np.stack([j.origin_quaternion for j in chain.joints])[:m]
        if chain.dof
        else np.zeros((0, 4)),
    )


# ------------------------------------------------------------- certified λ_max(3×3)
def _lambda_max_upper(g: list[Array]) -> Array:
    """Certified upper bounds on ``λ_max`` of symmetric 3×3 matrices ``G`` given by their
    entries ``g = [g00, g11, g22, g01, g02, g12]`` (arrays of one shape).

    A candidate ``μ`` from the trigonometric closed form (Smith 1961), raised by ``1e-11 tr G``,
    is certified when ``μ I - G`` passes Sylvester's criterion (all leading minors ``> 0``, so
    ``μ I - G ≻ 0`` and ``λ_max(G) < μ``) with each computed minor above ``64 u`` times the
    sum of the absolute values of its monomials, a bound on its round-off (``u`` = unit
    round-off). Entries that fail are retried with ``1e-8``, ``1e-5`` and ``1e-3 tr G`` (close
    top eigenvalues need more room), then bounded by Gershgorin's theorem, which needs no
    certificate.
    """
    g00, g11, g22, g01, g02, g12 = g
    trace = g00 + g11 + g22
    q = trace / 3.0
    d0, d1, d2 = g00 - q, g11 - q, g22 - q
    p = np.sqrt((d0 * d0 + d1 * d1 + d2 * d2 + 2.0 * (g01 * g01 + g02 * g02 + g12 * g12)) / 6.0)
    safe = np.where(p > 0, p, 1.0)
    b00, b11, b22 = d0 / safe, d1 / safe, d2 / safe
    b01, b02, b12 = g01 / safe, g02 / safe, g12 / safe
    det = (
        b00 * (b11 * b22 - b12 * b12)
        - b01 * (b01 * b22 - b12 * b02)
        + b02 * (b01 * b12 - b11 * b02)
    )
    estimate = q + 2.0 * p * np.cos(np.arccos(np.clip(0.5 * det, -1.0, 1.0)) / 3.0)
    result = np.full(np.shape(g00), np.inf)
    pending = np.ones(np.shape(g00), dtype=bool)
    for slack in (1e-11, 1e-8, 1e-5, 1e-3):
        index = np.nonzero(pending)
        mu = estimate[index] + slack * np.abs(trace[index]) + 1e-300
        ok = _sylvester_positive(
            mu - g00[index], mu - g11[index], mu - g22[index], g01[index], g02[index], g12[index]
        )
        result[tuple(i[ok] for i in index)] = mu[ok]
        pending[tuple(i[ok] for i in index)] = False
        if not pending.any():
            return result
    gershgorin = np.maximum.reduce(
        [
            g00 + np.abs(g01) + np.abs(g02),
            g11 + np.abs(g01) + np.abs(g12),
            g22 + np.abs(g02) + np.abs(g12),
        ]
    ) * (1.0 + 8.0 * _UNIT_ROUNDOFF)
    return np.where(pending, gershgorin, result)


def _sylvester_positive(
    m00: Array, m11: Array, m22: Array, g01: Array, g02: Array, g12: Array
) -> NDArray[np.bool_]:
    """Whether ``M = [[m00, -g01, -g02], [-g01, m11, -g12], [-g02, -g12, m22]]`` is provably
    positive definite: every leading minor exceeds its round-off bound."""
    threshold = 64.0 * _UNIT_ROUNDOFF
    minor2 = m00 * m11 - g01 * g01
    size2 = np.abs(m00 * m11) + g01 * g01
    cofactor0 = m11 * m22 - g12 * g12
    cofactor1 = -g01 * m22 - g12 * g02  # m01 m22 - m12 m02
    cofactor2 = g01 * g12 + m11 * g02  # m01 m12 - m11 m02
    minor3 = m00 * cofactor0 + g01 * cofactor1 - g02 * cofactor2
    size3 = (
        np.abs(m00) * (np.abs(m11 * m22) + g12 * g12)
        + np.abs(g01) * (np.abs(g01 * m22) + np.abs(g12 * g02))
        + np.abs(g02) * (np.abs(g01 * g12) + np.abs(m11 * g02))
    )
    return (m00 > 0) & (minor2 > threshold * size2) & (minor3 > threshold * size3)


# ------------------------------------------------------ multi-affine vertex evaluation
def _skew(a: Array) -> Array:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def _vertex_norms_squared(
    problem: _Problem, options: list[Array], certified: bool = True, gram: bool = False,
    compiled: bool = True,
) -> Array:
    """``||J(w)||_2^2`` at every tuple of options, shape (B, K): certified upper bounds, or
    (``certified=False``) the values by LAPACK, for lower bounds; with ``gram=True``, the
    computed Gram matrices ``J Jᵀ`` themselves, (B, K, 3, 3).

    ``options[i]`` holds joint ``i``'s options for each of B boxes: shape (B, k, 2) of points
    ``w = (c, s)`` standing for ``(cos q, sin q)`` (revolute), or (B, k) of ``q`` (prismatic).
    Tuples are enumerated with joint 0 as the most significant digit.

    Column ``i`` is ``A_i (a_i × ℓ_i)`` (``J_p``, revolute), ``A_i a_i`` (``J_p`` prismatic,
    or ``J_o`` revolute), where ``A_i = M_0 R_1 M_1 ⋯ R_i`` (origin rotations ``R_j``, motions
    ``M(w) v = a(a·v) + c (v - a(a·v)) + s a × v``; the orthogonal left factor ``R_0`` is
    dropped) depends on joints ``< i``, and ``ℓ_i``, the tool point in joint ``i``'s frame, on
    joints ``>= i``: prefix and suffix products are shared across tuples.

    The certified values come from the compiled kernel
    :func:`qverify.kernels.vertex_bounds.vertex_norm_bounds` (the same operations, box by box)
    unless ``compiled=False``: this numpy code is its reference.
    """
    if certified and not gram and compiled:
        return _compiled_vertex_norms_squared(problem, options)
    m = problem.size
    batch = options[0].shape[0]
    counts = [opt.shape[1] for opt in options]
    total = int(np.prod(counts))
    axes, revolute = problem.axes, problem.revolute
    # Suffix pass: ℓ_i (B, S_i, 3), S_i = Π_{j>=i} k_j, and the local column a_i × ℓ_i; with
    # ℓ = M(w) v this is a × ℓ = c (a × v) - s (v - a(a·v)).
    local: list[Array] = [np.zeros((batch, 1, 3))] * m
    if problem.columns == "p":
        ell = np.broadcast_to(problem.tool, (batch, 1, 3))
        for i in range(m - 1, -1, -1):
            a, option = axes[i], options[i]
            k, s = counts[i], ell.shape[1]
            if revolute[i]:
                parallel = ell @ np.outer(a, a)
                perpendicular = ell - parallel
                across = ell @ _skew(a).T
                c = option[:, :, 0][:, :, None, None]
                sn = option[:, :, 1][:, :, None, None]
                if k == 1:
                    c, sn = c[:, 0], sn[:, 0]
                    ell = parallel + c * perpendicular + sn * across
                    local[i] = c * across - sn * perpendicular
                else:
                    moved = parallel[:, None] + c * perpendicular[:, None] + sn * across[:, None]
                    ell = moved.reshape(batch, k * s, 3)
                    turned = c * across[:, None] - sn * perpendicular[:, None]
                    local[i] = turned.reshape(batch, k * s, 3)
            elif k > 1:
                ell = (ell[:, None] + option[:, :, None, None] * a).reshape(batch, k * s, 3)
            else:
                ell = ell + option[:, :, None] * a
            ell = problem.positions[i] + ell @ problem.rotations[i].T
    # Prefix pass, with the Gram matrix J Jᵀ accumulated entry by entry on (B, K).
    entries = [np.zeros((batch, total)) for _ in range(6)]
    prefix = np.broadcast_to(np.eye(3), (batch, 1, 3, 3))
    p_count = 1
    for i in range(m):
        s_count = total // p_count
        a = axes[i]
        components: tuple[Array, ...] | None = None
        if problem.columns == "p" and revolute[i]:
            transposed = np.swapaxes(local[i], 1, 2)  # (B, 3, S)
            components = tuple(
                np.matmul(prefix[:, :, r, :], transposed).reshape(batch, total) for r in range(3)
            )
        elif problem.columns == "p" or revolute[i]:
            column = prefix @ a  # (B, P, 3)
            components = tuple(
                np.repeat(column[:, :, r], s_count, axis=1) if s_count > 1 else column[:, :, r]
                for r in range(3)
            )
        if components is not None:
            x, y, z = components
            entries[0] += x * x
            entries[1] += y * y
            entries[2] += z * z
            entries[3] += x * y
            entries[4] += x * z
            entries[5] += y * z
        if i + 1 < m:
            k = counts[i]
            if revolute[i]:
                outer = prefix @ np.outer(a, a)  # (A a) aᵀ
                cross = prefix @ _skew(a)  # A S(a)
                c = options[i][:, :, 0][:, None, :, None, None]
                sn = options[i][:, :, 1][:, None, :, None, None]
                if k == 1:
                    prefix = outer + c[:, :, 0] * (prefix - outer) + sn[:, :, 0] * cross
                else:
                    turned = (
                        outer[:, :, None]
                        + c * (prefix - outer)[:, :, None]
                        + sn * cross[:, :, None]
                    )
                    prefix = turned.reshape(batch, p_count * k, 3, 3)
            elif k > 1:
                prefix = np.repeat(prefix, k, axis=1)
            p_count *= k
            prefix = prefix @ problem.rotations[i + 1]
    if not certified or gram:
        g00, g11, g22, g01, g02, g12 = entries
        matrix = np.stack([g00, g01, g02, g01, g11, g12, g02, g12, g22], axis=-1)
        if gram:
            return matrix.reshape(*g00.shape, 3, 3)
        return np.linalg.eigvalsh(matrix.reshape(*g00.shape, 3, 3))[..., -1]
    return _lambda_max_upper(entries)


def _compiled_vertex_norms_squared(problem: _Problem, options: list[Array]) -> Array:
    """:func:`_vertex_norms_squared` (certified) by the compiled kernel: the options packed as
    (m, B, 3, 2), ``(cos, sin)`` of a revolute joint, ``(q, 0)`` of a prismatic one."""
    from qverify.kernels import launch_worker_threads
    from qverify.kernels.vertex_bounds import vertex_norm_bounds, vertex_norm_bounds_serial

    m = problem.size
    batch = options[0].shape[0]
    counts = np.array([opt.shape[1] for opt in options], dtype=np.int64)
    kernel = vertex_norm_bounds_serial
    if batch * int(np.prod(counts)) >= _PARALLEL_EVALUATIONS:
        launch_worker_threads()  # numba's threads start with SIGINT/SIGTERM held back
        kernel = vertex_norm_bounds
    packed = np.zeros((m, batch, 3, 2))
    for i, option in enumerate(options):
        if option.ndim == 3:
            packed[i, :, : option.shape[1], :] = option
        else:
            packed[i, :, : option.shape[1], 0] = option
    out = np.empty((batch, int(np.prod(counts))))
    kernel(
        problem.columns == "p", np.ascontiguousarray(problem.axes, dtype=float),
        np.ascontiguousarray(problem.revolute, dtype=np.bool_),
        np.ascontiguousarray(problem.tool, dtype=float),
        np.ascontiguousarray(problem.positions, dtype=float),
        np.ascontiguousarray(problem.rotations, dtype=float), packed, counts, out,
    )  # fmt: skip
    return out


def _options(problem: _Problem, lower: Array, upper: Array, centre: bool) -> list[Array]:
    """Per-joint options for boxes ``lower..upper`` (B, number of variables): the triangle
    ``w(a), w(b), w(m) / cos(h)`` (slightly enlarged) per revolute variable, the two ends per
    prismatic variable, or the box centre (``centre=True``)."""
    batch = lower.shape[0]
    options: list[Array] = []
    column = 0
    for i in range(problem.size):
        if not problem.variable[i]:
            value = problem.fixed[i]
            if problem.revolute[i]:
                options.append(np.broadcast_to([math.cos(value), math.sin(value)], (batch, 1, 2)))
            else:
                options.append(np.full((batch, 1), value))
            continue
        a, b = lower[:, column], upper[:, column]
        column += 1
        middle = 0.5 * (a + b)
        if centre:
            if problem.revolute[i]:
                options.append(np.stack([np.cos(middle), np.sin(middle)], -1)[:, None, :])
            else:
                options.append(middle[:, None])
        elif problem.revolute[i]:
            options.append(_triangle(a, b))
        else:
            options.append(np.stack([a, b], axis=1))
    return options


def _vertex_count(problem: _Problem) -> int:
    return int(np.prod([3 if problem.revolute[i] else 2 for i in problem.variables]))


def _tensor_shape(problem: _Problem) -> list[int]:
    """Options per joint in the tuple enumeration (1 for a fixed joint)."""
    return [
        (3 if problem.revolute[i] else 2) if problem.variable[i] else 1 for i in range(problem.size)
    ]


def _triangle(a: Array, b: Array) -> Array:
    """The triangle ``w(a), w(b), w(m) / cos(h)`` around the arc ``[a, b]``, shape (B, 3, 2);
    moving the apex outwards by a few units of round-off only enlarges it."""
    middle = 0.5 * (a + b)
    apex = (1.0 + 8.0 * _UNIT_ROUNDOFF) / np.cos(0.5 * (b - a))
    return np.stack(
        [
            np.stack([np.cos(a), np.sin(a)], -1),
            np.stack([np.cos(b), np.sin(b)], -1),
            np.stack([np.cos(middle) * apex, np.sin(middle) * apex], -1),
        ],
        axis=1,
    )


def _vertex_values(
    problem: _Problem, lower: Array, upper: Array, split: NDArray[np.intp] | None = None
) -> Array:
    """Certified ``||J(w)||^2`` at every vertex tuple of boxes ``lower..upper``, (B, K).

    With ``split`` (a variable per box), that variable's three options become the points a
    split at its midpoint ``m`` adds: ``w(m)`` and the apexes of ``[a, m]`` and ``[m, b]``; the
    children's other vertices are the parent's (see :func:`_children_values`).
    """
    step = max(1, _COMPILED_CHUNK // _vertex_count(problem))
    values = []
    for start in range(0, lower.shape[0], step):
        low, high = lower[start : start + step], upper[start : start + step]
        options = _options(problem, low, high, False)
        if split is not None:
            chosen = split[start : start + step]
            for column, i in enumerate(problem.variables):
                rows = np.flatnonzero(chosen == column)
                if rows.size == 0:
                    continue
                a, b = low[rows, column], high[rows, column]
                middle = 0.5 * (a + b)
                points = options[i].copy()
                points[rows, 0] = np.stack([np.cos(middle), np.sin(middle)], -1)
                points[rows, 1] = _triangle(a, middle)[:, 2]
                points[rows, 2] = _triangle(middle, b)[:, 2]
                options[i] = points
        values.append(_vertex_norms_squared(problem, options))
    return np.concatenate(values)


def _children_values(
    problem: _Problem, parent: Array, added: Array, split: NDArray[np.intp]
) -> tuple[Array, Array]:
    """Vertex values of the two halves of each box: along the split variable the left half
    has ``(w(a), w(m), apex of [a, m])`` and the right half ``(w(m), w(b), apex of [m, b])``;
    ``w(a)`` and ``w(b)`` come from the parent, the rest from ``added``."""
    shape = _tensor_shape(problem)
    left, right = np.empty_like(parent), np.empty_like(parent)
    for column, i in enumerate(problem.variables):
        rows = np.flatnonzero(split == column)
        if rows.size == 0:
            continue
        old = parent[rows].reshape(rows.size, *shape)
        new = added[rows].reshape(rows.size, *shape)
        axis = i + 1
        pieces_old = [np.take(old, k, axis=axis) for k in (0, 1)]
        pieces_new = [np.take(new, k, axis=axis) for k in (0, 1, 2)]
        left[rows] = np.stack([pieces_old[0], pieces_new[0], pieces_new[1]], axis).reshape(
            rows.size, -1
        )
        right[rows] = np.stack([pieces_new[0], pieces_old[1], pieces_new[2]], axis).reshape(
            rows.size, -1
        )
    return left, right


def _bounds_and_gains(problem: _Problem, values: Array) -> tuple[Array, Array]:
    """Box bounds (the max over each box's vertex tuples) and how much each revolute
    variable's triangle apex raises them (B, number of variables), to steer the splitting."""
    shape = _tensor_shape(problem)
    count = values.shape[0]
    bounds = np.max(values, axis=1)
    tensor = values.reshape(count, *shape)
    gains = np.zeros((count, problem.variables.size))
    for column, i in enumerate(problem.variables):
        if problem.revolute[i]:
            top = np.moveaxis(tensor, i + 1, 1).reshape(count, 3, -1).max(axis=2)
            gains[:, column] = top[:, 2] - np.maximum(top[:, 0], top[:, 1])
    return bounds, gains


def _box_bounds(problem: _Problem, lower: Array, upper: Array) -> tuple[Array, Array]:
    """Upper bounds of ``||J||^2`` over boxes ``lower..upper``, and the apex gains."""
    return _bounds_and_gains(problem, _vertex_values(problem, lower, upper))


def _centre_values(problem: _Problem, lower: Array, upper: Array) -> Array:
    """``||J||^2`` at the centres of boxes ``lower..upper``: configurations in the joint box."""
    values = []
    for start in range(0, lower.shape[0], _CHUNK):
        stop = start + _CHUNK
        options = _options(problem, lower[start:stop], upper[start:stop], True)
        values.append(_vertex_norms_squared(problem, options, certified=False)[:, 0])
    return np.concatenate(values)


# ------------------------------------------------------------------- branch and bound
def _initial_boxes(problem: _Problem) -> tuple[Array, Array]:
    """A grid on which every revolute arc is at most π/2 wide (the triangle apex lies within
    √2 of the origin)."""
    grids = []
    for i in problem.variables:
        a, b = problem.lower[i], problem.upper[i]
        pieces = max(1, math.ceil((b - a) / (np.pi / 2) - 1e-12)) if problem.revolute[i] else 1
        grids.append(np.linspace(a, b, pieces + 1))
    index = np.stack(
        np.meshgrid(*[np.arange(len(g) - 1) for g in grids], indexing="ij"), -1
    ).reshape(-1, len(grids))
    lower = np.stack([g[index[:, k]] for k, g in enumerate(grids)], axis=1)
    upper = np.stack([g[index[:, k] + 1] for k, g in enumerate(grids)], axis=1)
    return lower, upper


def _local_maximum(problem: _Problem, start: Array) -> tuple[float, Array]:
    """``||J||^2`` at a local maximum found from ``start`` within the box (a lower bound), and
    that configuration (of the variable joints)."""
    bounds = [(problem.lower[i], problem.upper[i]) for i in problem.variables]
    low, high = [b[0] for b in bounds], [b[1] for b in bounds]

    def negative(x: Array) -> float:
        point = np.clip(np.asarray(x, dtype=float), low, high)[None, :]
        return -float(_centre_values(problem, point, point)[0])

    found = minimize(negative, start, method="L-BFGS-B", bounds=bounds)
    point = np.clip(np.asarray(found.x, dtype=float), low, high)
    return -negative(point), point


@dataclass
class _Search:
    bound_squared: float
    lower_squared: float
    boxes: int
    evaluations: int
    converged: bool
    ceiling_reached: bool = False
    #: The boxes whose bounds make up ``bound_squared`` (a partition of the box), (N, d) each.
    leaves_lower: Array | None = None
    leaves_upper: Array | None = None
    leaves_values: Array | None = None  # each box's (float) vertex bound of ||J||^2
    #: The split decisions that produced the leaves from :func:`_initial_boxes`, generation by
    #: generation (:func:`_partition_leaves`), and the configuration where ``lower_squared``
    #: was reached (None when it is ``start``'s).
    partition: NDArray[np.uint8] | None = None
    best_point: Array | None = None


def _halve(lower: Array, upper: Array, split: NDArray[np.intp]) -> tuple[Array, Array]:
    """Each box halved along its ``split`` variable: the left halves, then the right ones.
    The search and the replay of a stored partition both split here, so the replay rebuilds
    the search's boxes bit for bit."""
    rows = np.arange(lower.shape[0])
    middle = 0.5 * (lower[rows, split] + upper[rows, split])
    left_upper = upper.copy()
    left_upper[rows, split] = middle
    right_lower = lower.copy()
    right_lower[rows, split] = middle
    return np.concatenate([lower, right_lower]), np.concatenate([left_upper, upper])


def _branch_and_bound(
    problem: _Problem,
    tolerance: float,
    max_evaluations: int,
    ceiling: float = math.inf,
    start: float = 0.0,
) -> _Search:
    """Bound ``sup ||J||^2`` over the variable box by branch and bound.

    The returned bound is the largest box bound over a partition of the box, hence proved
    whatever the stopping rule. Boxes are split (in the variable whose apex raises the bound
    most) until each bound is within ``(1 + tolerance)^2`` of the best value evaluated at a
    configuration, or until ``ceiling`` (another proved bound) is within that tolerance, or
    until ``max_evaluations`` is spent (``converged`` False). ``start`` is a value of
    ``||J||^2`` already reached at a configuration in the box.
    """
    variables = problem.variables
    revolute_dims = problem.revolute[variables]
    weights = problem.weight[variables]
    per_box = _vertex_count(problem)
    lower_box, upper_box = _initial_boxes(problem)
    centres = _centre_values(problem, lower_box, upper_box)
    best, best_point = start, None
    if float(np.max(centres)) > best:
        top = int(np.argmax(centres))
        best, best_point = float(centres[top]), 0.5 * (lower_box[top] + upper_box[top])
    if start == 0.0:
        for index in np.argsort(centres)[-3:]:
            middle = 0.5 * (lower_box[index] + upper_box[index])
            value, point = _local_maximum(problem, middle)
            if value > best:
                best, best_point = value, point
    search = _Search(math.inf, best, 0, 0, False, best_point=best_point)
    if ceiling**2 <= best * (1.0 + tolerance) ** 2:
        search.ceiling_reached = search.converged = True
        return search
    if lower_box.shape[0] * per_box > max_evaluations:
        return search  # bound_squared stays inf: the caller falls back
    values = _vertex_values(problem, lower_box, upper_box)
    search.evaluations = values.size
    finished = 0.0
    closed_lower: list[Array] = []
    closed_upper: list[Array] = []
    closed_values: list[Array] = []
    codes: list[NDArray[np.uint8]] = []  # per generation: 0 a leaf, 1 + v split in variable v

    def leaves(search: _Search, remaining: Array) -> _Search:
        search.leaves_lower = np.concatenate([*closed_lower, lower_box])
        search.leaves_upper = np.concatenate([*closed_upper, upper_box])
        search.leaves_values = np.concatenate([*closed_values, remaining])
        search.partition = np.concatenate(codes)
        return search
    while True:
        target = best * (1.0 + tolerance) ** 2
        search.lower_squared, search.best_point = best, best_point
        if ceiling**2 <= target:
            search.ceiling_reached = search.converged = True
            return search
        bounds, gains = _bounds_and_gains(problem, values)
        search.boxes += lower_box.shape[0]
        done = bounds <= target
        code = np.zeros(lower_box.shape[0], dtype=np.uint8)
        codes.append(code)
        if np.any(done):
            finished = max(finished, float(np.max(bounds[done])))
            closed_lower.append(lower_box[done])
            closed_upper.append(upper_box[done])
            closed_values.append(bounds[done])
        keep = ~done
        lower_box, upper_box, values = lower_box[keep], upper_box[keep], values[keep]
        bounds, gains = bounds[keep], gains[keep]
        if not lower_box.shape[0] or not revolute_dims.any():
            # All done, or prismatic variables only (the vertex bound is then the maximum).
            search.bound_squared = max(finished, float(np.max(bounds, initial=0.0)))
            search.converged = True
            return leaves(search, bounds)
        if search.evaluations + values.size > max_evaluations:
            search.bound_squared = max(finished, float(np.max(bounds)))
            return leaves(search, bounds)
        half = 0.5 * (upper_box - lower_box)
        score = np.where(revolute_dims, weights * (1.0 / np.cos(half) - 1.0), -1.0)
        apex_matters = gains.max(axis=1, keepdims=True) > 0
        score = np.where(apex_matters, np.where(revolute_dims, gains, -1.0), score)
        split = np.argmax(score, axis=1)
        code[~done] = split + 1
        added = _vertex_values(problem, lower_box, upper_box, split)
        search.evaluations += added.size
        left, right = _children_values(problem, values, added, split)
        lower_box, upper_box = _halve(lower_box, upper_box, split)
        values = np.concatenate([left, right])
        centres = _centre_values(problem, lower_box, upper_box)
        if float(np.max(centres)) > best:
            top = int(np.argmax(centres))
            best, best_point = float(centres[top]), 0.5 * (lower_box[top] + upper_box[top])


def _outward(value: float, problem: _Problem) -> float:
    """``value`` plus the round-off margins (relative and absolute) and the reduction charge,
    rounded up."""
    if value == 0.0 and problem.margin == 0.0:
        return 0.0
    bound = value * (1.0 + _RELATIVE_MARGIN) + _ABSOLUTE_MARGIN * max(problem.scale, 1.0)
    return float(np.nextafter(bound + problem.margin, np.inf))


def _prove_norm(
    problem: _Problem,
    tolerance: float,
    max_evaluations: int,
    fallback: tuple[float, str, float],
    interval_budget: int = DEFAULT_INTERVAL_BUDGET,
    stored: Any = None,
) -> tuple[ProvedNorm, dict[str, Any] | None]:
    """The proved bound of one norm: branch and bound, or ``fallback = (bound, method,
    interval bound)`` (another proved bound, and the same bound recomputed in interval
    arithmetic) when that is smaller or the budget ran out. The result is then confirmed in
    outward-rounded interval arithmetic (:func:`_confirm_boxes` on the final boxes), and
    raised to what the intervals prove if they disagree.

    With ``stored`` (a record of a previous run, :func:`_norm_record`), the search is replaced
    by the re-verification of the stored partition (:func:`_reverify_norm`) when that succeeds
    and proves no more than the stored figure (to round-off); otherwise the search runs. Also
    returns the record of the result (None when there was no search to store)."""
    started = time.perf_counter()
    if stored is not None and problem.variables.size and _has_columns(problem):
        try:
            stored_bound = float(stored["bound"])
            outcome = _reverify_norm(problem, stored, tolerance, max_evaluations, fallback)
        except (ValueError, TypeError, KeyError, AttributeError, zlib.error):
            outcome = None  # corrupt, truncated or for another problem: search again
        if outcome is not None:
            proved = _confirm_norm(problem, outcome, fallback, interval_budget, started,
                                   "stored_partition")
            # A looser bound than the stored one (beyond round-off) means the file was not
            # what this code wrote for this problem: search, and store afresh.
            if proved.bound <= stored_bound * (1.0 + _STORED_ROUNDOFF):
                return proved, stored
    outcome = _search_norm(problem, tolerance, max_evaluations, fallback)
    proved = _confirm_norm(problem, outcome, fallback, interval_budget, started, "search")
    return proved, _norm_record(problem, outcome, proved)


def _has_columns(problem: _Problem) -> bool:
    return problem.size > 0 and (problem.columns == "p" or bool(problem.revolute.any()))


@dataclass
class _NormOutcome:
    """A norm's bound before the interval confirmation: the float-proved ``bound`` (margins
    included), ``lower`` and where it was reached (``point``, variable joints), the method, the
    final boxes with their float values, and the search's counts."""

    bound: float
    lower: float
    method: str
    boxes: int
    evaluations: int
    converged: bool
    leaves: tuple[Array, Array]
    leaf_values: Array | None = None
    partition: NDArray[np.uint8] | None = None
    point: Array | None = None


def _search_norm(
    problem: _Problem, tolerance: float, max_evaluations: int, fallback: tuple[float, str, float]
) -> _NormOutcome:
    """The search part of :func:`_prove_norm` (no interval confirmation)."""
    empty = np.zeros((1, 0))
    if not _has_columns(problem):
        return _NormOutcome(_outward(0.0, problem), 0.0, "zero", 0, 0, True, (empty, empty))
    if problem.variables.size == 0:
        vertex = _vertex_norms_squared(problem, _options(problem, empty, empty, False))
        bound = _outward(math.sqrt(max(float(vertex[0, 0]), 0.0)), problem)
        lower = math.sqrt(max(float(_centre_values(problem, empty, empty)[0]), 0.0))
        method = "zero" if bound == 0.0 else "exact"
        if fallback[0] < bound:
            bound, method = fallback[0], fallback[1]
        return _NormOutcome(bound, lower, method, 1, 1, True, (empty, empty))
    search = _branch_and_bound(problem, tolerance, max_evaluations, fallback[0])
    bound_squared, lower_squared = search.bound_squared, search.lower_squared
    point = search.best_point
    boxes, evaluations, converged = search.boxes, search.evaluations, search.converged
    leaves: tuple[Array, Array] = (empty, empty)
    leaf_values, partition = None, None
    if search.leaves_lower is not None and search.leaves_upper is not None:
        leaves = (search.leaves_lower, search.leaves_upper)
        leaf_values, partition = search.leaves_values, search.partition
    rung = tolerance
    # While it is cheap, tighten: a fresh search at half the tolerance (every rung is proved).
    while (
        search.converged
        and not search.ceiling_reached
        and evaluations < _REFINE_EVALUATIONS
        and rung > _FINEST_TOLERANCE
    ):
        rung /= 2.0
        search = _branch_and_bound(
            problem, rung, _REFINE_EVALUATIONS, fallback[0], start=lower_squared
        )
        boxes += search.boxes
        evaluations += search.evaluations
        if search.lower_squared > lower_squared and search.best_point is not None:
            lower_squared, point = search.lower_squared, search.best_point
        if search.converged and search.bound_squared < bound_squared:
            bound_squared = search.bound_squared
            if search.leaves_lower is not None and search.leaves_upper is not None:
                leaves = (search.leaves_lower, search.leaves_upper)
                leaf_values, partition = search.leaves_values, search.partition
    bound = _outward(math.sqrt(bound_squared), problem)
    method = "branch_and_bound"
    if fallback[0] <= bound:  # also when the search stopped at the fallback (bound = inf)
        bound, method = fallback[0], fallback[1]
    lower = math.sqrt(max(lower_squared, 0.0))
    return _NormOutcome(bound, lower, method, boxes, evaluations, converged, leaves,
                        leaf_values, partition, point)


def _confirm_norm(
    problem: _Problem,
    outcome: _NormOutcome,
    fallback: tuple[float, str, float],
    interval_budget: int,
    started: float,
    source: str,
) -> ProvedNorm:
    """The interval confirmation part of :func:`_prove_norm`, the same whether ``outcome``
    came from a search or from a stored partition."""
    searched = time.perf_counter()
    names = tuple(problem.names[i] for i in problem.variables)
    bound, method, leaves, leaf_values = (
        outcome.bound, outcome.method, outcome.leaves, outcome.leaf_values
    )
    charge = _interval_reduction_charge(problem)
    slack, covered, error_bound = 1.0, 0, 0.0
    if method == fallback[1]:
        confirmed, checked = fallback[2] <= bound, 0
        bound = max(bound, fallback[2])
    elif method == "zero" and not _has_columns(problem):
        confirmed, checked = charge <= bound, 0
        bound = max(bound, float(_up(np.float64(charge))) if charge > 0 else 0.0)
    else:  # branch_and_bound, or exact / zero at the single configuration
        error = None
        if leaf_values is not None and problem.variables.size:
            error = _search_error_bound(problem, leaves[0], leaves[1])
        confirmation = _confirm_boxes(
            problem, leaves[0], leaves[1], leaf_values, bound, charge, interval_budget, error
        )
        confirmed, bound, checked, slack = (
            confirmation.confirmed, confirmation.bound, confirmation.boxes, confirmation.slack
        )
        covered, error_bound = confirmation.covered, confirmation.error
    return ProvedNorm(
        bound,
        outcome.lower,
        method,
        names,
        outcome.boxes,
        outcome.evaluations,
        outcome.converged,
        time.perf_counter() - started,
        interval_confirmed=confirmed,
        interval_leaves=checked,
        interval_seconds=time.perf_counter() - searched,
        interval_leaves_total=int(leaves[0].shape[0]) if checked or covered else 0,
        interval_slack=slack,
        interval_covered=covered,
        float_error_bound=error_bound,
        source=source,
    )


# --------------------------------------------------------------- stored partitions
# A search's final boxes are the leaves of a bisection tree grown from :func:`_initial_boxes`,
# one generation at a time: every live box is either a leaf (code 0) or halved at the
# midpoint of variable ``v`` (code ``1 + v``), left halves then right halves becoming the next
# generation. That code sequence is stored; :func:`_partition_leaves` replays it, so whatever
# the file holds, the leaves partition the joint box by construction (a box is only ever
# replaced by its two halves), and :func:`_reverify_norm` recomputes every number from them.
class _StoredPartitionError(ValueError):
    """A stored partition cannot be replayed (truncated, trailing codes, too large, ...)."""


_STORED_ROUNDOFF = 1e-12  # the re-verified bound may exceed the stored one by this (relative)
_MAX_GENERATIONS = 512


def _partition_leaves(
    problem: _Problem, codes: NDArray[np.uint8], max_leaves: int
) -> tuple[Array, Array]:
    """The leaves of the bisection tree ``codes`` grown from :func:`_initial_boxes`, with the
    same float midpoints as :func:`_branch_and_bound` (so the same boxes, bit for bit). Raises
    :class:`_StoredPartitionError` when the codes run out while boxes are live, are left over,
    name no variable, or make more than ``max_leaves`` boxes."""
    lower, upper = _initial_boxes(problem)
    dimension = lower.shape[1]
    codes = np.asarray(codes, dtype=np.uint8).ravel()
    position, generations = 0, 0
    closed_lower: list[Array] = []
    closed_upper: list[Array] = []
    closed = 0
    while lower.shape[0]:
        count = lower.shape[0]
        generations += 1
        if position + count > codes.size:
            raise _StoredPartitionError("the partition ends while boxes are still open")
        if closed + count > max_leaves or generations > _MAX_GENERATIONS:
            raise _StoredPartitionError("the partition is larger than the search budget")
        code = codes[position : position + count]
        position += count
        if int(code.max()) > dimension:
            raise _StoredPartitionError("a split names no variable of the problem")
        leaf = code == 0
        closed_lower.append(lower[leaf])
        closed_upper.append(upper[leaf])
        closed += int(np.count_nonzero(leaf))
        lower, upper = lower[~leaf], upper[~leaf]
        split = code[~leaf].astype(np.intp) - 1
        lower, upper = _halve(lower, upper, split)
    if position != codes.size:
        raise _StoredPartitionError("the partition has codes left over")
    return np.concatenate(closed_lower), np.concatenate(closed_upper)


def _stored_point(problem: _Problem, stored: dict[str, Any]) -> Array | None:
    """The stored best configuration, clipped into the box (None when absent or malformed)."""
    point = stored.get("point")
    if not isinstance(point, list) or len(point) != problem.variables.size:
        return None
    values = np.array([float(v) for v in point], dtype=float)
    if not np.all(np.isfinite(values)):
        return None
    variables = problem.variables
    return np.clip(values, problem.lower[variables], problem.upper[variables])


def _reverify_norm(
    problem: _Problem,
    stored: dict[str, Any],
    tolerance: float,
    max_evaluations: int,
    fallback: tuple[float, str, float],
) -> _NormOutcome | None:
    """:func:`_search_norm`'s outcome rebuilt from a stored record without searching.

    ``branch_and_bound``: the leaves are replayed from the stored codes (a partition by
    construction), every leaf's vertex bound (B) is recomputed, and the bound is their
    maximum with the same margins; ``lower`` is ``||J||`` recomputed at the leaf centres and at
    the stored configuration (clipped into the box): configurations in the box, whatever the
    file says. A fallback record takes the fallback bound, proved on its own. Nothing numeric
    in the record enters the bound except through the partition, which only decides how tight
    it is. None when the record is not of a method this norm can have."""
    method = stored["method"]
    point = _stored_point(problem, stored)
    converged = bool(stored.get("converged", False))
    if method == fallback[1]:
        lower_box, upper_box = _initial_boxes(problem)
        centres = _centre_values(problem, lower_box, upper_box)
        lower_squared = float(np.max(centres))
        if point is not None:
            lower_squared = max(lower_squared, float(_centre_values(problem, point[None],
                                                                    point[None])[0]))
        empty = np.zeros((1, 0))
        return _NormOutcome(fallback[0], math.sqrt(max(lower_squared, 0.0)), method, 0, 0,
                            converged, (empty, empty), point=point)
    if method != "branch_and_bound":
        return None
    inflater = zlib.decompressobj()
    raw = inflater.decompress(base64.b64decode(stored["partition"], validate=True),
                              _MAX_PARTITION_BYTES)  # fmt: skip
    if inflater.unconsumed_tail:  # more split codes than any search writes: not ours
        raise ValueError("stored partition larger than any search writes")
    codes = np.frombuffer(raw, dtype=np.uint8)
    per_box = _vertex_count(problem)
    initial = _initial_boxes(problem)[0].shape[0]
    lower_box, upper_box = _partition_leaves(
        problem, codes, max(max_evaluations, _REFINE_EVALUATIONS) // per_box + initial
    )
    values = _vertex_values(problem, lower_box, upper_box).max(axis=1)
    lower_squared = float(np.max(_centre_values(problem, lower_box, upper_box)))
    if point is not None:
        lower_squared = max(lower_squared, float(_centre_values(problem, point[None],
                                                                point[None])[0]))
    bound = _outward(math.sqrt(float(np.max(values))), problem)
    if fallback[0] <= bound:
        bound, method = fallback[0], fallback[1]
    return _NormOutcome(bound, math.sqrt(max(lower_squared, 0.0)), method,
                        int(lower_box.shape[0]), int(lower_box.shape[0]) * per_box, converged,
                        (lower_box, upper_box), values, codes, point)


def _norm_record(
    problem: _Problem, outcome: _NormOutcome, proved: ProvedNorm
) -> dict[str, Any] | None:
    """What :func:`_reverify_norm` needs to redo ``proved`` without a search (JSON types), or
    None when there was no search (no variable joint: recomputing is immediate)."""
    if not problem.variables.size or not _has_columns(problem):
        return None
    record: dict[str, Any] = {
        "method": outcome.method,
        "bound": proved.bound,
        "converged": bool(outcome.converged),
        "point": None if outcome.point is None else [float(v) for v in outcome.point],
    }
    if outcome.method == "branch_and_bound":
        if outcome.partition is None:
            return None
        record["partition"] = base64.b64encode(
            zlib.compress(np.ascontiguousarray(outcome.partition, dtype=np.uint8).tobytes(), 9)
        ).decode("ascii")
        record["leaves"] = int(outcome.leaves[0].shape[0])
    return record


def _axis_partition_bound(chain: SerialChain) -> float:
    """``sqrt(min over partitions into consecutive pairs and singletons of Σ λ_max)``, a proved
    bound on ``||J_o||``.

    Consecutive revolute axes ``u, v`` (only prismatic joints between them) keep ``u·v``
    constant: ``v`` is a fixed vector turned about ``u``. ``λ_max`` of the pair's Gram matrix
    ``[[1, u·v], [u·v, 1]]`` is ``1 + |u·v|``; a singleton gives 1.
    """
    rotations, _, axes, revolute = _chain_arrays(chain)
    indices = np.flatnonzero(revolute)
    if indices.size == 0:
        return 0.0
    cosines = []
    for first, second in zip(indices[:-1], indices[1:], strict=True):
        frame = np.eye(3)  # joint `second`'s frame seen from joint `first`'s (q_first = 0)
        for j in range(first + 1, second + 1):
            frame = frame @ rotations[j]
        cosines.append(min(1.0, abs(float(axes[first] @ (frame @ axes[second])))))
    best = [0.0, 1.0]
    for k in range(2, indices.size + 1):
        best.append(min(best[k - 1] + 1.0, best[k - 2] + 1.0 + cosines[k - 2]))
    return float(np.nextafter(math.sqrt(best[indices.size] * (1.0 + 1e-12) + 1e-12), np.inf))


def _lever_bound(chain: SerialChain) -> float:
    """``sqrt(Σ_i r_i^2) >= ||J_p||_F >= ||J_p||_2`` for every ``q`` in the box: a revolute
    column ``u_i × (p - o_i)`` is at most the lever ``r_i`` = offsets after joint ``i`` plus the
    travel of the prismatic joints from ``i`` on; a prismatic column has length 1. ``inf`` when
    a prismatic joint has infinite limits."""
    offsets = [float(np.linalg.norm(j.origin_position)) for j in chain.joints]
    tool = float(np.linalg.norm(chain.tool_position))
    travel = [
        max(abs(j.lower), abs(j.upper)) if j.kind == "prismatic" else 0.0 for j in chain.joints
    ]
    squares = 0.0
    for i, joint in enumerate(chain.joints):
        if joint.kind == "revolute":
            squares += (sum(offsets[i + 1 :]) + tool + sum(travel[i:])) ** 2
        else:
            squares += 1.0
    return float(np.nextafter(math.sqrt(squares) * (1.0 + 1e-12), np.inf))


# --------------------------------------------- outward-rounded interval confirmation
# The branch and bound computes in floating point and covers its round-off with margins
# (docs/jacobian_bounds.md, "Round-off margin"). The confirmation below re-evaluates, on every
# final box, the same vertex bound in interval arithmetic whose every operation is rounded
# outwards, and checks that the reported bound dominates it: "proved" then rests on IEEE 754
# (+, -, *, /, sqrt correctly rounded) and on numpy's cos/sin being within 4 ulp (widened by
# 8), not on the margin argument. Vertex-by-vertex intervals on every final box would cost
# seconds, so every box is first confirmed by an a-priori bound on the float search's round-off
# (:func:`_search_error_bound`, proved once per norm with every bound rounded up), and the
# interval vertices go to the boxes that decide the bound (docs/jacobian_bounds.md).
_TRIG_WIDENING = 2.0**-49  # 8 ulp of the result: a generous bound on libm's cos/sin error
_TINY = 2.0**-1000  # an absolute widening far below every quantity here
_CONFIRM_CHUNK = 1 << 15  # vertex tuples per interval batch


_ULP_FACTOR = 2.0**-52
_SUBNORMAL = 2.0**-1074


def _down(x: Array) -> Array:
    """A float at or below every real within half an ulp of ``x`` (a round-to-nearest
    result): ``|x| 2^-52`` is at least one ulp of ``x`` and computed exactly, rounding to
    nearest is monotone, and the smallest subnormal covers the underflow range. Four float
    operations, several times cheaper than ``np.nextafter``."""
    return x - (np.abs(x) * _ULP_FACTOR + _SUBNORMAL)


def _up(x: Array) -> Array:
    """A float at or above every real within half an ulp of ``x`` (see :func:`_down`)."""
    return x + (np.abs(x) * _ULP_FACTOR + _SUBNORMAL)


def _down_exact_small(x: Array) -> Array:
    """:func:`_down` for a sum, difference or square root: their round-off vanishes below
    the normal range (a sum of floats is a multiple of the smallest subnormal, so a tiny sum
    is exact, and 0 only when exactly 0; a square root is never subnormal), so no absolute
    term is needed and an exact 0 stays 0."""
    return x - np.abs(x) * _ULP_FACTOR


def _up_exact_small(x: Array) -> Array:
    return x + np.abs(x) * _ULP_FACTOR


class _Interval:
    """Closed intervals ``[lo, hi]``, elementwise over numpy arrays (broadcasting as numpy).

    Every operation computes its ends in round-to-nearest and moves each one float outwards
    (``np.nextafter``): IEEE 754 arithmetic is correctly rounded, so the exact result of an
    operation on the float ends lies within half a unit in the last place of the computed one,
    and the interval returned contains every exact result of the operation on the operands'
    intervals.
    """

    __slots__ = ("lo", "hi")

    def __init__(self, lo: Any, hi: Any = None) -> None:
        self.lo = np.asarray(lo, dtype=float)
        self.hi = self.lo if hi is None else np.asarray(hi, dtype=float)

    def __add__(self, other: _Interval | Any) -> _Interval:
        if isinstance(other, _Interval):
            return _Interval(
                _down_exact_small(self.lo + other.lo), _up_exact_small(self.hi + other.hi)
            )
        return _Interval(_down_exact_small(self.lo + other), _up_exact_small(self.hi + other))

    __radd__ = __add__

    def __neg__(self) -> _Interval:
        return _Interval(-self.hi, -self.lo)

    def __sub__(self, other: _Interval | Any) -> _Interval:
        if isinstance(other, _Interval):
            return _Interval(
                _down_exact_small(self.lo - other.hi), _up_exact_small(self.hi - other.lo)
            )
        return _Interval(_down_exact_small(self.lo - other), _up_exact_small(self.hi - other))

    def __mul__(self, other: _Interval | Any) -> _Interval:
        if not isinstance(other, _Interval):  # an exact float (array); x * 0 = 0 * y = 0
            a, b = self.lo * other, self.hi * other
            zero = ((self.lo == 0) & (self.hi == 0)) | (np.asarray(other) == 0)
            return _Interval(
                np.where(zero, 0.0, _down(np.minimum(a, b))),
                np.where(zero, 0.0, _up(np.maximum(a, b))),
            )
        p1, p2 = self.lo * other.lo, self.lo * other.hi
        p3, p4 = self.hi * other.lo, self.hi * other.hi
        low = np.minimum(np.minimum(p1, p2), np.minimum(p3, p4))
        high = np.maximum(np.maximum(p1, p2), np.maximum(p3, p4))
        return _Interval(_down(low), _up(high))

    def times_exact_zero_aware(self, other: _Interval) -> _Interval:
        """``self * other``, exactly 0 where either factor is exactly ``[0, 0]``."""
        product = self * other
        zero = ((self.lo == 0) & (self.hi == 0)) | ((other.lo == 0) & (other.hi == 0))
        return _Interval(np.where(zero, 0.0, product.lo), np.where(zero, 0.0, product.hi))

    __rmul__ = __mul__

    def square(self) -> _Interval:
        a, b = self.lo * self.lo, self.hi * self.hi
        straddles = (self.lo < 0) & (self.hi > 0)
        zero = (self.lo == 0) & (self.hi == 0)
        low = np.where(straddles | zero, 0.0, np.maximum(_down(np.minimum(a, b)), 0.0))
        return _Interval(low, np.where(zero, 0.0, _up(np.maximum(a, b))))

    def divide_positive(self, other: _Interval) -> _Interval:
        """``self / other`` for ``other`` with a positive lower end."""
        if np.any(other.lo <= 0):
            raise ArithmeticError("interval division by an interval that reaches 0")
        p1, p2 = self.lo / other.lo, self.lo / other.hi
        p3, p4 = self.hi / other.lo, self.hi / other.hi
        low = np.minimum(np.minimum(p1, p2), np.minimum(p3, p4))
        high = np.maximum(np.maximum(p1, p2), np.maximum(p3, p4))
        zero = (self.lo == 0) & (self.hi == 0)  # 0 / y is exactly 0
        return _Interval(np.where(zero, 0.0, _down(low)), np.where(zero, 0.0, _up(high)))

    def sqrt(self) -> _Interval:
        return _Interval(
            _down_exact_small(np.sqrt(np.maximum(self.lo, 0.0))),
            _up_exact_small(np.sqrt(self.hi)),
        )

    def abs_upper(self) -> Array:
        return np.maximum(np.abs(self.lo), np.abs(self.hi))

    def index(self, key: Any) -> _Interval:
        return _Interval(self.lo[key], self.hi[key])

    def reshape(self, *shape: int) -> _Interval:
        return _Interval(self.lo.reshape(*shape), self.hi.reshape(*shape))


def _interval_trig(x: _Interval) -> tuple[_Interval, _Interval]:
    """Enclosures of ``cos`` and ``sin`` over narrow intervals ``x`` (width well below 1):
    the hull of the end values, widened by libm's error and by ``width²`` (a function with
    ``|f''| <= 1`` strays at most ``width²/8`` from its end values inside the interval)."""
    width = _up(x.hi - x.lo)
    spread = _up(width * width) + _TINY
    enclosures = []
    for function in (np.cos, np.sin):
        a, b = function(x.lo), function(x.hi)
        low, high = np.minimum(a, b), np.maximum(a, b)
        low = _down(low - (np.abs(low) * _TRIG_WIDENING + spread))
        high = _up(high + (np.abs(high) * _TRIG_WIDENING + spread))
        enclosures.append(_Interval(np.maximum(low, -1.0), np.minimum(high, 1.0)))
    return enclosures[0], enclosures[1]


def _interval_unit(vector: Array) -> list[_Interval]:
    """The exact unit vector ``v / |v|`` of a float 3-vector, enclosed."""
    parts = [_Interval(float(v)) for v in vector]
    norm = sum((p.times_exact_zero_aware(p) for p in parts), _Interval(0.0)).sqrt()
    return [p.divide_positive(norm) for p in parts]


def _interval_rotation(quaternion: Array) -> list[list[_Interval]]:
    """The rotation of the exactly normalised float quaternion (wxyz), Eq. (13) of Campa &
    Camarillo (2008) divided by ``|ξ|²`` (the formula is homogeneous of degree 2), enclosed."""
    w, x, y, z = (_Interval(float(v)) for v in quaternion)
    ww, xx, yy, zz = (v.times_exact_zero_aware(v) for v in (w, x, y, z))
    norm2 = ww + xx + yy + zz

    def twice(a: _Interval, b: _Interval, sign: float, c: _Interval, d: _Interval) -> _Interval:
        return (a.times_exact_zero_aware(b) + c.times_exact_zero_aware(d) * sign) * 2.0

    entries = [
        [ww + xx - yy - zz, twice(x, y, -1.0, w, z), twice(x, z, 1.0, w, y)],
        [twice(x, y, 1.0, w, z), ww - xx + yy - zz, twice(y, z, -1.0, w, x)],
        [twice(x, z, -1.0, w, y), twice(y, z, 1.0, w, x), ww - xx - yy + zz],
    ]
    return [[entry.divide_positive(norm2) for entry in row] for row in entries]


@dataclass
class _IntervalChain:
    """The reduced problem's geometry enclosed: exact unit axes, exact rotations of the
    normalised origin quaternions, float positions and tool point (exact as data)."""

    rotations: list[list[list[_Interval]]]
    axes: list[list[_Interval]]


def _interval_chain(problem: _Problem, quaternions: Array) -> _IntervalChain:
    return _IntervalChain(
        [_interval_rotation(q) for q in quaternions[: problem.size]],
        [_interval_unit(a) for a in problem.axes],
    )


def _imatvec(matrix: list[list[_Interval]], vector: list[_Interval]) -> list[_Interval]:
    return [matrix[r][0] * vector[0] + matrix[r][1] * vector[1] + matrix[r][2] * vector[2]
            for r in range(3)]


def _interval_options(problem: _Problem, lower: Array, upper: Array) -> list[Any]:
    """Per joint, the enclosed vertices of each box's polytope: for a revolute variable the
    exact triangle ``w(a), w(b), w(m)/cos(h)`` (a box end at ``±π`` as a float is widened to
    contain ``±π`` itself, so the boxes cover the whole circle), (B, 3) intervals for ``c`` and
    ``s``; for a prismatic variable its two ends (exact floats), (B, 2); a fixed joint, 1."""
    batch = lower.shape[0]
    pi_up = float(_up(np.float64(np.pi)))
    options: list[Any] = []
    column = 0
    for i in range(problem.size):
        if not problem.variable[i]:
            value = problem.fixed[i]
            if problem.revolute[i]:
                c, s = _interval_trig(_Interval(np.full((batch, 1), value)))
                options.append((c, s))
            else:
                options.append(np.full((batch, 1), value))
            continue
        a, b = lower[:, column], upper[:, column]
        column += 1
        if not problem.revolute[i]:
            options.append(np.stack([a, b], axis=1))
            continue
        start = _Interval(np.where(a == -np.pi, -pi_up, a), a)
        stop = _Interval(b, np.where(b == np.pi, pi_up, b))
        middle = (start + stop) * 0.5
        half = (stop - start) * 0.5
        cos_a, sin_a = _interval_trig(start)
        cos_b, sin_b = _interval_trig(stop)
        cos_m, sin_m = _interval_trig(middle)
        radius = _Interval(1.0).divide_positive(_interval_trig(half)[0])
        apex_c, apex_s = cos_m * radius, sin_m * radius
        c = _Interval(np.stack([cos_a.lo, cos_b.lo, apex_c.lo], 1),
                      np.stack([cos_a.hi, cos_b.hi, apex_c.hi], 1))
        s = _Interval(np.stack([sin_a.lo, sin_b.lo, apex_s.lo], 1),
                      np.stack([sin_a.hi, sin_b.hi, apex_s.hi], 1))
        options.append((c, s))
    return options


def _interval_gram(problem: _Problem, chain: _IntervalChain, options: list[Any]) -> list[_Interval]:
    """Enclosures of the Gram matrix ``J Jᵀ`` entries ``[g00, g11, g22, g01, g02, g12]`` at
    every vertex tuple, (B, K) each: the computation of :func:`_vertex_norms_squared` (prefix
    products ``A_i``, suffix points ``ℓ_i``, columns ``A_i (a_i × ℓ_i)`` or ``A_i a_i``) in
    interval arithmetic, on the exact geometry of the float model."""
    m = problem.size
    first = options[0]
    batch = (first[0].lo if isinstance(first, tuple) else first).shape[0]
    counts = [(opt[0].lo if isinstance(opt, tuple) else opt).shape[1] for opt in options]
    total = int(np.prod(counts))
    revolute = problem.revolute
    local: list[list[_Interval] | None] = [None] * m
    if problem.columns == "p":
        ell = [_Interval(np.full((batch, 1), float(v))) for v in problem.tool]
        for i in range(m - 1, -1, -1):
            a, k, size = chain.axes[i], counts[i], ell[0].lo.shape[1]
            if revolute[i]:
                c = options[i][0].reshape(batch, k, 1)
                s = options[i][1].reshape(batch, k, 1)
                along = a[0] * ell[0] + a[1] * ell[1] + a[2] * ell[2]
                parallel = [a[j] * along for j in range(3)]
                perpendicular = [ell[j] - parallel[j] for j in range(3)]
                across = [a[1] * ell[2] - a[2] * ell[1], a[2] * ell[0] - a[0] * ell[2],
                          a[0] * ell[1] - a[1] * ell[0]]
                ell = [
                    (parallel[j].reshape(batch, 1, size)
                     + c * perpendicular[j].reshape(batch, 1, size)
                     + s * across[j].reshape(batch, 1, size)).reshape(batch, k * size)
                    for j in range(3)
                ]
                local[i] = [
                    (c * across[j].reshape(batch, 1, size)
                     - s * perpendicular[j].reshape(batch, 1, size)).reshape(batch, k * size)
                    for j in range(3)
                ]
            else:
                travel = options[i][:, :, None]
                ell = [
                    (ell[j].reshape(batch, 1, size) + a[j] * travel).reshape(batch, k * size)
                    for j in range(3)
                ]
            moved = _imatvec(chain.rotations[i], ell)
            ell = [moved[j] + float(problem.positions[i][j]) for j in range(3)]
    zero = np.zeros((batch, total))
    gram = [_Interval(zero) for _ in range(6)]
    identity = np.eye(3)
    prefix = [[_Interval(np.full((batch, 1), identity[r, j])) for j in range(3)] for r in range(3)]
    p_count = 1
    pairs = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
    for i in range(m):
        s_count = total // p_count
        a = chain.axes[i]
        column: list[_Interval] | None = None
        if problem.columns == "p" and revolute[i]:
            vector = local[i]
            assert vector is not None
            column = [
                (prefix[r][0].reshape(batch, p_count, 1) * vector[0].reshape(batch, 1, s_count)
                 + prefix[r][1].reshape(batch, p_count, 1) * vector[1].reshape(batch, 1, s_count)
                 + prefix[r][2].reshape(batch, p_count, 1) * vector[2].reshape(batch, 1, s_count)
                 ).reshape(batch, total)
                for r in range(3)
            ]
        elif problem.columns == "p" or revolute[i]:
            short = _imatvec(prefix, a)
            column = [
                _Interval(np.repeat(v.lo, s_count, axis=1), np.repeat(v.hi, s_count, axis=1))
                for v in short
            ]
        if column is not None:
            for index, (r, t) in enumerate(pairs):
                product = column[r].square() if r == t else column[r] * column[t]
                gram[index] = gram[index] + product
        if i + 1 < m:
            k = counts[i]
            if revolute[i]:
                c = options[i][0].reshape(batch, 1, k)
                s = options[i][1].reshape(batch, 1, k)
                along = _imatvec(prefix, a)  # A a
                skew = [[None, -a[2], a[1]], [a[2], None, -a[0]], [-a[1], a[0], None]]
                turned = []
                for r in range(3):
                    row = []
                    for j in range(3):
                        outer = along[r] * a[j]
                        terms = [prefix[r][t] * skew[t][j] for t in range(3) if t != j]
                        cross = terms[0] + terms[1]
                        entry = (outer.reshape(batch, p_count, 1)
                                 + c * (prefix[r][j] - outer).reshape(batch, p_count, 1)
                                 + s * cross.reshape(batch, p_count, 1))
                        row.append(entry.reshape(batch, p_count * k))
                    turned.append(row)
                prefix = turned
            elif k > 1:
                prefix = [[_Interval(np.repeat(e.lo, k, axis=1), np.repeat(e.hi, k, axis=1))
                           for e in row] for row in prefix]
            p_count *= k
            rotation = chain.rotations[i + 1]
            prefix = [
                [prefix[r][0] * rotation[0][j] + prefix[r][1] * rotation[1][j]
                 + prefix[r][2] * rotation[2][j] for j in range(3)]
                for r in range(3)
            ]
    return gram


def _interval_dominated(gram: list[_Interval], mu: float) -> NDArray[np.bool_]:
    """Whether ``μ I - G`` is positive definite for every ``G`` in the enclosure (Sylvester's
    criterion with every leading minor's interval above 0), so ``λ_max(G) < μ``."""
    g00, g11, g22, g01, g02, g12 = gram
    m00, m11, m22 = _Interval(mu) - g00, _Interval(mu) - g11, _Interval(mu) - g22
    minor2 = m00 * m11 - g01.square()
    cofactor0 = m11 * m22 - g12.square()
    cofactor1 = -(g01 * m22) - g12 * g02
    cofactor2 = g01 * g12 + m11 * g02
    minor3 = m00 * cofactor0 + g01 * cofactor1 - g02 * cofactor2
    return (m00.lo > 0) & (minor2.lo > 0) & (minor3.lo > 0)


def _interval_lambda_upper(gram: list[_Interval]) -> Array:
    """An upper bound on ``λ_max`` over each enclosure: Gershgorin's theorem on the upper ends
    (rounded up), which needs no certificate."""
    g00, g11, g22, g01, g02, g12 = (g.abs_upper() for g in gram)
    rows = [_up(_up(g00 + g01) + g02), _up(_up(g11 + g01) + g12), _up(_up(g22 + g02) + g12)]
    return np.maximum.reduce(rows)


def _interval_reduction_charge(problem: _Problem) -> float:
    """An upper bound, in interval arithmetic, on the charge for the peeled joints:
    ``sqrt(n_revolute) Σ_k (d_k + e_k)`` with ``d_k`` the exact distance of the point from
    axis ``k`` and ``e_k`` how far the float projection, re-expressed in the parent frame, is
    from the exact one (docs/jacobian_bounds.md, (I3) "Round-off")."""
    if not problem.peeled:
        return 0.0
    total = _Interval(0.0)
    for axis_vector, quaternion, position, point, projected in problem.peeled:
        axis = _interval_unit(axis_vector)
        coordinates = [_Interval(float(v)) for v in point]
        along = (axis[0].times_exact_zero_aware(coordinates[0])
                 + axis[1].times_exact_zero_aware(coordinates[1])
                 + axis[2].times_exact_zero_aware(coordinates[2]))
        foot = [axis[j].times_exact_zero_aware(along) for j in range(3)]
        offset = [foot[j] - float(point[j]) for j in range(3)]
        distance = (offset[0].square() + offset[1].square() + offset[2].square()).sqrt()
        rotation = _interval_rotation(quaternion)
        moved = [
            rotation[r][0].times_exact_zero_aware(foot[0])
            + rotation[r][1].times_exact_zero_aware(foot[1])
            + rotation[r][2].times_exact_zero_aware(foot[2])
            for r in range(3)
        ]
        exact = [moved[j] + float(position[j]) for j in range(3)]
        gaps = [
            _Interval(np.maximum(
                _up_exact_small(np.abs(float(projected[j]) - exact[j].lo)),
                _up_exact_small(np.abs(exact[j].hi - float(projected[j]))),
            ))
            for j in range(3)
        ]
        error = (gaps[0].square() + gaps[1].square() + gaps[2].square()).sqrt()
        total = total + distance + error
    count = _Interval(float(problem.charge_count)).sqrt()
    return float(total.times_exact_zero_aware(count).hi)


@dataclass(frozen=True)
class _Confirmation:
    confirmed: bool  # every box confirmed, and no vertex tuple raised the bound
    bound: float  # the bound, raised where the intervals proved more
    boxes: int  # boxes evaluated vertex by vertex in interval arithmetic
    slack: float  # 1 - sqrt(largest float box value left unconfirmed) / bound (1 if none)
    covered: int = 0  # boxes confirmed by the a-priori round-off bound of the float search
    error: float = 0.0  # that bound (absolute, on ||J||^2), 0 when not used


def _confirm_boxes(
    problem: _Problem,
    lower: Array,
    upper: Array,
    values: Array | None,
    bound: float,
    charge: float,
    budget: int,
    error: float | None = None,
) -> _Confirmation:
    """Whether ``sup ||J|| <= bound`` on the boxes (``charge`` is the interval reduction
    charge), so that ``μ = (bound - charge)²`` (rounded down) must dominate ``||J||²`` at
    every exact vertex tuple of every box.

    Two proofs, per box: (i) the box's float value (``values``, the search's certified
    ``λ_max`` of its computed Gram matrices) plus ``error``, the a-priori bound of
    :func:`_search_error_bound` on how far round-off moves ``λ_max`` at any vertex, is at most
    ``μ`` (rounded up); (ii) ``μ I - G ≻ 0`` for every vertex Gram matrix ``G`` enclosed in
    interval arithmetic. (ii) runs on every box that (i) leaves open and, as an independent
    check of (i) where it matters most, on the boxes with the largest values, while
    ``budget`` vertex tuples last. When a tuple fails (ii), the bound is raised to one the
    intervals prove. With ``error=None`` (or no ``values``) only (ii) is used."""
    count = lower.shape[0]
    if count == 0:
        return _Confirmation(True, bound, 0, 1.0)
    chain = _interval_chain(problem, problem.quaternions)
    target = max(float(_down(np.float64(bound) - charge)), 0.0)
    mu = float(_down(np.float64(target) * target))
    per_box = max(1, _vertex_count(problem))
    order = np.argsort(-values) if values is not None else np.arange(count)
    taken = min(count, max(1, budget // per_box))
    covered = np.zeros(count, dtype=bool)
    if values is not None and error is not None and math.isfinite(error):
        covered = _up(np.asarray(values, dtype=float) + error) <= mu
    # The open boxes first (largest first), then the largest covered ones, within the budget.
    ranked = np.concatenate([order[~covered[order]], order[covered[order]]])
    chosen = ranked[:taken]
    step = max(1, _CONFIRM_CHUNK // per_box)
    worst, raised = 0.0, False
    for start in range(0, chosen.size, step):
        rows = chosen[start : start + step]
        gram = _interval_gram(problem, chain, _interval_options(problem, lower[rows], upper[rows]))
        ok = _interval_dominated(gram, mu)
        if ok.all():
            continue
        raised = True
        failing = [g.index(~ok) for g in gram]
        best = _interval_lambda_upper(failing)
        for factor in (1e-12, 1e-9, 1e-6, 1e-3):
            candidate = float(_up(np.float64(mu * (1.0 + factor))))
            passed = _interval_dominated(failing, candidate)
            best = np.where(passed, np.minimum(best, candidate), best)
        worst = max(worst, float(np.max(best)))
    if raised:
        bound = float(_up(np.float64(max(float(_Interval(worst).sqrt().hi) + charge, bound))))
    done = covered.copy()
    done[chosen] = True
    slack = 1.0
    if not done.all() and values is not None and bound > 0:
        slack = 1.0 - math.sqrt(max(float(np.max(values[~done])), 0.0)) / bound
    return _Confirmation(
        not raised and bool(done.all()),
        bound,
        int(chosen.size),
        slack,
        int(np.count_nonzero(covered)),
        float(error) if error is not None and values is not None else 0.0,
    )


# ------------------------------------------------- a-priori round-off bound of the search
def _uadd(*terms: float) -> float:
    """The sum of non-negative floats, rounded up at every step."""
    total = np.float64(0.0)
    for term in terms:
        total = _up_exact_small(total + np.float64(term))
    return float(total)


def _umul(*factors: float) -> float:
    """The product of non-negative floats, rounded up at every step."""
    total = np.float64(1.0)
    for factor in factors:
        total = _up(total * np.float64(factor))
    return float(total)


def _gamma(k: int) -> float:
    """``γ_k = k u / (1 - k u)`` rounded up (Higham, *Accuracy and Stability of Numerical
    Algorithms*, Lemma 3.1): a dot product of length ``k`` computed in floating point in any
    order, with or without fused multiply-adds, is within ``γ_k |x|ᵀ|y|`` of the exact one."""
    ku = _umul(float(k), _UNIT_ROUNDOFF)
    return float(_up(np.float64(ku) / _down(np.float64(1.0) - np.float64(ku))))


@dataclass(frozen=True)
class _Tracked:
    """A quantity of the float search: ``norm`` bounds the spectral (Euclidean) norm of the
    exact value, ``error`` the Frobenius norm of (computed - exact), ``frob`` is the factor
    from the spectral to the Frobenius norm of the exact value (1 for a vector, √3 for 3×3)."""

    norm: float
    error: float
    frob: float

    @property
    def computed_frobenius(self) -> float:
        """A bound on the Frobenius norm of the computed value."""
        return _uadd(_umul(self.frob, self.norm), self.error)

    @property
    def computed_norm(self) -> float:
        return _uadd(self.norm, self.error)


def _track_matmul(x: _Tracked, matrix_error: float, matrix_norm: float, matrix_frob: float,
                  exact_norm: float) -> _Tracked:
    """``fl(X̃ Ã)`` against ``X A`` with ``A`` exact of spectral norm at most ``exact_norm``,
    ``Ã`` its float copy (``||Ã - A||_F <= matrix_error``, ``||Ã||_2 <= matrix_norm``,
    ``||Ã||_F <= matrix_frob``), inner dimension 3: ``X̃Ã - XA = ΔX Ã + X ΔA`` and the
    rounding ``<= γ_3 |X̃||Ã|``."""
    error = _uadd(
        _umul(x.error, matrix_norm),
        _umul(x.norm, matrix_error),
        _umul(_gamma(3), x.computed_frobenius, matrix_frob),
    )
    return _Tracked(_umul(x.norm, exact_norm), error, x.frob)


def _track_sum(x: _Tracked, y: _Tracked, norm: float) -> _Tracked:
    """``fl(x̃ ± ỹ)`` elementwise (``norm`` bounds the exact result): each entry is within
    ``u |x̃ ± ỹ|`` of the exact sum of the computed operands."""
    rounding = _umul(_UNIT_ROUNDOFF, _uadd(x.computed_frobenius, y.computed_frobenius))
    return _Tracked(norm, _uadd(x.error, y.error, rounding), x.frob)


def _track_scale(x: _Tracked, size: float, size_error: float) -> _Tracked:
    """``fl(c̃ x̃)`` against ``c x`` with ``|c| <= size`` and ``|c̃ - c| <= size_error``."""
    frobenius = x.computed_frobenius
    error = _uadd(
        _umul(size_error, frobenius),
        _umul(size, x.error),
        _umul(_UNIT_ROUNDOFF, _uadd(size, size_error), frobenius),
    )
    return _Tracked(_umul(size, x.norm), error, x.frob)


def _track_motion(
    x: _Tracked, w: float, dw: float, outer_gap: float, axis_gap: float
) -> tuple[_Tracked, _Tracked]:
    """The float code's motion by a revolute joint of a point ``ℓ`` (row vector) or of the
    prefix ``A`` (rows turned alike), and the local column ``a × (M ℓ)``:

        o = fl(x̃ Õ),  d = fl(x̃ - o),  k = fl(x̃ S̃ᵀ) (``fl(x̃ S̃)`` for the prefix),
        M x = fl(fl(o + fl(c̃ d)) + fl(s̃ k)),   a × M x = fl(fl(c̃ k) - fl(s̃ d)),

    with ``Õ = fl(ã ãᵀ)`` (``||Õ - a aᵀ||_F <= outer_gap``), ``S̃ = S(ã)``
    (``|ã - a| <= axis_gap``), ``|w| <= w`` and ``|w̃ - w| <= dw``. The error splits as
    ``M(w)(x̃ - x)`` (``||M(w)||_2 = max(1, |w|)``, ``||a × M(w) ·||_2 <= |w|``), plus
    ``(M̃ - M) x̃`` (the data: float axis and vertex), plus the roundings, each carried through
    the operations after it."""
    size = _uadd(w, dw)  # bounds |c̃|, |s̃|
    # 2u, not u, for the elementwise roundings: it also covers the second-order terms that
    # the magnitudes below leave out (a rounded operand is up to (1 + u) times its bound).
    twice_u = 2.0 * _UNIT_ROUNDOFF
    magnitude = x.computed_frobenius
    outer_norm = _uadd(1.0, outer_gap)
    skew_frob = _umul(math.sqrt(2.0) * (1 + 1e-15), _uadd(1.0, axis_gap))
    gamma3 = _gamma(3)
    r_outer = _umul(gamma3, magnitude, outer_norm)
    r_cross = _umul(gamma3, magnitude, skew_frob)
    outer = _uadd(_umul(magnitude, outer_norm), r_outer)
    r_difference = _umul(twice_u, _uadd(magnitude, outer))
    difference = _uadd(magnitude, outer, r_difference)
    cross = _uadd(_umul(magnitude, _uadd(1.0, axis_gap)), r_cross)
    scaled_difference, scaled_cross = _umul(size, difference), _umul(size, cross)
    r_scaled = _umul(twice_u, _uadd(scaled_difference, scaled_cross))
    # M x: o + c̃ d + s̃ k
    first = _uadd(outer, scaled_difference)
    r_sums = _umul(twice_u, _uadd(first, first, scaled_cross))
    rounding = _uadd(
        _umul(r_outer, _uadd(1.0, size)), _umul(size, r_difference), _umul(size, r_cross),
        r_scaled, r_sums,
    )
    root2 = math.sqrt(2.0) * (1 + 1e-15)
    data = _uadd(
        _umul(outer_gap, _uadd(1.0, size)), dw, _umul(dw, _uadd(1.0, axis_gap)),
        _umul(size, root2, axis_gap),
    )
    moved = _Tracked(
        _umul(x.norm, max(1.0, w)),
        _uadd(_umul(max(1.0, w), x.error), _umul(data, magnitude), rounding),
        x.frob,
    )
    # a × M x: c̃ k - s̃ d
    r_local = _umul(twice_u, _uadd(scaled_cross, scaled_difference))
    rounding = _uadd(_umul(size, r_cross), _umul(size, _uadd(r_outer, r_difference)),
                     r_scaled, r_local)
    data = _uadd(_umul(dw, _uadd(1.0, axis_gap)), _umul(w, math.sqrt(2.0) * (1 + 1e-15),
                                                          axis_gap),
                 _umul(dw, outer_norm), _umul(w, outer_gap))
    local = _Tracked(
        _umul(x.norm, w),
        _uadd(_umul(w, x.error), _umul(data, magnitude), rounding),
        x.frob,
    )
    return moved, local


def _geometry_deviation(problem: _Problem) -> tuple[Array, Array]:
    """Per joint ``|ã - a|`` (float axis against the exact unit axis) and ``||R̃ - R||_F``
    (float origin rotation against the exact rotation of the normalised quaternion), both
    from interval enclosures of the exact values, rounded up."""
    chain = _interval_chain(problem, problem.quaternions)
    axis_gap = np.zeros(problem.size)
    rotation_gap = np.zeros(problem.size)

    def gap(value: float, enclosure: _Interval) -> float:
        return float(np.maximum(_up_exact_small(np.abs(value - enclosure.lo)),
                                _up_exact_small(np.abs(enclosure.hi - value))))

    for i in range(problem.size):
        axis_gap[i] = math.sqrt(_uadd(*[_umul(g, g) for g in
                                        (gap(float(problem.axes[i][j]), chain.axes[i][j])
                                         for j in range(3))]))
        rotation_gap[i] = math.sqrt(_uadd(*[
            _umul(g, g) for g in (gap(float(problem.rotations[i][r, t]), chain.rotations[i][r][t])
                                  for r in range(3) for t in range(3))
        ]))
    return _up_exact_small(axis_gap), _up_exact_small(rotation_gap)


def _vertex_deviation(problem: _Problem, lower: Array, upper: Array) -> tuple[Array, float]:
    """Per joint the largest ``|w|`` over the exact vertices of the boxes (1 for a fixed
    joint, the largest ``|q|`` for a prismatic one), and the largest ``|w̃ - w|`` between the
    float vertices the search evaluates (:func:`_options`) and the exact ones (enclosed by
    :func:`_interval_options`), with an allowance for a libm path other than this one's
    (the search's ``cos``/``sin`` of the same argument, within 8 ulp of the exact values)."""
    radius = np.ones(problem.size)
    deviation = 0.0
    if lower.shape[0] == 0:
        return radius, 0.0
    exact = _interval_options(problem, lower, upper)
    computed = _options(problem, lower, upper, False)
    for i in range(problem.size):
        if not problem.revolute[i]:
            radius[i] = float(np.max(np.abs(computed[i]))) if problem.variable[i] else abs(
                float(problem.fixed[i]))
            continue
        c, s = exact[i]
        top = np.max(c.abs_upper() ** 2 + s.abs_upper() ** 2)
        radius[i] = float(_up_exact_small(np.sqrt(_up(np.float64(top)))))
        gaps = [np.maximum(np.abs(computed[i][..., j] - e.lo), np.abs(e.hi - computed[i][..., j]))
                for j, e in enumerate((c, s))]
        worst = float(np.max(np.hypot(gaps[0], gaps[1])))
        deviation = max(deviation, _uadd(worst, _umul(4.0, _TRIG_WIDENING, radius[i])))
    return radius, float(_up(np.float64(deviation)))


def _search_error_bound(problem: _Problem, lower: Array, upper: Array) -> float:
    """An upper bound, valid at every vertex tuple of every box ``lower..upper``, on
    ``λ_max(G) - λ_max(G̃)``, ``G`` the exact Gram matrix ``J Jᵀ`` of the exact multi-affine
    extension at the exact vertex and ``G̃`` the one :func:`_vertex_norms_squared` computes in
    floating point (docs/jacobian_bounds.md, "A-priori round-off bound"). It follows the float
    code operation by operation with worst-case magnitudes, every bound rounded up."""
    axis_gap, rotation_gap = _geometry_deviation(problem)
    radius, input_error = _vertex_deviation(problem, lower, upper)
    root3 = math.sqrt(3.0) * (1 + 1e-15)
    m = problem.size
    axes_outer = [  # ||fl(ã ãᵀ) - a aᵀ||_F
        _uadd(_umul(d, _uadd(2.0, d)), _umul(_UNIT_ROUNDOFF, _uadd(1.0, d), _uadd(1.0, d)))
        for d in axis_gap
    ]
    unit = [_uadd(1.0, d) for d in axis_gap]
    rotation_norm = [_uadd(1.0, d) for d in rotation_gap]
    rotation_frob = [_uadd(root3, d) for d in rotation_gap]
    local: list[_Tracked | None] = [None] * m
    if problem.columns == "p":
        ell = _Tracked(float(np.linalg.norm(problem.tool)) * (1 + 1e-15), 0.0, 1.0)
        for i in range(m - 1, -1, -1):
            if problem.revolute[i]:
                ell, local[i] = _track_motion(ell, radius[i], input_error, axes_outer[i],
                                              axis_gap[i])
            else:
                travel = radius[i]
                step = _Tracked(travel, _uadd(_umul(travel, axis_gap[i]),
                                              _umul(_UNIT_ROUNDOFF, travel, unit[i])), 1.0)
                ell = _track_sum(ell, step, _uadd(ell.norm, travel))
            moved = _track_matmul(ell, rotation_gap[i], rotation_norm[i], rotation_frob[i], 1.0)
            offset = float(np.linalg.norm(problem.positions[i])) * (1 + 1e-15)
            ell = _track_sum(moved, _Tracked(offset, 0.0, 1.0), _uadd(moved.norm, offset))
    prefix = _Tracked(1.0, 0.0, root3)
    columns: list[_Tracked] = []
    for i in range(m):
        if problem.columns == "p" and problem.revolute[i]:
            vector = local[i]
            assert vector is not None
            error = _uadd(_umul(prefix.error, vector.computed_norm),
                          _umul(prefix.norm, vector.error),
                          _umul(_gamma(3), prefix.computed_frobenius, vector.computed_norm))
            columns.append(_Tracked(_umul(prefix.norm, vector.norm), error, 1.0))
        elif problem.columns == "p" or problem.revolute[i]:
            error = _uadd(_umul(prefix.error, unit[i]), _umul(prefix.norm, axis_gap[i]),
                          _umul(_gamma(3), prefix.computed_frobenius, unit[i]))
            columns.append(_Tracked(prefix.norm, error, 1.0))
        if i + 1 < m:
            if problem.revolute[i]:
                prefix = _track_motion(prefix, radius[i], input_error, axes_outer[i],
                                       axis_gap[i])[0]
            prefix = _track_matmul(prefix, rotation_gap[i + 1], rotation_norm[i + 1],
                                   rotation_frob[i + 1], 1.0)
    if not columns:
        return 0.0
    size = math.sqrt(_uadd(*[_umul(c.norm, c.norm) for c in columns])) * (1 + 1e-15)
    error = math.sqrt(_uadd(*[_umul(c.error, c.error) for c in columns])) * (1 + 1e-15)
    computed = _uadd(size, error)
    return _uadd(_umul(error, _uadd(size, size, error)),
                 _umul(_gamma(len(columns)), computed, computed))


def _interval_axis_partition_bound(chain: SerialChain) -> float:
    """:func:`_axis_partition_bound` in outward-rounded interval arithmetic, on the exact
    geometry of the float model (the upper end)."""
    revolute = chain.revolute_mask
    indices = np.flatnonzero(revolute)
    if indices.size == 0:
        return 0.0
    joints = chain.joints
    rotations = [_interval_rotation(np.asarray(j.origin_quaternion)) for j in joints]
    cosines = []
    for first, second in zip(indices[:-1], indices[1:], strict=True):
        direction = _interval_unit(np.asarray(joints[second].axis))
        for j in range(second, first, -1):
            direction = _imatvec(rotations[j], direction)
        axis = _interval_unit(np.asarray(joints[first].axis))
        dot = axis[0] * direction[0] + axis[1] * direction[1] + axis[2] * direction[2]
        cosines.append(min(1.0, float(dot.abs_upper())))
    best = [0.0, 1.0]
    for k in range(2, indices.size + 1):
        single = float(_up(np.float64(best[k - 1] + 1.0)))
        pair = float(_up(_up(np.float64(best[k - 2] + 1.0)) + cosines[k - 2]))
        best.append(min(single, pair))
    return float(_Interval(best[indices.size]).sqrt().hi)


def _interval_lever_bound(chain: SerialChain) -> float:
    """:func:`_lever_bound` in outward-rounded interval arithmetic (the upper end)."""
    def length(vector: Any) -> _Interval:
        parts = [_Interval(float(v)) for v in vector]
        return (parts[0].square() + parts[1].square() + parts[2].square()).sqrt()

    joints = chain.joints
    offsets = [length(j.origin_position) for j in joints]
    tool = length(chain.tool_position)
    travel = [max(abs(j.lower), abs(j.upper)) if j.kind == "prismatic" else 0.0 for j in joints]
    squares = _Interval(0.0)
    for i, joint in enumerate(joints):
        if joint.kind == "revolute":
            lever = tool
            for distance in travel[i:]:
                lever = lever + distance
            for offset in offsets[i + 1 :]:
                lever = lever + offset
            squares = squares + lever.square()
        else:
            squares = squares + 1.0
    return float(squares.sqrt().hi)


# ------------------------------------------------------------------- public functions
_CACHE: dict[tuple[str, float, int, bool], JacobianCertificate] = {}
_SAMPLED_CACHE: dict[tuple[str, int, int], tuple[float, float]] = {}
_LOCK = threading.Lock()


def clear_jacobian_bounds_cache() -> None:
    """Forget every cached bound and sampled estimate (the next call recomputes)."""
    with _LOCK:
        _CACHE.clear()
        _SAMPLED_CACHE.clear()


#: Version of the stored-partition file format; part of the file's key.
PARTITION_FORMAT = 1


def partition_cache_dir() -> Path | None:
    """Where stored partitions live: ``$QVERIFY_CACHE_DIR`` if set (non-empty), else
    ``$XDG_CACHE_HOME/qverify``, else ``~/.cache/qverify``; None when no home is known."""
    explicit = os.environ.get("QVERIFY_CACHE_DIR")
    if explicit:
        return Path(explicit)
    xdg = os.environ.get("XDG_CACHE_HOME")
    if xdg and os.path.isabs(xdg):
        return Path(xdg) / "qverify"
    try:
        return Path.home() / ".cache" / "qverify"
    except (RuntimeError, KeyError, OSError):
        return None


def _partition_file_key(key: str, tolerance: float, max_evaluations: int,
                        within_limits: bool) -> dict[str, Any]:
    return {
        "format": PARTITION_FORMAT,
        "method": METHOD_VERSION,
        "geometry": key,
        "tolerance": float(tolerance),
        "max_evaluations": int(max_evaluations),
        "within_limits": bool(within_limits),
    }


def partition_cache_path(chain: SerialChain, tolerance: float = DEFAULT_TOLERANCE,
                         max_evaluations: int = DEFAULT_MAX_EVALUATIONS, *,
                         within_limits: bool = True) -> Path | None:
    """The file the partitions of ``chain``'s bounds are stored in (None without a cache
    directory): named by a hash of :func:`chain_geometry_key`, :data:`METHOD_VERSION`,
    :data:`PARTITION_FORMAT`, the tolerance, the budget and ``within_limits``."""
    directory = partition_cache_dir()
    if directory is None:
        return None
    fields = _partition_file_key(chain_geometry_key(chain), tolerance, max_evaluations,
                                 within_limits)
    name = hashlib.sha256(json.dumps(fields, sort_keys=True).encode()).hexdigest()[:40]
    return directory / f"jacobian-partition-{name}.json"


def _load_partitions(path: Path | None, fields: dict[str, Any]) -> dict[str, Any]:
    """The stored records ``{"kJp": ..., "kJo": ...}`` at ``path`` if the file is readable,
    is JSON and is for exactly ``fields``; else ``{}``. Nothing read here is trusted: it only
    says which boxes to recompute."""
    if path is None:
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    if not isinstance(data, dict) or data.get("key") != fields:
        return {}
    records = data.get("norms")
    if not isinstance(records, dict):
        return {}
    return {name: records[name] for name in ("kJp", "kJo") if isinstance(records.get(name), dict)}


def _store_partitions(path: Path | None, fields: dict[str, Any],
                      records: dict[str, dict[str, Any] | None]) -> None:
    """Write the records atomically (a temporary file renamed); an unwritable directory or a
    full disk only means nothing is stored."""
    if path is None:
        return
    text = json.dumps({"key": fields, "norms": records}, separators=(",", ":"))
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        handle, temporary = tempfile.mkstemp(prefix=".partition-", dir=path.parent)
        try:
            with os.fdopen(handle, "w", encoding="utf-8") as stream:
                stream.write(text)
            os.replace(temporary, path)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(temporary)
            raise
    except OSError:
        pass


def certify_jacobian_bounds(
    chain: SerialChain,
    tolerance: float = DEFAULT_TOLERANCE,
    max_evaluations: int = DEFAULT_MAX_EVALUATIONS,
    *,
    within_limits: bool = True,
    use_cache: bool = True,
    stored_partitions: bool = True,
) -> JacobianCertificate:
    """Proved ``kJp`` and ``kJo`` of ``chain`` over its joint box, with their evidence.

    ``tolerance`` (in (0, 1)) is where the branch and bound stops: each bound is then within
    ``1 + tolerance`` of a configuration it evaluated, unless ``max_evaluations`` ran out first
    (``converged`` False; the bound, still proved, is looser). ``within_limits=False`` proves
    the bounds for every angle of every revolute joint instead (prismatic joints keep their
    limits), for a certificate that must not assume the joints stay within their limits.
    Cached in-process per :func:`chain_geometry_key` and the parameters (``use_cache``).

    With ``stored_partitions`` (the default), a search's final partition is written to
    :func:`partition_cache_path`, and a later process replays it instead of searching: every
    box bound and the interval confirmation are recomputed on the replayed boxes, so the bound
    is proved as a fresh search proves it (``ProvedNorm.source`` says which ran). A missing,
    corrupt or foreign file, or one whose replay proves a looser bound than it records, means
    a fresh search (and a new file). Raises :class:`ModelError` when ``||J_p||`` is unbounded
    (a prismatic joint with infinite limits after a revolute joint).
    """
    if isinstance(tolerance, bool) or not isinstance(tolerance, (int, float)):
        raise JacobianBoundsError(f"tolerance: expected a number in (0, 1), found {tolerance!r}")
    if not 0.0 < float(tolerance) < 1.0:
        raise JacobianBoundsError(f"tolerance: expected a number in (0, 1), found {tolerance!r}")
    if isinstance(max_evaluations, bool) or not isinstance(max_evaluations, (int, np.integer)):
        raise JacobianBoundsError(
            f"max_evaluations: expected a positive integer, found {max_evaluations!r}"
        )
    if max_evaluations <= 0:
        raise JacobianBoundsError(
            f"max_evaluations: expected a positive integer, found {max_evaluations!r}"
        )
    key = chain_geometry_key(chain)
    cache_key = (key, float(tolerance), int(max_evaluations), bool(within_limits))
    if use_cache:
        with _LOCK:
            cached = _CACHE.get(cache_key)
        if cached is not None:
            return cached
    started = time.perf_counter()
    position_problem = _position_problem(chain, within_limits)  # raises if unbounded
    fields = _partition_file_key(key, float(tolerance), int(max_evaluations), within_limits)
    path = (
        partition_cache_path(chain, float(tolerance), int(max_evaluations),
                             within_limits=within_limits)
        if stored_partitions else None
    )
    stored = _load_partitions(path, fields)
    position, position_record = _prove_norm(
        position_problem,
        float(tolerance),
        int(max_evaluations),
        (_lever_bound(chain), "lever", _interval_lever_bound(chain)),
        stored=stored.get("kJp"),
    )
    orientation, orientation_record = _prove_norm(
        _orientation_problem(chain, within_limits),
        float(tolerance),
        int(max_evaluations),
        (_axis_partition_bound(chain), "axis_partition", _interval_axis_partition_bound(chain)),
        stored=stored.get("kJo"),
    )
    # Store when a norm that has something to store was searched afresh.
    if any(
        record is not None and proved.source == "search"
        for proved, record in ((position, position_record), (orientation, orientation_record))
    ):
        _store_partitions(path, fields, {"kJp": position_record, "kJo": orientation_record})
    certificate = JacobianCertificate(
        position, orientation, key, float(tolerance), time.perf_counter() - started
    )
    if use_cache:
        with _LOCK:
            _CACHE[cache_key] = certificate
    return certificate


def proved_jacobian_bounds(chain: SerialChain) -> tuple[float, float]:
    """``(kJp, kJo)``: proved bounds on ``sup ||J_p||_2`` and ``sup ||J_o||_2`` over the joint
    limits of ``chain`` (see :func:`certify_jacobian_bounds`)."""
    certificate = certify_jacobian_bounds(chain)
    return certificate.kJp.bound, certificate.kJo.bound


def _limits(chain: SerialChain) -> tuple[Array, Array]:
    lower = np.where(np.isfinite(chain.lower_limits), chain.lower_limits, -np.pi)
    upper = np.where(np.isfinite(chain.upper_limits), chain.upper_limits, np.pi)
    return lower, upper


def sampled_jacobian_norms(
    chain: SerialChain, samples: int = 20000, refine: int = 8, seed: int = 0
) -> tuple[float, float]:
    """Largest ``||J_p||_2`` and ``||J_o||_2`` found by sampling and local maximisation."""
    rng = np.random.default_rng(seed)
    lower, upper = _limits(chain)
    q = rng.uniform(lower, upper, size=(samples, chain.dof))
    jacobian = chain.jacobian(q)
    results = []
    for rows in (slice(0, 3), slice(3, 6)):
        norms = np.linalg.norm(jacobian[:, rows], ord=2, axis=(1, 2))
        best = float(np.max(norms))
        for start in q[np.argsort(norms)[norms.size - refine:]] if refine > 0 else ():

            def negative_norm(x: np.ndarray, rows: slice = rows) -> float:
                return -float(np.linalg.norm(chain.jacobian(x)[rows], ord=2))

            found = minimize(
                negative_norm, start, method="L-BFGS-B", bounds=list(zip(lower, upper, strict=True))
            )
            best = max(best, -float(found.fun))
        results.append(best)
    return results[0], results[1]


def jacobian_bounds(chain: SerialChain, samples: int = 20000, seed: int = 0) -> JacobianBounds:
    """Proved bounds and sampled estimates for ``chain``, both cached per arm model.

    The estimate is the largest norm over ``samples`` uniform configurations and the real
    configurations the certificate evaluated (its leaf centres and the stored maximiser, its
    ``lower``); the local maximisation of :func:`sampled_jacobian_norms` runs only for a norm
    the certificate has no such configuration for (it finds the same maximiser: the two agree
    to 1e-10 on every bundled arm)."""
    certificate = certify_jacobian_bounds(chain)
    key = (certificate.key, int(samples), int(seed))
    with _LOCK:
        sampled = _SAMPLED_CACHE.get(key)
    if sampled is None:
        lowers = (certificate.kJp.lower, certificate.kJo.lower)
        refine = 0 if all(value > 0 for value in lowers) else 8
        found = sampled_jacobian_norms(chain, samples, refine=refine, seed=seed)
        sampled = (max(found[0], lowers[0]), max(found[1], lowers[1]))
        with _LOCK:
            _SAMPLED_CACHE[key] = sampled
    return JacobianBounds(
        certificate.kJp.bound,
        certificate.kJo.bound,
        sampled[0],
        sampled[1],
        samples,
        kJp_lower=certificate.kJp.lower,
        kJo_lower=certificate.kJo.lower,
        method=f"kJp: {certificate.kJp.method}, kJo: {certificate.kJo.method}",
        seconds=certificate.seconds,
        interval_confirmed=certificate.kJp.interval_confirmed
        and certificate.kJo.interval_confirmed,
        interval_leaves=certificate.kJp.interval_leaves + certificate.kJo.interval_leaves,
        interval_seconds=certificate.kJp.interval_seconds + certificate.kJo.interval_seconds,
    )
