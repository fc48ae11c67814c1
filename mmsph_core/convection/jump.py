"""Moving least-squares particles across a conductivity jump: one-sided stencils near the
interface, the materials coupled through interface nodes.

Purely Lagrangian particles keep their material and their level value ``φ`` (the initial
level function at their start, exact: ``φ < 0`` is the material, conductivity ``k``; 1
outside). At every stage the operator is built as on one material, except near the
interface, where the steady inclusion's treatment (:mod:`mmsph_core.interface.onesided`)
is reused on the moved particles:

* interface nodes are located once, on the start, from the particles' level values (a
  local fit of φ and a Newton projection onto its zero set,
  :func:`~mmsph_core.interface.level.locate_interface`), and carried with the material
  after that (their normals from the local fit of φ about them,
  :func:`~mmsph_core.interface.level.nodes_at`). They carry ``T``, part of the state,
  marched with ``DT/Dt`` the mean of ``κ_s ∇²T|_s`` of their two one-sided stencils;
  ``q = κ ∂T/∂n``, algebraic, makes the two equal; for mado ``τ = t·∇T``, algebraic, is the
  slope of T along the interface;
* a particle within ``re + dx`` of an interface node takes the rows ``κ_s D^β ∇²T`` of a
  stencil of its own material and the interface nodes (:func:`point_equations`); one
  within ``slave_band · dx`` of the interface is slaved to the interface stencils (its
  moments algebraic);
* every other particle takes ``κ_s`` times the rows of the method's own Lagrangian
  operator, with its mirror walls and the sector test.

The Lagrangian advection terms of the gradient moments (``−(∇u)ᵀ∇T``) are added to every
particle's rows. The algebraic unknowns (interface fields, slaved moments) are eliminated
by their equations (a Schur complement), so the system marched is ``dy/dt = M y + c`` on
the particles' moments and the nodes' T; a slaved particle's moments are frozen in the state and filled in
from the interface (:meth:`JumpModel.complete`) where the state is measured.

Limits, stated: the interface stencils see the plates as Dirichlet nodes
(:func:`plate_nodes`) but not the side walls, so the material must keep a few spacings off
those; the nodes are never added or thinned, so the interface may stretch a few times at
most.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.sparse as sp
import scipy.linalg as sla
from scipy.spatial import cKDTree

from ..interface.fits import FitSpec
from ..interface.level import locate_interface, material_of, nodes_at
from ..interface.nodes import Layout, NodeSet, WallNodes
from ..interface.onesided import interface_equations, point_equations
from ..interface.slaving import slaved_moments, slaved_points
from ..interface.tangential import tangential_equations
from ..march import SimulationError
from ..operator import Affine, FitError
from .cloud import Cloud
from .particles import ParticleModel
from .rhs import semi_discrete

__all__ = ["JumpOptions", "JumpModel", "one_sided_jump", "plate_nodes"]

def plate_nodes(n: int, material: int) -> WallNodes:
    """Dirichlet nodes on the plates at spacing 1/n (x = (k + ½)/n): T = 1 at z = 0, 0 at
    z = 1, the tangential derivative 0; all of the outer ``material``. The side walls carry
    none: the interface's stencils keep off them."""
    xs = (np.arange(n) + 0.5) / n
    pts = np.concatenate([np.c_[xs, np.zeros(n)], np.c_[xs, np.ones(n)]])
    normals = np.concatenate([np.tile([0.0, -1.0], (n, 1)), np.tile([0.0, 1.0], (n, 1))])
    value = np.concatenate([np.ones(n), np.zeros(n)])
    return WallNodes(pts, normals, value, np.zeros((2 * n, 2)), np.zeros(2 * n, bool),
                     np.full(2 * n, material, np.int64))


def one_sided_jump(method) -> bool:
    """Whether ``method`` can take the one-sided treatment on moving particles (least squares
    of values, or of values and gradients)."""
    return method.uses_neighbors and method.n_moments(2) in (1, 3)


@dataclass(frozen=True)
class JumpOptions:
    """The treatment's parameters (the steady inclusion's measured choices).

    one_sided : radius factor of the stencils anchored at the interface nodes
    slave_band : particles within this many spacings of the interface are slaved
    node_order : Taylor order of the interface stencils (None: 6 with gradients, 4 without)
    level_support : radius in spacings of the local fits of φ that locate the interface
        (3.5: at 2.5 the projection failed on the disk at n = 16, U = 10, at t = 0.0068 of
        0.04; at 3.5 on none of 161 times for n = 16, 32, 64)
    project : maps points near the start's interface onto it (the start's material is
        given), or None: the nodes stay where the fit of the sampled level values puts them
    """

    one_sided: float = 1.25
    slave_band: float = 0.3
    node_order: int | None = None
    level_support: float = 3.5
    project: Callable | None = None


class JumpModel(ParticleModel):
    """``lsq`` or ``mado`` on purely Lagrangian particles with a conductivity jump.

    Parameters
    ----------
    method, flow, settings, measure, stabilise : as :class:`~.particles.ParticleModel`
    kappa : the conductivity of the material (the particles with ``φ < 0``); 1 elsewhere
    dx : the particle spacing
    options : :class:`JumpOptions`

    The cloud carries ``label`` (1 in the material) and ``level`` (φ at the start).
    """

    def __init__(self, method, flow, settings, measure=None, *, kappa: float, dx: float, stabilise: bool = False,
                 options: JumpOptions = JumpOptions()):
        if not one_sided_jump(method):
            raise ValueError(f"the one-sided treatment of a conductivity jump takes a least-squares method, "
                             f"not {method.name!r}")
        super().__init__(method, flow, settings, measure, moving=True, stabilise=stabilise)
        if not (np.isfinite(kappa) and kappa > 0):
            raise ValueError(f"kappa must be a finite number > 0, got {kappa!r}")
        # the method's own operator is fitted as on one material (ParticleModel.kappa stays 1)
        self._kappa_material = float(kappa)
        self.dx = float(dx)
        self.options = options
        self.gradients = method.n_moments(2) == 3
        self.node_order = options.node_order or (6 if self.gradients else 4)
        self._plates = plate_nodes(int(round(1.0 / self.dx)), 1)
        self._project = options.project
        self.n_interface_max = 0
        self.n_slaved = 0

    # ------------------------------------------------------------ the system at a cloud
    def initial_state(self, cloud: Cloud) -> np.ndarray:
        """The particles' moments of ``T = 1 − z``, then ``T = 1 − z`` at the interface nodes,
        located once on the start and carried with the material from then on."""
        phi = np.asarray(cloud.carried["level"], float)
        nodes = locate_interface(cloud.x, phi, self.dx, support=self.options.level_support)
        if len(nodes) == 0:
            raise ValueError("no interface node was found between the two materials")
        # the start's interface is given: the nodes go onto it (the fit of the sampled φ puts
        # them 4e-4 off the disk's circle at n = 16)
        self._start_nodes = nodes.points.copy() if self._project is None else self._project(nodes.points)
        self._node_positions = {}
        return np.concatenate([super().initial_state(cloud), 1.0 - self._start_nodes[:, 1]])

    def node_positions(self, t: float) -> np.ndarray:
        """The interface nodes at time t: their start carried by the flow (as the particles)."""
        t = float(t)
        if t not in self._node_positions:
            if len(self._node_positions) >= 8:
                self._node_positions.pop(next(iter(self._node_positions)))
            self._node_positions[t] = self.flow.advect(self._start_nodes, 0.0, t)[0]
        return self._node_positions[t]

    def _nodes(self, cloud: Cloud):
        phi = np.asarray(cloud.carried["level"], float)
        x = cloud.x
        iface = nodes_at(x, phi, self.node_positions(cloud.t), self.dx, support=self.options.level_support)
        hidden = np.zeros(len(x), bool)
        slaved = slaved_points(phi, self.dx, self.options.slave_band)
        hidden[slaved] = True
        moments = tuple(self.method.moments(2))
        fields = ("T", "q") + (("tau1",) if self.gradients else ())
        lay = Layout(len(x), moments, len(iface), fields, 0)
        # the interface module's material 0 is φ < 0: the material of conductivity k
        nodes = NodeSet(x, material_of(phi), iface, self._plates, (self._kappa_material, 1.0), lay, hidden)
        self.n_interface_max = max(self.n_interface_max, len(iface))
        self.n_slaved = len(slaved)
        return nodes, slaved

    def _system(self, cloud: Cloud):
        """``(E, e, G, g, dyn, alg)``: the rows ``E U + e`` of the particles' moments over
        every unknown U of the layout, the algebraic equations ``G U + g = 0``, the dynamic
        unknowns (the moments of the free particles) and the algebraic ones."""
        op = self._fit(cloud)
        self._record(op)
        nodes, slaved = self._nodes(cloud)
        lay = nodes.layout
        N, m = cloud.n, lay.moments
        re = self.radius
        spec = FitSpec(order=self.settings.order, radius=re, one_sided=self.options.one_sided,
                       weight=self.settings.weight, cond_max=self.settings.fallback.cond_max)
        node_spec = FitSpec(order=self.node_order, radius=re, one_sided=self.options.one_sided,
                            weight=self.settings.weight, cond_max=self.settings.fallback.cond_max)
        dist, _ = cKDTree(nodes.iface.points).query(cloud.x)
        near = np.flatnonzero((dist < re + self.dx) & ~nodes.hidden)
        # far particles: κ times the method's own diffusion rows; every particle: the advection
        kap = np.where(np.asarray(cloud.carried["label"]) == 1, self._kappa_material, 1.0)
        diffusion = Affine.vstack([op[t] for t in self.method.diffusion_targets(2)])
        advection = semi_discrete(op, self.method, cloud.x, self.flow, cloud.t, moving=True, diffusion=False)
        scale = np.tile(kap, len(m))
        n = lay.iface_start
        pad = sp.csr_matrix((n, lay.size - n))
        far = sp.hstack([sp.diags(scale) @ diffusion.A, pad], format="csr")
        adv = sp.hstack([advection.A, pad], format="csr")
        # near particles: their own material's stencils with the interface nodes instead
        pe = point_equations(nodes, spec, near, np.full(N, re))
        rows = np.concatenate([lay.point(name, near) for name in m])
        keep = np.ones(n)
        keep[rows] = 0.0
        put = sp.csr_matrix((np.ones(len(rows)), (rows, np.arange(len(rows)))), shape=(n, len(rows)))
        E = (sp.diags(keep) @ far + put @ pe.A + adv).tocsr()
        e = keep * scale * diffusion.c + put @ pe.c + advection.c
        # the interface nodes: T moves with the material, DT/Dt = κ_s ∇²T|_s from either side
        # (their mean marched, their difference 0 for q); τ and the slaved moments algebraic
        ie = interface_equations(nodes, node_spec)
        M_i = lay.n_iface
        side0, side1 = ie.A[:M_i], ie.A[M_i:]
        E = sp.vstack([E, 0.5 * (side0 + side1)], format="csr")
        e = np.concatenate([e, 0.5 * (ie.c[:M_i] + ie.c[M_i:])])
        parts = [side0 - side1]
        consts = [ie.c[:M_i] - ie.c[M_i:]]
        if self.gradients:
            te = tangential_equations(nodes, self.dx)
            parts.append(te.A)
            consts.append(te.c)
        slaved_cols = lay.points_of(slaved)
        if len(slaved):
            R, r = slaved_moments(nodes, ie.fits["interface"], slaved, self.node_order)
            pick = sp.csr_matrix((np.ones(len(slaved_cols)), (np.arange(len(slaved_cols)), slaved_cols)),
                                 shape=(len(slaved_cols), lay.size))
            parts.append(pick - R)
            consts.append(-r)
        G = sp.vstack(parts, format="csr")
        g = np.concatenate(consts)
        n_state = lay.iface_start + M_i                     # the particles' moments, then T of the nodes
        alg = np.concatenate([np.arange(n_state, lay.size), slaved_cols])
        dyn = np.setdiff1d(np.arange(n_state), slaved_cols)
        return E, e, G, g, dyn, alg

    def _eliminate(self, cloud: Cloud):
        """``(M, c, Y, y0)`` with ``dy/dt = M y + c`` on the particles' moments and the
        algebraic unknowns ``Y y + y0``."""
        E, e, G, g, dyn, alg = self._system(cloud)
        n = E.shape[0]  # the state: every particle moment and the nodes' T
        # the algebraic system is the interface's size (a few hundred unknowns): a dense LU,
        # whose solve of many right-hand sides is 10x faster than a sparse one's (measured at
        # n = 32: 116 unknowns, 629 columns, 34 ms sparse)
        lu, piv = sla.lu_factor(G[:, alg].toarray(), check_finite=False)
        if not np.all(np.isfinite(lu)) or np.any(np.diag(lu) == 0.0):
            raise ValueError(f"the interface equations at t = {cloud.t:.6g} are singular")
        # only the dynamic unknowns the algebraic equations touch (the particles about the
        # interface) have a column in Y: the solve and Y stay the size of the interface
        G_d = G[:, dyn].tocsc()
        touched = np.flatnonzero(np.diff(G_d.indptr))
        sol = -sla.lu_solve((lu, piv), np.column_stack([G_d[:, touched].toarray(), g]), check_finite=False)
        spread = sp.csr_matrix((np.ones(len(touched)), (np.arange(len(touched)), touched)),
                               shape=(len(touched), len(dyn)))
        Y = (sp.csr_matrix(sol[:, :-1]) @ spread).tocsr()
        y0 = sol[:, -1]
        E_dd, E_da = E[dyn][:, dyn], E[dyn][:, alg]
        M_dd = (E_dd + E_da @ Y).tocsr()
        c_d = e[dyn] + E_da @ y0
        if not (np.all(np.isfinite(M_dd.data)) and np.all(np.isfinite(c_d))):
            raise ValueError(f"the eliminated jump system at t = {cloud.t:.6g} is not finite")
        P = sp.csr_matrix((np.ones(len(dyn)), (dyn, np.arange(len(dyn)))), shape=(n, len(dyn)))
        M = (P @ M_dd @ P.T).tocsr()
        c = P @ c_d
        return M, c, (Y, y0, dyn, alg)

    def _moving_operator(self, cloud: Cloud):
        """``(M, c, elimination)`` at the cloud (module docstring)."""
        try:
            return self._eliminate(cloud)
        except (ValueError, FitError) as err:
            raise SimulationError(f"the conductivity jump's system failed at t = {cloud.t:.6g}: {err}",
                                  {"time": cloud.t}) from None

    def point_diagnostics(self, i):
        return {}

    def laplacian_operator(self, cloud: Cloud):  # pragma: no cover - no Laplacian is measured across a jump
        raise NotImplementedError("a conductivity jump's ∇·(κ∇T) is not one operator of the method")

    def laplacian(self, cloud: Cloud, y):
        return np.full(cloud.n, np.nan)

    def complete(self, cloud: Cloud, y: np.ndarray) -> np.ndarray:
        """The state with the slaved particles' moments filled in from the interface."""
        self.operator(cloud)
        Y, y0, dyn, alg = self._lookup(cloud)[3]
        out = y.copy()
        values = Y @ y[dyn] + y0
        n_state = len(y)
        sel = alg < n_state
        out[alg[sel]] = values[sel]
        return out
