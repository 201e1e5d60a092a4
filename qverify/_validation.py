"""Input checks shared by the pure-math modules."""

from __future__ import annotations

from typing import Any

import numpy as np

from qverify.errors import NotUnitQuaternionError, ShapeError

UNIT_NORM_TOLERANCE = 1e-6


def _describe(array: np.ndarray) -> str:
    return f"shape {array.shape}"


def check_vectors(value: Any, size: int, name: str) -> np.ndarray:
    """Return ``value`` as a float array of shape ``(..., size)``."""
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ShapeError(
            f"{name}: expected numbers of shape (..., {size}), found {value!r}"
        ) from exc
    if array.ndim == 0 or array.shape[-1] != size:
        raise ShapeError(f"{name}: expected shape (..., {size}), found {_describe(array)}")
    if not np.all(np.isfinite(array)):
        raise ShapeError(f"{name}: expected finite numbers, found NaN or inf")
    return array


def check_matrices(value: Any, rows: int, cols: int, name: str) -> np.ndarray:
    """Return ``value`` as a float array of shape ``(..., rows, cols)``."""
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ShapeError(
            f"{name}: expected numbers of shape (..., {rows}, {cols}), found {value!r}"
        ) from exc
    if array.ndim < 2 or array.shape[-2:] != (rows, cols):
        raise ShapeError(f"{name}: expected shape (..., {rows}, {cols}), found {_describe(array)}")
    if not np.all(np.isfinite(array)):
        raise ShapeError(f"{name}: expected finite numbers, found NaN or inf")
    return array


def check_unit_quaternions(
    value: Any, name: str, tolerance: float = UNIT_NORM_TOLERANCE
) -> np.ndarray:
    """Return ``value`` as wxyz quaternions of shape ``(..., 4)``, each of unit norm."""
    array = check_vectors(value, 4, name)
    norms = np.linalg.norm(array, axis=-1)
    worst = float(np.max(np.abs(norms - 1.0))) if norms.size else 0.0
    if worst > tolerance:
        raise NotUnitQuaternionError(
            f"{name}: expected unit quaternions (wxyz, |xi| = 1 within {tolerance:g}), "
            f"found a norm off by {worst:.3g}"
        )
    return array
