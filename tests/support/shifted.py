"""A jittered cloud strained a little by the flow, and its Fickian shift (the particle-shifting
tests of mmsph_core.convection.shifting and .regularise)."""
from __future__ import annotations

import numpy as np

from mmsph_core.convection import initial_points
from mmsph_core.convection.flow import advect
from mmsph_core.convection.shifting import fickian_shift
from mmsph_core.lsq import LeastSquaresSettings, Radius


N_SIDE = 16
DX = 1.0 / N_SIDE
RADIUS = 3 * 1.3 * DX
FITS = LeastSquaresSettings(order=5, neighbors=Radius(RADIUS))  # the Taylor correction's fits


def _shifted_cloud():
    """A jittered cloud, strained a little by the flow, and its Fickian shift."""
    p, _ = advect(initial_points(N_SIDE, 0.3, 7), 0.0, 1.0 / (np.pi * 100.0), 100.0)
    delta = fickian_shift(p, 1.3 * DX, DX, cap=0.25, sweeps=3)
    return p, delta
