"""Scalar conversion the Drake way: the controllers and the trajectory source as
``TemplateSystem``s, ``Linearize`` of a controller and of the whole closed loop (held to
finite differences of the double system and to the reduced error dynamics' poles), and the
footguns: an accidental E2 start, a singular J and a foreign Frame are refused."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd
from pydrake.multibody.plant import MultibodyPlant
from pydrake.symbolic import Expression, Variable
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Linearize
from pydrake.trajectories import PiecewisePose
from qverify.systems.controllers import (
    RacController,
    RmrcController,
    SingularJacobianError,
    StartOnOtherSheetError,
)
from qverify.systems.plant import PlantMismatchError, add_arm_to_plant, make_arm_plant
from qverify.systems.simulation import linearize_system
from qverify.systems.trajectory_source import DesiredTrajectorySource

from qverify.arms import load_arm
from qverify.errors import ModelError
from qverify.gains import RacGains, RmrcGains
from qverify.linearize import linearize
from tests.test_drake_api import _motion, _user_plant
from tests.test_kinematics import random_configurations

RAC_GAINS = RacGains.from_values([100, 120, 90], [20, 22, 19], 100, 20)


def _rmrc_gains(n: int) -> RmrcGains:
    return RmrcGains.from_values([8, 10, 12], [6, 7, 8], np.diag(np.linspace(30, 50, n)), n)


def _start(arm: str):
    chain = load_arm(arm)
    return chain, chain.named_pose("ready" if arm == "panda" else "qn")


def _fixed(system, x, desired):
    context = system.CreateDefaultContext()
    system.get_input_port_estimated_state().FixValue(context, x)
    system.get_input_port_desired_state().FixValue(context, desired)
    return context


def _values(vector) -> np.ndarray:
    return np.array([v.value() if isinstance(v, AutoDiffXd) else v.Evaluate() for v in vector])


# ------------------------------------------------------------------ AutoDiffXd = double
@pytest.mark.parametrize("arm", ["puma560", "panda"])
@pytest.mark.parametrize("task", ["pose", "position"])
def test_autodiff_and_symbolic_torques_equal_the_double_torques(arm, task, rng):
    """The scalar-generic reference law (object arrays, Drake's AutoDiffXd/Expression
    plant) against the compiled double path, at random states and desired samples."""
    chain, q0 = _start(arm)
    trajectory = _motion(chain, q0)
    for controller in (
        RmrcController(make_arm_plant(chain), _rmrc_gains(chain.dof), task=task),
        RacController(make_arm_plant(chain), RAC_GAINS, task=task),
    ):
        autodiff, symbolic = controller.ToAutoDiffXd(), controller.ToSymbolic()
        for q in random_configurations(chain, rng, 4):
            x = np.concatenate([q, rng.uniform(-1, 1, chain.dof)])
            desired = trajectory.sample(rng.uniform(0, 3.5))
            double = _fixed(controller, x, desired)
            torque = controller.get_output_port_control().Eval(double)
            errors = controller.get_output_port_errors().Eval(double)
            scale = 1.0 + np.max(np.abs(torque))
            for other in (autodiff, symbolic):
                context = _fixed(other, x, desired)
                other_torque = _values(other.get_output_port_control().Eval(context))
                other_errors = _values(other.get_output_port_errors().Eval(context))
                assert np.max(np.abs(other_torque - torque)) < 1e-12 * scale
                error_scale = 1.0 + np.max(np.abs(errors))
                assert np.max(np.abs(other_errors - errors)) < 1e-12 * error_scale


def test_symbolic_state_is_refused_with_the_reason():
    chain, q0 = _start("puma560")
    symbolic = RmrcController(make_arm_plant(chain), _rmrc_gains(6)).ToSymbolic()
    x = [Expression(Variable(f"q{i}")) for i in range(6)] + [Expression(0.0)] * 6
    context = _fixed(symbolic, x, _motion(chain, q0).sample(0.0))
    with pytest.raises(ModelError, match="pivots its task solve on values"):
        symbolic.get_output_port_control().Eval(context)


# ------------------------------------------------------------------ Linearize: controller
def _central_difference(function, x0, step=1e-6):
    columns = []
    for i in range(x0.size):
        dx = np.zeros_like(x0)
        dx[i] = step
        columns.append((function(x0 + dx) - function(x0 - dx)) / (2 * step))
    return np.stack(columns, axis=1)


@pytest.mark.parametrize("arm", ["puma560", "panda"])
def test_linearize_of_a_controller_matches_finite_differences(arm, rng):
    chain, q0 = _start(arm)
    trajectory = _motion(chain, q0)
    desired = trajectory.sample(1.1)
    for controller in (
        RmrcController(make_arm_plant(chain), _rmrc_gains(chain.dof)),
        RacController(make_arm_plant(chain), RAC_GAINS),
    ):
        assert controller.num_discrete_state_groups() == 0  # no hidden state
        x0 = np.concatenate([q0 + rng.uniform(-0.2, 0.2, chain.dof), rng.uniform(-1, 1, chain.dof)])
        context = _fixed(controller, x0, desired)
        linear = Linearize(controller, context)  # input 0: estimated_state, output 0: torque

        def torque(x, controller=controller):
            return controller.get_output_port_control().Eval(_fixed(controller, x, desired))

        reference = _central_difference(torque, x0)
        scale = 1.0 + np.max(np.abs(reference))
        assert np.max(np.abs(linear.D() - reference)) < 1e-6 * scale
        assert np.max(np.abs(reference)) > 1.0  # not a trivially zero Jacobian


def test_linearize_of_a_sampled_controller_raises_a_python_exception():
    chain, q0 = _start("puma560")
    sampled = RmrcController(make_arm_plant(chain), _rmrc_gains(6), control_period=1e-3)
    context = _fixed(sampled, np.concatenate([q0, np.zeros(6)]), _motion(chain, q0).sample(0.0))
    with pytest.raises(ModelError, match="sampled controller.*not scalar-convertible"):
        Linearize(sampled, context)
    with pytest.raises(ModelError, match="held torque is a discrete state"):
        sampled.ToAutoDiffXd()


# ------------------------------------------------------------------ Linearize: whole loop
def _closed_loop(chain, controller_factory, trajectory, period=None):
    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(0.0))
    add_arm_to_plant(plant, chain)
    model = MultibodyPlant(0.0)
    add_arm_to_plant(model, chain)  # the ideal model: a copy of the plant's arm
    controller = builder.AddSystem(controller_factory(model, period))
    source = builder.AddSystem(DesiredTrajectorySource(trajectory))
    builder.Connect(plant.get_state_output_port(), controller.get_input_port_estimated_state())
    builder.Connect(
        source.get_output_port_desired_state(), controller.get_input_port_desired_state()
    )
    builder.Connect(controller.get_output_port_control(), plant.get_actuation_input_port())
    return builder.Build(), plant


@pytest.mark.parametrize(
    ("arm", "law"), [("puma560", "rmrc"), ("puma560", "rac"), ("panda", "rac")]
)
def test_linearize_of_the_closed_loop_at_e1(arm, law):
    """Plant + source + controller at E1 (the arm at the trajectory's start, at rest): A
    against central differences of the double diagram's derivatives, and its eigenvalues
    contain the reduced error dynamics' poles (qverify.linearize, the same gains and J)."""
    chain, q0 = _start(arm)
    trajectory = _motion(chain, q0)
    gains = _rmrc_gains(chain.dof) if law == "rmrc" else RAC_GAINS
    cls = RmrcController if law == "rmrc" else RacController

    def factory(model, period):
        return cls(model, gains, chain.tool_name, control_period=period)

    diagram, plant = _closed_loop(chain, factory, trajectory)
    context = diagram.CreateDefaultContext()
    x0 = np.concatenate([q0, np.zeros(chain.dof)])
    plant.SetPositionsAndVelocities(plant.GetMyMutableContextFromRoot(context), x0)
    linear = Linearize(diagram, context, equilibrium_check_tolerance=1e-9)

    def derivatives(x):
        trial = diagram.CreateDefaultContext()
        plant.SetPositionsAndVelocities(plant.GetMyMutableContextFromRoot(trial), x)
        return diagram.EvalTimeDerivatives(trial).CopyToVector()

    reference = _central_difference(derivatives, x0)
    scale = 1.0 + np.max(np.abs(reference))
    assert np.max(np.abs(linear.A() - reference)) < 1e-6 * scale
    poles = np.linalg.eigvals(linear.A())
    reduced = linearize(gains, chain.jacobian(q0)).poles()
    assert poles.size == 2 * chain.dof and reduced.size <= poles.size
    for pole in reduced:  # each reduced pole is a closed-loop eigenvalue
        assert np.min(np.abs(poles - pole)) < 1e-6 * (1.0 + abs(pole))
    assert np.all(poles.real < 0.0) if arm == "puma560" else np.all(poles.real <= 1e-9)

    # The same loop with a sampled controller: a Python exception with the reason.
    sampled, sampled_plant = _closed_loop(chain, factory.__call__, trajectory, period=1e-3)
    sampled_context = sampled.CreateDefaultContext()
    with pytest.raises(ModelError, match="mixes continuous state with the discrete"):
        linearize_system(sampled, sampled_context)
    assert linearize_system(diagram, context).A().shape == linear.A().shape


def test_trajectory_source_converts_and_refuses_a_time_gradient():
    chain, q0 = _start("puma560")
    trajectory = _motion(chain, q0)
    source = DesiredTrajectorySource(trajectory)
    for other in (source.ToAutoDiffXd(), source.ToSymbolic()):
        context = other.CreateDefaultContext()
        context.SetTime(1.3)
        values = _values(other.get_output_port_desired_state().Eval(context))
        assert np.max(np.abs(values - trajectory.sample(1.3))) < 1e-12
        xi_d = _values(other.GetOutputPort("xi_d").Eval(context))
        assert np.array_equal(xi_d, values[9:13])
    autodiff = source.ToAutoDiffXd()
    context = autodiff.CreateDefaultContext()
    context.SetTime(AutoDiffXd(1.0, [1.0]))
    with pytest.raises(ModelError, match="time: expected a time without a gradient"):
        autodiff.get_output_port_desired_state().Eval(context)


# ------------------------------------------------------------------ footguns
def _ur5e_drake_loop(q0, *, align, **options):
    """The documented pydrake loop on the UR5e, with a PiecewisePose from X_WE(q0)."""
    chain = load_arm("ur5e")
    builder = DiagramBuilder()
    plant = builder.AddSystem(_user_plant_unfinalized())
    model = _user_plant("ur5e")
    controller = builder.AddSystem(
        RmrcController(model, _rmrc_gains(6), "tool0", **options)
    )
    model_context = model.CreateDefaultContext()
    model.SetPositions(model_context, q0)
    X_WE0 = model.CalcRelativeTransform(  # noqa: N806 (Drake monogram)
        model_context, model.world_frame(), model.GetFrameByName("tool0")
    )
    pose = PiecewisePose.MakeLinear([0.0, 1.0], [X_WE0, X_WE0])
    _, xi0 = chain.forward_kinematics(q0)
    source = builder.AddSystem(DesiredTrajectorySource(pose, align_with=xi0 if align else None))
    builder.Connect(plant.get_state_output_port(), controller.get_input_port_estimated_state())
    builder.Connect(
        source.get_output_port_desired_state(), controller.get_input_port_desired_state()
    )
    builder.Connect(controller.get_output_port_control(), plant.get_actuation_input_port())
    simulator = Simulator(builder.Build())
    plant.SetPositions(plant.GetMyMutableContextFromRoot(simulator.get_mutable_context()), q0)
    drake_xi = X_WE0.rotation().ToQuaternion().wxyz()
    return simulator, controller, float(drake_xi @ xi0)


def _user_plant_unfinalized():
    from pydrake.multibody.parsing import Parser

    from qverify.arms import bundled_urdf_path

    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(bundled_urdf_path("ur5e")))
    plant.Finalize()
    return plant


def test_an_accidental_e2_start_is_refused_and_an_explicit_one_runs():
    q0 = np.array([0.0, -1.57, 1.57, -1.57, -1.57, 4.0])  # within the ±2π limits
    simulator, _, alignment = _ur5e_drake_loop(q0, align=False)
    assert alignment < 0.0  # Drake's quaternion of X_WE(q0) is on the other sheet here
    with pytest.raises(StartOnOtherSheetError, match=r"eta~\(0\) = -1.*align_with"):
        simulator.Initialize()
    # Aligned: E1, nothing moves.
    simulator, controller, _ = _ur5e_drake_loop(q0, align=True)
    simulator.AdvanceTo(0.05)
    errors = controller.get_output_port_errors().Eval(
        controller.GetMyContextFromRoot(simulator.get_context())
    )
    assert errors[3] == pytest.approx(1.0, abs=1e-9)
    # An E2 start on purpose stays possible.
    simulator, controller, _ = _ur5e_drake_loop(q0, align=False, check_start=False)
    simulator.Initialize()
    errors = controller.get_output_port_errors().Eval(
        controller.GetMyContextFromRoot(simulator.get_context())
    )
    assert errors[3] == pytest.approx(-1.0, abs=1e-9)


@pytest.mark.parametrize("cls", [RmrcController, RacController])
def test_a_singular_jacobian_raises_naming_the_configuration(cls):
    chain = load_arm("panda")
    gains = _rmrc_gains(7) if cls is RmrcController else RAC_GAINS
    controller = cls(make_arm_plant(chain), gains)
    q = np.zeros(7)
    assert np.linalg.svd(chain.jacobian(q), compute_uv=False)[-1] < 1e-12  # singular here
    x = np.concatenate([q, np.zeros(7)])
    desired = _motion(chain, chain.named_pose("ready")).sample(0.0)
    for system in (controller, controller.ToAutoDiffXd()):
        context = _fixed(system, x, desired)
        with pytest.raises(SingularJacobianError, match=r"singular at q = \[0.0, 0.0"):
            system.get_output_port_control().Eval(context)


def test_a_frame_of_another_plant_is_refused():
    plant, other = _user_plant("ur5e"), _user_plant("ur5e")
    with pytest.raises(PlantMismatchError, match="'tool0' of another MultibodyPlant"):
        RmrcController(plant, _rmrc_gains(6), other.GetFrameByName("tool0"))
    controller = RmrcController(plant, _rmrc_gains(6), plant.GetFrameByName("tool0"))
    assert controller.chain.tool_name == "tool0"
