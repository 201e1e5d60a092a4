"""Generate ``gains.schema.json``'s facts from the validator's declarations.

    .venv/bin/python qverify/schema/generate.py          # rewrite the schema
    .venv/bin/python qverify/schema/generate.py --check  # exit 1 if the file is stale

One source of truth (STYLE.md habit 11), first step: the *facts* of the schema come from
:mod:`qverify.config` and the libraries it reads; the shipped file is the template that
holds the prose (titles, descriptions) and the shape (``anyOf``, ``$ref``, the conditional
``allOf`` branches). Generated here:

- every numeric range, from :data:`qverify.config.LIMITS` (a range with a ``tiny`` magnitude
  becomes ``0``, or a magnitude in ``[tiny, high]`` of either sign), and the off-diagonal
  gain entries (the range without ``tiny``), ``simulation.runs`` and the waypoint count;
- every mapping's keys, required keys and ``additionalProperties: false``, from
  :data:`qverify.config.KEYS` (a key the validator declares without a template node is an
  error: its prose must be written first);
- the enums (controllers, tasks, interpolations, time laws, bundled arms) and the defaults
  (the :class:`~qverify.config.Requirements` defaults, hysteresis, simulation runs).

Still kept equal by tests/test_schema.py rather than generated: the per-controller and
per-task gain sets of the ``allOf`` branches and the per-arm branches (joint counts, named
poses, flanges).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

SCHEMA_FILE = Path(__file__).with_name("gains.schema.json")
BOUND_KEYS = ("minimum", "exclusiveMinimum", "maximum", "exclusiveMaximum")


def _range_node(node: dict, limits) -> None:
    """Set ``node``'s bounds to ``limits`` (a :class:`qverify.config.Range`), in place, in
    the file's key order: title, description, type (or ``anyOf``), bounds, the rest."""
    rest = {k: v for k, v in node.items() if k not in (*BOUND_KEYS, "type", "anyOf")}
    head = {k: rest.pop(k) for k in ("title", "description") if k in rest}
    if limits.tiny:
        bounds = {
            "anyOf": [
                {"const": 0},
                {"type": "number", "minimum": limits.tiny, "maximum": limits.high},
                {"type": "number", "minimum": limits.low, "maximum": -limits.tiny},
            ]
        }
    else:
        bounds = {
            "type": node.get("type", "number"),
            "exclusiveMinimum" if limits.low_open else "minimum": limits.low,
            "exclusiveMaximum" if limits.high_open else "maximum": limits.high,
        }
    node.clear()
    node.update({**head, **bounds, **rest})


def _ref(schema: dict, node: dict) -> dict:
    while "$ref" in node:
        node = schema["$defs"][node["$ref"].removeprefix("#/$defs/")]
    return node


def _mapping_nodes(schema: dict) -> dict[str, dict]:
    """The schema node of each mapping :data:`qverify.config.KEYS` declares, by key path."""
    top = schema["properties"]
    requirements = top["requirements"]
    waypoints = top["trajectory"]["properties"]["waypoints"]
    return {
        "": schema,
        "trajectory": top["trajectory"],
        "trajectory.waypoints[]": _ref(schema, waypoints["items"]),
        "orientation": schema["$defs"]["orientation"],
        "requirements": requirements,
        "requirements.initial_error": requirements["properties"]["initial_error"],
        "requirements.tolerance": requirements["properties"]["tolerance"],
        "requirements.computation_delay": requirements["properties"]["computation_delay"],
        "controller_model": top["controller_model"],
        "simulation": top["simulation"],
    }


def generate(template: dict) -> dict:
    """The schema: ``template`` (its prose and shape) with every fact generated from the
    declarations (module docstring). Raises ``ValueError`` for a declared key the template
    has no node for."""
    from qverify.arms import BUNDLED_ARMS
    from qverify.config import (
        DEFAULT_HYSTERESIS,
        DEFAULT_SIMULATION_RUNS,
        KEYS,
        LIMITS,
        MAX_SIMULATION_RUNS,
        MAX_WAYPOINTS,
        Range,
        Requirements,
    )
    from qverify.gains import ALL_GAINS
    from qverify.kinematics import TASK_ROWS
    from qverify.timelaw import TIME_LAWS
    from qverify.trajectory import INTERPOLATIONS

    schema = json.loads(json.dumps(template))
    top = schema["properties"]
    trajectory = top["trajectory"]["properties"]
    requirements = top["requirements"]["properties"]
    defs = schema["$defs"]
    waypoint = _ref(schema, trajectory["waypoints"]["items"])["properties"]
    orientation = defs["orientation"]["properties"]

    # Keys: each declared mapping's properties, required keys, no others.
    for path, keys in KEYS.items():
        node = _mapping_nodes(schema)[path]
        properties = node.setdefault("properties", {})
        missing = [k for k in keys if k not in properties]
        if missing:
            raise ValueError(
                f"{path or 'the top level'}: the schema has no node for {missing}; write its "
                "title and description in the template first"
            )
        node["properties"] = {k: properties[k] for k in keys}  # the declared keys, in order
        required = [k for k, needed in keys.items() if needed]
        if required:
            node["required"] = required
        else:
            node.pop("required", None)
        node["additionalProperties"] = False

    # Ranges.
    nodes = {
        "hysteresis": top["hysteresis"],
        "duration": waypoint["duration"],
        "position": _ref(schema, waypoint["position"]["items"]),
        "quaternion": _ref(schema, orientation["wxyz"]["items"]),
        "axis": _ref(schema, orientation["axis_angle_deg"]["prefixItems"][0]),
        "angle_deg": _ref(schema, orientation["rpy_deg"]["items"]),
        "start_q": _ref(schema, trajectory["start_q"]["anyOf"][1]["items"]),
        "payload_scale": top["controller_model"]["properties"]["payload_scale"],
        "gain": defs["gain_entry"],
        "gain_squared": defs["gain_squared_entry"],
    }
    for name in ("min_singularity_margin", "control_rate_hz", "settle_time_s"):
        nodes[name] = requirements[name]
    for section in ("initial_error", "tolerance", "computation_delay"):
        for name, node in requirements[section]["properties"].items():
            nodes[f"{section}.{name}"] = node
    if set(nodes) != set(LIMITS):
        raise ValueError(
            f"LIMITS and the schema's range nodes differ: {sorted(set(nodes) ^ set(LIMITS))}"
        )
    for name, node in nodes.items():
        _range_node(node, LIMITS[name])
    for name in ("gain", "gain_squared"):  # off the diagonal: any magnitude in the range
        _range_node(defs[f"{name}_off_diagonal"], Range(LIMITS[name].low, LIMITS[name].high))
    runs = top["simulation"]["properties"]["runs"]
    runs["minimum"], runs["maximum"] = 1, MAX_SIMULATION_RUNS
    trajectory["waypoints"]["maxItems"] = MAX_WAYPOINTS

    # Enums and defaults.
    top["controller"]["enum"] = list(ALL_GAINS)
    top["task"]["enum"] = list(TASK_ROWS)
    trajectory["interpolation"]["enum"] = list(INTERPOLATIONS)
    trajectory["time_law"]["enum"] = list(TIME_LAWS)
    top["arm"]["anyOf"][0]["enum"] = list(BUNDLED_ARMS)
    defaults = Requirements()
    top["hysteresis"]["default"] = DEFAULT_HYSTERESIS
    runs["default"] = DEFAULT_SIMULATION_RUNS
    for name, node in requirements["initial_error"]["properties"].items():
        node["default"] = getattr(defaults, name)
    for name, node in requirements["tolerance"]["properties"].items():
        node["default"] = getattr(defaults, f"tolerance_{name}")
    requirements["min_singularity_margin"]["default"] = defaults.min_singularity_margin
    return schema


def schema_text(schema: dict) -> str:
    """The file's text: 2-space JSON, non-ASCII kept, a final newline."""
    return json.dumps(schema, indent=2, ensure_ascii=False) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if the file is stale")
    args = parser.parse_args(argv)
    current = SCHEMA_FILE.read_text(encoding="utf-8")
    wanted = generate(json.loads(current))
    if args.check:
        if json.loads(current) != wanted:
            print(f"{SCHEMA_FILE}: stale; run {Path(__file__).as_posix()}", file=sys.stderr)
            return 1
        return 0
    SCHEMA_FILE.write_text(schema_text(wanted), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
