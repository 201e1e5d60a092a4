"""Orientation paths on S^3 (Section 4 of Campa & Camarillo (2008)).

Quaternions are scalar first (wxyz), shape (..., 4); angular velocities are in the base frame.

* :func:`minimal_rotation` — the minimal angle/axis displacement, Eq. (42).
* :func:`slerp` — spherical linear interpolation, Eq. (43).
* :func:`squad` — spherical cubic interpolation through several waypoints
  (Shoemake 1987; Dam, Koch & Lillholm 1998), with exact first and second derivatives in the
  path parameter, computed by second-order forward differentiation ("jets").

A path object maps ``h ∈ [0, 1]`` to ``xi(h)``, ``xi'(h)`` and ``xi''(h)``; a time law
turns these into ``xi_d``, ``w_d = 2 E(xi_d)^T xi_d_dot`` (19, 44) and ``w_d_dot``.

References
----------
.. [1] K. Shoemake, "Quaternion calculus and fast animation", SIGGRAPH course notes, 1987.
.. [2] E. B. Dam, M. Koch and M. Lillholm, "Quaternions, interpolation and animation",
   Tech. Rep. DIKU-TR-98/5, University of Copenhagen, 1998.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from qverify._validation import check_unit_quaternions
from qverify.errors import PlanningError
from qverify.quaternion import _product, quaternion_exp, quaternion_log

Array = NDArray[np.float64]

_CONJ = np.array([1.0, -1.0, -1.0, -1.0])

__all__ = [
    "minimal_rotation",
    "align_hemisphere",
    "slerp",
    "slerp_derivative",
    "GeodesicPath",
    "SquadPath",
    "squad_control_points",
    "squad",
]


def minimal_rotation(
    xi_start: ArrayLike, xi_end: ArrayLike, *, shortest: bool = True
) -> tuple[float, Array]:
    """Angle ``theta~`` (rad) and base-frame unit axis ``u~`` taking ``xi_start`` to ``xi_end``.

    Eq. (42) of Campa & Camarillo (2008):
    ``theta~ = 2 acos(eta_o eta_d + eps_o^T eps_d)``,
    ``u~ ∝ eta_o eps_d - eta_d eps_o + S(eps_o) eps_d``, so that
    ``xi_end = [cos(theta~/2), sin(theta~/2) u~] ⊗ xi_start``.

    With ``shortest`` (default) ``xi_end`` is first replaced by ``-xi_end`` when that is nearer,
    so ``theta~ ∈ [0, π]``. At ``theta~ = 0`` the axis is undefined; ``[0, 0, 0]`` is returned
    and callers must treat the path as a constant orientation.
    """
    xi_o = check_unit_quaternions(xi_start, "xi_start").reshape(4)
    xi_d = check_unit_quaternions(xi_end, "xi_end").reshape(4)
    if shortest:
        xi_d = align_hemisphere(xi_d, xi_o)
    eta_o, eps_o = xi_o[0], xi_o[1:]
    eta_d, eps_d = xi_d[0], xi_d[1:]
    vector = eta_o * eps_d - eta_d * eps_o + np.cross(eps_o, eps_d)
    cosine = float(eta_o * eta_d + eps_o @ eps_d)
    sine = float(np.linalg.norm(vector))
    # atan2 instead of acos keeps precision for small angles; it equals (42) on S^3.
    theta = 2.0 * math.atan2(sine, cosine)
    if sine < 1e-15:
        return (0.0 if cosine > 0 else 2.0 * math.pi), np.zeros(3)
    return theta, vector / sine


def align_hemisphere(xi: ArrayLike, reference: ArrayLike) -> Array:
    """``xi`` or ``-xi``, whichever has a non-negative dot product with ``reference``."""
    xi = np.asarray(xi, dtype=float)
    reference = np.asarray(reference, dtype=float)
    dot = np.sum(xi * reference, axis=-1, keepdims=True)
    return np.where(dot < 0.0, -xi, xi)


def slerp(xi_start: ArrayLike, xi_end: ArrayLike, h: ArrayLike, *, shortest: bool = True) -> Array:
    """Spherical linear interpolation, Eq. (43) of Campa & Camarillo (2008), shape (..., 4).

    ``xi(h) = [sin((1-h) Ω) xi_o + sin(h Ω) xi_d] / sin Ω`` with ``Ω = acos(xi_o^T xi_d)``.
    ``shortest`` flips ``xi_d`` into ``xi_o``'s hemisphere first. As ``Ω → 0`` the weights
    tend to ``1 - h`` and ``h``; that limit is used below ``Ω = 1e-6`` (then renormalised).
    """
    xi_o = check_unit_quaternions(xi_start, "xi_start")
    xi_d = check_unit_quaternions(xi_end, "xi_end")
    if shortest:
        xi_d = align_hemisphere(xi_d, xi_o)
    h = np.asarray(h, dtype=float)[..., None]
    omega, weight_o, weight_d, _, _ = _slerp_weights(xi_o, xi_d, h)
    out = weight_o * xi_o + weight_d * xi_d
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def _slerp_weights(xi_o: Array, xi_d: Array, h: Array):
    cosine = np.clip(np.sum(xi_o * xi_d, axis=-1, keepdims=True), -1.0, 1.0)
    omega = np.arccos(cosine)
    small = omega < 1e-6
    sin_omega = np.where(small, 1.0, np.sin(omega))
    weight_o = np.where(small, 1.0 - h, np.sin((1.0 - h) * omega) / sin_omega)
    weight_d = np.where(small, h, np.sin(h * omega) / sin_omega)
    dweight_o = np.where(small, -1.0, -omega * np.cos((1.0 - h) * omega) / sin_omega)
    dweight_d = np.where(small, 1.0, omega * np.cos(h * omega) / sin_omega)
    return omega, weight_o, weight_d, dweight_o, dweight_d


def slerp_derivative(xi_start: ArrayLike, xi_end: ArrayLike, h: ArrayLike) -> Array:
    """``d xi / dh`` of :func:`slerp` (shortest path), from differentiating (43), (..., 4)."""
    xi_o = check_unit_quaternions(xi_start, "xi_start")
    xi_d = align_hemisphere(check_unit_quaternions(xi_end, "xi_end"), xi_o)
    h = np.asarray(h, dtype=float)[..., None]
    _, _, _, dweight_o, dweight_d = _slerp_weights(xi_o, xi_d, h)
    return dweight_o * xi_o + dweight_d * xi_d


@dataclass(frozen=True)
class GeodesicPath:
    """The minimal rotation from ``start`` to ``end`` (a great arc of S^3).

    ``method="angle_axis"`` evaluates it by (42): ``xi(h) = exp(h θ~/2 u~) ⊗ xi_o``;
    ``method="slerp"`` evaluates the same arc by (43). Either way the base-frame angular
    velocity is ``w = θ~ u~ h_dot``, so ``sup ||w||`` is ``θ~`` times the time law's peak speed.
    """

    start: Array
    end: Array
    method: str = "slerp"

    def __post_init__(self) -> None:
        start = check_unit_quaternions(self.start, "start").reshape(4)
        end = align_hemisphere(check_unit_quaternions(self.end, "end").reshape(4), start)
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "end", end)
        if self.method not in ("slerp", "angle_axis"):
            raise PlanningError(
                f"interpolation: expected 'slerp' or 'angle_axis', found {self.method!r}"
            )
        angle, axis = minimal_rotation(start, end)
        object.__setattr__(self, "angle", angle)
        object.__setattr__(self, "axis", axis)

    def evaluate(self, h: ArrayLike) -> tuple[Array, Array, Array]:
        """``xi(h)`` and the constant rates ``w / h_dot = w_dot / h_ddot = θ~ u~``."""
        h = np.asarray(h, dtype=float)
        if self.method == "slerp":
            xi = slerp(self.start, self.end, h)
        else:
            half = 0.5 * self.angle * h[..., None]
            rotation = np.concatenate([np.cos(half), np.sin(half) * self.axis], axis=-1)
            xi = _product(rotation, self.start)
        rate = np.broadcast_to(self.angle * self.axis, h.shape + (3,))
        return xi, rate, rate

    def angular_velocity(self, h: ArrayLike, h_dot: ArrayLike, h_ddot: ArrayLike):
        """``xi_d``, ``w_d``, ``w_d_dot`` for path parameter ``h`` and its derivatives."""
        xi, rate, _ = self.evaluate(h)
        h_dot = np.asarray(h_dot, dtype=float)[..., None]
        h_ddot = np.asarray(h_ddot, dtype=float)[..., None]
        return xi, rate * h_dot, rate * h_ddot


# ----------------------------------------------------------------------------- squad


def squad_control_points(waypoints: ArrayLike) -> Array:
    """Inner control points ``s_i = q_i ⊗ exp(-(log(q_i^* q_{i+1}) + log(q_i^* q_{i-1})) / 4)``.

    The waypoints (N, 4) are first put in a common hemisphere, each one with its predecessor;
    ``s_0 = q_0`` and ``s_{N-1} = q_{N-1}``. Returns (aligned waypoints, control points).
    """
    q = check_unit_quaternions(waypoints, "waypoints").reshape(-1, 4).copy()
    for i in range(1, len(q)):
        q[i] = align_hemisphere(q[i], q[i - 1])
    s = q.copy()
    for i in range(1, len(q) - 1):
        inverse = q[i] * _CONJ
        tangent = quaternion_log(_product(inverse, q[i + 1])) + quaternion_log(
            _product(inverse, q[i - 1])
        )
        s[i] = _product(q[i], quaternion_exp(-0.25 * tangent))
    return np.stack([q, s])


# Jets: arrays of shape (3, ..., k) holding a value and its first and second derivatives.


def _jet_product(a: Array, b: Array) -> Array:
    return np.stack(
        [
            _product(a[0], b[0]),
            _product(a[1], b[0]) + _product(a[0], b[1]),
            _product(a[2], b[0]) + 2.0 * _product(a[1], b[1]) + _product(a[0], b[2]),
        ]
    )


def _jet_scale(scalar: Array, vector: Array) -> Array:
    """Jet of ``scalar * vector`` (scalar (3, ..., 1), vector (3, ..., k))."""
    return np.stack(
        [
            scalar[0] * vector[0],
            scalar[1] * vector[0] + scalar[0] * vector[1],
            scalar[2] * vector[0] + 2.0 * scalar[1] * vector[1] + scalar[0] * vector[2],
        ]
    )


def _jet_function(value: Array, first: Array, second: Array, argument: Array) -> Array:
    """Jet of ``f(x)`` from ``f, f', f''`` at ``x`` and the jet of ``x``."""
    return np.stack([value, first * argument[1], second * argument[1] ** 2 + first * argument[2]])


def _sinc_sqrt(u: Array) -> tuple[Array, Array, Array]:
    """``f(u) = sin(√u)/√u`` and its first two derivatives in ``u``, stable at ``u = 0``."""
    series = u < 0.25
    # Series: f = Σ (-1)^k u^k / (2k+1)!
    f = np.zeros_like(u)
    f1 = np.zeros_like(u)
    f2 = np.zeros_like(u)
    us = np.where(series, u, 0.0)
    for k in range(12):
        c = (-1.0) ** k / math.factorial(2 * k + 1)
        f += c * us**k
        if k >= 1:
            f1 += c * k * us ** (k - 1)
        if k >= 2:
            f2 += c * k * (k - 1) * us ** (k - 2)
    r = np.sqrt(np.where(series, 1.0, u))
    s, c = np.sin(r), np.cos(r)
    closed_f = s / r
    closed_f1 = (r * c - s) / (2.0 * r**3)
    closed_f2 = (3.0 * s - 3.0 * r * c - r**2 * s) / (4.0 * r**5)
    return (
        np.where(series, f, closed_f),
        np.where(series, f1, closed_f1),
        np.where(series, f2, closed_f2),
    )


def _jet_exp(v: Array) -> Array:
    """Jet of ``exp([0, v]) = [cos|v|, sin|v|/|v| v]`` for a vector jet ``v`` (3, ..., 3)."""
    u = np.stack(
        [
            np.sum(v[0] * v[0], axis=-1, keepdims=True),
            2.0 * np.sum(v[0] * v[1], axis=-1, keepdims=True),
            2.0 * np.sum(v[1] * v[1] + v[0] * v[2], axis=-1, keepdims=True),
        ]
    )
    sinc, sinc1, sinc2 = _sinc_sqrt(u[0])
    cos_value = np.cos(np.sqrt(u[0]))
    # d/du cos(√u) = -sinc/2, d²/du² = -sinc'/2
    cosine = _jet_function(cos_value, -0.5 * sinc, -0.5 * sinc1, u)
    scale = _jet_function(sinc, sinc1, sinc2, u)
    return np.concatenate([cosine, _jet_scale(scale, v)], axis=-1)


def _arcsin_ratio(u: Array) -> tuple[Array, Array, Array]:
    """``a(u) = asin(√u)/√u`` and two derivatives, for ``0 <= u < 1`` (series near 0)."""
    series = u < 0.25
    us = np.where(series, u, 0.0)
    a = np.zeros_like(u)
    a1 = np.zeros_like(u)
    a2 = np.zeros_like(u)
    for k in range(40):
        c = math.comb(2 * k, k) / (4.0**k * (2 * k + 1))
        a += c * us**k
        if k >= 1:
            a1 += c * k * us ** (k - 1)
        if k >= 2:
            a2 += c * k * (k - 1) * us ** (k - 2)
    uc = np.where(series, 0.5, u)
    r = np.sqrt(uc)
    phi = np.arcsin(r)
    root = np.sqrt(1.0 - uc)
    closed = phi / r
    # a' = (1/root - a) / (2u), a'' = (d/du 1/root - a') / (2u) - (1/root - a) / (2u^2)
    closed1 = (1.0 / root - phi / r) / (2.0 * uc)
    closed2 = ((0.5 / root**3) - closed1) / (2.0 * uc) - (1.0 / root - closed) / (2.0 * uc**2)
    return (
        np.where(series, a, closed),
        np.where(series, a1, closed1),
        np.where(series, a2, closed2),
    )


def _jet_log(c: Array) -> Array:
    """Jet of ``log(c) = atan2(|eps|, eta) eps/|eps|`` for a unit-quaternion jet ``c``.

    Writes ``log(c) = k(eta) eps`` with ``k = acos(eta) / sqrt(1 - eta^2)``: for ``eta > 0``
    ``k = a(u)``, ``u = 1 - eta^2 = |eps|^2``, smooth through ``eps = 0``; for ``eta <= 1/2``
    ``k = φ / sin φ``, ``φ = acos eta``, with derivatives in closed form.
    """
    eta = c[:, ..., :1]
    eps = c[:, ..., 1:]
    u_value = np.sum(eps[0] * eps[0], axis=-1, keepdims=True)
    positive = eta[0] > 0.5  # u < 3/4: the series/closed form in u is well conditioned
    a, a1, a2 = _arcsin_ratio(np.where(positive, np.minimum(u_value, 0.75), 0.1))
    # k(eta) = a(1 - eta^2): k' = -2 eta a', k'' = 4 eta^2 a'' - 2 a'
    k_pos = a
    k1_pos = -2.0 * eta[0] * a1
    k2_pos = 4.0 * eta[0] ** 2 * a2 - 2.0 * a1
    phi = np.arccos(np.clip(eta[0], -1.0, 1.0))
    sin_phi = np.where(positive, 1.0, np.maximum(np.sin(phi), 1e-300))
    cos_phi = np.cos(phi)
    k_neg = phi / sin_phi
    k1_neg = -(sin_phi - phi * cos_phi) / sin_phi**3
    k2_neg = (phi * sin_phi**2 - 3.0 * cos_phi * (sin_phi - phi * cos_phi)) / sin_phi**5
    k = _jet_function(
        np.where(positive, k_pos, k_neg),
        np.where(positive, k1_pos, k1_neg),
        np.where(positive, k2_pos, k2_neg),
        eta,
    )
    return _jet_scale(k, eps)


def _jet_slerp(a: Array, b: Array, g: Array) -> Array:
    """Jet of ``slerp(A, B, g) = A ⊗ exp(g log(A^* ⊗ B))`` (no hemisphere flip)."""
    relative = _jet_product(a * _CONJ, b)
    return _jet_product(a, _jet_exp(_jet_scale(g, _jet_log(relative))))


def _geodesic_jet(q: Array, log_step: Array, h: Array) -> Array:
    """Jet in ``h`` of ``q ⊗ exp(h v)``: derivatives ``X ⊗ [0, v]`` and ``X ⊗ [-|v|^2, 0]``."""
    value = _product(q, quaternion_exp(h[..., None] * log_step))
    pure = np.concatenate([[0.0], log_step])
    square = np.array([-(log_step @ log_step), 0.0, 0.0, 0.0])
    return np.stack([value, _product(value, pure), _product(value, square)])


def squad(
    q_i: Array, q_next: Array, s_i: Array, s_next: Array, h: ArrayLike
) -> tuple[Array, Array, Array]:
    """``squad(h) = slerp(slerp(q_i, q_{i+1}, h), slerp(s_i, s_{i+1}, h), 2h(1-h))``.

    Returns ``xi(h)``, ``xi'(h)``, ``xi''(h)`` (each (..., 4)), exact to rounding.
    """
    h = np.asarray(h, dtype=float)
    outer = _geodesic_jet(q_i, quaternion_log(_product(q_i * _CONJ, q_next)), h)
    inner = _geodesic_jet(s_i, quaternion_log(_product(s_i * _CONJ, s_next)), h)
    g = np.stack([2.0 * h * (1.0 - h), 2.0 - 4.0 * h, np.full_like(h, -4.0)])[..., None]
    jet = _jet_slerp(outer, inner, g)
    return jet[0], jet[1], jet[2]


@dataclass(frozen=True)
class SquadPath:
    """Segment ``index`` of the squad spline through ``waypoints`` (N, 4)."""

    points: Array  # (2, N, 4): aligned waypoints and control points
    index: int

    @classmethod
    def segments(cls, waypoints: ArrayLike) -> list[SquadPath]:
        points = squad_control_points(waypoints)
        return [cls(points, i) for i in range(points.shape[1] - 1)]

    @property
    def start(self) -> Array:
        return self.points[0, self.index]

    @property
    def end(self) -> Array:
        return self.points[0, self.index + 1]

    def evaluate(self, h: ArrayLike) -> tuple[Array, Array, Array]:
        q, s = self.points
        i = self.index
        return squad(q[i], q[i + 1], s[i], s[i + 1], h)

    def angular_velocity(self, h: ArrayLike, h_dot: ArrayLike, h_ddot: ArrayLike):
        """``xi_d``, ``w_d = 2 E^T xi_dot`` (19) and ``w_d_dot = 2 E^T xi_ddot``."""
        xi, d1, d2 = self.evaluate(h)
        h_dot = np.asarray(h_dot, dtype=float)[..., None]
        h_ddot = np.asarray(h_ddot, dtype=float)[..., None]
        xi_dot = d1 * h_dot
        xi_ddot = d2 * h_dot**2 + d1 * h_ddot
        # d/dt (E^T xi_dot) = E(xi_dot)^T xi_dot + E^T xi_ddot, and E(x)^T x = 0 for any x.
        return xi, _angular(xi, xi_dot), _angular(xi, xi_ddot)

    def enclose(self, h_low: ArrayLike, h_high: ArrayLike) -> list[_Interval] | None:
        """Proved boxes of ``xi``, ``xi'``, ``xi''`` over cells ``[h_low, h_high]``; see
        :func:`squad_enclosure`."""
        q, s = self.points
        i = self.index
        return squad_enclosure(q[i], q[i + 1], s[i], s[i + 1], h_low, h_high)


def _angular(xi: Array, rate: Array) -> Array:
    """``2 E(xi)^T rate`` (Eq. (19)) without input checks."""
    eta, eps = xi[..., :1], xi[..., 1:]
    return 2.0 * (eta * rate[..., 1:] - rate[..., :1] * eps + np.cross(eps, rate[..., 1:]))


# ------------------------------------------------------------- proved enclosures (squad)
#
# Interval arithmetic on numpy arrays: each quantity is a pair of arrays (lower, upper)
# holding every value the exact function takes on a cell of the path parameter. Every
# arithmetic result is moved outward by one ulp (np.nextafter), which covers the
# round-to-nearest error of one IEEE operation; the transcendental pieces (sin, cos, the
# asin(√u)/√u ratio) are widened by a relative 1e-13 plus 1e-15, far above the few-ulp error
# of their float evaluation. Callers multiply their final bound by a further safety factor.


def _down(x: Array) -> Array:
    return np.nextafter(x, -np.inf)


def _up(x: Array) -> Array:
    return np.nextafter(x, np.inf)


def _loose(lower: Array, upper: Array) -> _Interval:
    """A float-evaluated range widened for transcendental-function error."""
    lower = np.asarray(lower, dtype=float)
    upper = np.asarray(upper, dtype=float)
    return _Interval(
        lower - 1e-13 * np.abs(lower) - 1e-15, upper + 1e-13 * np.abs(upper) + 1e-15
    )


class _Interval:
    """Elementwise intervals ``[lo, hi]`` (numpy arrays, broadcasting like numpy)."""

    __slots__ = ("lo", "hi")

    def __init__(self, lo: ArrayLike, hi: ArrayLike | None = None) -> None:
        self.lo = np.asarray(lo, dtype=float)
        self.hi = self.lo if hi is None else np.asarray(hi, dtype=float)

    def __getitem__(self, key) -> _Interval:
        return _Interval(self.lo[key], self.hi[key])

    def __add__(self, other) -> _Interval:
        other = _as_interval(other)
        return _Interval(_down(self.lo + other.lo), _up(self.hi + other.hi))

    __radd__ = __add__

    def __neg__(self) -> _Interval:
        return _Interval(-self.hi, -self.lo)

    def __sub__(self, other) -> _Interval:
        return self + (-_as_interval(other))

    def __rsub__(self, other) -> _Interval:
        return _as_interval(other) + (-self)

    def __mul__(self, other) -> _Interval:
        other = _as_interval(other)
        a, b = self.lo * other.lo, self.lo * other.hi
        c, d = self.hi * other.lo, self.hi * other.hi
        lower = np.minimum(np.minimum(a, b), np.minimum(c, d))
        upper = np.maximum(np.maximum(a, b), np.maximum(c, d))
        return _Interval(_down(lower), _up(upper))

    __rmul__ = __mul__

    def square(self) -> _Interval:
        """``x²``, which is never negative (tighter than ``x * x``)."""
        low2, high2 = self.lo * self.lo, self.hi * self.hi
        straddles = (self.lo <= 0.0) & (self.hi >= 0.0)
        lower = np.where(straddles, 0.0, np.minimum(low2, high2))
        return _Interval(np.maximum(_down(lower), 0.0), _up(np.maximum(low2, high2)))

    def sum(self) -> _Interval:
        """Sum over the last axis, keeping it (size 1)."""
        out = self[..., 0:1]
        for k in range(1, self.lo.shape[-1]):
            out = out + self[..., k : k + 1]
        return out

    def magnitude(self) -> Array:
        """``max |x|`` over the interval."""
        return np.maximum(np.abs(self.lo), np.abs(self.hi))


def _as_interval(x) -> _Interval:
    return x if isinstance(x, _Interval) else _Interval(x)


def _istack(parts: list[_Interval], axis: int = -1) -> _Interval:
    return _Interval(np.stack([p.lo for p in parts], axis), np.stack([p.hi for p in parts], axis))


def _iconcat(parts: list[_Interval], axis: int = -1) -> _Interval:
    return _Interval(
        np.concatenate([p.lo for p in parts], axis), np.concatenate([p.hi for p in parts], axis)
    )


def _iproduct(a: _Interval, b: _Interval) -> _Interval:
    """Quaternion product on intervals (the formula of :func:`qverify.quaternion._product`)."""
    aw, ax, ay, az = (a[..., k] for k in range(4))
    bw, bx, by, bz = (b[..., k] for k in range(4))
    return _istack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + bw * ax + ay * bz - az * by,
            aw * by + bw * ay + az * bx - ax * bz,
            aw * bz + bw * az + ax * by - ay * bx,
        ]
    )


def upper_norm(x: _Interval) -> Array:
    """Proved ``max ||x||`` over a box ``x`` (..., k), rounded up."""
    return _up(np.sqrt(_up(np.sum(x.magnitude() ** 2, axis=-1) * (1.0 + 1e-15))))


def _icos_sin(angle: _Interval) -> tuple[_Interval, _Interval]:
    """Ranges of ``cos`` and ``sin`` over each angle interval (exact extremes, then widened)."""
    lo, hi = angle.lo, angle.hi

    def contains(points_offset: float) -> Array:
        # Is some point offset + 2πk inside [lo, hi]?
        k = np.ceil((lo - points_offset) / (2.0 * np.pi))
        return points_offset + 2.0 * np.pi * k <= hi

    results = []
    for function, top, bottom in ((np.cos, 0.0, np.pi), (np.sin, 0.5 * np.pi, 1.5 * np.pi)):
        a, b = function(lo), function(hi)
        lower, upper = np.minimum(a, b), np.maximum(a, b)
        upper = np.where(contains(top), 1.0, upper)
        lower = np.where(contains(bottom), -1.0, lower)
        results.append(_loose(lower, upper))
    return results[0], results[1]


def _series_range(coefficients: Array, u: _Interval) -> _Interval:
    """Range of ``Σ c_k u^k`` for ``u ≥ 0``: the positive and negative parts are each
    increasing in ``u``, so the sum lies in ``[P(lo) - N(hi), P(hi) - N(lo)]``."""
    positive = np.where(coefficients > 0.0, coefficients, 0.0)
    negative = np.where(coefficients < 0.0, -coefficients, 0.0)

    def horner(c: Array, x: Array) -> Array:
        out = np.zeros_like(x)
        for value in c[::-1]:
            out = out * x + value
        return out

    lo = np.maximum(u.lo, 0.0)
    hi = u.hi
    # Horner's rounding error is below (number of terms) ulp of P + N; the dropped terms of
    # the series below are under 1e-20 for u <= _SERIES_LIMIT.
    slack = 4.0 * len(coefficients) * 2.3e-16 * (horner(positive, hi) + horner(negative, hi))
    return _loose(
        horner(positive, lo) - horner(negative, hi) - slack,
        horner(positive, hi) - horner(negative, lo) + slack,
    )


_SERIES_TERMS = 24
# sin(√u)/√u = Σ (-1)^k u^k / (2k+1)! and its u-derivatives; cos(√u) follows from them.
_SINC = np.array([(-1.0) ** k / math.factorial(2 * k + 1) for k in range(_SERIES_TERMS + 2)])
_SINC_1 = np.array([_SINC[k + 1] * (k + 1) for k in range(_SERIES_TERMS)])
_SINC_2 = np.array([_SINC[k + 2] * (k + 2) * (k + 1) for k in range(_SERIES_TERMS)])
_COS = np.array([(-1.0) ** k / math.factorial(2 * k) for k in range(_SERIES_TERMS)])
# Past u = 9 the dropped terms could exceed 1e-20; the paths here have u = |g log| ² ≤ (π/2)².
_SERIES_LIMIT = 9.0


def _ijet_product(a: list[_Interval], b: list[_Interval]) -> list[_Interval]:
    return [
        _iproduct(a[0], b[0]),
        _iproduct(a[1], b[0]) + _iproduct(a[0], b[1]),
        _iproduct(a[2], b[0]) + 2.0 * _iproduct(a[1], b[1]) + _iproduct(a[0], b[2]),
    ]


def _ijet_scale(scalar: list[_Interval], vector: list[_Interval]) -> list[_Interval]:
    return [
        scalar[0] * vector[0],
        scalar[1] * vector[0] + scalar[0] * vector[1],
        scalar[2] * vector[0] + 2.0 * scalar[1] * vector[1] + scalar[0] * vector[2],
    ]


def _ijet_function(
    value: _Interval, first: _Interval, second: _Interval, argument: list[_Interval]
) -> list[_Interval]:
    return [value, first * argument[1], second * argument[1].square() + first * argument[2]]


def _igeodesic_jet(q: Array, log_step: Array, h: _Interval) -> list[_Interval]:
    """Enclosure of the jet of ``q ⊗ exp(h v)`` over ``h`` (``q`` (n, 4), ``v`` (n, 3)):
    ``exp(h v) = [cos hθ, sin hθ v/θ]`` with ``θ = |v|``, then the derivatives
    ``X ⊗ [0, v]`` and ``X ⊗ [-θ², 0]``."""
    theta = np.linalg.norm(log_step, axis=-1)
    safe = np.where(theta > 0.0, theta, 1.0)[..., None]
    theta_range = _Interval(_down(theta), _up(theta))
    cosine, sine = _icos_sin(h * theta_range)
    axis = _loose(log_step / safe, log_step / safe)  # zero when θ = 0 (then sin hθ = 0)
    rotation = _iconcat([cosine[..., None], sine[..., None] * axis])
    value = _iproduct(_Interval(q), rotation)
    pure = _Interval(np.concatenate([np.zeros_like(theta)[..., None], log_step], axis=-1))
    square = -np.sum(log_step * log_step, axis=-1, keepdims=True)
    zeros = np.zeros_like(log_step)
    square = _Interval(
        np.concatenate([_down(square * (1.0 + 1e-15)), zeros], axis=-1),
        np.concatenate([_up(square * (1.0 - 1e-15)), zeros], axis=-1),
    )
    return [value, _iproduct(value, pure), _iproduct(value, square)]


def _ijet_log(c: list[_Interval]) -> list[_Interval] | None:
    """Enclosure of the jet of ``log(c) = k(eta) eps``, ``k(eta) = a(1 - eta²)`` with
    ``a(u) = asin(√u)/√u`` (valid for ``eta > 0``). ``a`` has a power series with positive
    coefficients, so ``a``, ``a'``, ``a''`` are increasing in ``u`` and their ranges are their
    values at the ends of the range of ``u``. None when ``eta`` may reach 0 (not enclosed)."""
    eta = [part[..., :1] for part in c]
    eps = [part[..., 1:] for part in c]
    if np.any(eta[0].lo <= 1e-3):
        return None
    u = eps[0].square().sum()  # the float code's u = |eps|^2 as well
    if np.any(u.hi >= 1.0 - 1e-6):
        return None
    a_low = _arcsin_ratio(u.lo)
    a_high = _arcsin_ratio(u.hi)
    a, a1, a2 = (_loose(low, high) for low, high in zip(a_low, a_high, strict=True))
    k = a
    k1 = -2.0 * eta[0] * a1
    k2 = 4.0 * eta[0].square() * a2 - 2.0 * a1
    return _ijet_scale(_ijet_function(k, k1, k2, eta), eps)


def _ijet_exp(v: list[_Interval]) -> list[_Interval] | None:
    """Enclosure of the jet of ``exp([0, v]) = [cos √u, sinc(√u) v]``, ``u = |v|²``."""
    u = [
        v[0].square().sum(),
        2.0 * (v[0] * v[1]).sum(),
        2.0 * ((v[1].square()).sum() + (v[0] * v[2]).sum()),
    ]
    if np.any(u[0].hi > _SERIES_LIMIT):
        return None
    sinc = _series_range(_SINC[:_SERIES_TERMS], u[0])
    sinc1 = _series_range(_SINC_1, u[0])
    sinc2 = _series_range(_SINC_2, u[0])
    cosine_value = _series_range(_COS, u[0])
    cosine = _ijet_function(cosine_value, -0.5 * sinc, -0.5 * sinc1, u)
    scale = _ijet_function(sinc, sinc1, sinc2, u)
    return [
        _iconcat([c, s], axis=-1)
        for c, s in zip(cosine, _ijet_scale(scale, v), strict=True)
    ]


def squad_enclosure(
    q_i: ArrayLike,
    q_next: ArrayLike,
    s_i: ArrayLike,
    s_next: ArrayLike,
    h_low: ArrayLike,
    h_high: ArrayLike,
) -> list[_Interval] | None:
    """Proved boxes holding ``xi(h)``, ``xi'(h)``, ``xi''(h)`` of :func:`squad` for every
    ``h`` in each cell ``[h_low, h_high]`` (shape (n,)), each box (n, 4); the control
    quaternions are (4,) or one per cell (n, 4). Interval arithmetic on the same jet
    formulas, with the series of ``sin√u/√u`` and ``cos √u`` summed to 24 terms plus their
    remainder. None when a cell leaves the range where the enclosure is valid (the relative
    quaternion ``A^* ⊗ B`` reaching ``eta ≤ 10^-3``, or ``|g log(A^* B)|² > 9``)."""
    h_low = np.asarray(h_low, dtype=float)
    q_i, q_next, s_i, s_next = (
        np.broadcast_to(np.asarray(x, dtype=float), h_low.shape + (4,))
        for x in (q_i, q_next, s_i, s_next)
    )
    h = _Interval(_down(h_low), _up(np.asarray(h_high, dtype=float)))
    outer = _igeodesic_jet(q_i, quaternion_log(_product(q_i * _CONJ, q_next)), h)
    inner = _igeodesic_jet(s_i, quaternion_log(_product(s_i * _CONJ, s_next)), h)
    # g = 2h(1-h) is a concave parabola with its top at h = 1/2; g' = 2 - 4h; g'' = -4.
    g_ends = 2.0 * h.lo * (1.0 - h.lo), 2.0 * h.hi * (1.0 - h.hi)
    g_top = np.where((h.lo <= 0.5) & (h.hi >= 0.5), 0.5, np.maximum(*g_ends))
    g = _loose(np.minimum(*g_ends), g_top)
    g1 = _loose(2.0 - 4.0 * h.hi, 2.0 - 4.0 * h.lo)
    g2 = _Interval(np.full_like(h.lo, -4.0))
    g_jet = [part[..., None] for part in (g, g1, g2)]
    conjugate = _Interval(_CONJ)
    relative = _ijet_product([conjugate * part for part in outer], inner)
    log = _ijet_log(relative)
    if log is None:
        return None
    exponential = _ijet_exp(_ijet_scale(g_jet, log))
    if exponential is None:
        return None
    return _ijet_product(outer, exponential)


def _icross(a: _Interval, b: _Interval) -> _Interval:
    ax, ay, az = (a[..., k] for k in range(3))
    bx, by, bz = (b[..., k] for k in range(3))
    return _istack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx])


def angular_enclosure(xi: _Interval, rate: _Interval) -> _Interval:
    """Box holding ``2 E(xi)^T rate`` (Eq. (19)) for every ``xi``, ``rate`` in the boxes."""
    eta, eps = xi[..., :1], xi[..., 1:]
    vector = rate[..., 1:]
    return 2.0 * (eta * vector - rate[..., :1] * eps + _icross(eps, vector))
