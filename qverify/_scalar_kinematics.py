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
        """Position, quaternion, ``J`` (6×n array) and, if asked, ``J_dot`` (6×n)."""
        origins, axes, p, xi = self.poses(q, count)
        n = self.dof
        moving = len(origins)
        jac = np.zeros((6, n))
        columns = []
        for i in range(moving):
            u = axes[i]
            if self.revolute[i]:
                o = origins[i]
                lin = cross(u, (p[0] - o[0], p[1] - o[1], p[2] - o[2]))
                columns.append((lin, u))
            else:
                columns.append((u, (0.0, 0.0, 0.0)))
        for i, (lin, ang) in enumerate(columns):
            jac[0, i], jac[1, i], jac[2, i] = lin
            jac[3, i], jac[4, i], jac[5, i] = ang
        if not with_derivative:
            return p, xi, jac, None
        rates = [float(q_dot[i]) for i in range(moving)]
        jac_dot = np.zeros((6, n))
        # Angular velocity before joint i and velocity of each joint origin.
        omega = (0.0, 0.0, 0.0)
        origin_velocity: list[Vec] = []
        point_velocity = [0.0, 0.0, 0.0]
        for i in range(moving):
            lin, ang = columns[i]
            r = rates[i]
            point_velocity[0] += lin[0] * r
            point_velocity[1] += lin[1] * r
            point_velocity[2] += lin[2] * r
        for i in range(moving):
            o = origins[i]
            v = [0.0, 0.0, 0.0]
            for j in range(i):
                r = rates[j]
                if self.revolute[j]:
                    oj = origins[j]
                    c = cross(axes[j], (o[0] - oj[0], o[1] - oj[1], o[2] - oj[2]))
                else:
                    c = axes[j]
                v[0] += c[0] * r
                v[1] += c[1] * r
                v[2] += c[2] * r
            origin_velocity.append((v[0], v[1], v[2]))
        for i in range(moving):
            u = axes[i]
            u_dot = cross(omega, u)
            if self.revolute[i]:
                o = origins[i]
                vo = origin_velocity[i]
                a = cross(u_dot, (p[0] - o[0], p[1] - o[1], p[2] - o[2]))
                b = cross(
                    u,
                    (
                        point_velocity[0] - vo[0],
                        point_velocity[1] - vo[1],
                        point_velocity[2] - vo[2],
                    ),
                )
                jac_dot[0, i], jac_dot[1, i], jac_dot[2, i] = a[0] + b[0], a[1] + b[1], a[2] + b[2]
                jac_dot[3, i], jac_dot[4, i], jac_dot[5, i] = u_dot
                r = rates[i]
                omega = (omega[0] + u[0] * r, omega[1] + u[1] * r, omega[2] + u[2] * r)
            else:
                jac_dot[0, i], jac_dot[1, i], jac_dot[2, i] = u_dot
        return p, xi, jac, jac_dot
