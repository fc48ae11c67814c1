"""The SPH kernels of mmsph_core.weights written out from their textbook forms (independent of
the library): ``W(r, h) = σ_d / h^d φ(r/h)``, support ``r < 2h``."""
from __future__ import annotations

import numpy as np


def cubic_phi(q):  # Monaghan's M4 spline
    return np.where(q < 1, 1 - 1.5 * q**2 + 0.75 * q**3, np.where(q < 2, 0.25 * (2 - q) ** 3, 0.0))


def cubic_dphi(q):
    return np.where(q < 1, -3 * q + 2.25 * q**2, np.where(q < 2, -0.75 * (2 - q) ** 2, 0.0))


def wendland_phi(q, dim):  # Wendland C2 with support 2h (1-D: its C2 form for d = 1)
    t = np.where(q < 2, 1 - q / 2, 0.0)
    return t**3 * (1 + 1.5 * q) if dim == 1 else t**4 * (1 + 2 * q)


def wendland_dphi(q, dim):
    t = np.where(q < 2, 1 - q / 2, 0.0)
    return -3 * q * t**2 if dim == 1 else -5 * q * t**3


SIGMA = {
    "cubic": {1: 2 / 3, 2: 10 / (7 * np.pi), 3: 1 / np.pi},
    "wendland": {1: 5 / 8, 2: 7 / (4 * np.pi), 3: 21 / (16 * np.pi)},
}
PHI = {"cubic": (lambda q, d: cubic_phi(q), lambda q, d: cubic_dphi(q)), "wendland": (wendland_phi, wendland_dphi)}
