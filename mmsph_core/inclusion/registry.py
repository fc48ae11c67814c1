"""The steady solvers by method, each with the interface treatments it can do.

A solver registers itself with :func:`register_solver` (name, treatments, whether it needs
the lattice, its default options); :func:`solve_inclusion` checks the request and calls it.
Every solver has the signature ``solver(points, material, walls, dx, interface, options)``
and returns a :class:`~mmsph_core.inclusion.steady.SteadyResult`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..methods.lattice import GridSettings, lattice_size
from ..neighbors import check_points
from .exact import WallData
from .options import MaterialPair, SteadyOptions
from .steady import SteadyResult

__all__ = ["SolverEntry", "SOLVERS", "register_solver", "solve_inclusion", "treatments"]


@dataclass(frozen=True)
class SolverEntry:
    """A registered steady solver: its treatments (the first is the default), whether it
    runs on the cell-centred lattice only, and its default options."""

    name: str
    function: Callable
    treatments: tuple[str, ...]
    lattice: bool
    defaults: dict


SOLVERS: dict[str, SolverEntry] = {}


def register_solver(name: str, treatments: tuple[str, ...], *, lattice: bool = False, **defaults):
    """Decorator: register ``function`` as the steady solver of method ``name``."""
    def wrap(function):
        """Record ``function`` under ``name``."""
        SOLVERS[name] = SolverEntry(name, function, tuple(treatments), lattice, dict(defaults))
        return function
    return wrap


def treatments(method: str) -> tuple[str, ...]:
    """The interface treatments ``method`` can do (the first is its default)."""
    return _entry(method).treatments


def _entry(method: str) -> SolverEntry:
    try:
        return SOLVERS[method]
    except KeyError:
        raise ValueError(f"no steady solver for method {method!r}; allowed: {', '.join(SOLVERS)}") from None


def _check_lattice(points: np.ndarray, dx: float, method: str) -> None:
    """The lattice methods' own check (:func:`~mmsph_core.methods.lattice.lattice_size`),
    with the lattice that ``dx`` names."""
    n = int(round(1.0 / dx))
    if abs(n * dx - 1.0) > 1e-9:
        raise ValueError(f"{method} runs on the cell-centred lattice with dx = 1/n; dx = {dx} is not 1/n")
    lattice_size(points, GridSettings(n=n), method)


def solve_inclusion(method: str, points, material: MaterialPair, walls: WallData, dx: float, *,
                    interface: str | None = None, options: SteadyOptions = SteadyOptions()) -> SteadyResult:
    """Solve ``∇·(κ∇T) = 0`` in the unit square with Dirichlet walls by ``method``.

    Parameters
    ----------
    method : a registered solver (:data:`SOLVERS`: fd, ido, lsq, mado, sph)
    points : (N, 2) the points (the cell-centred lattice for the grid methods)
    material : the two conductivities and the level function
    walls : the Dirichlet data (value and gradient on the walls)
    dx : the point spacing (``1/n``)
    interface : the treatment (:func:`treatments`); None: the method's default
    options : :class:`SteadyOptions`

    Raises
    ------
    ValueError
        an unknown method, a treatment the method cannot do, points that are not the
        lattice a grid method needs, bad options.
    """
    entry = _entry(method)
    chosen = entry.treatments[0] if interface is None else interface
    if chosen not in entry.treatments:
        raise ValueError(f"{method} cannot do the interface treatment {chosen!r}; it can do: "
                         f"{', '.join(entry.treatments)}")
    if not isinstance(material, MaterialPair):
        raise ValueError(f"material must be a MaterialPair(level, kappa), got {type(material).__name__}")
    if not isinstance(walls, WallData):
        raise ValueError(f"walls must be a WallData(value, gradient), got {type(walls).__name__}")
    if not isinstance(options, SteadyOptions):
        raise ValueError(f"options must be a SteadyOptions(...), got {type(options).__name__}")
    if not (np.isfinite(dx) and 0 < dx <= 0.5):
        raise ValueError(f"dx = {dx!r}: the spacing must be in (0, 0.5]")
    pts = check_points(points, "points")
    if pts.shape[1] != 2:
        raise ValueError(f"the steady solvers are 2-D: points must have shape (N, 2), got {pts.shape}")
    if entry.lattice:
        _check_lattice(pts, dx, method)
    return entry.function(pts, material, walls, float(dx), chosen, options.with_defaults(**entry.defaults))
