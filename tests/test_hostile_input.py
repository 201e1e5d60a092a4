"""Hostile input (issue 10): no traceback, no hang, nothing overwritten.

One named test (or parametrised group) per class of the issue: tracebacks, hangs, wrong exit
codes, lost data, messages. Each asserts the documented exit code (docs/cli.md), that no
traceback reaches the user, that work is bounded and that no input file changes.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import os
import pathlib
import shutil
import socket
import subprocess
import time

import numpy as np
import pytest

import qverify.gate
import qverify.safe_io
from qverify.cli import EXIT_FAIL, EXIT_INTERNAL, EXIT_INVALID, EXIT_OK, _labels, main
from qverify.config import MAX_YAML_NODES, ConfigError, load_config, parse_config
from qverify.safe_io import OutputError, OutputPlan, atomic_write_text

ROOT = pathlib.Path(__file__).parents[1]
EXAMPLES = ROOT / "examples"
BASE = (EXAMPLES / "puma560_rmrc.yaml").read_text()
RRR_URDF = (EXAMPLES / "urdf" / "rrr_position_arm.urdf").read_text()

QUICK = ["--no-sim", "--samples", "0", "--falsify", "20"]  # a few compiled runs: seconds


def _digest(path: pathlib.Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _assert_refused(code: int, out: str, err: str, *fragments: str) -> None:
    """Exit 2, one ``qverify: error:`` line naming the problem, no traceback, nothing run."""
    assert code == EXIT_INVALID, (code, out, err)
    assert "Traceback" not in err and "Traceback" not in out
    lines = [line for line in err.splitlines() if line.startswith("qverify: error:")]
    assert len(lines) == 1, err
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    assert out == "", out  # nothing ran


@pytest.fixture
def no_checks_may_run(monkeypatch):
    """Any run of the gate is an error: validation must refuse the input first."""

    def refuse(*args, **kwargs):
        raise AssertionError("a check ran before the input was refused")

    monkeypatch.setattr(qverify.gate, "run_gate", refuse)


def _gains(tmp_path: pathlib.Path, text: str | bytes, name: str = "gains.yaml") -> pathlib.Path:
    path = tmp_path / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    return path


# ------------------------------------------------------------------- tracebacks (exit 2)


@pytest.mark.parametrize(
    ("data", "fragments"),
    [
        (BASE.replace("# PUMA", "# PUMA é").encode("latin-1"), (":1:", "byte 0xe9", "Latin-1")),
        (BASE.encode("utf-16"), ("UTF-16", "UTF-8")),
        (BASE.encode("utf-16-le"), ("NUL byte", "UTF-16")),
        (BASE.replace("# PUMA", "# PUMA 30°").encode("utf-16-le"), (":1:", "column 2", "NUL byte")),
        (bytes(range(256)) * 8, ("not UTF-8",)),
    ],
    ids=["latin-1", "utf-16-bom", "utf-16-no-bom", "utf-16-no-bom-non-ascii", "binary"],
)
def test_gains_file_that_is_not_utf8_is_invalid_input(
    data, fragments, tmp_path, capsys, no_checks_may_run
):
    path = _gains(tmp_path, data)
    _assert_refused(*_run(capsys, "check", path, *QUICK), str(path), *fragments)


# Numbers outside their physical range: (old, new, key, fragment); tests/test_schema.py
# checks that the JSON Schema refuses them too.
OUT_OF_RANGE_EDITS = [
    ("Kp: 8", "Kp: " + "9" * 400, "gains.Kp", "400"),
    ("Kp: 8", "Kp: " + "9" * 5000, "gains.Kp", "5000 characters"),
    ("Kv: 40", "Kv: 1.0e+308", "gains.Kv", "[-1e4, 1e4]"),
    ("Kv: 40", "Kv: 1.0e-300", "gains.Kv", "at least 1e-6"),
    ("duration: 2.0", "duration: 1.0e+308", "waypoints[0].duration", "[0.001, 600] s"),
    ("duration: 2.0", "duration: 1.0e-300", "waypoints[0].duration", "[0.001, 600] s"),
    ("position_m: 0.05", "position_m: 1.0e+308", "initial_error.position_m", "[0, 10] m"),
    ("control_rate_hz: 1000", "control_rate_hz: 1.0e-300", "control_rate_hz", "Hz"),
    ("control_rate_hz: 1000", "control_rate_hz: 1.0e+308", "control_rate_hz", "Hz"),
    ("control_rate_hz: 1000", "control_rate_hz: .inf", "control_rate_hz", "finite"),
    ("control_rate_hz: 1000", "control_rate_hz: .nan", "control_rate_hz", "finite"),
    ("settle_time_s: 4.5", "settle_time_s: 1.0e+308", "settle_time_s", "(0, 600] s"),
]


@pytest.mark.parametrize(("old", "new", "key", "fragment"), OUT_OF_RANGE_EDITS)
def test_numbers_that_would_overflow_later_are_refused_before_any_check(
    old, new, key, fragment, tmp_path, capsys, no_checks_may_run
):
    assert old in BASE
    path = _gains(tmp_path, BASE.replace(old, new))
    code, out, err = _run(capsys, "check", path, *QUICK)
    _assert_refused(code, out, err, key, fragment)
    assert len(err) < 400  # the 5000-digit number is not echoed


def test_control_rate_1e308_is_invalid_input_not_a_failed_sampled_data_check(tmp_path, capsys):
    path = _gains(tmp_path, BASE.replace("control_rate_hz: 1000", "control_rate_hz: 1.0e+308"))
    code, out, err = _run(capsys, "check", path, *QUICK)
    _assert_refused(code, out, err, "requirements.control_rate_hz", "[1, 1e5] Hz")
    assert "24 Hz" not in err


def test_trajectory_longer_than_the_limit_is_refused(tmp_path, capsys, no_checks_may_run):
    path = _gains(tmp_path, BASE.replace("duration: 2.0", "duration: 599.0"))
    _assert_refused(*_run(capsys, "check", path, *QUICK), "the limit is 600 s")


def test_drake_runs_over_the_step_budget_are_refused_unless_no_sim(
    tmp_path, capsys, no_checks_may_run
):
    text = BASE.replace("control_rate_hz: 1000", "control_rate_hz: 100000").replace(
        "duration: 2.0", "duration: 60.0"
    )
    path = _gains(tmp_path, text)
    _assert_refused(*_run(capsys, "check", path, "--samples", "0"), "control steps", "--no-sim")


def test_urdf_path_that_is_a_folder_is_invalid_input(tmp_path, capsys, no_checks_may_run):
    (tmp_path / "arm.urdf").mkdir()
    path = _gains(tmp_path, BASE.replace("arm: puma560", "arm: arm.urdf"))
    _assert_refused(*_run(capsys, "check", path, *QUICK), "folder", "arm")
    _assert_refused(*_run(capsys, "arm", tmp_path / "arm.urdf"), "folder")


@pytest.mark.parametrize(
    "where",
    ["parent-is-a-file", "is-a-folder", "device", "empty", "name-too-long", "broken-link"],
)
@pytest.mark.parametrize("option", ["--junit", "--report"])
def test_unwritable_output_is_found_before_any_check(
    where, option, tmp_path, capsys, no_checks_may_run
):
    gains = _gains(tmp_path, BASE)
    (tmp_path / "plain").write_text("a file")
    (tmp_path / "folder").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "missing" / "x.xml")
    target = {
        "parent-is-a-file": tmp_path / "plain" / "out.xml",
        "is-a-folder": tmp_path / "folder",
        "device": pathlib.Path("/dev/full") if os.path.exists("/dev/full") else tmp_path,
        "empty": "",
        "name-too-long": tmp_path / ("x" * 300 + ".xml"),
        "broken-link": tmp_path / "link",
    }[where]
    code, out, err = _run(capsys, "check", gains, *QUICK, option, target)
    _assert_refused(code, out, err, option)


@contextlib.contextmanager
def _unwritable_folder(path: pathlib.Path):
    """A folder nobody may create files in, root included: mode 0500 for a user, the
    immutable attribute (``chattr +i``, ext4 and most local file systems) for root."""
    path.mkdir()
    if os.geteuid() != 0:
        path.chmod(0o500)
        try:
            yield path
        finally:
            path.chmod(0o700)
        return
    made = subprocess.run(["chattr", "+i", str(path)], capture_output=True, text=True)
    if made.returncode != 0:
        pytest.skip(f"root writes anywhere and chattr +i is refused here: {made.stderr.strip()}")
    try:
        yield path
    finally:
        subprocess.run(["chattr", "-i", str(path)], check=True)


def test_output_in_a_read_only_folder_is_found_before_any_check(
    tmp_path, capsys, no_checks_may_run
):
    gains = _gains(tmp_path, BASE)
    with _unwritable_folder(tmp_path / "locked") as locked:
        _assert_refused(
            *_run(capsys, "check", gains, *QUICK, "--junit", locked / "j.xml"), "cannot create"
        )


def test_sweep_on_a_missing_file_is_invalid_input(tmp_path, capsys):
    code, out, err = _run(
        capsys, "sweep", tmp_path / "missing.yaml", "--grid", "gains.Kv=10:20:2", "--executor",
        "local",
    )
    _assert_refused(code, out, err, "missing.yaml", "not found")


@pytest.mark.parametrize(
    "address",
    ["not an address", "tcp://", "foo://host:8786", "tcp://host:99999", "tcp://host:port",
     "inproc://x", "tcp://[::1", "host"],
)
def test_malformed_scheduler_address_is_refused_before_connecting(address, tmp_path, capsys):
    gains = _gains(tmp_path, BASE)
    started = time.perf_counter()
    code, out, err = _run(capsys, "sweep", gains, "--grid", "gains.Kv=10:20:2", "--scheduler",
                          address, "-o", tmp_path / "s")
    _assert_refused(code, out, err, "--scheduler")
    assert time.perf_counter() - started < 5
    assert not (tmp_path / "s.csv").exists()


def test_unreachable_scheduler_fails_fast(tmp_path, capsys):
    with socket.socket() as probe:  # a port on which nothing listens
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    gains = _gains(tmp_path, BASE)
    started = time.perf_counter()
    code, out, err = _run(capsys, "sweep", gains, "--grid", "gains.Kv=10:20:2", "--scheduler",
                          f"tcp://127.0.0.1:{port}", "--connect-timeout", "1", "-o",
                          tmp_path / "s")
    elapsed = time.perf_counter() - started
    assert code == EXIT_INVALID, err
    assert "cannot reach a Dask scheduler" in err and "Traceback" not in err
    assert elapsed < 15, elapsed
    assert not (tmp_path / "s.csv").exists()


def test_internal_error_is_one_line_and_debug_shows_the_traceback(tmp_path, capsys, monkeypatch):
    def broken(*args, **kwargs):
        raise ZeroDivisionError("synthetic bug")

    monkeypatch.setattr(qverify.gate, "run_gate", broken)
    gains = _gains(tmp_path, BASE)
    code, out, err = _run(capsys, "check", gains, *QUICK)
    assert code == EXIT_INTERNAL
    assert "Traceback" not in err
    (line,) = [line for line in err.splitlines() if "internal error" in line]
    assert "bug in qverify" in line and "ZeroDivisionError: synthetic bug" in line
    assert "--debug" in line
    code, out, err = _run(capsys, "check", gains, *QUICK, "--debug")
    assert code == EXIT_INTERNAL
    assert "Traceback (most recent call last)" in err and "synthetic bug" in err
    assert main(["--debug", "check", str(gains), *QUICK]) == EXIT_INTERNAL


# ------------------------------------------------------------------------ hangs (bounded)

_BOMB = 'x0: &a0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]\n' + "".join(
    f"x{i}: &a{i} [" + ",".join([f"*a{i - 1}"] * 9) + "]\n" for i in range(1, 10)
)


@pytest.mark.parametrize(
    ("old", "new"),
    [
        ("controller: rmrc", "controller: *a9"),
        ("task: pose", "task: *a9"),
        ("interpolation: slerp", "interpolation: *a9"),
        ("time_law: quintic", "time_law: *a9"),
        ("orientation_lift: continuous", "orientation_lift: *a9"),
        ("arm: puma560", "arm: *a9"),
        ("Kp: 8", "Kp: *a9"),
        ("controller: rmrc", "controller: rmrc\n? *a9\n: 1"),  # as a mapping key
        ("controller: rmrc", "controller: rmrc\nmerged:\n  <<: [*a9]"),  # in a merge
    ],
    ids=["controller", "task", "interpolation", "time_law", "lift", "arm", "gain", "key", "merge"],
)
def test_alias_bomb_is_refused_quickly_without_expanding(
    old, new, tmp_path, capsys, no_checks_may_run
):
    assert old in BASE
    path = _gains(tmp_path, _BOMB + BASE.replace(old, new))
    started = time.perf_counter()
    code, out, err = _run(capsys, "check", path, *QUICK)
    assert time.perf_counter() - started < 2
    _assert_refused(code, out, err, f"more than {MAX_YAML_NODES} values", "alias bomb")
    assert len(err) < 400


@pytest.mark.parametrize(
    ("prefix", "fragment"),
    [
        ("x: &r [*r]\n", "recursive alias"),
        ("x: " + "[" * 5000 + "]" * 5000 + "\n", "nests deeper than 20"),
        ("x0: &d0 [1]\n" + "".join(f"x{i}: &d{i} [*d{i - 1}]\n" for i in range(1, 300)),
         "with its aliases expanded"),
    ],
    ids=["recursive", "deep", "deep-through-aliases"],
)
def test_yaml_structure_limits(prefix, fragment, tmp_path, capsys, no_checks_may_run):
    path = _gains(tmp_path, prefix + BASE)
    started = time.perf_counter()
    _assert_refused(*_run(capsys, "check", path, *QUICK), fragment)
    assert time.perf_counter() - started < 3


def test_ten_megabyte_file_is_refused_by_size_before_it_is_read(
    tmp_path, capsys, no_checks_may_run
):
    path = _gains(tmp_path, BASE + 'junk: "' + "x" * 10_000_000 + '"\n')
    started = time.perf_counter()
    _assert_refused(*_run(capsys, "check", path, *QUICK), "bytes; the limit is 262144")
    assert time.perf_counter() - started < 1


@pytest.mark.parametrize("layout", ["one flow line", "one value a line"])
def test_a_dense_file_under_the_size_limit_stops_at_the_value_limit(
    layout, tmp_path, capsys, no_checks_may_run
):
    room = 262_144 - len(BASE) - 20
    if layout == "one flow line":
        junk = "junk: [" + ",".join(["1"] * 130_000)[:room] + "]\n"
    else:
        junk = "junk:\n" + "".join(f"  - {i}\n" for i in range(40_000))[:room]
    path = _gains(tmp_path, BASE + junk)
    started = time.perf_counter()
    _assert_refused(*_run(capsys, "check", path, *QUICK), "more than 5000 values")
    assert time.perf_counter() - started < 10


def _cyclic_urdf() -> str:
    """rrr_position_arm with an extra pair of links whose joints form a cycle."""
    cycle = (
        '  <link name="loop_a"/>\n  <link name="loop_b"/>\n'
        '  <joint name="a_to_b" type="revolute"><parent link="loop_a"/><child link="loop_b"/>'
        '<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>\n'
        '  <joint name="b_to_a" type="revolute"><parent link="loop_b"/><child link="loop_a"/>'
        '<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>\n'
    )
    return RRR_URDF.replace("</robot>", cycle + "</robot>")


def test_urdf_joint_cycle_is_refused_not_walked_forever(tmp_path, capsys, no_checks_may_run):
    (tmp_path / "cyclic.urdf").write_text(_cyclic_urdf())
    text = (EXAMPLES / "rrr_position.yaml").read_text()
    text = text.replace("urdf/rrr_position_arm.urdf", "cyclic.urdf").replace(
        "end_effector: tool", "end_effector: loop_a"
    )
    path = _gains(tmp_path, text)
    started = time.perf_counter()
    _assert_refused(*_run(capsys, "check", path, *QUICK), "form a cycle", "'a_to_b'", "cyclic")
    _assert_refused(
        *_run(capsys, "arm", tmp_path / "cyclic.urdf", "--end-effector", "loop_a"), "cycle"
    )
    assert time.perf_counter() - started < 5


@pytest.mark.parametrize("workers", ["0", "-1", "65", "99999999999999999999"])
def test_sweep_worker_count_out_of_range_is_usage_error(workers, tmp_path, capsys):
    gains = _gains(tmp_path, BASE)
    code, out, err = _run(capsys, "sweep", gains, "--grid", "gains.Kv=10:20:2", "--workers",
                          workers)
    _assert_refused(code, out, err, "--workers", "1 to 64")


def test_grid_larger_than_the_limit_is_refused(tmp_path, capsys):
    gains = _gains(tmp_path, BASE)
    code, out, err = _run(capsys, "sweep", gains, "--grid", "gains.Kv=10:20:200", "--grid",
                          "gains.Kp=1:2:200", "--executor", "local")
    _assert_refused(code, out, err, "40000 points", "10000")


# -------------------------------------------------------------- wrong exit codes (grids)


@pytest.mark.parametrize(
    ("example", "grid", "fragment"),
    [
        ("puma560_rmrc.yaml", "gains.Kv=nan:10:3", "finite"),
        ("puma560_rmrc.yaml", "gains.Kv=1:inf:3", "finite"),
        ("puma560_rmrc.yaml", "gains.Kv=1:1e308:3", "[-1e4, 1e4]"),
        ("puma560_rmrc.yaml", "gains.Kv=1e-300:1:2", "at least 1e-6"),
        ("puma560_rmrc.yaml", "gains.Kpp=1:10:3", "has no gain 'Kpp'"),
        ("puma560_rmrc.yaml", "gains.Kn=1:10:3", "the RMRC has no gain Kn"),
        ("rrr_position.yaml", "gains.Ko=1:10:3", "does not use gain 'Ko'"),
        ("puma560_rmrc.yaml", "requirements.control_rate_hz=-10:100:3", "[1, 1e5] Hz"),
        ("puma560_rmrc.yaml", "requirements.control_rate_hz=1:1e308:3", "[1, 1e5] Hz"),
        ("puma560_rmrc.yaml", "gains.Kv=1:2:3:cubic", "START:STOP:N"),
        ("puma560_rmrc.yaml", "gains.Kv=1:2:1e3", "numbers"),
        ("puma560_rmrc.yaml", "gains.Kv=1:2:0", "1 to 10000"),
    ],
)
@pytest.mark.parametrize("command", ["sweep", "tune"])
def test_grid_values_are_validated_like_the_yaml(
    example, grid, fragment, command, tmp_path, capsys, no_checks_may_run
):
    output = tmp_path / ("tuned.yaml" if command == "tune" else "out")
    code, out, err = _run(capsys, command, EXAMPLES / example, "--grid", grid, "--executor",
                          "local", "-o", output)
    _assert_refused(code, out, err, fragment)
    assert not list(tmp_path.iterdir())  # nothing written


def test_same_key_swept_twice_is_refused(capsys):
    code, out, err = _run(capsys, "sweep", EXAMPLES / "puma560_rmrc.yaml", "--grid",
                          "gains.Kv=1:2:2", "--grid", "gains.Kv=3:4:2", "--executor", "local")
    _assert_refused(code, out, err, "swept twice")


# ------------------------------------------------------------------------------ lost data


def test_same_stem_reports_get_distinct_names(tmp_path, capsys):
    for folder in ("a", "b"):
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "gains.yaml").write_text(BASE)
    files = [tmp_path / "a" / "gains.yaml", tmp_path / "b" / "gains.yaml"]
    assert _labels([str(f) for f in files]) == ["a-gains", "b-gains"]
    assert _labels(["x/gains.yaml", "x/gains.yaml", "y.yaml"]) == ["gains", "gains-2", "y"]
    assert _labels(["g.yaml", "g.yaml", "g-2.yaml"]) == ["g", "g-2", "g-2-2"]
    report = tmp_path / "out" / "report.html"
    code, out, err = _run(capsys, "check", *files, *QUICK, "--report", report)
    assert code == EXIT_OK, err
    written = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert written == ["report-a-gains.html", "report-b-gains.html"]
    assert all("qverify report: gains.yaml" in (tmp_path / "out" / n).read_text() for n in written)
    assert f"report written to {tmp_path / 'out' / 'report-b-gains.html'}" in err.splitlines()


@pytest.mark.parametrize("option", ["--junit", "--report"])
def test_output_onto_an_input_is_refused_and_the_input_is_unchanged(
    option, tmp_path, capsys, no_checks_may_run
):
    gains = _gains(tmp_path, BASE)
    before = _digest(gains)
    _assert_refused(*_run(capsys, "check", gains, *QUICK, option, gains), "input file")
    (tmp_path / "alias.yaml").symlink_to(gains)
    _assert_refused(*_run(capsys, "check", gains, *QUICK, option, tmp_path / "alias.yaml"),
                    "input file")
    os.link(gains, tmp_path / "hard.yaml")
    _assert_refused(*_run(capsys, "check", gains, *QUICK, option, tmp_path / "hard.yaml"),
                    "input file")
    assert _digest(gains) == before


def test_output_onto_the_urdf_input_is_refused(tmp_path, capsys, no_checks_may_run):
    shutil.copytree(EXAMPLES / "urdf", tmp_path / "urdf")
    gains = _gains(tmp_path, (EXAMPLES / "rrr_position.yaml").read_text())
    urdf = tmp_path / "urdf" / "rrr_position_arm.urdf"
    before = _digest(urdf)
    _assert_refused(*_run(capsys, "check", gains, *QUICK, "--report", urdf), "input file")
    assert _digest(urdf) == before


def test_two_outputs_on_one_path_are_refused(tmp_path, capsys, no_checks_may_run):
    gains = _gains(tmp_path, BASE)
    target = tmp_path / "out.xml"
    _assert_refused(
        *_run(capsys, "check", gains, *QUICK, "--junit", target, "--report", target),
        "also written by --junit",
    )


def test_tune_output_onto_the_input_is_refused(tmp_path, capsys, no_checks_may_run):
    gains = _gains(tmp_path, BASE)
    before = _digest(gains)
    code, out, err = _run(capsys, "tune", gains, "--grid", "gains.Kv=30:60:2", "--executor",
                          "local", "-o", gains)
    _assert_refused(code, out, err, "-o/--output", "input file")
    assert _digest(gains) == before
    with pytest.raises(OutputError, match="input file"):
        from qverify.sweep import write_tuned_yaml

        write_tuned_yaml(gains, {"gains.Kv": 30.0}, ["gains.Kv"], gains)
    assert _digest(gains) == before


def test_sweep_prefix_whose_csv_is_the_input_is_refused(tmp_path, capsys, no_checks_may_run):
    gains = _gains(tmp_path, BASE, name="table.json")
    before = _digest(gains)
    code, out, err = _run(capsys, "sweep", gains, "--grid", "gains.Kv=30:60:2", "--executor",
                          "local", "-o", tmp_path / "table")
    _assert_refused(code, out, err, "input file")
    assert _digest(gains) == before


def test_replacing_an_existing_output_is_announced_on_one_line(tmp_path, capsys):
    gains = _gains(tmp_path, BASE)
    junit = tmp_path / "junit.xml"
    junit.write_text("old results")
    code, out, err = _run(capsys, "check", gains, *QUICK, "--junit", junit)
    assert code == EXIT_OK, err
    assert f"qverify: replaced the existing file {junit}" in err.splitlines()
    assert junit.read_text().startswith("<?xml")
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".qverify")] == []


def test_a_failed_write_keeps_the_previous_file_and_leaves_no_temporary(tmp_path, monkeypatch):
    target = tmp_path / "report.html"
    target.write_text("previous report")

    def full_disk(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(qverify.safe_io.os, "fsync", full_disk)
    with pytest.raises(OutputError, match="No space left on device.*unchanged"):
        atomic_write_text(target, "new report")
    assert target.read_text() == "previous report"
    assert [p.name for p in tmp_path.iterdir()] == ["report.html"]


def test_a_write_that_fails_after_the_checks_is_exit_2_with_the_results_printed(
    tmp_path, capsys, monkeypatch
):
    gains = _gains(tmp_path, BASE)
    junit = tmp_path / "junit.xml"

    def full_disk(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(qverify.safe_io.os, "fsync", full_disk)
    code = main(["check", str(gains), *QUICK, "--junit", str(junit)])
    captured = capsys.readouterr()
    assert code == EXIT_INVALID
    assert "-> pass" in captured.out  # the results were printed
    assert "cannot write" in captured.err and "No space left" in captured.err
    assert "Traceback" not in captured.err
    assert not junit.exists()


def test_output_plan_accepts_new_files_in_new_folders(tmp_path):
    plan = OutputPlan([tmp_path / "in.yaml"])
    path = plan.add(tmp_path / "new" / "deeper" / "out.html", "--report")
    plan.write_text(path, "<html></html>")
    assert (tmp_path / "new" / "deeper" / "out.html").read_text() == "<html></html>"


# ------------------------------------------------------------------------------- messages


@pytest.mark.parametrize(
    ("written", "advice"), [("4e1", "write 4.0e+1"), ("1e308", "write 1.0e+308"),
                            ("2e-3", "write 2.0e-3"), ("1.5e3", "write 1.5e+3")]
)
def test_yaml_1_1_number_hint(written, advice, tmp_path, capsys, no_checks_may_run):
    path = _gains(tmp_path, BASE.replace("Kv: 40", f"Kv: {written}"))
    _assert_refused(*_run(capsys, "check", path, *QUICK), "YAML 1.1", advice)


def test_decimal_comma_and_yes_key_hints(tmp_path):
    with pytest.raises(ConfigError, match=r"decimal comma\? write 2\.5"):
        parse_config(BASE.replace("duration: 2.0", "duration: 2,5"), "g.yaml")
    with pytest.raises(ConfigError, match="quote the key"):
        parse_config(BASE + "yes: 1\n", "g.yaml")


def test_merge_keys_are_supported_and_own_keys_override():
    text = BASE.replace(
        "    - delta_position: [0.0, 0.10, -0.05]              # base frame, m\n",
        "    - &first\n      delta_position: [0.0, 0.10, -0.05]\n",
    ).replace(
        "    - delta_position: [0.05, 0.0, 0.05]\n"
        "      delta_orientation: {axis_angle_deg: [1, 0, 0, -20]}\n"
        "      duration: 1.5\n",
        "    - <<: *first\n      duration: 1.5\n",
    )
    assert "<<: *first" in text
    config = parse_config(text, "merge.yaml")
    first, second = config.trajectory.waypoints
    assert second.duration == 1.5  # its own key overrides the merged one
    np.testing.assert_allclose(second.position - first.position, [0.0, 0.10, -0.05])
    with pytest.raises(ConfigError, match="duplicate key"):
        parse_config(text.replace("duration: 1.5\n", "duration: 1.5\n      duration: 1.0\n"), "m")
    with pytest.raises(ConfigError, match="merg"):
        parse_config(text.replace("<<: *first", "<<: 3"), "m")


@pytest.mark.parametrize(
    "tagged",
    ["!!int abc", '!!int ""', "!!float abc", "!!bool maybe", "!!timestamp x", "!!int 0b2",
     "!!int 1:x", "!!map [1]", "!!seq {a: 1}", "!!omap [1]", "!!int 0x" + "f" * 200,
     "!!python/object/apply:os.system [echo]", "!custom x"],
)
def test_a_value_that_does_not_fit_its_tag_is_invalid_yaml(tagged, tmp_path, capsys,
                                                           no_checks_may_run):
    path = _gains(tmp_path, BASE.replace("controller: rmrc", f"controller: {tagged}"))
    _assert_refused(*_run(capsys, "check", path, *QUICK), f"{path}:4:")


def test_nul_byte_message_gives_line_and_column(tmp_path, capsys):
    path = _gains(tmp_path, BASE.replace("Kv: 40", "Kv: 4\x000"))
    code, out, err = _run(capsys, "check", path, *QUICK)
    _assert_refused(code, out, err, f"{path}:10:", "column 8", "NUL")
    with pytest.raises(ConfigError) as info:
        parse_config(BASE.replace("Kv: 40", "Kv: 4\x000"), "text.yaml")
    assert info.value.line == 10 and "column 8" in str(info.value)
    assert "<unicode string>" not in str(info.value)
    with pytest.raises(ConfigError, match=r"text.yaml:1: column 13: the control character"):
        parse_config("arm: puma560\x07\n", "text.yaml")


def test_long_values_are_cut_in_messages(tmp_path, capsys, no_checks_may_run):
    for old, new in (
        ("controller: rmrc", "controller: " + "y" * 200_000),
        ("controller: rmrc", "controller: rmrc\n" + "k" * 1000 + ": 1"),  # YAML's key limit
        ("arm: puma560", "arm: " + "z" * 100_000 + ".urdf"),
        ("start_q: qn", "start_q: " + "q" * 100_000),
    ):
        path = _gains(tmp_path, BASE.replace(old, new))
        code, out, err = _run(capsys, "check", path, *QUICK)
        assert code == EXIT_INVALID and "Traceback" not in err
        assert len(err) < 800, err[:300]
        assert "characters)" in err


def test_nan_in_a_urdf_origin_names_the_file_and_the_joint(tmp_path, capsys, no_checks_may_run):
    urdf = tmp_path / "nan_arm.urdf"
    urdf.write_text(RRR_URDF.replace('<origin xyz="0 0 0.15" rpy="1.5707963267948966 0 0"/>',
                                     '<origin xyz="0 nan 0.15" rpy="1.5707963267948966 0 0"/>'))
    text = (EXAMPLES / "rrr_position.yaml").read_text()
    path = _gains(tmp_path, text.replace("urdf/rrr_position_arm.urdf", "nan_arm.urdf"))
    _assert_refused(*_run(capsys, "check", path, *QUICK), "nan_arm.urdf", "joint 'shoulder'",
                    "origin xyz", "NaN")


def test_numpy_runtime_warnings_do_not_reach_stderr(tmp_path, capsys, monkeypatch):
    real = qverify.gate.run_gate

    def noisy(*args, **kwargs):
        np.exp(np.array([1e5]))  # RuntimeWarning: overflow encountered in exp
        np.array([0.0]) / np.array([0.0])  # RuntimeWarning: invalid value
        return real(*args, **kwargs)

    monkeypatch.setattr(qverify.gate, "run_gate", noisy)
    gains = _gains(tmp_path, BASE)
    code, out, err = _run(capsys, "check", gains, *QUICK)
    assert code == EXIT_OK
    assert "RuntimeWarning" not in err and "overflow" not in err
    code, out, err = _run(capsys, "check", gains, *QUICK, "--debug")
    assert "qverify: warning: overflow encountered in exp" in err.splitlines()


def test_every_error_is_one_line(tmp_path, capsys):
    path = _gains(tmp_path, BASE.replace("Kv: 40", "Kv: [40, 40"))
    code, out, err = _run(capsys, "check", path, *QUICK)
    assert code == EXIT_INVALID
    assert len(err.strip().splitlines()) == 1, err


def test_samples_out_of_range_is_usage_error(capsys, no_checks_may_run):
    for samples in ("-1", "1000001"):
        code, out, err = _run(capsys, "check", EXAMPLES / "puma560_rmrc.yaml", "--samples",
                              samples)
        _assert_refused(code, out, err, "--samples")


def test_a_non_spd_gain_is_still_a_failed_check_not_invalid_input(tmp_path, capsys):
    path = _gains(tmp_path, BASE.replace("Kv: 40", "Kv: -40"))
    code, out, err = _run(capsys, "check", path, *QUICK)
    assert code == EXIT_FAIL and "gains_valid" in out


def test_load_config_reads_only_bounded_utf8(tmp_path):
    path = _gains(tmp_path, "\ufeff" + BASE)  # a UTF-8 byte-order mark is fine
    assert load_config(path).controller == "rmrc"
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "absent.yaml")
    with pytest.raises(ConfigError, match="folder"):
        load_config(tmp_path)
