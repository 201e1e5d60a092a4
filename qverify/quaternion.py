"""Unit-quaternion algebra of Section 2 of Campa & Camarillo (2008).

CONVENTION — read this once, it holds everywhere in qverify:

* A quaternion is ``xi = [eta, eps]`` with the **scalar first** (wxyz), shape ``(..., 4)``.
  This is the order of Drake's ``Quaternion(wxyz)``. SciPy's ``Rotation.from_quat`` uses
  scalar **last** by default; convert explicitly with :func:`xyzw_from_wxyz` and
  :func:`wxyz_from_xyzw`.
* Angular velocity ``w`` is expressed in the **base** (world) frame, so that
  ``xi_dot = 1/2 E(xi) w`` (Eq. (17)).
* ``S(x)`` is the skew matrix with ``S(x) y = x × y``.

Every function is vectorised over leading batch dimensions.

References
----------
.. [1] R. Campa and K. Camarillo, "Unit quaternions: a mathematical tool for modeling, path
   planning and control of robot manipulators", in *Robot Manipulators*, InTech, 2008.
.. [2] S. W. Shepperd, "Quaternion from rotation matrix", J. Guidance and Control 1(3), 1978.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from qverify._validation import check_matrices, check_unit_quaternions, check_vectors
from qverify.errors import InvalidRotationError, ShapeError

Array = NDArray[np.float64]

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])

__all__ = [
    "IDENTITY",
    "skew",
    "quaternion_product",
    "quaternion_conjugate",
    "quaternion_inverse",
    "normalize_quaternion",
    "rotate_vector",
    "matrix_from_quaternion",
    "quaternion_from_matrix",
    "quaternion_from_axis_angle",
    "axis_angle_from_quaternion",
    "propagation_matrix",
    "quaternion_derivative",
    "angular_velocity_from_derivative",
    "error_quaternion",
    "error_dynamics",
    "quaternion_log",
    "quaternion_exp",
    "quaternion_distance",
    "canonical_quaternion",
    "xyzw_from_wxyz",
    "wxyz_from_xyzw",
]


def skew(x: ArrayLike) -> Array:
    """Skew-symmetric matrix ``S(x)`` with ``S(x) y = x × y``, shape ``(..., 3, 3)``.

    Section 2 of Campa & Camarillo (2008); satisfies (2)–(8), in particular
    ``S(x) S(y) = y x^T - (x^T y) I`` (8).
    """
    x = check_vectors(x, 3, "x")
    out = np.zeros(x.shape[:-1] + (3, 3))
    out[..., 0, 1] = -x[..., 2]
    out[..., 0, 2] = x[..., 1]
    out[..., 1, 0] = x[..., 2]
    out[..., 1, 2] = -x[..., 0]
    out[..., 2, 0] = -x[..., 1]
    out[..., 2, 1] = x[..., 0]
    return out


def _product(a: Array, b: Array) -> Array:
    """Quaternion product without input checks (hot path), wxyz."""
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + bw * ax + ay * bz - az * by,
            aw * by + bw * ay + az * bx - ax * bz,
            aw * bz + bw * az + ax * by - ay * bx,
        ],
        axis=-1,
    )


def quaternion_product(a: ArrayLike, b: ArrayLike) -> Array:
    """Quaternion product ``a ⊗ b`` (Eq. (1) of Campa & Camarillo (2008)), wxyz, shape (..., 4).

    ``[a1; v1] ⊗ [a2; v2] = [a1 a2 - v1^T v2 ; a1 v2 + a2 v1 + S(v1) v2]``.
    The inputs need not be unit quaternions.
    """
    return _product(check_vectors(a, 4, "a"), check_vectors(b, 4, "b"))


def quaternion_conjugate(xi: ArrayLike) -> Array:
    """Conjugate ``[eta, -eps]`` of a wxyz quaternion, shape (..., 4)."""
    xi = check_vectors(xi, 4, "xi")
    return xi * np.array([1.0, -1.0, -1.0, -1.0])


def quaternion_inverse(z: ArrayLike) -> Array:
    """Inverse ``z^* / |z|^2`` of a non-zero wxyz quaternion, shape (..., 4)."""
    z = check_vectors(z, 4, "z")
    norm2 = np.sum(z * z, axis=-1, keepdims=True)
    if np.any(norm2 == 0.0):
        raise ShapeError("z: expected non-zero quaternions, found a zero quaternion")
    return z * np.array([1.0, -1.0, -1.0, -1.0]) / norm2


def normalize_quaternion(z: ArrayLike) -> Array:
    """Project non-zero wxyz quaternions onto S^3, shape (..., 4)."""
    z = check_vectors(z, 4, "z")
    norm = np.linalg.norm(z, axis=-1, keepdims=True)
    if np.any(norm == 0.0):
        raise ShapeError("z: expected non-zero quaternions, found a zero quaternion")
    return z / norm


def _rotate(xi: Array, v: Array) -> Array:
    """``R(xi) v`` without checks: ``v + 2 eta (eps × v) + 2 eps × (eps × v)``."""
    w, x, y, z = xi[..., 0], xi[..., 1], xi[..., 2], xi[..., 3]
    vx, vy, vz = v[..., 0], v[..., 1], v[..., 2]
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return np.stack(
        [
            vx + w * tx + y * tz - z * ty,
            vy + w * ty + z * tx - x * tz,
            vz + w * tz + x * ty - y * tx,
        ],
        axis=-1,
    )


def rotate_vector(xi: ArrayLike, v: ArrayLike) -> Array:
    """Rotate ``v`` by the unit quaternion ``xi`` (wxyz): ``xi ⊗ [0; v] ⊗ xi^*``.

    Eq. (16) of Campa & Camarillo (2008), evaluated in the expanded form that costs two
    cross products. Shapes broadcast: ``xi`` (..., 4), ``v`` (..., 3).
    """
    return _rotate(check_unit_quaternions(xi, "xi"), check_vectors(v, 3, "v"))


def _matrix(xi: Array) -> Array:
    w, x, y, z = xi[..., 0], xi[..., 1], xi[..., 2], xi[..., 3]
    out = np.empty(xi.shape[:-1] + (3, 3))
    out[..., 0, 0] = w * w + x * x - y * y - z * z
    out[..., 1, 1] = w * w - x * x + y * y - z * z
    out[..., 2, 2] = w * w - x * x - y * y + z * z
    out[..., 0, 1] = 2.0 * (x * y - w * z)
    out[..., 1, 0] = 2.0 * (x * y + w * z)
    out[..., 0, 2] = 2.0 * (x * z + w * y)
    out[..., 2, 0] = 2.0 * (x * z - w * y)
    out[..., 1, 2] = 2.0 * (y * z - w * x)
    out[..., 2, 1] = 2.0 * (y * z + w * x)
    return out


def matrix_from_quaternion(xi: ArrayLike) -> Array:
    """Rotation matrix of a unit quaternion (wxyz), shape (..., 3, 3).

    Eq. (13) of Campa & Camarillo (2008):
    ``R(xi) = (eta^2 - eps^T eps) I + 2 eta S(eps) + 2 eps eps^T``; ``R(xi) = R(-xi)`` (14).
    """
    return _matrix(check_unit_quaternions(xi, "xi"))


def quaternion_from_matrix(rotation: ArrayLike, tolerance: float = 1e-6) -> Array:
    """Unit quaternion (wxyz, shape (..., 4)) of a rotation matrix, by Shepperd's method.

    Eq. (12) of Campa & Camarillo (2008) divides by ``sqrt(1 + trace R)`` and fails at 180°.
    Shepperd's method [2] picks, per matrix, the largest of ``1 + trace``, ``1 + 2 r_ii - trace``
    so that the square root is never near zero. The sign is chosen so that ``eta >= 0``;
    the result is therefore **not** continuous along a motion (see ``qverify.kinematics``).
    """
    rotation = check_matrices(rotation, 3, 3, "rotation")
    gram = np.einsum("...ji,...jk->...ik", rotation, rotation)
    orth_error = float(np.max(np.abs(gram - np.eye(3)))) if rotation.size else 0.0
    det = np.linalg.det(rotation)
    if orth_error > tolerance or np.any(det <= 0.0):
        raise InvalidRotationError(
            "rotation: expected orthonormal matrices with det = +1, "
            f"found |R^T R - I| = {orth_error:.3g} and min det = {float(np.min(det)):.3g}"
        )
    r = rotation
    trace = r[..., 0, 0] + r[..., 1, 1] + r[..., 2, 2]
    candidates = np.stack([trace, r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]], axis=-1)
    choice = np.argmax(candidates, axis=-1)
    out = np.empty(r.shape[:-2] + (4,))
    # case 0: eta is largest
    s0 = np.sqrt(np.maximum(1.0 + trace, 0.0)) * 2.0
    s1 = np.sqrt(np.maximum(1.0 + r[..., 0, 0] - r[..., 1, 1] - r[..., 2, 2], 0.0)) * 2.0
    s2 = np.sqrt(np.maximum(1.0 - r[..., 0, 0] + r[..., 1, 1] - r[..., 2, 2], 0.0)) * 2.0
    s3 = np.sqrt(np.maximum(1.0 - r[..., 0, 0] - r[..., 1, 1] + r[..., 2, 2], 0.0)) * 2.0
    with np.errstate(divide="ignore", invalid="ignore"):
        case = [
            np.stack(
                [
                    0.25 * s0,
                    (r[..., 2, 1] - r[..., 1, 2]) / s0,
                    (r[..., 0, 2] - r[..., 2, 0]) / s0,
                    (r[..., 1, 0] - r[..., 0, 1]) / s0,
                ],
                axis=-1,
            ),
            np.stack(
                [
                    (r[..., 2, 1] - r[..., 1, 2]) / s1,
                    0.25 * s1,
                    (r[..., 0, 1] + r[..., 1, 0]) / s1,
                    (r[..., 0, 2] + r[..., 2, 0]) / s1,
                ],
                axis=-1,
            ),
            np.stack(
                [
                    (r[..., 0, 2] - r[..., 2, 0]) / s2,
                    (r[..., 0, 1] + r[..., 1, 0]) / s2,
                    0.25 * s2,
                    (r[..., 1, 2] + r[..., 2, 1]) / s2,
                ],
                axis=-1,
            ),
            np.stack(
                [
                    (r[..., 1, 0] - r[..., 0, 1]) / s3,
                    (r[..., 0, 2] + r[..., 2, 0]) / s3,
                    (r[..., 1, 2] + r[..., 2, 1]) / s3,
                    0.25 * s3,
                ],
                axis=-1,
            ),
        ]
    for index in range(4):
        mask = choice == index
        out[mask] = case[index][mask]
    out = out / np.linalg.norm(out, axis=-1, keepdims=True)
    return canonical_quaternion(out)


def canonical_quaternion(xi: ArrayLike) -> Array:
    """Representative of ``±xi`` with ``eta >= 0`` (ties broken on the first non-zero entry)."""
    xi = check_vectors(xi, 4, "xi")
    flip = np.zeros(xi.shape[:-1], dtype=bool)
    decided = np.zeros(xi.shape[:-1], dtype=bool)
    for component in range(4):
        value = xi[..., component]
        flip |= ~decided & (value < 0.0)
        decided |= value != 0.0
    return np.where(flip[..., None], -xi, xi)


def quaternion_from_axis_angle(axis: ArrayLike, angle: ArrayLike) -> Array:
    """Unit quaternion (wxyz) of a rotation by ``angle`` (rad) about the unit ``axis``.

    Eq. (11) of Campa & Camarillo (2008): ``eta = cos(theta/2)``, ``eps = sin(theta/2) u``.
    ``axis`` has shape (..., 3) and is normalised here; ``angle`` broadcasts against (...).
    """
    axis = check_vectors(axis, 3, "axis")
    norm = np.linalg.norm(axis, axis=-1, keepdims=True)
    if np.any(norm < 1e-12):
        raise ShapeError("axis: expected a non-zero rotation axis, found a zero vector")
    unit = axis / norm
    half = 0.5 * np.asarray(angle, dtype=float)[..., None]
    return np.concatenate([np.cos(half) * np.ones_like(norm), np.sin(half) * unit], axis=-1)


def axis_angle_from_quaternion(xi: ArrayLike) -> tuple[Array, Array]:
    """Axis (..., 3) and angle (...) in ``[0, 2π]`` of a unit quaternion, inverse of (11).

    ``angle = 2 atan2(|eps|, eta)``; ``-xi`` gives ``2π - angle`` about the opposite axis, the
    same rotation. At ``angle = 0`` the axis is undefined and ``[1, 0, 0]`` is returned.
    """
    xi = check_unit_quaternions(xi, "xi")
    eps_norm = np.linalg.norm(xi[..., 1:], axis=-1)
    angle = 2.0 * np.arctan2(eps_norm, xi[..., 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        axis = xi[..., 1:] / eps_norm[..., None]
    axis = np.where(eps_norm[..., None] > 1e-15, axis, np.array([1.0, 0.0, 0.0]))
    return axis, angle


def propagation_matrix(xi: ArrayLike) -> Array:
    """``E(xi) = [-eps^T ; eta I - S(eps)]``, shape (..., 4, 3).

    Eq. (18) of Campa & Camarillo (2008). ``E^T E = I`` on S^3.
    """
    xi = check_vectors(xi, 4, "xi")
    return _propagation(xi)


def _propagation(xi: Array) -> Array:
    eta = xi[..., 0]
    e1, e2, e3 = xi[..., 1], xi[..., 2], xi[..., 3]
    out = np.empty(xi.shape[:-1] + (4, 3))
    out[..., 0, 0] = -e1
    out[..., 0, 1] = -e2
    out[..., 0, 2] = -e3
    out[..., 1, 0] = eta
    out[..., 1, 1] = e3
    out[..., 1, 2] = -e2
    out[..., 2, 0] = -e3
    out[..., 2, 1] = eta
    out[..., 2, 2] = e1
    out[..., 3, 0] = e2
    out[..., 3, 1] = -e1
    out[..., 3, 2] = eta
    return out


def quaternion_derivative(xi: ArrayLike, w: ArrayLike) -> Array:
    """``xi_dot = 1/2 E(xi) w`` with ``w`` in the base frame (Eq. (17)), shape (..., 4)."""
    xi = check_unit_quaternions(xi, "xi")
    w = check_vectors(w, 3, "w")
    return 0.5 * np.einsum("...ij,...j->...i", _propagation(xi), w)


def angular_velocity_from_derivative(xi: ArrayLike, xi_dot: ArrayLike) -> Array:
    """``w = 2 E(xi)^T xi_dot`` (Eq. (19)), base frame, shape (..., 3)."""
    xi = check_unit_quaternions(xi, "xi")
    xi_dot = check_vectors(xi_dot, 4, "xi_dot")
    return 2.0 * np.einsum("...ji,...j->...i", _propagation(xi), xi_dot)


def error_quaternion(xi_desired: ArrayLike, xi: ArrayLike) -> Array:
    """Orientation error ``xi~ = xi_d ⊗ xi^*`` (Eq. (46)), wxyz, shape (..., 4).

    ``eta~ = eta_d eta + eps_d^T eps`` and ``eps~ = eta eps_d - eta_d eps - S(eps_d) eps``.
    ``xi = xi_d`` gives ``[1, 0]`` (E1) and ``xi = -xi_d`` gives ``[-1, 0]`` (E2): the same
    orientation, different points of S^3.
    """
    xi_desired = check_unit_quaternions(xi_desired, "xi_desired")
    xi = check_unit_quaternions(xi, "xi")
    return _product(xi_desired, xi * np.array([1.0, -1.0, -1.0, -1.0]))


def error_dynamics(xi_error: ArrayLike, w_error: ArrayLike, w_desired: ArrayLike) -> Array:
    """Time derivative of the error quaternion (Eq. (47), corrected layout), shape (..., 4).

    ``eta~' = -1/2 eps~^T w~`` and ``eps~' = 1/2 (eta~ I + S(eps~)) w~ - S(eps~) w_d``, with
    ``w~ = w_d - w`` (45), both angular velocities in the base frame.
    """
    xi_error = check_vectors(xi_error, 4, "xi_error")
    w_error = check_vectors(w_error, 3, "w_error")
    w_desired = check_vectors(w_desired, 3, "w_desired")
    eta = xi_error[..., :1]
    eps = xi_error[..., 1:]
    eta_dot = -0.5 * np.sum(eps * w_error, axis=-1, keepdims=True)
    eps_dot = 0.5 * (eta * w_error + np.cross(eps, w_error)) - np.cross(eps, w_desired)
    return np.concatenate([eta_dot, eps_dot], axis=-1)


def quaternion_log(xi: ArrayLike) -> Array:
    """Logarithm of a unit quaternion: the vector ``(theta/2) u`` with ``xi = exp(...)``, (..., 3).

    ``theta/2 = atan2(|eps|, eta)`` lies in ``[0, π]``: ``log(-xi)`` differs from ``log(xi)``.
    """
    xi = check_unit_quaternions(xi, "xi")
    eps = xi[..., 1:]
    eps_norm = np.linalg.norm(eps, axis=-1, keepdims=True)
    half_angle = np.arctan2(eps_norm, xi[..., :1])
    eta = xi[..., :1]
    near_identity = (eps_norm < 1e-12) & (eta > 0.0)
    at_minus_identity = (eps_norm == 0.0) & (eta < 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(
            near_identity, 1.0 / np.where(near_identity, eta, 1.0), half_angle / eps_norm
        )
    out = eps * scale
    # log(-1) has no unique axis: report a half-turn about x.
    return np.where(at_minus_identity, np.array([np.pi, 0.0, 0.0]), out)


def quaternion_exp(v: ArrayLike) -> Array:
    """Exponential of a pure quaternion ``[0, v]``: ``[cos|v|, sin|v| v/|v|]``, shape (..., 4)."""
    v = check_vectors(v, 3, "v")
    angle = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.concatenate([np.cos(angle), np.sinc(angle / np.pi) * v], axis=-1)


def quaternion_distance(a: ArrayLike, b: ArrayLike) -> Array:
    """Rotation angle (rad, in [0, π]) between the orientations of ``a`` and ``b``.

    Double-cover aware: ``distance(a, -a) = 0``. Computed as ``2 atan2(|vec(a^* b)|, |a·b|)``,
    which keeps full precision near 0, unlike ``2 acos(|a·b|)``.
    """
    a = check_unit_quaternions(a, "a")
    b = check_unit_quaternions(b, "b")
    relative = _product(a * np.array([1.0, -1.0, -1.0, -1.0]), b)
    return 2.0 * np.arctan2(np.linalg.norm(relative[..., 1:], axis=-1), np.abs(relative[..., 0]))


def xyzw_from_wxyz(xi: ArrayLike) -> Array:
    """Reorder scalar-first (wxyz, qverify and Drake) to scalar-last (xyzw, SciPy's default)."""
    xi = check_vectors(xi, 4, "xi")
    return np.concatenate([xi[..., 1:], xi[..., :1]], axis=-1)


def wxyz_from_xyzw(q: ArrayLike) -> Array:
    """Reorder scalar-last (xyzw, SciPy's default) to scalar-first (wxyz, qverify and Drake)."""
    q = check_vectors(q, 4, "q")
    return np.concatenate([q[..., 3:], q[..., :3]], axis=-1)


def quaternion_from_rpy(rpy: ArrayLike) -> Array:
    """Unit quaternion (wxyz) of URDF roll-pitch-yaw angles: ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
    rpy = check_vectors(rpy, 3, "rpy")
    half = 0.5 * rpy
    cr, sr = np.cos(half[..., 0]), np.sin(half[..., 0])
    cp, sp = np.cos(half[..., 1]), np.sin(half[..., 1])
    cy, sy = np.cos(half[..., 2]), np.sin(half[..., 2])
    return np.stack(
        [
            cy * cp * cr + sy * sp * sr,
            cy * cp * sr - sy * sp * cr,
            cy * sp * cr + sy * cp * sr,
            sy * cp * cr - cy * sp * sr,
        ],
        axis=-1,
    )


def rpy_from_quaternion(xi: ArrayLike) -> Array:
    """URDF roll-pitch-yaw (rad) of a unit quaternion (wxyz); pitch in [-π/2, π/2]."""
    r = _matrix(check_unit_quaternions(xi, "xi"))
    pitch = np.arcsin(np.clip(-r[..., 2, 0], -1.0, 1.0))
    gimbal = np.abs(r[..., 2, 0]) > 1.0 - 1e-12
    roll = np.where(gimbal, 0.0, np.arctan2(r[..., 2, 1], r[..., 2, 2]))
    yaw = np.where(
        gimbal,
        np.arctan2(-r[..., 0, 1], r[..., 1, 1]),
        np.arctan2(r[..., 1, 0], r[..., 0, 0]),
    )
    return np.stack([roll, pitch, yaw], axis=-1)


__all__ += ["quaternion_from_rpy", "rpy_from_quaternion"]
