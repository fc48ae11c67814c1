"""Columns B and C of Table 1: a least-squares or SPH method on a particle cloud, fixed
(Eulerian) or moving with the flow (Lagrangian).

The model turns a :class:`~.cloud.Cloud` into the operator of the semi-discrete system
there: on moving particles the Lagrangian form of :mod:`.rhs`, the stencils fitted at the
cloud's positions; on a fixed cloud the Eulerian form (:mod:`.transport`), fitted once. It
moves nothing (the time loop's :class:`~.cloud.Mover` does) and regularises nothing (a
:mod:`regulariser <.regularise>` maps the cloud to a new one). When the cloud's cache keeps
the phases of a remesh cycle (a cloud reset onto its start in a steady flow passes through
the same configurations every cycle), the operators of each phase are kept and reused when
the positions are bit for bit the same.
"""
from __future__ import annotations

import numpy as np

from ..linsolve import SolverTraits
from ..lsq import Radius
from ..methods import LeastSquaresSettings, Method, SPHSettings
from ..stabilise import applies as stabilise_applies
from ..stabilise import stabilised_build
from .base import ConvectionModel
from .cloud import Cloud
from .problem import MIRROR_T
from .rhs import rhs_targets, semi_discrete

__all__ = ["ParticleModel", "pairwise_conductivity"]


def pairwise_conductivity(method: Method) -> bool:
    """Whether ``method`` takes a conductivity per particle into its Laplacian (classic SPH's
    pairwise harmonic means)."""
    return method.settings_type is SPHSettings


class ParticleModel(ConvectionModel):
    """``lsq`` (LSQ-SPH / LSQ-FD), ``mado`` (IDO-SPH / MADO) or ``sph`` on a particle cloud.

    Parameters
    ----------
    method : a registered method that is not a lattice method
    flow : the prescribed :class:`~.flow.Flow` (a number U: the steady flow of eq 39)
    settings : how the method builds its operators (least squares: the support
        ``neighbors=Radius(re)``; classic SPH: the smoothing length); the walls are
        :data:`~.problem.MIRROR_T`
    measure : the least-squares fits of the measures (None: ``settings``, a least-squares
        method)
    moving : True for the Lagrangian form (column C), False for the fixed cloud (column B)
    material : a :class:`~.materials.Material` transported as an Eulerian indicator on a
        fixed cloud (moving particles carry their label on the cloud instead); None: none
    stabilise : refit the stencils that fail the own-block sector test with a larger radius
        (:mod:`mmsph_core.stabilise`; where it applies, least-squares methods): the
        diffusion block of a strained cloud keeps its eigenvalues in the left half plane
    """

    def __init__(self, method: Method, flow, settings, measure: LeastSquaresSettings | None = None, *,
                 moving: bool = True, material=None, stabilise: bool = False, kappa: float = 1.0):
        if method.lattice:
            raise ValueError(f"{method.name} runs on the lattice only; a particle model takes a method that does not")
        if moving and material is not None:
            raise ValueError("moving particles carry their material on the cloud (Cloud.carried['label']), "
                             "not as a transported block of the state")
        if kappa != 1.0 and not (moving and pairwise_conductivity(method)):
            raise ValueError(f"a conductivity jump on particles is carried by moving classic SPH particles (pairwise "
                             f"harmonic means), not by {'fixed ' if not moving else ''}{method.name!r}")
        if method.uses_neighbors and not isinstance(settings.neighbors, Radius):
            raise ValueError("a least-squares particle model needs its support as neighbors=Radius(re)")
        super().__init__(method, flow, settings.with_(boundary=MIRROR_T), measure, material)
        self.moving = bool(moving)
        self._recent: list[tuple[Cloud, object, np.ndarray, object]] = []  # (cloud, M, c, op), the latest two
        self._last_op = None
        self.n_reused = 0
        self.stabilise = bool(stabilise) and stabilise_applies(method)
        #: stencils refitted with a larger radius by the sector test, summed over builds
        self.n_stabilised = 0
        self.max_radius_factor = 1.0
        #: the conductivity of the particles labelled 1 (1 elsewhere); ≠ 1: ``lap`` is ∇·(κ∇T)
        self.kappa = float(kappa)

    def traits(self, cloud: Cloud | None = None, steps_per_cycle: int = 0) -> SolverTraits:
        """Constant operators on a fixed cloud in a steady flow; on moving particles never
        constant, repeating every ``steps_per_cycle`` steps when the cloud comes back every
        cycle (0: never)."""
        if not self.moving:
            return super().traits(cloud, steps_per_cycle)
        return SolverTraits(constant=False, steps_per_cycle=int(steps_per_cycle))

    # ------------------------------------------------------------ operators
    def _fit(self, cloud: Cloud):
        pts = cloud.x
        # None without a skin (a plain radius search) and for methods without neighbour lists
        nb = cloud.cache.neighbors.lists(pts, self.radius) if self.method.uses_neighbors else None
        settings = self.settings if nb is None else self.settings.with_(neighbors=nb)
        if self.kappa != 1.0:  # every particle's conductivity from the material it carries
            settings = settings.with_(conductivity=np.where(cloud.carried["label"] == 1, self.kappa, 1.0))
        targets = rhs_targets(self.method, self.moving)
        op = self.method.build(pts, targets, settings)
        if self.stabilise:
            op, report = stabilised_build(self.method, pts, targets, self.settings, op)
            self.n_stabilised += report.n_flagged
            self.max_radius_factor = max(self.max_radius_factor, report.max_factor)
        return op

    def _fixed_operators(self, cloud: Cloud):
        op = self._fit(cloud)
        self._record(op)
        self._last_op = op
        return op

    def _lookup(self, cloud: Cloud):
        for entry in self._recent:
            if entry[0] is cloud or (entry[0].t == cloud.t and entry[0].x is cloud.x):
                return entry
        return None

    def _moving_operator(self, cloud: Cloud):
        """``(M, c, op)`` at the cloud: a phase of the cycle kept before, or a new fit."""
        phases = cloud.cache.phases
        key = ("op", cloud.phase) if cloud.cache.cyclic else None
        hit = phases.get(key) if key is not None else None
        if hit is not None and np.array_equal(hit[0], cloud.x):
            # the cloud repeats every remesh cycle: the operators of this phase are the ones
            # already built (bit for bit)
            self.n_reused += 1
            return hit[1], hit[2], hit[3]
        op = self._fit(cloud)
        self._record(op)
        rhs = semi_discrete(op, self.method, cloud.x, self.flow, cloud.t, self.moving)
        M, c = rhs.A.tocsr(), rhs.c.copy()
        if key is not None:
            phases.put(key, (cloud.x.copy(), M, c, op))
        return M, c, op

    def operator(self, cloud: Cloud):
        """``(M, c)`` of the semi-discrete system on the cloud, at its time."""
        if not self.moving:
            return self._eulerian_operator(cloud)
        entry = self._lookup(cloud)
        if entry is None:
            entry = (cloud, *self._moving_operator(cloud))
            # keep the latest earlier cloud too (explicit steppers ask for t and t + dt)
            self._recent = self._recent[-1:] + [entry]
        self._last_op = entry[3]
        return entry[1], entry[2]

    def laplacian_operator(self, cloud: Cloud):
        """The operators the model steps with on the cloud (``lap`` among them)."""
        self.operator(cloud)
        if not self.moving:
            return self._op
        return self._lookup(cloud)[3]

    def point_diagnostics(self, i):
        op = self._last_op
        if op is None or op.diagnostics is None:
            return {}
        return {"neighbors": int(op.diagnostics.n_neighbors[i]), "cond": float(op.diagnostics.cond[i])}
