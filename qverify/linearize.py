"""The closed loop linearised at E1 or E2, as a python-control ``StateSpace``.

Pure numpy and python-control (no pydrake). The state is the error, in the tangent coordinates
of S^3 at the equilibrium: ``eps~`` stands for the quaternion error, with
``eta~ = s sqrt(1 - |eps~|^2)`` and ``s = +1`` at E1, ``-1`` at E2 (Section 5 of Campa &
Camarillo (2008); corrected equations in MATH.md). ``J = [J_p; J_o]`` (6 × n, paper row order)
and ``w_d`` (base frame) are frozen at the instant of interest, so the model is the local,
time-frozen linearisation at one configuration of the path.

* RMRC, closed loop (57): state ``x = (p~, eps~, v~)`` (6 + n),
  ``A = [[-Kp, 0, J_p], [0, -s/2 Ko + S(w_d), s/2 J_o], [0, 0, -Kv]]``
  (:func:`qverify.proofs.instability.rmrc_linearization`).
* RAC, closed loops (61) and (62): state ``x = (p~, p~_dot, eps~, w~)`` (12),
  ``A = [[0, I, 0, 0], [-Kpp, -Kvp, 0, 0], [0, 0, S(w_d), s/2 I], [0, 0, -Kpo, -kv I]]``
  (orientation block: :func:`qverify.proofs.instability.rac_linearization`).

Input: a joint-acceleration disturbance ``d`` (n), ``q_ddot = a + d`` (for example
``d = M(q)^{-1} tau_ext``, or an inverse-dynamics model error). For the RMRC it enters as
``v~' = -Kv v~ - d`` (from (53)); for the RAC as ``p~'' = ... - J_p d`` and ``w~' = ... - J_o d``.
Outputs: the whole error state (``C = I``, ``D = 0``). Signals are named, so
``control.damp``, ``step_response``, ``bode`` and ``forced_response`` label them.

A reduced task (``task="orientation"`` or ``"position"``) has only the states of the loop it
closes: the RMRC ``(eps~, v~)`` or ``(p~, v~)``, the RAC ``(eps~, w~)`` or ``(p~, p~_dot)``. The
blocks of ``A`` are uncoupled, so this is the exact restriction, and the gains of the rows
the task does not control never enter. A position task has no E2.
"""

from __future__ import annotations

from collections.abc import Sequence

import control
import numpy as np
from numpy.typing import ArrayLike

from qverify.errors import ModelError, ShapeError
from qverify.gains import RacGains, RmrcGains
from qverify.kinematics import task_rows
from qverify.proofs.instability import rac_linearization, rmrc_linearization, rmrc_task_states

__all__ = ["EQUILIBRIA", "linearize"]

EQUILIBRIA = {"E1": 1.0, "E2": -1.0}
_AXES = ("x", "y", "z")


def _check_jacobian(jacobian: ArrayLike, dof: int | None) -> np.ndarray:
    jacobian = np.asarray(jacobian, dtype=float)
    wrong_columns = dof is not None and jacobian.ndim == 2 and jacobian.shape[1] != dof
    if jacobian.ndim != 2 or jacobian.shape[0] != 6 or wrong_columns:
        expected = f"(6, {dof})" if dof is not None else "(6, n)"
        raise ShapeError(f"jacobian: expected shape {expected}, found {jacobian.shape}")
    if not np.all(np.isfinite(jacobian)):
        raise ShapeError("jacobian: expected finite entries, found nan or inf")
    return jacobian


def linearize(
    gains: RmrcGains | RacGains,
    jacobian: ArrayLike,
    *,
    w_d: ArrayLike = (0.0, 0.0, 0.0),
    equilibrium: str = "E1",
    joint_names: Sequence[str] | None = None,
    name: str | None = None,
    task: str = "pose",
) -> control.StateSpace:
    """The closed loop of the controller ``gains`` belong to, linearised at ``equilibrium``.

    ``jacobian`` is ``J = [J_p; J_o]`` (6 × n) at the configuration of interest (for a chain,
    ``chain.jacobian(q)``), ``w_d`` the desired angular velocity there (rad/s, base frame).
    Returns a ``control.StateSpace`` with named states, inputs ``d_<joint>`` (joint
    acceleration disturbance, rad/s^2) and outputs equal to the states; see the module
    docstring for the matrices. The poles are those of
    :mod:`qverify.proofs.instability`: stable at E1, and at E2 the RMRC has three in the right
    half plane (real parts ``>= λm(Ko)/2``) and the RAC a saddle. ``task`` (``pose``,
    ``position`` or ``orientation``) keeps the states of the loop that task closes.
    """
    if equilibrium not in EQUILIBRIA:
        raise ModelError(f"equilibrium: expected one of {list(EQUILIBRIA)}, found {equilibrium!r}")
    task_rows(task)  # ModelError naming ``task``
    if task == "position" and equilibrium == "E2":
        raise ModelError(
            "equilibrium: 'E2' has no meaning for a position task (it does not control "
            "orientation); use 'E1'"
        )
    sign = EQUILIBRIA[equilibrium]
    w_d = np.asarray(w_d, dtype=float)
    if w_d.shape != (3,) or not np.all(np.isfinite(w_d)):
        raise ShapeError(f"w_d: expected a finite vector of shape (3,), found {w_d.shape}")
    if isinstance(gains, RmrcGains):
        jacobian = _check_jacobian(jacobian, gains.dof)
        kind = "rmrc"
    elif isinstance(gains, RacGains):
        jacobian = _check_jacobian(jacobian, None)
        kind = "rac"
    else:
        raise ModelError(f"gains: expected RmrcGains or RacGains, found {type(gains).__name__}")
    n = jacobian.shape[1]
    joint_names = [f"q{i}" for i in range(n)] if joint_names is None else list(joint_names)
    if len(joint_names) != n:
        raise ShapeError(f"joint_names: expected {n} names, found {len(joint_names)}")
    j_p, j_o = jacobian[0:3], jacobian[3:6]
    if kind == "rmrc":
        a = rmrc_linearization(gains, j_p, j_o, w_d, sign)  # (57) at eta~ = s
        b = np.zeros((6 + n, n))
        b[6:, :] = -np.eye(n)  # v~' = -Kv v~ - d
        states = (
            [f"p_err_{axis}" for axis in _AXES]
            + [f"eps_err_{axis}" for axis in _AXES]
            + [f"v_err_{joint}" for joint in joint_names]
        )
    else:
        a = np.zeros((12, 12))
        a[0:3, 3:6] = np.eye(3)  # (61): p~'' + Kvp p~' + Kpp p~ = 0
        a[3:6, 0:3] = -gains.Kpp
        a[3:6, 3:6] = -gains.Kvp
        a[6:12, 6:12] = rac_linearization(gains, w_d, sign)  # (62) with (47) at eta~ = s
        b = np.zeros((12, n))
        b[3:6] = -j_p
        b[9:12] = -j_o
        states = (
            [f"p_err_{axis}" for axis in _AXES]
            + [f"p_err_dot_{axis}" for axis in _AXES]
            + [f"eps_err_{axis}" for axis in _AXES]
            + [f"w_err_{axis}" for axis in _AXES]
        )
    if task != "pose":
        # Keep the controlled loop's states; the dropped block feeds none of them.
        if kind == "rmrc":
            keep = rmrc_task_states(task, n)
        else:
            keep = np.arange(0, 6) if task == "position" else np.arange(6, 12)
        a, b = a[np.ix_(keep, keep)], b[keep]
        states = [states[i] for i in keep]
    size = a.shape[0]
    return control.ss(
        a,
        b,
        np.eye(size),
        np.zeros((size, n)),
        states=states,
        inputs=[f"d_{joint}" for joint in joint_names],
        outputs=list(states),
        name=name
        or (
            f"{kind}_closed_loop_{equilibrium}"
            if task == "pose"
            else f"{kind}_{task}_closed_loop_{equilibrium}"
        ),
    )
