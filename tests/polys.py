"""Random polynomials generated from the multi-indices, with exact derivatives (test helper)."""
from __future__ import annotations

import numpy as np

from mmsph_core.basis import multi_indices, parse_target


class RandomPolynomial:
    """``f(x) = Σ_{|α| ≤ degree} c_α x^α`` with normal random coefficients.

    Only the top-degree part matters for exactness boundaries, so every monomial of the
    top degree gets a coefficient of magnitude ≥ 0.5 (no accidental near-cancellation).
    """

    def __init__(self, dim: int, degree: int, rng: np.random.Generator, center: float = 0.5):
        self.dim = dim
        self.alphas = multi_indices(dim, degree, 0)
        c = rng.normal(size=len(self.alphas))
        top = self.alphas.sum(axis=1) == degree
        c[top] = np.sign(c[top]) * (0.5 + np.abs(c[top]))
        self.coef = c
        self.center = center

    def derivative(self, x: np.ndarray, d) -> np.ndarray:
        d = np.asarray(d, dtype=int)
        xs = np.asarray(x, dtype=float) - self.center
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

    def __call__(self, x):
        return self.derivative(x, np.zeros(self.dim, int))

    def target(self, x, name: str) -> np.ndarray:
        return sum(cf * self.derivative(x, a) for a, cf in parse_target(name, self.dim).items())

    def moments(self, x, n_moments: int) -> np.ndarray:
        rows = [self(x)]
        for k in range(n_moments - 1):
            rows.append(self.derivative(x, np.eye(self.dim, dtype=int)[k]))
        return np.array(rows)


def rel_l2(got, exact):
    """Relative L2 error, paper eq 38."""
    return float(np.sqrt(np.sum((got - exact) ** 2) / np.sum(exact**2)))
