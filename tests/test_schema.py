"""The JSON Schema of gains.yaml (``qverify/schema/gains.schema.json``): it is a valid draft
2020-12 schema, it accepts every example, it refuses the invalid files of the CLI tests, and
it agrees with ``qverify/config.py`` on every key, enum, range and default, it is the
generator's output from the declarations the validator reads (``qverify/config_fields.py``),
a declaration changed or added changes both, and the schema and ``check`` accept the same
documents over every example and every case of the suite."""

from __future__ import annotations

import copy
import dataclasses
import inspect
import json
import pathlib

import jsonschema
import pytest
import yaml

from qverify import config_fields as fields
from qverify.arms import BUNDLED_ARMS, load_arm
from qverify.cli import main
from qverify.config import (
    DEFAULT_HYSTERESIS,
    DEFAULT_SIMULATION_RUNS,
    KEYS,
    LIMITS,
    MAX_SIMULATION_RUNS,
    MAX_WAYPOINTS,
    ConfigError,
    Range,
    Requirements,
    parse_config,
    schema_path,
)
from qverify.gains import ALL_GAINS, TASK_GAINS
from qverify.kinematics import TASK_ROWS
from qverify.schema import generate
from qverify.timelaw import TIME_LAWS
from qverify.trajectory import INTERPOLATIONS
from tests.test_gate_cli import BASE as SMALL_BASE
from tests.test_gate_cli import INVALID_EDITS
from tests.test_hostile_input import BASE as EXAMPLE_BASE
from tests.test_hostile_input import OUT_OF_RANGE_EDITS

ROOT = pathlib.Path(__file__).parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.yaml"))
SCHEMA = json.loads(schema_path().read_text(encoding="utf-8"))
VALIDATOR = jsonschema.Draft202012Validator(SCHEMA)


def _valid(document) -> bool:
    return VALIDATOR.is_valid(document)


def _resolve(node: dict) -> dict:
    while "$ref" in node:
        name = node["$ref"].removeprefix("#/$defs/")
        node = {**SCHEMA["$defs"][name], **{k: v for k, v in node.items() if k != "$ref"}}
    return node


def _closed_objects(node: dict, path: str = "", found: dict | None = None) -> dict:
    """Every object of the schema that lists its keys (``additionalProperties: false``), by
    key path (``[]`` for a list item): path -> (keys, required keys)."""
    found = {} if found is None else found
    node = _resolve(node)
    if node.get("additionalProperties") is False and "properties" in node:
        found[path] = (set(node["properties"]), set(node.get("required", [])))
    for name, child in node.get("properties", {}).items():
        if isinstance(child, dict):
            _closed_objects(child, f"{path}.{name}" if path else name, found)
    if isinstance(node.get("items"), dict):
        _closed_objects(node["items"], f"{path}[]", found)
    return found


def _config_objects() -> dict:
    """The same from config.py's table (``orientation`` stands for both waypoint forms)."""
    expected = {}
    for path, keys in KEYS.items():
        paths = (
            ["trajectory.waypoints[].orientation", "trajectory.waypoints[].delta_orientation"]
            if path == "orientation"
            else [path]
        )
        for each in paths:
            expected[each] = (set(keys), {k for k, required in keys.items() if required})
    return expected


# ------------------------------------------------------------------- the schema itself


def test_the_schema_is_valid_draft_2020_12_and_installed_with_the_package():
    jsonschema.Draft202012Validator.check_schema(SCHEMA)
    assert SCHEMA["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    import qverify

    assert schema_path().parent == pathlib.Path(qverify.__file__).parent / "schema"
    pyproject = (ROOT / "pyproject.toml").read_text()
    assert '"schema/*.json"' in pyproject  # package data, so a wheel carries it


def test_every_key_has_a_title_and_a_description():
    def visit(node, path):
        node = _resolve(node)
        for name, child in node.get("properties", {}).items():
            child = _resolve(child)
            where = f"{path}.{name}" if path else name
            assert child.get("title") or path.endswith("gains"), where
            assert child.get("description"), where
            visit(child, where)
        if isinstance(node.get("items"), dict):
            visit(node["items"], f"{path}[]")

    visit(SCHEMA, "")


def test_qverify_schema_prints_the_schema_and_its_path(capsys):
    assert main(["schema"]) == 0
    assert json.loads(capsys.readouterr().out) == SCHEMA
    assert main(["schema", "--path"]) == 0
    printed = pathlib.Path(capsys.readouterr().out.strip())
    assert printed == schema_path() and printed.is_file()


# ------------------------------------------------------------- examples and invalid files


@pytest.mark.parametrize("example", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_every_example_is_valid(example):
    text = example.read_text()
    errors = [e.message for e in VALIDATOR.iter_errors(yaml.safe_load(text))]
    assert errors == []
    from ruamel.yaml import YAML  # YAML 1.2, as check-jsonschema reads a file

    assert _valid(json.loads(json.dumps(YAML(typ="safe").load(text))))


# Invalid for qverify, but beyond what a schema can say (the reason is given).
BEYOND_THE_SCHEMA = {
    "invalid YAML": "the file does not parse: no document to validate",
    "the limit is 600 s": "the sum of the durations",
}


def _refused_by_qverify(text: str) -> None:
    with pytest.raises(ConfigError):
        parse_config(text, "g.yaml")


def _document(text: str):
    try:
        return yaml.safe_load(text)
    except (yaml.YAMLError, ValueError):  # ValueError: an integer of more than 4300 digits
        return None


@pytest.mark.parametrize(
    ("edit", "message"),
    [(edit, message) for edit, _, _, message in INVALID_EDITS],
    ids=[message for *_, message in INVALID_EDITS],
)
def test_the_schema_refuses_the_invalid_files_of_the_cli_tests(edit, message):
    text = edit(SMALL_BASE)
    _refused_by_qverify(text)
    document = _document(text)
    if message in BEYOND_THE_SCHEMA:
        assert document is None or _valid(document)
        return
    assert document is not None and not _valid(document), message


@pytest.mark.parametrize(("old", "new", "key", "fragment"), OUT_OF_RANGE_EDITS)
def test_the_schema_refuses_numbers_outside_their_range(old, new, key, fragment):
    text = EXAMPLE_BASE.replace(old, new)
    _refused_by_qverify(text)
    document = _document(text)
    if document is None:  # more digits than Python reads: no YAML loader gets a number
        assert len(new) > 4300
        return
    if new.endswith(".nan"):
        # Beyond the schema: NaN is no JSON number, and a validator's range comparisons are
        # all false for it, so it passes; qverify refuses it (above).
        assert _valid(document)
        return
    assert not _valid(document), (key, new)


@pytest.mark.parametrize(
    ("old", "new"),
    [
        ("Kv: 40", "Kv: 4e1"),  # YAML 1.1 reads text: refused by both as PyYAML loads it
        ("duration: 2.0", "duration: 2,5"),
        ("controller: rmrc", "controller: rmrc\nKn: 3"),
        ("Ko: [8, 8, 8]", "Ko: [8, 8, 8]\n  Kn: 3"),  # the RMRC has no Kn
        ("task: pose", "task: joint"),
        ("interpolation: slerp", "interpolation: linear"),
        ("time_law: quintic", "time_law: cubic"),
        ("orientation_lift: continuous", "orientation_lift: smooth"),
        ("controller: rmrc", "controller: rmrc\nhysteresis: 1.0"),
        ("  Kv: 40", "  Kv: [40, 40, 40]"),  # a diagonal of 3 for 6 joints
        ("duration: 2.0", "duration: 2.0\n      position: [0, 0, 0]"),  # both position forms
        ("arm: puma560", "arm: puma560.stl"),
    ],
)
def test_the_schema_refuses_what_qverify_refuses(old, new):
    assert old in EXAMPLE_BASE
    text = EXAMPLE_BASE.replace(old, new, 1)
    _refused_by_qverify(text)
    assert not _valid(_document(text)), new


def test_a_pose_task_on_a_three_joint_arm_is_refused():
    text = (ROOT / "examples" / "spherical_wrist.yaml").read_text()
    assert "task: orientation" in text
    wrong = text.replace("task: orientation", "task: pose")
    _refused_by_qverify(wrong)
    assert not _valid(yaml.safe_load(wrong))
    without = yaml.safe_load(text)
    del without["task"]  # the default is pose
    assert not _valid(without)


# ------------------------------------------------------------ schema and config agree


def test_the_schema_and_config_have_the_same_keys():
    assert _closed_objects(SCHEMA) == _config_objects()


def test_an_unknown_key_anywhere_is_refused_by_both_at_the_same_path():
    """Each closed object of the schema gets a key it does not list, in a valid example:
    both refuse, and qverify's error names that path."""
    example = yaml.safe_load((ROOT / "examples" / "puma560_rac.yaml").read_text())
    example["trajectory"]["waypoints"][0]["orientation"] = {"rpy_deg": [0, 0, 10]}
    del example["trajectory"]["waypoints"][0]["delta_orientation"]
    example["controller_model"] = {"payload_scale": 1.0}
    example["simulation"] = {"runs": 2}
    example["requirements"].setdefault("control_rate_hz", 1000)
    example["requirements"]["computation_delay"] = {"samples": 1}
    assert _valid(example)
    parse_config(yaml.safe_dump(example), "g.yaml")
    for path in _closed_objects(SCHEMA):
        if path.endswith("delta_orientation"):
            continue  # the same object as orientation (one waypoint holds one of the two)
        document = copy.deepcopy(example)
        node = document
        for part in [p for p in path.replace("[]", ".0").split(".") if p]:
            node = node[int(part)] if part.isdigit() else node[part]
        node["bogus_key"] = 1
        assert not _valid(document), path
        with pytest.raises(ConfigError) as info:
            parse_config(yaml.safe_dump(document), "g.yaml")
        expected = ".".join(p for p in [path.replace("[]", "[0]"), "bogus_key"] if p)
        assert expected in [e.key for e in info.value.errors], (path, str(info.value))


def test_a_missing_required_key_is_refused_by_both():
    example = yaml.safe_load(EXAMPLE_BASE)
    for path, (_, required) in _closed_objects(SCHEMA).items():
        for name in required:
            document = copy.deepcopy(example)
            node = document
            for part in [p for p in path.replace("[]", ".0").split(".") if p]:
                node = node[int(part)] if part.isdigit() else node[part]
            del node[name]
            assert not _valid(document), (path, name)
            _refused_by_qverify(yaml.safe_dump(document))


def test_gains_per_controller_and_task_agree_with_qverify_gains():
    branches = [b for b in SCHEMA["allOf"] if "gains" in b["then"].get("properties", {})]
    allowed, required = {}, {}
    for branch in branches:
        condition = branch["if"]["properties"]
        gains = branch["then"]["properties"]["gains"]
        if set(condition) == {"controller"}:
            allowed[condition["controller"]["const"]] = set(gains["properties"])
            assert gains["additionalProperties"] is False
        elif set(condition) == {"controller", "task"}:
            key = (condition["controller"]["const"], condition["task"]["const"])
            required[key] = tuple(gains["required"])
    assert allowed == {c: set(g) for c, g in ALL_GAINS.items()}
    assert required == TASK_GAINS
    assert set(SCHEMA["properties"]["gains"]["properties"]) == set().union(*ALL_GAINS.values())


def test_enums_agree_with_the_library():
    top = SCHEMA["properties"]
    trajectory = top["trajectory"]["properties"]
    assert top["controller"]["enum"] == list(ALL_GAINS)
    assert top["task"]["enum"] == list(TASK_ROWS)
    assert trajectory["interpolation"]["enum"] == list(INTERPOLATIONS)
    assert trajectory["time_law"]["enum"] == list(TIME_LAWS)
    assert top["arm"]["anyOf"][0]["enum"] == list(BUNDLED_ARMS)
    for lift in top["orientation_lift"]["enum"]:  # each accepted by qverify
        parse_config(SMALL_BASE + f"orientation_lift: {lift}\n", "g.yaml")


def _schema_range(node: dict) -> Range:
    node = _resolve(node)
    if "anyOf" in node:  # 0, or of magnitude at least tiny
        zero, positive, negative = node["anyOf"]
        assert zero == {"const": 0} and positive["maximum"] == -negative["minimum"]
        return Range(negative["minimum"], positive["maximum"], tiny=positive["minimum"])
    low = node.get("minimum", node.get("exclusiveMinimum"))
    high = node.get("maximum", node.get("exclusiveMaximum"))
    return Range(
        low, high, low_open="exclusiveMinimum" in node, high_open="exclusiveMaximum" in node
    )


def _same(schema: Range, limits: Range) -> bool:
    return (schema.low, schema.high, schema.low_open, schema.high_open, schema.tiny) == (
        limits.low,
        limits.high,
        limits.low_open,
        limits.high_open,
        limits.tiny,
    )


def test_ranges_agree_with_config_limits():
    top = SCHEMA["properties"]
    requirements = top["requirements"]["properties"]
    waypoint = _resolve(SCHEMA["$defs"]["waypoint"])["properties"]
    orientation = SCHEMA["$defs"]["orientation"]["properties"]
    pairs = {
        "hysteresis": top["hysteresis"],
        "duration": waypoint["duration"],
        "position": waypoint["position"]["items"],
        "quaternion": orientation["wxyz"]["items"],
        "axis": orientation["axis_angle_deg"]["prefixItems"][0],
        "angle_deg": orientation["rpy_deg"]["items"],
        "start_q": top["trajectory"]["properties"]["start_q"]["anyOf"][1]["items"],
        "payload_scale": top["controller_model"]["properties"]["payload_scale"],
        "gain": SCHEMA["$defs"]["gain_entry"],
        "gain_squared": SCHEMA["$defs"]["gain_squared_entry"],
    }
    for name in ("min_singularity_margin", "control_rate_hz", "settle_time_s"):
        pairs[name] = requirements[name]
    for section in ("initial_error", "tolerance", "computation_delay"):
        for name, node in requirements[section]["properties"].items():
            pairs[f"{section}.{name}"] = node
    assert set(pairs) == set(LIMITS)  # every range of config.py is in the schema
    for name, node in pairs.items():
        assert _same(_schema_range(node), LIMITS[name]), name
    assert orientation["axis_angle_deg"]["prefixItems"][3] == {"$ref": "#/$defs/angle_deg"}
    for name in ("gain", "gain_squared"):  # off the diagonal: any magnitude in the range
        off = _schema_range(SCHEMA["$defs"][f"{name}_off_diagonal"])
        assert _same(off, Range(LIMITS[name].low, LIMITS[name].high))
    runs = top["simulation"]["properties"]["runs"]
    assert (runs["minimum"], runs["maximum"]) == (1, MAX_SIMULATION_RUNS)
    assert top["trajectory"]["properties"]["waypoints"]["maxItems"] == MAX_WAYPOINTS


def test_defaults_agree_with_config():
    top = SCHEMA["properties"]
    requirements = top["requirements"]["properties"]
    defaults = Requirements()
    assert top["hysteresis"]["default"] == DEFAULT_HYSTERESIS
    assert top["simulation"]["properties"]["runs"]["default"] == DEFAULT_SIMULATION_RUNS
    for name, node in requirements["initial_error"]["properties"].items():
        assert node["default"] == getattr(defaults, name)
    for name, node in requirements["tolerance"]["properties"].items():
        assert node["default"] == getattr(defaults, f"tolerance_{name}")
    assert requirements["min_singularity_margin"]["default"] == defaults.min_singularity_margin
    config = parse_config(SMALL_BASE, "g.yaml")  # what qverify takes when a key is left out
    assert top["task"]["default"] == config.task
    assert top["orientation_lift"]["default"] == config.lift
    assert top["trajectory"]["properties"]["interpolation"]["default"] == (
        config.trajectory.interpolation
    )
    time_law = top["trajectory"]["properties"]["time_law"]["default"]
    assert time_law == config.trajectory.time_law_name
    assert top["controller_model"]["properties"]["payload_scale"]["default"] == (
        config.payload_scale
    )


def test_bundled_arms_poses_sizes_and_flanges_agree_with_the_models():
    branches = {
        b["if"]["properties"]["arm"]["const"]: b["then"]
        for b in SCHEMA["allOf"]
        if "arm" in b["if"]["properties"]
    }
    assert set(branches) == set(BUNDLED_ARMS)
    for arm, then in branches.items():
        chain = load_arm(arm)
        properties = then["properties"]
        assert properties["end_effector"] == {"const": chain.tool_name}
        poses, vector = properties["trajectory"]["properties"]["start_q"]["anyOf"]
        assert poses["enum"] == sorted(chain.named_poses)
        assert vector["minItems"] == vector["maxItems"] == chain.dof
        for gain in ("Kv", "Kn"):
            number, diagonal, matrix = properties["gains"]["properties"][gain]["anyOf"]
            assert diagonal["minItems"] == diagonal["maxItems"] == chain.dof
            assert matrix["minItems"] == matrix["items"]["maxItems"] == chain.dof
        if chain.dof < 6:
            assert "pose" not in properties["task"]["enum"] and then["required"] == ["task"]


# ------------------------------------------- the schema and check accept the same documents


def _accepted_by_qverify(text: str) -> bool:
    try:
        parse_config(text, "g.yaml", ROOT / "examples")
    except ConfigError:
        return False
    return True


def _suite_cases() -> list[tuple[str, str]]:
    """Every gains text of the suite: the examples, each edit of the CLI and hostile-input
    tests, and the edits of this file, with the round-two cases (issue 21)."""
    cases = [(p.name, p.read_text()) for p in EXAMPLES]
    cases += [(message, edit(SMALL_BASE)) for edit, _, _, message in INVALID_EDITS]
    cases += [(f"{key}: {new[:30]}", EXAMPLE_BASE.replace(old, new))
              for old, new, key, _ in OUT_OF_RANGE_EDITS]
    rac = (ROOT / "examples" / "puma560_rac.yaml").read_text()
    wrist = (ROOT / "examples" / "spherical_wrist.yaml").read_text()
    cases += [
        ("kv diagonal", rac.replace("kv: 20", "kv: [20, 21, 22]")),
        ("kv matrix", rac.replace("kv: 20", "kv: [[20, 0, 0], [0, 20, 0], [0, 0, 20]]")),
        ("Kn on the 6-joint PUMA, pose task", rac.replace("gains:\n", "gains:\n  Kn: 3\n", 1)),
        ("Kn on the PUMA, position task",
         rac.replace("gains:\n", "gains:\n  Kn: 3\n", 1).replace(
             "controller: rac", "controller: rac\ntask: position")),
        ("pose task on the wrist", wrist.replace("task: orientation", "task: pose")),
    ]
    return cases + _arm_cases() + _rule_cases()


def _arm_cases() -> list[tuple[str, str]]:
    """Per bundled arm (the branches generated from each model): what the schema says of it
    (joint counts, named poses, flange, tasks, the self-motion gain) against qverify."""
    cases = []
    for arm in BUNDLED_ARMS:
        chain = load_arm(arm)
        pose = sorted(chain.named_poses)[0]
        task = "pose" if chain.dof >= 6 else "orientation"
        rac = ("{Kpp: 100, Kvp: 20, Kpo: 100, kv: 20}" if task == "pose"
               else "{Kpo: 100, kv: 20}")  # fmt: skip

        def text(gains=rac, controller="rac", start=pose, task=task, extra="", arm=arm):
            return (f"arm: {arm}\ncontroller: {controller}\ntask: {task}\ngains: {gains}\n"
                    f"trajectory:\n  start_q: {start}\n  waypoints: []\n{extra}")  # fmt: skip

        n = chain.dof
        cases += [
            (f"{arm}: valid", text()),
            (f"{arm}: the flange named", text(extra=f"end_effector: {chain.tool_name}\n")),
            (f"{arm}: unknown pose", text(start="nowhere")),
            (f"{arm}: start_q of n + 1", text(start=str([0.0] * (n + 1)))),
            (f"{arm}: Kn", text(gains=rac.replace("}", ", Kn: 3}"))),
            (f"{arm}: Kn diagonal of n", text(gains=rac.replace("}", f", Kn: {[3] * n}}}"))),
            (f"{arm}: Kn diagonal of n - 1",
             text(gains=rac.replace("}", f", Kn: {[3] * (n - 1)}}}"))),
            (f"{arm}: rmrc Kv diagonal of n",
             text(gains=f"{{Kp: 8, Ko: 8, Kv: {[40] * n}}}", controller="rmrc")),
            (f"{arm}: rmrc Kv matrix of n - 1",
             text(gains=f"{{Kp: 8, Ko: 8, Kv: {[[40] * (n - 1)] * (n - 1)}}}",
                  controller="rmrc")),
            (f"{arm}: pose task", text(gains="{Kpp: 100, Kvp: 20, Kpo: 100, kv: 20}",
                                        task="pose")),
            (f"{arm}: no task", text(gains="{Kpp: 100, Kvp: 20, Kpo: 100, kv: 20}")
             .replace(f"task: {task}\n", "")),
        ]
    return cases


def _rule_cases() -> list[tuple[str, str]]:
    """The rules between keys (exactly one of, not both, needs) and whole numbers."""
    assert "control_rate_hz" in EXAMPLE_BASE and "[0, 0, 1, 30]}" in EXAMPLE_BASE
    delay = EXAMPLE_BASE.replace("requirements:\n", "requirements:\n  computation_delay: {}\n", 1)
    no_rate = "\n".join(line for line in EXAMPLE_BASE.splitlines()
                        if "control_rate_hz" not in line) + "\n"  # fmt: skip
    return [
        ("delay: samples", delay.replace("{}", "{samples: 2}")),
        ("delay: samples 2.0", delay.replace("{}", "{samples: 2.0}")),
        ("delay: samples 1.5", delay.replace("{}", "{samples: 1.5}")),
        ("delay: seconds", delay.replace("{}", "{seconds: 0.002}")),
        ("delay: both", delay.replace("{}", "{samples: 1, seconds: 0.001}")),
        ("delay: neither", delay),
        ("delay without a rate",
         no_rate.replace("requirements:\n", "requirements:\n  computation_delay: {samples: 1}\n")),
        ("orientation: two forms",
         EXAMPLE_BASE.replace("[0, 0, 1, 30]}", "[0, 0, 1, 30], rpy_deg: [0, 0, 0]}", 1)),
        ("orientation: no form",
         EXAMPLE_BASE.replace("{axis_angle_deg: [0, 0, 1, 30]}", "{}", 1)),
        ("simulation.runs 2.0", EXAMPLE_BASE + "simulation: {runs: 2.0}\n"),
        ("simulation.runs 65", EXAMPLE_BASE + f"simulation: {{runs: {MAX_SIMULATION_RUNS + 1}}}\n"),
    ]


SUITE_CASES = _suite_cases()


@pytest.mark.parametrize(("name", "text"), SUITE_CASES, ids=[n for n, _ in SUITE_CASES])
def test_the_schema_and_check_accept_the_same_documents(name, text):
    """Every example and every case of the suite: the schema accepts a document exactly when
    qverify reads it, except where the reason lies beyond a JSON Schema (named in
    BEYOND_THE_SCHEMA, NaN, integers beyond what a YAML loader reads)."""
    document = _document(text)
    accepted = _accepted_by_qverify(text)
    if document is None:  # no YAML loader gets a document: nothing for a schema to say
        assert not accepted
        return
    if name in BEYOND_THE_SCHEMA or ".nan" in text:
        assert not accepted and _valid(document)
        return
    assert _valid(document) == accepted, (name, accepted)


def test_the_cases_cover_both_verdicts_and_every_bundled_arm():
    """The comparison above is not vacuous: both verdicts occur, per arm too."""
    verdicts = {_accepted_by_qverify(text) for _, text in SUITE_CASES}
    assert verdicts == {True, False}
    for arm in BUNDLED_ARMS:
        mine = [text for name, text in SUITE_CASES if name.startswith(f"{arm}: ")]
        assert {_accepted_by_qverify(text) for text in mine} == {True, False}, arm


def test_the_shipped_schema_is_what_the_generator_writes():
    """One source of truth (issue 20 item 6): every node of the schema is generated from the
    declarations the validator reads (qverify/config_fields.py, qverify.gains, the bundled
    arms' models); the file must be the generator's output, byte for byte (rerun
    ``python -m qverify.schema.generate`` after changing a declaration)."""
    text = schema_path().read_text(encoding="utf-8")
    assert generate.schema_text(generate.generate()) == text
    assert generate.main(["--check"]) == 0
    # Nothing hand-written is left to read: the generator takes no template.
    assert "template" not in inspect.signature(generate.generate).parameters
    assert not inspect.signature(generate.generate).parameters


def _with_field(monkeypatch, path: str, new: fields.Field) -> None:
    section = fields.SECTIONS[path]
    monkeypatch.setitem(
        fields.SECTIONS, path, dataclasses.replace(section, fields=(*section.fields, new))
    )


def test_a_field_declared_once_appears_in_the_schema_and_the_validator(monkeypatch):
    """A new number declared in the table (with a new range) is a key of the generated schema,
    with its title, description, unit and range, and the validator reads it: in range both
    accept the file; out of range both refuse it, qverify naming the key, the line, what was
    expected and what was found."""
    monkeypatch.setitem(fields.LIMITS, "max_torque_ratio", Range(0.0, 2.0, "(ratio)"))
    _with_field(monkeypatch, "requirements", fields.Field(
        "max_torque_ratio", "number", "Largest torque over the limit.",
        limit="max_torque_ratio", default=1.0))  # fmt: skip
    schema = generate.generate()
    node = schema["properties"]["requirements"]["properties"]["max_torque_ratio"]
    assert node == {"title": "max_torque_ratio",
                    "description": "Largest torque over the limit. Unit: ratio.",
                    "type": "number", "minimum": 0.0, "maximum": 2.0, "default": 1.0}  # fmt: skip
    assert "max_torque_ratio" in KEYS["requirements"]  # the validator's keys follow
    validator = jsonschema.Draft202012Validator(schema)
    good = EXAMPLE_BASE.replace("  settle_time_s: 4.5", "  settle_time_s: 4.5\n"
                                "  max_torque_ratio: 1.5")  # fmt: skip
    bad = good.replace("max_torque_ratio: 1.5", "max_torque_ratio: 3.5")
    assert validator.is_valid(yaml.safe_load(good))
    parse_config(good, "g.yaml")
    assert not validator.is_valid(yaml.safe_load(bad))
    with pytest.raises(ConfigError) as info:
        parse_config(bad, "g.yaml")
    line = 1 + bad.splitlines().index("  max_torque_ratio: 3.5")
    (error,) = info.value.errors
    assert (error.key, error.line, error.expected, error.found) == (
        "requirements.max_torque_ratio", line, "a number in [0, 2] (ratio)", "3.5")
    assert str(error) == (f"g.yaml:{line}: requirements.max_torque_ratio: expected a number in "
                          "[0, 2] (ratio), found 3.5")  # fmt: skip
    assert generate.main(["--check"]) == 1  # the shipped file is stale now


def test_a_changed_declaration_changes_both(monkeypatch):
    """A range, a gain and a rule changed in the declarations change the generated schema
    and what the validator accepts, the same way."""
    monkeypatch.setitem(fields.LIMITS, "duration", Range(1e-3, 900.0, "s"))
    monkeypatch.setitem(fields.LIMITS, "gain", Range(-2e4, 2e4, "(1/s)", tiny=1e-5))
    schema = generate.generate()
    duration = schema["$defs"]["waypoint"]["properties"]["duration"]
    assert (duration["minimum"], duration["maximum"]) == (1e-3, 900.0)
    assert _same(_schema_range(schema["$defs"]["gain_entry"]), fields.LIMITS["gain"])
    assert schema["$defs"]["gain_off_diagonal"]["maximum"] == 2e4
    long = EXAMPLE_BASE.replace("duration: 2.0", "duration: 700.0").replace("Kv: 40", "Kv: 15000")
    assert jsonschema.Draft202012Validator(schema).is_valid(yaml.safe_load(long))
    assert not _valid(yaml.safe_load(long))  # the shipped schema: the old ranges
    with pytest.raises(ConfigError) as info:  # beyond the schema: only the total length
        parse_config(long, "g.yaml")
    assert [e.detail for e in info.value.errors] == [
        "the trajectory lasts 700 s up to this waypoint; the limit is 600 s"]  # Kv is in range
    # A new gain of the RAC: in the controller's branch and its forms, read by check.
    from qverify import gains as gains_module

    monkeypatch.setitem(gains_module.ALL_GAINS, "rac", (*gains_module.ALL_GAINS["rac"], "Kf"))
    monkeypatch.setitem(fields.GAINS, "Kf", fields.Gain("gain_squared", False, "A gain."))
    schema = generate.generate()
    assert schema["properties"]["gains"]["properties"]["Kf"]["title"] == "Kf (1/s²)"
    rac = next(b for b in schema["allOf"] if b["if"]["properties"].get("controller") ==
               {"const": "rac"} and "task" not in b["if"]["properties"])  # fmt: skip
    assert "Kf" in rac["then"]["properties"]["gains"]["properties"]
    text = (ROOT / "examples" / "puma560_rac.yaml").read_text()
    with_kf = text.replace("gains:\n", "gains:\n  Kf: [1.0e+6, 1, 1]\n", 1)
    wrong_kf = with_kf.replace("[1.0e+6, 1, 1]", "[1, 1]")
    assert jsonschema.Draft202012Validator(schema).is_valid(yaml.safe_load(with_kf))
    assert parse_config(with_kf, "g.yaml", ROOT / "examples").gains["Kf"][0, 0] == 1e6
    assert not jsonschema.Draft202012Validator(schema).is_valid(yaml.safe_load(wrong_kf))
    with pytest.raises(ConfigError, match=r"gains\.Kf: expected a list of 3 numbers"):
        parse_config(wrong_kf, "g.yaml", ROOT / "examples")
    # A rule: waypoints limited to one, by the declaration both read.
    trajectory = fields.SECTIONS["trajectory"]
    monkeypatch.setitem(fields.SECTIONS, "trajectory", dataclasses.replace(
        trajectory, fields=tuple(dataclasses.replace(f, size=1) if f.name == "waypoints" else f
                                 for f in trajectory.fields)))  # fmt: skip
    schema = generate.generate()
    assert schema["properties"]["trajectory"]["properties"]["waypoints"]["maxItems"] == 1
    assert not jsonschema.Draft202012Validator(schema).is_valid(yaml.safe_load(EXAMPLE_BASE))
    with pytest.raises(ConfigError, match="expected at most 1 waypoints, found 2"):
        parse_config(EXAMPLE_BASE, "g.yaml")


def test_a_declared_key_with_an_unknown_kind_or_range_is_refused():
    with pytest.raises(ValueError, match="unknown kind"):
        fields.Field("x", "matrix", "?")
    with pytest.raises(ValueError, match="no range 'nowhere'"):
        fields.Field("x", "number", "?", limit="nowhere")


def test_every_declared_key_has_its_row_in_the_reference():
    """docs/gains_yaml.md lists every key the declarations hold (a mapping given in one row,
    an orientation's forms and the delay's two keys, is named by its own row)."""
    rows = [line.split("|")[1].strip() for line in
            (ROOT / "docs" / "gains_yaml.md").read_text().splitlines() if line.startswith("| `")]
    for path, section in fields.SECTIONS.items():
        if path == "orientation" or section.exactly_one:
            continue
        for each in section.fields:
            if each.kind == "section":
                continue
            key = f"{path}.{each.name}" if path else each.name
            key = key.replace("trajectory.waypoints[].", "waypoints[i].")
            assert f"`{key}`" in rows, key
    gains_row = next(line for line in (ROOT / "docs" / "gains_yaml.md").read_text().splitlines()
                     if line.startswith("| `gains` |"))
    for name in fields.GAINS:
        assert f"`{name}`" in gains_row, name
