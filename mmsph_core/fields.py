"""Analytic test fields with exact derivatives of every order.

* :class:`SinSin` — ``f = Π_k sin(π x_k)`` (paper eq 37 in 2-D).
* :class:`Polynomial` — ``f = Σ_{|α| ≤ D} c_α (x − x_c)^α`` with seeded normal
  coefficients (the top-degree ones at least 0.5 in magnitude, so an exactness boundary
  is never hidden by a near-zero coefficient).

Both give ``derivative(points, α)`` for any multi-index α, ``target(points, name)`` for
any target name of :func:`mmsph_core.basis.parse_target`, and ``moments(points, m)``: the
stacked ``(f, f_x, f_y, ...)`` rows that the multi-moment operators take.
"""
from __future__ import annotations

import numpy as np

from .basis import multi_indices, parse_target

__all__ = ["Field", "SinSin", "Polynomial", "make_field"]


class Field:
    dim: int

    def derivative(self, points: np.ndarray, alpha) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def __call__(self, points):
        return self.derivative(points, (0,) * self.dim)

    def target(self, points: np.ndarray, name: str) -> np.ndarray:
        """Exact value of a target (e.g. ``"lap"``) at the points."""
        return sum(cf * self.derivative(points, a) for a, cf in parse_target(name, self.dim).items())

    def moments(self, points: np.ndarray, n_moments: int) -> np.ndarray:
        """``(f, f_x, f_y, …)[:n_moments]`` at the points, shape (n_moments, N)."""
        rows = [self(points)]
        for k in range(n_moments - 1):
            rows.append(self.derivative(points, np.eye(self.dim, dtype=int)[k]))
        return np.array(rows)


class SinSin(Field):
    """``f(x) = Π_k sin(π x_k)``; ``D^α f = Π_k π^{α_k} sin(π x_k + α_k π/2)``."""

    def __init__(self, dim: int = 2):
        self.dim = dim

    def derivative(self, points, alpha):
        pts = np.asarray(points, dtype=float)
        out = np.ones(len(pts))
        for k, a in enumerate(alpha):
            out = out * np.pi ** a * np.sin(np.pi * pts[:, k] + a * np.pi / 2)
        return out


class Polynomial(Field):
    """Seeded random polynomial of total degree ``degree`` about ``center``."""

    def __init__(self, dim: int, degree: int, rng: np.random.Generator, center: float = 0.5):
        if degree < 0:
            raise ValueError(f"polynomial degree must be >= 0, got {degree}")
        self.dim = dim
        self.alphas = multi_indices(dim, degree, 0)
        c = rng.normal(size=len(self.alphas))
        top = self.alphas.sum(axis=1) == degree
        c[top] = np.sign(c[top]) * (0.5 + np.abs(c[top]))
        self.coef = c
        self.center = center

    def derivative(self, points, alpha):
        d = np.asarray(alpha, dtype=int)
        xs = np.asarray(points, dtype=float) - self.center
        out = np.zeros(len(xs))
        for a, c in zip(self.alphas, self.coef):
            if np.any(a < d):
                continue
            term = np.full(len(xs), c)
            for k in range(self.dim):
                fac = 1.0
                for m in range(d[k]):
                    fac *= a[k] - m
                term = term * fac * xs[:, k] ** (a[k] - d[k])
            out += term
        return out


def make_field(spec: str, dim: int, seed: int = 0) -> Field:
    """``"sinsin"`` or ``"poly:D"`` (seeded random polynomial of total degree D)."""
    if spec == "sinsin":
        return SinSin(dim)
    if isinstance(spec, str) and spec.startswith("poly:"):
        try:
            degree = int(spec[5:])
        except ValueError:
            degree = -1
        if degree < 0:
            raise ValueError(f"function {spec!r}: 'poly:D' needs an integer degree D >= 0")
        return Polynomial(dim, degree, np.random.default_rng([seed, 7919]))
    raise ValueError(f"unknown function {spec!r}; allowed: 'sinsin' or 'poly:D' (D an integer >= 0)")
