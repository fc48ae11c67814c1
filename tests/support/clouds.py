"""Jittered clouds of the unit box: ``cloud(n, dim)`` (points and spacing) and
``jittered_cloud(n)`` (2-D points only), and the cloud ``PTS`` with its radius ``RE`` of the
fit's argument tests."""
from __future__ import annotations

import numpy as np

from mmsph_core import jitter, lattice


def cloud(n, dim, noise=0.3, seed=0):
    dx = 1.0 / n
    return jitter(lattice(n, dim), noise, dx, np.random.default_rng(seed)), dx


def jittered_cloud(n, noise=0.3, seed=0):
    return jitter(lattice(n, 2), noise, 1.0 / n, np.random.default_rng(seed))


PTS = jitter(lattice(12, 2), 0.3, 1 / 12, np.random.default_rng(0))
RE = 3.6 / 12
