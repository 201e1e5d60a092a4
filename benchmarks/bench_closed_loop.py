"""Quaternion RMRC and RAC closed loops on the PUMA 560 against Drake's C++
InverseDynamicsController: continuous controllers per derivative evaluation, and the
sampled run the gate makes.

Run:  .venv/bin/python benchmarks/bench_closed_loop.py [--duration 10] [--repeat 3]
          [--baseline REV] [--example examples/puma560_rmrc.yaml]

Everything runs side by side in one process, the repeats interleaved across the rows (a
load change on the shared machine hits every row alike); each row reports its best CPU time.

**Part 1, continuous controllers** (RK3, error-controlled, accuracy and maximum step as
given): plant + desired-trajectory source + controller, nothing logged. Different laws make
the error-controlled integrator take different numbers of steps, so the rows are compared
**per derivative evaluation** (CPU us per evaluation, and its ratio to ``idc_cpp``).

1. ``rmrc``: qverify's RmrcController built from a MultibodyPlant (the compiled law, Drake's
   RNEA of the model) tracking a 3-waypoint slerp trajectory from an initial error.
2. ``rac``: qverify's RacController (60) on the same trajectory and initial error.
3. ``idc_cpp``: Drake's C++ ``InverseDynamicsController`` (joint space) tracking the joint
   trajectory run 1 produced (a cubic spline through its logged states) from a C++
   ``TrajectorySource``.
4. ``idc_python``: the floor of any Python controller here, with the **same port shape as
   qverify's**: the joint-space law of run 3 in a Python LeafSystem whose ``estimated_state``
   and ``desired_state`` inputs feed one cache entry (one calc per evaluation) read by two
   output ports (``generalized_force``, ``errors``), its desired state from a Python source
   system (one Python calc per new time, as ``DesiredTrajectorySource``).
5. ``rmrc_simulate``: run 1 as :func:`qverify.systems.simulation.simulate` builds and runs it
   (torque saturation, three loggers, its stop rules, the result collection).

**Part 2, sampled controllers as the gate runs them**: the first envelope corner of
``--example`` (``examples/puma560_rmrc.yaml``: RMRC at 1 kHz, 5.5 s, one sample per step) by
``simulate()`` exactly as ``qverify.gate`` calls it (its ``ClosedLoopSpec``; the initial state
solved once beforehand, the IK being no part of the run), against:

* ``idc_cpp_zoh``: Drake's C++ ``InverseDynamicsController`` behind a ``ZeroOrderHold`` at the
  same rate, in the same diagram shape as ``simulate()``'s (plant, a C++ source of the run's
  joint trajectory, the controller, the hold, the torque ``Saturation``, loggers of the state
  and the held torque, the logs read out after the run);
* ``idc_python_zoh``: the Python floor of part 1 behind the same hold and the same diagram.

Ratios are CPU time to ``idc_cpp_zoh`` for the same number of steps (every row takes one
step per sample). With ``--baseline REV`` both parts add ``*_before`` rows: ``simulate()`` with
``systems/simulation.py`` and ``systems/controllers.py`` of git revision ``REV`` (loaded from
``git show`` into private modules), for a before/after comparison in the same run.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import MultibodyForces
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.controllers import InverseDynamicsController
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem, ValueProducer
from pydrake.systems.primitives import (
    LogVectorOutput,
    Saturation,
    TrajectorySource,
    ZeroOrderHold,
)
from pydrake.trajectories import PiecewisePolynomial
from qverify.systems import simulation
from qverify.systems.controllers import RacController, RmrcController
from qverify.systems.plant import add_arm_to_plant
from qverify.systems.simulation import (
    ClosedLoopSpec,
    InitialError,
    initial_state_from_error,
    prepare_simulation,
)
from qverify.systems.trajectory_source import DesiredTrajectorySource

from qverify.arms import load_arm
from qverify.gains import RacGains, RmrcGains
from qverify.quaternion import quaternion_from_axis_angle, quaternion_product
from qverify.trajectory import Trajectory, Waypoint

KP, KD = 100.0, 20.0
ROOT = Path(__file__).resolve().parents[1]


class PythonJointSource(LeafSystem):
    """``[q_d; v_d]`` of a spline, one Python calc per new time (as DesiredTrajectorySource)."""

    def __init__(self, spline: PiecewisePolynomial) -> None:
        super().__init__()
        self.spline = spline
        self.DeclareVectorOutputPort(
            "desired_state", BasicVector(spline.rows()), self.CalcDesired,
            {self.time_ticket()},
        )  # fmt: skip

    def CalcDesired(self, context, output):  # noqa: N802
        output.SetFromVector(self.spline.value(context.get_time())[:, 0])


class PythonInverseDynamics(LeafSystem):
    """``tau = M (Kd (v_d - v) + Kp (q_d - q)) + C v + g`` (Drake's IDC law, run 3) in Python,
    shaped as qverify's controllers: one cache entry per evaluation behind the
    ``generalized_force`` and ``errors`` ports (``[q_d - q; v_d - v]``)."""

    def __init__(self, model: MultibodyPlant) -> None:
        super().__init__()
        self.model = model
        self.context = model.CreateDefaultContext()
        self.forces = MultibodyForces(model)
        n = model.num_positions()
        self.n = n
        self.state = self.DeclareVectorInputPort("estimated_state", 2 * n)
        self.desired = self.DeclareVectorInputPort("desired_state", 2 * n)
        self.cache = self.DeclareCacheEntry(
            "control",
            ValueProducer(allocate=lambda: AbstractValue.Make(np.zeros(3 * n)), calc=self.Calc),
            {self.all_input_ports_ticket()},
        )
        ticket = {self.all_input_ports_ticket()}
        cache_eval = self.cache.Eval
        self.DeclareVectorOutputPort(
            "generalized_force", BasicVector(n),
            lambda context, output: output.SetFromVector(cache_eval(context)[:n]), ticket,
        )  # fmt: skip
        self.DeclareVectorOutputPort(
            "errors", BasicVector(2 * n),
            lambda context, output: output.SetFromVector(cache_eval(context)[n:]), ticket,
        )  # fmt: skip

    def Calc(self, context, value):  # noqa: N802
        out = value.get_mutable_value()
        x = self.state.Eval(context)
        n = self.n
        out[n:] = self.desired.Eval(context) - x
        acceleration = KD * out[2 * n :] + KP * out[n : 2 * n]
        self.model.SetPositionsAndVelocities(self.context, x)
        self.model.CalcForceElementsContribution(self.context, self.forces)
        out[:n] = self.model.CalcInverseDynamics(self.context, acceleration, self.forces)


def _cpu_wall(function):
    """``(wall s, process CPU s, result)`` of ``function()``. CPU time is the steadier figure
    on a shared machine (it excludes the time the process waits for a core)."""
    cpu, started = time.process_time(), time.perf_counter()
    result = function()
    return time.perf_counter() - started, time.process_time() - cpu, result


def _simulator(diagram, plant, x0, accuracy, max_step=0.01):
    simulator = Simulator(diagram)
    ResetIntegratorFromFlags(simulator, "runge_kutta3", max_step)
    simulator.get_mutable_integrator().set_target_accuracy(accuracy)
    plant.SetPositionsAndVelocities(
        plant.GetMyMutableContextFromRoot(simulator.get_mutable_context()), x0
    )
    return simulator


def _counts(simulator):
    return simulator.get_num_steps_taken(), (
        simulator.get_integrator().get_num_derivative_evaluations()
    )


def _plant_and_model(chain):
    """A builder with the arm's plant in it, and a separate copy of the arm as the
    controller's model."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(0.0))
    add_arm_to_plant(plant, chain)
    model = MultibodyPlant(0.0)
    add_arm_to_plant(model, chain)
    return builder, plant, model


def joint_space_loop(chain, spline, x0, duration, accuracy, python, period=None):
    """Plant + joint-trajectory source + Drake's C++ IDC (or the Python floor). With
    ``period``: behind a ZeroOrderHold, in simulate()'s diagram shape (saturation, loggers
    of the state and the held torque, read out after the run)."""

    def run():
        builder, plant, model = _plant_and_model(chain)
        n = chain.dof
        if python:
            controller = builder.AddSystem(PythonInverseDynamics(model))
            source = builder.AddSystem(PythonJointSource(spline))
            state_in, desired_in = controller.GetInputPort("estimated_state"), controller.GetInputPort("desired_state")  # noqa: E501
            torque = controller.GetOutputPort("generalized_force")
        else:
            controller = builder.AddSystem(
                InverseDynamicsController(model, np.full(n, KP), np.zeros(n), np.full(n, KD), False)  # noqa: E501
            )
            source = builder.AddSystem(TrajectorySource(spline, output_derivative_order=0))
            state_in = controller.get_input_port_estimated_state()
            desired_in = controller.get_input_port_desired_state()
            torque = controller.get_output_port_control()
        builder.Connect(plant.get_state_output_port(), state_in)
        builder.Connect(source.get_output_port(), desired_in)
        loggers = []
        if period is not None:
            hold = builder.AddSystem(ZeroOrderHold(period, n))
            builder.Connect(torque, hold.get_input_port())
            torque = hold.get_output_port()
            limits = np.where(np.isfinite(chain.effort_limits), chain.effort_limits, 1e12)
            saturation = builder.AddSystem(Saturation(-limits, limits))
            builder.Connect(torque, saturation.get_input_port())
            loggers = [LogVectorOutput(plant.get_state_output_port(), builder),
                       LogVectorOutput(torque, builder)]  # fmt: skip
            torque = saturation.get_output_port()
        builder.Connect(torque, plant.get_actuation_input_port())
        simulator = _simulator(builder.Build(), plant, x0, accuracy)
        simulator.Initialize()
        simulator.AdvanceTo(duration)
        for logger in loggers:  # what a caller reads: times and data
            log = logger.FindLog(simulator.get_context())
            log.sample_times().copy(), log.data().T.copy()
        return _counts(simulator)

    return _cpu_wall(run)


def task_space_loop(chain, controller_class, gains, trajectory, x0, duration, accuracy):
    """Plant + trajectory source + a qverify controller built from a MultibodyPlant model."""

    def run():
        builder, plant, model = _plant_and_model(chain)
        controller = builder.AddSystem(controller_class(model, gains, chain.tool_name))
        source = builder.AddSystem(DesiredTrajectorySource(trajectory))
        builder.Connect(plant.get_state_output_port(), controller.get_input_port_estimated_state())  # noqa: E501
        builder.Connect(
            source.get_output_port_desired_state(), controller.get_input_port_desired_state()
        )
        builder.Connect(controller.get_output_port_control(), plant.get_actuation_input_port())
        simulator = _simulator(builder.Build(), plant, x0, accuracy)
        simulator.Initialize()
        simulator.AdvanceTo(duration)
        return _counts(simulator)

    return _cpu_wall(run)


def simulate_run(module, spec, state, duration):
    """``module.simulate`` (this tree's or the baseline's) from an explicit initial state;
    the counts are read from the simulator it made (its ``_make_simulator``, wrapped)."""
    made = []
    make = module._make_simulator

    def recording(*arguments):
        made.append(make(*arguments))
        return made[-1]

    def run():
        module._make_simulator = recording
        try:
            result = module.simulate(spec, initial_state=state, duration=duration)
        finally:
            module._make_simulator = make
        assert result.terminated_early is None, result.terminated_early
        return _counts(made.pop())

    return _cpu_wall(run)


def load_baseline(revision: str):
    """``systems/simulation.py`` with ``systems/controllers.py`` of ``revision``, as private
    modules (the rest of qverify is this tree's)."""
    folder = Path(tempfile.mkdtemp(prefix="qverify-baseline-"))
    names = {"controllers": "_baseline_controllers", "simulation": "_baseline_simulation"}
    for stem, name in names.items():
        text = subprocess.run(
            ["git", "show", f"{revision}:systems/{stem}.py"], cwd=ROOT, check=True,
            capture_output=True, text=True,
        ).stdout  # fmt: skip
        text = text.replace("qverify.systems.controllers", names["controllers"])
        (folder / f"{name}.py").write_text(text)
    modules = {}
    for name in names.values():
        spec = importlib.util.spec_from_file_location(name, folder / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
        modules[name] = module
    return modules["_baseline_simulation"]


def _best(candidates):
    return {name: min(results, key=lambda r: r[1]) for name, results in candidates.items()}


def _interleaved(rows, repeat):
    candidates = {name: [] for name in rows}
    for _ in range(repeat):
        for name, row in rows.items():
            candidates[name].append(row())
    return _best(candidates)


def _spline_of(loop, simulator):
    log = loop.loggers["state"].FindLog(simulator.get_context())
    times, states = log.sample_times(), log.data()
    keep = np.concatenate([[True], np.diff(times) > 1e-9])
    return PiecewisePolynomial.CubicShapePreserving(times[keep], states[:, keep], True)


def part_continuous(args, baseline):
    chain = load_arm("puma560")
    q0 = chain.named_pose("qn")
    p, xi = chain.forward_kinematics(q0)
    waypoints, orientation = [], xi
    for k, (axis, angle) in enumerate([([0, 0, 1], 0.5), ([1, 0, 0], 0.4), ([0, 1, 0], -0.4)]):
        orientation = quaternion_product(quaternion_from_axis_angle(axis, angle), orientation)
        waypoints.append(Waypoint(p + 0.05 * np.array([1, k % 2, -1]), orientation, 3.0))
    trajectory = Trajectory(p, xi, waypoints)
    gains = RmrcGains.from_values(8, 8, 40, 6)
    spec = ClosedLoopSpec(chain, "rmrc", gains, trajectory, q0, accuracy=args.accuracy)
    error = InitialError(position=np.array([0.02, 0.0, 0.0]), orientation_angle=0.3)
    q_start, v_start = initial_state_from_error(spec, error)
    loop, simulator = prepare_simulation(spec, q_start, v_start)
    simulator.Initialize()
    simulator.AdvanceTo(args.duration)
    spline = _spline_of(loop, simulator)
    x0 = np.concatenate([q_start, v_start])
    rac_gains = RacGains.from_values(100, 20, 100, 20)
    rac_spec = ClosedLoopSpec(chain, "rac", rac_gains, trajectory, q0, accuracy=args.accuracy)
    x0_rac = np.concatenate(initial_state_from_error(rac_spec, error))
    d, a = args.duration, args.accuracy
    rows = {
        "rmrc": lambda: task_space_loop(chain, RmrcController, gains, trajectory, x0, d, a),
        "rac": lambda: task_space_loop(chain, RacController, rac_gains, trajectory, x0_rac, d, a),
        "idc_cpp": lambda: joint_space_loop(chain, spline, x0, d, a, python=False),
        "idc_python": lambda: joint_space_loop(chain, spline, x0, d, a, python=True),
        "rmrc_simulate": lambda: simulate_run(simulation, spec, (q_start, v_start), d),
    }
    if baseline is not None:
        rows["rmrc_simulate_before"] = lambda: simulate_run(baseline, spec, (q_start, v_start), d)  # noqa: E501
    runs = _interleaved(rows, args.repeat)
    print(f"### Continuous, PUMA 560, {d:g} s, RK3, accuracy {a:g}, max step 10 ms")
    print(f"best CPU time of {args.repeat}; load average at the end: {_load()}\n")
    print("| run | CPU (s) | wall (s) | steps | derivative evaluations | CPU us per evaluation "
          "| per-evaluation CPU ratio to C++ IDC |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    reference = runs["idc_cpp"][1] / runs["idc_cpp"][2][1]
    for name, (wall, cpu, (steps, evaluations)) in runs.items():
        per = cpu / evaluations
        print(f"| {name} | {cpu:.3f} | {wall:.3f} | {steps} | {evaluations} | {per * 1e6:.1f} "
              f"| {per / reference:.2f} |")  # fmt: skip
    print()


def part_sampled(args, baseline):
    from qverify.proofs.evidence import envelope_corners

    from qverify import gate
    from qverify.config import load_config

    config = load_config(ROOT / args.example)
    spec = gate._closed_loop_spec(config)  # the gate's own spec
    req = config.requirements
    settle = req.settle_time_s if req.settle_time_s is not None else config.trajectory.end_time
    duration = max(settle, config.trajectory.end_time) + 1.0  # as gate._simulation_checks
    error = envelope_corners(gate.envelope_of(config), config.chain.dof, 3)[0]
    state = initial_state_from_error(spec, error)
    loop, simulator = prepare_simulation(spec, *state)
    simulator.Initialize()
    simulator.AdvanceTo(duration)
    spline = _spline_of(loop, simulator)
    x0 = np.concatenate(state)
    period = 1.0 / spec.control_rate_hz
    chain = config.chain
    rows = {
        "gate_simulate": lambda: simulate_run(simulation, spec, state, duration),
        "idc_cpp_zoh": lambda: joint_space_loop(chain, spline, x0, duration, spec.accuracy,
                                                python=False, period=period),
        "idc_python_zoh": lambda: joint_space_loop(chain, spline, x0, duration, spec.accuracy,
                                                   python=True, period=period),
    }  # fmt: skip
    if baseline is not None:
        rows["gate_simulate_before"] = lambda: simulate_run(baseline, spec, state, duration)
    runs = _interleaved(rows, args.repeat)
    rate, accuracy = spec.control_rate_hz, spec.accuracy
    print(f"### Sampled as the gate runs it: {args.example}, {spec.controller.upper()} at "
          f"{rate:g} Hz, {duration:g} s, RK3, accuracy {accuracy:g}")  # fmt: skip
    print(f"best CPU time of {args.repeat}; load average at the end: {_load()}\n")
    print("| run | CPU (s) | wall (s) | steps | CPU us per step | CPU ratio to C++ IDC + ZOH |")
    print("|---|---|---|---|---|---|")
    reference = runs["idc_cpp_zoh"][1]
    for name, (wall, cpu, (steps, _)) in runs.items():
        print(f"| {name} | {cpu:.3f} | {wall:.3f} | {steps} | {cpu / steps * 1e6:.1f} "
              f"| {cpu / reference:.2f} |")  # fmt: skip
    print()


def _load() -> str:
    return ", ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--accuracy", type=float, default=1e-6)
    parser.add_argument("--baseline", default=None, help="git revision for *_before rows")
    parser.add_argument("--example", default="examples/puma560_rmrc.yaml")
    parser.add_argument("--part", choices=("both", "continuous", "sampled"), default="both")
    args = parser.parse_args()
    baseline = load_baseline(args.baseline) if args.baseline else None
    if args.part in ("both", "continuous"):
        part_continuous(args, baseline)
    if args.part in ("both", "sampled"):
        part_sampled(args, baseline)


if __name__ == "__main__":
    main()
