"""The JSON Schema of gains.yaml (``qverify/schema/gains.schema.json``): it is a valid draft
2020-12 schema, it accepts every example, it refuses the invalid files of the CLI tests, and
it agrees with ``qverify/config.py`` on every key, enum, range and default (so the two
cannot drift apart)."""

from __future__ import annotations

import copy
import json
import pathlib

import jsonschema
import pytest
import yaml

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
    return cases


@pytest.mark.parametrize(("name", "text"), _suite_cases(), ids=[n for n, _ in _suite_cases()])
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


def _generator():
    import importlib.util

    path = pathlib.Path(__file__).parents[1] / "qverify" / "schema" / "generate.py"
    spec = importlib.util.spec_from_file_location("qverify_schema_generate", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_shipped_schema_is_what_the_generator_writes():
    """One source of truth (issue 20 item 6): the schema's ranges, keys, enums and defaults
    are generated from config.py's declarations; the file must be the generator's output,
    byte for byte (rerun qverify/schema/generate.py after changing a declaration)."""
    generator = _generator()
    text = schema_path().read_text(encoding="utf-8")
    assert generator.schema_text(generator.generate(json.loads(text))) == text
    assert generator.main(["--check"]) == 0


def test_the_generator_follows_the_declarations(monkeypatch):
    """A changed declaration changes the generated node (the file is then stale), and a
    declared key with no prose in the template is refused by name."""
    import qverify.config as config_module

    generator = _generator()
    changed = dict(LIMITS, duration=Range(1e-3, 900.0, "s"),
                   gain=Range(-2e4, 2e4, "(1/s)", tiny=1e-5))  # fmt: skip
    monkeypatch.setattr(config_module, "LIMITS", changed)
    schema = generator.generate(SCHEMA)
    duration = schema["$defs"]["waypoint"]["properties"]["duration"]
    assert (duration["minimum"], duration["maximum"]) == (1e-3, 900.0)
    assert _same(_schema_range(schema["$defs"]["gain_entry"]), changed["gain"])
    assert schema["$defs"]["gain_off_diagonal"]["maximum"] == 2e4
    assert schema != SCHEMA and generator.generate(copy.deepcopy(schema)) == schema
    assert generator.main(["--check"]) == 1
    keys = copy.deepcopy(KEYS)
    keys["requirements"]["max_torque_ratio"] = False
    monkeypatch.setattr(config_module, "KEYS", keys)
    with pytest.raises(ValueError, match=r"requirements: .*'max_torque_ratio'"):
        generator.generate(SCHEMA)
