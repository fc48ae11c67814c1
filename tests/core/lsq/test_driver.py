"""``fit`` (mmsph_core.lsq.driver): lsq and mado exact on polynomials up to their order (with
mirror images and off-cloud targets, in 3-D, on one and two threads), their convergence,
the fallback for bad neighbourhoods, argument checks, and the fit's chunks: threads,
sorting, the k nearest searched chunk by chunk."""
from __future__ import annotations

import numpy as np
import pytest

from mmsph_core import Box, Fallback, FitError, FitOptions, Mirror, Nearest, Parity, find_neighbors, fit, lattice
from mmsph_core.basis import target_names

from support.clouds import PTS, RE, cloud, jittered_cloud
from support.lsq_ops import build, same_ops
from support.polys import RandomPolynomial, rel_l2


PI = np.pi


# ---------------------------------------------------------------- exactness
CASES = [(1, 16, 3.6), (2, 10, 3.6), (3, 6, 3.2)]
# 3-D at order 5 has a test of its own (test_exact_in_3d_at_order_5_on_one_and_two_threads)
EXACT = [(dim, n, support, order) for dim, n, support in CASES for order in (2, 3, 4, 5) if (dim, order) != (3, 5)]


def _exact_then_beyond(op, pts, targets, exact, beyond) -> float:
    """Assert every target exact (to 1e-9 relative) on ``exact``; return the worst relative
    error on ``beyond``, the polynomial one degree past what the fit promises."""
    worst_beyond = 0.0
    for t in targets:
        ref = exact.target(pts, t)
        got = op.apply(t, exact.moments(pts, op.n_moments))
        assert np.max(np.abs(got - ref)) <= 1e-9 * max(1.0, np.max(np.abs(ref))), t
        ref = beyond.target(pts, t)
        got = op.apply(t, beyond.moments(pts, op.n_moments))
        worst_beyond = max(worst_beyond, np.max(np.abs(got - ref)) / max(1.0, np.max(np.abs(ref))))
    return worst_beyond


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
    worst_beyond = _exact_then_beyond(op, pts, targets, exact, beyond)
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
    worst_beyond = _exact_then_beyond(op, pts, targets, exact, beyond)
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


@pytest.mark.parametrize("neighbors, match", [
    (None, r"fit needs neighbors=: Radius\(re\) .*Nearest\(k\) or a precomputed Neighborhood"),
    ("3dx", r"neighbors must be Radius\(re\) .*; got str"),
    (np.full(len(PTS), RE), r"got ndarray \(wrap a per-target array of radii as Radius\(array\)\)"),
    (True, r"neighbors must be .*; got bool"),
])
def test_fit_with_bad_neighbors_says_what_is_allowed(neighbors, match):
    with pytest.raises(TypeError, match=match):
        fit(PTS, ["fxx"], 3, neighbors=neighbors)


def test_fit_with_bad_groups_says_what_is_allowed():
    with pytest.raises(TypeError, match=r"fallback must be a Fallback\(policy='enlarge'\|'error'"):
        fit(PTS, ["fxx"], 3, neighbors=RE, fallback="error")
    with pytest.raises(TypeError, match=r"options must be a FitOptions"):
        fit(PTS, ["fxx"], 3, neighbors=RE, options={"workers": 1})
    with pytest.raises(TypeError, match=r"boundary must be a Mirror\(box, parity\) or None; got Box"):
        fit(PTS, ["fxx"], 3, neighbors=RE, boundary=Box.unit(2))
    with pytest.raises(TypeError, match="positional argument"):
        fit(PTS, ["fxx"], 3, "value", RE)  # neighbors is keyword-only


@pytest.mark.parametrize("method", ["lsq", "mado"])
def test_threads_give_bit_identical_operators(method):
    pts = jittered_cloud(18)
    one = build(method, pts, 18, workers=1)
    two = build(method, pts, 18, workers=2)
    same_ops(one, two, 0)


@pytest.mark.parametrize("method", ["lsq", "mado"])
def test_sorting_targets_by_neighbour_count_changes_rounding_only(method):
    pts = jittered_cloud(18)
    a = build(method, pts, 18, sort_by_count=True)
    b = build(method, pts, 18, sort_by_count=False)
    same_ops(a, b, 1e-12)


@pytest.mark.parametrize("noise", [0.0, 0.3])  # the lattice's ties send every chunk down the general path
@pytest.mark.parametrize("method", ["lsq", "mado"])
def test_k_nearest_searched_chunk_by_chunk_equals_lists_found_first(method, noise):
    # fit(neighbors=Nearest(k)) searches inside its chunk loop (KNearest); the operators must be
    # those of the lists of find_neighbors(k=...) to rounding, on two threads and many small chunks
    pts = jittered_cloud(16, noise) if noise else lattice(16, 2)
    k = 27 if method == "lsq" else 12
    two = FitOptions(chunk=23, workers=2)
    streamed = fit(pts, ["fxx", "lap"], 5, method, neighbors=Nearest(k), options=two)
    nb = find_neighbors(pts, k=k)
    listed = fit(pts, ["fxx", "lap"], 5, method, neighbors=nb, options=two)
    same_ops(streamed, listed, 1e-12)
    np.testing.assert_array_equal(streamed.diagnostics.radius, listed.diagnostics.radius)
    np.testing.assert_array_equal(streamed.diagnostics.radius_factor, listed.diagnostics.radius_factor)
    np.testing.assert_array_equal(streamed.diagnostics.n_neighbors, listed.diagnostics.n_neighbors)
    assert streamed.timings["neighbors"] > 0


def test_k_nearest_stream_enlarges_and_off_cloud_targets():
    from mmsph_core.neighbors import KNearest
    pts = jittered_cloud(14)
    # 8 neighbours cannot fit 20 unknowns: every target is enlarged (a radius retry after the stream)
    a = fit(pts, ["fxx"], 5, "value", neighbors=Nearest(8), options=FitOptions(chunk=31))
    b = fit(pts, ["fxx"], 5, "value", neighbors=find_neighbors(pts, k=8), options=FitOptions(chunk=31))
    assert a.diagnostics.n_fallback == len(pts)
    same_ops(a, b, 1e-12)
    np.testing.assert_array_equal(a.diagnostics.radius_factor, b.diagnostics.radius_factor)
    # targets that are not sources: nothing excluded, all orders unknown
    tp = np.random.default_rng(3).uniform(0.2, 0.8, (40, 2))
    c = fit(pts, ["fxx"], 4, "value", neighbors=Nearest(24), target_points=tp, options=FitOptions(chunk=9))
    d = fit(pts, ["fxx"], 4, "value", neighbors=find_neighbors(pts, tp, k=24), target_points=tp,
            options=FitOptions(chunk=9))
    same_ops(c, d, 1e-12)
    kn = KNearest(pts, tp, k=24)
    ids = np.array([5, 0, 39])
    sub, ref = kn.lists(ids), find_neighbors(pts, tp, k=24).subset(ids)
    np.testing.assert_array_equal(sub.indptr, ref.indptr)
    np.testing.assert_array_equal(sub.indices, ref.indices)
    np.testing.assert_allclose(sub.offsets, ref.offsets, rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match=r"Nearest\(k=0\): k must be a whole number >= 1"):
        fit(pts, ["fxx"], 4, neighbors=Nearest(0))
