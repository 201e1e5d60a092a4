"""qverify: verification of unit-quaternion task-space control (Campa & Camarillo 2008).

The core package is pure numpy: it never imports pydrake. Drake systems live in
``systems/``, certificates in ``proofs/`` and HTML reports in ``reports/``.
Quaternions are scalar first (wxyz) throughout.
"""

from qverify.errors import (
    InvalidRotationError,
    ModelError,
    NotUnitQuaternionError,
    PlanningError,
    QverifyError,
    ShapeError,
    UnknownFrameError,
    UnknownJointError,
)

__version__ = "0.1.0"

__all__ = [
    "InvalidRotationError",
    "ModelError",
    "NotUnitQuaternionError",
    "PlanningError",
    "QverifyError",
    "ShapeError",
    "UnknownFrameError",
    "UnknownJointError",
    "__version__",
]
