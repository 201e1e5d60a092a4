"""The paper's task-space controllers as Drake LeafSystems, built the way Drake's
``InverseDynamicsController`` is: from a ``MultibodyPlant`` (here with an end-effector frame).

* :class:`RmrcController` — quaternion RMRC (50) with its inverse-dynamics velocity loop
  (52)-(54), Fig. 4 and Fig. 6 of Campa & Camarillo (2008), as one system.
* :class:`RacController` — resolved acceleration control (60), Fig. 7.

Construction: ``RmrcController(plant, gains, end_effector_frame)`` with the user's finalized
``MultibodyPlant`` (the controller's model, as for Drake's controllers): the chain is derived
from the plant (or given as ``chain=``) and checked against the plant's own kinematics by
:func:`~qverify.systems.plant.arm_plant_from_plant`. The older form
``RmrcController(arm_plant, gains)`` with an :class:`~qverify.systems.plant.ArmPlant` still works.

Ports (Drake names): inputs ``estimated_state = [q; q_dot]`` and ``desired_state`` (the
19-vector of :mod:`qverify.systems.trajectory_source`); outputs ``generalized_force`` (the
joint torques, in the plant's velocity order) and ``errors``. Accessors follow Drake:
``get_input_port_estimated_state()``, ``get_input_port_desired_state()``,
``get_output_port_control()`` (= ``get_output_port_generalized_force()``) and
``get_output_port_errors()``.

Each evaluation makes one call to the compiled law
(:func:`qverify.kernels.control.controller_output_into`: continuous-lift kinematics, ``J``,
exact ``J_dot`` and the law, into a preallocated buffer) and one call to Drake's
``CalcInverseDynamics`` (RNEA with preallocated ``MultibodyForces``): ``tau = M a + C q_dot +
g`` (38). The numpy reference of the law is :mod:`qverify.control_laws`.

Orientation lift: ``continuous`` (the paper's controller) or ``hybrid`` (the hysteresis switch
of Mayhew, Sanfelice & Teel, "Quaternion-based hybrid control for robust global attitude
tracking", IEEE TAC 56(11), 2011): a discrete state ``h ∈ {±1}`` with ``h -> -h`` when
``h eta~ <= -delta``; the laws then use ``h eps~``.

Time: with ``control_period=None`` the controller is continuous-time (the hybrid switch is
checked at every integrator step). With a period ``T`` it is sampled-data: the torque is
computed at ``t_k = k T`` and held (zero-order hold), as on a real robot at 250 Hz to 1 kHz. An
initialization event computes the first held torque when the simulator initializes, so the
output is right from ``t = 0`` without further calls.

Scalar types (Drake's ``TemplateSystem``): ``RmrcController_[T]`` and ``RacController_[T]``
for ``T`` in ``float``, ``AutoDiffXd``, ``Expression``; ``RmrcController`` is
``RmrcController_[None]`` (double). ``ToAutoDiffXd()`` and ``ToSymbolic()`` work on the
continuous-time controllers, so ``pydrake.systems.primitives.Linearize`` of a controller, or of
a whole plant + source + controller diagram, works. The double system keeps the compiled
kernel; other scalars run the scalar-generic reference law of this module
(:func:`generic_acceleration`, the same equations as :mod:`qverify.control_laws`, on numpy
object arrays) and the model plant converted to that scalar (``MultibodyPlant.ToAutoDiffXd()``
/ ``ToSymbolic()``) for the inverse dynamics. An ``Expression`` controller evaluates states
with constant values (the task solve pivots on values); symbolic variables in ``J`` raise
:class:`~qverify.errors.ModelError` with the reason. A sampled controller is not converted
(its held torque is a discrete state; Drake cannot linearise it beside a continuous plant):
conversion raises ``ModelError`` saying so.

State: the continuous controller with the continuous lift is **stateless**; its ``h`` is a
numeric parameter (``set_initial_state`` sets it). The hybrid lift has the discrete state
``[h]``; a sampled controller the held ``[torque, errors]`` (``h`` last), which it also
outputs, computed by Drake, on the ``held_sample`` port.

Singular ``J``: a non-finite commanded acceleration (the task solve met a zero pivot) raises
:class:`SingularJacobianError` naming ``q`` and ``sigma_min`` of the task rows, instead of
handing NaN torques to the plant.

Start on the other sheet: with the continuous lift, a simulation whose first evaluation finds
``h eta~(0) < 0`` (a desired quaternion of the other sign than the arm's lift: an E2 start)
raises :class:`StartOnOtherSheetError` at ``Simulator.Initialize()``, naming ``eta~(0)``,
``q`` and the fixes; ``check_start=False`` (or ``initial_lift_sign=-1``) starts there on
purpose.

Model mismatch: the controller's model may differ from the simulated plant (pass a different
plant, or an ``ArmPlant`` of another chain); in the ideal case it is a copy of the plant's arm.
"""

from __future__ import annotations

import warnings

import numpy as np
from pydrake.autodiffutils import AutoDiffXd
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import Frame, MultibodyForces, MultibodyForces_
from pydrake.symbolic import Expression
from pydrake.systems.framework import BasicVector, BasicVector_, LeafSystem_, ValueProducer
from pydrake.systems.scalar_conversion import TemplateSystem
from qverify.systems.plant import ArmPlant, arm_plant_from_plant
from qverify.systems.trajectory_source import DESIRED_SIZE

from qverify.control_laws import hybrid_lift_update
from qverify.errors import ModelError
from qverify.gains import RacGains, RmrcGains
from qverify.kernels.control import controller_output_into, controller_pack
from qverify.kinematics import SerialChain, singularity_margin, task_rows

LIFTS = ("continuous", "hybrid")

__all__ = [
    "LIFTS",
    "RacController",
    "RacController_",
    "RmrcController",
    "RmrcController_",
    "SingularJacobianError",
    "StartOnOtherSheetError",
    "generic_acceleration",
    "generic_kinematics",
]


class SingularJacobianError(ModelError):
    """The task Jacobian is singular at the evaluated configuration: the law has no ``J^+``."""


class StartOnOtherSheetError(ModelError):
    """A continuous-lift run would start with ``h eta~ < 0``: at E2's side, by accident."""


def _singular_error(chain: SerialChain, rows: slice, q, law: str) -> SingularJacobianError:
    q = np.array([_value(x) for x in q], dtype=float)
    jacobian = chain.jacobian(q)[rows]
    return SingularJacobianError(
        f"estimated_state: the task Jacobian of {chain.name!r} is singular at q = "
        f"{np.round(q, 6).tolist()} (sigma_min = {float(singularity_margin(jacobian)):.3g}); "
        f"the {law} needs J^+ there. Keep the path away from the singularity (the gate's "
        "singularity_margin check) or use a redundant task"
    )


def _model_from(plant, end_effector_frame, chain) -> ArmPlant:
    """The controller's model: an ArmPlant as given, or one over a user's MultibodyPlant."""
    if isinstance(plant, ArmPlant):
        if end_effector_frame is not None or chain is not None:
            raise ModelError(
                "end_effector_frame, chain: expected neither with an ArmPlant (it carries its "
                "own chain and tool frame), found "
                f"{end_effector_frame!r}, {None if chain is None else chain.name!r}"
            )
        return plant
    if isinstance(plant, MultibodyPlant):
        if end_effector_frame is None:
            raise ModelError(
                "end_effector_frame: expected a Frame (or frame name) of the plant for a "
                "controller built from a MultibodyPlant, found None"
            )
        if chain is not None and not isinstance(chain, SerialChain):
            raise ModelError(f"chain: expected a SerialChain, found {type(chain).__name__}")
        return arm_plant_from_plant(plant, end_effector_frame, chain)
    raise ModelError(
        f"plant: expected a pydrake MultibodyPlant (or a qverify ArmPlant), found "
        f"{type(plant).__name__}"
    )


# ------------------------------------------------------------ scalar-generic reference law
def _value(x) -> float:
    """The numeric value of a float, AutoDiffXd or constant Expression."""
    if isinstance(x, AutoDiffXd):
        return x.value()
    if isinstance(x, Expression):
        if not x.GetVariables().empty():
            raise ModelError(
                f"estimated_state: the scalar-generic law pivots its task solve on values; "
                f"found the symbolic entry {x} (an Expression controller evaluates states "
                "with constant values; use AutoDiffXd for derivatives)"
            )
        return float(x.Evaluate())
    return float(x)


def _qmul(a, b):
    """Quaternion product (1), wxyz, any scalar type."""
    return [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + b[0] * a[1] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] + b[0] * a[2] + a[3] * b[1] - a[1] * b[3],
        a[0] * b[3] + b[0] * a[3] + a[1] * b[2] - a[2] * b[1],
    ]


def _cross(a, b):
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]],
        dtype=object,
    )


def _qrot(xi, v):
    """``R(xi) v`` (16): ``v + eta t + eps × t`` with ``t = 2 eps × v``."""
    eps = np.array(xi[1:], dtype=object)
    t = 2.0 * _cross(eps, v)
    return np.asarray(v, dtype=object) + xi[0] * t + _cross(eps, t)


def generic_kinematics(chain: SerialChain, q, q_dot):
    """Tool ``p``, continuous-lift ``xi``, ``J = [J_p; J_o]`` (27) and exact ``J_dot`` for any
    scalar type (numpy object arrays): the recursion of
    :meth:`qverify.kinematics.SerialChain.frame_poses` and the closed form of
    :meth:`~qverify.kinematics.SerialChain.jacobian_and_derivative`."""
    n = chain.dof
    p = np.zeros(3, dtype=object)
    xi = [1.0, 0.0, 0.0, 0.0]
    origins, axes = [], []
    for i, joint in enumerate(chain.joints):
        p = p + _qrot(xi, joint.origin_position)
        xi = _qmul(xi, list(joint.origin_quaternion))
        axis = _qrot(xi, joint.axis)
        origins.append(p)
        axes.append(axis)
        if joint.kind == "revolute":
            half = 0.5 * q[i]
            s = np.sin(half)
            xi = _qmul(xi, [np.cos(half), s * joint.axis[0], s * joint.axis[1], s * joint.axis[2]])
        else:
            p = p + axis * q[i]
    p = p + _qrot(xi, chain.tool_position)
    xi = _qmul(xi, list(chain.tool_quaternion))
    revolute = [joint.kind == "revolute" for joint in chain.joints]
    jacobian = np.zeros((6, n), dtype=object)
    for i in range(n):
        if revolute[i]:
            jacobian[:3, i] = _cross(axes[i], p - origins[i])
            jacobian[3:, i] = axes[i]
        else:
            jacobian[:3, i] = axes[i]
    p_dot = jacobian[:3] @ q_dot
    jacobian_dot = np.zeros((6, n), dtype=object)
    omega = np.zeros(3, dtype=object)  # angular velocity of the link carrying joint i's axis
    for i in range(n):
        axis_dot = _cross(omega, axes[i])
        origin_dot = np.zeros(3, dtype=object)
        for j in range(i):
            lever = _cross(axes[j], origins[i] - origins[j]) if revolute[j] else axes[j]
            origin_dot = origin_dot + lever * q_dot[j]
        if revolute[i]:
            jacobian_dot[:3, i] = _cross(axis_dot, p - origins[i]) + _cross(
                axes[i], p_dot - origin_dot
            )
            jacobian_dot[3:, i] = axis_dot
            omega = omega + axes[i] * q_dot[i]
        else:
            jacobian_dot[:3, i] = axis_dot
    return p, np.array(xi, dtype=object), jacobian, jacobian_dot


def _solve(matrix, rhs):
    """``matrix^{-1} rhs`` by Gaussian elimination with partial pivoting on the entries'
    values (any scalar type); ``None`` at a zero pivot."""
    a = np.array(matrix, dtype=object)
    b = np.array(rhs, dtype=object)
    m = a.shape[0]
    for k in range(m):
        pivot = max(range(k, m), key=lambda r: abs(_value(a[r, k])))
        if _value(a[pivot, k]) == 0.0:
            return None
        if pivot != k:
            a[[k, pivot]] = a[[pivot, k]]
            b[[k, pivot]] = b[[pivot, k]]
        for r in range(k + 1, m):
            factor = a[r, k] / a[k, k]
            a[r, k:] = a[r, k:] - factor * a[k, k:]
            b[r] = b[r] - factor * b[k]
    x = np.empty(m, dtype=object)
    for k in range(m - 1, -1, -1):
        x[k] = (b[k] - a[k, k + 1 :] @ x[k + 1 :]) / a[k, k]
    return x


class _Singular(Exception):
    pass


def _task_solve(jacobian, rhs):
    """``J^+ rhs``: ``J^{-1} rhs`` (square) or ``J^T (J J^T)^{-1} rhs``."""
    rows, cols = jacobian.shape
    x = _solve(jacobian if rows == cols else jacobian @ jacobian.T, rhs)
    if x is None:
        raise _Singular
    return x if rows == cols else jacobian.T @ x


def generic_acceleration(controller, x, desired, lift_sign):
    """``(a, errors)`` of the controller's law at state ``x`` for any scalar type: RMRC
    (50), (52)-(54) of Campa & Camarillo (2008) with the redundant-task term, or RAC (60)
    with the self-motion damping, as in :mod:`qverify.control_laws`; ``errors`` without
    ``h``. Raises :class:`SingularJacobianError` at a singular task Jacobian."""
    with np.errstate(invalid="ignore"):  # numpy probes object entries (Expression) as floats
        return _generic_acceleration(controller, x, desired, lift_sign)


def _generic_acceleration(controller, x, desired, lift_sign):
    chain, rows, n = controller.chain, controller.rows, controller.dof
    q, q_dot = np.asarray(x[:n], dtype=object), np.asarray(x[n:], dtype=object)
    d = np.asarray(desired, dtype=object)
    p_d, p_d_dot, p_d_ddot, xi_d, w_d, w_d_dot = d[0:3], d[3:6], d[6:9], d[9:13], d[13:16], d[16:19]
    p, xi, jacobian, jacobian_dot = generic_kinematics(chain, q, q_dot)
    p_err = p_d - p
    eta_err = xi_d[0] * xi[0] + xi_d[1:] @ xi[1:]  # (46)
    eps_err = xi[0] * xi_d[1:] - xi_d[0] * xi[1:] - _cross(xi_d[1:], xi[1:])
    w_err = w_d - jacobian[3:] @ q_dot
    task_jacobian = jacobian[rows]
    gains = controller.gains
    try:
        if isinstance(gains, RmrcGains):
            eps_err_dot = lift_sign * (
                0.5 * (eta_err * w_err + _cross(eps_err, w_err)) - _cross(eps_err, w_d)
            )  # (47)
            u = np.concatenate([p_d_dot + gains.Kp @ p_err, w_d + gains.Ko @ (lift_sign * eps_err)])
            u_dot = np.concatenate(
                [
                    p_d_ddot + gains.Kp @ (p_d_dot - jacobian[:3] @ q_dot),
                    w_d_dot + gains.Ko @ eps_err_dot,
                ]
            )  # (54), corrected
            v_desired = _task_solve(task_jacobian, u[rows])  # (50)
            v_desired_dot = _task_solve(task_jacobian, u_dot[rows] - jacobian_dot[rows] @ v_desired)
            if task_jacobian.shape[0] < n:
                jjt = task_jacobian @ task_jacobian.T
                y = _solve(jjt, u[rows])
                if y is None:
                    raise _Singular
                extra = jacobian_dot[rows].T @ y
                v_desired_dot = (
                    v_desired_dot + extra - _task_solve(task_jacobian, task_jacobian @ extra)
                )
            v_err = v_desired - q_dot  # (53)
            acceleration = v_desired_dot + gains.Kv @ v_err
            errors = [*p_err, eta_err, *eps_err, *v_err]
        else:
            p_err_dot = p_d_dot - jacobian[:3] @ q_dot
            task_acceleration = np.concatenate(
                [
                    p_d_ddot + gains.Kvp @ p_err_dot + gains.Kpp @ p_err,
                    w_d_dot + gains.kv * w_err + gains.Kpo @ (lift_sign * eps_err),
                ]
            )  # (60), corrected
            bias = jacobian_dot @ q_dot
            acceleration = _task_solve(task_jacobian, task_acceleration[rows] - bias[rows])
            if controller.null_damping is not None:
                damping = controller.null_damping @ q_dot
                acceleration = acceleration - (
                    damping - _task_solve(task_jacobian, task_jacobian @ damping)
                )
            errors = [*p_err, *p_err_dot, eta_err, *eps_err, *w_err]
    except _Singular:
        raise _singular_error(chain, rows, q, controller.law_name) from None
    return acceleration, errors


# ------------------------------------------------------------------ the shared machinery
def _vector(T, values) -> BasicVector_:  # noqa: N803
    """A ``BasicVector_[T]`` holding ``values`` (floats)."""
    if T is float:
        return BasicVector(np.array(values, dtype=float))
    return BasicVector_[T](np.array([T(v) for v in values], dtype=object))


class _TaskSpaceController:
    """Shared ports, model evaluation, lift handling and sampling (mixed into
    ``LeafSystem_[T]`` by the templates below)."""

    _T = float
    law_name: str  # "RmrcController" or "RacController"
    error_size: int  # length of the errors port, h included
    _eta_offset: int  # index of eta~ in the errors port

    def _setup(
        self,
        model: ArmPlant,
        gains: RmrcGains | RacGains,
        task: str = "pose",
        lift: str = "continuous",
        hysteresis: float = 0.4,
        control_period: float | None = None,
        initial_lift_sign: float = 1.0,
        check_start: bool = True,
    ) -> None:
        if lift not in LIFTS:
            raise ModelError(f"orientation_lift: expected one of {list(LIFTS)}, found {lift!r}")
        if not 0.0 < hysteresis < 1.0:
            raise ModelError(f"hysteresis: expected a number in (0, 1), found {hysteresis}")
        if control_period is not None and not control_period > 0.0:
            raise ModelError(f"control_period: expected a positive number, found {control_period}")
        if initial_lift_sign not in (1.0, -1.0):
            raise ModelError(f"initial_lift_sign: expected +1 or -1, found {initial_lift_sign}")
        T = self._T  # noqa: N806 (Drake's scalar-type name)
        if T is not float and control_period is not None:
            raise ModelError(
                f"control_period: a sampled controller (control_period = {control_period:g} s) "
                f"has no {T.__name__} form: its held torque is a discrete state, and Drake's "
                "Linearize cannot linearise it beside a continuous plant. Linearise the "
                "continuous controller (control_period=None), or use qverify.linearize / the "
                "gate's sampled_data check for the sampled loop"
            )
        self._options = dict(
            task=task,
            lift=lift,
            hysteresis=hysteresis,
            control_period=control_period,
            initial_lift_sign=initial_lift_sign,
            check_start=check_start,
        )
        self.model = model
        self.chain = model.chain
        self.rows = task_rows(task)
        self.task = task
        self.lift = lift
        self.hysteresis = hysteresis
        self.control_period = control_period
        self.check_start = check_start
        n = self.chain.dof
        self.dof = n
        self._buffer_size = n + self.error_size
        self._eta_index = n + self._eta_offset
        self._state_port = self.DeclareVectorInputPort("estimated_state", n + n)
        self._desired_port = self.DeclareVectorInputPort("desired_state", DESIRED_SIZE)
        size = self._buffer_size
        # h: a numeric parameter for the continuous lift (the continuous controller is
        # stateless); a discrete state [h] for the hybrid lift. Sampled: one discrete group,
        # the held sample [torque, errors] (h last, as on the errors port), also output as
        # it is by Drake itself (the held_sample port: no Python call when it is read).
        self._lift_in_state = lift == "hybrid" or control_period is not None
        self._h_offset = 0  # index of h in the discrete group self._state_index
        if self._lift_in_state:
            if control_period is None:
                self._state_index = self.DeclareDiscreteState(
                    _vector(T, [float(initial_lift_sign)])
                )
            else:
                held = np.zeros(size)
                held[-1] = initial_lift_sign
                self._state_index = self.DeclareDiscreteState(held)
                self._h_offset = size - 1
            lift_ticket = self.all_state_ticket()
        else:
            self._state_index = None
            self._parameter_index = self.DeclareNumericParameter(
                _vector(T, [float(initial_lift_sign)])
            )
            lift_ticket = self.all_parameters_ticket()
        if T is not float:
            self._declare_generic_ports(lift_ticket)
            return
        self._model_context = model.plant.CreateDefaultContext()
        self._forces = MultibodyForces(model.plant)
        self._pack = controller_pack(self.chain, gains, task)
        self._evaluate = self._make_evaluate()
        if control_period is None:
            self._cache = self.DeclareCacheEntry(
                "control",
                ValueProducer(
                    allocate=lambda: AbstractValue.Make(np.zeros(size)),
                    calc=self._make_control_cache(),
                ),
                {self.all_input_ports_ticket(), lift_ticket},
            )
            cache_eval = self._cache.Eval
            self.DeclareVectorOutputPort(
                "generalized_force",
                BasicVector(n),
                lambda context, output: output.SetFromVector(cache_eval(context)[:n]),
                {self.all_input_ports_ticket(), lift_ticket},
            )
            self.DeclareVectorOutputPort(
                "errors",
                BasicVector(self.error_size),
                self._CalcErrors,
                {self.all_input_ports_ticket(), lift_ticket},
            )
            if lift == "hybrid":
                self.DeclarePerStepDiscreteUpdateEvent(self._UpdateLift)
            elif check_start:
                self.DeclareInitializationPublishEvent(self._CheckStart)
        else:
            self._sample = np.zeros(size)  # scratch: [torque, errors] (h last)
            self.DeclarePeriodicDiscreteUpdateEvent(
                control_period, 0.0, self._make_sampled_update()
            )
            # The first held torque is computed when the simulator initializes (with the
            # current h: the hybrid jump is decided by the periodic sample at t = 0).
            self.DeclareInitializationDiscreteUpdateEvent(self._InitializeSampled)
            if lift == "continuous" and check_start:
                self.DeclareInitializationPublishEvent(self._CheckStart)
            ticket = {self.discrete_state_ticket(self._state_index)}
            self.DeclareVectorOutputPort(
                "generalized_force",
                BasicVector(n),
                lambda context, output: output.SetFromVector(
                    context.get_discrete_state(self._state_index).value()[:n]
                ),
                ticket,
            )
            self.DeclareVectorOutputPort(
                "errors",
                BasicVector(self.error_size),
                lambda context, output: output.SetFromVector(
                    context.get_discrete_state(self._state_index).value()[n:]
                ),
                ticket,
            )
            self.DeclareStateOutputPort("held_sample", self._state_index)

    def _copy_from(self, other, converter) -> None:
        """Scalar conversion (``_construct_copy`` of the templates)."""
        if other.control_period is not None:
            raise ModelError(
                f"{other.law_name}: a sampled controller (control_period = "
                f"{other.control_period:g} s) is not scalar-convertible: its held torque is a "
                "discrete state, and Drake's Linearize cannot linearise it beside a "
                "continuous plant. Linearise the continuous controller (control_period=None), "
                "or use qverify.linearize / the gate's sampled_data check for the sampled loop"
            )
        type(self)._construct(self, other.model, other.gains, converter=converter, **other._options)

    # -- the non-double scalars: the reference law on object arrays
    def _declare_generic_ports(self, lift_ticket) -> None:
        T, n = self._T, self.dof  # noqa: N806
        model_plant = self.model.plant
        self._plant_T = model_plant.ToAutoDiffXd() if T is AutoDiffXd else model_plant.ToSymbolic()
        self._model_context = self._plant_T.CreateDefaultContext()
        self._forces = MultibodyForces_[T](self._plant_T)
        tickets = {self.all_input_ports_ticket(), lift_ticket}
        self.DeclareVectorOutputPort(
            "generalized_force",
            n,
            lambda context, output: output.SetFromVector(self._generic(context)[:n]),
            tickets,
        )
        self.DeclareVectorOutputPort(
            "errors",
            self.error_size,
            lambda context, output: output.SetFromVector(self._generic(context)[n:]),
            tickets,
        )
        if self.lift == "hybrid":
            self.DeclarePerStepDiscreteUpdateEvent(self._UpdateLiftGeneric)

    def _lift_sign(self, context):
        if self._lift_in_state:
            return context.get_discrete_state(self._state_index).GetAtIndex(self._h_offset)
        return context.get_numeric_parameter(self._parameter_index).GetAtIndex(0)

    def _generic(self, context) -> np.ndarray:
        """``[torque, errors, h]`` for a non-double scalar."""
        x = self._state_port.Eval(context)
        lift_sign = self._lift_sign(context)
        acceleration, errors = generic_acceleration(
            self, x, self._desired_port.Eval(context), lift_sign
        )
        plant = self._plant_T
        plant.SetPositionsAndVelocities(self._model_context, x)
        plant.CalcForceElementsContribution(self._model_context, self._forces)
        torque = plant.CalcInverseDynamics(
            self._model_context, np.asarray(acceleration), self._forces
        )  # (38)
        return np.array([*torque, *errors, lift_sign], dtype=object)

    def _UpdateLiftGeneric(self, context, discrete_state) -> None:  # noqa: N802
        lift_sign = self._lift_sign(context)
        eta_err = _value(self._generic(context)[self._eta_index])
        discrete_state.get_mutable_vector(self._state_index).SetAtIndex(
            0, self._T(hybrid_lift_update(_value(lift_sign), eta_err, self.hysteresis))
        )

    # -- the double path
    def _make_evaluate(self):
        """``evaluate(context, lift_sign, out)`` fills ``out = [torque, errors, h]`` with one
        compiled-law call and one RNEA call. A closure over prebound callables: this is the
        per-evaluation hot path, so it does no attribute lookups."""
        n = self.dof
        state_eval, desired_eval = self._state_port.Eval, self._desired_port.Eval
        setup, chain_data, revolute, gains3, gn, kv = self._pack
        kernel = controller_output_into
        plant, model_context, forces = self.model.plant, self._model_context, self._forces
        set_state = plant.SetPositionsAndVelocities
        force_elements = plant.CalcForceElementsContribution
        inverse_dynamics = plant.CalcInverseDynamics
        last = n - 1
        chain, rows, law = self.chain, self.rows, self.law_name

        def evaluate(context, lift_sign: float, out: np.ndarray) -> None:
            state = state_eval(context)
            kernel(state, desired_eval(context), lift_sign, setup, chain_data, revolute, gains3,
                   gn, kv, out)  # fmt: skip  (out = [a, errors, h])
            # A zero pivot (J singular) makes the whole solve non-finite: two entries tell.
            probe = out[0] + out[last]
            if probe - probe != 0.0:
                raise _singular_error(chain, rows, state[:n], law)
            set_state(model_context, state)
            force_elements(model_context, forces)
            out[:n] = inverse_dynamics(model_context, out[:n], forces)  # (38)

        return evaluate


    def _make_control_cache(self):
        """The cache's calc: ``h`` read inline (a parameter, or the one discrete group)."""
        evaluate = self._evaluate
        if self._lift_in_state:

            def calc(context, value) -> None:
                lift_sign = context.get_discrete_state_vector().GetAtIndex(0)
                evaluate(context, lift_sign, value.get_mutable_value())

        else:
            index = self._parameter_index

            def calc(context, value) -> None:
                lift_sign = context.get_numeric_parameter(index).GetAtIndex(0)
                evaluate(context, lift_sign, value.get_mutable_value())

        return calc

    def _CalcErrors(self, context, output) -> None:  # noqa: N802
        output.SetFromVector(self._cache.Eval(context)[self.dof :])

    def _CheckStart(self, context) -> None:  # noqa: N802
        """At ``Simulator.Initialize()``: refuse an accidental start with ``h eta~ < 0``."""
        lift_sign = self._lift_sign(context)
        out = np.empty(self._buffer_size)
        self._evaluate(context, lift_sign, out)
        eta_err = float(out[self._eta_index])
        if lift_sign * eta_err < 0.0:
            q = self._state_port.Eval(context)[: self.dof]
            raise StartOnOtherSheetError(
                f"desired_state: the run starts on the other sheet of S^3 (eta~(0) = "
                f"{eta_err:.6g} with h = {lift_sign:+g}, at q = {np.round(q, 6).tolist()}, "
                f"t = {context.get_time():g} s): the desired quaternion has the other sign "
                "from the arm's continuous lift, so the continuous controller would start "
                "near E2 and unwind a full turn. Pass align_with=xi(q0) to "
                "DesiredTrajectorySource (for example controller.chain.forward_kinematics(q0)"
                "[1]); to start there on purpose, build the controller with check_start=False "
                "or initial_lift_sign=-1"
            )

    def _UpdateLift(self, context, discrete_state) -> None:  # noqa: N802
        lift_sign = context.get_discrete_state(self._state_index).GetAtIndex(0)
        eta_err = self._cache.Eval(context)[self._eta_index]
        discrete_state.get_mutable_vector(self._state_index).SetAtIndex(
            0, hybrid_lift_update(lift_sign, eta_err, self.hysteresis)
        )

    def _make_sampled_update(self):
        """The periodic update's callback: ``h`` read from the held sample, one evaluation
        into the preallocated scratch, one write into the discrete state. The per-sample
        hot path: a closure over prebound callables."""
        sample = self._sample
        index, h_offset = self._state_index, self._h_offset
        evaluate = self._evaluate
        hybrid, eta_index, hysteresis = self.lift == "hybrid", self._eta_index, self.hysteresis

        def update(context, discrete_state) -> None:
            lift_sign = context.get_discrete_state(index).GetAtIndex(h_offset)
            evaluate(context, lift_sign, sample)  # sample = [torque, errors, h]
            if hybrid:
                # Decide the jump on this sample's eta~; recompute only if h actually flips.
                new_sign = hybrid_lift_update(lift_sign, sample[eta_index], hysteresis)
                if new_sign != lift_sign:
                    evaluate(context, new_sign, sample)
            discrete_state.set_value(index, sample)

        return update

    def _InitializeSampled(self, context, discrete_state) -> None:  # noqa: N802
        lift_sign = context.get_discrete_state(self._state_index).GetAtIndex(self._h_offset)
        self._hold(context, lift_sign, discrete_state)

    def _hold(self, context, lift_sign: float, discrete_state) -> None:
        """Evaluate the law with ``h = lift_sign`` and hold ``[torque, errors, h]``."""
        self._evaluate(context, lift_sign, self._sample)
        discrete_state.set_value(self._state_index, self._sample)

    def set_initial_state(self, context, lift_sign: float) -> None:
        """Set ``h`` (a parameter of the continuous-lift controller, a state otherwise) and,
        for a sampled controller, the held torque of the first sample.

        Only ``h`` needs setting: the initialization event recomputes the held torque when the
        simulator initializes. ``context`` is this system's context inside a diagram whose
        inputs are connected.
        """
        if not self._lift_in_state:
            context.get_mutable_numeric_parameter(self._parameter_index).SetAtIndex(0, lift_sign)
            return
        if self.control_period is None:
            context.get_mutable_discrete_state(self._state_index).SetAtIndex(0, lift_sign)
            return
        self._hold(context, lift_sign, context.get_mutable_discrete_state())

    # -- port accessors (Drake names)
    def get_input_port_estimated_state(self):
        """``[q; q_dot]`` of the plant (its state output port)."""
        return self._state_port

    def get_input_port_desired_state(self):
        """The 19-vector desired pose state (:mod:`qverify.systems.trajectory_source`)."""
        return self._desired_port

    def get_output_port_generalized_force(self):
        """Joint torques ``tau`` (38), in the plant's velocity order."""
        return self.GetOutputPort("generalized_force")

    def get_output_port_control(self):
        """The control output, as Drake's ``InverseDynamicsController`` names it: the
        generalized force (for an arm whose actuators are its joints, in order, connect it
        to the plant's actuation input)."""
        return self.GetOutputPort("generalized_force")

    def get_output_port_errors(self):
        """The task errors (see the controller's docstring), ``h`` last."""
        return self.GetOutputPort("errors")

    def get_output_port_held_sample(self):
        """A sampled controller's held ``[torque, errors]`` (``h`` last), output by Drake
        from the discrete state (no Python call per read): split it with a
        ``Demultiplexer([n, error_size])`` in C++, as :func:`qverify.systems.simulation.
        build_closed_loop` does. A continuous controller has no such port."""
        if self.control_period is None:
            raise ModelError(
                f"{self.law_name}: held_sample: a continuous controller (control_period=None) "
                "holds no sample; use get_output_port_control() and get_output_port_errors()"
            )
        return self.GetOutputPort("held_sample")

    # -- older accessor names (deprecated)
    def _deprecated(self, old: str, new: str):
        warnings.warn(
            f"{self.law_name}.{old}() is deprecated; use {new}() (Drake's name)",
            DeprecationWarning,
            stacklevel=3,
        )
        return getattr(self, new)()

    def get_estimated_state_input_port(self):
        return self._deprecated("get_estimated_state_input_port", "get_input_port_estimated_state")

    def get_desired_state_input_port(self):
        return self._deprecated("get_desired_state_input_port", "get_input_port_desired_state")

    def get_torque_output_port(self):
        return self._deprecated("get_torque_output_port", "get_output_port_control")

    def get_errors_output_port(self):
        return self._deprecated("get_errors_output_port", "get_output_port_errors")

    def lift_sign_index(self) -> int:
        """Index of ``h`` in the ``errors`` output."""
        return self.error_size - 1



def _check_rmrc(model: ArmPlant, gains) -> None:
    if not isinstance(gains, RmrcGains):
        raise ModelError(f"gains: expected RmrcGains, found {type(gains).__name__}")
    if gains.dof != model.chain.dof:
        raise ModelError(
            f"Kv: expected a {model.chain.dof}x{model.chain.dof} matrix for arm "
            f"{model.chain.name!r}, found {gains.dof}x{gains.dof}"
        )


@TemplateSystem.define("RmrcController_")
def RmrcController_(T):  # noqa: N802 (Drake's template naming)
    class RmrcController(_TaskSpaceController, LeafSystem_[T]):
        """Quaternion RMRC with inverse-dynamics velocity loop, Eqs. (50), (52)-(54).

        ``RmrcController(plant, gains, end_effector_frame, *, chain=None, task="pose",
        lift="continuous", hysteresis=0.4, control_period=None, initial_lift_sign=1.0,
        check_start=True)`` with a finalized ``MultibodyPlant``, or
        ``RmrcController(arm_plant, gains, ...)``.

        ``errors`` = ``[p~ (3), eta~, eps~ (3), v~ (n), h]``.
        """

        _T = T
        _eta_offset = 3
        law_name = "RmrcController"

        def _construct(
            self,
            plant: MultibodyPlant | ArmPlant,
            gains: RmrcGains,
            end_effector_frame: Frame | str | None = None,
            *,
            chain: SerialChain | None = None,
            converter=None,
            **kwargs,
        ) -> None:
            LeafSystem_[T].__init__(self, converter)
            model = _model_from(plant, end_effector_frame, chain)
            _check_rmrc(model, gains)
            self.gains = gains
            self.error_size = 3 + 1 + 3 + model.chain.dof + 1
            self._setup(model, gains, **kwargs)

        def _construct_copy(self, other, converter=None) -> None:
            self._copy_from(other, converter)

    return RmrcController


RmrcController = RmrcController_[None]


@TemplateSystem.define("RacController_")
def RacController_(T):  # noqa: N802
    class RacController(_TaskSpaceController, LeafSystem_[T]):
        """Resolved acceleration control, Eq. (60) (with ``Kvo = kv I``), and the self-motion
        damping ``-(I - J^+ J) Kn q_dot`` on a redundant arm.

        Constructed as :class:`RmrcController` is, with :class:`~qverify.gains.RacGains`.

        ``errors`` = ``[p~ (3), p~_dot (3), eta~, eps~ (3), w~ (3), h]``.
        """

        _T = T
        _eta_offset = 6
        law_name = "RacController"
        error_size = 3 + 3 + 1 + 3 + 3 + 1

        def _construct(
            self,
            plant: MultibodyPlant | ArmPlant,
            gains: RacGains,
            end_effector_frame: Frame | str | None = None,
            *,
            chain: SerialChain | None = None,
            converter=None,
            **kwargs,
        ) -> None:
            LeafSystem_[T].__init__(self, converter)
            model = _model_from(plant, end_effector_frame, chain)
            if not isinstance(gains, RacGains):
                raise ModelError(f"gains: expected RacGains, found {type(gains).__name__}")
            self.gains = gains
            task = kwargs.get("task", "pose")
            n = model.chain.dof
            redundant = n > len(range(6)[task_rows(task)])
            self.null_damping = gains.null_damping(n, task) if redundant else None
            self._setup(model, gains, **kwargs)

        def _construct_copy(self, other, converter=None) -> None:
            self._copy_from(other, converter)

    return RacController


RacController = RacController_[None]
