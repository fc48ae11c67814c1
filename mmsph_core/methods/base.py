"""A method of the paper's Table 1 as an object, and the registry of methods.

A :class:`Method` knows what the method *is*: its data (the moments it carries: ``f``, or
``f`` and ``∇f``, or the IDO moments ``f, f_x, f_y, f_xy``), whether it needs the regular
lattice, in which dimensions it exists, which targets it can give and why not
(:meth:`Method.why_not`), its expected order of accuracy, and how to build its operators
(:meth:`Method.build` → :class:`~mmsph_core.operator.Operator`) from the settings of its
family (:attr:`Method.settings_type`: least squares, kernel sums, the lattice each have
their own). Everything that used to be an ``if method == ...`` chain is a lookup here;
scenes take their choices from :data:`METHODS`, and tests parametrize over it, so a new
method is one module (its class, and its settings if no family's fit) and one
:func:`register_method` line.

===========  ========================  ======================  ==================================
name         Table 1 cell              data (moments)          operator
===========  ========================  ======================  ==================================
``fd``       A-a (grid)                f                       finite differences, eqs 4-6
``ido``      A-b (grid)                f, ∇f (2-D: + f_xy)     IDO, eqs 17-20
``lsq``      B-a / C-a                 f                       least squares, eqs 7-14
``mado``     B-b / C-b                 f, ∇f                   multi-moment least squares, 21-33
``sph``      (baseline)                f                       classic SPH, eqs 34-36
===========  ========================  ======================  ==================================

(The columns B and C differ only in whether the points move; that is the convection
scene's ``moving`` parameter, not a different operator.) The families are in
:mod:`.least_squares`, :mod:`.kernel_sums` and :mod:`.lattice`; peers for benchmarks
register themselves the same way (``pipeline.peers`` registers ``pycompadre``).
"""
from __future__ import annotations

import difflib
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import scipy.sparse as sp

from ..basis import parse_target
from ..operator import Operator

__all__ = ["Method", "METHODS", "PAPER_H", "AXES", "register_method", "get_method", "canonical_target",
           "diffusion_target"]

AXES = "xyz"
#: the paper's smoothing length (in particle spacings): h = 1.3 of its Fig. 1a
PAPER_H = 1.3


def canonical_target(name: str, dim: int) -> frozenset:
    """The derivative combination a target name stands for (``fxy`` and ``fyx`` are one)."""
    return frozenset(parse_target(name, dim).items())


def _moment_name(alpha) -> str:
    return "f" + "".join(AXES[k] * int(a) for k, a in enumerate(alpha))


def diffusion_target(moment: str, dim: int) -> str:
    """The target that gives ``∂/∂t`` of a moment under pure diffusion ``∂f/∂t = ∇²f``: the
    Laplacian differentiated like the moment (``f → lap``, ``fx → lap_x``, ``fxy → lap_xy``)."""
    ((alpha, _),) = parse_target(moment, dim).items()
    letters = "".join(AXES[k] * int(a) for k, a in enumerate(alpha))
    return "lap" if not letters else f"lap_{letters}"


@dataclass(frozen=True)
class Method:
    """One method (see the module docstring). Subclasses implement :meth:`_why_not` (what
    the method cannot give beyond its dimensions and minimal order), :meth:`_build` and,
    where it has one, :meth:`expected_order`.

    Attributes:
        name: registry key (the ``method`` of a spec).
        title: what it is, in words.
        table_cell: its place in the paper's Table 1.
        dims: space dimensions it exists in.
        lattice: it runs on the regular lattice only (noise is not applied to its points).
        walls: it can take mirror walls (:class:`~mmsph_core.walls.Mirror`).
        consistent: exact on polynomials up to its order (classic SPH is not).
        uses_neighbors: it fits on neighbour lists (a scene may share one search between
            the methods of a cloud: ``LeastSquaresSettings.neighborhood``).
        min_order: smallest Taylor order it accepts.
        data: what its moments are, in words.
        lattice_h: the smoothing length (in particle spacings) it runs at by default on
            clouds that stay on or near their lattice (fixed, or reset onto it), chosen by
            measurement in the convection scene (table ``support_h``); clouds that leave
            the lattice use the paper's 1.3 (:data:`PAPER_H`).
        lagrangian_h: the smoothing length it runs at by default on purely Lagrangian clouds
            whose stencils get the sector test (:mod:`mmsph_core.stabilise`).
        step_cost: rough seconds per particle and implicit time step in the convection
            scene (measured on the long runs, n = 32), for ordering and cost estimates.
    """

    name: str
    title: str
    table_cell: str
    dims: tuple[int, ...] = (1, 2, 3)
    lattice: bool = False
    walls: bool = True
    consistent: bool = True
    uses_neighbors: bool = False
    min_order: int = 0
    data: str = "values"
    lattice_h: float = 1.3
    lagrangian_h: float = 1.3
    step_cost: float = 4e-6
    #: the type of the settings the method builds from (each family has its own)
    settings_type: ClassVar[type] = object

    def settings(self, **values) -> Any:
        """The method's settings (an instance of :attr:`settings_type`) with ``values``."""
        return self.settings_type(**values)

    # ---------------------------------------------------------------- data
    def moments(self, dim: int) -> tuple[str, ...]:
        """Names of the moments the method carries, in the order of its stacked input."""
        return ("f",)

    def n_moments(self, dim: int) -> int:
        return len(self.moments(dim))

    def diffusion_targets(self, dim: int) -> tuple[str, ...]:
        """The targets giving ``d/dt`` of every moment under ``∂f/∂t = ∇²f``, in moment
        order (so that ``op.block(...)`` is the square diffusion operator)."""
        return tuple(diffusion_target(m, dim) for m in self.moments(dim))

    # ---------------------------------------------------------------- what it can give
    def why_not(self, target: str, dim: int, order: int) -> str | None:
        """Why the method cannot give ``target`` in ``dim``-D at Taylor order ``order``
        (None if it can). Unknown target names and dimensions get the same kind of answer."""
        if dim not in self.dims:
            return f"{self.name} exists in {'-D, '.join(map(str, self.dims))}-D only"
        if order < self.min_order:
            return f"{self.name} needs order >= {self.min_order}"
        try:
            key = canonical_target(target, dim)
        except ValueError as e:
            return str(e)
        if key in {canonical_target(m, dim) for m in self.moments(dim)}:
            return None  # the method carries it: a moment is its own data
        return self._why_not(target, key, dim, order)

    def _why_not(self, target: str, key: frozenset, dim: int, order: int) -> str | None:
        return None

    def expected_order(self, target: str, dim: int, order: int) -> float | None:
        """Theoretical convergence order of ``target`` in the spacing (None if unknown)."""
        return None

    def unavailable(self) -> str | None:
        """Why this machine cannot run the method (an optional package missing), or None."""
        return None

    def settings_problem(self, settings) -> str | None:
        """Why the method cannot build with these settings (e.g. a weight it does not
        have), or None."""
        return None

    # ---------------------------------------------------------------- building
    def warm_up(self, dim: int, order: int) -> float:
        """Compile or load whatever the method's builds use before anything is timed;
        returns the seconds it took (0 when there is nothing to do or it was done)."""
        return 0.0

    def build(self, points: np.ndarray, targets, settings=None) -> Operator:
        """Operators of ``targets`` (names, or one name) on ``points`` from ``settings`` (an
        instance of :attr:`settings_type`; None: its defaults). A target the method cannot
        give raises ``ValueError`` with :meth:`why_not`'s reason; targets that are moments
        of the method are exact selections of its data."""
        settings = self.settings() if settings is None else settings
        if not isinstance(settings, self.settings_type):
            raise ValueError(f"{self.name} builds from {self.settings_type.__name__}(...) "
                             f"(get_method({self.name!r}).settings(...)), got {type(settings).__name__}")
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2:
            raise ValueError(f"points must have shape (N, d), got {pts.shape}")
        dim = pts.shape[1]
        targets = list(dict.fromkeys((targets,) if isinstance(targets, str) else targets))
        if not targets:
            raise ValueError("no targets requested")
        for t in targets:
            why = self.why_not(t, dim, settings.order)  # every settings type has an order
            if why:
                raise ValueError(f"{self.name} cannot give {t!r}: {why}")
        moments = {canonical_target(m, dim): k for k, m in enumerate(self.moments(dim))}
        own = [t for t in targets if canonical_target(t, dim) not in moments or self._builds_moments]
        op = self._build(pts, own, settings) if own else None
        n_mom = self.n_moments(dim)
        N = len(pts)
        matrices, offsets = (dict(op.matrices), dict(op.offsets)) if op is not None else ({}, {})
        for t in targets:
            k = moments.get(canonical_target(t, dim))
            if t not in matrices and k is not None:
                sel = sp.hstack([sp.identity(N, format="csr") if j == k else sp.csr_matrix((N, N))
                                 for j in range(n_mom)], format="csr")
                matrices[t], offsets[t] = sel, np.zeros(N)
        ordered = {t: matrices[t] for t in targets}
        return Operator(method=self.name, dim=dim, n_moments=n_mom, matrices=ordered,
                        offsets={t: offsets[t] for t in targets},
                        diagnostics=op.diagnostics if op is not None else None,
                        timings=dict(op.timings) if op is not None else {"neighbors": 0.0, "weights": 0.0})

    #: whether :meth:`_build` itself handles targets that are moments (least squares do)
    _builds_moments = False

    def _build(self, points: np.ndarray, targets: list[str], settings) -> Operator:
        raise NotImplementedError


# ----------------------------------------------------------------------------- registry
METHODS: dict[str, Method] = {}
"""Registered methods by name, in registration order (the Table 1 order)."""


def register_method(method: Method) -> Method:
    """Add ``method`` to :data:`METHODS` (re-registering the same name replaces it only
    if it is the same kind of method)."""
    old = METHODS.get(method.name)
    if old is not None and type(old) is not type(method):
        raise ValueError(f"method {method.name!r} is already registered as a {type(old).__name__}")
    METHODS[method.name] = method
    return method


#: the paper's Table 1 names that are not methods here: (the name with case, '-', '_' and
#: spaces ignored, a regular expression; what it is in the library)
TABLE1_NAMES: tuple[tuple[str, str], ...] = (
    (r"idosph", "IDO-SPH is get_method('mado') on moving points (in the convection scene: method = \"mado\" "
                "with moving = true)"),
    (r"lsqsph", "LSQ-SPH is get_method('lsq') on moving points (in the convection scene: method = \"lsq\" "
                "with moving = true)"),
    (r"lsqfd", "LSQ-FD is get_method('lsq') on fixed points"),
    (r"(lsq|leastsquares)ido", "MADO, the least-squares IDO, is get_method('mado') on fixed points"),
    (r"(classic|naive)sph", "classic SPH is get_method('sph')"),
)


def get_method(name: str) -> Method:
    """The registered method ``name``; ``KeyError`` with what a Table-1 name is here
    (:data:`TABLE1_NAMES`) or a did-you-mean otherwise."""
    try:
        return METHODS[name]
    except KeyError:
        import re

        norm = re.sub(r"[\s_\-]", "", str(name)).lower()
        paper = next((text for pattern, text in TABLE1_NAMES if re.fullmatch(pattern, norm)), None)
        if paper is not None:
            hint = f": {paper}."
        else:
            close = difflib.get_close_matches(name, list(METHODS), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
        raise KeyError(f"unknown method {name!r}{hint} registered: {', '.join(METHODS)}") from None


