"""Bounds ``kJp >= sup_q ||J_p(q)||`` and ``kJo >= sup_q ||J_o(q)||`` (51), spectral norms.

**Proved** bounds come from the chain's geometry only, never from sampling:

* ``J_o``: column ``i`` is the unit axis ``u_i`` (revolute) or zero (prismatic), so
  ``||J_o||_2 <= ||J_o||_F = sqrt(number of revolute joints)``.
* ``J_p``: a revolute column is ``u_i × (p - o_i)``, of length at most ``|p - o_i|``; a
  prismatic column is ``u_i``, of length 1. ``|p - o_i|`` is at most the sum of the lengths of
  the fixed offsets from joint ``i`` to the tool, plus the largest travel of every prismatic
  joint after ``i`` (which must then have finite limits). Then
  ``||J_p||_2 <= ||J_p||_F <= sqrt(Σ_i r_i^2)`` (Cauchy–Schwarz).

The **sampled** estimate (dense random sampling within the joint limits, then local
maximisation from the best samples) is a *lower* estimate of the supremum: it is reported
next to the bound, with the gap, and never used to certify.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from qverify.errors import ModelError
from qverify.kinematics import SerialChain

__all__ = ["JacobianBounds", "proved_jacobian_bounds", "sampled_jacobian_norms", "jacobian_bounds"]


@dataclass(frozen=True)
class JacobianBounds:
    """Proved bounds (used in certificates) and sampled estimates (reported only)."""

    kJp: float
    kJo: float
    kJp_sampled: float
    kJo_sampled: float
    samples: int

    @property
    def kJp_gap(self) -> float:
        """Relative gap ``(bound - estimate) / bound``."""
        return (self.kJp - self.kJp_sampled) / self.kJp if self.kJp > 0 else 0.0

    @property
    def kJo_gap(self) -> float:
        return (self.kJo - self.kJo_sampled) / self.kJo if self.kJo > 0 else 0.0

    def as_dict(self) -> dict[str, float]:
        return {
            "kJp": self.kJp,
            "kJo": self.kJo,
            "kJp_sampled": self.kJp_sampled,
            "kJo_sampled": self.kJo_sampled,
            "kJp_gap": self.kJp_gap,
            "kJo_gap": self.kJo_gap,
            "jacobian_samples": self.samples,
        }


def proved_jacobian_bounds(chain: SerialChain) -> tuple[float, float]:
    """``(kJp, kJo)`` from the geometry of ``chain`` (see the module docstring)."""
    n = chain.dof
    revolute = chain.revolute_mask
    # Fixed offset lengths: from joint i's origin to joint i+1's origin is |origin_{i+1}|.
    offsets = [float(np.linalg.norm(joint.origin_position)) for joint in chain.joints]
    tool = float(np.linalg.norm(chain.tool_position))
    travel = []
    for joint in chain.joints:
        if joint.kind == "prismatic":
            if not (np.isfinite(joint.lower) and np.isfinite(joint.upper)):
                raise ModelError(
                    f"joint {joint.name!r}: a proved Jacobian bound needs finite limits on "
                    "prismatic joints"
                )
            travel.append(max(abs(joint.lower), abs(joint.upper)))
        else:
            travel.append(0.0)
    squares = 0.0
    for i in range(n):
        if revolute[i]:
            reach = sum(offsets[i + 1 :]) + tool + sum(travel[i:])
            squares += reach**2
        else:
            squares += 1.0
    return float(np.sqrt(squares)), float(np.sqrt(np.count_nonzero(revolute)))


def _limits(chain: SerialChain) -> tuple[np.ndarray, np.ndarray]:
    lower = np.where(np.isfinite(chain.lower_limits), chain.lower_limits, -np.pi)
    upper = np.where(np.isfinite(chain.upper_limits), chain.upper_limits, np.pi)
    return lower, upper


def sampled_jacobian_norms(
    chain: SerialChain, samples: int = 20000, refine: int = 8, seed: int = 0
) -> tuple[float, float]:
    """Largest ``||J_p||_2`` and ``||J_o||_2`` found by sampling and local maximisation."""
    rng = np.random.default_rng(seed)
    lower, upper = _limits(chain)
    q = rng.uniform(lower, upper, size=(samples, chain.dof))
    jacobian = chain.jacobian(q)
    results = []
    for rows in (slice(0, 3), slice(3, 6)):
        norms = np.linalg.norm(jacobian[:, rows], ord=2, axis=(1, 2))
        best = float(np.max(norms))
        for start in q[np.argsort(norms)[-refine:]]:

            def negative_norm(x: np.ndarray, rows: slice = rows) -> float:
                return -float(np.linalg.norm(chain.jacobian(x)[rows], ord=2))

            found = minimize(
                negative_norm, start, method="L-BFGS-B", bounds=list(zip(lower, upper, strict=True))
            )
            best = max(best, -float(found.fun))
        results.append(best)
    return results[0], results[1]


def jacobian_bounds(chain: SerialChain, samples: int = 20000, seed: int = 0) -> JacobianBounds:
    """Proved bounds and sampled estimates for ``chain``."""
    kjp, kjo = proved_jacobian_bounds(chain)
    kjp_sampled, kjo_sampled = sampled_jacobian_norms(chain, samples, seed=seed)
    return JacobianBounds(kjp, kjo, kjp_sampled, kjo_sampled, samples)
