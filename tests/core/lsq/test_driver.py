"""Verification of the least-squares (lsq, mado) and classic SPH operators of mmsph_core."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate

from mmsph_core import (Box, Fallback, FitError, FitOptions, Mirror, Parity, find_neighbors, fit, jitter, lattice,
                        multi_indices)
from mmsph_core.basis import gradient_rows, n_monomials, parse_target, target_names, value_rows
from mmsph_core.grid import fd_operators
from mmsph_core.sph import NotAvailable, sph_operators
from mmsph_core.weights import KERNELS, WEIGHTS

from polys import RandomPolynomial, rel_l2

PI = np.pi


def cloud(n, dim, noise=0.3, seed=0):
    dx = 1.0 / n
    return jitter(lattice(n, dim), noise, dx, np.random.default_rng(seed)), dx


# ---------------------------------------------------------------- basis
def test_multi_index_counts():
    assert n_monomials(2, 5) == 20  # the LSQ unknowns of eq 13
    assert n_monomials(2, 5, 2) == 18  # the multi-moment unknowns
    assert n_monomials(3, 4) == 34
    a = multi_indices(2, 3)
    assert [tuple(r) for r in a[:5]] == [(1, 0), (0, 1), (2, 0), (1, 1), (0, 2)]


def test_gradient_rows_are_derivatives_of_value_rows():
    rng = np.random.default_rng(1)
    s = rng.uniform(-1, 1, size=(7, 3))
    al = multi_indices(3, 5, 0)
    eps = 1e-6
    for k in range(3):
        e = np.zeros(3)
        e[k] = eps
        fd = (value_rows(s + e, al) - value_rows(s - e, al)) / (2 * eps)
        np.testing.assert_allclose(gradient_rows(s, al, k), fd, atol=1e-8)


def test_parse_target():
    assert parse_target("lap", 3) == {(2, 0, 0): 1.0, (0, 2, 0): 1.0, (0, 0, 2): 1.0}
    assert parse_target("lap_x", 2) == {(3, 0): 1.0, (1, 2): 1.0}
    assert parse_target("fxyy", 2) == {(1, 2): 1.0}
    with pytest.raises(ValueError, match="axis"):
        parse_target("fz", 2)
    with pytest.raises(ValueError, match="unknown target"):
        parse_target("grad", 2)


# ---------------------------------------------------------------- exactness
CASES = [(1, 16, 3.6), (2, 10, 3.6), (3, 6, 3.2)]
# 3-D at order 5 has a test of its own (test_exact_in_3d_at_order_5_on_one_and_two_threads)
EXACT = [(dim, n, support, order) for dim, n, support in CASES for order in (2, 3, 4, 5) if (dim, order) != (3, 5)]


@pytest.mark.parametrize("method", ["lsq", "mado"])
@pytest.mark.parametrize("dim,n,support,order", EXACT)
def test_exact_on_polynomials_up_to_order(method, dim, n, support, order):
    """Order-p lsq and mado reproduce every derivative of degree-p polynomials, and not p+1."""
    pts, dx = cloud(n, dim, seed=order)
    targets = target_names(dim, order) + ["lap"]
    if order >= 3:
        targets.append("lap_x")
    op = fit(pts, targets, order, method, neighbors=(support + 0.45 * order) * dx)
    rng = np.random.default_rng(10 + order)
    exact = RandomPolynomial(dim, order, rng)
    beyond = RandomPolynomial(dim, order + 1, rng)
    worst_beyond = 0.0
    for t in targets:
        ref = exact.target(pts, t)
        got = op.apply(t, exact.moments(pts, op.n_moments))
        assert np.max(np.abs(got - ref)) <= 1e-9 * max(1.0, np.max(np.abs(ref))), t
        ref = beyond.target(pts, t)
        got = op.apply(t, beyond.moments(pts, op.n_moments))
        worst_beyond = max(worst_beyond, np.max(np.abs(got - ref)) / max(1.0, np.max(np.abs(ref))))
    assert worst_beyond > 1e-6, "not exact for degree p+1 is part of the promise"


@pytest.mark.parametrize("method", ["lsq", "mado"])
def test_exact_in_3d_at_order_5_on_one_and_two_threads(method):
    """3-D, p = 5 (55 lsq / 52 mado unknowns) on 343 jittered points: every derivative of
    order <= 5, the Laplacian and its gradient are exact on a random quintic and not on a
    sextic; one thread and two give the same operators, bit for bit."""
    n = 7
    pts, dx = cloud(n, 3, noise=0.3, seed=5)
    targets = target_names(3, 5) + ["lap", "lap_x"]
    ops = {}
    for workers in (2, 1):
        ops[workers] = fit(pts, targets, 5, method, neighbors=3.6 * dx, options=FitOptions(chunk=37, workers=workers))
    for t in targets:
        A, B = ops[1].matrices[t], ops[2].matrices[t]
        assert np.array_equal(A.indptr, B.indptr) and np.array_equal(A.indices, B.indices), t
        assert np.array_equal(A.data, B.data), t
    np.testing.assert_array_equal(ops[1].diagnostics.cond, ops[2].diagnostics.cond)
    op = ops[2]
    assert op.diagnostics.max_cond <= 1e10
    rng = np.random.default_rng(15)
    exact, beyond = RandomPolynomial(3, 5, rng), RandomPolynomial(3, 6, rng)
    worst_beyond = 0.0
    for t in targets:
        ref = exact.target(pts, t)
        got = op.apply(t, exact.moments(pts, op.n_moments))
        assert np.max(np.abs(got - ref)) <= 1e-9 * max(1.0, np.max(np.abs(ref))), t
        ref = beyond.target(pts, t)
        got = op.apply(t, beyond.moments(pts, op.n_moments))
        worst_beyond = max(worst_beyond, np.max(np.abs(got - ref)) / max(1.0, np.max(np.abs(ref))))
    assert worst_beyond > 1e-3, "not exact for degree 6 is part of the promise"


@pytest.mark.parametrize("method", ["lsq", "mado"])
def test_exact_with_mirror_images_and_off_cloud_targets(method):
    """Off-cloud targets on and near the walls x = 0 and y = 0 (the corner too), whose
    neighbourhoods reach across them: the fit uses mirror images (non-zero flip masks,
    corner images across both walls) and is exact on a cubic that has the walls' parity,
    odd about g at x = 0 (P = g + x·q(x, y) with q even in x) and even at y = 0 (P even in
    y). The box's far walls are out of reach, so only these two mirror. With the wrong
    rule at x = 0 the same fit is not exact: the images' values enter the result."""
    pts, dx = cloud(12, 2)
    g = 0.7
    P = RandomPolynomial(2, 3, np.random.default_rng(3), center=0.0)
    odd_x_even_y = (P.alphas[:, 0] % 2 == 1) & (P.alphas[:, 1] % 2 == 0)
    P.coef = np.where(odd_x_even_y, P.coef, 0.0)
    P.coef[P.alphas.sum(axis=1) == 0] = g
    assert odd_x_even_y.sum() == 3  # x, x³, x·y²
    box = Box((0.0, 0.0), (2.0, 2.0))
    walls = Mirror(box, {"x-": ("odd", g), "x+": "even", "y-": "even", "y+": "even"})
    s = np.linspace(0, 1, 9)
    tp = np.r_[np.c_[s, np.zeros(9)], np.c_[np.zeros(8), s[1:]], [[0.5 * dx, 0.3 * dx], [0.03, 0.6]]]
    radius = 4.5 * dx
    nbr = find_neighbors(pts, tp, radius=radius, box=box, mirror=True)
    flips = nbr.flips
    assert np.count_nonzero(flips) > 0.2 * len(flips)  # images are a good part of the data
    assert {1, 4, 5} <= set(np.unique(flips).tolist())  # across x = 0, y = 0 and both
    assert not np.any(flips & 0b1010)  # never across the far walls
    targets = ["f", "fy", "fxy", "lap"]
    op = fit(pts, targets, 3, method, neighbors=nbr, boundary=walls, target_points=tp)
    moments = P.moments(pts, op.n_moments)
    for t in op.targets:
        np.testing.assert_allclose(op.apply(t, moments), P.target(tp, t), atol=1e-9, err_msg=t)
    # the fit's own neighbour search finds the same images
    own = fit(pts, targets, 3, method, neighbors=radius, boundary=walls, target_points=tp)
    for t in targets:
        np.testing.assert_allclose(own.apply(t, moments), op.apply(t, moments), atol=1e-12)
    wrong = Mirror(box, {"x-": "even", "x+": "even", "y-": "even", "y+": "even"})
    bad = fit(pts, targets, 3, method, neighbors=nbr, boundary=wrong, target_points=tp)
    worst = max(np.max(np.abs(bad.apply(t, moments) - P.target(tp, t))) for t in targets)
    assert worst > 1e-3, worst


# ---------------------------------------------------------------- convergence
def sinsin_case(n, method, noise=0.2, seed=0, h=1.3, support=3.0):
    pts, dx = cloud(n, 2, noise, seed)
    x, y = pts.T
    f = np.sin(PI * x) * np.sin(PI * y)
    mom = np.array([f, PI * np.cos(PI * x) * np.sin(PI * y), PI * np.sin(PI * x) * np.cos(PI * y)])
    re = support * h * dx
    op = fit(pts, ["fxx"], 5, method, neighbors=re)
    got = op.apply("fxx", mom[: op.n_moments])
    interior = Box.unit(2).distance_to_wall(pts) > re
    return rel_l2(got[interior], -PI**2 * f[interior]), op


@pytest.mark.parametrize("method", ["lsq", "mado"])
def test_fourth_order_convergence_of_fxx(method):
    e40, _ = sinsin_case(40, method)
    e80, _ = sinsin_case(80, method)
    order = np.log2(e40 / e80)
    assert order >= 3.7, (e40, e80, order)


def test_fd4_convergence_on_grid():
    errs = []
    for n in (40, 80):
        pts = lattice(n, 2)
        x, y = pts.T
        A, c = fd_operators(n, 2, ["fxx"], order=4, closure="one-sided")["fxx"]
        f = np.sin(PI * x) * np.sin(PI * y)
        errs.append(rel_l2(A @ f + c, -PI**2 * f))
    assert np.log2(errs[0] / errs[1]) >= 3.8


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


def test_mado_needs_fewer_neighbors():
    """At a radius where plain lsq of order 5 cannot fit, mado still can (paper Fig. 1b)."""
    pts, dx = cloud(20, 2, noise=0.2)
    op = fit(pts, ["fxx"], 5, "value+gradient", neighbors=2.3 * dx, fallback=Fallback("error"))
    assert op.diagnostics.min_neighbors < 20
    with pytest.raises(FitError):
        fit(pts, ["fxx"], 5, "value", neighbors=2.3 * dx, fallback=Fallback("error"))


# ---------------------------------------------------------------- mirror walls
@pytest.mark.parametrize("method", ["lsq", "mado"])
def test_mirror_walls_keep_full_order_at_the_walls(method):
    """T = 1 − y + cos πx sin πy: even x-walls, Dirichlet 1 and 0 on the y-walls."""
    par = Parity({"x-": "even", "x+": "even", "y-": ("odd", 1.0), "y+": ("odd", 0.0)})
    errs = []
    for n in (20, 40):
        pts, dx = cloud(n, 2, noise=0.2)
        x, y = pts.T
        mom = np.array([1 - y + np.cos(PI * x) * np.sin(PI * y), -PI * np.sin(PI * x) * np.sin(PI * y),
                        -1 + PI * np.cos(PI * x) * np.cos(PI * y)])
        op = fit(pts, ["lap"], 5, method, neighbors=3.9 * dx, boundary=Mirror(Box.unit(2), par))
        lap = -2 * PI**2 * np.cos(PI * x) * np.sin(PI * y)
        errs.append(np.max(np.abs(op.apply("lap", mom[: op.n_moments]) - lap)) / np.max(np.abs(lap)))
    assert np.log2(errs[0] / errs[1]) > 3.7, errs


def test_neighbor_search_matches_brute_force_with_images():
    pts, dx = cloud(9, 2)
    r = 2.5 * dx
    nb = find_neighbors(pts, radius=r, box=Box.unit(2), mirror=True)
    images = [pts]
    for sx in (None, 0, 1):
        for sy in (None, 0, 1):
            if sx is None and sy is None:
                continue
            q = pts.copy()
            if sx is not None:
                q[:, 0] = 2 * sx - q[:, 0]
            if sy is not None:
                q[:, 1] = 2 * sy - q[:, 1]
            images.append(q)
    allp = np.concatenate(images)
    for i in (0, 4, 40, 80):
        d = np.linalg.norm(allp - pts[i], axis=1)
        expect = int(np.count_nonzero((d < r) & (d > 0)))
        assert nb.counts()[i] == expect
    # k-nearest
    nbk = find_neighbors(pts, k=6)
    assert np.all(nbk.counts() >= 6)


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


# ---------------------------------------------------------------- bad neighbourhoods
def test_collinear_points_are_detected():
    pts = np.c_[np.linspace(0, 1, 30), np.zeros(30)]
    with pytest.raises(FitError, match=r"30 of 30 points .* first: point 0 .* neighbour"):
        fit(pts, ["fxx"], 2, neighbors=0.2, fallback=Fallback("error"))
    with pytest.raises(FitError, match="even after enlarging"):
        fit(pts, ["fxx"], 2, neighbors=0.2, fallback=Fallback("enlarge"))


def test_too_few_neighbors_enlarge_only_those_points():
    pts, dx = cloud(16, 2, noise=0.2)
    with pytest.raises(FitError, match="neighbour"):
        fit(pts, ["lap"], 5, neighbors=3.0 * dx, fallback=Fallback("error"))
    op = fit(pts, ["lap"], 5, neighbors=3.0 * dx, fallback=Fallback("enlarge"))
    d = op.diagnostics
    assert 0 < d.n_fallback < len(pts)
    assert np.all(d.radius_factor[~d.enlarged] == 1.0)
    assert np.all(d.cond <= 1e10)
    P = RandomPolynomial(2, 5, np.random.default_rng(0))
    np.testing.assert_allclose(op.apply("lap", P(pts)), P.target(pts, "lap"), atol=1e-8 * np.abs(P.target(pts, "lap")).max())


def test_duplicate_points_are_survived_or_reported():
    pts, dx = cloud(12, 2, noise=0.2)
    dup = np.concatenate([pts, pts[:10]])  # ten exact duplicates
    op = fit(dup, ["fxx"], 3, neighbors=3.5 * dx)
    P = RandomPolynomial(2, 3, np.random.default_rng(1))
    np.testing.assert_allclose(op.apply("fxx", P(dup)), P.target(dup, "fxx"), atol=1e-8 * 50)
    # all points at one place: no answer is possible
    with pytest.raises(FitError, match="degenerate"):
        fit(np.zeros((10, 2)) + 0.5, ["fxx"], 2, neighbors=0.1, fallback=Fallback(max_grow=2))


def test_nan_input_is_rejected():
    pts, dx = cloud(8, 2)
    bad = pts.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="non-finite.*point 3"):
        fit(bad, ["fxx"], 2, neighbors=3 * dx)
    op = fit(pts, ["fxx"], 2, neighbors=3 * dx)
    f = np.ones(len(pts))
    f[5] = np.inf
    with pytest.raises(ValueError, match="non-finite input.*point 5"):
        op.apply("fxx", f)
    with pytest.raises(ValueError, match="takes moments of shape"):
        op.apply("fxx", np.ones(3))


def test_bad_arguments_are_named():
    pts, dx = cloud(8, 2)
    with pytest.raises(ValueError, match="order"):
        fit(pts, ["fxx"], 0, neighbors=3 * dx)
    with pytest.raises(ValueError, match="needs derivatives of order 3"):
        fit(pts, ["fxxx"], 2, neighbors=3 * dx)
    with pytest.raises(ValueError, match="weight"):
        fit(pts, ["fxx"], 2, neighbors=3 * dx, weight="cosine")
    with pytest.raises(ValueError, match=r"Fallback\(policy='ignore'\): unknown policy"):
        fit(pts, ["fxx"], 2, neighbors=3 * dx, fallback=Fallback("ignore"))
    with pytest.raises(ValueError, match="empty"):
        fit(np.zeros((0, 2)), ["fxx"], 2, neighbors=0.1)


@pytest.mark.parametrize("name", sorted(WEIGHTS))
def test_every_weight_gives_an_exact_fit(name):
    pts, dx = cloud(14, 2)
    op = fit(pts, ["lap"], 4, neighbors=4.2 * dx, weight=name)
    P = RandomPolynomial(2, 4, np.random.default_rng(2))
    ref = P.target(pts, "lap")
    assert np.max(np.abs(op.apply("lap", P(pts)) - ref)) < 1e-9 * np.abs(ref).max()


def test_qr_is_more_accurate_than_normal_equations_when_ill_conditioned():
    """Order 6 on a tight stencil: κ(B) ~ 1e5..1e7; Cholesky squares it."""
    pts, dx = cloud(20, 2, noise=0.3)
    P = RandomPolynomial(2, 6, np.random.default_rng(4))
    ref = P.target(pts, "fxx")
    e = {}
    for solver in ("qr", "cholesky"):
        op = fit(pts, ["fxx"], 6, neighbors=5.0 * dx, fallback=Fallback(cond_max=1e12),
                 options=FitOptions(solver=solver))
        e[solver] = np.max(np.abs(op.apply("fxx", P(pts)) - ref)) / np.abs(ref).max()
    assert e["qr"] < 1e-9
    assert e["qr"] < e["cholesky"]


@pytest.mark.parametrize("sampling", ["value", "value+gradient"])
def test_lists_longer_than_the_radius_give_the_same_matrices_without_stored_zeros(sampling):
    from mmsph_core.neighbors import find_neighbors
    pts = jitter(lattice(12, 2), 0.2, 1 / 12, np.random.default_rng(3))
    re = 3.9 / 12
    plain = fit(pts, ["lap", "fx"], 4, sampling, neighbors=re)
    wide = fit(pts, ["lap", "fx"], 4, sampling, neighbors=find_neighbors(pts, radius=1.5 * re).with_radius(re))
    for t in ("lap", "fx"):
        A, B = plain.matrices[t], wide.matrices[t]
        assert A.nnz == B.nnz
        np.testing.assert_allclose(B.toarray(), A.toarray(), rtol=0, atol=1e-9 * abs(A).max())


def test_sph_refuses_points_without_neighbours():
    pts = jitter(lattice(16, 2), 0.2, 1 / 16, np.random.default_rng(0))
    with pytest.raises(FitError, match="no neighbour within the kernel support"):
        sph_operators(pts, ["lap"], h=0.25 / 16)
    op = sph_operators(pts, ["lap"], h=1.3 / 16)
    assert op.diagnostics.min_neighbors > 0


def test_points_outside_the_box_are_refused_with_mirror_images():
    from mmsph_core.convection.problem import BOX, PARITY_T
    p = jitter(lattice(8, 2), 0.2, 1 / 8, np.random.default_rng(0))
    p[3] = [1.2, 0.5]
    with pytest.raises(ValueError, match="1 sources lie outside the box.*point 3"):
        fit(p, ["lap"], 3, neighbors=0.4, boundary=Mirror(BOX, PARITY_T))
    fit(p, ["lap"], 3, neighbors=0.4)  # no walls, no images: allowed


@pytest.mark.parametrize("noise", [0.0, 0.2])  # the lattice has many ties at the k-th distance
def test_knn_lists_equal_the_ball_query_at_the_same_radius(noise):
    pts = jitter(lattice(20, 2), noise, 1 / 20, np.random.default_rng(1)) if noise else lattice(20, 2)
    for k in (6, 27):
        nb = find_neighbors(pts, k=k)
        ref = find_neighbors(pts, radius=nb.radius)  # the general (ball query) path
        np.testing.assert_array_equal(nb.indptr, ref.indptr)
        np.testing.assert_array_equal(nb.indices, ref.indices)
        np.testing.assert_allclose(nb.offsets, ref.offsets, rtol=0, atol=1e-15)
        assert nb.counts().min() >= k


def test_knn_lists_with_more_ties_than_spare_slots():
    # a jittered cloud with a few exact ties planted at the k-th distance of point 0
    from mmsph_core.neighbors import _knn_lists
    from scipy.spatial import cKDTree
    pts = jitter(lattice(30, 2), 0.2, 1 / 30, np.random.default_rng(4))
    d = np.linalg.norm(pts - pts[0], axis=1)
    order = np.argsort(d)
    r = d[order[5]]  # the 6th nearest counting the point itself: the radius of k = 5 (kk = 6)
    ang = np.linspace(0.1, 1.4, 5)
    pts[order[40:45]] = pts[0] + r * np.c_[np.cos(ang), np.sin(ang)]  # 5 more at the same distance
    nb = _knn_lists(pts, pts, cKDTree(pts), 6, True, np.arange(len(pts)), spare=2)
    ref = find_neighbors(pts, radius=nb.radius)
    np.testing.assert_array_equal(nb.indptr, ref.indptr)
    np.testing.assert_array_equal(nb.indices, ref.indices)
    assert nb.counts()[0] >= 10
