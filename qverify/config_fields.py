"""The fields of a ``gains.yaml``, declared once: what the validator reads and the schema says.

One source of truth (STYLE.md habit 11, issue 20 item 6). Every key of every mapping, with
its kind, whether it is required, its range (:data:`LIMITS`), its allowed values, its default
and its description, is declared here in :data:`SECTIONS`; every gain (its range, whether it
is n×n or 3×3, its forms) in :data:`GAINS`. :mod:`qverify.config` validates a file against
these declarations (the keys it accepts, the ranges and choices it checks, the defaults it
takes), and ``qverify/schema/generate.py`` writes the JSON Schema from them alone, with the
per-controller gain sets (:data:`qverify.gains.ALL_GAINS`, :data:`qverify.gains.TASK_GAINS`)
and the per-arm branches (joint counts, named poses, flanges: the bundled arms' models, as
the validator loads them). A field declared here appears in both.

Pure declarations: no YAML, no numpy; the library facts (controllers, tasks, arms,
interpolations, time laws) are read lazily from their own modules.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

__all__ = [
    "DEFAULT_HYSTERESIS",
    "DEFAULT_SIMULATION_RUNS",
    "GAINS",
    "ITEMS",
    "KEYS",
    "LIMITS",
    "MAX_SIMULATION_RUNS",
    "MAX_TRAJECTORY_S",
    "MAX_WAYPOINTS",
    "NO_DEFAULT",
    "SECTIONS",
    "SELF_MOTION_GAIN",
    "UNIT_NORM_TOLERANCE",
    "URDF_PATTERN",
    "Field",
    "Gain",
    "Item",
    "Range",
    "Section",
    "field",
    "task_rows",
    "tasks_for_joints",
]


# ------------------------------------------------------------------------ physical ranges


@dataclass(frozen=True)
class Range:
    """A closed (or half-open) interval of allowed values, with its unit for messages."""

    low: float
    high: float
    unit: str = ""
    low_open: bool = False
    high_open: bool = False
    tiny: float = 0.0  # when > 0: a value is 0 or of magnitude at least ``tiny``

    def contains(self, value: float) -> bool:  # exact for Python ints of any size
        above = value > self.low if self.low_open else value >= self.low
        below = value < self.high if self.high_open else value <= self.high
        return bool(above and below) and not (0 < abs(value) < self.tiny)

    def describe(self) -> str:
        left, right = "(" if self.low_open else "[", ")" if self.high_open else "]"
        unit = f" {self.unit}" if self.unit else ""
        tiny = f", 0 or of magnitude at least {_short(self.tiny)}" if self.tiny else ""
        return f"a number in {left}{_short(self.low)}, {_short(self.high)}{right}{unit}{tiny}"

    @property
    def bare_unit(self) -> str:
        """The unit without its parentheses (``1/s`` for ``(1/s)``), for descriptions."""
        return self.unit.removeprefix("(").removesuffix(")")


def _short(value: float) -> str:
    """``1e6`` rather than ``1e+06`` or ``1000000``."""
    text = (
        f"{value:.0e}"
        if value and abs(value) >= 1e4 and value == float(f"{value:.0e}")
        else (f"{value:g}")
    )
    return re.sub(r"e([+-])0*(\d)", lambda m: "e" + m[1].replace("+", "") + m[2], text)


LIMITS: dict[str, Range] = {
    # Gain entries. First-order gains (1/s: RMRC Kp, Ko, Kv; RAC Kvp, kv, Kn) up to 1e4, a
    # 0.1 ms time constant, ten times beyond a 1 kHz loop; second-order ones (1/s^2: RAC
    # Kpp, Kpo) up to 1e8 = (1e4 rad/s)^2. A diagonal entry (or a scalar gain) is 0 or at
    # least 1e-6 in magnitude (a time constant of at most 1e6 s, 11 days); smaller ones
    # underflow in the SDPs. The sign is free: a gain that is not symmetric positive definite
    # fails the gains_valid check (exit 1), it is not invalid input.
    "gain": Range(-1e4, 1e4, "(1/s)", tiny=1e-6),
    "gain_squared": Range(-1e8, 1e8, "(1/s²)", tiny=1e-6),
    "hysteresis": Range(0.0, 1.0, "", low_open=True, high_open=True),
    # Joint values (rad or m; the joint limits then apply), positions and steps (m).
    "start_q": Range(-1e4, 1e4, "(rad or m)"),  # wide: a value in degrees gets its own hint
    "position": Range(-100.0, 100.0, "m"),
    "quaternion": Range(-10.0, 10.0),  # components; the norm is then checked to be 1
    "axis": Range(-1e6, 1e6),
    "angle_deg": Range(-720.0, 720.0, "deg"),
    # A segment lasts 1 ms to 10 min; the whole trajectory at most MAX_TRAJECTORY_S.
    "duration": Range(1e-3, 600.0, "s"),
    "settle_time_s": Range(0.0, 600.0, "s", low_open=True),
    "initial_error.position_m": Range(0.0, 10.0, "m"),
    "initial_error.orientation_deg": Range(0.0, 360.0, "deg", high_open=True),
    "initial_error.velocity": Range(0.0, 100.0, "rad/s"),
    "min_singularity_margin": Range(0.0, 100.0),
    # Real torque loops run at 100 Hz to 40 kHz.
    "control_rate_hz": Range(1.0, 1e5, "Hz"),
    # Tolerances from a nanometre (nanodegree): smaller ones underflow when squared.
    "tolerance.position_m": Range(1e-9, 10.0, "m"),
    "tolerance.orientation_deg": Range(1e-9, 360.0, "deg"),
    "payload_scale": Range(0.0, 1000.0),
    # The torque computed from sample k is applied at sample k + d (a real controller's
    # computation and bus time); up to 100 periods, or up to 1 s.
    "computation_delay.samples": Range(0.0, 100.0, "samples"),
    "computation_delay.seconds": Range(0.0, 1.0, "s"),
}
"""The physical range of every number in a gains.yaml (see docs/cli.md)."""

MAX_WAYPOINTS = 100
MAX_TRAJECTORY_S = 600.0
MAX_SIMULATION_RUNS = 64
DEFAULT_SIMULATION_RUNS = 4
DEFAULT_HYSTERESIS = 0.4
UNIT_NORM_TOLERANCE = 1e-3  # |‖wxyz‖ - 1| at most this
URDF_PATTERN = r"\.[uU][rR][dD][fF]$"  # an ``arm`` that is not bundled is a path to a URDF
SELF_MOTION_GAIN = "Kn"  # refused on an arm without redundancy (dof <= the task's rows)




def exponent_text(value: float) -> str:
    """``1e-3`` for 0.001 (a power of ten as a message writes it)."""
    return re.sub(r"e([+-])0*(\d)", lambda m: "e" + m[1].replace("+", "") + m[2], f"{value:.0e}")


# ------------------------------------------------------------------------- declarations


class _NoDefault:
    def __repr__(self) -> str:
        return "NO_DEFAULT"


NO_DEFAULT: Any = _NoDefault()
"""A field without a default (absent means: not given)."""

KINDS = (
    "number",  # a number in LIMITS[limit]
    "integer",  # a whole number in bounds
    "choice",  # one of options()
    "text",  # any text
    "arm",  # one of options() (bundled arms) or a path matching URDF_PATTERN
    "start_q",  # a named pose or a list of numbers of item ``item``
    "vector",  # a list of ``size`` numbers of item ``item`` (a tuple: one item per place)
    "section",  # a mapping: SECTIONS[<path>.<name>]
    "list",  # a list (or null) of at most ``size`` mappings SECTIONS[<path>.<name>[]]
    "orientation",  # SECTIONS["orientation"]
    "gains",  # the gains of GAINS (per controller: qverify.gains)
)


@dataclass(frozen=True)
class Field:
    """One key of a mapping of a gains.yaml.

    ``kind`` is one of :data:`KINDS`; ``limit`` names the range in :data:`LIMITS` (a
    ``number``), ``item`` the :data:`ITEMS` of a list's numbers, ``size`` a list's length
    (``vector``) or largest length (``list``), ``bounds`` an ``integer``'s (an ``integer`` is
    an int of YAML; a ``whole`` number is any number without a fraction). ``options`` gives
    the allowed values (called when needed: they are the library's). The description is the
    schema's; a unit is added from the range.
    """

    name: str
    kind: str
    description: str
    required: bool = False
    limit: str = ""
    item: str | tuple[str, ...] = ""
    size: int = 0
    bounds: tuple[int, int] = (0, 0)
    options: Callable[[], tuple[str, ...]] | None = None
    default: Any = NO_DEFAULT
    title: str | None = ""  # "": the name; None: none (a reference that keeps its own)
    whole: bool = False  # a ``number`` that must be a whole number (2.0 is one)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"field {self.name!r}: unknown kind {self.kind!r}")
        if self.kind == "number" and self.limit not in LIMITS:
            raise ValueError(f"field {self.name!r}: no range {self.limit!r} in LIMITS")

    @property
    def range(self) -> Range:
        """The range of a ``number`` (of each entry of a ``vector`` or ``start_q``)."""
        if self.kind == "number":
            return LIMITS[self.limit]
        items = self.item if isinstance(self.item, tuple) else (self.item,)
        return LIMITS[ITEMS[items[0]].limit]

    def choices(self) -> tuple[str, ...]:
        return tuple(self.options()) if self.options else ()


@dataclass(frozen=True)
class Section:
    """A mapping of a gains.yaml: its fields, and the rules between them.

    ``exactly_one``: exactly one of the keys is given; ``exclusive``: pairs of keys that are
    not given together; ``needs``: (key, needed key, why) — the key needs the other one.
    ``schema_def`` names the section's node in the schema's ``$defs`` (shared by reference).
    """

    title: str
    description: str
    fields: tuple[Field, ...]
    exactly_one: bool = False
    exclusive: tuple[tuple[str, str], ...] = ()
    needs: tuple[tuple[str, str, str], ...] = ()
    schema_def: str = ""

    @property
    def keys(self) -> dict[str, bool]:
        """name -> required."""
        return {f.name: f.required for f in self.fields}

    def field(self, name: str) -> Field:
        for each in self.fields:
            if each.name == name:
                return each
        raise KeyError(name)


@dataclass(frozen=True)
class Item:
    """The numbers of a list: a node of the schema's ``$defs`` with its range."""

    limit: str
    title: str
    description: str
    off_diagonal: bool = False  # a gain matrix's entry: the range without ``tiny``

    @property
    def range(self) -> Range:
        limits = LIMITS[self.limit]
        return Range(limits.low, limits.high, limits.unit) if self.off_diagonal else limits


@dataclass(frozen=True)
class Gain:
    """One gain: its range (``gain``, 1/s, or ``gain_squared``, 1/s²), its size (n×n with
    ``joint_sized``, else 3×3) and its forms: a number (× I), a list (a diagonal, when
    ``diagonal``) or a nested list (a full matrix). With ``number_kept`` a number stays a
    number (``kv``: Kvo = kv I)."""

    limit: str
    joint_sized: bool
    description: str
    diagonal: bool = True
    number_kept: bool = False

    @property
    def range(self) -> Range:
        return LIMITS[self.limit]


# The library's facts, read when needed (importing them costs the CLI's start-up time).


def _controllers() -> tuple[str, ...]:
    from qverify.gains import ALL_GAINS

    return tuple(ALL_GAINS)


def _tasks() -> tuple[str, ...]:
    from qverify.kinematics import TASK_ROWS

    return tuple(TASK_ROWS)


def _bundled_arms() -> tuple[str, ...]:
    from qverify.arms import BUNDLED_ARMS

    return tuple(BUNDLED_ARMS)


def _interpolations() -> tuple[str, ...]:
    from qverify.trajectory import INTERPOLATIONS

    return tuple(INTERPOLATIONS)


def _time_laws() -> tuple[str, ...]:
    from qverify.timelaw import TIME_LAWS

    return tuple(TIME_LAWS)


def _lifts() -> tuple[str, ...]:
    return ("continuous", "hybrid")


def task_rows(task: str) -> int:
    """How many rows of ``J = [J_p; J_o]`` the task controls (6, or 3)."""
    from qverify.kinematics import TASK_ROWS

    return TASK_ROWS[task].stop - TASK_ROWS[task].start


def tasks_for_joints(dof: int) -> tuple[str, ...]:
    """The tasks an arm of ``dof`` joints can do: at most as many rows as joints."""
    return tuple(task for task in _tasks() if task_rows(task) <= dof)


ITEMS: dict[str, Item] = {
    "gain_entry": Item(
        "gain",
        "first-order gain entry",
        "A scalar gain or a diagonal entry of a first-order gain: 0 or of magnitude at least "
        f"{_short(LIMITS['gain'].tiny)}.",
    ),
    "gain_off_diagonal": Item(
        "gain", "first-order gain entry", "An entry of a first-order gain matrix.", True
    ),
    "gain_squared_entry": Item(
        "gain_squared",
        "second-order gain entry",
        "A scalar gain or a diagonal entry of a second-order gain: 0 or of magnitude at least "
        f"{_short(LIMITS['gain_squared'].tiny)}.",
    ),
    "gain_squared_off_diagonal": Item(
        "gain_squared", "second-order gain entry", "An entry of a second-order gain matrix.", True
    ),
    "start_q_entry": Item(
        "start_q", "joint value", "A joint position (then checked against the joint limits)."
    ),
    "position": Item("position", "position", "A position coordinate."),
    "quaternion_component": Item(
        "quaternion", "quaternion component", "A quaternion component (the norm must be 1)."
    ),
    "axis_component": Item(
        "axis", "axis component", "An axis component (the axis must not be zero)."
    ),
    "angle_deg": Item("angle_deg", "angle", "An angle."),
}
"""The numbers of lists, by the name of their node in the schema's ``$defs``; a gain's are
``<limit>_entry`` and ``<limit>_off_diagonal``."""

GAINS: dict[str, Gain] = {
    "Kp": Gain(
        "gain",
        False,
        "RMRC position gain (Eq. 50): a number (× I), 3 numbers (a diagonal) or a 3×3 "
        "symmetric positive-definite matrix.",
    ),
    "Ko": Gain(
        "gain",
        False,
        "RMRC orientation gain (Eq. 50): a number (× I), 3 numbers (a diagonal) or a 3×3 "
        "matrix.",
    ),
    "Kv": Gain(
        "gain",
        True,
        "RMRC velocity-loop gain (Eq. 53): a number (× I), n numbers (a diagonal, one per "
        "joint) or an n×n matrix.",
    ),
    "Kpp": Gain(
        "gain_squared",
        False,
        "RAC position stiffness (Eq. 60): a number (× I), 3 numbers or a 3×3 matrix.",
    ),
    "Kvp": Gain(
        "gain", False, "RAC position damping (Eq. 60): a number (× I), 3 numbers or a 3×3 matrix."
    ),
    "Kpo": Gain(
        "gain_squared",
        False,
        "RAC orientation stiffness (Eq. 60): a number (× I), 3 numbers or a 3×3 matrix.",
    ),
    "kv": Gain(
        "gain",
        False,
        "RAC orientation damping: Kvo = kv I (a number; a 3×3 matrix is accepted and must "
        "then be kv I).",
        diagonal=False,
        number_kept=True,
    ),
    SELF_MOTION_GAIN: Gain(
        "gain",
        True,
        "RAC self-motion damping of a redundant arm (n×n; default kv I, or λ_min(Kvp) I for "
        "a position task): a number, n numbers or an n×n matrix.",
    ),
}
"""Every gain of every controller (which controller has which: :data:`qverify.gains.ALL_GAINS`;
which a task needs: :data:`qverify.gains.TASK_GAINS`)."""


SECTIONS: dict[str, Section] = {
    "": Section(
        "qverify gains.yaml",
        "A controller configuration checked by `qverify check` (unit-quaternion task-space "
        "control after Campa & Camarillo 2008). Keys are documented in docs/gains_yaml.md. "
        "Checks that need the arm's model (a URDF's joints and frames, joint limits, the "
        "trajectory's total length, unit norms) are qverify's own: validate with `qverify "
        "check` too.",
        (
            Field(
                "arm",
                "arm",
                "A bundled arm (see docs/arms.md) or a path to a .urdf file, relative to this "
                "file.",
                required=True,
                options=_bundled_arms,
            ),
            Field(
                "end_effector", "text", "The end-effector link; for a bundled arm only its flange."
            ),
            Field(
                "controller",
                "choice",
                "rmrc: quaternion resolved motion-rate control with an inverse-dynamics "
                "velocity loop, Eqs. (50)-(54); rac: resolved acceleration control, Eq. (60).",
                required=True,
                options=_controllers,
            ),
            Field(
                "task",
                "choice",
                "The rows of J controlled; pose needs 6 joints.",
                options=_tasks,
                default="pose",
            ),
            Field(
                "orientation_lift",
                "choice",
                "continuous: the paper's controller on the smooth xi(q); hybrid: the "
                "hysteresis switch of Mayhew, Sanfelice & Teel (2011).",
                options=_lifts,
                default="continuous",
            ),
            Field(
                "hysteresis",
                "number",
                "delta of the hybrid switch (h -> -h when h eta~ <= -delta).",
                limit="hysteresis",
                default=DEFAULT_HYSTERESIS,
            ),
            Field(
                "gains",
                "gains",
                "RMRC: Kp, Ko, Kv. RAC: Kpp, Kvp, Kpo, kv, and optional Kn. A position task "
                "needs only Kp, Kv / Kpp, Kvp; an orientation task only Ko, Kv / Kpo, kv. A "
                "gain that is not symmetric positive definite fails the gains_valid check.",
                required=True,
            ),
            Field(
                "trajectory",
                "section",
                "The desired motion: a start configuration and waypoints.",
                required=True,
            ),
            Field("requirements", "section", "What the gate certifies and tests."),
            Field(
                "controller_model",
                "section",
                "How the controller's model differs from the simulated arm (robustness "
                "studies).",
            ),
            Field("simulation", "section", "The Drake runs of the simulation check."),
        ),
    ),
    "trajectory": Section(
        "trajectory",
        "",
        (
            Field(
                "start_q",
                "start_q",
                "The configuration the motion starts from (rad for revolute joints, m for "
                "prismatic ones), inside the joint limits, or a named pose of the arm.",
                required=True,
                item="start_q_entry",
            ),
            Field(
                "interpolation",
                "choice",
                "The orientation path: slerp, Eq. (43); squad; angle_axis, Eq. (42).",
                options=_interpolations,
                default="slerp",
            ),
            Field(
                "time_law",
                "choice",
                "The rest-to-rest time law of each segment.",
                options=_time_laws,
                default="quintic",
            ),
            Field(
                "waypoints",
                "list",
                "Poses reached one after another; none means: hold the start pose.",
                size=MAX_WAYPOINTS,
                default=[],
            ),
        ),
    ),
    "trajectory.waypoints[]": Section(
        "waypoint",
        "A pose reached from the previous one in `duration` seconds. Omitting position (or "
        "orientation) keeps the previous one.",
        (
            Field(
                "position",
                "vector",
                "Absolute position [x, y, z], base frame.",
                item="position",
                size=3,
            ),
            Field(
                "delta_position",
                "vector",
                "Position relative to the previous waypoint, base frame.",
                item="position",
                size=3,
            ),
            Field("orientation", "orientation", "Absolute orientation, base frame.", title=None),
            Field(
                "delta_orientation",
                "orientation",
                "A rotation about the end-effector's own axes (xi ⊗ delta).",
                title=None,
            ),
            Field(
                "duration",
                "number",
                "Duration of the segment towards this waypoint (the whole trajectory lasts at "
                f"most {MAX_TRAJECTORY_S:g} s).",
                required=True,
                limit="duration",
            ),
        ),
        exclusive=(("position", "delta_position"), ("orientation", "delta_orientation")),
        schema_def="waypoint",
    ),
    "orientation": Section(
        "orientation",
        "Exactly one of wxyz (a unit quaternion, scalar first), axis_angle_deg or rpy_deg "
        "(roll, pitch, yaw in degrees, URDF convention).",
        (
            Field(
                "wxyz",
                "vector",
                "A unit quaternion [w, x, y, z], scalar first (norm 1 within "
                f"{exponent_text(UNIT_NORM_TOLERANCE)}).",
                item="quaternion_component",
                size=4,
            ),
            Field(
                "axis_angle_deg",
                "vector",
                "[ux, uy, uz, angle]: a non-zero axis (normalised) and an angle in degrees.",
                item=("axis_component", "axis_component", "axis_component", "angle_deg"),
                size=4,
            ),
            Field(
                "rpy_deg",
                "vector",
                "[roll, pitch, yaw] about the base axes (URDF convention).",
                item="angle_deg",
                size=3,
            ),
        ),
        exactly_one=True,
        schema_def="orientation",
    ),
    "requirements": Section(
        "requirements",
        "",
        (
            Field(
                "initial_error",
                "section",
                "The envelope of initial errors to certify (the region of attraction must "
                "contain it); the Drake runs start from its corners.",
            ),
            Field(
                "min_singularity_margin",
                "number",
                "Smallest allowed sigma_min(J) along the desired path.",
                limit="min_singularity_margin",
                default=0.0,
            ),
            Field(
                "control_rate_hz",
                "number",
                "Sampled-data controller rate; absent means continuous time (the sampled_data "
                "check is skipped).",
                limit="control_rate_hz",
            ),
            Field(
                "settle_time_s",
                "number",
                "From this time on, simulated errors must stay within tolerance (default: the "
                "end of the trajectory).",
                limit="settle_time_s",
            ),
            Field("tolerance", "section", "Tolerances of the simulation check."),
            Field(
                "computation_delay",
                "section",
                "How late the torque computed from a sample is applied: the sampled_data check "
                "judges the sampled arm loop with this delay and says how it moves the lowest "
                "stable rate. Exactly one of samples or seconds (rounded up to whole periods); "
                "needs control_rate_hz.",
            ),
        ),
        needs=(
            ("computation_delay", "control_rate_hz", "a continuous controller has no samples"),
        ),
    ),
    "requirements.initial_error": Section(
        "initial_error",
        "",
        (
            Field(
                "position_m",
                "number",
                "Largest initial position error.",
                limit="initial_error.position_m",
                default=0.0,
            ),
            Field(
                "orientation_deg",
                "number",
                "Largest initial orientation error angle.",
                limit="initial_error.orientation_deg",
                default=0.0,
            ),
            Field(
                "velocity",
                "number",
                "Largest joint-velocity error norm (for the RAC it bounds |w~| <= kJo v).",
                limit="initial_error.velocity",
                default=0.0,
            ),
        ),
    ),
    "requirements.tolerance": Section(
        "tolerance",
        "",
        (
            Field(
                "position_m",
                "number",
                "Position tolerance (not applicable to an orientation task).",
                limit="tolerance.position_m",
                default=1e-3,
            ),
            Field(
                "orientation_deg",
                "number",
                "Orientation tolerance (not applicable to a position task).",
                limit="tolerance.orientation_deg",
                default=0.1,
            ),
        ),
    ),
    "requirements.computation_delay": Section(
        "computation_delay",
        "",
        (
            Field(
                "samples",
                "number",
                "Whole control periods.",
                limit="computation_delay.samples",
                whole=True,
            ),
            Field(
                "seconds",
                "number",
                "Seconds, rounded up to whole periods.",
                limit="computation_delay.seconds",
            ),
        ),
        exactly_one=True,
    ),
    "controller_model": Section(
        "controller_model",
        "",
        (
            Field(
                "payload_scale",
                "number",
                "The controller's model carries this multiple of the flange's mass.",
                limit="payload_scale",
                default=1.0,
            ),
        ),
    ),
    "simulation": Section(
        "simulation",
        "",
        (
            Field(
                "runs",
                "integer",
                "Drake runs from the corners of the initial-error envelope.",
                bounds=(1, MAX_SIMULATION_RUNS),
                default=DEFAULT_SIMULATION_RUNS,
            ),
        ),
    ),
}
"""Every mapping of a gains.yaml, by key path: ``[]`` stands for any list index,
``orientation`` for both ``orientation`` and ``delta_orientation`` of a waypoint. A nested
mapping's own title and description are those of the field that holds it (an empty
description here)."""


def section_of(path: str, name: str) -> str:
    """The :data:`SECTIONS` path of the mapping a field holds (``section``, ``list`` and
    ``orientation`` fields)."""
    kind = SECTIONS[path].field(name).kind
    if kind == "orientation":
        return "orientation"
    joined = f"{path}.{name}" if path else name
    return f"{joined}[]" if kind == "list" else joined


def field(path: str) -> Field:
    """The field at key path ``path`` (``trajectory.waypoints[].duration``,
    ``orientation.wxyz``, ``task``)."""
    section, _, name = path.rpartition(".")
    return SECTIONS[section].field(name)


class _Keys(Mapping):
    """:data:`KEYS`: a view of :data:`SECTIONS` (so it follows every declaration)."""

    def __getitem__(self, path: str) -> dict[str, bool]:
        return SECTIONS[path].keys

    def __iter__(self) -> Iterator[str]:
        return iter(SECTIONS)

    def __len__(self) -> int:
        return len(SECTIONS)

    def __repr__(self) -> str:
        return repr(dict(self))


KEYS: Mapping[str, dict[str, bool]] = _Keys()
"""The keys of every mapping of a gains.yaml (name -> required), by key path, as declared in
:data:`SECTIONS`."""
