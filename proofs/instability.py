"""E2 is unstable: tangent-space linearisation, eigenvalues, and a Chetaev certificate.

Local coordinates on S^3 near ``eta~ = s = ±1`` are ``eps~`` (``eta~ = s sqrt(1 - |eps~|^2)``).

* RMRC (57), state ``x = (p~, eps~, v~) ∈ R^{6+n}``:
  ``A = [[-Kp, 0, J_p], [0, -s/2 Ko + S(w_d), s/2 J_o], [0, 0, -Kv]]``.
  At E2 (``s = -1``) the ``eps~`` block is ``1/2 Ko + S(w_d)``: its eigenvalues have real
  parts ``>= 1/2 λm(Ko) > 0`` (numerical range of a symmetric plus a skew matrix).
* RAC orientation (62), state ``x = (eps~, w~)``: ``A = [[S(w_d), s/2 I], [-Kpo, -kv I]]``.
  At E2 with ``w_d = 0``: ``λ^2 + kv λ - λ(Kpo)/2 = 0``, a saddle.

**Reduced tasks.** A task controls only its rows of ``J`` (Section 3.2): an orientation task
has no position loop, so ``p~`` is not a state of its closed loop and ``Kp`` (validated but
never read by the law) must not enter the check; the RMRC state is then ``(eps~, v~)`` and the
E1 real parts are ``-λ(Ko)/2`` and ``-λ(Kv)``. The ``task`` keyword selects those states (the
blocks of ``A`` are uncoupled, so this is the exact restriction, not an approximation). A
position task has no orientation loop and so no E2: ``not_applicable``.

**Singular configurations.** (57) and (62) rest on ``J J^+ = I`` for the controlled rows. Where
those rows lose rank the law (50)/(60) is not defined, so neither is its linearisation: the
check is ``inconclusive`` and names ``sigma_min``; it never raises.

A Chetaev function ``W(x) = x^T P x`` with ``A^T P + P A ≻ 0`` and ``P`` having a positive
eigenvalue proves instability (Lyapunov's instability theorem via the linearisation, whose
remainder is of second order). ``P`` is found by an SDP (cvxpy + Clarabel) and, as a second
independent route, from a Lyapunov solver (:func:`qverify.lti.lyap`, scipy); both are re-checked
by numpy. ``lyap(A, Q)`` solves ``A X + X A^T + Q = 0``, so ``A^T P + P A = I`` is
``lyap(A.T, -I)``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import cvxpy as cp
import numpy as np
from qverify.proofs.sdp import solve
from qverify.proofs.status import CheckResult, Status

from qverify import lti
from qverify.gains import RacGains, RmrcGains
from qverify.kinematics import task_rows
from qverify.quaternion import skew

__all__ = [
    "rmrc_linearization",
    "rmrc_task_states",
    "rac_linearization",
    "Linearization",
    "chetaev_certificate",
    "check_e2_unstable_rmrc",
    "check_e2_unstable_rac",
]


def rmrc_task_states(task: str, dof: int) -> np.ndarray:
    """Indices into the pose-task RMRC state ``(p~, eps~, v~)`` (``6 + dof``) that a task's
    closed loop (57) has: ``(p~, v~)`` for a position task, ``(eps~, v~)`` for an orientation
    task, all for a pose task."""
    rows = task_rows(task)  # ModelError naming ``task`` for an unknown task
    return np.concatenate([np.arange(6)[rows], np.arange(6, 6 + dof)])


def rmrc_linearization(
    gains: RmrcGains, j_p, j_o, w_d, sign: float, task: str = "pose"
) -> np.ndarray:
    """Tangent-space ``A`` of (57) at ``eta~ = sign`` (E1: +1, E2: -1), Eq. (57) of Campa &
    Camarillo (2008), on the states :func:`rmrc_task_states` of ``task`` (pose: ``6 + n``)."""
    n = gains.dof
    a = np.zeros((6 + n, 6 + n))
    a[0:3, 0:3] = -gains.Kp
    a[0:3, 6:] = j_p
    a[3:6, 3:6] = -0.5 * sign * gains.Ko + skew(np.asarray(w_d, dtype=float))
    a[3:6, 6:] = 0.5 * sign * j_o
    a[6:, 6:] = -gains.Kv
    if task == "pose":
        return a
    keep = rmrc_task_states(task, n)
    # p~ and eps~ do not feed each other or v~, so dropping the uncontrolled block is exact.
    return a[np.ix_(keep, keep)]


def rac_linearization(gains: RacGains, w_d, sign: float) -> np.ndarray:
    """Tangent-space ``A`` of the RAC orientation loop (62) at ``eta~ = sign``."""
    a = np.zeros((6, 6))
    a[0:3, 0:3] = skew(np.asarray(w_d, dtype=float))
    a[0:3, 3:6] = 0.5 * sign * np.eye(3)
    a[3:6, 0:3] = -gains.Kpo
    a[3:6, 3:6] = -gains.kv * np.eye(3)
    return a


@dataclass
class Linearization:
    """Poles of a linearisation (eigenvalues of ``A``)."""

    poles: np.ndarray

    @property
    def max_real(self) -> float:
        return float(np.max(self.poles.real))

    @property
    def unstable(self) -> np.ndarray:
        return self.poles[self.poles.real > 0]


def poles(a: np.ndarray) -> Linearization:
    """Poles of ``x' = A x`` (:func:`qverify.lti.poles`)."""
    return Linearization(np.asarray(lti.poles(a)))


@dataclass
class ChetaevCertificate:
    """``W = x^T P x``; valid when ``λ_min(A^T P + P A) > 0`` and ``λ_max(P) > 0``."""

    p: np.ndarray
    lambda_min_derivative: float
    lambda_max_p: float
    source: str

    @property
    def valid(self) -> bool:
        return self.lambda_min_derivative > 0.0 and self.lambda_max_p > 0.0


def _recheck(a: np.ndarray, p: np.ndarray, source: str) -> ChetaevCertificate:
    p = 0.5 * (p + p.T)
    derivative = a.T @ p + p @ a
    return ChetaevCertificate(
        p, float(np.linalg.eigvalsh(derivative)[0]), float(np.linalg.eigvalsh(p)[-1]), source
    )


def chetaev_certificate(
    a: np.ndarray,
) -> tuple[CheckResult, ChetaevCertificate | None, ChetaevCertificate | None]:
    """Search ``P`` with ``A^T P + P A ⪰ I`` (SDP) and solve ``A^T P + P A = I`` (lyap)."""
    n = a.shape[0]
    p = cp.Variable((n, n), symmetric=True)
    bound = cp.Variable()
    problem = cp.Problem(
        cp.Minimize(bound),
        [a.T @ p + p @ a >> np.eye(n), p << bound * np.eye(n), p >> -bound * np.eye(n)],
    )
    outcome = solve(problem)
    sdp_certificate = None if p.value is None else _recheck(a, p.value, "sdp")
    lyap_certificate = None
    try:
        with warnings.catch_warnings():
            # A near-singular Lyapunov operator is fine here: the answer is re-checked.
            warnings.simplefilter("ignore", RuntimeWarning)
            lyap_certificate = _recheck(a, lti.lyap(a.T, -np.eye(n)), "lyap")
    except Exception:  # noqa: BLE001 — singular Lyapunov operator: no certificate this way
        lyap_certificate = None
    if outcome.status is Status.PASS and sdp_certificate is not None and sdp_certificate.valid:
        check = CheckResult(
            "chetaev",
            Status.PASS,
            f"W = x^T P x with λ_min(A^T P + P A) = "
            f"{sdp_certificate.lambda_min_derivative:.3g} > 0 and λ_max(P) = "
            f"{sdp_certificate.lambda_max_p:.3g} > 0 (SDP, re-checked)",
        )
    elif lyap_certificate is not None and lyap_certificate.valid:
        check = CheckResult(
            "chetaev",
            Status.PASS,
            f"W = x^T P x from the Lyapunov equation, re-checked (SDP: {outcome.message})",
        )
    else:
        check = CheckResult(
            "chetaev", Status.INCONCLUSIVE, f"no Chetaev certificate re-checked ({outcome.message})"
        )
    return check, sdp_certificate, lyap_certificate


def _singular_rows(jacobian, task: str) -> tuple[bool, float]:
    """Whether the rows ``task`` controls have lost rank numerically (the smallest of their
    ``min(m, n)`` singular values at most ``max(m, n) eps sigma_max``, NumPy's rank
    tolerance), and that ``sigma_min``."""
    j = np.asarray(jacobian, dtype=float)[task_rows(task)]
    if not np.all(np.isfinite(j)):
        return True, float("nan")
    sigma = np.linalg.svd(j, compute_uv=False)
    sigma_min = float(sigma[-1])
    return sigma_min <= max(j.shape) * np.finfo(float).eps * float(sigma[0]), sigma_min


def _not_defined_at_singularity(task: str, sigma_min: float, label: str, equation: str):
    return CheckResult(
        "e2_unstable",
        Status.INCONCLUSIVE,
        f"the {task} rows of J are singular at this configuration (sigma_min = "
        f"{sigma_min:.3g}): the {label} closed loop {equation} needs J J^+ = I there, so its "
        "linearisation at E2 is not defined; nothing is claimed about E2",
        {"sigma_min": sigma_min, "task": task},
    )


def _position_task_has_no_e2() -> CheckResult:
    return CheckResult(
        "e2_unstable",
        Status.NOT_APPLICABLE,
        "a position task does not control orientation, so it has no E2 equilibrium",
        {"task": "position"},
    )


def _e2_check(
    a_e1: np.ndarray,
    a_e2: np.ndarray,
    expected_min_real: float | None,
    expected_unstable: int,
    label: str,
):
    """Verdict on E2 from its linearisation ``a_e2`` (E1's ``a_e1`` is reported).

    ``pass`` needs an eigenvalue with positive real part, agreement with the closed form
    (``expected_unstable`` unstable eigenvalues, the smallest real part among them at least
    ``expected_min_real`` up to round-off; ``None``: no closed form applies) and a Chetaev
    certificate that re-checks."""
    at_e1, at_e2 = poles(a_e1), poles(a_e2)
    chetaev, sdp_certificate, lyap_certificate = chetaev_certificate(a_e2)
    unstable = at_e2.unstable
    details = {
        "e2_max_real_eigenvalue": at_e2.max_real,
        "e2_unstable_eigenvalues": [complex(x) for x in unstable],
        "e1_max_real_eigenvalue": at_e1.max_real,
        "e2_expected_min_real": expected_min_real,
        "states": int(a_e2.shape[0]),
        "chetaev": chetaev.as_dict(),
    }
    if unstable.size == 0:
        return CheckResult(
            "e2_unstable",
            Status.FAIL,
            f"no eigenvalue of the {label} linearisation at E2 has a positive real part",
            details,
        ), sdp_certificate
    if expected_min_real is not None:
        scale = max(1.0, float(np.max(np.abs(at_e2.poles))))
        slack = 1e-9 * scale
        smallest = float(np.min(unstable.real))
        if unstable.size != expected_unstable or smallest < expected_min_real - slack:
            return CheckResult(
                "e2_unstable",
                Status.INCONCLUSIVE,
                f"the {label} linearisation at E2 disagrees with its closed form: "
                f"{unstable.size} unstable eigenvalue(s), smallest real part {smallest:.6g}; "
                f"expected {expected_unstable} with real parts ≥ {expected_min_real:.6g}",
                details,
            ), None
    if chetaev.status is not Status.PASS:
        return CheckResult(
            "e2_unstable",
            Status.INCONCLUSIVE,
            f"E2 has unstable eigenvalues but {chetaev.reason}",
            details,
        ), None
    expected = "" if expected_min_real is None else f" (expected ≥ {expected_min_real:.4g})"
    reason = (
        f"{unstable.size} unstable eigenvalue(s) at E2, max real part {at_e2.max_real:.4g}"
        f"{expected}; Chetaev certificate re-checks; E1 max real part {at_e1.max_real:.4g}"
    )
    return CheckResult("e2_unstable", Status.PASS, reason, details), sdp_certificate or (
        lyap_certificate
    )


def check_e2_unstable_rmrc(
    gains: RmrcGains, j_p, j_o, w_d, *, task: str = "pose"
) -> tuple[CheckResult, object]:
    """RMRC, Eq. (57) of Campa & Camarillo (2008): E2's ``eps~`` block ``1/2 Ko + S(w_d)`` has
    real parts ``>= 1/2 λm(Ko)``.

    ``task`` restricts the loop to the controlled states (module docstring): for an
    orientation task ``Kp`` is not read. A position task is ``not_applicable``; singular
    controlled rows of ``J = [j_p; j_o]`` give ``inconclusive``."""
    task_rows(task)
    if task == "position":
        return _position_task_has_no_e2(), None
    singular, sigma_min = _singular_rows(np.vstack([j_p, j_o]), task)
    if singular:
        return _not_defined_at_singularity(task, sigma_min, "RMRC", "(57)"), None
    return _e2_check(
        rmrc_linearization(gains, j_p, j_o, w_d, +1.0, task),
        rmrc_linearization(gains, j_p, j_o, w_d, -1.0, task),
        0.5 * float(np.linalg.eigvalsh(gains.Ko)[0]),
        3,
        "RMRC",
    )


def check_e2_unstable_rac(
    gains: RacGains, w_d, *, task: str = "pose", jacobian=None
) -> tuple[CheckResult, object]:
    """RAC, Eqs. (61)-(62) of Campa & Camarillo (2008): a saddle at E2; with ``w_d = 0`` the
    unstable roots solve ``λ^2 + kv λ - λ(Kpo)/2 = 0``, the smallest for ``λm(Kpo)``.

    The orientation loop (62) reads only ``Kpo`` and ``kv`` for a pose or an orientation task;
    a position task is ``not_applicable``. ``jacobian`` (6 × n, optional): the configuration
    the loop is linearised at; singular controlled rows give ``inconclusive``."""
    task_rows(task)
    if task == "position":
        return _position_task_has_no_e2(), None
    if jacobian is not None:
        singular, sigma_min = _singular_rows(jacobian, task)
        if singular:
            return _not_defined_at_singularity(task, sigma_min, "RAC", "(61)-(62)"), None
    w_d = np.asarray(w_d, dtype=float)
    expected = None
    if not np.any(w_d):
        lm = float(np.linalg.eigvalsh(gains.Kpo)[0])
        expected = (-gains.kv + np.sqrt(gains.kv**2 + 2.0 * lm)) / 2.0
    return _e2_check(
        rac_linearization(gains, w_d, +1.0),
        rac_linearization(gains, w_d, -1.0),
        expected,
        3,
        "RAC",
    )
