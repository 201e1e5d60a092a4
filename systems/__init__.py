"""Drake glue: the paper's controllers as LeafSystems, plants from chains (and chains from
plants), the desired-trajectory source and closed-loop simulation.

The names below are loaded on first use (PEP 562), so ``import qverify.systems.plant`` does
not pay for the controllers' compiled kernels.
"""

from __future__ import annotations

import importlib

from qverify.signals import SignalsHeld as _SignalsHeld

# Every module here needs pydrake. Its initialisation, interrupted by Ctrl-C, logs a CRITICAL
# "Could not initialize pydrake" and leaves it half-loaded: the signal waits for it (~1 s).
with _SignalsHeld():
    import pydrake  # noqa: F401

_EXPORTS = {
    "RmrcController": "qverify.systems.controllers",
    "RacController": "qverify.systems.controllers",
    "DesiredTrajectorySource": "qverify.systems.trajectory_source",
    "AddArmPlant": "qverify.systems.plant",
    "ArmPlant": "qverify.systems.plant",
    "PlantMismatchError": "qverify.systems.plant",
    "add_arm_to_plant": "qverify.systems.plant",
    "arm_plant_from_plant": "qverify.systems.plant",
    "chain_from_plant": "qverify.systems.plant",
    "check_chain_against_plant": "qverify.systems.plant",
    "make_arm_plant": "qverify.systems.plant",
    "ClosedLoopSpec": "qverify.systems.simulation",
    "InitialError": "qverify.systems.simulation",
    "simulate": "qverify.systems.simulation",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'qverify.systems' has no attribute {name!r}")


def __dir__() -> list[str]:
    return __all__
