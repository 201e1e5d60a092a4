"""Quaternion algebra against rotation matrices, closed forms and residuals."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from qverify.errors import InvalidRotationError, NotUnitQuaternionError, ShapeError
from qverify.quaternion import (
    angular_velocity_from_derivative,
    axis_angle_from_quaternion,
    error_dynamics,
    error_quaternion,
    matrix_from_quaternion,
    propagation_matrix,
    quaternion_conjugate,
    quaternion_derivative,
    quaternion_distance,
    quaternion_exp,
    quaternion_from_axis_angle,
    quaternion_from_matrix,
    quaternion_from_rpy,
    quaternion_inverse,
    quaternion_log,
    quaternion_product,
    rotate_vector,
    rpy_from_quaternion,
    skew,
    wxyz_from_xyzw,
    xyzw_from_wxyz,
)
from tests.conftest import random_quaternions, same_rotation


def test_skew_is_cross_product_and_identity_8(rng):
    x, y = rng.normal(size=(2, 100, 3))
    assert np.allclose(np.einsum("nij,nj->ni", skew(x), y), np.cross(x, y), atol=1e-14)
    lhs = skew(x) @ skew(y)
    rhs = np.einsum("ni,nj->nij", y, x) - np.einsum("ni,ni->n", x, y)[:, None, None] * np.eye(3)
    assert np.allclose(lhs, rhs, atol=1e-13)  # (8), corrected form


def test_matrix_13_agrees_with_scipy_and_is_a_rotation(rng):
    xi = random_quaternions(rng, 500)
    r = matrix_from_quaternion(xi)
    reference = Rotation.from_quat(xyzw_from_wxyz(xi)).as_matrix()
    assert np.allclose(r, reference, atol=1e-14)
    assert np.allclose(r @ np.swapaxes(r, -1, -2), np.eye(3), atol=1e-14)
    assert np.allclose(np.linalg.det(r), 1.0)
    assert np.allclose(matrix_from_quaternion(-xi), r, atol=1e-15)  # (14) double cover
    assert np.allclose(matrix_from_quaternion(quaternion_conjugate(xi)), np.swapaxes(r, -1, -2))


def test_product_15_matches_matrix_product(rng):
    a, b = random_quaternions(rng, 300), random_quaternions(rng, 300)
    product = quaternion_product(a, b)
    assert np.allclose(np.linalg.norm(product, axis=1), 1.0)  # (10)
    assert np.allclose(
        matrix_from_quaternion(product),
        matrix_from_quaternion(a) @ matrix_from_quaternion(b),
        atol=1e-14,
    )


def test_rotation_16_matches_matrix_and_sandwich(rng):
    xi = random_quaternions(rng, 300)
    v = rng.normal(size=(300, 3))
    by_matrix = np.einsum("nij,nj->ni", matrix_from_quaternion(xi), v)
    assert np.allclose(rotate_vector(xi, v), by_matrix, atol=1e-14)
    pure = np.concatenate([np.zeros((300, 1)), v], axis=1)
    sandwich = quaternion_product(quaternion_product(xi, pure), quaternion_conjugate(xi))
    assert np.allclose(sandwich[:, 1:], by_matrix, atol=1e-14)
    assert np.allclose(sandwich[:, 0], 0.0, atol=1e-14)


def test_inverse_of_non_unit_quaternion(rng):
    z = rng.normal(size=(50, 4)) * 3.0
    assert np.allclose(quaternion_product(z, quaternion_inverse(z)), [1, 0, 0, 0], atol=1e-14)


def test_propagation_matrix_is_orthonormal_on_s3(rng):
    e = propagation_matrix(random_quaternions(rng, 200))
    assert np.allclose(np.swapaxes(e, -1, -2) @ e, np.eye(3), atol=1e-14)


def test_propagation_17_and_19_against_rotation_matrix_derivative(rng):
    """R_dot = S(w) R for base-frame w; (17) gives xi_dot, (19) recovers w."""
    xi = random_quaternions(rng, 100)
    w = rng.normal(size=(100, 3))
    xi_dot = quaternion_derivative(xi, w)
    step = 1e-6
    r_plus = matrix_from_quaternion(_normalise(xi + step * xi_dot))
    r_minus = matrix_from_quaternion(_normalise(xi - step * xi_dot))
    r_dot = (r_plus - r_minus) / (2 * step)
    assert np.allclose(r_dot, skew(w) @ matrix_from_quaternion(xi), atol=1e-8)
    assert np.allclose(angular_velocity_from_derivative(xi, xi_dot), w, atol=1e-14)
    assert np.allclose(np.einsum("ni,ni->n", xi, xi_dot), 0.0, atol=1e-14)


def _normalise(z):
    return z / np.linalg.norm(z, axis=-1, keepdims=True)


def test_shepperd_round_trip_including_half_turns(rng):
    xi = random_quaternions(rng, 1000)
    assert same_rotation(quaternion_from_matrix(matrix_from_quaternion(xi)), xi, 1e-14)
    # 180 degrees about many axes, where (12) divides by zero.
    axes = rng.normal(size=(200, 3))
    half_turns = quaternion_from_axis_angle(axes, np.pi)
    recovered = quaternion_from_matrix(matrix_from_quaternion(half_turns))
    assert same_rotation(recovered, half_turns, 1e-14)
    for axis in np.eye(3):
        q = quaternion_from_axis_angle(axis, np.pi)
        assert same_rotation(quaternion_from_matrix(matrix_from_quaternion(q)), q, 1e-15)


def test_shepperd_rejects_non_rotations():
    with pytest.raises(InvalidRotationError, match="orthonormal"):
        quaternion_from_matrix(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(InvalidRotationError):
        quaternion_from_matrix(np.eye(3) * 2)


def test_axis_angle_11_round_trip_and_scipy(rng):
    axes = rng.normal(size=(300, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = rng.uniform(0.0, 2 * np.pi, 300)
    xi = quaternion_from_axis_angle(axes, angles)
    reference = Rotation.from_rotvec(axes * angles[:, None]).as_quat()
    assert same_rotation(xi, wxyz_from_xyzw(reference), 1e-14)
    axis_back, angle_back = axis_angle_from_quaternion(xi)
    assert np.allclose(angle_back, angles, atol=1e-12)
    assert np.allclose(axis_back, axes, atol=1e-10)


def test_error_quaternion_46_components(rng):
    xi_d, xi = random_quaternions(rng, 200), random_quaternions(rng, 200)
    err = error_quaternion(xi_d, xi)
    eta_d, eps_d, eta, eps = xi_d[:, 0], xi_d[:, 1:], xi[:, 0], xi[:, 1:]
    assert np.allclose(err[:, 0], eta_d * eta + np.einsum("ni,ni->n", eps_d, eps))
    expected = eta[:, None] * eps_d - eta_d[:, None] * eps - np.cross(eps_d, eps)
    assert np.allclose(err[:, 1:], expected, atol=1e-15)
    assert np.allclose(error_quaternion(xi, xi), [1, 0, 0, 0], atol=1e-15)  # E1
    assert np.allclose(error_quaternion(xi, -xi), [-1, 0, 0, 0], atol=1e-15)  # E2


def test_error_dynamics_47_against_numerical_derivative(rng):
    """Propagate xi_d and xi with (17) and differentiate xi~ = xi_d ⊗ xi^* numerically."""
    xi_d, xi = random_quaternions(rng, 100), random_quaternions(rng, 100)
    w_d, w = rng.normal(size=(2, 100, 3))
    step = 1e-6

    def error_at(sign):
        a = _normalise(xi_d + sign * step * quaternion_derivative(xi_d, w_d))
        b = _normalise(xi + sign * step * quaternion_derivative(xi, w))
        return error_quaternion(a, b)

    numerical = (error_at(1.0) - error_at(-1.0)) / (2 * step)
    analytic = error_dynamics(error_quaternion(xi_d, xi), w_d - w, w_d)
    assert np.allclose(analytic, numerical, atol=1e-8)


def test_log_exp_are_inverse(rng):
    xi = random_quaternions(rng, 300)
    xi[:, 0] = np.abs(xi[:, 0])
    assert np.allclose(quaternion_exp(quaternion_log(xi)), xi, atol=1e-14)
    tiny = quaternion_exp(np.array([1e-14, 0, 0]))
    assert np.allclose(quaternion_log(tiny), [1e-14, 0, 0], atol=1e-20)
    assert np.allclose(quaternion_log([1.0, 0, 0, 0]), 0.0)
    v = rng.normal(size=(100, 3))
    v *= (np.pi * 0.99 / np.linalg.norm(v, axis=1))[:, None]
    assert np.allclose(quaternion_log(quaternion_exp(v)), v, atol=1e-12)


def test_distance_is_double_cover_aware(rng):
    a = random_quaternions(rng, 200)
    assert np.allclose(quaternion_distance(a, -a), 0.0, atol=1e-7)
    axes = rng.normal(size=(200, 3))
    angles = rng.uniform(0, np.pi, 200)
    b = quaternion_product(quaternion_from_axis_angle(axes, angles), a)
    assert np.allclose(quaternion_distance(a, b), angles, atol=1e-12)
    assert np.allclose(quaternion_distance(a, -b), angles, atol=1e-12)


def test_xyzw_converters_are_inverse_and_match_scipy(rng):
    xi = random_quaternions(rng, 10)
    assert np.allclose(wxyz_from_xyzw(xyzw_from_wxyz(xi)), xi)
    assert np.allclose(
        Rotation.from_quat(xyzw_from_wxyz(xi)).as_matrix(), matrix_from_quaternion(xi)
    )


def test_rpy_round_trip_and_scipy(rng):
    rpy = rng.uniform(
        [-np.pi, -np.pi / 2 + 0.01, -np.pi], [np.pi, np.pi / 2 - 0.01, np.pi], size=(200, 3)
    )
    xi = quaternion_from_rpy(rpy)
    reference = Rotation.from_euler("xyz", rpy).as_matrix()  # extrinsic x, y, z = URDF rpy
    assert np.allclose(matrix_from_quaternion(xi), reference, atol=1e-14)
    assert np.allclose(rpy_from_quaternion(xi), rpy, atol=1e-10)


def test_bad_inputs_name_the_problem():
    with pytest.raises(ShapeError, match=r"expected shape \(\.\.\., 4\), found shape \(3,\)"):
        quaternion_product([1, 0, 0], [1, 0, 0, 0])
    with pytest.raises(NotUnitQuaternionError, match="xi: expected unit quaternions"):
        matrix_from_quaternion([1.0, 1.0, 0.0, 0.0])
    with pytest.raises(ShapeError, match="finite"):
        rotate_vector([1, 0, 0, 0], [np.nan, 0, 0])
    with pytest.raises(ShapeError, match="non-zero rotation axis"):
        quaternion_from_axis_angle([0, 0, 0], 1.0)
    with pytest.raises(ShapeError, match="expected numbers"):
        skew("abc")
    with pytest.raises(ShapeError, match="zero quaternion"):
        quaternion_inverse([0, 0, 0, 0])
