"""The circular inclusion: its parameters, the exact 2-D Maxwell (Rayleigh) solution, the
level function of its material and the Dirichlet data of the walls.

The problem: ``∇·(κ∇T) = 0`` in the unit box ``[0, 1]²`` (axes ``x`` and ``z``; the second
axis is called ``y`` in target names), ``κ = k`` inside the circle of radius ``a`` about
``c = (c_x, c_z)`` and ``κ = 1`` outside. Across the circle ``T`` and the normal flux
``κ ∂T/∂n`` are continuous. With ``x' = x − c_x``, ``z' = z − c_z``, ``r² = x'² + z'²`` and
``β = (k − 1)/(k + 1)`` the exact solution in the uniform far field ``T = ½ − z'`` is

    inside  (r < a):  T = ½ − z' · 2/(k + 1)
    outside (r ≥ a):  T = ½ − z' (1 − β a²/r²)

with the gradient outside

    ∂T/∂x = −2 β a² x' z' / r⁴,     ∂T/∂z = −1 + β a² (x'² − z'²) / r⁴.

Both sides are harmonic; at ``r = a`` both give ``½ − z' 2/(k+1)`` and
``k ∂_r T_in = ∂_r T_out = −2k sinθ/(k+1)``. The walls carry the exact ``T`` (Dirichlet).
"""
from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np

__all__ = ["Inclusion", "WallData"]


def _finite_real(x) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool) and bool(np.isfinite(x))


@dataclass(frozen=True)
class WallData:
    """Dirichlet data on the walls of the unit box: a field's value and gradient there.

    Attributes
    ----------
    value : callable ``(M, d) points → (M,)``, the prescribed ``T`` on the walls
    gradient : callable ``(M, d) points → (M, d)``; only its tangential components are
        used (they are the derivatives of the wall data along the wall)
    """

    value: object
    gradient: object


@dataclass(frozen=True)
class Inclusion:
    """A circular inclusion of conductivity ``k`` in a matrix of conductivity 1.

    Parameters
    ----------
    conductivity : k, finite and > 0
    radius : a, finite and > 0
    centre : (c_x, c_z); the circle must lie strictly inside the unit box
        (``a < min(c_x, c_z, 1 − c_x, 1 − c_z)``)

    Raises
    ------
    ValueError
        naming the parameter, its value and what is allowed.
    """

    conductivity: float
    radius: float = 0.25
    centre: tuple[float, float] = (0.5, 0.5)

    def __post_init__(self):
        k, a = self.conductivity, self.radius
        if not _finite_real(k) or k <= 0:
            raise ValueError(f"conductivity k = {k!r}: the inclusion's conductivity must be a finite number > 0")
        if not _finite_real(a) or a <= 0:
            raise ValueError(f"radius a = {a!r}: the inclusion's radius must be a finite number > 0")
        c = tuple(self.centre) if isinstance(self.centre, (tuple, list, np.ndarray)) else ()
        if len(c) != 2 or not all(_finite_real(v) for v in c):
            raise ValueError(f"centre = {self.centre!r}: give two finite coordinates [x, z]")
        gap = min(c[0], c[1], 1.0 - c[0], 1.0 - c[1])
        if a >= gap:
            raise ValueError(f"a circle of radius {a} about {list(c)} leaves the unit box (or touches a wall): "
                             f"the radius must be < {gap:.6g}, the distance from the centre to the nearest wall")
        object.__setattr__(self, "conductivity", float(k))
        object.__setattr__(self, "radius", float(a))
        object.__setattr__(self, "centre", (float(c[0]), float(c[1])))

    # ------------------------------------------------------------------ geometry
    @property
    def beta(self) -> float:
        """``β = (k − 1)/(k + 1)``, the strength of the outer dipole."""
        k = self.conductivity
        return (k - 1.0) / (k + 1.0)

    def _local(self, points):
        p = np.asarray(points, dtype=float)
        if p.ndim != 2 or p.shape[1] != 2:
            raise ValueError(f"points must have shape (N, 2), got {p.shape}")
        return p[:, 0] - self.centre[0], p[:, 1] - self.centre[1]

    def level(self, points) -> np.ndarray:
        """The material's level function, the signed distance ``φ = r − a`` (< 0 inside)."""
        xp, zp = self._local(points)
        return np.hypot(xp, zp) - self.radius

    def kappa(self, points) -> np.ndarray:
        """Pointwise conductivity: ``k`` where ``φ < 0``, 1 elsewhere."""
        return np.where(self.level(points) < 0, self.conductivity, 1.0)

    # ------------------------------------------------------------------ the exact solution
    def temperature(self, points) -> np.ndarray:
        """Exact ``T`` (see the module docstring); points with ``r < a`` take the inner branch."""
        xp, zp = self._local(points)
        r2 = xp * xp + zp * zp
        inside = r2 < self.radius ** 2
        with np.errstate(divide="ignore", invalid="ignore"):
            outer = 0.5 - zp * (1.0 - self.beta * self.radius ** 2 / r2)
        inner = 0.5 - zp * 2.0 / (self.conductivity + 1.0)
        return np.where(inside, inner, outer)

    def gradient(self, points) -> np.ndarray:
        """Exact ``∇T = (∂T/∂x, ∂T/∂z)``, shape (N, 2)."""
        xp, zp = self._local(points)
        r2 = xp * xp + zp * zp
        inside = r2 < self.radius ** 2
        ba2 = self.beta * self.radius ** 2
        with np.errstate(divide="ignore", invalid="ignore"):
            r4 = r2 * r2
            gx = -2.0 * ba2 * xp * zp / r4
            gz = -1.0 + ba2 * (xp * xp - zp * zp) / r4
        gin = -2.0 / (self.conductivity + 1.0)
        return np.stack([np.where(inside, 0.0, gx), np.where(inside, gin, gz)], axis=1)

    def flux(self, points) -> np.ndarray:
        """Exact heat flux ``−κ ∇T``, shape (N, 2)."""
        return -self.kappa(points)[:, None] * self.gradient(points)

    def top_heat(self) -> float:
        """Heat through the top wall, ``Q = ∫₀¹ −κ ∂T/∂z (x, 1) dx``, in closed form.

        At ``z = 1`` (outside the circle, κ = 1) ``−∂T/∂z = 1 − β a² (x'² − h²)/(x'² + h²)²`` with
        ``h = 1 − c_z``, and ``∫ (x'² − h²)/(x'² + h²)² dx' = −x'/(x'² + h²)``, so

            Q = 1 + β a² [ (1 − c_x)/((1 − c_x)² + h²) + c_x/(c_x² + h²) ].
        """
        cx, cz = self.centre
        h = 1.0 - cz
        return 1.0 + self.beta * self.radius ** 2 * ((1.0 - cx) / ((1.0 - cx) ** 2 + h * h) + cx / (cx * cx + h * h))

    def walls(self) -> WallData:
        """The Dirichlet data of the four walls: the exact ``T`` and its gradient."""
        return WallData(value=self.temperature, gradient=self.gradient)
