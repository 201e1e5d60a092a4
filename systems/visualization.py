"""MeshCat for qverify's arms: a plant + SceneGraph that draws a chain, and a
``MeshcatVisualizer`` recording of a run (``q`` at times ``t``) that ``Meshcat.StaticHtml()``
writes as one offline HTML file. :mod:`qverify.replay` chooses the run.

The arm is drawn from its URDF's own visual geometry when ``chain.source`` is a URDF file with
``<visual>`` elements that Drake's ``Parser`` resolves (meshes included); otherwise from the
simple shapes of :func:`qverify.urdf.visual_shapes`, registered by :func:`AddArmPlant`.
"""

from __future__ import annotations

import contextlib
import logging
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat, MeshcatParams, MeshcatVisualizer, Rgba
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.framework import DiagramBuilder
from qverify.systems.plant import AddArmPlant

from qverify.errors import QverifyError
from qverify.kinematics import SerialChain

__all__ = ["FRAMES_PER_SECOND", "new_meshcat", "record_run", "visual_plant"]

FRAMES_PER_SECOND = 30.0
"""Resampling rate of a recording (its frames add ~25 kB per second of a 6-joint run to
MeshCat's own ~2.2 MB viewer)."""

_PATH = "/qverify"


def new_meshcat(port: int | None = None, *, quiet: bool = False) -> Meshcat:
    """A MeshCat server listening on localhost only (``port``, or the first free one from
    7000; Drake's default listens on every interface). ``quiet`` drops Drake's "listening"
    line: a recording written into a report serves no one."""
    params = MeshcatParams()
    params.host = "localhost"
    if port is not None:
        params.port = port
    drake_log = logging.getLogger("drake")
    previous = drake_log.level
    with contextlib.ExitStack() as stack:
        if quiet:
            drake_log.setLevel(logging.WARNING)
            stack.callback(drake_log.setLevel, previous)
        return Meshcat(params)


def _urdf_with_visuals(chain: SerialChain) -> Path | None:
    path = Path(chain.source) if chain.source.endswith(".urdf") else None
    if path is None or not path.is_file():
        return None
    return path if "<visual" in path.read_text(errors="replace") else None


def _parse_into(builder, path: Path, chain: SerialChain):
    """Drake's ``Parser`` on the arm's URDF, in a plant + SceneGraph of ``builder`` (the root
    welded to the world unless the file does it); positions mapped by joint name."""
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    Parser(plant).AddModels(str(path))
    base = plant.GetBodyByName(chain.base_link)
    joints = [plant.get_joint(index) for index in plant.GetJointIndices()]
    if chain.base_link != "world" and not any(j.child_body().index() == base.index()
                                              for j in joints):
        plant.WeldFrames(plant.world_frame(), base.body_frame())
    plant.Finalize()
    positions = [plant.GetJointByName(name).position_start() for name in chain.joint_names]
    return plant, scene_graph, positions


def visual_plant(builder, chain: SerialChain):
    """A plant + SceneGraph in ``builder`` that draws ``chain``: its URDF's own visuals when
    the file has them and they resolve, else :func:`qverify.urdf.visual_shapes`. Returns
    ``(plant, scene_graph, positions, drawn_from)``; ``positions`` maps the chain's joints
    onto the plant's positions."""
    path = _urdf_with_visuals(chain)
    if path is not None:
        try:  # on a scratch builder first: a failed parse must leave ``builder`` untouched
            _parse_into(DiagramBuilder(), path, chain)
        except Exception:  # noqa: BLE001  (e.g. a mesh that does not resolve: draw the shapes)
            path = None
    if path is not None:
        return (*_parse_into(builder, path, chain), f"the URDF's visuals ({path.name})")
    arm = AddArmPlant(builder, chain)
    return arm.plant, arm.scene_graph, list(range(chain.dof)), "qverify's link shapes"


def _resample(t: np.ndarray, q: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    keep = np.isfinite(t) & np.all(np.isfinite(q), axis=1)
    t, q = t[keep], q[keep]
    if t.size < 2:
        return t, q
    times = np.arange(t[0], t[-1] + 0.5 / fps, 1.0 / fps)
    return times, np.column_stack([np.interp(times, t, q[:, j]) for j in range(q.shape[1])])


def record_run(replay, meshcat=None, *, fps: float = FRAMES_PER_SECOND):
    """Record ``replay`` (a :class:`qverify.replay.ReplayRun`) into ``meshcat`` (a new local
    ``Meshcat`` by default) with a ``MeshcatVisualizer``, publish the recording, draw the tool
    paths and aim the camera. Returns the ``Meshcat``."""
    meshcat = new_meshcat(quiet=True) if meshcat is None else meshcat
    builder = DiagramBuilder()
    plant, scene_graph, positions, drawn_from = visual_plant(builder, replay.chain)
    visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    times, q = _resample(replay.t, replay.q, fps)
    if times.size == 0:
        raise QverifyError(f"run {replay.run_id}: no finite sample to show")
    full = np.zeros(plant.num_positions())
    visualizer.StartRecording(set_transforms_while_recording=False)
    for time_s, q_row in zip(times, q, strict=True):
        context.SetTime(float(time_s))
        full[positions] = q_row
        plant.SetPositions(plant_context, full)
        diagram.ForcedPublish(context)
    visualizer.StopRecording()
    visualizer.PublishRecording()
    tool = replay.chain.forward_kinematics(q)[0]
    meshcat.SetLine(f"{_PATH}/run_tool_path", tool.T, 2.0, Rgba(0.85, 0.1, 0.1, 1.0))
    if replay.desired_p is not None:
        desired = _resample(replay.t, replay.desired_p, fps)[1]
        meshcat.SetLine(f"{_PATH}/desired_tool_path", desired.T, 2.0, Rgba(0.1, 0.65, 0.2, 1.0))
    # Look at the run from the front-right, from about twice the arm's reach.
    points = tool if replay.desired_p is None else np.vstack([tool, replay.desired_p])
    target = 0.5 * (np.min(points, axis=0) + np.max(points, axis=0))
    target[2] *= 0.6
    reach = max(0.5, float(np.max(np.linalg.norm(points, axis=1))))
    meshcat.SetCameraPose(target + 1.6 * reach * np.array([0.8, -0.9, 0.5]), target)
    replay.label += f"; drawn from {drawn_from}"
    return meshcat
