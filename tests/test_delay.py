"""The loop as it runs on the arm: ``qverify.linearize.linearize_arm`` (plant included, the
controller's model, sampling and a computation delay) against the reduced error dynamics,
against a discrete-time residual, and against Drake: a rate that the linearisation finds stable
without delay and unstable with one sample of it diverges in a Drake run with a ZeroOrderHold
and a one-step DiscreteTimeDelay, and settles without the delay."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import (
    ConstantVectorSource,
    DiscreteTimeDelay,
    LogVectorOutput,
    ZeroOrderHold,
)
from qverify.systems.controllers import RmrcController
from qverify.systems.plant import add_arm_to_plant

from qverify.config import load_config
from qverify.errors import ModelError
from qverify.gains import build_gains
from qverify.linearize import (
    arm_loop,
    linearize,
    linearize_arm,
    lowest_stable_rate,
    sampled_closed_loop_poles,
)
from tests.test_meshcat import EXAMPLE


@pytest.fixture(scope="module")
def puma():
    config = load_config(EXAMPLE)
    gains = build_gains(config.controller, config.task, config.gains, config.chain.dof)
    return config, gains


def test_ideal_arm_loop_has_the_reduced_poles(puma):
    """At the ideal model the continuous arm loop's poles are those of (57) (linearize)."""
    config, gains = puma
    full = linearize_arm(config.chain, gains, config.start_q)
    reduced = linearize(gains, config.chain.jacobian(config.start_q))
    assert full.nstates == 12 and full.isctime()
    assert full.state_labels[0] == "q_joint1" and full.input_labels[0] == "tau_ext_joint1"
    assert np.allclose(np.sort(full.poles().real), np.sort(reduced.poles().real), atol=1e-5)
    assert np.max(np.abs(full.poles().imag)) < 1e-5


def test_delayed_loop_obeys_its_recursion(puma):
    """x_{k+1} = Φ x_k + Γ τ_{k-1}, τ_k = K x_k, stepped by hand from the plant's own ZOH,
    against the augmented matrix of linearize_arm."""
    from qverify.lti import zoh

    config, gains = puma
    rate = 40.0
    loop = arm_loop(config.chain, gains, config.start_q)
    system = linearize_arm(config.chain, gains, config.start_q, control_rate_hz=rate,
                           delay_samples=1)  # fmt: skip
    assert system.dt == pytest.approx(1 / rate) and system.nstates == 18
    phi, gamma = zoh(loop.a_plant, loop.b_plant, 1 / rate)
    rng = np.random.default_rng(3)
    x, held = rng.normal(size=12), rng.normal(size=6)
    z = np.concatenate([x, held])
    for _ in range(5):
        x, held = phi @ x + gamma @ held, loop.feedback @ x
        z = system.A @ z
        assert np.allclose(z, np.concatenate([x, held]), rtol=1e-10, atol=1e-12)


def test_delay_raises_the_lowest_stable_rate(puma):
    config, gains = puma
    rates = [lowest_stable_rate(config.chain, gains, config.start_q, delay_samples=d)
             for d in (0, 1, 2)]  # fmt: skip
    assert rates[0] < rates[1] < rates[2]
    # Without delay, about the reduced model's figure (the velocity loop: Kv T < 2 gives
    # 20 Hz for Kv = 40; the position loop coupled to it raises it).
    assert 20.0 < rates[0] < 30.0
    for d, rate in enumerate(rates):  # the bisection brackets the boundary
        above = sampled_closed_loop_poles(config.chain, gains, config.start_q, rate * 1.01,
                                          delay_samples=d)  # fmt: skip
        below = sampled_closed_loop_poles(config.chain, gains, config.start_q, rate * 0.99,
                                          delay_samples=d)  # fmt: skip
        assert np.max(np.abs(above)) < 1.0 < np.max(np.abs(below))
    with pytest.raises(ModelError, match="delay_samples: a computation delay needs"):
        linearize_arm(config.chain, gains, config.start_q, delay_samples=1)
    with pytest.raises(ModelError, match=r"delay_samples: expected an integer >= 0"):
        sampled_closed_loop_poles(config.chain, gains, config.start_q, 100.0, delay_samples=-1)


def test_drake_delay_blocks_hold_as_modelled():
    """The held value over [t_k, t_{k+1}), fed the time itself: a ZeroOrderHold holds t_k
    (delay 0), a DiscreteTimeDelay(T, 1) holds t_{k-1} (delay 1), a ZeroOrderHold followed by
    it t_{k-2}."""
    from pydrake.systems.framework import LeafSystem

    class Clock(LeafSystem):
        def __init__(self):
            super().__init__()
            self.DeclareVectorOutputPort("t", 1, lambda c, out: out.SetAtIndex(0, c.get_time()))

    period = 0.1
    builder = DiagramBuilder()
    clock = builder.AddSystem(Clock())
    hold = builder.AddSystem(ZeroOrderHold(period, 1))
    delay = builder.AddSystem(DiscreteTimeDelay(period, 1, 1))
    both = builder.AddSystem(DiscreteTimeDelay(period, 1, 1))
    builder.Connect(clock.get_output_port(), hold.get_input_port())
    builder.Connect(clock.get_output_port(), delay.get_input_port())
    builder.Connect(hold.get_output_port(), both.get_input_port())
    logs = [LogVectorOutput(system.get_output_port(), builder, period) for system in
            (hold, delay, both)]  # fmt: skip
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(0.65)
    # A periodic log samples at t_k before the updates at t_k: it reads [t_{k-1}, t_k).
    held = [log.FindLog(simulator.get_context()).data()[0, 4:7] for log in logs]
    k = np.array([3, 4, 5])
    for samples_late, values in zip((0, 1, 2), held, strict=True):
        assert np.allclose(values, period * (k - samples_late)), (samples_late, values)


def _drake_run(config, gains, rate_hz: float, delay: bool, duration: float = 3.0,
               amplitude: float = 1e-5):
    """PUMA + continuous RMRC law (stateless), its torque sampled by a ZeroOrderHold and, with
    ``delay``, applied one period late by a DiscreteTimeDelay; desired pose constant."""
    chain = config.chain
    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(0.0))
    add_arm_to_plant(plant, chain)
    model = add_arm_to_plant(MultibodyPlant(0.0), chain)
    controller = builder.AddSystem(RmrcController(model, gains, check_start=False))
    p, xi = chain.forward_kinematics(config.start_q)
    desired = np.concatenate([p, np.zeros(6), xi, np.zeros(6)])
    source = builder.AddSystem(ConstantVectorSource(desired))
    builder.Connect(plant.get_state_output_port(), controller.get_input_port_estimated_state())
    builder.Connect(source.get_output_port(), controller.get_input_port_desired_state())
    period, n = 1.0 / rate_hz, chain.dof
    # Sampled at t_k and held: a ZeroOrderHold; sampled at t_k and applied over
    # [t_{k+1}, t_{k+2}): a one-step DiscreteTimeDelay fed by the law itself (a ZOH in front of
    # it would add a second period; see test_drake_delay_blocks_hold_as_modelled).
    last = builder.AddSystem(DiscreteTimeDelay(period, 1, n) if delay else ZeroOrderHold(period, n))
    builder.Connect(controller.get_output_port_control(), last.get_input_port())
    builder.Connect(last.get_output_port(), plant.get_actuation_input_port())
    logger = LogVectorOutput(plant.get_state_output_port(), builder, 1e-3)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    q0 = config.start_q + amplitude * np.array([1.0, -1.0, 1.0, 1.0, -1.0, 1.0])
    plant.SetPositions(plant.GetMyMutableContextFromRoot(context), q0)
    if delay:  # the buffer starts with the torque that holds the arm (no kick at t = 0)
        tau0 = controller.get_output_port_control().Eval(
            controller.GetMyContextFromRoot(context))
        last.GetMyMutableContextFromRoot(context).SetDiscreteState(np.tile(tau0, 2))
    simulator.get_mutable_integrator().set_maximum_step_size(period / 4)
    simulator.AdvanceTo(duration)
    log = logger.FindLog(simulator.get_context())
    deviation = np.max(np.abs(log.data()[:n].T - config.start_q), axis=1)
    return log.sample_times(), deviation


def test_a_rate_stable_without_delay_diverges_with_one_sample_in_drake(puma):
    config, gains = puma
    without = lowest_stable_rate(config.chain, gains, config.start_q, delay_samples=0)
    with_delay = lowest_stable_rate(config.chain, gains, config.start_q, delay_samples=1)
    rate = float(np.sqrt(without * with_delay))  # between the two boundaries
    poles_0 = sampled_closed_loop_poles(config.chain, gains, config.start_q, rate,
                                        delay_samples=0)  # fmt: skip
    poles_1 = sampled_closed_loop_poles(config.chain, gains, config.start_q, rate,
                                        delay_samples=1)  # fmt: skip
    assert np.max(np.abs(poles_0)) < 1.0 < np.max(np.abs(poles_1))
    t, settled = _drake_run(config, gains, rate, delay=False)
    start = settled[t <= 0.05].max()  # 1e-5 rad
    assert settled[t >= 2.5].max() < 1e-3 * start  # decays
    t, diverged = _drake_run(config, gains, rate, delay=True)
    assert diverged[t >= 2.0].max() > 1e3 * start  # grows (to a limit cycle, ~0.15 rad)
    # ... at the rate the dominant pole predicts, ln|z| / T, while it is small (a fit of
    # ln|δq| over 0.2 to 0.9 s averages the oscillation at arg z / T).
    window = (t >= 0.2) & (t <= 0.9)
    growth = np.polyfit(t[window], np.log(diverged[window]), 1)[0]
    assert growth == pytest.approx(np.log(np.max(np.abs(poles_1))) * rate, rel=0.1)


def test_payload_mismatch_moves_the_equilibrium_where_drake_balances_gravity(puma):
    """With controller_model.payload_scale = 2 the arm rests where the law's torque on the
    model equals the true gravity: checked with Drake's controller and plant at q_e."""
    from qverify.systems.plant import drake_dynamics, make_arm_plant

    config, gains = puma
    loop = arm_loop(config.chain, gains, config.start_q, payload_scale=2.0)
    assert 1e-6 < np.max(np.abs(loop.q_equilibrium - config.start_q)) < 0.05
    model = make_arm_plant(config.chain.with_payload_scale(2.0))
    controller = RmrcController(model, gains, check_start=False)
    context = controller.CreateDefaultContext()
    p, xi = config.chain.forward_kinematics(config.start_q)
    controller.get_input_port_desired_state().FixValue(
        context, np.concatenate([p, np.zeros(6), xi, np.zeros(6)]))
    controller.get_input_port_estimated_state().FixValue(
        context, np.concatenate([loop.q_equilibrium, np.zeros(6)]))
    torque = controller.get_output_port_control().Eval(context)
    plant = make_arm_plant(config.chain)
    plant_context = plant.plant.CreateDefaultContext()
    plant.plant.SetPositions(plant_context, loop.q_equilibrium)
    gravity = drake_dynamics(plant, plant_context)[2]
    assert np.max(np.abs(torque - gravity)) < 1e-8 * np.max(np.abs(gravity))
    system = linearize_arm(config.chain, gains, config.start_q, payload_scale=2.0)
    assert np.all(system.poles().real < 0)


def test_a_position_task_keeps_its_loop_and_leaves_self_motion_at_rest(puma):
    config, gains_pose = puma
    gains = build_gains("rmrc", "position", {"Kp": 8, "Kv": 40}, 6)
    system = linearize_arm(config.chain, gains, config.start_q, task="position")
    reduced = linearize(gains, config.chain.jacobian(config.start_q), task="position")
    poles = np.sort(system.poles().real)
    # (57) restricted to (p~, v~): -Kp (3) and -Kv (6); the arm adds three self-motion
    # positions no law acts on (s = 0).
    assert np.allclose(poles[:9], np.sort(reduced.poles().real), atol=1e-5)
    assert np.allclose(poles[9:], 0.0, atol=1e-5)
    assert system.name == "puma560_rmrc_position_arm_loop_E1"
