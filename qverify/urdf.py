"""Serial chains to and from URDF, without Drake (pure Python XML).

A URDF is accepted when the path from its root link to the requested end-effector link is a
serial chain of ``revolute``, ``continuous``, ``prismatic`` and ``fixed`` joints. Fixed joints
are folded into the next joint's origin (or into the tool transform after the last moving
joint), and the inertia of a link welded by a fixed joint is merged into its moving parent.
Quaternions are wxyz (see :mod:`qverify.quaternion`).

THE ``world`` LINK. A link called ``world`` is the world frame to Drake's parser (and to
Gazebo): a fixed joint from it welds the robot, so that ``Parser`` does not give the arm a
floating base. :func:`chain_to_urdf` therefore writes a ``world`` link and a fixed joint
``world_to_<base>`` with the identity origin. :func:`load_urdf` reads such a file from the arm's
own base: a root link ``world`` whose only child is welded to it at the identity is skipped, and
that child is the chain's base. If the weld is not the identity (the arm stands somewhere in the
world), ``world`` stays the base and the offset is folded into the first joint's origin, so that
forward kinematics and gravity are expressed in the world frame.
"""

from __future__ import annotations

import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import escape

import numpy as np

from qverify.errors import ModelError, UnknownFrameError
from qverify.kinematics import Joint, LinkInertia, SerialChain
from qverify.quaternion import (
    _matrix,
    _product,
    _rotate,
    quaternion_from_rpy,
    rpy_from_quaternion,
)
from qverify.safe_io import name_list, quote

__all__ = ["VisualShape", "chain_to_urdf", "inertia_problem", "load_urdf", "visual_shapes"]

_DRAKE_NS = "http://drake.mit.edu"
_MOVING = {"revolute": "revolute", "continuous": "revolute", "prismatic": "prismatic"}
WORLD_LINK = "world"


@dataclass
class _UrdfJoint:
    name: str
    kind: str
    parent: str
    child: str
    position: np.ndarray
    quaternion: np.ndarray
    axis: np.ndarray
    lower: float
    upper: float
    effort: float
    velocity: float
    mimic: str | None = None


def _floats(text: str | None, count: int, where: str, default: list[float]) -> np.ndarray:
    if text is None:
        return np.array(default, dtype=float)
    try:
        values = [float(token) for token in text.split()]
    except ValueError as exc:
        raise ModelError(f"{where}: expected {count} numbers, found {text!r}") from exc
    if len(values) != count:
        raise ModelError(f"{where}: expected {count} numbers, found {text!r}")
    return np.array(values)


def _origin(element: ET.Element | None, where: str, source: str) -> tuple[np.ndarray, np.ndarray]:
    """Position and quaternion of an ``<origin>``; NaN or inf is refused, naming ``source``."""
    if element is None:
        return np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])
    xyz = _floats(element.get("xyz"), 3, f"{where} origin xyz", [0.0, 0.0, 0.0])
    rpy = _floats(element.get("rpy"), 3, f"{where} origin rpy", [0.0, 0.0, 0.0])
    if not (np.all(np.isfinite(xyz)) and np.all(np.isfinite(rpy))):
        raise ModelError(
            f"urdf {source!r}: {where} origin: expected finite numbers, "
            f"found xyz={xyz.tolist()} rpy={rpy.tolist()}"
        )
    return xyz, quaternion_from_rpy(rpy)


def _attribute(element: ET.Element, name: str, where: str, default: float) -> float:
    text = element.get(name)
    if text is None:
        return default
    try:
        return float(text)
    except ValueError as exc:
        raise ModelError(f"{where}: attribute {name!r} must be a number, found {text!r}") from exc


def _link_inertia(link: ET.Element, source: str) -> LinkInertia | None:
    inertial = link.find("inertial")
    if inertial is None:
        return None
    where = f"link {link.get('name')!r} inertial"
    xyz, quat = _origin(inertial.find("origin"), where, source)
    mass_el = inertial.find("mass")
    mass = _attribute(mass_el, "value", where, 0.0) if mass_el is not None else 0.0
    inertia_el = inertial.find("inertia")
    values = {key: 0.0 for key in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")}
    if inertia_el is not None:
        for key in values:
            values[key] = _attribute(inertia_el, key, where, 0.0)
    if not np.isfinite(mass) or not all(np.isfinite(v) for v in values.values()):
        raise ModelError(f"urdf {source!r}: {where}: expected finite mass and inertia")
    local = np.array(
        [
            [values["ixx"], values["ixy"], values["ixz"]],
            [values["ixy"], values["iyy"], values["iyz"]],
            [values["ixz"], values["iyz"], values["izz"]],
        ]
    )
    problem = inertia_problem(mass, local)
    if problem is not None:
        raise ModelError(
            f"urdf {source!r}: {where}: {problem}; Drake's URDF parser would replace it by a "
            "solid sphere (with a warning), so qverify and Drake would simulate different arms. "
            "Correct the figures (qverify.arms.puma560 shows how the PUMA 560's published link 3 "
            "was corrected)"
        )
    rotation = _matrix(quat)
    return LinkInertia(mass, xyz, rotation @ local @ rotation.T)


def inertia_problem(mass: float, central: np.ndarray) -> str | None:
    """Why ``mass`` and the central inertia ``central`` (3×3) are no rigid body, or None.

    The test is Drake's ``RotationalInertia::CouldBePhysicallyValid`` (the one its URDF parser
    applies): principal moments ``p0 <= p1 <= p2`` with ``p0 >= -ε`` and ``p0 + p1 + ε >= p2``,
    ``ε = 16 · machine epsilon · max(1, trace / 2)``; and a mass that is not negative.
    """
    if mass < 0.0:
        return f"expected a mass >= 0, found {mass:g} kg"
    principal = np.linalg.eigvalsh(0.5 * (central + central.T))
    epsilon = 16.0 * np.finfo(float).eps * max(1.0, 0.5 * float(np.trace(central)))
    if principal[0] < -epsilon:
        return (
            "expected principal moments of inertia >= 0, found "
            f"{', '.join(f'{p:.6g}' for p in principal)} kg m²"
        )
    if principal[0] + principal[1] + epsilon < principal[2]:
        return (
            "the principal moments of inertia "
            f"{', '.join(f'{p:.6g}' for p in principal)} kg m² break the triangle inequality "
            f"({principal[0]:.6g} + {principal[1]:.6g} < {principal[2]:.6g}): "
            "no rigid body has them"
        )
    return None


def _merge(
    parent: LinkInertia | None,
    child: LinkInertia | None,
    position: np.ndarray,
    quaternion: np.ndarray,
) -> LinkInertia | None:
    """Inertia of ``parent`` plus ``child`` welded at pose (position, quaternion) in parent."""
    if child is None or child.mass == 0.0 and not child.inertia.any():
        return parent
    rotation = _matrix(quaternion)
    child_com = position + rotation @ child.com
    child_inertia = rotation @ child.inertia @ rotation.T
    if parent is None:
        return LinkInertia(child.mass, child_com, child_inertia)
    mass = parent.mass + child.mass
    if mass == 0.0:
        return LinkInertia(0.0, parent.com, parent.inertia + child_inertia)
    com = (parent.mass * parent.com + child.mass * child_com) / mass

    def shifted(inertia: np.ndarray, m: float, offset: np.ndarray) -> np.ndarray:
        return inertia + m * (offset @ offset * np.eye(3) - np.outer(offset, offset))

    total = shifted(parent.inertia, parent.mass, parent.com - com) + shifted(
        child_inertia, child.mass, child_com - com
    )
    return LinkInertia(mass, com, total)


def load_urdf(
    path: str | Path,
    end_effector: str | None = None,
    *,
    name: str | None = None,
    gravity: np.ndarray | None = None,
) -> SerialChain:
    """Read the serial chain from a URDF's root link to ``end_effector``.

    ``end_effector`` is a link name; when omitted, the chain must end in a single leaf link,
    which is used. The returned chain's link frames carry the URDF link names, and its tool
    frame is the end-effector link. A root link ``world`` welded at the identity to a single
    child is skipped, and that child is the base (see the module notes).

    Raises :class:`ModelError`, naming the file and the joint, for a joint whose origin holds
    NaN or inf and for a ``<mimic>`` joint on the chain (not supported yet).
    """
    path = Path(path)
    source = str(path)
    try:
        root = ET.parse(path).getroot()
    except FileNotFoundError as exc:
        raise ModelError(f"urdf: file {str(path)!r} does not exist") from exc
    except ET.ParseError as exc:
        raise ModelError(f"urdf: {str(path)!r} is not valid XML: {exc}") from exc
    if root.tag != "robot":
        raise ModelError(
            f"urdf: expected a <robot> root element in {str(path)!r}, found <{root.tag}>"
        )
    links = {link.get("name"): link for link in root.findall("link")}
    joints: dict[str, _UrdfJoint] = {}
    by_child: dict[str, _UrdfJoint] = {}
    children: dict[str, list[str]] = {link: [] for link in links}
    for element in root.findall("joint"):
        joint_name = element.get("name", "")
        kind = element.get("type", "")
        where = f"joint {joint_name!r}"
        if kind not in _MOVING and kind != "fixed":
            raise ModelError(
                f"{where}: type {kind!r} is not supported for a serial arm; "
                "expected revolute, continuous, prismatic or fixed"
            )
        parent_el, child_el = element.find("parent"), element.find("child")
        if parent_el is None or child_el is None:
            raise ModelError(f"{where}: needs both <parent> and <child>")
        parent, child = parent_el.get("link", ""), child_el.get("link", "")
        for link in (parent, child):
            if link not in links:
                raise ModelError(f"{where}: refers to link {link!r}, which is not defined")
        position, quaternion = _origin(element.find("origin"), where, source)
        axis_el = element.find("axis")
        axis = _floats(
            axis_el.get("xyz") if axis_el is not None else None, 3, f"{where} axis", [1.0, 0.0, 0.0]
        )
        if not np.all(np.isfinite(axis)):
            raise ModelError(
                f"urdf {source!r}: {where} axis: expected finite numbers, found {axis.tolist()}"
            )
        mimic_el = element.find("mimic")
        mimic = mimic_el.get("joint", "") if mimic_el is not None else None
        limit = element.find("limit")
        lower, upper, effort, velocity = -np.inf, np.inf, np.inf, np.inf
        if limit is not None:
            effort = _attribute(limit, "effort", where, np.inf)
            velocity = _attribute(limit, "velocity", where, np.inf)
            if kind != "continuous":
                lower = _attribute(limit, "lower", where, -np.inf)
                upper = _attribute(limit, "upper", where, np.inf)
        joint = _UrdfJoint(
            joint_name,
            kind,
            parent,
            child,
            position,
            quaternion,
            axis,
            lower,
            upper,
            effort,
            velocity,
            mimic,
        )
        if child in by_child:
            raise ModelError(f"{where}: link {child!r} has two parent joints")
        joints[joint_name] = joint
        by_child[child] = joint
        children[parent].append(child)
    motors = _transmissions(root)
    roots = [link for link in links if link not in by_child]
    if len(roots) != 1:
        raise ModelError(f"urdf: expected exactly one root link, found {sorted(roots)}")
    base = roots[0]
    if base == WORLD_LINK and len(children[base]) == 1:
        weld = by_child[children[base][0]]
        if weld.kind == "fixed" and _is_identity(weld.position, weld.quaternion):
            base = weld.child
    if end_effector is None:
        leaves = [link for link, kids in children.items() if not kids]
        if len(leaves) != 1:
            raise ModelError(
                f"urdf: the model branches into leaves {sorted(leaves)}; name the end_effector"
            )
        end_effector = leaves[0]
    if end_effector not in links:
        raise UnknownFrameError(
            f"end_effector {quote(end_effector)} is not a link of {quote(str(path), 120)}; "
            f"its links are {name_list(sorted(links))}"
        )
    path_joints: list[_UrdfJoint] = []
    link = end_effector
    seen: set[str] = set()
    while link != base:
        if link in seen:
            raise ModelError(f"urdf {source!r}: joints form a cycle through link {link!r}")
        seen.add(link)
        if link not in by_child:
            raise ModelError(
                f"urdf {source!r}: end_effector {end_effector!r} is not below the base {base!r}"
            )
        joint = by_child[link]
        path_joints.append(joint)
        link = joint.parent
    path_joints.reverse()
    on_path = {joint.name for joint in path_joints}
    for joint in path_joints:
        if joint.mimic is not None:
            raise ModelError(
                f"urdf {source!r}: mimic joints are not supported yet: joint {joint.name!r} "
                f"mimics {joint.mimic!r}"
            )

    # Every link is rigidly attached to one "owner": the nearest moving link of the chain
    # above it (None for the base). Off-chain moving joints are locked at q = 0.
    identity = (np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))
    owner: dict[str, tuple[str | None, np.ndarray, np.ndarray]] = {base: (None, *identity)}
    locked: list[str] = []
    stack = [base]
    while stack:
        parent = stack.pop()
        parent_owner, parent_position, parent_quaternion = owner[parent]
        for child in children[parent]:
            joint = by_child[child]
            if joint.kind != "fixed" and joint.name in on_path:
                owner[child] = (child, *identity)
            else:
                if joint.kind != "fixed":
                    locked.append(joint.name)
                owner[child] = (
                    parent_owner,
                    parent_position + _rotate(parent_quaternion, joint.position),
                    _product(parent_quaternion, joint.quaternion),
                )
            stack.append(child)
    if locked:
        warnings.warn(
            f"urdf {str(path)!r}: joints {sorted(locked)} are off the chain to "
            f"{end_effector!r} and are treated as locked at q = 0",
            stacklevel=2,
        )
    inertias: dict[str, LinkInertia | None] = {}
    for link_name, (link_owner, position, quaternion) in owner.items():
        if link_owner is not None:
            link_inertia = _link_inertia(links[link_name], source)
            inertias[link_owner] = _merge(
                inertias.get(link_owner), link_inertia, position, quaternion
            )

    chain_joints: list[Joint] = []
    for joint in path_joints:
        if joint.kind == "fixed":
            continue
        _, parent_position, parent_quaternion = owner[joint.parent]
        rotor, gear = motors.get(joint.name, (0.0, 1.0))
        chain_joints.append(
            Joint(
                name=joint.name,
                kind=_MOVING[joint.kind],  # type: ignore[arg-type]
                origin_position=parent_position + _rotate(parent_quaternion, joint.position),
                origin_quaternion=_product(parent_quaternion, joint.quaternion),
                axis=joint.axis,
                child_link=joint.child,
                lower=joint.lower,
                upper=joint.upper,
                effort=joint.effort,
                velocity=joint.velocity,
                inertia=inertias.get(joint.child),
                rotor_inertia=rotor,
                gear_ratio=gear,
            )
        )
    if not chain_joints:
        raise ModelError(
            f"urdf: no moving joint between root {base!r} and end_effector {end_effector!r}"
        )
    _, tool_position, tool_quaternion = owner[end_effector]
    return SerialChain(
        name=name or root.get("name", path.stem),
        joints=chain_joints,
        base_link=base,
        tool_name=end_effector,
        tool_position=tool_position,
        tool_quaternion=tool_quaternion,
        gravity=np.array([0.0, 0.0, -9.81]) if gravity is None else gravity,
        source=str(path),
    )


def _is_identity(position: np.ndarray, quaternion: np.ndarray) -> bool:
    """Exactly the identity transform (what ``xyz="0 0 0" rpy="0 0 0"`` parses to)."""
    return bool(np.all(position == 0.0) and np.array_equal(np.abs(quaternion), [1, 0, 0, 0]))


def _transmissions(root: ET.Element) -> dict[str, tuple[float, float]]:
    """Rotor inertia and gear ratio per joint, from Drake's transmission extensions."""
    found: dict[str, tuple[float, float]] = {}
    for transmission in root.findall("transmission"):
        joint_el = transmission.find("joint")
        actuator = transmission.find("actuator")
        if joint_el is None or actuator is None:
            continue
        where = f"transmission of joint {joint_el.get('name')!r}"
        rotor_el = actuator.find(f"{{{_DRAKE_NS}}}rotor_inertia")
        gear_el = actuator.find(f"{{{_DRAKE_NS}}}gear_ratio")
        rotor = _attribute(rotor_el, "value", where, 0.0) if rotor_el is not None else 0.0
        gear = _attribute(gear_el, "value", where, 1.0) if gear_el is not None else 1.0
        found[joint_el.get("name", "")] = (rotor, gear)
    return found


@dataclass(frozen=True)
class VisualShape:
    """One simple visual shape on a link, for viewers (MeshCat): no collision, no inertia.

    ``kind`` is ``"cylinder"`` (``size = (radius, length)``, its axis the shape frame's z, as in
    URDF) or ``"box"`` (``size`` = the three side lengths); the shape frame is at ``position``,
    turned by ``quaternion`` (wxyz), in the link frame.
    """

    name: str
    kind: str
    size: tuple[float, ...]
    position: np.ndarray
    quaternion: np.ndarray
    rgba: tuple[float, float, float, float]


_LINK_RGBA = ((0.93, 0.55, 0.14, 1.0), (0.55, 0.57, 0.60, 1.0))  # orange and grey, alternating
_JOINT_RGBA = (0.20, 0.22, 0.25, 1.0)


def _z_onto(direction: np.ndarray) -> np.ndarray:
    """The quaternion (wxyz) turning the z axis onto the unit vector ``direction``."""
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, direction)
    sine, cosine = float(np.linalg.norm(axis)), float(z @ direction)
    if sine < 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0]) if cosine > 0 else np.array([0.0, 1.0, 0.0, 0.0])
    half = 0.5 * np.arctan2(sine, cosine)
    return np.concatenate([[np.cos(half)], np.sin(half) * axis / sine])


def visual_shapes(chain: SerialChain) -> dict[str, list[VisualShape]]:
    """Simple shapes along the links of ``chain``, keyed by link name (the base link too).

    Each link carries a cylinder from its frame's origin (its joint) to the next joint's origin
    (the tool's, after the last joint), and each joint a darker housing along its axis: a
    cylinder for a revolute joint, a box for a prismatic one. The base carries a plinth and the
    segment to the first joint. Radii scale with the arm's reach (the sum of the segment
    lengths). These are what the bundled URDFs' ``<visual>`` elements hold and what
    ``qverify.systems.plant.AddArmPlant`` registers for a chain without meshes.
    """
    joints = chain.joints
    ends = [j.origin_position for j in joints[1:]] + [chain.tool_position]
    reach = float(
        np.linalg.norm(joints[0].origin_position) + sum(np.linalg.norm(e) for e in ends)
    )
    radius = max(0.01, 0.028 * max(reach, 0.3))
    identity = np.array([1.0, 0.0, 0.0, 0.0])

    def segment(name: str, end: np.ndarray, rgba) -> list[VisualShape]:
        length = float(np.linalg.norm(end))
        if length < 1e-6:
            return []
        return [VisualShape(name, "cylinder", (radius, length), 0.5 * np.asarray(end),
                            _z_onto(np.asarray(end) / length), rgba)]

    shapes: dict[str, list[VisualShape]] = {
        chain.base_link: [
            VisualShape(f"{chain.base_link}_plinth", "cylinder", (2.0 * radius, radius),
                        np.array([0.0, 0.0, -0.5 * radius]), identity, _LINK_RGBA[1]),
            *segment(f"{chain.base_link}_segment", joints[0].origin_position, _LINK_RGBA[1]),
        ]
    }
    for index, (joint, end) in enumerate(zip(joints, ends, strict=True)):
        axis = joint.axis / np.linalg.norm(joint.axis)
        if joint.kind == "revolute":
            housing = VisualShape(f"{joint.child_link}_joint", "cylinder",
                                  (1.3 * radius, 3.0 * radius), np.zeros(3), _z_onto(axis),
                                  _JOINT_RGBA)
        else:
            housing = VisualShape(f"{joint.child_link}_joint", "box",
                                  (2.4 * radius, 2.4 * radius, 3.0 * radius), np.zeros(3),
                                  _z_onto(axis), _JOINT_RGBA)
        shapes[joint.child_link] = [
            housing,
            *segment(f"{joint.child_link}_segment", end, _LINK_RGBA[index % 2]),
        ]
    return shapes


def _visual_elements(shapes: list[VisualShape]) -> list[str]:
    lines = []
    for shape in shapes:
        if shape.kind == "cylinder":
            geometry = f'<cylinder radius="{shape.size[0]:.6g}" length="{shape.size[1]:.6g}"/>'
        else:
            geometry = f'<box size="{" ".join(f"{v:.6g}" for v in shape.size)}"/>'
        rpy = rpy_from_quaternion(shape.quaternion)
        lines += [
            f'    <visual name="{_name(shape.name)}">',
            f'      <origin xyz="{_fmt(shape.position)}" rpy="{_fmt(rpy)}"/>',
            f"      <geometry>{geometry}</geometry>",
            f'      <material name="{_name(shape.name)}_color">'
            f'<color rgba="{" ".join(f"{v:g}" for v in shape.rgba)}"/></material>',
            "    </visual>",
        ]
    return lines


def _fmt(values: np.ndarray) -> str:
    return " ".join(f"{float(v) + 0.0:.17g}" for v in values)  # + 0.0: no "-0"


def _name(text: str) -> str:
    """``text`` escaped for a double-quoted XML attribute."""
    return escape(text, {'"': "&quot;"})


def _limit_element(joint: Joint) -> tuple[str, str]:
    """URDF joint type and ``<limit>`` element of a chain joint.

    The URDF specification requires ``effort`` and ``velocity`` on every ``<limit>``, and
    ``lower`` and ``upper`` on revolute and prismatic joints. A revolute joint without position
    limits is written as ``continuous``, with no ``lower``/``upper``: the specification ignores
    them there, but Drake's parser would apply them.
    """
    where = f"chain_to_urdf: joint {joint.name!r}"
    for label, value in (("effort", joint.effort), ("velocity", joint.velocity)):
        if not (np.isfinite(value) and value > 0.0):
            raise ModelError(
                f"{where}: URDF needs a finite positive {label} limit, found {value}; "
                f"set Joint.{label} (a published figure for the arm)"
            )
    rates = f'effort="{joint.effort:.17g}" velocity="{joint.velocity:.17g}"'
    bounded = np.isfinite(joint.lower), np.isfinite(joint.upper)
    if joint.kind == "revolute" and not any(bounded):
        return "continuous", f"<limit {rates}/>"
    if not all(bounded):
        raise ModelError(
            f"{where}: URDF needs both position limits on a {joint.kind} joint, "
            f"found lower={joint.lower}, upper={joint.upper}"
        )
    return joint.kind, f'<limit lower="{joint.lower:.17g}" upper="{joint.upper:.17g}" {rates}/>'


def chain_to_urdf(
    chain: SerialChain, *, comment: str | None = None, visuals: bool = True
) -> str:
    """URDF text of a chain: link frames ``L_i`` as URDF links, a fixed joint to the tool.

    The base is welded to a ``world`` link by the fixed joint ``world_to_<base>`` (identity
    origin), so Drake's ``Parser`` gives a welded arm with ``num_positions == dof`` and
    :func:`load_urdf` still reads the chain from the base. Every ``<limit>`` carries ``lower``,
    ``upper``, ``effort`` and ``velocity`` as the URDF specification requires (a revolute joint
    without position limits becomes ``continuous``, without ``lower``/``upper``); a joint
    without finite effort or velocity limits cannot be written and raises :class:`ModelError`.
    Each moving joint gets a ``<transmission>`` with Drake's ``rotor_inertia`` and
    ``gear_ratio``, so that Drake's parser adds its actuator and reflected inertia.
    ``comment`` is written as an XML comment after the declaration (say where the numbers
    come from). ``visuals`` writes :func:`visual_shapes` as ``<visual>`` elements (simple
    shapes for viewers; no ``<collision>``).
    """
    frames = [chain.base_link, *chain.link_names, chain.tool_name]
    if WORLD_LINK in frames[1:]:
        raise ModelError(
            f"chain_to_urdf: link name {WORLD_LINK!r} is reserved for the world frame; "
            f"arm {chain.name!r} uses it for a moving or tool link"
        )
    lines = ['<?xml version="1.0"?>']
    if comment is not None:
        if "--" in comment or comment.endswith("-"):
            raise ModelError("chain_to_urdf: an XML comment cannot contain '--' or end in '-'")
        lines.append(f"<!-- {comment} -->")
    shapes = visual_shapes(chain) if visuals else {}
    lines.append(f'<robot name="{_name(chain.name)}" xmlns:drake="{_DRAKE_NS}">')
    if shapes.get(chain.base_link):
        lines += [
            f'  <link name="{_name(chain.base_link)}">',
            *_visual_elements(shapes[chain.base_link]),
            "  </link>",
        ]
    else:
        lines.append(f'  <link name="{_name(chain.base_link)}"/>')
    if chain.base_link != WORLD_LINK:
        lines += [
            f'  <link name="{WORLD_LINK}"/>',
            f'  <joint name="{WORLD_LINK}_to_{_name(chain.base_link)}" type="fixed">',
            f'    <parent link="{WORLD_LINK}"/>',
            f'    <child link="{_name(chain.base_link)}"/>',
            '    <origin xyz="0 0 0" rpy="0 0 0"/>',
            "  </joint>",
        ]
    parent = chain.base_link
    for joint in chain.joints:
        inertia = joint.inertia
        lines.append(f'  <link name="{_name(joint.child_link)}">')
        if inertia is not None:
            i = inertia.inertia
            problem = inertia_problem(inertia.mass, i)
            if problem is not None:
                raise ModelError(
                    f"chain_to_urdf: link {joint.child_link!r} inertia: {problem}; no URDF "
                    "reader (qverify's or Drake's) would read it back as written"
                )
            lines += [
                "    <inertial>",
                f'      <origin xyz="{_fmt(inertia.com)}" rpy="0 0 0"/>',
                f'      <mass value="{inertia.mass:.17g}"/>',
                f'      <inertia ixx="{i[0, 0]:.17g}" ixy="{i[0, 1]:.17g}" ixz="{i[0, 2]:.17g}" '
                f'iyy="{i[1, 1]:.17g}" iyz="{i[1, 2]:.17g}" izz="{i[2, 2]:.17g}"/>',
                "    </inertial>",
            ]
        lines += _visual_elements(shapes.get(joint.child_link, []))
        lines.append("  </link>")
        rpy = rpy_from_quaternion(joint.origin_quaternion)
        kind, limit = _limit_element(joint)
        name = _name(joint.name)
        lines += [
            f'  <joint name="{name}" type="{kind}">',
            f'    <parent link="{_name(parent)}"/>',
            f'    <child link="{_name(joint.child_link)}"/>',
            f'    <origin xyz="{_fmt(joint.origin_position)}" rpy="{_fmt(rpy)}"/>',
            f'    <axis xyz="{_fmt(joint.axis)}"/>',
            f"    {limit}",
            "  </joint>",
            f'  <transmission name="{name}_transmission">',
            "    <type>transmission_interface/SimpleTransmission</type>",
            f'    <joint name="{name}">',
            "      <hardwareInterface>EffortJointInterface</hardwareInterface>",
            "    </joint>",
            f'    <actuator name="{name}_motor">',
            f'      <drake:rotor_inertia value="{joint.rotor_inertia:.17g}"/>',
            f'      <drake:gear_ratio value="{joint.gear_ratio:.17g}"/>',
            "    </actuator>",
            "  </transmission>",
        ]
        parent = joint.child_link
    if chain.tool_name != parent:
        rpy = rpy_from_quaternion(chain.tool_quaternion)
        lines += [
            f'  <link name="{_name(chain.tool_name)}"/>',
            f'  <joint name="{_name(chain.tool_name)}_fixed" type="fixed">',
            f'    <parent link="{_name(parent)}"/>',
            f'    <child link="{_name(chain.tool_name)}"/>',
            f'    <origin xyz="{_fmt(chain.tool_position)}" rpy="{_fmt(rpy)}"/>',
            "  </joint>",
        ]
    lines.append("</robot>")
    return "\n".join(lines) + "\n"
