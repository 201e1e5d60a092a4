"""Compiled inverse dynamics of a serial chain: the recursive Newton–Euler algorithm (RNEA) for
``tau = M(q) q_ddot + C(q, q_dot) q_dot + g(q)``, Eq. (38) of Campa & Camarillo (2008).

The torque the inverse-dynamics laws (52) and (60) command, and so the torque a full-arm run
under ideal inverse dynamics needs (:mod:`qverify.kernels.integrate`), for joint and torque
limit monitoring. O(n) per call, no allocation in :func:`inverse_dynamics_into`.

CONVENTIONS (those of :mod:`qverify.kernels.kinematics`):

* Quaternions are scalar first (wxyz). Everything is expressed in the base frame.
* A chain is given as arrays: joint origins ``op`` (n, 3), ``oq`` (n, 4) in the parent link
  frame, unit axes ``axes`` (n, 3) in the joint frame, ``revolute`` (n,) (False: prismatic),
  as :func:`~qverify.kernels.kinematics.compiled_chain` extracts them; and its inertial data
  as :func:`dynamics_pack` extracts it: ``mass`` (n,), centre of mass ``com`` (n, 3) and
  rotational inertia about it ``inertia`` (n, 3, 3), both in the link frame ``L_i``
  (:class:`~qverify.kinematics.LinkInertia`), the reflected rotor inertia ``reflected`` (n,)
  and ``gravity`` (3,) (base frame, m/s^2).

The model is the one :func:`qverify.systems.plant.add_arm_to_plant` gives Drake: a link
without mass becomes Drake's negligible body (1e-9 kg), the tool carries no mass, and the
rotor inertia ``rotor_inertia * gear_ratio**2`` of a joint with a rotor is added to ``M``'s
diagonal only (Drake's reflected inertia: no gyroscopic rotor terms). The reference is Drake
(``CalcInverseDynamics``, ``CalcMassMatrix``); ``tests/test_dynamics_kernel.py`` holds the
kernel to it and to Pinocchio's ``rnea``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from qverify.errors import ShapeError
from qverify.kernels.kinematics import _qmul, _qrot, compiled_chain
from qverify.kinematics import SerialChain

__all__ = [
    "CompiledDynamics",
    "compiled_dynamics",
    "dynamics_pack",
    "dynamics_scratch",
    "inverse_dynamics",
    "inverse_dynamics_into",
    "mass_matrix",
]

# The mass systems/plant.py gives Drake for a massless link (Drake needs a valid inertia).
NEGLIGIBLE_MASS = 1e-9

# Rows of the (5, n, 3) per-link scratch of :func:`inverse_dynamics_into`.
_ORIGIN, _AXIS, _COM, _FORCE, _MOMENT = range(5)


# --------------------------------------------------------------------------- the recursion
@njit(cache=True, error_model="numpy")
def _rnea_into(
    q, q_dot, q_ddot, op, oq, axes, revolute, mass, com, inertia, reflected, gravity, links,
    tau,
):  # fmt: skip
    """``tau = M(q) q_ddot + C(q, q_dot) q_dot + g(q)`` (38) by Newton–Euler, written in ``tau``.

    Forward pass, link ``i`` after link ``i - 1`` (origin ``p``, angular velocity ``w`` and
    acceleration ``w'``, origin acceleration ``a``; the base starts at ``a = -gravity``, which
    puts gravity into every link's inertial force): with ``s`` the displacement from the
    previous link origin to this one (``u q`` of a slider included),

    * revolute: ``w_i = w + u q_dot``, ``w_i' = w' + w × u q_dot + u q_ddot``,
      ``a_i = a + w' × s + w × (w × s)``;
    * prismatic: ``w_i = w``, ``w_i' = w'``,
      ``a_i = a + w' × s + w × (w × s) + 2 w × u q_dot + u q_ddot``;

    then the COM offset ``c = R_i com_i`` has ``a_c = a_i + w_i' × c + w_i × (w_i × c)``, the
    link's force is ``F = m a_c`` and its moment about the COM
    ``N = R_i (I w_L' + w_L × I w_L)`` with ``w_L = R_i^T w_i`` (Euler's equation in the link
    frame, where ``I`` is constant). Backward pass: ``f_i = F_i + f_{i+1}``, the moment about
    the link origin ``n_i = N_i + c_i × F_i + n_{i+1} + (p_{i+1} - p_i) × f_{i+1}``, and
    ``tau_i = u_i · n_i`` (revolute: the origin is on the axis) or ``u_i · f_i`` (prismatic),
    plus ``reflected_i q_ddot_i``. ``links`` (5, n, 3) is scratch.
    """
    n = axes.shape[0]
    px = py = pz = 0.0
    w, x, y, z = 1.0, 0.0, 0.0, 0.0
    wx = wy = wz = 0.0  # angular velocity of the current link
    bx = by = bz = 0.0  # its angular acceleration
    ax, ay, az = -gravity[0], -gravity[1], -gravity[2]  # acceleration of its origin
    for i in range(n):
        sx, sy, sz = _qrot(w, x, y, z, op[i, 0], op[i, 1], op[i, 2])
        w, x, y, z = _qmul(w, x, y, z, oq[i, 0], oq[i, 1], oq[i, 2], oq[i, 3])
        ux, uy, uz = _qrot(w, x, y, z, axes[i, 0], axes[i, 1], axes[i, 2])
        qi, rate, acc = q[i], q_dot[i], q_ddot[i]
        if not revolute[i]:
            sx += ux * qi
            sy += uy * qi
            sz += uz * qi
        # Acceleration of the new origin as a point of the previous link.
        cx = wy * sz - wz * sy
        cy = wz * sx - wx * sz
        cz = wx * sy - wy * sx
        ax += by * sz - bz * sy + wy * cz - wz * cy
        ay += bz * sx - bx * sz + wz * cx - wx * cz
        az += bx * sy - by * sx + wx * cy - wy * cx
        px += sx
        py += sy
        pz += sz
        # w × u, the rate at which the previous link turns the axis.
        tx = wy * uz - wz * uy
        ty = wz * ux - wx * uz
        tz = wx * uy - wy * ux
        if revolute[i]:
            half = 0.5 * qi
            sine = np.sin(half)
            w, x, y, z = _qmul(
                w, x, y, z, np.cos(half), sine * axes[i, 0], sine * axes[i, 1], sine * axes[i, 2]
            )
            bx += tx * rate + ux * acc
            by += ty * rate + uy * acc
            bz += tz * rate + uz * acc
            wx += ux * rate
            wy += uy * rate
            wz += uz * rate
        else:
            ax += 2.0 * tx * rate + ux * acc
            ay += 2.0 * ty * rate + uy * acc
            az += 2.0 * tz * rate + uz * acc
        # Centre of mass and its acceleration.
        gx, gy, gz = _qrot(w, x, y, z, com[i, 0], com[i, 1], com[i, 2])
        cx = wy * gz - wz * gy
        cy = wz * gx - wx * gz
        cz = wx * gy - wy * gx
        m = mass[i]
        links[_FORCE, i, 0] = m * (ax + by * gz - bz * gy + wy * cz - wz * cy)
        links[_FORCE, i, 1] = m * (ay + bz * gx - bx * gz + wz * cx - wx * cz)
        links[_FORCE, i, 2] = m * (az + bx * gy - by * gx + wx * cy - wy * cx)
        # Euler's equation in the link frame, rotated back to the base frame.
        lx, ly, lz = _qrot(w, -x, -y, -z, wx, wy, wz)
        dx, dy, dz = _qrot(w, -x, -y, -z, bx, by, bz)
        hx = inertia[i, 0, 0] * lx + inertia[i, 0, 1] * ly + inertia[i, 0, 2] * lz
        hy = inertia[i, 1, 0] * lx + inertia[i, 1, 1] * ly + inertia[i, 1, 2] * lz
        hz = inertia[i, 2, 0] * lx + inertia[i, 2, 1] * ly + inertia[i, 2, 2] * lz
        nx = inertia[i, 0, 0] * dx + inertia[i, 0, 1] * dy + inertia[i, 0, 2] * dz
        ny = inertia[i, 1, 0] * dx + inertia[i, 1, 1] * dy + inertia[i, 1, 2] * dz
        nz = inertia[i, 2, 0] * dx + inertia[i, 2, 1] * dy + inertia[i, 2, 2] * dz
        nx += ly * hz - lz * hy
        ny += lz * hx - lx * hz
        nz += lx * hy - ly * hx
        nx, ny, nz = _qrot(w, x, y, z, nx, ny, nz)
        links[_MOMENT, i, 0] = nx
        links[_MOMENT, i, 1] = ny
        links[_MOMENT, i, 2] = nz
        links[_ORIGIN, i, 0] = px
        links[_ORIGIN, i, 1] = py
        links[_ORIGIN, i, 2] = pz
        links[_AXIS, i, 0] = ux
        links[_AXIS, i, 1] = uy
        links[_AXIS, i, 2] = uz
        links[_COM, i, 0] = gx
        links[_COM, i, 1] = gy
        links[_COM, i, 2] = gz
    fx = fy = fz = 0.0  # force the outboard links exert, through joint i + 1
    mx = my = mz = 0.0  # their moment about the origin of link i + 1
    for i in range(n - 1, -1, -1):
        if i < n - 1:
            dx = links[_ORIGIN, i + 1, 0] - links[_ORIGIN, i, 0]
            dy = links[_ORIGIN, i + 1, 1] - links[_ORIGIN, i, 1]
            dz = links[_ORIGIN, i + 1, 2] - links[_ORIGIN, i, 2]
            mx += dy * fz - dz * fy
            my += dz * fx - dx * fz
            mz += dx * fy - dy * fx
        gx, gy, gz = links[_COM, i, 0], links[_COM, i, 1], links[_COM, i, 2]
        kx, ky, kz = links[_FORCE, i, 0], links[_FORCE, i, 1], links[_FORCE, i, 2]
        mx += links[_MOMENT, i, 0] + gy * kz - gz * ky
        my += links[_MOMENT, i, 1] + gz * kx - gx * kz
        mz += links[_MOMENT, i, 2] + gx * ky - gy * kx
        fx += kx
        fy += ky
        fz += kz
        ux, uy, uz = links[_AXIS, i, 0], links[_AXIS, i, 1], links[_AXIS, i, 2]
        if revolute[i]:
            tau[i] = ux * mx + uy * my + uz * mz
        else:
            tau[i] = ux * fx + uy * fy + uz * fz
        tau[i] += reflected[i] * q_ddot[i]


# ------------------------------------------------------------------ kernels called from Python
@njit(cache=True, error_model="numpy")
def inverse_dynamics_into(
    q, q_dot, q_ddot, op, oq, axes, revolute, mass, com, inertia, reflected, gravity, links,
    tau,
):  # fmt: skip
    """Allocation-free inverse dynamics (38): writes ``tau`` (n,) for ``(q, q_dot, q_ddot)``;
    ``links`` (5, n, 3) is scratch (:func:`dynamics_scratch`). See :func:`_rnea_into`."""
    _rnea_into(
        q, q_dot, q_ddot, op, oq, axes, revolute, mass, com, inertia, reflected, gravity,
        links, tau,
    )  # fmt: skip


@njit(cache=True, error_model="numpy")
def inverse_dynamics(q, q_dot, q_ddot, op, oq, axes, revolute, mass, com, inertia, reflected,
                     gravity):  # fmt: skip
    """``tau = M(q) q_ddot + C(q, q_dot) q_dot + g(q)`` (38), shape (n,)."""
    n = axes.shape[0]
    tau = np.empty(n)
    _rnea_into(
        q, q_dot, q_ddot, op, oq, axes, revolute, mass, com, inertia, reflected, gravity,
        np.empty((5, n, 3)), tau,
    )  # fmt: skip
    return tau


@njit(cache=True, error_model="numpy")
def mass_matrix(q, op, oq, axes, revolute, mass, com, inertia, reflected):
    """``M(q)`` of (38), shape (n, n): column ``j`` is the torque of ``q_ddot = e_j`` at rest
    without gravity (n Newton–Euler passes), reflected rotor inertia on the diagonal."""
    n = axes.shape[0]
    out = np.empty((n, n))
    links = np.empty((5, n, 3))
    rest = np.zeros(n)
    unit = np.zeros(n)
    column = np.empty(n)
    no_gravity = np.zeros(3)
    for j in range(n):
        unit[j] = 1.0
        _rnea_into(
            q, rest, unit, op, oq, axes, revolute, mass, com, inertia, reflected, no_gravity,
            links, column,
        )  # fmt: skip
        unit[j] = 0.0
        for i in range(n):
            out[i, j] = column[i]
    return out


# ----------------------------------------------------------------------------- adapter
def dynamics_scratch(dof: int) -> np.ndarray:
    """The (5, n, 3) scratch :func:`inverse_dynamics_into` writes per-link data into."""
    return np.empty((5, dof, 3))


def dynamics_pack(chain: SerialChain, *, reflected_inertia: bool = True) -> tuple:
    """The chain's constant inertial arrays, extracted once, as Drake gets them from
    :func:`qverify.systems.plant.add_arm_to_plant`: ``(mass (n,), com (n, 3), inertia
    (n, 3, 3), reflected (n,), gravity (3,))``. ``reflected_inertia=False`` drops the rotor
    inertia, as ``make_arm_plant(chain, reflected_inertia=False)`` does."""
    n = chain.dof
    mass = np.empty(n)
    com = np.zeros((n, 3))
    inertia = np.empty((n, 3, 3))
    reflected = np.zeros(n)
    for i, joint in enumerate(chain.joints):
        link = joint.inertia
        if link is None:
            mass[i], inertia[i] = NEGLIGIBLE_MASS, NEGLIGIBLE_MASS * np.eye(3)
        else:
            mass[i] = link.mass if link.mass > 0.0 else NEGLIGIBLE_MASS
            com[i], inertia[i] = link.com, link.inertia
        if reflected_inertia and joint.rotor_inertia > 0.0:
            reflected[i] = joint.reflected_inertia
    gravity = np.ascontiguousarray(chain.gravity, dtype=np.float64).reshape(3)
    return mass, com, inertia, reflected, gravity


@dataclass(frozen=True)
class CompiledDynamics:
    """A chain's kinematic and inertial arrays in the kernels' argument order.

    ``arrays`` is ``(op, oq, axes, revolute, mass, com, inertia, reflected, gravity)``; pass
    it as ``inverse_dynamics(q, q_dot, q_ddot, *dynamics.arrays)``.
    """

    name: str
    dof: int
    arrays: tuple
    source: SerialChain

    def _check(self, value, name: str) -> np.ndarray:
        value = np.ascontiguousarray(value, dtype=np.float64)
        if value.shape != (self.dof,):
            raise ShapeError(f"{name}: expected shape ({self.dof},), found {value.shape}")
        return value

    def inverse_dynamics(self, q, q_dot, q_ddot) -> np.ndarray:
        """``tau = M(q) q_ddot + C(q, q_dot) q_dot + g(q)`` (38), shape (n,)."""
        return inverse_dynamics(
            self._check(q, "q"), self._check(q_dot, "q_dot"), self._check(q_ddot, "q_ddot"),
            *self.arrays,
        )  # fmt: skip

    def mass_matrix(self, q) -> np.ndarray:
        """``M(q)`` (n, n) of (38), reflected rotor inertia included."""
        return mass_matrix(self._check(q, "q"), *self.arrays[:8])


def compiled_dynamics(chain: SerialChain, *, reflected_inertia: bool = True) -> CompiledDynamics:
    """The arrays the dynamics kernels take, extracted once from ``chain``."""
    kinematic = compiled_chain(chain).arrays[:4]
    inertial = dynamics_pack(chain, reflected_inertia=reflected_inertia)
    return CompiledDynamics(chain.name, chain.dof, kinematic + inertial, chain)
