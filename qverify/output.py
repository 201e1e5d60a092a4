"""How gate results are shown: a compact human table, JSON, JUnit XML, and the progress of
``qverify check``.

The table prints every reason whole, wrapped under its column: to the terminal's width, or to
:data:`LOG_WIDTH` columns when the output is not a terminal (a CI log). The progress is a live
``tqdm`` bar with an estimate of the time left on a terminal, and one plain line per step (no
carriage returns) in a log.

In CI: :func:`junit_xml` (one test suite per file, each case with its file, line and
time), :func:`junit_invalid` for input that could not be checked, and GitHub Actions
annotations (:func:`github_annotations`, :func:`github_invalid`), which :func:`human_table`
appends by itself under ``GITHUB_ACTIONS=true``.

Files are written atomically (:func:`qverify.safe_io.atomic_write_text`): a failed write
leaves any previous file intact.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import textwrap
import threading
import time
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import TextIO

from qverify.gate import GateResult
from qverify.proofs.status import Status
from qverify.safe_io import atomic_write_text, clip

LOG_WIDTH = 100
"""The width text is wrapped to when it does not go to a terminal (a CI log)."""
MIN_WIDTH = 60
"""The narrowest width text is wrapped to, however narrow the terminal."""
MIN_REASON_WIDTH = 30
"""The reason column keeps at least this many columns (a line may then pass the width)."""
REFRESH_S = 0.5
"""How often the live bar redraws (its clock moves during a long step)."""

_MARKS = {
    Status.PASS: "pass",
    Status.FAIL: "FAIL",
    Status.INCONCLUSIVE: "INCONCLUSIVE",
    Status.SKIPPED: "skipped",
    Status.NOT_APPLICABLE: "n/a",
}


def is_terminal(stream: TextIO) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


def output_width(stream: TextIO) -> int:
    """The width to wrap text written to ``stream``: the terminal's (at least
    :data:`MIN_WIDTH`), or :data:`LOG_WIDTH` when ``stream`` is not a terminal."""
    if not is_terminal(stream):
        return LOG_WIDTH
    return max(MIN_WIDTH, shutil.get_terminal_size((LOG_WIDTH, 24)).columns)


def _wrap(text: str, width: int, indent: str, hanging: str) -> list[str]:
    """``text`` wrapped to ``width`` (``indent`` before the first line, ``hanging`` before the
    others); words are never split, so a path or a number stays whole on its line."""
    room = max(width, len(hanging) + MIN_REASON_WIDTH)
    lines = textwrap.wrap(
        " ".join(text.split()),
        width=room,
        initial_indent=indent,
        subsequent_indent=hanging,
        break_long_words=False,
        break_on_hyphens=False,
    )
    return lines or [indent.rstrip()]


def human_table(
    result: GateResult, width: int = LOG_WIDTH, annotations: bool | None = None
) -> str:
    """A table a person reads at a glance: one row per check, the verdict on top; each
    reason whole, wrapped to ``width`` columns with a hanging indent under the reason column
    (see :func:`output_width`).

    ``annotations``: follow the table with :func:`github_annotations` (GitHub Actions reads
    ``::error`` lines from a step's output and pins them to the file and line). None (the
    default): when :func:`in_github_actions`, so ``qverify check`` annotates in a workflow
    without an option."""
    lines = [
        f"{result.file}: {result.arm} / {result.controller} -> "
        f"{_MARKS[result.verdict]}  ({result.timing.get('total_s', 0):.1f} s)"
    ]
    name_width = max(len(c.id) for c in result.checks)
    for check in result.checks:
        prefix = f"  {check.id:<{name_width}}  {_MARKS[check.status]:<12}  "
        lines += _wrap(check.reason, width, prefix, " " * len(prefix))
    cert = result.certificate
    figures = []
    for key in (
        "alpha",
        "beta",
        "kJp",
        "kJo",
        "w_d_max",
        "roa_level",
        "min_singularity_margin",
        "e2_max_real_eigenvalue",
        "lowest_stable_rate_hz",
        "peak_torque_ratio",
    ):
        value = cert.get(key)
        if isinstance(value, (int, float)):
            figures.append(f"{key}={value:.4g}")
    if figures:
        lines += _wrap(", ".join(figures), width, "  ", "  ")
    if annotations is None:
        annotations = in_github_actions()
    if annotations:
        lines += github_annotations(result)
    return "\n".join(lines)


def json_line(result: GateResult) -> str:
    return json.dumps(result.as_json(), ensure_ascii=False)


# ----------------------------------------------------------------------- where a check points

CHECK_KEYS: dict[str, tuple[str, ...]] = {
    "gains_valid": ("gains",),
    "condition_59": ("gains",),
    "condition_63": ("gains",),
    "condition_64": ("gains",),
    "jacobian_bounds": ("arm",),
    "roa_envelope": ("requirements.initial_error", "requirements"),
    "settle_time": ("requirements.settle_time_s", "requirements"),
    "e2_unstable": ("orientation_lift", "gains"),
    "singularity_margin": ("requirements.min_singularity_margin", "trajectory"),
    "joint_limits": ("trajectory.waypoints", "trajectory"),
    "sampled_data": ("requirements.control_rate_hz", "gains"),
    "torque_limits": ("gains",),
    "simulation": ("requirements.tolerance", "requirements.settle_time_s", "requirements"),
    "model_error": ("controller_model.payload_scale", "controller_model", "gains"),
    "falsification": ("requirements.initial_error", "requirements"),
}
"""The ``gains.yaml`` keys each check is about, most specific first: an annotation points at
the first that the file has (else line 1)."""


def yaml_key_lines(path: str | Path) -> dict[str, int]:
    """The 1-based line of every mapping key of the YAML file ``path``, by dotted key path
    (``requirements.control_rate_hz``); empty when the file cannot be read or parsed. The
    file is composed anew (PyYAML's node marks), independently of the validator."""
    import yaml

    try:
        node = yaml.compose(Path(path).read_text(encoding="utf-8"), Loader=yaml.SafeLoader)
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return {}
    lines: dict[str, int] = {}

    def walk(mapping, prefix: str) -> None:
        if not isinstance(mapping, yaml.MappingNode):
            return
        for key, value in mapping.value:
            if isinstance(key, yaml.ScalarNode):
                name = f"{prefix}{key.value}"
                lines.setdefault(name, key.start_mark.line + 1)
                walk(value, f"{name}.")

    walk(node, "")
    return lines


def check_line(check_id: str, lines: dict[str, int]) -> int:
    """The line of the key ``check_id`` is about (:data:`CHECK_KEYS`), or 1 if unknown."""
    for key in CHECK_KEYS.get(check_id, ()):
        if key in lines:
            return lines[key]
    return 1


# ---------------------------------------------------------------------------------- JUnit


def junit_classname(file: str | Path) -> str:
    """A JUnit ``classname`` from a file's path: its parts joined by dots, the ``.yaml``
    suffix dropped and other dots made ``_`` (``examples/puma560_rmrc.yaml`` ->
    ``examples.puma560_rmrc``), so that two files never share one."""
    path = Path(str(file))
    parts = [part for part in path.with_suffix("").parts if part not in ("/", "", ".")]
    if path.suffix.lower() not in (".yaml", ".yml"):
        parts = [part for part in path.parts if part not in ("/", "", ".")]
    cleaned = [part.replace(".", "_").replace(" ", "_") for part in parts if part != ".."]
    return ".".join(cleaned) or "qverify"


TIMED_IN_CERTIFICATE = ("jacobian_bounds",)
"""Checks whose own wall time the proof suite records in the certificate (``<id>_s``)."""


def check_time_s(result: GateResult, check_id: str) -> float:
    """The wall time the gate measured for ``check_id`` alone, else 0.

    ``<id>_s`` in ``timing`` (``simulation_s``: every Drake run, ``model_error_s``,
    ``falsification_s``), or in the certificate for :data:`TIMED_IN_CERTIFICATE`. The other
    proofs share one measured stage (``proofs_s``, a property of the test suite, whose
    ``time`` is the file's total) and get 0: the gate does not time them apart."""
    timing = result.timing or {}
    value = timing.get(f"{check_id}_s")
    if value is None and check_id in TIMED_IN_CERTIFICATE:
        value = (result.certificate or {}).get(f"{check_id}_s")
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        return 0.0
    return float(value)


def _totals(element: ET.Element, counts: dict[str, int]) -> None:
    for key in ("tests", "failures", "errors", "skipped"):
        element.set(key, str(counts[key]))


def junit_xml(results: list[GateResult]) -> str:
    """JUnit XML text: one ``<testsuite>`` per file, one ``<testcase>`` per check.

    Each test case has ``classname`` from the file's path (:func:`junit_classname`), the
    ``file`` and the ``line`` of the key it is about (:data:`CHECK_KEYS`, else 1) and its
    ``time`` in seconds (:func:`check_time_s`: 0 where the gate measured no time of the check
    alone). A ``fail`` is a ``<failure>``, ``inconclusive`` an ``<error>``, ``skipped`` and
    ``not_applicable`` ``<skipped>``. The root ``<testsuites>`` carries the totals."""
    root = ET.Element("testsuites", name="qverify")
    totals = dict(tests=0, failures=0, errors=0, skipped=0)
    total_time = 0.0
    for result in results:
        counts = {s: sum(c.status is s for c in result.checks) for s in Status}
        suite_counts = dict(
            tests=len(result.checks),
            failures=counts[Status.FAIL],
            errors=counts[Status.INCONCLUSIVE],
            skipped=counts[Status.SKIPPED] + counts[Status.NOT_APPLICABLE],
        )
        suite_time = float(result.timing.get("total_s", 0) or 0)
        suite = ET.SubElement(root, "testsuite", name=str(result.file))
        _totals(suite, suite_counts)
        suite.set("time", f"{suite_time:.3f}")
        suite.set("file", str(result.file))
        properties = ET.SubElement(suite, "properties")
        for name, value in (
            ("arm", result.arm), ("controller", result.controller),
            ("verdict", result.verdict.value),
            *((f"timing.{k}", f"{v:.3f}") for k, v in (result.timing or {}).items()
              if isinstance(v, (int, float))),
        ):  # fmt: skip
            ET.SubElement(properties, "property", name=name, value=str(value))
        for key, value in suite_counts.items():
            totals[key] += value
        total_time += suite_time
        lines = yaml_key_lines(result.file)
        classname = junit_classname(result.file)
        for check in result.checks:
            case = ET.SubElement(
                suite, "testcase", classname=classname, name=check.id, file=str(result.file),
                line=str(check_line(check.id, lines)),
                time=f"{check_time_s(result, check.id):.3f}",
            )
            if check.status is Status.FAIL:
                ET.SubElement(
                    case, "failure", message=check.reason, type="fail"
                ).text = check.reason
            elif check.status is Status.INCONCLUSIVE:
                ET.SubElement(
                    case, "error", message=check.reason, type="inconclusive"
                ).text = check.reason
            elif check.status is Status.SKIPPED:
                ET.SubElement(case, "skipped", message=check.reason)
            elif check.status is Status.NOT_APPLICABLE:
                ET.SubElement(case, "skipped", message=f"not applicable: {check.reason}")
            else:
                ET.SubElement(case, "system-out").text = check.reason
    _totals(root, totals)
    root.set("time", f"{total_time:.3f}")
    ET.indent(root)
    return ET.tostring(root, encoding="unicode", xml_declaration=True) + "\n"


def _problems(errors) -> list[tuple[str, int | None, str]]:
    """``(file, line, message)`` triples from triples or :class:`~qverify.config.ConfigError`
    objects (their ``file``, ``line`` and key-prefixed message)."""
    triples = []
    for error in errors:
        if isinstance(error, tuple):
            file, line, message = error
        else:
            key = getattr(error, "key", "")
            detail = getattr(error, "detail", str(error))
            file, line, message = error.file, error.line, f"{key}: {detail}" if key else detail
        triples.append((str(file or "<input>"), int(line) if line else None, str(message)))
    return triples


def junit_invalid(errors) -> str:
    """JUnit XML for input that could not be checked (``qverify check`` exit 2): one
    ``<testsuite>`` per file and one ``<testcase>`` with an ``<error type="invalid">`` per
    problem, at its file and line (1 when unknown). ``errors``: ``(file, line, message)``
    triples (``line`` may be None), or the :class:`~qverify.config.ConfigError` objects of
    ``ConfigErrors.errors``."""
    root = ET.Element("testsuites", name="qverify")
    by_file: dict[str, list[tuple[int | None, str]]] = {}
    for file, line, message in _problems(errors):
        by_file.setdefault(file, []).append((line, message))
    total = 0
    for file, problems in by_file.items():
        suite = ET.SubElement(root, "testsuite", name=file, file=file, time="0.000")
        _totals(suite, dict(tests=len(problems), failures=0, errors=len(problems), skipped=0))
        classname = junit_classname(file)
        seen: dict[str, int] = {}
        for line, message in problems:
            name = f"valid input (line {line})" if line else "valid input"
            seen[name] = seen.get(name, 0) + 1
            if seen[name] > 1:
                name += f" #{seen[name]}"
            case = ET.SubElement(
                suite, "testcase", classname=classname, name=name, file=file,
                line=str(line or 1), time="0.000",
            )
            where = f"{file}:{line}" if line else file
            ET.SubElement(case, "error", message=message, type="invalid").text = (
                f"{where}: {message}"
            )
        total += len(problems)
    _totals(root, dict(tests=total, failures=0, errors=total, skipped=0))
    root.set("time", "0.000")
    ET.indent(root)
    return ET.tostring(root, encoding="unicode", xml_declaration=True) + "\n"


def write_junit(results: list[GateResult], path: str | Path) -> bool:
    """Write :func:`junit_xml` to ``path`` atomically; returns whether a file was replaced."""
    return atomic_write_text(path, junit_xml(results))


# ------------------------------------------------------------------ GitHub Actions annotations


def in_github_actions(environ=None) -> bool:
    """Whether the process runs as a GitHub Actions step (``GITHUB_ACTIONS=true``)."""
    environ = os.environ if environ is None else environ
    return str(environ.get("GITHUB_ACTIONS", "")).strip().lower() == "true"


def _escape_data(text: str) -> str:
    """A workflow command's message, escaped as the runner expects (``%``, CR, LF)."""
    return " ".join(str(text).split()).replace("%", "%25").replace("\r", "%0D").replace(
        "\n", "%0A"
    )


def _escape_property(text: str) -> str:
    """A workflow command's property value (also ``:`` and ``,`` escaped)."""
    return _escape_data(text).replace(":", "%3A").replace(",", "%2C")


def _annotation(level: str, file: str, line: int, title: str, message: str) -> str:
    return (
        f"::{level} file={_escape_property(file)},line={int(line)},"
        f"title={_escape_property(title)}::{_escape_data(message)}"
    )


def github_annotations(result: GateResult) -> list[str]:
    """GitHub Actions workflow commands for ``result``: ``::error file=…,line=…::`` per
    failing check and ``::warning …`` per inconclusive one, at the line of the key the check
    is about (:data:`CHECK_KEYS`; 1 when the file does not have it)."""
    lines = yaml_key_lines(result.file)
    found = []
    for check in result.checks:
        if check.status is Status.FAIL:
            level = "error"
        elif check.status is Status.INCONCLUSIVE:
            level = "warning"
        else:
            continue
        found.append(
            _annotation(
                level, str(result.file), check_line(check.id, lines),
                f"qverify {check.id}: {check.status.value}", check.reason,
            )
        )
    return found


def github_invalid(errors) -> list[str]:
    """One ``::error file=…,line=…::`` per input problem (see :func:`junit_invalid` for
    ``errors``)."""
    return [
        _annotation("error", file, line or 1, "qverify: invalid input", message)
        for file, line, message in _problems(errors)
    ]


# ----------------------------------------------------------------------------- progress

PRIOR_PROOFS_S = 10.0
"""The proofs' wall time (s) assumed before one is measured: the PUMA RMRC example's 9.8 s on
2 shared cores. Every measured step rescales the estimates of the steps of its kind."""
PRIOR_DRAKE_S_PER_SIM_S = 0.65
"""Wall seconds per simulated second of one Drake closed-loop run, before one is measured
(the PUMA RMRC example: four 5.5 s runs in 14.4 s)."""
PRIOR_FALSIFY_STEPS_PER_S = 1.5e5
"""RK4 steps per wall second of the compiled falsification (all its runs together), before
one is measured: BENCHMARKS.md's 270 runs/s of 550 steps on 2 cores."""


def _kind(message: str) -> str:
    """The kind of a step the gate announces, by its message's first word."""
    head = str(message).lstrip().lower()
    for kind, prefix in (("proofs", "proofs"), ("drake", "simulation"),
                         ("falsification", "falsification")):
        if head.startswith(prefix):
            return kind
    return "other"


def _horizon_s(config) -> float:
    """The Drake runs' and the falsification's horizon (s), as the gate sets it."""
    req = config.requirements
    end = float(config.trajectory.end_time)
    settle = req.settle_time_s if req.settle_time_s is not None else end
    return max(float(settle), end) + 1.0


def _falsification_steps(config, runs: int | None) -> float:
    """RK4 steps the falsification of ``config`` is expected to take: ``runs`` (its default
    when None) × horizon / step, capped by its step budget (:mod:`qverify.proofs.falsify`)."""
    from qverify.proofs.falsify import DEFAULT_RUNS, STEP_BUDGET, choose_step

    requested = DEFAULT_RUNS if runs is None else int(runs)
    horizon = _horizon_s(config)
    try:
        from qverify.gains import build_gains

        gains = build_gains(config.controller, config.task, config.gains, config.chain.dof)
        step = float(choose_step(gains, config.trajectory, horizon))
    except Exception:  # noqa: BLE001 - an estimate only; the gate reports the real problem
        step = 0.01
    budget = STEP_BUDGET * max(1.0, requested / DEFAULT_RUNS)
    return min(requested * horizon / step, budget)


def _step_plan(config, *, simulate: bool, falsify: bool, falsify_runs: int | None):
    """``(kind, prior cost in s)`` of each step the gate is expected to announce."""
    plan = [("proofs", PRIOR_PROOFS_S)]
    if simulate:
        horizon = _horizon_s(config)
        corners = config.simulation_runs if config.requirements.has_initial_error else 1
        plan += [("drake", horizon * PRIOR_DRAKE_S_PER_SIM_S)] * corners
        if config.task != "position":  # the E2 unwinding run
            plan.append(("drake", max(4.0, horizon) * PRIOR_DRAKE_S_PER_SIM_S))
    if falsify:
        try:
            work = _falsification_steps(config, falsify_runs)
        except Exception:  # noqa: BLE001 - an estimate only
            work = PRIOR_FALSIFY_STEPS_PER_S
        plan.append(("falsification", work / PRIOR_FALSIFY_STEPS_PER_S))
    return plan


class CheckProgress:
    """The progress of ``qverify check`` over its files, on ``stream`` (stderr).

    A step is a phase the gate announces (the proofs, each Drake run, the falsification). On a
    terminal: a live ``tqdm`` bar over the steps of every file, with the time elapsed and an
    estimate of the time left. Otherwise (a CI log): one plain line per step, without
    carriage returns, ``qverify [1/2] FILE: MESSAGE (step 3 of 10, 00:04 elapsed, about 00:09
    left)``. The number of steps is estimated beforehand (the proofs, plus the Drake runs when
    ``simulate``, plus the falsification) and corrected as the gate announces them.

    The time left is not steps × mean step time: each step has a prior cost (the proofs
    :data:`PRIOR_PROOFS_S`; a Drake run its horizon × :data:`PRIOR_DRAKE_S_PER_SIM_S`; the
    falsification its runs × horizon / step RK4 steps over :data:`PRIOR_FALSIFY_STEPS_PER_S`),
    and every step that ends rescales the priors of its kind by measured / prior (a kind not
    yet measured by the ratio over all steps measured). So a long falsification weighs what it
    costs, and the estimate follows the machine it runs on. No estimate is shown before a step
    has been measured.
    """

    def __init__(
        self, configs, *, simulate: bool, enabled: bool = True, stream=None,
        falsify: bool = True, falsify_runs: int | None = None,
    ):  # fmt: skip
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.labels = [str(c.file) for c in configs]
        self.plans = [
            _step_plan(c, simulate=simulate, falsify=falsify, falsify_runs=falsify_runs)
            for c in configs
        ]
        self.expected = [len(plan) for plan in self.plans]
        self.announced = [0] * len(configs)
        self.completed = [0] * len(configs)
        self.started = time.perf_counter()
        self.measured: dict[str, list[float]] = {}  # kind -> [measured s, prior s]
        self._current: list[tuple[str, float, float] | None] = [None] * len(configs)
        self.bar = None
        if enabled and is_terminal(self.stream):
            self.bar = _bar_class()(
                total=sum(self.expected),
                file=self.stream,
                unit="step",
                dynamic_ncols=True,
                leave=False,
                desc="qverify",
                bar_format="{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} "
                "[{elapsed}<{remaining}]",
            )
            self.bar.estimate = self.seconds_left

    def __enter__(self) -> CheckProgress:
        if self.bar is not None:  # the clock keeps moving during a long step
            self._stop = threading.Event()
            self._ticker = threading.Thread(target=self._tick, daemon=True)
            self._ticker.start()
        return self

    def __exit__(self, *exc) -> None:
        if self.bar is not None:
            self._stop.set()
            self._ticker.join()
            self.bar.close()

    def _tick(self) -> None:
        while not self._stop.wait(REFRESH_S):
            self.bar.refresh()

    @property
    def total(self) -> int:
        return sum(self.expected)

    def _scale(self, kind: str) -> float:
        """Measured / prior cost of the steps of ``kind`` that ended (else of all of them)."""
        measured, prior = self.measured.get(kind, (0.0, 0.0))
        if prior > 0:
            return measured / prior
        measured = sum(m for m, _ in self.measured.values())
        prior = sum(p for _, p in self.measured.values())
        return measured / prior if prior > 0 else 1.0

    def seconds_left(self) -> float | None:
        """The estimated wall time left (s), None before any step has been measured."""
        if not self.measured:
            return None
        now = time.perf_counter()
        left = 0.0
        for index, plan in enumerate(self.plans):
            current = self._current[index]
            if current is not None:
                kind, prior, began = current
                left += max(prior * self._scale(kind) - (now - began), 0.0)
            for kind, prior in plan[self.announced[index]:]:
                left += prior * self._scale(kind)
        return left

    def _finish_current(self, index: int) -> None:
        current = self._current[index]
        if current is None:
            return
        kind, prior, began = current
        totals = self.measured.setdefault(kind, [0.0, 0.0])
        totals[0] += time.perf_counter() - began
        totals[1] += prior
        self._current[index] = None

    def _advance(self, index: int, steps: int) -> None:
        self.completed[index] += steps
        if self.bar is not None and steps:
            self.bar.update(steps)

    def step(self, index: int, message: str) -> None:
        """File ``index`` starts the step ``message`` (its previous step is done)."""
        if self.announced[index]:
            self._advance(index, 1)
        self._finish_current(index)
        kind = _kind(message)
        plan = self.plans[index]
        position = self.announced[index]
        # The step's prior: the planned one if its kind matches, else the next of its kind.
        if position < len(plan) and plan[position][0] != kind:
            later = next((k for k in range(position, len(plan)) if plan[k][0] == kind), None)
            if later is not None:  # steps skipped by the gate (a disabled run) are dropped
                del plan[position:later]
                self.expected[index] = max(len(plan), self.announced[index] + 1)
        if position < len(plan):
            prior = plan[position][1]
        else:
            prior = PRIOR_PROOFS_S / 10
            plan.append((kind, prior))
        self._current[index] = (kind, prior, time.perf_counter())
        self.announced[index] += 1
        if self.announced[index] > self.expected[index]:  # more steps than estimated
            self.expected[index] = self.announced[index]
        if self.bar is not None:
            self.bar.total = self.total
        if not self.enabled:
            return
        where = f"[{index + 1}/{len(self.labels)}]"
        if self.bar is not None:  # one short line: the file and the phase
            phase = " ".join(str(message).partition(":")[0].split())
            self.bar.set_description_str(
                f"{where} {clip(self.labels[index], 50)} {clip(phase, 30)}"
            )
            return
        where += f" {self.labels[index]}"
        done, total = sum(self.completed), self.total
        elapsed = time.perf_counter() - self.started
        timing = f"step {done + 1} of {total}, {_interval(elapsed)} elapsed"
        left = self.seconds_left()
        if left is not None:
            timing += f", about {_interval(left)} left"
        text = " ".join(str(message).split())
        print(f"qverify {where}: {text} ({timing})", file=self.stream, flush=True)

    def done(self, index: int) -> None:
        """File ``index`` is finished: its remaining steps (run or skipped) are done."""
        self._finish_current(index)
        self.plans[index] = self.plans[index][: self.announced[index]]
        self._advance(index, self.expected[index] - self.completed[index])

    def write(self, text: str, stream=None) -> None:
        """Print ``text`` (on stdout by default) without breaking the bar."""
        target = stream if stream is not None else sys.stdout
        if self.bar is not None:
            self.bar.write(text, file=target)
            target.flush()
        else:
            print(text, file=target, flush=True)


def _bar_class():
    """A ``tqdm`` whose time left is :meth:`CheckProgress.seconds_left` (cost-weighted), not
    tqdm's steps × mean step time."""
    from tqdm import tqdm

    class _CostWeightedBar(tqdm):
        estimate = None

        @property
        def format_dict(self):
            values = super().format_dict
            left = self.estimate() if self.estimate is not None else None
            total, n = values.get("total"), values.get("n", 0)
            if left is not None and total and n < total:
                # tqdm shows (total - n) / rate as the time left.
                values["rate"] = (total - n) / max(left, 1e-9)
            return values

    return _CostWeightedBar


def _expected_runs(config) -> int:
    """The Drake runs the gate announces after its proofs when it simulates ``config``: one
    per envelope corner (or one), and the E2 unwinding run when the task controls
    orientation (the falsification, one step, is counted apart: it runs in every mode)."""
    corners = config.simulation_runs if config.requirements.has_initial_error else 1
    return corners + (config.task != "position")


def _interval(seconds: float) -> str:
    from tqdm import tqdm

    return tqdm.format_interval(seconds)
