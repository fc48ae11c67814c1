"""What every convection model shares: its build settings, counters and timings, the
Nusselt numbers, the finiteness check, and the defaults of the time loop's hooks.

A model (:class:`~.particles.ParticleModel`, :class:`~.grid_model.GridModel`) is a
:class:`mmsph_core.march.Model`: it gives its initial state and its operator at a time,
checks a state, and says whether and how it regularises itself.
"""
from __future__ import annotations

import time

import numpy as np
import scipy.sparse.linalg as spla

from ..linsolve import SolverTraits
from ..lsq import Radius, fit
from ..march import SimulationError
from ..methods import BuildSettings, Method
from ..operator import Operator
from .flow import Flow
from .materials import Material
from .problem import MIRROR_T, initial_moments
from .transport import EulerianOperator

__all__ = ["ConvectionModel"]


class ConvectionModel:
    """Common bookkeeping of the convection models.

    Parameters
    ----------
    method : the registered method
    flow : the prescribed :class:`~.flow.Flow` (a number U: the steady flow of eq 39)
    settings : how the method builds its operators (order, neighbours, weight, walls, ...)
    """

    moving = False
    #: regularisation interval of the time loop (0: the model never regularises)
    remesh_every = 0.0
    #: |T − ½| beyond this is a blow-up: the exact T stays in [0, 1] (maximum principle)
    bound = 10.0

    def __init__(self, method: Method, flow: Flow | float, settings: BuildSettings, material: Material | None = None):
        self.method = method
        self.flow = flow if isinstance(flow, Flow) else Flow(flow)
        self.U = self.flow.peclet
        self.settings = settings
        self.material = material
        self.n_moments = method.n_moments(2)
        self._eulerian = None  # EulerianOperator of a model on fixed points, built at first use
        self._op = None
        self.timings = {"neighbors": 0.0, "weights": 0.0, "advect": 0.0}
        self.n_refits = 0
        self.n_clipped = 0
        self.n_fallback_max = 0
        self.min_neighbors = np.iinfo(np.int64).max
        self.max_cond = 0.0

    @property
    def radius(self) -> float:
        """The least-squares support radius ``re`` (absolute) of the settings."""
        nb = self.settings.neighbors
        return float(nb.value) if isinstance(nb, Radius) else float(np.max(nb.radius))

    @property
    def order(self) -> int:
        return self.settings.order

    def _record(self, op: Operator) -> None:
        d = op.diagnostics
        if d is not None and len(d.n_neighbors):
            self.n_fallback_max = max(self.n_fallback_max, d.n_fallback)
            self.min_neighbors = min(self.min_neighbors, d.min_neighbors)
            self.max_cond = max(self.max_cond, d.max_cond)
        for k, v in op.timings.items():
            self.timings[k] = self.timings.get(k, 0.0) + v
        self.n_refits += 1

    def initial_state(self) -> np.ndarray:
        """The stacked moments of ``T = 1 − z`` at the points, then (on fixed points with a
        material) the material's indicator moments."""
        pts = self.positions(0.0)
        y = initial_moments(pts, self.method.moments(2))
        if self.transports_material:
            # the indicator smoothed over one spacing, with its exact derivative moments
            # (classified at ½ it is exactly the material)
            smooth = self.material.smooth(pts, 1.0 / np.sqrt(len(pts)))
            y = np.concatenate([y] + [smooth[m] for m in self.method.moments(2)])
        return y

    @property
    def transports_material(self) -> bool:
        """Whether the material is a block of the state (fixed points), not carried."""
        return self.material is not None and not self.moving

    def material_label(self, t: float, y: np.ndarray) -> np.ndarray | None:
        """The material's label at the points at time t: the transported indicator classified
        at ½ (fixed points) or the carried label (moving particles); None without a material."""
        if self.material is None:
            return None
        N = len(self.positions(t))
        n_T = self.n_moments * N
        return (y[n_T:n_T + N] >= 0.5).astype(float)

    def positions(self, t: float) -> np.ndarray:  # pragma: no cover - every model has its own
        raise NotImplementedError

    def _fixed_operators(self) -> Operator:  # pragma: no cover - the models on fixed points have their own
        raise NotImplementedError

    def _eulerian_operator(self, t: float):
        """``(M(t), c(t))`` on fixed points (:class:`~.transport.EulerianOperator`), the
        operators fitted once."""
        if self._eulerian is None:
            t0 = time.perf_counter()
            self._op = self._fixed_operators()
            self._eulerian = EulerianOperator(self, self._op, self.material)
            self.timings["weights"] += time.perf_counter() - t0
        return self._eulerian(t)

    # ------------------------------------------------------------ the time loop's hooks
    def plan(self, dt: float, solves_per_step: int) -> SolverTraits:
        """Told the largest step and the integrator's implicit solves a step before a run:
        the model sizes what it keeps and declares its operators' traits (here: constant in
        a steady flow; changing with the amplitude of a reversing one)."""
        return SolverTraits(constant=self.flow.steady)

    def regularise_due(self, t: float) -> bool:
        return False

    def rewind(self) -> None:
        """Back to t = 0: fixed points keep their operators (nothing to do)."""

    def regularise(self, t: float, y: np.ndarray, history):
        return y, history

    def check_finite(self, t: float, y: np.ndarray) -> None:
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

    def point_diagnostics(self, i: int) -> dict:
        return {}

    # ------------------------------------------------------------ measures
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
                 neighbors=Radius(self.radius), weight=self.settings.weight, target_points=wall, boundary=MIRROR_T)
        g = op.apply("fy", y[: (3 if multi else 1) * len(pts)].reshape(op.n_moments, -1))
        return float(-g[:n_wall].mean()), float(-g[n_wall:].mean())

    def steady_state(self) -> np.ndarray:
        """Steady state of the semi-discrete Eulerian system, ``M y = −c`` (fixed clouds and grids).

        Separates the spatial error from the time-stepping error: compared with the
        reference's steady state it measures the discretisation alone.
        """
        if self.moving:
            raise ValueError("a steady state of the semi-discrete system exists for fixed clouds and grids only")
        M, c = self.operator(0.0)
        return spla.spsolve(M.tocsc(), -c)

    def operator(self, t: float):  # pragma: no cover - every model has its own
        raise NotImplementedError
