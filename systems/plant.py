"""Drake ``MultibodyPlant`` built from a qverify :class:`~qverify.kinematics.SerialChain`.

Works entirely offline: bodies, joints, actuators (with effort limits and reflected rotor
inertia) and frames come from the chain itself, never from a network model package.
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
    JacobianWrtVariable,
    ModelInstanceIndex,
    PrismaticJoint,
    RevoluteJoint,
    RotationalInertia,
    SpatialInertia,
    UnitInertia,
)
from pydrake.systems.framework import DiagramBuilder

from qverify.kinematics import SerialChain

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
    # Published data can break the triangle inequality (the PUMA 560's link 3 does:
    # 0.066 + 0.0125 < 0.086). Keep the published numbers; skip Drake's validity check.
    about_origin = moments + mass * (com @ com * np.eye(3) - np.outer(com, com))
    unit = UnitInertia(
        *(about_origin[i, i] / mass for i in range(3)),
        about_origin[0, 1] / mass,
        about_origin[0, 2] / mass,
        about_origin[1, 2] / mass,
    )
    return SpatialInertia(mass, com, unit, skip_validity_check=True)


def _is_physical(moments: np.ndarray) -> bool:
    principal = np.linalg.eigvalsh(moments)
    return bool(principal[0] >= 0.0 and principal[0] + principal[1] >= principal[2] * (1 - 1e-12))


def add_arm_to_plant(
    plant: MultibodyPlant, chain: SerialChain, *, reflected_inertia: bool = True
) -> ArmPlant:
    """Add ``chain`` to an unfinalized ``plant`` (welded to the world) and finalize it."""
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
    """Add a plant (and scene graph) for ``chain`` to ``builder``, in Drake's ``AddXxx`` style."""
    plant, _scene_graph = AddMultibodyPlantSceneGraph(builder, time_step)
    return add_arm_to_plant(plant, chain, reflected_inertia=reflected_inertia)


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
    "add_arm_to_plant",
    "drake_bias_acceleration",
    "drake_dynamics",
    "drake_jacobian",
    "make_arm_plant",
    "paper_jacobian_from_drake",
]
