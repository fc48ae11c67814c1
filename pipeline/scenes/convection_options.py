"""The convection scene's options, in typed parts: each part declares the options it uses
(:func:`pipeline.options.option`, one default each) and turns them into what the core
needs. :class:`ConvectionCase` reads a case into its parts once and makes the decisions
that join them (purely Lagrangian or not, the smoothing length a case runs at, the
interval its steps divide)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mmsph_core.convection import Flow, Material, convection_methods, initial_points
from mmsph_core.convection.jump import one_sided_jump
from mmsph_core.convection.markers import marker_in_cell
from mmsph_core.convection.particles import pairwise_conductivity
from mmsph_core.convection.materials import FIELDS, MATERIALS
from mmsph_core.convection.regularise import REGULARISATIONS, SHIFT_CORRECTIONS, SHIFT_LAWS, Reset, Shift
from mmsph_core.integrators import EMBEDDED, INTEGRATORS, Integrator
from mmsph_core.linsolve import SOLVERS, SolverTraits, make_solver
from mmsph_core.methods import PAPER_H, Method, get_method
from mmsph_core.stabilise import applies as stabilise_applies
from pipeline.options import Part, from_param, option, params_of
from pipeline.params import SHARED, Resolution
from pipeline.scene import at_least, between, greater_than

__all__ = ["MethodOptions", "CloudOptions", "FlowOptions", "MaterialOptions", "RegulariseOptions", "StepOptions",
           "OutputOptions", "ConvectionCase", "PARTS", "PARAMS", "check_times"]


def check_times(v):
    """The output times: a non-empty, strictly increasing list of finite numbers >= 0."""
    if not v:
        return "must list at least one output time"
    if any(not isinstance(t, (int, float)) or isinstance(t, bool) or not np.isfinite(t) or t < 0 for t in v):
        return "must be finite numbers >= 0"
    if any(b <= a for a, b in zip(v, v[1:])):
        return "must be strictly increasing"
    return None


check_times.allowed = "in increasing order, each >= 0"  # type: ignore[attr-defined]


def positive_finite(v):
    """A finite number > 0."""
    return None if (np.isfinite(v) and v > 0) else "must be a finite number > 0"


positive_finite.allowed = "> 0 and finite"  # type: ignore[attr-defined]


@dataclass(frozen=True)
class MethodOptions(Part):
    """The method and how finely it discretises."""

    method: str = from_param(SHARED["method"], default="mado", choices=convection_methods(),
                             doc="discretisation (Table 1)")
    h: float = from_param(SHARED["h"], default=0.0, check=at_least(0),
                          doc="smoothing length in particle spacings; 0 = the method's measured default (mado 0.7 on "
                              "fixed and reset clouds, 1.0 on purely Lagrangian clouds with the sector test, 1.3 when "
                              "shifted; every other method 1.3)")
    support: float = from_param(SHARED["support"])
    order: int = from_param(SHARED["order"], check=between(2, 8))
    weight: str = from_param(SHARED["weight"])
    kernel: str = from_param(SHARED["kernel"])
    fd_order: int = option(4, choices=(2, 4), doc="order of the fd stencils", units="1")
    cond_max: float = option(1e6, check=greater_than(1), units="1",
                             doc="largest accepted condition number of a least-squares system")

    @property
    def the_method(self) -> Method:
        return get_method(self.method)

    def resolution(self, n: int, h: float) -> Resolution:
        """The resolution at ``n`` per side and ``h`` spacings (estimated condition numbers)."""
        return Resolution(order=self.order, dx=1.0 / n, h=h, support=self.support, weight=self.weight,
                          kernel=self.kernel, cond_max=self.cond_max, exact_cond=False, n=n, fd_order=self.fd_order)

    def problem(self):
        m = self.the_method
        if not m.lattice and m.n_moments(2) > 1 and self.order < 3:
            return (f"method {m.name!r} evolves the gradient moments with the gradient of the Laplacian, a third "
                    "derivative: it needs order >= 3")
        return None


@dataclass(frozen=True)
class CloudOptions(Part):
    """The points: how many, where they start, whether they move, what they keep."""

    n: int = from_param(SHARED["n"], default=32, check=at_least(4))
    moving: bool = option(True, doc="Lagrangian moving particles (true) or fixed cloud (false)")
    noise: float = from_param(SHARED["noise"], default=0.0, doc="initial jitter as a fraction of the spacing")
    seed: int = from_param(SHARED["seed"])
    skin: float = option(0.0, check=at_least(0), units="1",
                         doc="neighbour-list skin in spacings: lists for re + skin are reused until a particle has "
                             "moved skin/2 (0 = search at every build)")
    reuse: bool = option(True, doc="reuse the operators of each phase of the remesh cycle (the same operators; "
                                   "results agree to rounding; steady flow)")

    def points(self) -> np.ndarray:
        """The cell-centred lattice of n² points, jittered by ``noise`` (seed ``seed``)."""
        return initial_points(self.n, self.noise, self.seed)


@dataclass(frozen=True)
class FlowOptions(Part):
    """The prescribed velocity."""

    peclet: float = option(100.0, check=at_least(0), doc="velocity amplitude U (Peclet number)", units="1")
    period: float = option(0.0, check=at_least(0), units="1",
                           doc="reversing flow: the velocity times cos(pi t / period), every particle back at its "
                               "start at t = period; 0 = the steady flow")

    def flow(self) -> Flow:
        return Flow(self.peclet, self.period)

    def strain_times(self, count: float) -> float:
        """``count`` strain times ``1/(πU)`` (``1/π²``, the slowest diffusion time, per half
        strain time at U = 0)."""
        return count / (np.pi * self.peclet) if self.peclet > 0 else 2 * count / np.pi**2


@dataclass(frozen=True)
class MaterialOptions(Part):
    """A material carried by the flow."""

    label: bool | str = option(False, choices=(False, True) + MATERIALS,
                               doc="carry a material and measure its misclassified area: \"layer\" (or true: 1 below "
                                   "z = 0.5 + 0.1 sin 2 pi x at t = 0) or \"disk\" (radius 0.15 centred at (0.5, "
                                   "0.75)); moving particles carry it, fd, ido and fixed clouds advect it as an "
                                   "Eulerian indicator with their own operators; false = none")

    material_field: str = option("level", choices=FIELDS,
                                 doc="how a method carries the material: \"level\", a level function whose sign is "
                                     "the material (moving particles keep its values, fd, ido and fixed clouds "
                                     "advect it and its derivative moments with their own operators, reset and "
                                     "shift interpolate it), or \"indicator\", the indicator smoothed over one "
                                     "spacing and classified at 1/2 (moving particles keep a 0/1 label)")
    conductivity: float = option(1.0, check=positive_finite, units="1",
                                 doc="conductivity k of the labelled material (1 outside it): DT/Dt = div(kappa grad "
                                     "T); 1 = the material changes nothing. k != 1 runs fd as marker-in-cell and is "
                                     "judged against a finite-element reference in the flow's frame")
    markers: int = option(4, check=at_least(0), units="1",
                          doc="marker-in-cell (fd with conductivity != 1): passive markers per cell side at t = 0; "
                              "0 = no markers: fd advects the level function and takes its cells' conductivities "
                              "from it")
    reference_h: float = option(0.01, check=between(0.002, 0.1), units="1",
                                doc="conductivity != 1: the finite-element reference's mesh spacing (quadratic "
                                    "elements fitted to the material)")
    reference_wall_h: float = option(0.0, check=at_least(0), units="1",
                                     doc="conductivity != 1: the reference mesh's spacing at the walls, graded to "
                                         "reference_h inside (0 = uniform)")
    reference_steps: int = option(1000, check=at_least(1), units="1",
                                  doc="conductivity != 1: the reference's ESDIRK4 steps per unit time")

    def problem(self):
        if self.conductivity != 1.0 and self.label is False:
            return ("conductivity is the labelled material's: give label = 'disk' or 'layer' with it, or leave "
                    "conductivity = 1")
        if self.jump and self.markers == 0 and self.material_field != "level":
            return ("markers = 0 runs fd with its advected level function: give material_field = 'level' with it, "
                    "or markers >= 1 (marker-in-cell)")
        return None

    @property
    def jump(self) -> bool:
        """Whether the material's conductivity differs from the rest's."""
        return self.conductivity != 1.0 and self.label is not False

    def material(self) -> Material | None:
        """``label = true`` is the layer, a name is that shape, false none."""
        if self.label is False:
            return None
        return Material("layer" if self.label is True else self.label, self.material_field)


@dataclass(frozen=True)
class RegulariseOptions(Part):
    """How a moving cloud is kept usable, and the stencils stable."""

    remesh: float = option(0.5, check=at_least(0), doc="remesh interval in strain times 1/(pi U); 0 = never",
                           units="1")
    remesh_h: float = option(0.0, check=at_least(0), units="1",
                             doc="smoothing length of the reset interpolation in particle spacings (radius support * "
                                 "remesh_h * dx); 0 = the operators' h (table remesh_support: wider fits help err_T at "
                                 "one n only)")
    remesh_cond_max: float = option(1e5, check=greater_than(1), units="1",
                                    doc="condition limit of the remeshing interpolation (larger radius above it)")
    regularise: str = option("reset", choices=REGULARISATIONS + ("none",),
                             doc="regularisation of moving clouds: reset onto the initial cloud, shift the particles "
                                 "(Fickian) with a Taylor correction of the moments, or none (purely Lagrangian, the "
                                 "same as remesh = 0)")
    regularise_min_distance: float = option(0.0, check=between(0.0, 1.0), units="1",
                                            doc="also regularise when the smallest particle distance falls below "
                                                "this fraction of dx (0 = off)")
    shift_law: str = option("fickian", choices=tuple(SHIFT_LAWS),
                            doc="shifting law: fickian (dr = -C h^2 grad C) or repulsion (soft-sphere push of pairs "
                                "closer than dx)")
    shift_correction: str = option("taylor", choices=tuple(SHIFT_CORRECTIONS),
                                   doc="moments after a shift: Taylor expansion about the old position, or the "
                                       "reset's unanchored least-squares fit evaluated at the shifted positions")
    shift_h: float = option(1.3, check=greater_than(0), units="1",
                            doc="smoothing length of the shifting kernel in particle spacings (the concentration C "
                                "of the Fickian law)")
    shift_coef: float = option(0.5, check=greater_than(0), doc="Fickian shifting coefficient C of dr = -C h^2 grad C",
                               units="1")
    shift_max: float = option(0.25, check=between(0.0, 1.0), doc="cap of the shift length as a fraction of dx",
                              units="1")
    shift_sweeps: int = option(3, check=at_least(1), doc="Fickian passes per shift", units="1")
    stabilise: bool | str = from_param(SHARED["stabilise"], type=(bool, str), default="auto",
                                       choices=(False, True, "auto"),
                                       doc="refit the least-squares stencils that fail the own-block sector test "
                                           "with a larger radius, so the diffusion block of a strained cloud stays "
                                           "stable (exact on polynomials still); auto: on purely Lagrangian clouds "
                                           "(regularise = none or remesh = 0), false elsewhere")

    def problem(self):
        if self.regularise == "none" and self.regularise_min_distance > 0:
            return ("regularise = 'none' (purely Lagrangian) cannot have a cloud-quality trigger: set "
                    "regularise_min_distance = 0, or regularise = 'reset' or 'shift'")
        return None

    def never(self) -> bool:
        """Whether a moving cloud is never regularised (purely Lagrangian)."""
        return self.regularise == "none" or (self.remesh == 0 and self.regularise_min_distance == 0)

    def law(self, dx: float, kernel: str):
        """The shifting law's object."""
        if self.shift_law == "fickian":
            return SHIFT_LAWS["fickian"](coef=self.shift_coef, cap=self.shift_max, sweeps=self.shift_sweeps,
                                         h=self.shift_h * dx, kernel=kernel)
        return SHIFT_LAWS[self.shift_law](coef=self.shift_coef, cap=self.shift_max, sweeps=self.shift_sweeps)

    def regulariser(self, every: float, radius: float, kernel: str, dx: float, **given):
        """The regulariser (``given``: its fit, support and mover), None when never."""
        if self.regularise == "none":
            return None
        common = dict(every=every, min_distance=self.regularise_min_distance, cond_max=self.remesh_cond_max,
                      radius=radius, **given)
        if self.regularise == "reset":
            return Reset(**common)
        return Shift(**common, law=self.law(dx, kernel), correction=SHIFT_CORRECTIONS[self.shift_correction]())


@dataclass(frozen=True)
class StepOptions(Part):
    """The time integration: the step, the integrator and its linear solver."""

    dt: float = option(0.0, check=at_least(0), units="1",
                       doc="largest time step; 0 = automatic: a whole number of steps per half strain time 0.5/(pi U) "
                           "(the remesh interval of reset clouds), the fewest (a power of 2) whose first interval's "
                           "embedded error estimate is within dt_tol")
    steps_per_interval: int = option(0, check=at_least(0), units="1",
                                     doc="with dt = 0: this many steps per half strain time instead of the estimate's "
                                         "choice (0 = choose)")
    dt_tol: float = option(1.5e-5, check=greater_than(0), units="1",
                           doc="tolerance of the automatic step (rtol = atol of the embedded estimate; 1.5e-5 chosen "
                               "by measurement, table dt_auto)")
    time_reference: int = option(0, check=at_least(0), units="1",
                                 doc="also run the case with this many esdirk4 steps per half strain time and report "
                                     "the time error against it (time_err_T, time_err_nu); 0 = off")
    integrator: str = option("auto", choices=("auto",) + tuple(INTEGRATORS),
                             doc="time integrator; auto: esdirk4 with the automatic step, esdirk3 with a given dt "
                                 "(L-stable, one-step, so nothing is interpolated at a remeshing); bdf2, be and the "
                                 "explicit rk2 for comparison")
    linear_solver: str = option("auto", choices=tuple(SOLVERS),
                                doc="solver of the implicit stages: sparse LU (the factors of each repeated operator "
                                    "kept), Jacobi-preconditioned GMRES, or repeated (GMRES at an operator's first "
                                    "use, its LU kept from the second); auto: LU on fixed clouds and grids, repeated "
                                    "on reset moving clouds (their operators come back every remesh cycle), GMRES on "
                                    "shifted or purely Lagrangian ones")
    tol: float = option(0.0, check=at_least(0), units="1",
                        doc="error tolerance of adaptive time steps (esdirk3, esdirk4); 0 = fixed steps <= dt")
    remesh_sync: bool = option(True, doc="end steps exactly at the remesh times k * interval, so the remesh schedule "
                                         "does not depend on dt (false: remesh after the first step past the "
                                         "interval, so the schedule moves with dt)")
    output_step: str = option("auto", choices=("auto", "side", "cut"),
                              doc="how a step reaches an output time inside it: side: a side step from the step's "
                                  "start, after which the run goes on as if there were no output (its steps and "
                                  "their operators those of a run without outputs); cut: the step is cut short to "
                                  "end on it; auto: side with the automatic step (dt = 0) where the operators "
                                  "come back (grids, fixed clouds, reset clouds in a steady flow: there a cut step's "
                                  "operators would be built for it alone), cut elsewhere")

    def problem(self):
        integ = self.integrator
        if self.tol > 0 and integ not in EMBEDDED + ("auto",):
            return (f"tol > 0 (adaptive steps) needs an integrator with an embedded error estimate: one of "
                    f"{', '.join(EMBEDDED)}, not {integ!r}")
        if self.dt == 0 and self.steps_per_interval == 0 and integ not in EMBEDDED + ("auto",):
            return (f"dt = 0 chooses the step from an embedded error estimate: it needs integrator 'auto' or one of "
                    f"{', '.join(EMBEDDED)}, not {integ!r} (or give dt, or steps_per_interval)")
        if self.dt > 0 and self.steps_per_interval > 0:
            return "steps_per_interval applies to dt = 0 (the automatic step): give one of dt and steps_per_interval"
        return None

    def side_steps(self, repeats: bool) -> bool:
        """Whether output times inside a step are side steps: ``output_step``; auto: with
        dt = 0 on a run whose operators come back (``repeats``)."""
        return self.output_step == "side" or (self.output_step == "auto" and self.dt == 0 and repeats)

    @property
    def integrator_class(self) -> type[Integrator]:
        """``integrator``, or for ``auto`` esdirk4 with the automatic step and esdirk3 with a given dt."""
        if self.integrator != "auto":
            return INTEGRATORS[self.integrator]
        return INTEGRATORS["esdirk4" if self.dt == 0 else "esdirk3"]

    def stepper(self, traits: SolverTraits, rtol: float = 1e-9) -> Integrator:
        """A fresh integrator with its linear solver, sized for operators with ``traits``."""
        cls = self.integrator_class
        return cls(make_solver(self.linear_solver, traits, cls.solves_per_step, rtol))


@dataclass(frozen=True)
class OutputOptions(Part):
    """When the run is measured."""

    time_unit: str = option("absolute", choices=("absolute", "period"),
                            doc="output_times in time units, or in periods of the reversing flow (then the time "
                                "coordinate is the fraction of the period, the same for every period swept)")
    output_times: tuple[float, ...] = option([0.01, 0.05, 0.1], check=check_times, sweepable=False,
                                             item_type=(int, float),
                                             doc="times at which to measure and store the particles")


PARTS = (MethodOptions, CloudOptions, FlowOptions, MaterialOptions, RegulariseOptions, StepOptions, OutputOptions)
#: the scene's parameters, in the order of help and errors
PARAMS = params_of(*PARTS, order=(
    "method", "n", "peclet", "period", "moving", "noise", "seed", "h", "support", "order", "weight", "kernel",
    "fd_order", "dt", "steps_per_interval", "dt_tol", "time_reference", "integrator", "linear_solver", "tol",
    "output_step", "remesh", "remesh_sync", "remesh_h", "remesh_cond_max", "regularise", "regularise_min_distance", "shift_law",
    "shift_correction", "shift_h", "shift_coef", "shift_max", "shift_sweeps", "label", "conductivity", "markers",
    "reference_h", "reference_wall_h", "reference_steps", "stabilise", "skin", "reuse",
    "cond_max", "time_unit", "output_times"))


@dataclass(frozen=True)
class ConvectionCase:
    """A case of the convection scene as typed parts, and the decisions that join them."""

    method: MethodOptions
    cloud: CloudOptions
    flow: FlowOptions
    material: MaterialOptions
    regularise: RegulariseOptions
    steps: StepOptions
    output: OutputOptions

    @classmethod
    def of(cls, case) -> "ConvectionCase":
        return cls(*(part.of(case) for part in PARTS))

    def problem(self) -> str | None:
        """The first part's problem, or one of their combination, or None."""
        for part in (self.method, self.cloud, self.flow, self.material, self.regularise, self.steps, self.output):
            why = part.problem()
            if why:
                return why
        m = self.method.the_method
        if self.material.jump and not (marker_in_cell(m) or (pairwise_conductivity(m) and self.moving)
                                       or (one_sided_jump(m) and self.lagrangian)):
            if pairwise_conductivity(m):
                why = "fixed particles do not carry the material"
            elif one_sided_jump(m):
                why = "least squares treat the jump on purely Lagrangian particles only (regularise = 'none')"
            else:
                why = f"{self.method.method!r} has no treatment of the jump yet"
            return (f"conductivity != 1 (a conductivity jump) runs with method 'fd' (marker-in-cell, or with "
                    f"markers = 0 fd's advected level function), moving 'sph' "
                    f"particles (pairwise harmonic means) or purely Lagrangian 'lsq' and 'mado' (one-sided "
                    f"stencils with interface nodes): {why}")
        if self.output.time_unit == "period" and self.flow.period == 0:
            return "time_unit = 'period' gives the output times in periods of a reversing flow: it needs period > 0"
        return None

    @property
    def lattice(self) -> bool:
        """The method runs on the grid (fd, ido): Eulerian, never moving."""
        return self.method.the_method.lattice

    @property
    def moving(self) -> bool:
        """The points move with the flow (grid methods never do)."""
        return bool(self.cloud.moving) and not self.lattice

    @property
    def lagrangian(self) -> bool:
        """Purely Lagrangian: moving particles never regularised."""
        return bool(self.cloud.moving) and self.regularise.never()

    @property
    def stabilises(self) -> bool:
        """Whether the stencils get the sector test: ``stabilise = true``, or ``auto`` on
        purely Lagrangian clouds, for a method it applies to (least squares on particles)."""
        choice = self.regularise.stabilise
        wanted = choice is True or (choice == "auto" and self.lagrangian)
        return wanted and not self.lattice and stabilise_applies(self.method.the_method)

    @property
    def resets(self) -> bool:
        """Moving particles put back on their start at a fixed interval (as the case asks:
        the step plan of a grid method with the same options divides the same interval)."""
        return bool(self.cloud.moving) and self.regularise.regularise == "reset" and self.regularise.remesh > 0

    @property
    def h(self) -> float:
        """The smoothing length in spacings: ``h``, or when it is 0 the method's measured
        default (:attr:`Method.lattice_h <mmsph_core.methods.Method>`: mado 0.7, the others
        1.3) on clouds that stay on their lattice (fixed, or reset onto it at an interval),
        ``Method.lagrangian_h`` (mado 1.0, the others 1.3) on purely Lagrangian clouds with
        the sector test, and the paper's 1.3 otherwise (shifted; Lagrangian without the
        test). Measured (table ``support_h``): on a fixed cloud mado's err_T is 7.7e-4 at
        h = 0.7 against 1.0e-2 at 1.3 (n = 32); clouds that leave the lattice need the wide
        support (a shifted run blew up at h = 0.7 at n = 16 and 32, and at 1.0 at n = 32,
        not at 1.3); lsq (21 unknowns at order 5) blows up at h = 0.7-1.0 on moving clouds;
        classic SPH keeps its textbook 1.3."""
        if self.method.h > 0:
            return self.method.h
        m = self.method.the_method
        if not self.cloud.moving or (self.regularise.regularise == "reset" and self.regularise.remesh > 0):
            return m.lattice_h
        return m.lagrangian_h if self.stabilises and self.lagrangian else PAPER_H

    @property
    def resolution(self) -> Resolution:
        return self.method.resolution(self.cloud.n, self.h)

    @property
    def interval(self) -> float:
        """τ, the interval a step plan divides: the remesh interval ``remesh/(πU)`` of reset
        moving clouds, the half strain time ``0.5/(πU)`` otherwise (``1/π²``, the slowest
        diffusion time, at U = 0)."""
        if self.flow.peclet == 0:
            return 1.0 / np.pi**2
        return self.flow.strain_times(self.regularise.remesh if self.resets else 0.5)

    @property
    def every(self) -> float:
        """The regularisation interval ``remesh/(πU)`` (0: only the cloud-quality trigger)."""
        U = self.flow.peclet
        return self.regularise.remesh / (np.pi * U) if (U > 0 and self.regularise.remesh > 0) else 0.0

    def output_times(self) -> list[float]:
        """The output times in time units (``time_unit = "period"``: fractions of the period)."""
        scale = self.flow.period if self.output.time_unit == "period" else 1.0
        return [float(t) * scale for t in self.output.output_times]
