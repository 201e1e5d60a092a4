"""Shared fixtures: seeded generators and random unit quaternions."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20080101)


def random_quaternions(rng: np.random.Generator, count: int) -> np.ndarray:
    """Uniform random unit quaternions (wxyz), shape (count, 4)."""
    raw = rng.normal(size=(count, 4))
    return raw / np.linalg.norm(raw, axis=1, keepdims=True)


def same_rotation(a: np.ndarray, b: np.ndarray, atol: float = 1e-12) -> bool:
    """Double-cover-aware equality: a == b or a == -b, row by row."""
    a, b = np.asarray(a), np.asarray(b)
    direct = np.max(np.abs(a - b), axis=-1)
    flipped = np.max(np.abs(a + b), axis=-1)
    return bool(np.all(np.minimum(direct, flipped) < atol))
