"""qverify: verification of unit-quaternion task-space control (Campa & Camarillo 2008).

The core package is pure numpy: it never imports pydrake. Drake systems live in
``systems/``, certificates in ``proofs/`` and HTML reports in ``reports/``.
Quaternions are scalar first (wxyz) throughout.
"""

from qverify.errors import (
    InvalidRotationError,
    ModelError,
    NotUnitQuaternionError,
    PlanningError,
    QverifyError,
    ShapeError,
    UnknownFrameError,
    UnknownJointError,
)

__version__ = "0.1.0"


def check(source, *, simulate: bool = True, falsify: bool = True,
          falsify_runs: int | None = None, samples: int = 10_000, base=None):
    """Run the CI gate (:func:`qverify.gate.run_gate`) on ``source``: a path to a gains.yaml,
    its text (a string with a newline; relative paths in it resolve against ``base``, default
    the working folder), or a :class:`qverify.config.GateConfig`.

    Returns the :class:`qverify.gate.GateResult` (``.verdict``, ``.checks``, ``.as_json()``);
    in a notebook it shows the HTML report inline. Invalid input raises
    :class:`qverify.config.ConfigError` naming the file, line and key. Loading Drake waits
    until a simulation needs it.
    """
    import os
    from pathlib import Path

    from qverify.config import GateConfig, load_config, parse_config
    from qverify.gate import run_gate

    if isinstance(source, GateConfig):
        config = source
    elif isinstance(source, str) and "\n" in source:
        config = parse_config(source, "<string>", Path(base) if base else Path.cwd())
    elif isinstance(source, (str, os.PathLike)):
        config = load_config(source)
    else:
        raise TypeError(
            "source: expected a path to a gains.yaml, its text or a GateConfig, found "
            f"{type(source).__name__}"
        )
    return run_gate(config, simulate=simulate, falsify=falsify, falsify_runs=falsify_runs,
                    empirical_samples=samples)

__all__ = [
    "InvalidRotationError",
    "ModelError",
    "NotUnitQuaternionError",
    "PlanningError",
    "QverifyError",
    "ShapeError",
    "UnknownFrameError",
    "UnknownJointError",
    "__version__",
    "check",
]
