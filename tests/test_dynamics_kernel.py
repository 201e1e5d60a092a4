"""The compiled Newton–Euler inverse dynamics (qverify.kernels.dynamics) against Drake's
``CalcInverseDynamics`` and ``CalcMassMatrix`` on the plant built from the same chain, and
against Pinocchio's ``rnea`` (Eq. (38) of Campa & Camarillo (2008))."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from numba import njit
from pydrake.multibody.tree import MultibodyForces
from qverify.systems.plant import drake_dynamics, make_arm_plant

from qverify.arms import BUNDLED_ARMS, bundled_urdf_path, load_arm
from qverify.errors import ShapeError
from qverify.kernels import dynamics as kd
from qverify.kinematics import DHRow, LinkInertia, SerialChain
from qverify.quaternion import matrix_from_quaternion

RELATIVE = 1e-9
SAMPLES = 12
RRPR_URDF = "examples/urdf/rrpr_arm.urdf"


def _mixed_chain() -> SerialChain:
    """RPRP from DH, one link without inertia (Drake's negligible body), gravity tilted."""
    dh = [
        DHRow(0.1, np.pi / 2, 0.3),
        DHRow(0.0, -np.pi / 2, 0.2, kind="prismatic"),
        DHRow(0.25, 0.3, 0.05, theta_offset=0.4),
        DHRow(0.05, 0.0, 0.1, kind="prismatic"),
    ]
    inertia = np.array([[0.02, 0.001, -0.002], [0.001, 0.03, 0.0015], [-0.002, 0.0015, 0.01]])
    inertias = [
        LinkInertia(2.0, np.array([0.05, -0.02, 0.1]), inertia),
        None,
        LinkInertia(1.2, np.array([-0.1, 0.03, 0.0]), 0.5 * inertia),
        LinkInertia(0.4, np.array([0.0, 0.01, 0.02]), 0.1 * inertia),
    ]
    return SerialChain.from_dh(
        "rprp_mixed", dh, inertias=inertias, rotor_inertia=[1e-4, 0.0, 2e-4, 3e-5],
        gear_ratio=[60.0, 1.0, -40.0, 20.0], gravity=np.array([1.5, -2.0, -9.5]),
    )  # fmt: skip


def _load(name: str) -> SerialChain:
    if name == "rrpr_arm":
        return load_arm(RRPR_URDF, "tool_flange")
    if name == "rprp_mixed":
        return _mixed_chain()
    return load_arm(name)


@pytest.fixture(scope="module", params=(*BUNDLED_ARMS, "rrpr_arm", "rprp_mixed"))
def arm(request):
    chain = _load(request.param)
    drake = make_arm_plant(chain)
    return chain, kd.compiled_dynamics(chain), drake, drake.plant.CreateDefaultContext()


def _states(chain, rng, count):
    lower = np.where(np.isfinite(chain.lower_limits), chain.lower_limits, -np.pi)
    upper = np.where(np.isfinite(chain.upper_limits), chain.upper_limits, np.pi)
    q = rng.uniform(lower, upper, size=(count, chain.dof))
    return q, rng.normal(0.0, 1.5, q.shape), rng.normal(0.0, 3.0, q.shape)


def _drake_torque(drake, context, q, q_dot, q_ddot):
    plant = drake.plant
    plant.SetPositions(context, q)
    plant.SetVelocities(context, q_dot)
    forces = MultibodyForces(plant)
    plant.CalcForceElementsContribution(context, forces)  # gravity
    return plant.CalcInverseDynamics(context, q_ddot, forces)


def _close(value, reference):
    return np.linalg.norm(value - reference) <= RELATIVE * np.linalg.norm(reference)


def test_inverse_dynamics_matches_drake(arm):
    chain, dynamics, drake, context = arm
    rng = np.random.default_rng(13)
    links = kd.dynamics_scratch(chain.dof)
    tau = np.empty(chain.dof)
    for q, q_dot, q_ddot in zip(*_states(chain, rng, SAMPLES), strict=True):
        reference = _drake_torque(drake, context, q, q_dot, q_ddot)
        kd.inverse_dynamics_into(q, q_dot, q_ddot, *dynamics.arrays, links, tau)
        assert _close(tau, reference), (q, tau, reference)
        assert np.array_equal(dynamics.inverse_dynamics(q, q_dot, q_ddot), tau)


def test_mass_matrix_coriolis_and_gravity_match_drake(arm):
    """Columns of M from tau(q, 0, e_j) - g(q); C q_dot from tau(q, q_dot, 0) - g(q)."""
    chain, dynamics, drake, context = arm
    rng = np.random.default_rng(38)
    n = chain.dof
    rest = np.zeros(n)
    for q, q_dot, _ in zip(*_states(chain, rng, 4), strict=True):
        drake.plant.SetPositions(context, q)
        drake.plant.SetVelocities(context, q_dot)
        mass, coriolis, gravity = drake_dynamics(drake, context)
        g = dynamics.inverse_dynamics(q, rest, rest)
        assert _close(g, gravity)
        assert _close(dynamics.inverse_dynamics(q, q_dot, rest) - g, coriolis)
        columns = np.column_stack(
            [dynamics.inverse_dynamics(q, rest, np.eye(n)[j]) - g for j in range(n)]
        )
        assert _close(columns, mass)
        assert _close(dynamics.mass_matrix(q), mass)


def test_reflected_inertia_is_on_the_diagonal_only():
    """The PUMA's rotors: with them off, the kernel matches Drake's plant without them, and
    the difference is ``diag(rotor_inertia * gear_ratio**2)``."""
    chain = load_arm("puma560")
    with_rotors = kd.compiled_dynamics(chain)
    without = kd.compiled_dynamics(chain, reflected_inertia=False)
    drake = make_arm_plant(chain, reflected_inertia=False)
    context = drake.plant.CreateDefaultContext()
    q = np.array([0.3, -0.7, 0.9, 0.2, -0.4, 1.1])
    drake.plant.SetPositions(context, q)
    assert _close(without.mass_matrix(q), drake.plant.CalcMassMatrix(context))
    rotors = np.diag([joint.reflected_inertia for joint in chain.joints])
    assert np.all(np.diag(rotors) > 0.1)
    np.testing.assert_allclose(with_rotors.mass_matrix(q) - without.mass_matrix(q), rotors,
                               rtol=0, atol=1e-12)  # fmt: skip


def test_changed_gravity_follows_the_chain():
    chain = dataclasses.replace(load_arm("ur5e"), gravity=np.array([0.0, 9.81, 0.0]))
    drake = make_arm_plant(chain)
    context = drake.plant.CreateDefaultContext()
    dynamics = kd.compiled_dynamics(chain)
    q, q_dot, q_ddot = _states(chain, np.random.default_rng(3), 1)
    reference = _drake_torque(drake, context, q[0], q_dot[0], q_ddot[0])
    assert _close(dynamics.inverse_dynamics(q[0], q_dot[0], q_ddot[0]), reference)
    upright = kd.compiled_dynamics(load_arm("ur5e")).inverse_dynamics(q[0], q_dot[0], q_ddot[0])
    assert not _close(upright, reference)


def _pinocchio_from_chain(pin, chain: SerialChain):
    """A Pinocchio model of the chain's joints and link inertias (no rotors)."""
    model = pin.Model()
    parent = 0
    for joint in chain.joints:
        placement = pin.SE3(
            matrix_from_quaternion(joint.origin_quaternion), np.reshape(joint.origin_position, 3)
        )
        kind = (
            pin.JointModelRevoluteUnaligned
            if joint.kind == "revolute"
            else pin.JointModelPrismaticUnaligned
        )
        parent = model.addJoint(parent, kind(joint.axis), placement, joint.name)
        link = joint.inertia
        model.appendBodyToJoint(
            parent, pin.Inertia(link.mass, link.com, link.inertia), pin.SE3.Identity()
        )
    model.gravity = pin.Motion(np.asarray(chain.gravity, dtype=float), np.zeros(3))
    return model


def test_against_pinocchio_rnea():
    """Pinocchio reads the PUMA's URDF itself (rotors as its ``armature``); the prismatic
    RRPR arm is built in Pinocchio from the chain."""
    # Pinocchio (``pin``) is a dev dependency: ``make test`` (and so CI) installs it.
    import pinocchio as pin
    rng = np.random.default_rng(560)
    chain = load_arm("puma560_urdf")
    dynamics = kd.compiled_dynamics(chain)
    model = pin.buildModelFromUrdf(str(bundled_urdf_path("puma560")))
    assert [model.names[i + 1] for i in range(chain.dof)] == chain.joint_names
    model.armature = np.array([joint.reflected_inertia for joint in chain.joints])
    cases = [(chain, dynamics, model)]
    rrpr = load_arm(RRPR_URDF, "tool_flange")
    cases.append((rrpr, kd.compiled_dynamics(rrpr), _pinocchio_from_chain(pin, rrpr)))
    for chain, dynamics, model in cases:
        data = model.createData()
        for q, q_dot, q_ddot in zip(*_states(chain, rng, SAMPLES), strict=True):
            reference = pin.rnea(model, data, q, q_dot, q_ddot)
            assert _close(dynamics.inverse_dynamics(q, q_dot, q_ddot), reference)


@njit(error_model="numpy")
def _torques_at_stage(x, slopes, op, oq, axes, revolute, mass, com, inertia, reflected, gravity,
                      links, tau):  # fmt: skip
    """The call integrate.py's ``_run`` makes at a grid point: state views, stage slope."""
    n = axes.shape[0]
    kd.inverse_dynamics_into(
        x[:n], x[n:], slopes[0], op, oq, axes, revolute, mass, com, inertia, reflected,
        gravity, links, tau,
    )  # fmt: skip


def test_into_form_from_compiled_code_on_views():
    chain = load_arm("panda")
    dynamics = kd.compiled_dynamics(chain)
    n = chain.dof
    q, q_dot, q_ddot = _states(chain, np.random.default_rng(7), 1)
    x = np.concatenate([q[0], q_dot[0]])
    slopes = np.zeros((4, n))
    slopes[0] = q_ddot[0]
    tau = np.full(n, np.nan)
    _torques_at_stage(x, slopes, *dynamics.arrays, kd.dynamics_scratch(n), tau)
    assert np.array_equal(tau, dynamics.inverse_dynamics(q[0], q_dot[0], q_ddot[0]))


def test_adapter_rejects_a_wrong_shape():
    dynamics = kd.compiled_dynamics(load_arm("spherical_wrist"))
    with pytest.raises(ShapeError, match=r"q_dot: expected shape \(3,\), found \(4,\)"):
        dynamics.inverse_dynamics(np.zeros(3), np.zeros(4), np.zeros(3))
