"""Hostile input, round two (issue 21): every failure has its documented exit code.

One named test (or parametrised group) per class of the issue: OS and encoding failures of an
input or output (exit 2, the path named), degenerate and invalid models (refused, naming the
rows or names), what is not used (``Kn`` without redundancy, a diagonal ``kv``), clipped
echoes, ``tune --in-place`` round trips, and numeric libraries that cannot load.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import pathlib
import shutil
import socket
import sys
import threading
import time
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import yaml

import qverify.gate
from qverify.cli import EXIT_INVALID, main
from qverify.config import MAX_CHAIN_JOINTS, ConfigError, apply_overrides, parse_config
from qverify.safe_io import MAX_PATH_BYTES, OutputError, atomic_write_text
from qverify.sweep import parse_grid, tuned_yaml_text

ROOT = pathlib.Path(__file__).parents[1]
EXAMPLES = ROOT / "examples"
QUICK = ["--no-sim", "--no-falsify", "--samples", "0"]
RRR = EXAMPLES / "rrr_position.yaml"


def _run(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _error_lines(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith("qverify: error:")]


@pytest.fixture
def no_checks_may_run(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("a check ran before the input was refused")

    monkeypatch.setattr(qverify.gate, "run_gate", refuse)


def _rrr_copy(folder: pathlib.Path, name: str | bytes) -> str:
    """examples/rrr_position.yaml (and the URDF it names) copied into ``folder`` as ``name``."""
    shutil.copytree(EXAMPLES / "urdf", folder / "urdf", dirs_exist_ok=True)
    path = os.path.join(os.fsencode(folder), name) if isinstance(name, bytes) else folder / name
    with open(path, "wb") as stream:
        stream.write(RRR.read_bytes())
    return os.fsdecode(path)


def _urdf(joints, tool_offset="0 0 0", *, duplicate: str | None = None, kind="revolute"):
    """A serial chain: one ``(origin xyz, axis xyz)`` per moving joint, then a fixed tool link
    at ``tool_offset``; ``duplicate`` repeats a link (``link``) or a joint (``joint``)."""
    inertial = (
        '<inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" '
        'ixz="0" iyz="0"/></inertial>'
    )
    links, body, parent = ['<link name="base"/>'], [], "base"
    for index, (xyz, axis) in enumerate(joints):
        child = f"l{index}"
        links.append(f'<link name="{child}">{inertial}</link>')
        body.append(
            f'<joint name="j{index}" type="{kind}"><parent link="{parent}"/>'
            f'<child link="{child}"/><origin xyz="{xyz}" rpy="0 0 0"/><axis xyz="{axis}"/>'
            '<limit lower="-2" upper="2" effort="50" velocity="2"/></joint>'
        )
        parent = child
    links.append('<link name="tool"/>')
    if duplicate == "link":
        links.append('<link name="tool"/>')
    body.append(
        f'<joint name="{"j0" if duplicate == "joint" else "tool_joint"}" type="fixed">'
        f'<parent link="{parent}"/><child link="tool"/><origin xyz="{tool_offset}"/></joint>'
    )
    return '<?xml version="1.0"?>\n<robot name="chain">' + "".join(links + body) + "</robot>"


def _gains_for(urdf_name: str, task: str, dof: int = 3) -> str:
    gains = {"position": "Kp: 8\n  Kv: 40", "orientation": "Ko: 8\n  Kv: 40"}[task]
    tolerance = {"position": "position_m: 0.001", "orientation": "orientation_deg: 0.5"}[task]
    return (
        f"arm: {urdf_name}\nend_effector: tool\ncontroller: rmrc\ntask: {task}\n"
        f"gains:\n  {gains}\n"
        f"trajectory:\n  start_q: {[0.1] * dof}\n  interpolation: slerp\n  time_law: quintic\n"
        "  waypoints:\n    - {delta_position: [0, 0, 0], duration: 2.0}\n"
        "requirements:\n  control_rate_hz: 1000\n  settle_time_s: 3.5\n"
        f"  tolerance: {{{tolerance}}}\n"
    )


# ----------------------------------------------- item 3: OS and encoding failures (exit 2)


def test_an_output_path_longer_than_path_max_is_refused_before_any_check(
    tmp_path, capsys, no_checks_may_run
):
    deep = "/".join(["d" * 200] * 25)  # every name within 255 bytes, the whole beyond 4096
    code, out, err = _run(capsys, "check", RRR, *QUICK, "--junit", tmp_path / deep / "j.xml")
    assert code == EXIT_INVALID and out == ""
    (line,) = _error_lines(err)
    assert "--junit" in line and "PATH_MAX" in line and "ddd" in line
    assert "internal error" not in err


def test_the_os_refusing_a_path_at_write_time_is_an_output_error_naming_it(tmp_path):
    deep = tmp_path.joinpath(*(["e" * 250] * 20), "out.xml")  # ENAMETOOLONG from the OS
    assert len(os.fsencode(str(deep))) > MAX_PATH_BYTES
    with pytest.raises(OutputError, match="cannot write .*eeee.*File name too long"):
        atomic_write_text(deep, "x")


def test_a_non_utf8_input_name_is_written_escaped_into_valid_junit_and_html(tmp_path, capsys):
    gains = _rrr_copy(tmp_path, b"g\xff.yaml")
    junit, report = tmp_path / "j.xml", tmp_path / "r.html"
    code, out, err = _run(capsys, "check", gains, *QUICK, "--junit", junit, "--report", report)
    assert code in (0, 1, 3), err
    assert "internal error" not in err
    text = junit.read_bytes().decode("utf-8")  # valid UTF-8, strictly
    suite = ET.fromstring(text.encode()).find("testsuite")
    assert suite.get("name").endswith("g\\udcff.yaml")  # the byte, as the messages show it
    assert "g\\udcff.yaml" in report.read_bytes().decode("utf-8")


def _full_stdout(monkeypatch):
    stream = open("/dev/full", "w")  # noqa: SIM115 — closed by the monkeypatch's owner
    monkeypatch.setattr(sys, "stdout", stream)
    return stream


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
@pytest.mark.parametrize(
    "argv",
    [["schema"], ["arm", "puma560", "--json"], ["check", str(RRR), *QUICK, "--json"]],
    ids=["schema", "arm --json", "check --json"],
)
def test_standard_output_on_a_full_device_is_exit_2_naming_it(argv, monkeypatch, capsys):
    stream = _full_stdout(monkeypatch)
    try:
        code = main(argv)
    finally:
        stream.close()
    err = capsys.readouterr().err
    assert code == EXIT_INVALID, err
    (line,) = _error_lines(err)
    assert "standard output" in line and "No space left on device" in line
    assert "internal error" not in err


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
def test_a_report_on_a_full_device_is_refused_before_any_check(capsys, no_checks_may_run):
    code, out, err = _run(capsys, "check", RRR, *QUICK, "--report", "/dev/full")
    assert code == EXIT_INVALID and "/dev/full" in _error_lines(err)[0]


def test_an_ascii_terminal_gets_ascii_fallbacks_for_the_tables_symbols(monkeypatch):
    raw = io.BytesIO()
    stream = io.TextIOWrapper(raw, encoding="ascii", errors="strict")  # PYTHONIOENCODING=ascii
    monkeypatch.setattr(sys, "stdout", stream)
    code = main(["check", str(RRR), *QUICK])
    stream.flush()
    text = raw.getvalue().decode("ascii")  # every byte ASCII
    assert code in (0, 1, 3)
    assert "condition_59" in text and "Q > 0" in text and "alpha" in text  # Q ≻ 0, α
    assert "sigma_min(J) >=" in text  # σ_min(J) ≥


def test_the_fallbacks_cover_every_symbol_the_table_uses():
    from qverify.cli import ASCII_FALLBACKS

    text = "Q ≻ 0, λ_min ⪰ ‖e‖ ≤ 1e-6 × α · √2, σ ≥ ½, 30°, A ⊁ 0 … ö"
    encoded = text.encode("ascii", errors="qverify-fallback").decode("ascii")
    assert encoded == (
        "Q > 0, lambda_min >= ||e|| <= 1e-6 x alpha * sqrt2, sigma >= 1/2, 30 deg, A not > 0 ... o"
    )
    assert all(value.isascii() for value in ASCII_FALLBACKS.values())


# -------------------------------------------------- item 4: degenerate and invalid models


@pytest.mark.parametrize(
    ("joints", "kind", "task", "rows"),
    [
        # three revolute axes through the tool: J_p ≡ 0
        ([("0 0 0.1", "1 0 0"), ("0 0 0", "0 1 0"), ("0 0 0", "0 0 1")], "revolute",
         "position", "row 1 (x of J_p), row 2 (y of J_p), row 3 (z of J_p)"),
        # prismatic joints only: J_o ≡ 0
        ([("0 0 0.1", "1 0 0"), ("0 0 0", "0 1 0"), ("0 0 0", "0 0 1")], "prismatic",
         "orientation", "row 4 (x of J_o), row 5 (y of J_o), row 6 (z of J_o)"),
        # a planar arm (parallel z axes) asked for a spatial position: z of J_p ≡ 0
        ([("0 0 0", "0 0 1"), ("0.3 0 0", "0 0 1"), ("0.3 0 0", "0 0 1")], "revolute",
         "position", "row 3 (z of J_p)"),
    ],
    ids=["J_p zero", "J_o zero", "planar z row"],
)
def test_a_task_row_of_j_that_is_identically_zero_is_refused_naming_the_rows(
    joints, kind, task, rows, tmp_path
):
    (tmp_path / "arm.urdf").write_text(_urdf(joints, "0.2 0 0" if "planar" in rows else "0 0 0",
                                             kind=kind))
    from qverify.urdf import load_urdf

    chain = load_urdf(tmp_path / "arm.urdf", "tool")
    rng = np.random.default_rng(7)  # independent: the Jacobian at other configurations
    jacobians = [chain.jacobian(rng.uniform(-2, 2, 3)) for _ in range(20)]
    zero_rows = [r for r in range(6) if max(abs(j[r]).max() for j in jacobians) < 1e-12]
    assert [f"row {r + 1}" for r in zero_rows if (r < 3) == (task == "position")] == [
        part.split(" (")[0] for part in rows.split(", ")
    ]
    with pytest.raises(ConfigError) as caught:
        parse_config(_gains_for("arm.urdf", task), "g.yaml", tmp_path)
    assert caught.value.key == "task"
    assert rows in str(caught.value) and "never full rank" in str(caught.value)


def test_an_arm_whose_task_rows_move_is_still_accepted(tmp_path):
    joints = [("0 0 0.1", "0 0 1"), ("0 0 0.3", "0 1 0"), ("0.3 0 0", "0 1 0")]
    (tmp_path / "arm.urdf").write_text(_urdf(joints, "0.2 0 0"))
    config = parse_config(_gains_for("arm.urdf", "position"), "g.yaml", tmp_path)
    assert config.chain.dof == 3


@pytest.mark.parametrize(("duplicate", "fragment"), [("link", "<link>"), ("joint", "<joint>")])
def test_duplicate_link_or_joint_names_are_refused(duplicate, fragment, tmp_path, capsys):
    joints = [("0 0 0.1", "0 0 1"), ("0 0 0.3", "0 1 0"), ("0.3 0 0", "0 1 0")]
    (tmp_path / "arm.urdf").write_text(_urdf(joints, "0.2 0 0", duplicate=duplicate))
    name = "'tool'" if duplicate == "link" else "'j0'"
    with pytest.raises(ConfigError, match=f"2 {fragment} elements are named {name}"):
        parse_config(_gains_for("arm.urdf", "position"), "g.yaml", tmp_path)
    code, out, err = _run(capsys, "arm", tmp_path / "arm.urdf", "--end-effector", "tool")
    assert code == EXIT_INVALID and out == "" and name in _error_lines(err)[0]


def test_qverify_arm_applies_the_same_joint_limit_as_check(tmp_path, capsys):
    dof = MAX_CHAIN_JOINTS + 8
    joints = [("0 0 0.05", "0 0 1" if i % 2 else "0 1 0") for i in range(dof)]
    (tmp_path / "long.urdf").write_text(_urdf(joints, "0 0 0.05"))
    with pytest.raises(ConfigError, match=f"{dof} moving joints.*at most {MAX_CHAIN_JOINTS}"):
        parse_config(_gains_for("long.urdf", "position", dof), "g.yaml", tmp_path)
    code, out, err = _run(capsys, "arm", tmp_path / "long.urdf", "--end-effector", "tool")
    assert code == EXIT_INVALID and out == ""
    assert f"{dof} moving joints" in err and f"at most {MAX_CHAIN_JOINTS}" in err


# ----------------------------------------------------------- item 5: what is not used is said


PUMA_RAC = (EXAMPLES / "puma560_rac.yaml").read_text()
PANDA_RAC = (EXAMPLES / "panda_rac.yaml").read_text()


def test_kn_on_an_arm_without_redundancy_is_refused():
    text = PUMA_RAC.replace("gains:\n", "gains:\n  Kn: -3\n", 1)
    with pytest.raises(ConfigError, match="6 joints and the pose task 6 rows") as caught:
        parse_config(text, "g.yaml", EXAMPLES)
    assert caught.value.key == "gains.Kn" and caught.value.line == 5
    # the same arm under a position task has 3 joints of self-motion: Kn is read
    position = text.replace("controller: rac", "controller: rac\ntask: position")
    assert parse_config(position, "g.yaml", EXAMPLES).gains["Kn"].shape == (6, 6)
    # and a redundant arm keeps it under the pose task
    np.testing.assert_array_equal(
        parse_config(PANDA_RAC, "p.yaml", EXAMPLES).gains["Kn"], 5 * np.eye(7)
    )


def test_sweeping_kn_on_an_arm_without_redundancy_is_refused():
    config = parse_config(PUMA_RAC, "g.yaml", EXAMPLES)
    with pytest.raises(ConfigError, match="no self-motion"):
        apply_overrides(config, {"gains.Kn": 2.0})
    panda = parse_config(PANDA_RAC, "p.yaml", EXAMPLES)
    np.testing.assert_array_equal(
        apply_overrides(panda, {"gains.Kn": 2.0}).gains["Kn"], 2 * np.eye(7)
    )


def test_a_diagonal_kv_is_refused_by_check_and_schema_alike():
    import jsonschema

    from qverify.config import schema_path

    text = PUMA_RAC.replace("kv: 20", "kv: [20, 21, 22]")
    assert text != PUMA_RAC
    with pytest.raises(ConfigError, match="gains.kv: expected a number") as caught:
        parse_config(text, "g.yaml", EXAMPLES)
    assert "array" not in str(caught.value)  # no numpy text in the message
    schema = json.loads(schema_path().read_text(encoding="utf-8"))
    assert not jsonschema.Draft202012Validator(schema).is_valid(yaml.safe_load(text))


@pytest.mark.parametrize("arm", ["puma560", "rrr.urdf"])
def test_a_long_end_effector_is_cut_and_the_valid_frames_kept(arm, tmp_path, capsys):
    if arm.endswith(".urdf"):
        shutil.copy(EXAMPLES / "urdf" / "rrr_position_arm.urdf", tmp_path / arm)
    long_name = "y" * 100_000
    code, out, err = _run(capsys, "arm", tmp_path / arm if "." in arm else arm,
                          "--end-effector", long_name)
    (line,) = _error_lines(err)
    assert code == EXIT_INVALID and len(line) < 1000
    assert "(100000 characters)" in line
    assert ("'link6'" if arm == "puma560" else "'tool'") in line  # the valid choices kept
    assert line.rstrip().endswith("]")  # the list whole


def test_a_grid_count_of_4400_digits_is_echoed_cut_not_clamped():
    with pytest.raises(ConfigError) as caught:
        parse_grid("gains.Kv=1:2:" + "9" * 4400)
    message = str(caught.value)
    assert "(4400 characters)" in message and "10001" not in message and len(message) < 200


# ------------------------------------------------------ item 6: tune --in-place round trips


ORIGINAL = (EXAMPLES / "puma560_rmrc.yaml").read_text()


@pytest.mark.parametrize("newline", ["\n", "\r\n"], ids=["LF", "CRLF"])
@pytest.mark.parametrize("bom", [False, True], ids=["no BOM", "BOM"])
def test_tune_in_place_twice_keeps_one_header_line_endings_and_bom(newline, bom):
    source = ORIGINAL.replace("\n", newline)
    first = tuned_yaml_text(source, "g.yaml", {"gains.Kv": 30.0}, ["gains.Kv"],
                            byte_order_mark=bom)
    second = tuned_yaml_text(first, "g.yaml", {"gains.Kp": 9.5}, ["gains.Kp"],
                             byte_order_mark=bom)
    for text in (first, second):
        data = text.encode("utf-8")
        assert data.startswith(b"\xef\xbb\xbf") == bom
        body = data.removeprefix(b"\xef\xbb\xbf")
        assert body.count(b"# Tuned by `qverify tune`") == 1  # one header
        if newline == "\r\n":  # every line ends in CRLF, none in a bare LF
            assert body.count(b"\n") == body.count(b"\r\n")
    # the second header names the second run's values only
    assert "gains.Kp = 9.5" in second and "gains.Kv = 30" not in second.splitlines()[1]
    # outside the header and the tuned values, the original bytes
    lines = second.removeprefix("\ufeff").split(newline)[2:]
    expected = source.replace("Kv: 40", "Kv: 30.0").replace("Kp: 8", "Kp: 9.5").split(newline)
    assert lines == expected
    config = parse_config(second.removeprefix("\ufeff"), "g.yaml", EXAMPLES)
    np.testing.assert_array_equal(config.gains["Kp"], 9.5 * np.eye(3))
    np.testing.assert_array_equal(config.gains["Kv"], 30.0 * np.eye(6))


def test_a_key_added_to_a_crlf_file_ends_its_line_with_crlf():
    source = ORIGINAL.replace("\n", "\r\n")
    tuned = tuned_yaml_text(source, "g.yaml", {"requirements.control_rate_hz": 500.0},
                            ["requirements.control_rate_hz"])
    data = tuned.encode()
    assert data.count(b"\n") == data.count(b"\r\n")
    assert parse_config(tuned, "g.yaml", EXAMPLES).requirements.control_rate_hz == 500.0


def test_has_byte_order_mark_reads_the_raw_bytes(tmp_path):
    from qverify.safe_io import has_byte_order_mark, read_text_file

    (tmp_path / "a.yaml").write_bytes(b"\xef\xbb\xbfarm: puma560\n")
    (tmp_path / "b.yaml").write_bytes(b"arm: puma560\n")
    assert has_byte_order_mark(tmp_path / "a.yaml") and not has_byte_order_mark(tmp_path / "b.yaml")
    assert read_text_file(tmp_path / "a.yaml", 100) == "arm: puma560\n"  # dropped on reading


# ------------------------------------------- item 7: numeric libraries that cannot load


def test_a_deleted_working_folder_is_said_before_the_numeric_libraries_load(tmp_path, capsys):
    here = os.getcwd()
    gone = tmp_path / "gone"
    gone.mkdir()
    os.chdir(gone)
    try:
        gone.rmdir()
        code = main(["check", str(RRR), *QUICK])
    finally:
        os.chdir(here)
    err = capsys.readouterr().err
    assert code == EXIT_INVALID
    (line,) = _error_lines(err)
    assert "working folder" in line and "MKL" in line and "cd to an existing folder" in line


def test_a_library_that_does_not_load_is_exit_2_naming_it(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "qverify.gate", None)  # import raises ImportError
    code, out, err = _run(capsys, "check", RRR, *QUICK)
    assert code == EXIT_INVALID
    (line,) = _error_lines(err)
    assert "cannot load qverify.gate" in line and "internal error" not in err


# ------------------------------------- item 1: every distributed call is bounded (loopback)


@contextlib.contextmanager
def _fake_server(behaviour: str):
    """A loopback TCP server that accepts and then: stays ``silent``, answers ``http`` (an
    HTTP 400, as a web server on the wrong port does), or ``closes`` the connection."""
    listener = socket.create_server(("127.0.0.1", 0))
    listener.settimeout(0.2)
    stop = threading.Event()
    held = []

    def serve():
        while not stop.is_set():
            try:
                connection, _ = listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            if behaviour == "http":
                connection.sendall(
                    b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\nConnection: close\r\n\r\n"
                )
                connection.close()
            elif behaviour == "closes":
                connection.close()
            else:
                held.append(connection)  # accepted, never answered

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield f"tcp://127.0.0.1:{listener.getsockname()[1]}"
    finally:
        stop.set()
        thread.join(2)
        listener.close()
        for connection in held:
            connection.close()


@pytest.mark.parametrize(
    ("behaviour", "fragment"),
    [
        ("silent", "sent no Dask handshake within 1 s"),
        ("http", "is not a Dask scheduler: it answered 'HTTP/1.1 400 Bad'"),
        ("closes", "is not a Dask scheduler: it closed the connection without a handshake"),
    ],
)
@pytest.mark.parametrize("command", ["sweep", "tune"])
def test_a_server_that_is_not_dask_is_exit_2_naming_it_within_the_deadline(
    behaviour, fragment, command, tmp_path, capsys, no_checks_may_run
):
    output = ["-o", tmp_path / "out"] if command == "sweep" else ["-o", tmp_path / "t.yaml"]
    with _fake_server(behaviour) as address:
        started = time.monotonic()
        code, out, err = _run(
            capsys, command, RRR, "--grid", "gains.Kv=30:40:2", "--no-sim" if command ==
            "tune" else "--samples", *([] if command == "tune" else ["0"]),
            "--scheduler", address, "--connect-timeout", "1", *output,
        )
        elapsed = time.monotonic() - started
    assert code == EXIT_INVALID, err
    (line,) = _error_lines(err)
    assert address in line and fragment in line, line
    assert elapsed < 4.0  # the 1 s deadline, and the file's validation
    assert not list(tmp_path.iterdir())  # nothing written


def test_a_tls_scheduler_without_certificates_is_exit_2_naming_the_settings(
    tmp_path, capsys, monkeypatch, no_checks_may_run
):
    for name in ("CA_FILE", "CLIENT__CERT", "CLIENT__KEY"):
        monkeypatch.delenv(f"DASK_DISTRIBUTED__COMM__TLS__{name}", raising=False)
    code, out, err = _run(capsys, "sweep", RRR, "--grid", "gains.Kv=30:40:2", "--samples", "0",
                          "--scheduler", "tls://127.0.0.1:9", "-o", tmp_path / "out")
    assert code == EXIT_INVALID, err
    (line,) = _error_lines(err)
    assert "needs TLS certificates" in line and "distributed.comm.tls.ca-file" in line, line
    assert "internal error" not in err and not list(tmp_path.iterdir())


@pytest.mark.parametrize("behaviour", ["silent", "http", "closes"])
def test_a_tls_server_that_is_not_dask_is_exit_2_within_the_deadline(
    behaviour, tmp_path, capsys, monkeypatch, no_checks_may_run
):
    """With certificates configured (a self-signed pair made by openssl), a tls:// address
    whose server stays silent, answers HTTP or closes is bounded by --connect-timeout."""
    import shutil
    import subprocess

    if shutil.which("openssl") is None:
        pytest.skip("needs the openssl command to make a self-signed certificate")
    key, cert = tmp_path / "key.pem", tmp_path / "cert.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout",
                    str(key), "-out", str(cert), "-days", "1", "-subj", "/CN=localhost"],
                   check=True, capture_output=True)  # fmt: skip
    monkeypatch.setenv("DASK_DISTRIBUTED__COMM__TLS__CA_FILE", str(cert))
    monkeypatch.setenv("DASK_DISTRIBUTED__COMM__TLS__CLIENT__CERT", str(cert))
    monkeypatch.setenv("DASK_DISTRIBUTED__COMM__TLS__CLIENT__KEY", str(key))
    import dask.config

    dask.config.refresh()  # Dask reads its environment variables at import
    output = tmp_path / "out"
    try:
        with _fake_server(behaviour) as address:
            address = address.replace("tcp://", "tls://")
            started = time.monotonic()
            code, out, err = _run(capsys, "sweep", RRR, "--grid", "gains.Kv=30:40:2",
                                  "--samples", "0", "--scheduler", address,
                                  "--connect-timeout", "1", "-o", output)  # fmt: skip
            elapsed = time.monotonic() - started
    finally:
        monkeypatch.undo()
        dask.config.refresh()
    assert code == EXIT_INVALID, err
    (line,) = _error_lines(err)
    assert address in line and "--scheduler" in line, line
    assert "()" not in line  # a reason is given, even when Dask's exception has no text
    assert elapsed < 6.0  # the 1 s deadline, Dask's TLS set-up and the file's validation
    assert not output.with_suffix(".csv").exists()


def test_the_probe_accepts_a_real_dask_scheduler_and_a_stuck_point_is_bounded():
    from distributed import Client, LocalCluster

    from qverify.sweep import collect_rows, probe_scheduler

    with LocalCluster(
        n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None,
        silence_logs=40,
    ) as cluster, Client(cluster) as client:
        probe_scheduler(cluster.scheduler_address, 3.0)  # a real handshake passes
        grid = [{"gains.Kv": 1.0}, {"gains.Kv": 2.0}]
        futures = {
            client.submit(lambda: {"verdict": "pass"}, pure=False): 0,
            client.submit(time.sleep, 3, pure=False): 1,  # stuck past the 0.5 s deadline
        }
        rows = [None, None]
        started = time.monotonic()
        collect_rows(futures, grid, rows, None, task_timeout=0.5)
        assert time.monotonic() - started < 5.0
    assert rows[0] == {"verdict": "pass"}
    assert rows[1]["verdict"] == "error" and "--task-timeout 0.5 s" in rows[1]["error"]
    assert rows[1]["gains.Kv"] == 2.0


@pytest.mark.parametrize("value", ["0", "-1", "1e9", "nan"])
def test_task_timeout_out_of_range_is_a_usage_error(value, capsys, no_checks_may_run):
    code, out, err = _run(capsys, "sweep", RRR, "--grid", "gains.Kv=30:40:2",
                          "--task-timeout", value)
    assert code == EXIT_INVALID and "--task-timeout" in _error_lines(err)[0]


# ---------------------------------- item 2: interruption is an outcome; outputs all or none


def _ctrl_c_as_on_a_terminal() -> None:
    """In the child before exec: SIGINT as a terminal's foreground job has it. A test worker
    (pytest-xdist) ignores SIGINT, and an ignored signal stays ignored across exec, which
    qverify, like any well-behaved command, then leaves alone."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _interrupt_in_the_gate(monkeypatch, how: str):
    """The gate interrupted: by Ctrl-C inside a compiled kernel (numba turns it into a
    SystemError whose context is the KeyboardInterrupt), or by a real SIGTERM."""
    import signal

    real_gate = qverify.gate.run_gate

    class SignalledOnCollection:
        """An object whose finaliser is where the signal lands: Python swallows an
        exception raised in ``__del__`` ("Exception ignored in ..."), as it does when a
        signal arrives while llvmlite disposes of a compiled object."""

        def __del__(self):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.2)  # the handler runs in here

    def gate(*args, **kwargs):
        if how == "swallowed":
            SignalledOnCollection()  # collected at once
            return real_gate(*args, **kwargs)  # the run goes on to its end
        if how == "sigterm":
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)  # the handler raises before this ends
            raise AssertionError("SIGTERM was not delivered")
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt:
            raise SystemError(  # noqa: B904 — numba keeps the interrupt as the context
                "CPUDispatcher(rk4_batch) returned a result with an exception set"
            )

    monkeypatch.setattr(qverify.gate, "run_gate", gate)


@pytest.mark.parametrize(
    ("how", "code"), [("numba", 130), ("sigterm", 143), ("swallowed", 143)]
)
def test_an_interrupted_check_is_130_or_143_and_writes_nothing(how, code, tmp_path, capsys,
                                                               monkeypatch):
    _interrupt_in_the_gate(monkeypatch, how)
    junit, report = tmp_path / "j.xml", tmp_path / "r.html"
    got, out, err = _run(capsys, "check", RRR, *QUICK, "--junit", junit, "--report", report)
    assert got == code, err
    assert "internal error" not in err and "Traceback" not in err
    assert "no output of this run was written" in err
    assert list(tmp_path.iterdir()) == []


def test_an_interrupt_between_outputs_leaves_every_previous_file_as_it_was(
    tmp_path, capsys, monkeypatch
):
    """Ctrl-C while the second output is written: neither the JUnit nor the report changes
    (the first is staged, not yet renamed), and no temporary file stays behind."""
    import qverify.reports.html

    junit, report = tmp_path / "j.xml", tmp_path / "r.html"
    junit.write_text("previous junit")
    report.write_text("previous report")
    real_write_bytes = pathlib.Path.write_bytes

    def write_bytes(self, data):
        if self.parent == tmp_path and b"<html" in data[:200].lower():
            raise KeyboardInterrupt  # Ctrl-C while the report is written
        return real_write_bytes(self, data)

    monkeypatch.setattr(pathlib.Path, "write_bytes", write_bytes)
    assert qverify.reports.html.render  # the report is rendered, then staged
    code, out, err = _run(capsys, "check", RRR, *QUICK, "--junit", junit, "--report", report)
    assert code == 130, err
    assert junit.read_text() == "previous junit" and report.read_text() == "previous report"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["j.xml", "r.html"]


def test_a_failed_write_of_one_output_writes_none_of_them(tmp_path, monkeypatch):
    from qverify.safe_io import OutputPlan

    plan = OutputPlan([])
    first, second = tmp_path / "a.csv", tmp_path / "a.json"
    plan.add(first, "-o")
    plan.add(second, "-o")

    def full(temporary):
        raise OSError(28, "No space left on device")

    with pytest.raises(OutputError, match="a.json.*No space left.*no output of this run"):
        plan.write_all([(first, lambda t: t.write_text("csv")), (second, full)])
    assert list(tmp_path.iterdir()) == []
    plan.write_texts([(first, "csv"), (second, "json")])  # and both, when both can be
    assert first.read_text() == "csv" and second.read_text() == "json"


def test_ctrl_c_inside_a_compiled_kernel_stops_a_local_sweep_not_an_error_row(
    tmp_path, capsys, monkeypatch
):
    _interrupt_in_the_gate(monkeypatch, "numba")
    prefix = tmp_path / "out"
    code, out, err = _run(capsys, "sweep", RRR, "--grid", "gains.Kv=30:40:2", "--executor",
                          "local", "-o", prefix)
    assert code == 130, err
    assert "internal error" not in err and "failed:" not in err
    assert list(tmp_path.iterdir()) == []  # neither the CSV nor the JSON


@pytest.mark.parametrize(
    ("signal_name", "phase", "code", "delay", "simulate"),
    [
        ("SIGTERM", "falsification", 143, 0.5, False),
        ("SIGINT", "falsification", 130, 1.2, False),
        ("SIGTERM", "proofs", 143, 0.5, False),
        ("SIGINT", "proofs", 130, 0.3, False),
        ("SIGINT", "simulation 2", 130, 0.3, True),
        ("SIGINT", "proofs", 130, 0.2, True),
    ],
    ids=["SIGTERM in the compiled falsification", "SIGINT in the compiled falsification",
         "SIGTERM in the proofs", "SIGINT in the proofs", "SIGINT in a Drake run",
         "SIGINT while pydrake loads"],
)
def test_a_real_signal_at_a_phase_is_its_exit_code_and_writes_nothing(
    signal_name, phase, code, delay, simulate, tmp_path
):
    """The installed command, signalled once its progress names the phase (a CI log: one
    line per step on stderr). A signal inside a compiled kernel once corrupted the call
    (segmentation faults, wrong objects): it now waits for the kernel call to end."""
    import signal
    import subprocess

    junit = tmp_path / "j.xml"
    mode = [] if simulate else ["--no-sim"]
    process = subprocess.Popen(
        [sys.executable, "-m", "qverify.cli", "check", str(RRR), *mode, "--samples", "0",
         "--junit", str(junit)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=_ctrl_c_as_on_a_terminal,
    )
    seen = []
    for line in process.stderr:
        seen.append(line)
        if phase in line:
            time.sleep(delay)  # inside the phase
            process.send_signal(getattr(signal, signal_name))
            break
    out, err = process.communicate(timeout=60)
    err = "".join(seen) + err
    assert process.returncode == code, err
    assert "internal error" not in err and "Traceback" not in err and "Warning" not in err
    assert "CRITICAL" not in err and "Could not initialize" not in err  # pydrake's own log
    assert "no output of this run was written" in err
    assert not junit.exists() and list(tmp_path.iterdir()) == []


def test_a_signal_during_a_compiled_call_is_handed_over_after_it_returns():
    """The held call finishes with its own result, then the handler the signal would have met
    runs (here Python's Ctrl-C handler): nothing is raised inside the call."""
    import signal

    from qverify.kernels import signals_held

    finished = []

    def kernel(x):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.2)  # a handler that raised would raise in here
        finished.append(x)
        return x + 1

    held = signals_held(kernel)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)  # as in a terminal
    try:
        with pytest.raises(KeyboardInterrupt):
            held(41)
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, previous)
    assert finished == [41]
    assert held.kernel is kernel


def test_an_ignored_signal_stays_ignored_during_a_compiled_call():
    """A background job of a non-interactive shell ignores SIGINT: the held call neither
    raises nor replaces that."""
    import signal

    from qverify.kernels import signals_held

    def kernel():
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.1)
        return "done"

    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        assert signals_held(kernel)() == "done"
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, previous)


@pytest.mark.parametrize("executor", ["dask", "local"])
def test_sigterm_of_a_two_worker_sweep_is_143_with_no_leak_warning(executor, tmp_path):
    """A cancelled CI job (SIGTERM) during a two-worker sweep: exit 143, no CSV or JSON, and
    no raw warning from the workers' shutdown (resource_tracker, leaked semaphores)."""
    import signal
    import subprocess

    prefix = tmp_path / "out"
    process = subprocess.Popen(
        [sys.executable, "-m", "qverify.cli", "sweep", str(RRR), "--grid", "gains.Kv=30:40:8",
         "--workers", "2", "--executor", executor, "-o", str(prefix)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=_ctrl_c_as_on_a_terminal,
    )
    seen = []
    for line in process.stderr:
        seen.append(line)
        if "points" in line:  # the first point is in
            process.send_signal(signal.SIGTERM)
            break
    out, err = process.communicate(timeout=60)
    err = "".join(seen) + err
    assert process.returncode == 143, err
    # (Dask's own log lines about slow workers may appear on a loaded machine; the raw
    # warnings of the issue may not.)
    assert "Traceback" not in err and "resource_tracker" not in err and "leaked" not in err, err
    assert "no output of this run was written" in err
    assert list(tmp_path.iterdir()) == []


def test_held_signals_put_every_handler_back_and_deliver_each_signal():
    """SIGINT and SIGTERM both arrive in a held block: afterwards both handlers are the
    previous ones and both signals reach them, once each, in arrival order."""
    import signal

    from qverify.signals import SignalsHeld

    seen = []
    handler = lambda signum, frame: seen.append(signum)  # noqa: E731
    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with SignalsHeld() as held:
            os.kill(os.getpid(), signal.SIGTERM)
            os.kill(os.getpid(), signal.SIGINT)
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.05)
            assert seen == []  # nothing reaches the handlers inside
        time.sleep(0.05)
        assert held.received == [signal.SIGTERM, signal.SIGINT, signal.SIGTERM]
        assert seen == [signal.SIGTERM, signal.SIGINT]
        assert all(signal.getsignal(s) is handler for s in previous)
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old)


def test_a_handler_raising_while_the_block_restores_leaves_no_stale_handler(monkeypatch):
    """A SIGINT that arrives between putting back SIGINT's handler and SIGTERM's runs inside
    the second signal.signal() (Python runs pending handlers there); its handler raises, and
    SIGTERM's handler must still be put back (not left recording for the rest of the run)."""
    import signal
    import types

    import qverify.signals as signals_module
    from qverify.signals import SignalsHeld

    def raising(signum, frame):
        raise KeyboardInterrupt

    restores = []

    def patched_signal(signum, handler):
        result = signal.signal(signum, handler)
        if handler is raising:  # a restore
            restores.append(signum)
            if len(restores) == 1:
                os.kill(os.getpid(), signal.SIGINT)  # lands before the next restore
        return result

    proxy = types.SimpleNamespace(**{k: getattr(signal, k) for k in dir(signal)
                                     if not k.startswith("__")})  # fmt: skip
    proxy.signal = patched_signal
    previous = {s: signal.signal(s, raising) for s in (signal.SIGINT, signal.SIGTERM)}
    monkeypatch.setattr(signals_module, "signal", proxy)
    try:
        with pytest.raises(KeyboardInterrupt):
            with SignalsHeld():
                pass
        assert all(signal.getsignal(s) is raising for s in previous), {
            s: signal.getsignal(s) for s in previous}
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old)


def _sleep_for_a_minute():
    time.sleep(60)


def test_an_interrupted_sweep_does_not_wait_for_a_busy_worker():
    """A worker busy in a point does not answer the cluster's close (seen: a SIGTERMed sweep
    whose workers were compiling waited in LocalCluster.close for over 25 minutes). The close
    is bounded, and a worker process still alive then is killed."""
    import multiprocessing

    from qverify.sweep import _close_dask

    class Stuck:
        def close(self, timeout=None):
            time.sleep(timeout)
            raise TimeoutError(f"not closed within {timeout} s")

    worker = multiprocessing.get_context("spawn").Process(target=_sleep_for_a_minute)
    worker.start()
    started = time.monotonic()
    _close_dask(Stuck(), Stuck(), 0.5)
    elapsed = time.monotonic() - started
    assert not worker.is_alive()
    assert elapsed < 5.0  # two bounded closes and the kill, not the worker's minute



def test_a_signal_pending_when_the_handlers_are_put_back_keeps_the_exit_code(
    tmp_path, capsys, monkeypatch
):
    """Ctrl-C interrupts the gate (exit 130), and putting the previous SIGINT handler back
    runs a signal still pending (``signal.signal`` runs pending handlers): that second
    KeyboardInterrupt must not escape ``main`` (the interpreter would then die of SIGINT, as
    a CI run once showed: exit -2 after "interrupted; no output of this run was written").
    A run that was not interrupted still stops at such a signal."""
    import signal

    from qverify.errors import ModelError

    real_signal = signal.signal
    # An xdist worker ignores SIGINT, and main() leaves an ignored signal alone.
    outer = real_signal(signal.SIGINT, signal.default_int_handler)

    def pending_on_restore(signum, handler):
        previous = real_signal(signum, handler)
        if signum == signal.SIGINT and handler is signal.default_int_handler:
            raise KeyboardInterrupt  # the pending signal's handler, run by signal.signal
        return previous

    def interrupted_gate(*args, **kwargs):
        raise KeyboardInterrupt

    def refused_gate(*args, **kwargs):
        raise ModelError("planted refusal")

    try:
        monkeypatch.setattr(qverify.gate, "run_gate", interrupted_gate)
        monkeypatch.setattr(signal, "signal", pending_on_restore)
        junit = tmp_path / "j.xml"
        code, _, err = _run(capsys, "check", RRR, "--no-sim", "--junit", junit)
        assert code == 130, err
        assert err.count("no output of this run was written") == 1
        assert not junit.exists()
        monkeypatch.setattr(qverify.gate, "run_gate", refused_gate)
        with pytest.raises(KeyboardInterrupt):
            main(["check", str(RRR), "--no-sim"])
    finally:
        monkeypatch.undo()
        real_signal(signal.SIGINT, outer)


def test_after_a_signal_the_del_errors_of_objects_it_cut_off_stay_quiet_unless_debugging():
    """Ctrl-C while numba loads once left an llvmlite ``TargetData`` without
    ``_as_parameter_``; its ``__del__`` printed a traceback at exit beside "interrupted". Once a
    signal has arrived such errors are its debris; without one, and under --debug, they show."""
    import types

    from qverify import cli

    seen = []
    debris = types.SimpleNamespace(
        exc_type=AttributeError, exc_value=AttributeError("_as_parameter_"),
        exc_traceback=None, err_msg="Exception ignored in", object=None,
    )
    swallowed = types.SimpleNamespace(**{**vars(debris), "exc_value": KeyboardInterrupt()})
    quiet, debugging = cli._unraisable_hook(seen.append), cli._unraisable_hook(seen.append, True)
    cli._signals_received.clear()
    try:
        quiet(debris)
        assert seen == [debris]  # no signal: a real error, shown
        cli._signals_received.append(2)
        quiet(debris)
        quiet(swallowed)
        assert seen == [debris]
        debugging(swallowed)
        debugging(debris)
        assert seen == [debris, debris]  # --debug shows the debris, never the recorded signal
    finally:
        cli._signals_received.clear()


def test_an_interrupt_caught_after_pydrake_loading_code_still_exits_130(tmp_path):
    """A KeyboardInterrupt that leaves code run by ``PyRun_String`` (pybind11's ``py::exec``,
    as pydrake loads) marks CPython's exit as killed by SIGINT, though qverify caught it and
    said "interrupted". Under ``python -m`` (how the tests and many CI scripts run qverify)
    the interpreter then dies by SIGINT (-2 to a parent) instead of exiting 130; the entry
    point clears the mark."""
    import subprocess

    program = (
        "import ctypes, sys\n"
        "from qverify import cli\n"
        "def interrupted_while_loading(argv=None):\n"
        "    ctypes.pythonapi.PyRun_SimpleString(b'raise KeyboardInterrupt')\n"
        "    return cli.EXIT_INTERRUPTED\n"
        "cli.main = interrupted_while_loading\n"
        "{exit}\n"
    )

    def run(name, exit_line):
        (tmp_path / f"{name}.py").write_text(program.format(exit=exit_line))
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), *sys.path])}
        return subprocess.run(
            [sys.executable, "-m", name], capture_output=True, text=True, timeout=60, env=env,
            cwd=tmp_path,
        ).returncode

    assert run("plain_exit", "sys.exit(cli.main())") == -2  # CPython's behaviour: the test bites
    assert run("entry_point", "cli.main_entry()") == 130
