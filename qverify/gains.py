"""Controller gains for the RMRC (Section 5.2) and the RAC (Section 5.3), validated.

A gain may be given as a scalar (a multiple of the identity), a list (a diagonal) or a nested
list (a full matrix, which must be symmetric). Every gain matrix must be positive definite;
the RAC's orientation damping must be ``Kvo = kv I`` with ``kv > 0``, as the paper requires.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from qverify.errors import QverifyError

Array = NDArray[np.float64]

__all__ = ["GainError", "gain_matrix", "RmrcGains", "RacGains", "smallest_eigenvalue"]


class GainError(QverifyError, ValueError):
    """A gain is not a symmetric positive-definite matrix of the right size."""


def gain_matrix(value: Any, size: int, name: str) -> Array:
    """A ``size × size`` symmetric positive-definite matrix from a scalar, list or matrix."""
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise GainError(
            f"{name}: expected a number, a list of {size} numbers or a {size}x{size} matrix, "
            f"found {value!r}"
        ) from exc
    if array.ndim == 0:
        matrix = float(array) * np.eye(size)
    elif array.ndim == 1:
        if array.shape != (size,):
            raise GainError(
                f"{name}: expected a diagonal of {size} numbers, found {array.shape[0]}"
            )
        matrix = np.diag(array)
    elif array.ndim == 2:
        if array.shape != (size, size):
            raise GainError(
                f"{name}: expected a {size}x{size} matrix, found {array.shape[0]}x{array.shape[1]}"
            )
        matrix = array
    else:
        raise GainError(f"{name}: expected at most a 2-D matrix, found shape {array.shape}")
    if not np.all(np.isfinite(matrix)):
        raise GainError(f"{name}: expected finite numbers, found {value!r}")
    asymmetry = float(np.max(np.abs(matrix - matrix.T)))
    if asymmetry > 1e-12 * max(1.0, float(np.max(np.abs(matrix)))):
        raise GainError(f"{name}: expected a symmetric matrix, found asymmetry {asymmetry:.3g}")
    matrix = 0.5 * (matrix + matrix.T)
    smallest = float(np.linalg.eigvalsh(matrix)[0])
    if smallest <= 0.0:
        raise GainError(
            f"{name}: expected a positive-definite matrix, found smallest eigenvalue {smallest:.6g}"
        )
    return matrix


def smallest_eigenvalue(matrix: Array) -> float:
    """``λ_m`` of a symmetric matrix."""
    return float(np.linalg.eigvalsh(matrix)[0])


@dataclass(frozen=True)
class RmrcGains:
    """``Kp`` (3×3), ``Ko`` (3×3) of the kinematic loop (50) and ``Kv`` (n×n) of the velocity
    loop (52)."""

    Kp: Array
    Ko: Array
    Kv: Array

    @classmethod
    def from_values(cls, Kp: Any, Ko: Any, Kv: Any, dof: int) -> RmrcGains:  # noqa: N803
        return cls(gain_matrix(Kp, 3, "Kp"), gain_matrix(Ko, 3, "Ko"), gain_matrix(Kv, dof, "Kv"))

    @property
    def dof(self) -> int:
        return self.Kv.shape[0]


@dataclass(frozen=True)
class RacGains:
    """``Kpp``, ``Kvp``, ``Kpo`` (3×3) and the scalar ``kv`` with ``Kvo = kv I`` (60)."""

    Kpp: Array
    Kvp: Array
    Kpo: Array
    kv: float

    @classmethod
    def from_values(cls, Kpp: Any, Kvp: Any, Kpo: Any, kv: Any) -> RacGains:  # noqa: N803
        kv_array = np.asarray(kv, dtype=float) if not isinstance(kv, str) else None
        if kv_array is None or kv_array.ndim != 0:
            matrix = None
            try:
                matrix = gain_matrix(kv, 3, "kv")
            except GainError:
                pass
            if matrix is not None and np.allclose(matrix, matrix[0, 0] * np.eye(3)):
                kv_value = float(matrix[0, 0])
            else:
                raise GainError(
                    f"kv: the RAC needs Kvo = kv I with a scalar kv > 0 (Section 5.3), found {kv!r}"
                )
        else:
            kv_value = float(kv_array)
        if not np.isfinite(kv_value) or kv_value <= 0.0:
            raise GainError(f"kv: expected a positive number, found {kv_value}")
        return cls(
            gain_matrix(Kpp, 3, "Kpp"),
            gain_matrix(Kvp, 3, "Kvp"),
            gain_matrix(Kpo, 3, "Kpo"),
            kv_value,
        )

    @property
    def Kvo(self) -> Array:  # noqa: N802
        return self.kv * np.eye(3)
