"""Peak resident memory of a block (pipeline.memory)."""
from __future__ import annotations

import numpy as np
import pytest

from pipeline.memory import PeakMemory


def test_peak_memory_sees_a_block_allocation():
    with PeakMemory() as m:
        a = np.ones(25_000_000)  # 200 MB
        a[::1000] = 2.0
        del a
    if not m.reset_ok:
        pytest.skip("no /proc/self/clear_refs here")
    assert 150 < m.extra_mb < 400, m.extra_mb
    with PeakMemory() as m2:
        np.ones(10)
    assert m2.extra_mb < 50, m2.extra_mb  # the earlier 200 MB peak is not counted again
