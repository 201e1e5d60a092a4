"""A certified exponential decay rate of the Lyapunov functions, and a proved settle time.

Derivations in ``docs/decay_and_settle_time.md``; they extend Section 5.2 (57), (59) and
Section 5.3 (61), (62), (64) of Campa & Camarillo (2008). In short, with ``w = 1 - eta~``:

* RMRC. Along (57), ``V_dot <= -z^T Q' z`` with ``z = (|p~|, |eps~|, |v~|)`` and
  ``Q' = [[α λ(Kp), 0, -α kJp/2], [0, α λ(Ko), -α kJo/2], [-α kJp/2, -α kJo/2, λ(Kv)]]``
  (the paper's ``Q`` plus the ``1/2 α λ(Ko) (1 - eta~^2)`` term it keeps apart). On the
  invariant set ``{V <= V_0}``, ``V_0 < 4α``, ``w <= w_bar = V_0 / (2α) < 2``, so
  ``2w = 2|eps~|^2 / (2 - w) <= 2|eps~|^2 / (2 - w_bar)`` and ``V <= z^T P z``,
  ``P = diag(α/2, 2α/(2 - w_bar), 1/2)``. Then ``Q' ⪰ γ P`` gives ``V(t) <= V_0 e^{-γ t}``.
* RAC orientation. Along (62), exactly,
  ``V_o_dot = -kv w~^T Kpo^-1 w~ + β/2 eta~ |w~|^2 - β (eps~ × w_d)·w~ - β kv eps~^T w~
  - β eps~^T Kpo eps~``, so ``V_o_dot <= -1/2 ζ^T Q'_o ζ``, ``ζ = (|eps~|, |w~|)``,
  ``Q'_o = [[2 β λ(Kpo), -β (kv + ||w_d||_M)], [-β (kv + ||w_d||_M), 2 kv λ(Kpo^-1) - β]]``
  (``Q'_o ⪰`` the paper's ``Q_o``). ``V_o >= 2w (1 - β^2 / (2 λ(Kpo^-1)))`` bounds ``w`` on
  ``{V_o <= V_0}``, and ``V_o <= ζ^T P_o ζ``,
  ``P_o = [[2/(2 - w_bar), β/2], [β/2, 1/(2 λ(Kpo))]]``.
* RAC position. (61) is linear, ``x' = A x``; a Lyapunov matrix of ``A + σ I`` gives
  ``V_dot <= -2σ V``.

The settle time is the time for ``V_0 e^{-γ t}`` to fall below the level that guarantees the
tolerance (``|p~| <= sqrt(2V/α)``, ``1 - cos(θ/2) <= w``). α (β, σ) is chosen to minimise it;
every certificate is re-checked by numpy eigenvalues (a strict inequality with a relative
margin), independently of how it was found. All of it assumes what the region of attraction
assumes: the ideal model, continuous time, no saturation, ``J`` full rank along the motion.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from qverify import lti
from qverify.gains import RacGains, RmrcGains, smallest_eigenvalue

__all__ = ["DecayCertificate", "rmrc_decay", "rac_decay", "rac_decay_parts", "settle_time"]

# The re-check asks λ_min(Q' - γ P) >= RECHECK λ_min(Q'): a strict, scale-free inequality.
RECHECK = 1e-9


@dataclass(frozen=True)
class DecayCertificate:
    """``V(t) <= V_0 e^{-rate t}`` from every state of the envelope, and what it proves."""

    rate: float  # γ (1/s)
    parameter: float  # α (RMRC), β (RAC orientation) or σ (RAC position)
    initial_level: float  # V_0: the largest V over the envelope
    target_level: float  # V below which the tolerance holds
    settle_time_s: float  # proved: the tolerance holds from then on
    loop: str  # "rmrc", "rac_position" or "rac_orientation"
    extra: dict = field(default_factory=dict)  # constants later bounds need (full_rank)

    def as_dict(self) -> dict:
        return {
            "rate": self.rate,
            "parameter": self.parameter,
            "initial_level": self.initial_level,
            "target_level": self.target_level,
            "settle_time_s": self.settle_time_s,
            "loop": self.loop,
        }


def settle_time(initial_level: float, target_level: float, rate: float) -> float:
    """Smallest ``t`` with ``initial_level e^{-rate t} <= target_level``."""
    if initial_level <= target_level:
        return 0.0
    if not (target_level > 0 and rate > 0):
        return math.inf
    return math.log(initial_level / target_level) / rate


def _generalised_rate(q: np.ndarray, p: np.ndarray) -> float:
    """Largest ``γ`` with ``q ⪰ γ p`` (``p ≻ 0``): ``λ_min(p^-1/2 q p^-1/2)``."""
    values, vectors = np.linalg.eigh(p)
    root_inverse = vectors @ np.diag(values**-0.5) @ vectors.T
    return float(np.linalg.eigvalsh(root_inverse @ q @ root_inverse)[0])


def _rechecked(q: np.ndarray, p: np.ndarray, rate: float) -> bool:
    """``q - rate p ≻ 0`` by numpy eigenvalues, with a margin relative to ``q``."""
    scale = max(abs(float(np.linalg.eigvalsh(q)[0])), 1e-300)
    return float(np.linalg.eigvalsh(q - rate * p)[0]) >= RECHECK * scale


def _settle_key(certificate: DecayCertificate) -> tuple[float, float]:
    """Smallest settle time first; among equal ones (an envelope already within tolerance),
    the fastest rate."""
    return (certificate.settle_time_s, -certificate.rate)


def _integral_key(certificate: DecayCertificate) -> tuple[float, float]:
    """Smallest ``∫ sqrt(V) dt`` bound, ``2 sqrt(V_0 / α) / γ`` (the full-rank tube's)."""
    return (2.0 * math.sqrt(certificate.initial_level / certificate.parameter) / certificate.rate,
            0.0)


def rmrc_rate_matrices(lm_kp, lm_ko, lm_kv, kjp, kjo, alpha, w_bar):
    """``(Q', P)`` of the RMRC on ``{w <= w_bar}`` (module docstring): ``Q' ⪰ γ P`` certifies
    ``V_dot <= -γ V``. Rows ``(|p~|, |eps~|, |v~|)``."""
    q = np.array(
        [
            [alpha * lm_kp, 0.0, -alpha * kjp / 2.0],
            [0.0, alpha * lm_ko, -alpha * kjo / 2.0],
            [-alpha * kjp / 2.0, -alpha * kjo / 2.0, lm_kv],
        ]
    )
    p = np.diag([alpha / 2.0, 2.0 * alpha / (2.0 - min(w_bar, 2.0 - 1e-12)), 0.5])
    return q, p


def rac_orientation_rate_matrices(lm, ell, kv, w_d_max, beta, w_bar):
    """``(1/2 Q'_o, P_o)`` of the RAC orientation loop on ``{w <= w_bar}`` (module
    docstring), with ``lm = λ(Kpo)`` and ``ell = λ(Kpo^-1)``. Rows ``(|eps~|, |w~|)``."""
    off = -beta * (kv + w_d_max)
    q = 0.5 * np.array([[2.0 * beta * lm, off], [off, 2.0 * kv * ell - beta]])
    p = np.array([[2.0 / (2.0 - w_bar), beta / 2.0], [beta / 2.0, 0.5 / lm]])
    return q, p


def _best(candidates, evaluate, key=_settle_key):
    """The candidate minimising ``key`` (``evaluate`` returns a certificate or None), refined
    by golden-section search around the best grid point."""
    results = [(c, evaluate(c)) for c in candidates]
    results = [(c, r) for c, r in results if r is not None]
    if not results:
        return None
    index = min(range(len(results)), key=lambda k: key(results[k][1]))
    low = results[max(index - 1, 0)][0]
    high = results[min(index + 1, len(results) - 1)][0]
    best = results[index][1]
    ratio = (math.sqrt(5) - 1) / 2
    for _ in range(40):
        if high - low <= 1e-9 * high:
            break
        a = high - ratio * (high - low)
        b = low + ratio * (high - low)
        ra, rb = evaluate(a), evaluate(b)
        ta = key(ra) if ra else (math.inf, 0.0)
        tb = key(rb) if rb else (math.inf, 0.0)
        for r in (ra, rb):
            if r is not None and key(r) < key(best):
                best = r
        if ta <= tb:
            high = b
        else:
            low = a
    return best


def rmrc_decay(
    gains: RmrcGains,
    kjp: float,
    kjo: float,
    alpha_max: float,
    position_m: float,
    orientation_rad: float,
    velocity: float,
    tolerance_position_m: float,
    tolerance_orientation_rad: float,
    task: str = "pose",
    objective: str = "settle",
) -> DecayCertificate | None:
    """The RMRC's certified rate and settle time, α chosen in ``(0, alpha_max)`` to minimise
    the settle time (``objective="settle"``) or the bound on ``∫ sqrt(V/α) dt`` that the
    full-rank tube needs (``"integral"``). None when no α certifies the envelope."""
    lm_kp, lm_ko, lm_kv = (smallest_eigenvalue(g) for g in (gains.Kp, gains.Ko, gains.Kv))
    rows = {"pose": [0, 1, 2], "position": [0, 2], "orientation": [1, 2]}[task]
    orientation = task != "position"
    position = task != "orientation"
    w_start = (1.0 - math.cos(min(orientation_rad, 2 * math.pi) / 2.0)) if orientation else 0.0
    p_start = position_m if position else 0.0

    def evaluate(alpha: float) -> DecayCertificate | None:
        v0 = alpha * (2.0 * w_start + 0.5 * p_start**2) + 0.5 * velocity**2
        w_bar = v0 / (2.0 * alpha)
        if orientation and not w_bar < 2.0:
            return None
        q, p = rmrc_rate_matrices(lm_kp, lm_ko, lm_kv, kjp, kjo, alpha, w_bar)
        q, p = q[np.ix_(rows, rows)], p[np.ix_(rows, rows)]
        rate = _generalised_rate(q, p) * (1.0 - 1e-9)
        if not rate > 0 or not _rechecked(q, p, rate):
            return None
        targets = []
        if position:
            targets.append(alpha * tolerance_position_m**2 / 2.0)
        if orientation:
            targets.append(2.0 * alpha * (1.0 - math.cos(tolerance_orientation_rad / 2.0)))
        target = min(targets)
        return DecayCertificate(rate, alpha, v0, target, settle_time(v0, target, rate), "rmrc")

    if not (math.isfinite(alpha_max) and alpha_max > 0):
        return None
    candidates = alpha_max * np.geomspace(1e-6, 1.0 - 1e-9, 200)
    return _best(candidates, evaluate, _settle_key if objective == "settle" else _integral_key)


def _rac_orientation(
    gains: RacGains, kjo, beta_max, w_d_max, orientation_rad, velocity, tolerance_rad
) -> DecayCertificate | None:
    lm = smallest_eigenvalue(gains.Kpo)
    ell = 1.0 / float(np.linalg.eigvalsh(gains.Kpo)[-1])  # λ(Kpo^-1)
    kv = gains.kv
    half = min(orientation_rad, 2 * math.pi) / 2.0
    w_err = kjo * velocity

    def evaluate(beta: float) -> DecayCertificate | None:
        lower = 1.0 - beta**2 / (2.0 * ell)  # V_o >= 2 w lower
        if not lower > 0:
            return None
        v0 = 2.0 - 2.0 * math.cos(half) + 0.5 * w_err**2 / lm + beta * abs(math.sin(half)) * w_err
        w_bar = v0 / (2.0 * lower)
        if not w_bar < 2.0:
            return None
        q, p = rac_orientation_rate_matrices(lm, ell, kv, w_d_max, beta, w_bar)
        rate = _generalised_rate(q, p) * (1.0 - 1e-9)
        if not rate > 0 or not _rechecked(q, p, rate):
            return None
        target = 2.0 * lower * (1.0 - math.cos(tolerance_rad / 2.0))
        mu = float(np.linalg.eigvalsh(np.array([[1.0, -beta / 2], [-beta / 2, ell / 2]]))[0])
        return DecayCertificate(
            rate, beta, v0, target, settle_time(v0, target, rate), "rac_orientation",
            {"mu": mu},  # V_o >= mu (2w + |w~|^2)
        )

    if not (math.isfinite(beta_max) and beta_max > 0):
        return None
    return _best(beta_max * np.geomspace(1e-6, 1.0 - 1e-9, 200), evaluate)


def _rac_position(gains: RacGains, kjp, position_m, velocity, tolerance_m) -> DecayCertificate:
    a = np.block([[np.zeros((3, 3)), np.eye(3)], [-gains.Kpp, -gains.Kvp]])
    abscissa = -float(np.max(np.linalg.eigvals(a).real))  # > 0: (61) is Hurwitz
    start = position_m**2 + (kjp * velocity) ** 2

    def evaluate(sigma: float) -> DecayCertificate | None:
        shifted = a + sigma * np.eye(6)
        # lti.lyap(A, Q) solves A X + X A^T + Q = 0 (python-control's convention); we need
        # shifted^T P + P shifted.
        p = lti.lyap(shifted.T, np.eye(6))
        p = 0.5 * (p + p.T)
        values = np.linalg.eigvalsh(p)
        residual = a.T @ p + p @ a + 2.0 * sigma * p  # = -I exactly in exact arithmetic
        if not values[0] > 0 or not float(np.linalg.eigvalsh(residual)[-1]) < 0:
            return None
        v0 = float(values[-1]) * start
        target = float(values[0]) * tolerance_m**2
        rate = 2.0 * sigma
        return DecayCertificate(
            rate, sigma, v0, target, settle_time(v0, target, rate), "rac_position",
            {"lambda_min_P": float(values[0])},
        )

    return _best(abscissa * np.linspace(0.02, 0.98, 60), evaluate)


def rac_decay(
    gains: RacGains,
    kjp: float,
    kjo: float,
    beta_max: float,
    w_d_max: float,
    position_m: float,
    orientation_rad: float,
    velocity: float,
    tolerance_position_m: float,
    tolerance_orientation_rad: float,
    task: str = "pose",
) -> DecayCertificate | None:
    """The RAC's certified settle time: the slower of its position and orientation loops."""
    parts = [
        part
        for part in rac_decay_parts(
            gains, kjp, kjo, beta_max, w_d_max, position_m, orientation_rad, velocity,
            tolerance_position_m, tolerance_orientation_rad, task,
        )
        if part is not False
    ]
    if any(part is None for part in parts):
        return None
    return max(parts, key=lambda part: part.settle_time_s)


def rac_decay_parts(
    gains, kjp, kjo, beta_max, w_d_max, position_m, orientation_rad, velocity,
    tolerance_position_m, tolerance_orientation_rad, task="pose",
):
    """``(position, orientation)`` certificates of the RAC; ``False`` for a loop the task does
    not have, None for one that could not be certified."""
    position = orientation = False
    if task != "orientation":
        position = _rac_position(gains, kjp, position_m, velocity, tolerance_position_m)
    if task != "position":
        orientation = _rac_orientation(
            gains, kjo, beta_max, w_d_max, orientation_rad, velocity, tolerance_orientation_rad
        )
    return position, orientation


def rmrc_rate_on_level(gains: RmrcGains, kjp: float, kjo: float, alpha: float, level: float):
    """Certified rate of ``V`` on ``{V <= level}`` (``level < 4α``) for a given α."""
    lm_kp, lm_ko, lm_kv = (smallest_eigenvalue(g) for g in (gains.Kp, gains.Ko, gains.Kv))
    w_bar = level / (2.0 * alpha)
    if not w_bar < 2.0:
        return 0.0
    q, p = rmrc_rate_matrices(lm_kp, lm_ko, lm_kv, kjp, kjo, alpha, w_bar)
    return max(_generalised_rate(q, p), 0.0)


def rac_orientation_rate_on_level(gains: RacGains, beta: float, w_d_max: float, level: float):
    """Certified rate of ``V_o`` on ``{V_o <= level}`` for a given β (``||w_d||_M`` included)."""
    lm = smallest_eigenvalue(gains.Kpo)
    ell = 1.0 / float(np.linalg.eigvalsh(gains.Kpo)[-1])
    lower = 1.0 - beta**2 / (2.0 * ell)
    if not lower > 0:
        return 0.0
    w_bar = level / (2.0 * lower)
    if not w_bar < 2.0:
        return 0.0
    q, p = rac_orientation_rate_matrices(lm, ell, gains.kv, w_d_max, beta, w_bar)
    return max(_generalised_rate(q, p), 0.0)


__all__ += ["rmrc_rate_on_level", "rac_orientation_rate_on_level"]
