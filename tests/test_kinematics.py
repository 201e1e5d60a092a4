"""Serial-chain kinematics: the quaternion method against homogeneous matrices, finite
differences of itself along other directions, and closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from qverify.arms import BUNDLED_ARMS, load_arm
from qverify.errors import ModelError, ShapeError, UnknownFrameError, UnknownJointError
from qverify.kinematics import (
    DHRow,
    SerialChain,
    forward_kinematics_dh_homogeneous,
    forward_kinematics_dh_quaternion,
    pseudoinverse,
    singularity_margin,
    task_rows,
)
from qverify.quaternion import matrix_from_quaternion, quaternion_distance


def random_configurations(chain, rng, count):
    lower = np.where(np.isfinite(chain.lower_limits), chain.lower_limits, -np.pi)
    upper = np.where(np.isfinite(chain.upper_limits), chain.upper_limits, np.pi)
    return rng.uniform(lower, upper, size=(count, chain.dof))


@pytest.mark.parametrize("name", BUNDLED_ARMS)
def test_quaternion_fk_matches_homogeneous_fk(name, rng):
    chain = load_arm(name)
    q = random_configurations(chain, rng, 1000)
    position, quaternion = chain.forward_kinematics(q)
    transform = chain.forward_kinematics_homogeneous(q)
    assert np.max(np.abs(position - transform[:, :3, 3])) < 1e-12
    assert np.max(np.abs(matrix_from_quaternion(quaternion) - transform[:, :3, :3])) < 1e-12
    for frame in chain.link_names:
        p_link, xi_link = chain.forward_kinematics(q[:50], frame)
        t_link = chain.forward_kinematics_homogeneous(q[:50], frame)
        assert np.max(np.abs(p_link - t_link[:, :3, 3])) < 1e-12
        assert np.max(np.abs(matrix_from_quaternion(xi_link) - t_link[:, :3, :3])) < 1e-12


@pytest.mark.parametrize("name", ["puma560", "spherical_wrist"])
def test_paper_dh_quaternion_method_matches_chain_and_dh_matrices(name, rng):
    """The paper's per-row xi_i product and p̄ sum, against (24)-(25) and the chain."""
    chain = load_arm(name)
    q = random_configurations(chain, rng, 1000)
    p_dh, xi_dh = forward_kinematics_dh_quaternion(chain.dh, q)
    transform = forward_kinematics_dh_homogeneous(chain.dh, q)
    p_chain, xi_chain = chain.forward_kinematics(q)
    assert np.max(np.abs(p_dh - transform[:, :3, 3])) < 1e-12
    assert np.max(np.abs(matrix_from_quaternion(xi_dh) - transform[:, :3, :3])) < 1e-12
    # Same product of half-angle quaternions, so the very same sign, not just the rotation.
    assert np.max(np.abs(xi_dh - xi_chain)) < 1e-12
    assert np.max(np.abs(p_dh - p_chain)) < 1e-12


def test_dh_with_offsets_and_prismatic_rows(rng):
    dh = [
        DHRow(a=0.2, alpha=0.3, d=0.1, theta_offset=0.4),
        DHRow(a=0.1, alpha=-1.1, d=0.5, theta_offset=1.0, kind="prismatic"),
        DHRow(a=0.0, alpha=0.7, d=0.2, theta_offset=-0.3),
    ]
    chain = SerialChain.from_dh("mixed", dh)
    q = rng.uniform(-2, 2, size=(300, 3))
    p, xi = chain.forward_kinematics(q)
    transform = forward_kinematics_dh_homogeneous(dh, q)
    assert np.max(np.abs(p - transform[:, :3, 3])) < 1e-12
    assert np.max(np.abs(matrix_from_quaternion(xi) - transform[:, :3, :3])) < 1e-12
    p_paper, xi_paper = forward_kinematics_dh_quaternion(dh, q)
    assert np.max(np.abs(p_paper - p)) < 1e-12
    assert np.max(quaternion_distance(xi_paper, xi)) < 1e-7


@pytest.mark.parametrize("name", BUNDLED_ARMS)
def test_jacobian_matches_finite_differences_of_fk(name, rng):
    chain = load_arm(name)
    q = random_configurations(chain, rng, 20)
    jacobian = chain.jacobian(q)
    step = 1e-6
    for j in range(chain.dof):
        dq = np.zeros(chain.dof)
        dq[j] = step
        p_plus, xi_plus = chain.forward_kinematics(q + dq)
        p_minus, xi_minus = chain.forward_kinematics(q - dq)
        linear = (p_plus - p_minus) / (2 * step)
        xi_dot = (xi_plus - xi_minus) / (2 * step)
        _, xi = chain.forward_kinematics(q)
        eta, eps = xi[:, :1], xi[:, 1:]
        # (19): w = 2 E(xi)^T xi_dot
        angular = 2 * (eta * xi_dot[:, 1:] - xi_dot[:, :1] * eps + np.cross(eps, xi_dot[:, 1:]))
        assert np.allclose(jacobian[:, :3, j], linear, atol=1e-8)
        assert np.allclose(jacobian[:, 3:, j], angular, atol=1e-8)


@pytest.mark.parametrize("name", BUNDLED_ARMS)
def test_jacobian_derivative_matches_central_difference_along_q_dot(name, rng):
    chain = load_arm(name)
    q = random_configurations(chain, rng, 20)
    q_dot = rng.normal(size=q.shape)
    _, jacobian_dot = chain.jacobian_and_derivative(q, q_dot)
    step = 1e-6
    numerical = (chain.jacobian(q + step * q_dot) - chain.jacobian(q - step * q_dot)) / (2 * step)
    assert np.max(np.abs(jacobian_dot - numerical)) < 1e-7


def test_jacobian_derivative_with_prismatic_joints(rng):
    dh = [
        DHRow(a=0.3, alpha=0.5, d=0.2),
        DHRow(a=0.1, alpha=-0.8, d=0.4, kind="prismatic"),
        DHRow(a=0.2, alpha=1.2, d=0.0),
        DHRow(a=0.0, alpha=0.0, d=0.3, kind="prismatic"),
    ]
    chain = SerialChain.from_dh("rprp", dh)
    q = rng.uniform(-1, 1, (10, 4))
    q_dot = rng.normal(size=(10, 4))
    jacobian, jacobian_dot = chain.jacobian_and_derivative(q, q_dot)
    step = 1e-6
    p_plus, _ = chain.forward_kinematics(q + step * q_dot)
    p_minus, _ = chain.forward_kinematics(q - step * q_dot)
    assert np.allclose(
        np.einsum("nij,nj->ni", jacobian[:, :3], q_dot), (p_plus - p_minus) / (2 * step), atol=1e-8
    )
    numerical = (chain.jacobian(q + step * q_dot) - chain.jacobian(q - step * q_dot)) / (2 * step)
    assert np.max(np.abs(jacobian_dot - numerical)) < 1e-7


def test_continuous_lift_never_jumps_across_full_turns():
    """xi(q) is smooth in q: sweeping each joint through several turns never flips sign.

    The rotation-matrix quaternion (Shepperd, eta >= 0) does flip; the lift must not.
    """
    chain = load_arm("puma560")
    base = chain.named_pose("qn")
    sweep = np.linspace(-3 * np.pi, 3 * np.pi, 6001)
    step = sweep[1] - sweep[0]
    for joint in range(chain.dof):
        q = np.tile(base, (sweep.size, 1))
        q[:, joint] = sweep
        _, xi = chain.forward_kinematics(q)
        jumps = np.linalg.norm(np.diff(xi, axis=0), axis=1)
        # A smooth curve moves at most |d xi / dq| * step = step / 2 per sample.
        assert np.max(jumps) <= 0.5 * step * (1 + 1e-6)
        # After a full turn of one revolute joint the lift is -xi: same pose, other sheet.
        q_turn = base.copy()
        q_turn[joint] += 2 * np.pi
        assert np.allclose(chain.forward_kinematics(q_turn)[1], -chain.forward_kinematics(base)[1])


def test_pseudoinverse_gives_identity_and_rejects_tall_task(rng):
    chain = load_arm("puma560")
    q = random_configurations(chain, rng, 50)
    jacobian = chain.jacobian(q)
    assert np.allclose(jacobian @ pseudoinverse(jacobian), np.eye(6), atol=1e-8)
    wide = rng.normal(size=(3, 6))
    assert np.allclose(wide @ pseudoinverse(wide), np.eye(3), atol=1e-12)
    wrist = load_arm("spherical_wrist")
    j_o = wrist.jacobian(wrist.named_pose("ready"))[task_rows("orientation")]
    assert np.allclose(j_o @ pseudoinverse(j_o), np.eye(3), atol=1e-12)
    with pytest.raises(ShapeError, match="reduced task"):
        pseudoinverse(wrist.jacobian(wrist.named_pose("ready")))


def test_singularity_margin_detects_known_singularities():
    puma = load_arm("puma560")
    assert singularity_margin(puma.jacobian(puma.named_pose("qz"))) < 1e-12  # q5 = 0: wrist
    assert singularity_margin(puma.jacobian(puma.named_pose("qn"))) > 0.1
    wrist = load_arm("spherical_wrist")
    j_o = wrist.jacobian(wrist.named_pose("zero"))[3:]
    assert singularity_margin(j_o) < 1e-12
    assert singularity_margin(wrist.jacobian(wrist.named_pose("ready"))[3:]) == pytest.approx(1.0)


def test_puma_fk_at_zero_pose_closed_form():
    """At qz, by hand from the DH table: joint 2's x axis points along the base x, joint 1's
    twist turns z1 into -y0, so x = a2 + a3, y = -d3, z = d4, and the frames align."""
    puma = load_arm("puma560")
    p, xi = puma.forward_kinematics(puma.named_pose("qz"))
    assert np.allclose(p, [0.4318 + 0.0203, -0.15005, 0.4318], atol=1e-15)
    assert np.allclose(xi, [1, 0, 0, 0], atol=1e-15)


def test_bad_inputs_raise_documented_errors():
    puma = load_arm("puma560")
    with pytest.raises(ShapeError, match=r"q: expected shape \(\.\.\., 6\), found shape \(5,\)"):
        puma.forward_kinematics(np.zeros(5))
    with pytest.raises(UnknownFrameError, match="frame 'hand' is not in arm 'puma560'"):
        puma.forward_kinematics(np.zeros(6), "hand")
    with pytest.raises(UnknownJointError, match="joint 'elbow' is not in arm"):
        puma.joint_index("elbow")
    with pytest.raises(UnknownFrameError, match="pose 'home' is not defined"):
        puma.named_pose("home")
    with pytest.raises(ModelError, match="task"):
        task_rows("wrench")
    with pytest.raises(ModelError, match="arm: expected one of"):
        load_arm("kuka")
    with pytest.raises(UnknownFrameError, match="end_effector 'tool0'"):
        load_arm("puma560", "tool0")


@pytest.mark.parametrize("name", [*BUNDLED_ARMS, "examples/urdf/rrpr_arm.urdf"])
def test_scalar_fast_path_matches_vectorised_path(name, rng):
    """The controllers' float path and the batch path are two implementations of one chain."""
    import pathlib

    if name.endswith(".urdf"):
        name = str(pathlib.Path(__file__).parents[1] / name)
        chain = load_arm(name, "tool_flange")
    else:
        chain = load_arm(name)
    q = random_configurations(chain, rng, 40)
    q_dot = rng.normal(size=q.shape)
    batch_j, batch_jd = chain.jacobian_and_derivative(q, q_dot)
    for frame in [None, *chain.link_names]:
        batch_p, batch_xi = chain.forward_kinematics(q, frame)
        batch_jf = chain.jacobian(q, frame)
        for k in range(len(q)):
            sample = chain.kinematics_at(q[k], q_dot[k], frame)
            assert np.allclose(sample.position, batch_p[k], atol=1e-14)
            assert np.allclose(sample.quaternion, batch_xi[k], atol=1e-14)
            assert np.allclose(sample.jacobian, batch_jf[k], atol=1e-14)
            if frame is None:
                assert np.allclose(sample.jacobian_dot, batch_jd[k], atol=1e-13)
                assert np.allclose(sample.jacobian, batch_j[k], atol=1e-14)
