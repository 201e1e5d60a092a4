"""Gain conditions of Campa & Camarillo (2008): (59) for the RMRC, (63) and (64) for the RAC.

Each condition is computed three ways: in closed form; in exact rational arithmetic
(:class:`fractions.Fraction` on the float inputs, which are exact rationals); and as an SDP
(cvxpy + Clarabel) that finds the largest α (or β) with ``Q ⪰ δ I`` for a stated margin ``δ``.

The exact test is the certificate when it decides. It brackets the closed form: ``Q ≻ 0`` at
``x (1 - r)`` and ``Q ⊁ 0`` at ``x (1 + r)`` (Sylvester's criterion, leading principal minors
by fraction-free Gaussian elimination), and it confirms ``Q ≻ 0`` at the chosen value. Where
``Q`` is built from smallest eigenvalues ``λ(K)``, which numpy only estimates, the exact test uses
rational bounds ``ℓ <= λ(K) <= u`` that it proves itself (``K - ℓ I ≻ 0`` and ``K - u I ⊁ 0``
exactly); ``Q`` grows with each ``λ``, so ``Q(ℓ) ≻ 0`` proves ``Q(λ) ≻ 0`` and ``Q(u) ⊁ 0``
proves ``Q(λ) ⊁ 0``. A ``fail`` needs an exact proof that no positive parameter exists. The SDP
stays as a cross-check: its answer is re-checked by numpy (eigenvalues of the returned
matrices) and compared with the closed form; a disagreement is reported, not a veto. Only
where no exact test decides does the verdict rest on the SDP (an ``optimal`` status that
re-checks and agrees with the closed form).

RMRC (Section 5.2), with ``λ(·)`` the smallest eigenvalue and ``kJp, kJo`` the proved
Jacobian bounds (51):

* ``Q(α) = [[α λ(Kp), 0, -α kJp/2], [0, α λ(Ko)/2, -α kJo/2], [-α kJp/2, -α kJo/2, λ(Kv)]]``
  and ``V_dot <= -z^T Q z - 1/2 α λ(Ko) (1 - eta~^2)``, ``z = (|p~|, |eps~|, |v~|)``.
  ``Q ≻ 0`` ⇔ (59): ``0 < α < 4 λ(Kp) λ(Ko) λ(Kv) / (2 λ(Kp) kJo^2 + λ(Ko) kJp^2)``.
* Full-matrix form: ``V_dot = -x^T N x`` with
  ``N = [[α Kp, 0, -α/2 J_p], [0, α Ko, -α/2 J_o], [-α/2 J_p^T, -α/2 J_o^T, Kv]]``.
  With ``J_p = kJp Δp``, ``J_o = kJo Δo``, ``||Δ|| <= 1``, the S-procedure gives the LMI below
  in ``(α, μp, μo)``; its largest α is ``4 λ(Kv) / (kJp^2/λ(Kp) + kJo^2/λ(Ko))``, about twice
  (59)'s when the ``kJo`` term dominates (it does not spend half of ``Ko`` on ``1 - eta~^2``).
  The exact certificate at ``α = ρ α_max(ℓ)`` takes ``μ = sqrt(ρ) 4 α ℓ(K)/kJ^2``: the Schur
  complement of the multiplier blocks is then ``Kv - sqrt(ρ) ℓ(Kv) I ≻ 0``.

RAC (Section 5.3): (63) ``0 < α < λ(Kvp)`` from ``blkdiag(α Kpp, Kvp - α I) ≻ 0``; (64)
``0 < β < min{sqrt(2 λ(Kpo^{-1})), 2 kv λ(Kpo) λ(Kpo^{-1}) / (λ(Kpo) + (kv + ||w_d||_M)^2)}``,
the first term from ``V_o > 0`` and the second exactly ``Q_o ≻ 0`` with
``Q_o = [[β λ(Kpo), -β (kv + ||w_d||_M)], [-β (kv + ||w_d||_M), 2 kv λ(Kpo^{-1}) - β]]``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any

import cvxpy as cp
import numpy as np
from qverify.proofs.sdp import SolveOutcome, largest_affine_lmi
from qverify.proofs.status import CheckResult, Status

from qverify.gains import RacGains, RmrcGains, smallest_eigenvalue

__all__ = [
    "DEFAULT_MARGIN",
    "ConditionResult",
    "exact_positive_definite",
    "smallest_eigenvalue_bounds",
    "condition_59_bound",
    "rmrc_q_matrix",
    "check_condition_59",
    "full_matrix_rmrc_bound",
    "check_full_matrix_rmrc",
    "condition_63_bound",
    "check_condition_63",
    "condition_64_bound",
    "rac_q_matrix",
    "check_condition_64",
]

DEFAULT_MARGIN = 1e-6
AGREEMENT = 1e-6  # relative agreement required between SDP and closed form
# Relative steps that move a value into the interior when it misses by round-off
# (``x (1 - s)``), and the half-widths ``r`` of the exact bracket ``[x (1 - r), x (1 + r)]``.
REPAIR_SHRINKS = (0.0, 1e-10, 1e-9, 1e-8, 1e-7)
BRACKET_STEPS = (1e-10, 1e-9, 1e-8, 1e-7, 1e-6, 1e-5)


@dataclass
class ConditionResult:
    """A gain condition's figures and verdict."""

    check: CheckResult
    closed_form_max: float
    sdp_max: float | None
    chosen: float | None  # the largest value with Q ⪰ δ I, re-checked
    lambda_min_q: float | None  # λ_min(Q) at ``chosen``
    extra: dict[str, Any] = field(default_factory=dict)


# ----------------------------------------------------------------------------- exact tests

Rational = Fraction | int | float


def exact_positive_definite(matrix: Sequence[Sequence[Rational]] | np.ndarray) -> bool:
    """Whether the symmetric part of ``matrix`` is positive definite, decided exactly.

    Entries are read as exact rationals (a float is the dyadic rational it stores). Sylvester's
    criterion: positive definite ⇔ every leading principal minor is ``> 0``. The minors come
    from Bareiss' fraction-free elimination on the integer matrix ``L M`` (``L`` the common
    denominator), whose ``k``-th pivot is the ``k``-th leading minor of ``L M``.
    """
    rows = [[Fraction(value) for value in row] for row in matrix]
    size = len(rows)
    if any(len(row) != size for row in rows):
        lengths = [len(row) for row in rows]
        raise ValueError(f"matrix: expected a square matrix, found rows of lengths {lengths}")
    if any(rows[i][j] != rows[j][i] for i in range(size) for j in range(i)):
        rows = [[(rows[i][j] + rows[j][i]) / 2 for j in range(size)] for i in range(size)]
    denominator = math.lcm(*(value.denominator for row in rows for value in row))
    a = [[value.numerator * (denominator // value.denominator) for value in row] for row in rows]
    previous = 1
    for k in range(size):
        pivot = a[k][k]
        if pivot <= 0:
            return False
        row_k = a[k]
        for i in range(k + 1, size):
            row_i = a[i]
            factor = row_i[k]
            for j in range(k + 1, size):
                row_i[j] = (row_i[j] * pivot - factor * row_k[j]) // previous
        previous = pivot
    return True


def _fraction_matrix(matrix: np.ndarray) -> list[list[Fraction]]:
    return [[Fraction(float(value)) for value in row] for row in np.asarray(matrix, dtype=float)]


def _shifted(matrix: list[list[Fraction]], shift: Fraction, sign: int = 1) -> list[list[Fraction]]:
    """``sign M - shift I`` in exact arithmetic."""
    return [
        [sign * value - (shift if i == j else 0) for j, value in enumerate(row)]
        for i, row in enumerate(matrix)
    ]


def smallest_eigenvalue_bounds(matrix: np.ndarray) -> tuple[Fraction | None, Fraction | None]:
    """Rational ``ℓ <= λ_min(matrix) <= u`` proved exactly: ``M - ℓ I ≻ 0`` and ``M - u I ⊁ 0``.

    ``ℓ`` and ``u`` are floats next to numpy's estimate, moved out by ``4^k · 10^-15 ||M||``
    until the exact test confirms them (``None`` if it never does in 12 steps).
    """
    return _eigenvalue_bounds(np.asarray(matrix, dtype=float), 1)


def _largest_eigenvalue_bounds(matrix: np.ndarray) -> tuple[Fraction | None, Fraction | None]:
    """Rational ``ℓ <= λ_max(matrix) <= u``, proved exactly (``λ_max(M) = -λ_min(-M)``)."""
    lower, upper = _eigenvalue_bounds(np.asarray(matrix, dtype=float), -1)
    return (None if upper is None else -upper), (None if lower is None else -lower)


def _eigenvalue_bounds(matrix: np.ndarray, sign: int) -> tuple[Fraction | None, Fraction | None]:
    if not np.all(np.isfinite(matrix)):
        return None, None
    values = np.linalg.eigvalsh(sign * 0.5 * (matrix + matrix.T))
    estimate = float(values[0])
    spread = max(float(np.max(np.abs(values))), np.finfo(float).tiny)
    exact = _fraction_matrix(matrix)
    lower = upper = None
    for step in range(12):
        tolerance = spread * 1e-15 * 4.0**step
        if lower is None:
            candidate = Fraction(estimate - tolerance)
            if exact_positive_definite(_shifted(exact, candidate, sign)):
                lower = candidate
        if upper is None:
            candidate = Fraction(estimate + tolerance)
            if not exact_positive_definite(_shifted(exact, candidate, sign)):
                upper = candidate
        if lower is not None and upper is not None:
            break
    return lower, upper


@dataclass
class _ExactProblem:
    """A condition in exact arithmetic.

    ``certify(x)`` returns a certificate (a tuple, possibly empty) when the condition's
    matrices are proved positive definite at ``x``, else ``None``; it is sound because it uses
    the proved lower eigenvalue bounds. ``refute(x)`` is ``True`` when they are proved not
    positive definite at ``x`` (proved upper bounds). ``disproof`` is the reason no parameter
    ``x > 0`` exists, when that is proved exactly. ``upper_bound`` (optional) is an exact
    upper bound on the largest parameter, used instead of ``refute`` to close the bracket.
    """

    certify: Callable[[Fraction], tuple | None]
    refute: Callable[[Fraction], bool]
    disproof: str | None = None
    upper_bound: Fraction | None = None
    bounds: dict[str, Any] = field(default_factory=dict)
    # A second, independent exact test of the final certificate (``None``: none needed).
    confirm: Callable[[tuple], bool] | None = None


@dataclass
class _ExactDecision:
    status: Status
    reason: str
    chosen: float | None = None
    certificate: tuple = ()
    bracket: tuple[float, float] | None = None
    details: dict[str, Any] = field(default_factory=dict)


def _not_positive_definite(matrices: dict[str, np.ndarray]) -> str | None:
    for name, matrix in matrices.items():
        if not np.all(np.isfinite(matrix)):
            return None
        if not exact_positive_definite(_fraction_matrix(matrix)):
            return name
    return None


def _repair(test: Callable[[float], Any], value: float | None) -> tuple[float, float, Any] | None:
    """``(x, s, certificate)`` for the first ``x = value (1 - s)``, ``s`` in
    :data:`REPAIR_SHRINKS`, that ``test`` certifies (``test`` returns ``None`` when not)."""
    if value is None or not math.isfinite(value) or value <= 0:
        return None
    for shrink in REPAIR_SHRINKS:
        x = float(value * (1.0 - shrink))
        certificate = test(x)
        if certificate is not None:
            return x, shrink, certificate
    return None


def _decide_exactly(
    problem: _ExactProblem | None, closed: float, candidate: float | None
) -> _ExactDecision | None:
    """The exact verdict, or ``None`` when the exact test does not decide.

    ``fail`` when no positive parameter exists (proved). ``pass`` when the closed form is
    bracketed exactly (``Q ≻ 0`` just below it, ``Q ⊁ 0`` just above it or an exact upper
    bound) and ``candidate`` (moved inward by :data:`REPAIR_SHRINKS` if it misses by
    round-off, else the bracket's inner end) is certified exactly.
    """
    if problem is None:
        return None
    if problem.disproof is not None:
        return _ExactDecision(Status.FAIL, problem.disproof, details=dict(problem.bounds))
    if not (math.isfinite(closed) and closed > 0):
        return None
    bracket = None
    for step in BRACKET_STEPS:
        inner = float(closed * (1.0 - step))
        certificate = problem.certify(Fraction(inner))
        if certificate is None:
            continue
        if problem.upper_bound is not None:
            outer = problem.upper_bound
            if outer > Fraction(closed) * (1 + Fraction(1, 10**5)):
                continue
        else:
            outer = Fraction(float(closed * (1.0 + step)))
            if not problem.refute(outer):
                continue
        bracket = (inner, float(outer), step, certificate)
        break
    if bracket is None:
        return None
    inner, outer, step, inner_certificate = bracket
    repaired = _repair(lambda x: problem.certify(Fraction(x)), candidate)
    details = dict(problem.bounds)
    details.update(exact_bracket=[inner, outer], exact_bracket_relative=step)
    if repaired is not None:
        chosen, shrink, certificate = repaired
        details["exact_shrink"] = shrink
    else:
        chosen, certificate = inner, inner_certificate
        details["exact_shrink"] = None
    if problem.confirm is not None and not problem.confirm(certificate):
        return None
    return _ExactDecision(
        Status.PASS, "", chosen, certificate, (inner, outer), details
    )


def _gap_message(label_a: str, a: float | None, label_b: str, b: float | None, scale: float,
                 tolerance: float) -> str | None:
    """``None`` when ``|a - b| <= tolerance · scale``; else a message with both numbers to 12
    significant digits and the relative gap."""
    if a is None or b is None:
        return f"{label_a} {a} cannot be compared with {label_b} {b}"
    gap = abs(a - b) / scale
    if gap <= tolerance:
        return None
    return (
        f"{label_a} {a:.12g} disagrees with {label_b} {b:.12g} (relative gap {gap:.2e} > "
        f"{tolerance:g})"
    )


def _cross_check_notes(sdp: _SdpAnswer) -> tuple[list[str], str]:
    """What the SDP cross-check says beside an exact verdict: notes and a one-word summary."""
    if sdp.outcome.status is not Status.PASS:
        return [f"SDP cross-check undecided ({sdp.outcome.message})"], "undecided"
    if not sdp.rechecks:
        return [
            f"the SDP answer {sdp.chosen} was rejected: it does not re-check "
            f"(λ_min = {_fmt(sdp.lambda_min)} < {sdp.threshold:.3g})"
        ], "rejected"
    notes = []
    summary = "agrees"
    exact = sdp.exact_repair() if sdp.exact_repair is not None else None
    if exact is None:
        notes.append(f"the SDP answer {sdp.chosen:.12g} re-checks in numpy but not exactly")
        summary = "not_exact"
    elif exact[1] > 0:
        notes.append(
            f"the SDP answer re-checks exactly after moving inward by a relative {exact[1]:g}"
        )
    if sdp.disagreement is not None:
        notes.append(f"SDP cross-check: {sdp.disagreement}")
        summary = "disagrees"
    return notes, summary


def _fmt(value: float | None, digits: int = 3) -> str:
    return "none" if value is None else f"{value:.{digits}g}"


@dataclass
class _SdpAnswer:
    """The SDP's answer and its numpy re-check."""

    outcome: SolveOutcome
    zero: float | None  # the SDP maximum at δ = 0
    chosen: float | None  # the SDP maximum at δ
    lambda_min: float | None
    rechecks: bool
    threshold: float
    disagreement: str | None
    exact_repair: Callable[[], tuple[float, float, Any] | None] | None = None
    numeric_repair: Callable[[], float | None] | None = None


def _compose(
    name: str, closed: float, sdp: _SdpAnswer, decision: _ExactDecision | None
) -> tuple[CheckResult, float | None, str | None, Any]:
    """The verdict from the exact decision, else from the SDP alone.

    Returns (check, chosen value, certificate kind, certificate). A pass's reason is left for
    the caller to write; notes from the cross-check go to ``details['notes']``.
    """
    details: dict[str, Any] = {"sdp_status": sdp.outcome.solver_status}
    if decision is not None:
        notes, summary = _cross_check_notes(sdp)
        details.update(decision.details)
        details.update(certificate_kind="exact_rational", sdp_cross_check=summary, notes=notes)
        check = CheckResult(name, decision.status, decision.reason, details)
        return check, decision.chosen, "exact_rational", decision.certificate
    details.update(certificate_kind=None, sdp_cross_check=None, notes=[])
    satisfiable = math.isfinite(closed) and closed > 0
    if sdp.outcome.status is not Status.PASS:
        reason = sdp.outcome.message
        if sdp.outcome.status is Status.FAIL:
            reason += "; no exact test proves that no positive parameter exists"
        return CheckResult(name, Status.INCONCLUSIVE, reason, details), None, None, None
    chosen = sdp.chosen
    if not sdp.rechecks:
        repaired = sdp.numeric_repair() if sdp.numeric_repair is not None else None
        if repaired is None:
            reason = (
                f"the solver's answer {sdp.chosen} does not re-check: λ_min = "
                f"{_fmt(sdp.lambda_min)} < {sdp.threshold:.3g}, and moving it inward by up to "
                f"a relative {REPAIR_SHRINKS[-1]:g} does not repair it"
            )
            return CheckResult(name, Status.INCONCLUSIVE, reason, details), None, None, None
        chosen = repaired
        details["notes"].append("the solver's answer re-checks after moving it inward")
    if not satisfiable:
        reason = "the closed form gives no bound"
        return CheckResult(name, Status.INCONCLUSIVE, reason, details), None, None, None
    if sdp.disagreement is not None:
        return CheckResult(name, Status.INCONCLUSIVE, sdp.disagreement, details), None, None, None
    details["certificate_kind"] = "sdp"
    return CheckResult(name, Status.PASS, "", details), chosen, "sdp", None


def _with_notes(reason: str, check: CheckResult) -> str:
    notes = check.details.get("notes") or []
    return "; ".join([reason, *notes]) if notes else reason


def _check_bound(value: float, name: str) -> float:
    value = float(value)
    if not (math.isfinite(value) and value >= 0):
        raise ValueError(f"{name}: expected a finite number >= 0, found {value!r}")
    return value


# ----------------------------------------------------------------------------- RMRC (59)


def condition_59_bound(lm_kp: float, lm_ko: float, lm_kv: float, kjp: float, kjo: float) -> float:
    """Right-hand side of (59): ``4 λKp λKo λKv / (2 λKp kJo^2 + λKo kJp^2)``.

    Eq. (59) of Campa & Camarillo (2008).
    """
    return 4.0 * lm_kp * lm_ko * lm_kv / (2.0 * lm_kp * kjo**2 + lm_ko * kjp**2)


def rmrc_q_matrix(alpha: float, lm_kp: float, lm_ko: float, lm_kv: float, kjp: float, kjo: float):
    """The paper's ``Q(α)`` (3×3) for the RMRC, Section 5.2."""
    return np.array(
        [
            [alpha * lm_kp, 0.0, -alpha * kjp / 2.0],
            [0.0, alpha * lm_ko / 2.0, -alpha * kjo / 2.0],
            [-alpha * kjp / 2.0, -alpha * kjo / 2.0, lm_kv],
        ]
    )


def _rmrc_q_exact(alpha: Fraction, lm: Sequence[Fraction], kjp: Fraction, kjo: Fraction):
    """``Q(α)`` of Section 5.2 in exact arithmetic, ``lm = (λKp, λKo, λKv)`` (or bounds)."""
    lm_kp, lm_ko, lm_kv = lm
    return [
        [alpha * lm_kp, 0, -alpha * kjp / 2],
        [0, alpha * lm_ko / 2, -alpha * kjo / 2],
        [-alpha * kjp / 2, -alpha * kjo / 2, lm_kv],
    ]


def _proved_bounds(named: dict[str, np.ndarray]):
    """Proved ``ℓ <= λ_min <= u`` for each matrix, and the details entry that lists them."""
    bounds = {name: smallest_eigenvalue_bounds(matrix) for name, matrix in named.items()}
    listed = {
        name: [None if b is None else float(b) for b in pair] for name, pair in bounds.items()
    }
    return bounds, {"lambda_min_bounds": listed}


def _exact_59(gains: RmrcGains, kjp: float, kjo: float) -> _ExactProblem | None:
    """(59) in exact arithmetic, with proved bounds on ``λ(Kp), λ(Ko), λ(Kv)``."""
    named = {"Kp": gains.Kp, "Ko": gains.Ko, "Kv": gains.Kv}
    failing = _not_positive_definite(named)
    if failing is not None:
        return _ExactProblem(
            lambda _: None,
            lambda _: True,
            f"{failing} is not positive definite (exact rational test), so Q(α) has a diagonal "
            f"entry α λm({failing}) <= 0 or λm({failing}) <= 0 for every α > 0: (59) has no "
            "solution",
        )
    bounds, listed = _proved_bounds(named)
    lowers = [bounds[name][0] for name in named]
    uppers = [bounds[name][1] for name in named]
    if any(value is None or value <= 0 for value in lowers):
        return None
    kjp_exact, kjo_exact = Fraction(kjp), Fraction(kjo)

    def certify(alpha):
        q = _rmrc_q_exact(alpha, lowers, kjp_exact, kjo_exact)
        return () if exact_positive_definite(q) else None

    def refute(alpha):
        if any(value is None for value in uppers):
            return False
        return not exact_positive_definite(_rmrc_q_exact(alpha, uppers, kjp_exact, kjo_exact))

    return _ExactProblem(certify, refute, bounds=listed)


def _normaliser(matrices, reference: float) -> list[np.ndarray]:
    """Diagonal congruences ``D_k = diag(1/sqrt(M_k(reference)_ii))`` that bring each LMI's
    diagonal to 1 at ``reference``: ``D M D ⪰ 0 ⇔ M ⪰ 0``, and the numbers the solver sees
    no longer carry the gains' scale."""
    scalings = []
    for matrix in matrices(reference):
        diagonal = np.diag(np.asarray(matrix, dtype=float)).copy()
        diagonal[~(diagonal > 0)] = 1.0
        scalings.append(np.diag(1.0 / np.sqrt(diagonal)))
    return scalings


def _scaled_lambda_min(matrices, scalings, x: float) -> float:
    """``min_k λ_min(D_k M_k(x) D_k)``: the numpy re-check, independent of any solver."""
    return min(
        float(np.linalg.eigvalsh(d @ (0.5 * (m + m.T)) @ d)[0])
        for m, d in zip(matrices(x), scalings, strict=True)
    )


def _largest_parameter(matrices, scalings, unit: float, margin: float, solver: str):
    """Maximise ``a`` subject to ``D_k M_k(unit a) D_k ⪰ margin I`` (an SDP; ``M_k`` affine).

    Returns the solve outcome and the value ``x = unit a``.
    """
    at_zero = [np.asarray(m, dtype=float) for m in matrices(0.0)]
    at_unit = [np.asarray(m, dtype=float) for m in matrices(unit)]
    blocks = [
        (d @ (0.5 * (m0 + m0.T)) @ d, [d @ (0.5 * ((m1 - m0) + (m1 - m0).T)) @ d])
        for m0, m1, d in zip(at_zero, at_unit, scalings, strict=True)
    ]
    outcome, y = largest_affine_lmi(blocks, margin, solver)
    value = None if y is None else unit * float(y[0])
    return outcome, value


def _bisect_margin(lambda_min_of, upper: float, margin: float) -> float:
    """Largest ``x`` in ``(0, upper]`` with ``lambda_min_of(x) >= margin``, by bisection.

    An independent numpy computation used to re-check the SDP's answer for ``δ > 0``.
    """
    low, high = 0.0, upper
    if lambda_min_of(high) >= margin:
        return high
    for _ in range(200):
        middle = 0.5 * (low + high)
        if lambda_min_of(middle) >= margin:
            low = middle
        else:
            high = middle
        if high - low <= 1e-15 * max(1.0, high):
            break
    return low


def _rechecks(lambda_min: float | None, margin: float, scale: float) -> bool:
    """The numpy re-check of a solver's answer: ``λ_min > 0`` strictly (what the proof needs)
    and ``λ_min >= δ`` up to the solver's tolerance relative to the matrix scale."""
    return lambda_min is not None and lambda_min > 0.0 and lambda_min >= margin - 1e-9 * scale


SOLVERS = ("CLARABEL", "SCS")  # tried in order; a later one only if the first is not optimal


@dataclass
class _ScalarEvidence:
    check: CheckResult
    sdp_zero: float | None
    chosen: float | None
    lambda_min: float | None
    solver_status: str


def _scalar_condition(
    name: str, matrices, closed: float, margin: float, exact: _ExactProblem | None
) -> _ScalarEvidence:
    """Largest scalar ``x`` with every ``M_k(x) ⪰ 0`` (affine ``matrices(x)``).

    The exact test (``exact``, see :func:`_decide_exactly`) decides when it can: the closed
    form bracketed exactly and the chosen value ``x`` (the largest with ``λ_min(D M D) >= δ``,
    by numpy bisection) certified exactly. The SDP at margin 0 and at the relative margin
    ``δ`` is the cross-check. Scale-free: ``x = x_closed a`` and each LMI is normalised by a
    diagonal congruence (:func:`_normaliser`), so that ``δ`` is relative to the problem's own
    scale. Where the exact test does not decide, ``pass`` needs an optimal solve that
    re-checks and agrees with the closed form (δ = 0) and with the bisection (δ > 0), and the
    verdict is never ``fail``.
    """
    satisfiable = math.isfinite(closed) and closed > 0
    unit = closed if satisfiable else 1.0
    scalings = _normaliser(matrices, 0.5 * unit)

    def lambda_min_of(x):
        return _scaled_lambda_min(matrices, scalings, x)

    attempts = []
    for solver in SOLVERS:
        outcome_zero, sdp_zero = _largest_parameter(matrices, scalings, unit, 0.0, solver)
        outcome, sdp_chosen = _largest_parameter(matrices, scalings, unit, margin, solver)
        if outcome_zero.status is not Status.PASS or sdp_zero is None:
            outcome = outcome_zero
        attempts.append(outcome.solver_status)
        if outcome.status is Status.PASS:
            break
    if outcome.status is Status.FAIL and satisfiable:
        # The closed form proves some x > 0 exists: a solver's "infeasible" is its trouble.
        outcome = SolveOutcome(
            Status.INCONCLUSIVE,
            outcome.solver_status,
            f"solvers {list(SOLVERS)} report {attempts} although the closed form gives "
            f"{closed:.12g} > 0: solver trouble, not a disproof",
        )
    sdp_lambda = None if sdp_chosen is None else lambda_min_of(sdp_chosen)
    # The proof needs λ_min > 0; half the requested margin absorbs the solver's tolerance.
    threshold = 0.5 * margin
    rechecks = _rechecks(sdp_lambda, threshold, 0.0)
    independent = _bisect_margin(lambda_min_of, closed, margin) if satisfiable else None
    disagreement = None
    if satisfiable:
        disagreement = _gap_message(
            "SDP maximum", sdp_zero, "the closed form", closed, closed, AGREEMENT
        ) or _gap_message(
            f"SDP value at δ = {margin:g}", sdp_chosen, "the numpy bisection", independent,
            closed, AGREEMENT,
        )

    def exact_repair():
        if exact is None or exact.disproof is not None:
            return None
        return _repair(lambda x: exact.certify(Fraction(x)), sdp_chosen)

    def numeric_repair():
        repaired = _repair(
            lambda x: () if _rechecks(lambda_min_of(x), threshold, 0.0) else None, sdp_chosen
        )
        return None if repaired is None else repaired[0]

    sdp = _SdpAnswer(
        outcome, sdp_zero, sdp_chosen, sdp_lambda, rechecks, threshold, disagreement,
        exact_repair, numeric_repair,
    )
    decision = _decide_exactly(exact, closed, independent)
    check, chosen, _, _ = _compose(name, closed, sdp, decision)
    lambda_min = None if chosen is None else lambda_min_of(chosen)
    return _ScalarEvidence(check, sdp_zero, chosen, lambda_min, outcome.solver_status)


def _exact_phrase(check: CheckResult) -> str:
    """How the verdict was reached, for a pass's reason."""
    if check.details.get("certificate_kind") == "exact_rational":
        width = check.details.get("exact_bracket_relative")
        bounds = ", proved λm bounds" if "lambda_min_bounds" in check.details else ""
        return (
            f"closed form bracketed exactly (Q ≻ 0 at x (1 - {width:g}), Q ⊁ 0 beyond x "
            f"(1 + {width:g}), rational arithmetic{bounds}) and Q ≻ 0 exactly at the chosen "
            "value"
        )
    return "SDP certificate re-checked by numpy (no exact test decided)"


def check_condition_59(
    gains: RmrcGains, kjp: float, kjo: float, margin: float = DEFAULT_MARGIN
) -> ConditionResult:
    """Condition (59) (Eq. (59) of Campa & Camarillo (2008)): closed form, exact rational
    test, SDP cross-check, verdict."""
    kjp, kjo = _check_bound(kjp, "kjp"), _check_bound(kjo, "kjo")
    lm_kp, lm_ko, lm_kv = (smallest_eigenvalue(g) for g in (gains.Kp, gains.Ko, gains.Kv))
    with np.errstate(divide="ignore", invalid="ignore"):
        closed = condition_59_bound(lm_kp, lm_ko, lm_kv, kjp, kjo)

    def matrices(alpha):
        return [rmrc_q_matrix(alpha, lm_kp, lm_ko, lm_kv, kjp, kjo)]

    evidence = _scalar_condition(
        "condition_59", matrices, closed, margin, _exact_59(gains, kjp, kjo)
    )
    check, sdp_zero, chosen, lambda_min = (
        evidence.check, evidence.sdp_zero, evidence.chosen, evidence.lambda_min
    )
    if check.status is Status.PASS:
        check.reason = _with_notes(
            f"Q ≻ 0 for 0 < α < {closed:.6g} (59); {_exact_phrase(check)}; SDP max "
            f"{_fmt(sdp_zero, 6)}, chosen α = {chosen:.6g} with λ_min(D Q D) = {lambda_min:.3g} "
            f"> 0 (D normalises Q's diagonal; relative margin δ = {margin:g})",
            check,
        )
    check.details.update(
        alpha_max=closed,
        alpha_max_sdp=sdp_zero,
        alpha=chosen,
        lambda_min_Q=lambda_min,
        margin=margin,
        solver_status=evidence.solver_status,
    )
    return ConditionResult(check, closed, sdp_zero, chosen, lambda_min)


def full_matrix_rmrc_bound(gains: RmrcGains, kjp: float, kjo: float) -> float:
    """Largest α with ``N ≻ 0`` for all ``||J_p|| <= kJp``, ``||J_o|| <= kJo`` (closed form)."""
    lm_kp, lm_ko, lm_kv = (smallest_eigenvalue(g) for g in (gains.Kp, gains.Ko, gains.Kv))
    return 4.0 * lm_kv / (kjp**2 / lm_kp + kjo**2 / lm_ko)


def _robust_n_lmi(gains: RmrcGains, kjp: float, kjo: float, alpha, mu_p, mu_o, numeric=False):
    """S-procedure LMI certifying ``N ≻ 0`` for all norm-bounded ``J_p``, ``J_o``.

    ``N = F0 + sym(L_p Δp R) + sym(L_o Δo R)`` with ``F0 = blkdiag(α Kp, α Ko, Kv)``,
    ``L_p = -kJp/2 E_p``, ``L_o = -kJo/2 E_o``, ``R = α E_v^T``; robust ⪰ 0 iff (Petersen)
    ``[[F0 - μp L_p L_p^T - μo L_o L_o^T, R^T, R^T], [R, μp I, 0], [R, 0, μo I]] ⪰ 0``.
    """
    n = gains.dof
    lib = np if numeric else cp
    z33, z3n, zn3 = np.zeros((3, 3)), np.zeros((3, n)), np.zeros((n, 3))
    zn = np.zeros((n, n))
    eye3, eyen = np.eye(3), np.eye(n)
    blocks = [
        [alpha * gains.Kp - mu_p * (kjp**2 / 4) * eye3, z33, z3n, z3n, z3n],
        [z33, alpha * gains.Ko - mu_o * (kjo**2 / 4) * eye3, z3n, z3n, z3n],
        [zn3, zn3, gains.Kv, alpha * eyen, alpha * eyen],
        [zn3, zn3, alpha * eyen, mu_p * eyen, zn],
        [zn3, zn3, alpha * eyen, zn, mu_o * eyen],
    ]
    if numeric:
        return np.block(blocks)
    return lib.bmat(blocks)


def _robust_n_lmi_exact(exact_gains, kjp: Fraction, kjo: Fraction, alpha, mu_p, mu_o):
    """:func:`_robust_n_lmi` in exact rational arithmetic (``exact_gains = (Kp, Ko, Kv)`` as
    :class:`~fractions.Fraction` matrices)."""
    kp, ko, kv = exact_gains
    n = len(kv)
    size = 6 + 3 * n
    m = [[Fraction(0)] * size for _ in range(size)]
    for i in range(3):
        for j in range(3):
            m[i][j] = alpha * kp[i][j]
            m[3 + i][3 + j] = alpha * ko[i][j]
        m[i][i] -= mu_p * kjp**2 / 4
        m[3 + i][3 + i] -= mu_o * kjo**2 / 4
    v, p, o = 6, 6 + n, 6 + 2 * n
    for i in range(n):
        for j in range(n):
            m[v + i][v + j] = kv[i][j]
        m[v + i][p + i] = m[p + i][v + i] = alpha
        m[v + i][o + i] = m[o + i][v + i] = alpha
        m[p + i][p + i] = mu_p
        m[o + i][o + i] = mu_o
    return m


def _exact_full(gains: RmrcGains, kjp: float, kjo: float) -> _ExactProblem | None:
    """The S-procedure LMI in exact arithmetic, with the multipliers of the module docstring.

    Its upper bound is the closed form at the proved upper eigenvalue bounds: any feasible
    ``(α, μp, μo)`` has ``μp <= 4 α λ(Kp)/kJp^2``, ``μo <= 4 α λ(Ko)/kJo^2`` (the first two
    diagonal blocks at the eigenvectors) and ``α^2 (1/μp + 1/μo) <= λ(Kv)`` (the Schur
    complement of the multiplier blocks at an eigenvector of ``Kv``).
    """
    named = {"Kp": gains.Kp, "Ko": gains.Ko, "Kv": gains.Kv}
    failing = _not_positive_definite(named)
    if failing is not None:
        return _ExactProblem(
            lambda _: None,
            lambda _: True,
            f"{failing} is not positive definite (exact rational test), so N has the block "
            f"{'α ' if failing != 'Kv' else ''}{failing} ⊁ 0 for every α > 0",
        )
    bounds, listed = _proved_bounds(named)
    lowers = [bounds[name][0] for name in named]
    uppers = [bounds[name][1] for name in named]
    if any(value is None or value <= 0 for value in lowers) or (kjp == 0 and kjo == 0):
        return None
    kjp_exact, kjo_exact = Fraction(kjp), Fraction(kjo)

    def closed_at(lm):
        lm_kp, lm_ko, lm_kv = lm
        return 4 * lm_kv / (kjp_exact**2 / lm_kp + kjo_exact**2 / lm_ko)

    closed_lower = closed_at(lowers)
    upper_bound = None if any(u is None for u in uppers) else closed_at(uppers)
    exact_gains = tuple(_fraction_matrix(g) for g in (gains.Kp, gains.Ko, gains.Kv))
    lm_kp, lm_ko, lm_kv = (float(v) for v in lowers)

    def multipliers(alpha: float):
        rho = alpha / float(closed_lower)
        if not 0 < rho < 1:
            return None
        t = math.sqrt(rho)
        slack = 0.5 * (1 - t) * lm_kv  # the share of λ(Kv) left for a multiplier with kJ = 0
        mu_p = t * 4 * alpha * lm_kp / kjp**2 if kjp > 0 else alpha**2 / slack
        mu_o = t * 4 * alpha * lm_ko / kjo**2 if kjo > 0 else alpha**2 / slack
        return mu_p, mu_o

    def schur_values(alpha: float, mu_p: float, mu_o: float):
        """The LMI ≻ 0 ⇔ ``μp, μo > 0`` and the Schur complement of the multiplier blocks,
        ``blkdiag(α Kp - μp kJp^2/4 I, α Ko - μo kJo^2/4 I, Kv - α^2 (1/μp + 1/μo) I) ≻ 0``."""
        a, m_p, m_o = Fraction(alpha), Fraction(mu_p), Fraction(mu_o)
        if a <= 0 or m_p <= 0 or m_o <= 0:
            return None
        kp, ko, kv = exact_gains
        blocks = (
            _shifted([[a * x for x in row] for row in kp], m_p * kjp_exact**2 / 4),
            _shifted([[a * x for x in row] for row in ko], m_o * kjo_exact**2 / 4),
            _shifted(kv, a * a * (1 / m_p + 1 / m_o)),
        )
        return (alpha, mu_p, mu_o) if all(map(exact_positive_definite, blocks)) else None

    def certify(alpha: Fraction):
        values = multipliers(float(alpha))
        return None if values is None else schur_values(float(alpha), *values)

    def confirm(certificate) -> bool:
        """The whole ``(6 + 3n)``-square LMI at the final certificate, exactly."""
        alpha, mu_p, mu_o = (Fraction(v) for v in certificate)
        lmi = _robust_n_lmi_exact(exact_gains, kjp_exact, kjo_exact, alpha, mu_p, mu_o)
        return exact_positive_definite(lmi)

    problem = _ExactProblem(
        certify, lambda _: False, upper_bound=upper_bound, bounds=listed, confirm=confirm
    )
    problem.certify_values = schur_values  # the SDP's own multipliers, checked exactly
    return problem


def check_full_matrix_rmrc(
    gains: RmrcGains, kjp: float, kjo: float, margin: float = DEFAULT_MARGIN
) -> ConditionResult:
    """The full-matrix form ``N ≻ 0`` (norm-bounded J): exact S-procedure certificate at
    ``α = α_max (1 - δ)`` (moved inward if it misses by round-off), SDP in ``(α, μp, μo)`` as
    the cross-check."""
    kjp, kjo = _check_bound(kjp, "kjp"), _check_bound(kjo, "kjo")
    with np.errstate(divide="ignore", invalid="ignore"):
        closed = full_matrix_rmrc_bound(gains, kjp, kjo)
    n = gains.dof
    satisfiable = math.isfinite(closed) and closed > 0 and kjp > 0 and kjo > 0
    values_zero = values = None
    outcome_zero = outcome = SolveOutcome(
        Status.INCONCLUSIVE, "not_run", "SDP not run: it needs kJp > 0, kJo > 0 and a finite "
        "positive closed form"
    )
    d = np.ones(6 + 3 * n)
    if satisfiable:
        # Scale the variables and the LMI (a congruence) so that Clarabel sees O(1) numbers:
        # α = α_N a, μ = s μ~ with s the multiplier's natural size, D M D, D ~ 1/sqrt(scale).
        lm_kp, lm_ko = smallest_eigenvalue(gains.Kp), smallest_eigenvalue(gains.Ko)
        s_p = 4.0 * closed * lm_kp / kjp**2
        s_o = 4.0 * closed * lm_ko / kjo**2
        d = np.concatenate(
            [
                np.full(3, 1 / np.sqrt(closed * float(np.linalg.eigvalsh(gains.Kp)[-1]))),
                np.full(3, 1 / np.sqrt(closed * float(np.linalg.eigvalsh(gains.Ko)[-1]))),
                np.full(n, 1 / np.sqrt(float(np.linalg.eigvalsh(gains.Kv)[-1]))),
                np.full(n, 1 / np.sqrt(s_p)),
                np.full(n, 1 / np.sqrt(s_o)),
            ]
        )
        # The LMI is affine in (a, μ~p, μ~o): D M(a, μ~) D = C + a A + μ~p P + μ~o O.
        def scaled(a, mu_p, mu_o):
            lmi = _robust_n_lmi(gains, kjp, kjo, closed * a, s_p * mu_p, s_o * mu_o, True)
            return (d[:, None] * lmi) * d[None, :]

        constant = scaled(0.0, 0.0, 0.0)
        slopes = [scaled(*unit) - constant for unit in np.eye(3)]
        results = {}
        for delta in (0.0, margin):
            # δ in scaled coordinates: M ⪰ δ D^-2, a margin relative to each block's size.
            solved, y = largest_affine_lmi([(constant, slopes)], delta)
            found = None if y is None else (closed * y[0], s_p * y[1], s_o * y[2])
            results[delta] = (solved, found)
        (outcome_zero, values_zero), (outcome, values) = results[0.0], results[margin]
    sdp_zero = None if values_zero is None else values_zero[0]
    sdp_alpha = None if values is None else values[0]

    def lmi_lambda_min(triple):
        return float(np.linalg.eigvalsh(_robust_n_lmi(gains, kjp, kjo, *triple, numeric=True))[0])

    sdp_lambda = None if values is None else lmi_lambda_min(values)
    effective_margin = margin * float(np.min(1.0 / d**2))
    scale = float(np.max(np.abs(gains.Kv)))
    threshold = effective_margin - 1e-9 * scale
    rechecks = _rechecks(sdp_lambda, effective_margin, scale)
    if outcome_zero.status is not Status.PASS:
        outcome = outcome_zero
    disagreement = (
        _gap_message("SDP maximum", sdp_zero, "the closed form", closed, closed, 10 * AGREEMENT)
        if satisfiable
        else None
    )
    exact = _exact_full(gains, kjp, kjo)

    def exact_repair():
        if exact is None or exact.disproof is not None or values is None:
            return None
        return _repair(
            lambda s: exact.certify_values(*(s / values[0] * v for v in values)), values[0]
        )

    def numeric_repair():
        repaired = _repair(
            lambda s: ()
            if _rechecks(lmi_lambda_min([s / values[0] * v for v in values]), effective_margin,
                         scale)
            else None,
            None if values is None else values[0],
        )
        return None if repaired is None else repaired[0]

    sdp = _SdpAnswer(
        outcome, sdp_zero, sdp_alpha, sdp_lambda, rechecks, threshold, disagreement,
        exact_repair, numeric_repair,
    )
    decision = _decide_exactly(exact, closed, closed * (1.0 - margin))
    check, chosen, kind, certificate = _compose("full_matrix_N", closed, sdp, decision)
    if kind == "exact_rational":
        multipliers = tuple(certificate[1:])
    elif kind == "sdp" and values is not None:
        multipliers = tuple(chosen / values[0] * v for v in values[1:])
    else:
        multipliers = None if values is None else tuple(values[1:])
    lambda_min = (
        None if chosen is None or multipliers is None else lmi_lambda_min([chosen, *multipliers])
    )
    if check.status is Status.PASS:
        low, high = check.details.get("exact_bracket") or (closed, closed)
        how = (
            "S-procedure certificate verified in exact rational arithmetic (the closed form "
            f"bracketed exactly to a relative {(high - low) / closed:.1e})"
            if kind == "exact_rational"
            else "S-procedure certificate from the SDP, re-checked by numpy"
        )
        check.reason = _with_notes(
            f"N ≻ 0 for all ||J_p|| ≤ kJp, ||J_o|| ≤ kJo when 0 < α < {closed:.6g}; {how} at "
            f"α = {chosen:.6g} (λ_min = {lambda_min:.3g})",
            check,
        )
    check.details.update(
        alpha_max_full=closed,
        alpha_max_full_sdp=sdp_zero,
        alpha_full=chosen,
        multipliers=None if multipliers is None else list(multipliers),
    )
    return ConditionResult(check, closed, sdp_zero, chosen, lambda_min)


def sampled_workspace_alpha(gains: RmrcGains, jacobians: np.ndarray) -> float:
    """Largest α with ``N(q) ≻ 0`` at the sampled Jacobians (an *estimate*, not a proof).

    By the Schur complement, ``N(q) ≻ 0`` ⇔ ``α < 4 / λ_max(Kv^{-1/2} (J_p^T Kp^{-1} J_p +
    J_o^T Ko^{-1} J_o) Kv^{-1/2})``; this uses the full gain matrices and the actual J(q).
    """
    kv_values, kv_vectors = np.linalg.eigh(gains.Kv)
    kv_inv_sqrt = kv_vectors @ np.diag(kv_values**-0.5) @ kv_vectors.T
    j_p, j_o = jacobians[:, :3], jacobians[:, 3:]
    inner = np.swapaxes(j_p, 1, 2) @ np.linalg.solve(gains.Kp, j_p) + np.swapaxes(
        j_o, 1, 2
    ) @ np.linalg.solve(gains.Ko, j_o)
    scaled = kv_inv_sqrt @ inner @ kv_inv_sqrt
    return float(4.0 / np.max(np.linalg.eigvalsh(scaled)[:, -1]))


# ----------------------------------------------------------------------------- RAC (63), (64)


def condition_63_bound(gains: RacGains) -> float:
    """(63): ``α < λm(Kvp)`` (Eq. (63) of Campa & Camarillo (2008))."""
    return smallest_eigenvalue(gains.Kvp)


def _exact_63(gains: RacGains) -> _ExactProblem | None:
    """``blkdiag(α Kpp, Kvp - α I) ≻ 0`` in exact arithmetic, on the full gain matrices."""
    failing = _not_positive_definite({"Kpp": gains.Kpp, "Kvp": gains.Kvp})
    if failing is not None:
        block = "α Kpp" if failing == "Kpp" else "Kvp - α I"
        return _ExactProblem(
            lambda _: None,
            lambda _: True,
            f"{failing} is not positive definite (exact rational test), so {block} ⊁ 0 for every "
            "α > 0: (63) has no solution",
        )
    kvp = _fraction_matrix(gains.Kvp)

    def certify(alpha):
        return () if exact_positive_definite(_shifted(kvp, alpha)) else None

    def refute(alpha):
        return not exact_positive_definite(_shifted(kvp, alpha))

    return _ExactProblem(certify, refute)


def check_condition_63(gains: RacGains, margin: float = DEFAULT_MARGIN) -> ConditionResult:
    """(63) as the largest α with ``blkdiag(α Kpp, Kvp - α I) ⪰ δ I`` (full gain matrices)."""
    closed = condition_63_bound(gains)

    def matrices(alpha):
        return [alpha * gains.Kpp, gains.Kvp - alpha * np.eye(3)]

    evidence = _scalar_condition("condition_63", matrices, closed, margin, _exact_63(gains))
    check, sdp_zero, chosen, lambda_min = (
        evidence.check, evidence.sdp_zero, evidence.chosen, evidence.lambda_min
    )
    if check.status is Status.PASS:
        check.reason = _with_notes(
            f"0 < α < λm(Kvp) = {closed:.6g} (63); {_exact_phrase(check)}; SDP max "
            f"{_fmt(sdp_zero, 6)}, chosen α = {chosen:.6g}",
            check,
        )
    check.details.update(
        alpha_max=closed,
        alpha_max_sdp=sdp_zero,
        alpha=chosen,
        lambda_min_Q=lambda_min,
        margin=margin,
    )
    return ConditionResult(check, closed, sdp_zero, chosen, lambda_min)


def condition_64_bound(gains: RacGains, w_d_max: float) -> float:
    """(64): ``min{sqrt(2 λ(Kpo^-1)), 2 kv λ(Kpo) λ(Kpo^-1) / (λ(Kpo) + (kv + ||w_d||_M)^2)}``.

    Eq. (64) of Campa & Camarillo (2008).
    """
    lm = smallest_eigenvalue(gains.Kpo)
    lm_inverse = 1.0 / float(np.linalg.eigvalsh(gains.Kpo)[-1])  # λm(Kpo^-1) = 1/λM(Kpo)
    kv = gains.kv
    return min(np.sqrt(2.0 * lm_inverse), 2.0 * kv * lm * lm_inverse / (lm + (kv + w_d_max) ** 2))


def rac_q_matrix(beta: float, gains: RacGains, w_d_max: float) -> np.ndarray:
    """The paper's ``Q_o(β)`` (2×2) of Section 5.3."""
    lm = smallest_eigenvalue(gains.Kpo)
    lm_inverse = 1.0 / float(np.linalg.eigvalsh(gains.Kpo)[-1])
    off = -beta * (gains.kv + w_d_max)
    return np.array([[beta * lm, off], [off, 2.0 * gains.kv * lm_inverse - beta]])


def _rac_positivity_matrix(beta, lm_inverse):
    """``[[1, -β/2], [-β/2, λ(Kpo^-1)/2]] ≻ 0`` ⇔ ``β^2 < 2 λ(Kpo^-1)``: ``V_o > 0``."""
    return [[1.0, -beta / 2.0], [-beta / 2.0, lm_inverse / 2.0]]


def _exact_64(gains: RacGains, w_d_max: float) -> _ExactProblem | None:
    """(64) in exact arithmetic: ``Q_o(β) ≻ 0`` and ``V_o ≻ 0``, with proved bounds on
    ``λ(Kpo)`` and ``λ(Kpo^-1) = 1/λ_max(Kpo)``."""
    kv = Fraction(float(gains.kv))
    if kv <= 0:
        return _ExactProblem(
            lambda _: None,
            lambda _: True,
            f"kv = {gains.kv:g} <= 0, so Q_o's entry 2 kv λm(Kpo^-1) - β < 0 for every β > 0: "
            "(64) has no solution",
        )
    if _not_positive_definite({"Kpo": gains.Kpo}) is not None:
        return _ExactProblem(
            lambda _: None,
            lambda _: True,
            "Kpo is not positive definite (exact rational test), so Q_o's entry β λm(Kpo) <= 0 "
            "for every β > 0: (64) has no solution",
        )
    low, high = smallest_eigenvalue_bounds(gains.Kpo)
    top_low, top_high = _largest_eigenvalue_bounds(gains.Kpo)
    if low is None or top_high is None or low <= 0:
        return None
    inverse_low = 1 / top_high
    inverse_high = None if top_low is None else 1 / top_low
    c = kv + Fraction(float(w_d_max))

    def matrices(beta, lm, lm_inverse):
        q_o = [[beta * lm, -beta * c], [-beta * c, 2 * kv * lm_inverse - beta]]
        return q_o, [[Fraction(1), -beta / 2], [-beta / 2, lm_inverse / 2]]

    def certify(beta):
        return () if all(map(exact_positive_definite, matrices(beta, low, inverse_low))) else None

    def refute(beta):
        if high is None or inverse_high is None:
            return False
        return not all(map(exact_positive_definite, matrices(beta, high, inverse_high)))

    listed = {
        "lambda_min_bounds": {"Kpo": [float(low), None if high is None else float(high)]},
        "lambda_max_bounds": {
            "Kpo": [None if top_low is None else float(top_low), float(top_high)]
        },
    }
    return _ExactProblem(certify, refute, bounds=listed)


def check_condition_64(
    gains: RacGains, w_d_max: float, margin: float = DEFAULT_MARGIN
) -> ConditionResult:
    """(64) as the largest β with ``Q_o(β) ⪰ δ I`` and ``V_o`` positive definite."""
    w_d_max = _check_bound(w_d_max, "w_d_max")
    with np.errstate(divide="ignore", invalid="ignore"):
        closed = condition_64_bound(gains, w_d_max)
        lm_inverse = 1.0 / float(np.linalg.eigvalsh(gains.Kpo)[-1])

    def matrices(beta):
        return [
            rac_q_matrix(beta, gains, w_d_max),
            np.array(_rac_positivity_matrix(beta, lm_inverse)),
        ]

    evidence = _scalar_condition(
        "condition_64", matrices, closed, margin, _exact_64(gains, w_d_max)
    )
    check, sdp_zero, chosen, lambda_min = (
        evidence.check, evidence.sdp_zero, evidence.chosen, evidence.lambda_min
    )
    if check.status is Status.PASS:
        check.reason = _with_notes(
            f"0 < β < {closed:.6g} (64) with ||w_d||_M = {w_d_max:.4g} rad/s; "
            f"{_exact_phrase(check)}; chosen β = {chosen:.6g}, λ_min(Q_o) = {lambda_min:.3g}",
            check,
        )
    check.details.update(
        beta_max=closed,
        beta_max_sdp=sdp_zero,
        beta=chosen,
        lambda_min_Q=lambda_min,
        margin=margin,
        w_d_max=w_d_max,
    )
    return ConditionResult(check, closed, sdp_zero, chosen, lambda_min)
