"""The least-squares family (mmsph_core.methods.least_squares): order limits, expected orders,
and the warm-up that compiles every kernel."""
from __future__ import annotations

import pytest

from mmsph_core.lsq.compiled import kernels
from mmsph_core.methods import get_method

from support.lsq_ops import HAVE_NUMBA


def test_least_squares_order_limits_and_expected_orders():
    lsq, mado = get_method("lsq"), get_method("mado")
    assert "needs 3" in mado.why_not("lap_x", 2, 2)
    assert mado.why_not("lap_x", 2, 3) is None
    assert "needs order >= 2" in mado.why_not("lap", 2, 1)
    assert lsq.expected_order("fxx", 2, 5) == 4.0 and mado.expected_order("lap_x", 2, 5) == 3.0
    assert get_method("fd").expected_order("lap", 2, 5) == 4.0
    assert get_method("fd").expected_order("lap", 2, 3) == 2.0


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")
def test_derivatives_warm_up_leaves_every_kernel_compiled():
    from mmsph_core.methods import get_method
    get_method("lsq").warm_up(3, 5)
    K = kernels()
    assert all(len(getattr(K, name).signatures) >= 1 for name in ("design", "post_qr", "lanes"))
