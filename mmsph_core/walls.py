"""Walls: the box, the mirror rule of a field at each wall, and the two together.

One model for every method: the least-squares fits and classic SPH reflect source points
across the walls (mirror images, :mod:`mmsph_core.neighbors`), the grid methods fold ghost
nodes (:mod:`mmsph_core.grid`); both take the value of an image from a :class:`Parity`:

* ``"even"``: image value = f (``∂f/∂n = 0`` on the wall);
* ``("odd", g)``: image value = ``2g − f`` (``f = g`` on the wall).

A derivative of f has the rule that follows from differentiating ``f(2w − x) = f(x)``
resp. ``= 2g − f(x)``: an odd number of derivatives across the wall flips the type
(``"even" ↔ ("odd", 0)``), and any derivative has wall value 0
(:meth:`Parity.of_derivative`). Walls are named ``"x-", "x+", "y-", "y+", "z-", "z+"``.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

__all__ = ["WALLS", "Box", "Parity", "Mirror"]

WALLS = ("x-", "x+", "y-", "y+", "z-", "z+")


@dataclass(frozen=True)
class Box:
    """An axis-aligned box ``[lo_k, hi_k]`` in each dimension.

    Attributes
    ----------
    lo, hi : tuple of float
    """

    lo: tuple[float, ...]
    hi: tuple[float, ...]

    @classmethod
    def unit(cls, dim: int) -> "Box":
        return cls((0.0,) * dim, (1.0,) * dim)

    @property
    def dim(self) -> int:
        return len(self.lo)

    def contains(self, points: np.ndarray, tol: float = 0.0) -> np.ndarray:
        pts = np.asarray(points)
        return np.all((pts >= np.asarray(self.lo) - tol) & (pts <= np.asarray(self.hi) + tol), axis=1)

    def distance_to_wall(self, points: np.ndarray) -> np.ndarray:
        """Distance of each point to the nearest wall (used to tell interior points)."""
        pts = np.asarray(points)
        return np.min(np.minimum(pts - np.asarray(self.lo), np.asarray(self.hi) - pts), axis=1)

    def images(self, points: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Mirror images of the points within ``reach`` of a wall (edges and corners: the
        images across several walls): ``(positions, index of the point, flip mask)``, the
        mask with bit ``2k`` set for a reflection across the lower wall of axis k and bit
        ``2k + 1`` across the upper."""
        sources = np.asarray(points, dtype=float)
        dim = sources.shape[1]
        lo, hi = np.asarray(self.lo), np.asarray(self.hi)
        near_lo = sources - lo < reach
        near_hi = hi - sources < reach
        pos, idx, flips = [], [], []
        for combo in itertools.product((0, 1, 2), repeat=dim):
            if not any(combo):
                continue
            mask = np.ones(len(sources), bool)
            for k, c in enumerate(combo):
                if c == 1:
                    mask &= near_lo[:, k]
                elif c == 2:
                    mask &= near_hi[:, k]
            if not mask.any():
                continue
            p = sources[mask].copy()
            code = 0
            for k, c in enumerate(combo):
                if c == 1:
                    p[:, k] = 2 * lo[k] - p[:, k]
                    code |= 1 << (2 * k)
                elif c == 2:
                    p[:, k] = 2 * hi[k] - p[:, k]
                    code |= 1 << (2 * k + 1)
            pos.append(p)
            idx.append(np.flatnonzero(mask))
            flips.append(np.full(int(mask.sum()), code, dtype=np.int8))
        if not pos:
            return np.zeros((0, dim)), np.zeros(0, np.int64), np.zeros(0, np.int8)
        return np.concatenate(pos), np.concatenate(idx), np.concatenate(flips)

    def reflect(self, points: np.ndarray) -> np.ndarray:
        """The points with every coordinate that left the box reflected back across its wall
        (a point at most one box width outside)."""
        lo, hi = np.asarray(self.lo), np.asarray(self.hi)
        x = np.where(points < lo, 2 * lo - points, points)
        return np.where(x > hi, 2 * hi - x, x)


def _normalise(wall: str, rule):
    """``"even"`` or ``("odd", g)`` with a finite float g; anything else is an error."""
    if rule == "even" or (isinstance(rule, (tuple, list)) and len(rule) == 2 and rule[0] == "even"
                          and float(rule[1]) == 0.0):
        return "even"
    if isinstance(rule, (tuple, list)) and len(rule) == 2 and rule[0] == "odd":
        g = float(rule[1])
        if np.isfinite(g):
            return ("odd", g)
    if rule == "odd":
        raise ValueError(f"wall {wall!r}: an odd rule needs a wall value, use ('odd', g)")
    raise ValueError(f"wall {wall!r}: rule must be 'even' or ('odd', value), got {rule!r}")


@dataclass(frozen=True)
class Parity:
    """Mirror rules of one field, one per wall (see the module docstring).

    ``Parity({"x-": "even", "x+": "even", "y-": ("odd", 1.0), "y+": ("odd", 0.0)})``.
    A mapping ``{wall: rule}`` is accepted wherever a Parity is.

    Images across several walls (edges, corners) apply the rules axis by axis in axis
    order; that is well defined when Dirichlet walls of different values do not meet.
    """

    rules: dict = field(default_factory=dict)

    def __post_init__(self):
        rules = {}
        for wall, rule in dict(self.rules).items():
            if wall not in WALLS:
                raise ValueError(f"unknown wall {wall!r}; walls are {WALLS}")
            rules[wall] = _normalise(wall, rule)
        object.__setattr__(self, "rules", rules)

    @classmethod
    def of(cls, parity: "Parity | Mapping | None") -> "Parity | None":
        """A Parity from a Parity or a ``{wall: rule}`` mapping (None stays None)."""
        if parity is None or isinstance(parity, Parity):
            return parity
        if not isinstance(parity, Mapping):
            raise ValueError(f"parity must be a Parity or a mapping wall -> rule, got {type(parity).__name__}")
        return cls(dict(parity))

    def rule(self, axis: int, side: int):
        """The rule at the lower (``side = 0``) or upper wall normal to ``axis``."""
        wall = "xyz"[axis] + ("-" if side == 0 else "+")
        try:
            return self.rules[wall]
        except KeyError:
            raise ValueError(f"mirror boundary needs a rule for wall {wall!r}; given: {sorted(self.rules)}") from None

    def require(self, dim: int) -> "Parity":
        """Check that every wall of a ``dim``-box has a rule, and no other wall; returns self."""
        walls = WALLS[: 2 * dim]
        extra = [w for w in self.rules if w not in walls]
        if extra:
            raise ValueError(f"unknown wall {extra[0]!r} for dim={dim}; walls are {walls}")
        missing = [w for w in walls if w not in self.rules]
        if missing:
            raise ValueError(f"mirror walls need a rule for every wall {walls}; missing wall {missing[0]!r}")
        return self

    def of_derivative(self, alpha) -> "Parity":
        """The rules of the derivative ``D^α f`` (α a multi-index): across a wall normal to
        axis k the type flips when α_k is odd; every derivative has wall value 0."""
        alpha = tuple(int(a) for a in alpha)
        if not any(alpha):
            return self
        out = {}
        for wall, rule in self.rules.items():
            k = "xyz".index(wall[0])
            odd_type = rule != "even"
            if k < len(alpha) and alpha[k] % 2 == 1:
                odd_type = not odd_type
            out[wall] = ("odd", 0.0) if odd_type else "even"
        return Parity(out)

    def image_map(self, flips: np.ndarray, dim: int) -> tuple[np.ndarray, np.ndarray]:
        """Sign σ and constant κ of the image value ``σ f_j + κ`` for each flip mask
        (bit ``2k``: reflected across the lower wall of axis k, bit ``2k + 1``: the upper)."""
        flips = np.asarray(flips)
        sigma = np.ones(flips.shape)
        kappa = np.zeros(flips.shape)
        for k in range(dim):
            for side in (0, 1):
                sel = (flips >> (2 * k + side)) & 1 == 1
                if not sel.any():
                    continue
                r = self.rule(k, side)
                if r != "even":
                    g = float(r[1])
                    # f -> 2g - f applied to (sigma f + kappa)
                    kappa = np.where(sel, 2 * g - kappa, kappa)
                    sigma = np.where(sel, -sigma, sigma)
        return sigma, kappa


@dataclass(frozen=True)
class Mirror:
    """Mirror walls: the box and the rules of the field (values; derivatives follow).

    With a Mirror a fit or an SPH sum uses the images of the sources across the walls and
    the grid methods fold their ghost nodes; the operators are then affine (their
    ``offsets`` hold the Dirichlet wall values)."""

    box: Box
    parity: Parity

    def __post_init__(self):
        if not isinstance(self.box, Box):
            raise ValueError(f"Mirror needs a Box, got {type(self.box).__name__}")
        object.__setattr__(self, "parity", Parity.of(self.parity).require(self.box.dim))

    @classmethod
    def unit(cls, dim: int, parity: "Parity | Mapping") -> "Mirror":
        return cls(Box.unit(dim), Parity.of(parity))
