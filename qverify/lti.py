"""Small linear-systems tools for the proof path, on scipy alone.

python-control stays the user-facing library (:func:`qverify.linearize.linearize` returns a
``control.StateSpace``), but importing it costs over a second, and the proofs need only three
of its operations. These follow its conventions exactly (a test holds them to it):

* :func:`lyap`: ``X`` with ``A X + X Aᵀ + Q = 0`` (``control.lyap(A, Q)``);
* :func:`zoh`: ``(Φ, Γ) = (e^{AT}, ∫₀ᵀ e^{As} ds B)`` from one matrix exponential of
  ``[[A, B], [0, 0]] T`` (Van Loan), as ``control.c2d(..., method="zoh")``;
* :func:`poles`: the eigenvalues of ``A``.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm, solve_continuous_lyapunov

__all__ = ["lyap", "zoh", "poles"]


def lyap(a: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``X`` with ``A X + X Aᵀ + Q = 0``."""
    a = np.asarray(a, dtype=float)
    q = np.asarray(q, dtype=float)
    return solve_continuous_lyapunov(a, -q)


def zoh(a: np.ndarray, b: np.ndarray, period: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation of ``x' = A x + B u`` over ``period``."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    n, m = a.shape[0], b.shape[1]
    block = np.zeros((n + m, n + m))
    block[:n, :n] = a
    block[:n, n:] = b
    exponential = expm(block * period)
    return exponential[:n, :n], exponential[:n, n:]


def poles(a: np.ndarray) -> np.ndarray:
    """Poles of ``x' = A x``."""
    return np.linalg.eigvals(np.asarray(a, dtype=float))
