"""Verdicts on the arms users own: redundant 7-joint arms, partial tasks, joint limits.

Independent references: the full joint-space sampled loop (against the task-coordinate
reduction), the task Jacobian (the self-motion term must not move the task), Drake runs (the
self-motion decays), and the arms' declared limits.
"""

from __future__ import annotations

import json
import pathlib
import shutil
import subprocess
import sys

import numpy as np
import pytest
from qverify.proofs.sampled_data import (
    check_sampled_data,
    joint_space_feedback,
    sampled_poles,
    task_basis,
)
from qverify.proofs.status import Status

from qverify.arms import load_arm
from qverify.config import ConfigError, parse_config
from qverify.control_laws import DesiredSample, rac_control
from qverify.gains import RacGains, RmrcGains
from qverify.inverse_kinematics import IKError, solve_ik_continuation
from qverify.joint_limits import limit_report
from qverify.quaternion import quaternion_from_axis_angle, quaternion_product

ROOT = pathlib.Path(__file__).parents[1]
EXAMPLES = ROOT / "examples"
RAC = RacGains.from_values(25, 10, 25, 10, Kn=5, dof=7)
RMRC = RmrcGains.from_values(8, 8, 40, 7)


@pytest.fixture(scope="module")
def panda():
    return load_arm("panda")


@pytest.fixture(scope="module")
def puma():
    return load_arm("puma560")


@pytest.fixture(scope="module")
def wrist():
    return load_arm("spherical_wrist")


def _qverify(*args, timeout=600):
    executable = shutil.which("qverify") or str(pathlib.Path(sys.executable).parent / "qverify")
    return subprocess.run(
        [executable, *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT
    )


# ----------------------------------------------------------------- redundant arms


@pytest.mark.parametrize("gains", [RMRC, RAC], ids=["rmrc", "rac"])
def test_seven_joint_sampled_verdict_does_not_depend_on_round_off(panda, gains):
    jacobian = panda.jacobian(panda.named_pose("ready"))
    results = [
        check_sampled_data(gains, jacobian, slice(0, 6), rate) for rate in (250, 500, 1000, 2000)
    ]
    assert all(r.check.status is Status.PASS for r in results)
    for r in results:
        # Stable by a margin far above round-off, and the self-motion mode is named.
        assert r.spectral_radius < 1.0 - 1e3 * r.check.details["round_off_tolerance"]
        assert r.check.details["self_motion_modes"] == 1
        assert "self-motion" in r.check.reason


@pytest.mark.parametrize("gains", [RMRC, RAC], ids=["rmrc", "rac"])
def test_task_coordinates_drop_exactly_the_self_motion_poles_at_one(panda, gains):
    """The joint-space loop (all 14 states) has the reduced loop's 13 poles plus one at z = 1."""
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.uniform(panda.lower_limits, panda.upper_limits)
        jacobian = panda.jacobian(q)
        k_p, k_d = joint_space_feedback(gains, jacobian, slice(0, 6))
        v_r, v_n = task_basis(jacobian)
        full = sampled_poles(k_p, k_d, 1e-3)
        reduced = sampled_poles(k_p, k_d, 1e-3, v_r)
        assert v_n.shape == (7, 1) and np.allclose(jacobian @ v_n, 0.0, atol=1e-12)
        nearest_one = np.argmin(np.abs(full - 1.0))
        assert abs(full[nearest_one] - 1.0) < 1e-7
        rest = np.delete(full, nearest_one)
        for pole in reduced:
            assert np.min(np.abs(rest - pole)) < 1e-6


def test_square_arm_task_coordinates_are_a_similarity(puma):
    jacobian = puma.jacobian(puma.named_pose("qn"))
    gains = RmrcGains.from_values(8, 8, 40, 6)
    k_p, k_d = joint_space_feedback(gains, jacobian, slice(0, 6))
    v_r, _ = task_basis(jacobian)
    full = np.sort_complex(sampled_poles(k_p, k_d, 1e-3))
    reduced = np.sort_complex(sampled_poles(k_p, k_d, 1e-3, v_r))
    assert np.allclose(full, reduced, atol=1e-9)


def test_rac_self_motion_term_leaves_the_task_acceleration_unchanged(panda):
    rng = np.random.default_rng(7)
    kn = np.diag(rng.uniform(1, 10, 7))
    gains = RacGains.from_values(25, 10, 25, 10, Kn=kn, dof=7)
    for _ in range(20):
        q = rng.uniform(panda.lower_limits, panda.upper_limits)
        q_dot = rng.normal(size=7)
        kinematics = panda.kinematics_at(q, q_dot)
        p, xi = panda.forward_kinematics(q)
        desired = DesiredSample(p + 0.01, rng.normal(size=3), rng.normal(size=3), xi,
                                rng.normal(size=3), rng.normal(size=3))
        plain = rac_control(kinematics, q_dot, desired, gains, slice(0, 6))
        damped = rac_control(kinematics, q_dot, desired, gains, slice(0, 6), null_damping=kn)
        difference = damped.acceleration - plain.acceleration
        jacobian = kinematics.jacobian
        null = np.eye(7) - np.linalg.pinv(jacobian) @ jacobian
        assert np.allclose(jacobian @ difference, 0.0, atol=1e-10)
        assert np.allclose(difference, -null @ kn @ q_dot, atol=1e-10)


def test_default_self_motion_damping_is_the_task_velocity_gain():
    gains = RacGains.from_values(25, [10, 12, 14], 25, 6)
    assert np.allclose(gains.null_damping(7), 6 * np.eye(7))
    assert np.allclose(gains.null_damping(7, "position"), 10 * np.eye(7))


@pytest.mark.parametrize("controller", ["rmrc", "rac"])
def test_drake_run_shows_the_self_motion_decaying(panda, controller):
    from qverify.systems.simulation import ClosedLoopSpec, InitialError, simulate

    from qverify.trajectory import Trajectory

    q0 = panda.named_pose("ready")
    p, xi = panda.forward_kinematics(q0)
    gains = RMRC if controller == "rmrc" else RAC
    spec = ClosedLoopSpec(panda, controller, gains, Trajectory(p, xi, []), q0)
    jacobian = panda.jacobian(q0)
    _, v_n = task_basis(jacobian)
    # A pure self-motion velocity error: the task does not see it, only the damping acts.
    result = simulate(spec, InitialError(velocity=0.3 * v_n[:, 0]), duration=3.0)
    self_motion = []
    for q, q_dot in zip(result.q, result.q_dot, strict=True):
        j = panda.jacobian(q)
        self_motion.append(np.linalg.norm(q_dot - np.linalg.pinv(j) @ (j @ q_dot)))
    self_motion = np.array(self_motion)
    assert self_motion[0] == pytest.approx(0.3, rel=1e-6)
    # kv = 10 (RAC, Kn = 5) and Kv = 40 (RMRC): far below 1% after 3 s.
    assert self_motion[-1] < 1e-3 * self_motion[0]
    # The task barely moves (second order in the self-motion, and integrator accuracy 1e-6).
    assert np.max(np.linalg.norm(result.p_err, axis=1)) < 1e-5


# ----------------------------------------------------------------- partial tasks


def test_position_task_arm_passes_the_full_gate_and_lists_what_does_not_apply(tmp_path):
    report = tmp_path / "report.html"
    result = _qverify("check", "examples/rrr_position.yaml", "--json", "--report", str(report))
    assert result.returncode == 0, result.stdout + result.stderr
    data = json.loads(result.stdout.splitlines()[-1])
    by_id = {c["id"]: c for c in data["checks"]}
    assert by_id["e2_unstable"]["status"] == "not_applicable"
    assert by_id["roa_envelope"]["status"] == "pass" and "global" in by_id["roa_envelope"]["reason"]
    assert by_id["simulation"]["status"] == "pass" and "°" not in by_id["simulation"]["reason"]
    assert by_id["sampled_data"]["status"] == "pass"
    text = report.read_text()
    assert "Checks that do not apply" in text and "e2_unstable" in text


def test_position_task_needs_no_orientation_gain_and_rmrc_refuses_kn():
    text = (EXAMPLES / "rrr_position.yaml").read_text()
    config = parse_config(text, "rrr.yaml", EXAMPLES)
    assert set(config.gains) == {"Kp", "Kv"}
    with pytest.raises(ConfigError, match="velocity loop"):
        parse_config(text.replace("  Kv: 40", "  Kv: 40\n  Kn: 3"), "rrr.yaml", EXAMPLES)
    with pytest.raises(ConfigError, match="missing required key 'Kp'"):
        parse_config(text.replace("  Kp: 8\n", ""), "rrr.yaml", EXAMPLES)


def test_rac_partial_tasks_mark_the_other_loop_not_applicable(wrist):
    from qverify.proofs.suite import ProofInputs, prove

    from qverify.trajectory import Trajectory

    q0 = wrist.named_pose("ready")
    p, xi = wrist.forward_kinematics(q0)
    report = prove(
        ProofInputs(
            wrist, "rac", {"Kpo": 25, "kv": 10}, Trajectory(p, xi, []), q0, task="orientation"
        )
    )
    assert report.check("condition_63").status is Status.NOT_APPLICABLE
    assert report.check("condition_64").status is Status.PASS
    assert report.verdict is Status.PASS


# ------------------------------------------------------------------ joint limits


PUMA_TEXT = (EXAMPLES / "puma560_rmrc.yaml").read_text()


@pytest.mark.parametrize(
    ("start_q", "expected"),
    [
        ("[10, 0.78, -3.14, 0, 0.78, 0]", r"joint 'joint1' = 10 rad is outside its limits"),
        ("[0, 45, 180, 0, 45, 0]", r"were these degrees"),
        ("[0, 0.78, 3.1416, 0, 0.78, 0]", r"joint 'joint3' = 3.1416 rad"),
    ],
)
def test_start_outside_the_joint_limits_is_invalid_input(start_q, expected):
    text = PUMA_TEXT.replace("start_q: qn", f"start_q: {start_q}")
    with pytest.raises(ConfigError, match=expected) as info:
        parse_config(text, "gains.yaml")
    assert info.value.line == 12 and "trajectory.start_q" in str(info.value)


def test_prismatic_start_outside_its_limit_names_metres(tmp_path):
    chain = load_arm(EXAMPLES / "urdf" / "rrpr_arm.urdf", "tool_flange")
    prismatic = int(np.flatnonzero(~chain.revolute_mask)[0])
    start = np.clip(np.zeros(chain.dof), chain.lower_limits, chain.upper_limits)
    start[prismatic] = chain.upper_limits[prismatic] + 5.0
    text = (
        f"arm: {EXAMPLES / 'urdf' / 'rrpr_arm.urdf'}\nend_effector: tool_flange\n"
        "controller: rmrc\ntask: position\n"
        f"gains: {{Kp: 8, Kv: 40}}\ntrajectory:\n  start_q: {start.tolist()}\n"
    )
    with pytest.raises(ConfigError, match=r" m is outside its limits \[.*\] m"):
        parse_config(text, "gains.yaml")


def test_cli_exit_code_two_for_a_start_outside_the_limits(tmp_path):
    path = tmp_path / "gains.yaml"
    path.write_text(PUMA_TEXT.replace("start_q: qn", "start_q: [0, 45, 180, 0, 45, 0]"))
    result = _qverify("check", str(path), "--no-sim")
    assert result.returncode == 2
    assert "gains.yaml:12: trajectory.start_q" in result.stderr
    assert "Traceback" not in result.stderr


def test_path_beyond_a_joint_limit_fails_joint_limits_naming_joint_and_time():
    result = _qverify("check", "examples/panda_joint_limit.yaml", "--no-sim", "--json")
    assert result.returncode == 1
    check = next(
        c for c in json.loads(result.stdout.splitlines()[-1])["checks"] if c["id"] == "joint_limits"
    )
    assert check["status"] == "fail"
    assert "panda_joint7" in check["reason"] and "t = " in check["reason"]
    (path,) = [p for p in check["path"] if p["kind"] == "position"]
    assert path["violated"] and path["value"] > path["limit"] == pytest.approx(2.8973)


def test_limit_report_against_a_hand_made_motion(puma):
    t = np.linspace(0, 1, 11)
    q = np.tile(puma.named_pose("qn"), (11, 1))
    q[:, 4] = np.linspace(0.0, 2.0, 11)  # joint 5 limit is 100° = 1.745 rad
    (position,) = limit_report(puma, t, q)
    assert position.violated and position.joint == "joint5"
    assert position.margin == pytest.approx(np.radians(100) - 2.0)
    assert position.first_exit_time == pytest.approx(0.9)


def test_initial_error_placement_stays_within_the_limits(puma):
    q0 = puma.named_pose("qn")
    p, xi = puma.forward_kinematics(q0)
    rng = np.random.default_rng(5)
    for _ in range(10):
        axis = rng.normal(size=3)
        target = quaternion_product(quaternion_from_axis_angle(axis, np.radians(60)), xi)
        try:
            q = solve_ik_continuation(puma, q0, p + rng.normal(size=3) * 0.02, target, slice(0, 6))
        except IKError as exc:
            assert "limits" in str(exc)
            continue
        assert np.all(q >= puma.lower_limits - 1e-12) and np.all(q <= puma.upper_limits + 1e-12)


@pytest.mark.parametrize(
    "example", ["panda_rac.yaml", "panda_rmrc.yaml", "ur5e_rmrc.yaml", "rrr_position.yaml"]
)
def test_real_arm_examples_pass_the_full_gate(example):
    result = _qverify("check", f"examples/{example}", "--json", "--samples", "2000")
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    checks = json.loads(result.stdout.splitlines()[-1])["checks"]
    assert {c["id"]: c["status"] for c in checks}["joint_limits"] == "pass"


def test_tune_on_a_position_task_breaks_the_global_tie_by_the_certified_rate():
    from qverify.sweep import parse_grid, tune

    table, best = tune(
        str(EXAMPLES / "rrr_position.yaml"),
        [parse_grid("gains.Kv=20:60:2")],
        "envelope",
        executor="local",
        workers=1,
        simulate=False,
        samples=0,
        progress=None,
    )
    rows = [r for r in table.rows if r["verdict"] == "pass"]
    assert len(rows) == 2 and best is not None
    assert best["certified_decay_rate"] == max(r["certified_decay_rate"] for r in rows)


def test_unreachable_envelope_corners_are_skipped_not_failed():
    """A corner of the envelope the joint limits make unreachable cannot happen on the arm,
    so it is no evidence against the gains: spare corners stand in for it, and the reason
    says how many were skipped (before, the spherical wrist's full check failed on it)."""
    from qverify.config import load_config
    from qverify.gate import run_gate

    config = load_config(pathlib.Path(__file__).resolve().parent.parent
                         / "examples" / "spherical_wrist.yaml")
    result = run_gate(config, empirical_samples=0, falsify_runs=50)
    simulation = next(c for c in result.checks if c.id == "simulation")
    assert simulation.status is Status.PASS, simulation.reason
    assert simulation.details["unreachable_corners"]
    assert simulation.details["runs"] == config.simulation_runs
    assert "unreachable" in simulation.reason
