"""Closed-loop simulation of the paper's controllers on a MultibodyPlant arm.

:func:`simulate` builds plant + desired-trajectory source + controller + loggers, places the
arm at an initial state chosen from a requested initial error (solved by inverse
kinematics near the desired start pose), runs Drake's ``Simulator`` and returns a typed
:class:`SimulationResult`. The proofs, the CLI and the reports build on it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, EventStatus
from pydrake.systems.primitives import DiscreteTimeDelay, LogVectorOutput, Saturation
from qverify.systems.controllers import RacController, RmrcController, SingularJacobianError
from qverify.systems.plant import ArmPlant, add_arm_to_plant
from qverify.systems.trajectory_source import DesiredTrajectorySource

from qverify.control_laws import DesiredSample, rmrc_control, solve_task
from qverify.errors import ModelError, QverifyError
from qverify.gains import RacGains, RmrcGains
from qverify.inverse_kinematics import IKError, solve_ik_continuation
from qverify.kinematics import SerialChain, singularity_margin, task_rows
from qverify.quaternion import _product, quaternion_from_axis_angle
from qverify.trajectory import Trajectory

CONTROLLERS = ("rmrc", "rac")

__all__ = [
    "ClosedLoopSpec",
    "InitialError",
    "SimulationError",
    "SimulationResult",
    "build_closed_loop",
    "initial_state_from_error",
    "linearize_system",
    "prepare_simulation",
    "simulate",
]


class SimulationError(QverifyError, RuntimeError):
    """The closed loop could not be set up or run as requested."""


@dataclass
class ClosedLoopSpec:
    """Everything that defines one closed loop."""

    chain: SerialChain
    controller: str  # "rmrc" or "rac"
    gains: RmrcGains | RacGains
    trajectory: Trajectory
    start_q: np.ndarray
    task: str = "pose"
    lift: str = "continuous"
    hysteresis: float = 0.4
    control_rate_hz: float | None = None  # None: continuous-time controller
    # The torque computed from sample k is applied over period k + d (needs a control rate).
    computation_delay_samples: int = 0
    controller_chain: SerialChain | None = None  # model mismatch; None: ideal
    saturate_torque: bool = True  # the plant receives torques clipped to its effort limits
    # The initial-error placement stays within the joint limits; False for model experiments
    # (E2 unwinding) whose start a real arm cannot reach.
    respect_joint_limits: bool = True
    integrator: str = "runge_kutta3"
    accuracy: float = 1e-6
    max_step: float = 0.01

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise ModelError(
                f"controller: expected one of {list(CONTROLLERS)}, found {self.controller!r}"
            )
        expected = RmrcGains if self.controller == "rmrc" else RacGains
        if not isinstance(self.gains, expected):
            raise ModelError(
                f"gains: controller {self.controller!r} needs {expected.__name__}, "
                f"found {type(self.gains).__name__}"
            )
        task_rows(self.task)
        self.start_q = self.chain.check_q(self.start_q, "start_q").copy()
        if self.control_rate_hz is not None and not self.control_rate_hz > 0:
            raise ModelError(
                f"control_rate_hz: expected a positive number, found {self.control_rate_hz}"
            )


@dataclass(frozen=True)
class InitialError:
    """Requested initial error: ``p~(0)`` (m, base frame), the orientation error as an angle
    (rad) about a base-frame axis (``xi~(0) = [cos(θ/2), sin(θ/2) u]``, so θ near 2π starts
    next to E2), and a joint-velocity error (rad/s: ``v~(0)`` for the RMRC, ``J^+`` of the task
    velocity error for the RAC)."""

    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    orientation_angle: float = 0.0
    orientation_axis: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    velocity: np.ndarray | None = None


@dataclass
class SimulationResult:
    """Time series of one closed-loop run (rows are logged samples at integrator steps)."""

    t: np.ndarray
    q: np.ndarray
    q_dot: np.ndarray
    torque: np.ndarray
    p_err: np.ndarray
    eta_err: np.ndarray
    eps_err: np.ndarray
    lift_sign: np.ndarray
    v_err: np.ndarray | None  # RMRC: v~ (n)
    w_err: np.ndarray | None  # RAC: w~ (3)
    p_err_dot: np.ndarray | None  # RAC
    sigma_min: np.ndarray
    effort_limits: np.ndarray
    joint_lower: np.ndarray
    joint_upper: np.ndarray
    wall_time_s: float
    steps: int
    terminated_early: str | None = None  # why the run was stopped before its end, if it was

    @property
    def peak_torque_ratio(self) -> float:
        """``max_t max_i |tau_i| / limit_i`` (0 if no limits are set)."""
        finite = np.isfinite(self.effort_limits) & (self.effort_limits > 0)
        if not np.any(finite):
            return 0.0
        return float(np.max(np.abs(self.torque[:, finite]) / self.effort_limits[finite]))

    @property
    def torque_exceeded(self) -> bool:
        return self.peak_torque_ratio > 1.0

    @property
    def joint_limits_exceeded(self) -> bool:
        return bool(
            np.any(self.q < self.joint_lower - 1e-9) or np.any(self.q > self.joint_upper + 1e-9)
        )

    @property
    def orientation_error_angle(self) -> np.ndarray:
        """Rotation angle between actual and desired orientation (rad, in [0, π])."""
        return 2.0 * np.arctan2(np.linalg.norm(self.eps_err, axis=1), np.abs(self.eta_err))


@dataclass
class ClosedLoop:
    """A built diagram and its parts."""

    diagram: object
    plant_arm: ArmPlant
    controller: RmrcController | RacController
    source: DesiredTrajectorySource
    loggers: dict


def build_closed_loop(spec: ClosedLoopSpec) -> ClosedLoop:
    """Plant + trajectory source + controller + loggers, wired and built."""
    from pydrake.multibody.plant import MultibodyPlant

    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(0.0))
    plant_arm = add_arm_to_plant(plant, spec.chain)
    model_chain = spec.controller_chain or spec.chain
    model = add_arm_to_plant(MultibodyPlant(0.0), model_chain)
    period = None if spec.control_rate_hz is None else 1.0 / spec.control_rate_hz
    delay = int(spec.computation_delay_samples) if period is not None else 0
    # simulate() places the arm from a requested error: a start near E2 is on purpose.
    options = dict(
        task=spec.task,
        lift=spec.lift,
        hysteresis=spec.hysteresis,
        # With a delay of d samples the law is sampled by the delay line itself: a
        # DiscreteTimeDelay(T, d) fed by the continuous law applies at period k + d the torque
        # of sample k (a held controller in front of it would add one more period).
        control_period=None if delay else period,
        check_start=False,
    )
    if spec.controller == "rmrc":
        controller = builder.AddSystem(RmrcController(model, spec.gains, **options))
    else:
        controller = builder.AddSystem(RacController(model, spec.gains, **options))
    source = builder.AddSystem(DesiredTrajectorySource(spec.trajectory))
    builder.Connect(plant.get_state_output_port(), controller.get_input_port_estimated_state())
    builder.Connect(
        source.GetOutputPort("desired_state"), controller.get_input_port_desired_state()
    )
    torque = controller.get_output_port_control()
    if delay:
        line = builder.AddSystem(DiscreteTimeDelay(period, delay, spec.chain.dof))
        builder.Connect(torque, line.get_input_port())
        torque = line.get_output_port()
    if spec.saturate_torque and np.any(np.isfinite(spec.chain.effort_limits)):
        # Real drives saturate: clip at the effort limits (the log keeps the commanded torque).
        limits = np.where(np.isfinite(spec.chain.effort_limits), spec.chain.effort_limits, 1e12)
        saturation = builder.AddSystem(Saturation(-limits, limits))
        builder.Connect(torque, saturation.get_input_port())
        builder.Connect(saturation.get_output_port(), plant.get_actuation_input_port())
    else:
        builder.Connect(torque, plant.get_actuation_input_port())
    loggers = {
        "state": LogVectorOutput(plant.get_state_output_port(), builder),
        "errors": LogVectorOutput(controller.get_output_port_errors(), builder),
        "torque": LogVectorOutput(controller.get_output_port_control(), builder),
    }
    return ClosedLoop(builder.Build(), plant_arm, controller, source, loggers)


def initial_state_from_error(
    spec: ClosedLoopSpec, error: InitialError
) -> tuple[np.ndarray, np.ndarray]:
    """``(q0, q_dot0)`` realising ``error`` at ``t = 0`` for ``spec``."""
    chain = spec.chain
    rows = task_rows(spec.task)
    desired = DesiredSample.from_vector(spec.trajectory.sample(spec.trajectory.start_time))
    position_error = np.asarray(error.position, dtype=float).reshape(3)
    error_quaternion = quaternion_from_axis_angle(error.orientation_axis, error.orientation_angle)
    # xi~ = xi_d ⊗ xi^*  =>  xi = xi~^* ⊗ xi_d
    xi_target = _product(error_quaternion * np.array([1.0, -1.0, -1.0, -1.0]), desired.xi)
    p_target = desired.p - position_error
    try:
        q0 = solve_ik_continuation(
            chain,
            spec.start_q,
            p_target,
            xi_target,
            rows,
            respect_limits=spec.respect_joint_limits,
        )
    except IKError as exc:
        raise SimulationError(f"initial_error: {exc}") from exc
    velocity_error = (
        np.zeros(chain.dof)
        if error.velocity is None
        else chain.check_q(error.velocity, "initial_error.velocity")
    )
    sample = chain.kinematics_at(q0, np.zeros(chain.dof))
    if spec.controller == "rmrc":
        reference = rmrc_control(sample, np.zeros(chain.dof), desired, spec.gains, rows)
        q_dot0 = reference.v_desired - velocity_error
    else:
        task_velocity = np.concatenate([desired.p_dot, desired.w])[rows]
        q_dot0 = solve_task(sample.jacobian[rows], task_velocity) - velocity_error
    return q0, q_dot0


def _make_simulator(spec: ClosedLoopSpec, loop: ClosedLoop) -> Simulator:
    from pydrake.systems.analysis import ResetIntegratorFromFlags

    simulator = Simulator(loop.diagram)
    ResetIntegratorFromFlags(simulator, spec.integrator, spec.max_step)
    integrator = simulator.get_mutable_integrator()
    if integrator.get_fixed_step_mode() is False:
        integrator.set_target_accuracy(spec.accuracy)
    return simulator


def prepare_simulation(
    spec: ClosedLoopSpec,
    q0: np.ndarray,
    q_dot0: np.ndarray,
    lift_sign: float | None = None,
) -> tuple[ClosedLoop, Simulator]:
    """A built closed loop and its simulator, with the arm at ``(q0, q_dot0)`` and the
    controller's ``h`` set (default: ``+1``, or for the hybrid lift the sheet nearer
    ``xi_d(0)``). Not yet initialised: call ``simulator.Initialize()``."""
    loop = build_closed_loop(spec)
    simulator = _make_simulator(spec, loop)
    context = simulator.get_mutable_context()
    plant = loop.plant_arm.plant
    plant.SetPositionsAndVelocities(
        plant.GetMyMutableContextFromRoot(context), np.concatenate([q0, q_dot0])
    )
    if lift_sign is None:
        lift_sign = 1.0
        if spec.lift == "hybrid":
            desired = DesiredSample.from_vector(spec.trajectory.sample(0.0))
            _, xi0 = spec.chain.forward_kinematics(q0)
            lift_sign = 1.0 if float(desired.xi @ xi0) >= 0.0 else -1.0
    loop.controller.set_initial_state(
        loop.controller.GetMyMutableContextFromRoot(context), lift_sign
    )
    return loop, simulator


def simulate(
    spec: ClosedLoopSpec,
    initial_error: InitialError | None = None,
    duration: float | None = None,
    *,
    initial_state: tuple[np.ndarray, np.ndarray] | None = None,
    max_joint_speed: float = 100.0,
    max_wall_time_s: float = 60.0,
) -> SimulationResult:
    """Run the closed loop from ``initial_error`` (or an explicit ``(q0, q_dot0)``).

    A run whose joint speeds exceed ``max_joint_speed`` (rad/s) or whose wall time exceeds
    ``max_wall_time_s`` is stopped there; ``SimulationResult.terminated_early`` says why.
    """
    if initial_state is None:
        q0, q_dot0 = initial_state_from_error(spec, initial_error or InitialError())
    else:
        q0, q_dot0 = (np.asarray(x, dtype=float) for x in initial_state)
    duration = duration if duration is not None else spec.trajectory.end_time + 2.0
    if not duration > 0:
        raise SimulationError(f"duration: expected a positive number of seconds, found {duration}")
    loop, simulator = prepare_simulation(spec, q0, q_dot0)
    plant = loop.plant_arm.plant
    started = time.perf_counter()
    termination: list[str] = []
    n = spec.chain.dof

    def monitor(root_context):
        # Stop a run that is blowing up (or too slow) instead of grinding through it.
        x = plant.GetPositionsAndVelocities(plant.GetMyContextFromRoot(root_context))
        reason = None
        if not np.all(np.isfinite(x)):
            reason = "the state became non-finite"
        elif np.max(np.abs(x[n:])) > max_joint_speed:
            reason = f"a joint speed exceeded {max_joint_speed:g} rad/s (diverging)"
        elif time.perf_counter() - started > max_wall_time_s:
            reason = f"the run exceeded its wall-time budget of {max_wall_time_s:g} s"
        if reason is None:
            return EventStatus.Succeeded()
        termination.append(f"{reason} at t = {root_context.get_time():.4g} s")
        return EventStatus.ReachedTermination(loop.diagram, reason)

    simulator.set_monitor(monitor)
    try:
        simulator.Initialize()
        simulator.AdvanceTo(duration)
    except SingularJacobianError as exc:
        # The controller refuses to command NaN torques at a singular J: the run stops there.
        termination.append(f"{exc} (at t = {simulator.get_context().get_time():.4g} s)")
    wall = time.perf_counter() - started
    result = _collect(spec, loop, simulator, wall)
    result.terminated_early = termination[0] if termination else None
    return result


def _collect(spec: ClosedLoopSpec, loop: ClosedLoop, simulator: Simulator, wall: float):
    context = simulator.get_context()
    state_log = loop.loggers["state"].FindLog(context)
    errors_log = loop.loggers["errors"].FindLog(context)
    torque_log = loop.loggers["torque"].FindLog(context)
    n = spec.chain.dof
    t = state_log.sample_times()
    x = state_log.data().T
    e = errors_log.data().T
    q = x[:, :n]
    jacobian = spec.chain.jacobian(q)[:, task_rows(spec.task), :]
    common = dict(
        t=t,
        q=q,
        q_dot=x[:, n:],
        torque=torque_log.data().T,
        sigma_min=singularity_margin(jacobian),
        effort_limits=spec.chain.effort_limits,
        joint_lower=spec.chain.lower_limits,
        joint_upper=spec.chain.upper_limits,
        wall_time_s=wall,
        steps=simulator.get_num_steps_taken()
        if hasattr(simulator, "get_num_steps_taken")
        else len(t),
    )
    if spec.controller == "rmrc":
        return SimulationResult(
            p_err=e[:, 0:3],
            eta_err=e[:, 3],
            eps_err=e[:, 4:7],
            v_err=e[:, 7 : 7 + n],
            lift_sign=e[:, 7 + n],
            w_err=None,
            p_err_dot=None,
            **common,
        )
    return SimulationResult(
        p_err=e[:, 0:3],
        p_err_dot=e[:, 3:6],
        eta_err=e[:, 6],
        eps_err=e[:, 7:10],
        w_err=e[:, 10:13],
        lift_sign=e[:, 13],
        v_err=None,
        **common,
    )


def linearize_system(system, context, **kwargs):
    """Drake's ``pydrake.systems.primitives.Linearize``, checked first.

    Drake linearises a system whose state is all continuous, or all discrete with one
    periodic update; otherwise it fails an assertion, which pydrake turns into
    ``SystemExit`` (the interpreter ends unless that is caught). This raises
    :class:`~qverify.errors.ModelError` instead, naming the subsystems that carry discrete or
    abstract state (a sampled or hybrid-lift controller, a discrete plant). Keyword
    arguments go to ``Linearize``.
    """
    from pydrake.systems.primitives import Linearize

    has_discrete = context.num_discrete_state_groups() > 0 or context.num_abstract_states() > 0
    if has_discrete and context.num_continuous_states() > 0:
        holders = []
        subsystems = system.GetSystems() if hasattr(system, "GetSystems") else [system]
        for subsystem in subsystems:
            sub_context = subsystem.GetMyContextFromRoot(context)
            if sub_context.num_discrete_state_groups() or sub_context.num_abstract_states():
                holders.append(subsystem.get_name())
        raise ModelError(
            f"Linearize: {system.get_name()!r} mixes continuous state with the discrete or "
            f"abstract state of {holders}; Drake linearises only an all-continuous or an "
            "all-discrete (one periodic update) system. Use control_period=None and "
            "lift='continuous' for the controller (stateless), or qverify.linearize / the "
            "gate's sampled_data check for the sampled loop"
        )
    try:
        return Linearize(system, context, **kwargs)
    except SystemExit as exc:  # a Drake assertion: never let it end the interpreter
        raise ModelError(f"Linearize: Drake refused {system.get_name()!r}: {exc}") from None
