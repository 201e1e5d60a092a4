"""Exception types raised by qverify.

Every error names the offending field, what was expected and what was found, so that a
user never has to read a traceback from inside numpy to know what went wrong.
"""

from __future__ import annotations


class QverifyError(Exception):
    """Base class of every error qverify raises on purpose."""


class ShapeError(QverifyError, ValueError):
    """An array argument has the wrong shape."""


class NotUnitQuaternionError(QverifyError, ValueError):
    """A quaternion that must lie on S^3 does not have unit norm."""


class InvalidRotationError(QverifyError, ValueError):
    """A matrix that must be a rotation (orthonormal, det = +1) is not."""


class UnknownFrameError(QverifyError, KeyError):
    """A frame (link or end-effector) name is not part of the model."""

    def __str__(self) -> str:  # KeyError would otherwise quote the whole message
        return str(self.args[0]) if self.args else ""


class UnknownJointError(QverifyError, KeyError):
    """A joint name is not part of the model."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class ModelError(QverifyError, ValueError):
    """An arm description (DH table, URDF, parameters) is malformed or unsupported."""


class PlanningError(QverifyError, ValueError):
    """A path or trajectory request cannot be satisfied as stated."""
