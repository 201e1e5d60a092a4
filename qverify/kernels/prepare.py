"""Compile every kernel once, ahead of the first check (``qverify prepare``; ``make`` runs it
at install).

numba compiles a kernel on its first call and stores the machine code in
``qverify/kernels/__pycache__`` (``cache=True``), so the first check after an install or an
upgrade spends about a minute of CPU compiling. Preparing runs the gate on two small bundled
examples, one per controller, with tiny budgets: every compiled entry point the gate, the
Drake systems and the samplers call (falsification's placement and batched RK4, the
reduced-model samplers of both controllers, the LeafSystems' control and trajectory kernels)
is then compiled with the argument types the real runs use, and later processes load it.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path

__all__ = ["PREPARE_EXAMPLES", "cache_is_cold", "prepare_kernels"]

PREPARE_EXAMPLES = ("rrr_position.yaml", "puma560_rac.yaml")
"""One RMRC and one RAC example (bundled with the repository): between them they reach every
kernel."""
_MAIN_KERNEL = "integrate.rk4_batch-"  # the falsification's kernel, the costliest to compile


def _cache_dir() -> Path:
    return Path(__file__).resolve().parent / "__pycache__"


def cache_is_cold() -> bool:
    """True when the main kernel has no stored machine code for this Python, so that the next
    run compiles (the first run after an install or an upgrade: about a minute of CPU)."""
    tag = f"py{sys.version_info.major}{sys.version_info.minor}"
    return not any(_cache_dir().glob(f"{_MAIN_KERNEL}*.{tag}.nbi"))


def _examples_dir() -> Path | None:
    for parent in Path(__file__).resolve().parents:
        candidate = parent / "examples"
        if all((candidate / name).is_file() for name in PREPARE_EXAMPLES):
            return candidate
    return None


def prepare_kernels(say: Callable[[str], None] = print) -> float:
    """Compile (or load) every kernel by small gate runs; returns the seconds taken.

    ``say`` gets one line per step. Raises :class:`~qverify.errors.QverifyError` when the
    bundled examples are not beside the package (an installed wheel without the repository):
    the first check then compiles instead.
    """
    from qverify.config import load_config
    from qverify.errors import QverifyError
    from qverify.gate import run_gate

    examples = _examples_dir()
    if examples is None:
        raise QverifyError(
            f"the bundled examples {', '.join(PREPARE_EXAMPLES)} are not beside qverify; "
            "the first check will compile the kernels instead"
        )
    started = time.perf_counter()
    for index, name in enumerate(PREPARE_EXAMPLES, start=1):
        say(f"qverify prepare: compiling the kernels, {index} of {len(PREPARE_EXAMPLES)}: "
            f"a small check of examples/{name}")  # fmt: skip
        run_gate(load_config(examples / name), simulate=True, falsify_runs=4,
                 empirical_samples=64)  # fmt: skip
    return time.perf_counter() - started
