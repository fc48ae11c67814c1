"""Peak resident memory of a block of code (Linux; NaN elsewhere).

The kernel's high-water mark ``VmHWM`` is reset by writing ``5`` to
``/proc/self/clear_refs`` (Linux ≥ 4.0), so :class:`PeakMemory` measures the peak of the
block itself, not of the process's past: ``peak_mb`` is the peak resident set during the
block, ``extra_mb`` that less the resident set at its start (what the block needed on
top of what the process held). It covers every allocation (numpy, numba, C++ peers),
unlike ``tracemalloc``.
"""
from __future__ import annotations

import math

__all__ = ["PeakMemory", "resident_mb"]


def _status(field: str) -> float:
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith(field + ":"):
                    return float(line.split()[1]) / 1024.0
    except OSError:  # pragma: no cover - not Linux
        pass
    return math.nan


def resident_mb() -> float:
    """The process's resident set now (VmRSS, MiB; NaN if unknown)."""
    return _status("VmRSS")


class PeakMemory:
    """``with PeakMemory() as m: ...`` then ``m.peak_mb``, ``m.extra_mb`` (MiB)."""

    def __init__(self):
        self.base_mb = math.nan
        self.peak_mb = math.nan
        self.reset_ok = False

    def __enter__(self) -> "PeakMemory":
        try:
            with open("/proc/self/clear_refs", "w") as fh:
                fh.write("5")
            self.reset_ok = True
        except OSError:  # pragma: no cover - not Linux or not permitted
            self.reset_ok = False
        self.base_mb = resident_mb()
        return self

    def __exit__(self, *exc) -> None:
        self.peak_mb = _status("VmHWM") if self.reset_ok else math.nan

    @property
    def extra_mb(self) -> float:
        return self.peak_mb - self.base_mb
