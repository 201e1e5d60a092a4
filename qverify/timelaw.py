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

    def _critical_times(self) -> Array:
        """Times in ``[0, T]`` where ``s_dot`` or ``s_ddot`` may have an interior extremum or
        ``s_ddot`` may jump; with the cell ends they hold every extremum on a cell."""
        raise NotImplementedError

    def enclose(self, t_low: ArrayLike, t_high: ArrayLike) -> tuple[Array, Array, Array]:
        """Proved ranges of ``s``, ``s_dot`` and ``s_ddot`` over each cell ``[t_low, t_high]``.

        Returns three arrays of shape (n, 2) (lower, upper). ``s`` is non-decreasing, so its
        range is that of the cell ends. ``s_dot`` and ``s_ddot`` are polynomials on each
        smooth piece (``s_ddot`` may jump between pieces, and both one-sided values are then
        taken), so their extremes lie at the cell ends or at :meth:`_critical_times` inside
        the cell. Each range is widened outward by ``4 ulp + 1e-15 x scale`` to cover the
        round-to-nearest error of evaluating the polynomials in floats.
        """
        t_low = np.atleast_1d(np.asarray(t_low, dtype=float))
        t_high = np.atleast_1d(np.asarray(t_high, dtype=float))
        s_low = self.evaluate(t_low)[0]
        s_high = self.evaluate(t_high)[0]
        critical = self._critical_times()
        # Both one-sided values at a jump: evaluate a hair before and after it as well.
        gap = 1e-12 * self.duration
        near = np.concatenate([critical, critical - gap, critical + gap])
        near = np.clip(near, 0.0, self.duration)
        _, dot_ends_low, ddot_ends_low = self.evaluate(t_low)
        _, dot_ends_high, ddot_ends_high = self.evaluate(t_high)
        _, dot_c, ddot_c = self.evaluate(near)
        inside = (near[None, :] >= t_low[:, None]) & (near[None, :] <= t_high[:, None])
        # A jump strictly inside the cell, or at a cell end shared with the next piece,
        # shows through the ±gap samples; include them whenever the jump time is in the cell.
        inside |= np.tile(
            (critical[None, :] >= t_low[:, None]) & (critical[None, :] <= t_high[:, None]),
            (1, 3),
        )

        def hull(ends_low: Array, ends_high: Array, interior: Array) -> Array:
            lower = np.minimum(ends_low, ends_high)
            upper = np.maximum(ends_low, ends_high)
            lower = np.minimum(lower, np.min(np.where(inside, interior, np.inf), axis=1))
            upper = np.maximum(upper, np.max(np.where(inside, interior, -np.inf), axis=1))
            return np.stack([lower, upper], axis=-1)

        s_range = np.stack([s_low, s_high], axis=-1)
        dot_range = hull(dot_ends_low, dot_ends_high, dot_c[None, :])
        ddot_range = hull(ddot_ends_low, ddot_ends_high, ddot_c[None, :])
        scales = (1.0, self.peak_speed, self.peak_acceleration)
        return tuple(
            _widen(values, 1e-15 * scale)
            for values, scale in zip((s_range, dot_range, ddot_range), scales, strict=True)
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

    def _critical_times(self) -> Array:
        # s_dot' = s_ddot vanishes at τ = 0, 1/2, 1; s_ddot' ∝ 1 - 6τ + 6τ² at τ = 1/2 ∓ √3/6.
        root = np.sqrt(3.0) / 6.0
        return self.duration * np.array([0.0, 0.5 - root, 0.5, 0.5 + root, 1.0])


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

    def _critical_times(self) -> Array:
        # s_dot is piecewise linear and s_ddot piecewise constant, jumping at the blends.
        ta = self.blend * self.duration
        return np.array([0.0, ta, self.duration - ta, self.duration])


TIME_LAWS = ("quintic", "trapezoidal")


def make_time_law(name: str, duration: float) -> TimeLaw:
    """A time law by name: ``quintic`` or ``trapezoidal``."""
    if name == "quintic":
        return QuinticTimeLaw(duration)
    if name == "trapezoidal":
        return TrapezoidalTimeLaw(duration)
    raise PlanningError(f"time_law: expected one of {list(TIME_LAWS)}, found {name!r}")
