"""The ``e2_unstable`` verdict itself (tracker issue 22), not only its eigenvalues: pass on
the examples, a planted sign flip of the instability (E2's linearisation replaced by E1's)
is not a pass, a linearisation that disagrees with the closed form is not a pass, and an
orientation task reports E1's real part from its own gains (``-λm(Ko)/2``), never from the
unused ``Kp``.

Closed forms written here from MATH.md ("Instability of E2"), not taken from the code:
RMRC (57) at ``eta~ = s``: ``eps~`` block ``-s/2 Ko + S(w_d)``, ``p~`` block ``-Kp``, ``v~``
block ``-Kv``; RAC (62) with ``w_d = 0``: ``λ^2 + kv λ - s λ(Kpo)/2 = 0`` (``s = -1`` at E2).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from qverify.proofs import instability
from qverify.proofs.instability import check_e2_unstable_rac, check_e2_unstable_rmrc
from qverify.proofs.status import Status

from qverify.config import load_config
from qverify.errors import ModelError
from qverify.gains import RmrcGains, build_gains
from qverify.linearize import linearize
from qverify.quaternion import skew

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _example(name: str):
    config = load_config(EXAMPLES / name)
    gains = build_gains(config.controller, config.task, config.gains, config.chain.dof)
    q0 = config.chain.check_q(config.start_q, "start_q")
    return config, gains, config.chain.jacobian(q0)


def _lowest(matrix: np.ndarray) -> float:
    return float(np.linalg.eigvalsh(matrix)[0])


def _e2_as_e1(original):
    """The planted fault: the linearisation asked for at E2 (sign -1) is E1's."""

    sign_index = 4 if original is instability.rmrc_linearization else 2

    def planted(*args, **kwargs):
        args = list(args)
        if args[sign_index] < 0:
            args[sign_index] = -args[sign_index]
        return original(*args, **kwargs)

    return planted


def test_orientation_task_uses_ko_not_the_unused_kp():
    config, gains, jacobian = _example("spherical_wrist.yaml")
    assert config.task == "orientation"
    j_p, j_o = jacobian[:3], jacobian[3:]
    check, certificate = check_e2_unstable_rmrc(gains, j_p, j_o, np.zeros(3), task="orientation")
    assert check.status is Status.PASS, check.reason
    # E1 of the orientation loop: eigenvalues -λ(Ko)/2 and -λ(Kv); p~ is not a state.
    ko_half, kv = 0.5 * np.linalg.eigvalsh(gains.Ko), np.linalg.eigvalsh(gains.Kv)
    e1 = float(np.max(np.concatenate([-ko_half, -kv])))
    assert e1 == pytest.approx(-6.0)  # Ko = 12, Kv = 30 in the example
    assert check.details["e1_max_real_eigenvalue"] == pytest.approx(e1, abs=1e-9)
    assert check.details["states"] == 3 + config.chain.dof
    # E2: the eps~ block 1/2 Ko (w_d = 0) has all three eigenvalues at +λ(Ko)/2.
    unstable = np.sort(np.real(check.details["e2_unstable_eigenvalues"]))
    assert np.allclose(unstable, np.sort(ko_half), atol=1e-9)
    a_e2 = instability.rmrc_linearization(gains, j_p, j_o, np.zeros(3), -1.0, "orientation")
    assert np.linalg.eigvalsh(certificate.p.T @ a_e2 + a_e2.T @ certificate.p)[0] > 0
    # Kp is never read: a thousandfold Kp changes nothing.
    stiff = RmrcGains(1e3 * np.eye(3), gains.Ko, gains.Kv)
    other, _ = check_e2_unstable_rmrc(stiff, j_p, j_o, np.zeros(3), task="orientation")
    assert other.details["e1_max_real_eigenvalue"] == check.details["e1_max_real_eigenvalue"]
    # The default (pose) keeps its old meaning, where Kp = 1 is the slowest E1 mode.
    pose, _ = check_e2_unstable_rmrc(gains, j_p, j_o, np.zeros(3))
    assert pose.details["e1_max_real_eigenvalue"] == pytest.approx(
        -min(_lowest(gains.Kp), ko_half[0], kv[0]), abs=1e-9
    )


def test_rmrc_pose_passes_and_a_planted_sign_flip_does_not(monkeypatch):
    config, gains, jacobian = _example("puma560_rmrc.yaml")
    w_d = np.array([0.0, 0.0, 0.4])
    check, _ = check_e2_unstable_rmrc(gains, jacobian[:3], jacobian[3:], w_d, task=config.task)
    assert check.status is Status.PASS, check.reason
    expected = np.linalg.eigvals(0.5 * gains.Ko + skew(w_d))
    assert np.min(np.real(check.details["e2_unstable_eigenvalues"])) == pytest.approx(
        np.min(expected.real), abs=1e-9
    )
    monkeypatch.setattr(
        instability, "rmrc_linearization", _e2_as_e1(instability.rmrc_linearization)
    )
    flipped, certificate = check_e2_unstable_rmrc(
        gains, jacobian[:3], jacobian[3:], w_d, task=config.task
    )
    assert flipped.status is Status.FAIL, flipped.reason
    assert flipped.details["e2_max_real_eigenvalue"] < 0


def test_orientation_task_sign_flip_is_not_a_pass(monkeypatch):
    _, gains, jacobian = _example("spherical_wrist.yaml")
    monkeypatch.setattr(
        instability, "rmrc_linearization", _e2_as_e1(instability.rmrc_linearization)
    )
    check, _ = check_e2_unstable_rmrc(
        gains, jacobian[:3], jacobian[3:], np.zeros(3), task="orientation"
    )
    assert check.status is Status.FAIL
    assert check.details["e2_max_real_eigenvalue"] == pytest.approx(-6.0, abs=1e-9)


def test_a_linearisation_that_disagrees_with_the_closed_form_is_not_a_pass(monkeypatch):
    """Unstable, but with Ko/4 in place of Ko/2: the count and real parts disagree with
    ``1/2 λm(Ko)``, so the check refuses to pass."""
    _, gains, jacobian = _example("puma560_rmrc.yaml")
    original = instability.rmrc_linearization

    def halved(gains_, j_p, j_o, w_d, sign, task="pose"):
        a = original(gains_, j_p, j_o, w_d, sign, task)
        if sign < 0:
            a[3:6, 3:6] = 0.25 * gains_.Ko
        return a

    monkeypatch.setattr(instability, "rmrc_linearization", halved)
    check, _ = check_e2_unstable_rmrc(gains, jacobian[:3], jacobian[3:], np.zeros(3))
    assert check.status is Status.INCONCLUSIVE
    assert "closed form" in check.reason


def test_rac_passes_with_the_quadratic_roots_and_a_planted_sign_flip_does_not(monkeypatch):
    config, gains, jacobian = _example("puma560_rac.yaml")
    check, _ = check_e2_unstable_rac(gains, np.zeros(3), task=config.task, jacobian=jacobian)
    assert check.status is Status.PASS, check.reason
    kv = gains.kv
    roots = [(-kv + np.sqrt(kv**2 + 2.0 * k)) / 2.0 for k in np.linalg.eigvalsh(gains.Kpo)]
    assert np.allclose(np.sort(np.real(check.details["e2_unstable_eigenvalues"])), np.sort(roots))
    # E1 (s = +1): λ^2 + kv λ + λ(Kpo)/2 = 0, slowest root real part.
    e1 = max(np.max(np.roots([1.0, kv, 0.5 * k]).real) for k in np.linalg.eigvalsh(gains.Kpo))
    assert check.details["e1_max_real_eigenvalue"] == pytest.approx(e1, abs=1e-9)
    monkeypatch.setattr(instability, "rac_linearization", _e2_as_e1(instability.rac_linearization))
    flipped, _ = check_e2_unstable_rac(gains, np.zeros(3), task=config.task)
    assert flipped.status is Status.FAIL


def test_position_task_has_no_e2():
    _, gains, jacobian = _example("puma560_rmrc.yaml")
    check, certificate = check_e2_unstable_rmrc(
        gains, jacobian[:3], jacobian[3:], np.zeros(3), task="position"
    )
    assert check.status is Status.NOT_APPLICABLE and certificate is None
    _, rac, _ = _example("puma560_rac.yaml")
    check, _ = check_e2_unstable_rac(rac, np.zeros(3), task="position")
    assert check.status is Status.NOT_APPLICABLE
    with pytest.raises(ModelError, match="task"):
        check_e2_unstable_rmrc(gains, jacobian[:3], jacobian[3:], np.zeros(3), task="wrist")


def test_linearize_orientation_task_keeps_only_its_loop():
    config, gains, jacobian = _example("spherical_wrist.yaml")
    n = config.chain.dof
    system = linearize(gains, jacobian, equilibrium="E1", task="orientation")
    assert system.nstates == 3 + n
    assert [name for name in system.state_labels if name.startswith("p_err")] == []
    # A built here from (57) on (eps~, v~) at E1 with w_d = 0.
    a = np.zeros((3 + n, 3 + n))
    a[:3, :3], a[:3, 3:], a[3:, 3:] = -0.5 * gains.Ko, 0.5 * jacobian[3:], -gains.Kv
    assert np.allclose(system.A, a)
    assert np.max(system.poles().real) == pytest.approx(-6.0, abs=1e-9)
    e2 = linearize(gains, jacobian, equilibrium="E2", task="orientation")
    assert np.allclose(np.sort(e2.poles().real)[-3:], 0.5 * np.linalg.eigvalsh(gains.Ko))
    with pytest.raises(ModelError, match="position task"):
        linearize(gains, jacobian, equilibrium="E2", task="position")


def test_the_gate_reports_the_orientation_tasks_own_e1_rate():
    """Through the proof suite: E1's real part on the spherical wrist is −λ(Ko)/2 from the
    example's own gains, never the unused Kp's."""
    from qverify.proofs.suite import ProofInputs, prove

    config = load_config(Path(__file__).parents[1] / "examples" / "spherical_wrist.yaml")
    gains = build_gains(config.controller, config.task, config.gains, config.chain.dof)
    report = prove(ProofInputs(
        config.chain, config.controller, config.gains, config.trajectory, config.start_q,
        task=config.task, control_rate_hz=config.requirements.control_rate_hz,
    ))
    e2 = report.check("e2_unstable")
    assert e2.status is Status.PASS
    expected = -0.5 * float(np.linalg.eigvalsh(gains.Ko)[0])
    assert e2.details["e1_max_real_eigenvalue"] == pytest.approx(expected, rel=1e-9)
