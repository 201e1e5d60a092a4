"""Drake ``MultibodyPlant`` built from a qverify :class:`~qverify.kinematics.SerialChain`,
and the other way round.

* :func:`add_arm_to_plant` / :func:`make_arm_plant` / :func:`AddArmPlant`: a plant from a chain.
  Works entirely offline: bodies, joints, actuators (with effort limits and reflected rotor
  inertia) and frames come from the chain itself, never from a network model package.
* :func:`chain_from_plant`: a user's finalized plant and an end-effector frame give the chain
  (the joints on the path from the world to the frame, welds folded into the fixed offsets),
  in the same joint/link form that :func:`qverify.urdf.load_urdf` produces from a URDF.
  :func:`check_chain_against_plant` compares a chain with the plant's own kinematics at sample
  configurations, and :func:`arm_plant_from_plant` does both and wraps the result.

Drake's twist order is ``[w; v]``; :func:`paper_jacobian_from_drake` is the one place where
rows are reordered to the paper's ``[v; w]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.multibody.tree import (
    FixedOffsetFrame,
    Frame,
    FrameIndex,
    JacobianWrtVariable,
    ModelInstanceIndex,
    PrismaticJoint,
    RevoluteJoint,
    RotationalInertia,
    SpatialInertia,
    UnitInertia,
)
from pydrake.systems.framework import DiagramBuilder

from qverify.errors import ModelError
from qverify.kinematics import Joint, LinkInertia, SerialChain
from qverify.quaternion import matrix_from_quaternion
from qverify.urdf import inertia_problem, visual_shapes

# A massless link still needs a valid spatial inertia in Drake; this one is negligible.
_NEGLIGIBLE_MASS = 1e-9


@dataclass
class ArmPlant:
    """A finalized plant and the handles qverify needs from it."""

    plant: MultibodyPlant
    chain: SerialChain
    model_instance: ModelInstanceIndex
    tool_frame: Frame
    link_frames: dict[str, Frame]
    scene_graph: object | None = None  # the SceneGraph of AddArmPlant (None without one)

    def frame(self, name: str | None) -> Frame:
        """The Drake frame of a chain frame name (default: the tool)."""
        index = self.chain.frame_index(name)
        if index == self.chain.dof + 1:
            return self.tool_frame
        if index == 0:
            return self.plant.world_frame()
        return self.link_frames[self.chain.link_names[index - 1]]


def _transform(position: np.ndarray, quaternion_wxyz: np.ndarray) -> RigidTransform:
    return RigidTransform(RotationMatrix(Quaternion(np.asarray(quaternion_wxyz))), position)


def _spatial_inertia(chain_joint) -> SpatialInertia:
    inertia = chain_joint.inertia
    if inertia is None or inertia.mass <= 0.0:
        mass = _NEGLIGIBLE_MASS
        com = np.zeros(3) if inertia is None else inertia.com
        moments = np.eye(3) * _NEGLIGIBLE_MASS if inertia is None else inertia.inertia
    else:
        mass, com, moments = inertia.mass, inertia.com, inertia.inertia
    rotational = RotationalInertia(
        moments[0, 0], moments[1, 1], moments[2, 2], moments[0, 1], moments[0, 2], moments[1, 2]
    )
    spatial = (
        SpatialInertia.MakeFromCentralInertia(mass, com, rotational)
        if _is_physical(moments)
        else None
    )
    if spatial is not None:
        return spatial
    # A chain built in Python can carry an inertia that is no rigid body (its principal moments
    # break the triangle inequality). Keep the given numbers and skip Drake's validity check:
    # the plant then has the chain's M(q). qverify.urdf refuses such an inertia in a URDF, since
    # Drake's URDF parser would replace it by a sphere (the bundled arms have none).
    about_origin = moments + mass * (com @ com * np.eye(3) - np.outer(com, com))
    unit = UnitInertia(
        *(about_origin[i, i] / mass for i in range(3)),
        about_origin[0, 1] / mass,
        about_origin[0, 2] / mass,
        about_origin[1, 2] / mass,
    )
    return SpatialInertia(mass, com, unit, skip_validity_check=True)


def _is_physical(moments: np.ndarray) -> bool:
    """Drake's own validity test, as the URDF reader applies it (see ``inertia_problem``)."""
    return inertia_problem(1.0, moments) is None


def _register_visuals(plant: MultibodyPlant, body, shapes) -> None:
    """Register :func:`qverify.urdf.visual_shapes` on ``body`` (visual role only)."""
    from pydrake.geometry import Box, Cylinder

    for shape in shapes:
        geometry = Cylinder(*shape.size) if shape.kind == "cylinder" else Box(*shape.size)
        plant.RegisterVisualGeometry(
            body, _transform(shape.position, shape.quaternion), geometry, shape.name,
            np.asarray(shape.rgba),
        )  # fmt: skip


def add_arm_to_plant(
    plant: MultibodyPlant, chain: SerialChain, *, reflected_inertia: bool = True
) -> ArmPlant:
    """Add ``chain`` to an unfinalized ``plant`` (welded to the world) and finalize it.

    When the plant is a geometry source of a SceneGraph (:func:`AddArmPlant`), each link also
    gets the simple visual shapes of :func:`qverify.urdf.visual_shapes` (no collision
    geometry), so MeshCat and other viewers draw the arm.
    """
    shapes = visual_shapes(chain) if plant.geometry_source_is_registered() else {}
    if shapes:
        _register_visuals(plant, plant.world_body(), shapes.get(chain.base_link, []))
    instance = plant.AddModelInstance(chain.name)
    parent_frame = plant.world_frame()
    link_frames: dict[str, Frame] = {}
    for joint in chain.joints:
        body = plant.AddRigidBody(joint.child_link, instance, _spatial_inertia(joint))
        origin = plant.AddFrame(
            FixedOffsetFrame(
                f"{joint.name}_origin",
                parent_frame,
                _transform(joint.origin_position, joint.origin_quaternion),
            )
        )
        if joint.kind == "revolute":
            drake_joint = RevoluteJoint(joint.name, origin, body.body_frame(), joint.axis)
        else:
            drake_joint = PrismaticJoint(joint.name, origin, body.body_frame(), joint.axis)
        drake_joint = plant.AddJoint(drake_joint)
        if np.isfinite(joint.lower) or np.isfinite(joint.upper):
            drake_joint.set_position_limits([joint.lower], [joint.upper])
        effort = joint.effort if np.isfinite(joint.effort) else np.inf
        actuator = plant.AddJointActuator(f"{joint.name}_actuator", drake_joint, effort)
        if reflected_inertia and joint.rotor_inertia > 0.0:
            actuator.set_default_rotor_inertia(joint.rotor_inertia)
            actuator.set_default_gear_ratio(joint.gear_ratio)
        if shapes:
            _register_visuals(plant, body, shapes.get(joint.child_link, []))
        link_frames[joint.child_link] = body.body_frame()
        parent_frame = body.body_frame()
    tool_frame = plant.AddFrame(
        FixedOffsetFrame(
            f"{chain.tool_name}_tool" if chain.tool_name in link_frames else chain.tool_name,
            parent_frame,
            _transform(chain.tool_position, chain.tool_quaternion),
        )
    )
    plant.mutable_gravity_field().set_gravity_vector(np.asarray(chain.gravity, dtype=float))
    plant.Finalize()
    return ArmPlant(plant, chain, instance, tool_frame, link_frames)


def make_arm_plant(chain: SerialChain, *, reflected_inertia: bool = True) -> ArmPlant:
    """A standalone continuous-time plant for ``chain`` (no scene graph)."""
    return add_arm_to_plant(MultibodyPlant(0.0), chain, reflected_inertia=reflected_inertia)


def AddArmPlant(  # noqa: N802  (Drake's builder-helper naming)
    builder: DiagramBuilder,
    chain: SerialChain,
    *,
    time_step: float = 0.0,
    reflected_inertia: bool = True,
) -> ArmPlant:
    """Add a plant and its SceneGraph for ``chain`` to ``builder``, in Drake's ``AddXxx``
    style. The links carry simple visual shapes (:func:`qverify.urdf.visual_shapes`), so a
    ``MeshcatVisualizer`` connected to ``arm.scene_graph`` draws the arm."""
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step)
    arm = add_arm_to_plant(plant, chain, reflected_inertia=reflected_inertia)
    arm.scene_graph = scene_graph
    return arm


def paper_jacobian_from_drake(jacobian_wv: np.ndarray) -> np.ndarray:
    """Reorder Drake's ``[w; v]`` spatial-velocity rows into the paper's ``[v; w]`` (27)."""
    jacobian_wv = np.asarray(jacobian_wv)
    return np.concatenate([jacobian_wv[3:6], jacobian_wv[0:3]], axis=0)


def drake_jacobian(arm: ArmPlant, context, frame: str | None = None) -> np.ndarray:
    """Geometric Jacobian ``[J_p; J_o]`` of ``frame``'s origin from Drake, paper row order."""
    plant = arm.plant
    jacobian_wv = plant.CalcJacobianSpatialVelocity(
        context,
        JacobianWrtVariable.kV,
        arm.frame(frame),
        np.zeros(3),
        plant.world_frame(),
        plant.world_frame(),
    )
    return paper_jacobian_from_drake(jacobian_wv)


def drake_bias_acceleration(arm: ArmPlant, context, frame: str | None = None) -> np.ndarray:
    """``J_dot q_dot`` of ``frame``'s origin from Drake, paper row order ``[a_v; a_w]``."""
    plant = arm.plant
    bias = plant.CalcBiasSpatialAcceleration(
        context,
        JacobianWrtVariable.kV,
        arm.frame(frame),
        np.zeros(3),
        plant.world_frame(),
        plant.world_frame(),
    )
    return np.concatenate([bias.translational(), bias.rotational()])


def drake_dynamics(arm: ArmPlant, context) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint-space ``M(q)``, ``C(q, q_dot) q_dot`` and ``g(q)`` of (38), from Drake.

    Drake's ``CalcGravityGeneralizedForces`` returns ``-g(q)`` in the paper's sign convention.
    """
    plant = arm.plant
    mass = plant.CalcMassMatrix(context)
    coriolis = plant.CalcBiasTerm(context)
    gravity = -plant.CalcGravityGeneralizedForces(context)
    return mass, coriolis, gravity


__all__ = [
    "AddArmPlant",
    "ArmPlant",
    "PlantMismatchError",
    "add_arm_to_plant",
    "arm_plant_from_plant",
    "chain_from_plant",
    "check_chain_against_plant",
    "drake_bias_acceleration",
    "drake_dynamics",
    "drake_jacobian",
    "make_arm_plant",
    "paper_jacobian_from_drake",
]


# ------------------------------------------------------------------ chain from a user's plant
class PlantMismatchError(ModelError):
    """A chain and a MultibodyPlant disagree (structure or kinematics)."""


def _resolve_frame(plant: MultibodyPlant, frame: Frame | str, field: str) -> Frame:
    if isinstance(frame, str):
        if not plant.HasFrameNamed(frame):
            names = sorted(
                {plant.get_frame(FrameIndex(i)).name() for i in range(plant.num_frames())}
                - {""}
            )
            raise PlantMismatchError(
                f"{field}: expected the name of a frame of the plant, found {frame!r} "
                f"(frames: {names})"
            )
        return plant.GetFrameByName(frame)
    if not isinstance(frame, Frame):
        raise PlantMismatchError(
            f"{field}: expected a pydrake Frame or a frame name, found {type(frame).__name__}"
        )
    if frame.GetParentPlant() is not plant:
        raise PlantMismatchError(
            f"{field}: expected a Frame of this plant, found frame {frame.name()!r} of another "
            "MultibodyPlant (pass the frame's name, or plant.GetFrameByName(...) of the plant "
            "you give)"
        )
    return frame


def _pose_arrays(transform: RigidTransform) -> tuple[np.ndarray, np.ndarray]:
    quaternion = transform.rotation().ToQuaternion()
    wxyz = np.array([quaternion.w(), quaternion.x(), quaternion.y(), quaternion.z()])
    return np.array(transform.translation()), wxyz / np.linalg.norm(wxyz)


def _link_inertia(plant: MultibodyPlant, context, link_frame: Frame, bodies: list) -> LinkInertia:
    """Composite inertia of a moving body and the bodies welded to it, in ``link_frame``."""
    spatial = plant.CalcSpatialInertia(context, link_frame, [b.index() for b in bodies])
    mass = float(spatial.get_mass())
    com = np.array(spatial.get_com())
    about_origin = spatial.CalcRotationalInertia().CopyToFullMatrix3()
    central = about_origin - mass * (com @ com * np.eye(3) - np.outer(com, com))
    return LinkInertia(mass, com, 0.5 * (central + central.T))


def chain_from_plant(
    plant: MultibodyPlant, end_effector_frame: Frame | str, *, name: str | None = None
) -> SerialChain:
    """The serial chain from the world to ``end_effector_frame`` of a finalized ``plant``.

    Each revolute or prismatic joint on the path becomes a chain joint whose origin is the
    pose of its ``frame_on_parent`` in the previous link frame (welds folded in) and whose
    link frame is its ``frame_on_child``; the tool is the end-effector frame's pose in the
    last link frame. Every degree of freedom of the plant must be on the path, in the plant's
    position order, so that the controller's ``[q; q_dot]`` is the plant's state.
    Limits, effort limits, rotor inertia and gear ratio come from the plant; each link's
    inertia is the composite of its body and the bodies welded to it.
    """
    if not plant.is_finalized():
        raise PlantMismatchError(
            "plant: expected a finalized MultibodyPlant, found one not yet finalized"
        )
    frame = _resolve_frame(plant, end_effector_frame, "end_effector_frame")
    context = plant.CreateDefaultContext()
    inboard = {}
    for index in plant.GetJointIndices():
        joint = plant.get_joint(index)
        inboard[joint.child_body().index()] = joint
    world = plant.world_body().index()
    path = []  # joints from the frame's body back to the world
    body = frame.body()
    while body.index() != world:
        joint = inboard.get(body.index())
        if joint is None:
            raise PlantMismatchError(
                f"end_effector_frame {frame.name()!r}: body {body.name()!r} has no joint to "
                "its parent (a free-floating body); expected a chain welded to the world"
            )
        if joint.type_name() not in ("revolute", "prismatic", "weld"):
            hint = (
                " (a floating base: weld it with plant.WeldFrames(plant.world_frame(), ...) "
                "before Finalize)"
                if "floating" in joint.type_name()
                else ""
            )
            raise PlantMismatchError(
                f"joint {joint.name()!r}: expected a revolute, prismatic or weld joint on the "
                f"path to {frame.name()!r}, found type {joint.type_name()!r}{hint}"
            )
        path.append(joint)
        body = joint.parent_body()
    path.reverse()
    moving = [joint for joint in path if joint.type_name() != "weld"]
    if not moving:
        raise PlantMismatchError(
            f"end_effector_frame {frame.name()!r}: no revolute or prismatic joint moves it"
        )
    starts = [joint.position_start() for joint in moving]
    velocity_starts = [joint.velocity_start() for joint in moving]
    n = len(moving)
    if (
        plant.num_positions() != n
        or plant.num_velocities() != n
        or starts != list(range(n))
        or velocity_starts != list(range(n))
    ):
        on_path = {joint.name() for joint in moving}
        others = [
            plant.get_joint(i).name()
            for i in plant.GetJointIndices()
            if plant.get_joint(i).num_positions() > 0 and plant.get_joint(i).name() not in on_path
        ]
        raise PlantMismatchError(
            f"end_effector_frame {frame.name()!r}: expected every degree of freedom of the "
            f"plant on the path to it, in position order; found {n} joint(s) on the path "
            f"{[joint.name() for joint in moving]} at positions {starts}, the plant has "
            f"{plant.num_positions()} positions; joints not on the path: {others}"
        )
    actuators = {}
    for index in plant.GetJointActuatorIndices():
        actuator = plant.get_joint_actuator(index)
        actuators[actuator.joint().name()] = actuator
    # Bodies welded (transitively) to each moving body join its link inertia.
    welded_to = {}
    for joint in (plant.get_joint(i) for i in plant.GetJointIndices()):
        if joint.type_name() == "weld":
            welded_to.setdefault(joint.parent_body().index(), []).append(joint.child_body())

    def welded_group(body):
        group, stack = [body], [body]
        while stack:
            for child in welded_to.get(stack.pop().index(), []):
                group.append(child)
                stack.append(child)
        return group

    joints: list[Joint] = []
    offset = RigidTransform()  # pose of the next joint's parent body in the current link frame
    for joint in path:
        X_PF = joint.frame_on_parent().GetFixedPoseInBodyFrame()  # noqa: N806 (monogram)
        if joint.type_name() == "weld":
            X_MC = joint.frame_on_child().GetFixedPoseInBodyFrame().inverse()  # noqa: N806
            offset = offset @ X_PF @ joint.X_FM() @ X_MC
            continue
        origin = offset @ X_PF
        position, quaternion = _pose_arrays(origin)
        if joint.type_name() == "revolute":
            kind, axis = "revolute", np.array(joint.revolute_axis())
        else:
            kind, axis = "prismatic", np.array(joint.translation_axis())
        link_frame = joint.frame_on_child()
        actuator = actuators.get(joint.name())
        effort = np.inf if actuator is None else float(actuator.effort_limit())
        rotor = 0.0 if actuator is None else float(actuator.default_rotor_inertia())
        gear = 1.0 if actuator is None else float(actuator.default_gear_ratio())
        joints.append(
            Joint(
                name=joint.name(),
                kind=kind,
                origin_position=position,
                origin_quaternion=quaternion,
                axis=axis,
                child_link=link_frame.name(),
                lower=float(joint.position_lower_limits()[0]),
                upper=float(joint.position_upper_limits()[0]),
                effort=effort,
                velocity=float(joint.velocity_upper_limits()[0]),
                inertia=_link_inertia(plant, context, link_frame, welded_group(joint.child_body())),
                rotor_inertia=rotor,
                gear_ratio=gear,
            )
        )
        offset = link_frame.GetFixedPoseInBodyFrame().inverse()  # X_MC
    tool = offset @ frame.GetFixedPoseInBodyFrame()
    tool_position, tool_quaternion = _pose_arrays(tool)
    chain = SerialChain(
        name=name or plant.GetModelInstanceName(frame.model_instance()),
        joints=joints,
        base_link=plant.world_body().name(),
        tool_name=frame.name(),
        tool_position=tool_position,
        tool_quaternion=tool_quaternion,
        gravity=np.array(plant.gravity_field().gravity_vector()),
        source=f"MultibodyPlant frame {frame.name()!r}",
    )
    return chain


def _sample_configurations(chain: SerialChain, count: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lower = np.where(np.isfinite(chain.lower_limits), chain.lower_limits, -np.pi)
    upper = np.where(np.isfinite(chain.upper_limits), chain.upper_limits, np.pi)
    return np.vstack([np.zeros(chain.dof), rng.uniform(lower, upper, (count, chain.dof))])


def check_chain_against_plant(
    plant: MultibodyPlant,
    chain: SerialChain,
    end_effector_frame: Frame | str,
    *,
    samples: int = 16,
    seed: int = 0,
    tolerance: float = 1e-9,
) -> None:
    """Raise :class:`PlantMismatchError` unless ``chain`` reproduces ``plant``'s kinematics.

    At the zero configuration and ``samples`` random ones within the joint limits, each link
    frame of the chain (``frame_on_child`` of the plant joint of the same name) and the tool
    (``end_effector_frame``) must have the plant's world pose within ``tolerance`` (metres for
    positions, radians for rotations), and the tool Jacobian must match Drake's. The first
    disagreement is reported with the joint or frame, the error and the configuration.
    """
    frame = _resolve_frame(plant, end_effector_frame, "end_effector_frame")
    if plant.num_positions() != chain.dof:
        raise PlantMismatchError(
            f"chain {chain.name!r}: expected {plant.num_positions()} joints (the plant's "
            f"positions), found {chain.dof}"
        )
    link_frames = []
    for index, joint in enumerate(chain.joints):
        if not plant.HasJointNamed(joint.name):
            raise PlantMismatchError(
                f"chain joint {joint.name!r}: expected a joint of that name in the plant, "
                "found none"
            )
        plant_joint = plant.GetJointByName(joint.name)
        if plant_joint.num_positions() != 1 or plant_joint.position_start() != index:
            raise PlantMismatchError(
                f"chain joint {joint.name!r}: expected a one-dof plant joint at position "
                f"{index}, found {plant_joint.num_positions()} dof at position "
                f"{plant_joint.position_start()}"
            )
        link_frames.append((f"joint {joint.name!r} (link frame {joint.child_link!r})",
                            joint.child_link, plant_joint.frame_on_child()))
    link_frames.append(
        (f"end_effector_frame {frame.name()!r} (chain tool {chain.tool_name!r})", None, frame)
    )
    context = plant.CreateDefaultContext()
    world = plant.world_frame()
    for q in _sample_configurations(chain, samples, seed):
        plant.SetPositions(context, q)
        for label, chain_frame, drake_frame in link_frames:
            p, xi = chain.forward_kinematics(q, chain_frame)
            pose = plant.CalcRelativeTransform(context, world, drake_frame)
            position_error = float(np.linalg.norm(pose.translation() - p))
            # ||R_a - R_b||_F = 2 sqrt(2) sin(θ/2): θ to first order, without arccos round-off.
            difference = pose.rotation().matrix() - matrix_from_quaternion(xi)
            angle_error = float(np.linalg.norm(difference) / np.sqrt(2.0))
            if position_error > tolerance or angle_error > tolerance:
                raise PlantMismatchError(
                    f"{label}: the chain disagrees with the plant's kinematics: position off "
                    f"by {position_error:.3g} m, rotation by {angle_error:.3g} rad at q = "
                    f"{np.round(q, 4).tolist()} (tolerance {tolerance:g})"
                )
        jacobian_wv = plant.CalcJacobianSpatialVelocity(
            context, JacobianWrtVariable.kV, frame, np.zeros(3), world, world
        )
        error = float(np.max(np.abs(paper_jacobian_from_drake(jacobian_wv) - chain.jacobian(q))))
        if error > tolerance * max(1.0, float(np.max(np.abs(jacobian_wv)))):
            raise PlantMismatchError(
                f"end_effector_frame {frame.name()!r}: the chain's Jacobian differs from the "
                f"plant's by {error:.3g} at q = {np.round(q, 4).tolist()}"
            )


def arm_plant_from_plant(
    plant: MultibodyPlant,
    end_effector_frame: Frame | str,
    chain: SerialChain | None = None,
    *,
    samples: int = 16,
    tolerance: float = 1e-9,
) -> ArmPlant:
    """An :class:`ArmPlant` over a user's finalized ``plant``: the given ``chain`` (or one
    derived by :func:`chain_from_plant`), checked by :func:`check_chain_against_plant`."""
    frame = _resolve_frame(plant, end_effector_frame, "end_effector_frame")
    if chain is None:
        chain = chain_from_plant(plant, frame)
    check_chain_against_plant(plant, chain, frame, samples=samples, tolerance=tolerance)
    link_frames = {
        joint.child_link: plant.GetJointByName(joint.name).frame_on_child()
        for joint in chain.joints
    }
    return ArmPlant(plant, chain, frame.model_instance(), frame, link_frames)
