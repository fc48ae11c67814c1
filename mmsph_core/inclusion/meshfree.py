"""The steady solvers of the least-squares methods, ``lsq`` (values) and ``mado`` (values
and gradients), with the interface treatments ``one-sided`` and ``none``.

Walls: Dirichlet wall nodes at spacing ``dx`` (:mod:`.walls`) — the value, and for the
gradient-carrying families its tangential derivative (at a corner the whole gradient).

``one-sided`` (:mod:`mmsph_core.interface.onesided`): interface nodes from the sampled
level function carrying ``T, q`` (mado, ido: also ``τ``); every stencil fitted with its own
material and the interface nodes; equations ``κ_s D^β∇²T = 0`` at the free points and
``κ_s∇²T|_s = 0`` at the interface nodes; the points within ``slave_band·dx`` of the
interface slaved to it (:mod:`mmsph_core.interface.slaving`); stencils away from the
interface that fail the sector test refitted larger. The gradient-carrying families
(:attr:`Family.steady_nodes`) also make the normal derivative of each wall node (but the
corners) an unknown with the equation ``κ_s∇²T = 0`` there, fit the stencils of the
interface and wall nodes with a constant Laplacian and of order ``node_order``, and take
``τ`` from the slope of ``T`` along the interface (:mod:`mmsph_core.interface.tangential`).
Measured for mado on noise-0.2 clouds (a = 0.25, n = 16, 12 seeds): without these the
operator had an eigenvalue with a positive real part on 3 (k = 0.1, 0.01) to 7 (k = 100)
of the 12 clouds, up to +7.0e4, on points next to a wall or next to the interface; with
them on none (largest real part −0.93 at k = 0.01 to −46 at k = 100); the max err_T at
n = 32 (seeds 1-3) fell from 2.4e-4 to 3.3e-5 at k = 0.1 and from 1.1e-4 to 1.8e-5 at k = 10.
``none`` (:mod:`mmsph_core.interface.product`): the product rule with κ pointwise, every
stencil seeing every node; the walls carry data only.

The heat through the top wall: ``−κ ∂T/∂z`` at the top wall nodes (the wall unknowns where
there are, else from one-sided stencils anchored there, through their data; at the corners
from the wall data), integrated by the composite Simpson rule.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np
from scipy.spatial import cKDTree

from ..interface.fits import FitSpec, fit_anchors
from ..interface.level import InterfaceNodes, locate_interface, material_of
from ..interface.nodes import Layout, NodeSet
from ..interface.onesided import (Equations, fits_summary, interface_equations, point_equations, sector_refit,
                                  stack_equations, wall_equations)
from ..interface.product import kappa_derivatives, product_rule_equations
from ..interface.slaving import slaved_moments, slaved_points
from ..interface.tangential import tangential_equations
from .exact import WallData
from .options import MaterialPair, SteadyOptions
from .registry import register_solver
from .steady import SteadyResult, solve_system
from .walls import TOP, simpson_weights, square_wall_nodes, wall_ids

__all__ = ["Family", "Assembly", "assemble", "finish", "fitted_rows", "solve_lsq", "solve_mado"]

_NO_INTERFACE = InterfaceNodes(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 1, 2)), np.zeros(0, int), np.zeros(0),
                               np.zeros(0, int))


def _setup(points, material, walls, dx, moments, interface):
    """The parts of the node set: level values, materials, wall nodes, interface nodes
    (``one-sided`` only) and the fields they carry."""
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
    dz = np.empty(len(ids))
    if nodes.layout.n_wall:                            # the wall unknowns (outward normal +z)
        dz[~corner] = U[nodes.layout.wall_start + nodes.wall_unknowns()[inner]]
    else:
        anchors = len(nodes.points) + len(nodes.iface) + inner
        fits = fit_anchors(nodes, anchors, w.material[inner], spec.radius * spec.one_sided, ["fy"], spec,
                           see_all=see_all)
        dz[~corner] = fits.rows["fy"] @ U + fits.const["fy"]
    dz[corner] = w.gradient[ids[corner], 1]
    kap = np.asarray(nodes.kappa)[w.material[ids]]
    return float(np.sum(simpson_weights(len(ids) - 1) * (-kap * dz)))


@dataclass(frozen=True)
class Family:
    """A least-squares family: its name, its moments, how the rows of its free points are
    made (``rows(nodes, spec, ids, radius, interface) → Equations``; None: the fitted rows,
    :func:`fitted_rows`), and whether, with the ``one-sided`` treatment, its wall nodes carry
    their normal derivative as an unknown and its interface and wall stencils are fitted
    with a constant Laplacian (``steady_nodes``, module docstring)."""

    name: str
    moments: tuple[str, ...]
    rows: Callable | None = None
    steady_nodes: bool = False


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
    heat): ``A`` on the unknowns ``cols`` of ``nodes.layout``, equations ``eq``; ``spec``
    the fits of the points, ``node_order`` the order of the interface stencils."""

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
    node_order: int


def _node_set(family: Family, points, material: MaterialPair, walls: WallData, dx: float, interface: str,
              options: SteadyOptions) -> tuple[NodeSet, np.ndarray]:
    """The node set of the problem and the level values at the points."""
    phi, mat, wn, iface, fields = _setup(points, material, walls, dx, family.moments, interface)
    hidden = np.zeros(len(points), bool)
    if interface == "one-sided":
        hidden[slaved_points(phi, dx, options.slave_band)] = True
    n_wall = int(np.count_nonzero(~wn.known_normal)) if family.steady_nodes and interface == "one-sided" else 0
    lay = Layout(len(points), tuple(family.moments), len(iface), fields, n_wall)
    return NodeSet(points, mat, iface, wn, material.kappa, lay, hidden), phi


def _node_equations(family: Family, nodes: NodeSet, spec: FitSpec, dx: float) -> list[Equations]:
    """The equations of the interface nodes (and of the wall nodes that carry unknowns)."""
    steady = family.steady_nodes
    parts = [interface_equations(nodes, spec, constant_laplacian=steady), tangential_equations(nodes, dx)]
    if nodes.layout.n_wall:
        parts.append(wall_equations(nodes, spec, constant_laplacian=steady))
    return parts


def assemble(family: Family, points, material: MaterialPair, walls: WallData, dx: float, interface: str,
             options: SteadyOptions) -> Assembly:
    """Assemble the steady system of a least-squares family (module docstring); ``options``
    complete (the method's defaults filled in)."""
    t0 = time.perf_counter()
    nodes, phi = _node_set(family, points, material, walls, dx, interface, options)
    lay, iface, hidden = nodes.layout, nodes.iface, nodes.hidden
    spec = FitSpec(order=options.order, radius=options.support * options.h * dx, one_sided=options.one_sided,
                   weight=options.weight, cond_max=options.cond_max)
    node_spec = replace(spec, order=options.node_order)
    rows = family.rows or fitted_rows
    free = np.flatnonzero(~hidden)
    radius = np.full(len(points), spec.radius)
    pe = rows(nodes, spec, free, radius, interface)
    report = {"n_refit": 0, "rounds": 0, "n_left": 0}
    if interface == "one-sided":
        if options.sector and lay.n_iface:
            d, _ = cKDTree(iface.points).query(points[free])
            pe, report = sector_refit(nodes, spec, pe, free, radius, free[d > spec.radius * spec.one_sided])
        eq = stack_equations([pe] + _node_equations(family, nodes, node_spec, dx))
        cols = np.concatenate([lay.points_of(free), np.arange(lay.iface_start, lay.size)])
    else:
        eq, cols = pe, np.arange(lay.size)
    return Assembly(family, interface, nodes, spec, eq, eq.A[:, cols].tocsr(), cols, np.flatnonzero(hidden), report,
                    time.perf_counter() - t0, options.node_order)


def finish(asm: Assembly, options: SteadyOptions) -> SteadyResult:
    """Solve an assembled system, evaluate the slaved points and the top-wall heat."""
    nodes, lay = asm.nodes, asm.nodes.layout
    Uc, info = solve_system(asm.A, -asm.eq.c, conditioning=options.conditioning)
    t1 = time.perf_counter()
    U = np.zeros(lay.size)
    U[asm.cols] = Uc
    if len(asm.slaved):
        R, r = slaved_moments(nodes, asm.eq.fits["interface"], asm.slaved, asm.node_order)
        U[lay.points_of(asm.slaved)] = R @ U + r
    heat = _top_heat(nodes, asm.spec, U, see_all=asm.interface == "none")
    diag = {"n_unknowns": asm.A.shape[0], "n_interface": lay.n_iface, "n_slaved": len(asm.slaved),
            "n_wall_unknowns": lay.n_wall, "cond1": info.get("cond1", np.nan), "n_sector_refit": asm.report["n_refit"],
            "n_sector_left": asm.report["n_left"], **fits_summary(asm.eq.fits)}
    timings = {"build": asm.build, "solve": info["solve"], "post": time.perf_counter() - t1}
    n_dyn = len(lay.moments) * (lay.n_points - len(asm.slaved))
    N = lay.n_points
    return SteadyResult(asm.family.name, asm.interface, nodes.points, U[:N].copy(), heat, asm.A, -asm.eq.c, n_dyn,
                        timings, diag)


@register_solver("lsq", ("one-sided", "none"), order=4, node_order=4, h=0.85, support=3.0, one_sided=1.25,
                 slave_band=0.3)
def solve_lsq(points, material: MaterialPair, walls: WallData, dx: float, interface: str,
              options: SteadyOptions) -> SteadyResult:
    """Value least squares (LSQ-FD, eqs 7-14) with its interface treatment."""
    return finish(assemble(Family("lsq", ("f",)), points, material, walls, dx, interface, options), options)


@register_solver("mado", ("one-sided", "none"), order=5, node_order=6, h=0.7, support=3.0, one_sided=1.25,
                 slave_band=0.3)
def solve_mado(points, material: MaterialPair, walls: WallData, dx: float, interface: str,
               options: SteadyOptions) -> SteadyResult:
    """Value+gradient least squares (MADO, eqs 21-33) with its interface treatment."""
    return finish(assemble(Family("mado", ("f", "fx", "fy"), steady_nodes=True), points, material, walls, dx, interface,
                           options), options)
