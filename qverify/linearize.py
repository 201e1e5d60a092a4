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
from dataclasses import dataclass

import control
import numpy as np
from numpy.typing import ArrayLike

from qverify.errors import ModelError, ShapeError
from qverify.gains import RacGains, RmrcGains
from qverify.kinematics import task_rows
from qverify.proofs.instability import rac_linearization, rmrc_linearization, rmrc_task_states

__all__ = [
    "EQUILIBRIA",
    "ArmLoop",
    "arm_loop",
    "linearize",
    "linearize_arm",
    "lowest_stable_rate",
    "sampled_closed_loop_poles",
]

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


# ============================================================== the loop as it runs on the arm
def _law_torque(chain_model, dynamics_model, gains, rows, desired, q, q_dot, lift_sign,
                null_damping):  # fmt: skip
    """The torque the controller commands at ``(q, q_dot)``: RMRC (50), (52)-(54) or RAC (60)
    of Campa & Camarillo (2008), computed torque ``M̂ a + Ĉ q_dot + ĝ`` on the model."""
    from qverify.control_laws import rac_control, rmrc_control

    sample = chain_model.kinematics_at(q, q_dot)
    if isinstance(gains, RmrcGains):
        acceleration = rmrc_control(sample, q_dot, desired, gains, rows, lift_sign).acceleration
    else:
        acceleration = rac_control(sample, q_dot, desired, gains, rows, lift_sign,
                                   null_damping=null_damping).acceleration  # fmt: skip
    return dynamics_model.inverse_dynamics(q, q_dot, acceleration)


@dataclass(frozen=True)
class ArmLoop:
    """The arm's closed loop linearised at rest at E1: ``δx = (δq, δq_dot)`` about the
    equilibrium ``q_equilibrium`` (shifted from ``q`` by a model mismatch), plant
    ``δx' = A_plant δx + B_plant δτ``, law ``δτ = K δx``, ``M`` the plant's mass matrix there."""

    a_plant: np.ndarray
    b_plant: np.ndarray
    feedback: np.ndarray
    q_equilibrium: np.ndarray
    mass: np.ndarray
    joint_names: tuple[str, ...]


def _jacobian_fd(function, x: np.ndarray, step: float = 1e-6) -> np.ndarray:
    """Central finite differences, columns scaled to ``x``'s magnitude (error ~ step²)."""
    columns = []
    for k in range(x.size):
        h = step * max(1.0, abs(x[k]))
        e = np.zeros(x.size)
        e[k] = h
        columns.append((function(x + e) - function(x - e)) / (2.0 * h))
    return np.column_stack(columns)


def arm_loop(
    chain,
    gains: RmrcGains | RacGains,
    q: ArrayLike,
    *,
    task: str = "pose",
    controller_chain=None,
    payload_scale: float | None = None,
    lift_sign: float = 1.0,
    null_damping: ArrayLike | None = None,
) -> ArmLoop:
    """Linearise plant and law of ``chain`` at rest at the desired pose ``FK(q)`` (E1).

    The plant is the arm's full dynamics (38) with reflected rotor inertia; the controller
    computes its torque on ``controller_chain`` (default: ``chain``, or
    ``chain.with_payload_scale(payload_scale)``, as ``controller_model.payload_scale`` in a
    gains.yaml). With a mismatch the arm comes to rest where the commanded torque balances the
    true gravity, ``τ(q_e, 0) = g(q_e)`` (solved by Newton from ``q``); the linearisation is
    about that equilibrium. Derivatives: the plant's torque input exactly (``M^{-1}``), the
    rest by central differences of the laws and of the compiled inverse dynamics.
    """
    from qverify.control_laws import DesiredSample
    from qverify.kernels.dynamics import compiled_dynamics

    if payload_scale is not None and controller_chain is not None:
        raise ModelError("payload_scale: give it or controller_chain, not both")
    q = chain.check_q(q, "q")
    rows = task_rows(task)
    model = controller_chain if controller_chain is not None else (
        chain.with_payload_scale(payload_scale) if payload_scale is not None else chain
    )
    plant, controller = compiled_dynamics(chain), compiled_dynamics(model)
    p, xi = chain.forward_kinematics(q)
    zero3 = np.zeros(3)
    desired = DesiredSample(p, zero3, zero3, xi, zero3, zero3)
    kd = None if null_damping is None else np.asarray(null_damping, dtype=float)
    n = chain.dof
    rest = np.zeros(n)

    def law(x):
        return _law_torque(model, controller, gains, rows, desired, x[:n], x[n:], lift_sign, kd)

    def residual(q_e):  # the plant's acceleration at rest under the law
        return law(np.concatenate([q_e, rest])) - plant.inverse_dynamics(q_e, rest, rest)

    q_e = q.copy()
    for _ in range(20):
        r = residual(q_e)
        if np.max(np.abs(r)) < 1e-11 * max(1.0, float(np.max(np.abs(plant.mass_matrix(q_e))))):
            break
        q_e = q_e - np.linalg.lstsq(_jacobian_fd(residual, q_e), r, rcond=None)[0]
    else:
        raise ModelError(
            f"controller model: no rest equilibrium near q = {np.round(q, 4).tolist()} "
            f"(residual torque {np.max(np.abs(residual(q_e))):.3g} N m)"
        )
    x_e = np.concatenate([q_e, rest])
    tau_e = law(x_e)
    mass = plant.mass_matrix(q_e)

    def acceleration(x):  # M(q)^-1 (τ_e - C q_dot - g)
        return np.linalg.solve(plant.mass_matrix(x[:n]),
                               tau_e - plant.inverse_dynamics(x[:n], x[n:], rest))  # fmt: skip

    a_plant = np.zeros((2 * n, 2 * n))
    a_plant[:n, n:] = np.eye(n)
    a_plant[n:] = _jacobian_fd(acceleration, x_e)
    b_plant = np.vstack([np.zeros((n, n)), np.linalg.inv(mass)])
    return ArmLoop(a_plant, b_plant, _jacobian_fd(law, x_e), q_e, mass,
                   tuple(chain.joint_names))  # fmt: skip


def _delayed_loop(loop: ArmLoop, period: float, delay_samples: int):
    """Discrete closed loop with the torque held over each period (ZOH) and applied
    ``delay_samples`` periods after the sample it was computed from:
    ``x_{k+1} = Φ x_k + Γ τ_{k-d}``, ``τ_k = K x_k``. State ``(x_k, τ_{k-1}, ..., τ_{k-d})``.
    Returns ``(A, Γ_aug)`` (``Γ_aug`` feeds a held external torque into the plant states)."""
    from qverify.lti import zoh

    if not (isinstance(delay_samples, (int, np.integer)) and delay_samples >= 0):
        raise ModelError(f"delay_samples: expected an integer >= 0, found {delay_samples!r}")
    if not (np.isfinite(period) and period > 0):
        raise ModelError(f"period: expected a positive number of seconds, found {period}")
    phi, gamma = zoh(loop.a_plant, loop.b_plant, period)
    size, n = phi.shape[0], gamma.shape[1]
    d = int(delay_samples)
    if d == 0:
        return phi + gamma @ loop.feedback, gamma
    total = size + d * n
    a = np.zeros((total, total))
    a[:size, :size] = phi
    a[:size, size + (d - 1) * n:] = gamma  # the oldest held torque drives the plant
    a[size:size + n, :size] = loop.feedback  # τ_k = K x_k enters the buffer
    for k in range(1, d):  # shift the buffer
        a[size + k * n:size + (k + 1) * n, size + (k - 1) * n:size + k * n] = np.eye(n)
    g = np.zeros((total, n))
    g[:size] = gamma
    return a, g


def linearize_arm(
    chain,
    gains: RmrcGains | RacGains,
    q: ArrayLike,
    *,
    task: str = "pose",
    controller_chain=None,
    payload_scale: float | None = None,
    control_rate_hz: float | None = None,
    delay_samples: int = 0,
    name: str | None = None,
) -> control.StateSpace:
    """The whole loop as it runs on the arm, linearised at rest at E1, as a named
    ``control.StateSpace``: plant (38) included, the law on the controller's model
    (``payload_scale`` or ``controller_chain``), and for ``control_rate_hz`` the sampled loop
    (torque held over each period, applied ``delay_samples`` periods late; ``dt = 1/rate``).

    States ``q_<joint>``, ``q_dot_<joint>`` (deviations from the equilibrium, see
    :func:`arm_loop`), then for a delay the held torques ``tau_prev<k>_<joint>``; inputs
    ``tau_ext_<joint>`` (an external joint torque, N m, held like the command in the sampled
    loop); outputs the states. At the ideal model its continuous poles are the reduced error
    dynamics' (those of :func:`linearize`, for the task's rows) and, on a redundant arm, the
    self-motion modes.
    """
    loop = arm_loop(chain, gains, q, task=task, controller_chain=controller_chain,
                    payload_scale=payload_scale)  # fmt: skip
    n = chain.dof
    names = list(loop.joint_names)
    states = [f"q_{j}" for j in names] + [f"q_dot_{j}" for j in names]
    kind = "rmrc" if isinstance(gains, RmrcGains) else "rac"
    label = name or f"{chain.name}_{kind}_{task}_arm_loop_E1"
    if control_rate_hz is None:
        if delay_samples:
            raise ModelError("delay_samples: a computation delay needs control_rate_hz")
        a, b, dt = loop.a_plant + loop.b_plant @ loop.feedback, loop.b_plant, 0
    else:
        a, b = _delayed_loop(loop, 1.0 / control_rate_hz, delay_samples)
        states += [f"tau_prev{k + 1}_{j}" for k in range(delay_samples) for j in names]
        dt = 1.0 / control_rate_hz
        label = name or f"{label}_{control_rate_hz:g}Hz_delay{delay_samples}"
    size = a.shape[0]
    return control.ss(a, b, np.eye(size), np.zeros((size, n)), dt, states=states,
                      inputs=[f"tau_ext_{j}" for j in names], outputs=list(states),
                      name=label)  # fmt: skip


def sampled_closed_loop_poles(
    chain, gains, q, control_rate_hz: float, *, task: str = "pose", controller_chain=None,
    payload_scale: float | None = None, delay_samples: int = 1, loop: ArmLoop | None = None,
) -> np.ndarray:  # fmt: skip
    """Poles (z-plane) of the sampled arm loop of :func:`linearize_arm` at ``control_rate_hz``
    with a computation delay of ``delay_samples`` periods. Pass ``loop`` (:func:`arm_loop`) to
    reuse one linearisation across rates."""
    if loop is None:
        loop = arm_loop(chain, gains, q, task=task, controller_chain=controller_chain,
                        payload_scale=payload_scale)  # fmt: skip
    a, _ = _delayed_loop(loop, 1.0 / control_rate_hz, delay_samples)
    return np.linalg.eigvals(a)


def lowest_stable_rate(
    chain, gains, q, *, task: str = "pose", controller_chain=None,
    payload_scale: float | None = None, delay_samples: int = 1, low_hz: float = 1.0,
    high_hz: float = 1e5, relative_tolerance: float = 1e-3, margin: float = 0.0,
) -> float:  # fmt: skip
    """The lowest control rate (Hz) at which every pole of the sampled arm loop lies within
    radius ``1 - margin``, by bisection in log-rate between ``low_hz`` and ``high_hz``
    (assumes the loop stays stable above it, as it does for a stable continuous loop).

    Self-motion position modes of a redundant arm sit at ``z = 1`` at every rate (no law acts
    on them); they are left out (the eigenvalues within 1e-9 of 1). Returns ``inf`` when the
    loop is unstable at ``high_hz``, ``low_hz`` when it is stable there already.
    """
    loop = arm_loop(chain, gains, q, task=task, controller_chain=controller_chain,
                    payload_scale=payload_scale)  # fmt: skip

    def stable(rate):
        poles = sampled_closed_loop_poles(chain, gains, q, rate, delay_samples=delay_samples,
                                          loop=loop)  # fmt: skip
        judged = poles[np.abs(poles - 1.0) > 1e-9]
        return bool(np.all(np.abs(judged) < 1.0 - margin))

    if not stable(high_hz):
        return np.inf
    if stable(low_hz):
        return low_hz
    lo, hi = np.log(low_hz), np.log(high_hz)
    while hi - lo > relative_tolerance:
        middle = 0.5 * (lo + hi)
        lo, hi = (lo, middle) if stable(np.exp(middle)) else (middle, hi)
    return float(np.exp(hi))
