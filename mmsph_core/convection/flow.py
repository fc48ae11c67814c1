"""The prescribed flow of the convection problem (eq. 39) and the paths of particles in it.

``u = −U sin πx cos πz``, ``w = U cos πx sin πz`` (U the Péclet number): steady,
divergence-free, clockwise, with no normal velocity on the walls; a :class:`Flow` may
reverse it, ``u · cos(πt/P)``, so that every particle is back at its start at t = P.
:func:`velocity` and its
derivatives (:func:`velocity_gradient`, :func:`velocity_derivative`) accept mirror images outside
the box (the formula's extension is exactly the mirrored velocity); :func:`advect` moves
particles along the exact trajectories by classic RK4 substeps.
"""
from __future__ import annotations

from dataclasses import dataclass
from numbers import Real

import numpy as np

__all__ = ["Flow", "velocity", "velocity_gradient", "velocity_derivative", "advect", "check_peclet", "check_points"]


def check_peclet(peclet) -> float:
    if isinstance(peclet, bool) or not isinstance(peclet, Real):
        raise ValueError(f"peclet must be a finite real number >= 0, got {peclet!r}")
    u = float(peclet)
    if not np.isfinite(u) or u < 0:
        raise ValueError(f"peclet must be a finite real number >= 0, got {peclet!r}")
    return u


def check_points(points, allow_outside: bool = False) -> np.ndarray:
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"points must have shape (N, 2) with columns (x, z), got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        bad = pts[~np.all(np.isfinite(pts), axis=1)][0]
        raise ValueError(f"points must be finite, got the point {tuple(bad)}")
    if not allow_outside:
        out = np.any((pts < 0.0) | (pts > 1.0), axis=1)
        if np.any(out):
            i = int(np.flatnonzero(out)[0])
            raise ValueError(
                f"points must lie in the box 0 <= x <= 1, 0 <= z <= 1; point {i} is "
                f"(x, z) = ({pts[i, 0]!r}, {pts[i, 1]!r}) ({int(out.sum())} points outside)")
    return pts


def velocity(points: np.ndarray, peclet: float, allow_outside: bool = False
             ) -> tuple[np.ndarray, np.ndarray]:
    """Prescribed cellular velocity of eq. 39.

    ``u = -U sin(pi x) cos(pi z)``, ``w = U cos(pi x) sin(pi z)`` with ``U = peclet``:
    divergence-free, clockwise (rising at ``x < 1/2``), ``u = 0`` on ``x = 0, 1`` and
    ``w = 0`` on ``z = 0, 1``, ``max |(u, w)| = U``.

    Parameters
    ----------
    points : ndarray, shape (N, 2)
        Columns ``(x, z)`` in the box ``[0, 1]^2``.
    peclet : float
        ``U >= 0``, finite.
    allow_outside : bool, optional
        Accept points outside the box (e.g. mirror images for wall boundary conditions).
        The formula's extension is odd in ``u`` / even in ``w`` across ``x = 0, 1`` and even
        in ``u`` / odd in ``w`` across ``z = 0, 1``, i.e. exactly the mirrored velocity.

    Returns
    -------
    u, w : ndarray, shape (N,)

    Raises
    ------
    ValueError
        Negative or non-finite ``peclet``; points of wrong shape, non-finite or outside the box.
    """
    return velocity_derivative(points, peclet, (0, 0), allow_outside)


def velocity_gradient(points: np.ndarray, peclet: float, allow_outside: bool = False
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Gradient of the velocity of eq. 39 (used by the multi-moment eqs. 44-45).

    ``u_x = -pi U cos(pi x) cos(pi z)``, ``u_z = pi U sin(pi x) sin(pi z)``,
    ``w_x = -pi U sin(pi x) sin(pi z)``, ``w_z = pi U cos(pi x) cos(pi z)``
    (so ``u_x + w_z = 0``).

    Parameters
    ----------
    points : ndarray, shape (N, 2)
        Columns ``(x, z)`` in the box ``[0, 1]^2``.
    peclet : float
        ``U >= 0``, finite.
    allow_outside : bool, optional
        Accept points outside the box (see :func:`velocity`).

    Returns
    -------
    ux, uz, wx, wz : ndarray, shape (N,)

    Raises
    ------
    ValueError
        Negative or non-finite ``peclet``; points of wrong shape, non-finite or outside the box.
    """
    (ux, wx), (uz, wz) = (velocity_derivative(points, peclet, beta, allow_outside) for beta in ((1, 0), (0, 1)))
    return ux, uz, wx, wz


#: the k-th derivative of sin and of cos as (sign, function), k mod 4
_D_SIN = ((1.0, np.sin), (1.0, np.cos), (-1.0, np.sin), (-1.0, np.cos))
_D_COS = ((1.0, np.cos), (-1.0, np.sin), (-1.0, np.cos), (1.0, np.sin))


def velocity_derivative(points: np.ndarray, peclet: float, beta, allow_outside: bool = False,
                        amplitude: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """``(D^β u, D^β w)`` of the velocity of eq. 39, times ``amplitude`` (a reversing flow's
    ``cos πt/P``), for a multi-index ``β = (β_x, β_z)``:
    ``D^β u = −U π^|β| sin^(β_x)(πx) cos^(β_z)(πz)`` and
    ``D^β w = U π^|β| cos^(β_x)(πx) sin^(β_z)(πz)`` (``sin^(k)`` the k-th derivative);
    ``β = (0, 0)`` is :func:`velocity`, the first derivatives are :func:`velocity_gradient`
    (bit for bit, at amplitude 1)."""
    U = check_peclet(peclet)
    p = check_points(points, allow_outside)
    bx, bz = (int(b) for b in beta)
    scale = np.pi ** (bx + bz) * U * float(amplitude)
    x, z = np.pi * p[:, 0], np.pi * p[:, 1]
    (sx, fx), (sz, gz) = _D_SIN[bx % 4], _D_COS[bz % 4]
    u = (-sx * sz * scale) * fx(x) * gz(z)
    (sx, fx), (sz, gz) = _D_COS[bx % 4], _D_SIN[bz % 4]
    w = (sx * sz * scale) * fx(x) * gz(z)
    return u, w


def _vel(points, U):
    return np.stack(velocity(points, U, allow_outside=True), axis=1)


def advect(points: np.ndarray, t0: float, t1: float, peclet: float, max_cfl: float = 0.02) -> tuple[np.ndarray, int]:
    """Move particles with ``dx/dt = u`` (eq 41) from t0 to t1 by classic RK4 substeps.

    The substep satisfies ``π U Δt_sub ≤ max_cfl`` (π U is the largest velocity gradient),
    so the position error per substep is ~``max_cfl⁵/120``. The exact trajectories never
    cross a wall (the normal velocity vanishes there); a point that the integration
    puts outside is reflected back, and the number of such points is returned.
    """
    dt = t1 - t0
    if dt == 0 or peclet == 0:
        return points.copy(), 0
    nsub = max(1, int(np.ceil(np.pi * peclet * abs(dt) / max_cfl)))
    h = dt / nsub
    x = points.copy()
    for _ in range(nsub):
        k1 = _vel(x, peclet)
        k2 = _vel(x + 0.5 * h * k1, peclet)
        k3 = _vel(x + 0.5 * h * k2, peclet)
        k4 = _vel(x + h * k3, peclet)
        x += h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    out = (x < 0) | (x > 1)
    n_out = int(np.count_nonzero(out.any(axis=1)))
    if n_out:
        x = np.where(x < 0, -x, x)
        x = np.where(x > 1, 2 - x, x)
    return x, n_out


@dataclass(frozen=True)
class Flow:
    """The velocity of eq. 39 with amplitude ``U = peclet``, steady (``period = 0``) or
    reversing: ``u(x, t) = u(x) cos(πt/P)``.

    The shape of the velocity never changes, so a particle's path is the steady path
    travelled for the pseudo-time ``s(t) = ∫₀ᵗ cos(πτ/P) dτ = (P/π) sin(πt/P)`` (``s = t``
    when steady): ``x(t₁) = Φ_{s(t₁) − s(t₀)}(x(t₀))`` exactly. ``s(P) = 0``: at t = P every
    particle is back at its start; at t = P/2 the flow has strained the cloud most
    (``s = P/π``).
    """

    peclet: float
    period: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "peclet", check_peclet(self.peclet))
        P = self.period
        if isinstance(P, bool) or not isinstance(P, Real) or not np.isfinite(P) or P < 0:
            raise ValueError(f"period must be a finite number >= 0 (0: steady flow), got {P!r}")
        object.__setattr__(self, "period", float(P))

    @property
    def steady(self) -> bool:
        return self.period == 0.0

    def amplitude(self, t: float) -> float:
        """``cos(πt/P)`` (1 for the steady flow)."""
        return 1.0 if self.steady else float(np.cos(np.pi * t / self.period))

    def pseudo_time(self, t: float) -> float:
        """``s(t) = (P/π) sin(πt/P)`` (``t`` for the steady flow)."""
        return t if self.steady else float(self.period / np.pi * np.sin(np.pi * t / self.period))

    def advect(self, points: np.ndarray, t0: float, t1: float, max_cfl: float = 0.02) -> tuple[np.ndarray, int]:
        """The particles at ``points`` at time t0 moved to time t1 (:func:`advect` over the
        pseudo-times, so the substeps bound ``π U |Δs|``)."""
        return advect(points, self.pseudo_time(t0), self.pseudo_time(t1), self.peclet, max_cfl)

    def advect_back(self, points: np.ndarray, t: float, lag: float, max_cfl: float = 0.02) -> tuple[np.ndarray, int]:
        """The positions at ``t − lag`` of the particles at ``points`` at time t (steady:
        :func:`advect` by ``−lag`` itself, not by a difference of two times)."""
        if self.steady:
            return advect(points, 0.0, -lag, self.peclet, max_cfl)
        return self.advect(points, t, t - lag, max_cfl)

    def derivative(self, points: np.ndarray, beta, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(D^β u, D^β w)`` at time t (:func:`velocity_derivative`, mirror images allowed)."""
        return velocity_derivative(points, self.peclet, beta, allow_outside=True, amplitude=self.amplitude(t))

