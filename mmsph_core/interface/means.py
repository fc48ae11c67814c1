"""Averaged conductivities: the interface treatments of the grid baseline and of classic SPH.

* :func:`harmonic_mean` ``2 κ_a κ_b / (κ_a + κ_b)`` — the conductivity of two equal
  layers in series: a face between two cells (finite volumes), a pair of SPH particles
  (Cleary & Monaghan 1999: ``4 κ_i κ_j / (κ_i + κ_j)`` in their sum is twice it);
* :func:`arithmetic_mean` ``(κ_a + κ_b)/2`` — the plain average (no treatment);
* :func:`marker_conductivity` — marker-in-cell: the harmonic mean of the conductivity over
  ``m × m`` markers per cell, each marker of the material the sign of the level function
  gives there.
"""
from __future__ import annotations

import numpy as np

__all__ = ["harmonic_mean", "arithmetic_mean", "marker_conductivity"]


def harmonic_mean(a, b):
    """``2ab/(a + b)`` elementwise (a, b > 0)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return 2.0 * a * b / (a + b)


def arithmetic_mean(a, b):
    """``(a + b)/2`` elementwise."""
    return 0.5 * (np.asarray(a, float) + np.asarray(b, float))


def marker_conductivity(material, n: int, markers: int) -> np.ndarray:
    """(n, n): per cell of the unit square, ``m² / Σ_markers 1/κ(marker)`` with markers at
    ``(i + (a + ½)/m) dx, (j + (b + ½)/m) dx`` (``material``: a
    :class:`~mmsph_core.inclusion.options.MaterialPair`, sampled at the markers)."""
    if not isinstance(markers, (int, np.integer)) or markers < 1:
        raise ValueError(f"markers must be a whole number >= 1, got {markers!r}")
    dx = 1.0 / n
    base = np.arange(n) * dx
    inv = np.zeros((n, n))
    sub = (np.arange(markers) + 0.5) / markers * dx
    for sa in sub:
        for sb in sub:
            X, Z = np.meshgrid(base + sa, base + sb, indexing="ij")
            phi = material.sample(np.c_[X.ravel(), Z.ravel()]).reshape(n, n)
            inv += 1.0 / material.conductivity(phi)
    return markers * markers / inv
