"""The inclusion scene's options, in typed parts: the problem (the circle and its
conductivity), the method with its interface treatment and numerical options, the points,
and the spectrum check. Each part declares its options (:func:`pipeline.options.option`)
and turns them into what :mod:`mmsph_core.inclusion` takes; :class:`InclusionCase` reads a
case into its parts once and says why a combination cannot run (a treatment the method
cannot do, noise on a grid method, a circle that leaves the box, options the core refuses).

The numerical options default to the core's: ``order``, ``h``, ``support`` and
``one_sided`` are 0 for "the method's own default" (``None`` in
:class:`~mmsph_core.inclusion.SteadyOptions`), ``interface = "auto"`` is the method's own
treatment (the first of :func:`~mmsph_core.inclusion.treatments`), and the options with a
value in the core (``weight``, ``kernel``, ``markers``, ``cond_max``, ``sector``,
``conditioning``) take their defaults from a default ``SteadyOptions()``, not from a copy.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mmsph_core import jitter, lattice
from mmsph_core.inclusion import SOLVERS, Inclusion, MaterialPair, SteadyOptions, treatments
from mmsph_core.weights import KERNELS, WEIGHTS
from pipeline.options import Part, from_param, option, params_of
from pipeline.params import SHARED
from pipeline.scene import Registered, at_least, between, greater_than

__all__ = ["ProblemOptions", "SolverOptions", "PointOptions", "SpectrumOptions", "InclusionCase", "PARTS", "PARAMS",
           "AUTO", "METHODS_STEADY", "INTERFACES"]

#: the word for "the core chooses per method" (the method's own treatment)
AUTO = "auto"
#: what the core's defaults are, read from the core (never copied)
_CORE = SteadyOptions()


class _Treatments(Registered):
    """The values of ``interface``: ``"auto"`` and every treatment some registered steady
    solver can do, read from :data:`mmsph_core.inclusion.SOLVERS` when asked."""

    def _names(self) -> tuple:
        names = dict.fromkeys(t for entry in self._registry.values() for t in entry.treatments)
        return (AUTO,) + tuple(names)


#: the steady solvers (read from the core's registry when asked)
METHODS_STEADY = Registered(SOLVERS)
INTERFACES = _Treatments(SOLVERS)


def _zero_or_more(lo: float):
    """0 (the method's default), or above ``lo``."""
    def check(v):
        return None if v == 0 or v > lo else f"must be > {lo}, or 0 for the method's own default"

    check.allowed = f"> {lo}, or 0 for the method's own default"  # type: ignore[attr-defined]
    return check


@dataclass(frozen=True)
class ProblemOptions(Part):
    """The circle of conductivity k in the unit box of conductivity 1."""

    conductivity: float = option(10.0, check=greater_than(0), units="1",
                                 doc="k, the conductivity inside the circle (1 outside)")
    radius: float = option(0.25, check=greater_than(0), units="1",
                           doc="a, the circle's radius (the circle must lie inside the box)")
    centre_x: float = option(0.5, check=between(0.0, 1.0, open_lo=True, open_hi=True), units="1",
                             doc="x of the circle's centre")
    centre_z: float = option(0.5, check=between(0.0, 1.0, open_lo=True, open_hi=True), units="1",
                             doc="z of the circle's centre (vertical; the far field is T = 1/2 - (z - centre_z))")

    def inclusion(self) -> Inclusion:
        """The core's :class:`~mmsph_core.inclusion.Inclusion` (``ValueError`` naming what is wrong)."""
        return Inclusion(self.conductivity, self.radius, (self.centre_x, self.centre_z))

    def material(self) -> MaterialPair:
        """k where the circle's level function is negative, 1 elsewhere."""
        inc = self.inclusion()
        return MaterialPair(inc.level, (inc.conductivity, 1.0))


@dataclass(frozen=True)
class SolverOptions(Part):
    """The steady solver, its interface treatment and its numerical options."""

    method: str = from_param(SHARED["method"], default="mado", choices=METHODS_STEADY,
                             doc="steady solver: fd (finite volumes), ido, lsq, mado (least squares), sph")
    interface: str = option(AUTO, choices=INTERFACES,
                            doc="interface treatment: auto = the method's own (fd, sph: harmonic; ido, lsq, mado: "
                                "one-sided), none = untreated (kappa pointwise)")
    order: int = from_param(SHARED["order"], default=0, check=_zero_or_more(0),
                            doc="Taylor order of the least-squares fits (lsq, mado; ido's fitted rows); 0 = the "
                                "method's own")
    h: float = from_param(SHARED["h"], default=0.0, check=_zero_or_more(0),
                          doc="smoothing length in spacings (sph: h dx; least squares: support * h * dx); 0 = the "
                              "method's own")
    support: float = from_param(SHARED["support"], default=0.0, check=_zero_or_more(0),
                                doc="least-squares support radius in units of h dx; 0 = the method's own")
    one_sided: float = option(0.0, check=_zero_or_more(0), units="1",
                              doc="radius factor of the stencils anchored at interface nodes; 0 = the method's own")
    weight: str = from_param(SHARED["weight"], default=_CORE.weight, choices=tuple(WEIGHTS))
    kernel: str = from_param(SHARED["kernel"], default=_CORE.kernel, choices=tuple(KERNELS), doc="SPH kernel")
    markers: int = option(_CORE.markers, check=at_least(1), units="1",
                          doc="marker samples per cell and axis of fd's harmonic conductivity")
    cond_max: float = option(_CORE.cond_max, check=greater_than(1), units="1",
                             doc="largest accepted condition number of a least-squares stencil")
    sector: bool = option(_CORE.sector, doc="refit the stencils far from the interface whose own block leaves the "
                                            "left sector (one-sided treatment)")
    conditioning: bool = option(_CORE.conditioning,
                                doc="estimate the 1-norm condition number cond1 of the assembled matrix (about one "
                                    "more solve; false: cond1 is NaN)")

    @property
    def treatment(self) -> str:
        """The treatment the case runs: ``interface``, or for ``auto`` the method's own."""
        return treatments(self.method)[0] if self.interface == AUTO else self.interface

    @property
    def lattice(self) -> bool:
        """Whether the method runs on the cell-centred lattice only (fd, ido)."""
        return SOLVERS[self.method].lattice

    def steady_options(self) -> SteadyOptions:
        """The core's options; a 0 stays ``None`` (the method's own default)."""
        given = {k: (getattr(self, k) or None) for k in ("order", "h", "support", "one_sided")}
        return SteadyOptions(**given, weight=self.weight, cond_max=self.cond_max, markers=self.markers,
                             kernel=self.kernel, sector=self.sector, conditioning=self.conditioning)

    def problem(self) -> str | None:
        can = treatments(self.method)
        if self.interface != AUTO and self.interface not in can:
            return (f"method {self.method!r} cannot do the interface treatment {self.interface!r}; it can do: "
                    f"{', '.join(can)} (interface = \"auto\" is its own, {can[0]})")
        try:
            self.steady_options()
        except ValueError as e:
            return str(e)
        return None


@dataclass(frozen=True)
class PointOptions(Part):
    """The points: the cell-centred lattice of n per side, jittered for the meshfree methods."""

    n: int = from_param(SHARED["n"], default=32, check=at_least(4),
                        doc="points per side: the n x n cell-centred lattice, spacing dx = 1/n")
    noise: float = from_param(SHARED["noise"], default=0.0,
                              doc="jitter of the meshfree methods' points as a fraction of dx (the grid methods fd "
                                  "and ido need 0)")
    seed: int = from_param(SHARED["seed"])

    def points(self) -> np.ndarray:
        """The lattice of n² points, jittered by ``noise`` (seed ``seed``; reflected at the walls)."""
        pts = lattice(self.n, 2)
        if self.noise > 0:
            pts = jitter(pts, self.noise, 1.0 / self.n, np.random.default_rng(self.seed))
        return pts


@dataclass(frozen=True)
class SpectrumOptions(Part):
    """Whether to check the steady operator's spectrum (dense eigenvalues)."""

    spectrum: bool = option(True, doc="compute the largest real part of the eigenvalues of the dynamic operator "
                                      "(dense; up to spectrum_limit unknowns)")
    spectrum_limit: int = option(1500, check=at_least(0), units="1",
                                 doc="skip the spectrum above this many dynamic unknowns (0: no limit; dense "
                                     "eigenvalues of 3000 unknowns take about 20 s)")

    def how(self, n_dynamic: int) -> str:
        """``"dense"``, ``"off"`` or ``"skipped: ..."``: the case attribute ``spectrum``."""
        if not self.spectrum:
            return "off"
        if 0 < self.spectrum_limit < n_dynamic:
            return f"skipped: {n_dynamic} dynamic unknowns > spectrum_limit = {self.spectrum_limit}"
        return "dense"


PARTS = (ProblemOptions, SolverOptions, PointOptions, SpectrumOptions)
#: the scene's parameters, in the order of help and errors
PARAMS = params_of(*PARTS, order=(
    "method", "interface", "n", "conductivity", "radius", "centre_x", "centre_z", "noise", "seed", "order", "h",
    "support", "one_sided", "weight", "kernel", "markers", "cond_max", "sector", "conditioning", "spectrum",
    "spectrum_limit"))


@dataclass(frozen=True)
class InclusionCase:
    """A case of the inclusion scene as typed parts."""

    problem_options: ProblemOptions
    method: SolverOptions
    cloud: PointOptions
    spectrum: SpectrumOptions

    @classmethod
    def of(cls, case) -> "InclusionCase":
        return cls(*(part.of(case) for part in PARTS))

    def problem(self) -> str | None:
        """Why the case cannot run, or None: the method's treatment and options, noise on a
        grid method, the circle (what the core's :class:`~mmsph_core.inclusion.Inclusion` refuses)."""
        why = self.method.problem()
        if why:
            return why
        if self.method.lattice and self.cloud.noise > 0:
            meshfree = [name for name, entry in SOLVERS.items() if not entry.lattice]
            return (f"method {self.method.method!r} runs on the cell-centred lattice: it cannot take noise = "
                    f"{self.cloud.noise:g} (give noise = 0, or a meshfree method: {', '.join(meshfree)})")
        try:
            self.problem_options.inclusion()
        except ValueError as e:
            return str(e)
        return None
