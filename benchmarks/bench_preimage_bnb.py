"""The preimage branch and bound (issue 17 item 3) on the bundled square-arm RMRC examples.

    .venv/bin/python benchmarks/bench_preimage_bnb.py [--capacity 3000000] [--reach 1.6]
        [--scales 1,0.5,0.2] [--static] [--bisect 0]

For each example and envelope scale ``s`` (position, angle and velocity times ``s``) it runs
:func:`qverify.proofs.preimage_bnb.preimage_bnb` on the certified level ``c(s)/α`` and prints
whether it proved ``σ_min >= margin`` and the joint limits on the component of the start,
with the cells, the time and the reason when not. ``--static`` holds the desired pose at its
start (the slice ``t = 0`` alone: what the moving path adds to the cost). ``--bisect k`` adds
``k`` bisection steps on the scale between the largest proved and the smallest unproved one.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from qverify.proofs.preimage_bnb import envelope_level, preimage_bnb  # noqa: E402
from test_falsify import _proved  # noqa: E402

from qverify.gate import envelope_of  # noqa: E402
from qverify.trajectory import Trajectory  # noqa: E402

EXAMPLES = ("puma560_rmrc.yaml", "ur5e_rmrc.yaml")


def _row(name, scale, static, result):
    figure = f"{result.sigma_lower_bound:.4f}" if result.proved else "—"
    print(f"| {name} | {'t = 0 slice' if static else 'moving path'} | {scale:g} | "
          f"{result.level:.4g} | {'proved' if result.proved else 'not proved'} | {figure} | "
          f"{result.cells} | {result.component_cells} | {result.seconds:.1f} | "
          f"{result.reason or ''} |", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--capacity", type=int, default=3_000_000)
    parser.add_argument("--reach", type=float, default=1.6)
    parser.add_argument("--scales", default="1,0.5,0.2")
    parser.add_argument("--static", action="store_true")
    parser.add_argument("--bisect", type=int, default=0)
    parser.add_argument("--examples", default=",".join(EXAMPLES))
    args = parser.parse_args()
    print("| example | desired pose | envelope scale | c/α | result | proved σ_min ≥ | cells | "
          "component cells | s | reason |")
    print("|---|---|---:|---:|---|---:|---:|---:|---:|---|")
    for name in args.examples.split(","):
        config, certificate, _ = _proved(name)
        alpha = certificate["roa_alpha"]
        envelope = envelope_of(config)
        trajectory = config.trajectory
        if args.static:
            p0, xi0 = config.chain.forward_kinematics(config.start_q)
            trajectory = Trajectory(p0, xi0, [])
        margin = config.requirements.min_singularity_margin

        def run(scale, trajectory=trajectory, config=config, alpha=alpha, envelope=envelope,
                margin=margin):
            return preimage_bnb(config.chain, trajectory, config.start_q,
                                envelope_level(alpha, envelope, scale) / alpha, margin,
                                reach=args.reach, capacity=args.capacity)

        proved, unproved = 0.0, None
        for scale in sorted(float(s) for s in args.scales.split(",")):
            result = run(scale)
            _row(name, scale, args.static, result)
            if result.proved:
                proved = scale
            elif unproved is None:
                unproved = scale
        if unproved is not None and args.bisect:
            low, high = proved, unproved
            for _ in range(args.bisect):
                middle = 0.5 * (low + high)
                result = run(middle)
                _row(name, middle, args.static, result)
                low, high = (middle, high) if result.proved else (low, middle)


if __name__ == "__main__":
    main()
