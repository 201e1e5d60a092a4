"""``linearize``: the closed loop at E1/E2 as a control.StateSpace, against a finite-difference
Jacobian of the nonlinear error dynamics, closed-form poles and DC gains."""

from __future__ import annotations

import subprocess
import sys

import control
import numpy as np
import pytest
from qverify.proofs.instability import rac_linearization, rmrc_linearization

from qverify.arms import load_arm
from qverify.error_dynamics import rac_orientation_rates, rmrc_error_rates
from qverify.errors import ModelError, ShapeError
from qverify.gains import RacGains, RmrcGains
from qverify.linearize import linearize
from qverify.quaternion import skew

RMRC_GAINS = RmrcGains.from_values([8, 10, 12], [[9, 1, 0], [1, 7, 0], [0, 0, 8]],
                                   np.diag([40, 35, 30, 45, 50, 40]), 6)  # fmt: skip
RAC_GAINS = RacGains.from_values([100, 120, 90], [20, 22, 19], [[100, 10, 0], [10, 80, 0],
                                                               [0, 0, 90]], 20)  # fmt: skip
W_D = np.array([0.3, -0.2, 0.5])


@pytest.fixture(scope="module")
def jacobian():
    chain = load_arm("puma560")
    return chain.jacobian(chain.named_pose("qn") + 0.1)


def _tangent(sign, eps):
    return sign * np.sqrt(1.0 - eps @ eps)


def _rmrc_rhs(x, gains, jacobian, w_d, sign):
    """(57) in the tangent coordinates (p~, eps~, v~) near eta~ = sign."""
    p, eps, v = x[0:3], x[3:6], x[6:]
    rates = rmrc_error_rates(
        p, np.array(_tangent(sign, eps)), eps, v, gains.Kp, gains.Ko, gains.Kv,
        jacobian[0:3], jacobian[3:6], w_d,
    )  # fmt: skip
    return np.concatenate([rates[0], rates[2], rates[3]])


def _rac_rhs(x, gains, w_d, sign):
    """(61) and (62) in the tangent coordinates (p~, p~_dot, eps~, w~) near eta~ = sign."""
    p, p_dot, eps, w = x[0:3], x[3:6], x[6:9], x[9:12]
    _, eps_rate, w_rate = rac_orientation_rates(
        np.array(_tangent(sign, eps)), eps, w, gains.Kpo, gains.kv, w_d
    )
    return np.concatenate([p_dot, -gains.Kpp @ p - gains.Kvp @ p_dot, eps_rate, w_rate])


def _finite_difference(f, size, step=1e-6):
    columns = []
    for k in range(size):
        e = np.zeros(size)
        e[k] = step
        columns.append((f(e) - f(-e)) / (2.0 * step))
    return np.stack(columns, axis=1)


@pytest.mark.parametrize("equilibrium", ["E1", "E2"])
def test_rmrc_a_is_the_jacobian_of_the_nonlinear_error_dynamics(jacobian, equilibrium):
    sign = 1.0 if equilibrium == "E1" else -1.0
    system = linearize(RMRC_GAINS, jacobian, w_d=W_D, equilibrium=equilibrium)
    numerical = _finite_difference(
        lambda x: _rmrc_rhs(x, RMRC_GAINS, jacobian, W_D, sign), 12
    )
    assert np.max(np.abs(system.A - numerical)) < 1e-7 * np.max(np.abs(numerical))
    # Poles: those of proofs.instability's A, and block-triangular closed form.
    expected = np.concatenate([
        np.linalg.eigvals(-RMRC_GAINS.Kp),
        np.linalg.eigvals(-0.5 * sign * RMRC_GAINS.Ko + skew(W_D)),
        np.linalg.eigvals(-RMRC_GAINS.Kv),
    ])  # fmt: skip
    instability = np.linalg.eigvals(
        rmrc_linearization(RMRC_GAINS, jacobian[0:3], jacobian[3:6], W_D, sign)
    )
    for reference in (expected, instability):
        assert np.allclose(np.sort_complex(system.poles()), np.sort_complex(reference), atol=1e-9)
    unstable = np.sum(system.poles().real > 0)
    assert unstable == (0 if equilibrium == "E1" else 3)
    if equilibrium == "E2":
        lm = np.linalg.eigvalsh(RMRC_GAINS.Ko)[0]
        assert np.min(system.poles().real[system.poles().real > 0]) >= 0.5 * lm - 1e-12


@pytest.mark.parametrize("equilibrium", ["E1", "E2"])
def test_rac_a_is_the_jacobian_of_the_nonlinear_error_dynamics(jacobian, equilibrium):
    sign = 1.0 if equilibrium == "E1" else -1.0
    system = linearize(RAC_GAINS, jacobian, w_d=W_D, equilibrium=equilibrium)
    numerical = _finite_difference(lambda x: _rac_rhs(x, RAC_GAINS, W_D, sign), 12)
    assert np.max(np.abs(system.A - numerical)) < 1e-7 * np.max(np.abs(numerical))
    instability = np.concatenate([
        np.linalg.eigvals(np.block([[np.zeros((3, 3)), np.eye(3)],
                                    [-RAC_GAINS.Kpp, -RAC_GAINS.Kvp]])),
        np.linalg.eigvals(rac_linearization(RAC_GAINS, W_D, sign)),
    ])  # fmt: skip
    assert np.allclose(np.sort_complex(system.poles()), np.sort_complex(instability), atol=1e-9)


def test_rac_e2_saddle_roots_in_closed_form(jacobian):
    """With w_d = 0 the E2 orientation poles solve λ^2 + kv λ - λ_i(Kpo)/2 = 0 (MATH.md)."""
    system = linearize(RAC_GAINS, jacobian, equilibrium="E2")
    kv = RAC_GAINS.kv
    roots = []
    for lam in np.linalg.eigvalsh(RAC_GAINS.Kpo):
        roots += list(np.roots([1.0, kv, -0.5 * lam]))
    orientation = np.linalg.eigvals(system.A[6:, 6:])
    assert np.allclose(np.sort_complex(orientation), np.sort_complex(roots), atol=1e-9)
    assert np.sum(system.poles().real > 0) == 3


def test_dc_gains_and_damp(jacobian):
    """The input enters as a joint-acceleration disturbance: steady state in closed form."""
    rmrc = linearize(RMRC_GAINS, jacobian, w_d=W_D)
    gain = control.dcgain(rmrc)
    v_rows = slice(6, 12)
    assert np.allclose(gain[v_rows], -np.linalg.inv(RMRC_GAINS.Kv), atol=1e-12)
    v_steady = -np.linalg.inv(RMRC_GAINS.Kv)
    # p~' = 0 = -Kp p~ + J_p v~  ->  p~ = Kp^{-1} J_p v~.
    assert np.allclose(gain[0:3], np.linalg.solve(RMRC_GAINS.Kp, jacobian[0:3] @ v_steady))
    rac = linearize(RAC_GAINS, jacobian)
    gain = control.dcgain(rac)
    # p~'' = 0 = -Kpp p~ - J_p d; w~' = 0 = -kv w~ - Kpo eps~ - J_o d with eps~' = 0 -> w~ = 0.
    assert np.allclose(gain[0:3], -np.linalg.solve(RAC_GAINS.Kpp, jacobian[0:3]), atol=1e-12)
    assert np.allclose(gain[6:9], -np.linalg.solve(RAC_GAINS.Kpo, jacobian[3:6]), atol=1e-12)
    assert np.allclose(gain[9:12], 0.0, atol=1e-12)
    for system in (rmrc, rac):
        wn, zeta, poles = control.damp(system, doprint=False)
        assert np.allclose(wn, np.abs(poles))
        assert np.allclose(zeta, -poles.real / np.abs(poles))
        assert np.all(zeta > 0)  # E1 is asymptotically stable
    response = control.step_response(rmrc, T=np.linspace(0, 2, 201), input=0)
    assert response.outputs.shape[0] == 12


def test_signals_are_named_and_bad_input_is_named():
    chain = load_arm("puma560")
    system = linearize(RMRC_GAINS, chain.jacobian(chain.named_pose("qn")),
                       joint_names=chain.joint_names)  # fmt: skip
    assert system.state_labels[:6] == [
        "p_err_x", "p_err_y", "p_err_z", "eps_err_x", "eps_err_y", "eps_err_z",
    ]  # fmt: skip
    assert system.state_labels[6] == f"v_err_{chain.joint_names[0]}"
    assert system.input_labels[0] == f"d_{chain.joint_names[0]}"
    assert system.output_labels == system.state_labels
    with pytest.raises(ModelError, match=r"equilibrium: expected one of \['E1', 'E2'\], found"):
        linearize(RMRC_GAINS, np.zeros((6, 6)), equilibrium="E3")
    with pytest.raises(ShapeError, match=r"jacobian: expected shape \(6, 6\), found \(6, 7\)"):
        linearize(RMRC_GAINS, np.zeros((6, 7)))
    with pytest.raises(ShapeError, match=r"w_d: expected a finite vector of shape \(3,\)"):
        linearize(RAC_GAINS, np.zeros((6, 7)), w_d=[1.0, 2.0])


def test_linearize_is_pure_numpy():
    code = (
        "import sys, qverify.linearize\n"
        "print(sorted(m for m in sys.modules if m.startswith('pydrake')))\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"
