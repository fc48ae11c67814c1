"""Kinematic thermal convection (paper section 6): discretisations of every cell of Table 1.

Box ``0 ≤ x, z ≤ 1`` (the core's axis 1, called ``y`` in target names, is the paper's
vertical ``z``); prescribed velocity (eq 39) ``u = −U sin πx cos πz``,
``w = U cos πx sin πz``; ``T = 1`` at ``z = 0``, ``T = 0`` at ``z = 1``, ``∂T/∂x = 0`` at
``x = 0, 1`` (eq 42); ``T = 1 − z`` at ``t = 0`` (eq 43, corrected).

Semi-discrete forms ``dy/dt = M y + c`` (``y`` the stacked moments):

* Lagrangian, moving particles (column C): ``dT/dt = ∇²T`` (eq 40), ``dx/dt = u`` (41);
  for ``mado`` (IDO-SPH) also (eqs 44-45)
  ``dT_x/dt = ∂_x∇²T − (u_x T_x + w_x T_z)``, ``dT_z/dt = ∂_z∇²T − (u_z T_x + w_z T_z)``.
  ``M`` is rebuilt from the current positions whenever it is asked for a new time.
* Eulerian, fixed cloud or grid (columns A, B): ``∂T/∂t = ∇²T − u T_x − w T_z``; with
  gradient moments ``∂T_x/∂t = ∂_x∇²T − (u_x T_x + u T_xx + w_x T_z + w T_xz)`` and
  ``∂T_z/∂t = ∂_z∇²T − (u_z T_x + u T_xz + w_z T_z + w T_zz)``; IDO on the grid also carries
  ``T_xz`` with ``∂T_xz/∂t = ∂_xz∇²T − ∂_xz(u T_x + w T_z)``. ``M`` is constant.

Walls are mirror images (:class:`mmsph_core.neighbors.Parity`): Dirichlet plates odd about
the wall value, insulating side walls even; the gradient moments get the parities the
symmetry implies (handled by the operators). Because the exact solution is itself
symmetric under these reflections, the mirror closure loses no order.
"""
from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from ..grid import fd_operators, ido_operators
from ..lsq import Fallback, FitOptions, Radius, fit
from ..methods import METHODS, BuildSettings, get_method
from ..neighbors import find_neighbors
from ..operator import Affine
from ..points import jitter, lattice
from ..walls import Box, Mirror, Parity
from .reference import velocity, velocity_gradient
from .shift import fickian_shift, min_spacing, repulsion_shift, taylor_correct

__all__ = ["T_BOTTOM", "T_TOP", "PARITY_T", "BOX", "advect", "ParticleModel", "GridModel", "convection_methods", "simulate", "initial_points",
           "SimulationError", "REGULARISATIONS", "initial_label", "exact_label", "label_error"]

#: ways of keeping a moving cloud usable (:meth:`ParticleModel.remesh`)
REGULARISATIONS = ("reset", "shift")
#: shifting laws (:mod:`.shift`)
SHIFT_LAWS = ("fickian", "repulsion")
#: how the moments follow a shift: Taylor expansion about the old position, or the reset's
#: unanchored least-squares interpolation evaluated at the shifted positions
SHIFT_CORRECTIONS = ("taylor", "fit")

T_BOTTOM, T_TOP = 1.0, 0.0
BOX = Box.unit(2)
PARITY_T = Parity({"x-": "even", "x+": "even", "y-": ("odd", T_BOTTOM), "y+": ("odd", T_TOP)})
MIRROR_T = Mirror(BOX, PARITY_T)  # the particles' mirror walls
MIRROR_EVEN = Mirror(BOX, Parity({"x-": "even", "x+": "even", "y-": "even", "y+": "even"}))  # a passive label
GRID_PARITY = {"x-": "even", "x+": "even", "y-": ("odd", T_BOTTOM), "y+": ("odd", T_TOP)}


class SimulationError(RuntimeError):
    """The run went non-finite or otherwise broke; carries a diagnostic dict."""

    def __init__(self, message: str, info: dict):
        super().__init__(message)
        self.info = info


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


class _Model:
    """Common bookkeeping: timings, operator cache, wall-flux evaluation."""

    n_moments = 1
    moving = False

    def __init__(self, peclet: float, radius: float, order: int, weight: str):
        self.U = float(peclet)
        self.radius = radius
        self.order = order
        self.weight = weight
        self.timings = {"neighbors": 0.0, "weights": 0.0, "advect": 0.0}
        self.n_refits = 0
        self.n_clipped = 0
        self.n_fallback_max = 0
        self.min_neighbors = np.iinfo(np.int64).max
        self.max_cond = 0.0

    def _record(self, op):
        d = op.diagnostics
        if d is not None and len(d.n_neighbors):
            self.n_fallback_max = max(self.n_fallback_max, d.n_fallback)
            self.min_neighbors = min(self.min_neighbors, d.min_neighbors)
            self.max_cond = max(self.max_cond, d.max_cond)
        for k, v in op.timings.items():
            self.timings[k] = self.timings.get(k, 0.0) + v
        self.n_refits += 1

    def nusselt(self, t: float, y: np.ndarray, n_wall: int) -> tuple[float, float]:
        """``(nu_top, nu_bot)``: −mean over x of ∂T/∂z on each plate.

        ∂T/∂z at ``n_wall`` points ``x_k = (k + ½)/n_wall`` of each plate from an
        unanchored least-squares fit of order ``order`` through the particle data (values;
        values and gradients for the multi-moment methods) with the mirror images; the
        mean is the midpoint rule (exact for the wall profile's cosine series up to
        ``2 n_wall − 1`` modes).
        """
        pts = self.positions(t)
        xs = (np.arange(n_wall) + 0.5) / n_wall
        wall = np.concatenate([np.c_[xs, np.ones(n_wall)], np.c_[xs, np.zeros(n_wall)]])
        multi = self.n_moments >= 3
        op = fit(pts, ["fy"], max(self.order, 2), "value+gradient" if multi else "value",
                 neighbors=Radius(self.radius), weight=self.weight, target_points=wall, boundary=MIRROR_T)
        g = op.apply("fy", y[: (3 if multi else 1) * len(pts)].reshape(op.n_moments, -1))
        return float(-g[:n_wall].mean()), float(-g[n_wall:].mean())

    #: |T − ½| beyond this is a blow-up: the exact T stays in [0, 1] (maximum principle)
    bound = 10.0

    def steady_state(self) -> np.ndarray:
        """Steady state of the semi-discrete Eulerian system, ``M y = −c`` (fixed clouds and grids).

        Separates the spatial error from the time-stepping error: compared with the
        reference's steady state it measures the discretisation alone.
        """
        if self.moving:
            raise ValueError("a steady state of the semi-discrete system exists for fixed clouds and grids only")
        import scipy.sparse.linalg as spla

        M, c = self.operator(0.0)
        return spla.spsolve(M.tocsc(), -c)

    def check_finite(self, t, y):
        """Raise :class:`SimulationError` if the state is non-finite or T leaves ``[½ − bound, ½ + bound]``."""
        N = len(self.positions(t))
        finite = np.isfinite(y)
        if finite.all() and np.max(np.abs(y[:N] - 0.5)) <= self.bound:
            return
        if not finite.all():
            bad, what = int(np.flatnonzero(~finite)[0]), "non-finite state"
        else:
            bad, what = int(np.argmax(np.abs(y[:N] - 0.5))), f"unbounded temperature (|T - 1/2| > {self.bound:g})"
        info = {"time": t, "particle": bad % N, "moment": bad // N}
        info.update(self.point_diagnostics(bad % N))
        raise SimulationError(
            f"{what} at t = {t:.6g}: first particle {info['particle']} (moment {info['moment']})"
            f" with {info.get('neighbors', '?')} neighbours, cond = {info.get('cond', float('nan')):.3g}", info)

    def point_diagnostics(self, i):
        return {}


class ParticleModel(_Model):
    """``lsq`` (LSQ-SPH / LSQ-FD), ``mado`` (IDO-SPH / MADO) or ``sph`` on a particle cloud.

    Parameters
    ----------
    method : ``"lsq"``, ``"mado"`` or ``"sph"``
    points : (N, 2) initial positions
    peclet : U of eq 39
    radius : least-squares support radius ``re`` (absolute)
    h : SPH smoothing length (absolute; the kernel support is 2h)
    shift_h : smoothing length of the shifting kernel (absolute; default ``h``)
    order : Taylor order p of the least-squares fits
    moving : True for the Lagrangian form (column C), False for the fixed cloud (column B)
    skin : extra search radius; neighbour lists are reused until some particle has moved
        farther than ``skin / 2`` since they were built (0: rebuild at every refit)
    remesh_every : time between remeshings (0: never)
    reuse_phases : with remeshing, keep the operators of each phase of the remesh cycle
        and reuse them when the cloud is back in exactly the same configuration (checked
        with ``array_equal``: the velocity is steady, so it is, unless the step sequence
        differs, e.g. next to an output time); results are bit-identical to rebuilding
    remesh_radius : support radius of the remeshing interpolation (absolute; default
        ``radius``, the operators'). Measured (IDO-SPH, h = 0.7, reset, U = 100, t = 0.3):
        a wider fit lowers err_T at one resolution and raises it at another (the best
        radius moves with n), while the error of the Laplacian grows with it: it cancels
        part of the operators' error rather than interpolating better (table
        ``remesh_support``).
    remesh_cond_max : condition limit of the remeshing interpolation (targets above it get
        a larger radius). Measured (n = 16, p = 5, value sampling, U = 400, two steps of
        strain): with the limit 1e6 of the operators, a few lattice targets near the walls
        get stencils with Σ|w| up to 18 and the interpolation matrix has spectral radius
        2.5 (20, Σ|w| = 152, without a limit), so repeated remeshing amplifies noise
        (classic SPH, whose Laplacian damps it least, blew up at t = 0.006); with 1e5 the
        radius is 0.9999 and Σ|w| ≤ 4.3 (28 of 256 targets enlarged). The value+gradient
        (mado) interpolation is well conditioned either way (Σ|w| ≤ 1.1).
    """

    def __init__(self, method, points, peclet, radius, h, order=4, weight="quadratic", kernel="cubic",
                 moving=True, skin=0.0, max_cfl=0.02, remesh_every=0.0, cond_max=1e10, reuse_phases=True,
                 remesh_cond_max=1e5, regularise="reset", min_distance=0.0, shift_coef=0.5, shift_max=0.25,
                 shift_sweeps=3, taylor_order=2, label=None, shift_law="fickian", shift_correction="taylor",
                 shift_h=None, remesh_radius=None):
        super().__init__(peclet, radius, order, weight)
        if regularise not in REGULARISATIONS:
            raise ValueError(f"unknown regularisation {regularise!r}; allowed: {', '.join(REGULARISATIONS)}")
        allowed = [m for m in convection_methods() if not get_method(m).lattice]
        if method not in allowed:
            raise ValueError(f"unknown particle method {method!r}; allowed: {', '.join(allowed)}")
        self.method = method
        self._method = get_method(method)
        self.h = h
        self.shift_h = h if shift_h is None else float(shift_h)
        self.kernel = kernel
        self.moving = bool(moving)
        self.skin = float(skin)
        self.max_cfl = max_cfl
        self.n_moments = self._method.n_moments(2)
        self.cond_max = cond_max
        self.remesh_cond_max = float(remesh_cond_max)
        self.remesh_radius = float(radius if remesh_radius is None else remesh_radius)
        if not (self.remesh_radius > 0 and np.isfinite(self.remesh_radius)):
            raise ValueError(f"remesh_radius must be finite and > 0, got {remesh_radius}")
        self._t = 0.0
        self._x = np.array(points, dtype=float)
        self._cache = {}  # t -> (points, M, c, ops)
        self._nb = None
        self._nb_ref = None
        self.n_neighbor_builds = 0
        self._x0 = self._x.copy()
        self._prev = None  # (time, positions) of the step before the current one
        # operators by phase within a remesh cycle (the cloud repeats: steady velocity)
        self.reuse_phases = bool(reuse_phases)
        self._phase_cache = {}
        self.phase_cache_size = 64
        self.n_reused = 0
        self.remesh_every = float(remesh_every) if moving else 0.0
        self._last_remesh = 0.0
        self.n_remesh = 0
        # regularisation (issue 12): reset onto the initial cloud, or shift the particles
        self.regularise = regularise
        self.min_distance = float(min_distance) if moving else 0.0  # adaptive trigger, fraction of dx (0: off)
        self.dx = 1.0 / np.sqrt(len(self._x))  # mean spacing of the unit box
        self.shift_coef = float(shift_coef)
        self.shift_max = float(shift_max)
        self.shift_sweeps = int(shift_sweeps)
        if shift_law not in SHIFT_LAWS:
            raise ValueError(f"unknown shift law {shift_law!r}; allowed: {', '.join(SHIFT_LAWS)}")
        self.shift_law = shift_law
        if shift_correction not in SHIFT_CORRECTIONS:
            raise ValueError(f"unknown shift correction {shift_correction!r}; allowed: {', '.join(SHIFT_CORRECTIONS)}")
        self.shift_correction = shift_correction
        self.taylor_order = int(taylor_order)
        self.max_shift = 0.0  # largest shift applied, fraction of dx
        self.n_triggered = 0  # regularisations triggered by the cloud quality (not the interval)
        if regularise == "shift":
            # a shifted cloud never comes back to a configuration seen before
            self.reuse_phases = False
        #: a passive material label carried by the particles (None: none)
        self.label = None if label is None else np.asarray(label, dtype=float).copy()

    @property
    def n_searches(self) -> int:
        """Neighbour searches done: one per operator build, fewer with a skin."""
        return self.n_neighbor_builds if self.skin > 0 else self.n_refits

    # remeshing -------------------------------------------------------------
    def needs_remesh(self, t: float) -> bool:
        """Regularise at t? Either trigger fires: the interval (``remesh_every`` since the
        last regularisation, 0: off) or, with ``min_distance`` > 0, the cloud quality (the
        smallest particle distance, wall images included, below ``min_distance·dx``)."""
        if self.remesh_every > 0 and t - self._last_remesh >= self.remesh_every * (1 - 1e-9):
            return True
        if self.min_distance > 0 and min_spacing(self.positions(t)) < self.min_distance * self.dx:
            self.n_triggered += 1
            return True
        return False

    def _interpolate(self, src, y, dst, tag=None):
        multi = self.n_moments == 3
        targets = ["f", "fx", "fy"] if multi else ["f"]
        tag = tag if self.reuse_phases else None
        hit = self._phase_cache.get(("interp", tag)) if tag is not None else None
        if hit is not None and np.array_equal(hit[0], src) and np.array_equal(hit[1], dst):
            op = hit[2]
            self.n_reused += 1
        else:
            op = fit(src, targets, max(self.order, 2), "value+gradient" if multi else "value",
                     neighbors=Radius(self.remesh_radius), weight=self.weight, target_points=dst, boundary=MIRROR_T,
                     fallback=Fallback(cond_max=self.remesh_cond_max), options=FitOptions(exact_cond=False))
            if tag is not None:
                self._phase_store(("interp", tag), (src.copy(), dst.copy(), op))
        mom = np.reshape(y, (op.n_moments, -1))
        return np.concatenate([op.apply(k, mom) for k in targets])

    def _phase_key(self, t):
        return round(t - self._last_remesh, 12)

    def _phase_store(self, key, value):
        if len(self._phase_cache) >= self.phase_cache_size:
            self._phase_cache.pop(next(iter(self._phase_cache)))
        self._phase_cache[key] = value

    def remesh(self, t: float, y: np.ndarray, history=None):
        """Put the particles back on their initial cloud, interpolating the moments there.

        The interpolation is an unanchored least-squares fit of order p through the
        current particles (values, plus gradients for mado) with the mirror images, so it
        is exact on polynomials of degree p and keeps the boundary conditions. A stepper
        history ``(y_old, dt_old)`` (BDF2) is carried over too: the new particles' values
        at ``t − dt_old`` are interpolated from the old state at the back-advected
        positions, so the multistep method continues at second order.

        With ``regularise = "shift"`` the particles are shifted instead (:meth:`shift`).
        A carried label is interpolated to the initial cloud (value fit of order 2, even
        mirror images) and rounded at ½.

        Returns ``y_new`` or, with a history, ``(y_new, history_new)``.
        """
        if self.regularise == "shift":
            return self.shift(t, y, history)
        t0 = time.perf_counter()
        pts = self.positions(t)
        phase = self._phase_key(t)
        y_new = self._interpolate(pts, y, self._x0, tag=("now", phase))
        if self.label is not None:
            op = fit(pts, ["f"], 2, "value", neighbors=Radius(self.radius), weight=self.weight, target_points=self._x0,
                     boundary=MIRROR_EVEN, fallback=Fallback(cond_max=self.remesh_cond_max),
                     options=FitOptions(exact_cond=False))
            self.label = (op.apply("f", self.label) >= 0.5).astype(float)
        new_history = None
        if history is not None and self._prev is not None:
            y_old, dt_old = history
            t_prev, x_prev = self._prev
            if abs((t - dt_old) - t_prev) <= 1e-12 * max(1.0, abs(t)):
                back, _ = advect(self._x0, 0.0, -round(t - t_prev, 12), self.U, self.max_cfl)
                new_history = (self._interpolate(x_prev, y_old, back, tag=("old", phase, round(dt_old, 15))), dt_old)
        return self._regularised(t, self._x0.copy(), t0, y_new, history, new_history)

    def _regularised(self, t, x_new, t0, y_new, history, new_history):
        """The particles are at ``x_new`` from time ``t`` (after a reset or a shift): drop
        what belonged to the old cloud and return what :func:`simulate` expects."""
        self._prev = None
        self._x = x_new
        self._t = t
        self._cache = {}
        self._nb = None
        self._last_remesh = t
        self.n_remesh += 1
        self.timings["remesh"] = self.timings.get("remesh", 0.0) + time.perf_counter() - t0
        if history is None:
            return y_new
        return y_new, new_history

    def _taylor(self, pts, y, delta):
        if self.shift_correction == "fit":
            return self._interpolate(pts, y, pts + delta, tag=None)
        return taylor_correct(pts, y, delta, self.n_moments, order=self.order, radius=self.radius, weight=self.weight,
                              boundary=MIRROR_T, taylor_order=self.taylor_order,
                              fallback=Fallback(cond_max=self.remesh_cond_max))

    def shift(self, t: float, y: np.ndarray, history=None):
        """Shift the particles to even out the cloud; correct their moments by Taylor expansion.

        Shift: Fickian, ``δr = −shift_coef h² ∇C`` (:func:`.shift.fickian_shift`,
        ``shift_sweeps`` passes, ``|δr| ≤ shift_max·dx``). Moments at the new positions by
        :func:`.shift.taylor_correct` (IDO-SPH: T to second order with the carried
        gradient and the fitted Hessian, the gradients to first order with the Hessian;
        value-only methods: the fitted gradient and Hessian, to ``taylor_order``); with
        ``shift_correction = "fit"`` by the reset's unanchored interpolation evaluated at
        the shifted positions instead. The particles keep their identity (a label moves
        with them).

        A BDF2 history ``(y_old, dt_old)`` is corrected the same way: the shifted
        particles' positions at ``t − dt_old`` are the back-advected new positions, and
        the old state is Taylor-expanded from the old positions to them, so the multistep
        method continues (no restart).
        """
        t0 = time.perf_counter()
        pts = self.positions(t)
        if self.shift_law == "fickian":
            delta = fickian_shift(pts, self.shift_h, self.dx, coef=self.shift_coef, cap=self.shift_max,
                                  sweeps=self.shift_sweeps, kernel=self.kernel)
        else:
            delta = repulsion_shift(pts, self.dx, coef=self.shift_coef, cap=self.shift_max, sweeps=self.shift_sweeps)
        self.max_shift = max(self.max_shift, float(np.max(np.linalg.norm(delta, axis=1))) / self.dx)
        y_new = self._taylor(pts, y, delta)
        x_new = pts + delta
        new_history = None
        if history is not None and self._prev is not None:
            y_old, dt_old = history
            t_prev, x_prev = self._prev
            if abs((t - dt_old) - t_prev) <= 1e-12 * max(1.0, abs(t)):
                back, _ = advect(x_new, 0.0, -(t - t_prev), self.U, self.max_cfl)
                new_history = (self._taylor(x_prev, y_old, back - x_prev), dt_old)
        return self._regularised(t, x_new, t0, y_new, history, new_history)

    # positions -------------------------------------------------------------
    def positions(self, t: float) -> np.ndarray:
        if t in self._cache:
            return self._cache[t][0]
        if not self.moving or t == self._t:
            return self._x
        t0 = time.perf_counter()
        if self.remesh_every > 0:
            # advance by the difference of phase times (rounded), not of absolute times: the
            # step lengths, hence the positions, then repeat bit for bit every remesh cycle
            key = ("pos", self._phase_key(self._t), self._phase_key(t))
            hit = self._phase_cache.get(key) if self.reuse_phases else None
            if hit is not None and np.array_equal(hit[0], self._x):
                x, n_out = hit[1], hit[2]
            else:
                x, n_out = advect(self._x, key[1], key[2], self.U, self.max_cfl)
                if self.reuse_phases:
                    self._phase_store(key, (self._x.copy(), x, n_out))
        else:
            x, n_out = advect(self._x, self._t, t, self.U, self.max_cfl)
        self.timings["advect"] += time.perf_counter() - t0
        self.n_clipped += n_out
        self._prev = (self._t, self._x)
        self._x, self._t = x, t
        return x

    def initial_state(self) -> np.ndarray:
        z = self._x[:, 1]
        T = T_BOTTOM + (T_TOP - T_BOTTOM) * z
        if self.n_moments == 1:
            return T
        return np.concatenate([T, np.zeros_like(z), np.full_like(z, T_TOP - T_BOTTOM)])

    # operators -------------------------------------------------------------
    def _neighborhood(self, pts):
        """Neighbour lists within ``radius + skin``, reused while displacements stay below skin/2."""
        if self.skin <= 0:
            return None
        if self._nb is not None:
            disp = np.max(np.linalg.norm(pts - self._nb_ref, axis=1))
            if disp < 0.5 * self.skin:
                return self._nb.moved(pts, BOX).with_radius(self.radius)
        t0 = time.perf_counter()
        self._nb = find_neighbors(pts, radius=self.radius + self.skin, box=BOX, mirror=True)
        self._nb_ref = pts.copy()
        self.n_neighbor_builds += 1
        self.timings["neighbors"] += time.perf_counter() - t0
        return self._nb.with_radius(self.radius)

    def _fit(self, pts, targets):
        # None without a skin (a plain radius search) and for methods without neighbour lists
        nb = self._neighborhood(pts) if self._method.uses_neighbors else None
        settings = BuildSettings(order=self.order, neighbors=nb if nb is not None else Radius(self.radius),
                                 weight=self.weight, fallback=Fallback(cond_max=self.cond_max),
                                 options=FitOptions(exact_cond=False), h=self.h, kernel=self.kernel,
                                 boundary=MIRROR_T)
        return self._method.build(pts, targets, settings)

    def _targets(self):
        """d/dt of every moment under diffusion (``lap``; for value+gradient moments also
        ``lap_x``, ``lap_y``), and on a fixed cloud the gradients of the moments (advection)."""
        diffusion = list(self._method.diffusion_targets(2))
        if self.moving:
            return diffusion
        return diffusion + (["fx", "fy"] if self.n_moments == 1 else ["fxx", "fxy", "fyy"])

    def operator(self, t: float):
        """``(M, c)`` of the semi-discrete system at time t (positions advected to t)."""
        if t in self._cache:
            return self._cache[t][1], self._cache[t][2]
        if not self.moving and self._cache:
            (entry,) = self._cache.values()
            return entry[1], entry[2]
        pts = self.positions(t)
        key = ("op", self._phase_key(t)) if self.remesh_every > 0 else None
        hit = self._phase_cache.get(key) if key is not None else None
        if hit is not None and np.array_equal(hit[0], pts):
            # steady flow + periodic remeshing: the cloud repeats every remesh cycle, so
            # the operators of this phase are the ones already built (bit for bit)
            _, M, c, op = hit
            self.n_reused += 1
        else:
            op = self._fit(pts, self._targets())
            self._record(op)
            M, c = self._assemble(pts, op)
            if key is not None and self.reuse_phases:
                self._phase_store(key, (pts.copy(), M, c, op))
        if self.moving and self._cache:
            # keep only the latest earlier time (explicit steppers ask for t and t + dt)
            last = max(self._cache)
            self._cache = {last: self._cache[last]}
        self._cache[t] = (pts, M, c, op)
        self._last_op = op
        return M, c

    def _assemble(self, pts, op):
        """``(M, c)`` of ``d/dt moments = M moments + c`` from the fitted operators, with the
        :class:`~mmsph_core.operator.Affine` algebra. Moving particles carry the advection in
        their motion: only diffusion and, for gradient moments, the velocity-gradient terms
        of eqs 44-45 remain; on a fixed cloud the advection ``−u·∇`` of every moment is added."""
        U = self.U
        u, w = velocity(pts, U, allow_outside=True) if not self.moving else (None, None)
        if self.n_moments == 1:
            rhs = op["lap"]
            if not self.moving:
                rhs = rhs - op["fx"].scaled(u) - op["fy"].scaled(w)
            return rhs.A.tocsr(), rhs.c.copy()
        ux, uz, wx, wz = velocity_gradient(pts, U, allow_outside=True)
        Tx, Tz = op.moment(1), op.moment(2)
        # rows: d/dt (T, Tx, Tz); d/dt ∇T = ∇²(∇T) − (∇u)ᵀ ∇T (eqs 44-45)
        rows = [op["lap"],
                op["lap_x"] - Tx.scaled(ux) - Tz.scaled(wx),
                op["lap_y"] - Tx.scaled(uz) - Tz.scaled(wz)]
        if not self.moving:
            rows = [rows[0] - (Tx.scaled(u) + Tz.scaled(w)),
                    rows[1] - (op["fxx"].scaled(u) + op["fxy"].scaled(w)),
                    rows[2] - (op["fxy"].scaled(u) + op["fyy"].scaled(w))]
        rhs = Affine.vstack(rows)
        return rhs.A.tocsr(), rhs.c

    def laplacian(self, t: float, y: np.ndarray) -> np.ndarray:
        """∇²T at the particles at time t (uses the operator of that time)."""
        self.operator(t)
        op = self._cache[t][3] if t in self._cache else next(iter(self._cache.values()))[3]
        return op.apply("lap", y[: self.n_moments * len(self.positions(t))].reshape(op.n_moments, -1))

    def point_diagnostics(self, i):
        op = getattr(self, "_last_op", None)
        if op is None or op.diagnostics is None:
            return {}
        return {"neighbors": int(op.diagnostics.n_neighbors[i]), "cond": float(op.diagnostics.cond[i])}


class GridModel(_Model):
    """``fd`` (4th-order central differences) or ``ido`` (moments T, T_x, T_z, T_xz) on the lattice,
    Eulerian, mirror closure (column A of Table 1)."""

    moving = False
    n_searches = 0  # grid stencils need no neighbour search

    def __init__(self, method, n, peclet, radius, order=4, fd_order=4):
        super().__init__(peclet, radius, order, "quadratic")
        if method not in ("fd", "ido"):
            raise ValueError(f"unknown grid method {method!r}; allowed: fd, ido")
        self.method = method
        self.n = n
        self.fd_order = fd_order
        self._x = lattice(n, 2)
        self.n_moments = 1 if method == "fd" else 4
        self._M = None

    def positions(self, t):
        return self._x

    def initial_state(self):
        z = self._x[:, 1]
        T = T_BOTTOM + (T_TOP - T_BOTTOM) * z
        if self.method == "fd":
            return T
        N = len(z)
        return np.concatenate([T, np.zeros(N), np.full(N, T_TOP - T_BOTTOM), np.zeros(N)])

    def operator(self, t):
        if self._M is not None:
            return self._M
        t0 = time.perf_counter()
        pts = self._x
        N = len(pts)
        U = self.U
        u, w = velocity(pts, U)
        Du, Dw = sp.diags(u), sp.diags(w)
        if self.method == "fd":
            ops = fd_operators(self.n, 2, ["lap", "fx", "fy"], order=self.fd_order, closure="mirror", parity=GRID_PARITY)
            (L, cL), (Fx, cx), (Fy, cy) = ops["lap"], ops["fx"], ops["fy"]
            M = L - Du @ Fx - Dw @ Fy
            c = cL - u * cx - w * cy
            self._ops = ops
        else:
            names = ["lap", "lap_x", "lap_y", "lap_xy", "fxx", "fyy", "fxxy", "fxyy"]
            ops = ido_operators(self.n, 2, names, closure="mirror", parity=GRID_PARITY)
            A = {k: ops[k][0] for k in names}
            C = {k: ops[k][1] for k in names}
            ux, uz, wx, wz = velocity_gradient(pts, U)
            x, z = np.pi * pts[:, 0], np.pi * pts[:, 1]
            uxz = np.pi**2 * U * np.cos(x) * np.sin(z)   # ∂²u/∂x∂z
            wxz = -np.pi**2 * U * np.sin(x) * np.cos(z)  # ∂²w/∂x∂z
            d = sp.diags
            Z = sp.csr_matrix((N, N))
            # moment selectors (N x 4N)
            sel = [sp.hstack([Z] * k + [sp.identity(N)] + [Z] * (3 - k)).tocsr() for k in range(4)]
            Tx, Tz, Txz = sel[1], sel[2], sel[3]
            rows = [
                A["lap"] - d(u) @ Tx - d(w) @ Tz,
                A["lap_x"] - (d(ux) @ Tx + d(u) @ A["fxx"] + d(wx) @ Tz + d(w) @ Txz),
                A["lap_y"] - (d(uz) @ Tx + d(u) @ Txz + d(wz) @ Tz + d(w) @ A["fyy"]),
                A["lap_xy"] - (d(uxz) @ Tx + d(ux) @ Txz + d(uz) @ A["fxx"] + d(u) @ A["fxxy"]
                               + d(wxz) @ Tz + d(wx) @ A["fyy"] + d(wz) @ Txz + d(w) @ A["fxyy"]),
            ]
            consts = [
                C["lap"],
                C["lap_x"] - u * C["fxx"],
                C["lap_y"] - w * C["fyy"],
                C["lap_xy"] - (uz * C["fxx"] + u * C["fxxy"] + wx * C["fyy"] + w * C["fxyy"]),
            ]
            M = sp.vstack(rows)
            c = np.concatenate(consts)
            self._ops = ops
        self.timings["weights"] += time.perf_counter() - t0
        self.n_refits += 1
        self._M = (M.tocsr(), c)
        return self._M

    def laplacian(self, t, y):
        self.operator(t)
        A, c = self._ops["lap"]
        return A @ y + c


def convection_methods() -> tuple[str, ...]:
    """The registered methods the convection models can run: those that take mirror walls in
    2-D (lattice methods on :class:`GridModel`, the others on :class:`ParticleModel`)."""
    return tuple(name for name, m in METHODS.items() if m.walls and 2 in m.dims)


def initial_points(n: int, noise: float, seed: int) -> np.ndarray:
    """Cell-centred lattice of n² particles, optionally jittered (fraction ``noise`` of dx)."""
    pts = lattice(n, 2)
    if noise > 0:
        pts = jitter(pts, noise, 1.0 / n, np.random.default_rng(seed))
    return pts


def label_curve(x):
    """The initial material interface ``z = 0.5 + 0.1 sin 2πx``."""
    return 0.5 + 0.1 * np.sin(2 * np.pi * np.asarray(x))


def initial_label(points: np.ndarray) -> np.ndarray:
    """1 below the interface (``z < 0.5 + 0.1 sin 2πx``), 0 above."""
    p = np.asarray(points, float)
    return (p[:, 1] < label_curve(p[:, 0])).astype(float)


def exact_label(points: np.ndarray, t: float, peclet: float, max_cfl: float = 0.002) -> np.ndarray:
    """The exact label at ``points`` at time t: integrate ``dx/dt = −u`` back to t = 0 (the
    flow is steady; classic RK4, ``π U Δt_sub ≤ max_cfl``) and evaluate the initial curve."""
    back, _ = advect(np.asarray(points, float), t, 0.0, peclet, max_cfl)
    return initial_label(back)


def label_error(points: np.ndarray, label: np.ndarray, t: float, peclet: float) -> float:
    """Misclassified area fraction: the fraction of particles (each of area dx² = 1/N) whose
    carried label differs from the exact one."""
    return float(np.mean(np.asarray(label) != exact_label(points, t, peclet)))


def simulate(model, stepper, dt: float, output_times, on_output, max_steps: int = 10_000_000, tol: float | None = None,
             atol: float | None = None, stats: dict | None = None, remesh_sync: bool = False):
    """March ``model`` with ``stepper`` to each output time, calling ``on_output(t, y)`` there.

    Fixed steps (``tol`` None or 0): between outputs the step is ``Δt_out / ceil(Δt_out / dt)``
    (never above ``dt``), so every output time is hit exactly. Adaptive steps (``tol`` > 0,
    integrators with an embedded error estimate, ``esdirk3`` and ``esdirk4``): the first
    step is ``dt`` and every step at most ``dt``; a
    :class:`~mmsph_core.integrators.StepController` (PI, mixed norm with ``rtol = tol``,
    ``atol`` = ``tol`` unless given) sizes the others and rejects steps whose error norm
    exceeds 1; the step before an output time is cut (or stretched by at most 10 %) to end
    on it exactly. ``stats`` (a dict, optional) receives ``accepted``, ``rejected``.

    ``remesh_sync``: the remeshing times ``k · model.remesh_every`` are hit exactly too
    (steps end there, as at output times), so the remesh schedule, hence the phase of
    the remesh cycle at each output time, does not depend on ``dt``. Without it a
    remeshing happens at the end of the first step past the interval: the effective
    interval is the interval rounded up to whole steps and changes with ``dt`` (measured:
    IDO-SPH's err_T varies by a factor 5 within one remesh cycle, which made its err_T at
    a fixed output time look dt-dependent).

    A non-finite state raises :class:`SimulationError` with the time, the first bad
    particle and its neighbourhood diagnostics; outputs already delivered stay delivered.

    Returns
    -------
    int : number of (accepted) steps taken
    """
    if not np.isfinite(dt) or dt <= 0:
        raise ValueError(f"dt must be finite and > 0, got {dt}")
    times = [float(t) for t in output_times]
    if any(b < a for a, b in zip(times, times[1:])) or (times and times[0] < 0):
        raise ValueError(f"output_times must be >= 0 and increasing, got {times}")
    adaptive = tol is not None and tol > 0
    if adaptive and getattr(stepper, "embedded_order", 0) <= 0:
        from ..integrators import EMBEDDED
        raise ValueError(f"adaptive steps (tol > 0) need an integrator with an error estimate; allowed: {list(EMBEDDED)},"
                         f" got {getattr(stepper, 'name', stepper)!r}")
    y = model.initial_state()
    t = 0.0
    steps = 0
    stepper.reset()
    # stops: (time, is an output time); remeshing times join them with remesh_sync
    stops = [(t_, True) for t_ in times]
    interval = float(getattr(model, "remesh_every", 0.0) or 0.0)
    if remesh_sync and interval > 0 and times:
        eps = 1e-9 * interval
        r = [k * interval for k in range(1, int(np.floor(times[-1] / interval + 1e-9)) + 1)]
        r = [x for x in r if min(abs(x - t_) for t_ in times) > eps]
        stops = sorted(stops + [(x, False) for x in r])

    def after_step(t, y):
        model.check_finite(t, y)
        if getattr(model, "needs_remesh", None) and model.needs_remesh(t):
            history = stepper.history()
            if history is None:  # one-step methods (and be, rk2): nothing to carry over
                y = model.remesh(t, y)
                stepper.set_history(None)
            else:
                y, history = model.remesh(t, y, history)
                stepper.set_history(history)
        return y

    if adaptive:
        from ..integrators import StepController
        ctl = StepController(tol, atol, order=stepper.embedded_order)
        h = dt
        for t_out, is_output in stops:
            while t < t_out:
                rest = t_out - t
                last = h * 1.1 >= rest
                h_try = rest if last else h
                y_new = stepper.step(model, t, h_try, y)
                err = ctl.norm(stepper.error, y, y_new) if np.all(np.isfinite(y_new)) else np.inf
                try:
                    ok, h_next = ctl.judge(err, h_try)
                except RuntimeError as e:
                    raise SimulationError(str(e), {"time": t}) from None
                if ok:
                    t = t_out if last else t + h_try
                    y = after_step(t, y_new)
                    steps += 1
                    h = min(dt, max(h_next, h) if last else h_next)
                else:
                    h = h_next
                if steps + ctl.n_rejected > max_steps:
                    raise SimulationError(f"more than {max_steps} steps", {"time": t})
            if is_output:
                on_output(t, y)
        if stats is not None:
            stats.update(accepted=ctl.n_accepted, rejected=ctl.n_rejected)
        return steps

    for t_out, is_output in stops:
        span = t_out - t
        if span > 0:
            k = int(np.ceil(span / dt - 1e-9))
            h = span / k
            for i in range(k):
                t_next = t_out if i == k - 1 else t + h
                y = stepper.step(model, t, t_next - t, y)
                t = t_next
                steps += 1
                y = after_step(t, y)
                if steps > max_steps:
                    raise SimulationError(f"more than {max_steps} steps", {"time": t})
        if is_output:
            on_output(t, y)
    if stats is not None:
        stats.update(accepted=steps, rejected=0)
    return steps
