"""Watch a run of the gate in MeshCat: live on localhost, or as a self-contained recording.

Which run (``--run ID``; the default is the first that applies):

* ``counterexample-K``: the falsification's K-th confirmed counterexample (1-based), re-run in
  Drake from its start ``(q0, q_dot0)`` over the falsification's horizon;
* ``simulation-N``: the simulation check's Drake run from envelope corner N (the report's
  "run N"); by default the first failing one;
* ``worst``: the simulation run that comes closest to its tolerance after the settle time (a
  pass), judged as the simulation check judges: ``max(|p~| / tolerance_m, angle / tolerance°)``
  over ``t >= settle``;
* ``nominal``: the run from no initial error, when there is no other.

The arm is drawn from its URDF's own visual geometry when ``arm`` is a URDF file whose
meshes resolve (Drake's ``Parser``); otherwise from the simple shapes of
:func:`qverify.urdf.visual_shapes` (``AddArmPlant``). The desired tool path is drawn in green,
the run's in red. A recording is a ``MeshcatVisualizer`` recording of the run, resampled at
:data:`qverify.systems.visualization.FRAMES_PER_SECOND`, written by ``Meshcat.StaticHtml()``:
one HTML file with three.js inlined, which opens offline.

The Drake side (the visual plant, the ``MeshcatVisualizer`` recording) is
:mod:`qverify.systems.visualization`; this module loads it only when a run is drawn.
"""

from __future__ import annotations

import json
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from qverify.errors import QverifyError
from qverify.kinematics import SerialChain

__all__ = [
    "ReplayError",
    "ReplayRun",
    "available_runs",
    "replay_command",
    "select_run",
    "write_recording",
]

class ReplayError(QverifyError, ValueError):
    """The run asked for is not in the result, or the result cannot be read."""


@dataclass
class ReplayRun:
    """One run to watch: joint positions ``q`` (rows) at times ``t`` and where it comes from."""

    run_id: str
    label: str
    chain: SerialChain
    t: np.ndarray
    q: np.ndarray
    desired_p: np.ndarray | None = None  # desired tool positions at ``t`` (rows), if known


# ----------------------------------------------------------------------------- which run
def _checks(data: dict) -> dict[str, dict]:
    return {check["id"]: check for check in data.get("checks", [])}


def _counterexamples(data: dict) -> list[dict]:
    check = _checks(data).get("falsification") or {}
    return list(check.get("counterexamples") or []) if check.get("status") == "fail" else []


def _run_number(label: str) -> int | None:
    found = re.match(r"run (\d+):", label)
    return int(found.group(1)) if found else None


def _failed_run_numbers(data: dict) -> list[int]:
    check = _checks(data).get("simulation") or {}
    numbers = [_run_number(text) for text in check.get("failures") or []]
    return [n for n in numbers if n is not None]


def available_runs(data: dict, labels: list[str]) -> list[str]:
    """The run IDs a result offers: its counterexamples, its simulation runs (``labels``, the
    gate's ``simulation_run_labels``), ``worst`` when there are runs, and ``nominal``."""
    ids = [f"counterexample-{k + 1}" for k in range(len(_counterexamples(data)))]
    ids += [f"simulation-{_run_number(label)}" for label in labels if _run_number(label)]
    return ids + (["worst"] if labels else []) + ["nominal"]


def _default_run(data: dict, labels: list[str]) -> str:
    if _counterexamples(data):
        return "counterexample-1"
    present = {_run_number(label) for label in labels}
    for number in _failed_run_numbers(data):
        if number in present:
            return f"simulation-{number}"
    return "worst" if labels else "nominal"


def _score(config, run, settle: float) -> float:
    """How close a run comes to the simulation check's tolerance after ``settle`` (1 = at it)."""
    after = run.t >= settle
    if not np.any(after) or not np.all(np.isfinite(run.q)):
        return np.inf
    req = config.requirements
    scores = []
    if config.task != "orientation":
        scores.append(np.max(np.linalg.norm(run.p_err[after], axis=1)) / req.tolerance_position_m)
    if config.task != "position":
        angle = np.degrees(run.orientation_error_angle[after])
        scores.append(np.max(angle) / req.tolerance_orientation_deg)
    return float(max(scores))


def _settle(config) -> float:
    req = config.requirements
    return req.settle_time_s if req.settle_time_s is not None else config.trajectory.end_time


def _desired_positions(config, t: np.ndarray) -> np.ndarray:
    return np.asarray(config.trajectory.evaluate(np.clip(t, 0.0, config.trajectory.end_time)).p)


def select_run(
    data: dict, config, run: str | None = None, *, runs=None, labels=None
) -> ReplayRun:
    """The run ``run`` (or the default, see the module notes) of a gate result.

    ``data`` is the result's JSON (``GateResult.as_json()`` or ``qverify check --json``);
    ``config`` its :class:`~qverify.config.GateConfig`. ``runs`` and ``labels`` are the gate's
    ``evidence["simulation_runs"]`` and ``["simulation_run_labels"]``; when ``None`` (a JSON
    result holds no time series) the simulation runs are made again, as the gate makes them.
    Raises :class:`ReplayError` naming the IDs on offer for an unknown ``run``.
    """
    from qverify.gate import _closed_loop_spec, _simulation_checks, envelope_of
    from qverify.systems.simulation import InitialError, simulate

    wanted = run
    needs_runs = run is None or run == "worst" or (run or "").startswith("simulation-")
    if runs is None and needs_runs and _checks(data).get("simulation", {}).get("status") in (
        "pass", "fail", "inconclusive"
    ):
        _, evidence = _simulation_checks(config, envelope_of(config), lambda message: None)
        runs, labels = evidence["simulation_runs"], evidence["simulation_run_labels"]
    runs, labels = list(runs or []), list(labels or [])
    if run is None:
        run = _default_run(data, labels)
    offered = available_runs(data, labels)
    if run not in offered:
        raise ReplayError(f"--run: expected one of {offered}, found {wanted!r}")
    spec = _closed_loop_spec(config)
    if run.startswith("counterexample-"):
        example = _counterexamples(data)[int(run.split("-")[1]) - 1]
        falsification = _checks(data)["falsification"]
        horizon = float(falsification.get("horizon_s") or config.trajectory.end_time + 1.0)
        result = simulate(
            spec, duration=horizon,
            initial_state=(np.asarray(example["q0"]), np.asarray(example["q_dot0"])),
        )  # fmt: skip
        label = (f"counterexample {run.split('-')[1]} ({example.get('family')} start "
                 f"{example.get('index')}), re-run in Drake: {example.get('what', '')}")
    elif run == "nominal":
        result = simulate(spec, InitialError(), max(_settle(config), spec.trajectory.end_time) + 1)
        label = "nominal run (no initial error)"
    else:
        if run == "worst":
            settle = _settle(config)
            index = int(np.argmax([_score(config, r, settle) for r in runs]))
        else:
            number = int(run.split("-")[1])
            index = next(i for i, text in enumerate(labels) if _run_number(text) == number)
        result, label = runs[index], f"simulation {labels[index]}"
        if run == "worst":
            label += " (the worst corner)"
    return ReplayRun(run, label, config.chain, np.asarray(result.t), np.asarray(result.q),
                     _desired_positions(config, np.asarray(result.t)))


def _evidence_runs(result) -> tuple[list, list[str]]:
    evidence = getattr(result, "evidence", None) or {}
    return list(evidence.get("simulation_runs") or []), list(
        evidence.get("simulation_run_labels") or []
    )


def write_recording(result, path: str | Path, run: str | None = None) -> Path:
    """Write the MeshCat recording of a :class:`~qverify.gate.GateResult`'s run to ``path``.

    The failing run (a falsification counterexample, re-run in Drake, or the first failing
    simulation run), or the worst corner run when everything passes (see the module notes);
    ``run`` names another. The file is ``Meshcat.StaticHtml()``: self-contained (three.js
    inlined, no network), about 1 to 2 MB. Returns ``path``.
    """
    path = Path(path)
    path.write_text(recording_html(result, run), encoding="utf-8")
    return path


def has_recordable_run(result) -> bool:
    """Whether the result holds a run worth recording without simulating anew: Drake runs
    of its own, or a falsification counterexample (re-run in Drake from its start)."""
    runs, labels = _evidence_runs(result)
    return bool(labels) or bool(_counterexamples(result.as_json()))


def recording_html(result, run: str | None = None) -> str:
    """The text :func:`write_recording` writes (for an all-or-none write of a run's outputs)."""
    if getattr(result, "config", None) is None:
        raise ReplayError("result: expected a GateResult that holds its config, found none")
    from qverify.systems.visualization import record_run

    runs, labels = _evidence_runs(result)
    replay = select_run(result.as_json(), result.config, run, runs=runs, labels=labels)
    return record_run(replay).StaticHtml()


# ----------------------------------------------------------------------------- CLI
def _load_result(result_json: str) -> tuple[dict, Any]:
    from qverify.config import load_config

    path = Path(result_json)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ReplayError(f"result {result_json!r}: cannot read it ({exc.strerror})") from None
    lines = [line for line in text.splitlines() if line.strip()]
    try:
        data = json.loads(text) if len(lines) != 1 else json.loads(lines[0])
    except json.JSONDecodeError:
        try:  # JSON lines (several files checked): the first result
            data = json.loads(lines[0])
        except (json.JSONDecodeError, IndexError) as exc:
            raise ReplayError(
                f"result {result_json!r}: expected the JSON of `qverify check --json`, "
                f"found invalid JSON ({exc})"
            ) from None
    if not isinstance(data, dict) or "file" not in data or "checks" not in data:
        raise ReplayError(
            f"result {result_json!r}: expected the JSON of `qverify check --json` (with "
            "'file' and 'checks'), found something else"
        )
    config_path = Path(data["file"])
    if not config_path.is_absolute() and not config_path.exists():
        config_path = path.parent / config_path
    return data, load_config(config_path)


def replay_command(result_json: str, run: str | None, port: int | None) -> int:
    """``qverify replay RESULT.json [--run ID] [--port N]``: play a run in MeshCat on
    localhost until Ctrl-C. Exit 0, or 2 for a result or run that cannot be read."""
    from qverify.systems.visualization import new_meshcat, record_run

    try:
        data, config = _load_result(result_json)
        replay = select_run(data, config, run)
    except QverifyError as exc:
        print(f"qverify: error: {exc}", file=sys.stderr)
        return 2
    try:
        meshcat = new_meshcat(port)
        record_run(replay, meshcat)
        print(f"qverify replay: {data.get('arm')}, {replay.label}", flush=True)
        print(
            f"MeshCat at {meshcat.web_url()} (the recording plays there; Ctrl-C stops)",
            flush=True,
        )
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        print("qverify replay: stopped", flush=True)
    return 0
