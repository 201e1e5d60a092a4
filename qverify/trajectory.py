"""Desired pose trajectories ``p_d, p_d_dot, p_d_ddot, xi_d, w_d, w_d_dot`` (Sections 4, 5.1).

A trajectory starts at a pose (usually the arm's forward kinematics at its start
configuration) and visits waypoints one after another. Each segment moves the position on a
straight line and the orientation on a path (slerp (43), the minimal angle/axis rotation
(42), or squad), both driven by the segment's own rest-to-rest time law. Quaternions are
wxyz; ``w_d`` is in the base frame and satisfies ``w_d = 2 E(xi_d)^T xi_d_dot`` (19, 44).

The first waypoint's quaternion keeps the sign of the start quaternion's hemisphere, and
each later one that of its predecessor, so ``xi_d(t)`` is continuous and starts exactly at
the given start quaternion (the controller then starts at E1, not E2).
"""

from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass
from math import cos, sin

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize_scalar

from qverify._scalar_kinematics import qmul
from qverify._validation import check_unit_quaternions, check_vectors
from qverify.errors import PlanningError
from qverify.paths import (
    GeodesicPath,
    SquadPath,
    _Interval,
    angular_enclosure,
    squad_enclosure,
    upper_norm,
)
from qverify.timelaw import TimeLaw, make_time_law

Array = NDArray[np.float64]

INTERPOLATIONS = ("slerp", "squad", "angle_axis")

__all__ = [
    "INTERPOLATIONS",
    "DesiredState",
    "PeakAngularAcceleration",
    "PeakAngularSpeed",
    "Trajectory",
    "Waypoint",
]


@dataclass(frozen=True)
class Waypoint:
    """A pose to reach (base frame) and the time the segment towards it takes (s)."""

    position: Array
    quaternion: Array
    duration: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", check_vectors(self.position, 3, "position").reshape(3))
        object.__setattr__(
            self, "quaternion", check_unit_quaternions(self.quaternion, "orientation").reshape(4)
        )
        if not np.isfinite(self.duration) or self.duration <= 0.0:
            raise PlanningError(
                f"duration: expected a positive number of seconds, found {self.duration}"
            )


@dataclass(frozen=True)
class DesiredState:
    """Desired quantities at times ``t``: arrays with ``t``'s shape plus the trailing size."""

    t: Array
    p: Array
    p_dot: Array
    p_ddot: Array
    xi: Array
    w: Array
    w_dot: Array


@dataclass(frozen=True)
class PeakAngularSpeed:
    """``||w_d||_M = sup_t ||w_d(t)||`` (rad/s), as used in condition (64).

    ``exact`` is True when ``value`` may be used in (64): a closed form (geodesic segments:
    ``θ~`` times the time law's peak speed) or a proved upper bound (squad: interval
    enclosures refined by bisection, see :meth:`Trajectory.peak_angular_speed`). It is False
    only for the numerical estimate kept as a fallback. ``proved`` says the same for
    readers who ask "is this a proof?"; ``sampled`` is the largest sampled value when
    ``value`` is a bound rather than a closed form (so the gap can be reported), else None.
    """

    value: float
    exact: bool
    method: str
    proved: bool = False
    sampled: float | None = None


@dataclass(frozen=True)
class PeakAngularAcceleration(PeakAngularSpeed):
    """``sup_t ||w_d_dot(t)||`` (rad/s²); the fields mean what they mean for
    :class:`PeakAngularSpeed` (``exact``: closed form or proved upper bound)."""


# Proved bounds are multiplied by this to cover float error beyond the outward rounding of
# the interval arithmetic (which already moves every operation by one ulp).
BOUND_SAFETY = 1.0 + 1e-9


def _split_cells(low: Array, high: Array, parts: int) -> tuple[Array, Array]:
    """Cut each cell ``[low, high]`` into ``parts`` equal cells that share their float ends
    (so the pieces cover the cell exactly), flattened in order."""
    edges = low[:, None] + (high - low)[:, None] * (np.arange(parts + 1) / parts)
    edges[:, 0], edges[:, -1] = low, high
    return edges[:, :-1].ravel(), edges[:, 1:].ravel()


class Trajectory:
    """A rest-to-rest multi-segment pose trajectory; see the module docstring."""

    def __init__(
        self,
        start_position: ArrayLike,
        start_quaternion: ArrayLike,
        waypoints: list[Waypoint],
        *,
        interpolation: str = "slerp",
        time_law: str = "quintic",
        start_time: float = 0.0,
    ) -> None:
        if interpolation not in INTERPOLATIONS:
            raise PlanningError(
                f"interpolation: expected one of {list(INTERPOLATIONS)}, found {interpolation!r}"
            )
        self.start_position = check_vectors(start_position, 3, "start_position").reshape(3)
        self.start_quaternion = check_unit_quaternions(
            start_quaternion, "start_quaternion"
        ).reshape(4)
        self.waypoints = list(waypoints)
        self.interpolation = interpolation
        self.time_law_name = time_law
        self.start_time = float(start_time)
        quaternions = np.stack([self.start_quaternion] + [w.quaternion for w in self.waypoints])
        positions = np.stack([self.start_position] + [w.position for w in self.waypoints])
        if interpolation == "squad" and self.waypoints:
            self._paths = SquadPath.segments(quaternions)
        else:
            self._paths = []
            previous = self.start_quaternion
            for quaternion in quaternions[1:]:
                path = GeodesicPath(previous, quaternion, interpolation)
                self._paths.append(path)
                previous = path.end
        self._laws: list[TimeLaw] = [make_time_law(time_law, w.duration) for w in self.waypoints]
        self._positions = positions
        durations = np.array([w.duration for w in self.waypoints])
        self.boundaries = self.start_time + np.concatenate([[0.0], np.cumsum(durations)])
        self.final_quaternion = self._paths[-1].end if self._paths else self.start_quaternion
        self._boundary_list = [float(b) for b in self.boundaries]
        self._deltas = np.diff(positions, axis=0)

    @property
    def duration(self) -> float:
        return float(self.boundaries[-1] - self.start_time)

    @property
    def time_laws(self) -> tuple[TimeLaw, ...]:
        """Each segment's time law ``s(τ)`` on ``[0, duration]`` (for peak speeds and
        accelerations, e.g. ``law.peak_acceleration``)."""
        return tuple(self._laws)

    @property
    def orientation_paths(self) -> tuple:
        """Each segment's orientation path of ``s`` (a ``GeodesicPath`` or ``SquadPath``)."""
        return tuple(self._paths)

    @property
    def end_time(self) -> float:
        return float(self.boundaries[-1])

    def evaluate(self, t: ArrayLike) -> DesiredState:
        """Desired state at times ``t`` (any shape). Before the start and after the end the
        trajectory rests at its first and last pose."""
        t = np.asarray(t, dtype=float)
        shape = t.shape
        p = np.broadcast_to(self.start_position, shape + (3,)).copy()
        xi = np.broadcast_to(self.start_quaternion, shape + (4,)).copy()
        zeros3 = np.zeros(shape + (3,))
        p_dot, p_ddot, w, w_dot = zeros3.copy(), zeros3.copy(), zeros3.copy(), zeros3.copy()
        if not self._paths:
            return DesiredState(t, p, p_dot, p_ddot, xi, w, w_dot)
        after = t >= self.boundaries[-1]
        p[after] = self._positions[-1]
        xi[after] = self.final_quaternion
        for index, (path, law) in enumerate(zip(self._paths, self._laws, strict=True)):
            begin, end = self.boundaries[index], self.boundaries[index + 1]
            mask = (t >= begin) & (t < end)
            if not np.any(mask):
                continue
            h, h_dot, h_ddot = law.evaluate(t[mask] - begin)
            delta = self._positions[index + 1] - self._positions[index]
            p[mask] = self._positions[index] + h[:, None] * delta
            p_dot[mask] = h_dot[:, None] * delta
            p_ddot[mask] = h_ddot[:, None] * delta
            xi[mask], w[mask], w_dot[mask] = path.angular_velocity(h, h_dot, h_ddot)
        return DesiredState(t, p, p_dot, p_ddot, xi, w, w_dot)

    def sample(self, t: float) -> Array:
        """Desired state at one time as the 19-vector ``[p, p_dot, p_ddot, xi, w, w_dot]``.

        The simulation's hot path: floats for geodesic segments (the angle/axis form (42) of
        the same arc that slerp (43) traces), the jet evaluation for squad.
        """
        out = np.zeros(19)
        t = float(t)
        if not self._paths or t < self.boundaries[0]:
            out[0:3] = self.start_position
            out[9:13] = self.start_quaternion
            return out
        if t >= self.boundaries[-1]:
            out[0:3] = self._positions[-1]
            out[9:13] = self.final_quaternion
            return out
        index = bisect_right(self._boundary_list, t) - 1
        h, h_dot, h_ddot = self._laws[index].evaluate_scalar(t - self._boundary_list[index])
        start, delta = self._positions[index], self._deltas[index]
        out[0:3] = start + h * delta
        out[3:6] = h_dot * delta
        out[6:9] = h_ddot * delta
        path = self._paths[index]
        if isinstance(path, GeodesicPath):
            angle, axis = path.angle, path.axis
            half = 0.5 * angle * h
            c, s = cos(half), sin(half)
            rotation = (c, s * axis[0], s * axis[1], s * axis[2])
            out[9:13] = qmul(rotation, tuple(path.start))
            out[13:16] = (angle * h_dot) * axis
            out[16:19] = (angle * h_ddot) * axis
        else:
            xi, w, w_dot = path.angular_velocity(np.array(h), np.array(h_dot), np.array(h_ddot))
            out[9:13], out[13:16], out[16:19] = xi, w, w_dot
        return out

    def peak_angular_speed(self, rtol: float = 1e-4) -> PeakAngularSpeed:
        """``sup_t ||w_d(t)||`` for condition (64); see :class:`PeakAngularSpeed`.

        Geodesic segments: ``θ~`` times the time law's peak speed, a closed form. Squad: a
        proved upper bound by branch and bound over time cells of each segment. On a cell
        ``C`` with midpoint ``t_m`` and width ``δ`` two bounds hold, and the smaller is kept:
        the norm of an interval enclosure of ``w_d`` over ``C``, and the Lipschitz bound
        ``||w_d(t_m)|| + L δ/2`` with ``L`` the norm of an enclosure of ``w_d_dot`` over
        ``C`` (``||w_d(t_m)||`` itself enclosed). The enclosures are interval arithmetic on
        the squad's derivative formulas (:func:`qverify.paths.squad_enclosure`) and the time
        law's closed-form ranges. Cells whose bound exceeds ``(1 + rtol)`` times the largest
        sampled speed are bisected until none does; the result is the largest cell bound
        times :data:`BOUND_SAFETY`. If an enclosure is not available (a path outside its
        validity range) the old numerical estimate is returned with ``exact=False``.
        """
        if not self._paths:
            return PeakAngularSpeed(0.0, True, "constant orientation", proved=True)
        if self.interpolation != "squad":
            value = max(
                path.angle * law.peak_speed
                for path, law in zip(self._paths, self._laws, strict=True)
            )
            return PeakAngularSpeed(
                float(value), True, "closed form: angle x peak path speed", proved=True
            )
        proved = self._proved_peak("speed", rtol)
        if proved is None:
            return self._estimated_peak_speed()
        bound, sampled, cells = proved
        return PeakAngularSpeed(
            bound,
            True,
            f"proved upper bound (interval enclosure and Lipschitz refinement over {cells} "
            f"cells, x(1 + 1e-9) for rounding), sampled max {sampled:.6g}",
            proved=True,
            sampled=sampled,
        )

    def peak_angular_acceleration(self, rtol: float = 1e-3) -> PeakAngularAcceleration:
        """``sup_t ||w_d_dot(t)||`` (rad/s²); see :class:`PeakAngularAcceleration`.

        Geodesic segments: ``θ~`` times the time law's peak acceleration (``w_d_dot = θ~ u~
        s_ddot``), a closed form. Squad: the branch and bound of :meth:`peak_angular_speed`
        with the interval enclosure of ``w_d_dot`` on each cell (no Lipschitz form: that
        would need the third derivative). A time law whose ``s_ddot`` jumps (trapezoidal)
        gives the supremum of the one-sided values.
        """
        if not self._paths:
            return PeakAngularAcceleration(0.0, True, "constant orientation", proved=True)
        if self.interpolation != "squad":
            value = max(
                path.angle * law.peak_acceleration
                for path, law in zip(self._paths, self._laws, strict=True)
            )
            return PeakAngularAcceleration(
                float(value), True, "closed form: angle x peak path acceleration", proved=True
            )
        proved = self._proved_peak("acceleration", rtol)
        if proved is None:
            times = np.linspace(self.start_time, self.end_time, 20001)
            value = float(np.max(np.linalg.norm(self.evaluate(times).w_dot, axis=-1)))
            return PeakAngularAcceleration(value, False, "numerical maximum (grid of 20001)")
        bound, sampled, cells = proved
        return PeakAngularAcceleration(
            bound,
            True,
            f"proved upper bound (interval enclosure refined over {cells} cells, "
            f"x(1 + 1e-9) for rounding), sampled max {sampled:.6g}",
            proved=True,
            sampled=sampled,
        )

    def _enclose_rates(self, segment: Array, t_low: Array, t_high: Array):
        """Boxes holding ``w_d`` and ``w_d_dot`` on cells ``[t_low, t_high]`` (times from the
        start of each cell's squad segment ``segment``), or None without an enclosure."""
        s_range = np.empty((t_low.size, 2))
        s_dot, s_ddot = np.empty_like(s_range), np.empty_like(s_range)
        for index in np.unique(segment):
            mask = segment == index
            s_range[mask], s_dot[mask], s_ddot[mask] = self._laws[index].enclose(
                t_low[mask], t_high[mask]
            )
        q, s = self._paths[0].points
        boxes = squad_enclosure(
            q[segment], q[segment + 1], s[segment], s[segment + 1], s_range[:, 0], s_range[:, 1]
        )
        if boxes is None:
            return None
        xi, d1, d2 = boxes
        h_dot = _Interval(s_dot[:, 0:1], s_dot[:, 1:2])
        h_ddot = _Interval(s_ddot[:, 0:1], s_ddot[:, 1:2])
        w = angular_enclosure(xi, d1 * h_dot)
        w_dot = angular_enclosure(xi, d2 * h_dot.square() + d1 * h_ddot)
        return w, w_dot

    def _proved_peak(
        self, quantity: str, rtol: float, max_levels: int = 10, split: int = 8
    ) -> tuple[float, float, int] | None:
        """Branch and bound for ``sup ||w_d||`` (``quantity="speed"``) or ``sup ||w_d_dot||``
        over all squad segments: ``(bound, sampled max, cells used)`` or None. Each open
        cell is cut into ``split`` equal cells per level; after ``max_levels`` levels the
        bound is returned as it stands (still proved, possibly looser than ``rtol``)."""
        if not rtol > 0.0:
            raise PlanningError(f"rtol: expected a positive tolerance, found {rtol}")
        speed = quantity == "speed"
        # 64 cells per segment, cut at the time law's breakpoints (where s_ddot may jump).
        segment, t_low, t_high = [], [], []
        for index, law in enumerate(self._laws):
            edges = law.breakpoints
            parts = np.maximum(1, np.round(64 * np.diff(edges) / law.duration)).astype(int)
            for begin, end, count in zip(edges[:-1], edges[1:], parts, strict=True):
                low, high = _split_cells(np.array([begin]), np.array([end]), int(count))
                segment.append(np.full(low.size, index))
                t_low.append(low)
                t_high.append(high)
        segment = np.concatenate(segment)
        t_low, t_high = np.concatenate(t_low), np.concatenate(t_high)
        settled = best = 0.0
        count = 0
        for level in range(max_levels + 1):
            n = t_low.size
            count += n
            middle = 0.5 * (t_low + t_high)
            # One call encloses the cells and (as zero-width cells) their midpoints.
            both = self._enclose_rates(
                np.concatenate([segment, segment]),
                np.concatenate([t_low, middle]),
                np.concatenate([t_high, middle]),
            )
            if both is None:
                return None
            cell_w, cell_w_dot = (box[:n] for box in both)
            if speed:
                # |t - t_m| on the cell, rounded up (t_m itself is a rounded midpoint).
                reach = np.nextafter(np.maximum(middle - t_low, t_high - middle), np.inf)
                lipschitz = upper_norm(both[0][n:]) + np.nextafter(
                    upper_norm(cell_w_dot) * reach, np.inf
                )
                bound = np.minimum(upper_norm(cell_w), lipschitz)
            else:
                bound = upper_norm(cell_w_dot)
            for index in np.unique(segment):
                mask = segment == index
                h, h_dot, h_ddot = self._laws[index].evaluate(middle[mask])
                _, w, w_dot = self._paths[index].angular_velocity(h, h_dot, h_ddot)
                sample = np.linalg.norm(w if speed else w_dot, axis=-1)
                best = max(best, float(np.max(sample)))
            open_cells = bound > (1.0 + rtol) * best
            if level == max_levels:
                open_cells[:] = False
            settled = max(settled, float(np.max(bound[~open_cells], initial=0.0)))
            if not np.any(open_cells):
                break
            segment = np.repeat(segment[open_cells], split)
            t_low, t_high = _split_cells(t_low[open_cells], t_high[open_cells], split)
        return settled * BOUND_SAFETY, best, count

    def _estimated_peak_speed(self) -> PeakAngularSpeed:
        """Numerical maximum of ``||w_d||`` (an estimate, never a proof)."""
        best = 0.0
        for index, law in enumerate(self._laws):
            begin = self.boundaries[index]

            def speed(tau: float, begin: float = begin) -> float:
                return float(np.linalg.norm(self.evaluate(np.array([begin + tau])).w[0]))

            grid = np.linspace(0.0, law.duration, 2001)
            speeds = np.linalg.norm(self.evaluate(begin + grid).w, axis=-1)
            k = int(np.argmax(speeds))
            low, high = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
            refined = minimize_scalar(
                lambda tau: -speed(tau),
                bounds=(low, high),
                method="bounded",
                options={"xatol": 1e-10},
            )
            best = max(best, float(speeds[k]), -float(refined.fun))
        return PeakAngularSpeed(
            best, False, "numerical maximum (grid of 2001 + refinement), not a proved bound"
        )

    def segment_extents(self) -> list[tuple[float, float, float, float | None, float]]:
        """Per segment ``(t_start, t_end, |Δp|, angle, peak ds/dt)``: the straight-line length
        and the rotation angle of the geodesic path (None for squad, whose angular speed is
        not a multiple of one angle), and the time law's peak path speed (1/s). Then
        ``∫|p_d_dot| dt = |Δp|``, ``∫|w_d| dt = angle`` and ``sup |p_d_dot| = |Δp| peak``
        exactly, since the path parameter is monotone."""
        extents = []
        for index, law in enumerate(self._laws):
            angle = None if self.interpolation == "squad" else float(self._paths[index].angle)
            extents.append(
                (
                    float(self.boundaries[index]),
                    float(self.boundaries[index + 1]),
                    float(np.linalg.norm(self._deltas[index])),
                    angle,
                    float(law.peak_speed),
                )
            )
        return extents

    def peak_linear_speed(self) -> float:
        """``sup_t ||p_d_dot(t)||`` in closed form (straight segments)."""
        speeds = [
            float(np.linalg.norm(self._positions[i + 1] - self._positions[i])) * law.peak_speed
            for i, law in enumerate(self._laws)
        ]
        return max(speeds, default=0.0)
