"""How far a full-rank proof that rests only on the certified task-error bound can reach.

    .venv/bin/python benchmarks/bench_tube_reach.py [--rays 3000]

The sublevel-set tube (``qverify.proofs.sublevel_tube``) and any other trap argument that uses
only the certificate's bound on the task error must keep ``J`` full rank on every
configuration whose task error the certified set allows. For the bundled square-arm RMRC
examples this walks straight rays in joint space from ``start_q`` while the start pose's error
stays inside the projection of the certified set, ``α (2 (1 - η~) + |p~|²/2) <= c`` (the
envelope's level ``c``), and reports the smallest ``σ_min(J)`` met on them: configurations
joined to ``start_q`` inside that set, so a proof that knows only the error bound cannot
exclude them. When that ``σ_min`` is below the required margin, no such proof can show the
margin, whatever its Lipschitz constants; when it is small but positive, a proof could at
best show full rank. The figure is sampled (rays), so it is an upper estimate of the true
minimum over the connected set.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from test_falsify import _proved  # noqa: E402

from qverify.gate import envelope_of  # noqa: E402
from qverify.kinematics import singularity_margin  # noqa: E402

EXAMPLES = ("puma560_rmrc.yaml", "ur5e_rmrc.yaml")


def _reach(config, certificate, rays: int, seed: int = 0) -> tuple[float, float, float]:
    chain = config.chain
    alpha = certificate["roa_alpha"]
    envelope = envelope_of(config)
    theta = envelope.orientation_rad
    level = alpha * (2.0 - 2.0 * math.cos(theta / 2.0) + 0.5 * envelope.position_m**2) \
        + 0.5 * envelope.velocity**2
    q0 = np.asarray(config.start_q, dtype=float)
    p0, xi0 = chain.forward_kinematics(q0)
    rng = np.random.default_rng(seed)
    directions = rng.normal(size=(rays, chain.dof))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    steps = np.arange(1, 401) * 0.005  # up to 2 rad along each ray
    worst, longest = math.inf, 0.0
    for u in directions:
        q = q0 + steps[:, None] * u
        p, xi = chain.forward_kinematics(q)
        eta = np.abs(np.einsum("ij,j->i", xi, xi0))  # η~ of xi0 ⊗ xi*, on the near sheet
        value = alpha * (2.0 * (1.0 - np.minimum(eta, 1.0))
                         + 0.5 * np.sum((p - p0) ** 2, axis=1))
        outside = np.flatnonzero(value > level)
        inside = outside[0] if outside.size else len(steps)
        if inside == 0:
            continue
        sigma = singularity_margin(chain.jacobian(q[:inside]))
        worst = min(worst, float(np.min(sigma)))
        longest = max(longest, float(steps[inside - 1]))
    return worst, longest, float(singularity_margin(chain.jacobian(q0)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rays", type=int, default=3000)
    args = parser.parse_args()
    print("| example | σ_min at start_q | smallest σ_min inside the certified error set "
          "(sampled) | required margin | longest ray inside (rad) |")
    print("|---|---:|---:|---:|---:|")
    for name in EXAMPLES:
        config, certificate, _ = _proved(name)
        worst, longest, start = _reach(config, certificate, args.rays)
        margin = config.requirements.min_singularity_margin
        print(f"| {name} | {start:.4f} | {worst:.4f} | {margin:g} | {longest:.2f} |")


if __name__ == "__main__":
    main()
