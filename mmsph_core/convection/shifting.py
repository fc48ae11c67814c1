"""Particle shifting laws for moving clouds: even out the cloud, keep the particles.

The laws of the ``Shift`` regularisation (:mod:`.regularise`), an alternative to
resetting the particles onto their initial cloud: each particle is
displaced by a small shift that evens out the cloud and the moments it carries are
corrected by a Taylor expansion about its old position. The particles keep their
identity: whatever a particle carries (a material label) moves only by the shift.

* :func:`fickian_shift` — Fickian (diffusion-based) shifting of the SPH literature,
  ``δr_i = −C h² ∇C_i`` with ``C_i = Σ_j dx² W(|x_i − x_j|, h)`` the kernel-sum
  concentration (mirror images across the box walls included, so a wall does not look
  like a drop in concentration), applied in ``sweeps`` passes; every pass is capped at
  ``cap`` and so is the total displacement; particles stay in the box (reflected at walls).
* :func:`taylor_correct` — the moments at the shifted positions:
  value-only data ``T(x+δ) ≈ T + ∇T·δ (+ ½ δᵀHδ)`` with ∇T and H from an anchored
  least-squares fit of the values; value+gradient data (IDO-SPH / mado)
  ``T(x+δ) ≈ T + ∇T·δ + ½ δᵀHδ`` with the *carried* gradient and the fitted Hessian,
  ``∇T(x+δ) ≈ ∇T + H δ``. Exact on polynomials of the correction's degree.
* :func:`min_spacing` — the smallest distance between two particles (or a particle and a
  wall image), the cloud quality measure of the adaptive trigger.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..lsq import FitOptions, fit
from ..lsq.options import LeastSquaresSettings
from ..walls import Box
from ..weights import kernel as sph_kernel
from .problem import BOX

__all__ = ["fickian_shift", "repulsion_shift", "taylor_correct", "min_spacing", "Fickian", "Repulsion", "SHIFT_LAWS"]


def _pair_sum(x: np.ndarray, reach: float, radial, box: Box) -> np.ndarray:
    """``Σ_j radial(r_ij) (x_i − x_j)/r_ij`` over the particles and wall images within
    ``reach`` of each particle ``i`` (antisymmetric between two real particles)."""
    N = len(x)
    allp = np.concatenate([x, box.images(x, reach)[0]])
    pairs = cKDTree(allp).query_pairs(reach, output_type="ndarray")
    pairs = pairs[pairs[:, 0] < N]  # i real (query_pairs returns i < j)
    out = np.zeros_like(x)
    if len(pairs):
        i, j = pairs[:, 0], pairs[:, 1]
        d = x[i] - allp[j]
        r = np.linalg.norm(d, axis=1)
        ok = r > 0
        i, j, d, r = i[ok], j[ok], d[ok], r[ok]
        g = (radial(r) / r)[:, None] * d
        np.add.at(out, i, g)
        real = j < N  # the pair's other member is a real particle
        np.add.at(out, j[real], -g[real])
    return out


def _capped(step: np.ndarray, lim: float) -> np.ndarray:
    """``step`` with every row longer than ``lim`` shortened to ``lim`` (in place)."""
    norm = np.linalg.norm(step, axis=1)
    big = norm > lim
    step[big] *= (lim / norm[big])[:, None]
    return step


def _total(x0: np.ndarray, x: np.ndarray, lim: float, box: Box) -> np.ndarray:
    """The displacement ``x − x0`` of all passes, capped at ``lim`` and kept in the box."""
    delta = x - x0
    if np.any(np.linalg.norm(delta, axis=1) > lim):
        delta = box.reflect(x0 + _capped(delta, lim)) - x0
    return delta


def min_spacing(points: np.ndarray, walls: bool = True, box: Box = BOX) -> float:
    """Smallest particle-particle distance (with ``walls``: also to the wall mirror images,
    i.e. twice the smallest wall distance)."""
    pts = np.asarray(points, float)
    d = cKDTree(pts).query(pts, k=2)[0][:, 1].min()
    if walls:
        d = min(d, 2 * float(np.min(box.distance_to_wall(pts))))
    return float(d)


def fickian_shift(points: np.ndarray, h: float, dx: float, coef: float = 0.5, cap: float = 0.25,
                  sweeps: int = 3, kernel: str = "cubic", box: Box = BOX) -> np.ndarray:
    """Displacements ``δ`` (N, 2) that even out the cloud by Fickian shifting.

    Each sweep: ``δr_i = −coef h² ∇C_i``, ``∇C_i = Σ_j dx² ∂W/∂r (x_i − x_j)/r_ij`` over the
    particles and their wall images within the kernel support 2h, the step capped at
    ``cap·dx`` in length; positions are updated (reflected into the box) before the next
    sweep. The total displacement is capped at ``cap·dx`` too (direction kept).
    """
    W = sph_kernel(kernel)
    x0 = np.asarray(points, float)
    x = x0.copy()
    vol = dx * dx
    lim = cap * dx
    for _ in range(int(sweeps)):
        grad = _pair_sum(x, W.support * h, lambda r: vol * W.dr(r, h, 2), box)
        step = -coef * h * h * grad
        x = box.reflect(x + _capped(step, lim))
    return _total(x0, x, lim, box)


def repulsion_shift(points: np.ndarray, dx: float, coef: float = 0.5, cap: float = 0.25, sweeps: int = 3,
                    reach: float = 1.0, box: Box = BOX) -> np.ndarray:
    """Displacements ``δ`` (N, 2) that push particles closer than ``reach·dx`` apart.

    Each sweep: ``δr_i = coef·dx Σ_j (1 − r_ij/r0)² (x_i − x_j)/r_ij`` over the particles and
    wall images with ``r_ij < r0 = reach·dx`` (a soft-sphere repulsion that grows as the
    pair closes, unlike a kernel gradient, which vanishes at r → 0), each step capped at
    ``cap·dx``, positions reflected into the box; the total capped at ``cap·dx``. A lattice
    of spacing dx (wall distance dx/2) is an equilibrium.
    """
    x0 = np.asarray(points, float)
    x = x0.copy()
    r0 = reach * dx
    lim = cap * dx
    for _ in range(int(sweeps)):
        step = _pair_sum(x, r0, lambda r: coef * dx * (1 - r / r0) ** 2, box)
        x = box.reflect(x + _capped(step, lim))
    return _total(x0, x, lim, box)


def taylor_correct(points: np.ndarray, y: np.ndarray, delta: np.ndarray, n_moments: int,
                   fits: LeastSquaresSettings, taylor_order: int = 2) -> np.ndarray:
    """The moments ``y`` (stacked ``T`` or ``T, T_x, T_z``) of particles at ``points`` moved by ``delta``.

    ``n_moments`` 1: ``T + ∇T·δ`` (``taylor_order`` 1) ``+ ½ δᵀHδ`` (2), ∇T and H from an
    anchored order-``order`` least-squares fit of the values. ``n_moments`` 3 (IDO-SPH):
    ``T + ∇T·δ`` with the carried gradient (1) ``+ ½ δᵀHδ`` with the fitted (value+gradient)
    Hessian (2), and ``∇T + Hδ`` for the gradient moments (``taylor_order`` 2; with 1 they
    are kept). Exact on polynomials of degree ``taylor_order``. ``fits``: the settings of
    the least-squares fits (order, ``neighbors=Radius(re)``, weight, walls, fallback).
    """
    pts = np.asarray(points, float)
    N = len(pts)
    dxs, dzs = delta[:, 0], delta[:, 1]
    multi = n_moments == 3
    order = fits.order
    kw = dict(settings=fits.with_(options=FitOptions(exact_cond=False)))
    if multi:
        mom = np.reshape(y, (3, N))
        T, Tx, Tz = mom
        out = np.array(mom, dtype=float, copy=True)
        out[0] = T + Tx * dxs + Tz * dzs
        if taylor_order >= 2:
            op = fit(pts, ["fxx", "fxy", "fyy"], max(order, 2), "value+gradient", **kw)
            Hxx, Hxy, Hyy = (op.apply(k, mom) for k in ("fxx", "fxy", "fyy"))
            out[0] += 0.5 * (Hxx * dxs**2 + 2 * Hxy * dxs * dzs + Hyy * dzs**2)
            out[1] = Tx + Hxx * dxs + Hxy * dzs
            out[2] = Tz + Hxy * dxs + Hyy * dzs
        return out.reshape(-1)
    T = np.asarray(y, float).reshape(N)
    targets = ["fx", "fy"] + (["fxx", "fxy", "fyy"] if taylor_order >= 2 else [])
    op = fit(pts, targets, max(order, taylor_order), "value", **kw)
    d = {k: op.apply(k, T) for k in targets}
    out = T + d["fx"] * dxs + d["fy"] * dzs
    if taylor_order >= 2:
        out = out + 0.5 * (d["fxx"] * dxs**2 + 2 * d["fxy"] * dxs * dzs + d["fyy"] * dzs**2)
    return out


@dataclass(frozen=True)
class Fickian:
    """The Fickian shifting law (:func:`fickian_shift`): ``coef``, the cap in dx, the
    passes, the kernel's smoothing length ``h`` (absolute) and the kernel."""

    coef: float = 0.5
    cap: float = 0.25
    sweeps: int = 3
    h: float = 1.0
    kernel: str = "cubic"

    def displacement(self, points: np.ndarray, dx: float) -> np.ndarray:
        return fickian_shift(points, self.h, dx, coef=self.coef, cap=self.cap, sweeps=self.sweeps, kernel=self.kernel)


@dataclass(frozen=True)
class Repulsion:
    """The soft-sphere repulsion law (:func:`repulsion_shift`): ``coef``, the cap in dx, the passes."""

    coef: float = 0.5
    cap: float = 0.25
    sweeps: int = 3

    def displacement(self, points: np.ndarray, dx: float) -> np.ndarray:
        return repulsion_shift(points, dx, coef=self.coef, cap=self.cap, sweeps=self.sweeps)


#: the shifting laws by name (the ``shift_law`` choices of a spec)
SHIFT_LAWS = {"fickian": Fickian, "repulsion": Repulsion}
