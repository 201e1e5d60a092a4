"""Property-based fuzzing of the command line (issue 10), with Hypothesis.

For every generated gains file and every generated command line, ``qverify`` must

* exit with a documented code (0 pass, 1 fail, 2 invalid input or usage, 3 inconclusive) and
  never 4 (an internal error is a bug, and the fuzz suite exists to find them);
* print no Python traceback, and on exit 2 say what is wrong in ``qverify: error:`` lines of
  bounded length;
* finish within a time bound (enforced with ``SIGALRM``, so a hang fails the test);
* leave every input file (the gains file, its URDF, the examples) byte for byte unchanged.

Three properties: hostile gains files (a valid file, mutated structurally and then as text:
wrong types, huge and tiny numbers, NaN, unknown keys, aliases, merge keys, encodings, NUL
bytes, truncation); in-range files (every number at or near an edge of its documented range,
which must never be invalid input and never crash); and hostile command lines for ``check``,
``report``, ``sweep``, ``tune``, ``arm`` and ``schema`` (with ``--falsify``, ``--format``,
``--version``, and ``--in-place`` beside ``-o``, which must be refused).

The default run is small and derandomised (the same examples every time, about 30 s) so it
belongs in ``make test``. ``QVERIFY_FUZZ=nightly`` multiplies the examples by 50 and draws new
ones each run, for a nightly job; ``QVERIFY_FUZZ_LOG=FILE`` appends one line per example
(exit code, seconds, command, last stderr line) to see what was covered::

    QVERIFY_FUZZ=nightly .venv/bin/pytest tests/test_fuzz.py -q
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import hashlib
import io
import math
import os
import pathlib
import shutil
import signal
import time

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from qverify.cli import main
from qverify.config import LIMITS, gain_range

ROOT = pathlib.Path(__file__).parents[1]
EXAMPLES = ROOT / "examples"
NIGHTLY = os.environ.get("QVERIFY_FUZZ", "").lower() == "nightly"
SCALE = 50 if NIGHTLY else 1

ALLOWED_EXIT_CODES = {0, 1, 2, 3}
TIME_LIMIT_S = 30.0  # per example; a refusal takes milliseconds, a --no-sim gate about 1 s
MAX_ERROR_LINE = 1100


def fuzz_settings(examples: int) -> settings:
    return settings(
        max_examples=examples * SCALE,
        deadline=None,  # the SIGALRM bound below is the time property
        derandomize=not NIGHTLY,
        database=None,  # nothing written into the repository
        print_blob=True,
        suppress_health_check=[
            HealthCheck.too_slow,
            HealthCheck.data_too_large,
            HealthCheck.filter_too_much,
        ],
    )


class Hang(BaseException):
    """Raised by SIGALRM: a BaseException, so that ``main``'s handlers do not catch it."""


@contextlib.contextmanager
def time_limit(seconds: float):
    def expire(signum, frame):
        raise Hang(f"qverify did not finish within {seconds} s")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def _digest(path: pathlib.Path) -> str | None:
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return None


def run_cli(argv: list[str], inputs: list[pathlib.Path]) -> tuple[int, str, str]:
    """Run ``main(argv)`` in this process and check the four properties."""
    before = {path: _digest(path) for path in inputs}
    out, err = io.StringIO(), io.StringIO()
    started = time.perf_counter()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        with time_limit(TIME_LIMIT_S):
            code = main(argv)
    elapsed = time.perf_counter() - started
    stdout, stderr = out.getvalue(), err.getvalue()
    shown = f"argv={argv!r}\ncode={code} in {elapsed:.1f} s\nstderr={stderr[-2000:]}"
    assert code in ALLOWED_EXIT_CODES, shown
    assert "Traceback" not in stderr and "Traceback" not in stdout, shown
    if code == 2:
        errors = [line for line in stderr.splitlines() if "error:" in line]
        assert errors, shown
        assert all(len(line) <= MAX_ERROR_LINE for line in errors), shown
    for path, digest in before.items():
        assert _digest(path) == digest, f"{path} changed\n{shown}"
    log = os.environ.get("QVERIFY_FUZZ_LOG")  # one line per example, to see what was covered
    if log:
        last = (stderr.strip().splitlines() or [""])[-1][:160]
        with open(log, "a", encoding="utf-8") as stream:
            stream.write(f"{code}\t{elapsed:.2f}\t{argv[0]}\t{last!r}\n")
    return code, stdout, stderr


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> pathlib.Path:
    """A folder with copies of the examples (the gains files' URDFs beside them)."""
    folder = tmp_path_factory.mktemp("fuzz")
    for name in ("puma560_rmrc.yaml", "puma560_rac.yaml", "rrr_position.yaml"):
        shutil.copy(EXAMPLES / name, folder / name)
    shutil.copytree(EXAMPLES / "urdf", folder / "urdf")
    return folder


def _inputs(folder: pathlib.Path) -> list[pathlib.Path]:
    return sorted(p for p in folder.rglob("*") if p.is_file())


BASES = {
    name: yaml.safe_load((EXAMPLES / name).read_text())
    for name in ("puma560_rmrc.yaml", "puma560_rac.yaml", "rrr_position.yaml")
}
QUICK = ["--no-sim", "--no-falsify", "--samples", "0"]  # the proofs alone: what fuzzing probes


# ---------------------------------------------------------------------- value strategies

EDGE_NUMBERS = [0, -0.0, 1, -1, 0.5, 5e-324, 1e-300, 1e-7, 1e-6, 1e-3, 360, 720, 600, 601,
                1e4, 1e4 + 1, 1e5, 1e8, 1e308, -1e308, 2**63, 10**400, -(10**30)]
TRICKY_TEXTS = ["4e1", "1e308", "1.0e+308", "nan", ".inf", "-.inf", "yes", "no", "~", "",
                "rmrc", "rac", "pose", "position", "orientation", "qn", "slerp", "squad",
                "2,5", "1_000", "0x1F", "0o17", "1:30", "\u00e9", "\u202e", "puma560",
                "arm.urdf", "../../etc/passwd.urdf", "/dev/zero.urdf", "link6", "x" * 300]

scalars = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**40), max_value=10**40),
    st.sampled_from(EDGE_NUMBERS),
    st.sampled_from(TRICKY_TEXTS),
    st.text(max_size=30),
    st.booleans(),
    st.none(),
)
values = st.recursive(
    scalars,
    lambda children: st.one_of(
        st.lists(children, max_size=7), st.dictionaries(st.text(max_size=12), children, max_size=4)
    ),
    max_leaves=24,
)


def _paths(node, prefix=()):
    """Every key path of a document (to pick what to mutate)."""
    yield prefix
    if isinstance(node, dict):
        for key, value in node.items():
            yield from _paths(value, (*prefix, key))
    elif isinstance(node, list):
        for index, value in enumerate(node):
            yield from _paths(value, (*prefix, index))


def _mutate(document, path, operation, value, new_key):
    if not path:
        return value if operation == "set" else document
    parent = document
    for step in path[:-1]:
        parent = parent[step]
    last = path[-1]
    if operation == "set":
        parent[last] = value
    elif operation == "delete":
        del parent[last]
    elif operation == "wrap":
        parent[last] = [parent[last]] if isinstance(last, str) else {"x": parent[last]}
    elif operation == "add" and isinstance(parent, dict):
        parent[new_key] = value
    return document


NEAR_MISS_KEYS = ["gain", "Kv ", "kV", "controler", "trajectroy", "<<", "start_Q", "durations",
                  "requirement", "x" * 200, "", "1", "duration"]


@st.composite
def hostile_documents(draw):
    name = draw(st.sampled_from(sorted(BASES)))
    document = copy.deepcopy(BASES[name])
    for _ in range(draw(st.integers(0, 3))):
        paths = list(_paths(document))
        path = draw(st.sampled_from(paths))
        operation = draw(st.sampled_from(["set", "set", "delete", "wrap", "add"]))
        key = draw(st.one_of(st.sampled_from(NEAR_MISS_KEYS), st.text(max_size=8)))
        document = _mutate(document, path, operation, draw(values), key)
    try:
        text = yaml.safe_dump(document, sort_keys=False, allow_unicode=True)
    except yaml.YAMLError:
        text = "arm: [unrepresentable\n"
    return name, _text_mutation(draw, text)


BOMB = 'b0: &b0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]\n' + "".join(
    f"b{i}: &b{i} [" + ",".join([f"*b{i - 1}"] * 9) + "]\n" for i in range(1, 10)
)


def _text_mutation(draw, text: str) -> bytes:
    kind = draw(
        st.sampled_from(
            ["none", "none", "none", "truncate", "insert", "latin-1", "utf-16", "bom",
             "bomb", "merge", "anchor", "tab", "binary", "empty", "duplicate"]
        )
    )
    at = draw(st.integers(0, max(0, len(text))))
    if kind == "truncate":
        return text[:at].encode()
    if kind == "insert":
        fragment = draw(st.sampled_from(["\x00", "\x07", "\t", ": ", "- ", "[", "{", "&a ", "*a",
                                         "!!python/object:os.system ", "<<: *a\n", "\ufeff",
                                         "---\n", "%YAML 1.1\n", "? ", "!!int ", "!!bool ",
                                         "!!float ", "!!timestamp ", "!!set ", "!!binary ",
                                         "!!omap ", "!!str ", "!!map ", "!!seq "]))
        return (text[:at] + fragment + text[at:]).encode()
    if kind == "latin-1":
        return ("# caf\u00e9\n" + text).encode("latin-1", errors="replace")
    if kind == "utf-16":
        return text.encode("utf-16")
    if kind == "bom":
        return ("\ufeff" + text).encode()
    if kind == "bomb":
        field = draw(st.sampled_from(["controller", "task", "arm", "gains", "trajectory"]))
        return (BOMB + text.replace(f"{field}:", f"{field}: *b9\n_{field}:", 1)).encode()
    if kind == "merge":
        return ("x-defaults: &d {Kp: 8, Kv: 40}\n" + text.replace("gains:\n", "gains:\n  <<: *d\n")
                ).encode()
    if kind == "anchor":
        return text.replace("Kv:", "Kv: &k", 1).replace("Kp:", "Kp: *k\nKp_:", 1).encode()
    if kind == "tab":
        return text.replace("  ", "\t", 1).encode()
    if kind == "binary":
        return draw(st.binary(max_size=300))
    if kind == "empty":
        return b""
    if kind == "duplicate":
        return (text + text.splitlines()[0] + "\n").encode() if text else b""
    return text.encode()


# ------------------------------------------------------------------- property: gains files


@pytest.fixture(scope="module")
def gate_once_per_document():
    """``run_gate``, evaluated once per distinct parsed document and options; the cache
    lives as long as the module, and the hostile-files test patches it in around each
    example only. Many hostile byte strings (a BOM, UTF-16, a merge key, a comment) parse to
    a bundled example again; the gate is deterministic on a document, so the repeats reuse
    its result (under their own file's name) while everything before it (reading, decoding,
    validation) and after it (the verdict, JSON, exit code) runs on every example. Most of
    this test's time was the same three proofs, 33 times."""
    import json

    import qverify.gate

    real = qverify.gate.run_gate
    seen = {}

    def once(config, **options):
        key = json.dumps(
            [config.raw, {k: v for k, v in options.items() if k != "progress"}],
            sort_keys=True, default=repr,
        )
        if key not in seen:
            seen[key] = real(config, **options)
        return dataclasses.replace(seen[key], file=config.file, config=config)

    return once


@fuzz_settings(examples=200)
@given(case=hostile_documents(), as_json=st.booleans())
def test_fuzz_hostile_gains_files(workdir, gate_once_per_document, case, as_json):
    import qverify.gate

    name, data = case
    path = workdir / f"fuzzed-{name}"
    path.write_bytes(data)
    argv = ["check", str(path), *QUICK] + (["--json"] if as_json else [])
    with pytest.MonkeyPatch.context() as patch:  # this test's examples only
        patch.setattr(qverify.gate, "run_gate", gate_once_per_document)
        run_cli(argv, _inputs(workdir))


# ------------------------------------------------------------- property: in-range numbers


def _in_range(draw, limits) -> float:
    """A value inside ``limits``, often at an edge: the range must hold no crash."""
    low = math.nextafter(limits.low, math.inf) if limits.low_open else limits.low
    high = math.nextafter(limits.high, -math.inf) if limits.high_open else limits.high
    edges = [low, high, math.nextafter(low, math.inf), math.nextafter(high, -math.inf)]
    edges = [e for e in edges if limits.contains(e)]
    if low > 0:
        logs = st.floats(math.log10(low), math.log10(high)).map(lambda x: min(high, 10**x))
        inside = st.one_of(st.sampled_from(edges), logs)
    else:
        inside = st.one_of(st.sampled_from(edges), st.floats(low, high))
    value = draw(inside)
    return value if limits.contains(value) else edges[0]


@st.composite
def in_range_documents(draw):
    name = draw(st.sampled_from(sorted(BASES)))
    document = copy.deepcopy(BASES[name])
    gains = document["gains"]
    for gain in list(gains):
        if draw(st.booleans()):  # positive (SPD) values: a negative one only fails gains_valid
            limits = gain_range(gain)
            gains[gain] = _in_range(draw, dataclasses.replace(limits, low=limits.tiny))
    requirements = document.setdefault("requirements", {})
    if draw(st.booleans()):
        requirements["control_rate_hz"] = _in_range(draw, LIMITS["control_rate_hz"])
    if draw(st.booleans()):
        requirements["initial_error"] = {
            "position_m": _in_range(draw, LIMITS["initial_error.position_m"]),
            "orientation_deg": _in_range(draw, LIMITS["initial_error.orientation_deg"]),
            "velocity": _in_range(draw, LIMITS["initial_error.velocity"]),
        }
    if draw(st.booleans()):
        requirements["min_singularity_margin"] = _in_range(draw, LIMITS["min_singularity_margin"])
    if draw(st.booleans()):
        requirements["tolerance"] = {
            "position_m": _in_range(draw, LIMITS["tolerance.position_m"]),
            **({} if name == "rrr_position.yaml" else {
                "orientation_deg": _in_range(draw, LIMITS["tolerance.orientation_deg"])}),
        }
    for waypoint in document["trajectory"].get("waypoints", []):
        if draw(st.booleans()):
            waypoint["duration"] = min(_in_range(draw, LIMITS["duration"]), 250.0)
    return name, yaml.safe_dump(document, sort_keys=False)


@fuzz_settings(examples=40)
@given(case=in_range_documents())
def test_fuzz_numbers_inside_their_ranges_never_crash(workdir, case):
    name, text = case
    path = workdir / f"in-range-{name}"
    path.write_text(text)
    code, out, err = run_cli(["check", str(path), *QUICK], _inputs(workdir))
    assert code in (0, 1, 3), f"in-range input refused or crashed:\n{text}\n{err}"


# ---------------------------------------------------------------- property: command lines

WORDS = st.one_of(st.sampled_from(TRICKY_TEXTS), st.text(max_size=20))
NUMBERS_AS_TEXT = st.one_of(
    st.integers(-(10**20), 10**20).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["0", "1", "2", "-1", "1e3", "nan", "", "abc", "65", "0.0001"]),
)


@st.composite
def file_arguments(draw, folder: pathlib.Path):
    choice = draw(st.sampled_from(["gains", "gains", "rac", "missing", "folder", "urdf",
                                   "devnull", "binary", "empty", "long", "word"]))
    return {
        "gains": str(folder / "puma560_rmrc.yaml"),
        "rac": str(folder / "puma560_rac.yaml"),
        "missing": str(folder / "missing.yaml"),
        "folder": str(folder),
        "urdf": str(folder / "urdf" / "rrr_position_arm.urdf"),
        "devnull": "/dev/null",
        "binary": str(folder / "binary.bin"),
        "empty": str(folder / "empty.yaml"),
        "long": str(folder / ("y" * 300 + ".yaml")),
        "word": draw(WORDS) or "x",
    }[choice]


@st.composite
def output_arguments(draw, folder: pathlib.Path, scratch: pathlib.Path, files: list[str]):
    """An output path: a new file, or one that must be refused (an input of this very command,
    a folder, a device, a path under a file, nothing)."""
    inputs = [f for f in files if os.path.isfile(f)]
    if any(f.endswith("rrr_position.yaml") for f in inputs):
        inputs.append(str(folder / "urdf" / "rrr_position_arm.urdf"))
    choice = draw(st.sampled_from(["new", "new", "nested", "input", "folder", "device",
                                   "under-a-file", "empty", "word"]))
    if choice == "input" and not inputs:
        choice = "new"
    return {
        "new": str(scratch / draw(st.sampled_from(["out.xml", "out.html", "out", "t.yaml"]))),
        "nested": str(scratch / "a" / "b" / "out.html"),
        "input": draw(st.sampled_from(inputs)) if inputs else "",
        "folder": str(scratch),
        "device": "/dev/full",
        "under-a-file": str(folder / "puma560_rmrc.yaml" / "out.xml"),
        "empty": "",
        "word": str(scratch / (draw(WORDS).replace("/", "_").replace("\x00", "") or "w")),
    }[choice]


@st.composite
def grid_arguments(draw):
    key = draw(st.sampled_from(["gains.Kv", "gains.Kp", "gains.Ko", "gains.Kpp", "gains.kv",
                                "gains.Kn", "requirements.control_rate_hz", "gains.X", "Kv"]))
    plausible = st.sampled_from(["1", "8", "40", "80", "1000", "0.5", "-5", "0"])
    start = draw(st.one_of(plausible, plausible, NUMBERS_AS_TEXT))
    stop = draw(st.one_of(plausible, plausible, NUMBERS_AS_TEXT))
    count = draw(st.sampled_from(["1", "1", "2", "2", "0", "-1", "10001", "1e3", "x",
                                  "99999999999999"]))
    tail = draw(st.sampled_from(["", "", "", ":log", ":lin", ":cubic", "::"]))
    form = draw(st.sampled_from(["full", "full", "full", "full", "no-equals", "short"]))
    if form == "no-equals":
        return f"{key}{start}:{stop}"
    if form == "short":
        return f"{key}={start}"
    return f"{key}={start}:{stop}:{count}{tail}"


@st.composite
def command_lines(draw, folder: pathlib.Path, scratch: pathlib.Path):
    command = draw(st.sampled_from(["check", "check", "report", "sweep", "tune", "arm", "bogus",
                                    "schema"]))
    argv = [command] if command != "bogus" else [draw(WORDS)]
    if command == "schema":
        return argv + draw(st.sampled_from([[], ["--path"], ["--bogus"], ["x.yaml"]]))
    if command == "arm":
        argv.append(draw(st.one_of(st.sampled_from(["puma560", "ur5e_urdf", "panda", "abb"]),
                                   file_arguments(folder))))
        if draw(st.booleans()):
            argv += ["--end-effector", draw(WORDS)]
        if draw(st.booleans()):
            argv += ["--pose", draw(st.one_of(WORDS, st.just("zero")))]
        return argv
    names = ("puma560_rmrc.yaml", "rrr_position.yaml", "puma560_rac.yaml")
    valid_file = st.sampled_from([str(folder / name) for name in names])
    one_file = st.one_of(valid_file, valid_file, file_arguments(folder))
    files = draw(st.lists(one_file, min_size=1 if draw(st.integers(0, 9)) else 0,
                          max_size=3 if command == "check" else 1))
    argv += files
    argv += QUICK if command in ("check", "report") else ["--samples", "0"]
    if command == "check":
        if draw(st.booleans()):
            argv += ["--junit", draw(output_arguments(folder, scratch, files))]
        if draw(st.booleans()):
            argv += ["--report", draw(output_arguments(folder, scratch, files))]
        if draw(st.integers(0, 4)) == 0:
            argv += ["--samples", draw(NUMBERS_AS_TEXT)]
        if draw(st.integers(0, 4)) == 0:
            argv += ["--falsify", draw(st.one_of(st.sampled_from(["1", "8"]), NUMBERS_AS_TEXT))]
        if draw(st.integers(0, 4)) == 0:
            argv += ["--format", draw(st.sampled_from(["text", "json", "xml"]))]
    if command == "report" and draw(st.integers(0, 9)):
        argv += ["-o", draw(output_arguments(folder, scratch, files))]
    if command in ("sweep", "tune"):
        for _ in range(draw(st.integers(1 if draw(st.integers(0, 9)) else 0, 2))):
            argv += ["--grid", draw(grid_arguments())]
        if draw(st.integers(0, 3)) == 0:
            argv += ["--workers", draw(NUMBERS_AS_TEXT)]
        if draw(st.integers(0, 5)) == 0:
            # Malformed, or well formed towards a closed local port: never a real network.
            address = draw(st.one_of(WORDS, st.sampled_from(
                ["tcp://127.0.0.1:9", "127.0.0.1:1", "tcp://", "foo://h:1", "tcp://h:99999"])))
            argv += ["--scheduler", address, "--connect-timeout", "0.5"]
        else:
            argv += ["--executor", "local"]
        if command == "tune":
            argv.append("--no-sim")
            if draw(st.integers(0, 9)):
                argv += ["-o", draw(output_arguments(folder, scratch, files))]
                if draw(st.integers(0, 9)) == 0:
                    argv.append("--in-place")  # with -o: refused (writing in place is not fuzzed)
        elif draw(st.booleans()):
            argv += ["-o", draw(output_arguments(folder, scratch, files))]
        if draw(st.booleans()):
            argv += ["--report", draw(output_arguments(folder, scratch, files))]
    if draw(st.integers(0, 9)) == 0:
        argv.insert(draw(st.integers(0, len(argv))), draw(st.sampled_from(
            ["--debug", "--json", "--no-sim", "--bogus", "-o", "--", "-", "--version"])))
    return argv


@pytest.fixture(scope="module")
def cli_folders(workdir, tmp_path_factory):
    (workdir / "binary.bin").write_bytes(bytes(range(256)))
    (workdir / "empty.yaml").write_bytes(b"")
    return workdir, tmp_path_factory.mktemp("fuzz-out")


@pytest.fixture(scope="module")
def gate_results(workdir):
    """One real gate result per example file, computed once (see test_fuzz_command_lines)."""
    from qverify.config import load_config
    from qverify.gate import run_gate

    results = {}
    for name in sorted(BASES):
        config = load_config(workdir / name)
        results[(config.chain.name, config.controller)] = run_gate(
            config, simulate=False, empirical_samples=0
        )
    return results


@fuzz_settings(examples=200)
@given(data=st.data())
def test_fuzz_command_lines(cli_folders, gate_results, data):
    """Command lines end to end, except that the gate's math and the HTML rendering are
    replaced by cached real results: this property is about arguments, paths and outputs
    (the two above run the real gate), and it must stay fast."""
    import dataclasses

    import qverify.reports.html
    import qverify.reports.sweep_html

    import qverify.gate

    real_gate = qverify.gate.run_gate

    def cached_gate(config, **options):
        result = gate_results.get((config.chain.name, config.controller))
        if result is None:
            return real_gate(config, **options)
        return dataclasses.replace(result, file=config.file, config=config)

    def small_sweep_report(table, current, path, title, comparison=None):
        pathlib.Path(path).write_text(f"<html>{len(table.rows)} rows</html>")
        return pathlib.Path(path)

    folder, scratch = cli_folders
    argv = data.draw(command_lines(folder, scratch), label="argv")
    if "--debug" in argv:
        argv.remove("--debug")  # --debug prints tracebacks by design (internal errors only)
    with pytest.MonkeyPatch.context() as patch:
        patch.chdir(scratch)  # default outputs (sweep-<stem>.csv) land in the scratch folder
        patch.setattr(qverify.gate, "run_gate", cached_gate)
        patch.setattr(qverify.reports.html, "render", lambda result, **_: "<html>report</html>")
        patch.setattr(qverify.reports.sweep_html, "write_sweep_report", small_sweep_report)
        run_cli(argv, _inputs(folder))
