"""The methods of the paper's Table 1 as registered objects.

A :class:`Method` knows what the method *is*: its data (the moments it carries: ``f``, or
``f`` and ``∇f``, or the IDO moments ``f, f_x, f_y, f_xy``), whether it needs the regular
lattice, in which dimensions it exists, which targets it can give and why not
(:meth:`Method.why_not`), its expected order of accuracy, and how to build its operators
(:meth:`Method.build` → :class:`~mmsph_core.operator.Operator`). Everything that used to
be an ``if method == ...`` chain is a lookup here; scenes take their choices from
:data:`METHODS`, and tests parametrize over it, so a new method is covered by adding it.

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
scene's ``moving`` parameter, not a different operator.) Peers for benchmarks register
themselves the same way (``pipeline.peers`` registers ``pycompadre``).
"""
from __future__ import annotations

import difflib
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .basis import parse_target
from .operator import Operator
from .settings import BuildSettings

__all__ = ["BuildSettings", "Method", "METHODS", "PAPER_H", "register_method", "get_method", "canonical_target",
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
            the methods of a cloud: ``BuildSettings.neighborhood``).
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

    def settings_problem(self, settings: "BuildSettings") -> str | None:
        """Why the method cannot build with these settings (e.g. a weight it does not
        have), or None."""
        return None

    # ---------------------------------------------------------------- building
    def warm_up(self, dim: int, order: int) -> float:
        """Compile or load whatever the method's builds use before anything is timed;
        returns the seconds it took (0 when there is nothing to do or it was done)."""
        return 0.0

    def build(self, points: np.ndarray, targets, settings: BuildSettings = BuildSettings()) -> Operator:
        """Operators of ``targets`` (names, or one name) on ``points`` (a target the method cannot give raises
        ``ValueError`` with :meth:`why_not`'s reason). Targets that are moments of the
        method are exact selections of its data."""
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2:
            raise ValueError(f"points must have shape (N, d), got {pts.shape}")
        dim = pts.shape[1]
        targets = list(dict.fromkeys((targets,) if isinstance(targets, str) else targets))
        if not targets:
            raise ValueError("no targets requested")
        for t in targets:
            why = self.why_not(t, dim, settings.order)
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

    def _build(self, points: np.ndarray, targets: list[str], settings: BuildSettings) -> Operator:
        raise NotImplementedError


# ----------------------------------------------------------------------------- least squares
@dataclass(frozen=True)
class LeastSquares(Method):
    """Weighted least squares on the points (``fit``): value sampling (``lsq``) or value
    and gradient sampling (``mado``)."""

    sampling: str = "value"
    uses_neighbors: bool = True
    _builds_moments = True

    def moments(self, dim):
        if self.sampling == "value":
            return ("f",)
        return ("f",) + tuple("f" + AXES[k] for k in range(dim))

    def _why_not(self, target, key, dim, order):
        deg = max(sum(a) for a, _ in key)
        if deg > order:
            return f"{self.name} of order {order} gives derivatives up to order {order}; {target} needs {deg}"
        return None

    def expected_order(self, target, dim, order):
        try:
            deg = max(sum(a) for a in parse_target(target, dim))
        except ValueError:
            return None
        return float(order + 1 - deg)

    def warm_up(self, dim, order):
        from .lsq import compile_kernels

        return compile_kernels()

    def _build(self, points, targets, s):
        from .lsq import fit

        if s.neighbors is None:
            raise ValueError(f"{self.name} needs neighbours: BuildSettings(neighbors=Radius(re) or Nearest(k))")
        return fit(points, targets, s.order, self.sampling, neighbors=s.neighbors, weight=s.weight,
                   boundary=s.boundary, fallback=s.fallback, options=s.options, method=self.name, only=s.only)


# ----------------------------------------------------------------------------- classic SPH
@dataclass(frozen=True)
class ClassicSPH(Method):
    """Classic SPH sums (eqs 34-36): values, first derivatives and the Brookshaw Laplacian.
    Its ``f`` is the kernel interpolant of eq 34, not the data itself."""

    uses_neighbors: bool = False
    _builds_moments = True

    def _why_not(self, target, key, dim, order):
        allowed = ("f",) + tuple("f" + AXES[k] for k in range(dim)) + ("lap",)
        if key not in {canonical_target(t, dim) for t in allowed}:
            return f"classic SPH gives only {', '.join(allowed)}"
        return None

    def _build(self, points, targets, s):
        from .sph import sph_operators

        if s.h is None:
            raise ValueError("classic SPH needs the smoothing length h")
        dim = points.shape[1]
        box, parity = (s.boundary.box, s.boundary.parity) if s.boundary is not None else (None, None)
        # the sums are built by name; a target spelled otherwise (``fxx`` is ``lap`` in 1-D) maps to it
        names = {canonical_target(t, dim): t for t in ("f",) + tuple("f" + AXES[k] for k in range(dim)) + ("lap",)}
        own = {t: names[canonical_target(t, dim)] for t in targets}
        op = sph_operators(points, sorted(set(own.values())), h=s.h, kernel=s.kernel, box=box, parity=parity)
        op.matrices = {t: op.matrices[own[t]] for t in targets}
        op.offsets = {t: op.offsets[own[t]] for t in targets}
        return op


# ----------------------------------------------------------------------------- grid methods
def _lattice_n(points: np.ndarray, s: BuildSettings, name: str) -> int:
    """The lattice size n of ``points``, which must be the cell-centred lattice of the unit
    box in its order (:func:`~mmsph_core.points.lattice`): a grid method's operators are
    that lattice's, whatever points they are given."""
    from .points import lattice

    dim = points.shape[1]
    n = s.n if s.n is not None else int(round(len(points) ** (1.0 / dim)))
    if n ** dim != len(points):
        raise ValueError(f"{name} runs on the regular lattice of n^dim nodes; got {len(points)} points")
    own = lattice(n, dim)
    off = np.abs(points - own).max(axis=1) > 1e-9 / n
    if off.any():
        k = int(np.flatnonzero(off)[0])
        raise ValueError(
            f"{name} runs on the cell-centred lattice of the unit box, x_i = (i + 1/2)/n in C order "
            f"(mmsph_core.lattice({n}, {dim})), and its operators are that lattice's; these {len(points)} "
            f"points are not it ({int(off.sum())} differ): point {k} is at {tuple(float(v) for v in points[k])}, "
            f"the lattice's is at {tuple(float(v) for v in own[k])}. Scattered points take a least-squares "
            "method ('lsq', 'mado') or classic SPH ('sph').")
    return n


@dataclass(frozen=True)
class FiniteDifferences(Method):
    """Central finite differences on the cell-centred lattice (eqs 4-6), order 2 or 4;
    one-sided closures of the same order at the walls, or mirror ghost nodes."""

    lattice: bool = True

    def _why_not(self, target, key, dim, order):
        if target != "lap" and not (target.startswith("f") and len(target) >= 2
                                    and all(c in AXES[:dim] for c in target[1:])):
            return "fd gives 'lap' and single derivatives ('fx', 'fxy', ...)"
        return None

    @staticmethod
    def stencil_order(order: int, fd_order: int | None = None) -> int:
        return fd_order if fd_order is not None else (4 if order >= 4 else 2)

    def expected_order(self, target, dim, order):
        return float(self.stencil_order(order))

    def _build(self, points, targets, s):
        import time

        from .grid import fd_operators

        t0 = time.perf_counter()
        n = _lattice_n(points, s, self.name)
        parity = s.boundary.parity.rules if s.boundary is not None else None
        ops = fd_operators(n, points.shape[1], targets, order=self.stencil_order(s.order, s.fd_order),
                           closure="mirror" if s.boundary is not None else "one-sided", parity=parity)
        return Operator(self.name, points.shape[1], 1, {t: A for t, (A, c) in ops.items()},
                        {t: c for t, (A, c) in ops.items()},
                        timings={"neighbors": 0.0, "weights": time.perf_counter() - t0})


@dataclass(frozen=True)
class IDO(Method):
    """IDO on the cell-centred lattice (eqs 17-20; Aoki 1997 in 2-D): the quintic Hermite
    scheme, 4th order, carrying f and its gradient (2-D: also f_xy)."""

    lattice: bool = True
    dims: tuple[int, ...] = (1, 2)

    def moments(self, dim):
        return ("f", "fx") if dim == 1 else ("f", "fx", "fy", "fxy")

    def _why_not(self, target, key, dim, order):
        from .grid import IDO_TARGETS

        names = IDO_TARGETS[dim]
        if key not in {canonical_target(t, dim) for t in names}:
            return f"ido in {dim}-D gives only {', '.join(self.moments(dim) + tuple(names))}"
        return None

    def expected_order(self, target, dim, order):
        return 4.0

    def _build(self, points, targets, s):
        import time

        from .grid import IDO_TARGETS, ido_operators

        t0 = time.perf_counter()
        dim = points.shape[1]
        n = _lattice_n(points, s, self.name)
        by_key = {canonical_target(t, dim): t for t in IDO_TARGETS[dim]}
        names = {t: by_key[canonical_target(t, dim)] for t in targets}
        parity = s.boundary.parity.rules if s.boundary is not None else None
        ops = ido_operators(n, dim, sorted(set(names.values())),
                            closure="mirror" if s.boundary is not None else "one-sided", parity=parity)
        return Operator(self.name, dim, self.n_moments(dim), {t: ops[names[t]][0] for t in targets},
                        {t: ops[names[t]][1] for t in targets},
                        timings={"neighbors": 0.0, "weights": time.perf_counter() - t0})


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


for _m in (
    FiniteDifferences("fd", "finite differences", "A-a: regular grid, values", step_cost=1e-7),
    IDO("ido", "IDO (interpolated differential operator)", "A-b: regular grid, values and gradients",
        step_cost=1e-6),
    LeastSquares("lsq", "least squares (LSQ-FD, LSQ-SPH)", "B-a / C-a: least squares, values",
                 min_order=1, sampling="value", step_cost=2e-6),
    # mado's small support: U = 100, t = 0.3, order 5 (table support_h): reset IDO-SPH has
    # err_T 3.2e-3 / 2.7e-4 at n = 16 / 32 with h = 0.7 against 8.0e-3 / 2.1e-3 at 1.3, in
    # 0.45 of the time; 0.6 blew up from a jittered start, so 0.7 keeps a margin. Purely
    # Lagrangian with the sector test, reversing flow P = 0.04, err_T at t = P: 9.2e-3 /
    # 3.4e-4 at n = 16 / 32 with h = 1.0 against 2.7e-2 / 8.6e-4 at 1.3, in a quarter of the
    # time at n = 32 (h = 0.85: 3.6e-3 / 2.4e-4, at 4 times the time of 1.0)
    LeastSquares("mado", "multi-moment least squares (MADO, IDO-SPH)",
                 "B-b / C-b: least squares, values and gradients", min_order=2, sampling="value+gradient",
                 data="values and gradients", lattice_h=0.7, lagrangian_h=1.0, step_cost=4e-6),
    ClassicSPH("sph", "classic SPH", "baseline: kernel sums", consistent=False, step_cost=1e-6),
):
    register_method(_m)
