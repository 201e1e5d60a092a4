"""The Drake-style API: controllers from a user's MultibodyPlant, Drake port names, the sampled
controller's first torque, Drake trajectories as the desired state, and the compiled calls the
LeafSystems make (held to the numpy reference)."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.common.eigen_geometry import Quaternion
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.trajectories import PiecewisePolynomial, PiecewisePose, PiecewiseQuaternionSlerp
from qverify.systems.controllers import RacController, RmrcController
from qverify.systems.plant import (
    PlantMismatchError,
    add_arm_to_plant,
    chain_from_plant,
    make_arm_plant,
)
from qverify.systems.trajectory_source import DesiredTrajectorySource

from qverify.arms import bundled_urdf_path, load_arm
from qverify.control_laws import DesiredSample, rac_control, rmrc_control
from qverify.gains import RacGains, RmrcGains
from qverify.kernels.control import (
    controller_output_into,
    controller_pack,
    desired_pack,
    desired_state_into,
)
from qverify.kinematics import task_rows
from qverify.quaternion import quaternion_from_axis_angle, quaternion_product
from qverify.trajectory import Trajectory, Waypoint
from tests.test_kinematics import random_configurations

RMRC_GAINS_6 = RmrcGains.from_values([8, 10, 12], 8, np.diag([40, 35, 30, 45, 50, 40]), 6)
RAC_GAINS = RacGains.from_values([100, 120, 90], [20, 22, 19], 100, 20)


def _user_plant(arm: str) -> MultibodyPlant:
    """A plant as a pydrake user makes one: Drake's own parser on the arm's URDF."""
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(bundled_urdf_path(arm)))
    plant.Finalize()
    return plant


def _motion(chain, q0):
    p, xi = chain.forward_kinematics(q0)
    turn = quaternion_product(quaternion_from_axis_angle([0, 0, 1], 0.5), xi)
    tilt = quaternion_product(quaternion_from_axis_angle([1, 0, 0], -0.3), turn)
    return Trajectory(
        p, xi, [Waypoint(p + [0.0, 0.1, -0.1], turn, 2.0), Waypoint(p + [0.05, 0, 0], tilt, 1.5)]
    )


def _torque(controller, x, desired):
    context = controller.CreateDefaultContext()
    controller.get_input_port_estimated_state().FixValue(context, x)
    controller.get_input_port_desired_state().FixValue(context, desired)
    torque = controller.get_output_port_control().Eval(context)
    errors = controller.get_output_port_errors().Eval(context)
    return torque, errors


# ------------------------------------------------------------------ compiled calls vs reference
@pytest.mark.parametrize("arm", ["puma560", "panda"])
@pytest.mark.parametrize("task", ["pose", "position"])
def test_controller_kernel_matches_the_numpy_laws(arm, task, rng):
    """The one compiled call per evaluation against qverify.control_laws, both laws."""
    chain = load_arm(arm)
    n = chain.dof
    rmrc_gains = RmrcGains.from_values([8, 10, 12], 8, np.diag(np.linspace(30, 50, n)), n)
    rows = task_rows(task)
    trajectory = _motion(chain, chain.named_pose("ready" if arm == "panda" else "qn"))
    for q in random_configurations(chain, rng, 10):
        q_dot = rng.uniform(-1, 1, n)
        desired_vector = trajectory.sample(rng.uniform(0, 3.5))
        desired = DesiredSample.from_vector(desired_vector)
        sample = chain.kinematics_at(q, q_dot)
        for sign in (1.0, -1.0):
            for gains in (rmrc_gains, RAC_GAINS):
                out = np.full(n + max(7 + n, 13) + 1, np.nan)
                controller_output_into(
                    np.concatenate([q, q_dot]), desired_vector, sign,
                    *controller_pack(chain, gains, task), out,
                )  # fmt: skip
                if isinstance(gains, RmrcGains):
                    ref = rmrc_control(sample, q_dot, desired, gains, rows, sign)
                    errors = np.concatenate([ref.p_err, [ref.eta_err], ref.eps_err, ref.v_err])
                else:
                    redundant = n > rows.stop - rows.start
                    ref = rac_control(
                        sample, q_dot, desired, gains, rows, sign,
                        null_damping=gains.null_damping(n, task) if redundant else None,
                    )  # fmt: skip
                    errors = np.concatenate(
                        [ref.p_err, ref.p_err_dot, [ref.eta_err], ref.eps_err, ref.w_err]
                    )
                # Two algorithms (elimination against numpy's SVD pseudoinverse) round apart
                # by about eps times the condition number of the task Jacobian.
                conditioning = max(1.0, float(np.linalg.cond(sample.jacobian[rows])))
                scale = (1.0 + np.max(np.abs(ref.acceleration))) * conditioning
                assert np.max(np.abs(out[:n] - ref.acceleration)) < 1e-12 * scale
                assert np.max(np.abs(out[n : n + errors.size] - errors)) < 1e-12 * scale
                assert out[n + errors.size] == sign


@pytest.mark.parametrize("interpolation", ["slerp", "angle_axis"])
def test_compiled_desired_state_matches_trajectory_sample(interpolation):
    chain = load_arm("puma560")
    p, xi = chain.forward_kinematics(chain.named_pose("qn"))
    waypoints, orientation = [], xi
    for k, (axis, angle) in enumerate([([0, 0, 1], 0.5), ([1, 0, 0], 0.4), ([0, 1, 0], -2.9)]):
        orientation = quaternion_product(quaternion_from_axis_angle(axis, angle), orientation)
        waypoints.append(Waypoint(p + 0.05 * np.array([1, k % 2, -1]), orientation, 1.0 + k))
    trajectory = Trajectory(p, xi, waypoints, interpolation=interpolation, start_time=0.5)
    pack = desired_pack(trajectory)
    out = np.zeros(19)
    times = np.concatenate([np.linspace(-1.0, 8.0, 1801), trajectory.boundaries])
    for t in times:
        desired_state_into(t, *pack, out)
        assert np.max(np.abs(out - trajectory.sample(t))) < 1e-12
    assert desired_pack(Trajectory(p, xi, waypoints, interpolation="squad")) is None
    assert desired_pack(Trajectory(p, xi, waypoints, time_law="trapezoidal")) is None


# ------------------------------------------------------------ controllers from a user's plant
@pytest.mark.parametrize(
    ("arm", "controller_class", "gains"),
    [("ur5e", RmrcController, RMRC_GAINS_6), ("panda", RacController, RAC_GAINS)],
)
def test_controller_from_user_plant_gives_the_bundled_chains_torques(
    arm, controller_class, gains, rng
):
    """Drake's parser on the URDF and the frame name, against the bundled chain's ArmPlant."""
    chain = load_arm(arm)
    user = controller_class(_user_plant(arm), gains, chain.tool_name)
    bundled = controller_class(make_arm_plant(chain), gains)
    assert user.chain.joint_names == chain.joint_names
    trajectory = _motion(chain, chain.named_pose("ready"))
    for q in random_configurations(chain, rng, 12):
        x = np.concatenate([q, rng.uniform(-1, 1, chain.dof)])
        desired = trajectory.sample(rng.uniform(0, 3.5))
        torque_user, errors_user = _torque(user, x, desired)
        torque_bundled, errors_bundled = _torque(bundled, x, desired)
        scale = 1.0 + np.max(np.abs(torque_bundled))
        assert np.max(np.abs(torque_user - torque_bundled)) < 1e-9 * scale
        assert np.max(np.abs(errors_user - errors_bundled)) < 1e-9


def test_chain_derived_from_plant_matches_the_urdf_loader():
    """qverify.urdf reads the file; chain_from_plant reads Drake's parse of the same file."""
    for arm in ("puma560", "ur5e", "panda"):
        reference = load_arm(arm)
        derived = chain_from_plant(_user_plant(arm), reference.tool_name)
        assert derived.joint_names == reference.joint_names
        assert derived.link_names == reference.link_names
        q = np.linspace(-0.5, 0.7, reference.dof)
        assert np.allclose(derived.jacobian(q), reference.jacobian(q), atol=1e-12)
        p_ref, xi_ref = reference.forward_kinematics(q)
        p, xi = derived.forward_kinematics(q)
        assert np.allclose(p, p_ref, atol=1e-12) and np.allclose(xi, xi_ref, atol=1e-12)
        assert np.array_equal(derived.effort_limits, reference.effort_limits)
        assert np.array_equal(derived.lower_limits, reference.lower_limits)
        assert np.allclose(
            [j.reflected_inertia for j in derived.joints],
            [j.reflected_inertia for j in reference.joints],
            rtol=1e-12,
        )


def test_wrong_end_effector_frame_is_named_in_the_error():
    chain = load_arm("ur5e")
    plant = _user_plant("ur5e")
    with pytest.raises(PlantMismatchError, match=r"end_effector_frame 'link6'.*tool0.*disagrees"):
        RmrcController(plant, RMRC_GAINS_6, "link6", chain=chain)
    # A frame that only three joints move cannot carry the six-dof controller.
    with pytest.raises(PlantMismatchError, match=r"'link3'.*3 joint\(s\) on the path"):
        RmrcController(plant, RMRC_GAINS_6, "link3")
    with pytest.raises(PlantMismatchError, match=r"frame of the plant, found 'flange'"):
        RmrcController(plant, RMRC_GAINS_6, "flange")
    # A chain whose joint names are not the plant's.
    with pytest.raises(PlantMismatchError, match=r"chain joint 'joint1'"):
        RmrcController(plant, RMRC_GAINS_6, "tool0", chain=load_arm("puma560"))


def test_chain_with_a_wrong_joint_offset_is_caught_at_that_joint():
    from dataclasses import replace

    chain = load_arm("ur5e")
    joints = list(chain.joints)
    joints[3] = replace(joints[3], origin_position=joints[3].origin_position + [0, 0, 0.01])
    wrong = replace(chain, joints=joints)
    wrong.__post_init__()
    with pytest.raises(PlantMismatchError, match=r"joint 'wrist_1_joint'.*position off by 0.01"):
        RmrcController(_user_plant("ur5e"), RMRC_GAINS_6, "tool0", chain=wrong)


def test_port_names_follow_drake_and_old_names_warn():
    controller = RmrcController(make_arm_plant(load_arm("puma560")), RMRC_GAINS_6)
    assert controller.get_input_port_estimated_state().get_name() == "estimated_state"
    assert controller.get_input_port_desired_state().get_name() == "desired_state"
    assert controller.get_output_port_control().get_name() == "generalized_force"
    assert controller.get_output_port_generalized_force().get_name() == "generalized_force"
    with pytest.warns(DeprecationWarning, match="get_output_port_control"):
        assert controller.get_torque_output_port().get_name() == "generalized_force"
    with pytest.raises(Exception, match="end_effector_frame: expected a Frame"):
        RmrcController(_user_plant("puma560"), RMRC_GAINS_6)


# ------------------------------------------------------------------ the sampled first torque
def test_sampled_controller_first_torque_is_right_without_set_initial_state():
    """At t = 0 the held torque equals the continuous law at the initial state and the value
    the first periodic sample holds; no call beyond Initialize()."""
    chain = load_arm("puma560")
    q0 = chain.named_pose("qn")
    trajectory = _motion(chain, q0)
    x0 = np.concatenate([q0 + 0.05, np.full(chain.dof, 0.1)])

    def loop(period):
        builder = DiagramBuilder()
        plant = builder.AddSystem(MultibodyPlant(0.0))
        add_arm_to_plant(plant, chain)
        model = MultibodyPlant(0.0)
        add_arm_to_plant(model, chain)
        controller = builder.AddSystem(
            RmrcController(model, RMRC_GAINS_6, chain.tool_name, control_period=period)
        )
        source = builder.AddSystem(DesiredTrajectorySource(trajectory))
        builder.Connect(plant.get_state_output_port(), controller.get_input_port_estimated_state())
        builder.Connect(
            source.get_output_port_desired_state(), controller.get_input_port_desired_state()
        )
        builder.Connect(controller.get_output_port_control(), plant.get_actuation_input_port())
        simulator = Simulator(builder.Build())
        plant.SetPositionsAndVelocities(
            plant.GetMyMutableContextFromRoot(simulator.get_mutable_context()), x0
        )
        return simulator, controller

    continuous, continuous_controller = loop(None)
    reference = continuous_controller.get_output_port_control().Eval(
        continuous_controller.GetMyContextFromRoot(continuous.get_context())
    )
    sampled, controller = loop(1e-3)
    sampled.Initialize()
    port = controller.get_output_port_control()
    first = port.Eval(controller.GetMyContextFromRoot(sampled.get_context())).copy()
    sampled.AdvanceTo(0.5e-3)  # after the periodic sample at t = 0, before the next one
    held = port.Eval(controller.GetMyContextFromRoot(sampled.get_context()))
    assert np.max(np.abs(reference)) > 1.0
    assert np.max(np.abs(first - reference)) < 1e-12 * np.max(np.abs(reference))
    assert np.max(np.abs(held - first)) < 1e-12 * np.max(np.abs(reference))


# ------------------------------------------------------------------- Drake trajectories
def _drake_pair(trajectory: Trajectory, step: float):
    """Drake's representation of the same path: the position's quintic segments exactly (a
    degree-5 Lagrange polynomial through 6 samples of each segment) and the orientation as a
    PiecewiseQuaternionSlerp through samples ``step`` apart."""
    pieces = None
    for begin, end in zip(trajectory.boundaries[:-1], trajectory.boundaries[1:], strict=True):
        times = np.linspace(begin, end, 6)
        values = np.stack([trajectory.sample(t)[0:3] for t in times])  # p is continuous
        piece = PiecewisePolynomial.LagrangeInterpolatingPolynomial(times, values.T)
        if pieces is None:
            pieces = piece
        else:
            pieces.ConcatenateInTime(piece)
    knots = np.arange(trajectory.start_time, trajectory.end_time + step / 2, step)
    quaternions = [Quaternion(trajectory.sample(t)[9:13]) for t in knots]
    return pieces, PiecewiseQuaternionSlerp(knots, quaternions), knots


def test_drake_trajectory_source_matches_qverify_trajectory_samples():
    chain = load_arm("puma560")
    trajectory = _motion(chain, chain.named_pose("qn"))
    step = 1e-3
    position, orientation, knots = _drake_pair(trajectory, step)
    # PiecewisePose needs one set of segment times: the position as a cubic Hermite spline
    # through (p, p_dot) samples at the orientation's knots (error O(step^4) in p).
    samples = np.stack([trajectory.sample(t) for t in knots])
    hermite = PiecewisePolynomial.CubicHermite(knots, samples[:, 0:3].T, samples[:, 3:6].T)
    # (source, tolerance on p, p_dot, p_ddot): exact quintic pieces / the Hermite spline.
    sources = (
        (DesiredTrajectorySource(position=position, orientation=orientation), 1e-9, 1e-9, 1e-9),
        (DesiredTrajectorySource(PiecewisePose(hermite, orientation)), 1e-12, 1e-7, 1e-2),
    )
    for source, p_tol, v_tol, a_tol in sources:
        context = source.CreateDefaultContext()
        port = source.get_output_port_desired_state()
        for t in np.linspace(0.0, trajectory.end_time, 97)[1:-1]:
            # Mid-knot times: the slerp's chord is where Drake and qverify differ most.
            t_mid = knots[np.searchsorted(knots, t) - 1] + step / 2
            context.SetTime(t_mid)
            drake = port.Eval(context)
            ours = trajectory.sample(t_mid)
            assert np.max(np.abs(drake[0:3] - ours[0:3])) < p_tol
            assert np.max(np.abs(drake[3:6] - ours[3:6])) < v_tol
            assert np.max(np.abs(drake[6:9] - ours[6:9])) < a_tol
            # Slerp between samples step apart, at the midpoint: xi to O(step^2 |w_dot|),
            # w (the chord's rate) to O(step^2) as well.
            assert np.max(np.abs(drake[9:13] - ours[9:13])) < 1e-6
            assert np.max(np.abs(drake[13:16] - ours[13:16])) < 1e-5
            assert np.allclose(drake[16:19], 0.0)  # slerp: constant w within a segment
        context.SetTime(knots[40])
        assert np.max(np.abs(port.Eval(context)[9:13] - trajectory.sample(knots[40])[9:13])) < 1e-12
        # Held after the end, with zero rates.
        context.SetTime(trajectory.end_time + 1.0)
        held = port.Eval(context)
        assert np.max(np.abs(held[0:3] - trajectory.sample(trajectory.end_time + 1)[0:3])) < 1e-9
        assert np.allclose(held[[*range(3, 9), *range(13, 19)]], 0.0)


def test_drake_trajectory_quaternion_sign_is_aligned_on_request():
    chain = load_arm("puma560")
    q0 = chain.named_pose("qn")
    _, xi0 = chain.forward_kinematics(q0)
    position = PiecewisePolynomial.FirstOrderHold([0.0, 1.0], np.zeros((3, 2)))
    flipped = PiecewiseQuaternionSlerp([0.0, 1.0], [Quaternion(-xi0), Quaternion(-xi0)])
    as_given = DesiredTrajectorySource(position=position, orientation=flipped)
    aligned = DesiredTrajectorySource(position=position, orientation=flipped, align_with=xi0)
    for source, sign in ((as_given, -1.0), (aligned, 1.0)):
        context = source.CreateDefaultContext()
        np.testing.assert_allclose(source.GetOutputPort("xi_d").Eval(context), sign * xi0)
    with pytest.raises(Exception, match=r"position: expected a 3x1 PiecewisePolynomial, found 2x1"):
        DesiredTrajectorySource(
            position=PiecewisePolynomial.FirstOrderHold([0.0, 1.0], np.zeros((2, 2))),
            orientation=flipped,
        )


def test_docs_examples_run(tmp_path):
    """Every python block of docs/drake_api.md runs as written, and the pydrake example
    reaches its goal."""
    import re
    import subprocess
    import sys
    from pathlib import Path

    text = (Path(__file__).parent.parent / "docs" / "drake_api.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) == 3
    # One interpreter for both blocks (they share no names that clash): half the start-up.
    script = tmp_path / "examples.py"
    script.write_text("\n".join(blocks))
    result = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 0, result.stderr
    outputs = [result.stdout]
    match = re.search(r"final position error: (\S+) m, eta~ = (\S+)", outputs[0])
    assert float(match.group(1)) < 1e-3 and float(match.group(2)) > 0.9999
    # The whole loop's Linearize contains the reduced error dynamics' poles (square arm: equal).
    distance = re.search(r"max distance to the reduced \(57\) poles: (\S+)", outputs[0])
    assert float(distance.group(1)) < 1e-6


def test_floating_base_is_refused_with_a_hint():
    """Without the world weld Drake gives the base a floating joint: refused, with the fix."""
    import re

    from qverify.urdf import chain_to_urdf

    urdf = re.sub(r'\s*<link name="world"/>', "", chain_to_urdf(load_arm("ur5e")))
    urdf = re.sub(r'\s*<joint name="world_to_base".*?</joint>', "", urdf, flags=re.S)
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModelsFromString(urdf, "urdf")
    plant.Finalize()
    with pytest.raises(PlantMismatchError, match=r"floating.*WeldFrames"):
        chain_from_plant(plant, "tool0")
