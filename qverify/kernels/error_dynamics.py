"""Batched RK4 of the reduced error dynamics, for the empirical region-of-attraction sampler.

Compiled mirror of the numpy path of :mod:`qverify.proofs.roa` (``_rmrc_chunk``,
``_rac_chunk``), whose right-hand sides are :func:`qverify.error_dynamics.rmrc_error_rates`
and :func:`qverify.error_dynamics.rac_orientation_rates`. Each initial state is integrated
on its own (one thread per chunk of states, ``numba.prange``), with the reference's step
schedule, its RK4 stage arithmetic, and ``xi~`` renormalised onto S^3 after every step.

* RMRC, Eq. (57) of Campa & Camarillo (2008), state ``(p~, eta~, eps~)`` with a frozen
  Jacobian and constant ``w_d``. The velocity error is the exact solution of ``v~' = -Kv v~``,
  ``v~(t) = V exp(-Λ (t0 + t)) V^T v~(0)`` with ``Kv = V Λ V^T``: only ``J_p v~(t)`` and
  ``J_o v~(t)`` enter, so the kernel takes the modal coordinates ``m = V^T v~(0)`` per state,
  the coupling ``[J_p; J_o] V`` (6, n) and the table ``exp(-Λ (t0 + τ))`` at the schedule's
  stage times ``τ`` (shared by every state: :func:`stage_times`). ``m`` is formed per state
  in the kernel, so a state's result does not depend on how the batch is split.
* RAC orientation loop, Eq. (62) with (47), state ``(eta~, eps~, w~)``, fixed step.

Quaternions are wxyz (``xi~ = [eta~, eps~]``), angular velocities in the base frame, as in
the references. The Lyapunov values stay numpy (:mod:`qverify.error_dynamics`): the sampler
evaluates them once per state, vectorised, which costs a fraction of a percent of the run.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from qverify.kernels import launch_worker_threads, signals_held

__all__ = ["stage_times", "rmrc_rk4_batch", "rac_rk4_batch", "integrate_rmrc", "integrate_rac"]


def stage_times(steps: np.ndarray) -> np.ndarray:
    """The RK4 stage times ``[t_0, t_0 + h_0/2, t_1, t_1 + h_1/2, ..., t_N]`` (2N + 1) of a
    schedule, accumulated as the reference integrator accumulates them."""
    times = np.empty(2 * len(steps) + 1)
    t = 0.0
    for k, h in enumerate(steps):
        times[2 * k] = t
        times[2 * k + 1] = t + 0.5 * h
        t += h
    times[-1] = t
    return times


@njit(cache=True, error_model="numpy")
def _rmrc_rates(p, e, s, jp, jo, kp, ko, wd):
    """(57): ``p~' = -Kp p~ + J_p v~``, ``eta~' = 1/2 eps~^T y``,
    ``eps~' = -1/2 (eta~ y + eps~ × y) - eps~ × w_d``, ``y = Ko eps~ - J_o v~``.
    3-vectors and row-major 3×3 matrices are tuples (no array references per call)."""
    y0 = (ko[0] * s[0] + ko[1] * s[1] + ko[2] * s[2]) - jo[0]
    y1 = (ko[3] * s[0] + ko[4] * s[1] + ko[5] * s[2]) - jo[1]
    y2 = (ko[6] * s[0] + ko[7] * s[1] + ko[8] * s[2]) - jo[2]
    dp = (
        -(kp[0] * p[0] + kp[1] * p[1] + kp[2] * p[2]) + jp[0],
        -(kp[3] * p[0] + kp[4] * p[1] + kp[5] * p[2]) + jp[1],
        -(kp[6] * p[0] + kp[7] * p[1] + kp[8] * p[2]) + jp[2],
    )
    de = 0.5 * (s[0] * y0 + s[1] * y1 + s[2] * y2)
    ds = (
        -0.5 * (e * y0 + (s[1] * y2 - s[2] * y1)) - (s[1] * wd[2] - s[2] * wd[1]),
        -0.5 * (e * y1 + (s[2] * y0 - s[0] * y2)) - (s[2] * wd[0] - s[0] * wd[2]),
        -0.5 * (e * y2 + (s[0] * y1 - s[1] * y0)) - (s[0] * wd[1] - s[1] * wd[0]),
    )
    return dp, de, ds


@njit(cache=True, error_model="numpy")
def _axpy(x, c, k):
    return (x[0] + c * k[0], x[1] + c * k[1], x[2] + c * k[2])


@njit(cache=True, error_model="numpy")
def _combine(x, c, a, b, d, f):
    """``x + c (a + 2 b + 2 d + f)`` per entry: the RK4 update, in the reference's order."""
    return (
        x[0] + c * (a[0] + 2 * b[0] + 2 * d[0] + f[0]),
        x[1] + c * (a[1] + 2 * b[1] + 2 * d[1] + f[1]),
        x[2] + c * (a[2] + 2 * b[2] + 2 * d[2] + f[2]),
    )


@njit(cache=True, error_model="numpy")
def _rmrc_run(b, p_err, eta_err, eps_err, v_err, vectors, coupling, decay, kp, ko, w_d, steps,
              modal, jv, p_out, eta_out, eps_out):  # fmt: skip
    """One state of :func:`rmrc_rk4_batch`; ``modal`` (n,) and ``jv`` (2N + 1, 6) are
    scratch."""
    n = v_err.shape[1]
    for i in range(n):  # m = V^T v~(0)
        total = 0.0
        for j in range(n):
            total += v_err[b, j] * vectors[j, i]
        modal[i] = total
    # J v~(τ) at every stage time: sum_i ([J_p; J_o] V)[r, i] m_i exp(-λ_i (t0 + τ)).
    for j in range(decay.shape[0]):
        for r in range(6):
            jv[j, r] = 0.0
        for i in range(n):
            u = modal[i] * decay[j, i]
            for r in range(6):
                jv[j, r] += coupling[r, i] * u
    p = (p_err[b, 0], p_err[b, 1], p_err[b, 2])
    e = eta_err[b]
    s = (eps_err[b, 0], eps_err[b, 1], eps_err[b, 2])
    wd = (w_d[b, 0], w_d[b, 1], w_d[b, 2])
    for k in range(steps.shape[0]):
        h = steps[k]
        half = 0.5 * h
        j0, j1, j2 = 2 * k, 2 * k + 1, 2 * k + 2
        jp0 = (jv[j0, 0], jv[j0, 1], jv[j0, 2])
        jo0 = (jv[j0, 3], jv[j0, 4], jv[j0, 5])
        jp1 = (jv[j1, 0], jv[j1, 1], jv[j1, 2])
        jo1 = (jv[j1, 3], jv[j1, 4], jv[j1, 5])
        jp2 = (jv[j2, 0], jv[j2, 1], jv[j2, 2])
        jo2 = (jv[j2, 3], jv[j2, 4], jv[j2, 5])
        ap, ae, as_ = _rmrc_rates(p, e, s, jp0, jo0, kp, ko, wd)
        bp, be, bs = _rmrc_rates(
            _axpy(p, half, ap), e + half * ae, _axpy(s, half, as_), jp1, jo1, kp, ko, wd
        )
        cp, ce, cs = _rmrc_rates(
            _axpy(p, half, bp), e + half * be, _axpy(s, half, bs), jp1, jo1, kp, ko, wd
        )
        dp, de, ds = _rmrc_rates(
            _axpy(p, h, cp), e + h * ce, _axpy(s, h, cs), jp2, jo2, kp, ko, wd
        )
        sixth = h / 6.0
        p = _combine(p, sixth, ap, bp, cp, dp)
        e = e + sixth * (ae + 2 * be + 2 * ce + de)
        s = _combine(s, sixth, as_, bs, cs, ds)
        norm = np.sqrt(e**2 + (s[0] ** 2 + s[1] ** 2 + s[2] ** 2))
        e = e / norm
        s = (s[0] / norm, s[1] / norm, s[2] / norm)
    for i in range(3):
        p_out[b, i] = p[i]
        eps_out[b, i] = s[i]
    eta_out[b] = e


@njit(cache=True, parallel=True, error_model="numpy")
def rmrc_rk4_batch(p_err, eta_err, eps_err, v_err, vectors, coupling, decay, Kp, Ko, w_d,
                   steps, threads):  # fmt: skip  # noqa: N803
    """RK4 of (57) over ``steps`` (N,) from B states ``p_err`` (B, 3), ``eta_err`` (B,),
    ``eps_err`` (B, 3), ``v_err`` (B, n), ``w_d`` (B, 3); ``Kv = V Λ V^T`` with ``vectors``
    ``V`` (n, n), ``coupling`` (6, n) ``[J_p; J_o] V`` and ``decay`` (2N + 1, n)
    ``exp(-λ (t0 + τ))`` at :func:`stage_times`.
    ``threads``: chunks (``launch_worker_threads()``). Returns the final ``(p~, eta~, eps~)``.
    """
    batch = p_err.shape[0]
    p_out = np.empty((batch, 3))
    eta_out = np.empty(batch)
    eps_out = np.empty((batch, 3))
    kp = (Kp[0, 0], Kp[0, 1], Kp[0, 2], Kp[1, 0], Kp[1, 1], Kp[1, 2], Kp[2, 0], Kp[2, 1], Kp[2, 2])
    ko = (Ko[0, 0], Ko[0, 1], Ko[0, 2], Ko[1, 0], Ko[1, 1], Ko[1, 2], Ko[2, 0], Ko[2, 1], Ko[2, 2])
    chunks = max(1, min(batch, threads))
    # One chunk per thread, each with its own copies of the shared read-only inputs (shared
    # arrays contend for their reference counts across cores; kernels/integrate.py).
    for c in prange(chunks):
        coupling_c, decay_c, steps_c = coupling.copy(), decay.copy(), steps.copy()
        vectors_c = vectors.copy()
        modal = np.empty(vectors.shape[0])
        jv = np.empty((decay.shape[0], 6))
        for b in range(c, batch, chunks):
            _rmrc_run(b, p_err, eta_err, eps_err, v_err, vectors_c, coupling_c, decay_c, kp, ko,
                      w_d, steps_c, modal, jv, p_out, eta_out, eps_out)  # fmt: skip
    return p_out, eta_out, eps_out


@njit(cache=True, error_model="numpy")
def _rac_rates(e, s, w, kpo, kv, wd):
    """(62) with (47): ``eta~' = -1/2 eps~^T w~``, ``eps~' = 1/2 (eta~ w~ + eps~ × w~) -
    eps~ × w_d``, ``w~' = -kv w~ - Kpo eps~``."""
    de = -0.5 * (s[0] * w[0] + s[1] * w[1] + s[2] * w[2])
    ds = (
        0.5 * (e * w[0] + (s[1] * w[2] - s[2] * w[1])) - (s[1] * wd[2] - s[2] * wd[1]),
        0.5 * (e * w[1] + (s[2] * w[0] - s[0] * w[2])) - (s[2] * wd[0] - s[0] * wd[2]),
        0.5 * (e * w[2] + (s[0] * w[1] - s[1] * w[0])) - (s[0] * wd[1] - s[1] * wd[0]),
    )
    dw = (
        -kv * w[0] - (kpo[0] * s[0] + kpo[1] * s[1] + kpo[2] * s[2]),
        -kv * w[1] - (kpo[3] * s[0] + kpo[4] * s[1] + kpo[5] * s[2]),
        -kv * w[2] - (kpo[6] * s[0] + kpo[7] * s[1] + kpo[8] * s[2]),
    )
    return de, ds, dw


@njit(cache=True, error_model="numpy")
def _rac_run(b, eta_err, eps_err, w_err, kpo, kv, w_d, h, count, eta_out, eps_out, w_out):
    """One state of :func:`rac_rk4_batch`."""
    e = eta_err[b]
    s = (eps_err[b, 0], eps_err[b, 1], eps_err[b, 2])
    w = (w_err[b, 0], w_err[b, 1], w_err[b, 2])
    wd = (w_d[b, 0], w_d[b, 1], w_d[b, 2])
    half = 0.5 * h
    sixth = h / 6.0
    for _ in range(count):
        ae, as_, aw = _rac_rates(e, s, w, kpo, kv, wd)
        be, bs, bw = _rac_rates(e + half * ae, _axpy(s, half, as_), _axpy(w, half, aw), kpo,
                                kv, wd)  # fmt: skip
        ce, cs, cw = _rac_rates(e + half * be, _axpy(s, half, bs), _axpy(w, half, bw), kpo,
                                kv, wd)  # fmt: skip
        de, ds, dw = _rac_rates(e + h * ce, _axpy(s, h, cs), _axpy(w, h, cw), kpo, kv, wd)
        e = e + sixth * (ae + 2 * be + 2 * ce + de)
        s = _combine(s, sixth, as_, bs, cs, ds)
        w = _combine(w, sixth, aw, bw, cw, dw)
        norm = np.sqrt(e**2 + (s[0] ** 2 + s[1] ** 2 + s[2] ** 2))
        e = e / norm
        s = (s[0] / norm, s[1] / norm, s[2] / norm)
    eta_out[b] = e
    for i in range(3):
        eps_out[b, i] = s[i]
        w_out[b, i] = w[i]


@njit(cache=True, parallel=True, error_model="numpy")
def rac_rk4_batch(eta_err, eps_err, w_err, Kpo, kv, w_d, step, count, threads):  # noqa: N803
    """RK4 of (62) over ``count`` steps of ``step`` from B states ``eta_err`` (B,),
    ``eps_err`` (B, 3), ``w_err`` (B, 3), ``w_d`` (B, 3); ``Kpo`` (3, 3), ``kv`` scalar.
    Returns the final ``(eta~, eps~, w~)``."""
    batch = eta_err.shape[0]
    eta_out = np.empty(batch)
    eps_out = np.empty((batch, 3))
    w_out = np.empty((batch, 3))
    kpo = (
        Kpo[0, 0], Kpo[0, 1], Kpo[0, 2], Kpo[1, 0], Kpo[1, 1], Kpo[1, 2], Kpo[2, 0], Kpo[2, 1],
        Kpo[2, 2],
    )  # fmt: skip
    chunks = max(1, min(batch, threads))
    for c in prange(chunks):
        for b in range(c, batch, chunks):
            _rac_run(b, eta_err, eps_err, w_err, kpo, kv, w_d, step, count, eta_out, eps_out,
                     w_out)  # fmt: skip
    return eta_out, eps_out, w_out


# ----------------------------------------------------------------------------- Python side
def _rows(x) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=np.float64)


def integrate_rmrc(p_err, eta_err, eps_err, v_err, Kp, Ko, Kv, j_p, j_o, w_d, steps,  # noqa: N803
                   start: float = 0.0, threads: int | None = None):  # fmt: skip
    """(57) from B states over the schedule ``steps``, ``v~`` continuing from time ``start``:
    the compiled counterpart of ``qverify.proofs.roa._rmrc_chunk``. Returns final
    ``(p~, eta~, eps~)``."""
    steps = _rows(steps)
    values, vectors = np.linalg.eigh(Kv)
    coupling = _rows(np.vstack([j_p, j_o]) @ vectors)
    decay = _rows(np.exp(-values[None, :] * (start + stage_times(steps))[:, None]))
    return rmrc_rk4_batch(
        _rows(p_err), _rows(eta_err), _rows(eps_err), _rows(v_err), _rows(vectors), coupling,
        decay, _rows(Kp), _rows(Ko), _rows(w_d), steps, int(threads or launch_worker_threads()),
    )  # fmt: skip


def integrate_rac(eta_err, eps_err, w_err, Kpo, kv, w_d, horizon: float, step: float,  # noqa: N803
                  threads: int | None = None):  # fmt: skip
    """(62) from B states over ``ceil(horizon / step)`` equal steps summing to ``horizon``:
    the compiled counterpart of ``qverify.proofs.roa._rac_chunk``. Returns final
    ``(eta~, eps~, w~)``."""
    count = int(np.ceil(horizon / step))
    return rac_rk4_batch(
        _rows(eta_err), _rows(eps_err), _rows(w_err), _rows(Kpo), float(kv), _rows(w_d),
        horizon / count, count, int(threads or launch_worker_threads()),
    )  # fmt: skip

# Signals wait for these parallel kernels (see qverify.kernels.signals_held).
rmrc_rk4_batch = signals_held(rmrc_rk4_batch)
rac_rk4_batch = signals_held(rac_rk4_batch)
