"""One example's `qverify check` in fresh processes, with the check's own phase timings.

    .venv/bin/python benchmarks/bench_check_phases.py [examples/puma560_rmrc.yaml]

Runs ``check --no-sim`` and the full check once each and prints the wall time beside the JSON
``timing_s`` (proofs, SDP, simulation, model error, falsification): where a change moved the
time, not only how much. Made for ``benchmarks/ab_compare.py BASE -- <this script>``.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

QVERIFY = str(Path(sys.executable).parent / "qverify")


def main() -> None:
    example = sys.argv[1] if len(sys.argv) > 1 else "examples/puma560_rmrc.yaml"
    for extra in (["--no-sim"], []):
        started = time.perf_counter()
        out = subprocess.run([QVERIFY, "check", example, "--format", "json", *extra],
                             capture_output=True, text=True, check=False)
        wall = time.perf_counter() - started
        result = json.loads(out.stdout)
        phases = {k: round(v, 2) for k, v in result["timing_s"].items()}
        print(" ".join(extra) or "full", f"{wall:.2f}", phases, result["verdict"])


if __name__ == "__main__":
    main()
