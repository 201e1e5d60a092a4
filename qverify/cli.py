"""Command-line interface: ``qverify <command> ...``.

A thin layer over library functions; ``main(argv) -> int`` returns the exit code.

Exit codes (docs/cli.md): 0 success (every check passes), 1 a check fails, 2 invalid input or
usage (or an output that cannot be written), 3 inconclusive with nothing failed, 4 an internal
error: a bug in qverify, reported on one line; ``--debug`` shows its traceback. No Python
traceback reaches the user otherwise, and numpy's RuntimeWarnings are not shown (``--debug``
shows them).

Everything is validated before any check runs: every gains file, every option's number,
every output path (writable, not a folder or device, distinct from every input file and from
every other output). Outputs are written atomically; a replaced file is announced on stderr.
"""

from __future__ import annotations

import argparse
import codecs
import contextlib
import errno
import json
import os
import re
import sys
import traceback
import unicodedata
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from qverify.arms import BUNDLED_ARMS
from qverify.errors import QverifyError
from qverify.safe_io import OutputPlan, clip, quote

EXIT_OK, EXIT_FAIL, EXIT_INVALID, EXIT_INCONCLUSIVE, EXIT_INTERNAL = 0, 1, 2, 3, 4
EXIT_INTERRUPTED = 130  # Ctrl-C, as shells report SIGINT
EXIT_TERMINATED = 143  # SIGTERM (kill, a CI job cancelled), as shells report it
EXIT_CODES = {
    EXIT_OK: "every check passes",
    EXIT_FAIL: "a check fails",
    EXIT_INVALID: "invalid input or usage",
    EXIT_INCONCLUSIVE: "inconclusive, nothing failed",
    EXIT_INTERNAL: "internal error (a bug in qverify)",
}
MAX_SAMPLES = 1_000_000
"""Empirical ROA samples (--samples); 10 000, the default, take about a second."""
MAX_MESSAGE_CHARS = 1000
"""An error line is cut to this length."""
MAX_FALSIFY_RUNS = 100_000
"""Falsification runs (--falsify): compiled full-arm runs of a few seconds each (about 10^2 to
10^3 per second on 2 cores); the compute budget grows with the request."""
VERSION_PACKAGES = ("drake", "numpy", "scipy", "cvxpy", "clarabel", "control")
"""The libraries whose versions ``qverify --version`` shows after its own."""


class UsageError(QverifyError, ValueError):
    """A command-line option has a value outside its range."""


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread like Ctrl-C's KeyboardInterrupt, so that every
    ``finally`` (Dask clusters closed, temporary files removed) runs and exit is 143."""


_signals_received: list[int] = []
"""SIGINT/SIGTERM seen in this run. A signal's exception can be swallowed where it lands (in
an object's ``__del__`` or a compiled kernel's callback, which Python only reports as
"Exception ignored"); the record keeps it, and :func:`_raise_if_signalled` raises it again
before any output is written and before the run reports success."""


def _interruption_for(signum: int) -> KeyboardInterrupt:
    import signal

    return Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()


def _on_signal(signum, frame) -> None:
    _signals_received.append(signum)
    raise _interruption_for(signum)


def _unraisable_hook(previous, debug: bool = False):
    """``sys.unraisablehook`` that keeps quiet, once a signal has arrived, about what it left
    behind: its interruption swallowed where it landed (recorded, and raised again by
    :func:`_raise_if_signalled`), and the ``__del__`` errors of objects it cut off half-built
    (llvmlite's ``TargetData`` without ``_as_parameter_`` when Ctrl-C lands while numba
    loads). An interrupted run says only that it was interrupted; ``--debug`` shows them."""

    def hook(unraisable) -> None:
        if _signals_received and (
            isinstance(unraisable.exc_value, KeyboardInterrupt) or not debug
        ):
            return
        previous(unraisable)

    return hook


def _raise_if_signalled() -> None:
    """Raise the interruption of a signal whose exception was swallowed on its way up."""
    if _signals_received:
        raise _interruption_for(_signals_received[0])


def _interruption(exc: BaseException) -> KeyboardInterrupt | None:
    """The KeyboardInterrupt behind ``exc``, if any: a signal that arrives inside a compiled
    kernel surfaces as ``SystemError: CPUDispatcher(rk4_batch) returned a result with an
    exception set``, the interrupt its cause or context."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None


def _interrupted(exc: KeyboardInterrupt) -> int:
    terminated = isinstance(exc, Terminated)
    with contextlib.suppress(OSError, ValueError):
        _say(
            "qverify: terminated (SIGTERM); no output of this run was written"
            if terminated
            else "qverify: interrupted; no output of this run was written"
        )
    return EXIT_TERMINATED if terminated else EXIT_INTERRUPTED


ASCII_FALLBACKS = {
    "≻": ">", "≺": "<", "⪰": ">=", "⪯": "<=", "⊁": "not >", "≥": ">=", "≤": "<=", "≈": "~",
    "≡": "==", "≠": "!=", "±": "+/-", "∓": "-/+", "×": "x", "·": "*", "−": "-", "–": "-",
    "—": "--", "…": "...", "→": "->", "←": "<-", "⇔": "<=>", "∞": "inf", "√": "sqrt",
    "∈": " in ", "∩": " and ", "∝": " ~ ", "‖": "||", "⊗": "(x)", "∫": "int", "∂": "d",
    "²": "^2", "¹": "^1", "⁻": "^-", "⁺": "^+", "ᵀ": "^T", "₂": "_2", "½": "1/2", "°": " deg",
    "†": "+", "⋯": "...", "ℓ": "l", "α": "alpha", "β": "beta", "γ": "gamma", "δ": "delta",
    "Δ": "Delta", "ε": "eps", "ζ": "zeta", "η": "eta", "θ": "theta", "Θ": "Theta",
    "κ": "kappa", "λ": "lambda", "Λ": "Lambda", "μ": "mu", "ξ": "xi", "π": "pi", "Π": "Pi",
    "ρ": "rho", "σ": "sigma", "Σ": "Sigma", "τ": "tau", "φ": "phi", "Φ": "Phi", "ω": "omega",
    "Ω": "Omega", "Γ": "Gamma",
}
"""What the table's symbols become on a terminal that cannot show them
(``PYTHONIOENCODING=ascii``, a Latin-1 console): ``Q ≻ 0`` prints ``Q > 0``."""


def _ascii_fallback(error: UnicodeError) -> tuple[str, int]:
    """The codec error handler ``qverify-fallback``: a symbol the stream cannot encode
    becomes its :data:`ASCII_FALLBACKS` text, an accented letter its base letter, a file
    name's undecodable byte (a lone surrogate) its backslash escape, anything else ``?``."""
    if not isinstance(error, UnicodeEncodeError):
        raise error
    pieces = []
    for character in error.object[error.start : error.end]:
        if character in ASCII_FALLBACKS:
            pieces.append(ASCII_FALLBACKS[character])
        elif "\ud800" <= character <= "\udfff":
            pieces.append(f"\\u{ord(character):04x}")
        else:
            base = unicodedata.normalize("NFKD", character).encode("ascii", "ignore").decode()
            pieces.append(base if base or unicodedata.combining(character) else "?")
    return "".join(pieces), error.end


codecs.register_error("qverify-fallback", _ascii_fallback)


def _use_fallbacks(stream) -> None:
    """Let ``stream`` print what its encoding cannot (see :func:`_ascii_fallback`) instead of
    raising ``UnicodeEncodeError`` after the whole run."""
    if getattr(stream, "errors", None) != "strict" or not hasattr(stream, "reconfigure"):
        return
    with contextlib.suppress(AttributeError, ValueError, OSError):
        stream.reconfigure(errors="qverify-fallback")


def _say(line: str) -> None:
    """One line on stderr: newlines inside a message become spaces, the line is cut."""
    text = re.sub(r"\s*\n\s*", " ", str(line))
    if len(text) > MAX_MESSAGE_CHARS:
        text = text[: MAX_MESSAGE_CHARS - 1] + "…"
    tqdm = sys.modules.get("tqdm")  # a live progress bar is cleared first, then redrawn
    with tqdm.tqdm.external_write_mode(file=sys.stderr) if tqdm else contextlib.nullcontext():
        print(text, file=sys.stderr, flush=True)


def _say_errors(exc: QverifyError) -> None:
    """Every error an exception carries (a :class:`~qverify.config.ConfigErrors` holds all
    the problems of the files read), one ``qverify: error:`` line each."""
    errors = getattr(exc, "errors", None) or [exc]
    for error in errors:
        _say(f"qverify: error: {error}")
    if len(errors) > 1:
        files = sorted({getattr(e, "file", "") for e in errors} - {""})
        where = f" in {', '.join(files)}" if files else ""
        _say(f"qverify: {len(errors)} errors{where}; nothing was run")


def version_text() -> str:
    """``qverify X.Y.Z``, then the Python version and one line per library that shapes the
    results (:data:`VERSION_PACKAGES`), read from the installed metadata."""
    from importlib.metadata import PackageNotFoundError, version

    def installed(name: str) -> str:
        try:
            return version(name)
        except PackageNotFoundError:
            return "not installed"

    lines = [f"qverify {installed('qverify')}", f"  python   {sys.version.split()[0]}"]
    lines += [f"  {name:<8} {installed(name)}" for name in VERSION_PACKAGES]
    return "\n".join(lines)


class _VersionAction(argparse.Action):
    def __init__(
        self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None
    ):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        print(version_text())
        parser.exit()


def _falsify_runs(text: str) -> int:
    """``--falsify N``: a whole number from 1 to :data:`MAX_FALSIFY_RUNS`."""
    try:
        runs = int(text.strip())
    except ValueError:
        runs = None
    if runs is None or not 1 <= runs <= MAX_FALSIFY_RUNS:
        raise argparse.ArgumentTypeError(
            f"expected a whole number of runs from 1 to {MAX_FALSIFY_RUNS}, found {quote(text)}"
        )
    return runs


def _port(text: str) -> int:
    """``--port N``: a TCP port, a whole number from 1 to 65535."""
    try:
        port = int(text.strip())
    except ValueError:
        port = None
    if port is None or not 1 <= port <= 65535:
        raise argparse.ArgumentTypeError(
            f"expected a TCP port, a whole number from 1 to 65535, found {quote(text)}"
        )
    return port


def _check_samples(samples: int) -> int:
    if not 0 <= samples <= MAX_SAMPLES:
        raise UsageError(
            f"--samples: expected a whole number from 0 to {MAX_SAMPLES}, found {samples}"
        )
    return samples


def _arm_summary(name: str, end_effector: str | None, poses: list[str] | None) -> dict:
    from qverify.kinematics import singularity_margin

    if name not in BUNDLED_ARMS and name.lower().endswith(".urdf"):
        from qverify.urdf_preflight import check_urdf_file

        check_urdf_file(name)
    from qverify.config import MAX_CHAIN_JOINTS, load_chain

    chain = load_chain(name, end_effector)

    if chain.dof > MAX_CHAIN_JOINTS:  # the limit check applies (docs/cli.md)
        raise UsageError(
            f"arm {quote(name, 120)}: the chain has {chain.dof} moving joints; qverify reads "
            f"arms of at most {MAX_CHAIN_JOINTS} (see docs/cli.md)"
        )
    known = {"zero": np.zeros(chain.dof), **chain.named_poses}  # zero first, for every arm
    for pose in poses or []:
        if pose not in known:
            raise UsageError(
                f"--pose: arm {quote(chain.name)} has no pose {quote(pose)}; its poses are "
                f"{list(known)}"
            )
    selected = poses or list(known)
    rows = []
    for pose in selected:
        q = np.array(known[pose], dtype=float)
        position, quaternion = chain.forward_kinematics(q)
        jacobian = chain.jacobian(q)
        rows.append(
            {
                "pose": pose,
                "q": q.tolist(),
                "position": position.tolist(),
                "quaternion_wxyz": quaternion.tolist(),
                "jacobian": jacobian.tolist(),
                "sigma_min": float(singularity_margin(jacobian)),
                "within_limits": bool(
                    np.all(q >= chain.lower_limits) and np.all(q <= chain.upper_limits)
                ),
            }
        )
    return {
        "arm": chain.name,
        "dof": chain.dof,
        "end_effector": chain.tool_name,
        "joints": chain.joint_names,
        "source": chain.source,
        "poses": rows,
    }


def _print_arm(summary: dict) -> None:
    print(f"arm {summary['arm']}: {summary['dof']} joints, end-effector {summary['end_effector']}")
    if summary["source"]:
        print(f"  source: {summary['source']}")
    with np.printoptions(precision=4, suppress=True, linewidth=100):
        for row in summary["poses"]:
            outside = "" if row["within_limits"] else "  (outside the joint limits)"
            print(f"\npose {row['pose']}: q = {np.array(row['q'])} rad{outside}")
            print(f"  p(q)  = {np.array(row['position'])} m")
            print(f"  xi(q) = {np.array(row['quaternion_wxyz'])} (wxyz, continuous lift)")
            print(f"  sigma_min(J) = {row['sigma_min']:.4g}")
            print("  J = [J_p; J_o] =")
            for line in np.array2string(np.array(row["jacobian"])).splitlines():
                print("    " + line)


class _Parser(argparse.ArgumentParser):
    """argparse, with the value it echoes in a usage error cut to a sensible length."""

    def error(self, message: str):
        self.print_usage(sys.stderr)
        self.exit(EXIT_INVALID, f"{self.prog}: error: {clip(message, 300)}\n")


def build_parser() -> argparse.ArgumentParser:
    debug = argparse.ArgumentParser(add_help=False)
    debug.add_argument(
        "--debug",
        action="store_true",
        default=argparse.SUPPRESS,
        help="on an internal error, print the Python traceback; show numerical warnings",
    )
    parser = _Parser(
        prog="qverify",
        description="Verification of unit-quaternion task-space control (Campa & Camarillo 2008).",
        epilog="Exit codes: 0 pass, 1 a check fails, 2 invalid input or usage, 3 inconclusive, "
        "4 internal error (a bug in qverify; --debug shows the traceback). See docs/cli.md.",
        parents=[debug],
    )
    parser.add_argument(
        "--version",
        action=_VersionAction,
        help="print qverify's version, then Python's and those of drake, numpy, scipy, cvxpy, "
        "clarabel and control, and exit",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    arm = sub.add_parser(
        "arm",
        help="forward kinematics and Jacobian of an arm at its named poses",
        parents=[debug],
    )
    arm.add_argument("name", help=f"bundled arm ({', '.join(BUNDLED_ARMS)}) or URDF path")
    arm.add_argument("--end-effector", help="end-effector frame (URDF link name)")
    arm.add_argument("--pose", action="append", help="named pose to show (repeatable)")
    arm.add_argument("--json", action="store_true", help="print machine-readable JSON")

    check = sub.add_parser(
        "check",
        help="CI stability gate: prove and test the gains in one or more gains.yaml files",
        description="Exit codes: 0 every check passes, 1 a check fails, 2 invalid input or "
        "usage, 3 inconclusive (for example an inaccurate solver) with nothing failed, "
        "4 internal error (a bug in qverify; --debug shows the traceback).",
        parents=[debug],
    )
    check.add_argument("files", nargs="+", metavar="FILE", help="gains.yaml file(s)")
    formats = check.add_mutually_exclusive_group()
    formats.add_argument(
        "--format",
        choices=("text", "json", "github"),
        help="text (the default): a table per file; json: one JSON object per file, also "
        "for an invalid file (its validation errors); github: the table followed by GitHub "
        "Actions '::error file=...,line=...::' annotations (automatic under GITHUB_ACTIONS=true)",
    )
    formats.add_argument("--json", action="store_true", help="the same as --format json")
    check.add_argument(
        "--junit",
        metavar="PATH",
        help="write JUnit XML (one suite per file, one case per check; for invalid input, "
        "one error case per problem at its file and line)",
    )
    check.add_argument(
        "--report",
        metavar="PATH",
        help="write a self-contained HTML report (several files: PATH-<name>.html each)",
    )
    check.add_argument(
        "--no-sim", action="store_true",
        help="skip the Drake simulations (the compiled falsification still runs)",
    )
    check.add_argument(
        "--no-falsify", action="store_true",
        help="skip the compiled falsification runs: the passes resting on what they cover "
        "(joint limits, full rank, torques along the motion) become inconclusive",
    )
    check.add_argument(
        "--samples",
        type=int,
        default=10_000,
        help=f"empirical ROA samples (default 10000; 0 to skip; at most {MAX_SAMPLES})",
    )
    check.add_argument(
        "--falsify",
        type=_falsify_runs,
        metavar="N",
        help=f"full-arm falsification runs (1 to {MAX_FALSIFY_RUNS}; default: the gate's own)",
    )
    check.add_argument(
        "--workers",
        type=int,
        metavar="K",
        help="spread the falsification runs in chunks over a Dask LocalCluster of K worker "
        "processes, one core each (default: in this process)",
    )
    check.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="spread the falsification runs in chunks over the Dask cluster at "
        "tcp://HOST:PORT",
    )
    check.add_argument(
        "--connect-timeout",
        type=float,
        metavar="SECONDS",
        help="give up on --scheduler after this long, connection and handshake (default 5)",
    )

    report = sub.add_parser(
        "report", help="write a self-contained HTML report for a gains.yaml", parents=[debug]
    )
    report.add_argument("file", metavar="FILE")
    report.add_argument("-o", "--output", required=True, metavar="PATH", help="HTML file to write")
    report.add_argument("--no-sim", action="store_true", help="skip the Drake simulations")
    report.add_argument("--no-falsify", action="store_true", help="skip the falsification runs")
    report.add_argument("--samples", type=int, default=10_000, help="empirical ROA samples")

    def add_sweep_options(command, simulate_default: bool) -> None:
        from qverify.sweep import DEFAULT_CONNECT_TIMEOUT_S, DEFAULT_TASK_TIMEOUT_S, MAX_WORKERS

        command.add_argument("file", metavar="FILE")
        command.add_argument(
            "--grid",
            action="append",
            required=True,
            metavar="KEY=START:STOP:N",
            help="e.g. gains.Kv=10:80:8 (add :log for a geometric grid)",
        )
        command.add_argument("--executor", choices=("dask", "local"), default="dask")
        command.add_argument(
            "--scheduler",
            metavar="ADDRESS",
            help="an existing Dask scheduler, tcp://HOST:PORT (default: a LocalCluster)",
        )
        command.add_argument(
            "--connect-timeout",
            type=float,
            default=DEFAULT_CONNECT_TIMEOUT_S,
            metavar="SECONDS",
            help="give up on --scheduler after this long, connection and handshake "
            f"(default {DEFAULT_CONNECT_TIMEOUT_S:g})",
        )
        command.add_argument(
            "--task-timeout",
            type=float,
            default=DEFAULT_TASK_TIMEOUT_S,
            metavar="SECONDS",
            help="on Dask, the longest wait for the next point's result; the points left "
            f"then become error rows (default {DEFAULT_TASK_TIMEOUT_S:g})",
        )
        command.add_argument(
            "--workers", type=int, default=2, help=f"LocalCluster workers (1 to {MAX_WORKERS})"
        )
        command.add_argument("--samples", type=int, default=0, help="empirical ROA samples")
        if simulate_default:
            command.add_argument("--no-sim", action="store_true", help="skip Drake runs")
        else:
            command.add_argument("--sim", action="store_true", help="include Drake runs")
        command.add_argument("--report", metavar="PATH", help="HTML report")

    sweep = sub.add_parser(
        "sweep", help="evaluate the gate over a grid of gains (Dask)", parents=[debug]
    )
    add_sweep_options(sweep, simulate_default=False)
    sweep.add_argument(
        "-o",
        "--output",
        metavar="PREFIX",
        help="write PREFIX.csv and PREFIX.json (default: sweep-<file stem>)",
    )
    tune = sub.add_parser(
        "tune", help="best gains on a grid with every check passing", parents=[debug]
    )
    add_sweep_options(tune, simulate_default=True)
    tune.add_argument(
        "--objective", choices=("balanced", "envelope", "decay"), default="balanced",
        help="balanced (default): ln envelope + ln certified decay rate + ln torque margin "
        "+ ln rate margin (docs/sweeps.md); envelope: largest certified envelope; "
        "decay: fastest decay at E1",
    )
    from qverify.sweep import DEFAULT_TIE_TOLERANCE, MAX_TIE_TOLERANCE

    tune.add_argument(
        "--tie-tolerance",
        type=float,
        default=DEFAULT_TIE_TOLERANCE,
        metavar="REL",
        help="keep the current gains unless a grid point beats them by more than this, "
        f"relative (default {DEFAULT_TIE_TOLERANCE:g}, 0.1 %%; 0 to {MAX_TIE_TOLERANCE:g}; "
        "docs/sweeps.md)",
    )
    target = tune.add_mutually_exclusive_group(required=True)
    target.add_argument("-o", "--output", metavar="PATH", help="the tuned gains.yaml to write")
    target.add_argument(
        "--in-place",
        action="store_true",
        help="write the tuned gains onto FILE itself (atomically; comments and layout kept)",
    )

    replay = sub.add_parser(
        "replay",
        help="replay a run of a `qverify check --format json` result in MeshCat",
        parents=[debug],
    )
    replay.add_argument("result", metavar="RESULT.json", help="a result JSON written by check")
    replay.add_argument("--run", metavar="ID", help="the run to replay (default: the worst)")
    replay.add_argument(
        "--port", type=_port, metavar="N", help="MeshCat's port (1 to 65535; default: Drake's)"
    )

    sub.add_parser(
        "prepare",
        help="compile the kernels now (make does it at install), not in the first check",
        parents=[debug],
    )

    schema = sub.add_parser(
        "schema",
        help="print the JSON Schema of gains.yaml (for editors and check-jsonschema)",
        parents=[debug],
    )
    schema.add_argument(
        "--path", action="store_true", help="print the path of the installed schema file instead"
    )
    return parser


def _input_files(files: list[str], configs: list) -> list[str]:
    """The files a command reads: the gains files and the URDF files they name."""
    inputs = list(files)
    for config in configs:
        source = getattr(config.chain, "source", None)
        if isinstance(source, str) and source.lower().endswith(".urdf"):
            with contextlib.suppress(OSError, ValueError):
                if os.path.isfile(source):
                    inputs.append(source)
    return inputs


def _current_values(config, keys: list[str]) -> dict:
    current = {}
    for key in keys:
        section, _, name = key.partition(".")
        if section == "gains" and name in config.gains:
            value = config.gains[name]
            current[key] = float(np.linalg.eigvalsh(value)[0]) if np.ndim(value) else float(value)
        elif key == "requirements.control_rate_hz":
            current[key] = config.requirements.control_rate_hz
    return current


def _sweep_prefix(prefix: str) -> str:
    if not prefix.strip() or prefix.endswith(("/", os.sep)) or os.path.isdir(prefix):
        raise UsageError(
            f"-o/--output: expected a file prefix such as build/sweep (writes build/sweep.csv "
            f"and build/sweep.json), found {quote(prefix)}"
        )
    return prefix


def _run_sweep(args, tuning: bool, debug: bool) -> int:
    from qverify.config import check_simulation_budget, load_config, read_config_text
    from qverify.sweep import (
        OBJECTIVES,
        check_connect_timeout,
        check_scheduler_address,
        check_task_timeout,
        check_tie_tolerance,
        check_workers,
        evaluate_point,
        parse_grid,
        run_sweep,
        tune,
        tuned_yaml_text,
        validate_grid,
    )

    # 1. Options, the file, the grid and the outputs, before any point runs.
    _check_samples(args.samples)
    check_workers(args.workers)
    check_connect_timeout(args.connect_timeout)
    check_task_timeout(args.task_timeout)
    if tuning:
        check_tie_tolerance(args.tie_tolerance)
    if args.scheduler is not None:
        if args.executor != "dask":
            raise UsageError("--scheduler needs --executor dask")
        check_scheduler_address(args.scheduler)
    axes = [parse_grid(spec) for spec in args.grid]
    simulate = (not args.no_sim) if tuning else args.sim
    config = load_config(args.file)
    if simulate:
        check_simulation_budget(config)
    validate_grid(config, axes, simulate)
    plan = OutputPlan(
        _input_files([args.file], [config]), notify=_say, checkpoint=_raise_if_signalled
    )
    prefix = None
    in_place = tuning and args.in_place
    if tuning:
        output = args.file if in_place else args.output
        if in_place:  # the one case where an output replaces an input, asked for by name
            plan.add(output, "--in-place", replaces_input=args.file)
        else:
            plan.add(output, "-o/--output")
    else:
        default = f"sweep-{Path(args.file).stem}"
        prefix = _sweep_prefix(default if args.output is None else args.output)
        plan.add(f"{prefix}.csv", "-o/--output")
        plan.add(f"{prefix}.json", "-o/--output")
    if args.report is not None:
        plan.add(args.report, "--report")

    # 2. The points.
    options = dict(
        executor=args.executor,
        scheduler=args.scheduler,
        workers=args.workers,
        simulate=simulate,
        samples=args.samples,
        connect_timeout=args.connect_timeout,
        task_timeout=args.task_timeout,
    )
    keys = [a.key for a in axes]
    if tuning:
        table, best = tune(
            args.file, axes, args.objective, tie_tolerance=args.tie_tolerance, **options
        )
    else:
        table, best = run_sweep(args.file, axes, **options), None
    for row in table.errors:
        point = {k: row[k] for k in keys}
        _say(f"qverify: point {point} failed: {row['error']}")
        if debug and row.get("traceback"):
            print(row["traceback"], file=sys.stderr)

    # 3. The outputs, all or none (safe_io.OutputPlan.write_all).
    writes = []
    if args.report is not None:
        from qverify.reports.sweep_html import write_sweep_report

        comparison = None
        if tuning and best is not None:
            old = table.incumbent
            if old is None:  # the current gains did not evaluate: their error row
                path = Path(args.file)
                old = evaluate_point(
                    read_config_text(path),
                    str(path),
                    str(path.parent.resolve()),
                    {},
                    simulate,
                    args.samples,
                )
            comparison = (old, best)
        title = f"qverify {'tune' if tuning else 'sweep'}: {Path(args.file).name}"
        current = _current_values(config, keys)
        writes.append(
            (
                args.report,
                lambda temporary: write_sweep_report(table, current, temporary, title, comparison),
            )
        )
    if not tuning:
        plan.write_all(
            [
                *writes,
                *(
                    (path, _text_writer(text))
                    for path, text in (
                        (f"{prefix}.csv", table.to_csv()),
                        (f"{prefix}.json", table.to_json()),
                    )
                ),
            ]
        )
        counts = {
            v: sum(r["verdict"] == v for r in table.rows)
            for v in ("pass", "fail", "inconclusive", "error")
        }
        print(
            f"{len(table.rows)} points in {table.wall_s:.1f} s on {table.executor} "
            f"({table.workers} worker(s)): {counts}; wrote {prefix}.csv and {prefix}.json"
        )
        return EXIT_OK if not table.errors else EXIT_FAIL
    if best is None:
        if writes:
            plan.write_all(writes)
        _say("qverify tune: no grid point passes every check")
        return EXIT_FAIL
    column, label = OBJECTIVES[args.objective]
    from qverify.safe_io import has_byte_order_mark

    grid_best = best.get("grid_best")
    for key, value, side in (grid_best or {}).get("edges", []):
        _say(
            f"qverify tune: warning: the best grid point lies on the grid's edge: {key} = "
            f"{value:.6g} is the {side} value swept; a better point may lie beyond it "
            "(widen the grid past it)"
        )
    terms = ", ".join(
        f"{name} {value:.3g}"
        for name, value in (best.get("objective_terms") or {}).items()
        if value is not None
    )
    terms_text = f" (terms: {terms})" if terms else ""
    if best.get("kept_incumbent"):
        # The current gains win: the output is the input as it is (nothing is rewritten).
        if in_place:
            if writes:
                plan.write_all(writes)
            wrote = f"{output} left as it was"
        else:
            data = Path(args.file).read_bytes()
            plan.write_all([*writes, (output, lambda temporary: temporary.write_bytes(data))])
            wrote = f"{output} (the current gains, unchanged)"
        if grid_best is None or best.get("improvement") is None:
            why = "no grid point passes every check"
        else:
            point = {k: grid_best[k] for k in keys}
            why = (
                f"the best grid point {point} ({grid_best[column]:.6g}) beats them by "
                f"{_percent(best['improvement'])}, within the tie tolerance "
                f"{_percent(best['tie_tolerance'])} (--tie-tolerance)"
            )
        print(
            f"kept the current gains: {label} = {best[column]:.6g}{terms_text}; {why}; "
            f"wrote {wrote}"
        )
        return EXIT_OK
    tuned = tuned_yaml_text(
        read_config_text(args.file),
        args.file,
        best,
        keys,
        output=output,
        byte_order_mark=has_byte_order_mark(args.file),
    )
    plan.write_all([*writes, (output, _text_writer(tuned))])
    point = {k: best[k] for k in keys}
    wrote = f"{output} in place" if in_place else output
    improvement = best.get("improvement")
    beats = (
        ""
        if improvement is None
        else f"; it beats the current gains by {_percent(improvement)} (tie tolerance "
        f"{_percent(best['tie_tolerance'])})"
    )
    print(
        f"best point {point}: {label} = {best[column]:.6g}{terms_text}{beats}; wrote {wrote}"
    )
    return EXIT_OK


def _percent(fraction: float) -> str:
    """A relative figure as a percentage with the digits that show its size (0.0074 %)."""
    if not np.isfinite(fraction):
        return "without bound" if fraction > 0 else f"{fraction}"
    return f"{100 * fraction:.2g} %"


def _text_writer(text: str):
    """A ``write(temporary)`` for :meth:`OutputPlan.write_all`: ``text`` as UTF-8."""
    data = text.encode("utf-8", errors="backslashreplace")
    return lambda temporary: temporary.write_bytes(data)


def _labels(files: list[str]) -> list[str]:
    """Distinct, file-system-safe names for ``files``: the stem, with as many parent folders
    as it takes to tell apart files of the same stem, then ``-2``, ``-3`` for repeats."""

    def safe(text: str) -> str:
        return re.sub(r"[^A-Za-z0-9._-]+", "_", text)[:80] or "file"

    unique = list(dict.fromkeys(os.path.abspath(f) for f in files))
    paths = [Path(f).with_suffix("") for f in unique]
    parts = [[safe(p) for p in path.parts if p not in (os.sep, "/")] or ["file"] for path in paths]
    depth = [1] * len(paths)
    while True:
        labels = ["-".join(part[-d:]) for part, d in zip(parts, depth, strict=True)]
        clashes = [i for i, label in enumerate(labels) if labels.count(label) > 1]
        grown = False
        for i in clashes:
            if depth[i] < len(parts[i]):
                depth[i] += 1
                grown = True
        if not clashes or not grown:
            break
    by_file = dict(zip(unique, labels, strict=True))
    used: set[str] = set()
    distinct = []
    for label in (by_file[os.path.abspath(f)] for f in files):
        candidate, count = label, 1
        while candidate in used:
            count += 1
            candidate = f"{label}-{count}"
        used.add(candidate)
        distinct.append(candidate)
    return distinct


def _report_paths(path: str, files: list[str]) -> list[str]:
    """One report path per file: ``path`` itself for one file; for several,
    ``<stem>-<name>.html`` beside ``path`` (or inside it, when it has no suffix), the names
    told apart even when two files share a stem (``a/gains.yaml``, ``b/gains.yaml``)."""
    if len(files) == 1:
        return [path]
    target = Path(path)
    stem = target.stem if target.suffix else "report"
    folder = target.parent if target.suffix else target
    suffix = target.suffix or ".html"
    return [str(folder / f"{stem}-{label}{suffix}") for label in _labels(files)]


def _load_all(files: list[str], simulate: bool):
    """Every file validated; every error of every file raised together (ConfigErrors)."""
    from qverify.config import ConfigError, ConfigErrors, check_simulation_budget, load_config

    configs, errors = [], []
    for file in files:
        try:
            config = load_config(file)
            if simulate:
                check_simulation_budget(config)
        except ConfigError as exc:
            errors.extend(exc.errors)
            continue
        configs.append(config)
    if errors:
        raise ConfigErrors(errors)
    return configs


def _invalid_json_lines(exc, files: list[str]) -> list[str]:
    """One JSON object per invalid file: ``{"file", "verdict": "invalid", "errors": [...]}``."""
    by_file: dict[str, list] = {}
    for error in exc.errors:
        by_file.setdefault(error.file, []).append(error.as_json())
    return [
        json.dumps(
            {"file": file, "verdict": "invalid", "errors": by_file[file]}, ensure_ascii=False
        )
        for file in dict.fromkeys([*files, *by_file])
        if file in by_file
    ]


def _report_invalid(
    exc, files: list[str], *, as_json: bool, junit: str | None, annotations: bool | None
) -> None:
    """What CI reads when the input cannot be checked (exit 2): the JSON lines (``--json``),
    a JUnit file with one error case per problem at its file and line (``--junit``, written
    atomically; the outputs are validated first, and a path that cannot be written is one
    more error line), and one ``::error`` annotation per problem (``--format github`` or
    ``GITHUB_ACTIONS=true``). The errors themselves are then said on stderr as always."""
    from qverify import output

    if as_json:
        for line in _invalid_json_lines(exc, files):
            print(line, flush=True)
    if annotations or (annotations is None and not as_json and output.in_github_actions()):
        for line in output.github_invalid(exc.errors):
            print(line, flush=True)
    if junit is not None:
        inputs = [f for f in files if _is_file(f)]
        try:
            plan = OutputPlan(inputs, notify=_say, checkpoint=_raise_if_signalled)
            plan.add(junit, "--junit")
            plan.write_texts([(junit, output.junit_invalid(exc.errors))])
        except QverifyError as error:
            _say(f"qverify: error: {error}")


def _is_file(path: str) -> bool:
    try:
        return os.path.isfile(path)
    except (OSError, ValueError):
        return False


def _run_check(
    files: list[str],
    *,
    as_json: bool,
    junit: str | None,
    report: str | None,
    no_sim: bool,
    samples: int,
    falsify_runs: int | None = None,
    report_option: str = "--report",
    falsify: bool = True,
    annotations: bool | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    connect_timeout: float | None = None,
) -> int:
    """``qverify check``: ``annotations`` True (``--format github``) appends GitHub Actions
    annotations to the table; None: when ``GITHUB_ACTIONS=true``. ``workers`` (a
    LocalCluster) or ``scheduler`` (a running cluster): the falsification runs in chunks on
    Dask (:mod:`qverify.proofs.falsify_distributed`)."""
    from qverify.config import ConfigError

    # Validate every file, option and output before running anything (and before the gate's
    # imports, which take seconds).
    _check_samples(samples)
    cluster = _falsify_cluster_options(falsify, workers, scheduler, connect_timeout)
    try:
        configs = _load_all(files, simulate=not no_sim)
    except ConfigError as exc:
        _report_invalid(exc, files, as_json=as_json, junit=junit, annotations=annotations)
        raise
    from qverify.gate import exit_code, run_gate
    from qverify.output import CheckProgress, human_table, json_line, junit_xml, output_width

    plan = OutputPlan(
        _input_files(files, configs), notify=_say, checkpoint=_raise_if_signalled
    )
    if junit is not None:
        plan.add(junit, "--junit")
    report_paths = _report_paths(report, files) if report is not None else []
    for path in report_paths:
        plan.add(path, report_option)
        plan.add(_recording_path(path), report_option)

    results = []
    with contextlib.ExitStack() as stack, CheckProgress(
        configs,
        simulate=not no_sim,
        enabled=not as_json,
        falsify=falsify,
        falsify_runs=falsify_runs,
    ) as progress:
        if cluster is not None:
            stack.enter_context(_falsify_on_dask(*cluster))
        for index, config in enumerate(configs):
            result = run_gate(
                config,
                simulate=not no_sim,
                progress=lambda message, index=index: progress.step(index, message),
                empirical_samples=samples,
                falsify_runs=falsify_runs,
                falsify=falsify,
            )
            progress.done(index)
            results.append(result)
            text = (
                json_line(result)
                if as_json
                else human_table(result, output_width(sys.stdout), annotations=annotations)
            )
            progress.write(text)

    # The outputs of the run, all or none (safe_io.OutputPlan.write_all): a failed write or
    # an interruption leaves every previous file as it was.
    texts = []
    if junit is not None:
        texts.append((junit, junit_xml(results)))
    if report_paths:
        from qverify.reports.html import render

        for result, path in zip(results, report_paths, strict=True):
            recording, note = _recording(result)
            name = Path(_recording_path(path)).name if recording else None
            texts.append((path, render(result, recording=name, recording_note=note)))
            if recording:
                texts.append((_recording_path(path), recording))
    try:
        plan.write_texts(texts)
    except QverifyError as exc:
        _say(f"qverify: error: {exc}")
        return EXIT_INVALID
    if not as_json:
        for path in report_paths:
            _say(f"report written to {path}")
    return exit_code(results)


def _falsify_cluster_options(
    falsify: bool, workers: int | None, scheduler: str | None, connect_timeout: float | None
) -> tuple[str | None, int, float] | None:
    """``check --workers K`` / ``--scheduler ADDRESS`` (and ``--connect-timeout``) checked:
    ``(scheduler, workers, connect_timeout)`` for :func:`qverify.sweep.dask_client`, or None
    for the falsification in this process."""
    if workers is None and scheduler is None:
        if connect_timeout is not None:
            raise UsageError("--connect-timeout needs --scheduler")
        return None
    from qverify.sweep import (
        DEFAULT_CONNECT_TIMEOUT_S,
        check_connect_timeout,
        check_scheduler_address,
        check_workers,
    )

    given = "--workers" if workers is not None else "--scheduler"
    if not falsify:
        raise UsageError(f"{given} spreads the falsification runs: drop --no-falsify")
    if workers is not None and scheduler is not None:
        raise UsageError(
            "--workers starts a LocalCluster and --scheduler uses a running cluster: give one"
        )
    if connect_timeout is not None and scheduler is None:
        raise UsageError("--connect-timeout needs --scheduler")
    if workers is not None:
        check_workers(workers)
        return None, workers, DEFAULT_CONNECT_TIMEOUT_S
    timeout = DEFAULT_CONNECT_TIMEOUT_S if connect_timeout is None else connect_timeout
    return check_scheduler_address(scheduler), 1, check_connect_timeout(timeout)


@contextlib.contextmanager
def _falsify_on_dask(scheduler: str | None, workers: int, connect_timeout: float):
    """The block's falsification runs spread over a Dask cluster (closed after it)."""
    from qverify.proofs.falsify_distributed import on_cluster
    from qverify.sweep import dask_client

    where = f"connecting to the cluster at {scheduler}" if scheduler else \
        "starting a Dask LocalCluster"
    _say(f"qverify: {where} for the falsification runs")
    with dask_client(scheduler, workers, connect_timeout) as client, on_cluster(client):
        count = len(client.scheduler_info()["workers"])
        _say(f"qverify: falsification runs in chunks on {count} Dask worker(s)")
        yield


def _recording_path(report: str) -> str:
    """The MeshCat recording written next to a report: ``REPORT.meshcat.html``."""
    return str(Path(report).with_suffix(".meshcat.html"))


def _recording(result) -> tuple[str | None, str]:
    """The MeshCat recording of a result's failing or worst run, or why there is none."""
    try:
        from qverify.replay import has_recordable_run, recording_html
    except ImportError as exc:
        return None, f"no recording: replay is not available in this build ({exc})"
    try:
        if not has_recordable_run(result):
            return None, ("no recording: no Drake run and no counterexample (--no-sim); "
                          "qverify replay RESULT.json simulates one")
        return recording_html(result), ""
    except QverifyError as exc:
        return None, f"no recording: {exc}"


def _run_replay(result: str, run: str | None, port: int | None) -> int:
    """``qverify replay``: :func:`qverify.replay.replay_command`, imported only when asked
    for (it brings Drake and MeshCat); a build without it says so, exit 2."""
    try:
        from qverify.replay import replay_command
    except ImportError as exc:
        if exc.name not in ("qverify.replay",):
            raise  # a library replay needs does not load: said as any other (exit 2)
        _say("qverify: error: replay is not available in this build")
        return EXIT_INVALID
    return replay_command(result, run, port)


def _dispatch(args, debug: bool) -> int:
    if args.command == "arm":
        summary = _arm_summary(args.name, args.end_effector, args.pose)
        if args.json:
            print(json.dumps(summary, indent=2))
        else:
            _print_arm(summary)
        return EXIT_OK
    if args.command == "prepare":
        from qverify.kernels.prepare import prepare_kernels

        seconds = prepare_kernels(say=_say)
        _say(f"qverify prepare: done in {seconds:.0f} s; later checks load the compiled kernels")
        return EXIT_OK
    if args.command in ("check", "report", "sweep", "tune", "replay"):
        _say_if_compiling()
    if args.command == "check":
        return _run_check(
            args.files,
            as_json=args.json or args.format == "json",
            annotations=True if args.format == "github" else None,
            junit=args.junit,
            report=args.report,
            no_sim=args.no_sim,
            samples=args.samples,
            falsify_runs=args.falsify,
            falsify=not args.no_falsify,
            workers=args.workers,
            scheduler=args.scheduler,
            connect_timeout=args.connect_timeout,
        )
    if args.command == "schema":
        from qverify.config import schema_path

        path = schema_path()
        sys.stdout.write(f"{path}\n" if args.path else path.read_text(encoding="utf-8"))
        return EXIT_OK
    if args.command == "replay":
        return _run_replay(args.result, args.run, args.port)
    if args.command in ("sweep", "tune"):
        return _run_sweep(args, tuning=args.command == "tune", debug=debug)
    if args.command == "report":
        return _run_check(
            [args.file],
            as_json=False,
            junit=None,
            report=args.output,
            no_sim=args.no_sim,
            samples=args.samples,
            report_option="-o/--output",
            falsify=not args.no_falsify,
        )
    raise UsageError(f"unknown command {args.command!r}")


def _say_if_compiling() -> None:
    """A first run after an install or an upgrade compiles the kernels: say so, once, before
    the silence (``qverify prepare`` does it ahead)."""
    from qverify.kernels.prepare import cache_is_cold

    if cache_is_cold():
        _say(
            "qverify: compiling the kernels (first run after an install or an upgrade; about "
            "a minute of CPU, once; `qverify prepare` does it ahead)"
        )


@contextlib.contextmanager
def _warnings_shown_on_one_line(debug: bool):
    """numpy's RuntimeWarnings (overflow, invalid value) and libraries' deprecation notices
    are hidden unless ``debug``; any other warning is one ``qverify: warning:`` line."""

    def show(message, category, filename, lineno, file=None, line=None) -> None:
        _say(f"qverify: warning: {message}")

    with warnings.catch_warnings():
        if not debug:
            for category in (RuntimeWarning, DeprecationWarning, FutureWarning):
                warnings.simplefilter("ignore", category)
        warnings.showwarning = show
        yield


def _environment_problem() -> str | None:
    """What in the process's environment stops the numeric libraries loading, said before
    they are imported (their loaders exit the process with their own message otherwise):
    a working folder that was deleted makes Intel MKL's loader abort on MOSEK's library
    (``Intel oneMKL FATAL ERROR: Cannot load …libmosek64.so``)."""
    try:
        os.getcwd()
    except OSError as exc:
        return (
            f"the current working folder cannot be read ({exc.strerror}; was it deleted?): "
            "the numeric libraries (MOSEK, loaded through Intel MKL) cannot load from it and "
            "relative paths mean nothing there; cd to an existing folder and rerun"
        )
    return None


def _os_error(exc: OSError) -> int:
    """An OS failure outside the files qverify validates (its standard output on a full
    device, ``qverify schema > /dev/full``): one line naming what could not be written, exit 2.
    Standard output is then pointed at the null device, so the interpreter's last flush does
    not fail again."""
    if isinstance(exc, BrokenPipeError) or exc.errno == errno.EPIPE:
        what = "the standard output (the reader went away)"
    elif exc.filename is not None:
        what = quote(os.fsdecode(exc.filename), 120)
    else:
        what = "the standard output"
    reason = exc.strerror or str(exc)
    with contextlib.suppress(OSError, ValueError):
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 — no flush error at exit
    if not isinstance(exc, BrokenPipeError):
        with contextlib.suppress(OSError, ValueError):
            _say(f"qverify: error: cannot write {what}: {reason}")
    return EXIT_INVALID


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI with ``argv`` (default: ``sys.argv[1:]``) and return the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse exits 2 on usage errors, 0 on --help
        if exc.code is None:
            return EXIT_OK
        return exc.code if isinstance(exc.code, int) else EXIT_INVALID
    debug = bool(getattr(args, "debug", False))
    for stream in (sys.stdout, sys.stderr):
        _use_fallbacks(stream)
    problem = _environment_problem()
    if problem is not None:
        _say(f"qverify: error: {problem}")
        return EXIT_INVALID
    import signal
    import threading

    previous = {}
    _signals_received.clear()
    previous_hook = sys.unraisablehook
    if threading.current_thread() is threading.main_thread():
        for signum in (signal.SIGINT, signal.SIGTERM):
            if signal.getsignal(signum) in (signal.SIG_IGN, None):
                continue  # ignored by whoever started us (a background job), or not Python's
            previous[signum] = signal.signal(signum, _on_signal)
        sys.unraisablehook = _unraisable_hook(previous_hook, debug)
    code = None
    try:
        code = _main(args, debug)
        return code
    finally:
        for signum, handler in previous.items():
            try:
                signal.signal(signum, handler)
            except KeyboardInterrupt:
                # Putting a handler back runs a signal still pending: an interrupted run has
                # already said so and returns its code; any other run stops here as before.
                if code not in (EXIT_INTERRUPTED, EXIT_TERMINATED):
                    raise
        if not _signals_received:  # else the interpreter's exit may still meet the exception
            sys.unraisablehook = previous_hook


def _main(args, debug: bool) -> int:
    try:
        with _warnings_shown_on_one_line(debug):
            code = _dispatch(args, debug)
            _raise_if_signalled()
            sys.stdout.flush()  # a full device fails here, not at the interpreter's exit
            return code
    except KeyboardInterrupt as exc:
        return _interrupted(exc)
    except Exception as exc:  # noqa: BLE001 — sorted by _error_exit
        if _signals_received:
            # The signal's exception became another one on its way up through a library (an
            # ImportError from an extension's initialisation, a numba SystemError): the
            # recorded signal decides the outcome.
            return _interrupted(_interruption_for(_signals_received[0]))
        return _error_exit(exc, debug)


def _error_exit(exc: Exception, debug: bool) -> int:
    """Say what went wrong and return the exit code: invalid input, an OS refusal or a broken
    installation is exit 2; anything else is a bug of ours (exit 4)."""
    if isinstance(exc, QverifyError):
        _say_errors(exc)
        return EXIT_INVALID
    if isinstance(exc, OSError):  # the standard output on a full or broken device, a refused file
        return _os_error(exc)
    if isinstance(exc, ImportError):  # a numeric library that does not load
        if debug:
            traceback.print_exception(exc, file=sys.stderr)
        library = exc.name or "a library"
        _say(
            f"qverify: error: cannot load {library} ({type(exc).__name__}: {clip(str(exc), 200)}); "
            "check that qverify's environment is complete (`.venv/bin/pip check`, or reinstall "
            "with `make` / `pip install -r requirements.lock`) and that its shared libraries "
            "are readable"
        )
        return EXIT_INVALID
    interrupt = _interruption(exc)
    if interrupt is not None:  # Ctrl-C inside a compiled kernel (numba's SystemError)
        return _interrupted(interrupt)
    if debug:
        traceback.print_exception(exc, file=sys.stderr)
    _say(
        f"qverify: internal error (a bug in qverify, not a problem with your input): "
        f"{type(exc).__name__}: {clip(str(exc), 200)}; "
        + (
            "the traceback is above; please report it"
            if debug
            else "rerun with --debug for the traceback, and please report it"
        )
    )
    return EXIT_INTERNAL


def _forget_a_caught_keyboard_interrupt() -> None:
    """CPython marks a KeyboardInterrupt as unhandled when it leaves code run through
    ``PyRun_String`` (pybind11's ``py::exec``, which pydrake uses while it loads), even when
    an outer ``except`` catches it; under ``python -m`` the interpreter then kills itself with
    SIGINT at exit instead of exiting with our code. An interrupted run has handled its
    interrupt, so the mark is cleared: CPython clears it at the start of every
    ``PyRun_String`` (3.11's ``_Py_UnhandledKeyboardInterrupt``, the runtime's
    ``signals.unhandled_keyboard_interrupt`` since 3.12), so running ``pass`` through it
    does. Without ``ctypes.pythonapi`` (not CPython) there is no such mark."""
    import ctypes

    with contextlib.suppress(AttributeError, ValueError, OSError):
        ctypes.pythonapi.PyRun_SimpleString(b"pass")


def main_entry() -> None:
    """Console-script entry point."""
    code = main()
    if code in (EXIT_INTERRUPTED, EXIT_TERMINATED):
        _forget_a_caught_keyboard_interrupt()
    sys.exit(code)


if __name__ == "__main__":
    main_entry()
