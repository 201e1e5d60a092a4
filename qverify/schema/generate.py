"""Generate ``gains.schema.json`` from the validator's declarations.

    .venv/bin/python -m qverify.schema.generate          # rewrite the schema
    .venv/bin/python -m qverify.schema.generate --check  # exit 1 if the file is stale

One source of truth (STYLE.md habit 11, issue 20 item 6): every node of the schema is built
here from what :mod:`qverify.config` validates with, and from nothing else (no template):

- every mapping, its keys, kinds, required keys, titles, descriptions (a unit added from the
  range), ranges, enums, defaults and the rules between keys (exactly one of, not both,
  needs), from :data:`qverify.config_fields.SECTIONS` and :data:`~qverify.config_fields.LIMITS`;
- the numbers of lists (``$defs``), from :data:`~qverify.config_fields.ITEMS`; each gain's
  forms, size and range from :data:`~qverify.config_fields.GAINS`;
- the per-controller gain sets and the gains each task requires (the ``allOf`` branches), from
  :data:`qverify.gains.ALL_GAINS` and :data:`qverify.gains.TASK_GAINS`, which the validator
  reads; a task's branch applies without ``task`` given when it is the declared default;
- one branch per bundled arm, from its model as the validator loads it
  (:func:`qverify.arms.load_arm`): the flange, the named poses, the joint count of
  ``start_q``, ``Kv`` and ``Kn``, the tasks it can do (at most as many rows as joints) and
  where the self-motion gain is refused (no more joints than the task's rows).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

SCHEMA_FILE = Path(__file__).with_name("gains.schema.json")
DRAFT = "https://json-schema.org/draft/2020-12/schema"


def _ref(name: str) -> dict:
    return {"$ref": f"#/$defs/{name}"}


def _with_unit(description: str, limits) -> str:
    return f"{description} Unit: {limits.bare_unit}." if limits.bare_unit else description


def _bounds(limits) -> dict:
    """A :class:`~qverify.config_fields.Range` as schema keywords (a range with a ``tiny``
    magnitude: ``0``, or a magnitude in ``[tiny, high]`` of either sign)."""
    if limits.tiny:
        return {
            "anyOf": [
                {"const": 0},
                {"type": "number", "minimum": limits.tiny, "maximum": limits.high},
                {"type": "number", "minimum": limits.low, "maximum": -limits.tiny},
            ]
        }
    return {
        "type": "number",
        "exclusiveMinimum" if limits.low_open else "minimum": limits.low,
        "exclusiveMaximum" if limits.high_open else "maximum": limits.high,
    }


def _head(title: str | None, description: str) -> dict:
    head = {} if title is None else {"title": title}
    if description:
        head["description"] = description
    return head


def _item(spec, name: str) -> dict:
    item = spec.ITEMS[name]
    return {**_head(item.title, _with_unit(item.description, item.range)), **_bounds(item.range)}


def _gain(spec, name: str, size: int | None) -> dict:
    """Gain ``name``'s forms; ``size`` is the joint count of an n×n gain (None: any)."""
    gain = spec.GAINS[name]
    side = size if gain.joint_sized else 3
    count = {"minItems": 1} if side is None else {"minItems": side, "maxItems": side}
    entry, off = f"{gain.limit}_entry", f"{gain.limit}_off_diagonal"
    forms: list[dict] = [_ref(entry)]
    if gain.diagonal:
        forms.append({"type": "array", "items": _ref(entry), **count})
    row = {"type": "array", "items": _ref(off), **count}
    forms.append({"type": "array", "items": row, **count})
    unit = gain.range.unit
    return {**_head(f"{name} {unit}", _with_unit(gain.description, gain.range)), "anyOf": forms}


def _field(spec, path: str, field) -> dict:
    title = field.name if field.title == "" else field.title
    kind = field.kind
    if kind == "number":
        node = {**_head(title, _with_unit(field.description, field.range)), **_bounds(field.range)}
        if field.whole:
            node["type"] = "integer"  # JSON Schema's integer: 2.0 is one, as for the validator
    elif kind == "integer":
        low, high = field.bounds
        node = {**_head(title, field.description), "type": "integer", "minimum": low,
                "maximum": high}  # fmt: skip
    elif kind == "choice":
        node = {**_head(title, field.description), "enum": list(field.choices())}
    elif kind == "text":
        node = {**_head(title, field.description), "type": "string"}
    elif kind == "arm":
        node = {
            **_head(title, field.description),
            "anyOf": [
                {"enum": list(field.choices())},
                {"type": "string", "pattern": spec.URDF_PATTERN},
            ],
        }
    elif kind == "start_q":
        node = {
            **_head(title, field.description),
            "anyOf": [
                {"type": "string"},
                {"type": "array", "items": _ref(field.item), "minItems": 1},
            ],
        }
    elif kind == "vector":
        if isinstance(field.item, tuple):
            node = {
                **_head(title, field.description),
                "type": "array",
                "prefixItems": [_ref(name) for name in field.item],
                "minItems": len(field.item),
                "maxItems": len(field.item),
                "items": False,
            }
        else:
            node = {
                **_head(title, _with_unit(field.description, field.range)),
                "type": "array",
                "items": _ref(field.item),
                "minItems": field.size,
                "maxItems": field.size,
            }
    elif kind == "section":
        node = _section(spec, spec.section_of(path, field.name), title, field.description)
    elif kind == "list":
        section = spec.SECTIONS[spec.section_of(path, field.name)]
        node = {
            **_head(title, field.description),
            "type": ["array", "null"],
            "items": _ref(section.schema_def),
            "maxItems": field.size,
        }
    elif kind == "orientation":
        node = {**_ref(spec.SECTIONS["orientation"].schema_def),
                **_head(title, field.description)}  # fmt: skip
    elif kind == "gains":
        names = [name for name in spec.GAINS if name in _all_gain_names()]
        node = {
            **_head(title, field.description),
            "type": "object",
            "properties": {name: _gain(spec, name, None) for name in names},
        }
    else:  # pragma: no cover - Field refuses an unknown kind
        raise ValueError(f"{path}.{field.name}: unknown kind {kind!r}")
    if field.default is not spec.NO_DEFAULT:
        node["default"] = field.default
    return node


def _section(spec, path: str, title: str | None, description: str) -> dict:
    section = spec.SECTIONS[path]
    node: dict[str, Any] = {**_head(title, description), "type": "object",
                            "additionalProperties": False}  # fmt: skip
    required = [f.name for f in section.fields if f.required]
    if required:
        node["required"] = required
    if section.exactly_one:
        node["minProperties"] = node["maxProperties"] = 1
    if section.exclusive:
        node["allOf"] = [{"not": {"required": list(pair)}} for pair in section.exclusive]
    if section.needs:
        node["dependentRequired"] = {key: [needed] for key, needed, _ in section.needs}
    node["properties"] = {f.name: _field(spec, path, f) for f in section.fields}
    return node


def _all_gain_names() -> set[str]:
    from qverify.gains import ALL_GAINS

    return set().union(*ALL_GAINS.values())


def _condition(spec, controller: str, task: str | None = None) -> dict:
    """``if`` the controller (and the task) are these; a task that is the default applies
    when ``task`` is left out."""
    properties = {"controller": {"const": controller}}
    required = ["controller"]
    if task is not None:
        properties["task"] = {"const": task}
        if task != spec.field("task").default:
            required.append("task")
    return {"properties": properties, "required": required}


def _controller_branches(spec) -> list[dict]:
    from qverify.gains import ALL_GAINS, TASK_GAINS

    branches = [
        {
            "if": _condition(spec, controller),
            "then": {"properties": {"gains": {"properties": dict.fromkeys(gains, True),
                                              "additionalProperties": False}}},
        }  # fmt: skip
        for controller, gains in ALL_GAINS.items()
    ]
    branches += [
        {
            "if": _condition(spec, controller, task),
            "then": {"properties": {"gains": {"required": list(gains)}}},
        }
        for (controller, task), gains in TASK_GAINS.items()
    ]
    return branches


def _arm_branches(spec) -> list[dict]:
    from qverify.arms import load_arm
    from qverify.gains import ALL_GAINS

    joint_sized = [n for n, g in spec.GAINS.items() if g.joint_sized and n in _all_gain_names()]
    branches = []
    for arm in spec.field("arm").choices():
        chain = load_arm(arm)
        tasks = spec.tasks_for_joints(chain.dof)
        then: dict[str, Any] = {
            "properties": {
                "end_effector": {"const": chain.tool_name},
                "trajectory": {
                    "properties": {
                        "start_q": {
                            "anyOf": [
                                {"enum": sorted(chain.named_poses)},
                                {"type": "array", "minItems": chain.dof, "maxItems": chain.dof},
                            ]
                        }
                    }
                },
                "gains": {"properties": {n: _gain(spec, n, chain.dof) for n in joint_sized}},
            }
        }
        if tasks != spec.field("task").choices():
            then["properties"]["task"] = {"enum": list(tasks)}
            if spec.field("task").default not in tasks:
                then["required"] = ["task"]
        no_self_motion = [
            {
                "if": _condition(spec, controller, task),
                "then": {
                    "properties": {
                        "gains": {
                            "not": {"required": [spec.SELF_MOTION_GAIN]},
                            "description": f"{arm} has {chain.dof} joints and the {task} task "
                            f"{spec.task_rows(task)} rows: no self-motion, so no "
                            f"{spec.SELF_MOTION_GAIN}",
                        }
                    }
                },
            }
            for controller, gains in ALL_GAINS.items()
            if spec.SELF_MOTION_GAIN in gains
            for task in tasks
            if chain.dof <= spec.task_rows(task)
        ]
        if no_self_motion:
            then["allOf"] = no_self_motion
        branches.append({"if": {"properties": {"arm": {"const": arm}}, "required": ["arm"]},
                         "then": then})  # fmt: skip
    return branches


def generate() -> dict:
    """The schema, from :mod:`qverify.config_fields` and the library (module docstring)."""
    from qverify import config_fields as spec

    root = spec.SECTIONS[""]
    schema = {"$schema": DRAFT, **_section(spec, "", root.title, root.description)}
    schema["allOf"] = _controller_branches(spec) + _arm_branches(spec)
    defs = {name: _item(spec, name) for name in spec.ITEMS}
    for path, section in spec.SECTIONS.items():
        if section.schema_def:
            defs[section.schema_def] = _section(spec, path, section.title, section.description)
    schema["$defs"] = defs
    return schema


def schema_text(schema: dict) -> str:
    """The file's text: 2-space JSON, non-ASCII kept, a final newline."""
    return json.dumps(schema, indent=2, ensure_ascii=False) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if the file is stale")
    args = parser.parse_args(argv)
    wanted = schema_text(generate())
    if args.check:
        current = SCHEMA_FILE.read_text(encoding="utf-8") if SCHEMA_FILE.exists() else ""
        if current != wanted:
            print(f"{SCHEMA_FILE}: stale; run python -m qverify.schema.generate", file=sys.stderr)
            return 1
        return 0
    SCHEMA_FILE.write_text(wanted, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
