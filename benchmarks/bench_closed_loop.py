"""10 s quaternion-RMRC and RAC runs on the PUMA 560 against Drake's C++
InverseDynamicsController.

Run:  .venv/bin/python benchmarks/bench_closed_loop.py [--duration 10] [--repeat 3]

All runs use the same plant, integrator (RK3, error-controlled), accuracy and maximum step,
and the same diagram shape (plant + desired-trajectory source + controller, nothing logged),
side by side in one process:

1. ``rmrc``: qverify's RmrcController built from the user's MultibodyPlant (continuous-lift
   FK, J, exact J_dot, J^-1 and (50)-(54) in one compiled call, inverse dynamics of the model
   by Drake's RNEA) tracking a 3-waypoint slerp trajectory from an initial error.
2. ``rac``: qverify's RacController (60) on the same trajectory and initial error.
3. ``idc_cpp``: Drake's C++ ``InverseDynamicsController`` (joint space) tracking the joint
   trajectory that run 1 produced (a cubic spline through the states of a logged run), so
   that the loops move the arm through the same motion.
4. ``idc_python``: the same joint-space law as run 3 in a minimal Python LeafSystem: the floor
   of what any Python controller costs here.
5. ``rmrc_simulate``: run 1 as :func:`qverify.systems.simulation.simulate` builds it (torque
   saturation and three loggers that evaluate the controller once more per step), for
   reference.

Reported: process CPU time and wall time of ``AdvanceTo`` (the run with the best CPU time of
``--repeat``, repeats interleaved across the runs), integrator steps, derivative evaluations,
CPU time per evaluation, and ratios to run 3.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import MultibodyForces
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.controllers import InverseDynamicsController
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial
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


class PythonInverseDynamics(LeafSystem):
    """``tau = M (qdd_d + Kd (v_d - v) + Kp (q_d - q)) + C v + g`` in Python (like run 2)."""

    def __init__(self, model: MultibodyPlant) -> None:
        super().__init__()
        self.model = model
        self.context = model.CreateDefaultContext()
        self.forces = MultibodyForces(model)
        n = model.num_positions()
        self.n = n
        self.state = self.DeclareVectorInputPort("estimated_state", 2 * n)
        self.desired = self.DeclareVectorInputPort("desired_state", 2 * n)
        self.DeclareVectorOutputPort("torque", BasicVector(n), self.CalcTorque)

    def CalcTorque(self, context, output):  # noqa: N802
        x = self.state.Eval(context)
        xd = self.desired.Eval(context)
        n = self.n
        acceleration = KD * (xd[n:] - x[n:]) + KP * (xd[:n] - x[:n])
        self.model.SetPositionsAndVelocities(self.context, x)
        self.model.CalcForceElementsContribution(self.context, self.forces)
        output.SetFromVector(
            self.model.CalcInverseDynamics(self.context, acceleration, self.forces)
        )


def _timed_advance(simulator, duration):
    """``(wall s, process CPU s, simulator)`` of ``AdvanceTo(duration)``. CPU time is the
    steadier figure on a shared machine (it excludes the time the process waits for a core)."""
    cpu, started = time.process_time(), time.perf_counter()
    simulator.AdvanceTo(duration)
    return time.perf_counter() - started, time.process_time() - cpu, simulator


def joint_space_run(chain, spline, x0, duration, accuracy, python: bool):
    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(0.0))
    add_arm_to_plant(plant, chain)
    model = MultibodyPlant(0.0)
    add_arm_to_plant(model, chain)
    n = chain.dof
    if python:
        controller = builder.AddSystem(PythonInverseDynamics(model))
        state_in, desired_in = (
            controller.GetInputPort("estimated_state"),
            controller.GetInputPort("desired_state"),
        )
        torque_out = controller.GetOutputPort("torque")
    else:
        controller = builder.AddSystem(
            InverseDynamicsController(model, np.full(n, KP), np.zeros(n), np.full(n, KD), False)
        )
        state_in = controller.get_input_port_estimated_state()
        desired_in = controller.get_input_port_desired_state()
        torque_out = controller.get_output_port_control()
    source = builder.AddSystem(TrajectorySource(spline, output_derivative_order=0))
    builder.Connect(plant.get_state_output_port(), state_in)
    builder.Connect(source.get_output_port(), desired_in)
    builder.Connect(torque_out, plant.get_actuation_input_port())
    simulator = Simulator(builder.Build())
    ResetIntegratorFromFlags(simulator, "runge_kutta3", 0.01)
    simulator.get_mutable_integrator().set_target_accuracy(accuracy)
    plant.SetPositionsAndVelocities(
        plant.GetMyMutableContextFromRoot(simulator.get_mutable_context()), x0
    )
    simulator.Initialize()
    return _timed_advance(simulator, duration)


def task_space_run(chain, controller_class, gains, trajectory, x0, duration, accuracy):
    """Plant + trajectory source + a qverify controller built from a MultibodyPlant model."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(0.0))
    add_arm_to_plant(plant, chain)
    model = MultibodyPlant(0.0)
    add_arm_to_plant(model, chain)
    controller = builder.AddSystem(controller_class(model, gains, chain.tool_name))
    source = builder.AddSystem(DesiredTrajectorySource(trajectory))
    builder.Connect(plant.get_state_output_port(), controller.get_input_port_estimated_state())
    builder.Connect(
        source.get_output_port_desired_state(), controller.get_input_port_desired_state()
    )
    builder.Connect(controller.get_output_port_control(), plant.get_actuation_input_port())
    simulator = Simulator(builder.Build())
    ResetIntegratorFromFlags(simulator, "runge_kutta3", 0.01)
    simulator.get_mutable_integrator().set_target_accuracy(accuracy)
    plant.SetPositionsAndVelocities(
        plant.GetMyMutableContextFromRoot(simulator.get_mutable_context()), x0
    )
    simulator.Initialize()
    return _timed_advance(simulator, duration)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--accuracy", type=float, default=1e-6)
    args = parser.parse_args()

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

    def rmrc_once():
        loop, simulator = prepare_simulation(spec, q_start, v_start)
        simulator.Initialize()
        return (*_timed_advance(simulator, args.duration), loop)

    runs = {}
    best = None
    for _ in range(args.repeat):
        candidate = rmrc_once()
        if best is None or candidate[1] < best[1]:
            best = candidate
    wall, cpu, simulator, loop = best
    log = loop.loggers["state"].FindLog(simulator.get_context())
    times, states = log.sample_times(), log.data()
    keep = np.concatenate([[True], np.diff(times) > 1e-9])
    spline = PiecewisePolynomial.CubicShapePreserving(times[keep], states[:, keep], True)
    x0 = np.concatenate([q_start, v_start])
    rac_gains = RacGains.from_values(100, 20, 100, 20)
    rac_spec = ClosedLoopSpec(chain, "rac", rac_gains, trajectory, q0, accuracy=args.accuracy)
    q_rac, v_rac = initial_state_from_error(rac_spec, error)
    x0_rac = np.concatenate([q_rac, v_rac])
    # Interleave the repeats so that a load change on the machine hits every run alike.
    candidates = {name: [] for name in ("rmrc", "rac", "idc_cpp", "idc_python")}
    for _ in range(args.repeat):
        candidates["rmrc"].append(
            task_space_run(
                chain, RmrcController, gains, trajectory, x0, args.duration, args.accuracy
            )
        )
        candidates["rac"].append(
            task_space_run(
                chain, RacController, rac_gains, trajectory, x0_rac, args.duration, args.accuracy
            )
        )
        for name, python in (("idc_cpp", False), ("idc_python", True)):
            candidates[name].append(
                joint_space_run(chain, spline, x0, args.duration, args.accuracy, python)
            )
    for name, results in candidates.items():
        runs[name] = min(results, key=lambda r: r[1])  # best CPU time
    runs["rmrc_simulate"] = (wall, cpu, simulator)

    import os

    reference_wall, reference_cpu = runs["idc_cpp"][0], runs["idc_cpp"][1]
    print(f"# Closed loop, PUMA 560, {args.duration:g} s, RK3, accuracy {args.accuracy:g}")
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"best CPU time of {args.repeat}; load average at the end: {load}\n")
    print(
        "| run | CPU (s) | wall (s) | steps | derivative evaluations | CPU us per evaluation "
        "| CPU ratio to C++ IDC | wall ratio |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for name, (run_wall, run_cpu, run_simulator) in runs.items():
        evaluations = run_simulator.get_integrator().get_num_derivative_evaluations()
        print(
            f"| {name} | {run_cpu:.3f} | {run_wall:.3f} | {run_simulator.get_num_steps_taken()} "
            f"| {evaluations} | {run_cpu / evaluations * 1e6:.0f} "
            f"| {run_cpu / reference_cpu:.2f} | {run_wall / reference_wall:.2f} |"
        )


if __name__ == "__main__":
    main()
