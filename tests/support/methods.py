"""Points and settings for any registered method (mmsph_core.methods): the lattice or a
jittered cloud at ``N_SIDE[dim]`` points per side, and the settings of the method's family
(support 3.9 dx, h = 1.3 dx)."""
from __future__ import annotations

import numpy as np

from mmsph_core import Radius, jitter, lattice
from mmsph_core.methods import GridSettings, LeastSquaresSettings, SPHSettings


N_SIDE = {1: 24, 2: 12, 3: 7}


def _points(method, dim):
    n = N_SIDE[dim]
    pts = lattice(n, dim)
    return pts if method.lattice else jitter(pts, 0.2, 1.0 / n, np.random.default_rng(1)), n


def _settings(method, n, order, boundary=None):
    """The settings of ``method``'s family at ``n`` per side: support 3.9 dx, h = 1.3 dx."""
    kind = method.settings_type
    if kind is LeastSquaresSettings:
        return LeastSquaresSettings(order=order, neighbors=Radius(3.9 / n), boundary=boundary)
    if kind is SPHSettings:
        return SPHSettings(h=1.3 / n, boundary=boundary)
    assert kind is GridSettings, kind
    return GridSettings(n=n, order=order, boundary=boundary)
