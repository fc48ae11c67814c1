"""Least-squares weight functions and SPH kernels.

Weight functions ``w(q)`` of the normalised distance ``q = r / re`` (paper eq 8 leaves the
choice open); all vanish for ``q >= 1``:

=============  ==========================================
``quadratic``  ``(1 − q)²``  (the LSMPS choice)
``gaussian``   ``exp(−9 q²)`` truncated at q = 1 (``e^{-9}`` at the edge)
``wendland``   Wendland C2, ``(1 − q)⁴ (1 + 4q)``
``uniform``    ``1``
=============  ==========================================

SPH kernels ``W(r, h)`` (eqs 34-36) with support radius ``2h`` and their radial
derivatives ``∂W/∂r``, normalised to unit integral in d = 1, 2, 3:
``cubic`` (Monaghan's M4 spline) and ``wendland`` (Wendland C2; in 1-D the C2 form
``(1 − q/2)³ (1 + 3q/2)``).
"""
from __future__ import annotations

from typing import Callable

import numpy as np

__all__ = ["WEIGHTS", "weight", "KERNELS", "Kernel", "kernel"]


def _quadratic(q):
    return np.where(q < 1.0, (1.0 - q) ** 2, 0.0)


def _gaussian(q):
    return np.where(q < 1.0, np.exp(-9.0 * q * q), 0.0)


def _wendland_w(q):
    return np.where(q < 1.0, (1.0 - q) ** 4 * (1.0 + 4.0 * q), 0.0)


def _uniform(q):
    return np.where(q < 1.0, 1.0, 0.0)


WEIGHTS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "quadratic": _quadratic,
    "gaussian": _gaussian,
    "wendland": _wendland_w,
    "uniform": _uniform,
}


def weight(name: str) -> Callable[[np.ndarray], np.ndarray]:
    """The weight function ``w(q)`` registered as ``name`` (see module docstring)."""
    try:
        return WEIGHTS[name]
    except KeyError:
        raise ValueError(f"unknown weight {name!r}; allowed: {sorted(WEIGHTS)}") from None


class Kernel:
    """An SPH kernel ``W(r, h) = σ_d / h^d · φ(r / h)`` with support ``r < 2h``.

    Attributes
    ----------
    name : str
    support : float
        Support radius in units of h (2 for both kernels here).
    """

    support = 2.0

    def __init__(self, name: str, phi, dphi, sigma: dict[int, float]):
        self.name = name
        self._phi = phi
        self._dphi = dphi
        self._sigma = sigma

    def _norm(self, h, dim):
        if dim not in self._sigma:
            raise ValueError(f"kernel {self.name!r} has no normalisation for dim={dim}")
        return self._sigma[dim] / h**dim

    def __call__(self, r, h, dim):
        """``W(r, h)``."""
        q = np.asarray(r, dtype=float) / h
        return self._norm(h, dim) * self._phi(q, dim)

    def dr(self, r, h, dim):
        """Radial derivative ``∂W/∂r``; ``∇_i W_ij = ∂W/∂r (x_i − x_j)/r`` (eq 35)."""
        q = np.asarray(r, dtype=float) / h
        return self._norm(h, dim) / h * self._dphi(q, dim)


def _cubic_phi(q, dim):
    return np.where(q < 1, 1 - 1.5 * q**2 + 0.75 * q**3, np.where(q < 2, 0.25 * (2 - q) ** 3, 0.0))


def _cubic_dphi(q, dim):
    return np.where(q < 1, -3 * q + 2.25 * q**2, np.where(q < 2, -0.75 * (2 - q) ** 2, 0.0))


def _wc2_phi(q, dim):
    t = np.clip(1 - q / 2, 0.0, None)
    if dim == 1:
        return t**3 * (1.5 * q + 1)
    return t**4 * (2 * q + 1)


def _wc2_dphi(q, dim):
    t = np.clip(1 - q / 2, 0.0, None)
    if dim == 1:
        # d/dq [t^3 (1.5q+1)] = -1.5 t^2 (1.5q+1) + 1.5 t^3 = -3.75 q t^2 ... simplified below
        return -1.5 * t**2 * (1.5 * q + 1) + 1.5 * t**3
    # d/dq [t^4 (2q+1)] = -2 t^3 (2q+1) + 2 t^4 = -5 q t^3
    return -5.0 * q * t**3


KERNELS: dict[str, Kernel] = {
    # M4 cubic spline: sigma = 2/3, 10/(7 pi), 1/pi
    "cubic": Kernel("cubic", _cubic_phi, _cubic_dphi, {1: 2.0 / 3.0, 2: 10.0 / (7.0 * np.pi), 3: 1.0 / np.pi}),
    # Wendland C2 with support 2h: 1-D 5/8, 2-D 7/(4 pi), 3-D 21/(16 pi)
    "wendland": Kernel("wendland", _wc2_phi, _wc2_dphi, {1: 0.625, 2: 7.0 / (4.0 * np.pi), 3: 21.0 / (16.0 * np.pi)}),
}


def kernel(name: str) -> Kernel:
    """The SPH kernel registered as ``name`` (``cubic`` or ``wendland``)."""
    try:
        return KERNELS[name]
    except KeyError:
        raise ValueError(f"unknown SPH kernel {name!r}; allowed: {sorted(KERNELS)}") from None
