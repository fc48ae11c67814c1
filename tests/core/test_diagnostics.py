"""Field diagnostics (mmsph_core.diagnostics): the rounding floor of an operator's result."""
from __future__ import annotations

import pytest


def test_rounding_floor_is_u_times_the_magnitude_of_the_terms():
    import numpy as np
    import scipy.sparse as sp

    from mmsph_core.diagnostics import rounding_floor

    A = sp.csr_matrix(np.array([[1.0, -1.0], [2.0, 0.0]]))
    m = np.array([3.0, 3.0])  # row 1 cancels: its terms' magnitude is 6, its value 0
    exact = np.array([0.0, 6.0])
    rms_terms = np.sqrt((6.0**2 + 6.0**2) / 2)
    assert rounding_floor(A, m, exact) == pytest.approx(2.0**-53 * rms_terms / np.sqrt(18.0))
