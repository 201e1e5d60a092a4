"""Compiled (numba) kernels: the fast path beside the numpy reference they mirror.

Each module here repeats, in ``@njit(cache=True)`` code, math whose readable reference
lives elsewhere in qverify, and ``tests/test_kernels.py`` holds every kernel to that reference
(1e-12 on random inputs, every bundled arm):

* :mod:`qverify.kernels.kinematics` — continuous-lift forward kinematics (position and wxyz
  quaternion), the geometric Jacobian ``J = [J_p; J_o]`` (27) and the exact
  ``J_dot(q, q_dot)``; reference :class:`qverify.kinematics.SerialChain` and
  :class:`qverify._scalar_kinematics.ScalarChain`. Also batched forward kinematics.
* :mod:`qverify.kernels.control` — the RMRC law (50), (52)-(54) corrected and the RAC law
  (60) corrected with the self-motion damping of a redundant arm, with the hybrid lift's
  ``h``; reference :mod:`qverify.control_laws`.
* :mod:`qverify.kernels.integrate` — batched fixed-step RK4 of the full-arm closed loop
  under ideal inverse dynamics (``q_ddot`` is the commanded acceleration), parallel over
  initial states, with per-run monitors (joint limits, ``sigma_min``, the Lyapunov functions
  of Section 5 and the certified decay); reference: scipy's DOP853 on the numpy laws, and Drake.
* :mod:`qverify.kernels.dynamics` — recursive Newton–Euler inverse dynamics (38) with the
  reflected rotor inertia, for the torque monitor; reference Drake's ``CalcInverseDynamics``
  and Pinocchio's ``rnea``.
* :mod:`qverify.kernels.placement` — batched continuation IK placing initial task errors on
  the continuous lift (for the falsification); reference
  :func:`qverify.systems.simulation.initial_state_from_error`.
* :mod:`qverify.kernels.vertex_bounds` — the certified ``||J(w)||^2`` at the vertex tuples
  of the Jacobian branch and bound; reference ``qverify.proofs.jacobian_bounds``'s numpy
  ``_vertex_norms_squared``.
* :mod:`qverify.kernels.error_dynamics` — batched RK4 of the reduced error dynamics (57) and
  (62) for the ROA sampler; reference ``qverify.proofs.roa._rmrc_chunk`` / ``_rac_chunk``.

Conventions are those of the references: quaternions scalar first (wxyz), angular
velocities in the base frame, twists and Jacobian rows in the paper's order ``[v; w]``.
Kernels use ``error_model="numpy"`` (a zero division gives inf/nan, as in numpy, instead of
a Python exception; the integrator's divergence monitor reports it) and never ``fastmath``,
so they round like the numpy reference.

This package imports nothing heavy at package import (it only checks that the kernel cache
matches the sources: :func:`_drop_stale_cache`), so ``import qverify`` (and even
``import qverify.kernels``) does not load numba; the submodules do. The first call of each
kernel compiles it (seconds); ``cache=True`` stores the machine code next to the source,
so later processes load it instead.
"""

import hashlib as _hashlib
from pathlib import Path as _Path


def _drop_stale_cache() -> None:
    """numba keys a cached kernel to its own file's timestamp, not to the kernels it inlines
    from other files, so after an edit or an upgrade of one module a caller cached in another
    would keep the old code. One stamp over every kernel source drops the whole cache when any
    of them changes (a read-only install keeps numba's behaviour)."""
    here = _Path(__file__).resolve().parent
    digest = _hashlib.sha256()
    for source in sorted(here.glob("*.py")):
        digest.update(source.name.encode() + source.read_bytes())
    cache = here / "__pycache__"
    stamp = cache / "qverify-kernels.sha256"
    try:
        if stamp.is_file() and stamp.read_text() == digest.hexdigest():
            return
        cache.mkdir(exist_ok=True)
        for stale in (*cache.glob("*.nbi"), *cache.glob("*.nbc")):
            stale.unlink(missing_ok=True)
        stamp.write_text(digest.hexdigest())
    except OSError:
        pass


_drop_stale_cache()


def signals_held(kernel):
    """``kernel`` (a numba dispatcher) called with SIGINT/SIGTERM held back and delivered when
    it returns (:class:`qverify.signals.SignalsHeld`: a signal's exception raised inside a
    kernel call corrupts it). Ctrl-C thus waits for the call; callers keep calls short."""
    import functools

    from qverify.signals import SignalsHeld

    @functools.wraps(kernel)
    def call(*args, **kwargs):
        with SignalsHeld():
            return kernel(*args, **kwargs)

    call.kernel = kernel
    return call


def launch_worker_threads() -> int:
    """numba's worker threads (started on first use, with SIGINT/SIGTERM held back) and
    return their number."""
    import numba

    from qverify.signals import SignalsHeld

    with SignalsHeld():
        return numba.get_num_threads()
