"""Bundled arm models and the loader for a user's own URDF (no network needed).

``load_arm("puma560")``, ``load_arm("puma560_urdf")`` (the same arm read from the bundled
URDF file), ``load_arm("spherical_wrist")``, or ``load_arm("path/to/arm.urdf", "ee_link")``.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from qverify.errors import ModelError, UnknownFrameError
from qverify.kinematics import SerialChain
from qverify.urdf import load_urdf

BUNDLED_ARMS = ("puma560", "puma560_urdf", "spherical_wrist")


def bundled_urdf_path(name: str) -> Path:
    """Path of a URDF file shipped with qverify (``puma560``)."""
    path = Path(str(resources.files("qverify.arms") / "data" / f"{name}.urdf"))
    if not path.exists():
        raise ModelError(f"no bundled URDF called {name!r}")
    return path


def load_arm(name_or_path: str | Path, end_effector: str | None = None) -> SerialChain:
    """A bundled arm by name, or a serial chain read from a URDF file path.

    ``end_effector`` names a frame of the arm; for a bundled arm it defaults to the flange
    (``link6`` for the PUMA 560) and must be one of the arm's frames.
    """
    text = str(name_or_path)
    if text in ("puma560", "puma560_urdf", "spherical_wrist"):
        if text == "puma560":
            from qverify.arms.puma560 import puma560

            chain = puma560()
        elif text == "spherical_wrist":
            from qverify.arms.spherical_wrist import spherical_wrist

            chain = spherical_wrist()
        else:
            from qverify.arms.puma560 import NAMED_POSES

            chain = load_urdf(bundled_urdf_path("puma560"), "link6", name="puma560_urdf")
            chain.named_poses.update({k: chain.check_q(v) for k, v in NAMED_POSES.items()})
        if end_effector is not None and end_effector != chain.tool_name:
            if end_effector not in chain.frame_names:
                raise UnknownFrameError(
                    f"end_effector {end_effector!r} is not a frame of {text!r}; "
                    f"its frames are {chain.frame_names}"
                )
            raise ModelError(
                f"end_effector {end_effector!r}: bundled arm {text!r} controls its flange "
                f"{chain.tool_name!r}; choose that frame or load a URDF with another tool link"
            )
        return chain
    if text.endswith(".urdf") or Path(text).suffix.lower() == ".urdf":
        return load_urdf(text, end_effector)
    raise ModelError(
        f"arm: expected one of {list(BUNDLED_ARMS)} or a path to a .urdf file, found {text!r}"
    )


__all__ = ["BUNDLED_ARMS", "bundled_urdf_path", "load_arm"]
