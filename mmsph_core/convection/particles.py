"""Columns B and C of Table 1: a least-squares or SPH method on a particle cloud, fixed
(Eulerian) or moving with the flow (Lagrangian), optionally regularised.

Moving particles are advected exactly (RK4 substeps of :func:`~.flow.advect`) to every
time the integrator asks for, and their operators are refitted there; the right-hand side
is the Lagrangian form of :mod:`.rhs` (on a fixed cloud the Eulerian form). A
:mod:`regulariser <.regularise>` (reset onto the initial cloud, or shift) is applied by
the time loop when it says it is due. With a steady flow and a reset at a fixed interval
the cloud passes through the same configurations every cycle: the positions, operators
and interpolations of each phase of the cycle are kept and reused when the positions
are bit for bit the same (:class:`PhaseCache`).
"""
from __future__ import annotations

import time
from collections import OrderedDict

import numpy as np

from ..linsolve import SolverTraits
from ..lsq import Fallback, FitOptions, Radius, fit
from ..methods import BuildSettings, Method
from ..neighbors import find_neighbors
from ..stabilise import stabilised_build
from .base import ConvectionModel
from .problem import BOX, MIRROR_T
from .rhs import rhs_targets, semi_discrete

__all__ = ["ParticleModel", "PhaseCache"]


class PhaseCache:
    """Values by phase of a remesh cycle, at most ``capacity`` (first in, first out)."""

    def __init__(self, capacity: int = 64):
        self.capacity = int(capacity)
        self._items: OrderedDict = OrderedDict()

    def get(self, key):
        return self._items.get(key)

    def put(self, key, value) -> None:
        if len(self._items) >= self.capacity:
            self._items.pop(next(iter(self._items)))
        self._items[key] = value


class ParticleModel(ConvectionModel):
    """``lsq`` (LSQ-SPH / LSQ-FD), ``mado`` (IDO-SPH / MADO) or ``sph`` on a particle cloud.

    Parameters
    ----------
    method : a registered method that is not a lattice method
    points : (N, 2) initial positions
    flow : the prescribed :class:`~.flow.Flow` (a number U: the steady flow of eq 39)
    settings : how the method builds its operators; ``neighbors`` is the support
        ``Radius(re)``, ``h`` the SPH smoothing length (absolute), the walls are
        :data:`~.problem.MIRROR_T`
    moving : True for the Lagrangian form (column C), False for the fixed cloud (column B)
    skin : extra search radius; neighbour lists are reused until some particle has moved
        farther than ``skin / 2`` since they were built (0: rebuild at every refit)
    max_cfl : RK4 substeps of the advection, ``π U Δt_sub ≤ max_cfl``
    regulariser : how a moving cloud is kept usable (:class:`~.regularise.Reset`,
        :class:`~.regularise.Shift`), or None: purely Lagrangian
    reuse_phases : keep the positions, operators and interpolations of each phase of the
        remesh cycle and reuse them when the cloud is back in exactly the same configuration
        (checked with ``array_equal``; it is, unless the step sequence differs, e.g. next to
        an output time); the positions and operators are bit for bit those a rebuild gives,
        the solves agree with it to rounding (kept matrices and factors serve steps whose
        γΔt differs in its last bits, :func:`mmsph_core.linsolve.same_gamma`)
    material : a :class:`~.materials.Material`: its label is carried by moving particles
        (interpolated and rounded at ½ by a reset), transported as an Eulerian indicator on a
        fixed cloud; None: none
    stabilise : refit the stencils that fail the own-block sector test with a larger radius
        (:mod:`mmsph_core.stabilise`; least-squares methods): the diffusion block of a
        strained cloud keeps its eigenvalues in the left half plane
    """

    def __init__(self, method: Method, points, flow, settings: BuildSettings, *, moving: bool = True,
                 skin: float = 0.0, max_cfl: float = 0.02, regulariser=None, reuse_phases: bool = True,
                 material=None, stabilise: bool = False):
        if method.lattice:
            raise ValueError(f"{method.name} runs on the lattice only; a particle model takes a method that does not")
        super().__init__(method, flow, settings.with_(boundary=MIRROR_T), material)
        if not isinstance(settings.neighbors, Radius):
            raise ValueError("a particle model needs its support as BuildSettings(neighbors=Radius(re))")
        self.moving = bool(moving)
        self.skin = float(skin)
        self.max_cfl = max_cfl
        self._t = 0.0
        self._x = np.array(points, dtype=float)
        self._x0 = self._x.copy()
        self.dx = 1.0 / np.sqrt(len(self._x))  # mean spacing of the unit box
        self._cache = {}  # t -> (points, M, c, op)
        self._nb = None
        self._nb_ref = None
        self.n_neighbor_builds = 0
        self._prev = None  # (time, positions) of the step before the current one
        self.regulariser = regulariser if self.moving else None
        self.remesh_every = float(self.regulariser.every) if self.regulariser is not None else 0.0
        self._last_remesh = 0.0
        self.n_remesh = 0
        # the cloud comes back only when it is reset onto its initial positions, in a steady flow
        self.reuse_phases = (bool(reuse_phases) and self.regulariser is not None and self.regulariser.repeats
                             and self.flow.steady)
        self.phases = PhaseCache()
        self.n_reused = 0
        self.stabilise = bool(stabilise)
        #: stencils refitted with a larger radius by the sector test, summed over builds
        self.n_stabilised = 0
        self.max_radius_factor = 1.0
        #: the material label carried by moving particles (None: none)
        self.label = material.initial(self._x) if material is not None and self.moving else None

    @property
    def n_searches(self) -> int:
        """Neighbour searches done: one per operator build, fewer with a skin."""
        return self.n_neighbor_builds if self.skin > 0 else self.n_refits

    @property
    def n_triggered(self) -> int:
        return self.regulariser.n_triggered if self.regulariser is not None else 0

    @property
    def max_shift(self) -> float:
        return getattr(self.regulariser, "max_shift", 0.0)

    @property
    def initial_positions(self) -> np.ndarray:
        return self._x0

    @property
    def previous(self):
        """``(time, positions)`` of the step before the current one, or None."""
        return self._prev

    # ------------------------------------------------------------ the time loop's hooks
    def plan(self, dt: float, solves_per_step: int) -> SolverTraits:
        """Sizes the phase cache for one remesh cycle (positions and operators at every stage
        time of every step, plus the interpolations; with 64, an esdirk3 run at dt =
        1.25e-4, 13 steps a cycle, 78 entries, evicted every phase before its reuse: n = 16,
        2462 builds, 116 s, against 22 builds at dt = 2.5e-4) and declares the operators'
        traits: constant on a fixed cloud, repeating every cycle when reset with phases
        reused (and no cloud-quality trigger), never repeating otherwise."""
        if not self.moving:
            return super().plan(dt, solves_per_step)
        cycle = int(np.ceil(self.remesh_every / dt)) if self.remesh_every > 0 else 0
        if self.reuse_phases:
            self.phases.capacity = max(64, 2 * solves_per_step * (cycle + 1) + 8)
        repeats = self.reuse_phases and self.regulariser.min_distance == 0 and cycle > 0
        return SolverTraits(constant=False, steps_per_cycle=cycle if repeats else 0)

    def regularise_due(self, t: float) -> bool:
        return self.regulariser is not None and self.regulariser.due(self, t)

    def regularise(self, t: float, y: np.ndarray, history):
        t0 = time.perf_counter()
        x_new, y_new, new_history = self.regulariser.apply(self, t, y, history)
        self._prev = None
        self._x = x_new
        self._t = t
        self._cache = {}
        self._nb = None
        self._last_remesh = t
        self.n_remesh += 1
        self.timings["remesh"] = self.timings.get("remesh", 0.0) + time.perf_counter() - t0
        return y_new, new_history

    def rewind(self) -> None:
        """Back to the initial cloud at t = 0 (after a probe march of the first interval): the
        phases of the remesh cycle stay, checked against the positions as always."""
        self._x = self._x0.copy()
        self._t = 0.0
        self._cache = {}
        self._nb = None
        self._prev = None
        self._last_remesh = 0.0
        if self.material is not None and self.moving:
            self.label = self.material.initial(self._x)

    def since_regularised(self, t: float) -> float:
        return t - self._last_remesh

    def phase(self, t: float) -> float:
        """The time since the last regularisation, rounded (the key of a phase of the cycle)."""
        return round(t - self._last_remesh, 12)

    # ------------------------------------------------------------ positions
    def positions(self, t: float) -> np.ndarray:
        if t in self._cache:
            return self._cache[t][0]
        if not self.moving or t == self._t:
            return self._x
        t0 = time.perf_counter()
        if self.remesh_every > 0 and self.flow.steady:
            # advance by the difference of phase times (rounded), not of absolute times: the
            # step lengths, hence the positions, then repeat bit for bit every remesh cycle
            key = ("pos", self.phase(self._t), self.phase(t))
            hit = self.phases.get(key) if self.reuse_phases else None
            if hit is not None and np.array_equal(hit[0], self._x):
                x, n_out = hit[1], hit[2]
            else:
                x, n_out = self.flow.advect(self._x, key[1], key[2], self.max_cfl)
                if self.reuse_phases:
                    self.phases.put(key, (self._x.copy(), x, n_out))
        else:
            x, n_out = self.flow.advect(self._x, self._t, t, self.max_cfl)
        self.timings["advect"] += time.perf_counter() - t0
        self.n_clipped += n_out
        self._prev = (self._t, self._x)
        self._x, self._t = x, t
        return x

    # ------------------------------------------------------------ operators
    def interpolate(self, src, y, dst, radius: float, cond_max: float, tag=None) -> np.ndarray:
        """The moments ``y`` at ``src`` evaluated at ``dst``: an unanchored least-squares fit
        of order p (values, plus gradients for value+gradient moments) with the mirror images
        (exact on polynomials of degree p, the boundary conditions kept). With a ``tag`` the
        fit is kept as a phase and reused when ``src`` and ``dst`` come back."""
        multi = self.n_moments == 3
        targets = ["f", "fx", "fy"] if multi else ["f"]
        tag = tag if self.reuse_phases else None
        hit = self.phases.get(("interp", tag)) if tag is not None else None
        if hit is not None and np.array_equal(hit[0], src) and np.array_equal(hit[1], dst):
            op = hit[2]
            self.n_reused += 1
        else:
            op = fit(src, targets, max(self.order, 2), "value+gradient" if multi else "value",
                     neighbors=Radius(radius), weight=self.settings.weight, target_points=dst, boundary=MIRROR_T,
                     fallback=Fallback(cond_max=cond_max), options=FitOptions(exact_cond=False))
            if tag is not None:
                self.phases.put(("interp", tag), (src.copy(), dst.copy(), op))
        mom = np.reshape(y, (op.n_moments, -1))
        return np.concatenate([op.apply(k, mom) for k in targets])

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

    def _fit(self, pts):
        # None without a skin (a plain radius search) and for methods without neighbour lists
        nb = self._neighborhood(pts) if self.method.uses_neighbors else None
        settings = self.settings if nb is None else self.settings.with_(neighbors=nb)
        targets = rhs_targets(self.method, self.moving)
        op = self.method.build(pts, targets, settings)
        if self.stabilise and self.method.uses_neighbors:
            op, report = stabilised_build(self.method, pts, targets, self.settings, op)
            self.n_stabilised += report.n_flagged
            self.max_radius_factor = max(self.max_radius_factor, report.max_factor)
        return op

    def material_label(self, t, y):
        if self.moving:
            return self.label
        return super().material_label(t, y)

    def _fixed_operators(self):
        op = self._fit(self._x)
        self._record(op)
        self._last_op = op
        return op

    def operator(self, t: float):
        """``(M, c)`` of the semi-discrete system at time t (positions advected to t)."""
        if not self.moving:
            return self._eulerian_operator(t)
        if t in self._cache:
            return self._cache[t][1], self._cache[t][2]
        pts = self.positions(t)
        key = ("op", self.phase(t)) if self.remesh_every > 0 else None
        hit = self.phases.get(key) if key is not None and self.reuse_phases else None
        if hit is not None and np.array_equal(hit[0], pts):
            # the cloud repeats every remesh cycle: the operators of this phase are the ones
            # already built (bit for bit)
            _, M, c, op = hit
            self.n_reused += 1
        else:
            op = self._fit(pts)
            self._record(op)
            rhs = semi_discrete(op, self.method, pts, self.flow, t, self.moving)
            M, c = rhs.A.tocsr(), rhs.c.copy()
            if key is not None and self.reuse_phases:
                self.phases.put(key, (pts.copy(), M, c, op))
        if self.moving and self._cache:
            # keep only the latest earlier time (explicit steppers ask for t and t + dt)
            last = max(self._cache)
            self._cache = {last: self._cache[last]}
        self._cache[t] = (pts, M, c, op)
        self._last_op = op
        return M, c

    def laplacian(self, t: float, y: np.ndarray) -> np.ndarray:
        """∇²T at the particles at time t (uses the operator of that time)."""
        self.operator(t)
        if not self.moving:
            op = self._op
        else:
            op = self._cache[t][3] if t in self._cache else next(iter(self._cache.values()))[3]
        return op.apply("lap", y[: self.n_moments * len(self.positions(t))].reshape(op.n_moments, -1))

    def point_diagnostics(self, i):
        op = getattr(self, "_last_op", None)
        if op is None or op.diagnostics is None:
            return {}
        return {"neighbors": int(op.diagnostics.n_neighbors[i]), "cond": float(op.diagnostics.cond[i])}
