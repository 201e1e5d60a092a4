"""A proved robustness margin of the certificates under a payload mismatch of the model.

The certificates of Section 5 of Campa & Camarillo (2008) assume exact inverse dynamics in
(52) and (60). Here the controller's model carries ``s`` times the plant's flange payload
(mass and rotational inertia, same centre of mass: ``SerialChain.with_payload_scale``), so
``M̂ - M = δ M_pay``, ``ĥ - h = δ h_pay`` with ``δ = s - 1``. Derivation in
``docs/model_error.md``; in brief:

* **The perturbation.** With ``τ = M̂ a + ĥ`` the plant accelerates as ``q̈ = a + d``,
  ``d = δ M⁻¹ J_payᵀ W``, where ``W`` is the wrench the payload needs for the acceleration
  the controller commands (``q̈ = a``):
  ``W = [m (a_c - g0); I_w α + ω × I_w ω]``. Through the tool Jacobian
  ``ẍ_cmd = J a + J̇ q̇`` (RMRC: ``u̇ + J Kv ṽ - J̇ ṽ``; RAC: the task acceleration of (60)),
  ``|d| <= |δ| [k_c (sqrt(1 + |r|²) |ẍ_cmd| + |r| |ω|² + |g0|)
  + k_o (λ_M(I) |ẍ_cmd| + ½ (λ_M(I) - λ_m(I)) |ω|²)]``, with ``r`` the centre of mass seen
  from the tool point and ``k_c >= m ||M⁻¹ J_cᵀ||``, ``k_o >= ||M⁻¹ J_oᵀ||`` proved from
  ``M ⪰ m J_cᵀ J_c + ρ I`` and ``M ⪰ λ_m(I) J_oᵀ J_o + ρ I`` (``ρ`` = the smallest reflected
  rotor inertia, ``Joint.reflected_inertia``).
* **The closed loops.** RMRC: (57) with ``ṽ' = -Kv ṽ - d``; RAC: (61), (62) with ``-J d``
  added to the task accelerations. The Lyapunov functions of :mod:`qverify.proofs.decay` then
  give ``V̇ <= -yᵀ (Q - |δ| Γ) y + |δ| D_0 h·y``: on a sublevel set ``{V <= c}`` that excludes
  E2, ``Q - |δ| Γ ⪰ γ P`` makes it input-to-state stable, ``sqrt(V)`` decays to
  ``W_∞ = |δ| D_0 η / γ``, and the set is invariant when ``W_∞² < c``.
* **Margin**: the largest ``|δ|`` for which some such set containing the envelope is
  invariant. **Ultimate bound**: ``|p̃|`` and the orientation angle on ``{V <= W_∞²}``,
  sharpened for the RMRC by the cascade of asymptotic gains (velocity loop, then (57)), and
  for the RAC by a local quadratic certificate of the orientation loop near E1, used from the
  envelope or entered from the global certificate's ultimate set.
* **Tightness (RMRC)**: the cascade is also run in the weighted coordinate ``S v~`` with
  ``S² = R + diag(c, 0)`` (every joint's reflected inertia, and a proved lower bound
  ``A_k(q) ⪰ diag(c)`` of the arm links' mass matrix: Fourier series and cells), when ``Kv``
  is diagonal; the ``Kv v~`` term of the payload's acceleration is kept exact
  (``J_c Kv v~``), and the limsup takes the inputs after the trajectory ends.

Every constant is proved over the joint box, under the assumptions every certificate already
makes (the motion stays within the joint position **and velocity** limits: ``|q̇|`` is bounded
by the velocity limits; ``J`` full rank). Where the arm has no rotor inertia, ``ρ`` is a
sampled estimate of ``λ_min(M)`` and nothing resting on it is a proved pass.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from qverify.proofs.decay import rac_orientation_rate_matrices, rmrc_rate_matrices
from qverify.proofs.full_rank import jacobian_lipschitz
from qverify.proofs.jacobian_bounds import certify_jacobian_bounds, chain_geometry_key
from qverify.proofs.roa import Envelope
from qverify.proofs.status import CheckResult, Status

from qverify import lti
from qverify.errors import ModelError, QverifyError
from qverify.gains import RacGains, RmrcGains, build_gains, smallest_eigenvalue
from qverify.kinematics import SerialChain
from qverify.quaternion import _matrix
from qverify.timelaw import make_time_law
from qverify.trajectory import Trajectory

__all__ = [
    "Ingredient",
    "PayloadBounds",
    "WeightedBounds",
    "ModelErrorMargin",
    "ModelErrorInputError",
    "mass_matrix",
    "payload_bounds",
    "payload_disturbance_bound",
    "prove_model_error_margin",
]

# A strict, scale-free re-check: λ_min(Q - γ P) >= RECHECK λ_max(Q) (numpy eigenvalues).
RECHECK = 1e-9
_COM_EVALUATIONS = 4_000_000  # branch-and-bound budget for sup ||J_c|| (proved either way)
_MASS_SAMPLES = 4000  # configurations for the estimate of λ_min(M) (no rotor inertia)
# Column splits of the weighted bounds: suffix sub-chains of at most this many joints get their
# own branch and bound (cost; any split gives a proved bound, the choice only affects tightness).
_SUFFIX_JOINTS = 4


class ModelErrorInputError(QverifyError, ValueError):
    """An argument of the model-error proof is out of range."""


@dataclass(frozen=True)
class Ingredient:
    """One constant of the proof: its value, whether it is proved, and how it was obtained."""

    name: str
    value: float
    proved: bool
    how: str
    premise: bool = False  # neither proved nor estimated: a premise the gate's rule resolves

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "value": self.value, "proved": self.proved, "how": self.how,
                "premise": self.premise}


# ------------------------------------------------------------------------ dynamics (numpy)
def _point_jacobian(chain: SerialChain, poses, link: int, point_w: np.ndarray) -> np.ndarray:
    """``[J_p; J_o]`` (..., 6, n) of a point fixed to link ``link`` (0-based), base frame."""
    axes = poses.joint_axes
    lever = point_w[..., None, :] - poses.joint_positions
    revolute = chain.revolute_mask[:, None]
    linear = np.where(revolute, np.cross(axes, lever), axes)
    angular = np.where(revolute, axes, 0.0)
    moving = (np.arange(chain.dof) <= link)[:, None]
    linear = np.where(moving, linear, 0.0)
    angular = np.where(moving, angular, 0.0)
    return np.concatenate([np.swapaxes(linear, -1, -2), np.swapaxes(angular, -1, -2)], axis=-2)


def mass_matrix(chain: SerialChain, q, *, links: str = "all") -> np.ndarray:
    """Joint-space inertia ``M(q)`` of (38), shape (..., n, n), by the sum over links
    ``Σ_i m_i J_ciᵀ J_ci + J_oiᵀ R_i I_i R_iᵀ J_oi`` plus ``diag(reflected rotor inertia)``.

    ``links="payload"`` gives the last link's term ``M_pay`` alone, ``"rest"`` everything else.
    """
    if links not in ("all", "payload", "rest"):
        raise ModelErrorInputError(
            f"links: expected 'all', 'payload' or 'rest', found {links!r}"
        )
    poses = chain.frame_poses(q)
    q = chain.check_q(q)
    out = np.zeros(q.shape[:-1] + (chain.dof, chain.dof))
    last = chain.dof - 1
    for i, joint in enumerate(chain.joints):
        body = joint.inertia
        if body is None or (links == "payload" and i != last) or (links == "rest" and i == last):
            continue
        rotation = _matrix(poses.link_quaternions[..., i, :])
        com_w = poses.link_positions[..., i, :] + np.einsum("...ij,j->...i", rotation, body.com)
        jac = _point_jacobian(chain, poses, i, com_w)
        j_c, j_o = jac[..., :3, :], jac[..., 3:, :]
        inertia_w = rotation @ body.inertia @ np.swapaxes(rotation, -1, -2)
        out = out + body.mass * np.swapaxes(j_c, -1, -2) @ j_c
        out = out + np.swapaxes(j_o, -1, -2) @ inertia_w @ j_o
    if links != "payload":
        out = out + np.diag([j.reflected_inertia for j in chain.joints])
    return out


def payload_gravity(chain: SerialChain, q) -> np.ndarray:
    """The payload's part of ``g(q)`` in (38): ``-m J_cᵀ g0``, shape (..., n)."""
    body = chain.joints[-1].inertia
    poses = chain.frame_poses(q)
    rotation = _matrix(poses.link_quaternions[..., -1, :])
    com_w = poses.link_positions[..., -1, :] + np.einsum("...ij,j->...i", rotation, body.com)
    j_c = _point_jacobian(chain, poses, chain.dof - 1, com_w)[..., :3, :]
    return -body.mass * np.einsum("...ji,j->...i", j_c, chain.gravity)


# ---------------------------------------------------------------------- payload bounds
@dataclass(frozen=True)
class WeightedBounds:
    """Constants of the disturbance in the weighted joint coordinates ``S v``, ``S = R^½``,
    ``R = diag(reflected rotor inertia)`` (``docs/model_error.md``, Section 2b), all proved:
    ``M ⪰ S² + m J_cᵀ J_c`` and ``M ⪰ S² + λ_m(I) J_oᵀ J_o`` (every link term PSD)."""

    weights: tuple[float, ...]  # s_j = sqrt(ρ_j)
    kjp: float  # >= sup ||J_p S⁻¹|| (0 when J_p ≡ 0)
    kjo: float  # >= sup ||J_o S⁻¹||
    kjc: float  # >= sup ||J_c S⁻¹||
    k_c: float  # >= m ||S M⁻¹ J_cᵀ||
    k_o: float  # >= ||S M⁻¹ J_oᵀ||
    acceleration_gain: float  # K1_S
    spin_gain: float  # K2_S
    inverse_weight: float  # 1 / min s_j: |v| <= |S v| / min s_j
    split: tuple[int, ...]  # the column groups' first joints in the ||J_c S⁻¹|| bound

    @property
    def kj(self) -> float:
        """``>= sup ||J S⁻¹||``: ``||[A; B]||² <= ||A||² + ||B||²``."""
        return math.hypot(self.kjp, self.kjo)


@dataclass(frozen=True)
class PayloadBounds:
    """Proved (or estimated) constants of the payload disturbance (module docstring)."""

    mass: float  # m, the plant's payload (kg)
    lever: float  # |r|: centre of mass from the tool point (m)
    inertia_max: float  # ||I|| (kg m^2): Λ(I) for a PSD inertia
    inertia_min: float  # λ_m(I), unclipped (the spin term uses (Λ(I) - λ_m(I)) / 2)
    gravity: float  # |g0|
    kjc: float  # sup ||J_c|| (centre of mass)
    kjp: float
    kjo: float
    lipschitz: float  # L: ||J̇(q, q̇)|| <= L |q̇|
    speed: float  # q̄ >= |q̇| (velocity limits)
    rho: float  # M ⪰ M_pay + ρ I (proved), or the sampled λ_min(M) (estimate)
    k_c: float  # >= m ||M⁻¹ J_cᵀ||
    k_o: float  # >= ||M⁻¹ J_oᵀ||
    ingredients: tuple[Ingredient, ...]
    weighted: WeightedBounds | None = None  # the S-weighted constants (rotor inertia on all)

    @property
    def acceleration_gain(self) -> float:
        """``K1``: the coefficient of ``|ẍ_cmd|`` in ``|d| / |δ|``."""
        return self.k_c * math.sqrt(1.0 + self.lever**2) + self.k_o * self.inertia_max

    @property
    def spin_gain(self) -> float:
        """``K2``: the coefficient of ``|ω|²``."""
        return self.k_c * self.lever + 0.5 * self.k_o * (self.inertia_max - self.inertia_min)

    @property
    def proved(self) -> bool:
        return all(i.proved or i.premise for i in self.ingredients)

    def as_dict(self) -> dict[str, Any]:
        return {i.name: i.value for i in self.ingredients} | {
            "k_c": self.k_c,
            "k_o": self.k_o,
            "acceleration_gain": self.acceleration_gain,
            "spin_gain": self.spin_gain,
        }


def _up(value: float) -> float:
    """``value`` rounded outward by a relative 1e-12 (round-off of the closed forms)."""
    return float(np.nextafter(value * (1.0 + 1e-12), np.inf)) if value > 0 else value


def _inertias_psd(chain: SerialChain) -> bool:
    """Every link has ``m >= 0`` and ``I ⪰ 0``: each link's term of ``M`` is PSD."""
    for joint in chain.joints:
        body = joint.inertia
        if body is not None and float(np.linalg.eigvalsh(body.inertia)[0]) < 0.0:
            return False
    return True


def payload_bounds(chain: SerialChain, samples: int = _MASS_SAMPLES) -> PayloadBounds:
    """The constants of :func:`payload_disturbance_bound` for ``chain`` (the plant) over its
    joint box. Raises :class:`ModelError` when the last link has no inertia."""
    body = chain.joints[-1].inertia
    if body is None or body.mass <= 0.0:
        raise ModelError(
            f"arm {chain.name!r}: expected a last link with a positive mass (the payload), "
            f"found {None if body is None else body.mass}"
        )
    ingredients: list[Ingredient] = []
    values = np.linalg.eigvalsh(body.inertia)
    lever = float(np.linalg.norm(body.com - chain.tool_position))
    tool = certify_jacobian_bounds(chain)
    kjp, kjo = tool.kJp.bound, tool.kJo.bound
    # sup ||J_c||: branch and bound at the centre of mass, or ||J_p|| + |r| ||J_o|| (both proved).
    com_chain = replace(
        chain, tool_position=body.com, tool_quaternion=np.array([1.0, 0.0, 0.0, 0.0]),
        named_poses=dict(chain.named_poses),
    )
    triangle = _up(kjp + lever * kjo)
    try:
        kjc_bnb = certify_jacobian_bounds(com_chain, max_evaluations=_COM_EVALUATIONS).kJp.bound
    except QverifyError:
        kjc_bnb = math.inf
    kjc = min(kjc_bnb, triangle)
    ingredients += [
        Ingredient("payload_mass_kg", body.mass, True, "the plant's last link"),
        Ingredient("kJp", kjp, True, "jacobian_bounds (branch and bound)"),
        Ingredient("kJo", kjo, True, "jacobian_bounds"),
        Ingredient("kJc", kjc, True, "sup ||J|| at the payload's centre of mass: "
                   + ("branch and bound" if kjc_bnb <= triangle else "kJp + |r| kJo")),
    ]
    lipschitz = jacobian_lipschitz(chain)
    ingredients.append(Ingredient("lipschitz_J", lipschitz, True,
                                  "full_rank.jacobian_lipschitz: ||J̇|| <= L |q̇|"))
    limits = chain.velocity_limits
    speed = _up(float(np.linalg.norm(limits))) if np.all(np.isfinite(limits)) else math.inf
    ingredients.append(Ingredient(
        "joint_speed_bound", speed, False,
        "|q̇| <= |velocity limits|: a premise (joint_speed), not proved here; the runs that "
        "judge the velocity limits cover it" if np.isfinite(speed)
        else "no velocity limits: |q̇| is not bounded",
        premise=bool(np.isfinite(speed)),
    ))
    reflected = min(j.reflected_inertia for j in chain.joints)
    inertia_min = float(max(values[0], 0.0))
    psd = _inertias_psd(chain)
    if reflected > 0.0 and psd:
        # M ⪰ m J_cᵀ J_c + ρ I and M ⪰ λ_m(I) J_oᵀ J_o + ρ I (docs/model_error.md, Section 2).
        rho = reflected
        ingredients.append(Ingredient(
            "rho", rho, True, "M ⪰ M_pay + ρ I with ρ = the smallest reflected rotor inertia"
        ))
        k_c = _up(body.mass * kjc / math.sqrt(rho * (body.mass * kjc**2 + rho)))
        k_o = _up(kjo / math.sqrt(rho * (inertia_min * kjo**2 + rho)))
    else:
        # Only λ_min(M) itself bounds ||M^-1||: M ⪰ m J_cᵀ J_c gives ||M^-1/2 J_cᵀ|| <= m^-1/2.
        rho = _sampled_smallest_eigenvalue(chain, samples)
        why = "no rotor inertia" if reflected <= 0.0 else "a link inertia is not PSD"
        ingredients.append(Ingredient(
            "lambda_min_M", rho, False, f"{why}: sampled min λ_min(M) over {samples} "
            "configurations (an estimate: it over-estimates the true minimum)",
        ))
        if rho > 0:
            # The sharper forms need every link term PSD (M ⪰ m J_cᵀ J_c, M ⪰ λ(I) J_oᵀ J_o).
            k_c = min(math.sqrt(body.mass / rho), body.mass * kjc / rho) if psd else (
                body.mass * kjc / rho)
            k_o = min(kjo / rho, 1.0 / math.sqrt(rho * inertia_min)) if (
                psd and inertia_min > 0) else kjo / rho
        else:
            k_c = k_o = math.inf
    weighted = None
    if reflected > 0.0 and psd:
        # M ⪰ R + diag(c, 0) + m J_cᵀ J_c (Section 2c): S² = R + diag(c, 0).
        block = arm_block_bound(chain)
        squares = np.array([j.reflected_inertia for j in chain.joints])
        squares[:block.joints] += np.array(block.diagonal)
        weighted = _weighted_bounds(chain, body, lever, kjp, kjo, kjc,
                                    float(np.max(np.abs(values))), inertia_min,
                                    np.sqrt(squares))
        ingredients.append(Ingredient(
            "arm_block_diagonal", float(sum(block.diagonal)), True,
            f"A_{block.joints}(q) ⪰ diag{tuple(round(c, 4) for c in block.diagonal)} over the "
            f"joint box (links 1..{block.joints}; Fourier series, {block.cells} cells)"
            if block.joints else "none proved (S² = R)",
        ))
        ingredients.append(Ingredient(
            "weighted_k_c", weighted.k_c, True,
            f"m ||S M⁻¹ J_cᵀ|| with S² = R + diag(c, 0), from M ⪰ S² + m J_cᵀ J_c "
            f"and sup ||J_c S⁻¹|| <= {weighted.kjc:.4g} (column groups from joints "
            f"{weighted.split}, branch and bound of each suffix)",
        ))
    return PayloadBounds(
        body.mass, lever, float(np.max(np.abs(values))), float(values[0]),
        float(np.linalg.norm(chain.gravity)), kjc, kjp, kjo, lipschitz, speed, rho, k_c, k_o,
        tuple(ingredients), weighted,
    )


def _suffix_chain(chain: SerialChain, k: int, point: np.ndarray | None = None) -> SerialChain:
    """Joints ``k..n-1`` of ``chain`` with the base at link ``k``'s frame (the tool, or
    ``point`` in the last link's frame): its Jacobian is ``R_0k^T`` times columns ``k..`` of
    the chain's, so the two have the same norms, and its joint box is the chain's."""
    tool = {} if point is None else dict(tool_position=point,
                                         tool_quaternion=np.array([1.0, 0.0, 0.0, 0.0]))
    return replace(chain, name=f"{chain.name}[{k}:]", joints=list(chain.joints[k:]),
                   named_poses={}, dh=None, **tool)


@dataclass(frozen=True)
class ArmBlockBound:
    """A proved ``A_k(q) ⪰ diag(c)`` over the joint box, ``A_k`` the mass matrix of links
    ``1..k`` alone (joints ``1..k``, no rotor inertia): ``docs/model_error.md``, Section 2c."""

    joints: int  # k (0: none proved)
    diagonal: tuple[float, ...]  # c, length k
    cells: int  # cells of the final partition
    margin: float  # smallest proved lower bound of λ_min(A_k - diag(c)) over the cells


_ARM_BLOCK_CACHE: dict[Any, ArmBlockBound] = {}


def _prefix_chain(chain: SerialChain, k: int) -> SerialChain:
    """Joints and links ``1..k`` of ``chain`` without rotor inertia: its mass matrix is
    ``A_k`` (the links after ``k`` and the rotors dropped)."""
    joints = [replace(j, rotor_inertia=0.0) for j in chain.joints[:k]]
    return replace(chain, name=f"{chain.name}[:{k}]", joints=joints, named_poses={}, dh=None)


def _fourier_mass_matrix(prefix: SerialChain) -> tuple[np.ndarray, np.ndarray]:
    """``A(q) = Re Σ_α C_α exp(i α·q')``, ``q' = (q_2, ..., q_k)``, ``α ∈ {-2..2}^(k-1)``:
    every revolute joint enters each link pose through ``(cos q_j, sin q_j)`` affinely, so
    ``A = Σ J_iᵀ G_i J_i`` (body Jacobians) has degree <= 2 in each; ``q_1`` never enters.
    The coefficients are the exact DFT of a 5-point grid per variable. Returns
    ``(alphas (K, d), C (K, k, k) complex)``."""
    d = prefix.dof - 1
    grid = 2.0 * np.pi * np.arange(5) / 5.0
    mesh = np.stack(np.meshgrid(*([grid] * d), indexing="ij"), axis=-1).reshape(-1, d)
    q = np.concatenate([np.zeros((len(mesh), 1)), mesh], axis=1)
    samples = mass_matrix(prefix, q).reshape((5,) * d + (prefix.dof, prefix.dof))
    coefficients = np.fft.fftn(samples, axes=tuple(range(d))) / 5.0**d
    index = np.stack(np.meshgrid(*([np.arange(5)] * d), indexing="ij"), axis=-1).reshape(-1, d)
    alphas = np.where(index <= 2, index, index - 5)
    return alphas, coefficients.reshape(-1, prefix.dof, prefix.dof)


def _fourier_terms(alphas, coefficients, centres):
    """``A`` and ``∂A/∂q'_j`` at ``centres`` (m, d) from the series: (m, k, k), (m, d, k, k)."""
    phase = np.exp(1j * centres @ alphas.T)  # (m, K)
    value = np.einsum("mK,Kab->mab", phase, coefficients).real
    gradient = np.einsum("mK,Kj,Kab->mjab", phase, 1j * alphas, coefficients).real
    return value, gradient


def _cell_lower_bounds(alphas, coefficients, norms, diagonal, centres, halves):
    """Proved lower bounds of ``λ_min(A(q) - diag(c))`` on cells ``centre ± half``:
    ``A(q0 + Δ) = A(q0) + Σ_j Δ_j ∂_j A(q0) + E``, ``||E|| <= ½ Σ_α ||C_α|| (Σ_j |α_j| h_j)²``
    (``|e^{ix} - 1 - ix| <= x²/2``), and ``λ_min`` of the affine part is concave in ``Δ``, so
    its minimum over the cell is at a vertex ``Δ ∈ {±h}^d``."""
    value, gradient = _fourier_terms(alphas, coefficients, centres)
    d = alphas.shape[1]
    signs = np.array(np.meshgrid(*([[-1.0, 1.0]] * d), indexing="ij")).reshape(d, -1).T
    shifted = (value[:, None] - np.diag(diagonal)
               + np.einsum("vj,mj,mjab->mvab", signs, halves, gradient))
    low = np.linalg.eigvalsh(shifted)[..., 0].min(axis=1)
    reach = halves @ np.abs(alphas).T  # (m, K): Σ_j |α_j| h_j
    remainder = 0.5 * (reach**2) @ norms
    # Round-off of the coefficients and of eigvalsh: a generous relative charge.
    return low - remainder - 1e-9 * float(np.sum(norms))


def _certify_arm_block(alphas, coefficients, diagonal, lower, upper, max_cells=200_000):
    """``(proved, cells, margin)``: whether ``A(q) ⪰ diag(c)`` on the box ``[lower, upper]``
    (of ``q'``), by bisecting every cell whose lower bound is negative (widest side first)."""
    norms = np.linalg.norm(coefficients, axis=(1, 2))  # Frobenius >= spectral
    d = alphas.shape[1]
    count = 8
    axes = [np.linspace(lo, hi, count + 1) for lo, hi in zip(lower, upper, strict=True)]
    mids = np.stack(np.meshgrid(*[0.5 * (a[1:] + a[:-1]) for a in axes], indexing="ij"),
                    axis=-1).reshape(-1, d)
    halves = np.tile([(hi - lo) / (2 * count) for lo, hi in zip(lower, upper, strict=True)],
                     (len(mids), 1))
    done, margin = 0, math.inf
    while len(mids):
        bounds = _cell_lower_bounds(alphas, coefficients, norms, diagonal, mids, halves)
        ok = bounds >= 0.0
        if np.any(ok):
            margin = min(margin, float(bounds[ok].min()))
        done += int(np.sum(ok))
        mids, halves = mids[~ok], halves[~ok]
        if not len(mids):
            break
        centre_values, _ = _fourier_terms(alphas, coefficients, mids)
        if float(np.linalg.eigvalsh(centre_values - np.diag(diagonal))[:, 0].min()) < 0.0:
            return False, done, -math.inf  # violated at a point: not a matter of cells
        if done + 2 * len(mids) > max_cells:
            return False, done, -math.inf
        axis = np.argmax(halves, axis=1)
        step = np.zeros_like(halves)
        step[np.arange(len(mids)), axis] = halves[np.arange(len(mids)), axis] / 2
        halves = halves.copy()
        halves[np.arange(len(mids)), axis] /= 2
        mids, halves = np.concatenate([mids - step, mids + step]), np.concatenate([halves,
                                                                                   halves])
    return True, done, margin


def arm_block_bound(chain: SerialChain, joints: int | None = None) -> ArmBlockBound:
    """A proved diagonal ``c`` with ``A_k(q) ⪰ diag(c)`` over the joint box, ``A_k`` the
    mass matrix of links ``1..k`` (``k = min(3, n - 1)`` by default; revolute joints only):
    then ``M ⪰ R + diag(c, 0) + m J_cᵀ J_c`` (``docs/model_error.md``, Section 2c). The
    candidate ``c = θ t* c_0`` (``c_0`` the smallest diagonal of ``A_k`` on a grid, ``t*`` the
    largest uniform factor feasible there, ``θ = 0.8, 0.5, 0.25``) only decides tightness: each
    is proved by cells or rejected. Cached per arm model."""
    k = min(3, chain.dof - 1) if joints is None else int(joints)
    none = ArmBlockBound(0, (), 0, 0.0)
    if k < 2 or not bool(np.all(chain.revolute_mask[:k])) or not _inertias_psd(chain):
        return none
    prefix = _prefix_chain(chain, k)
    key = (chain_geometry_key(prefix), tuple(
        (j.inertia.mass, *j.inertia.com, *j.inertia.inertia.ravel()) if j.inertia else None
        for j in prefix.joints))
    if key in _ARM_BLOCK_CACHE:
        return _ARM_BLOCK_CACHE[key]
    alphas, coefficients = _fourier_mass_matrix(prefix)
    lower = np.where(np.isfinite(prefix.lower_limits), prefix.lower_limits, -np.pi)[1:]
    upper = np.where(np.isfinite(prefix.upper_limits), prefix.upper_limits, np.pi)[1:]
    upper = np.minimum(upper, lower + 2.0 * np.pi)  # a period covers every angle
    # The series must reproduce A (the degree argument) at points off the DFT grid.
    rng = np.random.default_rng(7)
    probe = np.concatenate([np.zeros((16, 1)), rng.uniform(lower, upper, (16, k - 1))], axis=1)
    series, _ = _fourier_terms(alphas, coefficients, probe[:, 1:])
    scale = float(np.sum(np.linalg.norm(coefficients, axis=(1, 2))))
    if not np.allclose(series, mass_matrix(prefix, probe), rtol=0.0, atol=1e-9 * scale):
        _ARM_BLOCK_CACHE[key] = none
        return none
    grid = np.stack(np.meshgrid(*[np.linspace(lo, hi, 41) for lo, hi in zip(lower, upper,
                                                                             strict=True)],
                                indexing="ij"), axis=-1).reshape(-1, k - 1)
    values, _ = _fourier_terms(alphas, coefficients, grid)
    base = values.diagonal(axis1=1, axis2=2).min(axis=0)
    if not np.all(base > 0):
        _ARM_BLOCK_CACHE[key] = none
        return none
    low, high = 0.0, 1.0
    for _ in range(30):
        middle = 0.5 * (low + high)
        if float(np.linalg.eigvalsh(values - np.diag(middle * base))[:, 0].min()) >= 0:
            low = middle
        else:
            high = middle
    result = none
    for theta in (0.8, 0.5, 0.25):
        diagonal = theta * low * base
        proved, cells, margin = _certify_arm_block(alphas, coefficients, diagonal, lower, upper)
        if proved:
            result = ArmBlockBound(k, tuple(float(c) for c in diagonal), cells, margin)
            break
    _ARM_BLOCK_CACHE[key] = result
    return result


def _partition_norm(tails: dict[int, float], weights: np.ndarray, cap=None) -> tuple[float, tuple]:
    """``sup ||X S⁻¹||`` over contiguous column groups ``[k_0, k_1), [k_1, k_2), ...``
    (``k_0 = 0``): ``X S⁻² Xᵀ = Σ_g X_g S_g⁻² X_gᵀ ⪯ Σ_g ||X_g||² / (min_g s)² I``, with
    ``||X_g|| <= tails[k]`` (a proved bound of the columns from ``k`` on, ``tails[0]`` the
    whole matrix) and, when given, ``<= cap(k, k')`` (``J_o``: ``sqrt(#revolute)``). A dynamic
    programme over the cut points; returns the bound and the cuts."""
    n = len(weights)
    best: dict[int, tuple[float, tuple]] = {n: (0.0, ())}
    for start in sorted(tails, reverse=True):
        options = []
        for stop in [k for k in best if k > start]:
            group = tails[start] if cap is None else min(tails[start], cap(start, stop))
            value = (group / float(weights[start:stop].min())) ** 2 + best[stop][0]
            options.append((value, (start, *best[stop][1])))
        best[start] = min(options)
    return _up(math.sqrt(best[0][0])), best[0][1]


def _weighted_bounds(chain, body, lever, kjp, kjo, kjc, inertia_max, inertia_min,
                     weights: np.ndarray) -> WeightedBounds:
    """:class:`WeightedBounds` of ``chain`` for ``S = diag(weights)`` with
    ``M ⪰ S² + m J_cᵀ J_c`` and ``M ⪰ S² + λ_m(I) J_oᵀ J_o`` proved
    (``docs/model_error.md``, Section 2b). ``||X S⁻¹||`` is bounded by :func:`_partition_norm`
    with the columns from ``k`` on bounded by the branch and bound of the suffix sub-chain
    (``n - k <= _SUFFIX_JOINTS``) and the whole matrix by its proved bound."""
    n = chain.dof
    tails = {"p": {0: kjp}, "o": {0: kjo}, "c": {0: kjc}}
    for k in range(1, n):
        if n - k > _SUFFIX_JOINTS or not float(weights[:k].min()) > float(weights.min()):
            continue  # too costly, or no group before k is heavier than the lightest joint
        try:
            tail = certify_jacobian_bounds(_suffix_chain(chain, k),
                                           max_evaluations=_COM_EVALUATIONS)
            tail_c = certify_jacobian_bounds(_suffix_chain(chain, k, body.com),
                                             max_evaluations=_COM_EVALUATIONS).kJp.bound
        except QverifyError:
            continue
        tails["p"][k] = tail.kJp.bound
        tails["o"][k] = tail.kJo.bound
        tails["c"][k] = min(tail_c, _up(tail.kJp.bound + lever * tail.kJo.bound))
    revolute = chain.revolute_mask

    def unit_columns(start: int, stop: int) -> float:
        return math.sqrt(float(np.sum(revolute[start:stop])))  # J_o's columns: unit or 0

    kjp_w = 0.0 if kjp == 0.0 else _partition_norm(tails["p"], weights)[0]
    kjo_w = _partition_norm(tails["o"], weights, unit_columns)[0]
    kjc_w, cuts = _partition_norm(tails["c"], weights)
    # N = S⁻¹ M S⁻¹ ⪰ I + m Y Yᵀ, Y = S⁻¹ J_cᵀ: ||N⁻¹ Y|| <= (σ² / (1 + m σ²))^½, σ >= ||Y||.
    k_c = _up(body.mass * kjc_w / math.sqrt(1.0 + body.mass * kjc_w**2))
    k_o = _up(kjo_w / math.sqrt(1.0 + inertia_min * kjo_w**2))
    return WeightedBounds(
        tuple(float(w) for w in weights), kjp_w, kjo_w, kjc_w, k_c, k_o,
        _up(k_c * math.sqrt(1.0 + lever**2) + k_o * inertia_max),
        _up(k_c * lever + 0.5 * k_o * (inertia_max - inertia_min)),
        _up(1.0 / float(weights.min())), cuts,
    )


def _sampled_smallest_eigenvalue(chain: SerialChain, samples: int, seed: int = 3) -> float:
    """``min λ_min(M(q))`` over random configurations in the joint box: an estimate."""
    rng = np.random.default_rng(seed)
    lower = np.where(np.isfinite(chain.lower_limits), chain.lower_limits, -np.pi)
    upper = np.where(np.isfinite(chain.upper_limits), chain.upper_limits, np.pi)
    q = rng.uniform(lower, upper, size=(samples, chain.dof))
    return max(float(np.min(np.linalg.eigvalsh(mass_matrix(chain, q))[:, 0])), 0.0)


def payload_disturbance_bound(
    bounds: PayloadBounds, delta: float, task_acceleration: float, angular_speed: float
) -> float:
    """``|d| = |M⁻¹ (ΔM a + Δh)|`` bound for ``|ẍ_cmd| <= task_acceleration`` and
    ``|ω| <= angular_speed`` (module docstring; ``docs/model_error.md``, Section 2)."""
    return abs(delta) * (
        bounds.acceleration_gain * task_acceleration
        + bounds.spin_gain * angular_speed**2
        + bounds.k_c * bounds.gravity
    )


# ------------------------------------------------------------------------------ results
@dataclass(frozen=True)
class ModelErrorMargin:
    """What :func:`prove_model_error_margin` proves (``docs/model_error.md``)."""

    controller: str
    task: str
    payload_scale: float
    margin: float  # largest certified |s - 1| (0: none): the certified set stays invariant
    payload_range: tuple[float, float]
    ultimate_position_m: float | None  # proved ultimate bound on |p~| for payload_scale
    ultimate_orientation_deg: float | None
    invariant: bool  # the requested mismatch keeps a certified set containing the envelope
    tolerance_position_m: float
    tolerance_orientation_deg: float
    ingredients: tuple[Ingredient, ...] = ()
    settle_time_s: float | None = None  # proved time after which the tolerance holds
    steady_error_estimate: dict[str, float] | None = None  # equilibrium at the final pose
    parameters: dict[str, float] = field(default_factory=dict)
    lyapunov: dict[str, Any] = field(default_factory=dict)  # the certificate that was used
    unsupported: str | None = None  # why no margin could be computed
    tolerance_margin: float = 0.0  # largest |s - 1| whose proved ultimate bound meets tolerance

    @property
    def estimated(self) -> tuple[str, ...]:
        return tuple(i.name for i in self.ingredients if not i.proved and not i.premise)

    @property
    def premises(self) -> tuple[str, ...]:
        """Ingredients that are premises (covered, or not, by the gate's other checks)."""
        return tuple(i.name for i in self.ingredients if i.premise)

    @property
    def proved(self) -> bool:
        return self.unsupported is None and not self.estimated

    def as_dict(self) -> dict[str, Any]:
        return {
            "controller": self.controller,
            "task": self.task,
            "payload_scale": self.payload_scale,
            "margin": self.margin,
            "payload_range": list(self.payload_range),
            "tolerance_margin": self.tolerance_margin,
            "tolerance_payload_range": [max(0.0, 1.0 - self.tolerance_margin),
                                        1.0 + self.tolerance_margin],
            "ultimate_position_m": self.ultimate_position_m,
            "ultimate_orientation_deg": self.ultimate_orientation_deg,
            "invariant": self.invariant,
            "settle_time_s": self.settle_time_s,
            "steady_error_estimate": self.steady_error_estimate,
            "proved": self.proved,  # every constant proved, or a premise listed below
            "premises": list(self.premises),  # resolved by the gate's verdict rule
            "estimated": list(self.estimated),
            "ingredients": [i.as_dict() for i in self.ingredients],
            "parameters": dict(self.parameters),
            "lyapunov": dict(self.lyapunov),
            "unsupported": self.unsupported,
        }

    def _range_text(self) -> str:
        low, high = self.payload_range
        return f"[{low:.4g}, {high:.4g}]"

    def _tolerance_range_text(self) -> str:
        if not self.tolerance_margin > 0:
            return "no range (the bound exceeds the tolerance for any mismatch)"
        return f"[{max(0.0, 1.0 - self.tolerance_margin):.4g}, {1.0 + self.tolerance_margin:.4g}]"

    def check(self) -> CheckResult:
        """``model_error``: pass when the ultimate bound for the requested mismatch is proved
        within tolerance; never fail (every condition here is only sufficient: its failure
        is not a counterexample); inconclusive otherwise, with the numbers."""
        details = self.as_dict()
        if self.unsupported is not None:
            if self.payload_scale == 1.0:
                return CheckResult(
                    "model_error", Status.PASS,
                    f"no mismatch requested; no robustness margin proved ({self.unsupported})",
                    details,
                )
            return CheckResult(
                "model_error", Status.INCONCLUSIVE,
                f"payload x{self.payload_scale:g}: no margin proved ({self.unsupported}); the "
                "simulation check covers the mismatch (sampled)",
                details,
            )
        premised = (
            f"; given the premise {', '.join(self.premises)}" if self.premises else ""
        )
        rests = (
            f" (estimate: rests on {', '.join(self.estimated)} — see ingredients)"
            if self.estimated else f" (certified from proved constants{premised})"
        )
        if self.payload_scale == 1.0:
            margin = (
                f"the certified set stays invariant for a payload factor in "
                f"{self._range_text()}, and the proved ultimate bound meets the tolerance in "
                f"{self._tolerance_range_text()}{rests}" if self.margin > 0
                else "no robustness margin proved (no certified sublevel set contains the "
                "envelope)"
            )
            return CheckResult(
                "model_error", Status.PASS, f"no mismatch requested; {margin}", details
            )
        delta = abs(self.payload_scale - 1.0)
        steady = ""
        if self.steady_error_estimate:
            steady = (
                f"; the perturbed loop's equilibrium at the final pose has "
                f"{self.steady_error_estimate['position_m']:.3g} m, "
                f"{self.steady_error_estimate['orientation_deg']:.3g}° (estimate)"
            )
        if not self.invariant and self.margin == 0.0:
            return CheckResult(
                "model_error", Status.INCONCLUSIVE,
                f"payload x{self.payload_scale:g}: no certified sublevel set contains the "
                "envelope even for the exact model, so no robustness margin is proved; the "
                "simulation check covers the mismatch (sampled)" + steady,
                details,
            )
        if not self.invariant:
            return CheckResult(
                "model_error", Status.INCONCLUSIVE,
                f"payload x{self.payload_scale:g} (|s - 1| = {delta:.4g}) exceeds the proved "
                f"margin {self.margin:.4g} (factor {self._range_text()}){rests}: a sufficient "
                "condition failing is not a counterexample; the simulation check covers it"
                + steady,
                details,
            )
        bound = []
        within = True
        if self.ultimate_position_m is not None:
            bound.append(f"|p~| <= {self.ultimate_position_m:.3g} m "
                         f"(tolerance {self.tolerance_position_m:g})")
            within &= self.ultimate_position_m <= self.tolerance_position_m
        if self.ultimate_orientation_deg is not None:
            bound.append(f"angle <= {self.ultimate_orientation_deg:.3g}° "
                         f"(tolerance {self.tolerance_orientation_deg:g}°)")
            within &= self.ultimate_orientation_deg <= self.tolerance_orientation_deg
        text = (
            f"payload x{self.payload_scale:g} within the invariance margin {self._range_text()}; "
            "ultimate "
            f"bound {' and '.join(bound)}{rests}"
        )
        if within and self.settle_time_s is not None and math.isfinite(self.settle_time_s):
            text += f", reached by t = {self.settle_time_s:.3g} s"
        if within and not self.estimated:
            return CheckResult("model_error", Status.PASS, text + steady, details)
        if within:
            return CheckResult("model_error", Status.INCONCLUSIVE, text + steady, details)
        return CheckResult(
            "model_error", Status.INCONCLUSIVE,
            text + ": the proved bound exceeds the tolerance, a loose bound is not a disproof"
            + steady,
            details,
        )


# ------------------------------------------------------------------------- the analyses
def _desired_bounds(trajectory: Trajectory) -> tuple[float, float, bool]:
    """``(sup |[p̈_d; ẇ_d]|, sup |w_d|, proved)``: closed forms for geodesic segments
    (``p̈_d = Δp s̈``, ``ẇ_d = θ s̈ u``); for squad, the proved bounds of
    :meth:`~qverify.trajectory.Trajectory.peak_angular_speed` and
    ``peak_angular_acceleration`` with the straight segments' ``sup |p̈_d| = |Δp| sup s̈``
    (a dense-grid estimate only when those bounds are not proved)."""
    extents = trajectory.segment_extents()
    peak_w = trajectory.peak_angular_speed()
    if all(angle is not None for _, _, _, angle, _ in extents):
        acceleration = 0.0
        for t0, t1, length, angle, _ in extents:
            law = make_time_law(trajectory.time_law_name, t1 - t0)
            acceleration = max(acceleration, math.hypot(length, angle) * law.peak_acceleration)
        return _up(acceleration), _up(peak_w.value), bool(peak_w.exact)
    peak_dw = trajectory.peak_angular_acceleration()
    if peak_w.exact and peak_dw.exact:
        linear = max((length * make_time_law(trajectory.time_law_name, t1 - t0)
                      .peak_acceleration for t0, t1, length, _, _ in extents), default=0.0)
        return _up(math.hypot(linear, peak_dw.value)), _up(peak_w.value), True
    times = np.linspace(trajectory.start_time, trajectory.end_time, 20001)
    samples = trajectory.evaluate(times)
    acc = np.concatenate([samples.p_ddot, samples.w_dot], axis=1)
    return float(np.max(np.linalg.norm(acc, axis=1))), peak_w.value, False


def _rate(q: np.ndarray, p: np.ndarray) -> float:
    """Largest ``γ`` with ``q - γ p ⪰ 0`` re-checked strictly (0 when none is positive)."""
    values, vectors = np.linalg.eigh(p)
    if values[0] <= 0:
        return 0.0
    root = vectors @ np.diag(values**-0.5) @ vectors.T
    gamma = float(np.linalg.eigvalsh(root @ q @ root)[0]) * (1.0 - 1e-9)
    if not gamma > 0:
        return 0.0
    scale = max(float(np.max(np.abs(np.linalg.eigvalsh(q)))), 1e-300)
    if float(np.linalg.eigvalsh(q - gamma * p)[0]) < -RECHECK * scale:
        return 0.0
    return gamma


@dataclass
class _Level:
    """One certified level: valid, the rate and the ultimate ``sqrt(V)``."""

    valid: bool
    rate: float = 0.0
    ultimate: float = math.inf  # W_∞


class _Analysis:
    """A family of Lyapunov certificates (one per parameter) of one closed loop under a
    payload mismatch ``|δ|``; subclasses give :meth:`level` and the read-outs."""

    parameters: list[Any]
    initial: dict  # parameter -> V_0
    top: dict  # parameter -> largest level c (E2 excluded)

    def level(self, parameter, c: float, delta: float) -> _Level:
        raise NotImplementedError

    def _levels(self, parameter, delta: float) -> tuple[float, _Level] | None:
        """The smallest valid level ``c >= V_0`` (a grid), or None."""
        v0, top = self.initial[parameter], self.top[parameter]
        if not v0 < top:
            return None
        low = max(v0, top * 1e-12)
        for c in np.geomspace(low, top, 16):
            result = self.level(parameter, float(c), delta)
            if result.valid:
                return float(c), result
            if not result.rate > 0:
                return None  # the rate only falls as c grows (Γ and P grow with it)
        return None

    def feasible(self, delta: float) -> bool:
        """Whether some parameter certifies an invariant set containing the envelope under
        ``|δ| = delta``. Validity is monotone in ``delta`` for each parameter, so what is known
        (feasible at a larger δ, infeasible at a smaller one) is not evaluated again."""
        known_ok, known_fail = self._known
        if any(known_ok.get(p, -1.0) >= delta for p in self.parameters):
            return True
        for p in sorted(self.parameters, key=lambda p: -known_ok.get(p, -1.0)):
            if known_fail.get(p, math.inf) <= delta:
                continue
            if self._levels(p, delta) is not None:
                known_ok[p] = max(known_ok.get(p, -1.0), delta)
                return True
            known_fail[p] = min(known_fail.get(p, math.inf), delta)
        return False

    def margin(self) -> float:
        self._known = ({}, {})
        if not self.feasible(1e-12):
            return 0.0
        high = 1.0
        while self.feasible(high) and high < 1e6:
            high *= 2.0
        low = high / 2.0 if high > 1.0 else 0.0
        for _ in range(40):
            middle = 0.5 * (low + high)
            if self.feasible(middle):
                low = middle
            else:
                high = middle
            if high - low <= 1e-3 * high:
                break
        return low

    def ultimate(self, delta: float):
        """``(score, parameter, result, start level, start result, (|p~|, w))`` of the
        certificate minimising the ultimate position bound (orientation for an orientation
        task), the level shrunk while the smaller set stays invariant; None when none is
        valid. Every valid certificate bounds the same trajectories, so the returned ``w``
        (``|p~|``) is the smallest over all of them."""
        best = None
        smallest = [math.inf, math.inf]
        for parameter in self.parameters:
            found = self._levels(parameter, delta)
            if found is None:
                continue
            c, result = found
            start_level, start_result = c, result
            c, result = self._shrink(parameter, c, result, delta)
            bounds = self.final_bounds(parameter, c, result, delta)
            smallest = [min(smallest[0], bounds[0]), min(smallest[1], bounds[1])]
            score = bounds[0 if self.task == "pose" else 1]
            if best is None or score < best[0]:
                best = (score, parameter, result, start_level, start_result, bounds)
        if best is None:
            return None
        return (*best[:5], tuple(smallest))

    def _shrink(self, parameter, c, result, delta):
        """Trajectories in a valid ``{V <= c}`` enter ``{V <= c'}`` for every ``c' > W_∞²``;
        while that smaller set is itself valid they stay in it."""
        for _ in range(60):
            smaller = result.ultimate**2 * (1.0 + 1e-6)
            if not (0 < smaller < c * (1.0 - 1e-6)):
                break
            candidate = self.level(parameter, smaller, delta)
            if not candidate.valid:
                break
            c, result = smaller, candidate
        return c, result

    def final_bounds(self, parameter, c, result, delta) -> tuple[float, float]:
        """``(|p~| bound, w bound)`` as ``t -> ∞``: the Lyapunov read-out, sharpened by
        :meth:`cascade` where a subclass has one."""
        position, w = self.readout(parameter, result.ultimate)
        cascade = getattr(self, "cascade", None)
        sharper = cascade(parameter, c, delta) if cascade is not None else None
        if sharper is not None:
            position, w = min(position, sharper[0]), min(w, sharper[1])
        return position, w


def _orientation_angle_deg(w: float) -> float:
    """The angle θ with ``1 - cos(θ/2) = w`` (degrees; 360 when ``w >= 2``)."""
    if w >= 2.0:
        return 360.0
    return math.degrees(2.0 * math.acos(max(-1.0, 1.0 - w)))


@dataclass(frozen=True)
class _Frame:
    """Constants of the velocity loop in the coordinate ``S v~`` (``S = I``, or the weighting
    of :class:`WeightedBounds`): ``|S d| <= |δ| (k1 |ẍ_cmd| + k2 |ω|² + k_c |g0|)``,
    ``||J_p S⁻¹|| <= kjp``, ``||J_o S⁻¹|| <= kjo``, ``||J S⁻¹|| <= kj``,
    ``|v~| <= inverse_weight |S v~|``."""

    k1: float
    k2: float
    k_c: float
    kjp: float
    kjo: float
    kj: float
    inverse_weight: float
    kv_gain: float  # k_c ||J_c S⁻¹|| + k_o Λ(I) ||J_o S⁻¹||: the gain of J Kv v~ in |S d|


class _RmrcAnalysis(_Analysis):
    """RMRC (57) with ``ṽ' = -Kv ṽ - d``; rows ``(|p~|, |eps~|, |v~|)``."""

    def __init__(self, gains: RmrcGains, bounds: PayloadBounds, accel: float, w_d: float,
                 envelope: Envelope | None, task: str):
        self.gains, self.b, self.accel, self.w_d = gains, bounds, accel, w_d
        self.task = task
        self.lm = [smallest_eigenvalue(g) for g in (gains.Kp, gains.Ko, gains.Kv)]
        self.norm_kp = float(np.linalg.eigvalsh(gains.Kp)[-1])
        self.norm_ko = float(np.linalg.eigvalsh(gains.Ko)[-1])
        self.norm_kv = float(np.linalg.eigvalsh(gains.Kv)[-1])
        kjp = bounds.kjp if task == "pose" else 0.0
        self.kjp, self.kjo = kjp, bounds.kjo
        self.kj = math.hypot(kjp, bounds.kjo)
        self.frames = [_Frame(bounds.acceleration_gain, bounds.spin_gain, bounds.k_c, kjp,
                              bounds.kjo, self.kj, 1.0,
                              bounds.k_c * bounds.kjc
                              + bounds.k_o * bounds.inertia_max * bounds.kjo)]
        weighted = bounds.weighted
        kv = np.asarray(gains.Kv)
        if weighted is not None and np.array_equal(kv, np.diag(np.diag(kv))):
            # S v~' = -Kv S v~ - S d needs S Kv = Kv S: Kv diagonal.
            kjp_w = weighted.kjp if task == "pose" else 0.0
            self.frames.append(_Frame(weighted.acceleration_gain, weighted.spin_gain,
                                      weighted.k_c, kjp_w, weighted.kjo,
                                      math.hypot(kjp_w, weighted.kjo), weighted.inverse_weight,
                                      weighted.k_c * weighted.kjc
                                      + weighted.k_o * bounds.inertia_max * weighted.kjo))
        lp, lo, lv = self.lm
        denominator = lp * bounds.kjo**2 + lo * kjp**2 if task == "pose" else bounds.kjo**2
        cap = (4 * lp * lo * lv / denominator if task == "pose" else 4 * lo * lv / denominator)
        self.parameters = list(cap * np.geomspace(1e-3, 1.0 - 1e-6, 32))
        p0 = envelope.position_m if envelope and task == "pose" else 0.0
        theta = min(envelope.orientation_rad, 2 * math.pi) if envelope else 0.0
        vel = envelope.velocity if envelope else 0.0
        self.initial = {
            a: a * (2.0 - 2.0 * math.cos(theta / 2.0) + 0.5 * p0**2) + 0.5 * vel**2
            for a in self.parameters
        }
        self.top = {a: 4.0 * a * (1.0 - 1e-9) for a in self.parameters}

    def _coefficients(self, alpha: float, c: float, frame: _Frame | None = None,
                      w_d: float | None = None) -> tuple[float, float, float]:
        """``(g_p, g_e, g_v)``: ``|S d| <= |δ| (D_0 + g_p |p~| + g_e |eps~| + g_v |S v~|)`` on
        ``{V <= c}`` (``docs/model_error.md``, Sections 3 and 4); ``frame`` gives the
        constants of the weighting ``S`` (None: ``S = I``), ``w_d`` the bound of ``|w_d|``
        (None: its sup over the motion)."""
        f = self.frames[0] if frame is None else frame
        w_d = self.w_d if w_d is None else w_d
        omega = self.norm_ko * math.sqrt(c / alpha) + self.kjo * math.sqrt(2.0 * c)  # sup |w~|
        k1, k2 = f.k1, f.k2
        spin = k2 * (2.0 * w_d + omega)
        g_p = k1 * self.norm_kp**2 if self.task == "pose" else 0.0
        g_e = k1 * self.norm_ko * (0.5 * self.norm_ko + w_d) + spin * self.norm_ko
        g_v = k1 * (
            self.norm_kp * f.kjp + 0.5 * self.norm_ko * f.kjo
            + self.b.lipschitz * self.b.speed * f.inverse_weight
        ) + f.kv_gain * self.norm_kv + spin * f.kjo
        return g_p, g_e, g_v

    def level(self, alpha, c, delta) -> _Level:
        w_bar = c / (2.0 * alpha)
        if not w_bar < 2.0:
            return _Level(False)
        q, p = rmrc_rate_matrices(*self.lm, self.kjp, self.kjo, alpha, w_bar)
        g_p, g_e, g_v = self._coefficients(alpha, c)
        gamma_matrix = np.array(
            [[0.0, 0.0, g_p / 2], [0.0, 0.0, g_e / 2], [g_p / 2, g_e / 2, g_v]]
        )
        q = q - delta * gamma_matrix
        if self.task != "pose":
            q, p = q[1:, 1:], p[1:, 1:]
        rate = _rate(q, p)
        if not rate > 0:
            return _Level(False)
        ultimate = math.sqrt(2.0) * delta * self.constant() / rate  # |v~| <= sqrt(2V)
        return _Level(ultimate**2 < c, rate, ultimate)

    def cascade(self, alpha: float, c: float, delta: float) -> tuple[float, float] | None:
        """Asymptotic gains of the cascade (``docs/model_error.md``, Section 4): with
        ``L_v = limsup |S v~|``, ``L_v <= limsup |S d| / λ(Kv)``,
        ``limsup |p~| <= ||J_p S⁻¹|| L_v / λ(Kp)`` and
        ``limsup |eps~| <= ||J_o S⁻¹|| L_v / λ(Ko)``, for a trajectory that stays in
        ``{V <= c}``. The limsup is taken after the trajectory ends (``p̈_d``, ``ẇ_d``, ``w_d``
        vanish there). Each frame (``S = I``; ``S = R^½`` when ``Kv`` is diagonal) bounds the
        same trajectories: the smaller bounds are returned, as ``(|p~| bound, w bound)``, or
        None when no frame's loop gain is below 1."""
        best = None
        for frame in self.frames:
            found = self._cascade(frame, alpha, c, delta)
            if found is not None:
                best = found if best is None else (min(best[0], found[0]),
                                                   min(best[1], found[1]))
        return best

    def _cascade(self, frame: _Frame, alpha: float, c: float, delta: float):
        lp, lo, lv = self.lm
        g_p, g_e, g_v = self._coefficients(alpha, c, frame, w_d=0.0)
        kjp = frame.kjp if self.task == "pose" else 0.0
        loop = g_v + g_e * frame.kjo / lo + (g_p * kjp / lp if self.task == "pose" else 0.0)
        denominator = lv - delta * loop
        if not denominator > 0:
            return None
        velocity = delta * frame.k_c * self.b.gravity / denominator  # D_0 after the end
        position = kjp * velocity / lp if self.task == "pose" else 0.0
        sine = frame.kjo * velocity / lo
        if not sine < 1.0:
            return None
        w_star = 1.0 - math.sqrt(1.0 - sine**2)
        # w decreases wherever |eps~| > sine, i.e. on (w*, 2 - w*): the set must lie below it.
        if not c / (2.0 * alpha) < 2.0 - w_star:
            return None
        return position, w_star

    def constant(self) -> float:
        b = self.b
        return (
            b.acceleration_gain * self.accel + b.spin_gain * self.w_d**2 + b.k_c * b.gravity
        )

    def describe(self, alpha) -> dict[str, Any]:
        return {"kind": "rmrc", "alpha": float(alpha)}

    def readout(self, alpha, ultimate):
        """``(|p~| bound, w bound)`` on ``{V <= W²}``."""
        position = math.sqrt(2.0 / alpha) * ultimate if self.task == "pose" else 0.0
        return position, ultimate**2 / (2.0 * alpha)


def _position_candidates(a: np.ndarray) -> list[np.ndarray]:
    """Lyapunov matrices ``P`` of the position loop (61), ``x' = A x``:
    ``(A + σI)ᵀP + P(A + σI) = -Q`` for a few ``σ`` and ``Q ∈ {I, blkdiag(Kpp, I)}``
    (``lti.lyap(Aᵀ, Q)``, python-control's convention: note the transpose) and the most
    robust one, which
    maximises ``λ_min(-(AᵀP + PA))`` subject to ``||P B|| <= 1`` (an SDP, Clarabel). Any
    ``P ≻ 0`` with ``AᵀP + PA ≺ 0`` serves: the caller re-checks every one by eigenvalues."""
    import cvxpy as cp
    from qverify.proofs import sdp

    abscissa = -float(np.max(np.linalg.eigvals(a).real))
    stiffness = np.block([[-a[3:, :3], np.zeros((3, 3))], [np.zeros((3, 3)), np.eye(3)]])
    candidates = [
        lti.lyap((a + sigma * np.eye(6)).T, weight)
        for sigma in (0.0, 0.5 * abscissa, 0.8 * abscissa)
        for weight in (np.eye(6), 0.5 * (stiffness + stiffness.T))
    ]
    p_var = cp.Variable((6, 6), symmetric=True)
    t = cp.Variable()
    b = np.vstack([np.zeros((3, 3)), np.eye(3)])
    coupling = p_var @ b
    constraints = [
        p_var >> 1e-9 * np.eye(6),
        a.T @ p_var + p_var @ a + t * np.eye(6) << 0,
        cp.bmat([[np.eye(3), coupling.T], [coupling, np.eye(6)]]) >> 0,
    ]
    outcome = sdp.solve(cp.Problem(cp.Maximize(t), constraints))
    if outcome.status is Status.PASS and p_var.value is not None:
        candidates.append(np.array(p_var.value))
    return [0.5 * (c + c.T) for c in candidates]


def _position_loops(gains: RacGains, bounds: PayloadBounds, pos: float, vel: float):
    """Per Lyapunov matrix ``P`` of (61), in the coordinate ``y_0 = sqrt(V_p)``
    (``V_p = y_0²``): ``(1, 1, ||P^½ B||, λ_min(P^-½ (-(AᵀP + PA)) P^-½), V_p(0), reach,
    ||C P^-½||)`` with ``C = [Kpp Kvp]`` (``|Kpp p~ + Kvp p~'| = |C x| <= ||C P^-½|| y_0``)
    and ``reach = sup{|p~|² : xᵀ P x <= 1}``."""
    a = np.block([[np.zeros((3, 3)), np.eye(3)], [-gains.Kpp, -gains.Kvp]])
    loops = []
    c_matrix = np.hstack([gains.Kpp, gains.Kvp])
    for p_mat in _position_candidates(a):
        p_values, p_vectors = np.linalg.eigh(p_mat)
        if not p_values[0] > 0:
            continue
        root = p_vectors @ np.diag(p_values**0.5) @ p_vectors.T
        inverse_root = p_vectors @ np.diag(p_values**-0.5) @ p_vectors.T
        decay = float(np.linalg.eigvalsh(
            inverse_root @ -(a.T @ p_mat + p_mat @ a) @ inverse_root)[0]) * (1 - 1e-9)
        if not decay > 0:
            continue
        coupling = float(np.linalg.norm(root[:, 3:], 2)) * (1 + 1e-9)
        c_gain = float(np.linalg.norm(c_matrix @ inverse_root, 2)) * (1 + 1e-9)
        # sup{|p~|² : xᵀ P x <= 1} = λ_max((P⁻¹)_pp), the position block of P⁻¹.
        reach = float(np.linalg.eigvalsh(np.linalg.inv(p_mat)[:3, :3])[-1])
        loops.append((1.0, 1.0, coupling, decay,
                      float(p_values[-1]) * (pos**2 + (bounds.kjp * vel) ** 2),
                      min(reach, 1.0 / float(p_values[0])) * (1.0 + 1e-9), c_gain, p_mat))
    return loops


class _RacAnalysis(_Analysis):
    """RAC (61), (62) with ``-J d``; ``V = V_p + μ V_o``, rows ``(|x|, |eps~|, |w~|)``."""

    def __init__(self, gains: RacGains, bounds: PayloadBounds, accel: float, w_d: float,
                 envelope: Envelope | None, task: str):
        self.gains, self.b, self.accel, self.w_d, self.task = gains, bounds, accel, w_d, task
        self.lm = smallest_eigenvalue(gains.Kpo)
        self.norm_kpo = float(np.linalg.eigvalsh(gains.Kpo)[-1])
        self.ell = 1.0 / self.norm_kpo  # λ(Kpo^-1)
        self.ell_max = 1.0 / self.lm
        self.position = task == "pose"
        pos = envelope.position_m if envelope else 0.0
        theta = min(envelope.orientation_rad, 2 * math.pi) if envelope else 0.0
        vel = envelope.velocity if envelope else 0.0
        w_err = bounds.kjo * vel
        self.parameters, self.initial, self.top, self.store = [], {}, {}, {}
        loops = _position_loops(gains, bounds, pos, vel) if self.position else [
            (1.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, None)]
        self.loops = loops
        beta_cap = math.sqrt(2.0 * self.ell)
        for index, loop in enumerate(loops):
            for beta in beta_cap * np.geomspace(3e-3, 0.9, 10):
                lower = 1.0 - beta**2 / (2.0 * self.ell)
                mu_o = float(np.linalg.eigvalsh(
                    np.array([[1.0, -beta / 2], [-beta / 2, self.ell / 2]]))[0])
                if not (lower > 0 and mu_o > 0):
                    continue
                vo0 = (2.0 - 2.0 * math.cos(theta / 2.0) + 0.5 * w_err**2 / self.lm
                       + beta * abs(math.sin(theta / 2.0)) * w_err)
                for mu in np.geomspace(1e-3, 1e3, 9) if self.position else [1.0]:
                    key = (index, float(beta), float(mu))
                    self.parameters.append(key)
                    self.initial[key] = loop[4] + mu * vo0
                    self.top[key] = 4.0 * mu * lower * (1.0 - 1e-9)  # w <= c/(2μ lower) < 2
                    self.store[key] = (*loop[:4], lower, mu_o, loop[5], loop[6])

    def level(self, key, c, delta) -> _Level:
        _, beta, mu = key
        p_min, p_max, coupling, decay, lower, mu_o, _, c_gain = self.store[key]
        b = self.b
        w_bar = c / (2.0 * mu * lower)
        if not w_bar < 2.0:
            return _Level(False)
        q_o, p_o = rac_orientation_rate_matrices(self.lm, self.ell, self.gains.kv, self.w_d,
                                                 beta, w_bar)
        omega = math.sqrt(c / (mu * mu_o))  # sup |w~| on the set
        k1, k2 = b.acceleration_gain, b.spin_gain
        kjp = b.kjp if self.position else 0.0
        h = np.array([2.0 * coupling * kjp, mu * beta * b.kjo, mu * self.ell_max * b.kjo])
        a = np.array([k1 * c_gain, k1 * self.norm_kpo,
                      k1 * self.gains.kv + k2 * (2.0 * self.w_d + omega)])
        q = np.zeros((3, 3))
        q[0, 0] = decay
        q[1:, 1:] = mu * q_o
        p = np.zeros((3, 3))
        p[0, 0] = p_max
        p[1:, 1:] = mu * p_o
        q = q - delta * 0.5 * (np.outer(h, a) + np.outer(a, h))
        low = np.array([p_min, mu * mu_o, mu * mu_o])  # V >= Σ low_i y_i²
        if not self.position:
            q, p, h, low = q[1:, 1:], p[1:, 1:], h[1:], low[1:]
        rate = _rate(q, p)
        if not rate > 0:
            return _Level(False)
        eta = math.sqrt(float(np.sum(h**2 / low)))  # h·y <= eta sqrt(V)
        ultimate = delta * self.constant() * eta / rate
        return _Level(ultimate**2 < c, rate, ultimate)

    def constant(self) -> float:
        b = self.b
        return b.acceleration_gain * self.accel + b.spin_gain * self.w_d**2 + b.k_c * b.gravity

    def final_state(self, key, ultimate):
        """``(P_x, sup xᵀ P_x x, sup |eps~|, sup |w~|, sup w)`` on ``{V <= ultimate²}``."""
        _, _, _, _, lower, mu_o, _, _ = self.store[key]
        level = ultimate**2
        w = level / (2.0 * key[2] * lower)
        return (self.loops[key[0]][7], level, math.sqrt(min(2.0 * w, 1.0)),
                math.sqrt(level / (key[2] * mu_o)), w)

    def describe(self, key) -> dict[str, Any]:
        matrix = self.loops[key[0]][7]
        return {"kind": "rac_global", "beta": float(key[1]), "mu": float(key[2]),
                "P_x": None if matrix is None else matrix.tolist()}

    def readout(self, key, ultimate):
        _, _, _, _, lower, _, reach, _ = self.store[key]
        _, _, mu = key
        position = ultimate * math.sqrt(reach) if self.position else 0.0  # V >= V_p
        return position, ultimate**2 / (2.0 * mu * lower)


class _RacLocalAnalysis(_Analysis):
    """RAC with a local quadratic certificate of the orientation loop (62) near E1
    (``docs/model_error.md``, Section 3): ``V = V_p + μ zᵀ P_q z``, ``z = (eps~, w~)``, on the
    branch ``eta~ > 0`` (kept, since ``|eps~| < 1`` on the set); rows
    ``(sqrt(V_p), sqrt(zᵀ P_q z))``."""

    def __init__(self, gains: RacGains, bounds: PayloadBounds, accel: float, w_d: float,
                 envelope: Envelope | None, task: str, loops=None):
        self.gains, self.b, self.accel, self.w_d, self.task = gains, bounds, accel, w_d, task
        self.position = task == "pose"
        self.norm_kpo = float(np.linalg.eigvalsh(gains.Kpo)[-1])
        pos = envelope.position_m if envelope else 0.0
        theta = min(envelope.orientation_rad, 2 * math.pi) if envelope else 0.0
        vel = envelope.velocity if envelope else 0.0
        self.parameters, self.initial, self.top, self.store = [], {}, {}, {}
        # A start beyond π is not on the branch eta~ > 0: the local sets are then only
        # entered later (ultimate_within), never from the envelope.
        beyond = not theta < math.pi
        if loops is None:
            loops = _position_loops(gains, bounds, pos, vel) if self.position else [
                (1.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, None)]
        # (62) linearised at E1: eps~' = ½ w~ + r, w~' = -kv w~ - Kpo eps~ - J_o d.
        a_o = np.block([[np.zeros((3, 3)), 0.5 * np.eye(3)],
                        [-gains.Kpo, -gains.kv * np.eye(3)]])
        self.orientation = []
        for p_mat in _position_candidates(a_o):
            values, vectors = np.linalg.eigh(p_mat)
            if not values[0] > 0:
                continue
            root = vectors @ np.diag(values**0.5) @ vectors.T
            inverse_root = vectors @ np.diag(values**-0.5) @ vectors.T
            decay = float(np.linalg.eigvalsh(
                inverse_root @ -(a_o.T @ p_mat + p_mat @ a_o) @ inverse_root)[0]) * (1 - 1e-9)
            if not decay > 0:
                continue
            up = 1 + 1e-9
            self.orientation.append(dict(
                matrix=p_mat, decay=decay,
                n_e=float(np.linalg.norm(root[:, :3], 2)) * up,  # ||P^½ E_eps||
                n_w=float(np.linalg.norm(root[:, 3:], 2)) * up,
                g_e=float(np.linalg.norm(inverse_root[:3, :], 2)) * up,  # ||E_epsᵀ P^-½||
                g_w=float(np.linalg.norm(inverse_root[3:, :], 2)) * up,
                v0=float(values[-1]) * (math.sin(theta / 2.0) ** 2 + (bounds.kjo * vel) ** 2),
                largest=float(values[-1]),
            ))
        for i, loop in enumerate(loops):
            for j, local in enumerate(self.orientation):
                for mu in np.geomspace(1e-3, 1e3, 7) if self.position else [1.0]:
                    key = (i, j, float(mu))
                    self.parameters.append(key)
                    self.initial[key] = math.inf if beyond else loop[4] + mu * local["v0"]
                    self.top[key] = mu / local["g_e"] ** 2 * (1.0 - 1e-9)  # |eps~| < 1
                    self.store[key] = (loop, local)

    def level(self, key, c, delta) -> _Level:
        loop, local = self.store[key]
        mu = key[2]
        b = self.b
        reach_q = math.sqrt(c / mu)  # sup sqrt(zᵀ P_q z) on the set
        e_max = local["g_e"] * reach_q
        if not e_max < 1.0:
            return _Level(False)
        w_bar = 1.0 - math.sqrt(1.0 - e_max**2)  # sup (1 - eta~)
        omega = local["g_w"] * reach_q  # sup |w~|
        # |r| <= (½ w̄ + ½ e_max) |w~| + ||w_d||_M |eps~| <= rho_r sqrt(zᵀ P_q z)
        rho_r = (0.5 * w_bar + 0.5 * e_max) * local["g_w"] + self.w_d * local["g_e"]
        k1, k2 = b.acceleration_gain, b.spin_gain
        kjp = b.kjp if self.position else 0.0
        h = np.array([2.0 * loop[2] * kjp, 2.0 * mu * local["n_w"] * b.kjo])
        a = np.array([k1 * loop[6], k1 * self.norm_kpo * local["g_e"]
                      + (k1 * self.gains.kv + k2 * (2.0 * self.w_d + omega)) * local["g_w"]])
        q = np.diag([loop[3], mu * (local["decay"] - 2.0 * local["n_e"] * rho_r)])
        q = q - delta * 0.5 * (np.outer(h, a) + np.outer(a, h))
        p = np.diag([1.0, mu])
        low = np.array([1.0, mu])
        if not self.position:
            q, p, h, low = q[1:, 1:], p[1:, 1:], h[1:], low[1:]
        rate = _rate(q, p)
        if not rate > 0:
            return _Level(False)
        eta = math.sqrt(float(np.sum(h**2 / low)))
        ultimate = delta * self.constant() * eta / rate
        return _Level(ultimate**2 < c, rate, ultimate)

    def constant(self) -> float:
        b = self.b
        return b.acceleration_gain * self.accel + b.spin_gain * self.w_d**2 + b.k_c * b.gravity

    def ultimate_within(self, state, delta):
        """The local certificate entered from a set where ``xᵀ P_g x <= v_p_max``,
        ``|eps~| <= e_max``, ``|w~| <= w_max`` and ``eta~ > 0`` (``state``, e.g. the global
        certificate's ultimate set, which trajectories enter): ``(parameter, level, result,
        (|p~|, w))`` with the smallest position bound, or None."""
        p_global, v_p_max, e_max, w_max, w = state
        if not w < 1.0:  # eta~ > 0 there: the local certificate's branch
            return None
        ratios = {}  # sup xᵀ P x / xᵀ P_g x = λ_max(P_g^-½ P P_g^-½)
        best = None
        for key in self.parameters:
            loop, local = self.store[key]
            c = key[2] * local["largest"] * (e_max**2 + w_max**2)
            if loop[7] is not None:
                if key[0] not in ratios:
                    values, vectors = np.linalg.eigh(p_global)
                    inverse_root = vectors @ np.diag(values**-0.5) @ vectors.T
                    ratios[key[0]] = float(np.linalg.eigvalsh(
                        inverse_root @ loop[7] @ inverse_root)[-1]) * (1 + 1e-9)
                c += ratios[key[0]] * v_p_max
            c *= 1.0 + 1e-6
            if not c < self.top[key]:
                continue
            result = self.level(key, c, delta)
            if not result.valid:
                continue
            c, result = self._shrink(key, c, result, delta)
            bounds = self.final_bounds(key, c, result, delta)
            if best is None or bounds[0 if self.position else 1] < best[3][0 if self.position
                                                                              else 1]:
                best = (key, c, result, bounds)
        return best

    def describe(self, key) -> dict[str, Any]:
        loop, local = self.store[key]
        return {"kind": "rac_local", "mu": float(key[2]), "P_q": local["matrix"].tolist(),
                "P_x": None if loop[7] is None else loop[7].tolist()}

    def readout(self, key, ultimate):
        loop, local = self.store[key]
        position = ultimate * math.sqrt(loop[5]) if self.position else 0.0
        sine = local["g_e"] * ultimate / math.sqrt(key[2])
        return position, (1.0 - math.sqrt(1.0 - sine**2)) if sine < 1.0 else 2.0


# ---------------------------------------------------------------------------- the proof
def prove_model_error_margin(
    chain: SerialChain,
    controller: str,
    gains: RmrcGains | RacGains | dict,
    task: str,
    trajectory: Trajectory,
    certificate: dict[str, Any] | None = None,
    *,
    payload_scale: float,
    tolerance_position_m: float,
    tolerance_orientation_deg: float,
    envelope: Envelope | None = None,
    final_q: np.ndarray | None = None,
) -> ModelErrorMargin:
    """The robustness margin of the certificates under a payload mismatch, and the proved
    ultimate bound on the task error for ``payload_scale`` (``docs/model_error.md``).

    ``chain`` is the plant; the controller's model is ``chain.with_payload_scale(s)``.
    ``certificate`` (``proofs.suite.prove(...).certificate``) supplies ``kJp``, ``kJo`` and
    ``w_d_max`` when present (they are recomputed otherwise, and must agree). ``envelope`` is
    the initial-error box (None: start at zero error). ``final_q`` (joints at the trajectory's
    final pose) enables the steady-error estimate.
    """
    if controller not in ("rmrc", "rac"):
        raise ModelErrorInputError(
            f"controller: expected 'rmrc' or 'rac', found {controller!r}"
        )
    if task not in ("pose", "position", "orientation"):
        raise ModelErrorInputError(
            f"task: expected 'pose', 'position' or 'orientation', found {task!r}"
        )
    for name, value in (("payload_scale", payload_scale),
                        ("tolerance_position_m", tolerance_position_m),
                        ("tolerance_orientation_deg", tolerance_orientation_deg)):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)) or not (
            math.isfinite(value) and value >= 0
        ):
            raise ModelErrorInputError(
                f"{name}: expected a finite non-negative number, found {value!r}"
            )
    if isinstance(gains, dict):
        gains = build_gains(controller, task, dict(gains), chain.dof)
    expected = RmrcGains if controller == "rmrc" else RacGains
    if not isinstance(gains, expected):
        raise ModelErrorInputError(
            f"gains: controller {controller!r} needs {expected.__name__}, found "
            f"{type(gains).__name__}"
        )
    scale = float(payload_scale)
    delta = abs(scale - 1.0)
    common = dict(
        controller=controller, task=task, payload_scale=scale,
        tolerance_position_m=float(tolerance_position_m),
        tolerance_orientation_deg=float(tolerance_orientation_deg),
    )

    def unsupported(reason: str, ingredients=()) -> ModelErrorMargin:
        return ModelErrorMargin(
            margin=0.0, payload_range=(1.0, 1.0), ultimate_position_m=None,
            ultimate_orientation_deg=None, invariant=False, ingredients=tuple(ingredients),
            unsupported=reason, **common,
        )

    try:
        bounds = payload_bounds(chain)
    except ModelError as exc:
        return unsupported(str(exc))
    ingredients = list(bounds.ingredients)
    if certificate:
        for key, mine in (("kJp", bounds.kjp), ("kJo", bounds.kjo)):
            theirs = certificate.get(key)
            if theirs is not None and not math.isclose(theirs, mine, rel_tol=1e-9):
                raise ModelErrorInputError(
                    f"certificate.{key}: expected the proved bound of this chain ({mine:.12g}), "
                    f"found {theirs!r}"
                )
    # A partial task controls only some rows of J a; the payload feels all of them unless the
    # tool point never moves (J_p ≡ 0: an orientation task at the wrist centre).
    if task == "position" or (task == "orientation" and bounds.kjp > 0.0):
        return unsupported(
            f"a {task} task leaves rows of J a uncontrolled, and bounding them needs a proved "
            "bound on J⁺ along the motion", ingredients,
        )
    if not math.isfinite(bounds.speed):
        return unsupported("the arm declares no joint velocity limits, so |q̇| is not bounded",
                           ingredients)
    if not (math.isfinite(bounds.k_c) and math.isfinite(bounds.k_o)):
        return unsupported("no positive lower bound of λ_min(M)", ingredients)
    accel, w_d, exact = _desired_bounds(trajectory)
    ingredients.append(Ingredient(
        "desired_acceleration", accel, exact,
        "sup |[p̈_d; ẇ_d]| in closed form or a proved bound" if exact
        else "sampled (squad): an estimate",
    ))
    ingredients.append(Ingredient(
        "w_d_max", w_d, exact,
        "sup |w_d| in closed form or a proved bound" if exact else "numerical (squad)"
    ))
    if controller == "rmrc":
        analyses: list[_Analysis] = [_RmrcAnalysis(gains, bounds, accel, w_d, envelope, task)]
    else:
        first = _RacAnalysis(gains, bounds, accel, w_d, envelope, task)
        analyses = [first, _RacLocalAnalysis(gains, bounds, accel, w_d, envelope, task,
                                             first.loops)]
    margins = [a.margin() if a.parameters else 0.0 for a in analyses]
    margin = max(margins)
    payload_range = (max(0.0, 1.0 - margin), 1.0 + margin)
    within = _tolerance_margin(analyses, margin, task, tolerance_position_m,
                               tolerance_orientation_deg)
    ultimate_p = ultimate_o = settle = None
    invariant = False
    parameters: dict[str, float] = {"D0": analyses[0].constant()}
    lyapunov: dict[str, Any] = {}
    if delta == 0.0:
        invariant = margin > 0.0
        ultimate_p = 0.0 if task == "pose" else None
        ultimate_o = 0.0
    else:
        # Every valid certificate bounds the same trajectories: keep the smallest bounds.
        found = [(a, a.ultimate(delta)) for a in analyses if a.parameters]
        found = [(a, best) for a, best in found if best is not None]
        if found:
            analysis, best = min(found, key=lambda item: item[1][0])
            _, parameter, result, start_level, start, _ = best
            position = min(b[5][0] for _, b in found)
            w = min(b[5][1] for _, b in found)
            if controller == "rac" and found[0][0] is analyses[0]:
                # Chain: the global certificate's ultimate set is entered, and from there a
                # local one applies when its invariant set contains it.
                global_best = found[0][1]
                state = analyses[0].final_state(global_best[1], global_best[2].ultimate)
                chained = analyses[1].ultimate_within(state, delta)
                if chained is not None:
                    position, w = min(position, chained[3][0]), min(w, chained[3][1])
                    parameters["chained_local_level"] = chained[1]
            invariant = True
            ultimate_p = position if task == "pose" else None
            ultimate_o = _orientation_angle_deg(w)
            parameters.update(rate=result.rate, ultimate_sqrt_V=result.ultimate,
                              level=start_level, level_rate=start.rate)
            lyapunov = analysis.describe(parameter)
            settle = _settle(analysis, parameter, start_level, start,
                             tolerance_position_m, tolerance_orientation_deg, task)
    steady = None
    if final_q is not None and delta > 0:
        steady = steady_error_estimate(chain, controller, gains, final_q, scale)
    return ModelErrorMargin(
        margin=margin, payload_range=payload_range, tolerance_margin=within,
        ultimate_position_m=ultimate_p,
        ultimate_orientation_deg=ultimate_o, invariant=invariant,
        ingredients=tuple(ingredients), settle_time_s=settle, steady_error_estimate=steady,
        parameters=parameters, lyapunov=lyapunov, **common,
    )


def _tolerance_margin(analyses, margin, task, tolerance_position_m, tolerance_orientation_deg):
    """Largest ``|s − 1| <= margin`` found whose proved ultimate bound meets the tolerance, or
    0. The bound grows with ``|s − 1|`` (the disturbance bound is proportional to it), about
    linearly while small: from the bound at the margin, the linear estimate is tried, then
    halved until it meets (a few evaluations; what is reported is a value that meets)."""
    def bounds(delta: float):
        found = [a.ultimate(delta) for a in analyses if a.parameters]
        found = [b for b in found if b is not None]
        if not found:
            return None
        return (min(b[5][0] for b in found),
                _orientation_angle_deg(min(b[5][1] for b in found)))

    def meets(values) -> bool:
        return values is not None and (task != "pose" or values[0] <= tolerance_position_m) \
            and values[1] <= tolerance_orientation_deg

    if not margin > 0:
        return 0.0
    top = margin * (1 - 1e-9)
    at_top = bounds(top)
    if meets(at_top):
        return top
    if at_top is None:
        return 0.0
    ratios = [tolerance_orientation_deg / at_top[1] if at_top[1] > 0 else 1.0]
    if task == "pose" and at_top[0] > 0:
        ratios.append(tolerance_position_m / at_top[0])
    delta, failing = top * min(1.0, *ratios) * 0.999, top
    for _ in range(8):
        if meets(bounds(delta)):
            break
        delta, failing = 0.5 * delta, delta
    else:
        return 0.0
    # Refine between the value that meets and the one that does not (geometric steps; the
    # RAC's analyses cost ~0.4 s an evaluation, so fewer there).
    steps = 3 if any(isinstance(a, _RacAnalysis) for a in analyses) else 6
    for _ in range(steps):
        middle = math.sqrt(delta * failing)
        delta, failing = (middle, failing) if meets(bounds(middle)) else (delta, middle)
    return delta


def _settle(analysis, parameter, level, start, tol_p, tol_deg, task) -> float | None:
    """A proved time after which the tolerance holds: on ``{V <= level}``, ``sqrt(V)`` obeys
    ``W' <= -γ/2 (W - W_∞)``, so ``W(t) <= W_∞ + (W_0 - W_∞) e^{-γ t / 2}``; the tolerance
    holds once ``W`` is below the largest ``W*`` whose read-out is within it (bisection: the
    read-outs increase with ``W``)."""
    w_tol = 1.0 - math.cos(math.radians(tol_deg) / 2.0)

    def within(w_value: float) -> bool:
        position, w = analysis.readout(parameter, w_value)
        return w <= w_tol and (task != "pose" or position <= tol_p)

    w0, ultimate, rate = math.sqrt(level), start.ultimate, start.rate
    if not within(ultimate * (1.0 + 1e-9)):
        return None
    if within(w0):
        return 0.0
    low, high = ultimate, w0
    for _ in range(100):
        middle = 0.5 * (low + high)
        if within(middle):
            low = middle
        else:
            high = middle
    if not low > ultimate:
        return None
    return 2.0 / rate * math.log((w0 - ultimate) / (low - ultimate))


def steady_error_estimate(
    chain: SerialChain, controller: str, gains, q: np.ndarray, scale: float
) -> dict[str, float] | None:
    """Task error of the perturbed loop at rest at ``q`` (an estimate; square ``J``):
    ``a = M̂⁻¹ (g - ĝ) = -(s - 1) M̂⁻¹ g_pay``; RMRC ``[Kp p~; Ko eps~] = J Kv⁻¹ a``, RAC
    ``[Kpp p~; Kpo eps~] = J a`` (at rest ``v_d = v~``, ``v_d_dot = 0``)."""
    q = chain.check_q(q, "final_q")
    if chain.dof != 6:
        return None
    model = chain.with_payload_scale(scale)
    m_hat = mass_matrix(model, q)
    a = -(scale - 1.0) * np.linalg.solve(m_hat, payload_gravity(chain, q))
    jac = chain.jacobian(q)
    if controller == "rmrc":
        task = jac @ np.linalg.solve(gains.Kv, a)
        p_err = np.linalg.solve(gains.Kp, task[:3])
        eps = np.linalg.solve(gains.Ko, task[3:])
    else:
        task = jac @ a
        p_err = np.linalg.solve(gains.Kpp, task[:3])
        eps = np.linalg.solve(gains.Kpo, task[3:])
    sine = min(float(np.linalg.norm(eps)), 1.0)
    return {"position_m": float(np.linalg.norm(p_err)),
            "orientation_deg": math.degrees(2.0 * math.asin(sine))}
