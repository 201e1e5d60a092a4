"""Sampled-data stability of the linearised closed loop at a control rate.

Around E1 at rest, with the ideal model, the arm is a double integrator per joint in the
joint deviation ``δq`` from the desired configuration: ``δq'' = a``. The controllers set
``a = -K_P δq - K_D δq'`` with, from (50)-(54) and (60) linearised
(``p~ ≈ -J_p δq``, ``eps~ ≈ -1/2 J_o δq``, task rows ``r``, ``N = I - J_r^+ J_r``):

* RMRC: ``G = J_r^+ blkdiag(Kp, Ko/2)_r J_r``, ``K_P = Kv G``, ``K_D = G + Kv``.
* RAC: ``K_P = J_r^+ blkdiag(Kpp, Kpo/2)_r J_r``,
  ``K_D = J_r^+ blkdiag(Kvp, kv I)_r J_r + N Kn`` (``Kn``: self-motion damping).

The torque is held over each period ``T`` (zero-order hold), so the plant is discretised
(:func:`qverify.lti.zoh`, as ``control.c2d(..., method="zoh")``) and the sampled loop is
``x_{k+1} = (Φ - Γ [K_P, K_D]) x_k``. For the velocity loop alone (``G = 0``) this is
``|1 - Kv T| < 1``, i.e. ``Kv T < 2``.

**Coordinates.** When the arm has more joints than task rows (a 7-joint arm, or a position
task on a 6-joint arm), ``K_P`` vanishes on ``ker J_r``: the self-motion *position*
``b = V_n^T δq`` (``V_n`` an orthonormal basis of ``ker J_r``) is not acted on by the
controller and is invisible to the task, so it has poles at exactly ``z = 1``. The check is
therefore made in the coordinates it is about: the task-relevant position ``a = V_r^T δq``
and every joint velocity, ``x = [a, δq']`` (``m + n`` states), where ``K_P V_n = 0`` holds
by construction, not by round-off. The ``n - m`` self-motion position modes are reported,
not judged. A pole within round-off of the unit circle (a tolerance from the eigenvector
conditioning and from the conditioning of ``J_r``, through which ``K_P`` and ``K_D`` are
formed) is ``inconclusive``, never decided by ``1 ± 1e-15``.

**Reduced tasks.** Only the controlled rows enter: an orientation task reads ``Ko`` (and
``Kv``), never ``Kp``; a position task ``Kp``, never ``Ko`` (``rows`` must be the task's).

**Singular configurations.** Where ``J_r`` has lost rank (``sigma_min`` at most NumPy's rank
tolerance) the law's ``J_r^+`` does not exist. With the Moore–Penrose pseudoinverse in its
place, a joint motion along ``ker J_r`` that the full-rank task would see is no longer
corrected: the linearised loop has a lost direction, a pole at ``z = 1`` at every rate. The
check then fails and names ``sigma_min``; it never raises.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from qverify.proofs.status import CheckResult, Status

from qverify.control_laws import task_pseudoinverse
from qverify.errors import ModelError
from qverify.gains import RmrcGains
from qverify.kinematics import task_rows
from qverify.lti import zoh

__all__ = [
    "joint_space_feedback",
    "task_basis",
    "sampled_poles",
    "SampledDataResult",
    "check_sampled_data",
    "check_computation_delay",
    "velocity_loop_poles",
    "lowest_stable_rate",
]


def joint_space_feedback(
    gains, jacobian: np.ndarray, rows: slice, task: str = "pose", pseudoinverse=None
):
    """``(K_P, K_D)`` of the controller linearised at E1 (see the module docstring): the
    linearisation of Eqs. (50)-(54) (RMRC) or (60) (RAC) of Campa & Camarillo (2008).

    Only the gains of the controlled ``rows`` are read. ``pseudoinverse`` (default: the law's
    :func:`~qverify.control_laws.task_pseudoinverse`, which raises at a singular ``J_r``)
    replaces ``J_r^+``, e.g. by ``np.linalg.pinv`` to inspect a singular configuration."""
    j = jacobian[rows]
    pinv = (task_pseudoinverse if pseudoinverse is None else pseudoinverse)(j)
    if isinstance(gains, RmrcGains):
        k_task = np.zeros((6, 6))
        k_task[:3, :3] = gains.Kp
        k_task[3:, 3:] = 0.5 * gains.Ko
        g = pinv @ k_task[rows, rows] @ j
        return gains.Kv @ g, g + gains.Kv
    kp_task = np.zeros((6, 6))
    kd_task = np.zeros((6, 6))
    kp_task[:3, :3], kp_task[3:, 3:] = gains.Kpp, 0.5 * gains.Kpo
    kd_task[:3, :3], kd_task[3:, 3:] = gains.Kvp, gains.kv * np.eye(3)
    k_d = pinv @ kd_task[rows, rows] @ j
    n = j.shape[1]
    if j.shape[0] < n:  # self-motion damping -(I - J^+ J) Kn q_dot (control_laws.rac_control)
        k_d = k_d + (np.eye(n) - pinv @ j) @ gains.null_damping(n, task)
    return pinv @ kp_task[rows, rows] @ j, k_d


def task_basis(task_jacobian: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal bases ``(V_r, V_n)`` of the row space and the null space of ``J_r``."""
    m = task_jacobian.shape[0]
    _, _, vt = np.linalg.svd(task_jacobian, full_matrices=True)
    return vt[:m].T, vt[m:].T


def _sampled_closed_loop(k_p, k_d, period: float, v_r: np.ndarray | None) -> np.ndarray:
    """The sampled closed loop in ``x = [V_r^T δq, δq']`` (ZOH, :func:`qverify.lti.zoh`)."""
    n = k_p.shape[0]
    v_r = np.eye(n) if v_r is None else v_r
    m = v_r.shape[1]
    a = np.block([[np.zeros((m, m)), v_r.T], [np.zeros((n, m)), np.zeros((n, n))]])
    b = np.vstack([np.zeros((m, n)), np.eye(n)])
    phi, gamma = zoh(a, b, period)
    # K_P V_n = 0 by construction, so the feedback reads δq only through V_r^T δq.
    return phi - gamma @ np.hstack([k_p @ v_r, k_d])


def sampled_poles(
    k_p: np.ndarray, k_d: np.ndarray, period: float, v_r: np.ndarray | None = None
) -> np.ndarray:
    """Poles of the sampled loop: double-integrator plant (ZOH), state
    feedback ``a_k = -[K_P, K_D] x_k``, in the task-relevant coordinates ``V_r`` (all
    joints when ``V_r`` is omitted)."""
    return np.linalg.eigvals(_sampled_closed_loop(k_p, k_d, period, v_r))


def _round_off_tolerance(closed: np.ndarray, feedback_error: float = 0.0) -> float:
    """How far round-off can move an eigenvalue of ``closed``: ``κ(V) (eps ‖A‖ + δ)``
    (Bauer–Fike), with ``δ`` the error of forming the feedback (``feedback_error``, as a
    multiple of ``eps``), a safety factor of 1000 and a floor of 1e-12."""
    if not np.all(np.isfinite(closed)):
        return np.inf
    _, vectors = np.linalg.eig(closed)
    kappa = float(np.linalg.cond(vectors))
    if not np.isfinite(kappa):
        return np.inf
    scale = float(np.linalg.norm(closed, 2)) + feedback_error
    return max(1e-12, 1e3 * np.finfo(float).eps * scale * kappa)


def velocity_loop_poles(kv: np.ndarray, period: float) -> np.ndarray:
    """Velocity loop alone: ``v_{k+1} = v_k - T Kv v_k``, via ``c2d`` of ``v' = a``."""
    n = kv.shape[0]
    phi, gamma = zoh(np.zeros((n, n)), np.eye(n), period)
    return np.linalg.eigvals(phi - gamma @ kv)


@dataclass
class SampledDataResult:
    check: CheckResult
    spectral_radius: float
    lowest_stable_rate_hz: float
    poles: np.ndarray


def _radius(k_p, k_d, rate, v_r=None):
    return float(np.max(np.abs(sampled_poles(k_p, k_d, 1.0 / rate, v_r))))


def lowest_stable_rate(
    k_p: np.ndarray, k_d: np.ndarray, high: float = 1e6, v_r: np.ndarray | None = None
) -> float:
    """Lowest rate (Hz) above which the sampled loop is stable, by bisection in log-rate.

    Assumes stability is monotone in the rate for rates above the answer, which holds for
    these loops (the continuous loop is stable, so fast sampling is stable)."""
    if _radius(k_p, k_d, high, v_r) >= 1.0:
        return np.inf
    low = 1e-3
    if _radius(k_p, k_d, low, v_r) < 1.0:
        return low
    for _ in range(80):
        middle = np.sqrt(low * high)
        if _radius(k_p, k_d, middle, v_r) < 1.0:
            high = middle
        else:
            low = middle
        if high / low < 1 + 1e-9:
            break
    return float(high)


def _singular(task_jacobian: np.ndarray) -> tuple[bool, float, float]:
    """``(lost rank, sigma_min, kappa)`` of ``J_r``: rank lost when the smallest of its
    ``min(m, n)`` singular values is at most ``max(m, n) eps sigma_max`` (NumPy's rank
    tolerance); ``kappa = sigma_max / sigma_min``."""
    if not np.all(np.isfinite(task_jacobian)):
        return True, float("nan"), np.inf
    sigma = np.linalg.svd(task_jacobian, compute_uv=False)
    sigma_min, sigma_max = float(sigma[-1]), float(sigma[0])
    lost = sigma_min <= max(task_jacobian.shape) * np.finfo(float).eps * sigma_max
    return lost, sigma_min, (np.inf if lost else sigma_max / sigma_min)


def _lost_direction(gains, jacobian, rows, rate_hz, task, sigma_min) -> SampledDataResult:
    """The verdict at a singular ``J_r``: a lost direction, never an exception."""
    details = {
        "control_rate_hz": rate_hz,
        "sigma_min": sigma_min,
        "lowest_stable_rate_hz": np.inf,
        "self_motion_modes": None,
    }
    z = np.array([])
    if np.isfinite(sigma_min):
        # Evidence: the law with the Moore–Penrose pseudoinverse in place of J_r^+.
        k_p, k_d = joint_space_feedback(gains, jacobian, rows, task, np.linalg.pinv)
        period = 1.0 / rate_hz if rate_hz is not None else 1e-3
        z = sampled_poles(k_p, k_d, period)
        details["pseudoinverse_spectral_radius"] = float(np.max(np.abs(z)))
    reason = (
        f"J's {task} rows are singular at this configuration (sigma_min = {sigma_min:.3g}): "
        "J^+ of the law does not exist, and with the Moore–Penrose pseudoinverse the "
        "linearised loop has a lost direction (a pole at z = 1) at every rate"
    )
    if rate_hz is None:
        check = CheckResult(
            "sampled_data", Status.SKIPPED, f"no control_rate_hz given; {reason}", details
        )
        return SampledDataResult(check, np.nan, np.inf, np.array([]))
    check = CheckResult("sampled_data", Status.FAIL, reason, details)
    radius = details.get("pseudoinverse_spectral_radius", np.nan)
    return SampledDataResult(check, radius, np.inf, z)


def check_sampled_data(
    gains, jacobian: np.ndarray, rows: slice, rate_hz: float | None, task: str = "pose"
):
    """Sampled-data check at ``rate_hz`` (skipped for a continuous-time controller).

    ``rows`` must be ``task``'s rows of ``J`` (only their gains enter). A singular ``J_r``
    fails with its ``sigma_min`` (module docstring); no input raises past the checks of
    ``rows`` and ``task``."""
    expected_rows = task_rows(task)  # ModelError naming ``task``
    if rows != expected_rows:
        raise ModelError(f"rows: expected {expected_rows} for the {task!r} task, found {rows}")
    jacobian = np.asarray(jacobian, dtype=float)
    lost, sigma_min, kappa = _singular(jacobian[rows])
    if lost:
        return _lost_direction(gains, jacobian, rows, rate_hz, task, sigma_min)
    try:
        k_p, k_d = joint_space_feedback(gains, jacobian, rows, task)
    except np.linalg.LinAlgError:  # rank lost below the SVD's reach
        return _lost_direction(gains, jacobian, rows, rate_hz, task, sigma_min)
    v_r, v_n = task_basis(jacobian[rows])
    self_motion = v_n.shape[1]
    lowest = lowest_stable_rate(k_p, k_d, v_r=v_r)
    modes_note = (
        f"; {self_motion} self-motion position mode(s) at z = 1 by construction are not acted "
        "on by the controller and do not move the task"
        if self_motion
        else ""
    )
    if rate_hz is None:
        return SampledDataResult(
            CheckResult(
                "sampled_data",
                Status.SKIPPED,
                "no control_rate_hz given",
                {"lowest_stable_rate_hz": lowest, "self_motion_modes": self_motion},
            ),
            np.nan,
            lowest,
            np.array([]),
        )
    closed = _sampled_closed_loop(k_p, k_d, 1.0 / rate_hz, v_r)
    if not np.all(np.isfinite(closed)):
        check = CheckResult(
            "sampled_data",
            Status.INCONCLUSIVE,
            f"the sampled loop at {rate_hz:g} Hz has non-finite entries (sigma_min(J) = "
            f"{sigma_min:.3g}); no pole is judged",
            {"control_rate_hz": rate_hz, "sigma_min": sigma_min},
        )
        return SampledDataResult(check, np.nan, lowest, np.array([]))
    z = np.linalg.eigvals(closed)
    radius = float(np.max(np.abs(z)))
    # K_P, K_D are J_r^+ K J_r: the computed J_r^+ is off by about κ(J_r) eps relative, so
    # the feedback by up to κ(J_r)^2 eps of its size.
    period = 1.0 / rate_hz
    feedback = closed - _sampled_closed_loop(np.zeros_like(k_p), np.zeros_like(k_d), period, v_r)
    tolerance = _round_off_tolerance(closed, kappa**2 * float(np.linalg.norm(feedback, 2)))
    kv = gains.Kv if isinstance(gains, RmrcGains) else None
    details = {
        "control_rate_hz": rate_hz,
        "sigma_min": sigma_min,
        "jacobian_condition": kappa,
        "spectral_radius": radius,
        "stability_margin": 1.0 - radius,
        "round_off_tolerance": tolerance,
        "lowest_stable_rate_hz": lowest,
        "states": int(z.size),
        "self_motion_modes": self_motion,
    }
    if kv is not None:
        kv_max = float(np.linalg.eigvalsh(kv)[-1])
        details["kv_T"] = kv_max / rate_hz
        # λmax(Kv) T at the slowest stable rate; the velocity loop alone allows up to 2.
        details["max_stable_kv_T"] = kv_max / lowest if np.isfinite(lowest) else 0.0
    if radius < 1.0 - tolerance:
        status, reason = (
            Status.PASS,
            (
                f"all {z.size} poles inside the unit circle at {rate_hz:g} Hz (radius "
                f"{radius:.6f}, margin {1 - radius:.3g}); lowest stable rate {lowest:.4g} Hz"
                + modes_note
            ),
        )
    elif radius > 1.0 + tolerance:
        status, reason = (
            Status.FAIL,
            (
                f"pole radius {radius:.6f} > 1 at {rate_hz:g} Hz; the loop needs at least "
                f"{lowest:.4g} Hz"
            ),
        )
    else:
        status, reason = (
            Status.INCONCLUSIVE,
            (
                f"a pole lies on the unit circle within round-off at {rate_hz:g} Hz (radius "
                f"{radius:.12f}, tolerance {tolerance:.2g}; sigma_min(J_r) = {sigma_min:.3g}, "
                f"condition number {kappa:.3g}): marginal, neither proved stable nor unstable"
            ),
        )
    return SampledDataResult(
        CheckResult("sampled_data", status, reason, details), radius, lowest, z
    )


def check_computation_delay(
    base: SampledDataResult, chain, gains, q, task: str, rate_hz: float, delay_samples: int,
    controller_chain=None,
) -> SampledDataResult:
    """``sampled_data`` for the loop as it runs on the arm, with a computation delay: the
    torque computed from sample ``k`` is applied over period ``k + d``. The arm loop (plant
    included, the controller's own model, :func:`qverify.linearize.arm_loop`) linearised at
    rest at E1 at ``q``, held over each period and delayed by ``delay_samples`` periods; its
    poles are judged as above, and the reason says how the delay moved the lowest stable
    rate. A failure of the undelayed loop stands."""
    from qverify.linearize import _delayed_loop, arm_loop
    from qverify.linearize import lowest_stable_rate as arm_lowest_rate

    d = int(delay_samples)
    loop = arm_loop(chain, gains, q, task=task, controller_chain=controller_chain)
    closed, _ = _delayed_loop(loop, 1.0 / rate_hz, d)
    z = np.linalg.eigvals(closed)
    judged = z[np.abs(z - 1.0) > 1e-9]  # self-motion positions: z = 1 at every rate
    radius = float(np.max(np.abs(judged))) if judged.size else 0.0
    tolerance = _round_off_tolerance(closed)
    lowest = arm_lowest_rate(chain, gains, q, task=task, controller_chain=controller_chain,
                             delay_samples=d)
    undelayed = base.lowest_stable_rate_hz
    moved = (f"the delay moves the lowest stable rate from {undelayed:.4g} Hz to "
             f"{lowest:.4g} Hz")
    what = (f"with a computation delay of {d} sample(s) ({1e3 * d / rate_hz:.3g} ms), the "
            f"sampled arm loop (plant included) at {rate_hz:g} Hz")
    details = {**base.check.details, "computation_delay_samples": d,
               "delayed_spectral_radius": radius, "delayed_round_off_tolerance": tolerance,
               "lowest_stable_rate_hz_undelayed": undelayed,
               "lowest_stable_rate_hz": lowest, "delayed_states": int(z.size)}
    if base.check.status is Status.FAIL:
        status, reason = Status.FAIL, f"{base.check.reason}; {what}: {moved}"
    elif radius < 1.0 - tolerance:
        status = Status.PASS
        reason = (f"{what} has all {judged.size} poles inside the unit circle (radius "
                  f"{radius:.6f}, margin {1 - radius:.3g}); {moved}")
    elif radius > 1.0 + tolerance:
        status = Status.FAIL
        reason = (f"{what} has a pole of radius {radius:.6f} > 1: it needs at least "
                  f"{lowest:.4g} Hz ({moved})")
    else:
        status = Status.INCONCLUSIVE
        reason = (f"{what} has a pole on the unit circle within round-off (radius "
                  f"{radius:.12f}, tolerance {tolerance:.2g}); {moved}")
    return SampledDataResult(CheckResult("sampled_data", status, reason, details), radius,
                             lowest, z)
