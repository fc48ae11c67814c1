"""The fast paths of the least-squares build agree with the plain ones (mmsph_core.lsq, neighbors)."""
from __future__ import annotations

import numpy as np
import pytest

from mmsph_core import (Box, Fallback, FitError, FitOptions, Mirror, Nearest, Parity, find_neighbors, fit, jitter,
                        lattice, multi_indices)
from mmsph_core.basis import monomial_table, value_rows
from mmsph_core.lsq.compiled import kernels
from mmsph_core.lsq.dense import householder
from mmsph_core.lsq.sampling import Problem, design
from mmsph_core.weights import weight

HAVE_NUMBA = kernels() is not None
ODD = Parity({w: ("odd", 0.5) for w in ("x-", "x+", "y-", "y+")})


def cloud(n, noise=0.3, seed=0):
    return jitter(lattice(n, 2), noise, 1.0 / n, np.random.default_rng(seed))


def build(method, pts, n, **options):
    return fit(pts, ["fxx", "lap", "fy"], 5, method, neighbors=3.6 / n,
               boundary=Mirror(Box.unit(2), ODD), options=FitOptions(chunk=37, **options))


def same_ops(a, b, rtol):
    for t in a.matrices:
        A, B = a.matrices[t], b.matrices[t]
        assert np.array_equal(A.indptr, B.indptr) and np.array_equal(A.indices, B.indices)
        if rtol == 0:
            assert np.array_equal(A.data, B.data), t
            assert np.array_equal(a.offsets[t], b.offsets[t])
        else:
            np.testing.assert_allclose(A.data, B.data, rtol=0, atol=rtol * np.abs(A.data).max())
            np.testing.assert_allclose(a.offsets[t], b.offsets[t], rtol=0, atol=rtol * max(1.0, np.abs(a.offsets[t]).max()))
    np.testing.assert_allclose(a.diagnostics.cond, b.diagnostics.cond, rtol=1e-6)


@pytest.mark.parametrize("method", ["lsq", "mado"])
def test_threads_give_bit_identical_operators(method):
    pts = cloud(18)
    one = build(method, pts, 18, workers=1)
    two = build(method, pts, 18, workers=2)
    same_ops(one, two, 0)


@pytest.mark.parametrize("method", ["lsq", "mado"])
def test_sorting_targets_by_neighbour_count_changes_rounding_only(method):
    pts = cloud(18)
    a = build(method, pts, 18, sort_by_count=True)
    b = build(method, pts, 18, sort_by_count=False)
    same_ops(a, b, 1e-12)


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")
@pytest.mark.parametrize("method", ["lsq", "mado"])
def test_compiled_and_numpy_kernels_agree(method):
    pts = cloud(18)
    a = build(method, pts, 18, compiled=True)
    b = build(method, pts, 18, compiled=False)
    same_ops(a, b, 1e-11)


def test_in_place_qr_equals_the_public_call():
    rng = np.random.default_rng(0)
    Bt = rng.standard_normal((5, 6, 11))
    h1, t1 = householder(Bt.copy(), inplace=False)
    h2, t2 = householder(Bt.copy(), inplace=True)
    np.testing.assert_array_equal(h1, h2)
    np.testing.assert_array_equal(t1, t2)


@pytest.mark.parametrize("accel", [False, True])
@pytest.mark.parametrize("support", [2.6, 3.0, 3.6, 5.0])
def test_condition_estimate_is_a_faithful_two_norm(accel, support):
    """The reported κ₂ is a lower bound within a factor 1.4 (asked: 2) of the singular-value ratio."""
    if accel and not HAVE_NUMBA:
        pytest.skip("numba is not installed")
    n = 24
    pts = cloud(n)
    op = fit(pts, ["fxx"], 5, "value", neighbors=support / n, fallback=Fallback("enlarge"),
             options=FitOptions(compiled=accel))
    nb = find_neighbors(pts, radius=op.diagnostics.radius)
    alphas = multi_indices(2, 5, 1)
    problem = Problem(alphas, (-1,), weight("quadratic"), np.eye(len(alphas))[:, :1])
    Bt, sw, npos, kmax = design(nb.offsets, nb.radius, nb.counts(), problem, False)
    sv = np.linalg.svd(np.swapaxes(np.asarray(Bt), 1, 2), compute_uv=False)
    exact = sv[:, 0] / sv[:, len(alphas) - 1]
    ratio = op.diagnostics.cond / exact
    assert np.all((ratio > 0.7) & (ratio < 1 + 1e-6)), (ratio.min(), ratio.max())
    assert np.median(ratio) > 0.99


def test_monomial_table_matches_value_rows():
    rng = np.random.default_rng(3)
    s = rng.uniform(-1, 1, size=(4, 9, 3))
    for d in (1, 2, 3):
        T = monomial_table([s[..., k] for k in range(d)], 6)
        np.testing.assert_allclose(np.moveaxis(T, -2, -1), value_rows(s[..., :d], multi_indices(d, 6, 0)), atol=1e-15)


def test_only_requested_targets_are_assembled():
    pts = cloud(12)
    op = fit(pts, ["fxx"], 4, neighbors=4.2 / 12)
    assert op.targets == ("fxx",)
    both = fit(pts, ["fxx", "lap"], 4, neighbors=4.2 / 12)
    np.testing.assert_allclose(both.matrices["fxx"].toarray(), op.matrices["fxx"].toarray(), rtol=0, atol=1e-12 * abs(op.matrices["fxx"]).max())


@pytest.mark.parametrize("noise", [0.0, 0.3])  # the lattice's ties send every chunk down the general path
@pytest.mark.parametrize("method", ["lsq", "mado"])
def test_k_nearest_searched_chunk_by_chunk_equals_lists_found_first(method, noise):
    # fit(neighbors=Nearest(k)) searches inside its chunk loop (KNearest); the operators must be
    # those of the lists of find_neighbors(k=...) to rounding, on two threads and many small chunks
    pts = cloud(16, noise) if noise else lattice(16, 2)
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
    pts = cloud(14)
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


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")
@pytest.mark.parametrize("method, support, enlarged", [("lsq", 3.6, False), ("lsq", 2.2, True), ("mado", 2.4, False),
                                                       ("mado", 1.2, True)])
def test_lane_kernel_equals_lapack_qr_and_post_qr(method, support, enlarged):
    # small systems go through the SIMD-lane kernel; lanes_max_rows = 0 sends them through
    # design + LAPACK QR + post_qr. Mirror images, uneven counts, a last group of fewer than
    # LANES targets (chunk 37), and at the small supports targets refused and enlarged.
    n = 18
    pts = cloud(n)

    def run(rows):
        return fit(pts, ["fxx", "lap", "fy"], 5, method, neighbors=support / n,
                   boundary=Mirror(Box.unit(2), ODD), options=FitOptions(chunk=37, lanes_max_rows=rows))

    a, b = run(64), run(0)
    assert (a.diagnostics.n_fallback > 0) == enlarged
    same_ops(a, b, 1e-11)
    np.testing.assert_array_equal(a.diagnostics.radius, b.diagnostics.radius)
    np.testing.assert_array_equal(a.diagnostics.n_neighbors, b.diagnostics.n_neighbors)


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")
@pytest.mark.parametrize("method, k", [("lsq", 30), ("mado", 12)])
def test_lane_kernel_in_3d(method, k):
    pts = jitter(lattice(7, 3), 0.3, 1 / 7, np.random.default_rng(2))
    ops = []
    for rows in (64, 0):
        ops.append(fit(pts, ["fxx", "lap", "fz"], 3, method, neighbors=Nearest(k),
                       options=FitOptions(chunk=41, lanes_max_rows=rows)))
    same_ops(*ops, 1e-11)
    # and exact on a cubic (order 3): the lane path reproduces polynomial derivatives
    x, y, z = pts.T
    f = x**3 - 2 * x * y * z + z**2 * y
    grad = np.array([3 * x**2 - 2 * y * z, -2 * x * z + z**2, -2 * x * y + 2 * z * y])
    mom = np.vstack([f, grad]) if method == "mado" else f[None]
    np.testing.assert_allclose(ops[0].apply("lap", mom[: ops[0].n_moments]), 6 * x + 2 * y, atol=1e-9)


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")
def test_lane_kernel_refuses_what_lapack_refuses():
    # collinear neighbours and a duplicate point: rank deficient in both paths, the same error
    pts = cloud(10)
    pts[:12] = np.c_[np.linspace(0.05, 0.6, 12), np.full(12, 0.5)]
    pts[20] = pts[21]
    msgs = []
    for rows in (64, 0):
        opts = FitOptions(lanes_max_rows=rows)
        with pytest.raises(FitError) as err:
            fit(pts, ["fxx"], 4, "value", neighbors=Nearest(14), fallback=Fallback("error"), options=opts)
        msgs.append(str(err.value))
        op = fit(pts, ["fxx"], 4, "value", neighbors=Nearest(14), options=opts)
        assert np.all(np.isfinite(op.matrices["fxx"].data)) and op.diagnostics.n_fallback > 0
        assert op.diagnostics.max_cond <= 1e10
    assert msgs[0].split("cond =")[0] == msgs[1].split("cond =")[0]
