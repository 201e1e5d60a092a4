"""Guards of the sampled-data check (tracker issue 22): an independent ZOH of the loop, a pole
on the unit circle, singular and near-singular starts, and reduced tasks reading only their
own gains.

The reference here never calls ``qverify.proofs.sampled_data``'s helpers: the gains
``(K_P, K_D)`` are derived in this file from the paper's laws, Eqs. (50)-(54) (RMRC) and (60)
(RAC) of Campa & Camarillo (2008), linearised at E1 at rest, and the plant ``δq'' = a`` is
discretised by ``scipy.linalg.expm`` of the block matrix ``[[A, B], [0, 0]] T`` (Van Loan),
not by ``control.c2d``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from qverify.proofs.instability import check_e2_unstable_rac, check_e2_unstable_rmrc
from qverify.proofs.sampled_data import check_sampled_data
from qverify.proofs.status import Status
from scipy.linalg import expm
from scipy.optimize import brentq

from qverify.arms import load_arm
from qverify.config import load_config
from qverify.errors import ModelError
from qverify.gains import RacGains, RmrcGains, build_gains
from qverify.kinematics import task_rows

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _example(name: str):
    config = load_config(EXAMPLES / name)
    gains = build_gains(config.controller, config.task, config.gains, config.chain.dof)
    q0 = config.chain.check_q(config.start_q, "start_q")
    return config, gains, config.chain.jacobian(q0)


def _right_inverse(task_jacobian: np.ndarray) -> np.ndarray:
    """``J^+`` with ``J J^+ = I`` (Section 3.2), by solves rather than the law's helper."""
    m, n = task_jacobian.shape
    if m == n:
        return np.linalg.solve(task_jacobian, np.eye(n))
    return task_jacobian.T @ np.linalg.solve(task_jacobian @ task_jacobian.T, np.eye(m))


def _task_gain(upper: np.ndarray, lower: np.ndarray, rows: slice) -> np.ndarray:
    full = np.zeros((6, 6))
    full[:3, :3], full[3:, 3:] = upper, lower
    return full[rows, rows]


def rmrc_feedback(gains: RmrcGains, jacobian: np.ndarray, task: str):
    """Linearise (50), (53), (54) at E1 at rest: ``p~ = -J_p δq``, ``eps~ = -1/2 J_o δq``
    (from (46) with ``eta~ = 1``), so ``v_d = -G δq`` with ``G = J^+ diag(Kp, Ko/2) J``;
    ``a = v_d' + Kv (v_d - δq') = -Kv G δq - (G + Kv) δq'``."""
    rows = task_rows(task)
    j = jacobian[rows]
    g = _right_inverse(j) @ _task_gain(gains.Kp, 0.5 * gains.Ko, rows) @ j
    return gains.Kv @ g, g + gains.Kv


def rac_feedback(gains: RacGains, jacobian: np.ndarray, task: str, kn: np.ndarray):
    """Linearise (60) at E1 at rest: ``p~ = -J_p δq``, ``p~' = -J_p δq'``, ``w~ = -J_o δq'``,
    ``eps~ = -1/2 J_o δq``; the self-motion damping ``-(I - J^+ J) Kn q_dot`` is added."""
    rows = task_rows(task)
    j = jacobian[rows]
    pinv = _right_inverse(j)
    k_p = pinv @ _task_gain(gains.Kpp, 0.5 * gains.Kpo, rows) @ j
    k_d = pinv @ _task_gain(gains.Kvp, gains.kv * np.eye(3), rows) @ j
    k_d = k_d + (np.eye(j.shape[1]) - pinv @ j) @ kn
    return k_p, k_d


def zoh_closed_loop(k_p: np.ndarray, k_d: np.ndarray, period: float) -> np.ndarray:
    """``x = [δq, δq']``, ``x' = A x + B a``; ``exp([[A, B], [0, 0]] T) = [[Φ, Γ], [0, I]]``."""
    n = k_p.shape[0]
    a = np.block([[np.zeros((n, n)), np.eye(n)], [np.zeros((n, n)), np.zeros((n, n))]])
    b = np.vstack([np.zeros((n, n)), np.eye(n)])
    block = np.zeros((3 * n, 3 * n))
    block[: 2 * n, : 2 * n], block[: 2 * n, 2 * n :] = a, b
    exponential = expm(block * period)
    phi, gamma = exponential[: 2 * n, : 2 * n], exponential[: 2 * n, 2 * n :]
    return phi - gamma @ np.hstack([k_p, k_d])


def reference_radius(k_p, k_d, rate_hz: float) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(zoh_closed_loop(k_p, k_d, 1.0 / rate_hz)))))


def reference_lowest_rate(k_p, k_d) -> float:
    """Where the reference's radius crosses 1: a downward log scan from 1e5 Hz to the first
    unstable rate, then Brent's method inside that bracket."""
    rate = 1e5
    assert reference_radius(k_p, k_d, rate) < 1.0
    while reference_radius(k_p, k_d, rate / 1.05) < 1.0:
        rate /= 1.05
        assert rate > 1e-2
    return brentq(
        lambda r: reference_radius(k_p, k_d, r) - 1.0, rate / 1.05, rate, xtol=1e-12, rtol=1e-13
    )


def assert_same_poles(found: np.ndarray, expected: np.ndarray, atol: float = 1e-9) -> None:
    """Equal multisets of complex numbers: greedy nearest matching, each used once."""
    found, remaining = list(np.asarray(found)), list(np.asarray(expected))
    assert len(found) == len(remaining)
    for z in found:
        distances = np.abs(np.array(remaining) - z)
        index = int(np.argmin(distances))
        assert distances[index] < atol, (z, remaining)
        remaining.pop(index)


@pytest.mark.parametrize(
    "name, rate",
    [("puma560_rmrc.yaml", 1000.0), ("spherical_wrist.yaml", 500.0), ("puma560_rac.yaml", 1000.0)],
)
def test_poles_and_lowest_rate_match_an_independent_zoh(name, rate):
    config, gains, jacobian = _example(name)
    rows = task_rows(config.task)
    result = check_sampled_data(gains, jacobian, rows, rate, config.task)
    if config.controller == "rmrc":
        k_p, k_d = rmrc_feedback(gains, jacobian, config.task)
    else:
        k_p, k_d = rac_feedback(gains, jacobian, config.task, np.zeros((6, 6)))
    # Square J_r: the check's coordinates V_r are a rotation of δq, so the poles are equal.
    assert_same_poles(result.poles, np.linalg.eigvals(zoh_closed_loop(k_p, k_d, 1.0 / rate)))
    assert result.check.status is Status.PASS, result.check.reason
    assert result.spectral_radius == pytest.approx(reference_radius(k_p, k_d, rate), abs=1e-12)
    lowest = reference_lowest_rate(k_p, k_d)
    assert result.lowest_stable_rate_hz == pytest.approx(lowest, rel=1e-7)
    # And the verdict flips across it, at rates the reference judges far from the boundary.
    for factor, status in ((1.001, Status.PASS), (0.999, Status.FAIL)):
        check = check_sampled_data(gains, jacobian, rows, lowest * factor, config.task).check
        assert check.status is status, check.reason


def test_forward_euler_is_not_what_the_check_computes():
    """The mutant the ZOH comparison kills: Euler (Φ = I + A T, Γ = B T) moves the poles by
    O(T^2) and the lowest rate by far more than the tolerance above."""
    config, gains, jacobian = _example("puma560_rmrc.yaml")
    k_p, k_d = rmrc_feedback(gains, jacobian, config.task)
    n = k_p.shape[0]
    lowest = reference_lowest_rate(k_p, k_d)
    period = 1.0 / lowest
    euler = np.block([[np.eye(n), period * np.eye(n)], [-period * k_p, np.eye(n) - period * k_d]])
    assert abs(np.max(np.abs(np.linalg.eigvals(euler))) - 1.0) > 1e-3


def test_position_task_on_six_joints_matches_the_zoh_plus_three_self_motion_modes():
    chain = load_arm("puma560")
    jacobian = chain.jacobian(chain.named_pose("qn"))
    gains = RmrcGains.from_values(8, 8, 40, 6)
    rate = 1000.0
    result = check_sampled_data(gains, jacobian, task_rows("position"), rate, "position")
    assert result.check.status is Status.PASS, result.check.reason
    assert result.check.details["self_motion_modes"] == 3
    k_p, k_d = rmrc_feedback(gains, jacobian, "position")
    # The full δq model has the 3 self-motion positions at z = 1, which the check leaves out.
    assert_same_poles(
        np.concatenate([result.poles, np.ones(3)]),
        np.linalg.eigvals(zoh_closed_loop(k_p, k_d, 1.0 / rate)),
        atol=1e-7,
    )


def test_reduced_tasks_read_only_the_gains_of_their_rows():
    config, gains, jacobian = _example("spherical_wrist.yaml")
    rows = task_rows("orientation")
    base = check_sampled_data(gains, jacobian, rows, 500.0, "orientation")
    stiff_kp = RmrcGains(1e3 * np.eye(3), gains.Ko, gains.Kv)
    other = check_sampled_data(stiff_kp, jacobian, rows, 500.0, "orientation")
    assert_same_poles(other.poles, base.poles, atol=1e-12)
    assert other.lowest_stable_rate_hz == base.lowest_stable_rate_hz
    # An independent closed form: with Ko = ko I and Kv = kv I the loop is (s + ko/2)(s + kv)
    # per axis, so the lowest rate is the reference's for those scalars alone.
    ko, kv = gains.Ko[0, 0], gains.Kv[0, 0]
    scalar = reference_lowest_rate(np.array([[kv * ko / 2]]), np.array([[ko / 2 + kv]]))
    assert base.lowest_stable_rate_hz == pytest.approx(scalar, rel=1e-7)
    with pytest.raises(ModelError, match="rows"):
        check_sampled_data(gains, jacobian, slice(0, 6), 500.0, "orientation")


def test_a_pole_on_the_unit_circle_within_tolerance_is_inconclusive():
    """RAC position task on the 6-joint PUMA with self-motion damping ``Kn = kn I``: the
    self-motion velocities are ``v' = -kn v``, so their ZOH pole is exactly ``1 - kn T``, and
    at ``kn T = 2`` it sits on the unit circle (-1). The task modes are stable there."""
    chain = load_arm("puma560")
    jacobian = chain.jacobian(chain.named_pose("qn"))
    kn = 200.0
    gains = RacGains.from_values(4.0, 4.0, 1.0, 1.0, kn * np.eye(6), 6)
    rows = task_rows("position")
    k_p, k_d = rac_feedback(gains, jacobian, "position", kn * np.eye(6))
    marginal_rate = kn / 2.0
    reference = np.linalg.eigvals(zoh_closed_loop(k_p, k_d, 1.0 / marginal_rate))
    assert np.min(np.abs(reference + 1.0)) < 1e-12  # the pole at -1 is there
    task_modes = reference[np.abs(np.abs(reference) - 1.0) > 1e-9]
    assert task_modes.size == 6 and np.max(np.abs(task_modes)) < 0.99  # 3 at z = 1, 3 at -1

    result = check_sampled_data(gains, jacobian, rows, marginal_rate, "position")
    details = result.check.details
    assert abs(result.spectral_radius - 1.0) <= details["round_off_tolerance"]
    assert result.check.status is Status.INCONCLUSIVE, result.check.reason
    assert "unit circle" in result.check.reason
    # Either side of the boundary the same pole decides: 1 - kn T = -0.98 and -1.02.
    for kn_t, status in ((1.98, Status.PASS), (2.02, Status.FAIL)):
        check = check_sampled_data(gains, jacobian, rows, kn / kn_t, "position").check
        assert check.status is status, check.reason


@pytest.mark.parametrize(
    "arm, q, task, gains",
    [
        ("spherical_wrist", np.zeros(3), "orientation", RmrcGains.from_values(1, 12, 30, 3)),
        ("puma560", np.zeros(6), "pose", RmrcGains.from_values(8, 8, 40, 6)),
        ("puma560", None, "pose", RacGains.from_values(100, 20, 100, 20, None, 6)),
    ],
)
def test_a_start_at_a_singularity_fails_naming_sigma_min_and_never_raises(arm, q, task, gains):
    chain = load_arm(arm)
    if q is None:  # the PUMA's wrist singularity from its named pose: q5 = 0
        q = np.array(chain.named_pose("qn"), dtype=float)
        q[4] = 0.0
    jacobian = chain.jacobian(q)
    rows = task_rows(task)
    sigma_min = np.linalg.svd(jacobian[rows], compute_uv=False)[-1]
    assert sigma_min < 1e-12  # the configuration really is singular
    result = check_sampled_data(gains, jacobian, rows, 1000.0, task)
    assert result.check.status is Status.FAIL
    assert "sigma_min" in result.check.reason and "lost direction" in result.check.reason
    assert result.check.details["sigma_min"] == pytest.approx(sigma_min, abs=1e-15)
    assert result.lowest_stable_rate_hz == np.inf
    # The evidence: with the Moore–Penrose pseudoinverse a pole sits at z = 1.
    assert np.min(np.abs(result.poles - 1.0)) < 1e-9
    skipped = check_sampled_data(gains, jacobian, rows, None, task)
    assert skipped.check.status is Status.SKIPPED and "sigma_min" in skipped.check.reason
    if isinstance(gains, RmrcGains):
        e2, _ = check_e2_unstable_rmrc(gains, jacobian[:3], jacobian[3:], np.zeros(3), task=task)
    else:
        e2, _ = check_e2_unstable_rac(gains, np.zeros(3), task=task, jacobian=jacobian)
    assert e2.status is Status.INCONCLUSIVE and "sigma_min" in e2.reason


def test_near_a_singularity_the_verdict_is_honest_and_never_raises():
    """For a square J the sampled poles do not depend on J (``G = J^-1 D J`` is similar to
    ``D``): where the check passes near the wrist singularity its poles must be those of the
    well-conditioned named pose; where round-off could move them it is inconclusive."""
    chain = load_arm("puma560")
    gains = RmrcGains.from_values(8, 8, 40, 6)
    qn = np.array(chain.named_pose("qn"), dtype=float)
    reference = check_sampled_data(gains, chain.jacobian(qn), slice(0, 6), 1000.0)
    assert reference.check.status is Status.PASS
    statuses = []
    for q5 in (1e-2, 1e-4, 1e-8, 1e-13):
        q = qn.copy()
        q[4] = q5
        result = check_sampled_data(gains, chain.jacobian(q), slice(0, 6), 1000.0)
        statuses.append(result.check.status)
        assert result.check.status in (Status.PASS, Status.INCONCLUSIVE), result.check.reason
        if result.check.status is Status.PASS:
            tolerance = result.check.details["round_off_tolerance"]
            assert abs(result.spectral_radius - reference.spectral_radius) <= tolerance
            assert result.spectral_radius < 1.0 - tolerance
        else:
            assert "sigma_min" in result.check.reason
    assert statuses[0] is Status.PASS and statuses[-1] is Status.INCONCLUSIVE
