"""qverify.lti against python-control (its conventions) and against residuals."""

from __future__ import annotations

import control
import numpy as np
import pytest

from qverify import lti


@pytest.fixture
def rng():
    return np.random.default_rng(2026)


def test_lyap_residual_and_python_control(rng):
    for n in (2, 6, 12):
        a = rng.normal(size=(n, n)) - 3 * n * np.eye(n)
        q = rng.normal(size=(n, n))
        q = q @ q.T
        x = lti.lyap(a, q)
        assert np.allclose(a @ x + x @ a.T + q, 0, atol=1e-10 * np.linalg.norm(q))
        assert np.allclose(x, control.lyap(a, q), rtol=1e-9, atol=1e-12)


def test_zoh_matches_python_control_c2d(rng):
    for n, m in ((2, 1), (6, 6), (12, 6)):
        a = rng.normal(size=(n, n))
        b = rng.normal(size=(n, m))
        period = 10 ** rng.uniform(-4, -1)
        phi, gamma = lti.zoh(a, b, period)
        discrete = control.c2d(control.ss(a, b, np.eye(n), np.zeros((n, m))), period, "zoh")
        assert np.allclose(phi, discrete.A, rtol=1e-12, atol=1e-14)
        assert np.allclose(gamma, discrete.B, rtol=1e-10, atol=1e-14)


def test_zoh_of_a_double_integrator_in_closed_form():
    period = 1e-3
    phi, gamma = lti.zoh([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], period)
    assert np.allclose(phi, [[1.0, period], [0.0, 1.0]], rtol=0, atol=1e-15)
    assert np.allclose(gamma, [[period**2 / 2], [period]], rtol=1e-12, atol=0)


def test_poles_are_the_eigenvalues(rng):
    a = rng.normal(size=(5, 5))
    system = control.ss(a, np.zeros((5, 1)), np.zeros((1, 5)), np.zeros((1, 1)))
    assert np.allclose(np.sort_complex(lti.poles(a)), np.sort_complex(control.poles(system)))
