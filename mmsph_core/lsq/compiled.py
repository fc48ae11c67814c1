"""Loading the compiled (numba) kernels and deciding whether a fit uses them.

numba is optional: :func:`kernels` is None without it; the kernels module is imported (and
so compiled, or loaded from numba's on-disk cache) on the first call only.
:func:`use_compiled` reads a fit's :class:`~.options.FitOptions` (``compiled``: None = numba
when installed and ``MMX_NUMBA`` is not ``"0"``). Compiling every kernel before anything is
timed is :func:`~.warmup.compile_kernels`.
"""
from __future__ import annotations

import os
from functools import lru_cache

from .options import FitOptions

__all__ = ["kernels", "use_compiled"]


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
