"""Eulerian models: the operator ``M(t)`` of a grid or a fixed cloud, and a material
transported on it.

On points that do not move, the semi-discrete system is the Eulerian form of :mod:`.rhs`:
``M(t) = D + a(t) A`` with ``D`` the diffusion, ``A`` the advection at amplitude U and
``a(t)`` the flow's amplitude (1 when steady: then ``M`` is one constant matrix, built
once). A material field ``C`` is advected with the method's own operators and no
diffusion, ``∂C/∂t = −a(t) u·∇C``, as a block of the state beside T:
``y = [T moments; C moments]``, ``M = diag(M_T, M_C)``. With its derivative moments (IDO
carries the gradient, the CIP/IDO way of capturing an interface) it starts as one of the
material's :data:`~.materials.FIELDS`:

* ``level`` (the default): the smooth level function of
  :meth:`~.materials.Material.level_moments`, its sign the material. The walls take the
  method's one-sided closures (a level function has no parity at a wall; the flow does not
  cross the walls, so nothing comes in): a linear level function is advected exactly.
* ``indicator``: the indicator smoothed over one spacing, ``½ (1 − tanh(d / dx))`` with
  ``d`` the signed distance (:meth:`~.materials.Material.smooth`), all walls even,
  classified at ½ (a sharp indicator with zero derivative moments gave grid IDO 0.036
  misclassified at P/2 of P = 0.04, n = 32, about half the disk).

Under a velocity of fixed shape the semi-discrete flow map of the indicator is
``exp(∫₀ᵗ a dτ · A)``, and ``∫₀^P a = 0``: a linear Eulerian scheme returns its
semi-discrete field exactly at t = P (only the time integration's error remains), so the
label error at P/2, the largest deformation, is what tells the schemes apart.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..operator import Affine
from .flow import Flow
from .problem import MIRROR_EVEN
from .rhs import rhs_targets, semi_discrete

__all__ = ["EulerianOperator"]


class EulerianOperator:
    """``(M(t), c(t))`` of a model on fixed points, with a material block if asked for.

    Parameters
    ----------
    method : the registered method
    settings : its build settings (the material's are the same with all walls even)
    flow : the prescribed :class:`~.flow.Flow`
    points : (N, 2) the points
    op : the method's operators for T on the points (the targets of :func:`.rhs.rhs_targets`)
    material : a :class:`~.materials.Material` to transport, or None
    """

    def __init__(self, method, settings, flow: Flow, points, op, material=None):
        self.flow = flow
        pts = points
        unit = Flow(flow.peclet)  # the steady flow: amplitude 1
        full = semi_discrete(op, method, pts, unit, 0.0, moving=False)
        if flow.steady:
            self._diffusion, self._advection = full, None
        else:  # M(t) = D + a(t) A: the diffusion and the advection at amplitude 1 apart
            self._diffusion = Affine.vstack([op[t] for t in method.diffusion_targets(2)])
            self._advection = full - self._diffusion
        self._material = None
        if material is not None:
            walls = MIRROR_EVEN if material.field == "indicator" else None  # None: one-sided closures
            op_c = method.build(pts, rhs_targets(method, moving=False, diffusion=False), settings.with_(boundary=walls))
            self._material = semi_discrete(op_c, method, pts, unit, 0.0, moving=False, diffusion=False)
        self._cache: dict[float, tuple] = {}

    def __call__(self, t: float):
        """``(M, c)`` at time t (one constant pair in a steady flow)."""
        flow = self.flow
        key = 0.0 if flow.steady else float(t)
        if key not in self._cache:
            a = flow.amplitude(t)
            T = self._diffusion if self._advection is None else self._diffusion + self._advection * a
            if self._material is None:
                M, c = T.A.tocsr(), T.c
            else:
                C = self._material if flow.steady else self._material * a
                M, c = sp.block_diag([T.A, C.A], format="csr"), np.concatenate([T.c, C.c])
            if len(self._cache) >= 2:  # the latest times only (a stepper asks for t and t + dt)
                self._cache.pop(next(iter(self._cache)))
            self._cache[key] = (M, c)
        return self._cache[key]
