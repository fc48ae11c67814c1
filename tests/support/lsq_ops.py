"""Least-squares operators built path against path (threads, sorting, compiled kernels, lanes)
and compared: ``build`` (f_xx, the Laplacian and f_y at order 5 with odd mirror walls),
``same_ops`` (same sparsity, data to ``rtol``), ``HAVE_NUMBA``."""
from __future__ import annotations

import numpy as np

from mmsph_core import Box, FitOptions, Mirror, Parity, fit
from mmsph_core.lsq.compiled import kernels


HAVE_NUMBA = kernels() is not None
ODD = Parity({w: ("odd", 0.5) for w in ("x-", "x+", "y-", "y+")})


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
