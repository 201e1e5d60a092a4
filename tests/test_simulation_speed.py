"""simulate()'s stop rules, judged without a Python monitor at every step for a sampled
controller, against the per-step monitor they replace and a direct check of the logs.

The reference (:func:`_per_step_monitor_run`) is the monitor simulate() used before: called
by Drake's Simulator after every step, it stops the run at the first state that is
non-finite or has a joint speed above ``max_joint_speed``. The new runs must give the same
verdict, the same stop time and reason, and bit-identical logs up to the stop.
"""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.framework import EventStatus
from qverify.systems.controllers import SingularJacobianError
from qverify.systems.simulation import (
    ClosedLoopSpec,
    InitialError,
    _collect,
    initial_state_from_error,
    prepare_simulation,
    simulate,
)

from qverify.arms import load_arm
from qverify.errors import ModelError
from qverify.gains import RmrcGains
from qverify.quaternion import quaternion_from_axis_angle, quaternion_product
from qverify.trajectory import Trajectory, Waypoint

GAINS = RmrcGains.from_values(8, 8, 40, 6)


@pytest.fixture(scope="module")
def puma():
    return load_arm("puma560")


def _spec(chain, gains=GAINS, move=True, **options):
    q0 = chain.named_pose("qn")
    p, xi = chain.forward_kinematics(q0)
    waypoints = []
    if move:
        turn = quaternion_product(quaternion_from_axis_angle([0, 0, 1], 0.5), xi)
        waypoints = [Waypoint(p + [0.0, 0.1, -0.1], turn, 1.0)]
    return ClosedLoopSpec(chain, "rmrc", gains, Trajectory(p, xi, waypoints), q0, **options)


ERROR = InitialError(
    position=np.array([0.02, 0.0, 0.01]), orientation_angle=0.3, velocity=np.full(6, 0.2)
)


def _per_step_monitor_run(spec, initial_state, duration, max_joint_speed):
    """The old simulate(): one AdvanceTo with a monitor after every step (its code)."""
    q0, q_dot0 = initial_state
    loop, simulator = prepare_simulation(spec, q0, q_dot0)
    plant = loop.plant_arm.plant
    termination = []
    n = spec.chain.dof

    def monitor(root_context):
        x = plant.GetPositionsAndVelocities(plant.GetMyContextFromRoot(root_context))
        reason = None
        if not np.all(np.isfinite(x)):
            reason = "the state became non-finite"
        elif np.max(np.abs(x[n:])) > max_joint_speed:
            reason = f"a joint speed exceeded {max_joint_speed:g} rad/s (diverging)"
        if reason is None:
            return EventStatus.Succeeded()
        termination.append(f"{reason} at t = {root_context.get_time():.4g} s")
        return EventStatus.ReachedTermination(loop.diagram, reason)

    simulator.set_monitor(monitor)
    try:
        simulator.Initialize()
        simulator.AdvanceTo(duration)
    except SingularJacobianError as exc:
        termination.append(f"{exc} (at t = {simulator.get_context().get_time():.4g} s)")
    result = _collect(spec, loop, simulator, 0.0)
    result.terminated_early = termination[0] if termination else None
    return result


def _unmonitored_logs(spec, initial_state, duration):
    """The whole run, nothing stopping it: the logged t and [q; q_dot] to check directly."""
    loop, simulator = prepare_simulation(spec, *initial_state)
    simulator.Initialize()
    simulator.AdvanceTo(duration)
    log = loop.loggers["state"].FindLog(simulator.get_context())
    return log.sample_times(), log.data().T


def _assert_same_run(new, old):
    assert new.terminated_early == old.terminated_early
    assert new.steps == old.steps
    for name in ("t", "q", "q_dot", "torque", "p_err", "eta_err", "eps_err", "v_err",
                 "lift_sign", "sigma_min"):  # fmt: skip
        assert np.array_equal(getattr(new, name), getattr(old, name)), name


@pytest.mark.parametrize(
    "options",
    [
        dict(control_rate_hz=1000.0),
        dict(control_rate_hz=250.0, lift="hybrid"),
        dict(control_rate_hz=500.0, computation_delay_samples=1),
        dict(),  # continuous controller: the per-step monitor, made cheaper
    ],
    ids=["1kHz", "250Hz-hybrid", "500Hz-delay", "continuous"],
)
def test_a_run_within_the_limits_is_the_per_step_monitored_run(puma, options):
    spec = _spec(puma, **options)
    state = initial_state_from_error(spec, ERROR)
    new = simulate(spec, initial_state=state, duration=1.3)
    old = _per_step_monitor_run(spec, state, 1.3, 100.0)
    assert new.terminated_early is None
    _assert_same_run(new, old)
    # Chunked AdvanceTo ends on sample times: the steps are those of one AdvanceTo.
    t, _ = _unmonitored_logs(spec, state, 1.3)
    assert np.array_equal(new.t, t)
    if "control_rate_hz" in options:  # every sample time k T ends a step
        period = 1.0 / options["control_rate_hz"]
        samples = np.arange(round(1.3 / period) + 1) * period
        assert np.all(np.isin(samples, new.t)) and new.steps >= len(samples) - 1


@pytest.mark.parametrize("rate", [1000.0, None], ids=["1kHz", "continuous"])
def test_a_speed_limit_crossing_stops_at_the_first_logged_sample_beyond_it(puma, rate):
    spec = _spec(puma, control_rate_hz=rate)
    state = initial_state_from_error(spec, InitialError())  # at rest
    t, x = _unmonitored_logs(spec, state, 1.3)
    speed = np.max(np.abs(x[:, 6:]), axis=1)
    early = float(np.max(speed[: len(t) // 4]))
    assert np.max(speed) > early  # the motion's peak speed comes later than the start's
    limit = 0.5 * (early + float(np.max(speed)))  # so this is crossed mid-run
    first = int(np.flatnonzero(speed > limit)[0])
    assert 50 < first < len(t) - 50  # the crossing lies well inside a chunk and the run
    new = simulate(spec, initial_state=state, duration=1.3, max_joint_speed=limit)
    old = _per_step_monitor_run(spec, state, 1.3, limit)
    _assert_same_run(new, old)
    # The direct check of the unstopped run's log: the stop is its first sample beyond.
    assert len(new.t) == first + 1 and new.t[-1] == t[first]
    assert new.terminated_early == (
        f"a joint speed exceeded {limit:g} rad/s (diverging) at t = {t[first]:.4g} s"
    )


def test_a_diverging_sampled_loop_is_stopped_where_the_monitor_stopped_it(puma):
    """Kp T = 3 and Kv T = 4 at 1 kHz, no torque saturation: the sampled loops are unstable
    and the joint speeds pass 100 rad/s within a few milliseconds, inside the first chunk
    of the run; the chunked run goes on past the crossing to the chunk's end (or an
    exception) and must still report the monitor's stop, with the logs cut there."""
    spec = _spec(puma, gains=RmrcGains.from_values(3000.0, 3000.0, 4000.0, 6), move=False,
                 control_rate_hz=1000.0, saturate_torque=False)  # fmt: skip
    state = initial_state_from_error(spec, InitialError(position=np.array([0.01, 0.0, 0.0])))
    new = simulate(spec, initial_state=state, duration=0.5)
    old = _per_step_monitor_run(spec, state, 0.5, 100.0)
    assert new.terminated_early is not None
    assert new.terminated_early.startswith("a joint speed exceeded 100 rad/s")
    _assert_same_run(new, old)
    speed = np.max(np.abs(new.q_dot), axis=1)
    assert speed[-1] > 100.0 and np.all(speed[:-1] <= 100.0)
    assert new.t[-1] < 0.5


def test_the_sampled_controller_ports_hold_the_last_sample(puma):
    """The held torque and errors are Drake state output ports. The logger publishes after
    each step, before the next sample: row k holds the law at row k - 1's state, computed
    here by the numpy reference law and Drake's M, C q_dot, g of a separate plant (38)."""
    from qverify.systems.plant import drake_dynamics, make_arm_plant

    from qverify.control_laws import DesiredSample, computed_torque, rmrc_control

    spec = _spec(puma, control_rate_hz=1000.0)
    run = simulate(spec, ERROR, 0.2)
    arm = make_arm_plant(puma)
    context = arm.plant.CreateDefaultContext()
    for k in (1, 57, 200):
        q, q_dot, t = run.q[k - 1], run.q_dot[k - 1], run.t[k - 1]
        desired = DesiredSample.from_vector(spec.trajectory.sample(t))
        law = rmrc_control(puma.kinematics_at(q, q_dot), q_dot, desired, spec.gains, slice(0, 6))
        assert np.allclose(run.v_err[k], law.v_err, atol=1e-10)
        assert np.allclose(run.p_err[k], law.p_err, atol=1e-12)
        arm.plant.SetPositionsAndVelocities(context, np.concatenate([q, q_dot]))
        torque = computed_torque(*drake_dynamics(arm, context), law.acceleration)
        assert np.allclose(run.torque[k], torque, rtol=1e-9, atol=1e-9)
    assert np.all(run.lift_sign == 1.0)


def test_the_sampled_controller_python_ports_equal_its_held_sample(puma):
    """Users' ports (generalized_force, errors) and the C++ held_sample port that simulate()
    splits are the same held state; a continuous controller refuses held_sample."""
    spec = _spec(puma, control_rate_hz=1000.0, lift="hybrid")
    loop, simulator = prepare_simulation(spec, *initial_state_from_error(spec, ERROR))
    simulator.Initialize()
    simulator.AdvanceTo(0.0305)
    controller = loop.controller
    context = controller.GetMyContextFromRoot(simulator.get_context())
    held = controller.get_output_port_held_sample().Eval(context)
    n = puma.dof
    assert held.shape == (n + controller.error_size,)
    assert np.array_equal(controller.get_output_port_control().Eval(context), held[:n])
    assert np.array_equal(controller.get_output_port_errors().Eval(context), held[n:])
    log = loop.loggers["errors"].FindLog(simulator.get_context())
    assert np.array_equal(log.data()[:, -1], held[n:])  # what the loggers read
    continuous = _spec(puma)
    other, _ = prepare_simulation(continuous, *initial_state_from_error(continuous, ERROR))
    with pytest.raises(ModelError, match="holds no sample"):
        other.controller.get_output_port_held_sample()
