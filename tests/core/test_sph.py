"""Classic SPH operators (mmsph_core.sph), against eqs 34-36 evaluated by brute force.

The first tests show that the Brookshaw Laplacian stalls on jittered points and is close
to 4 for x² + y² on a lattice; neither pins the operators down to the formula. So also:

* on a jittered cloud, every row of f (34), ∇f (35) and ∇²f (36) equals the sums of the
  paper written out over all pairs, with the M4 kernel of support/kernels.py;
* on a lattice with odd mirror walls, f = sin πx sin πy is an eigenvector of the
  Brookshaw operator (it acts as a convolution on the odd extension), with the discrete
  symbol λ = Σ_j 2 ΔV (−W'(r_j)/r_j) (cos πΔx_j cos πΔy_j − 1) computed here over the
  lattice offsets; λ tends to −2π²(1 + ε), where ε is the lattice error of the kernel's
  second moment (ε ≈ 0.0105 at h = 1.3 dx), at second order in dx."""
from __future__ import annotations

import numpy as np
import pytest

from mmsph_core import Box, FitError, Parity, jitter, lattice
from mmsph_core.sph import NotAvailable, sph_operators

from support.clouds import cloud
from support.kernels import SIGMA, cubic_dphi, cubic_phi
from support.polys import rel_l2


def test_classic_sph_laplacian_stalls_on_jittered_points():
    errs = []
    for n in (20, 40, 80):
        pts, dx = cloud(n, 2, noise=0.2)
        x, y = pts.T
        f = np.sin(PI * x) * np.sin(PI * y)
        odd = Parity({w: ("odd", 0.0) for w in ("x-", "x+", "y-", "y+")})
        op = sph_operators(pts, ["lap"], h=1.3 * dx, box=Box.unit(2), parity=odd)
        errs.append(rel_l2(op.apply("lap", f), -2 * PI**2 * f))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders < 1.0), orders
    assert errs[-1] > 0.1  # and it is not accurate either


def test_sph_on_lattice_reproduces_quadratic_laplacian():
    n = 40
    pts = lattice(n, 2)
    op = sph_operators(pts, ["lap", "f"], h=1.3 / n)
    x, y = pts.T
    interior = Box.unit(2).distance_to_wall(pts) > 2.6 / n
    lap = op.apply("lap", x**2 + y**2)
    np.testing.assert_allclose(lap[interior], 4.0, rtol=2e-2)
    with pytest.raises(NotAvailable, match="fxx"):
        sph_operators(pts, ["fxx"], h=1.3 / n)


def test_sph_refuses_points_without_neighbours():
    pts = jitter(lattice(16, 2), 0.2, 1 / 16, np.random.default_rng(0))
    with pytest.raises(FitError, match="no neighbour within the kernel support"):
        sph_operators(pts, ["lap"], h=0.25 / 16)
    op = sph_operators(pts, ["lap"], h=1.3 / 16)
    assert op.diagnostics.min_neighbors > 0


PI = np.pi


def W(r, h):  # 2-D M4 kernel and its radial derivative, from the textbook form
    return SIGMA["cubic"][2] / h**2 * cubic_phi(r / h)


def dW(r, h):
    return SIGMA["cubic"][2] / h**3 * cubic_dphi(r / h)


def brute_force(pts, f, h, dV):
    """Eqs 34-36 at every point, pair by pair."""
    n = len(pts)
    out = {"f": np.zeros(n), "fx": np.zeros(n), "fy": np.zeros(n), "lap": np.zeros(n)}
    for i in range(n):
        xji = pts - pts[i]  # x_j − x_i
        r = np.hypot(xji[:, 0], xji[:, 1])
        nb = np.flatnonzero((r < 2 * h) & (np.arange(n) != i))
        rj, x = r[nb], xji[nb]
        gradW = (dW(rj, h) / rj)[:, None] * (-x)  # ∇_i W_ij = W'(r) (x_i − x_j)/r
        out["f"][i] = dV * (np.sum(f[nb] * W(rj, h)) + f[i] * W(0.0, h))  # (34), j = i included
        out["fx"][i] = dV * np.sum(f[nb] * gradW[:, 0])  # (35)
        out["fy"][i] = dV * np.sum(f[nb] * gradW[:, 1])
        out["lap"][i] = 2 * dV * np.sum((f[nb] - f[i]) * np.einsum("jk,jk->j", x, gradW) / rj**2)  # (36)
    return out


def test_sph_rows_equal_eqs_34_to_36_on_a_jittered_cloud():
    n = 16
    dx = 1.0 / n
    pts = jitter(lattice(n, 2), 0.3, dx, np.random.default_rng(5))
    x, y = pts.T
    f = np.exp(x) * np.sin(2 * y) + np.cos(3 * x * y)
    h = 1.3 * dx
    op = sph_operators(pts, ["f", "fx", "fy", "lap"], h=h, kernel="cubic")
    want = brute_force(pts, f, h, dV=dx * dx)
    for t in ("f", "fx", "fy", "lap"):
        got = op.apply(t, f)
        scale = np.abs(want[t]).max()
        np.testing.assert_allclose(got, want[t], rtol=0, atol=1e-12 * scale, err_msg=t)
    # the Brookshaw form has positive weights: x_ji·∇_i W_ij = −r W' > 0
    A = op.matrices["lap"].tocoo()
    off = A.row != A.col
    assert np.all(A.data[off] > 0) and np.all(A.diagonal() < 0)


def lattice_symbol(n, c):
    """λ_n for sin πx sin πy on the lattice of spacing 1/n, h = c/n."""
    dx, h = 1.0 / n, c / n
    k = np.arange(-int(np.ceil(2 * c)) - 1, int(np.ceil(2 * c)) + 2)
    X, Y = np.meshgrid(k * dx, k * dx, indexing="ij")
    X, Y = X.ravel(), Y.ravel()
    r = np.hypot(X, Y)
    keep = (r > 0) & (r < 2 * h)
    X, Y, r = X[keep], Y[keep], r[keep]
    return float(np.sum(2 * dx * dx * (-dW(r, h) / r) * (np.cos(PI * X) * np.cos(PI * Y) - 1)))


def second_moment_error(c):
    """ε: lattice sum of the Brookshaw operator on |x|² over its continuum value 2d = 4."""
    k = np.arange(-int(np.ceil(2 * c)) - 1, int(np.ceil(2 * c)) + 2)
    X, Y = np.meshgrid(k, k, indexing="ij")
    r = np.hypot(X.ravel(), Y.ravel()).astype(float)
    r = r[(r > 0) & (r < 2 * c)]
    return float(np.sum(2 * (-dW(r, c) / r) * r * r)) / 4 - 1


@pytest.mark.parametrize("c", [1.3, 2.0])
def test_brookshaw_on_a_lattice_is_the_discrete_symbol_and_converges(c):
    odd = Parity({w: ("odd", 0.0) for w in ("x-", "x+", "y-", "y+")})
    eps = second_moment_error(c)
    assert 0 < abs(eps) < 0.02
    dev = []
    for n in (20, 40, 80):
        pts = lattice(n, 2)
        x, y = pts.T
        f = np.sin(PI * x) * np.sin(PI * y)
        op = sph_operators(pts, ["lap"], h=c / n, box=Box.unit(2), parity=odd)
        lam = lattice_symbol(n, c)
        # every point, walls included (the odd images make the operator a convolution)
        np.testing.assert_allclose(op.apply("lap", f), lam * f, rtol=1e-11, atol=1e-11 * abs(lam))
        dev.append(lam / (-2 * PI**2) - (1 + eps))
    dev = np.abs(dev)
    orders = np.log2(dev[:-1] / dev[1:])
    assert np.all(np.abs(orders - 2) < 0.15), (dev, orders)
    assert dev[-1] < 1e-3


def test_pairwise_conductivity():
    """With a conductivity per point ``lap`` is ∇·(κ∇f) by pairwise harmonic means: κ = c
    everywhere scales the plain sum by c; any κ keeps the sum conservative (the pair terms
    cancel: Σ_i ∇·(κ∇f)_i = 0 for every f without walls); a bad κ is refused."""
    rng = np.random.default_rng(3)
    pts = rng.random((300, 2))
    f = np.sin(3 * pts[:, 0]) * pts[:, 1] ** 2
    plain = sph_operators(pts, ["lap"], h=0.08)
    const = sph_operators(pts, ["lap"], h=0.08, conductivity=np.full(300, 2.5))
    np.testing.assert_allclose(const.matrices["lap"].toarray(), 2.5 * plain.matrices["lap"].toarray(), rtol=1e-14)
    kap = np.where(pts[:, 0] < 0.5, 10.0, 1.0)
    jump = sph_operators(pts, ["lap"], h=0.08, conductivity=kap)
    assert abs(np.sum(jump.matrices["lap"] @ f)) < 1e-10 * np.abs(jump.matrices["lap"] @ f).sum()
    # a pair across the jump exchanges at 2·10·1/11, not at the mean 5.5
    i = np.argmin(np.abs(pts[:, 0] - 0.49))
    row = jump.matrices["lap"].getrow(i).toarray().ravel()
    prow = plain.matrices["lap"].getrow(i).toarray().ravel()
    across = (kap != kap[i]) & (prow != 0)
    assert across.any()
    np.testing.assert_allclose(row[across], prow[across] * 20.0 / 11.0, rtol=1e-14)
    with pytest.raises(ValueError, match="finite numbers > 0"):
        sph_operators(pts, ["lap"], h=0.08, conductivity=np.zeros(300))
