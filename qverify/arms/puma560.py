"""The Unimation PUMA 560, standard DH, with its dynamic parameters.

Sources (figures carried over, with their citations):

* Kinematics, link masses, centres of mass, link inertias, motor inertias, gear ratios and
  joint limits: P. I. Corke and B. Armstrong-Hélouvry, "A search for consensus among model
  parameters reported for the PUMA 560 robot", Proc. IEEE ICRA 1994, pp. 1608–1613, in the
  standard-DH form tabulated in P. I. Corke's Robotics Toolbox (``mdl_puma560``). Inertias are
  about the centre of mass, in DH link frame ``i``.
* Maximum joint torques: B. Armstrong, O. Khatib and J. Burdick, "The explicit dynamic model
  and inertial parameters of the PUMA 560 arm", Proc. IEEE ICRA 1986, Table 7.
* Maximum joint speeds: P. I. Corke, *Visual Control of Robots: High-Performance Visual
  Servoing*, Research Studies Press, 1996, Table 2.21, load-referenced velocity limits
  (1.92, 1.51, 2.40, 5.34, 5.09, 5.74 rad/s). We could not read the book itself here: the
  figures and table numbers are as quoted, with the book's Table 2.18 motor velocity limits
  (120, 163, 129, 406, 366, 440 rad/s), by a third-party model library; each figure equals that
  motor limit divided by the gear ratio below, to the two decimals printed. Unimation's own
  joint speed specification was not found. These limits come from Corke's measurements of the
  motors' voltage saturation, not from a manufacturer data sheet.

Deviation from the sources, stated so nobody trips on it: the sources give link 1 zero mass
and the inertia ``diag(0, 0.35, 0)``, which is not a physical rigid body and which Drake
rejects. Link 1 turns about the fixed vertical axis through its centre of mass, so only its
moment about that axis (``Iyy = 0.35`` in DH frame 1) enters the joint-space dynamics. We use
mass 1 kg at the axis and ``diag(0.175, 0.35, 0.175)``; ``M(q)``, ``C`` and ``g`` are unchanged.

Second deviation: link 3's published inertia ``diag(0.066, 0.086, 0.0125)`` (DH frame 3) breaks
the triangle inequality (``0.066 + 0.0125 < 0.086``), so no rigid body has it. Drake's URDF
parser replaces such an inertia by a solid sphere (with a warning), which made Drake's reading
of the bundled URDF disagree with qverify's. We raise the moment about the forearm's own axis
(DH ``z3``, joint 4's axis) from 0.0125 to 0.020 = 0.086 - 0.066, the smallest value a body with
the two published moments about the other axes can have; the moments about joint 2 and 3's axis
(0.086) and about ``x3`` (0.066) are the published ones. ``M(q)`` changes by at most 0.0075 kg m²
in the joint-1 entries (test: ``tests/test_bundled_arms.py``).
"""

from __future__ import annotations

import numpy as np

from qverify.kinematics import DHRow, LinkInertia, SerialChain

DEG = np.pi / 180.0

DH_TABLE = [
    DHRow(a=0.0, alpha=np.pi / 2, d=0.0),
    DHRow(a=0.4318, alpha=0.0, d=0.0),
    DHRow(a=0.0203, alpha=-np.pi / 2, d=0.15005),
    DHRow(a=0.0, alpha=np.pi / 2, d=0.4318),
    DHRow(a=0.0, alpha=-np.pi / 2, d=0.0),
    DHRow(a=0.0, alpha=0.0, d=0.0),
]

MASSES = [1.0, 17.4, 4.8, 0.82, 0.34, 0.09]  # link 1: see the module note
CENTRES_OF_MASS = [
    [0.0, 0.0, 0.0],
    [-0.3638, 0.006, 0.2275],
    [-0.0203, -0.0141, 0.070],
    [0.0, 0.019, 0.0],
    [0.0, 0.0, 0.0],
    [0.0, 0.0, 0.032],
]
INERTIA_DIAGONALS = [
    [0.175, 0.35, 0.175],  # link 1: see the module note
    [0.13, 0.524, 0.539],
    [0.066, 0.086, 0.020],  # link 3: Izz raised from 0.0125, see the module note
    [1.8e-3, 1.3e-3, 1.8e-3],
    [0.3e-3, 0.4e-3, 0.3e-3],
    [0.15e-3, 0.15e-3, 0.04e-3],
]
MOTOR_INERTIAS = [200e-6, 200e-6, 200e-6, 33e-6, 33e-6, 33e-6]
GEAR_RATIOS = [-62.6111, 107.815, -53.7063, 76.0364, 71.923, 76.686]
JOINT_LIMITS_DEG = [(-160, 160), (-45, 225), (-225, 45), (-110, 170), (-100, 100), (-266, 266)]
EFFORT_LIMITS = [97.6, 186.4, 89.4, 24.2, 20.1, 21.3]  # N m, Armstrong et al. (1986)
VELOCITY_LIMITS = [1.92, 1.51, 2.40, 5.34, 5.09, 5.74]  # rad/s, Corke (1996), Table 2.21

NAMED_POSES = {
    "qz": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],  # zero angles, L shape
    "qr": [0.0, np.pi / 2, -np.pi / 2, 0.0, 0.0, 0.0],  # ready, arm straight up
    "qs": [0.0, 0.0, -np.pi / 2, 0.0, 0.0, 0.0],  # stretched horizontally
    # nominal, dextrous (Corke's qn with q3 = -pi, which is inside the limits; +pi is not)
    "qn": [0.0, np.pi / 4, -np.pi, 0.0, np.pi / 4, 0.0],
}


def puma560(*, reflected_inertia: bool = True) -> SerialChain:
    """The PUMA 560 as a :class:`SerialChain` (6 revolute joints, tool = DH frame 6 = ``link6``).

    ``reflected_inertia`` keeps the motor rotor inertias and gear ratios, so the plant's mass
    matrix includes ``J_m G^2`` on its diagonal, as on the real arm.
    """
    inertias = [
        LinkInertia(m, np.array(c), np.diag(i))
        for m, c, i in zip(MASSES, CENTRES_OF_MASS, INERTIA_DIAGONALS, strict=True)
    ]
    lower = [lo * DEG for lo, _ in JOINT_LIMITS_DEG]
    upper = [hi * DEG for _, hi in JOINT_LIMITS_DEG]
    return SerialChain.from_dh(
        "puma560",
        DH_TABLE,
        inertias=inertias,
        lower=lower,
        upper=upper,
        effort=EFFORT_LIMITS,
        velocity=VELOCITY_LIMITS,
        rotor_inertia=MOTOR_INERTIAS if reflected_inertia else None,
        gear_ratio=GEAR_RATIOS if reflected_inertia else None,
        tool_name="link6",
        base_link="base",
        named_poses={name: np.array(q) for name, q in NAMED_POSES.items()},
        source="Corke & Armstrong-Helouvry (1994), standard DH",
    )
