"""Run one benchmark command against two versions of qverify, alternately, in one session.

    .venv/bin/python benchmarks/ab_compare.py BASE [--repeat 3] -- benchmarks/bench_falsify.py \
        --runs 1000 --parts ab

``BASE`` is a commit: its tree is unpacked as a flat ``qverify`` package (``proofs/``,
``systems/`` and ``reports/`` moved under it, as the install maps them) and put first on
``PYTHONPATH``; the other side is the working tree as installed. Both run the working tree's
command (its scripts and examples) from the repository's root, so only the package differs,
and a script must only use what both versions have. Each side keeps its own numba
cache (compiled before the first timed round), and the two alternate ``--repeat`` times, so the
machine's load falls on both alike. The command's output is printed per round, labelled; the
ratios are read from matching lines.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _unpack(commit: str, into: Path) -> None:
    tree = into / "tree"
    tree.mkdir()
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", commit], check=True,
                             capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(tree)], input=archive, check=True)
    package = into / "package"
    package.mkdir()
    shutil.copytree(tree / "qverify", package / "qverify")
    for folder in ("proofs", "systems", "reports"):
        shutil.copytree(tree / folder, package / "qverify" / folder)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("base")
    parser.add_argument("--repeat", type=int, default=3)
    argv = sys.argv[1:]
    if "--" not in argv or argv.index("--") == len(argv) - 1:
        parser.error("expected a command after --")
    split = argv.index("--")
    args = parser.parse_args(argv[:split])
    command = argv[split + 1:]
    with tempfile.TemporaryDirectory(prefix="qverify-ab-") as scratch:
        scratch = Path(scratch)
        _unpack(args.base, scratch)
        sides = {
            f"base {args.base}": {"PYTHONPATH": str(scratch / "package"),
                                  "NUMBA_CACHE_DIR": str(scratch / "cache-base")},
            "working tree": {"NUMBA_CACHE_DIR": str(scratch / "cache-work")},
        }
        for extra in sides.values():  # compile each side's kernels once
            subprocess.run([sys.executable, *command], cwd=ROOT, env={**os.environ, **extra},
                           capture_output=True, check=False)
        for round_ in range(args.repeat):
            for label, extra in sides.items():
                out = subprocess.run([sys.executable, *command], cwd=ROOT,
                                     env={**os.environ, **extra}, capture_output=True, text=True)
                print(f"## round {round_ + 1}, {label}\n{out.stdout}{out.stderr[-2000:]}",
                      flush=True)


if __name__ == "__main__":
    main()
