"""The bundled arms: their URDF files read by Drake's own parser against qverify's models, their
published figures against closed forms, and their named poses against their limits."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable, JointIndex
from qverify.systems.plant import make_arm_plant, paper_jacobian_from_drake

from qverify.arms import BUNDLED_ARMS, bundled_urdf_path, bundled_urdf_text, load_arm
from qverify.arms import panda as panda_module
from qverify.arms import puma560 as puma_module
from qverify.kinematics import LinkInertia, singularity_margin
from qverify.quaternion import matrix_from_quaternion
from tests.test_kinematics import random_configurations

WITH_URDF = ["puma560", "ur5e", "panda"]


def _parsed(text_or_path, *, from_string: bool = False) -> MultibodyPlant:
    """A plant holding the file as Drake's own parser reads it (no weld added here)."""
    plant = MultibodyPlant(0.0)
    parser = Parser(plant)
    if from_string:
        parser.AddModelsFromString(text_or_path, "urdf")
    else:
        parser.AddModels(str(text_or_path))
    plant.Finalize()
    return plant


@pytest.fixture(scope="module", params=WITH_URDF)
def parsed_arm(request):
    chain = load_arm(request.param)
    plant = _parsed(bundled_urdf_path(request.param))
    positions = [plant.GetJointByName(name).position_start() for name in chain.joint_names]
    velocities = [plant.GetJointByName(name).velocity_start() for name in chain.joint_names]
    return chain, plant, positions, velocities


def _configure(plant, context, positions, q):
    q_drake = np.zeros(plant.num_positions())
    q_drake[positions] = q
    plant.SetPositions(context, q_drake)


# ------------------------------------------------------------------ the files themselves
@pytest.mark.parametrize("name", WITH_URDF)
def test_shipped_urdf_is_written_from_the_python_model(name):
    """Regenerate with ``qverify.arms.write_bundled_urdfs()`` if this fails."""
    assert bundled_urdf_path(name).read_text() == bundled_urdf_text(name)


@pytest.mark.parametrize("name", WITH_URDF)
def test_every_limit_has_the_four_attributes_the_urdf_spec_requires(name):
    root = ET.parse(bundled_urdf_path(name)).getroot()
    moving = [j for j in root.findall("joint") if j.get("type") != "fixed"]
    assert len(moving) == load_arm(name).dof
    for joint in moving:
        assert joint.get("type") in ("revolute", "prismatic"), joint.get("name")
        limit = joint.find("limit")
        assert limit is not None, joint.get("name")
        values = {key: float(limit.get(key)) for key in ("lower", "upper", "effort", "velocity")}
        assert all(np.isfinite(v) for v in values.values()), (joint.get("name"), values)
        assert values["lower"] < values["upper"]
        assert values["effort"] > 0 and values["velocity"] > 0


@pytest.mark.parametrize("name", WITH_URDF)
def test_world_link_welds_the_base_and_qverify_reads_from_the_base(name):
    root = ET.parse(bundled_urdf_path(name)).getroot()
    chain = load_arm(name)
    (weld,) = [j for j in root.findall("joint") if j.find("parent").get("link") == "world"]
    assert weld.get("type") == "fixed"
    assert weld.find("child").get("link") == chain.base_link
    read_back = load_arm(f"{name}_urdf")
    assert read_back.base_link == chain.base_link
    assert read_back.frame_names == chain.frame_names


def test_parser_gives_a_welded_arm_with_the_models_limits(parsed_arm):
    chain, plant, positions, velocities = parsed_arm
    assert plant.num_positions() == chain.dof
    assert plant.num_velocities() == chain.dof
    assert not plant.GetFloatingBaseBodies()
    kinds = {plant.get_joint(JointIndex(i)).type_name() for i in range(plant.num_joints())}
    assert kinds == {"revolute", "weld"}
    assert plant.num_actuators() == chain.dof
    assert np.array_equal(plant.GetPositionLowerLimits()[positions], chain.lower_limits)
    assert np.array_equal(plant.GetPositionUpperLimits()[positions], chain.upper_limits)
    assert np.array_equal(plant.GetVelocityUpperLimits()[velocities], chain.velocity_limits)
    for joint in chain.joints:
        actuator = plant.GetJointActuatorByName(f"{joint.name}_motor")
        assert actuator.effort_limit() == joint.effort
        assert actuator.default_reflected_inertia() == pytest.approx(joint.reflected_inertia)


# --------------------------------------------------- Drake's parser against qverify's model
def test_fk_and_jacobian_of_parsed_file_match_the_chain(parsed_arm, rng):
    """Tool pose and geometric Jacobian at 200 configurations, to 1e-12. Drake's rows are
    [w; v], the chain's [v; w] (27); paper_jacobian_from_drake reorders."""
    chain, plant, positions, velocities = parsed_arm
    context = plant.CreateDefaultContext()
    tool = plant.GetFrameByName(chain.tool_name)
    worst = 0.0
    for q in random_configurations(chain, rng, 200):
        _configure(plant, context, positions, q)
        pose = plant.CalcRelativeTransform(context, plant.world_frame(), tool)
        p, xi = chain.forward_kinematics(q)
        jacobian_wv = plant.CalcJacobianSpatialVelocity(
            context,
            JacobianWrtVariable.kV,
            tool,
            np.zeros(3),
            plant.world_frame(),
            plant.world_frame(),
        )
        jacobian = paper_jacobian_from_drake(jacobian_wv)[:, velocities]
        worst = max(
            worst,
            np.max(np.abs(pose.translation() - p)),
            np.max(np.abs(pose.rotation().matrix() - matrix_from_quaternion(xi))),
            np.max(np.abs(jacobian - chain.jacobian(q))),
        )
    assert worst < 1e-12


def _parsed_link_inertia(plant, link: str) -> LinkInertia:
    """The inertia Drake's parser gave ``link``, about its centre of mass, in the link frame."""
    spatial = plant.GetBodyByName(link).default_spatial_inertia()
    mass, com = spatial.get_mass(), spatial.get_com()
    about_origin = spatial.CalcRotationalInertia().CopyToFullMatrix3()
    central = about_origin - mass * (com @ com * np.eye(3) - np.outer(com, com))
    return LinkInertia(mass, com, central)


def test_mass_matrix_and_gravity_of_parsed_file_match_make_arm_plant(parsed_arm, rng):
    """M(q) and g(q) of Drake's parser on the shipped file against make_arm_plant on the Python
    model, both with reflected rotor inertia, to 1e-12 relative, at 200 configurations.

    Every link's inertia comes through the file unchanged: Drake's parser replaces an inertia
    that breaks the triangle inequality by a sphere, and no bundled link has one any more (the
    PUMA 560's link 3 did; see :mod:`qverify.arms.puma560`)."""
    chain, plant, positions, velocities = parsed_arm
    for joint in chain.joints:
        parsed = _parsed_link_inertia(plant, joint.child_link)
        assert parsed.mass == pytest.approx(joint.inertia.mass, rel=1e-15), joint.child_link
        assert np.allclose(parsed.com, joint.inertia.com, rtol=0, atol=1e-15), joint.child_link
        assert np.allclose(parsed.inertia, joint.inertia.inertia, rtol=0, atol=1e-14), (
            joint.child_link
        )
    reference = make_arm_plant(chain)
    without_rotors = make_arm_plant(chain, reflected_inertia=False)
    context = plant.CreateDefaultContext()
    reference_context = reference.plant.CreateDefaultContext()
    without_context = without_rotors.plant.CreateDefaultContext()
    reflected = np.array([joint.reflected_inertia for joint in chain.joints])
    for q in random_configurations(chain, rng, 200):
        _configure(plant, context, positions, q)
        reference.plant.SetPositions(reference_context, q)
        mass = plant.CalcMassMatrix(context)[np.ix_(velocities, velocities)]
        mass_reference = reference.plant.CalcMassMatrix(reference_context)
        scale = np.max(np.abs(mass_reference))
        assert np.max(np.abs(mass - mass_reference)) <= 1e-12 * scale
        # The file's transmissions carry the reflected inertia J_m G^2, and nothing else.
        without_rotors.plant.SetPositions(without_context, q)
        rotors = mass - without_rotors.plant.CalcMassMatrix(without_context)
        assert np.max(np.abs(rotors - np.diag(reflected))) <= 1e-12 * scale
        gravity = plant.CalcGravityGeneralizedForces(context)[velocities]
        gravity_reference = reference.plant.CalcGravityGeneralizedForces(reference_context)
        scale = np.max(np.abs(gravity_reference))
        assert np.max(np.abs(gravity - gravity_reference)) <= 1e-12 * scale


# ------------------------------------------------------------------------ named poses
EXPECTED_POSES = {
    "puma560": {"qz", "qr", "qs", "qn"},
    "ur5e": {"zero", "home", "ready"},
    "panda": {"ready", "dextrous"},
    "spherical_wrist": {"zero", "ready", "tilted"},
}


@pytest.mark.parametrize("name", BUNDLED_ARMS)
def test_named_poses_are_complete_and_inside_the_joint_limits(name):
    chain = load_arm(name)
    assert set(chain.named_poses) == EXPECTED_POSES[name.removesuffix("_urdf")]
    for pose, q in chain.named_poses.items():
        assert np.all(q >= chain.lower_limits) and np.all(q <= chain.upper_limits), (pose, q)


@pytest.mark.parametrize(
    ("name", "pose"), [("ur5e", "ready"), ("panda", "ready"), ("panda", "dextrous")]
)
def test_dextrous_poses_are_far_from_singular(name, pose):
    chain = load_arm(name)
    assert singularity_margin(chain.jacobian(chain.named_pose(pose))) > 0.1


@pytest.mark.parametrize("pose", ["zero", "home"])
def test_ur5e_zero_and_home_are_the_documented_singular_poses(pose):
    ur5e = load_arm("ur5e")
    assert singularity_margin(ur5e.jacobian(ur5e.named_pose(pose))) < 1e-12


def test_panda_zero_is_outside_its_limits():
    panda = load_arm("panda")
    assert panda.upper_limits[3] < 0.0  # joint 4: hence no "zero" pose


# -------------------------------------------------- published figures against closed forms
def test_ur5e_zero_pose_flange_from_the_dh_table_by_hand():
    """At q = 0, from UR's table (standard DH): x1 = x0 and z1 = -y0 after alpha_1 = pi/2,
    so the arm lies along x0 at height d1, z4 = -z0, z5 = -y0:
    p = (a2 + a3, -(d4 + d6), d1 - d5), R = Rx(pi/2)."""
    p, xi = load_arm("ur5e").forward_kinematics(np.zeros(6))
    assert np.allclose(p, [-0.425 - 0.3922, -(0.1333 + 0.0996), 0.1625 - 0.0997], atol=1e-15)
    assert np.allclose(p, [-0.8172, -0.2329, 0.0628], atol=1e-15)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    assert np.allclose(matrix_from_quaternion(xi), rx, atol=1e-15)


def test_panda_zero_pose_flange_from_the_dh_table_by_hand():
    """At q = 0 (outside the limits, but the table still holds), from Franka's Craig table:
    frames 1-3 stack d1 + d3 along z0, a3 and a4 cancel, d5 adds, frame 7 is Rx(pi), the
    flange is d_F down: p = (a6, 0, d1 + d3 + d5 - d_F), R = Rx(pi)."""
    p, xi = load_arm("panda").forward_kinematics(np.zeros(7))
    assert np.allclose(p, [0.088, 0.0, 0.333 + 0.316 + 0.384 - 0.107], atol=1e-15)
    assert np.allclose(matrix_from_quaternion(xi), np.diag([1.0, -1.0, -1.0]), atol=1e-15)


def _craig(a: float, d: float, alpha: float, theta: float) -> np.ndarray:
    """Craig's link transform Rx(alpha) Tx(a) Rz(theta) Tz(d), written out (his Eq. (3.6))."""
    ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
    return np.array(
        [
            [ct, -st, 0.0, a],
            [st * ca, ct * ca, -sa, -sa * d],
            [st * sa, ct * sa, ca, ca * d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def test_panda_chain_is_the_product_of_craig_matrices(rng):
    panda = load_arm("panda")
    flange = np.eye(4)
    flange[2, 3] = panda_module.FLANGE_D
    for q in random_configurations(panda, rng, 200):
        transform = np.eye(4)
        for (a, d, alpha), angle in zip(panda_module.MODIFIED_DH_TABLE, q, strict=True):
            transform = transform @ _craig(a, d, alpha, angle)
        assert np.allclose(panda.forward_kinematics_homogeneous(q), transform @ flange, atol=1e-13)


# The UR5e as Universal Robots' ROS description builds it, from its published files: joint
# origins of ros-industrial/universal_robot ur_description/config/ur5e/default_kinematics.yaml
# (commit 6485dfa6444f769f854d8135c123d4baf6796f44); the fixed frames of ur_macro.xacro,
# wrist_3_link -> flange rpy (0, -pi/2, -pi/2) and flange -> tool0 rpy (pi/2, 0, pi/2); and the
# inertials (cog, rotation, tensor) of UniversalRobots/Universal_Robots_ROS2_Description
# config/ur5e/physical_parameters.yaml (commit 3426d67483649aae5515acadce69bfe471f2c935).
# Root: base_link_inertia, which is UR's Base frame (base_link turned by pi about z).
_UR_DESCRIPTION_JOINTS = [  # name, parent, child, xyz, rpy
    ("shoulder_pan_joint", "base_link_inertia", "shoulder_link", "0 0 0.1625", "0 0 0"),
    ("shoulder_lift_joint", "shoulder_link", "upper_arm_link", "0 0 0", "1.570796327 0 0"),
    ("elbow_joint", "upper_arm_link", "forearm_link", "-0.425 0 0", "0 0 0"),
    ("wrist_1_joint", "forearm_link", "wrist_1_link", "-0.3922 0 0.1333", "0 0 0"),
    (
        "wrist_2_joint",
        "wrist_1_link",
        "wrist_2_link",
        "0 -0.0997 -2.044881182297852e-11",
        "1.570796327 0 0",
    ),
    (
        "wrist_3_joint",
        "wrist_2_link",
        "wrist_3_link",
        "0 0.09959999999999999 -2.042830148012698e-11",
        "1.570796326589793 3.141592653589793 3.141592653589793",
    ),
]
_UR_DESCRIPTION_INERTIALS = {  # link: mass, cog xyz, rotation rpy, ixx ixy ixz iyy iyz izz
    "shoulder_link": (
        3.761,
        "0 -0.00193 -0.02561",
        "1.570796326794897 0 0",
        "0.00700210 0.00000073 -0.00001053 0.00648091 0.00049994 0.00657286",
    ),
    "upper_arm_link": (
        8.058,
        "-0.2125 0 0.11336",
        "0 0 0",
        "0.01505885 -0.00005400 0.00000563 0.33388086 -0.00000181 0.33247207",
    ),
    "forearm_link": (
        2.846,
        "-0.2422 0 0.0265",
        "0 0 0",
        "0.00399632 -0.00001365 0.00137272 0.07879254 -0.00000660 0.07848510",
    ),
    "wrist_1_link": (
        1.37,
        "0 -0.01634 -0.0018",
        "1.570796326794897 0 0",
        "0.00165491 -0.00000282 -0.00000438 0.00135962 0.00010157 0.00126279",
    ),
    "wrist_2_link": (
        1.3,
        "0 0.01634 -0.0018",
        "-1.570796326794897 0 0",
        "0.00135617 -0.00000274 0.00000444 0.00127827 -0.00005048 0.00096614",
    ),
    "wrist_3_link": (
        0.365,
        "0 0 -0.001159",
        "0 0 0",
        "0.00018694 0.00000006 -0.00000017 0.00018908 -0.00000092 0.00025756",
    ),
}


def _ur_description_urdf() -> str:
    lines = ['<robot name="ur5e_description">', '<link name="world"/>']
    lines.append('<link name="base_link_inertia"/>')
    lines.append(
        '<joint name="weld" type="fixed"><parent link="world"/>'
        '<child link="base_link_inertia"/></joint>'
    )
    for link, (mass, cog, rpy, tensor) in _UR_DESCRIPTION_INERTIALS.items():
        moments = dict(zip(("ixx", "ixy", "ixz", "iyy", "iyz", "izz"), tensor.split(), strict=True))
        attributes = " ".join(f'{k}="{v}"' for k, v in moments.items())
        lines.append(
            f'<link name="{link}"><inertial><origin xyz="{cog}" rpy="{rpy}"/>'
            f'<mass value="{mass}"/><inertia {attributes}/></inertial></link>'
        )
    for name, parent, child, xyz, rpy in _UR_DESCRIPTION_JOINTS:
        lines.append(
            f'<joint name="{name}" type="revolute"><parent link="{parent}"/>'
            f'<child link="{child}"/><origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="0 0 1"/>'
            '<limit lower="-6.3" upper="6.3" effort="150" velocity="3.14"/></joint>'
        )
    pi = np.pi
    fixed = (
        ("flange", "wrist_3_link", f"0 {-pi / 2} {-pi / 2}"),
        ("tool0", "flange", f"{pi / 2} 0 {pi / 2}"),
    )
    for name, parent, rpy in fixed:
        lines.append(f'<link name="{name}"/>')
        lines.append(
            f'<joint name="{parent}-{name}" type="fixed"><parent link="{parent}"/>'
            f'<child link="{name}"/><origin xyz="0 0 0" rpy="{rpy}"/></joint>'
        )
    lines.append("</robot>")
    return "\n".join(lines)


def test_ur5e_matches_universal_robots_ros_description(rng):
    """The ROS description's link frames, inertia rotations and tensors, rebuilt in Drake,
    give the same tool0 pose and M(q) as qverify's DH model with the tensors taken unchanged
    in DH frame i: the check behind the frame claim in qverify/arms/ur5e.py. The YAML rounds
    pi/2 to 1e-9, so the tolerance is 1e-8."""
    description = _parsed(_ur_description_urdf(), from_string=True)
    ur5e = load_arm("ur5e")
    ours = make_arm_plant(ur5e)
    context = description.CreateDefaultContext()
    ours_context = ours.plant.CreateDefaultContext()
    tool0 = description.GetFrameByName("tool0")
    positions = [description.GetJointByName(n).position_start() for n in ur5e.joint_names]
    for q in random_configurations(ur5e, rng, 100):
        _configure(description, context, positions, q)
        ours.plant.SetPositions(ours_context, q)
        pose = description.CalcRelativeTransform(context, description.world_frame(), tool0)
        p, xi = ur5e.forward_kinematics(q)
        assert np.allclose(pose.translation(), p, rtol=0, atol=1e-8)
        assert np.allclose(pose.rotation().matrix(), matrix_from_quaternion(xi), atol=1e-8)
        mass = description.CalcMassMatrix(context)[np.ix_(positions, positions)]
        mass_ours = ours.plant.CalcMassMatrix(ours_context)
        assert np.max(np.abs(mass - mass_ours)) <= 1e-8 * np.max(np.abs(mass_ours))


def test_puma_speed_limits_are_corkes_motor_limits_over_the_gear_ratios():
    """Corke (1996): Table 2.21's load-referenced speeds are Table 2.18's motor velocity limits
    (120, 163, 129, 406, 366, 440 rad/s) over the gear ratios, to the two decimals printed."""
    motor = np.array([120.0, 163.0, 129.0, 406.0, 366.0, 440.0])
    joint = motor / np.abs(puma_module.GEAR_RATIOS)
    assert np.allclose(np.round(joint, 2), puma_module.VELOCITY_LIMITS, rtol=0, atol=1e-12)
    assert np.array_equal(load_arm("puma560").velocity_limits, puma_module.VELOCITY_LIMITS)
