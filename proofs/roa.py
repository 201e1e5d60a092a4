"""Regions of attraction around E1: certified sublevel sets, envelopes, and sampling.

**Certified** (a proof, given proved ``kJp``, ``kJo`` and an exact ``||w_d||_M``):

* RMRC: with ``Q ≻ 0`` (59) — or ``N ≻ 0`` for all norm-bounded ``J`` — ``V_dot < 0`` on
  ``D_rr`` except at E1 and E2. ``V(E2) = 4α``, so every ``{V < c}``, ``c <= 4α``, is
  positively invariant and excludes E2: it lies in E1's region of attraction (LaSalle).
* RAC: the position loop (61) is linear and globally exponentially stable; the orientation
  set ``{V_o < c}``, ``c <= V_o(E2) = 4``, is certified by ``Q_o ≻ 0`` (64).

Both rest on the assumptions of the paper: ``J`` stays full rank and the ``kJ`` bounds hold
along the motion (they do: they are proved for every ``q``).

An **envelope** is a box of initial errors: ``|p~| <= position_m``, orientation angle
``<= orientation_rad`` (``xi~ = [cos(θ/2), sin(θ/2) u]``, any axis), ``|v~| <= velocity``
(joint-velocity error, rad/s; for the RAC it bounds ``|w~| <= kJo velocity`` and
``|p~_dot| <= kJp velocity``). The worst case of ``V`` over an envelope is in closed form,
since ``eps~^T eps~ + (eta~ - 1)^2 = 2 - 2 cos(θ/2)`` for every axis.

**Empirical** evidence (an estimate, labelled so): :func:`sample_rmrc_convergence` and
:func:`sample_rac_convergence` integrate the reduced error dynamics from many initial states,
by default with the compiled kernels of :mod:`qverify.kernels.error_dynamics` (numba threads,
or Dask workers); ``engine="numpy"`` runs the readable numpy reference (``_rmrc_chunk``,
``_rac_chunk``) in processes. ``density="stratified"`` spreads the samples so that they reach
the certified boundary while many stay near the requested envelope.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
from qverify.proofs.decay import rac_orientation_rate_on_level, rmrc_rate_on_level

from qverify.error_dynamics import (
    rac_orientation_lyapunov,
    rac_orientation_rates,
    rmrc_error_rates,
    rmrc_lyapunov,
)
from qverify.gains import RacGains, RmrcGains

__all__ = [
    "Envelope",
    "RmrcRegion",
    "RacRegion",
    "EmpiricalRoa",
    "sample_rmrc_convergence",
    "sample_rac_convergence",
]


@dataclass(frozen=True)
class Envelope:
    """Maximum initial errors: position (m), orientation angle (rad), joint velocity (rad/s)."""

    position_m: float
    orientation_rad: float
    velocity: float

    def scaled(self, factor: float) -> Envelope:
        return Envelope(
            self.position_m * factor,
            min(self.orientation_rad * factor, 2 * np.pi),
            self.velocity * factor,
        )

    def as_dict(self) -> dict[str, float]:
        return {
            "position_m": self.position_m,
            "orientation_deg": math.degrees(self.orientation_rad),
            "velocity": self.velocity,
        }


def _largest_scale(worst, level: float, envelope: Envelope) -> float:
    """Largest ``s`` with ``worst(s · envelope) < level`` (``worst`` increases with s)."""
    if envelope.position_m == 0 and envelope.orientation_rad == 0 and envelope.velocity == 0:
        return math.inf
    high = 1.0
    while worst(envelope.scaled(high)) < level:
        high *= 2.0
        if (
            high > 1e9
            or envelope.scaled(high).orientation_rad >= 2 * np.pi
            and (envelope.position_m == 0 and envelope.velocity == 0)
        ):
            return high
    low = 0.0
    for _ in range(100):
        middle = 0.5 * (low + high)
        if worst(envelope.scaled(middle)) < level:
            low = middle
        else:
            high = middle
    return low


def _reach(envelope: Envelope, theta: float, position: float, velocity: float) -> float:
    """Largest of ``extent / envelope`` over the axes the envelope spans (0 if none)."""
    pairs = (
        (theta, envelope.orientation_rad), (position, envelope.position_m),
        (velocity, envelope.velocity),
    )  # fmt: skip
    return max((extent / size for extent, size in pairs if size > 0 and extent > 0), default=0.0)


@dataclass(frozen=True)
class RmrcRegion:
    """The certified set ``{V < level}`` of the RMRC, ``level = 4α`` (``V(E2)``)."""

    alpha: float
    source: str  # which certificate gave α: "condition_59" or "full_matrix_N"

    @property
    def level(self) -> float:
        return 4.0 * self.alpha

    def worst_value(self, envelope: Envelope) -> float:
        """``max V`` over the envelope: ``α [2 - 2 cos(θ/2) + p^2/2] + v^2/2``."""
        theta = min(envelope.orientation_rad, 2 * np.pi)
        return self.alpha * (2.0 - 2.0 * math.cos(theta / 2.0) + 0.5 * envelope.position_m**2) + (
            0.5 * envelope.velocity**2
        )

    def contains(self, envelope: Envelope) -> bool:
        return self.worst_value(envelope) < self.level

    def largest_scale(self, envelope: Envelope) -> float:
        """Largest factor by which ``envelope`` can be scaled and stay certified."""
        return _largest_scale(self.worst_value, self.level, envelope)

    def contains_states(self, p_err, eta_err, eps_err, v_err) -> np.ndarray:
        return rmrc_lyapunov(self.alpha, p_err, eta_err, eps_err, v_err) < self.level

    def reach(self, envelope: Envelope) -> float:
        """Envelope scale of the certified set's farthest point along one error axis: the
        boundary ``V = 4α`` meets the velocity axis at ``|v~| = sqrt(8α)``, the position axis
        at ``|p~| = sqrt(8)`` and the orientation axis at ``θ = 2π`` (E2)."""
        return _reach(
            envelope, 2.0 * math.pi, math.sqrt(2.0 * self.level / self.alpha),
            math.sqrt(2.0 * self.level),
        )  # fmt: skip


@dataclass(frozen=True)
class RacRegion:
    """The certified orientation set ``{V_o < 4}`` of the RAC (position part: global)."""

    beta: float
    Kpo: np.ndarray
    kJo: float

    level: float = 4.0

    def worst_value(self, envelope: Envelope) -> float:
        """``max V_o``: ``2 - 2cos(θ/2) + λmax(Kpo^-1) |w~|^2 / 2 + β sin(θ/2) |w~|``."""
        theta = min(envelope.orientation_rad, 2 * np.pi)
        w = self.kJo * envelope.velocity
        lam = 1.0 / float(np.linalg.eigvalsh(self.Kpo)[0])
        return (
            2.0
            - 2.0 * math.cos(theta / 2.0)
            + 0.5 * lam * w**2
            + self.beta * abs(math.sin(theta / 2.0)) * w
        )

    def contains(self, envelope: Envelope) -> bool:
        return self.worst_value(envelope) < self.level

    def largest_scale(self, envelope: Envelope) -> float:
        return _largest_scale(self.worst_value, self.level, envelope)

    def contains_states(self, eta_err, eps_err, w_err) -> np.ndarray:
        return self.lyapunov(eta_err, eps_err, w_err) < self.level

    def lyapunov(self, eta_err, eps_err, w_err) -> np.ndarray:
        return rac_orientation_lyapunov(self.beta, eta_err, eps_err, w_err, np.linalg.inv(self.Kpo))

    def reach(self, envelope: Envelope) -> float:
        """Envelope scale of the certified set's farthest point along one error axis: ``θ =
        2π`` (E2), and ``|w~| = sqrt(2 level λmax(Kpo))`` at ``eps~ = 0`` (``|w~| = kJo ×
        velocity``); the position loop is global and sets no reach."""
        lam = float(np.linalg.eigvalsh(self.Kpo)[-1])
        return _reach(
            Envelope(0.0, envelope.orientation_rad, envelope.velocity), 2.0 * math.pi, 0.0,
            math.sqrt(2.0 * self.level * lam) / self.kJo if self.kJo > 0 else 0.0,
        )  # fmt: skip


# ------------------------------------------------------------------------------ sampling


def _random_unit(rng: np.random.Generator, count: int, size: int) -> np.ndarray:
    x = rng.normal(size=(count, size))
    return x / np.linalg.norm(x, axis=1, keepdims=True)


DENSITIES = ("uniform", "stratified")
BOUNDARY_BAND = (0.8, 1.2)  # the boundary stratum's V / level, both sides of the boundary
_BISECTIONS = 40


def sample_initial_states(
    envelope: Envelope,
    count: int,
    dof: int,
    seed: int,
    scale_max: float,
    density: str = "uniform",
    *,
    lyapunov=None,
    level: float | None = None,
    active: tuple[bool, bool, bool] = (True, True, True),
):
    """Initial errors with orientation angle, position and velocity magnitudes at their own
    envelope scales (the ``scale`` of a sample is the largest of its three, so ``scale <= 1``
    means inside the requested envelope); directions are uniform.

    ``density="uniform"``: each of the three scales uniform in ``[0, scale_max]``.
    ``"stratified"``: a third with ``scale`` uniform on ``[0, min(2, scale_max)]`` (inside and
    just past the requested envelope); a third with ``scale`` log-uniform on
    ``[2, scale_max]`` (``[scale_max / 2, scale_max]`` below 4);
    a third near the certified boundary: along the ray of random relative scales, the scale
    where ``lyapunov(theta, p, eta, eps, v) = f level``, ``f`` uniform in
    :data:`BOUNDARY_BAND` (found by bisection; ``scale_max`` if the ray stays below). In each
    stratum one component (in the last, one of those ``active``, i.e. that ``lyapunov``
    reads) sits at the sample's scale and the others uniform below it, the law of the uniform
    draw given its largest scale. Without ``lyapunov`` the boundary third is drawn
    log-uniform as well. Strata are shuffled, so a prefix of the samples keeps the mix."""
    if density not in DENSITIES:
        raise ValueError(f"density: expected one of {DENSITIES}, found {density!r}")
    rng = np.random.default_rng(seed)
    ray = np.zeros(count, dtype=bool)
    if density == "uniform":
        scales = rng.uniform(0.0, scale_max, size=(count, 3))
    else:
        boundary = lyapunov is not None and level is not None
        scales, ray = _stratified_scales(rng, count, scale_max, active, boundary)
    axis = _random_unit(rng, count, 3)
    p_unit = _random_unit(rng, count, 3)
    v_unit = _random_unit(rng, count, dof)

    def states(component_scales, rows):
        theta = np.minimum(component_scales[:, 0] * envelope.orientation_rad, 2 * np.pi - 1e-3)
        p_err = p_unit[rows] * (component_scales[:, 1] * envelope.position_m)[:, None]
        v_err = v_unit[rows] * (component_scales[:, 2] * envelope.velocity)[:, None]
        eps = np.sin(theta / 2.0)[:, None] * axis[rows]
        return theta, p_err, np.cos(theta / 2.0), eps, v_err

    if ray.any():  # the boundary stratum: bisect each ray's scale for V = f level
        rows = np.flatnonzero(ray)
        shares = scales[rows]
        target = rng.uniform(*BOUNDARY_BAND, size=rows.size) * level
        low = np.zeros(rows.size)
        high = np.full(rows.size, float(scale_max))
        reaches = lyapunov(*states(shares * high[:, None], rows)) >= target
        for _ in range(_BISECTIONS):
            middle = 0.5 * (low + high)
            above = lyapunov(*states(shares * middle[:, None], rows)) >= target
            high = np.where(above & reaches, middle, high)
            low = np.where(above | ~reaches, low, middle)
        scales[rows] = shares * high[:, None]
    scale = np.max(scales, axis=1)
    theta, p_err, eta, eps, v_err = states(scales, slice(None))
    return scale, theta, p_err, eta, eps, v_err


def _stratified_scales(rng, count, scale_max, active, boundary: bool):
    """Component scales (count, 3) of ``density="stratified"``, strata shuffled, and the mask
    of the boundary stratum, whose rows hold relative scales (largest 1) to be bisected."""
    inner = count // 3
    rays = count // 3 if boundary else 0
    outer = count - inner - rays
    low = min(2.0, scale_max)
    parts = [_at_scale(rng, rng.uniform(0.0, low, inner), (True, True, True))]
    bottom = min(low, 0.5 * scale_max)
    outer_scale = np.exp(rng.uniform(math.log(bottom), math.log(scale_max), outer))
    parts.append(_at_scale(rng, outer_scale, (True, True, True)))
    parts.append(_at_scale(rng, np.ones(rays), active))
    order = rng.permutation(count)
    ray = np.arange(count) >= inner + outer
    return np.concatenate(parts)[order], ray[order]


def _at_scale(rng, scale: np.ndarray, active) -> np.ndarray:
    """One ``active`` component (random) at ``scale``, the other two uniform in ``[0, scale]``."""
    choices = np.flatnonzero(active) if any(active) else np.arange(3)
    top = choices[rng.integers(0, len(choices), size=scale.shape[0])]
    shares = rng.uniform(0.0, 1.0, size=(scale.shape[0], 3))
    shares[np.arange(scale.shape[0]), top] = 1.0
    return shares * scale[:, None]


@dataclass
class EmpiricalRoa:
    """Converged fractions of sampled initial states — an estimate, not a proof."""

    samples: int
    converged: np.ndarray  # bool per sample
    certified: np.ndarray  # bool per sample (inside the certified set)
    scale: np.ndarray  # envelope scale of each sample
    theta: np.ndarray
    bins: list[dict] = field(default_factory=list)
    states_per_second: float = 0.0
    position: np.ndarray | None = None  # |p~(0)| per sample (m)
    velocity: np.ndarray | None = None  # |v~(0)| (RMRC) or |w~(0)| (RAC) per sample
    horizon_s: float = 0.0  # integration horizon of the fast pass
    extended_s: float = 0.0  # longest horizon any sample needed (slow ones are integrated on)
    # Certified states the fast pass left unconverged, re-integrated at tight tolerance:
    counterexamples: list[dict] = field(default_factory=list)  # confirmed, with initial states
    resolved: int = 0  # candidates that converged when re-integrated (not counterexamples)
    unconfirmed: int = 0  # candidates not re-integrated (budget): neither pass nor fail

    @property
    def falsifications(self) -> int:
        """Certified initial states **confirmed** not to converge: must be zero."""
        return len(self.counterexamples)

    def summary(self) -> dict:
        return {
            "samples": self.samples,
            "converged_fraction": float(np.mean(self.converged)),
            "certified_fraction": float(np.mean(self.certified)),
            "falsifications": self.falsifications,
            "counterexamples": self.counterexamples[:10],
            "resolved_by_reintegration": self.resolved,
            "unconfirmed_candidates": self.unconfirmed,
            "horizon_s": self.horizon_s,
            "extended_horizon_s": self.extended_s,
            "bins": self.bins,
            "states_per_second": self.states_per_second,
            "kind": "estimate (sampled integration of the error dynamics)",
        }


def _bin(empirical: EmpiricalRoa, edges: np.ndarray) -> list[dict]:
    rows = []
    for low, high in zip(edges[:-1], edges[1:], strict=True):
        below = empirical.scale <= high if high == edges[-1] else empirical.scale < high
        mask = (empirical.scale >= low) & below
        if np.any(mask):
            rows.append(
                {
                    "scale_low": float(low),
                    "scale_high": float(high),
                    "count": int(mask.sum()),
                    "converged_fraction": float(np.mean(empirical.converged[mask])),
                    "certified_fraction": float(np.mean(empirical.certified[mask])),
                }
            )
    return rows


def _bin_edges(scale_max: float, density: str) -> np.ndarray:
    """Eight bins on ``[0, scale_max]``: even for ``uniform``; for ``stratified`` four even ones
    up to 2 and four geometric ones beyond (the strata's own spacing)."""
    if density == "uniform" or scale_max <= 4.0:
        return np.linspace(0.0, scale_max, 9)
    return np.concatenate([np.linspace(0.0, 2.0, 5), np.geomspace(2.0, scale_max, 5)[1:]])


def _step_schedule(horizon: float, first: float, largest: float) -> np.ndarray:
    """Steps growing geometrically from ``first`` to ``largest`` and summing to ``horizon``:
    small where the fast transients live, large afterwards."""
    steps = []
    total, h = 0.0, first
    while total < horizon:
        h = min(h, largest, horizon - total)
        steps.append(h)
        total += h
        h *= 1.15
    return np.array(steps)


def _integrate_on_sphere(rates, state: list, eta_index: int, steps: np.ndarray) -> list:
    """Classic RK4 over ``steps`` of a state list whose entries ``eta_index`` and
    ``eta_index + 1`` are ``eta~`` and ``eps~``, renormalised onto S^3 after every step."""
    t = 0.0
    for h in steps:
        k1 = rates(state, t)
        k2 = rates([x + 0.5 * h * k for x, k in zip(state, k1, strict=True)], t + 0.5 * h)
        k3 = rates([x + 0.5 * h * k for x, k in zip(state, k2, strict=True)], t + 0.5 * h)
        k4 = rates([x + h * k for x, k in zip(state, k3, strict=True)], t + h)
        state = [
            x + h / 6.0 * (a + 2 * b + 2 * c + d)
            for x, a, b, c, d in zip(state, k1, k2, k3, k4, strict=True)
        ]
        t += h
        norm = np.sqrt(state[eta_index] ** 2 + np.sum(state[eta_index + 1] ** 2, axis=1))
        state[eta_index] = state[eta_index] / norm
        state[eta_index + 1] = state[eta_index + 1] / norm[:, None]
    return state


def _rmrc_chunk(args):
    (p_err, eta, eps, v_err, gains, j_p, j_o, w_d, horizon, first, largest, *rest) = args
    start = rest[0] if rest else 0.0  # time already elapsed: v~(t) continues from there
    # v~(t) = expm(-Kv t) v~(0) exactly (53): evaluated in Kv's eigenbasis, so the stiff
    # velocity loop never limits the RK4 step of (p~, xi~).
    values, vectors = np.linalg.eigh(gains.Kv)
    modal = v_err @ vectors

    def velocity(t):
        return (modal * np.exp(-values * (start + t))) @ vectors.T

    def rates(state, t):
        p, e, s = state
        rate = rmrc_error_rates(p, e, s, velocity(t), gains.Kp, gains.Ko, gains.Kv, j_p, j_o, w_d)
        return rate[:3]

    return _integrate_on_sphere(
        rates, [p_err.copy(), eta.copy(), eps.copy()], 1, _step_schedule(horizon, first, largest)
    )


MAX_HORIZON_S = 300.0  # cap of the fast pass's horizon (s)
EXTEND_FACTOR = 8  # certified, unconverged samples are integrated on up to this × horizon
CONFIRM_FACTOR = 20  # a candidate is re-integrated at tight tolerance over this × horizon
MAX_CONFIRMATIONS = 20  # candidates re-integrated one by one (the rest are reported)
CONFIRM_BUDGET_S = 5.0  # wall time for the confirmations; the rest stay unconfirmed
MAX_STEPS = 6000  # RK4 steps per pass; stiffer or slower gains are not sampled


SAMPLE_STEP_BUDGET = 4e6  # samples × RK4 steps per pass, numpy (a second or two on 2 cores)
COMPILED_STEP_BUDGET = 4e7  # the same, compiled (1-3 s on 2 cores: ~2e7 RAC, ~9e6 RMRC steps/CPU s)
ENGINES = ("compiled", "numpy")


def _budget(engine: str) -> float:
    if engine not in ENGINES:
        raise ValueError(f"engine: expected one of {ENGINES}, found {engine!r}")
    return COMPILED_STEP_BUDGET if engine == "compiled" else SAMPLE_STEP_BUDGET


def _affordable(count: int, steps: int, budget: float = SAMPLE_STEP_BUDGET) -> int:
    """Fewer samples when the gains need many steps, so a pass stays within its budget."""
    return int(max(min(count, budget // max(steps, 1)), min(count, 500)))


class SamplingTooCostly(RuntimeError):
    """The gains are too stiff or too slow for the sampler's step budget (evidence only)."""


def _kj_of(j_p: np.ndarray, j_o: np.ndarray) -> tuple[float, float]:
    """Spectral norms of the frozen Jacobian blocks (the sampled error model's own kJ)."""
    return float(np.linalg.norm(j_p, 2)), float(np.linalg.norm(j_o, 2))


def _extend(
    converged, certified, state: list, integrate_on, horizon: float, steps: int,
    budget: float = SAMPLE_STEP_BUDGET,
) -> float:
    """Integrate the certified samples that have not converged further, one horizon at a time
    (in place), up to ``EXTEND_FACTOR`` horizons: slow convergence is not a counterexample.
    Returns the longest total horizon used."""
    total = horizon
    pending = np.flatnonzero(certified & ~converged)
    spent = 0
    while pending.size and total < EXTEND_FACTOR * horizon and spent < budget:
        spent += pending.size * steps
        new_state, done = integrate_on(pending, state, total)
        for x, value in zip(state, new_state, strict=True):
            x[pending] = value
        converged[pending] = done
        total += horizon
        pending = pending[~done]
    return total


def _confirm(converged, certified, confirm, scale, theta) -> tuple[list[dict], int, int]:
    """Re-integrate each remaining candidate (certified, unconverged) at tight tolerance from
    its initial state; it is a counterexample only if ``V`` rises along it. Returns
    (counterexamples, number resolved, number left unconfirmed by the budget)."""
    import time

    candidates = np.flatnonzero(certified & ~converged)
    counterexamples, resolved, checked = [], 0, 0
    started = time.perf_counter()
    for index in candidates[:MAX_CONFIRMATIONS]:
        if time.perf_counter() - started > CONFIRM_BUDGET_S:
            break
        checked += 1
        outcome = confirm(int(index))
        # V is non-increasing on the certified set (the proof), so a certified state can only
        # contradict it by V rising; one that is merely slow is not a counterexample.
        if outcome.get("timed_out"):
            checked -= 1  # left unconfirmed
        elif not outcome["lyapunov_increase"]:
            converged[index] = converged[index] or outcome["converged"]
            resolved += 1
        else:
            counterexamples.append(
                {"sample": int(index), "scale": float(scale[index]),
                 "theta_deg": math.degrees(float(theta[index])), **outcome}
            )
    return counterexamples, resolved, int(candidates.size - checked)


class _OutOfTime(RuntimeError):
    """One confirmation ran past its wall-time budget (then it is unconfirmed, not failed)."""


def _with_deadline(rhs, seconds: float = 1.0):
    """``rhs`` that raises :class:`_OutOfTime` after ``seconds`` of wall time."""
    import time

    end = time.perf_counter() + seconds

    def limited(t, x):
        if time.perf_counter() > end:
            raise _OutOfTime
        return rhs(t, x)

    return limited


def _lyapunov_increase(values: np.ndarray) -> bool:
    """Whether ``V`` rises along a tight integration by more than its round-off."""
    rises = np.diff(values)
    return bool(np.any(rises > 1e-8 * max(float(values[0]), 1e-12)))


def _confirm_rmrc(gains, region, j_p, j_o, w_d, p0, eta0, eps0, v0, horizon, tolerance):
    """A tight-tolerance (DOP853, rtol 1e-10) integration of (57) from one initial state."""
    from scipy.integrate import solve_ivp

    values, vectors = np.linalg.eigh(gains.Kv)
    modal = v0 @ vectors

    def velocity(t):
        return (modal * np.exp(-values * t)) @ vectors.T

    def rhs(t, x):
        p, e, s_ = x[:3][None], x[3:4], x[4:7][None]
        rates = rmrc_error_rates(
            p, e, s_, velocity(t)[None], gains.Kp, gains.Ko, gains.Kv, j_p, j_o, w_d[None]
        )
        return np.concatenate([rates[0][0], rates[1], rates[2][0]])

    try:
        solution = solve_ivp(
            _with_deadline(rhs), (0.0, horizon), np.concatenate([p0, [eta0], eps0]),
            method="DOP853",
            rtol=1e-10, atol=1e-12, dense_output=False,
        )
    except _OutOfTime:
        return {"converged": False, "lyapunov_increase": False, "timed_out": True}
    x = solution.y.T
    v = np.stack([velocity(t) for t in solution.t])
    lyapunov = rmrc_lyapunov(region.alpha, x[:, :3], x[:, 3], x[:, 4:7], v)
    final = x[-1]
    converged = bool(final[3] > 1.0 - 1e-6 and np.linalg.norm(final[:3]) < tolerance)
    return {
        "converged": converged,
        "lyapunov_increase": _lyapunov_increase(lyapunov),
        "final_eta": float(final[3]),
        "horizon_s": horizon,
        "initial_state": {"p_err": p0.tolist(), "eta_err": float(eta0), "eps_err": eps0.tolist(),
                          "v_err": v0.tolist()},
    }


def _confirm_rac(gains, region, w_d, eta0, eps0, w0, horizon):
    """A tight-tolerance (DOP853, rtol 1e-10) integration of (62) from one initial state."""
    from scipy.integrate import solve_ivp

    def rhs(t, x):
        rates = rac_orientation_rates(x[0:1], x[1:4][None], x[4:7][None], gains.Kpo, gains.kv,
                                      w_d[None])
        return np.concatenate([rates[0], rates[1][0], rates[2][0]])

    try:
        solution = solve_ivp(
            _with_deadline(rhs), (0.0, horizon), np.concatenate([[eta0], eps0, w0]),
            method="DOP853", rtol=1e-10, atol=1e-12,
        )
    except _OutOfTime:
        return {"converged": False, "lyapunov_increase": False, "timed_out": True}
    x = solution.y.T
    lyapunov = rac_orientation_lyapunov(
        region.beta, x[:, 0], x[:, 1:4], x[:, 4:7], np.linalg.inv(region.Kpo)
    )
    converged = bool(x[-1, 0] > 1.0 - 1e-6)
    return {
        "converged": converged,
        "lyapunov_increase": _lyapunov_increase(lyapunov),
        "final_eta": float(x[-1, 0]),
        "horizon_s": horizon,
        "initial_state": {"eta_err": float(eta0), "eps_err": eps0.tolist(), "w_err": w0.tolist()},
    }


def _parallel(function, chunks, workers: int, client=None):
    """Run the chunks in this process, in a process pool, or on a Dask ``client``."""
    if client is not None:
        return client.gather(client.map(function, chunks, pure=False))
    if workers <= 1 or len(chunks) == 1:
        return [function(chunk) for chunk in chunks]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(function, chunks))


def _rmrc_chunk_compiled(args):
    """:func:`_rmrc_chunk` by the compiled kernel (numba threads of this process)."""
    from qverify.kernels.error_dynamics import integrate_rmrc

    (p_err, eta, eps, v_err, gains, j_p, j_o, w_d, horizon, first, largest, *rest) = args
    steps = _step_schedule(horizon, first, largest)
    return list(
        integrate_rmrc(p_err, eta, eps, v_err, gains.Kp, gains.Ko, gains.Kv, j_p, j_o, w_d,
                       steps, rest[0] if rest else 0.0)  # fmt: skip
    )


def _rac_chunk_compiled(args):
    """:func:`_rac_chunk` by the compiled kernel (numba threads of this process)."""
    from qverify.kernels.error_dynamics import integrate_rac

    (eta, eps, w_err, kpo, kv, w_d, horizon, step) = args
    return list(integrate_rac(eta, eps, w_err, kpo, kv, w_d, horizon, step))


@contextmanager
def _numba_threads(count: int | None):
    """numba's thread count set to ``count`` (all of them if None) for the block."""
    import numba

    from qverify.kernels import launch_worker_threads

    previous = launch_worker_threads()
    wanted = numba.config.NUMBA_NUM_THREADS if count is None else count
    numba.set_num_threads(max(1, min(int(wanted), numba.config.NUMBA_NUM_THREADS)))
    try:
        yield
    finally:
        numba.set_num_threads(previous)


COMPILED_STATES_PER_CALL = 50_000
"""States per compiled kernel call of a local pass (a fraction of a second): a signal waits
for the call to end (:func:`qverify.kernels.signals_held`)."""


class _Engine:
    """Where the chunks of a pass run: the numpy reference in ``workers`` processes, or the
    compiled kernel in one call on ``workers`` numba threads; on a Dask ``client`` either way
    one chunk per worker. :meth:`local` runs one chunk in this process (the extensions);
    :meth:`warm` makes the first call (compilation or cache load) before the timed pass."""

    def __init__(self, engine: str, numpy_chunk, compiled_chunk, workers, client):
        _budget(engine)
        self.compiled = engine == "compiled"
        self.function = compiled_chunk if self.compiled else numpy_chunk
        self.workers, self.client = workers, client

    def splits(self, count: int) -> list[np.ndarray]:
        if self.client is not None:
            parts = max(1, len(self.client.scheduler_info()["workers"]))
        elif self.compiled:  # one kernel call per 50 000 states: Ctrl-C waits for a call
            parts = max(1, math.ceil(count / COMPILED_STATES_PER_CALL))
        else:
            parts = self.workers or min(2, os.cpu_count() or 1)
        return np.array_split(np.arange(count), parts)

    def warm(self, chunk) -> None:
        if self.compiled and self.client is None:
            with _numba_threads(self.workers):
                self.function(chunk)

    def run(self, chunks: list) -> list:
        if self.client is not None or not self.compiled:
            return _parallel(self.function, chunks, len(chunks), self.client)
        with _numba_threads(self.workers):
            return [self.function(chunk) for chunk in chunks]

    def local(self, chunk):
        if not self.compiled:
            return self.function(chunk)
        with _numba_threads(self.workers):
            return self.function(chunk)


def sample_rmrc_convergence(
    gains: RmrcGains,
    region: RmrcRegion,
    envelope: Envelope,
    j_p: np.ndarray,
    j_o: np.ndarray,
    w_d_max: float,
    count: int = 10_000,
    scale_max: float = 2.0,
    horizon: float | None = None,
    seed: int = 0,
    workers: int | None = None,
    client=None,
    *,
    engine: str = "compiled",
    density: str = "uniform",
) -> EmpiricalRoa:
    """Integrate (57) from ``count`` sampled initial errors (RK4; ``engine`` ``compiled``
    on ``workers`` numba threads, or ``numpy`` vectorised in ``workers`` processes; chunks on
    the Dask ``client`` if given). ``J`` is frozen at the given matrices (the arm's start
    configuration) and ``w_d`` is constant, of magnitude ``||w_d||_M`` in a random direction
    per sample: the error-space model, not the full arm (Drake runs cover that). ``density``:
    see :func:`sample_initial_states` (``stratified`` reaches the certified boundary)."""
    import time

    n = gains.dof
    budget = _budget(engine)
    scale, theta, p_err, eta, eps, v_err = sample_initial_states(
        envelope, count, n, seed, scale_max, density,
        lyapunov=lambda th, p, e, s, v: rmrc_lyapunov(region.alpha, p, e, s, v),
        level=region.level,
        active=(envelope.orientation_rad > 0, envelope.position_m > 0, envelope.velocity > 0),
    )  # fmt: skip
    rng = np.random.default_rng(seed + 1)
    w_d = _random_unit(rng, count, 3) * w_d_max
    slowest = min(
        float(np.linalg.eigvalsh(gains.Kp)[0]),
        0.5 * float(np.linalg.eigvalsh(gains.Ko)[0]),
        float(np.linalg.eigvalsh(gains.Kv)[0]),
    )
    # The horizon: from the certified rate on {V <= 2α} (half the region), long enough to
    # reach the convergence test below, and at least 15 time constants of the slowest linear
    # mode. Samples that need longer are integrated on (see _extend), never declared failed.
    if horizon is None:
        # Any α in (0, region.alpha] certifies a rate for its own V: take the fastest.
        rate = max(
            rmrc_rate_on_level(gains, *_kj_of(j_p, j_o), a, 2.0 * a)
            for a in region.alpha * np.geomspace(1e-3, 1.0, 30)
        )
        by_rate = math.log(2.0 / 1e-6) / rate if rate > 0 else 0.0
        horizon = min(max(15.0 / slowest, by_rate), MAX_HORIZON_S)
    slow_fastest = max(
        float(np.linalg.eigvalsh(gains.Kp)[-1]), float(np.linalg.eigvalsh(gains.Ko)[-1])
    )
    largest = min(1.0 / slow_fastest, horizon / 60)
    first = min(largest, 0.05 / float(np.linalg.eigvalsh(gains.Kv)[-1]))
    steps = len(_step_schedule(horizon, first, largest))
    if steps > MAX_STEPS:
        raise SamplingTooCostly(
            f"the gains need {steps} RK4 steps over a {horizon:.3g} s horizon (budget "
            f"{MAX_STEPS}): too stiff to sample"
        )
    count = _affordable(count, steps, budget)
    scale, theta, p_err, eta, eps, v_err, w_d = (
        x[:count] for x in (scale, theta, p_err, eta, eps, v_err, w_d)
    )
    runner = _Engine(engine, _rmrc_chunk, _rmrc_chunk_compiled, workers, client)

    def chunk(i, *rest):
        return (p_err[i], eta[i], eps[i], v_err[i], gains, j_p, j_o, w_d[i], horizon, first,
                largest, *rest)  # fmt: skip

    chunks = [chunk(i) for i in runner.splits(count)]
    runner.warm(chunk(slice(0, 1)))
    started = time.perf_counter()
    finals = runner.run(chunks)
    elapsed = time.perf_counter() - started
    final_p = np.concatenate([f[0] for f in finals])
    final_eta = np.concatenate([f[1] for f in finals])
    final_eps = np.concatenate([f[2] for f in finals])
    position_tolerance = 1e-3 * max(envelope.position_m, 1e-3)

    def has_converged(p, e):
        return (e > 1.0 - 1e-6) & (np.linalg.norm(p, axis=1) < position_tolerance)

    converged = has_converged(final_p, final_eta)
    certified = region.contains_states(p_err, eta, eps, v_err)

    def integrate_on(indices, state, start):
        p, e, s_ = runner.local(
            (*(x[indices] for x in state), v_err[indices], gains, j_p, j_o, w_d[indices],
             horizon, largest, largest, start)
        )
        return (p, e, s_), has_converged(p, e)

    extended = _extend(
        converged, certified, [final_p, final_eta, final_eps], integrate_on, horizon, steps,
        budget,
    )  # fmt: skip

    def confirm(index):
        return _confirm_rmrc(
            gains, region, j_p, j_o, w_d[index], p_err[index], eta[index], eps[index],
            v_err[index], CONFIRM_FACTOR * horizon, position_tolerance,
        )

    counterexamples, resolved, unconfirmed = _confirm(
        converged, certified, confirm, scale, theta
    )
    empirical = EmpiricalRoa(
        count,
        converged,
        certified,
        scale,
        theta,
        states_per_second=count / elapsed,
        position=np.linalg.norm(p_err, axis=1),
        velocity=np.linalg.norm(v_err, axis=1),
        horizon_s=horizon,
        extended_s=extended,
        counterexamples=counterexamples,
        resolved=resolved,
        unconfirmed=unconfirmed,
    )
    empirical.bins = _bin(empirical, _bin_edges(scale_max, density))
    return empirical


def _rac_chunk(args):
    (eta, eps, w_err, kpo, kv, w_d, horizon, step) = args
    count = int(math.ceil(horizon / step))

    def rates(state, t):
        return rac_orientation_rates(state[0], state[1], state[2], kpo, kv, w_d)

    return _integrate_on_sphere(
        rates, [eta.copy(), eps.copy(), w_err.copy()], 0, np.full(count, horizon / count)
    )


def sample_rac_convergence(
    gains: RacGains,
    region: RacRegion,
    envelope: Envelope,
    w_d_max: float,
    count: int = 10_000,
    scale_max: float = 2.0,
    horizon: float | None = None,
    seed: int = 0,
    workers: int | None = None,
    client=None,
    *,
    engine: str = "compiled",
    density: str = "uniform",
) -> EmpiricalRoa:
    """Integrate the RAC orientation loop (62) from sampled ``(xi~, w~)`` (``|w~| <=
    kJo × velocity``); ``w_d`` constant of magnitude ``||w_d||_M``, random direction.
    ``engine``, ``workers``, ``client``, ``density``: as :func:`sample_rmrc_convergence`."""
    import time

    budget = _budget(engine)
    scale, theta, _, eta, eps, w_unit = sample_initial_states(
        envelope, count, 3, seed, scale_max, density,
        lyapunov=lambda th, p, e, s, w: region.lyapunov(e, s, w * region.kJo),
        level=region.level,
        active=(envelope.orientation_rad > 0, False, envelope.velocity > 0 and region.kJo > 0),
    )  # fmt: skip
    w_err = w_unit * region.kJo
    rng = np.random.default_rng(seed + 1)
    w_d = _random_unit(rng, count, 3) * w_d_max
    lam = np.linalg.eigvalsh(gains.Kpo)
    # Slowest mode of λ^2 + kv λ + λ(Kpo)/2 = 0 near E1 (w_d = 0), and the certified rate on
    # {V_o <= 2} with ||w_d||_M included: the horizon is the longer of the two estimates.
    disc = gains.kv**2 - 2.0 * lam[0]
    slowest = (gains.kv - math.sqrt(disc)) / 2.0 if disc > 0 else gains.kv / 2.0
    if horizon is None:
        rate = max(
            rac_orientation_rate_on_level(gains, b, w_d_max, 2.0)
            for b in region.beta * np.geomspace(1e-3, 1.0, 30)
        )
        by_rate = math.log(2.0 / 1e-6) / rate if rate > 0 else 0.0
        horizon = min(max(25.0 / slowest, by_rate), MAX_HORIZON_S)
    step = min(0.5 / max(gains.kv, math.sqrt(lam[-1])), horizon / 200)
    if horizon / step > MAX_STEPS:
        raise SamplingTooCostly(
            f"the gains need {horizon / step:.0f} RK4 steps over a {horizon:.3g} s horizon "
            f"(budget {MAX_STEPS}): too stiff to sample"
        )
    count = _affordable(count, int(math.ceil(horizon / step)), budget)
    scale, theta, eta, eps, w_err, w_d = (
        x[:count] for x in (scale, theta, eta, eps, w_err, w_d)
    )
    runner = _Engine(engine, _rac_chunk, _rac_chunk_compiled, workers, client)

    def chunk(i):
        return (eta[i], eps[i], w_err[i], gains.Kpo, gains.kv, w_d[i], horizon, step)

    chunks = [chunk(i) for i in runner.splits(count)]
    runner.warm(chunk(slice(0, 1)))
    started = time.perf_counter()
    finals = runner.run(chunks)
    elapsed = time.perf_counter() - started
    final_eta = np.concatenate([f[0] for f in finals])
    final_eps = np.concatenate([f[1] for f in finals])
    final_w = np.concatenate([f[2] for f in finals])
    converged = final_eta > 1.0 - 1e-6
    certified = region.contains_states(eta, eps, w_err)

    def integrate_on(indices, state, start):
        e, s_, w = runner.local(
            (*(x[indices] for x in state), gains.Kpo, gains.kv, w_d[indices], horizon, step)
        )
        return (e, s_, w), e > 1.0 - 1e-6

    extended = _extend(
        converged,
        certified,
        [final_eta, final_eps, final_w],
        integrate_on,
        horizon,
        int(math.ceil(horizon / step)),
        budget,
    )

    def confirm(index):
        return _confirm_rac(
            gains, region, w_d[index], eta[index], eps[index], w_err[index],
            CONFIRM_FACTOR * horizon,
        )

    counterexamples, resolved, unconfirmed = _confirm(
        converged, certified, confirm, scale, theta
    )
    empirical = EmpiricalRoa(
        count,
        converged,
        certified,
        scale,
        theta,
        states_per_second=count / elapsed,
        position=np.zeros(count),
        velocity=np.linalg.norm(w_err, axis=1),
        horizon_s=horizon,
        extended_s=extended,
        counterexamples=counterexamples,
        resolved=resolved,
        unconfirmed=unconfirmed,
    )
    empirical.bins = _bin(empirical, _bin_edges(scale_max, density))
    return empirical
