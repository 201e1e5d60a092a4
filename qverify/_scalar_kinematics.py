"""Single-configuration kinematics in plain Python floats: the controllers' hot path.

For one configuration, numpy's per-call overhead dwarfs the arithmetic of a 6-joint chain,
so this module repeats the quaternion chain of :mod:`qverify.kinematics` on floats. The
vectorised and scalar paths are tested against each other. Quaternions are wxyz tuples.
"""

from __future__ import annotations

from math import cos, sin

import numpy as np

Vec = tuple[float, float, float]
Quat = tuple[float, float, float, float]


def qmul(a: Quat, b: Quat) -> Quat:
    """Quaternion product (Eq. (1)), wxyz."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + bw * ax + ay * bz - az * by,
        aw * by + bw * ay + az * bx - ax * bz,
        aw * bz + bw * az + ax * by - ay * bx,
    )


def qrot(q: Quat, v: Vec) -> Vec:
    """``R(q) v`` (Eq. (16)) as ``v + eta t + eps × t`` with ``t = 2 eps × v``."""
    w, x, y, z = q
    vx, vy, vz = v
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (
        vx + w * tx + y * tz - z * ty,
        vy + w * ty + z * tx - x * tz,
        vz + w * tz + x * ty - y * tx,
    )


def cross(a: Vec, b: Vec) -> Vec:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


class ScalarChain:
    """Float copies of a chain's constant data, prepared once."""

    def __init__(self, origin_positions, origin_quaternions, axes, revolute, tool_p, tool_q):
        self.origin_positions = [tuple(map(float, p)) for p in origin_positions]
        self.origin_quaternions = [tuple(map(float, x)) for x in origin_quaternions]
        self.axes = [tuple(map(float, a)) for a in axes]
        self.revolute = [bool(r) for r in revolute]
        self.tool_position = tuple(map(float, tool_p))
        self.tool_quaternion = tuple(map(float, tool_q))
        self.dof = len(self.axes)

    def poses(self, q, count: int):
        """Joint origins, world axes, and the pose after ``count`` joints (+ tool if n+1)."""
        p: Vec = (0.0, 0.0, 0.0)
        xi: Quat = (1.0, 0.0, 0.0, 0.0)
        origins: list[Vec] = []
        axes: list[Vec] = []
        for i in range(min(count, self.dof)):
            o = qrot(xi, self.origin_positions[i])
            p = (p[0] + o[0], p[1] + o[1], p[2] + o[2])
            xi = qmul(xi, self.origin_quaternions[i])
            u = qrot(xi, self.axes[i])
            origins.append(p)
            axes.append(u)
            qi = float(q[i])
            if self.revolute[i]:
                half = 0.5 * qi
                s = sin(half)
                a = self.axes[i]
                xi = qmul(xi, (cos(half), s * a[0], s * a[1], s * a[2]))
            else:
                p = (p[0] + u[0] * qi, p[1] + u[1] * qi, p[2] + u[2] * qi)
        if count > self.dof:
            o = qrot(xi, self.tool_position)
            p = (p[0] + o[0], p[1] + o[1], p[2] + o[2])
            xi = qmul(xi, self.tool_quaternion)
        return origins, axes, p, xi

    def kinematics(self, q, q_dot, count: int, with_derivative: bool):
        """Position, quaternion, ``J`` (6×n array) and, if asked, ``J_dot`` (6×n).

        ``J_dot`` comes from one forward recursion of link angular and linear velocities
        (O(n)): the axis of joint ``i`` turns with the link before it, ``u_i' = w_{i-1} × u_i``,
        and its origin moves with that link's velocity field.
        """
        origins, axes, p, xi = self.poses(q, count)
        n = self.dof
        moving = len(origins)
        revolute = self.revolute
        px, py, pz = p
        rows = [[0.0] * n for _ in range(6)]
        for i in range(moving):
            ux, uy, uz = axes[i]
            if revolute[i]:
                ox, oy, oz = origins[i]
                rx, ry, rz = px - ox, py - oy, pz - oz
                rows[0][i] = uy * rz - uz * ry
                rows[1][i] = uz * rx - ux * rz
                rows[2][i] = ux * ry - uy * rx
                rows[3][i], rows[4][i], rows[5][i] = ux, uy, uz
            else:
                rows[0][i], rows[1][i], rows[2][i] = ux, uy, uz
        jac = np.array(rows)
        if not with_derivative:
            return p, xi, jac, None
        rates = [float(q_dot[i]) for i in range(moving)]
        # End-point velocity p' = J_p q_dot.
        vx = sum(rows[0][i] * rates[i] for i in range(moving))
        vy = sum(rows[1][i] * rates[i] for i in range(moving))
        vz = sum(rows[2][i] * rates[i] for i in range(moving))
        dots = [[0.0] * n for _ in range(6)]
        wx = wy = wz = 0.0  # angular velocity of the link carrying joint i's axis
        # Velocity of the current joint origin, propagated link by link.
        ax = ay = az = 0.0
        previous = (0.0, 0.0, 0.0)
        for i in range(moving):
            ox, oy, oz = origins[i]
            # o_i is fixed in the link before joint i: v(o_i) = v(prev point) + w × (o_i - prev).
            dx, dy, dz = ox - previous[0], oy - previous[1], oz - previous[2]
            ax += wy * dz - wz * dy
            ay += wz * dx - wx * dz
            az += wx * dy - wy * dx
            ux, uy, uz = axes[i]
            udx, udy, udz = wy * uz - wz * uy, wz * ux - wx * uz, wx * uy - wy * ux
            r = rates[i]
            if revolute[i]:
                lx, ly, lz = px - ox, py - oy, pz - oz
                mx, my, mz = vx - ax, vy - ay, vz - az
                dots[0][i] = udy * lz - udz * ly + uy * mz - uz * my
                dots[1][i] = udz * lx - udx * lz + uz * mx - ux * mz
                dots[2][i] = udx * ly - udy * lx + ux * my - uy * mx
                dots[3][i], dots[4][i], dots[5][i] = udx, udy, udz
                wx, wy, wz = wx + ux * r, wy + uy * r, wz + uz * r
                previous = (ox, oy, oz)
            else:
                dots[0][i], dots[1][i], dots[2][i] = udx, udy, udz
                # The slider's origin is o_i + u_i q_i, moving at v(o_i) + u_i' q_i + u_i q_i'.
                qi = float(q[i])
                ax += udx * qi + ux * r
                ay += udy * qi + uy * r
                az += udz * qi + uz * r
                previous = (ox + ux * qi, oy + uy * qi, oz + uz * qi)
        return p, xi, jac, np.array(dots)
