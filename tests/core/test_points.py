"""Point sets (mmsph_core.points): the stress point sets stay in the unit box."""
from __future__ import annotations

import numpy as np
import pytest

from mmsph_core.points import POINT_SETS, point_set


@pytest.mark.parametrize("kind", POINT_SETS)
def test_point_sets_stay_in_the_box(kind):
    p = point_set(kind, 12, 0.5, np.random.default_rng(0))
    assert p.shape[1] == 2 and len(p) > 10
    assert np.all((p >= 0) & (p <= 1))
