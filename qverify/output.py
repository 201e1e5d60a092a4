"""How gate results are shown: a compact human table, JSON, JUnit XML, and the progress of
``qverify check``.

The table prints every reason whole, wrapped under its column: to the terminal's width, or to
:data:`LOG_WIDTH` columns when the output is not a terminal (a CI log). The progress is a live
``tqdm`` bar with an estimate of the time left on a terminal, and one plain line per step (no
carriage returns) in a log.

Files are written atomically (:func:`qverify.safe_io.atomic_write_text`): a failed write
leaves any previous file intact.
"""

from __future__ import annotations

import json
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


def human_table(result: GateResult, width: int = LOG_WIDTH) -> str:
    """A table a person reads at a glance: one row per check, the verdict on top; each
    reason whole, wrapped to ``width`` columns with a hanging indent under the reason column
    (see :func:`output_width`)."""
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
    return "\n".join(lines)


def json_line(result: GateResult) -> str:
    return json.dumps(result.as_json(), ensure_ascii=False)


def junit_xml(results: list[GateResult]) -> str:
    """JUnit XML text: one test suite per file, one test case per check."""
    root = ET.Element("testsuites", name="qverify")
    for result in results:
        counts = {s: sum(c.status is s for c in result.checks) for s in Status}
        suite = ET.SubElement(
            root,
            "testsuite",
            name=result.file,
            tests=str(len(result.checks)),
            failures=str(counts[Status.FAIL]),
            errors=str(counts[Status.INCONCLUSIVE]),
            skipped=str(counts[Status.SKIPPED] + counts[Status.NOT_APPLICABLE]),
            time=f"{result.timing.get('total_s', 0):.3f}",
        )
        for check in result.checks:
            case = ET.SubElement(
                suite, "testcase", classname=f"qverify.{result.controller}", name=check.id,
                file=str(result.file),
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
    ET.indent(root)
    return ET.tostring(root, encoding="unicode", xml_declaration=True) + "\n"


def write_junit(results: list[GateResult], path: str | Path) -> bool:
    """Write :func:`junit_xml` to ``path`` atomically; returns whether a file was replaced."""
    return atomic_write_text(path, junit_xml(results))


class CheckProgress:
    """The progress of ``qverify check`` over its files, on ``stream`` (stderr).

    A step is a phase the gate announces (the proofs, each Drake run). On a terminal: a live
    ``tqdm`` bar over the steps of every file, with the time elapsed and an estimate of the
    time left. Otherwise (a CI log): one plain line per step, without carriage returns,
    ``qverify [1/2] FILE: MESSAGE (step 3 of 10, 00:04 elapsed, about 00:09 left)``. The
    number of steps is estimated beforehand (the proofs, plus the Drake runs when
    ``simulate``) and corrected as the gate announces them.
    """

    def __init__(
        self, configs, *, simulate: bool, enabled: bool = True, stream=None, falsify: bool = True
    ):
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.labels = [str(c.file) for c in configs]
        self.expected = [
            1 + (_expected_runs(c) if simulate else 0) + bool(falsify) for c in configs
        ]
        self.announced = [0] * len(configs)
        self.completed = [0] * len(configs)
        self.started = time.perf_counter()
        self.bar = None
        if enabled and is_terminal(self.stream):
            from tqdm import tqdm

            self.bar = tqdm(
                total=sum(self.expected),
                file=self.stream,
                unit="step",
                dynamic_ncols=True,
                leave=False,
                desc="qverify",
                bar_format="{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} "
                "[{elapsed}<{remaining}]",
            )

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

    def _advance(self, index: int, steps: int) -> None:
        self.completed[index] += steps
        if self.bar is not None and steps:
            self.bar.update(steps)

    def step(self, index: int, message: str) -> None:
        """File ``index`` starts the step ``message`` (its previous step is done)."""
        if self.announced[index]:
            self._advance(index, 1)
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
        if done:
            timing += f", about {_interval(elapsed / done * (total - done))} left"
        text = " ".join(str(message).split())
        print(f"qverify {where}: {text} ({timing})", file=self.stream, flush=True)

    def done(self, index: int) -> None:
        """File ``index`` is finished: its remaining steps (run or skipped) are done."""
        self._advance(index, self.expected[index] - self.completed[index])

    def write(self, text: str, stream=None) -> None:
        """Print ``text`` (on stdout by default) without breaking the bar."""
        target = stream if stream is not None else sys.stdout
        if self.bar is not None:
            self.bar.write(text, file=target)
            target.flush()
        else:
            print(text, file=target, flush=True)


def _expected_runs(config) -> int:
    """The Drake runs the gate announces after its proofs when it simulates ``config``: one
    per envelope corner (or one), and the E2 unwinding run when the task controls
    orientation (the falsification, one step, is counted apart: it runs in every mode)."""
    corners = config.simulation_runs if config.requirements.has_initial_error else 1
    return corners + (config.task != "position")


def _interval(seconds: float) -> str:
    from tqdm import tqdm

    return tqdm.format_interval(seconds)
