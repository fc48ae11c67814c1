"""Progress inside a running case: what a scene reports, and who listens.

A scene calls :func:`report` while it runs (the convection scene after every time step:
the simulated time out of the last output time, and the steps taken); whoever runs the
case may listen with :func:`listening` (the sweep's progress display). With no listener a
report costs one context-variable lookup.
"""
from __future__ import annotations

import contextvars
from contextlib import contextmanager
from typing import Callable, Iterator

__all__ = ["report", "listening", "Listener", "COMPILING", "before_warm_up"]

#: ``listener(done, total, text)``: ``done`` out of ``total`` (any unit, e.g. simulated time)
Listener = Callable[[float, float, str], None]

_LISTENER: contextvars.ContextVar[Listener | None] = contextvars.ContextVar("mmx_progress", default=None)


def report(done: float, total: float, text: str = "") -> None:
    """Tell the listener, if any, how far the running case is (``done`` of ``total``)."""
    listener = _LISTENER.get()
    if listener is not None:
        listener(float(done), float(total), text)


@contextmanager
def listening(listener: Listener | None) -> Iterator[None]:
    """Route the reports of what runs inside the block to ``listener`` (None: nobody)."""
    token = _LISTENER.set(listener)
    try:
        yield
    finally:
        _LISTENER.reset(token)


COMPILING = "compiling kernels, once (numba keeps them on this machine: later runs load them in 0.2-0.5 s)"
"""What the progress line says while a process compiles, or loads, the least-squares kernels."""


def before_warm_up(compiles: bool = True) -> None:
    """Report :data:`COMPILING` before a scene warms a method up, if that will compile the
    kernels (``compiles``: the method fits least squares) and this process has not yet."""
    if not compiles or _LISTENER.get() is None:
        return
    from mmsph_core.lsq.warmup import kernels_ready

    if not kernels_ready():
        report(0.0, 1.0, COMPILING)
