"""Scene ``convection``: kinematic thermal convection (paper section 6, Figs. 2-3), measured.

One case = one method of Table 1 run from ``T = 1 − z`` to the last output time, scored
at every output time against the Galerkin reference solution
(:class:`mmsph_core.convection.reference.ConvectionReference`, Nusselt numbers converged to
~1e-14).

Conventions (also written to every summary's ``conventions`` attribute):

* Box [0,1]², velocity (eq 39) with amplitude U = ``peclet``, κ = 1, T = 1 at z = 0,
  T = 0 at z = 1, ∂T/∂x = 0 at x = 0, 1. Walls by mirror images (Dirichlet plates odd
  about the wall value, side walls even); grid methods use the same mirror closure.
* Particles start on the cell-centred lattice of n² points (spacing dx = 1/n), jittered
  by ``noise`` (fraction of dx). ``moving = true``: Lagrangian (dT/dt = ∇²T, particles
  advected exactly by RK4 substeps; mado also evolves T_x, T_z by eqs 44-45);
  ``moving = false``: the same operators on the fixed cloud in Eulerian form. ``fd`` and
  ``ido`` are Eulerian on the lattice.
* ``h`` is the smoothing length in spacings; least squares use re = support · h · dx,
  classic SPH its kernel support 2 h dx. ``h = 0`` (default): the method's measured
  default: ``lattice_h`` on fixed and reset clouds (mado 0.7), ``lagrangian_h`` on purely
  Lagrangian clouds with the sector test (mado 1.0), 1.3 on shifted ones; every other
  method 1.3.
* ``stabilise``: the own-block sector test (:mod:`mmsph_core.stabilise`): stencils whose
  own block, or the block of the pair they form with their nearest particle, has an
  eigenvalue outside the left 45° sector are refitted with 1.25 times their radius (up to
  8 times); exact on polynomials still. ``auto``: on purely Lagrangian clouds.
* Time integration: fixed steps ≤ ``dt`` that end on every output time and, with
  ``remesh_sync`` (default true), on every remesh time; adaptive steps with ``tol > 0``.
  ``dt = 0`` (the default) chooses the step: ``τ / k`` with τ the half strain time
  ``0.5/(πU)`` (the remesh interval ``remesh/(πU)`` of reset clouds; ``1/π²`` at U = 0) and
  k the fewest steps, a power of 2 up to 64 (or ``steps_per_interval``), whose first
  interval, marched from the start by ESDIRK4, has an embedded error norm ≤ 1 at
  ``rtol = atol = dt_tol`` (1.5e-5); a whole number of steps per interval keeps a reset
  cloud's operators and their LU factors repeating. The probe marches are part of the
  case's time (``time_dt``). ``integrator = "auto"``: ESDIRK4 with the automatic step,
  ESDIRK3 with a given ``dt``. ``time_reference`` k > 0 also runs the case with k ESDIRK4
  steps per interval and reports ``time_err_T`` (RMS of T against that run over
  RMS(T_ref)) and ``time_err_nu``.
* ``remesh``: moving particles are put back on their initial cloud every
  ``remesh / (π U)`` time units (π U is the largest strain rate; 0 = never), the moments
  interpolated by an order-p least-squares fit (support radius ``support · remesh_h · dx``;
  ``remesh_h = 0``: the operators' h); a remeshing happens at the end of the
  first step past the interval unless ``remesh_sync`` (then steps end on the remesh
  times, and the schedule does not depend on ``dt``). Without remeshing the Lagrangian stencils
  degrade as the flow strains the cloud and the runs blow up (measured; see README).
* ``regularise``: how a moving cloud is kept usable at each regularisation:
  ``none`` never (purely Lagrangian, as ``remesh = 0``); ``reset`` (default) puts the
  particles back on their initial cloud as above;
  ``shift`` displaces each particle by a Fickian shift ``δr = −shift_coef h² ∇C``
  (C the cubic-kernel sum concentration with wall images, ``shift_sweeps`` passes,
  ``|δr| ≤ shift_max·dx``, reflected at the walls) and corrects its moments by Taylor
  expansion about the old position (mado: T to second order with the carried gradient
  and the fitted Hessian, T_x, T_z with the Hessian; lsq, sph: the fitted gradient and
  Hessian; ``shift_correction = "fit"``: the reset's unanchored order-p interpolation
  evaluated at the shifted positions instead); with ``integrator = "bdf2"`` its previous
  state is corrected alike (no restart). ``shift_law = "repulsion"``: a soft-sphere push
  ``δr_i = shift_coef dx Σ (1 − r_ij/dx)² e_ij`` of pairs closer than dx instead. Particles keep their
  identity. Triggers: the interval ``remesh`` and, with ``regularise_min_distance`` > 0,
  the cloud quality: whenever the smallest particle distance (wall images included)
  falls below ``regularise_min_distance · dx`` after a step; either one fires.
* ``period`` P > 0: the reversing flow, the velocity of eq 39 times ``cos(πt/P)``; every
  particle is back at its start at t = P, the cloud most strained at t = P/2. The
  reference integrates its Galerkin system (linear, with a time-dependent advection)
  numerically; operators on fixed points change with the amplitude (solved by GMRES),
  and reset clouds no longer repeat (no phase reuse). ``period = 0``: the steady flow.
* ``label``: a material, ``"layer"`` (or true: 1 below ``z = 0.5 + 0.1 sin 2πx`` at t = 0)
  or ``"disk"`` (radius 0.15 centred at (0.5, 0.75)), carried without diffusion: moving
  particles keep it (interpolated and rounded at ½ on a reset; kept on a shift and by
  purely Lagrangian particles); fd, ido and fixed clouds advect it as an Eulerian
  indicator with their own operators (all walls even, derivative moments starting at 0)
  and classify it at ½. ``label_error`` = misclassified area: the fraction of particles
  (area dx² each) whose label differs from the exact one, the initial label at the foot
  of the backward trajectory through the analytic velocity (RK4); NaN without a label.
  In a reversing flow a linear Eulerian scheme returns its semi-discrete indicator
  exactly at t = P (its flow map is ``exp(∫cos(πt/P) dt · A)`` and the integral vanishes
  there), so the label error at P/2, the largest deformation, is what compares methods.
  ``min_spacing`` = smallest particle distance (wall images included) over dx at each
  output time.
* ``reuse``: the velocity is steady, so after each remeshing the cloud passes through the
  same configurations again; the operators of each phase are kept and reused when the
  positions are bit-for-bit the same (operators identical to rebuilding, results to rounding, ``n_reused``
  counts the builds saved).
* Time stepping: ``integrator`` (bdf2, be, esdirk3, esdirk4: implicit; rk2: explicit) with
  step ≤ ``dt``, hitting every output time exactly; with ``tol`` > 0 (esdirk3, esdirk4
  only) the steps are chosen by a PI controller on the embedded error estimate
  (mixed RMS norm, rtol = atol = ``tol``), ``dt`` the first and largest; implicit systems
  are solved (``linear_solver = "auto"``) by a kept sparse LU for constant operators,
  on reset moving clouds by GMRES at an operator's first use and a kept LU from its
  second (the operators repeat every remesh cycle), and by Jacobi-preconditioned GMRES
  on shifted and purely Lagrangian clouds.
* Outputs at each output time: ``nu_top``, ``nu_bot`` = −mean_x ∂T/∂z on each plate,
  from an unanchored order-p least-squares fit at 4n wall points (values; values and
  gradients for mado and ido); ``mean_T`` = particle mean of T (equal particle
  volumes); ``err_T``, ``err_lapT`` = relative L2 (eq 38) against the reference at the
  particle positions; ``lapT_scatter`` = RMS over particles of (e_i − q_i(x_i)) / RMS(∇²T_ref) with
  e = ∇²T − ∇²T_ref and q_i the least-squares quadratic through e at the 12 nearest
  other particles: the particle-to-particle noise of ∇²T (a smooth error does not count).
* A run that goes non-finite or leaves |T − ½| ≤ 10 stops: ``blew_up = 1``,
  ``t_blowup`` and the diagnostic (time, particle, neighbours, cond) in the
  ``diagnostic`` attribute; outputs before it are kept, later ones are NaN.
"""
from __future__ import annotations

import numpy as np

from mmsph_core.convection import convection_methods
from mmsph_core.convection.materials import MATERIALS
from mmsph_core.convection.regularise import REGULARISATIONS, SHIFT_CORRECTIONS, SHIFT_LAWS
from mmsph_core.integrators import EMBEDDED, INTEGRATORS
from mmsph_core.linsolve import SOLVERS
from mmsph_core.methods import get_method
from pipeline.params import shared
from pipeline.progress import report
from pipeline.scene import Param, Scene, at_least, between, greater_than, param_table, register_scene
from pipeline.scenes.convection_case import lagrangian, output_times, run_convection, stabilises
from pipeline.variables import VarMeta

METHODS = convection_methods()  # from the registry: the methods with mirror walls in 2-D

def _check_times(v):
    if not v:
        return "must list at least one output time"
    if any(not isinstance(t, (int, float)) or isinstance(t, bool) or not np.isfinite(t) or t < 0 for t in v):
        return "must be finite numbers >= 0"
    if any(b <= a for a, b in zip(v, v[1:])):
        return "must be strictly increasing"
    return None


_check_times.allowed = "in increasing order, each >= 0"  # type: ignore[attr-defined]


def _grid(p) -> bool:
    return get_method(p["method"]).lattice


def _lagrangian_least_squares_without_the_test(p, given) -> bool:
    """Purely Lagrangian least squares without the sector test (``stabilise = "off"``).
    Classic SPH is not one: its Laplacian stays stable on a strained cloud (the stored
    materials runs reach t = P, fig2_3's t = 0.3 in the steady flow), only its scatter grows."""
    return (lagrangian(p) and get_method(p["method"]).uses_neighbors and p["peclet"] > 0
            and not stabilises(p))


def _remesh_h_unused(p, given) -> bool:
    fits = p["regularise"] == "reset" or (p["regularise"] == "shift" and p["shift_correction"] == "fit")
    return p.get("remesh_h", 0.0) > 0 and not (p["moving"] and p["remesh"] > 0 and fits and not _grid(p))


#: (parameter, whether a case ignores the value it has, warning): a spec gets the warning
#: when it gives the parameter and some case ignores it, and either no case uses it or it is
#: swept (a grid method then runs one case twice); a value that applies to some method of the
#: spec, as ``moving = true`` to mado beside ido, is no warning
IGNORED = (
    ("noise", lambda p: _grid(p) and p["noise"] > 0,
     "fd and ido run on the regular lattice: noise is ignored for them"),
    ("moving", lambda p: _grid(p) and p["moving"],
     "fd and ido are Eulerian on the grid: moving = true does not apply to them (their cases record moving = 0);"
     " IDO-SPH, the moving multi-moment method, is method = 'mado' with moving = true"),
    ("regularise", lambda p: (_grid(p) or not p["moving"]) and p["regularise"] != "reset",
     "regularise applies to moving particles only: fd, ido and fixed clouds ignore it"),
)

#: (rule, warning): a spec gets the warning when one of its cases meets the rule
WARNINGS = (
    (_lagrangian_least_squares_without_the_test,
     "moving least-squares particles without remeshing and without the sector test (stabilise = 'off'): the"
     " stencils degrade as the flow strains the cloud; expect a blow-up after a few strain times"),
    (_remesh_h_unused,
     "remesh_h is used only by moving particles that are reset (or shifted with shift_correction = 'fit'):"
     " it is ignored for the other cases"),
)


@register_scene
class Convection(Scene):
    name = "convection"
    version = "4"  # 2: rounded phase times, GMRES rtol 1e-9, estimated max_cond, n_searches and skin; 3: per-method h; 4: dt = 0 automatic, reversing flows, materials for every method, the sector test
    params = param_table(
        shared("method", default="mado", choices=METHODS, doc="discretisation (Table 1)"),
        shared("n", default=32, check=at_least(4)),
        Param("peclet", float, default=100.0, check=at_least(0), doc="velocity amplitude U (Peclet number)", units="1"),
        Param("period", float, default=0.0, check=at_least(0), doc="reversing flow: the velocity times cos(pi t / period), every particle back at its start at t = period; 0 = the steady flow", units="1"),
        Param("moving", bool, default=True, doc="Lagrangian moving particles (true) or fixed cloud (false)"),
        shared("noise", default=0.0, doc="initial jitter as a fraction of the spacing"),
        shared("seed"),
        shared("h", default=0.0, check=at_least(0), doc="smoothing length in particle spacings; 0 = the method's measured default (mado 0.7 on fixed and reset clouds, 1.0 on purely Lagrangian clouds with the sector test, 1.3 when shifted; every other method 1.3)"),
        shared("support"),
        shared("order", check=between(2, 8)),
        shared("weight"),
        shared("kernel"),
        Param("fd_order", int, default=4, choices=(2, 4), doc="order of the fd stencils", units="1"),
        Param("dt", float, default=0.0, check=at_least(0), doc="largest time step; 0 = automatic: a whole number of steps per half strain time 0.5/(pi U) (the remesh interval of reset clouds), the fewest (a power of 2) whose first interval's embedded error estimate is within dt_tol", units="1"),
        Param("steps_per_interval", int, default=0, check=at_least(0), doc="with dt = 0: this many steps per half strain time instead of the estimate's choice (0 = choose)", units="1"),
        Param("dt_tol", float, default=1.5e-5, check=greater_than(0), doc="tolerance of the automatic step (rtol = atol of the embedded estimate; 1.5e-5 chosen by measurement, table dt_auto)", units="1"),
        Param("time_reference", int, default=0, check=at_least(0), doc="also run the case with this many esdirk4 steps per half strain time and report the time error against it (time_err_T, time_err_nu); 0 = off", units="1"),
        Param("integrator", str, default="auto", choices=("auto",) + tuple(INTEGRATORS), doc="time integrator; auto: esdirk4 with the automatic step, esdirk3 with a given dt (L-stable, one-step, so nothing is interpolated at a remeshing); bdf2, be and the explicit rk2 for comparison"),
        Param("linear_solver", str, default="auto", choices=("auto",) + tuple(SOLVERS), doc="solver of the implicit stages: sparse LU (the factors of each repeated operator kept), Jacobi-preconditioned GMRES, or repeated (GMRES at an operator's first use, its LU kept from the second); auto: LU on fixed clouds and grids, repeated on reset moving clouds (their operators come back every remesh cycle), GMRES on shifted or purely Lagrangian ones"),
        Param("tol", float, default=0.0, check=at_least(0), doc="error tolerance of adaptive time steps (esdirk3, esdirk4); 0 = fixed steps <= dt", units="1"),
        Param("remesh", float, default=0.5, check=at_least(0), doc="remesh interval in strain times 1/(pi U); 0 = never", units="1"),
        Param("remesh_sync", bool, default=True, doc="end steps exactly at the remesh times k * interval, so the remesh schedule does not depend on dt (false: remesh after the first step past the interval, so the schedule moves with dt)"),
        Param("remesh_h", float, default=0.0, check=at_least(0), doc="smoothing length of the reset interpolation in particle spacings (radius support * remesh_h * dx); 0 = the operators' h (table remesh_support: wider fits help err_T at one n only)", units="1"),
        Param("remesh_cond_max", float, default=1e5, check=greater_than(1), doc="condition limit of the remeshing interpolation (larger radius above it)", units="1"),
        Param("regularise", str, default="reset", choices=REGULARISATIONS + ("none",), doc="regularisation of moving clouds: reset onto the initial cloud, shift the particles (Fickian) with a Taylor correction of the moments, or none (purely Lagrangian, the same as remesh = 0)"),
        Param("regularise_min_distance", float, default=0.0, check=between(0.0, 1.0), doc="also regularise when the smallest particle distance falls below this fraction of dx (0 = off)", units="1"),
        Param("shift_law", str, default="fickian", choices=SHIFT_LAWS, doc="shifting law: fickian (dr = -C h^2 grad C) or repulsion (soft-sphere push of pairs closer than dx)"),
        Param("shift_correction", str, default="taylor", choices=SHIFT_CORRECTIONS, doc="moments after a shift: Taylor expansion about the old position, or the reset's unanchored least-squares fit evaluated at the shifted positions"),
        Param("shift_h", float, default=1.3, check=greater_than(0), doc="smoothing length of the shifting kernel in particle spacings (the concentration C of the Fickian law)", units="1"),
        Param("shift_coef", float, default=0.5, check=greater_than(0), doc="Fickian shifting coefficient C of dr = -C h^2 grad C", units="1"),
        Param("shift_max", float, default=0.25, check=between(0.0, 1.0), doc="cap of the shift length as a fraction of dx", units="1"),
        Param("shift_sweeps", int, default=3, check=at_least(1), doc="Fickian passes per shift", units="1"),
        Param("label", (bool, str), default=False, choices=(False, True) + MATERIALS, doc="carry a material and measure its misclassified area: \"layer\" (or true: 1 below z = 0.5 + 0.1 sin 2 pi x at t = 0) or \"disk\" (radius 0.15 centred at (0.5, 0.75)); moving particles carry it, fd, ido and fixed clouds advect it as an Eulerian indicator with their own operators; false = none"),
        Param("stabilise", str, default="auto", choices=("auto", "sector", "off"), doc="refit the least-squares stencils that fail the own-block sector test with a larger radius, so the diffusion block of a strained cloud stays stable (exact on polynomials still); auto: on purely Lagrangian clouds (regularise = none or remesh = 0), off elsewhere"),
        Param("skin", float, default=0.0, check=at_least(0), doc="neighbour-list skin in spacings: lists for re + skin are reused until a particle has moved skin/2 (0 = search at every build)", units="1"),
        Param("reuse", bool, default=True, doc="reuse the operators of each phase of the remesh cycle (the same operators; results agree to rounding; steady flow)"),
        Param("cond_max", float, default=1e6, check=greater_than(1), doc="largest accepted condition number of a least-squares system", units="1"),
        Param("time_unit", str, default="absolute", choices=("absolute", "period"), doc="output_times in time units, or in periods of the reversing flow (then the time coordinate is the fraction of the period, the same for every period swept)"),
        Param("output_times", list, default=[0.01, 0.05, 0.1], check=_check_times, sweepable=False, item_type=(int, float),
              doc="times at which to measure and store the particles"),
    )
    summary_dims = ("time", "particle")  # particle fields too: the profile figures need them
    share_keys = ("peclet", "period")
    rtol = 1e-5
    #: a carried material's misclassified area is what a materials run is about
    headline = ("err_*", "label_error")
    #: relative tolerance of the stored mean GMRES iteration count: a Krylov solve that meets
    #: its tolerance at k or at k + 1 iterations turns on rounding, so a run's mean moves by
    #: a fraction of an iteration between processes (measured: 58.57 in a two-worker sweep
    #: against 58.10 in a one-worker recheck, a purely Lagrangian n = 64 run) while every
    #: field agrees to 1e-5
    ITERATIONS_RTOL = 0.05

    def tolerance(self, row, column):
        """The scene's rtol and atol; :attr:`ITERATIONS_RTOL` for ``gmres_iterations``."""
        if column.partition("@")[0] == "gmres_iterations":
            return max(self.rtol, self.ITERATIONS_RTOL), self.atol
        return self.rtol, self.atol

    conventions = __doc__.split("Conventions (also written to every summary's ``conventions`` attribute):")[1].strip()
    variables = {
        "nu_top": VarMeta("1", "Nusselt number at the top plate, -mean dT/dz at z = 1"),
        "nu_bot": VarMeta("1", "Nusselt number at the bottom plate, -mean dT/dz at z = 0"),
        "nu_ref": VarMeta("1", "reference (Galerkin) Nusselt number (equal on both plates by symmetry)"),
        "err_nu": VarMeta("1", "relative error of the mean of nu_top and nu_bot against nu_ref"),
        "mean_T": VarMeta("1", "mean temperature over the particles"),
        "err_T": VarMeta("1", "relative L2 error of T against the reference at the particles"),
        "err_lapT": VarMeta("1", "relative L2 error of the Laplacian of T against the reference at the particles"),
        "lapT_scatter": VarMeta("1", "particle-to-particle noise of the Laplacian of T (see conventions)"),
        "label_error": VarMeta("1", "misclassified area fraction of the passive label (NaN without a label)"),
        "min_spacing": VarMeta("1", "smallest particle distance (wall images included) over dx"),
        "n_triggered": VarMeta("1", "regularisations triggered by the cloud quality (regularise_min_distance)"),
        "max_shift": VarMeta("1", "largest particle shift over dx (regularise = shift)"),
        "label_carried": VarMeta("1", "passive material label carried by the particles"),
        "label_exact": VarMeta("1", "exact label at the particles (initial label at the foot of the backward trajectory)"),
        "n_stabilised": VarMeta("1", "stencils refitted with a larger radius by the sector test, summed over the builds (stabilise on)"),
        "max_radius_factor": VarMeta("1", "largest factor on a support radius from the sector test (stabilise on)"),
        "dt_used": VarMeta("1", "the time step the case chose (dt = 0)"),
        "steps_per_interval_used": VarMeta("1", "steps per interval of the chosen time step (dt = 0)"),
        "dt_norm": VarMeta("1", "embedded error norm of the first interval at the chosen step, at dt_tol (NaN when steps_per_interval was given)"),
        "time_dt": VarMeta("s", "wall time of choosing the step (probe marches of the first interval; part of time_run)", timing=True),
        "time_err_T": VarMeta("1", "RMS of T against the time_reference run, over RMS of the reference T: the time error"),
        "time_err_nu": VarMeta("1", "|Nu - Nu of the time_reference run| / Nu_ref: the time error of the Nusselt number"),
        "n_steps": VarMeta("1", "time steps taken"),
        "n_refits": VarMeta("1", "operator builds"),
        "n_reused": VarMeta("1", "operator builds avoided by reusing a phase of the remesh cycle"),
        "n_remesh": VarMeta("1", "remeshing operations"),
        "n_searches": VarMeta("1", "neighbour searches (with a skin: fewer than operator builds)"),
        "n_clipped": VarMeta("1", "particle positions the integrator put outside the box (reflected back)"),
        "n_fallback": VarMeta("1", "largest number of particles whose radius was enlarged in one build"),
        "min_neighbors": VarMeta("1", "smallest neighbour count seen"),
        "max_cond": VarMeta("1", "largest condition number of a least-squares system seen (power-iteration estimate, within 0.7-1x of the exact one)"),
        "blew_up": VarMeta("1", "1 if the run stopped on a non-finite or unbounded state"),
        "t_blowup": VarMeta("1", "time at which the run stopped (NaN if it did not)"),
        "gmres_iterations": VarMeta("1", "mean GMRES iterations per GMRES solve (0 if every solve was direct)"),
        "time_neighbors": VarMeta("s", "wall time of neighbour searches", timing=True),
        "time_weights": VarMeta("s", "wall time of building stencils and operators", timing=True),
        "time_advect": VarMeta("s", "wall time of moving particles", timing=True),
        "time_remesh": VarMeta("s", "wall time of remeshing", timing=True),
        "time_solve": VarMeta("s", "wall time of time stepping less operator builds and advection", timing=True),
        "time_output": VarMeta("s", "wall time of measuring outputs (reference, Nusselt, errors)", timing=True),
        "time_total": VarMeta("s", "wall time of the case (reference solution and the one-off compilation, case attribute time_compile, excluded)", timing=True),
        "time_run": VarMeta("s", "wall time of the simulation alone: time_total less time_output", timing=True),
        "px": VarMeta("1", "particle x coordinate"),
        "pz": VarMeta("1", "particle z coordinate (vertical)"),
        "T": VarMeta("1", "temperature at the particles"),
        "lapT": VarMeta("1", "Laplacian of T at the particles"),
        "Tx": VarMeta("1", "dT/dx carried by the particles (mado, ido)"),
        "Tz": VarMeta("1", "dT/dz carried by the particles (mado, ido)"),
        "T_ref": VarMeta("1", "reference temperature at the particles"),
        "lapT_ref": VarMeta("1", "reference Laplacian of T at the particles"),
    }

    def check_case(self, case):
        integ = case["integrator"]
        if case.get("tol", 0.0) > 0 and integ not in EMBEDDED + ("auto",):
            return (f"tol > 0 (adaptive steps) needs an integrator with an embedded error estimate: one of "
                    f"{', '.join(EMBEDDED)}, not {integ!r}")
        if case["dt"] == 0 and case.get("steps_per_interval", 0) == 0 and integ not in EMBEDDED + ("auto",):
            return (f"dt = 0 chooses the step from an embedded error estimate: it needs integrator 'auto' or one of "
                    f"{', '.join(EMBEDDED)}, not {integ!r} (or give dt, or steps_per_interval)")
        if case.get("time_unit", "absolute") == "period" and case["period"] == 0:
            return "time_unit = 'period' gives the output times in periods of a reversing flow: it needs period > 0"
        if case["dt"] > 0 and case.get("steps_per_interval", 0) > 0:
            return "steps_per_interval applies to dt = 0 (the automatic step): give one of dt and steps_per_interval"
        if case["regularise"] == "none" and case["regularise_min_distance"] > 0:
            return ("regularise = 'none' (purely Lagrangian) cannot have a cloud-quality trigger: set "
                    "regularise_min_distance = 0, or regularise = 'reset' or 'shift'")
        m = get_method(case["method"])
        if not m.lattice and m.n_moments(2) > 1 and case["order"] < 3:
            return (f"method {m.name!r} evolves the gradient moments with the gradient of the Laplacian, a third "
                    "derivative: it needs order >= 3")
        return None

    def warnings(self, spec):
        """One line per parameter the spec gives that its cases ignore (:data:`IGNORED`), and
        per rule that some case of the spec meets (:data:`WARNINGS`)."""
        given = spec.given
        points = [case.params if hasattr(case, "params") else case for case in spec.cases()]
        out = []
        for key, ignores, text in IGNORED:
            hit = [ignores(p) for p in points]
            if key in given and any(hit) and (key in spec.sweep or all(hit)):
                out.append(text)
        return out + [text for rule, text in WARNINGS if any(rule(p, given) for p in points)]

    def is_fast(self, case):
        return case["n"] <= 16 and max(output_times(case)) <= 0.05

    def cost(self, case):
        steps = max(output_times(case)) / (case["dt"] or 0.25 / (np.pi * max(case["peclet"], 1.0)))
        return case["n"] ** 2 * steps * get_method(case["method"]).step_cost

    def expected_order(self, case, variable):
        return None

    # ---------------------------------------------------------------- run
    def run(self, case, cache):
        t_end = max(output_times(case))

        def progress(t, steps):
            report(t, t_end, f"t = {t:.4g} of {t_end:.4g}, {steps} step{'s' if steps != 1 else ''}")

        return run_convection(case, cache, progress)
