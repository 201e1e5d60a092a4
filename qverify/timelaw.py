"""Time laws ``s(t)`` that turn a path parameter ``s ∈ [0, 1]`` into a trajectory.

Section 4 of Campa & Camarillo (2008): "a trajectory is a path on which a time law is
specified". Each law starts and ends at rest (``s_dot = 0``) and exposes its peak speed in
closed form, which bounds ``sup_t ||w_d(t)||`` for condition (64).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from qverify.errors import PlanningError

Array = NDArray[np.float64]

__all__ = ["TimeLaw", "QuinticTimeLaw", "TrapezoidalTimeLaw", "make_time_law", "TIME_LAWS"]


class TimeLaw:
    """``s(t)``, ``s_dot(t)``, ``s_ddot(t)`` on ``[0, duration]``, clamped outside."""

    duration: float

    def evaluate(self, t: ArrayLike) -> tuple[Array, Array, Array]:
        raise NotImplementedError

    def evaluate_scalar(self, t: float) -> tuple[float, float, float]:
        raise NotImplementedError

    @property
    def peak_speed(self) -> float:
        """``max_t |s_dot(t)|`` in closed form."""
        raise NotImplementedError

    @property
    def peak_acceleration(self) -> float:
        """``max_t |s_ddot(t)|`` in closed form."""
        raise NotImplementedError

    @property
    def breakpoints(self) -> Array:
        """Ends of the smooth pieces of ``s`` on ``[0, T]``: ``s_ddot`` may jump only there."""
        raise NotImplementedError

    def _piece(self, index: int, t: Array) -> tuple[Array, Array, Array]:
        """``s``, ``s_dot``, ``s_ddot`` by piece ``index``'s polynomial (one-sided at its ends)."""
        raise NotImplementedError

    def _interior_extrema(self, index: int) -> Array:
        """Times inside piece ``index`` where ``s_dot`` or ``s_ddot`` may have an extremum."""
        raise NotImplementedError

    def enclose(self, t_low: ArrayLike, t_high: ArrayLike) -> tuple[Array, Array, Array]:
        """Proved ranges of ``s``, ``s_dot`` and ``s_ddot`` over each cell ``[t_low, t_high]``.

        Returns three arrays of shape (n, 2) (lower, upper). On each smooth piece the three
        are polynomials, so their extremes on the part of the cell inside the piece lie at
        its ends or at the piece's interior critical times; the piece's own polynomial is
        used at its ends, so where ``s_ddot`` jumps both one-sided values count (the range
        holds the supremum over one-sided limits). Outside ``[0, T]`` the law rests. Each
        range is widened outward by ``4 ulp + 1e-15 x scale`` to cover the round-to-nearest
        error of evaluating the polynomials in floats.
        """
        t_low = np.atleast_1d(np.asarray(t_low, dtype=float))
        t_high = np.atleast_1d(np.asarray(t_high, dtype=float))
        lower = np.full((3, t_low.size), np.inf)
        upper = np.full((3, t_low.size), -np.inf)

        def include(values, mask) -> None:
            for k, value in enumerate(values):
                value = np.broadcast_to(value, mask.shape)
                lower[k] = np.where(mask, np.minimum(lower[k], value), lower[k])
                upper[k] = np.where(mask, np.maximum(upper[k], value), upper[k])

        include((0.0, 0.0, 0.0), t_low < 0.0)
        include((1.0, 0.0, 0.0), t_high > self.duration)
        edges = self.breakpoints
        for index in range(edges.size - 1):
            low = np.maximum(t_low, edges[index])
            high = np.minimum(t_high, edges[index + 1])
            # A cell that only touches the piece at one end does not use its values (they
            # are that end's other one-sided limit), unless the cell is that single point.
            present = (low < high) | ((low == high) & (t_low == t_high))
            include(self._piece(index, low), present)
            include(self._piece(index, high), present)
            for time in self._interior_extrema(index):
                include(self._piece(index, np.full_like(low, time)), present & (low <= time)
                        & (time <= high))
        scales = (1.0, self.peak_speed, self.peak_acceleration)
        return tuple(
            _widen(np.stack([lower[k], upper[k]], axis=-1), 1e-15 * scales[k]) for k in range(3)
        )


def _widen(ranges: Array, absolute: float) -> Array:
    """``[lower, upper]`` pairs (..., 2) moved outward by 4 ulp plus ``absolute``."""
    lower = ranges[..., 0] - absolute
    upper = ranges[..., 1] + absolute
    for _ in range(4):
        lower = np.nextafter(lower, -np.inf)
        upper = np.nextafter(upper, np.inf)
    return np.stack([lower, upper], axis=-1)


def _check_duration(duration: float) -> float:
    duration = float(duration)
    if not np.isfinite(duration) or duration <= 0.0:
        raise PlanningError(f"duration: expected a positive number of seconds, found {duration}")
    return duration


@dataclass(frozen=True)
class QuinticTimeLaw(TimeLaw):
    """Rest-to-rest quintic ``s = 10 τ^3 - 15 τ^4 + 6 τ^5``, ``τ = t / T``.

    Zero velocity and acceleration at both ends; peak speed ``15 / (8 T)`` at ``τ = 1/2`` and
    peak acceleration ``10 / (sqrt(3) T^2)`` at ``τ = 1/2 ∓ sqrt(3)/6``.
    """

    duration: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "duration", _check_duration(self.duration))

    def evaluate(self, t: ArrayLike) -> tuple[Array, Array, Array]:
        big_t = self.duration
        tau = np.clip(np.asarray(t, dtype=float) / big_t, 0.0, 1.0)
        s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
        s_dot = 30.0 * tau**2 * (1.0 - tau) ** 2 / big_t
        s_ddot = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / big_t**2
        return s, s_dot, s_ddot

    def evaluate_scalar(self, t: float) -> tuple[float, float, float]:
        """:meth:`evaluate` for one time, on floats (the simulation's hot path)."""
        big_t = self.duration
        tau = min(max(t / big_t, 0.0), 1.0)
        return (
            tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2),
            30.0 * tau**2 * (1.0 - tau) ** 2 / big_t,
            60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / big_t**2,
        )

    @property
    def peak_speed(self) -> float:
        return 15.0 / (8.0 * self.duration)

    @property
    def peak_acceleration(self) -> float:
        return 10.0 / (np.sqrt(3.0) * self.duration**2)

    @property
    def breakpoints(self) -> Array:
        return np.array([0.0, self.duration])

    def _piece(self, index: int, t: Array) -> tuple[Array, Array, Array]:
        return self.evaluate(t)

    def _interior_extrema(self, index: int) -> Array:
        # s_dot' = s_ddot vanishes at τ = 1/2; s_ddot' ∝ 1 - 6τ + 6τ² at τ = 1/2 ∓ √3/6.
        root = np.sqrt(3.0) / 6.0
        return self.duration * np.array([0.5 - root, 0.5, 0.5 + root])


@dataclass(frozen=True)
class TrapezoidalTimeLaw(TimeLaw):
    """Trapezoidal velocity: constant acceleration for ``blend * T``, cruise, deceleration.

    ``blend ∈ (0, 1/2]``; peak speed ``1 / ((1 - blend) T)``. The acceleration jumps at the
    blend instants (a C^1 law), which is what "trapezoidal velocity" means.
    """

    duration: float
    blend: float = 0.25

    def __post_init__(self) -> None:
        object.__setattr__(self, "duration", _check_duration(self.duration))
        if not 0.0 < self.blend <= 0.5:
            raise PlanningError(f"blend: expected a fraction in (0, 0.5], found {self.blend}")

    def evaluate(self, t: ArrayLike) -> tuple[Array, Array, Array]:
        big_t, blend = self.duration, self.blend
        raw = np.asarray(t, dtype=float)
        t = np.clip(raw, 0.0, big_t)
        ta = blend * big_t
        v = 1.0 / (big_t - ta)
        a = v / ta
        rising = t < ta
        falling = t > big_t - ta
        s = np.where(
            rising,
            0.5 * a * t**2,
            np.where(falling, 1.0 - 0.5 * a * (big_t - t) ** 2, v * (t - 0.5 * ta)),
        )
        s_dot = np.where(rising, a * t, np.where(falling, a * (big_t - t), v))
        s_ddot = np.where(rising, a, np.where(falling, -a, 0.0))
        s_ddot = np.where((raw < 0.0) | (raw > big_t), 0.0, s_ddot)  # at rest outside
        return s, s_dot, s_ddot

    def evaluate_scalar(self, t: float) -> tuple[float, float, float]:
        """:meth:`evaluate` for one time, on floats."""
        s, s_dot, s_ddot = self.evaluate(np.array(t))
        return float(s), float(s_dot), float(s_ddot)

    @property
    def peak_speed(self) -> float:
        return 1.0 / ((1.0 - self.blend) * self.duration)

    @property
    def peak_acceleration(self) -> float:
        return self.peak_speed / (self.blend * self.duration)

    @property
    def breakpoints(self) -> Array:
        ta = self.blend * self.duration
        return np.array([0.0, ta, self.duration - ta, self.duration])

    def _piece(self, index: int, t: Array) -> tuple[Array, Array, Array]:
        # Accelerate, cruise, decelerate: s_dot is linear and s_ddot constant on each.
        big_t = self.duration
        ta = self.blend * big_t
        v = 1.0 / (big_t - ta)
        a = v / ta
        t = np.asarray(t, dtype=float)
        if index == 0:
            return 0.5 * a * t**2, a * t, np.full_like(t, a)
        if index == 1:
            return v * (t - 0.5 * ta), np.full_like(t, v), np.zeros_like(t)
        return 1.0 - 0.5 * a * (big_t - t) ** 2, a * (big_t - t), np.full_like(t, -a)

    def _interior_extrema(self, index: int) -> Array:
        return np.zeros(0)


TIME_LAWS = ("quintic", "trapezoidal")


def make_time_law(name: str, duration: float) -> TimeLaw:
    """A time law by name: ``quintic`` or ``trapezoidal``."""
    if name == "quintic":
        return QuinticTimeLaw(duration)
    if name == "trapezoidal":
        return TrapezoidalTimeLaw(duration)
    raise PlanningError(f"time_law: expected one of {list(TIME_LAWS)}, found {name!r}")
