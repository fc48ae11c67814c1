"""The convection problem apart from any discretisation: the box, the walls, the start.

Box ``0 ≤ x, z ≤ 1`` (the core's axis 1, called ``y`` in target names, is the paper's
vertical ``z``); ``T = 1`` at ``z = 0``, ``T = 0`` at ``z = 1``, ``∂T/∂x = 0`` at
``x = 0, 1`` (eq 42) as mirror images: the Dirichlet plates odd about the wall value, the
insulating side walls even (:data:`MIRROR_T`); the gradient moments get the parities the
symmetry implies (the operators handle that). ``T = 1 − z`` at ``t = 0`` (eq 43,
corrected), so every moment of the start is known (:func:`initial_moments`). The flow is
in :mod:`.flow`, the materials in :mod:`.materials`.
"""
from __future__ import annotations

import numpy as np

from ..basis import parse_target
from ..methods import METHODS
from ..points import jitter, lattice
from ..walls import Box, Mirror, Parity

__all__ = ["T_BOTTOM", "T_TOP", "BOX", "PARITY_T", "MIRROR_T", "PARITY_T_HOMOGENEOUS", "MIRROR_EVEN", "initial_points", "initial_moments",
           "convection_methods"]

T_BOTTOM, T_TOP = 1.0, 0.0
BOX = Box.unit(2)
#: the mirror rules of T: Dirichlet plates odd about their value, insulated side walls even
PARITY_T = Parity({"x-": "even", "x+": "even", "y-": ("odd", T_BOTTOM), "y+": ("odd", T_TOP)})
MIRROR_T = Mirror(BOX, PARITY_T)
#: the same walls with the plates' values 0 (the linear part of an operator: its spectrum)
PARITY_T_HOMOGENEOUS = Parity({"x-": "even", "x+": "even", "y-": ("odd", 0.0), "y+": ("odd", 0.0)})
#: the mirror walls of a passive field with no flux through any wall (a material indicator)
MIRROR_EVEN = Mirror(BOX, Parity({"x-": "even", "x+": "even", "y-": "even", "y+": "even"}))


def initial_points(n: int, noise: float, seed: int) -> np.ndarray:
    """Cell-centred lattice of n² particles, optionally jittered (fraction ``noise`` of dx)."""
    pts = lattice(n, 2)
    if noise > 0:
        pts = jitter(pts, noise, 1.0 / n, np.random.default_rng(seed))
    return pts


def initial_moments(points: np.ndarray, moments: tuple[str, ...]) -> np.ndarray:
    """The stacked moments (e.g. ``("f", "fx", "fy")``) of ``T = 1 − z`` at the points:
    ``T`` itself, ``T_z = T_top − T_bottom``, every other derivative 0."""
    z = np.asarray(points, float)[:, 1]
    out = []
    for name in moments:
        ((alpha, _),) = parse_target(name, 2).items()
        if alpha == (0, 0):
            out.append(T_BOTTOM + (T_TOP - T_BOTTOM) * z)
        elif alpha == (0, 1):
            out.append(np.full_like(z, T_TOP - T_BOTTOM))
        else:
            out.append(np.zeros_like(z))
    return np.concatenate(out)


def convection_methods() -> tuple[str, ...]:
    """The registered methods the convection models can run: those that take mirror walls in
    2-D (lattice methods on the grid model, the others on particles)."""
    return tuple(name for name, m in METHODS.items() if m.walls and 2 in m.dims)
