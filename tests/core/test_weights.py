"""Values of the least-squares weights and of the SPH kernels (mmsph_core.weights).

Polynomial-exactness tests cannot see a weight function (any positive weight gives an
exact fit), and the kernel moments below check the library's kernels against
themselves (normalisation, derivative by differences). So every function is also compared
with the formula it is documented to be, written out independently (support/kernels.py),
at a few points inside and outside its support."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate

from mmsph_core import fit
from mmsph_core.weights import KERNELS, WEIGHTS, kernel, weight

from support.clouds import cloud
from support.kernels import PHI, SIGMA
from support.polys import RandomPolynomial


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


PI = np.pi


# ---------------------------------------------------------------- SPH
@pytest.mark.parametrize("name", sorted(KERNELS))
@pytest.mark.parametrize("dim", [1, 2, 3])
def test_sph_kernel_moments(name, dim):
    K = KERNELS[name]
    h = 0.7
    area = {1: 2.0, 2: 2 * PI, 3: 4 * PI}[dim]  # surface of the unit sphere (1-D: two points)
    norm, _ = integrate.quad(lambda r: area * r ** (dim - 1) * K(r, h, dim), 0, 2 * h, epsabs=1e-13, epsrel=1e-13)
    assert abs(norm - 1) < 1e-10
    # first moment of the gradient: ∫ x_k ∂_k W dV = -1 (integration by parts)
    first, _ = integrate.quad(lambda r: area / dim * r**dim * K.dr(r, h, dim), 0, 2 * h, epsabs=1e-13, epsrel=1e-13)
    assert abs(first + 1) < 1e-10
    # derivative consistent with the kernel
    r = np.linspace(0.05, 1.95, 13) * h
    eps = 1e-6
    np.testing.assert_allclose(K.dr(r, h, dim), (K(r + eps, h, dim) - K(r - eps, h, dim)) / (2 * eps), rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("name", sorted(WEIGHTS))
def test_every_weight_gives_an_exact_fit(name):
    pts, dx = cloud(14, 2)
    op = fit(pts, ["lap"], 4, neighbors=4.2 * dx, weight=name)
    P = RandomPolynomial(2, 4, np.random.default_rng(2))
    ref = P.target(pts, "lap")
    assert np.max(np.abs(op.apply("lap", P(pts)) - ref)) < 1e-9 * np.abs(ref).max()
