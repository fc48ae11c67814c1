"""Compiling every kernel once per process (mmsph_core.lsq.warmup): ``compile_kernels`` covers
every signature the fits use."""
from __future__ import annotations

import numpy as np
import pytest

import mmsph_core.lsq as lsq
from mmsph_core import Box, FitOptions, Mirror, Nearest, Parity, fit, jitter, lattice
from mmsph_core.lsq.compiled import kernels

from support.lsq_ops import HAVE_NUMBA


# ---------------------------------------------------------------- compile once, before the timers
@pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")
def test_compile_kernels_covers_every_signature_the_fits_use():
    lsq.compile_kernels()
    K = kernels()
    names = ("design", "post_qr", "lanes")
    before = {name: list(getattr(K, name).signatures) for name in names}
    assert all(len(sig) >= 1 for sig in before.values()), before
    assert lsq.compile_kernels() == 0.0  # done once per process
    # 2-D and 3-D, lsq and mado, lane kernel and LAPACK path, radius / k / lists / mirror
    # images / off-cloud targets, enlarged points: no new signature is compiled
    odd = Parity({w: ("odd", 0.5) for w in ("x-", "x+", "y-", "y+")})
    p2 = jitter(lattice(12, 2), 0.3, 1 / 12, np.random.default_rng(0))
    p3 = jitter(lattice(6, 3), 0.3, 1 / 6, np.random.default_rng(0))
    for sampling in ("value", "value+gradient"):
        for rows in (64, 0):
            o = {chunk: FitOptions(chunk=chunk, lanes_max_rows=rows) for chunk in (17, 23, 31)}
            fit(p2, ["lap", "fxx"], 5, sampling, neighbors=3.6 / 12, options=o[31])
            fit(p2, ["lap"], 4, sampling, neighbors=2.2 / 12, boundary=Mirror(Box.unit(2), odd), options=o[31])
            fit(p2, ["fxx"], 3, sampling, neighbors=Nearest(14), options=o[17])
            fit(p2, ["fy"], 3, sampling, neighbors=3.5 / 12, target_points=np.c_[np.linspace(0, 1, 7), np.ones(7)],
                options=FitOptions(lanes_max_rows=rows))
            fit(p3, ["lap", "fz"], 3, sampling, neighbors=Nearest(20), options=o[23])
            fit(p3, ["lap"], 4, sampling, neighbors=3.4 / 6, options=o[23])
    after = {name: list(getattr(K, name).signatures) for name in names}
    assert after == before
