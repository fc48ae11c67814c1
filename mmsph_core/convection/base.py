"""What every convection model shares: its build settings, counters and timings, the
Nusselt numbers, the finiteness check, and the Eulerian operator of points that do not move.

A model (:class:`~.particles.ParticleModel`, :class:`~.grid_model.GridModel`) is a
:class:`mmsph_core.march.Model`: it turns a :class:`~.cloud.Cloud` into the operator of
the semi-discrete system there, gives the initial state on a cloud and checks a state. It
never moves a particle (that is the time loop's :class:`~.cloud.Motion`) and never
regularises (that is a :class:`~.regularise.Regulariser`, which maps a cloud and a state
to new ones).
"""
from __future__ import annotations

import time

import numpy as np
import scipy.sparse.linalg as spla

from ..linsolve import SolverTraits
from ..lsq import Fallback, Radius, fit
from ..march import SimulationError
from ..methods import LeastSquaresSettings, Method
from ..operator import Operator
from .cloud import Cloud
from .flow import Flow
from .materials import Material
from .problem import MIRROR_T, initial_moments
from .transport import EulerianOperator

__all__ = ["ConvectionModel"]

#: target points per least-squares block of :meth:`ConvectionModel.classify`
_CLASSIFY_BLOCK = 8192
#: :meth:`ConvectionModel.classify` interpolates where this many nearest points disagree
_CLASSIFY_NEAREST = 16
#: condition limit of those fits (a target above it takes a larger support): a strained
#: cloud leaves gaps at the walls, and a fit that extrapolates into one (condition numbers of
#: 1e7-1e9 measured) turned a level value of +0.15-0.4 negative there
_CLASSIFY_COND = 1e6


class ConvectionModel:
    """Common bookkeeping of the convection models.

    Parameters
    ----------
    method : the registered method
    flow : the prescribed :class:`~.flow.Flow` (a number U: the steady flow of eq 39)
    settings : how the method builds its operators (its family's settings: order,
        neighbours, weight, smoothing length, lattice, ...; the walls are the model's)
    measure : the least-squares fits of the measures and interpolations of every method
        (the Nusselt numbers): order, ``neighbors=Radius(re)``, weight; None: ``settings``
        (a least-squares method)
    material : a :class:`~.materials.Material` that the model transports as a block of
        its state (points that do not move), or None
    """

    moving = False
    #: |T − ½| beyond this is a blow-up: the exact T stays in [0, 1] (maximum principle)
    bound = 10.0

    def __init__(self, method: Method, flow: Flow | float, settings, measure: LeastSquaresSettings | None = None,
                 material: Material | None = None):
        self.method = method
        self.flow = flow if isinstance(flow, Flow) else Flow(flow)
        self.U = self.flow.peclet
        self.settings = settings
        self.measure = settings if measure is None else measure
        if not (isinstance(self.measure, LeastSquaresSettings) and isinstance(self.measure.neighbors, Radius)):
            raise ValueError("a convection model measures with least-squares fits: give "
                             "measure=LeastSquaresSettings(order, neighbors=Radius(re), weight)")
        self.material = material
        self.n_moments = method.n_moments(2)
        self._eulerian = None  # EulerianOperator of a model on fixed points, built at first use
        self._op = None
        self.timings = {"neighbors": 0.0, "weights": 0.0}
        self.n_refits = 0
        self.n_fallback_max = 0
        self.min_neighbors = np.iinfo(np.int64).max
        self.max_cond = 0.0

    @property
    def radius(self) -> float:
        """The least-squares support radius ``re`` (absolute) of the measures."""
        return float(self.measure.neighbors.value)

    @property
    def order(self) -> int:
        return self.measure.order

    def _record(self, op: Operator) -> None:
        d = op.diagnostics
        if d is not None and len(d.n_neighbors):
            self.n_fallback_max = max(self.n_fallback_max, d.n_fallback)
            self.min_neighbors = min(self.min_neighbors, d.min_neighbors)
            self.max_cond = max(self.max_cond, d.max_cond)
        for k, v in op.timings.items():
            self.timings[k] = self.timings.get(k, 0.0) + v
        self.n_refits += 1

    # ------------------------------------------------------------ state
    def initial_state(self, cloud: Cloud) -> np.ndarray:
        """The stacked moments of ``T = 1 − z`` at the cloud's points, then (a transported
        material) the moments of the material's field: its level function, or its indicator
        smoothed over one spacing (classified, either is exactly the material)."""
        pts = cloud.x
        y = initial_moments(pts, self.method.moments(2))
        if self.transports_material:
            m = self.material
            field = m.level_moments(pts) if m.field == "level" else m.smooth(pts, 1.0 / np.sqrt(len(pts)))
            y = np.concatenate([y] + [field[k] for k in self.method.moments(2)])
        return y

    @property
    def transports_material(self) -> bool:
        """Whether the material is a block of the state (points that do not move)."""
        return self.material is not None

    def material_label(self, cloud: Cloud, y: np.ndarray) -> np.ndarray | None:
        """The material's label at the points: the sign of the level values the cloud
        carries, the label it carries, or the transported field classified
        (:meth:`~.materials.Material.classify`); None without a material."""
        if "level" in cloud.carried:
            return (np.asarray(cloud.carried["level"]) < 0).astype(float)
        if "label" in cloud.carried:
            return cloud.carried["label"]
        if not self.transports_material:
            return None
        N = cloud.n
        n_T = self.n_moments * N
        return self.material.classify(y[n_T:n_T + N])

    def classify(self, cloud: Cloud, y: np.ndarray, points: np.ndarray, nearest: bool = False) -> np.ndarray:
        """The material at other ``points`` (e.g. a fine lattice), each with its own
        reconstruction: where the cloud carries level values (``level``, < 0 in the
        material), the sign of their least-squares interpolant; where the state carries the
        material's field, its interpolant (through the values, and the gradients where the
        method carries them), classified; both of order 4 with a support radius of 4
        spacings of the cloud. The interpolant is evaluated where the cloud's
        :data:`_CLASSIFY_NEAREST` nearest points disagree (the interface passes among them);
        where they agree, their label is the material. Else, or with ``nearest``, the label
        of the nearest point of the cloud (:meth:`material_label`)."""
        from scipy.spatial import cKDTree

        label = self.material_label(cloud, y)
        if label is None:
            raise ValueError("the model carries no material to classify")
        label = np.asarray(label)
        tree = cKDTree(cloud.x)
        if nearest or not ("level" in cloud.carried or self.transports_material):
            return label[tree.query(points)[1]]
        if "level" in cloud.carried:
            values, data, decide = np.asarray(cloud.carried["level"], float), "value", lambda v: v < 0
        else:
            N, n_T = cloud.n, self.n_moments * cloud.n
            multi = self.n_moments >= 3
            values = y[n_T:n_T + (3 if multi else 1) * N].reshape(-1, N)
            data, decide = "value+gradient" if multi else "value", self.material.classify
        near = label[tree.query(points, k=_CLASSIFY_NEAREST)[1]]
        out = near[:, 0].astype(float)
        mixed = np.flatnonzero(near.min(axis=1) != near.max(axis=1))
        for a in range(0, len(mixed), _CLASSIFY_BLOCK):  # bounded memory: blocks of target points
            idx = mixed[a:a + _CLASSIFY_BLOCK]
            op = fit(cloud.x, ["f"], 4, data, neighbors=Radius(4.0 / np.sqrt(cloud.n)), target_points=points[idx],
                     fallback=Fallback(cond_max=_CLASSIFY_COND))
            out[idx] = decide(op.apply("f", values))
        return out

    def check_finite(self, cloud: Cloud, y: np.ndarray) -> None:
        """Raise :class:`SimulationError` if the state is non-finite or T leaves ``[½ − bound, ½ + bound]``."""
        N = cloud.n
        finite = np.isfinite(y)
        if finite.all() and np.max(np.abs(y[:N] - 0.5)) <= self.bound:
            return
        if not finite.all():
            bad, what = int(np.flatnonzero(~finite)[0]), "non-finite state"
        else:
            bad, what = int(np.argmax(np.abs(y[:N] - 0.5))), f"unbounded temperature (|T - 1/2| > {self.bound:g})"
        info = {"time": cloud.t, "particle": bad % N, "moment": bad // N}
        info.update(self.point_diagnostics(bad % N))
        raise SimulationError(
            f"{what} at t = {cloud.t:.6g}: first particle {info['particle']} (moment {info['moment']})"
            f" with {info.get('neighbors', '?')} neighbours, cond = {info.get('cond', float('nan')):.3g}", info)

    def point_diagnostics(self, i: int) -> dict:
        return {}

    # ------------------------------------------------------------ operators
    def traits(self, cloud: Cloud | None = None, steps_per_cycle: int = 0) -> SolverTraits:
        """What the model's operators are like, for choosing a linear solver: constant on
        points that do not move in a steady flow."""
        return SolverTraits(constant=self.flow.steady)

    def _fixed_operators(self, cloud: Cloud) -> Operator:  # pragma: no cover - the models on fixed points have their own
        raise NotImplementedError

    def _eulerian_operator(self, cloud: Cloud):
        """``(M(t), c(t))`` on points that do not move (:class:`~.transport.EulerianOperator`),
        the operators fitted once."""
        if self._eulerian is None:
            t0 = time.perf_counter()
            self._op = self._fixed_operators(cloud)
            self._eulerian = EulerianOperator(self.method, self.settings, self.flow, cloud.x, self._op, self.material)
            self.timings["weights"] += time.perf_counter() - t0
        return self._eulerian(cloud.t)

    def operator(self, cloud: Cloud):  # pragma: no cover - every model has its own
        raise NotImplementedError

    def laplacian_operator(self, cloud: Cloud) -> Operator:  # pragma: no cover - every model has its own
        raise NotImplementedError

    # ------------------------------------------------------------ measures
    def laplacian(self, cloud: Cloud, y: np.ndarray) -> np.ndarray:
        """∇²T at the cloud's points (from the operator the model steps with there)."""
        op = self.laplacian_operator(cloud)
        return op.apply("lap", y[: self.n_moments * cloud.n].reshape(op.n_moments, -1))

    def nusselt(self, cloud: Cloud, y: np.ndarray, n_wall: int, keep: np.ndarray | None = None
                ) -> tuple[float, float]:
        """``(nu_top, nu_bot)``: −mean over x of ∂T/∂z on each plate.

        ∂T/∂z at ``n_wall`` points ``x_k = (k + ½)/n_wall`` of each plate from an
        unanchored least-squares fit of order ``order`` through the particle data (values;
        values and gradients for the multi-moment methods) with the mirror images; the
        mean is the midpoint rule (exact for the wall profile's cosine series up to
        ``2 n_wall − 1`` modes). ``keep`` (a mask of the points): fit through those only,
        e.g. the plates' own material where a conductivity jump puts a kink in T.
        """
        if keep is not None and not np.all(keep):
            idx = np.flatnonzero(keep)
            N = cloud.n
            m = 3 if self.n_moments >= 3 else 1
            sub = np.concatenate([y[k * N + idx] for k in range(m)])
            cloud = Cloud.initial(cloud.x[idx])
            y = sub
        pts = cloud.x
        xs = (np.arange(n_wall) + 0.5) / n_wall
        wall = np.concatenate([np.c_[xs, np.ones(n_wall)], np.c_[xs, np.zeros(n_wall)]])
        multi = self.n_moments >= 3
        op = fit(pts, ["fy"], max(self.order, 2), "value+gradient" if multi else "value",
                 neighbors=Radius(self.radius), weight=self.measure.weight, target_points=wall, boundary=MIRROR_T)
        g = op.apply("fy", y[: (3 if multi else 1) * len(pts)].reshape(op.n_moments, -1))
        return float(-g[:n_wall].mean()), float(-g[n_wall:].mean())

    def steady_state(self, cloud: Cloud) -> np.ndarray:
        """Steady state of the semi-discrete Eulerian system, ``M y = −c`` (fixed clouds and grids).

        Separates the spatial error from the time-stepping error: compared with the
        reference's steady state it measures the discretisation alone.
        """
        if self.moving:
            raise ValueError("a steady state of the semi-discrete system exists for fixed clouds and grids only")
        M, c = self.operator(cloud)
        return spla.spsolve(M.tocsc(), -c)
