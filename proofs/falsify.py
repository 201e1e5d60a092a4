"""Full-arm falsification: thousands of compiled closed-loop runs that try to break a pass.

Each run integrates the closed loop of the *actual arm* (``q`` evolves; the pose, ``J(q)``,
``J_dot(q, q_dot)`` and the lift are evaluated along the motion; ideal inverse dynamics, so
``q_ddot`` is the commanded acceleration of (52) or (60)) by the compiled RK4 of
:mod:`qverify.kernels.integrate`, from initial states chosen to stress the certificate:

* ``envelope``: on the boundary of the requested envelope (every error at full size, as the
  Drake runs start) and just inside it (0.9–1 of full size). Each must stay within the joint
  position limits and the joint velocity limits (every joint, at every grid point from t = 0:
  a start whose speed is already beyond a limit is a counterexample), keep the certified
  Lyapunov function from rising (the sublevel set is invariant),
  respect the certified decay ``V(t) <= V(0) e^{-γ t}`` (:mod:`qverify.proofs.decay`), keep
  the torque the inverse dynamics commands within the effort limits (compiled RNEA,
  :mod:`qverify.kernels.dynamics`), and be within tolerance at the end of the horizon (the
  settle time plus 1 s, as the Drake runs).
* ``certified_set``: 0.95–0.999 of the certified level (``{V < 4α}``, or ``{V_o < 4}`` of the
  RAC), far beyond the envelope where the level allows. ``V`` must not rise while the arm is
  within the joint box where the Jacobian bounds are proved; a run that leaves the box first,
  or comes near a singularity (``sigma_min`` below the required margin, at least 1e-3: the
  full-rank assumption fails, and a fixed step no longer resolves ``v_d``), is not judged, and
  is counted as such.
* ``near_2pi``: orientation errors of 340°–359.5°, the neighbourhood of E2. With the hybrid lift
  they must settle like the envelope's; with the paper's continuous lift they unwind (E2 is
  unstable, not a claim), so they are evidence only and never fail the check.

A violation is a *candidate* until re-integrations at a quarter and at a sixteenth of the step
both reproduce it (an envelope run whose violations are all early is re-run first only up to
just past them, :func:`_confirm`); only a confirmed counterexample fails the check, and it is
reported with its initial state and, for a limit, the joint, the value, the limit and the
time. Per limit kind (joint position, joint velocity, effort, ``sigma_min``) the result also
keeps the run that came closest over every run made (``worst_limits``, and per family), so the
gate can report the worst of the Drake and the compiled runs. A start at a singularity is
reported, never raised. Sampled evidence, never a proof: a pass here says that no
counterexample was found.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from qverify.proofs.roa import Envelope
from qverify.proofs.status import CheckResult, Status

from qverify.gains import RacGains

__all__ = ["FalsificationResult", "falsify", "DEFAULT_RUNS", "choose_step", "budgeted_runs"]

DEFAULT_RUNS = 1000
STEP_BUDGET = 6e5  # runs × RK4 steps of one falsification (1000 runs of 6 s at 10 ms)
MAX_CONFIRMATIONS = 40  # candidates re-run at a quarter step, at most
CONFIRMATION_BATCH = 8  # candidates re-run together, until one is confirmed
PLACEMENT_TOLERANCE = 1e-9  # task error residual below which a start counts as placed
PLACEMENT_ROUNDS = 4  # draws per family to reach its count of placed starts
# A family other than the envelope stops drawing after a round that places fewer than this
# share of its draws (its shortfall goes to the next family): near 2π, the PUMA's joint
# limits place 1% of the draws, and each one is a long continuation.
PLACEMENT_MIN_RATE = 0.05
RISE_TOLERANCE = 1e-7  # relative rise of V (RK4 round-off is orders of magnitude below)
LIMIT_TOLERANCE = 1e-9  # rad (m) beyond a joint limit before it counts
VELOCITY_TOLERANCE = 1e-9  # rad/s (m/s) beyond a joint velocity limit before it counts
EFFORT_TOLERANCE = 1e-9  # relative excess of |tau_i| over effort_i before it counts
LIMIT_KINDS = ("position", "velocity", "effort", "singularity")
NEAR_SINGULAR = 1e-3  # sigma_min(J) below which a certified-set run is not judged


@dataclass
class FalsificationResult:
    runs: int  # integrated
    requested: int
    placed: dict[str, int]  # per family
    unplaced: int  # starts the limits or a singularity blocked
    judged: int
    unjudged: dict[str, int]  # reason -> count
    counterexamples: list[dict]  # confirmed
    unconfirmed: int  # candidates a finer step did not reproduce
    step_s: float
    horizon_s: float
    wall_s: float
    max_relative_rise: float  # of V over V(0), envelope + certified-set runs
    max_decay_excess: float
    unwound: int  # near_2pi runs with the continuous lift that crossed to E1's side
    notes: list[str] = field(default_factory=list)
    untested: int = 0  # candidates not re-run: beyond MAX_CONFIRMATIONS, or after a confirmed one
    peak_torque_ratio: float = math.nan  # max |tau_i| / limit_i over the judged envelope runs
    samples: dict = field(default_factory=dict)  # per start: theta_rad, position_m, velocity,
    #                                              family, outcome (for the report's ROA plot)
    # Per limit kind (position, velocity, effort, singularity; a kind the arm has no limit of
    # is absent), the run that comes closest to the limit over every run made: ratio (value /
    # limit), joint, value, limit, t, whether it is exceeded, and the run (family, index,
    # q0, q_dot0, step_s). Sampled figures: the gate reports the worst of these and Drake's.
    worst_limits: dict[str, dict] = field(default_factory=dict)
    worst_limits_by_family: dict[str, dict[str, dict]] = field(default_factory=dict)

    @property
    def runs_per_s(self) -> float:
        return self.runs / self.wall_s if self.wall_s > 0 else math.inf

    def as_dict(self) -> dict[str, Any]:
        return {
            "runs": self.runs,
            "requested": self.requested,
            "placed": self.placed,
            "unplaced": self.unplaced,
            "judged": self.judged,
            "unjudged": self.unjudged,
            "counterexamples": self.counterexamples[:20],
            "counterexample_count": len(self.counterexamples),
            "unconfirmed_candidates": self.unconfirmed,
            "untested_candidates": self.untested,
            "step_s": self.step_s,
            "horizon_s": self.horizon_s,
            "wall_s": self.wall_s,
            "runs_per_s": self.runs_per_s,
            "max_relative_V_rise": self.max_relative_rise,
            "max_decay_excess": self.max_decay_excess,
            "peak_torque_ratio": self.peak_torque_ratio,
            "worst_limits": self.worst_limits,
            "worst_limits_by_family": self.worst_limits_by_family,
            "near_2pi_unwound": self.unwound,
            "notes": self.notes,
            "kind": "evidence (compiled full-arm runs, ideal inverse dynamics)",
        }

    def check(self) -> CheckResult:
        details = self.as_dict()
        where = ", ".join(f"{count} {family}" for family, count in self.placed.items() if count)
        if self.counterexamples:
            first = self.counterexamples[0]
            more = len(self.counterexamples) - 1
            return CheckResult(
                "falsification",
                Status.FAIL,
                f"counterexample ({first['family']} start {first['index']}): {first['what']}"
                + (f" (and {more} more)" if more else "")
                + f"; confirmed at {self.step_s / 4:g} s and {self.step_s / 16:g} s steps"
                + (f"; {self.untested} more candidate runs were not re-run (one confirmed "
                   "counterexample decides)" if self.untested else ""),
                details,
            )
        if self.untested:
            return CheckResult(
                "falsification",
                Status.INCONCLUSIVE,
                f"{self.untested + self.unconfirmed} candidate counterexamples; the "
                f"{self.unconfirmed} re-run were not confirmed at a finer step and "
                f"{self.untested} were not re-run within the budget",
                details,
            )
        if self.runs == 0 and self.unplaced:
            return CheckResult(
                "falsification",
                Status.INCONCLUSIVE,
                f"no start could be placed ({self.unplaced} tried: the joint limits, the arm's "
                "reach or a singularity block them), so nothing was tested",
                details,
            )
        if self.judged == 0:
            why = "; ".join(self.notes) or "only evidence runs (near 2π, continuous lift)"
            return CheckResult(
                "falsification", Status.SKIPPED, f"nothing to falsify: {why}", details
            )
        extra = list(self.notes)
        speed = self.worst_limits_by_family.get("envelope", {}).get("velocity")
        if speed is not None:
            extra.insert(0, f"peak joint speed {100 * speed['ratio']:.0f}% of its velocity "
                         f"limit (joint {speed['joint_number']}) over the envelope runs")
        if np.isfinite(self.peak_torque_ratio):
            extra.insert(0, f"peak commanded torque {100 * self.peak_torque_ratio:.0f}% of the "
                         "effort limits over the envelope runs")
        if self.unjudged:
            extra.append(
                "not judged: " + ", ".join(f"{n} {why}" for why, n in self.unjudged.items())
            )
        if self.unconfirmed:
            extra.append(f"{self.unconfirmed} candidate(s) not confirmed at a finer step")
        if self.unplaced:
            extra.append(
                f"{self.unplaced} drawn starts could not be placed (the joint limits, the arm's "
                "reach or a singularity) and were redrawn"
                + ("" if self.runs >= self.requested else
                   f"; {self.runs} of {self.requested} placed after {PLACEMENT_ROUNDS} draws")
            )
        return CheckResult(
            "falsification",
            Status.PASS,
            f"{self.runs} full-arm runs ({where}; {self.horizon_s:g} s each, "
            f"{self.runs_per_s:.0f} runs/s): no counterexample (sampled evidence, not a proof)"
            + ("; " + "; ".join(extra) if extra else ""),
            details,
        )


# --------------------------------------------------------------------------- the grid
def _fastest_rate(gains) -> float:
    if isinstance(gains, RacGains):
        values = [
            np.max(np.linalg.eigvalsh(gains.Kvp)),
            math.sqrt(np.max(np.linalg.eigvalsh(gains.Kpp))),
            math.sqrt(np.max(np.linalg.eigvalsh(gains.Kpo))),
            gains.kv,
        ]
    else:
        values = [np.max(np.linalg.eigvalsh(g)) for g in (gains.Kp, gains.Ko, gains.Kv)]
    return float(max(values))


def choose_step(gains, trajectory, horizon: float) -> float:
    """The largest RK4 step in {10, 5, 2, 1, 0.5, 0.2, 0.1} ms with ``λ_max h <= 1`` (inside
    RK4's stability interval, 2.78; its error per step, ~ (λh)^5/120 of the fastest mode, is
    on a mode that decays by e^-1 per step; every candidate is re-run at finer steps) that
    puts every segment boundary of the trajectory (where the time law's jerk jumps) on the
    grid; if none does, the largest stable one. The caller rounds ``horizon`` up to the grid."""
    fastest = _fastest_rate(gains)
    times = [t for extent in trajectory.segment_extents() for t in extent[:2]]
    stable = [h for h in (1e-2, 5e-3, 2e-3, 1e-3, 5e-4, 2e-4, 1e-4) if fastest * h <= 1.0]
    for step in stable:
        if all(abs(t / step - round(t / step)) < 1e-6 for t in times):
            return step
    return stable[0] if stable else 1e-4


# ----------------------------------------------------------------------------- starts
def _unit(rng, count: int, size: int) -> np.ndarray:
    vectors = rng.normal(size=(count, size))
    return vectors / np.linalg.norm(vectors, axis=1, keepdims=True)


@dataclass
class _Starts:
    family: list[str]
    p_err: np.ndarray  # (B, 3)
    angle: np.ndarray  # (B,)
    axis: np.ndarray  # (B, 3)
    joint_velocity_err: np.ndarray | None  # (B, n), or None where a task-space one is given
    task_velocity_err: np.ndarray | None  # (B, 6) [p~_dot; w~] (RAC certified set)


def _envelope_starts(envelope: Envelope, count: int, dof: int, task: str, rng) -> _Starts:
    """Full-size errors (every other start) or 0.9–1 of full size, in random directions; the
    first 36 turn about ±x, ±y, ±z of the base frame with the position error along each of
    ±x, ±y, ±z, where the worst cases of an arm's geometry tend to lie."""
    scale = np.where(np.arange(count) % 2 == 0, 1.0, rng.uniform(0.9, 1.0, count))
    position = envelope.position_m if task != "orientation" else 0.0
    angle = min(envelope.orientation_rad, 2 * math.pi - 1e-3) if task != "position" else 0.0
    axes = _unit(rng, count, 3)
    directions = _unit(rng, count, 3)
    signed = np.concatenate([np.eye(3), -np.eye(3)])
    for k in range(min(count, 36)):
        axes[k], directions[k] = signed[k % 6], signed[(k // 6) % 6]
        scale[k] = 1.0
    return _Starts(
        ["envelope"] * count,
        position * scale[:, None] * directions,
        angle * scale,
        axes,
        envelope.velocity * scale[:, None] * _unit(rng, count, dof),
        None,
    )


def _rmrc_level_starts(alpha, level, count, dof, task, reach, rng) -> _Starts:
    """``V = α [2 - 2cos(θ/2) + |p~|^2/2] + |v~|^2/2`` split at random over its terms; the
    position part is capped at ``reach`` (the arm cannot start farther off) and the velocity
    part takes the rest."""
    target = level * rng.uniform(0.95, 0.999, count)
    share = rng.dirichlet(np.ones(3), count)
    if task == "orientation":
        share[:, 0] = 0.0
    share /= share.sum(axis=1, keepdims=True)
    position_part = np.minimum(share[:, 0] * target, 0.5 * alpha * reach**2)
    orientation_part = np.minimum(share[:, 1] * target, 4.0 * alpha * (1.0 - 1e-9))
    position = np.sqrt(2.0 * position_part / alpha)
    w = orientation_part / (2.0 * alpha)  # 1 - cos(θ/2)
    speed = np.sqrt(2.0 * np.maximum(target - position_part - orientation_part, 0.0))
    return _Starts(
        ["certified_set"] * count,
        position[:, None] * _unit(rng, count, 3),
        2.0 * np.arccos(1.0 - w),
        _unit(rng, count, 3),
        speed[:, None] * _unit(rng, count, dof),
        None,
    )


def _rac_level_starts(beta, kpo, level, envelope, count, rng) -> _Starts:
    """``V_o = 2 - 2cos(θ/2) + w~^T Kpo^-1 w~ / 2 + β sin(θ/2) u·w~`` solved for |w~|."""
    target = level * rng.uniform(0.95, 0.999, count)
    share = rng.uniform(0.05, 0.95, count)
    w = np.clip(share * target / 2.0, 0.0, 2.0 - 1e-9)
    angle = 2.0 * np.arccos(1.0 - w)
    axis = _unit(rng, count, 3)
    direction = _unit(rng, count, 3)
    kpo_inverse = np.linalg.inv(kpo)
    a = 0.5 * np.einsum("bi,ij,bj->b", direction, kpo_inverse, direction)
    b = beta * np.sin(angle / 2.0) * np.einsum("bi,bi->b", axis, direction)
    c = 2.0 * w - target  # < 0
    speed = (-b + np.sqrt(b * b - 4.0 * a * c)) / (2.0 * a)
    task_velocity = np.zeros((count, 6))
    task_velocity[:, 3:] = speed[:, None] * direction
    return _Starts(
        ["certified_set"] * count,
        envelope.position_m * _unit(rng, count, 3) if envelope else np.zeros((count, 3)),
        angle,
        axis,
        None,
        task_velocity,
    )


def _near_2pi_starts(envelope: Envelope | None, count: int, dof: int, task: str, rng) -> _Starts:
    small = 0.1 if envelope is None else 0.25
    position = (envelope.position_m if envelope else 0.0) * small if task == "pose" else 0.0
    speed = (envelope.velocity if envelope else 0.0) * small
    return _Starts(
        ["near_2pi"] * count,
        position * _unit(rng, count, 3),
        np.radians(rng.uniform(340.0, 359.5, count)),
        _unit(rng, count, 3),
        speed * _unit(rng, count, dof),
        None,
    )


def _subset(starts: _Starts, index: np.ndarray) -> _Starts:
    def pick(array):
        return None if array is None else array[index]

    return _Starts(
        [starts.family[i] for i in index], starts.p_err[index], starts.angle[index],
        starts.axis[index], pick(starts.joint_velocity_err), pick(starts.task_velocity_err),
    )  # fmt: skip


def _concatenate(parts: list[_Starts], dof: int) -> _Starts:
    joint = [
        p.joint_velocity_err if p.joint_velocity_err is not None else np.full((len(p.family), dof),
                                                                            np.nan)
        for p in parts
    ]
    task = [
        p.task_velocity_err if p.task_velocity_err is not None else np.full((len(p.family), 6),
                                                                           np.nan)
        for p in parts
    ]
    return _Starts(
        sum((p.family for p in parts), []),
        np.concatenate([p.p_err for p in parts]),
        np.concatenate([p.angle for p in parts]),
        np.concatenate([p.axis for p in parts]),
        np.concatenate(joint),
        np.concatenate(task),
    )


# ----------------------------------------------------------------------------- the runs
@dataclass(frozen=True)
class _Setup:
    chain: Any
    controller: str
    gains: Any
    task: str
    trajectory: Any
    start_q: np.ndarray
    hysteresis: float | None
    monitor: Any  # LyapunovMonitor
    decay_level: float | None  # V_0 of the decay certificate (its rate holds below it)
    tolerance_position_m: float
    tolerance_orientation_rad: float
    min_singularity_margin: float = 0.0


def _place(setup: _Setup, starts: _Starts, compiled):
    from qverify.kernels.control import gain_pack, task_range
    from qverify.kernels.placement import nominal_velocity_batch, place_batch

    chain = setup.chain
    r0, r1 = task_range(setup.task)
    desired0 = np.ascontiguousarray(setup.trajectory.sample(setup.trajectory.start_time))
    q0, residual = place_batch(
        np.ascontiguousarray(setup.start_q, dtype=float), desired0,
        np.ascontiguousarray(starts.p_err), np.ascontiguousarray(starts.angle),
        np.ascontiguousarray(starts.axis), r0, r1, chain.lower_limits, chain.upper_limits,
        *compiled.arrays,
    )  # fmt: skip
    # A Gauss-Newton step from an exactly singular J can overflow: such a start is unplaced.
    finite = np.all(np.isfinite(q0), axis=1) & np.isfinite(residual)
    residual = np.where(finite, residual, np.inf)
    q0 = np.where(finite[:, None], q0, np.asarray(setup.start_q, dtype=float)[None, :])
    _, g1, g2, *_ = gain_pack(setup.gains, chain.dof, setup.task)
    code = 0 if setup.controller == "rmrc" else 1
    nominal = nominal_velocity_batch(
        code, q0, desired0, g1, g2, r0, r1, *compiled.arrays, _initial_lift(setup, starts)
    )
    count = len(starts.family)
    velocity_err = (
        np.full((count, chain.dof), np.nan) if starts.joint_velocity_err is None
        else starts.joint_velocity_err.copy()
    )
    for b in np.flatnonzero(np.isnan(velocity_err[:, 0]) & finite):
        # A task-space velocity error [p~_dot; w~] = J_t δq_dot, so δq_dot = J_t^+ [..]
        # (least squares: defined at a singular J too).
        _, _, jac = compiled.jacobian(q0[b])
        rows = slice(r0, r1)
        try:
            velocity_err[b] = np.linalg.lstsq(jac[rows], starts.task_velocity_err[b, rows],
                                              rcond=None)[0]
        except np.linalg.LinAlgError:  # SVD did not converge: the start is not placed
            residual[b] = np.inf
    return q0, nominal - velocity_err, residual


def _initial_lift(setup: _Setup, starts: _Starts) -> np.ndarray:
    """``h(0)`` of each run: with the hybrid lift a start near 2π begins on the sheet the
    switch would choose at once (``h = -1``), so its ``v~(0)`` is the one asked for."""
    hybrid = setup.hysteresis is not None
    return np.array([-1.0 if hybrid and f == "near_2pi" else 1.0 for f in starts.family])


def _integrate(setup: _Setup, q0, q_dot0, horizon, step, lift_signs=None, guard_speeds=None):
    from qverify.kernels.integrate import simulate_batch

    # The divergence guard sits well above any speed a start begins with and above every
    # velocity limit of the arm; the limits themselves are judged by their own monitor.
    # Re-runs pass every start's speeds (``guard_speeds``), so a run's guard does not depend on
    # the batch it is re-run in.
    speeds = np.abs(np.asarray(q_dot0 if guard_speeds is None else guard_speeds, dtype=float))
    limits = np.asarray(setup.chain.velocity_limits, dtype=float)
    guard = max(
        100.0,
        10.0 * float(np.max(speeds[np.isfinite(speeds)], initial=0.0)),
        10.0 * float(np.max(limits[np.isfinite(limits)], initial=0.0)),
    )
    return simulate_batch(
        setup.chain, setup.controller, setup.gains, setup.trajectory, q0, q_dot0, horizon, step,
        task=setup.task, lift_signs=lift_signs, hysteresis=setup.hysteresis,
        lyapunov=setup.monitor, max_joint_speed=guard, monitor_sigma=True,
        sigma_exact_below=max(setup.min_singularity_margin, NEAR_SINGULAR), monitor_torque=True,
        velocity_tolerance=VELOCITY_TOLERANCE,
    )  # fmt: skip


def _final_angle(result) -> np.ndarray:
    """Orientation error angle at the end, on the side the lift is on (h eta~)."""
    eta = np.clip(result.lift_sign * result.eta_err, -1.0, 1.0)
    return 2.0 * np.arccos(eta)


def _joint_label(setup: _Setup, joint: int) -> str:
    return f"joint {joint + 1} ({setup.chain.joint_names[joint]!r})"


def _sigma_text(setup: _Setup, result, b: int) -> tuple[str, dict]:
    """The singularity verdict: from a start already below the margin, or falling to it."""
    margin = setup.min_singularity_margin
    start = result.sigma_min_start[b]
    detail = {"kind": "singularity", "sigma_min": float(result.sigma_min[b]),
              "required": margin, "t": float(result.sigma_min_at[b]),
              "sigma_min_start": float(start)}  # fmt: skip
    if np.isfinite(start) and start < margin:
        return (f"starts at sigma_min of J = {start:.3g}, below the required {margin:g} (the "
                f"start itself is that close to a singularity; the minimum over the run is "
                f"{result.sigma_min[b]:.3g})"), detail
    return (f"sigma_min of J falls to {result.sigma_min[b]:.3g} at t = "
            f"{result.sigma_min_at[b]:.3g} s, below the required {margin:g}"), detail


def _velocity_text(setup: _Setup, result, b: int, q_dot0: np.ndarray) -> tuple[str, dict]:
    """The velocity-limit verdict: the joint, its speed, the limit and the time."""
    limits = np.asarray(setup.chain.velocity_limits, dtype=float)
    joint = int(result.speed_joint[b])
    value = float(result.speed_value[b])
    first = float(result.speed_exceeded_at[b])
    detail = {"kind": "velocity", "joint": setup.chain.joint_names[joint],
              "joint_number": joint + 1, "value": value, "limit": float(limits[joint]),
              "ratio": float(result.speed_ratio[b]), "t": float(result.speed_at[b]),
              "first_exceeded_at": first}  # fmt: skip
    peak = (f"{_joint_label(setup, joint)} reaches q_dot = {value:.4g} rad/s at t = "
            f"{result.speed_at[b]:.3g} s, {100 * result.speed_ratio[b]:.0f}% of its velocity "
            f"limit {limits[joint]:.4g} rad/s")
    if first == 0.0:
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(np.isfinite(limits) & (limits > 0), np.abs(q_dot0) / limits, 0.0)
        at_start = int(np.argmax(ratio))
        detail["start_joint"] = setup.chain.joint_names[at_start]
        detail["start_value"] = float(q_dot0[at_start])
        text = (f"starts beyond a joint velocity limit: {_joint_label(setup, at_start)} at "
                f"q_dot = {q_dot0[at_start]:.4g} rad/s at t = 0 (limit "
                f"{limits[at_start]:.4g} rad/s)")
        if at_start != joint or result.speed_at[b] > 0.0:
            text += f"; {peak}"
        return text, detail
    return f"{peak} (first beyond a velocity limit at t = {first:.3g} s)", detail


def _verdicts(setup: _Setup, families: list[str], result, q_dot0=None, judge_end=True):
    """Per run: ``(what, judged, detail)`` — ``what`` the first violated claim (None if
    none), ``detail`` the limit it breaks (joint, value, limit, time) where it is one.
    ``judge_end=False`` leaves out the tolerance at the end (a re-run cut short)."""
    count = len(families)
    q_dot0 = np.full((count, setup.chain.dof), np.nan) if q_dot0 is None else q_dot0
    limit_at = result.joint_limit_at
    left_box = result.joint_limit_violation > LIMIT_TOLERANCE
    rise = result.v_rise / np.maximum(np.abs(result.v0), 1e-300)
    settled = np.ones(count, dtype=bool)
    if judge_end and setup.task != "orientation":
        settled &= result.p_err <= setup.tolerance_position_m
    if judge_end and setup.task != "position":
        settled &= _final_angle(result) <= setup.tolerance_orientation_rad
    hybrid = setup.hysteresis is not None
    sigma = result.sigma_min
    near_singular = max(setup.min_singularity_margin, NEAR_SINGULAR)
    singular = (sigma < near_singular) | result.diverged
    out = []
    for b, family in enumerate(families):
        if family == "near_2pi" and not hybrid:
            out.append((None, False, None))  # evidence of unwinding, not a claim
            continue
        if family == "near_2pi":
            # The hybrid lift claims convergence the short way; a start placed a near-full turn
            # along the lift sits a turn away in the joints, so the limits are not its claim.
            if result.diverged[b]:
                out.append((f"diverged at t = {result.diverged_at[b]:.3g} s", True, None))
            elif not settled[b]:
                out.append((f"did not settle the short way from near 2π (the hybrid lift's "
                            f"claim): {math.degrees(_final_angle(result)[b]):.3g}° at the end",
                            True, None))
            else:
                out.append((None, True, None))
            continue
        if family == "certified_set" and singular[b]:
            # Beyond the envelope the full-rank assumption may fail, and near a singularity
            # v_d changes faster than a fixed step resolves: not judged.
            out.append((None, False, None))
            continue
        if family == "certified_set" and left_box[b]:
            # Outside the joint box the Jacobian bounds are not proved; a rise of V before
            # the arm leaves it would still count.
            first = result.v_first_rise_at[b]
            if np.isfinite(first) and first < limit_at[b]:
                out.append((
                    f"V rose above V(0) at t = {first:.3g} s from inside the certified set, "
                    f"within the joint limits (by {rise[b]:.3g} of V(0) at most)",
                    True, None,
                ))
            else:
                out.append((None, False, None))
            continue
        if result.diverged[b]:
            start = result.sigma_min_start[b]
            if result.diverged_at[b] == 0.0:
                what = (f"starts at a singularity: the commanded joint speed is not finite at "
                        f"t = 0 (sigma_min of J = {sigma[b]:.3g})")
            elif np.isfinite(start) and start < near_singular:
                what = (f"starts at sigma_min of J = {start:.3g}, at a singularity: the joint "
                        f"speed blows up at t = {result.diverged_at[b]:.3g} s")
            else:
                what = (f"the motion runs into a singularity: the joint speed blows up at t = "
                        f"{result.diverged_at[b]:.3g} s (sigma_min of J down to {sigma[b]:.3g})")
            out.append((what, True, {"kind": "singularity", "sigma_min": float(sigma[b]),
                                     "t": float(result.diverged_at[b])}))
            continue
        if sigma[b] < setup.min_singularity_margin:
            what, detail = _sigma_text(setup, result, b)
            out.append((what, True, detail))
            continue
        if family == "certified_set":
            rose = np.isfinite(rise[b]) and rise[b] > RISE_TOLERANCE
            before_exit = not left_box[b] or result.v_rise_at[b] < limit_at[b]
            if rose and before_exit:
                out.append((
                    f"V rose by {rise[b]:.3g} of V(0) at t = {result.v_rise_at[b]:.3g} s from "
                    "inside the certified set, within the joint limits",
                    True, None,
                ))
            else:
                out.append((None, True, None))
            continue
        if left_box[b]:
            joint = int(result.margin_joint[b])
            out.append((
                f"left the joint limits at t = {limit_at[b]:.3g} s (by "
                f"{result.joint_limit_violation[b]:.3g}; {_joint_label(setup, joint)} reaches "
                f"{result.margin_value[b]:.4g} at t = {result.margin_at[b]:.3g} s)",
                True,
                {"kind": "position", "joint": setup.chain.joint_names[joint],
                 "joint_number": joint + 1, "value": float(result.margin_value[b]),
                 "margin": float(result.joint_margin[b]), "t": float(result.margin_at[b]),
                 "first_exceeded_at": float(limit_at[b])},
            ))  # fmt: skip
            continue
        if np.isfinite(result.speed_exceeded_at[b]):
            what, detail = _velocity_text(setup, result, b, q_dot0[b])
            out.append((what, True, detail))
            continue
        if result.torque_ratio[b] > 1.0 + EFFORT_TOLERANCE:
            joint = int(result.torque_joint[b])
            limit = float(setup.chain.effort_limits[joint])
            out.append((
                f"the commanded torque of joint {joint + 1} reaches "
                f"{100 * result.torque_ratio[b]:.0f}% of its effort limit "
                f"({result.torque_value[b]:.4g} against {limit:.4g} at t = "
                f"{result.torque_peak_at[b]:.3g} s; first above it at "
                f"t = {result.torque_exceeded_at[b]:.3g} s)",
                True,
                {"kind": "effort", "joint": setup.chain.joint_names[joint],
                 "joint_number": joint + 1, "value": float(result.torque_value[b]),
                 "limit": limit, "ratio": float(result.torque_ratio[b]),
                 "t": float(result.torque_peak_at[b]),
                 "first_exceeded_at": float(result.torque_exceeded_at[b])},
            ))  # fmt: skip
            continue
        if family == "envelope" and np.isfinite(rise[b]) and rise[b] > RISE_TOLERANCE:
            out.append((
                f"V rose by {rise[b]:.3g} of V(0) at t = {result.v_rise_at[b]:.3g} s", True, None
            ))
            continue
        excess = result.decay_excess[b]
        below = setup.decay_level is None or result.decay_v0[b] <= setup.decay_level * (1 + 1e-9)
        if family == "envelope" and below and np.isfinite(excess) and excess > RISE_TOLERANCE:
            out.append((
                f"V exceeds the certified V(0) e^(-γt) by {excess:.3g} of V(0) at t = "
                f"{result.decay_excess_at[b]:.3g} s",
                True, None,
            ))
            continue
        if not settled[b]:
            reached = []
            if setup.task != "orientation":
                reached.append(f"|p~| = {result.p_err[b]:.3g} m")
            if setup.task != "position":
                reached.append(f"{math.degrees(_final_angle(result)[b]):.3g}°")
            out.append((f"not within tolerance at the end ({', '.join(reached)})", True, None))
            continue
        out.append((None, True, None))
    return out


def _limit_score(kind: str, res, row: int) -> float:
    """How close run ``row`` of ``res`` comes to a limit of ``kind`` (larger is worse; nan
    where the kind is not monitored)."""
    if kind == "position":
        return -float(res.joint_margin[row])
    if kind == "velocity":
        return float(res.speed_ratio[row])
    if kind == "effort":
        return float(res.torque_ratio[row])
    return -float(res.sigma_min[row])


def _limit_entry(setup: _Setup, kind: str, res, row: int) -> dict[str, Any]:
    """Where run ``row`` of ``res`` comes closest to a limit of ``kind``: the joint, the value,
    the limit and the time (``ratio``: value over limit, 1 at the limit)."""
    names = setup.chain.joint_names
    if kind == "singularity":
        sigma = float(res.sigma_min[row])
        required = setup.min_singularity_margin
        exact_below = max(required, NEAR_SINGULAR)
        return {
            "sigma_min": sigma, "required": required, "t": float(res.sigma_min_at[row]),
            "ratio": required / sigma if required > 0 and sigma > 0 else math.nan,
            "exact": bool(sigma < exact_below),  # else a lower bound within m^(1/4) of it
            "exceeded": bool(sigma < required), "unit": "",
        }  # fmt: skip
    if kind == "position":
        joint = int(res.margin_joint[row])
        lower, upper = setup.chain.lower_limits[joint], setup.chain.upper_limits[joint]
        value = float(res.margin_value[row])
        limit = lower if abs(value - lower) <= abs(upper - value) else upper
        half = 0.5 * (upper - lower)
        ratio = abs(value - 0.5 * (upper + lower)) / half if np.isfinite(half) and half > 0 \
            else math.nan
        margin = float(res.joint_margin[row])
        return {
            "joint": names[joint], "joint_number": joint + 1, "value": value,
            "limit": float(limit), "margin": margin, "ratio": float(ratio),
            "t": float(res.margin_at[row]), "exceeded": bool(margin < -LIMIT_TOLERANCE),
            "unit": "rad" if setup.chain.revolute_mask[joint] else "m",
        }  # fmt: skip
    if kind == "velocity":
        joint = int(res.speed_joint[row])
        return {
            "joint": names[joint], "joint_number": joint + 1,
            "value": float(res.speed_value[row]),
            "limit": float(setup.chain.velocity_limits[joint]),
            "ratio": float(res.speed_ratio[row]), "t": float(res.speed_at[row]),
            "exceeded": bool(np.isfinite(res.speed_exceeded_at[row])),
            "first_exceeded_at": float(res.speed_exceeded_at[row]),
            "unit": "rad/s" if setup.chain.revolute_mask[joint] else "m/s",
        }  # fmt: skip
    joint = int(res.torque_joint[row])
    ratio = float(res.torque_ratio[row])
    return {
        "joint": names[joint], "joint_number": joint + 1, "value": float(res.torque_value[row]),
        "limit": float(setup.chain.effort_limits[joint]), "ratio": ratio,
        "t": float(res.torque_peak_at[row]), "exceeded": bool(ratio > 1.0 + EFFORT_TOLERANCE),
        "first_exceeded_at": float(res.torque_exceeded_at[row]),
        "unit": "N m" if setup.chain.revolute_mask[joint] else "N",
    }  # fmt: skip


#: Per limit kind, the field of a run's monitors that holds the time of its closest approach.
_PEAK_TIME = {"position": "margin_at", "velocity": "speed_at", "effort": "torque_peak_at",
              "singularity": "sigma_min_at"}


def _figures_run(kind, b, result, finest_run):
    """``(result, row)`` whose figures stand for run ``b`` and limit ``kind``: its finest
    re-run, unless that re-run was cut short before the coarse run's closest approach."""
    res, row, until = finest_run.get(b, (result, b, math.inf))
    if res is not result and math.isfinite(until):
        peak = float(getattr(result, _PEAK_TIME[kind])[b])
        if not peak <= until:
            return result, b
    return res, row


def _worst_limits(setup: _Setup, families, result, finest_run, q0, q_dot0, step):
    """Per limit kind, the run that comes closest to (or goes farthest beyond) it: over every
    run (``"all"``) and per family. A candidate's figures are those of its finest re-run
    (:func:`_figures_run`)."""
    best: dict[str, dict[str, tuple[float, int]]] = {}
    for b, family in enumerate(families):
        for kind in LIMIT_KINDS:
            res, row = _figures_run(kind, b, result, finest_run)
            score = _limit_score(kind, res, row)
            if not math.isfinite(score):
                continue
            for group in ("all", family):
                current = best.setdefault(group, {}).get(kind)
                if current is None or score > current[0]:
                    best[group][kind] = (score, b)
    out: dict[str, dict[str, dict]] = {}
    for group, kinds in best.items():
        out[group] = {}
        for kind, (_, b) in kinds.items():
            res, row = _figures_run(kind, b, result, finest_run)
            entry = _limit_entry(setup, kind, res, row)
            entry["run"] = {
                "family": families[b], "index": int(b), "q0": q0[b].tolist(),
                "q_dot0": q_dot0[b].tolist(), "step_s": float(res.t[1] - res.t[0])
                if res.t.size > 1 else step,
            }  # fmt: skip
            out[group][kind] = entry
    out.setdefault("all", {})
    return out


def _violation_window(setup: _Setup, family: str, result, b: int, horizon_s: float,
                      step: float) -> float | None:
    """How much of envelope run ``b`` its re-runs need: the coarse run's violations other
    than the tolerance at the end have all begun and peaked by then (plus a pad of
    ``max(8 steps, 2% of the horizon)``, on the step grid). None when the re-runs need the
    whole horizon: another family (its rules look at the whole run), a violation only at the
    end, or a window of most of the horizon."""
    if family != "envelope":
        return None
    times = []
    if result.diverged[b]:
        times.append(result.diverged_at[b])
    if result.sigma_min[b] < setup.min_singularity_margin:
        times.append(result.sigma_min_at[b])
    if result.joint_limit_violation[b] > LIMIT_TOLERANCE:
        times += [result.joint_limit_at[b], result.margin_at[b]]
    if np.isfinite(result.speed_exceeded_at[b]):
        times += [result.speed_exceeded_at[b], result.speed_at[b]]
    if result.torque_ratio[b] > 1.0 + EFFORT_TOLERANCE:
        times += [result.torque_exceeded_at[b], result.torque_peak_at[b]]
    rise = result.v_rise[b] / max(abs(result.v0[b]), 1e-300)
    if np.isfinite(rise) and rise > RISE_TOLERANCE:
        times += [result.v_first_rise_at[b], result.v_rise_at[b]]
    if np.isfinite(result.decay_excess[b]) and result.decay_excess[b] > RISE_TOLERANCE:
        times.append(result.decay_excess_at[b])
    times = [float(t) for t in times if np.isfinite(t)]
    if not times:
        return None
    pad = max(8.0 * step, 0.02 * horizon_s)
    until = math.ceil((max(times) + pad) / step - 1e-9) * step
    return until if until <= 0.75 * horizon_s else None


def _reproduce(setup, runs, families, q0, q_dot0, signs, until, step, finest_run,
               whole_horizon=False) -> dict[int, tuple[str, Any]]:
    """``{run: (what, detail)}`` for the ``runs`` whose re-runs up to ``until`` at h/4, then
    (those it keeps) at h/16 both show a violation; the end-of-horizon tolerance counts only
    with ``whole_horizon``. Records each re-run in ``finest_run`` as ``(result, row, until)``
    (``until`` infinite for a whole-horizon re-run). The divergence guard is that of every
    start, so a run's guard does not depend on the batch it is re-run in."""
    hits: list[tuple[int, str, Any]] = []
    kept = list(runs)
    for divisor in (4, 16):
        rerun = _integrate(setup, q0[kept], q_dot0[kept], until, step / divisor, signs[kept],
                           guard_speeds=q_dot0)
        verdicts = _verdicts(setup, [families[b] for b in kept], rerun, q_dot0[kept],
                             judge_end=whole_horizon)
        recorded = math.inf if whole_horizon else until
        finest_run.update({b: (rerun, row, recorded) for row, b in enumerate(kept)})
        hits = [(b, what, detail)
                for b, (what, _, detail) in zip(kept, verdicts, strict=True) if what]
        kept = [b for b, _, _ in hits]
        if not kept:
            break
    return {b: (what, detail) for b, what, detail in hits}


def _confirm(setup, batch, families, starts, result, q0, q_dot0, signs, horizon_s, step,
             finest_run) -> list[dict]:
    """The counterexamples among the candidate runs ``batch``: two finer steps (h/4, then h/16
    for what h/4 keeps) must both reproduce a violation before it counts, since a fast
    transient a step cannot resolve fools one (:func:`_reproduce`).

    An envelope run whose violations all happen early (:func:`_violation_window`) is re-run
    first up to then, since the motion before a time does not depend on the horizon: a
    violation both finer steps show by then is a counterexample, whatever the rest of the run
    does. What the short re-runs do not reproduce is re-run over the whole horizon, as every
    other candidate is, so the cut changes the cost and never the verdict's count."""
    windows = {b: _violation_window(setup, families[b], result, b, horizon_s, step)
               for b in batch}
    short = [b for b in batch if windows[b] is not None]
    reproduced: dict[int, tuple[str, Any]] = {}
    if short:
        reproduced = _reproduce(setup, short, families, q0, q_dot0, signs,
                                max(windows[b] for b in short), step, finest_run)
    whole = [b for b in batch if b not in reproduced]
    if whole:
        reproduced.update(_reproduce(setup, whole, families, q0, q_dot0, signs, horizon_s, step,
                                     finest_run, whole_horizon=True))
    confirmed = []
    for b in batch:
        if b not in reproduced:
            continue
        what, detail = reproduced[b]
        confirmed.append({
            "family": families[b],
            "index": int(b),
            "what": what,
            "limit": detail,
            "q0": q0[b].tolist(),
            "q_dot0": q_dot0[b].tolist(),
            "initial_error": {
                "position_m": float(np.linalg.norm(starts.p_err[b])),
                "orientation_deg": float(np.degrees(starts.angle[b])),
                "axis": starts.axis[b].tolist(),
            },
            "V0": float(result.v0[b]) if np.isfinite(result.v0[b]) else None,
        })  # fmt: skip
    return confirmed


def budgeted_runs(gains, trajectory, horizon_s: float, runs: int, step_budget: float):
    """``(step, horizon on the step grid, runs, note)``: the runs ``step_budget`` (runs × steps)
    affords, at least 10, and the note saying so when it cuts the request (None otherwise)."""
    step = choose_step(gains, trajectory, horizon_s)
    horizon = math.ceil(horizon_s / step - 1e-9) * step  # on the grid
    affordable = int(min(step_budget, 1e15) // max(1.0, horizon / step))
    if affordable >= runs:
        return step, horizon, runs, None
    note = (f"{runs} runs requested; {affordable} fit the compute budget at a {step:g} s step "
            "(a long horizon, or stiff gains that need a fine step)")
    return step, horizon, max(affordable, 10), note


def falsify(
    chain,
    controller: str,
    gains,
    task: str,
    trajectory,
    start_q,
    certificate: dict,
    envelope: Envelope | None,
    *,
    runs: int = DEFAULT_RUNS,
    horizon_s: float,
    hysteresis: float | None = None,
    tolerance_position_m: float = 1e-3,
    tolerance_orientation_deg: float = 0.1,
    min_singularity_margin: float = 0.0,
    seed: int = 0,
    step_budget: float = STEP_BUDGET,
) -> FalsificationResult:
    """Run the falsification; see the module docstring. ``certificate`` is the proof suite's
    (``roa_alpha``/``roa_level`` or ``roa_beta``; ``decay_loop``, ``decay_parameter``,
    ``certified_decay_rate``, ``decay_initial_level`` of the envelope's decay certificate).
    ``step_budget`` caps runs × steps (``math.inf``: every requested run)."""
    from qverify.kernels.integrate import LyapunovMonitor
    from qverify.kernels.kinematics import compiled_chain

    started = time.perf_counter()
    requested = runs
    rng = np.random.default_rng(seed)
    dof = chain.dof
    rac = controller == "rac"
    level = certificate.get("roa_level")
    parameter = certificate.get("roa_beta" if rac else "roa_alpha")
    has_level = (
        level is not None and parameter is not None and math.isfinite(level) and task != "position"
    )
    orientation = task != "position"
    shares = {"envelope": 0.5 if envelope else 0.0, "certified_set": 0.3 if has_level else 0.0,
              "near_2pi": 0.2 if orientation else 0.0}
    total = sum(shares.values())
    notes = []
    if total == 0:
        notes.append("no envelope, no finite certified level and no orientation task")
    step, horizon_s, runs, note = budgeted_runs(gains, trajectory, horizon_s, runs, step_budget)
    if note:
        notes.append(note)
    counts = {k: int(round(runs * v / total)) if total else 0 for k, v in shares.items()}
    if total and sum(counts.values()) == 0:
        counts[max(shares, key=shares.get)] = 1
    def draw(family: str, count: int) -> _Starts:
        if family == "envelope":
            return _envelope_starts(envelope, count, dof, task, rng)
        if family == "near_2pi":
            return _near_2pi_starts(envelope, count, dof, task, rng)
        if rac:
            return _rac_level_starts(parameter, gains.Kpo, level, envelope, count, rng)
        reach = max(2.0 * envelope.position_m, 0.05) if envelope else 0.05
        return _rmrc_level_starts(parameter, level, count, dof, task, reach, rng)

    decay_parameter = None
    decay_rate = 0.0
    decay_level = None
    if certificate.get("decay_loop") in ("rmrc", "rac_orientation"):
        decay_parameter = certificate["decay_parameter"]
        decay_rate = certificate["certified_decay_rate"]
        decay_level = certificate["decay_initial_level"]
    monitor = LyapunovMonitor(
        controller, task,
        invariance_parameter=parameter if has_level else None,
        decay_parameter=decay_parameter, decay_rate=decay_rate,
        kpo=gains.Kpo if rac else None, rise_tolerance=RISE_TOLERANCE,
    )  # fmt: skip
    setup = _Setup(
        chain, controller, gains, task, trajectory, np.asarray(start_q, dtype=float), hysteresis,
        monitor, decay_level, tolerance_position_m, math.radians(tolerance_orientation_deg),
        min_singularity_margin,
    )  # fmt: skip
    empty = FalsificationResult(
        0, requested, dict.fromkeys(counts, 0), 0, 0, {}, [], 0, step, horizon_s,
        time.perf_counter() - started, 0.0, 0.0, 0, notes,
    )  # fmt: skip
    if not any(counts.values()):
        return empty
    compiled = compiled_chain(chain)
    # Draw until each family has its count of placed starts: the joint limits and the arm's
    # reach block some (counted), so more are drawn, up to PLACEMENT_ROUNDS times.
    kept_parts, kept_q0, kept_q_dot0 = [], [], []
    unplaced = 0
    shortfall = 0  # what a family could not place goes to the next; the envelope's last
    for family in ("near_2pi", "certified_set", "envelope"):
        need = counts[family] + (shortfall if counts[family] else 0)
        for round_ in range(PLACEMENT_ROUNDS):
            if need <= 0:
                break
            batch = draw(family, need if round_ == 0 else 2 * need + 8)
            q0_b, q_dot0_b, residual = _place(setup, batch, compiled)
            ok = np.flatnonzero(residual < PLACEMENT_TOLERANCE)[:need]
            unplaced += int(np.sum(~(residual < PLACEMENT_TOLERANCE)))
            if ok.size:
                kept_parts.append(_subset(batch, ok))
                kept_q0.append(q0_b[ok])
                kept_q_dot0.append(q_dot0_b[ok])
            need -= ok.size
            if family != "envelope" and ok.size < PLACEMENT_MIN_RATE * len(residual):
                break
        if counts[family]:
            shortfall = max(need, 0)
            if family == "near_2pi" and need == counts[family] and hysteresis is not None:
                notes.append("no start near 2π could be placed (the joint limits block a "
                             "near-full turn): the hybrid lift's claim there is untested")
    if not kept_parts:
        empty.unplaced = unplaced
        empty.wall_s = time.perf_counter() - started
        return empty
    starts = _concatenate(kept_parts, dof)
    families = starts.family
    q0, q_dot0 = np.concatenate(kept_q0), np.concatenate(kept_q_dot0)
    signs = _initial_lift(setup, starts)
    result = _integrate(setup, q0, q_dot0, horizon_s, step, signs)
    verdicts = _verdicts(setup, families, result, q_dot0)
    candidates = [b for b, (what, _, _) in enumerate(verdicts) if what is not None]
    confirmed: list[dict] = []
    # The limit figures of a candidate come from its finest re-run (the coarse step's are
    # what the finer steps overrule): (result, row, until) per run index (:func:`_reproduce`).
    finest_run: dict[int, tuple[Any, int, float]] = {}
    tried: list[int] = []
    # Candidates are re-run a batch at a time until one is confirmed: one counterexample
    # decides the fail, and the rest count as untested (a diverging loop makes every run a
    # candidate, and each re-run costs 20 coarse runs).
    while len(tried) < min(len(candidates), MAX_CONFIRMATIONS) and not confirmed:
        batch = candidates[len(tried) : min(len(tried) + CONFIRMATION_BATCH, MAX_CONFIRMATIONS)]
        tried.extend(batch)
        confirmed.extend(_confirm(setup, batch, families, starts, result, q0, q_dot0, signs,
                                  horizon_s, step, finest_run))  # fmt: skip
    untested = len(candidates) - len(tried)
    confirmed_starts = {c["index"] for c in confirmed}
    # Candidates not re-run broke a claim at the coarse step: never drawn as clean runs.
    untested_starts = set(candidates) - set(tried)
    outcome = [
        "counterexample" if b in confirmed_starts
        else "not re-run" if b in untested_starts
        else "ok" if judged_run else "not judged"
        for b, (_, judged_run, _) in enumerate(verdicts)
    ]
    kept = np.arange(len(families))
    if rac:
        angular = []
        for b, original in enumerate(kept):
            if not np.isnan(starts.task_velocity_err[original, 0]):
                angular.append(float(np.linalg.norm(starts.task_velocity_err[original, 3:])))
            else:
                _, _, jac = compiled.jacobian(q0[b])
                angular.append(float(np.linalg.norm(jac[3:] @ starts.joint_velocity_err[original])))
        velocity = np.array(angular)
    else:
        velocity = np.linalg.norm(starts.joint_velocity_err[kept], axis=1)
    samples = {
        "theta_rad": starts.angle[kept].tolist(),
        "position_m": np.linalg.norm(starts.p_err[kept], axis=1).tolist(),
        "velocity": velocity.tolist(),
        "family": families,
        "outcome": outcome,
    }
    unjudged: dict[str, int] = {}
    for family, (_, judged, _) in zip(families, verdicts, strict=True):
        if not judged:
            why = ("near 2π with the continuous lift (evidence only)" if family == "near_2pi"
                   else "certified-set starts that left the joint box or the full-rank "
                   "region first")
            unjudged[why] = unjudged.get(why, 0) + 1
    judged = sum(1 for _, j, _ in verdicts if j)
    envelope_judged = np.array([j and f == "envelope"
                                for f, (_, j, _) in zip(families, verdicts, strict=True)])
    near = np.array([f == "near_2pi" for f in families])
    unwound = (
        int(np.sum(near & (result.lift_sign * result.eta_err > 0)))
        if near.any() and setup.hysteresis is None else 0
    )
    rise = result.v_rise / np.maximum(np.abs(result.v0), 1e-300)
    clean = np.array([j and what is None for what, j, _ in verdicts])
    monitored = clean & np.array([f != "near_2pi" for f in families]) & np.isfinite(rise)
    # The certified rate holds below its V_0 (the envelope's worst V): envelope starts only.
    applies = np.array([f == "envelope" for f in families]) & np.isfinite(result.decay_excess)
    if setup.decay_level is not None:
        applies &= result.decay_v0 <= setup.decay_level * (1 + 1e-9)
    excess = np.where(clean & applies, result.decay_excess, np.nan)
    worst = _worst_limits(setup, families, result, finest_run, q0, q_dot0, step)
    return FalsificationResult(
        runs=len(families),
        requested=requested,
        placed={k: sum(1 for f in families if f == k) for k in counts},
        unplaced=unplaced,
        judged=judged,
        unjudged=unjudged,
        counterexamples=confirmed,
        unconfirmed=len(tried) - len(confirmed),
        untested=untested,
        step_s=step,
        horizon_s=horizon_s,
        wall_s=time.perf_counter() - started,
        max_relative_rise=float(np.max(rise[monitored], initial=0.0)),
        max_decay_excess=float(np.nanmax(excess)) if np.any(np.isfinite(excess)) else math.nan,
        unwound=unwound,
        notes=notes,
        samples=samples,
        peak_torque_ratio=float(np.nanmax(np.where(envelope_judged, result.torque_ratio, np.nan)))
        if np.any(envelope_judged & np.isfinite(result.torque_ratio)) else math.nan,
        worst_limits=worst["all"],
        worst_limits_by_family={k: v for k, v in worst.items() if k != "all"},
    )
