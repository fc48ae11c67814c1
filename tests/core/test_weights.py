"""Values of the least-squares weights and of the SPH kernels (mmsph_core.weights).

Polynomial-exactness tests cannot see a weight function (any positive weight gives an
exact fit), and the kernel tests of test_core.py check the library's kernels against
themselves (normalisation, derivative by differences). Here every function is compared
with the formula it is documented to be, written out independently, at a few points
inside and outside its support.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate

from mmsph_core.weights import KERNELS, WEIGHTS, kernel, weight

# q = r / re; the support is q < 1 for every weight
Q = np.array([0.0, 0.05, 0.25, 0.5, 0.77, 0.999, 1.0, 1.0 + 1e-12, 1.3, 5.0])

DOCUMENTED = {
    "quadratic": lambda q: (1 - q) ** 2,
    "gaussian": lambda q: np.exp(-9 * q * q),
    "wendland": lambda q: (1 - q) ** 4 * (1 + 4 * q),
    "uniform": lambda q: np.ones_like(q),
}


def test_every_weight_has_a_documented_formula_here():
    assert set(WEIGHTS) == set(DOCUMENTED)


@pytest.mark.parametrize("name", sorted(DOCUMENTED))
def test_weight_values(name):
    w = weight(name)
    inside = Q < 1
    want = np.where(inside, DOCUMENTED[name](Q), 0.0)
    np.testing.assert_allclose(w(Q), want, rtol=1e-14, atol=0)
    assert np.all(w(Q[~inside]) == 0.0)
    assert np.all(w(Q[inside]) > 0.0)
    # a few exact values by hand
    q = np.array([0.5])
    assert w(q)[0] == pytest.approx({"quadratic": 0.25, "gaussian": np.exp(-2.25), "wendland": 0.1875,
                                     "uniform": 1.0}[name], rel=1e-14)


def test_weights_accept_arrays_of_any_shape():
    q = np.linspace(0, 1.2, 12).reshape(3, 4)
    for name in WEIGHTS:
        assert weight(name)(q).shape == (3, 4)


# ------------------------------------------------------------------- SPH kernels
# W(r, h) = σ_d / h^d φ(r/h), support r < 2h. Textbook forms, written out:
def cubic_phi(q):  # Monaghan's M4 spline
    return np.where(q < 1, 1 - 1.5 * q**2 + 0.75 * q**3, np.where(q < 2, 0.25 * (2 - q) ** 3, 0.0))


def cubic_dphi(q):
    return np.where(q < 1, -3 * q + 2.25 * q**2, np.where(q < 2, -0.75 * (2 - q) ** 2, 0.0))


def wendland_phi(q, dim):  # Wendland C2 with support 2h (1-D: its C2 form for d = 1)
    t = np.where(q < 2, 1 - q / 2, 0.0)
    return t**3 * (1 + 1.5 * q) if dim == 1 else t**4 * (1 + 2 * q)


def wendland_dphi(q, dim):
    t = np.where(q < 2, 1 - q / 2, 0.0)
    return -3 * q * t**2 if dim == 1 else -5 * q * t**3


SIGMA = {
    "cubic": {1: 2 / 3, 2: 10 / (7 * np.pi), 3: 1 / np.pi},
    "wendland": {1: 5 / 8, 2: 7 / (4 * np.pi), 3: 21 / (16 * np.pi)},
}
PHI = {"cubic": (lambda q, d: cubic_phi(q), lambda q, d: cubic_dphi(q)), "wendland": (wendland_phi, wendland_dphi)}


def test_every_kernel_has_its_formula_here():
    assert set(KERNELS) == set(PHI) == set(SIGMA)


@pytest.mark.parametrize("name", sorted(PHI))
@pytest.mark.parametrize("dim", [1, 2, 3])
def test_textbook_sigma_normalises_the_textbook_kernel(name, dim):
    """σ_d from the quadrature of the formulas above (independent of the library)."""
    phi = PHI[name][0]
    area = {1: 2.0, 2: 2 * np.pi, 3: 4 * np.pi}[dim]
    integral, _ = integrate.quad(lambda q: area * q ** (dim - 1) * float(phi(np.array(q), dim)), 0, 2,
                                 epsabs=1e-12, epsrel=1e-12, points=[1.0])
    assert SIGMA[name][dim] * integral == pytest.approx(1.0, rel=1e-12)


@pytest.mark.parametrize("name", sorted(PHI))
@pytest.mark.parametrize("dim", [1, 2, 3])
def test_kernel_values_and_radial_derivative(name, dim):
    K = kernel(name)
    assert K.support == 2.0
    phi, dphi = PHI[name]
    for h in (0.3, 1.7):
        q = np.array([0.0, 0.2, 0.5, 0.99, 1.0, 1.4, 1.9, 2.0, 2.5])
        r = q * h
        np.testing.assert_allclose(K(r, h, dim), SIGMA[name][dim] / h**dim * phi(q, dim), rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(K.dr(r, h, dim), SIGMA[name][dim] / h ** (dim + 1) * dphi(q, dim),
                                   rtol=1e-13, atol=1e-15)
        assert np.all(K(r[q >= 2], h, dim) == 0) and np.all(K.dr(r[q >= 2], h, dim) == 0)
