"""MeshCat: the arms' visual geometry, which run a replay picks, the self-contained recording
opened offline in Chromium, and `replay_command` serving MeshCat on localhost."""

from __future__ import annotations

import json
import os
import pathlib
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from types import SimpleNamespace

import numpy as np
import pytest
from pydrake.geometry import Role
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder
from qverify.systems.plant import AddArmPlant
from qverify.systems.visualization import new_meshcat, visual_plant

from qverify.arms import bundled_urdf_path, load_arm
from qverify.config import load_config
from qverify.quaternion import rotate_vector
from qverify.replay import ReplayError, select_run, write_recording
from qverify.urdf import load_urdf, visual_shapes
from tests.conftest import CHROMIUM_FLAGS, chromium_or_skip

ROOT = pathlib.Path(__file__).parents[1]
EXAMPLE = ROOT / "examples" / "puma560_rmrc.yaml"


def _illustration_count(scene_graph) -> int:
    return scene_graph.model_inspector().NumGeometriesWithRole(Role.kIllustration)


@pytest.mark.parametrize("name", ["puma560", "ur5e", "panda"])
def test_bundled_arms_are_drawn_by_their_urdf_and_by_add_arm_plant(name):
    chain = load_arm(name)
    shapes = visual_shapes(chain)
    expected = sum(len(group) for group in shapes.values())
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    Parser(plant).AddModels(str(bundled_urdf_path(name)))
    plant.Finalize()
    assert _illustration_count(scene_graph) == expected  # the file's <visual> elements
    assert scene_graph.model_inspector().NumGeometriesWithRole(Role.kProximity) == 0
    arm = AddArmPlant(DiagramBuilder(), chain)
    assert _illustration_count(arm.scene_graph) == expected  # the programmatic plant's
    # Each link's segment runs from its joint to the next joint's origin (or the tool).
    ends = [j.origin_position for j in chain.joints[1:]] + [chain.tool_position]
    for joint, end in zip(chain.joints, ends, strict=True):
        segments = [s for s in shapes[joint.child_link] if s.name.endswith("_segment")]
        if np.linalg.norm(end) < 1e-6:
            assert not segments
            continue
        (segment,) = segments
        half = 0.5 * segment.size[1] * rotate_vector(segment.quaternion, [0.0, 0.0, 1.0])
        assert np.allclose(segment.position + half, end, atol=1e-12)
        assert np.allclose(segment.position - half, 0.0, atol=1e-12)


def test_a_user_urdf_is_drawn_with_its_meshes_when_they_resolve(tmp_path):
    (tmp_path / "part.obj").write_text(
        "v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0 0 0.1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"
    )
    template = """<robot name="m"><link name="world"/><link name="base"/>
  <joint name="w" type="fixed"><parent link="world"/><child link="base"/></joint>
  <link name="arm"><inertial><mass value="1"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><geometry><mesh filename="{mesh}"/></geometry></visual></link>
  <joint name="j" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
  <link name="tip"/><joint name="t" type="fixed"><parent link="arm"/><child link="tip"/>
    <origin xyz="0.3 0 0"/></joint></robot>"""
    drawn = {}
    for mesh in ("part.obj", "missing.obj", "package://nowhere/part.obj"):
        path = tmp_path / f"arm_{len(drawn)}.urdf"
        path.write_text(template.format(mesh=mesh))
        _, scene_graph, positions, drawn_from = visual_plant(DiagramBuilder(), load_urdf(path))
        drawn[mesh] = (_illustration_count(scene_graph), drawn_from)
        assert positions == [0]
    assert drawn["part.obj"] == (1, "the URDF's visuals (arm_0.urdf)")
    chain = load_urdf(tmp_path / "arm_1.urdf")
    shapes = sum(len(group) for group in visual_shapes(chain).values())
    for mesh in ("missing.obj", "package://nowhere/part.obj"):  # falls back to the shapes
        assert drawn[mesh] == (shapes, "qverify's link shapes")


# ------------------------------------------------------------------------ which run
def _run(t, q, p_err, angle_rad):
    return SimpleNamespace(t=np.asarray(t), q=np.asarray(q), p_err=np.asarray(p_err),
                           orientation_error_angle=np.asarray(angle_rad))


@pytest.fixture(scope="module")
def puma_config():
    return load_config(EXAMPLE)


def test_the_default_run_is_the_failure_else_the_worst_corner(puma_config):
    config = puma_config
    req = config.requirements
    settle = req.settle_time_s if req.settle_time_s is not None else config.trajectory.end_time
    t = np.array([0.0, settle, settle + 0.5])
    q = np.tile(config.start_q, (3, 1))
    tolerance = req.tolerance_position_m
    runs = [  # run 1 settles best; run 3 is closest to its tolerance; run 2 is at 0.9 of it
        _run(t, q, [[1, 0, 0], [0.1 * tolerance, 0, 0], [0, 0, 0]], [1.0, 0.0, 0.0]),
        _run(t, q, [[1, 0, 0], [0.9 * tolerance, 0, 0], [0, 0, 0]], [1.0, 0.0, 0.0]),
        _run(t, q, [[1, 0, 0], [0.2 * tolerance, 0, 0], [0, 0, 0]],
             [1.0, 0.0, np.radians(0.95 * req.tolerance_orientation_deg)]),
    ]  # fmt: skip
    labels = ["run 1: a", "run 2: b", "run 4: c"]  # corner 3 was unreachable
    passing = {"checks": [{"id": "simulation", "status": "pass", "failures": []}]}
    chosen = select_run(passing, config, runs=runs, labels=labels)
    assert chosen.run_id == "worst" and chosen.label.startswith("simulation run 4: c")
    failing = {"checks": [{"id": "simulation", "status": "fail",
                           "failures": ["run 3: IK failed", "run 2: after 4 s ..."]}]}
    chosen = select_run(failing, config, runs=runs, labels=labels)
    assert chosen.run_id == "simulation-2" and chosen.label.startswith("simulation run 2: b")
    assert select_run(failing, config, "simulation-1", runs=runs, labels=labels).label.startswith(
        "simulation run 1"
    )
    with pytest.raises(ReplayError, match=r"--run: expected one of \['simulation-1', "
                       r"'simulation-2', 'simulation-4', 'worst', 'nominal'\], found 'run-9'"):
        select_run(failing, config, "run-9", runs=runs, labels=labels)


def test_a_counterexample_is_rerun_in_drake_from_its_start(puma_config):
    """The falsification's counterexample comes first; the Drake re-run starts at its q0."""
    config = puma_config
    q0 = config.start_q + 0.05
    data = {"checks": [
        {"id": "simulation", "status": "fail", "failures": ["run 1: x"]},
        {"id": "falsification", "status": "fail", "horizon_s": 0.3, "counterexamples": [
            {"family": "envelope", "index": 7, "what": "V rises", "q0": q0.tolist(),
             "q_dot0": np.zeros(6).tolist()}]},
    ]}  # fmt: skip
    run = _run([0.0], [config.start_q], [[0, 0, 0]], [0.0])
    chosen = select_run(data, config, runs=[run], labels=["run 1: x"])
    assert chosen.run_id == "counterexample-1"
    assert "envelope start 7" in chosen.label
    assert np.allclose(chosen.q[0], q0, atol=1e-12) and chosen.t[-1] == pytest.approx(0.3)


# ------------------------------------------------------------------------ the recording
_PROBE = """<script>
setTimeout(function () {
  var meshes = 0;
  viewer.scene.traverse(function (o) { if (o.isMesh) { meshes++; } });
  var drake = 0;
  var node = viewer.scene_tree.find(["drake", "visualizer"]).object;
  node.traverse(function (o) { if (o.isMesh) { drake++; } });
  viewer.render();
  var gl = viewer.renderer.getContext(), canvas = viewer.renderer.domElement;
  var px = new Uint8Array(4 * 96 * 96), seen = {};
  gl.readPixels(Math.floor(canvas.width / 2) - 48, Math.floor(canvas.height / 2) - 48, 96, 96,
                gl.RGBA, gl.UNSIGNED_BYTE, px);
  for (var i = 0; i < px.length; i += 4) { seen[px[i] + "," + px[i + 1] + "," + px[i + 2]] = 1; }
  var out = document.createElement("pre");
  out.id = "probe";
  out.textContent = JSON.stringify({drake: drake, meshes: meshes, colors: Object.keys(seen).length,
                                    duration: viewer.animator.duration});
  document.body.appendChild(out);
}, 2000);
</script>"""


def _probe(page: pathlib.Path, profile: pathlib.Path) -> dict:
    """Open ``page`` in headless Chromium with every host unresolvable (offline) and read what
    the three.js scene holds and how many colours the centre of the canvas shows."""
    html = page.read_text()
    at = html.rindex("</body>")
    probed = page.with_name(page.stem + "_probe.html")
    probed.write_text(html[:at] + _PROBE + html[at:])
    browser = chromium_or_skip()
    completed = subprocess.run(
        [browser, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", "--virtual-time-budget=6000",
         "--host-resolver-rules=MAP * ~NOTFOUND", "--dump-dom", probed.as_uri()],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert completed.returncode == 0, completed.stderr[-2000:]
    start = completed.stdout.index('<pre id="probe">') + len('<pre id="probe">')
    return json.loads(completed.stdout[start : completed.stdout.index("</pre>", start)])


def test_recording_opens_offline_and_draws_the_arm(puma_config, tmp_path):
    from qverify.systems.simulation import InitialError, simulate

    from qverify.gate import _closed_loop_spec

    config = puma_config
    run = simulate(_closed_loop_spec(config), InitialError(position=np.array([0.02, 0, 0])), 1.0)
    result = SimpleNamespace(
        config=config, arm=config.chain.name,
        evidence={"simulation_runs": [run], "simulation_run_labels": ["run 1: p~ 20 mm"]},
        as_json=lambda: {"checks": [{"id": "simulation", "status": "pass", "failures": []}]},
    )  # fmt: skip
    started = time.perf_counter()
    path = write_recording(result, tmp_path / "recording.html")
    took = time.perf_counter() - started
    size = path.stat().st_size
    empty = tmp_path / "empty.html"
    empty.write_text(new_meshcat().StaticHtml())
    assert size < 3_000_000, size  # MeshCat's own inlined viewer is ~2.2 MB of it
    assert size > empty.stat().st_size + 20_000  # the scene and the animation frames
    assert took < 15, took
    assert "http://" not in path.read_text().split("<script", 1)[0]
    seen, control = _probe(path, tmp_path / "profile"), _probe(empty, tmp_path / "profile2")
    shapes = sum(len(group) for group in visual_shapes(config.chain).values())
    assert seen["drake"] == shapes  # every link shape is a three.js mesh of the scene
    assert seen["duration"] == pytest.approx(run.t[-1], abs=0.1)
    assert control["drake"] == 0
    assert seen["colors"] > control["colors"] + 20  # the arm is in the picture, shaded


# ------------------------------------------------------------------------ replay_command
def test_replay_command_refuses_an_unknown_run_and_bad_json(tmp_path, capsys):
    from qverify.replay import replay_command

    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert replay_command(str(bad), None, None) == 2
    assert "expected the JSON of `qverify check --json`" in capsys.readouterr().err
    good = tmp_path / "result.json"
    good.write_text(json.dumps({"file": str(EXAMPLE), "arm": "puma560", "checks": []}))
    assert replay_command(str(good), "simulation-3", None) == 2
    assert "expected one of ['nominal'], found 'simulation-3'" in capsys.readouterr().err


def test_replay_command_serves_meshcat_on_localhost_until_ctrl_c(tmp_path):
    result = tmp_path / "result.json"
    result.write_text(json.dumps({"file": str(EXAMPLE), "arm": "puma560", "checks": [
        {"id": "simulation", "status": "skipped"}]}))  # fmt: skip
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    process = subprocess.Popen(
        [sys.executable, "-c", "import sys; from qverify.replay import replay_command; "
         f"sys.exit(replay_command({str(result)!r}, None, {port}))"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
        # Ctrl-C as a terminal's foreground job has it: a pytest-xdist worker ignores SIGINT,
        # and an ignored signal stays ignored across exec.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    try:
        lines = []
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            line = process.stdout.readline()
            lines.append(line)
            if "MeshCat at" in line or not line:
                break
        assert any("nominal run" in line for line in lines), lines
        assert f"MeshCat at http://localhost:{port}" in lines[-1], lines
        with urllib.request.urlopen(f"http://localhost:{port}", timeout=10) as page:
            assert page.status == 200 and "MeshCat" in page.read().decode()
    finally:
        process.send_signal(signal.SIGINT)
        try:
            out, err = process.communicate(timeout=120)  # a loaded CI machine is slow
        except subprocess.TimeoutExpired:
            process.kill()
            out, err = process.communicate()
            pytest.fail(f"no exit 120 s after Ctrl-C: {out[-1000:]!r} {err[-2000:]!r}")
    assert process.returncode == 0, err[-2000:]
    assert "stopped" in out


def test_the_report_links_a_recording_written_next_to_it(tmp_path, capsys):
    """A report with Drake runs gets REPORT.meshcat.html beside it, linked by name; without
    runs or a counterexample it says why there is none."""
    from qverify.cli import main

    report = tmp_path / "out" / "r.html"
    code = main(["check", "examples/rrr_position.yaml", "--report", str(report), "--samples",
                 "0", "--falsify", "20"])
    capsys.readouterr()
    assert code in (0, 1, 3)
    recording = report.with_suffix(".meshcat.html")
    assert recording.is_file() and 1e5 < recording.stat().st_size < 4e6
    assert f"href='{recording.name}'" in report.read_text(encoding="utf-8")
    bare = tmp_path / "bare.html"
    main(["check", "examples/rrr_position.yaml", "--report", str(bare), "--no-sim",
          "--samples", "0", "--falsify", "20"])
    capsys.readouterr()
    assert not bare.with_suffix(".meshcat.html").exists()
    assert "no recording: no Drake run" in bare.read_text(encoding="utf-8")


def test_a_recording_serves_no_one_and_says_nothing(caplog):
    """The Meshcat behind a report's recording listens on localhost only (Drake's default is
    every interface) and logs no "listening" line into a CI log; a replay's still does."""
    import logging
    import urllib.parse

    from qverify.systems.visualization import new_meshcat

    with caplog.at_level(logging.INFO, logger="drake"):
        quiet = new_meshcat(quiet=True)
        assert logging.getLogger("drake").level == logging.INFO  # put back
        assert not [r for r in caplog.records if "listening" in r.getMessage()]
        served = new_meshcat()
        assert [r for r in caplog.records if "listening" in r.getMessage()]
    for meshcat in (quiet, served):
        assert urllib.parse.urlparse(meshcat.web_url()).hostname == "localhost"
