"""``gains.yaml``: reading, validation with line numbers, and the typed configuration.

Every problem in the file becomes one :class:`ConfigError` naming the file, the line, the key
path (``trajectory.waypoints[1].duration``), what was expected and what was found (a value is
echoed cut to :data:`~qverify.safe_io.MESSAGE_VALUE_CHARS` characters); an unknown key gets a
"did you mean" when a known key is close. Every independent problem of a file is found in one
reading and raised together as :class:`ConfigErrors` (whose key, line and message are the
first problem's); a problem that makes later checks meaningless (not a mapping, a wrong arm)
skips those checks only. Nothing half-runs: the whole file is validated before any check
starts. Every field (its key, kind, range in :data:`LIMITS`, allowed values, default and
description) and every gain is declared once, in :mod:`qverify.config_fields`; this module
validates against those declarations (:data:`KEYS` is their view), and the JSON Schema
published with the package (:func:`schema_path`) is generated from them alone
(``python -m qverify.schema.generate``; a test holds the file to its output). The keys are
documented in ``docs/gains_yaml.md``; the limits below in ``docs/cli.md``.

Bounded work on hostile input: the file is at most
:data:`~qverify.safe_io.MAX_GAINS_FILE_BYTES` of UTF-8; YAML nests at most
:data:`MAX_YAML_DEPTH` levels and expands (aliases and merge keys counted each time they are
used) to at most :data:`MAX_YAML_NODES` nodes, so an alias bomb is refused before it is built;
every number must lie in the physical range of :data:`LIMITS` before any check runs (a number
that would overflow later is invalid input, exit code 2). A gain's entries are only bounded in
magnitude: a well-formed gain that is not symmetric positive definite is the ``gains_valid``
check's failure (exit code 1), not invalid input.

YAML 1.1, which PyYAML reads, takes ``4e1`` and ``1e308`` for text (a float needs a ``.`` and
a signed exponent: ``4.0e+1``); the message says so. Merge keys (``<<: *defaults``) are
supported, and keys given next to a merge override the merged ones.

Quaternions are wxyz. Orientations may be given as ``{wxyz: [...]}``, ``{axis_angle_deg:
[ux, uy, uz, angle]}`` or ``{rpy_deg: [roll, pitch, yaw]}`` (URDF convention, base frame);
``delta_orientation`` rotates about the end-effector's own axes (``xi ⊗ delta``) and
``delta_position`` moves in the base frame.
"""

from __future__ import annotations

import difflib
import math
import os
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from dataclasses import field as dataclass_field
from dataclasses import fields as dataclass_fields
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from qverify.config_fields import (
    DEFAULT_HYSTERESIS,
    DEFAULT_SIMULATION_RUNS,
    GAINS,
    ITEMS,
    KEYS,
    LIMITS,
    MAX_SIMULATION_RUNS,
    MAX_TRAJECTORY_S,
    MAX_WAYPOINTS,
    NO_DEFAULT,
    SECTIONS,
    SELF_MOTION_GAIN,
    UNIT_NORM_TOLERANCE,
    URDF_PATTERN,
    Range,
    exponent_text,
    field,
    section_of,
    task_rows,
    tasks_for_joints,
)
from qverify.errors import QverifyError
from qverify.safe_io import (
    MAX_GAINS_FILE_BYTES,
    InputFileError,
    clip,
    name_list,
    quote,
    read_text_file,
)

__all__ = [
    "DEFAULT_HYSTERESIS",
    "DEFAULT_SIMULATION_RUNS",
    "MAX_SIMULATION_RUNS",
    "MAX_TRAJECTORY_S",
    "MAX_WAYPOINTS",
    "ConfigError",
    "ConfigErrors",
    "GateConfig",
    "KEYS",
    "LIMITS",
    "Range",
    "Requirements",
    "apply_overrides",
    "check_simulation_budget",
    "load_config",
    "parse_config",
    "schema_path",
]


class ConfigError(QverifyError, ValueError):
    """An invalid ``gains.yaml``: one message naming the file, line and key.

    ``expected`` and ``found`` repeat, when known, the two halves of the message ("expected
    a number in [0.001, 600] s", "-2.0") for machine-readable output (:meth:`as_json`).
    """

    def __init__(
        self,
        message: str,
        key: str = "",
        line: int | None = None,
        file: str = "",
        *,
        expected: str | None = None,
        found: str | None = None,
    ):
        self.key, self.line, self.file, self.detail = key, line, file, message
        self.expected, self.found = expected, found
        where = file
        if line is not None:
            where = f"{where}:{line}" if where else f"line {line}"
        prefix = f"{where}: " if where else ""
        super().__init__(f"{prefix}{key + ': ' if key else ''}{message}")

    @property
    def errors(self) -> list[ConfigError]:
        """Every problem found: this one alone (see :class:`ConfigErrors`)."""
        return [self]

    def as_json(self) -> dict[str, Any]:
        return {
            "file": self.file,
            "line": self.line,
            "key": self.key,
            "message": self.detail,
            "expected": self.expected,
            "found": self.found,
        }


class ConfigErrors(ConfigError):
    """Every independent problem of one ``gains.yaml``, found in one reading.

    It is the first error (its ``key``, ``line``, ``file`` and message), and carries all of
    them in ``errors``, in the order the file is checked; ``str()`` has one line per error.
    """

    def __init__(self, errors: list[ConfigError]):
        if not errors:
            raise ValueError("ConfigErrors needs at least one error")
        first = errors[0]
        super().__init__(
            first.detail,
            first.key,
            first.line,
            first.file,
            expected=first.expected,
            found=first.found,
        )
        self._errors = list(errors)
        self.args = ("\n".join(str(error) for error in errors),)

    @property
    def errors(self) -> list[ConfigError]:
        return list(self._errors)

    def __reduce__(self):  # pickled whole (a Dask worker's error reaches the client)
        return (ConfigErrors, (self._errors,))


# ------------------------------------------------------------------ the declarations

SECOND_ORDER_GAINS = tuple(name for name, gain in GAINS.items() if gain.limit == "gain_squared")


def gain_range(name: str) -> Range:
    """The range of each entry of gain ``name``."""
    return GAINS[name].range


MAX_SIMULATED_STEPS = 2_000_000
"""Control steps of one Drake run (rate × simulated time): about ten minutes of computing."""
MAX_CHAIN_JOINTS = 32
MAX_YAML_DEPTH = 20
MAX_YAML_NODES = 5_000
MAX_NUMBER_CHARS = 100  # longer integer literals are refused before int() converts them


# -------------------------------------------------------------- YAML with line numbers


class _Mapping(dict):
    lines: dict


class _Sequence(list):
    lines: list


class _LongNumber(str):
    """An integer literal too long to convert (kept as text, reported by the reader)."""


class _LineLoader(yaml.SafeLoader):
    """SafeLoader with line numbers, merge keys, and bounds on nesting and alias expansion."""

    def __init__(self, stream):
        super().__init__(stream)
        self._depth = 0
        self._nodes = 0
        self.merged_pairs: dict[int, int] = {}  # id(mapping node) -> pairs its merges gave

    def flatten_mapping(self, node):
        if id(node) in self.merged_pairs:
            return
        own = sum(1 for key_node, _ in node.value if key_node.tag != "tag:yaml.org,2002:merge")
        super().flatten_mapping(node)  # recursive calls come back here
        self.merged_pairs[id(node)] = len(node.value) - own

    def compose_node(self, parent, index):
        self._depth += 1
        self._nodes += 1
        try:
            if self._depth > MAX_YAML_DEPTH:
                mark = self.peek_event().start_mark
                raise ConfigError(
                    f"the YAML nests deeper than {MAX_YAML_DEPTH} levels; a gains.yaml needs "
                    "about 6",
                    line=mark.line + 1,
                )
            if self._nodes > MAX_YAML_NODES:  # stop reading now, not after the whole file
                mark = self.peek_event().start_mark
                raise ConfigError(
                    f"the YAML holds more than {MAX_YAML_NODES} values; a gains.yaml holds "
                    "about a hundred",
                    line=mark.line + 1,
                )
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def compose_document(self):
        node = super().compose_document()
        _check_expansion(node)
        return node

    def construct_object(self, node, deep=False):
        """PyYAML's constructors raise ValueError, KeyError, ... for a value that does not
        fit its explicit tag (``!!int abc``, ``!!bool maybe``): one message with the line."""
        try:
            return super().construct_object(node, deep)
        except (ConfigError, yaml.YAMLError):
            raise
        except (ValueError, TypeError, KeyError, AttributeError, IndexError, OverflowError):
            raise _tag_error(node) from None


def _tag_error(node: yaml.Node) -> ConfigError:
    tag = str(node.tag)
    shown = tag.replace("tag:yaml.org,2002:", "!!") if tag.startswith("tag:yaml.org") else tag
    what = quote(node.value) if isinstance(node, yaml.ScalarNode) else "this value"
    return ConfigError(
        f"invalid YAML: cannot read {what} as its tag {quote(shown)} says",
        line=node.start_mark.line + 1,
    )


def _node_children(node: yaml.Node) -> list:
    if isinstance(node, yaml.SequenceNode):
        return node.value
    if isinstance(node, yaml.MappingNode):
        return [item for pair in node.value for item in pair]
    return []


def _check_expansion(root: yaml.Node | None) -> None:
    """Refuse a document that, each alias counted as a copy, has more than MAX_YAML_NODES
    nodes or nests deeper than MAX_YAML_DEPTH.

    Iterative and memoised on the node graph (which aliases share), so a billion-laughs
    document costs its own size, not its expansion; a recursive alias is refused too.
    """
    if root is None:
        return
    sizes: dict[int, tuple[int, int]] = {}  # id(node) -> (expanded nodes, depth)
    on_path: set[int] = set()
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    while stack:
        node, expanded = stack.pop()
        ident = id(node)
        if expanded:
            on_path.discard(ident)
            children = [sizes[id(child)] for child in _node_children(node)]
            total = 1 + sum(size for size, _ in children)
            depth = 1 + max((d for _, d in children), default=0)
            line = node.start_mark.line + 1
            if total > MAX_YAML_NODES:
                raise ConfigError(
                    f"the YAML expands to more than {MAX_YAML_NODES} values (aliases counted "
                    "each time they are used); is it an alias bomb?",
                    line=line,
                )
            if depth > MAX_YAML_DEPTH:
                raise ConfigError(
                    f"with its aliases expanded, the YAML nests deeper than {MAX_YAML_DEPTH} "
                    "levels; a gains.yaml needs about 6",
                    line=line,
                )
            sizes[ident] = (total, depth)
            continue
        if ident in sizes:
            continue
        if ident in on_path:
            raise ConfigError(
                "an alias refers to a node that contains it (a recursive alias)",
                line=node.start_mark.line + 1,
            )
        on_path.add(ident)
        stack.append((node, True))
        stack.extend((child, False) for child in _node_children(node) if id(child) not in sizes)


def _construct_mapping(loader: _LineLoader, node: yaml.MappingNode) -> _Mapping:
    mapping = _Mapping()
    mapping.lines = {"__self__": node.start_mark.line + 1}
    loader.flatten_mapping(node)  # merge keys: merged pairs first, then this mapping's own
    merged = loader.merged_pairs[id(node)]
    from_merge: set[str] = set()  # keys a merge gave, which this mapping's own may override
    for index, (key_node, value_node) in enumerate(node.value):
        line = key_node.start_mark.line + 1
        if not isinstance(key_node, yaml.ScalarNode):
            kind = "a list" if isinstance(key_node, yaml.SequenceNode) else "a mapping"
            raise ConfigError(f"keys must be text, found {kind}", line=line)
        key = loader.construct_object(key_node, deep=True)
        if not isinstance(key, str) or isinstance(key, _LongNumber):
            hint = (
                " (YAML 1.1 reads yes/no/on/off/true/false as true or false: quote the key)"
                if isinstance(key, bool)
                else ""
            )
            raise ConfigError(f"keys must be text, found {_show(key)}{hint}", line=line)
        merging = index < merged
        if key in mapping and not merging and key not in from_merge:
            raise ConfigError("duplicate key", key=clip(key), line=line)
        mapping[key] = loader.construct_object(value_node, deep=True)
        mapping.lines[key] = line
        if merging:
            from_merge.add(key)
        else:
            from_merge.discard(key)
    return mapping


def _construct_sequence(loader: _LineLoader, node: yaml.SequenceNode) -> _Sequence:
    sequence = _Sequence(loader.construct_object(child, deep=True) for child in node.value)
    sequence.lines = [child.start_mark.line + 1 for child in node.value]
    return sequence


def _construct_int(loader: _LineLoader, node: yaml.ScalarNode):
    text = node.value
    if len(text) > MAX_NUMBER_CHARS:
        return _LongNumber(text)
    return loader.construct_yaml_int(node)


_LineLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
_LineLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_SEQUENCE_TAG, _construct_sequence)
_LineLoader.add_constructor("tag:yaml.org,2002:int", _construct_int)

_NUMBER_TEXT = re.compile(r"[-+]?(\d[\d_]*)?(\.\d*)?([eE][-+]?\d+)?")


def _number_hint(value: Any) -> str:
    """A hint for text that was meant as a number (YAML 1.1 floats, decimal commas)."""
    if not isinstance(value, str) or isinstance(value, _LongNumber) or len(value) > 40:
        return ""
    text = value.strip()
    if re.fullmatch(r"[-+]?\d+,\d+", text):
        return f" (a decimal comma? write {text.replace(',', '.')})"
    if not _NUMBER_TEXT.fullmatch(text) or not any(c.isdigit() for c in text):
        return ""
    try:
        number = float(text.replace("_", ""))
    except ValueError:
        return ""
    if not math.isfinite(number):
        return ""
    mantissa, _, exponent = (
        re.split("([eE])", text, maxsplit=1)
        if re.search("[eE]", text)
        else (
            text,
            "",
            "",
        )
    )
    if "." not in mantissa:
        mantissa += ".0"
    elif mantissa.endswith("."):
        mantissa += "0"
    if exponent and exponent[0] not in "+-":
        exponent = "+" + exponent
    written = f"{mantissa}e{exponent}" if exponent else mantissa
    return (
        f" (YAML 1.1 reads {text!r} as text: a float needs a '.' and a signed exponent; "
        f"write {written})"
    )


class _Reader:
    """Typed access to the loaded YAML, raising :class:`ConfigError` with key and line.

    Problems that do not stop the reading of what follows (an unknown key, a missing key, a
    bad entry of a list) are recorded in :attr:`problems`; :meth:`attempt` runs one
    independent part of the file and records its error instead of raising, so that one run
    reports every independent problem of a file.
    """

    def __init__(self, file: str) -> None:
        self.file = file
        self.problems: list[ConfigError] = []

    def error(
        self,
        message: str,
        key: str,
        line: int | None,
        expected: str | None = None,
        found: str | None = None,
    ) -> ConfigError:
        return ConfigError(message, key, line, self.file, expected=expected, found=found)

    def record(self, error: ConfigError) -> None:
        self.problems.extend(error.errors)

    def attempt(self, read: Callable[[], Any], default: Any = None) -> Any:
        """``read()``, or ``default`` with its error recorded."""
        try:
            return read()
        except ConfigError as exc:
            self.record(exc)
            return default

    def failed_since(self, count: int) -> bool:
        return len(self.problems) > count

    def stop_if_failed_since(self, count: int) -> None:
        """Raise the problems recorded after the first ``count`` (taking them back), if any:
        what follows cannot be read without the parts they concern."""
        if len(self.problems) > count:
            errors = self.problems[count:]
            del self.problems[count:]
            raise ConfigErrors(errors)

    def mapping(self, value: Any, key: str, line: int | None, allowed: dict[str, bool]):
        """Check ``value`` is a mapping (raises otherwise) whose keys are in ``allowed``
        (name -> required); every unknown and missing key is recorded."""
        if not isinstance(value, dict):
            raise self.error(
                f"expected a mapping of {sorted(allowed)}, found {_show(value)}",
                key,
                line,
                f"a mapping of {sorted(allowed)}",
                _show(value),
            )
        suggested = set()
        for name in value:
            if name not in allowed:
                close = (
                    difflib.get_close_matches(name, list(allowed), n=1, cutoff=0.6)
                    if len(name) <= 100
                    else []
                )
                suggested.update(close)
                hint = (
                    f"; did you mean {close[0]!r}?"
                    if close
                    else (f"; expected one of {sorted(allowed)}")
                )
                self.record(
                    self.error(
                        f"unknown key {quote(name)}{hint}",
                        _join(key, name),
                        _line(value, name),
                        f"one of {sorted(allowed)}",
                        quote(name),
                    )
                )
        for name, required in allowed.items():
            if required and name not in value and name not in suggested:
                self.record(
                    self.error(
                        f"missing required key {name!r}", key or name, line, f"key {name!r}", "none"
                    )
                )
        return value

    def number(self, value: Any, key: str, line: int | None, limits: Range) -> float:
        """A number within ``limits`` (a YAML int or float; bool and text are refused)."""
        expected = limits.describe()
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            found = f"{_show(value)}{_number_hint(value)}"
            raise self.error(f"expected {expected}, found {found}", key, line, expected, found)
        if isinstance(value, float) and not math.isfinite(value):
            found = f"{_show(value)}, which is not finite"
            raise self.error(f"expected {expected}, found {found}", key, line, expected, found)
        if not limits.contains(value):
            found = _show(value)
            raise self.error(f"expected {expected}, found {found}", key, line, expected, found)
        return float(value)

    def vector(
        self,
        value: Any,
        size: int,
        key: str,
        line: int | None,
        limits: Range | tuple[Range, ...],
    ) -> np.ndarray:
        """A list of ``size`` numbers in ``limits`` (one range, or one per entry); every bad
        entry is reported."""
        ranges = limits if isinstance(limits, tuple) else (limits,) * size
        if not isinstance(value, list) or len(value) != size:
            found = f"a list of {len(value)}" if isinstance(value, list) else _show(value)
            found += _number_hint(value)
            expected = f"a list of {size} numbers"
            raise self.error(f"expected {expected}, found {found}", key, line, expected, found)
        errors = []
        for index, item in enumerate(value):
            try:
                self.number(item, f"{key}[{index}]", _line(value, index) or line, ranges[index])
            except ConfigError as exc:
                errors.append(exc)
        if errors:
            raise ConfigErrors(errors)
        return np.array(value, dtype=float)

    def declared(self, node: dict, path: str, name: str, prefix: str | None = None) -> Any:
        """Key ``name`` of mapping ``node`` read as :data:`SECTIONS` ``[path]`` declares it (a
        number in its range, a choice, a whole number, a list of numbers), or its declared
        default when absent (None without one). ``prefix`` is the mapping's key path when
        it differs from ``path`` (a list index: ``trajectory.waypoints[2]``)."""
        spec = SECTIONS[path].field(name)
        key = _join(path if prefix is None else prefix, name)
        if name not in node:
            return None if spec.default is NO_DEFAULT else spec.default
        value, line = node[name], _line(node, name)
        if spec.kind == "choice":
            return self.choice(value, spec.choices(), key, line)
        if spec.kind == "vector":
            items = spec.item if isinstance(spec.item, tuple) else (spec.item,) * spec.size
            ranges = tuple(ITEMS[item].range for item in items)
            return self.vector(value, len(items), key, line, ranges)
        if spec.kind == "integer":  # 2.0 is one, as for JSON Schema's integer
            low, high = spec.bounds
            if isinstance(value, float) and value.is_integer():
                value = int(value)
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                expected = f"a whole number from {low} to {high}"
                raise self.error(
                    f"expected {expected}, found {_show(value)}", key, line, expected, _show(value)
                )
            return value
        if spec.kind != "number":
            raise TypeError(f"{key}: a {spec.kind} is read by its own code")
        number = self.number(value, key, line, spec.range)
        if spec.whole and number != int(number):
            what = spec.range.bare_unit or "units"
            raise self.error(
                f"expected a whole number of {what}, found {number:g}",
                key,
                line,
                f"a whole number of {what}",
                f"{number:g}",
            )
        return number

    def section(self, node: dict, path: str, name: str) -> dict[str, Any]:
        """The mapping ``node[name]`` (a ``section`` field of ``path``), its keys checked
        and each number or choice read as declared (:meth:`declared`); what could be read,
        every problem recorded. Empty when absent."""
        if name not in node:
            return {}
        inner = section_of(path, name)
        key = _join(path, name)
        mapping = self.attempt(
            lambda: self.mapping(node[name], key, _line(node, name), KEYS[inner]), None
        )
        values: dict[str, Any] = {}
        for each in SECTIONS[inner].fields if mapping is not None else ():
            if each.name in mapping:
                value = self.attempt(lambda each=each: self.declared(mapping, inner, each.name))
                if value is not None:
                    values[each.name] = value
        return values

    def choice(self, value: Any, options: tuple[str, ...], key: str, line: int | None) -> str:
        if not isinstance(value, str) or value not in options:
            close = (
                difflib.get_close_matches(value, list(options), n=1, cutoff=0.6)
                if isinstance(value, str) and len(value) <= 100
                else []
            )
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise self.error(
                f"expected one of {list(options)}, found {_show(value)}{hint}",
                key,
                line,
                f"one of {list(options)}",
                _show(value),
            )
        return value

    def gain(self, value: Any, size: int, key: str, line: int | None) -> np.ndarray:
        """A gain: scalar (× I), list (diagonal) or nested list (full matrix); type, size and
        magnitude only — positive definiteness is the ``gains_valid`` check's job."""
        limits = gain_range(key.rpartition(".")[2])
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return self.number(value, key, line, limits) * np.eye(size)
        if isinstance(value, list) and value and all(isinstance(r, list) for r in value):
            if len(value) != size or any(len(r) != size for r in value):
                lengths = [len(r) for r in value[:12]] + (["…"] if len(value) > 12 else [])
                found = f"{len(value)} rows of lengths {lengths}"
                raise self.error(
                    f"expected a {size}x{size} matrix (nested lists), found {found}",
                    key,
                    line,
                    f"a {size}x{size} matrix (nested lists)",
                    found,
                )
            errors = []
            for i, row in enumerate(value):
                for j, item in enumerate(row):
                    try:
                        self.number(
                            item,
                            f"{key}[{i}][{j}]",
                            _line(row, j) or _line(value, i) or line,
                            limits if i == j else replace(limits, tiny=0.0),
                        )
                    except ConfigError as exc:
                        errors.append(exc)
            if errors:
                raise ConfigErrors(errors)
            return np.array(value, dtype=float)
        if isinstance(value, list):
            return np.diag(self.vector(value, size, key, line, limits))
        expected = f"a number, a list of {size} numbers or a {size}x{size} matrix"
        found = f"{_show(value)}{_number_hint(value)}"
        raise self.error(f"expected {expected}, found {found}", key, line, expected, found)


def _join(prefix: str, name: str | int) -> str:
    if isinstance(name, int):
        return f"{prefix}[{name}]"
    name = clip(name)
    return f"{prefix}.{name}" if prefix else name


def _line(container: Any, key: Any) -> int | None:
    lines = getattr(container, "lines", None)
    if lines is None:
        return None
    if isinstance(lines, dict):
        return lines.get(key)
    return lines[key] if isinstance(key, int) and 0 <= key < len(lines) else None


def _show(value: Any) -> str:
    """What was found, in a few words: never the whole of a large value."""
    if isinstance(value, _LongNumber):
        return f"a number written with {len(value)} characters"
    if isinstance(value, str):
        return f"the text {quote(value)}"
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    if value is None:
        return "nothing (null)"
    if isinstance(value, bool):
        return repr(value)
    if isinstance(value, int):
        digits = len(str(abs(value)))
        return f"an integer with {digits} digits" if digits > 15 else repr(value)
    if isinstance(value, float):
        return repr(value)
    return f"a {type(value).__name__} ({clip(repr(value))})"


# ------------------------------------------------------------------- typed configuration


@dataclass(frozen=True)
class Requirements:
    """``requirements``; the defaults are the declared ones (``qverify.config_fields``)."""

    position_m: float = field("requirements.initial_error.position_m").default
    orientation_deg: float = field("requirements.initial_error.orientation_deg").default
    velocity: float = field("requirements.initial_error.velocity").default
    min_singularity_margin: float = field("requirements.min_singularity_margin").default
    control_rate_hz: float | None = None
    settle_time_s: float | None = None
    tolerance_position_m: float = field("requirements.tolerance.position_m").default
    tolerance_orientation_deg: float = field("requirements.tolerance.orientation_deg").default
    has_initial_error: bool = False
    computation_delay_samples: int = 0  # whole control periods (seconds rounded up)


@dataclass
class GateConfig:
    """A validated ``gains.yaml``."""

    file: str
    arm_name: str
    chain: Any  # qverify.kinematics.SerialChain
    controller: str
    task: str
    lift: str
    hysteresis: float
    gains: dict[str, np.ndarray | float]
    start_q: np.ndarray
    trajectory: Any  # qverify.trajectory.Trajectory
    requirements: Requirements
    payload_scale: float = field("controller_model.payload_scale").default
    simulation_runs: int = DEFAULT_SIMULATION_RUNS
    raw: dict = dataclass_field(default_factory=dict)


TOP_KEYS = KEYS[""]
"""The top-level keys (name -> required); every mapping's are :data:`KEYS`, declared in
:data:`qverify.config_fields.SECTIONS` with the rest of each field (kind, range, choices,
default, description), from which the published JSON Schema is generated."""


def schema_path() -> Path:
    """The JSON Schema of a gains.yaml installed with qverify (draft 2020-12; see
    docs/gains_yaml.md for editors and ``check-jsonschema``)."""
    from importlib import resources

    return Path(str(resources.files("qverify") / "schema" / "gains.schema.json"))


def read_config_text(path: str | Path) -> str:
    """The UTF-8 text of a gains file (bounded size); raises :class:`ConfigError`."""
    try:
        return read_text_file(path, MAX_GAINS_FILE_BYTES, "gains file")
    except InputFileError as exc:
        raise ConfigError(exc.detail, line=exc.line, file=str(path)) from None


def load_config(path: str | Path) -> GateConfig:
    """Read and validate ``path``; raises :class:`ConfigError` on any problem."""
    text = read_config_text(path)
    return parse_config(text, str(path), base=Path(path).parent)


def _reader_error(exc: yaml.reader.ReaderError, text: str) -> tuple[str, int | None]:
    """A character YAML refuses (NUL, a control character), with its line and column."""
    position = getattr(exc, "position", None)
    character = getattr(exc, "character", None)
    code = ord(character) if isinstance(character, str) else character
    name = {0: "a NUL byte (\\0)"}.get(code, f"the control character U+{code or 0:04X}")
    if not isinstance(position, int) or not 0 <= position <= len(text):
        return f"{name} is not allowed in YAML; remove it", None
    line = text.count("\n", 0, position) + 1
    column = position - (text.rfind("\n", 0, position) + 1) + 1
    return f"column {column}: {name} is not allowed in YAML; remove it", line


def parse_config(text: str, file: str = "<string>", base: Path | None = None) -> GateConfig:
    """Validate YAML ``text`` (``file`` names it in messages; ``base`` resolves URDF paths)."""
    if len(text) > MAX_GAINS_FILE_BYTES:
        raise ConfigError(
            f"the text has {len(text)} characters; the limit is {MAX_GAINS_FILE_BYTES}",
            file=file,
        )
    try:
        document = yaml.load(text, Loader=_LineLoader)  # noqa: S506 — SafeLoader subclass
    except ConfigError as exc:
        raise ConfigError(exc.detail, exc.key, exc.line, file) from None
    except yaml.reader.ReaderError as exc:
        message, line = _reader_error(exc, text)
        raise ConfigError(message, line=line, file=file) from None
    except (ValueError, TypeError, KeyError, AttributeError, IndexError, OverflowError) as exc:
        # A tagged value PyYAML fails on outside construct_object (a root !!set, say).
        raise ConfigError(
            f"invalid YAML: a value does not fit its tag ({type(exc).__name__})", file=file
        ) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        problem = clip(getattr(exc, "problem", None) or str(exc), 200)
        context = getattr(exc, "context", None)
        where = f" ({clip(context, 80)})" if context and "merg" in context else ""
        raise ConfigError(
            f"invalid YAML: {problem}{where}",
            line=None if mark is None else mark.line + 1,
            file=file,
        ) from None
    reader = _Reader(file)
    if document is None:
        raise reader.error(
            "the file is empty; expected a mapping with keys "
            f"{sorted(k for k, r in KEYS[''].items() if r)}",
            "",
            1,
        )
    top = reader.mapping(document, "", 1, KEYS[""])
    return _build(reader, top, base or Path("."))


def _build(reader: _Reader, top: dict, base: Path) -> GateConfig:
    """The typed configuration; each independent part of the file is checked even when
    another one is wrong, and every problem is raised at the end in one :class:`ConfigErrors`.
    A problem that makes a later check meaningless skips that check only: without a chain
    (a wrong ``arm``), the gains and the trajectory are not read."""
    from qverify.gains import ALL_GAINS, TASK_GAINS

    chain = reader.attempt(lambda: _chain(reader, top, base)) if "arm" in top else None
    controller = None
    if "controller" in top:
        controller = reader.attempt(lambda: reader.declared(top, "", "controller"))
    task = reader.attempt(lambda: reader.declared(top, "", "task"))
    if task is not None and chain is not None and task not in tasks_for_joints(chain.dof):
        others = " or ".join(f"task: {name}" for name in tasks_for_joints(chain.dof))
        reader.record(
            reader.error(
                f"the {task} task needs {task_rows(task)} joints; arm {quote(chain.name)} has "
                f"{chain.dof}" + (f": use {others}" if others else ""),
                "task",
                _line(top, "task") or _line(top, "arm"),
                f"{task_rows(task)} joints or more",
                f"{chain.dof} joints",
            )
        )
    lift = reader.attempt(lambda: reader.declared(top, "", "orientation_lift"))
    hysteresis = reader.attempt(lambda: reader.declared(top, "", "hysteresis"))

    gains: dict[str, Any] = {}
    if "gains" in top and controller is not None and task is not None:
        gains_node = top["gains"]
        required = TASK_GAINS[(controller, task)]
        known = {k: k in required for k in ALL_GAINS[controller]}
        accepted = dict(known)
        if controller == "rmrc" and isinstance(gains_node, dict) and "Kn" in gains_node:
            reader.record(
                reader.error(
                    "the RMRC has no gain Kn: its velocity loop (53) already damps self-motion "
                    "(Kn is the RAC's self-motion damping)",
                    "gains.Kn",
                    _line(gains_node, "Kn"),
                    f"one of {list(known)}",
                    "'Kn'",
                )
            )
            accepted[SELF_MOTION_GAIN] = False  # reported above, not again as unknown
        node = reader.attempt(
            lambda: reader.mapping(gains_node, "gains", _line(top, "gains"), accepted)
        )
        if node is not None and chain is not None:
            for name in known:
                if name in node:
                    value = reader.attempt(lambda name=name: _gain(reader, node, name, chain))
                    if value is not None:
                        gains[name] = value

    if SELF_MOTION_GAIN in gains and chain is not None and task is not None:
        rows = task_rows(task)
        if chain.dof <= rows:
            reader.record(
                reader.error(
                    f"arm {quote(chain.name)} has {chain.dof} joints and the {task} task "
                    f"{rows} rows: there is no self-motion (I - J^+ J = 0), so Kn would never "
                    "act; remove it (Kn is for a redundant arm, more joints than task rows)",
                    f"gains.{SELF_MOTION_GAIN}",
                    _line(top["gains"], SELF_MOTION_GAIN),
                    f"no Kn on an arm of at most {rows} joints",
                    f"Kn on {chain.dof} joints",
                )
            )
            del gains[SELF_MOTION_GAIN]
    if chain is not None and task is not None:
        reader.attempt(lambda: _check_controlled_rows(reader, top, chain, task))

    start_q = trajectory = None
    if "trajectory" in top and chain is not None:
        start_q, trajectory = reader.attempt(
            lambda: _trajectory(reader, top, chain), (None, None)
        )
    requirements = reader.attempt(lambda: _requirements(reader, top))
    model = reader.section(top, "", "controller_model")
    payload_scale = model.get("payload_scale", field("controller_model.payload_scale").default)
    sim = reader.section(top, "", "simulation")
    runs = sim.get("runs", field("simulation.runs").default)
    if reader.problems:
        raise ConfigErrors(reader.problems)
    return GateConfig(
        reader.file,
        top["arm"],
        chain,
        controller,
        task,
        lift,
        hysteresis,
        gains,
        start_q,
        trajectory,
        requirements,
        payload_scale,
        runs,
        dict(top),
    )


def _chain(reader: _Reader, top: dict, base: Path):
    """The arm's kinematic chain from ``arm`` and ``end_effector``; raises (a wrong arm makes
    the gains and the trajectory unreadable)."""
    from qverify.arms import BUNDLED_ARMS
    from qverify.errors import ModelError, UnknownFrameError

    arm_value = top["arm"]
    if not isinstance(arm_value, str):
        expected = f"a bundled arm name {list(BUNDLED_ARMS)} or a URDF path"
        raise reader.error(
            f"expected {expected}, found {_show(arm_value)}",
            "arm",
            _line(top, "arm"),
            expected,
            _show(arm_value),
        )
    end_effector = top.get("end_effector")
    if end_effector is not None and not isinstance(end_effector, str):
        raise reader.error(
            f"expected a frame name, found {_show(end_effector)}",
            "end_effector",
            _line(top, "end_effector"),
            "a frame name",
            _show(end_effector),
        )
    arm_path = arm_value
    if arm_value not in BUNDLED_ARMS:
        if not re.search(URDF_PATTERN, arm_value):
            close = (
                difflib.get_close_matches(arm_value, list(BUNDLED_ARMS), n=1, cutoff=0.6)
                if len(arm_value) <= 100
                else []
            )
            hint = f"; did you mean {close[0]!r}?" if close else ""
            expected = f"one of {list(BUNDLED_ARMS)} or a path to a .urdf file"
            raise reader.error(
                f"expected {expected}, found {quote(arm_value)}{hint}",
                "arm",
                _line(top, "arm"),
                expected,
                quote(arm_value),
            )
        if "\x00" in arm_value:
            raise reader.error("a path cannot hold a NUL character", "arm", _line(top, "arm"))
        arm_path = os.path.abspath(os.path.join(base, arm_value))
        if not os.path.exists(arm_path):
            raise reader.error(
                f"URDF file {quote(arm_value, 120)} not found (relative to this file)",
                "arm",
                _line(top, "arm"),
                "an existing .urdf file",
                quote(arm_value, 120),
            )
        from qverify.urdf_preflight import check_urdf_file

        try:
            check_urdf_file(arm_path)
        except ModelError as exc:
            raise reader.error(str(exc), "arm", _line(top, "arm")) from None
    try:
        chain = load_chain(arm_path, end_effector)
    except UnknownFrameError as exc:
        raise reader.error(str(exc), "end_effector", _line(top, "end_effector")) from None
    except ModelError as exc:
        key = "end_effector" if "end_effector" in str(exc) else "arm"
        raise reader.error(str(exc), key, _line(top, key)) from None
    if chain.dof > MAX_CHAIN_JOINTS:
        raise reader.error(
            f"the chain has {chain.dof} moving joints; qverify reads arms of at most "
            f"{MAX_CHAIN_JOINTS} (see docs/cli.md)",
            "arm",
            _line(top, "arm"),
            f"at most {MAX_CHAIN_JOINTS} moving joints",
            f"{chain.dof}",
        )
    return chain




ZERO_ROW_TOLERANCE = 1e-9
"""A row of J whose entries stay below this (m per rad, or rad per rad) at every sampled
configuration is taken as identically zero: no joint moves that coordinate of the tool."""

ZERO_ROW_SAMPLES = 8
_ROW_NAMES = ("x of J_p", "y of J_p", "z of J_p", "x of J_o", "y of J_o", "z of J_o")


def _check_controlled_rows(reader: _Reader, top: dict, chain, task: str) -> None:
    """Refuse an arm whose Jacobian has a row of the task identically zero.

    A zero row of ``J_p`` (every moving joint's axis through the tool, or a planar arm asked
    for a spatial position) or of ``J_o`` (only prismatic joints, asked for an orientation)
    leaves that coordinate uncontrolled everywhere: ``J`` is never full rank, so no gain
    stabilises the task, and the proofs' constants (k_Jp = 0) would be divisions by zero.
    The rows are sampled at the zero pose and at :data:`ZERO_ROW_SAMPLES` seeded
    configurations within the joint limits (infinite limits read as ±π); each entry of ``J``
    is analytic in ``q``, so a row that vanishes at all of them vanishes identically (up to
    a set of measure zero, which the seeded samples do not hit).
    """
    from qverify.kinematics import TASK_ROWS

    lower = np.where(np.isfinite(chain.lower_limits), chain.lower_limits, -np.pi)
    upper = np.where(np.isfinite(chain.upper_limits), chain.upper_limits, np.pi)
    rng = np.random.default_rng(0)
    samples = [np.clip(np.zeros(chain.dof), lower, upper)]
    samples += list(rng.uniform(lower, upper, size=(ZERO_ROW_SAMPLES, chain.dof)))
    largest = np.max([np.abs(chain.jacobian(q)) for q in samples], axis=(0, 2))
    rows = range(TASK_ROWS[task].start, TASK_ROWS[task].stop)
    zero = [row for row in rows if largest[row] <= ZERO_ROW_TOLERANCE]
    if zero:
        names = ", ".join(f"row {row + 1} ({_ROW_NAMES[row]})" for row in zero)
        raise reader.error(
            f"arm {quote(chain.name)} with end-effector {quote(chain.tool_name)}: the "
            f"Jacobian's {names} of the {task} task is zero at every one of "
            f"{len(samples)} sampled configurations: no joint moves that coordinate of the "
            "tool, so J is never full rank and no gain can control it; choose another "
            "end_effector or task",
            "task" if "task" in top else "arm",
            _line(top, "task") or _line(top, "arm"),
            "controlled rows of J that are not identically zero",
            names,
        )


def load_chain(arm: str, end_effector: str | None):
    """:func:`qverify.arms.load_arm`, with an unknown ``end_effector`` of a bundled arm named
    cut (:func:`~qverify.safe_io.quote`) and followed by the arm's frames, so that the line
    keeps the valid choices however long the name given (URDF arms: :mod:`qverify.urdf`)."""
    from qverify.arms import BUNDLED_ARMS, load_arm
    from qverify.errors import UnknownFrameError

    if arm in BUNDLED_ARMS and end_effector is not None:
        chain = load_arm(arm)
        if end_effector not in chain.frame_names:
            raise UnknownFrameError(
                f"end_effector {quote(end_effector)} is not a frame of {arm!r}; its frames "
                f"are {name_list(chain.frame_names)}"
            )
    return load_arm(arm, end_effector)


def _gain(reader: _Reader, gains_node: dict, name: str, chain):
    """Gain ``name`` in the forms :data:`qverify.config_fields.GAINS` declares for it."""
    line = _line(gains_node, name)
    value = gains_node[name]
    declared = GAINS[name]
    size = chain.dof if declared.joint_sized else 3
    key = f"gains.{name}"
    if isinstance(value, list) and not all(isinstance(row, list) for row in value):
        if not declared.diagonal:
            # kv: Kvo = kv I, a diagonal of three numbers is not one of its forms
            expected = f"a number (Kvo = {name} I) or a {size}x{size} matrix equal to {name} I"
            found = f"a list of {len(value)} numbers"
            raise reader.error(
                f"expected {expected}, found {found}; write one number", key, line,
                expected, found,
            )
    if declared.number_kept and not isinstance(value, list):
        return reader.number(value, key, line, declared.range)
    return reader.gain(value, size, key, line)  # gains_valid checks kv I


def _orientation(reader: _Reader, value: Any, key: str, line: int | None) -> np.ndarray:
    from qverify.quaternion import quaternion_from_axis_angle, quaternion_from_rpy

    forms = KEYS["orientation"]
    count = len(reader.problems)
    reader.mapping(value, key, line, forms)
    reader.stop_if_failed_since(count)  # an unknown form: nothing more to read
    if SECTIONS["orientation"].exactly_one and len(value) != 1:
        raise reader.error(
            f"give exactly one of {sorted(forms)}, found {sorted(value)}",
            key,
            line,
            f"exactly one of {sorted(forms)}",
            f"{sorted(value)}",
        )
    ((form, data),) = value.items()
    data_line = _line(value, form) or line
    values = reader.declared(value, "orientation", form, key)
    if form == "wxyz":
        norm = float(np.linalg.norm(values))
        if abs(norm - 1.0) > UNIT_NORM_TOLERANCE:
            unit = f"a unit quaternion (norm 1 within {exponent_text(UNIT_NORM_TOLERANCE)})"
            raise reader.error(
                f"expected {unit}, found norm {norm:.6g}",
                f"{key}.wxyz",
                data_line,
                unit,
                f"norm {norm:.6g}",
            )
        return values / norm
    if form == "axis_angle_deg":
        if np.linalg.norm(values[:3]) < 1e-12:
            raise reader.error(
                "expected a non-zero axis [ux, uy, uz, angle_deg]",
                f"{key}.axis_angle_deg",
                data_line,
                "a non-zero axis",
                "a zero axis",
            )
        return quaternion_from_axis_angle(values[:3], math.radians(values[3]))
    return quaternion_from_rpy(np.radians(values))


def _check_inside_limits(reader: _Reader, chain, q: np.ndarray, given: Any, line) -> None:
    """``trajectory.start_q`` must lie within the arm's joint position limits."""
    from qverify.joint_limits import LIMIT_TOLERANCE, looks_like_degrees

    lower, upper = chain.lower_limits, chain.upper_limits
    outside = [
        i
        for i in range(chain.dof)
        if q[i] < lower[i] - LIMIT_TOLERANCE or q[i] > upper[i] + LIMIT_TOLERANCE
    ]
    if not outside:
        return
    parts = []
    for i in outside:
        unit = "rad" if chain.revolute_mask[i] else "m"
        parts.append(
            f"joint {chain.joint_names[i]!r} = {q[i]:.6g} {unit} is outside its limits "
            f"[{lower[i]:.6g}, {upper[i]:.6g}] {unit}"
        )
    message = "; ".join(parts)
    if isinstance(given, str):
        message = f"named pose {given!r}: {message}"
    if looks_like_degrees(chain, q):
        message += " (a revolute value beyond 2π: were these degrees? start_q is in radians)"
    raise reader.error(message, "trajectory.start_q", line)


def _trajectory(reader: _Reader, top: dict, chain):
    """``(start_q, Trajectory)``; every waypoint and field is checked, each on its own. A
    waypoint after a wrong position is still checked, but the positions reached from it (a
    ``delta_position`` adds to it) are not."""
    from qverify.quaternion import _product
    from qverify.trajectory import Trajectory, Waypoint

    count = len(reader.problems)
    node = reader.mapping(
        top["trajectory"], "trajectory", _line(top, "trajectory"), KEYS["trajectory"]
    )
    start_q = None
    if "start_q" in node:
        start_q = reader.attempt(lambda: _start_q(reader, node, chain))
    interpolation = reader.attempt(lambda: reader.declared(node, "trajectory", "interpolation"))
    time_law = reader.attempt(lambda: reader.declared(node, "trajectory", "time_law"))
    position = quaternion = None
    if start_q is not None:
        position, quaternion = chain.forward_kinematics(start_q)
    waypoints_field = field("trajectory.waypoints")
    raw_waypoints = node.get("waypoints", waypoints_field.default)
    if raw_waypoints is None:
        raw_waypoints = []
    waypoint_path = section_of("trajectory", "waypoints")
    waypoint_section = SECTIONS[waypoint_path]
    if not isinstance(raw_waypoints, list):
        raise reader.error(
            f"expected a list of waypoints, found {_show(raw_waypoints)}",
            "trajectory.waypoints",
            _line(node, "waypoints"),
            "a list of waypoints",
            _show(raw_waypoints),
        )
    if len(raw_waypoints) > waypoints_field.size:
        raise reader.error(
            f"expected at most {waypoints_field.size} waypoints, found {len(raw_waypoints)}",
            "trajectory.waypoints",
            _line(node, "waypoints"),
            f"at most {waypoints_field.size} waypoints",
            f"{len(raw_waypoints)}",
        )
    elapsed = 0.0
    too_long = False
    waypoints = []
    for index, item in enumerate(raw_waypoints):
        key = f"trajectory.waypoints[{index}]"
        line = _line(raw_waypoints, index)
        if (
            reader.attempt(
                lambda item=item, key=key, line=line: reader.mapping(
                    item, key, line, KEYS[waypoint_path]
                )
            )
            is None
        ):
            position = quaternion = None  # not known from here on
            continue
        both = [pair for pair in waypoint_section.exclusive if all(k in item for k in pair)]
        for first, second in both:
            reader.record(reader.error(f"give {first} or {second}, not both", key, line))
        if ("position", "delta_position") in both:
            position = None
        elif "position" in item:
            position = reader.attempt(
                lambda item=item, key=key: reader.declared(item, waypoint_path, "position", key)
            )
        elif "delta_position" in item:
            delta_line = _line(item, "delta_position")
            delta = reader.attempt(
                lambda item=item, key=key: reader.declared(
                    item, waypoint_path, "delta_position", key
                )
            )
            position = None if position is None or delta is None else position + delta
            reached = field(f"{waypoint_path}.position").range  # where a delta may lead
            if position is not None and not all(reached.contains(float(x)) for x in position):
                reader.record(
                    reader.error(
                        f"the position reached, {np.round(position, 6).tolist()} m, leaves "
                        f"{reached.describe()}",
                        f"{key}.delta_position",
                        delta_line,
                        reached.describe(),
                        f"{np.round(position, 6).tolist()} m",
                    )
                )
                position = None
        if ("orientation", "delta_orientation") in both:
            quaternion = None
        elif "orientation" in item:
            quaternion = reader.attempt(
                lambda item=item, key=key: _orientation(
                    reader, item["orientation"], f"{key}.orientation", _line(item, "orientation")
                )
            )
        elif "delta_orientation" in item:
            delta = reader.attempt(
                lambda item=item, key=key: _orientation(
                    reader,
                    item["delta_orientation"],
                    f"{key}.delta_orientation",
                    _line(item, "delta_orientation"),
                )
            )
            quaternion = (
                None if quaternion is None or delta is None else _product(quaternion, delta)
            )
        duration = None
        if "duration" in item:
            duration = reader.attempt(
                lambda item=item, key=key: reader.declared(item, waypoint_path, "duration", key)
            )
        if duration is not None:
            elapsed += duration
            if elapsed > MAX_TRAJECTORY_S and not too_long:
                too_long = True  # said once, at the waypoint that crosses the limit
                reader.record(
                    reader.error(
                        f"the trajectory lasts {elapsed:g} s up to this waypoint; the limit is "
                        f"{MAX_TRAJECTORY_S:g} s",
                        f"{key}.duration",
                        _line(item, "duration"),
                        f"a trajectory of at most {MAX_TRAJECTORY_S:g} s",
                        f"{elapsed:g} s",
                    )
                )
        if position is not None and quaternion is not None and duration is not None:
            waypoints.append(Waypoint(position.copy(), quaternion.copy(), duration))
    reader.stop_if_failed_since(count)
    p0, xi0 = chain.forward_kinematics(start_q)
    return start_q, Trajectory(p0, xi0, waypoints, interpolation=interpolation, time_law=time_law)


def _start_q(reader: _Reader, node: dict, chain) -> np.ndarray:
    start_value = node["start_q"]
    line = _line(node, "start_q")
    if isinstance(start_value, str):
        if start_value not in chain.named_poses:
            raise reader.error(
                f"unknown named pose {quote(start_value)}; {quote(chain.name)} has "
                f"{sorted(chain.named_poses)}",
                "trajectory.start_q",
                line,
                f"a list of {chain.dof} numbers or one of {sorted(chain.named_poses)}",
                quote(start_value),
            )
        start_q = chain.named_pose(start_value)
    else:
        start_q = reader.vector(
            start_value, chain.dof, "trajectory.start_q", line, field("trajectory.start_q").range
        )
    _check_inside_limits(reader, chain, start_q, start_value, line)
    return start_q


_REQUIREMENT_ATTRIBUTES = {"initial_error": "", "tolerance": "tolerance_"}
"""How each section of ``requirements`` names its values in :class:`Requirements`."""


def _requirements(reader: _Reader, top: dict) -> Requirements:
    """``requirements``, each field read as declared, in the declared order."""
    if "requirements" not in top:
        return Requirements()
    count = len(reader.problems)
    node = reader.mapping(
        top["requirements"], "requirements", _line(top, "requirements"), KEYS["requirements"]
    )
    section = SECTIONS["requirements"]
    values: dict[str, Any] = {}
    for each in section.fields:
        if each.name not in node or each.name == "computation_delay":
            continue
        if each.kind == "section":
            prefix = _REQUIREMENT_ATTRIBUTES.get(each.name, f"{each.name}_")
            read = reader.section(node, "requirements", each.name)
            values.update({f"{prefix}{name}": value for name, value in read.items()})
            if each.name == "initial_error":
                values["has_initial_error"] = True
        else:
            number = reader.attempt(
                lambda each=each: reader.declared(node, "requirements", each.name)
            )
            if number is not None:
                values[each.name] = number
    missing = {
        key: (needed, why)
        for key, needed, why in section.needs
        if key in node and needed not in node
    }
    for key, (needed, why) in missing.items():
        reader.record(
            reader.error(
                f"needs requirements.{needed} ({why})",
                f"requirements.{key}",
                _line(node, key),
                f"requirements.{needed} given",
                "none",
            )
        )
    if "computation_delay" in node:
        delay = _computation_delay(reader, node, values.get("control_rate_hz"))
        if delay is not None:
            values["computation_delay_samples"] = delay
    reader.stop_if_failed_since(count)
    known = {f.name for f in dataclass_fields(Requirements)}
    return Requirements(**{k: v for k, v in values.items() if k in known})


def _computation_delay(reader, node: dict, rate: float | None) -> int | None:
    """``requirements.computation_delay``: ``{samples: d}`` (a whole number of periods) or
    ``{seconds: s}`` (rounded up to whole periods of ``control_rate_hz``); exactly one."""
    path = "requirements.computation_delay"
    line = _line(node, "computation_delay")
    delay = reader.attempt(
        lambda: reader.mapping(node["computation_delay"], path, line, KEYS[path]), None
    )
    if delay is None:
        return None
    names = list(KEYS[path])
    given = [name for name in names if name in delay]
    if SECTIONS[path].exactly_one and len(given) != 1:
        choices = " or ".join(repr(name) for name in names)
        reader.record(reader.error(f"expected exactly one of {choices}, found "
                                   f"{given or 'neither'}", path, line))
        return None
    name = given[0]
    number = reader.attempt(lambda: reader.declared(delay, path, name))
    if number is None or rate is None:  # no rate: refused above, or invalid
        return None
    if name == "samples":
        return int(number)
    return int(math.ceil(number * rate - 1e-9))


# ------------------------------------------------------------- overrides (sweeps, tuning)


def apply_overrides(
    config: GateConfig, overrides: Mapping[str, Any], source: str = "--grid"
) -> GateConfig:
    """``config`` with ``overrides`` (``gains.<name>`` or ``requirements.control_rate_hz``)
    applied, each value validated as the same key in a gains.yaml would be.

    A gain value sets the gain to that multiple of the identity (``kv`` stays a number). Raises
    :class:`ConfigError` naming ``source`` and the key: a gain the controller does not have, a
    value that is not a finite number in :data:`LIMITS`, a key that cannot be overridden.
    """

    from qverify.gains import ALL_GAINS

    reader = _Reader("")
    gains = dict(config.gains)
    requirements = config.requirements
    for key, value in overrides.items():
        label = f"{source} {clip(key)}"
        section, _, name = str(key).partition(".")
        if section == "gains":
            known = ALL_GAINS[config.controller]
            if config.controller == "rmrc" and name == "Kn":
                raise reader.error(
                    "the RMRC has no gain Kn: its velocity loop (53) already damps self-motion "
                    "(Kn is the RAC's self-motion damping)",
                    label,
                    None,
                )
            if name not in known:
                close = difflib.get_close_matches(name, list(known), n=1, cutoff=0.6)
                hint = f"; did you mean 'gains.{close[0]}'?" if close else ""
                raise reader.error(
                    f"controller {config.controller!r} has no gain {quote(name)}; its gains "
                    f"are {list(known)}{hint}",
                    label,
                    None,
                )
            if name == SELF_MOTION_GAIN and config.chain.dof <= task_rows(config.task):
                raise reader.error(
                    f"arm {quote(config.chain.name)} has {config.chain.dof} joints and the "
                    f"{config.task} task {task_rows(config.task)} rows: there is no "
                    "self-motion, so Kn would never act (every row would be the same)",
                    label,
                    None,
                )
            number = reader.number(value, label, None, gain_range(name))
            if name in gains:
                size = np.shape(gains[name])[0] if np.ndim(gains[name]) else 0
            else:  # a gain the file leaves at its default (Kn) or the task does not use
                declared = GAINS[name]
                size = 0 if declared.number_kept else 3
                if declared.joint_sized:
                    size = config.chain.dof
            gains[name] = number if size == 0 else number * np.eye(size)
        elif key == "requirements.control_rate_hz":
            rate = reader.number(value, label, None, field("requirements.control_rate_hz").range)
            requirements = replace(requirements, control_rate_hz=rate)
        else:
            raise reader.error(
                f"cannot override {quote(str(key))}; expected gains.<name> or "
                "requirements.control_rate_hz",
                source,
                None,
            )
    return replace(config, gains=gains, requirements=requirements)


def simulated_steps(config: GateConfig) -> float:
    """Control steps of one Drake run of the gate (rate × simulated time); 0 for a
    continuous-time controller. The gate simulates until ``max(settle, end) + 1`` s."""
    rate = config.requirements.control_rate_hz
    if rate is None:
        return 0.0
    end = config.trajectory.end_time
    settle = config.requirements.settle_time_s
    return rate * (max(end if settle is None else settle, end) + 1.0)


def check_simulation_budget(config: GateConfig) -> None:
    """Refuse, before any work, Drake runs longer than :data:`MAX_SIMULATED_STEPS` steps."""
    steps = simulated_steps(config)
    if steps > MAX_SIMULATED_STEPS:
        rate = config.requirements.control_rate_hz
        raise ConfigError(
            f"each Drake run would take {steps:.3g} control steps ({rate:g} Hz for "
            f"{steps / rate:g} s); the limit is {MAX_SIMULATED_STEPS:g}: lower the rate, "
            "shorten the trajectory or settle time, or skip the runs (--no-sim)",
            key="requirements.control_rate_hz",
            file=config.file,
        )
