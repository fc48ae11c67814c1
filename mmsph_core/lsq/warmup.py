"""Compiling every kernel once per process, before anything is timed: :func:`compile_kernels`.

It runs each compiled kernel (:mod:`.kernels`, loaded by :func:`~.compiled.kernels`) once on
a tiny chunk through :func:`~.dense.solve_chunk`, the same argument preparation as
:func:`~.driver.fit`, so that afterwards no fit compiles anything.
"""
from __future__ import annotations

import threading
import time

import numpy as np

from .. import threads
from ..basis import multi_indices
from ..weights import weight as get_weight
from .compiled import use_compiled
from .dense import solve_chunk
from .sampling import Problem
from .options import FitOptions

__all__ = ["compile_kernels", "kernels_ready"]


class _State:
    """What this process has done already (guarded by ``lock``)."""

    def __init__(self):
        self.lock = threading.Lock()
        self.compiled = False  # the compiled kernels are loaded in this process
        self.warm = False  # threadpoolctl is loaded


_STATE = _State()


def kernels_ready(options: FitOptions | None = None) -> bool:
    """Whether :func:`compile_kernels` has nothing left to do in this process (it would
    return 0 at once)."""
    st = _STATE
    with st.lock:
        return st.warm and (st.compiled or not use_compiled(options))


def compile_kernels(options: FitOptions | None = None) -> float:
    """Compile, or load from numba's on-disk cache, every compiled kernel for the one
    signature the fits call it with (:func:`~.sampling.kernel_arrays`); returns the seconds
    this took.

    Call it before timing anything: afterwards no fit compiles. 0.0 when it was done before in
    this process (or there is nothing to do: no numba, ``MMX_NUMBA=0``, or
    ``options.compiled`` is False). It runs each kernel once on a tiny chunk of value and of
    value+gradient systems (lane kernel, design and post-QR), through the same argument
    preparation as :func:`~.driver.fit`, and loads threadpoolctl
    (:func:`mmsph_core.threads.single_blas`).
    """
    st = _STATE
    with st.lock:
        accel = use_compiled(options)
        if st.warm and (st.compiled or not accel):
            return 0.0
        t0 = time.perf_counter()
        with threads.single_blas():
            if accel and not st.compiled:
                rng = np.random.default_rng(0)
                dim, order, nc, kk = 2, 2, 3, 9
                counts = np.full(nc, kk, np.int64)
                offsets = rng.uniform(-0.5, 0.5, (nc * kk, dim))
                radius = np.ones(nc)
                wfun = get_weight("quadratic")
                for smps in ([-1], [-1, 0, 1]):
                    alphas = multi_indices(dim, order, 1 if len(smps) == 1 else 2)
                    C0 = np.eye(len(alphas))[:, :1]
                    for rows in (10**9, 0):  # the lane kernel; design + LAPACK QR + post_qr
                        problem = Problem(alphas, tuple(smps), wfun, C0, "qr", compiled=True, lanes_max_rows=rows)
                        solve_chunk(problem, offsets, radius, counts)
                st.compiled = True
        st.warm = True
        return time.perf_counter() - t0
