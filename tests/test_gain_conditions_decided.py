"""Gain conditions are decided by exact rational arithmetic wherever the closed form can be
confirmed, and the SDP's guards still work (tracker issue 22: planted faults).

Independent references: ``Q`` built here from the paper's equations (Eq. (59), (63), (64) of
Campa & Camarillo (2008)) in :class:`fractions.Fraction`, positive definiteness by an exact
LDLᵀ written here (not the module's Bareiss elimination), and diagonal gains whose smallest
eigenvalues are exact.
"""

from __future__ import annotations

import importlib.util
import re
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from qverify.proofs import gain_conditions as gc
from qverify.proofs.sdp import SolveOutcome
from qverify.proofs.status import Status

from qverify.gains import RacGains, RmrcGains

KJP, KJO = 1.608, 2.449
ROOT = Path(__file__).resolve().parents[1]


def _audit_module():
    spec = importlib.util.spec_from_file_location(
        "bench_gain_audit", ROOT / "benchmarks" / "bench_gain_audit.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def ldl_positive_definite(matrix) -> bool:
    """Exact LDLᵀ (symmetric Gaussian elimination in Fractions): PD ⇔ every pivot > 0."""
    a = [[Fraction(v) for v in row] for row in matrix]
    n = len(a)
    for k in range(n):
        if a[k][k] <= 0:
            return False
        for i in range(k + 1, n):
            factor = a[i][k] / a[k][k]
            if factor:
                for j in range(k + 1, n):
                    a[i][j] -= factor * a[k][j]
    return True


def paper_q59(alpha, lm_kp, lm_ko, lm_kv, kjp, kjo):
    """``Q(α)`` of Section 5.2, written from the paper's equation (MATH.md), in Fractions."""
    a, p, o, v, jp, jo = (Fraction(x) for x in (alpha, lm_kp, lm_ko, lm_kv, kjp, kjo))
    return [[a * p, 0, -a * jp / 2], [0, a * o / 2, -a * jo / 2], [-a * jp / 2, -a * jo / 2, v]]


def sylvester_3x3(q) -> bool:
    """Leading principal minors of a 3×3, written out."""
    m1 = q[0][0]
    m2 = q[0][0] * q[1][1] - q[0][1] * q[1][0]
    m3 = (
        q[0][0] * (q[1][1] * q[2][2] - q[1][2] * q[2][1])
        - q[0][1] * (q[1][0] * q[2][2] - q[1][2] * q[2][0])
        + q[0][2] * (q[1][0] * q[2][1] - q[1][1] * q[2][0])
    )
    return m1 > 0 and m2 > 0 and m3 > 0


def _optimal(value):
    return SolveOutcome(Status.PASS, "optimal", "planted"), value


# ----------------------------------------------------------------------- the exact tests


def test_exact_positive_definite_sees_what_floats_cannot():
    tiny = 2.0**-52
    assert gc.exact_positive_definite([[1.0, 1.0], [1.0, 1.0 + tiny]])  # det = 2^-52 > 0
    assert not gc.exact_positive_definite([[1.0, 1.0], [1.0, 1.0]])  # singular
    assert not gc.exact_positive_definite([[1.0, 1.0 + tiny], [1.0 + tiny, 1.0]])
    rng = np.random.default_rng(1)
    for _ in range(60):
        size = int(rng.integers(1, 8))
        matrix = rng.normal(size=(size, size))
        matrix = matrix + matrix.T + rng.uniform(-3, 3) * np.eye(size)
        assert gc.exact_positive_definite(matrix) == ldl_positive_definite(matrix)


def test_eigenvalue_bounds_are_proved_and_tight():
    rng = np.random.default_rng(2)
    diagonal = np.diag([3e-4, 7.0, 2e4])
    low, high = gc.smallest_eigenvalue_bounds(diagonal)
    assert low <= Fraction(3e-4) <= high  # the exact eigenvalue of a diagonal matrix
    for _ in range(20):
        basis, _ = np.linalg.qr(rng.normal(size=(6, 6)))
        values = 10.0 ** rng.uniform(-4, 4, 6)
        matrix = basis @ np.diag(values) @ basis.T
        matrix = 0.5 * (matrix + matrix.T)
        low, high = gc.smallest_eigenvalue_bounds(matrix)
        exact = [[Fraction(v) for v in row] for row in matrix]
        assert ldl_positive_definite([[x - (low if i == j else 0) for j, x in enumerate(row)]
                                      for i, row in enumerate(exact)])
        assert not ldl_positive_definite([[x - (high if i == j else 0) for j, x in enumerate(row)]
                                          for i, row in enumerate(exact)])
        assert float(high - low) <= 1e-8 * values.max()


def test_condition_59_bound_against_an_independent_q_from_the_paper():
    rng = np.random.default_rng(59)
    for _ in range(40):
        kp, ko, kv = (10.0 ** rng.uniform(-4, 4, size) for size in (3, 3, 6))
        kjp, kjo = 10.0 ** rng.uniform(-3, 3, 2)
        lm = (kp.min(), ko.min(), kv.min())  # exact for diagonal gains
        bound = gc.condition_59_bound(*lm, kjp, kjo)
        assert sylvester_3x3(paper_q59(bound * (1 - 1e-9), *lm, kjp, kjo))
        assert not sylvester_3x3(paper_q59(bound * (1 + 1e-9), *lm, kjp, kjo))
        result = gc.check_condition_59(RmrcGains.from_values(kp, ko, kv, 6), kjp, kjo)
        assert result.check.status is Status.PASS, result.check.reason
        assert result.check.details["certificate_kind"] == "exact_rational"
        assert 0 < result.chosen <= bound
        assert sylvester_3x3(paper_q59(result.chosen, *lm, kjp, kjo))


def test_exact_fail_needs_a_proof_that_no_parameter_exists():
    singular = np.array([[1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 1.0]])  # λ = 0 exactly
    result = gc.check_condition_59(RmrcGains(singular, np.eye(3), np.eye(6)), KJP, KJO)
    assert result.check.status is Status.FAIL
    assert result.check.details["certificate_kind"] == "exact_rational"
    assert "Kp is not positive definite" in result.check.reason
    indefinite = RacGains(np.eye(3) * 25, np.diag([10.0, -1.0, 10.0]), np.eye(3) * 25, 10.0)
    assert gc.check_condition_63(indefinite).check.status is Status.FAIL
    negative_kv = RacGains(np.eye(3), np.eye(3), np.eye(3), -1.0)
    result = gc.check_condition_64(negative_kv, 0.5)
    assert result.check.status is Status.FAIL and "kv" in result.check.reason


# ----------------------------------------------------------------------- planted faults


def _planted(closed, zero, at_margin):
    def fake(matrices, scalings, unit, margin, solver):
        return _optimal(zero if margin == 0 else at_margin)

    return fake


@pytest.fixture
def rmrc():
    gains = RmrcGains.from_values(8.0, [8.0, 10.0, 12.0], 40.0, 6)
    closed = gc.condition_59_bound(8.0, 8.0, 40.0, KJP, KJO)
    return gains, closed


def test_a_planted_answer_that_does_not_recheck_is_inconclusive_without_an_exact_test(
    monkeypatch, rmrc
):
    gains, closed = rmrc
    # Agrees with the closed form to 5e-7 (inside AGREEMENT) but lies outside Q ≻ 0.
    monkeypatch.setattr(gc, "_largest_parameter", _planted(closed, closed, closed * (1 + 5e-7)))
    monkeypatch.setattr(gc, "_exact_59", lambda *args: None)
    result = gc.check_condition_59(gains, KJP, KJO, margin=1e-9)
    assert result.check.status is Status.INCONCLUSIVE, result.check.reason
    assert "does not re-check" in result.check.reason
    assert result.chosen is None


def test_a_planted_answer_that_does_not_recheck_is_rejected_beside_the_exact_verdict(
    monkeypatch, rmrc
):
    gains, closed = rmrc
    planted = closed * (1 + 5e-7)
    monkeypatch.setattr(gc, "_largest_parameter", _planted(closed, closed, planted))
    result = gc.check_condition_59(gains, KJP, KJO, margin=1e-9)
    assert result.check.status is Status.PASS
    assert result.check.details["certificate_kind"] == "exact_rational"
    assert result.check.details["sdp_cross_check"] == "rejected"
    assert "was rejected: it does not re-check" in result.check.reason
    assert result.chosen < closed < planted
    assert sylvester_3x3(paper_q59(result.chosen, 8.0, 8.0, 40.0, KJP, KJO))
    assert not sylvester_3x3(paper_q59(planted, 8.0, 8.0, 40.0, KJP, KJO))


def _numbers_in(text):
    return re.findall(r"[-+]?\d+\.\d+(?:e[-+]?\d+)?", text)


def test_a_solver_answer_off_the_closed_form_shows_both_numbers(monkeypatch, rmrc):
    gains, closed = rmrc
    off = 0.7 * closed  # re-checks (well inside), 30 % below the closed form
    monkeypatch.setattr(gc, "_largest_parameter", _planted(closed, off, off * (1 - 1e-6)))
    exact = gc.check_condition_59(gains, KJP, KJO)
    assert exact.check.status is Status.PASS
    assert exact.check.details["sdp_cross_check"] == "disagrees"
    assert f"{off:.12g}" in exact.check.reason and f"{closed:.12g}" in exact.check.reason
    monkeypatch.setattr(gc, "_exact_59", lambda *args: None)
    alone = gc.check_condition_59(gains, KJP, KJO)
    assert alone.check.status is Status.INCONCLUSIVE
    assert f"{off:.12g}" in alone.check.reason and f"{closed:.12g}" in alone.check.reason
    assert "relative gap 3.00e-01" in alone.check.reason


def test_a_disagreement_message_never_prints_two_equal_numbers(monkeypatch, rmrc):
    gains, closed = rmrc
    near = closed * (1 + 3e-6)  # just outside AGREEMENT
    monkeypatch.setattr(gc, "_largest_parameter", _planted(closed, near, closed * 0.99))
    monkeypatch.setattr(gc, "_exact_59", lambda *args: None)
    result = gc.check_condition_59(gains, KJP, KJO)
    assert result.check.status is Status.INCONCLUSIVE
    first, second = _numbers_in(result.check.reason.split("(relative gap")[0])[:2]
    assert first != second and float(first) != float(second)


def test_a_solver_infeasible_on_a_satisfiable_condition_does_not_veto_the_exact_pass(
    monkeypatch, rmrc
):
    gains, closed = rmrc

    def infeasible(matrices, scalings, unit, margin, solver):
        return SolveOutcome(Status.FAIL, "infeasible", "planted"), None

    monkeypatch.setattr(gc, "_largest_parameter", infeasible)
    result = gc.check_condition_59(gains, KJP, KJO)
    assert result.check.status is Status.PASS
    assert result.check.details["sdp_cross_check"] == "undecided"
    monkeypatch.setattr(gc, "_exact_59", lambda *args: None)
    assert gc.check_condition_59(gains, KJP, KJO).check.status is Status.INCONCLUSIVE


def test_a_planted_full_matrix_answer_outside_the_lmi_is_rejected(monkeypatch, rmrc):
    gains, _ = rmrc
    closed = gc.full_matrix_rmrc_bound(gains, KJP, KJO)
    monkeypatch.setattr(
        gc, "largest_affine_lmi", lambda blocks, margin, solver="CLARABEL": _optimal(
            np.array([2.0, 1.0, 1.0])  # α = 2 α_max: no multipliers can make it hold
        )
    )
    result = gc.check_full_matrix_rmrc(gains, KJP, KJO)
    assert result.check.status is Status.PASS
    assert result.check.details["sdp_cross_check"] == "rejected"
    assert result.chosen < closed
    monkeypatch.setattr(gc, "_exact_full", lambda *args: None)
    alone = gc.check_full_matrix_rmrc(gains, KJP, KJO)
    assert alone.check.status is Status.INCONCLUSIVE
    assert "does not re-check" in alone.check.reason


# ------------------------------------------------------------- independent certificates


def _full_lmi(gains, kjp, kjo, alpha, mu_p, mu_o):
    """The S-procedure LMI in Fractions, built here from its definition."""
    n = gains.dof
    size = 6 + 3 * n
    f = Fraction
    m = [[f(0)] * size for _ in range(size)]
    for block, (matrix, mu, k) in enumerate(((gains.Kp, mu_p, kjp), (gains.Ko, mu_o, kjo))):
        for i in range(3):
            for j in range(3):
                m[3 * block + i][3 * block + j] = f(alpha) * f(float(matrix[i, j]))
            m[3 * block + i][3 * block + i] -= f(mu) * f(k) ** 2 / 4
    for i in range(n):
        for j in range(n):
            m[6 + i][6 + j] = f(float(gains.Kv[i, j]))
        for offset, mu in ((6 + n, mu_p), (6 + 2 * n, mu_o)):
            m[6 + i][offset + i] = m[offset + i][6 + i] = f(alpha)
            m[offset + i][offset + i] = f(mu)
    return m


def test_full_matrix_certificates_hold_in_an_independent_exact_lmi():
    audit = _audit_module()
    rng = np.random.default_rng(5)
    for _ in range(4):
        case = audit.random_gain_set(rng)
        result = gc.check_full_matrix_rmrc(case["rmrc"], case["kjp"], case["kjo"])
        assert result.check.status is Status.PASS, result.check.reason
        mu_p, mu_o = result.check.details["multipliers"]
        lmi = _full_lmi(case["rmrc"], case["kjp"], case["kjo"], result.chosen, mu_p, mu_o)
        assert ldl_positive_definite(lmi)
        assert result.chosen <= result.closed_form_max


def _shift(matrix, value):
    return [[Fraction(float(x)) - (Fraction(value) if i == j else 0) for j, x in enumerate(row)]
            for i, row in enumerate(matrix)]


def test_audit_of_30_hostile_gain_sets_has_no_inconclusive_and_every_pass_rechecks():
    """Eigenvalues 1e-4…1e4, condition numbers to 1e8, kJ in 1e-3…1e3: each verdict is
    re-derived here from the paper's matrices in exact arithmetic."""
    audit = _audit_module()
    rng = np.random.default_rng(30)
    for _ in range(30):
        case = audit.random_gain_set(rng)
        results = audit.check_gain_set(case)
        for name, result in results.items():
            assert result.check.status is Status.PASS, (name, result.check.reason)
            assert result.check.details["certificate_kind"] == "exact_rational"
        # (59): λ lower bounds proved here, then Q(α) from the paper at those bounds.
        c59 = results["condition_59"]
        bounds = c59.check.details["lambda_min_bounds"]
        lows = []
        for key in ("Kp", "Ko", "Kv"):
            low = bounds[key][0]
            assert ldl_positive_definite(_shift(getattr(case["rmrc"], key), low))
            lows.append(low)
        assert sylvester_3x3(paper_q59(c59.chosen, *lows, case["kjp"], case["kjo"]))
        # (63): Kvp - α I ≻ 0 on the full matrix.
        c63 = results["condition_63"]
        assert ldl_positive_definite(_shift(case["rac"].Kvp, c63.chosen))
        # (64): Q_o and V_o at the proved bounds λ(Kpo) >= ℓ, λ(Kpo^-1) >= 1/u.
        c64 = results["condition_64"]
        low = c64.check.details["lambda_min_bounds"]["Kpo"][0]
        top = c64.check.details["lambda_max_bounds"]["Kpo"][1]
        assert ldl_positive_definite(_shift(case["rac"].Kpo, low))
        assert ldl_positive_definite(
            [[-x for x in row] for row in _shift(case["rac"].Kpo, top)]
        )
        beta, kv = Fraction(c64.chosen), Fraction(float(case["rac"].kv))
        c, inverse = kv + Fraction(case["w_d_max"]), 1 / Fraction(top)
        assert ldl_positive_definite(
            [[beta * Fraction(low), -beta * c], [-beta * c, 2 * kv * inverse - beta]]
        )
        assert ldl_positive_definite([[1, -beta / 2], [-beta / 2, inverse / 2]])
