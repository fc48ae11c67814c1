"""The steady solvers of the least-squares methods, ``lsq`` (values) and ``mado`` (values
and gradients), with the interface treatments ``one-sided`` and ``none``.

Walls: Dirichlet wall nodes at spacing ``dx`` (:mod:`.walls`), pure data — the value, and
for mado its tangential derivative (at a corner the whole gradient); no unknown on a wall.

``one-sided`` (:mod:`mmsph_core.interface.onesided`): interface nodes from the sampled
level function carrying ``T, q`` (mado: also ``τ``); every stencil fitted with its own
material and the interface nodes; equations ``κ_s D^β∇²T = 0`` at the free points and
``κ_s∇²T|_s = 0`` (mado: and the tangential derivative of the Laplacian) at the interface
nodes; the points within ``slave_band·dx`` of the interface slaved to it
(:mod:`mmsph_core.interface.slaving`); stencils away from the interface that fail the
sector test refitted larger. ``none`` (:mod:`mmsph_core.interface.product`): the product
rule with κ pointwise, every stencil seeing every node.

The heat through the top wall: ``−κ ∂T/∂z`` at the top wall nodes (from one-sided stencils
anchored there, through their data; at the corners from the wall data), integrated by the
composite Simpson rule.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.spatial import cKDTree

from ..interface.fits import FitSpec, fit_anchors
from ..interface.level import InterfaceNodes, locate_interface, material_of
from ..interface.nodes import Layout, NodeSet
from ..interface.onesided import (Equations, fits_summary, interface_equations, point_equations, sector_refit,
                                  stack_equations)
from ..interface.product import kappa_derivatives, product_rule_equations
from ..interface.slaving import slaved_moments, slaved_points
from .exact import WallData
from .options import Material, SteadyOptions
from .registry import register_solver
from .steady import SteadyResult, solve_system
from .walls import TOP, simpson_weights, square_wall_nodes, wall_ids

__all__ = ["Family", "Assembly", "assemble", "finish", "fitted_rows", "solve_lsq", "solve_mado"]

_NO_INTERFACE = InterfaceNodes(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 1, 2)), np.zeros(0, int), np.zeros(0),
                               np.zeros(0, int))


def _setup(points, material, walls, dx, moments, interface):
    """The node set of the problem (interface nodes and slaving for ``one-sided``)."""
    phi = material.sample(points)
    mat = material_of(phi)
    n = int(round(1.0 / dx))
    wn = square_wall_nodes(n, walls, lambda p: material_of(material.sample(p)))
    if interface == "one-sided":
        iface = locate_interface(points, phi, dx)
        if len(iface) == 0 and 0 < np.count_nonzero(mat) < len(mat):
            raise ValueError("both materials are among the points but no interface node was found between them")
        fields = ("T", "q") + (("tau1",) if len(moments) > 1 else ())
    else:
        iface, fields = _NO_INTERFACE, ()
    return phi, mat, wn, iface, fields


def _top_heat(nodes: NodeSet, spec: FitSpec, U, see_all: bool) -> float:
    """Simpson's rule over the top wall nodes of ``−κ ∂T/∂z`` (module docstring)."""
    w = nodes.walls
    ids = wall_ids(w, TOP)
    corner = w.known_normal[ids]
    inner = ids[~corner]
    anchors = len(nodes.points) + len(nodes.iface) + inner
    fits = fit_anchors(nodes, anchors, w.material[inner], spec.radius * spec.one_sided, ["fy"], spec, see_all=see_all)
    dz = np.empty(len(ids))
    dz[~corner] = fits.rows["fy"] @ U + fits.const["fy"]
    dz[corner] = w.gradient[ids[corner], 1]
    kap = np.asarray(nodes.kappa)[w.material[ids]]
    return float(np.sum(simpson_weights(len(ids) - 1) * (-kap * dz)))


@dataclass(frozen=True)
class Family:
    """A least-squares family: its name, its moments, and how the rows of its free points
    are made (``rows(nodes, spec, ids, radius, interface) → Equations``; None: the fitted
    rows, :func:`fitted_rows`)."""

    name: str
    moments: tuple[str, ...]
    rows: Callable | None = None


def fitted_rows(nodes: NodeSet, spec: FitSpec, ids, radius, interface: str) -> Equations:
    """The rows of the points ``ids`` from their own stencils: one-sided, or the product rule
    with κ pointwise (``none``)."""
    if interface == "one-sided":
        return point_equations(nodes, spec, ids, radius)
    top = 1 + (len(nodes.layout.moments) > 1) + (len(nodes.layout.moments) > 3)
    dk = kappa_derivatives(nodes.points, np.asarray(nodes.kappa)[nodes.material], top, spec.radius, top)
    return product_rule_equations(nodes, spec, ids, radius, dk)


@dataclass
class Assembly:
    """An assembled steady system and what is needed to finish it (solve, slaved points,
    heat): ``A`` on the unknowns ``cols`` of ``nodes.layout``, equations ``eq``."""

    family: Family
    interface: str
    nodes: NodeSet
    spec: FitSpec
    eq: Equations
    A: object
    cols: np.ndarray
    slaved: np.ndarray
    report: dict
    build: float


def assemble(family: Family, points, material: Material, walls: WallData, dx: float, interface: str,
             options: SteadyOptions) -> Assembly:
    """Assemble the steady system of a least-squares family (module docstring); ``options``
    complete (the method's defaults filled in)."""
    t0 = time.perf_counter()
    phi, mat, wn, iface, fields = _setup(points, material, walls, dx, family.moments, interface)
    N = len(points)
    spec = FitSpec(order=options.order, radius=options.support * options.h * dx, one_sided=options.one_sided,
                   weight=options.weight, cond_max=options.cond_max)
    hidden = np.zeros(N, bool)
    if interface == "one-sided":
        hidden[slaved_points(phi, dx, options.slave_band)] = True
    lay = Layout(N, tuple(family.moments), len(iface), fields)
    nodes = NodeSet(points, mat, iface, wn, material.kappa, lay, hidden)
    rows = family.rows or fitted_rows
    free = np.flatnonzero(~hidden)
    radius = np.full(N, spec.radius)
    pe = rows(nodes, spec, free, radius, interface)
    report = {"n_refit": 0, "rounds": 0, "n_left": 0}
    if interface == "one-sided":
        if options.sector and lay.n_iface:
            d, _ = cKDTree(iface.points).query(points[free])
            pe, report = sector_refit(nodes, spec, pe, free, radius, free[d > spec.radius * spec.one_sided])
        eq = stack_equations([pe, interface_equations(nodes, spec)])
        cols = np.concatenate([lay.points_of(free), np.arange(lay.iface_start, lay.size)])
    else:
        eq, cols = pe, np.arange(lay.size)
    return Assembly(family, interface, nodes, spec, eq, eq.A[:, cols].tocsr(), cols, np.flatnonzero(hidden), report,
                    time.perf_counter() - t0)


def finish(asm: Assembly, options: SteadyOptions) -> SteadyResult:
    """Solve an assembled system, evaluate the slaved points and the top-wall heat."""
    nodes, lay = asm.nodes, asm.nodes.layout
    Uc, info = solve_system(asm.A, -asm.eq.c, conditioning=options.conditioning)
    t1 = time.perf_counter()
    U = np.zeros(lay.size)
    U[asm.cols] = Uc
    if len(asm.slaved):
        R, r = slaved_moments(nodes, asm.eq.fits["interface"], asm.slaved, asm.spec.order)
        U[lay.points_of(asm.slaved)] = R @ U + r
    heat = _top_heat(nodes, asm.spec, U, see_all=asm.interface == "none")
    diag = {"n_unknowns": asm.A.shape[0], "n_interface": lay.n_iface, "n_slaved": len(asm.slaved),
            "cond1": info.get("cond1", np.nan), "n_sector_refit": asm.report["n_refit"],
            "n_sector_left": asm.report["n_left"], **fits_summary(asm.eq.fits)}
    timings = {"build": asm.build, "solve": info["solve"], "post": time.perf_counter() - t1}
    n_dyn = len(lay.moments) * (lay.n_points - len(asm.slaved))
    N = lay.n_points
    return SteadyResult(asm.family.name, asm.interface, nodes.points, U[:N].copy(), heat, asm.A, -asm.eq.c, n_dyn,
                        timings, diag)


@register_solver("lsq", ("one-sided", "none"), order=4, h=0.85, support=3.0, one_sided=1.25, slave_band=0.3)
def solve_lsq(points, material: Material, walls: WallData, dx: float, interface: str,
              options: SteadyOptions) -> SteadyResult:
    """Value least squares (LSQ-FD, eqs 7-14) with its interface treatment."""
    return finish(assemble(Family("lsq", ("f",)), points, material, walls, dx, interface, options), options)


@register_solver("mado", ("one-sided", "none"), order=5, h=0.7, support=3.0, one_sided=1.25, slave_band=0.3)
def solve_mado(points, material: Material, walls: WallData, dx: float, interface: str,
               options: SteadyOptions) -> SteadyResult:
    """Value+gradient least squares (MADO, eqs 21-33) with its interface treatment."""
    return finish(assemble(Family("mado", ("f", "fx", "fy")), points, material, walls, dx, interface, options),
                  options)
