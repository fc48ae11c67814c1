"""Regular-grid derivative operators: finite differences and IDO (paper Table 1, column A).

:mod:`.fd` builds the finite differences (Fornberg weights, one-sided or mirror closures),
:mod:`.ido` the IDO operators (the quintic Hermite scheme, eqs 17-20); :mod:`.common` holds
what they share (argument checks, parities of derivatives, assembly into sparse operators).

Conventions (shared with :mod:`mmsph_core.points`):

* Box ``[lo, hi]^d``, cell-centred lattice of ``n`` nodes per axis,
  ``x_i = lo + (i + 1/2) dx`` with ``dx = (hi - lo) / n``; the walls sit half a spacing
  outside the outer nodes, so the mirror image of node ``i`` across the lower wall is the
  ghost node ``-1 - i`` and across the upper wall the ghost node ``2n - 1 - i``.
* Node ordering is C-order with axis 0 slowest (as :func:`mmsph_core.points.lattice`).
* Targets are strings ``"f"`` followed by axis letters ``x, y, z`` (axis 0, 1, 2), e.g.
  ``"fx"``, ``"fxx"``, ``"fxy"``, ``"fxyy"``; ``"lap"`` is the sum of the second
  derivatives; for IDO also ``"lap_x"``, ``"lap_y"``, ``"lap_xy"`` (derivatives of the
  Laplacian).
* Wall parity (mirror closure): a mapping ``{wall: rule}`` with walls ``"x-", "x+",
  "y-", "y+", "z-", "z+"`` and rule ``"even"`` (ghost value = value, i.e. ``df/dn = 0``)
  or ``("odd", g)`` (ghost value = ``2 g - f``, i.e. Dirichlet ``f = g`` on the wall).
* Every operator is affine, ``result = A @ f + c``: the builders return an
  :class:`~mmsph_core.operator.Operator` (as every builder of the core does); ``op[t]`` is an
  :class:`~mmsph_core.operator.Affine` that unpacks as ``A, c = op[t]``, with a CSR matrix
  ``A`` and a dense vector ``c`` (zeros for the one-sided closure).

Parity of derivatives (used for mixed derivatives and for the IDO derivative moments):
if ``f`` has rule ``r`` on a wall normal to axis ``k``, then a derivative of ``f`` taken
``q`` times along ``k`` (and any number of times along the wall) has, about that wall,

* ``q`` even: the same type as ``r`` with ``g`` replaced by 0 (``"even"`` stays ``"even"``),
* ``q`` odd: the flipped type, ``"even" -> ("odd", 0)`` and ``("odd", g) -> "even"``,

which follows from differentiating ``f(2w - x) = f(x)`` resp. ``= 2g - f(x)``. The wall
values ``g`` are constants per wall. Where two Dirichlet walls meet with different ``g``
the corner ghost is ambiguous; mixed FD derivatives apply the 1-D operators in increasing
axis order, so the ghost across the second axis uses the rule derived for the first
derivative (``g`` -> 0).
"""
from .common import AXES, WALLS
from .fd import FD_CLOSURES, fd_operators, fd_weights
from .ido import IDO_CLOSURES, IDO_TARGETS, ido_operators

__all__ = ["fd_weights", "fd_operators", "ido_operators", "IDO_TARGETS", "WALLS", "AXES",
           "FD_CLOSURES", "IDO_CLOSURES"]
