"""Checks on a user's URDF file before :func:`qverify.urdf.load_urdf` reads it as a chain.

They bound the work a hostile or broken file can cause: the path must be a regular file of at
most :data:`~qverify.safe_io.MAX_URDF_FILE_BYTES`, its joints must not form a cycle (a walk
from a link to the root would otherwise never end), every number in an ``<origin>``,
``<axis>``, ``<limit>``, ``<mass>``, ``<inertia>`` or Drake transmission element must be a
number that is not NaN, of magnitude at most :data:`MAX_URDF_MAGNITUDE` (infinite limits
stay allowed), and no two links or two joints may share a name. :mod:`qverify.config` also
holds the chain to :data:`MAX_CHAIN_JOINTS` moving joints. Every message names the file and
the joint or link.
"""

from __future__ import annotations

import math
import os
import stat
import xml.etree.ElementTree as ET
from pathlib import Path

from qverify.errors import ModelError
from qverify.safe_io import MAX_URDF_FILE_BYTES, clip, quote

__all__ = ["check_urdf_file", "MAX_URDF_MAGNITUDE", "MAX_CHAIN_JOINTS"]

MAX_URDF_MAGNITUDE = 1e6
"""SI units: no length (m), mass (kg), inertia (kg m²), effort or rate of an arm reaches 1e6."""

MAX_CHAIN_JOINTS = 32
"""Real arms have 3 to 7 joints, mobile manipulators a dozen; the proofs grow with n."""

_NUMERIC = {
    "origin": ("xyz", "rpy"),
    "axis": ("xyz",),
    "limit": ("lower", "upper", "effort", "velocity"),
    "mass": ("value",),
    "inertia": ("ixx", "iyy", "izz", "ixy", "ixz", "iyz"),
    "{http://drake.mit.edu}rotor_inertia": ("value",),
    "{http://drake.mit.edu}gear_ratio": ("value",),
}


def _owner(parents: dict, element: ET.Element) -> str:
    """``joint 'j1'`` or ``link 'l2'``: the nearest enclosing joint or link."""
    node: ET.Element | None = element
    while node is not None:
        if node.tag in ("joint", "link"):
            return f"{node.tag} {quote(node.get('name', ''))}"
        node = parents.get(node)
    return f"<{element.tag}>"


def check_urdf_file(path: str | Path) -> None:
    """Raise :class:`ModelError` naming the file if ``path`` is not a URDF we can read safely."""
    name = str(path)
    shown = quote(name, 120)
    try:
        info = os.stat(name)
    except FileNotFoundError:
        raise ModelError(f"urdf {shown}: file not found") from None
    except OSError as exc:
        raise ModelError(f"urdf {shown}: cannot read it ({exc.strerror})") from None
    except ValueError:
        raise ModelError("urdf: a path cannot hold a NUL character") from None
    if stat.S_ISDIR(info.st_mode):
        raise ModelError(f"urdf {shown} is a folder, not a URDF file")
    if not stat.S_ISREG(info.st_mode):
        raise ModelError(f"urdf {shown} is not a regular file (a device, pipe or socket)")
    if info.st_size > MAX_URDF_FILE_BYTES:
        raise ModelError(
            f"urdf {shown} has {info.st_size} bytes; the limit is {MAX_URDF_FILE_BYTES} bytes "
            f"({MAX_URDF_FILE_BYTES // (1024 * 1024)} MiB), see docs/cli.md"
        )
    try:
        root = ET.parse(name).getroot()
    except ET.ParseError as exc:
        raise ModelError(f"urdf {shown} is not valid XML: {clip(str(exc), 200)}") from None
    except OSError as exc:
        raise ModelError(f"urdf {shown}: cannot read it ({exc.strerror})") from None
    parents = {child: parent for parent in root.iter() for child in parent}
    for element in root.iter():
        attributes = _NUMERIC.get(element.tag)
        if attributes is None:
            continue
        for attribute in attributes:
            text = element.get(attribute)
            if text is None:
                continue
            for token in text.split():
                try:
                    value = float(token)
                except ValueError:
                    continue  # load_urdf names the malformed number
                infinite_ok = element.tag == "limit"  # an absent limit is an infinite one
                if math.isnan(value) or (
                    abs(value) > MAX_URDF_MAGNITUDE
                    and (math.isfinite(value) or not infinite_ok)
                ):
                    where = _owner(parents, element)
                    tag = element.tag.rpartition("}")[2]
                    raise ModelError(
                        f"urdf {shown}: {where} <{tag} {attribute}>: expected numbers of "
                        f"magnitude at most 1e6 (not NaN), found {quote(text)}"
                    )
    _check_unique_names(root, shown)
    _check_joint_graph(root, shown)


def _check_unique_names(root: ET.Element, shown: str) -> None:
    """Two links (or two joints) of one name are refused: a frame named by ``end_effector``
    or a joint named in a message would be ambiguous, and URDF readers differ on which one
    they keep (the URDF specification requires distinct names)."""
    for tag in ("link", "joint"):
        seen: set[str] = set()
        for element in root.findall(tag):
            name = element.get("name", "")
            if name in seen:
                count = sum(e.get("name", "") == name for e in root.findall(tag))
                raise ModelError(
                    f"urdf {shown}: {count} <{tag}> elements are named {quote(name)}; "
                    f"every {tag} needs its own name"
                )
            seen.add(name)


def _check_joint_graph(root: ET.Element, shown: str) -> None:
    """No cycle among the joints' parent -> child links (each walk is bounded by the links)."""
    parent_of: dict[str, tuple[str, str]] = {}  # child link -> (parent link, joint name)
    for joint in root.findall("joint"):
        parent_el, child_el = joint.find("parent"), joint.find("child")
        if parent_el is None or child_el is None:
            continue  # load_urdf names the joint
        child = child_el.get("link", "")
        if child not in parent_of:  # two parents: load_urdf names the link
            parent_of[child] = (parent_el.get("link", ""), joint.get("name", ""))
    done: set[str] = set()
    for start in parent_of:
        walk: list[str] = []
        on_walk: set[str] = set()
        link = start
        while link in parent_of and link not in done:
            if link in on_walk:
                cycle = walk[walk.index(link) :]
                joints = [quote(parent_of[child][1]) for child in cycle]
                links = [quote(child) for child in cycle]
                more = f" and {len(cycle) - 6} more" if len(cycle) > 6 else ""
                raise ModelError(
                    f"urdf {shown}: joints {', '.join(joints[:6])}{more} form a cycle "
                    f"through links {', '.join(links[:6])}{more}; a serial arm is a tree from "
                    "one root link"
                )
            walk.append(link)
            on_walk.add(link)
            link = parent_of[link][0]
        done.update(walk)
