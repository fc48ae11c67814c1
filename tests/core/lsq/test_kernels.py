"""The compiled (numba) kernels of mmsph_core.lsq.kernels: they agree with the numpy path and
the SIMD-lane kernel with LAPACK's QR (2-D, 3-D, refusals); skipped without numba."""
from __future__ import annotations

import numpy as np
import pytest

from mmsph_core import Box, Fallback, FitError, FitOptions, Mirror, Nearest, fit, jitter, lattice

from support.clouds import jittered_cloud
from support.lsq_ops import HAVE_NUMBA, ODD, build, same_ops


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")
@pytest.mark.parametrize("method", ["lsq", "mado"])
def test_compiled_and_numpy_kernels_agree(method):
    pts = jittered_cloud(18)
    a = build(method, pts, 18, compiled=True)
    b = build(method, pts, 18, compiled=False)
    same_ops(a, b, 1e-11)


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")
@pytest.mark.parametrize("method, support, enlarged", [("lsq", 3.6, False), ("lsq", 2.2, True), ("mado", 2.4, False),
                                                       ("mado", 1.2, True)])
def test_lane_kernel_equals_lapack_qr_and_post_qr(method, support, enlarged):
    # small systems go through the SIMD-lane kernel; lanes_max_rows = 0 sends them through
    # design + LAPACK QR + post_qr. Mirror images, uneven counts, a last group of fewer than
    # LANES targets (chunk 37), and at the small supports targets refused and enlarged.
    n = 18
    pts = jittered_cloud(n)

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
    pts = jittered_cloud(10)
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
