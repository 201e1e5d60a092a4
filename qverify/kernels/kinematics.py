"""Compiled kinematics of a serial chain by unit quaternions (Section 3 of Campa & Camarillo
(2008)): continuous-lift forward kinematics, the geometric Jacobian and its exact derivative.

CONVENTIONS (those of :mod:`qverify.kinematics`, which is the readable reference):

* Quaternions are scalar first (wxyz), shape (..., 4).
* ``J = [J_p; J_o]`` (Eq. (27)), paper row order ``[v; w]``, base frame, shape (6, n).
* A chain is given as arrays: joint origin positions (n, 3) and quaternions (n, 4) in the
  parent link frame, unit joint axes (n, 3) in the joint frame, a revolute mask (n,) (False:
  prismatic), and the fixed tool transform: position (3,) and quaternion (4,). Joint ``i``
  moves by ``[cos(q_i/2), sin(q_i/2) u_i]`` (revolute) or ``q_i u_i`` (prismatic).
  :func:`compiled_chain` extracts these once from a :class:`~qverify.kinematics.SerialChain`.
* ``count`` selects the frame, as :meth:`SerialChain.frame_index` numbers them: ``i`` for link
  frame ``L_i`` (1..n) and ``n + 1`` for the tool. Joints beyond the frame give zero columns.

The orientation ``xi(q) = Π_i (xi_origin_i ⊗ [cos(q_i/2), sin(q_i/2) u_i])`` is built from
half-angle products, so it is smooth in ``q`` (the continuous lift): it never comes from a
rotation matrix. ``J_dot(q, q_dot)`` is exact, from one O(n) forward recursion of link
angular and linear velocities (see :meth:`ScalarChain.kinematics`), never finite differences.

The kernels mirror :class:`qverify._scalar_kinematics.ScalarChain` operation for operation;
``tests/test_kernels.py`` holds them to it and to :meth:`SerialChain.jacobian_and_derivative`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from qverify.errors import ShapeError, UnknownFrameError
from qverify.kernels import signals_held
from qverify.kinematics import SerialChain

__all__ = [
    "CompiledChain",
    "compiled_chain",
    "forward_kinematics",
    "forward_kinematics_batch",
    "frame_kinematics",
    "jacobian",
    "jacobian_into",
    "kinematics",
    "kinematics_into",
]


# --------------------------------------------------------------------------- scalar algebra
@njit(cache=True, error_model="numpy")
def _qmul(aw, ax, ay, az, bw, bx, by, bz):
    """Quaternion product (Eq. (1)), wxyz, on scalars."""
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + bw * ax + ay * bz - az * by,
        aw * by + bw * ay + az * bx - ax * bz,
        aw * bz + bw * az + ax * by - ay * bx,
    )


@njit(cache=True, error_model="numpy")
def _qrot(w, x, y, z, vx, vy, vz):
    """``R(xi) v`` (Eq. (16)) as ``v + eta t + eps × t`` with ``t = 2 eps × v``."""
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (
        vx + w * tx + y * tz - z * ty,
        vy + w * ty + z * tx - x * tz,
        vz + w * tz + x * ty - y * tx,
    )


# ------------------------------------------------------------------------- core recursions
@njit(cache=True, error_model="numpy")
def _poses_into(q, count, op, oq, axes, revolute, tp, tq, origins, axes_world, pose):
    """Joint origins and world axes (rows ``< moving``) and the pose of frame ``count``.

    Writes ``origins`` (n, 3), ``axes_world`` (n, 3) and ``pose`` (7,) = ``[p, xi]``; returns
    ``moving = min(count, n)``. Mirrors :meth:`ScalarChain.poses`.
    """
    n = axes.shape[0]
    moving = min(count, n)
    px = py = pz = 0.0
    w, x, y, z = 1.0, 0.0, 0.0, 0.0
    for i in range(moving):
        ox, oy, oz = _qrot(w, x, y, z, op[i, 0], op[i, 1], op[i, 2])
        px += ox
        py += oy
        pz += oz
        w, x, y, z = _qmul(w, x, y, z, oq[i, 0], oq[i, 1], oq[i, 2], oq[i, 3])
        ux, uy, uz = _qrot(w, x, y, z, axes[i, 0], axes[i, 1], axes[i, 2])
        origins[i, 0] = px
        origins[i, 1] = py
        origins[i, 2] = pz
        axes_world[i, 0] = ux
        axes_world[i, 1] = uy
        axes_world[i, 2] = uz
        qi = q[i]
        if revolute[i]:
            half = 0.5 * qi
            s = np.sin(half)
            w, x, y, z = _qmul(
                w, x, y, z, np.cos(half), s * axes[i, 0], s * axes[i, 1], s * axes[i, 2]
            )
        else:
            px += ux * qi
            py += uy * qi
            pz += uz * qi
    if count > n:
        ox, oy, oz = _qrot(w, x, y, z, tp[0], tp[1], tp[2])
        px += ox
        py += oy
        pz += oz
        w, x, y, z = _qmul(w, x, y, z, tq[0], tq[1], tq[2], tq[3])
    pose[0] = px
    pose[1] = py
    pose[2] = pz
    pose[3] = w
    pose[4] = x
    pose[5] = y
    pose[6] = z
    return moving


@njit(cache=True, error_model="numpy")
def _kinematics_into(
    q, q_dot, count, op, oq, axes, revolute, tp, tq, origins, axes_world, pose, jac, jac_dot,
    with_derivative,
):  # fmt: skip
    """Pose (7,), ``J`` (6, n) and, if ``with_derivative``, the exact ``J_dot`` (6, n).

    Mirrors :meth:`ScalarChain.kinematics`: column ``i`` of ``J`` is ``[u_i × (p - o_i); u_i]``
    (revolute) or ``[u_i; 0]`` (prismatic). For ``J_dot``, the axis of joint ``i`` turns
    with the link before it, ``u_i' = w_{i-1} × u_i``, and its origin moves with that link's
    velocity field: ``o_i' = o_prev' + w_{i-1} × (o_i - o_prev)``; then a revolute column
    differentiates to ``[u_i' × (p - o_i) + u_i × (p' - o_i'); u_i']`` with ``p' = J_p q_dot``.
    """
    n = axes.shape[0]
    moving = _poses_into(q, count, op, oq, axes, revolute, tp, tq, origins, axes_world, pose)
    px, py, pz = pose[0], pose[1], pose[2]
    for r in range(6):
        for i in range(n):
            jac[r, i] = 0.0
    for i in range(moving):
        ux, uy, uz = axes_world[i, 0], axes_world[i, 1], axes_world[i, 2]
        if revolute[i]:
            rx, ry, rz = px - origins[i, 0], py - origins[i, 1], pz - origins[i, 2]
            jac[0, i] = uy * rz - uz * ry
            jac[1, i] = uz * rx - ux * rz
            jac[2, i] = ux * ry - uy * rx
            jac[3, i] = ux
            jac[4, i] = uy
            jac[5, i] = uz
        else:
            jac[0, i] = ux
            jac[1, i] = uy
            jac[2, i] = uz
    if not with_derivative:
        return
    for r in range(6):
        for i in range(n):
            jac_dot[r, i] = 0.0
    # End-point velocity p' = J_p q_dot.
    vx = vy = vz = 0.0
    for i in range(moving):
        vx += jac[0, i] * q_dot[i]
        vy += jac[1, i] * q_dot[i]
        vz += jac[2, i] * q_dot[i]
    wx = wy = wz = 0.0  # angular velocity of the link carrying joint i's axis
    ax = ay = az = 0.0  # velocity of the current joint origin
    prev_x = prev_y = prev_z = 0.0
    for i in range(moving):
        ox, oy, oz = origins[i, 0], origins[i, 1], origins[i, 2]
        dx, dy, dz = ox - prev_x, oy - prev_y, oz - prev_z
        ax += wy * dz - wz * dy
        ay += wz * dx - wx * dz
        az += wx * dy - wy * dx
        ux, uy, uz = axes_world[i, 0], axes_world[i, 1], axes_world[i, 2]
        udx = wy * uz - wz * uy
        udy = wz * ux - wx * uz
        udz = wx * uy - wy * ux
        rate = q_dot[i]
        if revolute[i]:
            lx, ly, lz = px - ox, py - oy, pz - oz
            mx, my, mz = vx - ax, vy - ay, vz - az
            jac_dot[0, i] = udy * lz - udz * ly + uy * mz - uz * my
            jac_dot[1, i] = udz * lx - udx * lz + uz * mx - ux * mz
            jac_dot[2, i] = udx * ly - udy * lx + ux * my - uy * mx
            jac_dot[3, i] = udx
            jac_dot[4, i] = udy
            jac_dot[5, i] = udz
            wx += ux * rate
            wy += uy * rate
            wz += uz * rate
            prev_x, prev_y, prev_z = ox, oy, oz
        else:
            jac_dot[0, i] = udx
            jac_dot[1, i] = udy
            jac_dot[2, i] = udz
            # The slider's origin is o_i + u_i q_i, moving at v(o_i) + u_i' q_i + u_i q_i'.
            qi = q[i]
            ax += udx * qi + ux * rate
            ay += udy * qi + uy * rate
            az += udz * qi + uz * rate
            prev_x, prev_y, prev_z = ox + ux * qi, oy + uy * qi, oz + uz * qi


@njit(cache=True, error_model="numpy")
def _tool_pose(q, op, oq, axes, revolute, tp, tq):
    """``(px, py, pz, w, x, y, z)`` of the tool, without storing per-joint data."""
    n = axes.shape[0]
    px = py = pz = 0.0
    w, x, y, z = 1.0, 0.0, 0.0, 0.0
    for i in range(n):
        ox, oy, oz = _qrot(w, x, y, z, op[i, 0], op[i, 1], op[i, 2])
        px += ox
        py += oy
        pz += oz
        w, x, y, z = _qmul(w, x, y, z, oq[i, 0], oq[i, 1], oq[i, 2], oq[i, 3])
        qi = q[i]
        if revolute[i]:
            half = 0.5 * qi
            s = np.sin(half)
            w, x, y, z = _qmul(
                w, x, y, z, np.cos(half), s * axes[i, 0], s * axes[i, 1], s * axes[i, 2]
            )
        else:
            ux, uy, uz = _qrot(w, x, y, z, axes[i, 0], axes[i, 1], axes[i, 2])
            px += ux * qi
            py += uy * qi
            pz += uz * qi
    ox, oy, oz = _qrot(w, x, y, z, tp[0], tp[1], tp[2])
    w, x, y, z = _qmul(w, x, y, z, tq[0], tq[1], tq[2], tq[3])
    return px + ox, py + oy, pz + oz, w, x, y, z


# ------------------------------------------------------------------ kernels called from Python
@njit(cache=True, error_model="numpy")
def forward_kinematics(q, op, oq, axes, revolute, tp, tq):
    """Tool position (3,) and continuous-lift quaternion (4,) wxyz at one configuration."""
    px, py, pz, w, x, y, z = _tool_pose(q, op, oq, axes, revolute, tp, tq)
    p = np.empty(3)
    xi = np.empty(4)
    p[0], p[1], p[2] = px, py, pz
    xi[0], xi[1], xi[2], xi[3] = w, x, y, z
    return p, xi


@njit(cache=True, error_model="numpy")
def jacobian(q, op, oq, axes, revolute, tp, tq):
    """Tool position (3,), quaternion (4,) and ``J = [J_p; J_o]`` (6, n), Eq. (27)."""
    n = axes.shape[0]
    origins = np.empty((n, 3))
    axes_world = np.empty((n, 3))
    pose = np.empty(7)
    jac = np.empty((6, n))
    _kinematics_into(
        q, q, n + 1, op, oq, axes, revolute, tp, tq, origins, axes_world, pose, jac, jac, False
    )
    return pose[0:3], pose[3:7], jac


@njit(cache=True, error_model="numpy")
def frame_kinematics(q, q_dot, count, op, oq, axes, revolute, tp, tq):
    """Position, quaternion, ``J`` and exact ``J_dot(q, q_dot)`` of frame ``count``."""
    n = axes.shape[0]
    origins = np.empty((n, 3))
    axes_world = np.empty((n, 3))
    pose = np.empty(7)
    jac = np.empty((6, n))
    jac_dot = np.empty((6, n))
    _kinematics_into(
        q, q_dot, count, op, oq, axes, revolute, tp, tq, origins, axes_world, pose, jac,
        jac_dot, True,
    )  # fmt: skip
    return pose[0:3], pose[3:7], jac, jac_dot


@njit(cache=True, error_model="numpy")
def kinematics(q, q_dot, op, oq, axes, revolute, tp, tq):
    """Tool position (3,), quaternion (4,), ``J`` (6, n) and exact ``J_dot(q, q_dot)`` (6, n)."""
    return frame_kinematics(q, q_dot, axes.shape[0] + 1, op, oq, axes, revolute, tp, tq)


@njit(cache=True, error_model="numpy")
def kinematics_into(q, q_dot, op, oq, axes, revolute, tp, tq, frames, pose, jac, jac_dot):
    """Allocation-free :func:`kinematics` for callers that keep buffers (a LeafSystem, a
    benchmark): writes ``pose`` (7,) = ``[p, xi]``, ``jac`` and ``jac_dot`` (6, n); ``frames``
    (2, n, 3) is scratch."""
    _kinematics_into(
        q, q_dot, axes.shape[0] + 1, op, oq, axes, revolute, tp, tq, frames[0], frames[1], pose,
        jac, jac_dot, True,
    )  # fmt: skip


@njit(cache=True, error_model="numpy")
def jacobian_into(q, op, oq, axes, revolute, tp, tq, frames, pose, jac):
    """Allocation-free :func:`jacobian`: writes ``pose`` (7,) and ``jac`` (6, n)."""
    _kinematics_into(
        q, q, axes.shape[0] + 1, op, oq, axes, revolute, tp, tq, frames[0], frames[1], pose,
        jac, jac, False,
    )  # fmt: skip


@njit(cache=True, parallel=True, error_model="numpy")
def forward_kinematics_batch(q, op, oq, axes, revolute, tp, tq):
    """Tool positions (B, 3) and continuous-lift quaternions (B, 4) of configurations (B, n),
    parallel over ``B``."""
    batch = q.shape[0]
    positions = np.empty((batch, 3))
    quaternions = np.empty((batch, 4))
    for b in prange(batch):
        px, py, pz, w, x, y, z = _tool_pose(q[b], op, oq, axes, revolute, tp, tq)
        positions[b, 0] = px
        positions[b, 1] = py
        positions[b, 2] = pz
        quaternions[b, 0] = w
        quaternions[b, 1] = x
        quaternions[b, 2] = y
        quaternions[b, 3] = z
    return positions, quaternions


# ----------------------------------------------------------------------------- adapter
@dataclass(frozen=True)
class CompiledChain:
    """A chain's constant data as contiguous arrays, in the kernels' argument order.

    ``arrays`` is ``(origin_positions (n,3), origin_quaternions (n,4) wxyz, axes (n,3),
    revolute (n,) bool, tool_position (3,), tool_quaternion (4,) wxyz)``; pass it as
    ``kernel(q, *chain.arrays)``. The methods below do exactly that for the tool frame.
    """

    name: str
    dof: int
    arrays: tuple
    source: SerialChain

    def _check(self, q, name: str) -> np.ndarray:
        q = np.ascontiguousarray(q, dtype=np.float64)
        if q.shape[-1:] != (self.dof,):
            raise ShapeError(f"{name}: expected shape (..., {self.dof}), found {q.shape}")
        return q

    def forward_kinematics(self, q):
        """Tool position (3,) and quaternion (4,) wxyz; see :func:`forward_kinematics`."""
        return forward_kinematics(self._check(q, "q"), *self.arrays)

    def jacobian(self, q):
        """Tool position, quaternion and ``J`` (6, n); see :func:`jacobian`."""
        return jacobian(self._check(q, "q"), *self.arrays)

    def kinematics(self, q, q_dot, frame: str | None = None):
        """Position, quaternion, ``J`` and ``J_dot(q, q_dot)`` of ``frame`` (default: tool)."""
        count = self.source.frame_index(frame)
        if count == 0:
            raise UnknownFrameError("kinematics: the base frame does not move")
        return frame_kinematics(
            self._check(q, "q"), self._check(q_dot, "q_dot"), count, *self.arrays
        )

    def forward_kinematics_batch(self, q):
        """Tool positions (B, 3) and quaternions (B, 4) of configurations (B, n)."""
        q = self._check(q, "q")
        if q.ndim != 2:
            raise ShapeError(f"q: expected shape (B, {self.dof}), found {q.shape}")
        return forward_kinematics_batch(q, *self.arrays)


def compiled_chain(chain: SerialChain) -> CompiledChain:
    """The arrays the kernels take, extracted once from ``chain`` (contiguous copies)."""
    arrays = (
        np.ascontiguousarray(chain._origin_positions, dtype=np.float64),
        np.ascontiguousarray(chain._origin_quaternions, dtype=np.float64),
        np.ascontiguousarray(chain._axes, dtype=np.float64),
        np.ascontiguousarray(chain._revolute, dtype=np.bool_),
        np.ascontiguousarray(chain.tool_position, dtype=np.float64),
        np.ascontiguousarray(chain.tool_quaternion, dtype=np.float64),
    )
    return CompiledChain(chain.name, chain.dof, arrays, chain)

# Signals wait for these parallel kernels (see qverify.kernels.signals_held).
forward_kinematics_batch = signals_held(forward_kinematics_batch)
