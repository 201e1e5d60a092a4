"""Gain-space sweeps and tuning, on a local executor or on Dask (``dask.distributed``).

A point is a set of overrides of a ``gains.yaml`` (``gains.Kv = 40`` sets ``Kv = 40 I``;
``requirements.control_rate_hz`` may be swept too). Evaluating a point is a pure function of
(YAML text, overrides): it re-validates the configuration, runs the gate and returns one table
row, so any Dask worker can run it. An exception inside a point becomes an error row with its
message; it is never lost.

Everything is validated before any point runs: the file (as ``qverify check`` does), every
grid value through :func:`qverify.config.apply_overrides` (the same ranges as a gains.yaml),
the grid's size (:data:`MAX_GRID_POINTS`), the worker count (1 to :data:`MAX_WORKERS`) and
the scheduler's address; an unreachable scheduler fails after ``connect_timeout`` seconds.
"""

from __future__ import annotations

import contextlib
import csv
import io
import itertools
import json
import logging
import math
import os
import re
import sys
import time
import traceback
import warnings
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from qverify.config import (
    ConfigError,
    GateConfig,
    apply_overrides,
    check_simulation_budget,
    parse_config,
    read_config_text,
)
from qverify.safe_io import atomic_write_text, clip, quote

__all__ = [
    "GridAxis",
    "parse_grid",
    "evaluate_point",
    "run_sweep",
    "SweepTable",
    "SweepProgress",
    "tune",
    "best_row",
    "check_tie_tolerance",
    "edge_axes",
    "relative_improvement",
    "DEFAULT_TIE_TOLERANCE",
    "objective_terms",
    "balanced_score",
    "OBJECTIVES",
    "BALANCED_WEIGHTS",
    "write_tuned_yaml",
    "tuned_yaml_text",
    "validate_grid",
    "check_scheduler_address",
    "check_task_timeout",
    "collect_rows",
    "connect",
    "dask_client",
    "probe_scheduler",
    "COLUMNS",
    "MAX_GRID_POINTS",
    "MAX_WORKERS",
]

MAX_GRID_POINTS = 10_000
"""Points of one sweep (the product of the axes); at a second each, about three hours."""
MAX_WORKERS = 64
"""LocalCluster worker processes (each imports Drake and holds its own memory)."""
DEFAULT_CONNECT_TIMEOUT_S = 5.0
MAX_CONNECT_TIMEOUT_S = 120.0
DEFAULT_TASK_TIMEOUT_S = 3600.0
"""The longest wait for the next grid point to finish on a Dask cluster (``--task-timeout``):
a simulated point of the largest budget takes tens of minutes; an hour without any result
means a stuck worker or a scheduler that lost the task."""
MAX_TASK_TIMEOUT_S = 86_400.0
MAX_HANDSHAKE_BYTES = 1 << 20
"""A Dask scheduler's first message (its handshake) is a few hundred bytes; a length prefix
above this is not Dask (``HTTP/1.1 400`` read as a length is 3 EiB)."""
SCHEDULER_SCHEMES = ("tcp", "tls", "ws", "wss")

COLUMNS = (
    "verdict",
    "alpha_max",
    "beta_max",
    "roa_level",
    "largest_envelope_scale",
    "decay_margin",
    "certified_decay_rate",
    "peak_torque_ratio",
    "torque_margin",
    "sampled_data",
    "spectral_radius",
    "lowest_stable_rate_hz",
    "rate_margin",
    "balanced",
    "error",
)

SWEEPABLE = {
    "gains.Kp",
    "gains.Ko",
    "gains.Kv",
    "gains.Kpp",
    "gains.Kvp",
    "gains.Kpo",
    "gains.Kn",
    "gains.kv",
    "requirements.control_rate_hz",
}


@dataclass(frozen=True)
class GridAxis:
    key: str
    values: tuple[float, ...]


def parse_grid(spec: str) -> GridAxis:
    """``KEY=START:STOP:N`` (N values, linear) or ``KEY=START:STOP:N:log`` (geometric).

    Only the syntax is checked here (finite ends, 1 to :data:`MAX_GRID_POINTS` values);
    :func:`validate_grid` checks each value against the configuration."""
    if "=" not in spec:
        raise ConfigError(f"expected KEY=START:STOP:N, found {quote(spec)}", key="--grid")
    key, _, rng = spec.partition("=")
    key = key.strip()
    if key not in SWEEPABLE:
        raise ConfigError(
            f"cannot sweep {quote(key)}; sweepable keys are {sorted(SWEEPABLE)}", key="--grid"
        )
    parts = rng.split(":")
    if len(parts) not in (3, 4) or (len(parts) == 4 and parts[3] not in ("lin", "log")):
        raise ConfigError(
            f"expected START:STOP:N[:log] after {key}=, found {quote(rng)}", key="--grid"
        )
    try:
        start, stop = float(parts[0]), float(parts[1])
        count_text = parts[2].strip()
        # a count of more than 12 digits is out of range unread (int() of 4 300 digits raises)
        count = int(count_text) if len(count_text) <= 12 else None
        if count is None and not re.fullmatch(r"[-+]?\d+", count_text):
            raise ValueError(count_text)
    except ValueError as exc:
        raise ConfigError(
            f"expected numbers in {quote(rng)} (START:STOP:N, N a whole number)",
            key="--grid",
        ) from exc
    if not (math.isfinite(start) and math.isfinite(stop)):
        raise ConfigError(
            f"expected finite numbers for START and STOP, found {quote(rng)}",
            key=f"--grid {key}",
        )
    if count is None or count < 1 or count > MAX_GRID_POINTS:
        found = quote(count_text) if count is None else count  # the value given, cut
        raise ConfigError(
            f"expected 1 to {MAX_GRID_POINTS} values, found {found}", key=f"--grid {key}"
        )
    if len(parts) == 4 and parts[3] == "log":
        if start <= 0 or stop <= 0:
            raise ConfigError("a log grid needs positive ends", key="--grid")
        values = np.geomspace(start, stop, count)
    else:
        values = np.linspace(start, stop, count)
    return GridAxis(key, tuple(float(v) for v in values))


def _apply(config: GateConfig, overrides: dict[str, float]) -> GateConfig:
    return apply_overrides(config, overrides, source="--grid")


def validate_grid(
    config: GateConfig, axes: list[GridAxis], simulate: bool = False
) -> list[dict[str, float]]:
    """Every point of the grid, each value validated as in a gains.yaml; raises
    :class:`ConfigError` before any work: a key swept twice, more than
    :data:`MAX_GRID_POINTS` points, a gain the controller or task does not use, a value out
    of :data:`qverify.config.LIMITS`, and (with ``simulate``) Drake runs over the step
    budget."""
    keys = [axis.key for axis in axes]
    for key in keys:
        if keys.count(key) > 1:
            raise ConfigError(f"{key} is swept twice; give each key one --grid", key="--grid")
    total = math.prod(len(axis.values) for axis in axes)
    if total > MAX_GRID_POINTS:
        raise ConfigError(
            f"the grid has {total} points; the limit is {MAX_GRID_POINTS}", key="--grid"
        )
    for axis in axes:
        _check_used(config, axis.key)
        for value in axis.values:
            point = apply_overrides(config, {axis.key: value}, source="--grid")
            if simulate:
                check_simulation_budget(point)
    return _points(axes)


def _check_used(config: GateConfig, key: str) -> None:
    """A gain the task does not read would give the same row at every point."""
    from qverify.gains import ALL_GAINS, TASK_GAINS

    section, _, name = key.partition(".")
    if section != "gains" or name not in ALL_GAINS[config.controller]:
        return  # apply_overrides names the problem
    used = TASK_GAINS[(config.controller, config.task)]
    used += ("Kn",) if config.controller == "rac" else ()
    if name not in used:
        raise ConfigError(
            f"the {config.task} task does not use gain {name!r} (it uses {list(used)}); "
            "sweeping it would change nothing",
            key=f"--grid {key}",
        )


def check_scheduler_address(address: str) -> str:
    """``address`` as ``scheme://host:port`` (``tcp://`` when no scheme is given); raises
    :class:`ConfigError` (``--scheduler``) for a malformed one, before anything connects."""
    text = str(address).strip()
    if not text or len(text) > 300 or any(c.isspace() or not c.isprintable() for c in text):
        raise ConfigError(
            f"expected an address such as tcp://10.0.0.5:8786, found {quote(str(address))}",
            key="--scheduler",
        )
    scheme, separator, location = text.partition("://")
    if not separator:
        scheme, location = "tcp", text
    if scheme not in SCHEDULER_SCHEMES:
        raise ConfigError(
            f"unknown scheme {quote(scheme)}; expected one of "
            f"{[s + '://' for s in SCHEDULER_SCHEMES]} (e.g. tcp://10.0.0.5:8786)",
            key="--scheduler",
        )
    host, colon, port = location.rpartition(":")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]  # an IPv6 address, [::1]
    if (
        not colon
        or not host
        or any(c in host for c in "/[]@?#")
        or not port.isdigit()
        or len(port) > 5
        or not 1 <= int(port) <= 65535
    ):
        raise ConfigError(
            f"expected HOST:PORT with a port from 1 to 65535 after {scheme}://, found "
            f"{quote(location)} (e.g. tcp://10.0.0.5:8786)",
            key="--scheduler",
        )
    return f"{scheme}://{location}"


def check_connect_timeout(timeout_s: Any) -> float:
    """A connection timeout in (0, :data:`MAX_CONNECT_TIMEOUT_S`] seconds."""
    if (
        isinstance(timeout_s, bool)
        or not isinstance(timeout_s, (int, float))
        or not 0 < timeout_s <= MAX_CONNECT_TIMEOUT_S
    ):
        raise ConfigError(
            f"expected seconds in (0, {MAX_CONNECT_TIMEOUT_S:g}], found {clip(repr(timeout_s))}",
            key="--connect-timeout",
        )
    return float(timeout_s)


def check_workers(workers: Any) -> int:
    """A LocalCluster worker count from 1 to :data:`MAX_WORKERS`."""
    if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= MAX_WORKERS:
        raise ConfigError(
            f"expected a whole number from 1 to {MAX_WORKERS}, found {clip(repr(workers))}",
            key="--workers",
        )
    return workers


def check_task_timeout(timeout_s: Any) -> float:
    """A per-point deadline in (0, :data:`MAX_TASK_TIMEOUT_S`] seconds."""
    if (
        isinstance(timeout_s, bool)
        or not isinstance(timeout_s, (int, float))
        or not 0 < timeout_s <= MAX_TASK_TIMEOUT_S
    ):
        raise ConfigError(
            f"expected seconds in (0, {MAX_TASK_TIMEOUT_S:g}], found {clip(repr(timeout_s))}",
            key="--task-timeout",
        )
    return float(timeout_s)


def _not_a_scheduler(address: str, what: str) -> ConfigError:
    return ConfigError(
        f"{address!r} is not a Dask scheduler: {what}; check the address and port (a Dask "
        "scheduler listens on 8786 by default; its dashboard, HTTP, on 8787), or leave out "
        "--scheduler to use a LocalCluster",
        key="--scheduler",
    )


def probe_scheduler(address: str, timeout_s: float) -> None:
    """Check, within ``timeout_s`` seconds in all, that a Dask scheduler answers at the
    ``tcp://`` ``address`` before ``distributed`` trusts any of its frames.

    A scheduler writes its handshake as soon as it accepts a connection: a frame whose first
    8 bytes are the message's length and the next 8 its number of frames (little-endian
    ``uint64``, ``distributed.comm.tcp``). The probe connects, reads those 16 bytes and
    closes. Raises :class:`ConfigError` (``--scheduler``) naming the address when nothing
    listens, when the server stays silent past the deadline (Dask's own connect waits for the
    handshake forever), when it closes the connection, or when the prefix is not a plausible
    handshake (an HTTP server's ``HTTP/1.1 400`` would be read as a 3 EiB frame). Other
    schemes (``tls``, ``ws``) are left to Dask's connection timeout."""
    import socket
    import struct

    scheme, _, location = address.partition("://")
    if scheme != "tcp":
        return
    host, _, port = location.rpartition(":")
    host = host.removeprefix("[").removesuffix("]")
    deadline = time.monotonic() + timeout_s
    try:
        sock = socket.create_connection((host, int(port)), timeout=timeout_s)
    except OSError as exc:
        raise ConfigError(
            f"cannot reach a Dask scheduler at {address!r} within {timeout_s:g} s "
            f"({clip(exc.strerror or str(exc) or type(exc).__name__, 120)}); is it running? "
            "check the address and port, or leave out --scheduler to use a LocalCluster",
            key="--scheduler",
        ) from None
    header = b""
    with sock:
        while len(header) < 16:
            left = deadline - time.monotonic()
            try:
                if left <= 0:
                    raise TimeoutError
                sock.settimeout(left)
                chunk = sock.recv(16 - len(header))
            except TimeoutError:
                raise ConfigError(
                    f"the server at {address!r} accepted the connection but sent no Dask "
                    f"handshake within {timeout_s:g} s (--connect-timeout covers the connection "
                    "and the handshake); is it a Dask scheduler? check the address and port",
                    key="--scheduler",
                ) from None
            except OSError as exc:
                raise _not_a_scheduler(
                    address, f"the connection failed during the handshake ({exc.strerror or exc})"
                ) from None
            if not chunk:
                raise _not_a_scheduler(
                    address,
                    "it closed the connection without a handshake"
                    + (f" after {len(header)} bytes" if header else ""),
                )
            header += chunk
    total, frames = struct.unpack("<QQ", header)
    if not (16 <= total <= MAX_HANDSHAKE_BYTES and 1 <= frames <= 64):
        shown = header.decode("ascii", "replace")
        shown = "".join(c if c.isprintable() else "." for c in shown)
        raise _not_a_scheduler(
            address, f"it answered {shown!r}, which is no Dask frame (another protocol)"
        )


def _tls_security(address: str):
    """Dask's ``Security`` for a ``tls://`` or ``wss://`` scheduler, from Dask's own
    configuration (``distributed.comm.tls.ca-file`` and ``.client.cert``/``.client.key``, or
    their ``DASK_DISTRIBUTED__COMM__TLS__...`` variables); None for the other schemes. Raises
    :class:`ConfigError` (``--scheduler``) when the certificates are not configured, or a
    configured file cannot be read, instead of Dask's ``TypeError`` about an SSL context."""
    scheme = address.partition("://")[0]
    if scheme not in ("tls", "wss"):
        return None
    from distributed.security import Security

    security = Security()
    missing = [
        key
        for key, value in (
            ("distributed.comm.tls.ca-file", security.tls_ca_file),
            ("distributed.comm.tls.client.cert", security.tls_client_cert),
        )
        if not value
    ]
    if missing:
        raise ConfigError(
            f"{address!r} is a {scheme}:// scheduler, which needs TLS certificates, and Dask's "
            f"configuration has no {' and no '.join(missing)} (set them in ~/.config/dask/"
            "distributed.yaml or as DASK_DISTRIBUTED__COMM__TLS__CA_FILE and "
            "DASK_DISTRIBUTED__COMM__TLS__CLIENT__CERT / __KEY), or use a tcp:// scheduler",
            key="--scheduler",
        )
    for value in (security.tls_ca_file, security.tls_client_cert, security.tls_client_key):
        if value and not os.access(value, os.R_OK):
            raise ConfigError(
                f"the TLS file {clip(value, 200)!r} configured for {address!r} cannot be read",
                key="--scheduler",
            )
    return security


def connect(address: str, timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S):
    """A ``distributed.Client`` to the scheduler at ``address``, or :class:`ConfigError`
    (``--scheduler``) after ``timeout_s`` seconds if nothing answers; the connection and the
    handshake are both within ``timeout_s`` (:func:`probe_scheduler`)."""
    address = check_scheduler_address(address)
    timeout_s = check_connect_timeout(timeout_s)
    started = time.monotonic()
    probe_scheduler(address, timeout_s)
    security = _tls_security(address)
    from distributed import Client

    left = max(0.5, timeout_s - (time.monotonic() - started))
    try:
        return Client(address, timeout=left, security=security)
    except (OSError, ValueError, TypeError) as exc:  # TimeoutError is an OSError; ssl.SSLError too
        raise ConfigError(
            f"cannot reach a Dask scheduler at {address!r} within {timeout_s:g} s "
            f"({clip(str(exc) or type(exc).__name__, 120)}); is it running? check the address "
            "and port, or leave out --scheduler to use a LocalCluster",
            key="--scheduler",
        ) from None


SWEEP_FALSIFY_RUNS = 200  # full-arm falsification runs per simulated sweep point


def evaluate_point(
    text: str,
    file: str,
    base: str,
    overrides: dict[str, float],
    simulate: bool,
    samples: int,
    falsify_runs: int | None = None,
) -> dict[str, Any]:
    """One table row for the configuration ``text`` with ``overrides`` (pure; picklable);
    ``falsify_runs`` goes to :func:`qverify.gate.run_gate` (``None``:
    :data:`SWEEP_FALSIFY_RUNS`, fewer than a single check makes, since a sweep makes many)."""
    row: dict[str, Any] = {**overrides}
    try:
        from qverify.gate import run_gate

        with warnings.catch_warnings():  # a Dask worker's stderr is the user's terminal too
            warnings.simplefilter("ignore", RuntimeWarning)
            config = _apply(parse_config(text, file, Path(base)), overrides)
            runs = SWEEP_FALSIFY_RUNS if falsify_runs is None else falsify_runs
            result = run_gate(
                config, simulate=simulate, empirical_samples=samples, falsify_runs=runs
            )
        cert = result.certificate
        sampled = next((c for c in result.checks if c.id == "sampled_data"), None)
        e1 = None
        e2 = next((c for c in result.checks if c.id == "e2_unstable"), None)
        if e2 is not None:
            e1 = e2.details.get("e1_max_real_eigenvalue")
        torque = next((c for c in result.checks if c.id == "torque_limits"), None)
        peak = cert.get("peak_torque_ratio")
        # A torque margin only where the peak was measured against declared effort limits.
        measured = torque is not None and torque.status.value in ("pass", "fail")
        sampled_details = {} if sampled is None else sampled.details
        lowest = sampled_details.get("lowest_stable_rate_hz")
        rate = sampled_details.get("control_rate_hz")
        row.update(
            verdict=result.verdict.value,
            alpha_max=cert.get("alpha_max") if config.controller == "rmrc" else None,
            beta_max=cert.get("beta_max"),
            roa_level=cert.get("roa_level"),
            largest_envelope_scale=cert.get("largest_envelope_scale"),
            certified_decay_rate=cert.get("certified_decay_rate"),
            decay_margin=None if e1 is None else -float(e1),
            peak_torque_ratio=peak,
            torque_margin=1.0 - float(peak) if measured and peak is not None else None,
            sampled_data=None if sampled is None else sampled.status.value,
            spectral_radius=sampled_details.get("spectral_radius"),
            lowest_stable_rate_hz=None if lowest is None else float(lowest),
            rate_margin=None if lowest is None or not rate else 1.0 - float(lowest) / rate,
            error=None,
            checks={c.id: c.status.value for c in result.checks},
        )
        row["balanced"] = balanced_score(row)
    except Exception as exc:  # noqa: BLE001 — a failing point is data, not a crash
        interrupt = exc
        while interrupt is not None and not isinstance(interrupt, KeyboardInterrupt):
            interrupt = interrupt.__cause__ or interrupt.__context__
        if interrupt is not None:  # Ctrl-C inside a compiled kernel: the run stops, not a row
            raise interrupt from None
        row.update({column: None for column in COLUMNS})
        row["verdict"] = "error"
        row["error"] = f"{type(exc).__name__}: {exc}"
        row["traceback"] = traceback.format_exc(limit=3)
    return row


@dataclass
class SweepTable:
    keys: list[str]
    rows: list[dict[str, Any]]
    wall_s: float
    executor: str
    workers: int
    incumbent: dict[str, Any] | None = None
    """``tune``: the current gains' row (a grid row when the grid holds them)."""

    def to_csv(self) -> str:
        buffer = io.StringIO()
        writer = csv.writer(buffer)
        writer.writerow([*self.keys, *COLUMNS])
        for row in self.rows:
            writer.writerow([_cell(row.get(k)) for k in (*self.keys, *COLUMNS)])
        return buffer.getvalue()

    def to_json(self) -> str:
        from qverify.gate import _jsonable

        return json.dumps(
            {
                "keys": self.keys,
                "executor": self.executor,
                "workers": self.workers,
                "wall_s": self.wall_s,
                "rows": [
                    _jsonable({k: v for k, v in r.items() if k != "traceback"}) for r in self.rows
                ],
            },
            indent=1,
        )

    @property
    def errors(self) -> list[dict[str, Any]]:
        return [r for r in self.rows if r["verdict"] == "error"]


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.10g}"
    return str(value)


def _points(axes: list[GridAxis]) -> list[dict[str, float]]:
    return [
        dict(zip([a.key for a in axes], combo, strict=True))
        for combo in itertools.product(*(a.values for a in axes))
    ]


class SweepProgress:
    """Progress of a sweep on ``stream`` (stderr): on a terminal a ``tqdm`` bar with the rate
    and ETA; elsewhere (a CI log, a file) one plain line per finished point, or per
    :attr:`step_percent` of the points on a large grid, never a carriage return."""

    step_percent = 5

    def __init__(self, stream=None, label: str = "qverify sweep"):
        self.stream = stream or sys.stderr
        self.label = label
        self.started = time.perf_counter()
        self.bar = None
        self.shown = 0  # points done at the last plain line
        isatty = getattr(self.stream, "isatty", None)
        self.terminal = bool(isatty and isatty())

    def __call__(self, done: int, total: int) -> None:
        from tqdm import tqdm

        if self.terminal:
            if self.bar is None:
                self.bar = tqdm(
                    total=total, desc=self.label, unit="point", file=self.stream, leave=True
                )
            self.bar.update(done - self.bar.n)
            if done >= total:
                self.close()
            return
        step = max(1, math.ceil(total * self.step_percent / 100))
        if done >= total or done - self.shown >= step:
            self.shown = done
            line = tqdm.format_meter(
                done,
                total,
                time.perf_counter() - self.started,
                prefix=self.label,
                bar_format="{desc}: {n_fmt}/{total_fmt} points ({percentage:.0f}%), "
                "{elapsed} elapsed, ETA {remaining}",
            )
            self.stream.write(line + "\n")
            self.stream.flush()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def run_sweep(
    file: str | Path,
    axes: list[GridAxis],
    *,
    executor: str = "dask",
    scheduler: str | None = None,
    workers: int = 2,
    simulate: bool = False,
    samples: int = 0,
    progress: Callable[[int, int], None] | bool | None = True,
    points: Iterable[dict[str, float]] | None = None,
    connect_timeout: float = DEFAULT_CONNECT_TIMEOUT_S,
    falsify_runs: int | None = None,
    task_timeout: float = DEFAULT_TASK_TIMEOUT_S,
) -> SweepTable:
    """Evaluate every grid point. ``executor``: ``local`` (in this process) or ``dask`` (a
    ``LocalCluster`` with ``workers`` processes, or the cluster at ``scheduler``, reached
    within ``connect_timeout`` seconds, connection and handshake; each point's result must
    come within ``task_timeout`` seconds of the previous one, or the points left become
    error rows). ``falsify_runs``: the gate's full-arm falsification
    runs per point (``None``: :data:`SWEEP_FALSIFY_RUNS`). ``progress``: ``True`` for a
    :class:`SweepProgress` on stderr, a ``callable(done, total)``, or ``None``. Invalid input
    raises :class:`ConfigError` before any point runs."""
    path = Path(file)
    text = read_config_text(path)
    config = parse_config(text, str(path), path.parent)  # invalid input fails before any work
    if executor not in ("local", "dask"):
        raise ConfigError(
            f"expected executor 'local' or 'dask', found {quote(str(executor))}",
            key="--executor",
        )
    check_workers(workers)
    check_connect_timeout(connect_timeout)
    check_task_timeout(task_timeout)
    if points is not None:
        grid = list(points)
        if len(grid) > MAX_GRID_POINTS:
            raise ConfigError(f"{len(grid)} points; the limit is {MAX_GRID_POINTS}", key="--grid")
        for point in grid:
            checked = apply_overrides(config, point, source="--grid")
            if simulate:
                check_simulation_budget(checked)
    else:
        grid = validate_grid(config, axes, simulate)
    if scheduler is not None:
        scheduler = check_scheduler_address(scheduler)
    keys = [a.key for a in axes] if axes else sorted({k for p in grid for k in p})
    args = (text, str(path), str(path.parent.resolve()))
    if progress is True:
        progress = SweepProgress()
    try:
        rows, used, wall = _evaluate_all(
            args, grid, executor, scheduler, workers, (simulate, samples, falsify_runs),
            progress, connect_timeout, task_timeout,
        )
    finally:
        if isinstance(progress, SweepProgress):
            progress.close()
    return SweepTable(keys, rows, wall, executor, used)


def _evaluate_all(
    args, grid, executor, scheduler, workers, gate_options, progress, connect_timeout,
    task_timeout=DEFAULT_TASK_TIMEOUT_S,
):
    started = time.perf_counter()
    rows: list[dict[str, Any]] = [None] * len(grid)  # type: ignore[list-item]
    if executor == "local":
        for index, point in enumerate(grid):
            rows[index] = evaluate_point(*args, point, *gate_options)
            if progress:
                progress(index + 1, len(grid))
        used = 1
    elif executor == "dask":
        from qverify.proofs.falsify_distributed import task_threads

        with dask_client(scheduler, workers, connect_timeout) as client:
            used = len(client.scheduler_info()["workers"])
            threads = task_threads(client)
            futures = {
                client.submit(
                    _evaluate_point_on_worker, threads, *args, point, *gate_options, pure=False
                ): index
                for index, point in enumerate(grid)
            }
            collect_rows(futures, grid, rows, progress, task_timeout)
    else:  # checked above
        raise AssertionError(executor)
    return rows, used, time.perf_counter() - started


def _evaluate_point_on_worker(threads: int, *args) -> dict[str, Any]:
    """:func:`evaluate_point` as a Dask task, numba's parallel kernels on ``threads`` threads
    (:func:`qverify.proofs.falsify_distributed.task_threads`: on a LocalCluster the cores
    shared out among its workers). With numba's default in every worker (one thread per core
    each) K workers oversubscribed the cores: on 2 cores a 3×3 sweep took 14.3 s on 1 worker
    and 11.0 s on 2 (issue 19 saw 1.04×); BENCHMARKS.md, issue 19's section."""
    from qverify.proofs.falsify_distributed import numba_threads

    with numba_threads(threads):
        return evaluate_point(*args)


@contextlib.contextmanager
def _workers_ignore_sigint():
    """Worker processes started in the block ignore SIGINT (an ignored signal stays ignored
    in a child): Ctrl-C in a terminal reaches the whole process group, and this command,
    not each worker, handles it (it closes the cluster and kills what is left), so the
    workers print no KeyboardInterrupt traceback of their own."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def dask_client(scheduler: str | None, workers: int, connect_timeout: float):
    """A ``distributed.Client``: to the scheduler at ``scheduler`` (:func:`connect`, within
    ``connect_timeout`` seconds), or to a new ``LocalCluster`` of ``workers`` processes of
    one thread each. On exit the client is closed and the cluster this started shut down
    (:func:`_close_dask`: within :data:`CLOSE_TIMEOUT_S`, or
    :data:`CLOSE_TIMEOUT_INTERRUPTED_S` after Ctrl-C or SIGTERM)."""
    from distributed import Client, LocalCluster

    cluster = None
    if scheduler is None:
        with _workers_ignore_sigint():
            cluster = LocalCluster(
                n_workers=check_workers(workers),
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                # The cluster's processes (scheduler, nannies, workers) log only critical
                # messages: a task's failure reaches this command as its exception (an error
                # row, or the run's error) and a lost worker as a timeout or error row, while
                # their ERROR lines are about connections, e.g. to a peer killed on Ctrl-C.
                silence_logs=logging.CRITICAL,
            )
        client = Client(cluster)
    else:
        client = connect(scheduler, connect_timeout)
    try:
        yield client
    finally:
        interrupted = isinstance(sys.exc_info()[1], KeyboardInterrupt)
        _close_dask(client, cluster, CLOSE_TIMEOUT_INTERRUPTED_S if interrupted
                    else CLOSE_TIMEOUT_S, interrupted=interrupted)  # fmt: skip


CLOSE_TIMEOUT_S = 30.0
"""Seconds a finished sweep waits for its LocalCluster to shut down before its workers are
killed."""
CLOSE_TIMEOUT_INTERRUPTED_S = 3.0
"""The same after Ctrl-C or SIGTERM: a worker busy in a point (compiling kernels, a Drake run)
does not answer a close, and an interrupted run must end now."""


def _close_dask(client, cluster, timeout_s: float, interrupted: bool = False) -> None:
    """Close ``client`` and, if this run started it, ``cluster`` within ``timeout_s`` each;
    worker processes still alive then are killed, so nothing outlives the command.

    After Ctrl-C or SIGTERM the workers of a cluster this run started are killed first, and
    ``distributed``'s own logging is held to critical messages while it closes: a worker that
    outlived its scheduler, or a scheduler that lost a worker mid-transfer, would otherwise
    print tracebacks about the shutdown the user asked for."""
    import logging

    logger = logging.getLogger("distributed")
    level = logger.level
    if interrupted:
        logger.setLevel(logging.CRITICAL)
        if cluster is not None:
            _kill_local_workers()
    try:
        with contextlib.suppress(Exception):
            client.close(timeout=timeout_s)
        if cluster is None:
            return
        with contextlib.suppress(Exception):
            cluster.close(timeout=timeout_s)
        _kill_local_workers()
    finally:
        logger.setLevel(level)


def _kill_local_workers() -> None:
    """Kill this process's multiprocessing children (a LocalCluster's nannies) and theirs."""
    import multiprocessing

    import psutil  # a dependency of distributed

    nannies = multiprocessing.active_children()
    workers = []
    for nanny in nannies:
        with contextlib.suppress(Exception):  # a nanny already gone has no workers to find
            workers += psutil.Process(nanny.pid).children(recursive=True)
    # Every worker in one sweep before any nanny: a worker killed while another still runs
    # left that one to log "failed during get data" with a traceback (seen in CI).
    for process in workers:
        with contextlib.suppress(Exception):
            process.kill()
    for nanny in nannies:
        nanny.kill()
    for nanny in nannies:
        nanny.join(1.0)


def _error_row(point: dict[str, float], message: str) -> dict[str, Any]:
    return {**point, **{c: None for c in COLUMNS}, "verdict": "error", "error": message}


def collect_rows(futures: dict, grid, rows: list, progress, task_timeout: float) -> None:
    """Fill ``rows`` from Dask ``futures`` (future -> point index) as they finish.

    The next result must come within ``task_timeout`` seconds: otherwise every point still
    pending becomes an error row ("no result within … s") and is cancelled, so a stuck
    worker or a scheduler that lost its tasks never makes the sweep wait forever. A point
    whose future raised (a lost worker) is an error row with the exception."""
    from distributed import wait

    pending = set(futures)
    done = 0
    while pending:
        try:
            finished, pending = wait(
                list(pending), timeout=task_timeout, return_when="FIRST_COMPLETED"
            )
        except TimeoutError:
            message = (
                f"TimeoutError: no point finished within --task-timeout {task_timeout:g} s "
                "(a stuck worker, or a scheduler that lost the task); not evaluated"
            )
            for future in pending:
                rows[futures[future]] = _error_row(grid[futures[future]], message)
                with contextlib.suppress(Exception):
                    future.cancel()
            done += len(pending)
            if progress:
                progress(done, len(grid))
            return
        for future in finished:
            index = futures[future]
            try:
                rows[index] = future.result()
            except Exception as exc:  # noqa: BLE001 — a lost worker is an error row too
                rows[index] = _error_row(grid[index], f"{type(exc).__name__}: {exc}")
            done += 1
            if progress:
                progress(done, len(grid))


OBJECTIVES = {
    "balanced": (
        "balanced",
        "balanced objective (ln envelope scale + ln decay rate + ln torque margin "
        "+ ln rate margin)",
    ),
    "envelope": ("largest_envelope_scale", "largest certified envelope (× requested)"),
    "decay": ("decay_margin", "slowest decay rate at E1 (1/s)"),
}
"""``--objective`` name -> (the row column it ranks by, its label)."""

BALANCED_WEIGHTS = {"envelope": 1.0, "decay": 1.0, "torque": 1.0, "sampled": 1.0}
"""Weights of the balanced objective's terms (see :func:`objective_terms`)."""
ENVELOPE_SCALE_CAP = 1e6
"""Envelope scales above this (and the infinite scale of a global region) count as this."""


def objective_terms(row: dict[str, Any]) -> dict[str, float | None]:
    r"""The terms of the balanced objective for one sweep row, each a natural logarithm:

    .. math::

        J = w_e \ln \min(s, 10^6) + w_d \ln \sigma + w_\tau \ln (1 - \tau_{peak})
            + w_T \ln (1 - f_{min} / f)

    with ``s`` the largest certified envelope scale, ``σ`` the certified decay rate (1/s),
    ``τ_peak`` the simulated peak of ``|τ_i| / limit_i``, ``f`` the control rate and
    ``f_min`` the lowest rate at which the sampled loop is stable. A logarithm makes each term
    scale-free: the same relative change counts the same in every term, so a 0.4 % larger
    envelope cannot buy a torque margin halved (ln 0.5 = -0.69 against ln 1.004 = 0.004).

    A term is ``None`` where its figure does not exist: no simulation (or no effort limits)
    for the torque term, no control rate for the sampled term, no envelope or decay
    certificate. A margin at or below zero gives ``-inf``."""

    def log(value: Any, cap: float = math.inf) -> float | None:
        if value is None:
            return None
        value = float(value)
        if math.isnan(value):
            return None
        return math.log(min(value, cap)) if value > 0 else -math.inf

    return {
        "envelope": log(row.get("largest_envelope_scale"), ENVELOPE_SCALE_CAP),
        "decay": log(row.get("certified_decay_rate")),
        "torque": log(row.get("torque_margin")),
        "sampled": log(row.get("rate_margin")),
    }


def balanced_score(row: dict[str, Any], weights: dict[str, float] | None = None) -> float | None:
    """The balanced objective ``J`` of :func:`objective_terms` (terms that are ``None`` are
    left out); ``None`` when no term exists."""
    weights = check_weights(weights)
    terms = [
        weights[name] * value
        for name, value in objective_terms(row).items()
        if value is not None and weights[name] != 0
    ]
    score = math.fsum(terms) if terms else None
    return None if score is None or math.isnan(score) else score


def check_weights(weights: dict[str, float] | None) -> dict[str, float]:
    """``weights`` over :data:`BALANCED_WEIGHTS`' terms (missing ones keep their default)."""
    if weights is None:
        return BALANCED_WEIGHTS
    if not isinstance(weights, dict):
        raise ConfigError(
            f"expected a mapping of {sorted(BALANCED_WEIGHTS)}, found {clip(repr(weights))}",
            key="weights",
        )
    merged = dict(BALANCED_WEIGHTS)
    for name, value in weights.items():
        if name not in BALANCED_WEIGHTS:
            raise ConfigError(
                f"unknown term {quote(str(name))}; expected one of {sorted(BALANCED_WEIGHTS)}",
                key="weights",
            )
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float))
            or not math.isfinite(value)
            or value < 0
        ):
            raise ConfigError(
                f"expected a finite number >= 0, found {clip(repr(value))}",
                key=f"weights.{name}",
            )
        merged[name] = float(value)
    return merged


def _ranking(objective: str) -> Callable[[dict[str, Any]], tuple]:
    column = OBJECTIVES[objective][0]

    def rank(row):
        # A global region (a position task) makes every envelope scale infinite: the
        # certified decay rate then breaks the tie.
        rate = row.get("certified_decay_rate")
        tie = float(rate) if rate is not None else -math.inf
        if objective == "balanced":
            # A measured torque margin ranks above none: leaving the term out would count
            # an unmeasured point as having the full margin.
            return (row.get("torque_margin") is not None, float(row[column]), tie)
        return (float(row[column]), tie)

    return rank


DEFAULT_TIE_TOLERANCE = 1e-3
"""``tune --tie-tolerance``: a grid point replaces the current gains only when it beats them
by more than this, relative (0.1 %; see :func:`relative_improvement`)."""
MAX_TIE_TOLERANCE = 1.0


def check_tie_tolerance(tolerance: Any) -> float:
    """``--tie-tolerance``: a finite number from 0 to :data:`MAX_TIE_TOLERANCE` (relative)."""
    if (
        isinstance(tolerance, bool)
        or not isinstance(tolerance, (int, float))
        or not math.isfinite(tolerance)
        or not 0 <= tolerance <= MAX_TIE_TOLERANCE
    ):
        raise ConfigError(
            f"expected a relative tolerance from 0 to {MAX_TIE_TOLERANCE:g} (0.001 is 0.1 %), "
            f"found {clip(repr(tolerance))}",
            key="--tie-tolerance",
        )
    return float(tolerance)


def relative_improvement(
    objective: str, candidate: dict[str, Any], incumbent: dict[str, Any]
) -> float:
    """How much better ``candidate`` is than ``incumbent`` by ``objective``, relative: the
    change of the quantity the objective ranks over the incumbent's.

    ``envelope`` and ``decay`` rank a positive figure ``x``: ``(x_c - x_i) / |x_i|``.
    ``balanced`` ranks ``J = ln P``, the logarithm of the product ``P`` of its factors
    (:func:`objective_terms`), so its relative change is that of ``P``:
    ``P_c / P_i - 1 = e^(J_c - J_i) - 1``. Equal figures (two infinite envelopes included)
    give 0; a negative value means the candidate is worse."""
    column = OBJECTIVES[objective][0]
    new, old = float(candidate[column]), float(incumbent[column])
    if new == old:
        return 0.0
    if objective == "balanced":
        difference = new - old
        return math.inf if difference > 700 else math.expm1(difference)
    if math.isinf(old) or old == 0:
        return math.inf if new > old else -math.inf
    return (new - old) / abs(old)


def _rate_improvement(candidate: dict[str, Any], incumbent: dict[str, Any]) -> float:
    """Relative improvement of the certified decay rate (the rankings' tie break)."""
    new, old = candidate.get("certified_decay_rate"), incumbent.get("certified_decay_rate")
    if new is None or old is None or not (math.isfinite(new) and math.isfinite(old)) \
            or old == 0:
        return 0.0
    return (float(new) - float(old)) / abs(float(old))


def _same_point(config: GateConfig, point: dict[str, float]) -> bool:
    """Whether the grid ``point`` is the configuration ``config`` already has (a gain equal
    to ``value × I``, the control rate equal)."""
    moved = _apply(config, point)
    for key in point:
        section, _, name = key.partition(".")
        if section == "gains":
            if not np.array_equal(np.asarray(moved.gains[name]), np.asarray(config.gains[name])):
                return False
        elif moved.requirements != config.requirements:
            return False
    return True


def edge_axes(point: dict[str, Any], axes: list[GridAxis]) -> list[tuple[str, float, str]]:
    """The axes on whose edge ``point`` lies: ``(key, value, "lowest" or "highest")`` for each
    axis of two or more values where ``point`` takes the axis's smallest or largest value. An
    optimum there may lie beyond the grid."""
    edges = []
    for axis in axes:
        if len(axis.values) < 2 or axis.key not in point:
            continue
        value = float(point[axis.key])
        if value == min(axis.values):
            edges.append((axis.key, value, "lowest"))
        elif value == max(axis.values):
            edges.append((axis.key, value, "highest"))
    return edges


def tune(
    file: str | Path,
    axes: list[GridAxis],
    objective: str = "balanced",
    weights: dict[str, float] | None = None,
    tie_tolerance: float = DEFAULT_TIE_TOLERANCE,
    **sweep_options,
):
    """Best grid point by ``objective`` among the points whose every check passes: the
    sweep table and the best row (``None`` when no point passes and neither do the current
    gains).

    ``balanced`` (the default) ranks by :func:`balanced_score` with ``weights``; ``envelope``
    by the largest certified envelope, ``decay`` by the decay margin at E1; ties go to the
    larger certified decay rate.

    The current gains (the incumbent) are kept unless a point beats them by more than
    ``tie_tolerance``, relative (:func:`relative_improvement`): a point that is better by
    noise does not move the gains. The incumbent is the grid point equal to the file's gains
    when there is one, else the file evaluated as it is (``table.incumbent``; not a row).

    The returned row gains ``objective`` (its name), ``objective_terms``
    (:func:`objective_terms`, weighted), ``kept_incumbent`` (the current gains won),
    ``grid_best`` (the best grid point's row, with ``edges``: :func:`edge_axes`),
    ``improvement`` (the grid best's over the incumbent, or None) and ``tie_tolerance``."""
    if objective not in OBJECTIVES:
        raise ConfigError(
            f"expected one of {sorted(OBJECTIVES)}, found {quote(str(objective))}",
            key="--objective",
        )
    weights = check_weights(weights)
    tie_tolerance = check_tie_tolerance(tie_tolerance)
    table = run_sweep(file, axes, **sweep_options)
    path = Path(file)
    text = read_config_text(path)
    config = parse_config(text, str(path), path.parent)
    keys = [axis.key for axis in axes]
    incumbent = next(
        (
            row
            for row in table.rows
            if row["verdict"] != "error" and _same_point(config, {k: row[k] for k in keys})
        ),
        None,
    )
    if incumbent is None:
        simulate = bool(sweep_options.get("simulate", False))
        incumbent = evaluate_point(
            text, str(path), str(path.parent.resolve()), {}, simulate,
            int(sweep_options.get("samples", 0)), sweep_options.get("falsify_runs"),
        )  # fmt: skip
        if incumbent["verdict"] == "error":
            incumbent = None
    table.incumbent = incumbent
    if weights is not BALANCED_WEIGHTS:
        for row in [*table.rows, *([incumbent] if incumbent is not None else [])]:
            if row["verdict"] != "error":
                row["balanced"] = balanced_score(row, weights)
    best = best_row(
        table.rows, objective, weights, incumbent=incumbent, tie_tolerance=tie_tolerance
    )
    if best is not None:
        best["grid_best"] = None if best["grid_best"] is None else {
            **best["grid_best"], "edges": edge_axes(best["grid_best"], axes)
        }  # fmt: skip
    return table, best


def _passes(row: dict[str, Any] | None, column: str) -> bool:
    return (
        row is not None
        and row["verdict"] == "pass"
        and row.get(column) is not None
        and not math.isnan(float(row[column]))
    )


def best_row(
    rows: list[dict[str, Any]],
    objective: str = "balanced",
    weights: dict[str, float] | None = None,
    *,
    incumbent: dict[str, Any] | None = None,
    tie_tolerance: float = 0.0,
) -> dict[str, Any] | None:
    """A copy of the best of ``rows`` whose verdict is ``pass`` by ``objective`` (see
    :func:`tune`), with ``objective`` and ``objective_terms``; ``None`` if none passes.

    ``incumbent`` (the current gains' row): returned instead (``kept_incumbent`` True) when
    it passes and the best row beats it by at most ``tie_tolerance``, relative
    (:func:`relative_improvement`; for ``balanced``, a best row that has a measured torque
    margin where the incumbent has none beats it in any case)."""
    if objective not in OBJECTIVES:
        raise ConfigError(
            f"expected one of {sorted(OBJECTIVES)}, found {quote(str(objective))}",
            key="--objective",
        )
    weights = check_weights(weights)
    tie_tolerance = check_tie_tolerance(tie_tolerance)
    column = OBJECTIVES[objective][0]
    passing = [r for r in rows if _passes(r, column)]
    rank = _ranking(objective)
    grid_best = dict(max(passing, key=rank)) if passing else None
    chosen, improvement = grid_best, None
    if _passes(incumbent, column):
        if grid_best is None:
            chosen = incumbent
        else:
            improvement = relative_improvement(objective, grid_best, incumbent)
            same_class = objective != "balanced" or rank(grid_best)[0] == rank(incumbent)[0]
            # Equal figures (two global envelopes): the certified rate, the ranking's tie
            # break, decides, with the same tolerance.
            secondary = _rate_improvement(grid_best, incumbent) if improvement == 0 else 0.0
            if same_class and improvement <= tie_tolerance and secondary <= tie_tolerance:
                chosen = incumbent
    if chosen is None:
        return None
    best = dict(chosen)
    best["objective"] = objective
    best["objective_terms"] = {
        name: None if value is None else (weights[name] * value if weights[name] else 0.0)
        for name, value in objective_terms(best).items()
    }
    best["kept_incumbent"] = chosen is incumbent
    best["grid_best"] = grid_best
    best["improvement"] = improvement
    best["tie_tolerance"] = tie_tolerance
    return best


@dataclass
class _Node:
    """One YAML value as the text writes it: its kind, its character span ``[start, end)``
    (an anchor and a tag included), and its children."""

    kind: str  # "scalar", "alias", "seq" or "map"
    start: int
    end: int
    column: int
    anchor: str | None = None
    flow: bool = False
    value: str | None = None  # a scalar's value, an alias's anchor name
    items: list = None  # type: ignore[assignment]  # seq: [_Node]; map: [(key, value)]
    target: _Node | None = None  # an alias's anchored node

    @property
    def content_end(self) -> int:
        """Where the text of a block collection's last item ends (its end mark lies at the
        next token)."""
        if self.kind in ("scalar", "alias") or self.flow or not self.items:
            return self.end
        last = self.items[-1]
        return (last[1] if self.kind == "map" else last).content_end


def _node_tree(text: str) -> _Node | None:
    """The document's values with their spans, from ruamel.yaml's round-trip parser (its
    event marks), aliases linked to the node they name."""
    from ruamel.yaml import YAML
    from ruamel.yaml.events import (
        AliasEvent,
        MappingEndEvent,
        MappingStartEvent,
        ScalarEvent,
        SequenceEndEvent,
        SequenceStartEvent,
    )

    events = iter(YAML(typ="rt").parse(text))
    anchors: dict[str, _Node] = {}

    def build(event) -> _Node:
        mark = event.start_mark
        if isinstance(event, AliasEvent):
            return _Node(
                "alias", mark.index, event.end_mark.index, mark.column, value=event.anchor,
                target=anchors.get(event.anchor),
            )
        if isinstance(event, ScalarEvent):
            node = _Node(
                "scalar", mark.index, event.end_mark.index, mark.column, event.anchor,
                value=event.value,
            )
        elif isinstance(event, (SequenceStartEvent, MappingStartEvent)):
            mapping = isinstance(event, MappingStartEvent)
            closing = MappingEndEvent if mapping else SequenceEndEvent
            items: list = []
            while not isinstance(following := next(events), closing):
                child = build(following)
                items.append((child, build(next(events))) if mapping else child)
            node = _Node(
                "map" if mapping else "seq", mark.index, following.end_mark.index,
                mark.column, event.anchor, bool(event.flow_style), items=items,
            )
        else:
            raise AssertionError(type(event).__name__)
        if node.anchor is not None:
            anchors[node.anchor] = node
        return node

    for event in events:
        if isinstance(event, (ScalarEvent, SequenceStartEvent, MappingStartEvent, AliasEvent)):
            return build(event)
    return None


def _walk(node: _Node):
    yield node
    if node.kind == "seq":
        for item in node.items:
            yield from _walk(item)
    elif node.kind == "map":
        for key, value in node.items:
            yield from _walk(key)
            yield from _walk(value)


def _number_text(value: float) -> str:
    """``value`` as a YAML 1.1 float (PyYAML reads ``1e-05`` as text; ``1.0e-05`` is a
    float)."""
    text = repr(float(value))
    if "e" in text and "." not in text.partition("e")[0]:
        mantissa, _, exponent = text.partition("e")
        text = f"{mantissa}.0e{exponent}"
    return text


def _flow_text(matrix: np.ndarray | float) -> str:
    if np.ndim(matrix) == 0:
        return _number_text(float(matrix))
    return "[" + ", ".join(_flow_text(row) for row in matrix) + "]"


class _TunedText:
    """Replacements in a gains.yaml text at the spans of the tuned values; every other
    character stays as it was."""

    def __init__(self, text: str):
        self.text = text
        self.root = _node_tree(text)
        if self.root is None or self.root.kind != "map":
            raise ConfigError("expected a mapping at the top of the file", key="tune")
        self.edits: list[tuple[int, int, str]] = []
        self.replaced: list[_Node] = []  # nodes whose own text is replaced
        self.newline = _newline(text)

    @staticmethod
    def lookup(mapping: _Node, name: str) -> _Node | None:
        """The value written under ``name`` in ``mapping`` itself (not through a merge)."""
        for key, value in mapping.items:
            if key.kind == "scalar" and key.value == name:
                return value
        return None

    def section(self, name: str, key: str) -> _Node | None:
        node = self.lookup(self.root, name)
        if node is not None and node.kind != "map":
            raise ConfigError(
                f"expected the {name} mapping written in place, found "
                f"{'an alias' if node.kind == 'alias' else 'a ' + node.kind}; tune changes "
                f"values in place, so write {name}: as a mapping",
                key=key,
            )
        return node

    def replace(self, node: _Node, text: str) -> None:
        """``node``'s text becomes ``text`` (its anchor kept, unless other values use it)."""
        if node.anchor is not None:
            text = f"&{node.anchor} {text}"
        self.edits.append((node.start, node.end, text))
        self.replaced.append(node)

    def set_value(self, node: _Node, matrix: np.ndarray | float, key: str) -> None:
        """Write ``matrix`` over ``node`` keeping its form: a number stays a number, a list a
        list (the diagonal), nested lists nested lists."""
        if node.kind == "alias":  # the anchor stays where it is, for the values that use it
            self.edits.append((node.start, node.end, _flow_text(matrix)))
            return
        if node.kind == "scalar":
            value = float(matrix) if np.ndim(matrix) == 0 else float(matrix[0][0])
            self.replace(node, _number_text(value))
            return
        if node.kind != "seq" or np.ndim(matrix) == 0:
            raise ConfigError(
                f"expected a number or a list to tune, found a {node.kind}", key=key
            )
        rows = np.diag(matrix) if np.ndim(matrix) == 2 and not any(
            item.kind == "seq" or (item.kind == "alias" and item.target is not None
                                   and item.target.kind == "seq")
            for item in node.items
        ) else matrix
        if len(node.items) != len(rows):
            raise ConfigError(
                f"expected {len(rows)} items, found {len(node.items)}", key=key
            )
        for item, row in zip(node.items, rows, strict=True):
            self.set_value(item, row, key)
        if node.anchor is not None:
            self.replaced.append(node)

    def insert(self, mapping: _Node, name: str, text: str) -> None:
        """A new ``name: text`` pair at the end of ``mapping``."""
        if mapping.flow:
            before = self.text[mapping.start : mapping.end - 1].rstrip()
            separator = ", " if mapping.items and not before.endswith(",") else " "
            self.edits.append((mapping.end - 1, mapping.end - 1, f"{separator}{name}: {text}"))
            return
        column = mapping.items[0][0].column if mapping.items else mapping.column
        line_end = self.text.find("\n", mapping.content_end)
        if line_end < 0:
            line_end = len(self.text)
        elif line_end > 0 and self.text[line_end - 1] == "\r":
            line_end -= 1  # before the CRLF: the new line ends as the file's lines do
        self.edits.append((line_end, line_end, f"{self.newline}{' ' * column}{name}: {text}"))

    def carry_anchors(self) -> None:
        """An anchor on a replaced value moves, with the value as first written, to the
        first alias that still uses it, so values outside the tuned keys keep theirs."""
        edited = [(start, end) for start, end, _ in self.edits]
        for node in self.replaced:
            users = [
                alias
                for alias in _walk(self.root)
                if alias.kind == "alias"
                and alias.target is node
                and not any(start <= alias.start < end for start, end in edited)
            ]
            if not users:
                continue
            if node.kind == "seq" and not node.flow:
                raise ConfigError(
                    f"the tuned value carries the anchor &{node.anchor}, which other values "
                    "use; write it as a flow list ([a, b, c]) or give those values directly",
                    key="tune",
                )
            first = min(users, key=lambda alias: alias.start)
            self.edits.append((first.start, first.end, self.text[node.start : node.end]))
            self.edits = [
                (start, end, replacement.removeprefix(f"&{node.anchor} "))
                if start == node.start and end == node.end
                else (start, end, replacement)
                for start, end, replacement in self.edits
            ]
            if node.kind == "seq":  # a flow list: drop its anchor in place
                anchor_end = node.start + len(f"&{node.anchor}")
                while self.text[anchor_end] in " \t":
                    anchor_end += 1
                self.edits.append((node.start, anchor_end, ""))

    def result(self) -> str:
        spans = sorted(self.edits, key=lambda edit: (edit[0], edit[1]))
        for (_, end, _), (start, _, _) in itertools.pairwise(spans):
            if start < end:
                raise AssertionError("tuned edits overlap")
        parts, position = [], 0
        for start, end, replacement in spans:
            parts += [self.text[position:start], replacement]
            position = end
        return "".join(parts) + self.text[position:]


def tuned_yaml_text(
    text: str,
    file: str | Path,
    best: dict[str, Any],
    keys: list[str],
    *,
    output: str | Path | None = None,
    byte_order_mark: bool = False,
) -> str:
    """The gains.yaml ``text`` (read from ``file``) with the tuned values of ``best``, every
    other character as it was: comments, key order, layout, anchors and untouched values.

    The spans come from ruamel.yaml's round-trip parser; only the tuned values' text is
    replaced. A tuned gain is written as the sweep evaluated it, ``value × I``, in the form
    the file gave: a number stays a number, a list (a diagonal) becomes a list of ``value``,
    nested lists ``value`` on the diagonal and ``0.0`` off it. A tuned value that was an
    alias becomes the number (the anchor stays for its other users); an anchored value that
    other values use keeps its anchor and old value at its first other use. A key the file
    leaves out (or takes from a merge, ``<<``) is added to its mapping as a number.

    A relative URDF path in ``arm`` is rewritten to stay right from ``output``'s folder
    (absolute when ``output`` is not given); it is left alone when ``output`` sits beside
    ``file``. A header comment names the source and the tuned values; a header a previous
    ``tune`` wrote is replaced, not kept (a second run on its own output stays one header,
    with the values it wrote). The file's line endings (LF or CRLF) are kept for the lines
    written, and ``byte_order_mark`` (the file started with a UTF-8 one, which
    :func:`~qverify.safe_io.decode_utf8` drops) puts it back in front."""
    text = _without_tune_header(text.removeprefix("\ufeff"))
    newline = _newline(text)
    tuned = _TunedText(text)
    for key in keys:
        section, _, name = key.partition(".")
        value = float(best[key])
        mapping = tuned.section(section, key)
        if mapping is None:
            tuned.insert(tuned.root, section, "{" + f"{name}: {_number_text(value)}" + "}")
            continue
        node = tuned.lookup(mapping, name)
        if node is None:
            tuned.insert(mapping, name, _number_text(value))
            continue
        target = node.target if node.kind == "alias" else node
        if target is None:
            raise ConfigError(f"the alias *{node.value} names no anchor", key=key)
        size = _written_size(target)
        tuned.set_value(node, value if size == 0 else value * np.eye(size), key)
    arm, path = tuned.lookup(tuned.root, "arm"), None
    if arm is not None and arm.kind == "scalar":
        path = _arm_path(arm.value or "", Path(file), output)
        if path is not None:
            tuned.replace(arm, json.dumps(path))
    tuned.carry_anchors()
    result = tuned.result()
    _check_tuned(text, result, {key: float(best[key]) for key in keys}, arm_changed=path)
    name = "".join(c if c.isprintable() else "?" for c in clip(Path(file).name, 120))
    values = ", ".join(f"{key} = {_number_text(float(best[key]))}" for key in keys)
    objective = best.get("objective")
    by = f" (objective {objective})" if isinstance(objective, str) else ""
    header = (
        f"{TUNE_HEADER[0]}{name}{by}.{newline}"
        f"{TUNE_HEADER[1]}{clip(values, 300)}; "
        + ("arm: the URDF path, rewritten for the new folder; " if path is not None else "")
        + f"nothing else changed.{newline}"
    )
    return ("\ufeff" if byte_order_mark else "") + header + result


TUNE_HEADER = ("# Tuned by `qverify tune` from ", "# Tuned values: ")
"""The starts of the two comment lines ``tune`` writes on top of a tuned file."""


def _newline(text: str) -> str:
    """The file's line ending: CRLF when its first line ends so, LF otherwise."""
    first = text.find("\n")
    return "\r\n" if first > 0 and text[first - 1] == "\r" else "\n"


def _without_tune_header(text: str) -> str:
    """``text`` without the two header lines a previous ``tune`` wrote on top (if any)."""
    first = text.find("\n")
    second = text.find("\n", first + 1) if first >= 0 else -1
    if (
        second >= 0
        and text.startswith(TUNE_HEADER[0])
        and text[first + 1 :].startswith(TUNE_HEADER[1])
    ):
        return text[second + 1 :]
    return text


def _check_tuned(before_text: str, after_text: str, expected: dict[str, float], arm_changed):
    """The edited text, read as ``parse_config`` reads YAML, holds the tuned values and
    every other value as before (an internal error otherwise)."""
    import yaml

    before, after = yaml.safe_load(before_text), yaml.safe_load(after_text)
    for key, value in expected.items():
        section, _, name = key.partition(".")
        found = np.array(after[section].pop(name), dtype=float)
        (before.get(section) or {}).pop(name, None)
        want = value * np.eye(len(found)) if found.ndim == 2 else np.full(found.shape, value)
        if not np.array_equal(found, want):
            raise AssertionError(f"tuned {key}: wrote {found.tolist()}, meant {value}")
        if section not in before and not after[section]:
            del after[section]  # the section the tuning added
    if arm_changed is not None:
        before.pop("arm"), after.pop("arm")
    if before != after:
        raise AssertionError("tuning changed a value outside the tuned keys")


def _written_size(node: _Node) -> int:
    """0 for a number, else the number of rows the file writes."""
    if node.kind == "seq":
        return len(node.items)
    return 0


def _arm_path(arm: str, file: Path, output: str | Path | None) -> str | None:
    """The URDF path to write so that the tuned file finds the arm, or ``None`` to keep it."""
    if not arm.lower().endswith(".urdf") or Path(arm).is_absolute():
        return None
    absolute = (file.parent / arm).resolve()
    if output is None:
        return str(absolute)
    folder = Path(output).resolve().parent
    if folder == file.parent.resolve():
        return None
    try:
        return os.path.relpath(absolute, folder)
    except ValueError:  # another drive
        return str(absolute)


def write_tuned_yaml(
    file: str | Path, best: dict[str, Any], keys: list[str], output: str | Path
) -> Path:
    """A copy of ``file`` with the tuned values (:func:`tuned_yaml_text`), written
    atomically; ``output`` may not be ``file`` itself (:class:`~qverify.safe_io.OutputError`)."""
    from qverify.safe_io import OutputPlan

    output = OutputPlan([file]).add(output, "output")
    text = tuned_yaml_text(read_config_text(file), file, best, keys, output=output)
    atomic_write_text(output, text)
    return output
