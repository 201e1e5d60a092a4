"""One URDF reading: qverify's numpy reader (``qverify.urdf.load_urdf``) and the chain derived
from Drake's ``Parser`` (``qverify.systems.plant.chain_from_plant``) agree on every bundled and
example URDF, joint by joint, to 1e-12: origins, axes, limits, actuators, link inertias (mass,
first moment and inertia about the link origin), the tool and gravity. A URDF whose inertia is no
rigid body is refused by qverify, because Drake's parser would swap it for a sphere."""

from __future__ import annotations

import pathlib
import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from qverify.systems.plant import chain_from_plant

from qverify.arms import load_arm
from qverify.arms import puma560 as puma_module
from qverify.errors import ModelError
from qverify.kinematics import LinkInertia, SerialChain
from qverify.quaternion import matrix_from_quaternion
from qverify.urdf import WORLD_LINK, chain_to_urdf, inertia_problem, load_urdf
from tests.test_kinematics import random_configurations

ROOT = pathlib.Path(__file__).parents[1]
URDFS = sorted((ROOT / "qverify" / "arms" / "data").glob("*.urdf")) + sorted(
    (ROOT / "examples" / "urdf").glob("*.urdf")
)
# A file that branches names its tool; the bundled arms control their flange.
END_EFFECTORS = {"rrpr_arm": "tool_flange", "puma560": "link6", "ur5e": "tool0",
                 "panda": "panda_link8"}
TOLERANCE = 1e-12


def _drake_chain(path: pathlib.Path, numpy_chain: SerialChain) -> SerialChain:
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(path))
    base = numpy_chain.base_link
    joints = [plant.get_joint(index) for index in plant.GetJointIndices()]
    has_parent = any(joint.child_body().name() == base for joint in joints)
    if base != WORLD_LINK and not has_parent:  # a file without a `world` link: weld its root
        plant.WeldFrames(plant.world_frame(), plant.GetBodyByName(base).body_frame())
    plant.Finalize()
    return chain_from_plant(plant, numpy_chain.tool_name)


def _about_origin(inertia: LinkInertia | None) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass, first moment m c and inertia about the link origin: defined for a massless link
    too (no inertial element reads as None in qverify and as mass 0 in Drake)."""
    if inertia is None:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    m, c = inertia.mass, inertia.com
    return m, m * c, inertia.inertia + m * (c @ c * np.eye(3) - np.outer(c, c))


def _rotation(quaternion: np.ndarray) -> np.ndarray:
    return matrix_from_quaternion(np.asarray(quaternion))


@pytest.mark.parametrize("path", URDFS, ids=[p.stem for p in URDFS])
def test_numpy_reader_and_drake_parser_agree(path, rng):
    ours = load_urdf(path, END_EFFECTORS.get(path.stem))
    drakes = _drake_chain(path, ours)
    transmitted = {
        joint.get("name")
        for joint in ET.parse(path).getroot().findall("transmission/joint")
    }
    assert drakes.joint_names == ours.joint_names
    assert drakes.link_names == ours.link_names
    assert [j.kind for j in drakes.joints] == [j.kind for j in ours.joints]
    for a, b in zip(ours.joints, drakes.joints, strict=True):
        where = f"{path.name} joint {a.name!r}"
        assert np.max(np.abs(a.origin_position - b.origin_position)) < TOLERANCE, where
        assert np.max(np.abs(_rotation(a.origin_quaternion) - _rotation(b.origin_quaternion))) < (
            TOLERANCE
        ), where
        assert np.max(np.abs(a.axis / np.linalg.norm(a.axis) - b.axis)) < TOLERANCE, where
        for field in ("lower", "upper", "velocity"):
            assert getattr(a, field) == getattr(b, field), f"{where} {field}"
        if a.name in transmitted:
            for field in ("effort", "rotor_inertia", "gear_ratio"):
                assert getattr(a, field) == getattr(b, field), f"{where} {field}"
        else:
            # Drake's parser adds an actuator only for a <transmission>; without one the plant
            # has no actuator (effort inf), and qverify's `<limit effort>` is the joint's only
            # effort figure.
            assert b.effort == np.inf and b.rotor_inertia == 0.0, where
        mass_a, first_a, inertia_a = _about_origin(a.inertia)
        mass_b, first_b, inertia_b = _about_origin(b.inertia)
        scale = max(1.0, float(np.max(np.abs(inertia_a))))
        assert abs(mass_a - mass_b) < TOLERANCE * max(1.0, mass_a), f"{where} mass"
        assert np.max(np.abs(first_a - first_b)) < TOLERANCE * scale, f"{where} first moment"
        assert np.max(np.abs(inertia_a - inertia_b)) < TOLERANCE * scale, f"{where} inertia"
    assert np.max(np.abs(ours.tool_position - drakes.tool_position)) < TOLERANCE
    assert np.max(np.abs(_rotation(ours.tool_quaternion) - _rotation(drakes.tool_quaternion))) < (
        TOLERANCE
    )
    assert np.array_equal(ours.gravity, drakes.gravity)
    for q in random_configurations(ours, rng, 20):
        p_a, xi_a = ours.forward_kinematics(q)
        p_b, xi_b = drakes.forward_kinematics(q)
        assert np.max(np.abs(p_a - p_b)) < TOLERANCE
        assert np.max(np.abs(_rotation(xi_a) - _rotation(xi_b))) < TOLERANCE
        assert np.max(np.abs(ours.jacobian(q) - drakes.jacobian(q))) < TOLERANCE


def test_every_shipped_urdf_is_covered():
    names = {p.stem for p in URDFS}
    assert {"puma560", "ur5e", "panda", "rrpr_arm", "rrr_position_arm"} <= names


def test_the_puma_link3_difference_was_drakes_sphere(tmp_path):
    """The old difference, reproduced: the published link-3 inertia diag(0.066, 0.086, 0.0125)
    breaks the triangle inequality, and Drake's parser replaces it by a solid sphere about the
    centre of mass (isotropic central inertia, mass kept) instead of reading it. qverify refuses
    such a file, naming the link, rather than read the arm differently from Drake."""
    from dataclasses import replace

    chain = load_arm("puma560")
    joints = list(chain.joints)
    link3 = joints[2].inertia
    # DH frame 3, Corke & Armstrong-Helouvry (1994): diag(0.066, 0.086, 0.0125); the bundled
    # model raises only the moment about z3 (the forearm's axis), to 0.086 - 0.066.
    assert puma_module.INERTIA_DIAGONALS[2] == [0.066, 0.086, 0.020]
    z3 = matrix_from_quaternion(joints[3].origin_quaternion)[:, 2]  # joint 4's axis, link frame
    published = link3.inertia - (0.020 - 0.0125) * np.outer(z3, z3)
    assert np.allclose(np.linalg.eigvalsh(published), [0.0125, 0.066, 0.086], atol=1e-15)
    assert inertia_problem(link3.mass, link3.inertia) is None  # the bundled, corrected one
    assert "triangle inequality" in inertia_problem(link3.mass, published)
    joints[2] = replace(joints[2], inertia=LinkInertia(link3.mass, link3.com, published))
    published_chain = replace(chain, joints=joints)
    with pytest.raises(ModelError, match=r"link 'link3' inertia: the principal moments"):
        chain_to_urdf(published_chain)
    # Written anyway (by hand, as the old file was), Drake swaps in a sphere...
    text = bundled_text = (ROOT / "qverify" / "arms" / "data" / "puma560.urdf").read_text()
    start = text.index('<link name="link3">')
    block = text[start : text.index("</link>", start)]
    izz_old = re.search(r'izz="([^"]+)"', block).group(1)  # the URDF's link frame: Izz is 0.086
    iyy_old = re.search(r'iyy="([^"]+)"', block).group(1)
    assert float(iyy_old) == pytest.approx(0.020)
    assert float(izz_old) == pytest.approx(0.086)
    text = text.replace(block, block.replace(f'iyy="{iyy_old}"', 'iyy="0.0125"'))
    assert text != bundled_text
    path = tmp_path / "puma560_published.urdf"
    path.write_text(text)
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(path))
    plant.Finalize()
    swapped = chain_from_plant(plant, "link6").joints[2].inertia
    assert swapped.mass == pytest.approx(link3.mass, rel=1e-12)
    assert np.allclose(swapped.inertia, swapped.inertia[0, 0] * np.eye(3), atol=1e-15)
    assert not np.allclose(swapped.inertia, published, atol=1e-3)
    # ... and qverify refuses to read it, naming the file's link and the reason.
    with pytest.raises(ModelError, match=r"link 'link3' inertial.*triangle inequality.*sphere"):
        load_urdf(path, "link6")


@pytest.mark.parametrize(
    ("inertia", "mass", "message"),
    [
        ('ixx="0.01" iyy="0.01" izz="-0.001"', "1", r"expected principal moments of inertia >= 0"),
        ('ixx="0.01" iyy="0.01" izz="0.01"', "-1", r"expected a mass >= 0, found -1"),
        ('ixx="0.001" iyy="0.001" izz="0.01"', "1", r"the principal moments .* break the triangle"),
    ],
)
def test_non_physical_inertia_in_a_user_urdf_is_refused(tmp_path, inertia, mass, message):
    text = f"""<robot name="one">
  <link name="world"/><link name="base"/>
  <joint name="w" type="fixed"><parent link="world"/><child link="base"/></joint>
  <link name="arm"><inertial><mass value="{mass}"/>
    <inertia {inertia} ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="j" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>"""
    path = tmp_path / "one.urdf"
    path.write_text(text)
    with pytest.raises(ModelError, match=r"link 'arm' inertial: " + message):
        load_urdf(path)
