"""The compiled error-dynamics kernels (qverify.kernels.error_dynamics) against the numpy
reference integrator of the ROA sampler, and the sampler's stratified density against the
closed-form Lyapunov values of its regions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from qverify.proofs import roa

from qverify.gains import RacGains, RmrcGains
from qverify.kernels import error_dynamics as ked

TOL = 1e-12


def _spd(rng, size, low, high):
    """A random symmetric positive-definite matrix with eigenvalues in [low, high]."""
    basis, _ = np.linalg.qr(rng.normal(size=(size, size)))
    return basis @ np.diag(rng.uniform(low, high, size)) @ basis.T


def _states(rng, count, dof, scale_max=2.0):
    envelope = roa.Envelope(0.05, math.radians(60), 0.5)
    _, _, p, eta, eps, v = roa.sample_initial_states(
        envelope, count, dof, int(rng.integers(1 << 30)), scale_max
    )
    return p, eta, eps, v, roa._random_unit(rng, count, 3) * rng.uniform(0.0, 2.0)


@pytest.mark.parametrize("dof", [6, 7])
def test_rmrc_kernel_matches_the_numpy_reference(dof):
    rng = np.random.default_rng(dof)
    for trial in range(3):
        gains = RmrcGains(_spd(rng, 3, 2, 20), _spd(rng, 3, 2, 20), _spd(rng, dof, 10, 60))
        j_p, j_o = rng.normal(size=(3, dof)), rng.normal(size=(3, dof))
        p, eta, eps, v, w_d = _states(rng, 150, dof)
        horizon, first, largest = 2.0, 1e-3, 0.05
        # The fast pass from t = 0, then an extension from t0 = horizon (v~ continues).
        for args in (
            (p, eta, eps, v, gains, j_p, j_o, w_d, horizon, first, largest),
            (p, eta, eps, v, gains, j_p, j_o, w_d, horizon, largest, largest, horizon),
        ):
            reference = roa._rmrc_chunk(args)
            compiled = roa._rmrc_chunk_compiled(args)
            for name, a, b in zip(("p~", "eta~", "eps~"), compiled, reference, strict=True):
                assert a.shape == b.shape
                assert np.max(np.abs(a - b)) <= TOL, (dof, trial, name)
            assert not np.allclose(reference[0], p)  # the states did move


@pytest.mark.parametrize("dof", [6, 7])
def test_rac_kernel_matches_the_numpy_reference(dof):
    # The RAC's orientation loop (62) has no joint dimension; dof only seeds the draw.
    rng = np.random.default_rng(10 + dof)
    for _ in range(3):
        kpo, kv = _spd(rng, 3, 10, 120), float(rng.uniform(5, 25))
        _, eta, eps, w, w_d = _states(rng, 150, 3)
        args = (eta, eps, w * 2.0, kpo, kv, w_d, 3.0, 0.02)
        reference = roa._rac_chunk(args)
        compiled = roa._rac_chunk_compiled(args)
        for a, b in zip(compiled, reference, strict=True):
            assert np.max(np.abs(a - b)) <= TOL
        norm = compiled[0] ** 2 + np.sum(compiled[1] ** 2, axis=1)
        assert np.max(np.abs(norm - 1.0)) < 1e-14  # renormalised onto S^3


def test_kernels_do_not_depend_on_the_thread_split():
    """Each state is integrated on its own: any chunking gives the same bits."""
    rng = np.random.default_rng(3)
    dof = 7
    gains = RmrcGains(_spd(rng, 3, 2, 20), _spd(rng, 3, 2, 20), _spd(rng, dof, 10, 60))
    j_p, j_o = rng.normal(size=(3, dof)), rng.normal(size=(3, dof))
    p, eta, eps, v, w_d = _states(rng, 101, dof)
    steps = roa._step_schedule(1.0, 1e-3, 0.05)
    runs = [
        ked.integrate_rmrc(p, eta, eps, v, gains.Kp, gains.Ko, gains.Kv, j_p, j_o, w_d, steps,
                           threads=threads)  # fmt: skip
        for threads in (1, 2, 7)
    ]
    single = [
        ked.integrate_rmrc(p[i : i + 1], eta[i : i + 1], eps[i : i + 1], v[i : i + 1], gains.Kp,
                           gains.Ko, gains.Kv, j_p, j_o, w_d[i : i + 1], steps, threads=1)
        for i in (0, 50, 100)
    ]  # fmt: skip
    for run in runs[1:]:
        for a, b in zip(run, runs[0], strict=True):
            assert np.array_equal(a, b)
    for i, one in zip((0, 50, 100), single, strict=True):
        assert np.array_equal(one[0][0], runs[0][0][i])


def test_stage_times_accumulate_as_the_reference_integrator():
    steps = roa._step_schedule(1.0, 1e-3, 0.05)
    times = ked.stage_times(steps)
    assert times.shape == (2 * len(steps) + 1,)
    assert times[-1] == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(times[1::2], times[0:-1:2] + 0.5 * steps, rtol=0, atol=1e-15)


def _puma_like_rmrc():
    rng = np.random.default_rng(0)
    gains = RmrcGains.from_values(8, 8, 40, 6)
    j_p, j_o = 0.3 * rng.normal(size=(3, 6)), 0.4 * rng.normal(size=(3, 6))
    return gains, roa.RmrcRegion(50.0, "condition_59"), j_p, j_o


def test_compiled_and_numpy_engines_agree_in_the_sampler():
    gains, region, j_p, j_o = _puma_like_rmrc()
    envelope = roa.Envelope(0.05, math.radians(45), 0.5)
    runs = [
        roa.sample_rmrc_convergence(
            gains, region, envelope, j_p, j_o, 0.5, count=300, scale_max=4.0, workers=1,
            engine=engine, density="stratified",
        )
        for engine in ("numpy", "compiled")
    ]  # fmt: skip
    assert np.array_equal(runs[0].converged, runs[1].converged)
    assert np.array_equal(runs[0].scale, runs[1].scale)
    rac = RacGains.from_values(100, 20, 100, 20)
    rac_region = roa.RacRegion(0.05, rac.Kpo, 1.7)
    rac_runs = [
        roa.sample_rac_convergence(rac, rac_region, envelope, 0.5, count=300, scale_max=4.0,
                                   workers=1, engine=engine)
        for engine in ("numpy", "compiled")
    ]  # fmt: skip
    assert np.array_equal(rac_runs[0].converged, rac_runs[1].converged)
    with pytest.raises(ValueError, match="engine"):
        roa.sample_rac_convergence(rac, rac_region, envelope, 0.5, count=10, engine="fortran")


def test_a_compiled_pass_in_several_calls_equals_one_call(monkeypatch):
    """A local compiled pass is cut into calls of COMPILED_STATES_PER_CALL states (so that
    Ctrl-C waits for one call only): the samples' outcomes are those of a single call."""
    gains, region, j_p, j_o = _puma_like_rmrc()
    envelope = roa.Envelope(0.05, math.radians(45), 0.5)

    def run():
        return roa.sample_rmrc_convergence(gains, region, envelope, j_p, j_o, 0.5, count=300,
                                           scale_max=4.0, workers=1, engine="compiled")

    whole = run()
    monkeypatch.setattr(roa, "COMPILED_STATES_PER_CALL", 70)  # 5 calls
    calls = []
    real = roa._rmrc_chunk_compiled
    monkeypatch.setattr(roa, "_rmrc_chunk_compiled", lambda a: calls.append(1) or real(a))
    split = run()
    assert len(calls) >= 5
    assert np.array_equal(whole.converged, split.converged)
    assert np.array_equal(whole.scale, split.scale)


def test_reach_is_where_each_axis_meets_the_boundary():
    """At ``reach`` along its farthest axis the closed-form worst V equals the level."""
    region = roa.RmrcRegion(30.0, "condition_59")
    velocity_only = roa.Envelope(0.0, 0.0, 0.5)
    assert region.worst_value(velocity_only.scaled(region.reach(velocity_only))) == (
        pytest.approx(region.level, rel=1e-12)
    )
    position_only = roa.Envelope(0.05, 0.0, 0.0)
    assert region.worst_value(position_only.scaled(region.reach(position_only))) == (
        pytest.approx(region.level, rel=1e-12)
    )
    envelope = roa.Envelope(0.05, math.radians(30), 0.5)
    assert region.reach(envelope) == pytest.approx(
        max(math.sqrt(8 * 30.0) / 0.5, math.sqrt(8) / 0.05, 12.0)
    )
    assert region.reach(envelope) >= region.largest_scale(envelope)
    rac = roa.RacRegion(0.1, 50.0 * np.eye(3), 1.5)
    w_only = roa.Envelope(0.0, 0.0, 0.3)
    assert rac.worst_value(w_only.scaled(rac.reach(w_only))) == pytest.approx(4.0, rel=1e-12)


def test_stratified_density_reaches_the_certified_boundary():
    region = roa.RmrcRegion(30.0, "condition_59")
    envelope = roa.Envelope(0.05, math.radians(30), 0.5)
    scale_max = 1.2 * region.reach(envelope)
    count = 3000
    scale, theta, p, eta, eps, v = roa.sample_initial_states(
        envelope, count, 6, 0, scale_max, "stratified",
        lyapunov=lambda th, p_, e, s, v_: roa.rmrc_lyapunov(region.alpha, p_, e, s, v_),
        level=region.level,
    )  # fmt: skip
    # V from the magnitudes alone: α (2 - 2 cos(θ/2) + |p|^2 / 2) + |v|^2 / 2.
    value = region.alpha * (
        2 - 2 * np.cos(theta / 2) + 0.5 * np.sum(p**2, axis=1)
    ) + 0.5 * np.sum(v**2, axis=1)
    ratio = value / region.level
    assert np.sum((ratio > 0.8 - 1e-6) & (ratio < 1.2 + 1e-6)) >= count // 3
    assert np.sum(scale <= 2.0) >= count // 3  # many at and around the requested envelope
    assert np.sum((scale > 0.5) & (scale < 1.5)) >= count // 7
    assert np.max(scale) <= scale_max
    # Out to the boundary on the velocity axis (|v~| = sqrt(2 level) there).
    assert np.max(np.linalg.norm(v, axis=1)) > 0.9 * math.sqrt(2 * region.level)
    assert np.max(theta) > math.radians(350)
    # The magnitudes are those the scales say (each at most scale × the envelope's).
    assert np.all(np.linalg.norm(v, axis=1) <= scale * envelope.velocity * (1 + 1e-12))
    assert np.all(theta <= np.minimum(scale * envelope.orientation_rad, 2 * np.pi) + 1e-12)
    np.testing.assert_allclose(eta**2 + np.sum(eps**2, axis=1), 1.0, atol=1e-14)


def test_stratified_sampling_bins_every_sample_and_finds_no_falsification():
    gains, region, j_p, j_o = _puma_like_rmrc()
    envelope = roa.Envelope(0.05, math.radians(30), 0.5)
    empirical = roa.sample_rmrc_convergence(
        gains, region, envelope, j_p, j_o, 0.5, count=3000,
        scale_max=1.2 * region.reach(envelope), workers=2, density="stratified",
    )  # fmt: skip
    assert sum(b["count"] for b in empirical.bins) == empirical.samples == 3000
    assert empirical.falsifications == 0
    assert 0.2 < np.mean(empirical.certified) < 0.95  # samples on both sides of the boundary
    inside = empirical.scale <= 1.0
    assert np.all(empirical.converged[inside])


def test_the_sampler_loads_numba_only_when_it_samples_and_never_pydrake():
    import subprocess
    import sys

    code = (
        "import sys\n"
        "import qverify.proofs.roa\n"
        "assert 'numba' not in sys.modules, 'roa imported numba at import'\n"
        "import qverify.kernels.error_dynamics\n"
        "bad = sorted(m for m in sys.modules if m.startswith('pydrake'))\n"
        "assert not bad, bad\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
