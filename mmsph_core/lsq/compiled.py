"""Loading the compiled (numba) kernels and deciding whether a fit uses them.

numba is optional: :func:`kernels` is None without it. :func:`use_compiled` reads a fit's
:class:`~.options.FitOptions` (``compiled``: None = numba when installed and ``MMX_NUMBA`` is
not ``"0"``). :func:`compile_kernels` compiles, or loads from numba's on-disk cache, every
kernel once per process, before anything is timed.
"""
from __future__ import annotations

import os
import threading
import time
from functools import lru_cache

import numpy as np

from .. import threads
from ..basis import multi_indices
from ..weights import weight as get_weight
from .options import FitOptions

__all__ = ["kernels", "use_compiled", "compile_kernels"]


@lru_cache(maxsize=None)
def kernels():
    """The numba kernels (compiled on first use, cached on disk), or None without numba."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return None
    from types import SimpleNamespace

    from . import kernels as K
    return SimpleNamespace(design=K.design, post_qr=K.post_qr, lanes=K.lanes)


def use_compiled(options: FitOptions | None = None) -> bool:
    """Whether a fit with these options uses the compiled kernels (see :class:`~.options.FitOptions`)."""
    choice = (options or FitOptions()).compiled
    if choice is not None:
        return bool(choice) and kernels() is not None
    if os.environ.get("MMX_NUMBA", "").strip() == "0":
        return False
    return kernels() is not None


class _State:
    """What this process has done already (guarded by ``lock``)."""

    def __init__(self):
        self.lock = threading.Lock()
        self.compiled = False  # the compiled kernels are loaded in this process
        self.warm = False  # threadpoolctl is loaded


_STATE = _State()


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
    from .dense import solve_chunk  # dense uses kernels() from here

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
                        solve_chunk(offsets, radius, counts, alphas, smps, wfun, C0, "qr", compiled=True,
                                    lanes_max_rows=rows)
                st.compiled = True
        st.warm = True
        return time.perf_counter() - t0
