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
from pydrake.systems.primitives import (
    Demultiplexer,
    DiscreteTimeDelay,
    LogVectorOutput,
    Saturation,
)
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
    commanded = controller.get_output_port_control()
    errors = controller.get_output_port_errors()
    if controller.control_period is not None:
        # The held sample split in C++: the plant and the loggers read it with no Python call.
        split = builder.AddSystem(Demultiplexer([spec.chain.dof, controller.error_size]))
        builder.Connect(controller.get_output_port_held_sample(), split.get_input_port())
        commanded, errors = split.get_output_port(0), split.get_output_port(1)
    torque = commanded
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
        "errors": LogVectorOutput(errors, builder),
        # The commanded torque (before the delay line and the saturation).
        "torque": LogVectorOutput(commanded, builder),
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
    ``max_wall_time_s`` is stopped there; ``SimulationResult.terminated_early`` says why. A
    sampled run is judged after chunks of about 20 ms of simulated time (whole control
    periods): the stop sample, reason and logs are those of a check at every sample, but the
    wall time is read once per chunk, so one stiff chunk can overrun the budget.
    """
    if initial_state is None:
        q0, q_dot0 = initial_state_from_error(spec, initial_error or InitialError())
    else:
        q0, q_dot0 = (np.asarray(x, dtype=float) for x in initial_state)
    duration = duration if duration is not None else spec.trajectory.end_time + 2.0
    if not duration > 0:
        raise SimulationError(f"duration: expected a positive number of seconds, found {duration}")
    loop, simulator = prepare_simulation(spec, q0, q_dot0)
    guard = _Guard(loop, spec.chain.dof, max_joint_speed, max_wall_time_s)
    if spec.control_rate_hz is None:
        _advance_monitored(simulator, guard, duration)
    else:
        _advance_in_chunks(simulator, guard, duration, 1.0 / spec.control_rate_hz)
    wall = time.perf_counter() - guard.started
    result = _collect(spec, loop, simulator, wall, guard.stop_index)
    result.terminated_early = guard.termination
    return result


# A run whose state leaves these bounds is stopped (the guard of simulate()). Checked after
# every integrator step: by a monitor (continuous controller), or on the logged states after
# each chunk of whole control periods (sampled controller), which stops at the same sample.
_CHUNK_S = 0.02  # simulated time between the sampled run's checks (rounded to whole periods)


class _Guard:
    """The stop rules of :func:`simulate`: a non-finite state, a joint speed above
    ``max_joint_speed`` (a run blowing up) and a wall time above ``max_wall_time_s``."""

    def __init__(self, loop: ClosedLoop, n: int, max_joint_speed: float, max_wall_time_s: float):
        self.loop = loop
        self.n = n
        self.max_joint_speed = max_joint_speed
        self.max_wall_time_s = max_wall_time_s
        self.started = time.perf_counter()
        self.termination: str | None = None
        self.stop_index: int | None = None  # the logged sample the run stops at, if any

    def state_reason(self, x: np.ndarray) -> str | None:
        """Why the state ``x = [q; q_dot]`` stops the run (``None``: it does not)."""
        if not np.all(np.isfinite(x)):
            return "the state became non-finite"
        if np.max(np.abs(x[self.n :])) > self.max_joint_speed:
            return f"a joint speed exceeded {self.max_joint_speed:g} rad/s (diverging)"
        return None

    def wall_reason(self) -> str | None:
        if time.perf_counter() - self.started > self.max_wall_time_s:
            return f"the run exceeded its wall-time budget of {self.max_wall_time_s:g} s"
        return None

    def stop(self, reason: str, t: float) -> None:
        if self.termination is None:
            self.termination = f"{reason} at t = {t:.4g} s"

    def first_logged_violation(self, simulator) -> tuple[int, str] | None:
        """The first logged state that stops the run, as ``(index, reason)``: the sample a
        monitor called after every step would have stopped at (the loggers publish every
        step, before the monitor)."""
        x = self.loop.loggers["state"].FindLog(simulator.get_context()).data()
        n, limit = self.n, self.max_joint_speed
        finite = np.isfinite(x).all(axis=0)
        with np.errstate(invalid="ignore"):
            fast = np.abs(x[n:]).max(axis=0, initial=0.0) > limit
        bad = np.flatnonzero(~finite | fast)
        if bad.size == 0:
            return None
        index = int(bad[0])
        return index, self.state_reason(x[:, index])


def _advance_monitored(simulator, guard: _Guard, duration: float) -> None:
    """Continuous controller: a monitor after every integrator step (its steps are chosen
    by error control, so the run is not split). The check is cheap in the common case and
    exact (:meth:`_Guard.state_reason`) whenever the cheap one has a doubt."""
    plant = guard.loop.plant_arm.plant
    plant_context = plant.GetMyContextFromRoot(simulator.get_context())
    state_of = plant.GetPositionsAndVelocities
    n, limit = guard.n, guard.max_joint_speed
    budget_end = guard.started + guard.max_wall_time_s
    succeeded = EventStatus.Succeeded()
    clock = time.perf_counter

    def monitor(root_context):
        x = state_of(plant_context)
        # |q_dot| <= limit is False for NaN; x @ x is finite iff x is (or it overflows,
        # then the exact check decides).
        if np.abs(x[n:]).max() <= limit and np.isfinite(x @ x) and clock() <= budget_end:
            return succeeded
        reason = guard.state_reason(x) or guard.wall_reason()
        if reason is None:
            return succeeded
        guard.stop(reason, root_context.get_time())
        return EventStatus.ReachedTermination(guard.loop.diagram, reason)

    simulator.set_monitor(monitor)
    try:
        simulator.Initialize()
        simulator.AdvanceTo(duration)
    except SingularJacobianError as exc:
        # The controller refuses to command NaN torques at a singular J: the run stops there.
        _stop_singular(guard, exc, simulator)


def _stop_singular(guard: _Guard, exc: SingularJacobianError, simulator) -> None:
    if guard.termination is None:
        guard.termination = f"{exc} (at t = {simulator.get_context().get_time():.4g} s)"


def _advance_in_chunks(simulator, guard: _Guard, duration: float, period: float) -> None:
    """Sampled controller: advance in chunks of whole control periods (each chunk ends on a
    sample time, where an integrator step ends anyway, so the steps are those of one
    ``AdvanceTo(duration)``), checking the state and the wall time between chunks, and judge
    every logged step afterwards: the run stops at the first logged sample a monitor after
    every step would have stopped at (its logs are cut there), with that monitor's reason.
    Whatever happened after that sample in the same chunk (an exception included) is what
    the monitor would have prevented, and is dropped."""
    plant = guard.loop.plant_arm.plant
    context = simulator.get_context()
    plant_context = plant.GetMyContextFromRoot(context)
    chunk = max(1, round(_CHUNK_S / period))
    error: Exception | None = None
    try:
        simulator.Initialize()
        k = chunk
        while True:
            # k * period is the time Drake computes for sample k: the chunk ends on it.
            boundary = min(k * period, duration)
            simulator.AdvanceTo(boundary)
            if boundary >= duration:
                break
            if guard.state_reason(plant.GetPositionsAndVelocities(plant_context)):
                break  # the log scan below names the first sample
            reason = guard.wall_reason()
            if reason is not None:
                guard.stop(reason, context.get_time())
                break
            k += chunk
    except Exception as exc:  # judged after the log scan: the monitor may have stopped first
        error = exc
    violation = guard.first_logged_violation(simulator)
    if violation is not None:
        index, reason = violation
        guard.stop_index = index
        t = guard.loop.loggers["state"].FindLog(context).sample_times()[index]
        guard.termination = None  # the state's stop came first (a wall stop is later)
        guard.stop(reason, t)
        return
    if isinstance(error, SingularJacobianError):
        _stop_singular(guard, error, simulator)
    elif error is not None:
        raise error


def _collect(
    spec: ClosedLoopSpec,
    loop: ClosedLoop,
    simulator: Simulator,
    wall: float,
    stop_index: int | None = None,
):
    """The logs as a :class:`SimulationResult`; with ``stop_index``, up to and including
    that logged sample (where the run was stopped)."""
    context = simulator.get_context()
    state_log = loop.loggers["state"].FindLog(context)
    errors_log = loop.loggers["errors"].FindLog(context)
    torque_log = loop.loggers["torque"].FindLog(context)
    n = spec.chain.dof
    end = None if stop_index is None else stop_index + 1
    t = state_log.sample_times()[:end]
    x = state_log.data().T[:end]
    e = errors_log.data().T[:end]
    q = x[:, :n]
    jacobian = spec.chain.jacobian(q)[:, task_rows(spec.task), :]
    if stop_index is not None:
        steps = stop_index  # one logged sample per step, after the one at t = 0
    elif hasattr(simulator, "get_num_steps_taken"):
        steps = simulator.get_num_steps_taken()
    else:
        steps = len(t)
    common = dict(
        t=t,
        q=q,
        q_dot=x[:, n:],
        torque=torque_log.data().T[:end],
        sigma_min=singularity_margin(jacobian),
        effort_limits=spec.chain.effort_limits,
        joint_lower=spec.chain.lower_limits,
        joint_upper=spec.chain.upper_limits,
        wall_time_s=wall,
        steps=steps,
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
