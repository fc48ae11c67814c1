"""Materials carried by the flow: where a material starts, and where it is at time t.

A material is an indicator (1 inside, 0 outside) advected without diffusion. Its exact
value at a point and time follows from the backward trajectory: integrate ``dx/dt = −u``
from t back to 0 (:func:`~.flow.advect`) and evaluate the initial indicator there. The
layer: 1 below ``z = 0.5 + 0.1 sin 2πx`` at t = 0.
"""
from __future__ import annotations

import numpy as np

from .flow import advect

__all__ = ["label_curve", "initial_label", "exact_label", "label_error"]


def label_curve(x):
    """The initial material interface ``z = 0.5 + 0.1 sin 2πx``."""
    return 0.5 + 0.1 * np.sin(2 * np.pi * np.asarray(x))


def initial_label(points: np.ndarray) -> np.ndarray:
    """1 below the interface (``z < 0.5 + 0.1 sin 2πx``), 0 above."""
    p = np.asarray(points, float)
    return (p[:, 1] < label_curve(p[:, 0])).astype(float)


def exact_label(points: np.ndarray, t: float, peclet: float, max_cfl: float = 0.002) -> np.ndarray:
    """The exact label at ``points`` at time t: integrate ``dx/dt = −u`` back to t = 0 (the
    flow is steady; classic RK4, ``π U Δt_sub ≤ max_cfl``) and evaluate the initial curve."""
    back, _ = advect(np.asarray(points, float), t, 0.0, peclet, max_cfl)
    return initial_label(back)


def label_error(points: np.ndarray, label: np.ndarray, t: float, peclet: float) -> float:
    """Misclassified area fraction: the fraction of particles (each of area dx² = 1/N) whose
    carried label differs from the exact one."""
    return float(np.mean(np.asarray(label) != exact_label(points, t, peclet)))
