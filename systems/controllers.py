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

Model mismatch: the controller's model may differ from the simulated plant (pass a different
plant, or an ``ArmPlant`` of another chain); in the ideal case it is a copy of the plant's arm.
"""

from __future__ import annotations

import warnings

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import Frame, MultibodyForces
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer
from qverify.systems.plant import ArmPlant, arm_plant_from_plant
from qverify.systems.trajectory_source import DESIRED_SIZE

from qverify.control_laws import hybrid_lift_update
from qverify.errors import ModelError
from qverify.gains import RacGains, RmrcGains
from qverify.kernels.control import controller_output_into, controller_pack
from qverify.kinematics import SerialChain, task_rows

LIFTS = ("continuous", "hybrid")

__all__ = ["LIFTS", "RacController", "RmrcController"]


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


class _TaskSpaceController(LeafSystem):
    """Shared ports, model evaluation, lift handling and sampling."""

    def __init__(
        self,
        model: ArmPlant,
        gains: RmrcGains | RacGains,
        task: str = "pose",
        lift: str = "continuous",
        hysteresis: float = 0.4,
        control_period: float | None = None,
        initial_lift_sign: float = 1.0,
    ) -> None:
        super().__init__()
        if lift not in LIFTS:
            raise ModelError(f"orientation_lift: expected one of {list(LIFTS)}, found {lift!r}")
        if not 0.0 < hysteresis < 1.0:
            raise ModelError(f"hysteresis: expected a number in (0, 1), found {hysteresis}")
        if control_period is not None and not control_period > 0.0:
            raise ModelError(f"control_period: expected a positive number, found {control_period}")
        if initial_lift_sign not in (1.0, -1.0):
            raise ModelError(f"initial_lift_sign: expected +1 or -1, found {initial_lift_sign}")
        self.model = model
        self.chain = model.chain
        self.rows = task_rows(task)
        self.task = task
        self.lift = lift
        self.hysteresis = hysteresis
        self.control_period = control_period
        n = self.chain.dof
        self.dof = n
        self._model_context = model.plant.CreateDefaultContext()
        self._forces = MultibodyForces(model.plant)
        self._pack = controller_pack(self.chain, gains, task)
        # Buffer layout: [torque (n) | errors without h | h]; eta~ sits at self._eta_index.
        self._buffer_size = n + self.error_size
        self._eta_index = n + self._eta_offset
        self._state_port = self.DeclareVectorInputPort("estimated_state", 2 * n)
        self._desired_port = self.DeclareVectorInputPort("desired_state", DESIRED_SIZE)
        self._evaluate = self._make_evaluate()
        # Discrete state: [h] for the continuous controller, [h, torque, errors] when sampled.
        initial = [float(initial_lift_sign)]
        if control_period is not None:
            initial += [0.0] * self._buffer_size
        self._state_index = self.DeclareDiscreteState(np.array(initial, dtype=float))
        size = self._buffer_size
        if control_period is None:
            self._cache = self.DeclareCacheEntry(
                "control",
                ValueProducer(
                    allocate=lambda: AbstractValue.Make(np.zeros(size)),
                    calc=self._CalcControlCache,
                ),
                {self.all_input_ports_ticket(), self.all_state_ticket()},
            )
            cache_eval = self._cache.Eval
            self.DeclareVectorOutputPort(
                "generalized_force",
                BasicVector(n),
                lambda context, output: output.SetFromVector(cache_eval(context)[:n]),
                {self.all_input_ports_ticket(), self.all_state_ticket()},
            )
            self.DeclareVectorOutputPort(
                "errors",
                BasicVector(self.error_size),
                self._CalcErrors,
                {self.all_input_ports_ticket(), self.all_state_ticket()},
            )
            if lift == "hybrid":
                self.DeclarePerStepDiscreteUpdateEvent(self._UpdateLift)
        else:
            self._sample = np.zeros(1 + size)  # scratch: [h, torque, errors]
            self.DeclarePeriodicDiscreteUpdateEvent(control_period, 0.0, self._UpdateSampled)
            # The first held torque is computed when the simulator initializes (with the
            # current h: the hybrid jump is decided by the periodic sample at t = 0).
            self.DeclareInitializationDiscreteUpdateEvent(self._InitializeSampled)
            self.DeclareVectorOutputPort(
                "generalized_force",
                BasicVector(n),
                lambda context, output: output.SetFromVector(
                    context.get_discrete_state(self._state_index).value()[1 : 1 + n]
                ),
                {self.discrete_state_ticket(self._state_index)},
            )
            self.DeclareVectorOutputPort(
                "errors",
                BasicVector(self.error_size),
                lambda context, output: output.SetFromVector(
                    context.get_discrete_state(self._state_index).value()[1 + n :]
                ),
                {self.discrete_state_ticket(self._state_index)},
            )

    # -- set by the two controllers
    error_size: int  # length of the errors port, h included
    _eta_offset: int  # index of eta~ in the errors port

    # -- shared machinery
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

        def evaluate(context, lift_sign: float, out: np.ndarray) -> None:
            state = state_eval(context)
            kernel(state, desired_eval(context), lift_sign, setup, chain_data, revolute, gains3,
                   gn, kv, out)  # fmt: skip  (out = [a, errors, h])
            set_state(model_context, state)
            force_elements(model_context, forces)
            out[:n] = inverse_dynamics(model_context, out[:n], forces)  # (38)

        return evaluate

    def _CalcControlCache(self, context, value) -> None:  # noqa: N802 (Drake callback naming)
        # One discrete group (h), so the whole discrete state vector is [h]: the cheapest read.
        lift_sign = context.get_discrete_state_vector().GetAtIndex(0)
        self._evaluate(context, lift_sign, value.get_mutable_value())

    def _CalcErrors(self, context, output) -> None:  # noqa: N802
        output.SetFromVector(self._cache.Eval(context)[self.dof :])

    def _UpdateLift(self, context, discrete_state) -> None:  # noqa: N802
        lift_sign = context.get_discrete_state(self._state_index).GetAtIndex(0)
        eta_err = self._cache.Eval(context)[self._eta_index]
        discrete_state.get_mutable_vector(self._state_index).SetAtIndex(
            0, hybrid_lift_update(lift_sign, eta_err, self.hysteresis)
        )

    def _InitializeSampled(self, context, discrete_state) -> None:  # noqa: N802
        lift_sign = context.get_discrete_state(self._state_index).GetAtIndex(0)
        sample = self._sample
        self._evaluate(context, lift_sign, sample[1:])
        sample[0] = lift_sign
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(sample)

    def _UpdateSampled(self, context, discrete_state) -> None:  # noqa: N802
        lift_sign = context.get_discrete_state(self._state_index).GetAtIndex(0)
        sample = self._sample
        self._evaluate(context, lift_sign, sample[1:])
        if self.lift == "hybrid":
            # Decide the jump on this sample's eta~; recompute only if h actually flips.
            new_sign = hybrid_lift_update(lift_sign, sample[1 + self._eta_index], self.hysteresis)
            if new_sign != lift_sign:
                lift_sign = new_sign
                self._evaluate(context, lift_sign, sample[1:])
        sample[0] = lift_sign
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(sample)

    def set_initial_state(self, context, lift_sign: float) -> None:
        """Set ``h`` and, for a sampled controller, the held torque of the first sample.

        Only ``h`` needs setting: the initialization event recomputes the held torque when the
        simulator initializes. ``context`` is this system's context inside a diagram whose
        inputs are connected.
        """
        state = context.get_mutable_discrete_state(self._state_index)
        state.SetAtIndex(0, lift_sign)
        if self.control_period is None:
            return
        sample = np.empty(1 + self._buffer_size)
        sample[0] = lift_sign
        self._evaluate(context, lift_sign, sample[1:])
        state.SetFromVector(sample)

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

    # -- older accessor names (deprecated)
    def _deprecated(self, old: str, new: str):
        warnings.warn(
            f"{type(self).__name__}.{old}() is deprecated; use {new}() (Drake's name)",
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


class RmrcController(_TaskSpaceController):
    """Quaternion RMRC with inverse-dynamics velocity loop, Eqs. (50), (52)-(54).

    ``RmrcController(plant, gains, end_effector_frame, *, chain=None, task="pose",
    lift="continuous", hysteresis=0.4, control_period=None, initial_lift_sign=1.0)`` with a
    finalized ``MultibodyPlant``, or ``RmrcController(arm_plant, gains, ...)``.

    ``errors`` = ``[p~ (3), eta~, eps~ (3), v~ (n), h]``.
    """

    _eta_offset = 3

    def __init__(
        self,
        plant: MultibodyPlant | ArmPlant,
        gains: RmrcGains,
        end_effector_frame: Frame | str | None = None,
        *,
        chain: SerialChain | None = None,
        **kwargs,
    ) -> None:
        model = _model_from(plant, end_effector_frame, chain)
        if not isinstance(gains, RmrcGains):
            raise ModelError(f"gains: expected RmrcGains, found {type(gains).__name__}")
        if gains.dof != model.chain.dof:
            raise ModelError(
                f"Kv: expected a {model.chain.dof}x{model.chain.dof} matrix for arm "
                f"{model.chain.name!r}, found {gains.dof}x{gains.dof}"
            )
        self.gains = gains
        self.error_size = 3 + 1 + 3 + model.chain.dof + 1
        super().__init__(model, gains, **kwargs)


class RacController(_TaskSpaceController):
    """Resolved acceleration control, Eq. (60) (with ``Kvo = kv I``), and the self-motion
    damping ``-(I - J^+ J) Kn q_dot`` on a redundant arm.

    Constructed as :class:`RmrcController` is, with :class:`~qverify.gains.RacGains`.

    ``errors`` = ``[p~ (3), p~_dot (3), eta~, eps~ (3), w~ (3), h]``.
    """

    _eta_offset = 6
    error_size = 3 + 3 + 1 + 3 + 3 + 1

    def __init__(
        self,
        plant: MultibodyPlant | ArmPlant,
        gains: RacGains,
        end_effector_frame: Frame | str | None = None,
        *,
        chain: SerialChain | None = None,
        **kwargs,
    ) -> None:
        model = _model_from(plant, end_effector_frame, chain)
        if not isinstance(gains, RacGains):
            raise ModelError(f"gains: expected RacGains, found {type(gains).__name__}")
        self.gains = gains
        task = kwargs.get("task", "pose")
        n = model.chain.dof
        redundant = n > len(range(6)[task_rows(task)])
        self.null_damping = gains.null_damping(n, task) if redundant else None
        super().__init__(model, gains, **kwargs)
