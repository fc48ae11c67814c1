"""The exact circular-inclusion solution: continuous, flux-balanced, harmonic on both
sides, its closed-form top-wall heat equal to quadrature; bad parameters are refused."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad

from mmsph_core.inclusion import Inclusion

CASES = [(10.0, 0.15, (0.5, 0.5)), (0.1, 0.15, (0.5, 0.5)), (100.0, 0.3, (0.45, 0.55)), (0.01, 0.2, (0.6, 0.4))]


def _circle(inc: Inclusion, r: float, m: int = 37) -> np.ndarray:
    th = np.linspace(0.0, 2 * np.pi, m, endpoint=False) + 0.1
    return np.c_[inc.centre[0] + r * np.cos(th), inc.centre[1] + r * np.sin(th)], th


@pytest.mark.parametrize("k, a, c", CASES)
def test_continuous_across_the_circle(k, a, c):
    inc = Inclusion(k, a, c)
    P_in, _ = _circle(inc, a * (1 - 1e-9))
    P_out, _ = _circle(inc, a * (1 + 1e-9))
    assert np.max(np.abs(inc.temperature(P_in) - inc.temperature(P_out))) < 1e-8


@pytest.mark.parametrize("k, a, c", CASES)
def test_flux_balances_on_the_circle(k, a, c):
    """``k ∂T/∂r`` inside equals ``∂T/∂r`` outside; both are ``−2k sinθ/(k+1)``."""
    inc = Inclusion(k, a, c)
    eps = 1e-9
    P_in, th = _circle(inc, a * (1 - eps))
    P_out, _ = _circle(inc, a * (1 + eps))
    er = np.c_[np.cos(th), np.sin(th)]
    flux_in = k * np.sum(inc.gradient(P_in) * er, axis=1)
    flux_out = np.sum(inc.gradient(P_out) * er, axis=1)
    assert np.max(np.abs(flux_in - flux_out)) < 1e-7
    assert np.max(np.abs(flux_out + 2 * k * np.sin(th) / (k + 1))) < 1e-7
    # a wrong contrast would not balance: the test can fail
    assert np.max(np.abs(flux_in / k * 2 - flux_out)) > 1e-3


@pytest.mark.parametrize("k, a, c", CASES)
def test_harmonic_on_both_sides(k, a, c):
    """Five-point Laplacian (h = 2e-4) of T is ~h² small, and the analytic gradient is the
    derivative of T, inside and outside."""
    inc = Inclusion(k, a, c)
    h = 2e-4
    for r in (0.5 * a, 0.9 * a, 1.1 * a, 1.6 * a):
        P, _ = _circle(inc, r)
        lap = sum(inc.temperature(P + s * h * e) for e in np.eye(2) for s in (1, -1)) - 4 * inc.temperature(P)
        assert np.max(np.abs(lap / h ** 2)) < 1e-3                      # truncation h²/12 T'''' < 3e-5
        fd = np.stack([(inc.temperature(P + h * e) - inc.temperature(P - h * e)) / (2 * h) for e in np.eye(2)], axis=1)
        assert np.max(np.abs(fd - inc.gradient(P))) < 1e-5


@pytest.mark.parametrize("k, a, c", CASES)
def test_closed_form_top_heat_equals_quadrature(k, a, c):
    inc = Inclusion(k, a, c)
    q, err = quad(lambda x: -inc.gradient(np.array([[x, 1.0]]))[0, 1], 0.0, 1.0, epsabs=1e-13, epsrel=1e-13)
    assert abs(inc.top_heat() - q) < 1e-11
    if k != 1:
        assert abs(inc.top_heat() - 1.0) > 1e-4          # the inclusion changes the heat


def test_the_far_field_and_k_equal_one():
    inc = Inclusion(1.0, 0.2, (0.5, 0.5))
    P = np.random.default_rng(0).uniform(0, 1, (50, 2))
    assert np.allclose(inc.temperature(P), 0.5 - (P[:, 1] - 0.5))
    assert inc.top_heat() == pytest.approx(1.0)


def test_level_function_and_conductivity():
    inc = Inclusion(10.0, 0.15, (0.5, 0.5))
    P = np.array([[0.5, 0.5], [0.5, 0.7], [0.5 + 0.15, 0.5]])
    assert np.allclose(inc.level(P), [-0.15, 0.05, 0.0])
    assert np.allclose(inc.kappa(P), [10.0, 1.0, 1.0])


@pytest.mark.parametrize("k", [0.0, -1.0, np.inf, np.nan, "10", True])
def test_bad_conductivity(k):
    with pytest.raises(ValueError, match="conductivity"):
        Inclusion(k)


@pytest.mark.parametrize("a", [0.0, -0.1, np.nan])
def test_bad_radius(a):
    with pytest.raises(ValueError, match="radius"):
        Inclusion(10.0, a)


@pytest.mark.parametrize("a, c", [(0.3, (0.2, 0.5)), (0.5, (0.5, 0.5)), (0.15, (0.9, 0.9)), (0.1, (1.2, 0.5))])
def test_circle_leaving_the_box(a, c):
    with pytest.raises(ValueError, match="leaves the unit box"):
        Inclusion(10.0, a, c)


def test_bad_centre():
    with pytest.raises(ValueError, match="centre"):
        Inclusion(10.0, 0.1, (0.5,))
