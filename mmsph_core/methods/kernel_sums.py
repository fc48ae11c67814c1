"""Classic SPH, the kernel-sum baseline (eqs 34-36), built by
:func:`mmsph_core.sph.sph_operators` from :class:`SPHSettings`."""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..walls import Mirror
from ..weights import KERNELS
from .base import AXES, Method, canonical_target

__all__ = ["SPHSettings", "ClassicSPH"]


@dataclass(frozen=True)
class SPHSettings:
    """What a classic SPH build is given.

    Attributes:
        h: the smoothing length (absolute; the kernel's support is 2h).
        kernel: the kernel (:data:`mmsph_core.weights.KERNELS`).
        boundary: mirror walls (:class:`~mmsph_core.walls.Mirror`), or None: truncated kernels.
        conductivity: (N,) a conductivity per point, or None: ``lap`` is then ``∇·(κ∇f)``
            with the pairwise harmonic mean (:func:`mmsph_core.sph.sph_operators`).
        order: classic SPH has no Taylor order (0); kept so that every method's settings
            answer ``order``.
    """

    h: float | None = None
    kernel: str = "cubic"
    boundary: Mirror | None = None
    order: int = 0
    conductivity: np.ndarray | None = field(default=None, compare=False)

    def __post_init__(self):
        if self.h is not None and not (np.isfinite(self.h) and self.h > 0):
            raise ValueError(f"SPHSettings(h={self.h!r}): the smoothing length must be a finite number > 0")
        if self.kernel not in KERNELS:
            raise ValueError(f"SPHSettings(kernel={self.kernel!r}): allowed are {', '.join(KERNELS)}")
        if self.boundary is not None and not isinstance(self.boundary, Mirror):
            raise ValueError(f"SPHSettings(boundary={self.boundary!r}): must be a Mirror or None")

    def with_(self, **changes) -> "SPHSettings":
        return replace(self, **changes)


@dataclass(frozen=True)
class ClassicSPH(Method):
    """Classic SPH sums (eqs 34-36): values, first derivatives and the Brookshaw Laplacian.
    Its ``f`` is the kernel interpolant of eq 34, not the data itself."""

    uses_neighbors: bool = False
    _builds_moments = True
    settings_type = SPHSettings

    def _why_not(self, target, key, dim, order):
        allowed = ("f",) + tuple("f" + AXES[k] for k in range(dim)) + ("lap",)
        if key not in {canonical_target(t, dim) for t in allowed}:
            return f"classic SPH gives only {', '.join(allowed)}"
        return None

    def _build(self, points, targets, s):
        from ..sph import sph_operators

        if s.h is None:
            raise ValueError("classic SPH needs the smoothing length: SPHSettings(h=...)")
        dim = points.shape[1]
        box, parity = (s.boundary.box, s.boundary.parity) if s.boundary is not None else (None, None)
        # the sums are built by name; a target spelled otherwise (``fxx`` is ``lap`` in 1-D) maps to it
        names = {canonical_target(t, dim): t for t in ("f",) + tuple("f" + AXES[k] for k in range(dim)) + ("lap",)}
        own = {t: names[canonical_target(t, dim)] for t in targets}
        op = sph_operators(points, sorted(set(own.values())), h=s.h, kernel=s.kernel, box=box, parity=parity,
                           conductivity=s.conductivity)
        op.matrices = {t: op.matrices[own[t]] for t in targets}
        op.offsets = {t: op.offsets[own[t]] for t in targets}
        return op
