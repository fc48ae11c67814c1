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
  8 times); exact on polynomials still. ``true``: on; ``false``: off; ``"auto"`` (the
  default): on purely Lagrangian clouds. It applies to the least-squares methods.
* Time integration: fixed steps ≤ ``dt`` that end, with ``remesh_sync`` (default true),
  on every remesh time; adaptive steps with ``tol > 0``. An output time inside a step
  (``output_step``): ``side`` reaches it by a side step from that step's start, after
  which the run goes on as without it, so the steps and their operators are those of a
  run without outputs; ``cut`` cuts the step to end on it. ``auto`` (the default): side
  with ``dt = 0`` where the operators come back (grids, fixed clouds, reset clouds in a
  steady flow), cut elsewhere. Measured, n = 32, U = 10, to t = 0.6: IDO-SPH reset builds
  26 operators instead of 63 and its time loop is 2.1× faster (err_T 4.0e-6 against
  4.2e-6); on purely Lagrangian clouds, where no operator comes back, a side step is
  built for itself on top of the main step (mado, n = 16, P = 0.02: 3.5 s against 3.0 s).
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
  or ``"disk"`` (radius 0.15 centred at (0.5, 0.75)), carried without diffusion as
  ``material_field`` says. ``"level"`` (the default): a level function whose sign is the
  material; moving particles keep their start's signed distance (purely Lagrangian:
  exact), reset and shift interpolate it (a value fit of the reset's order, no mirror
  images); fd, ido and fixed clouds advect the smooth level function
  (``(r² − R²)/(2R)`` for the disk, ``z − 0.5 − 0.1 sin 2πx`` for the layer) with its
  derivative moments by their own operators (one-sided closures at the walls).
  ``"indicator"``: moving particles keep a 0/1 label (interpolated and rounded at ½ on a
  reset, kept on a shift); fd, ido and fixed clouds advect the indicator smoothed over
  one spacing (all walls even) and classify it at ½. ``label_error`` = the fraction of
  the method's own points (area dx² each) whose label differs from the exact one, the
  initial label at the foot of the backward trajectory through the analytic velocity
  (RK4); NaN without a label. ``area_error`` = the misclassified area on a common lattice
  of 512² cell centres, each method classifying there with its own reconstruction (the
  order-4 least-squares interpolant of its level values, or of its transported field
  through values and, for ido and mado, gradients; marker-in-cell: the nearest marker),
  ``area_error_nearest`` the nearest particle's label instead (particles that carry
  level values).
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
  step ≤ ``dt``, every output time hit exactly (by a side step or a cut step); with ``tol`` > 0 (esdirk3, esdirk4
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

from dataclasses import MISSING, fields

import numpy as np

from mmsph_core.stabilise import applies as stabilise_applies
from pipeline.progress import report
from pipeline.scene import Scene, register_scene
from pipeline.scenes.convection_case import run_convection
from pipeline.scenes.convection_options import PARAMS, CloudOptions, ConvectionCase, RegulariseOptions
from pipeline.variables import VarMeta


def _lagrangian_least_squares_without_the_test(cc: ConvectionCase, given) -> bool:
    """Purely Lagrangian least squares without the sector test (``stabilise = false``).
    Classic SPH is not one: its Laplacian stays stable on a strained cloud (the stored
    materials runs reach t = P, fig2_3's t = 0.3 in the steady flow), only its scatter grows."""
    return (cc.lagrangian and not cc.lattice and stabilise_applies(cc.method.the_method) and cc.flow.peclet > 0
            and not cc.stabilises)


def _remesh_h_unused(cc: ConvectionCase, given) -> bool:
    rg = cc.regularise
    fits = rg.regularise == "reset" or (rg.regularise == "shift" and rg.shift_correction == "fit")
    return rg.remesh_h > 0 and not (cc.cloud.moving and rg.remesh > 0 and fits and not cc.lattice)


#: (parameter, whether a case ignores the value it has, warning): a spec gets the warning
#: when it gives the parameter and some case ignores it, and either no case uses it or it is
#: swept (a grid method then runs one case twice); a value that applies to some method of the
#: spec, as ``moving = true`` to mado beside ido, is no warning
IGNORED = (
    ("noise", lambda cc: cc.lattice and cc.cloud.noise > 0,
     "fd and ido run on the regular lattice: noise is ignored for them"),
    ("moving", lambda cc: cc.lattice and cc.cloud.moving,
     "fd and ido are Eulerian on the grid: moving = true does not apply to them (their cases record moving = 0);"
     " IDO-SPH, the moving multi-moment method, is method = 'mado' with moving = true"),
    ("regularise", lambda cc: (cc.lattice or not cc.cloud.moving) and cc.regularise.regularise != "reset",
     "regularise applies to moving particles only: fd, ido and fixed clouds ignore it"),
    ("markers", lambda cc: not cc.material.jump,
     "markers apply to marker-in-cell, fd with conductivity != 1: the other cases ignore them"),
) + tuple((key, lambda cc: not cc.material.jump,
           f"{key} sets the finite-element reference of a conductivity jump: cases with conductivity = 1 ignore it")
          for key in ("reference_h", "reference_wall_h", "reference_steps"))

#: (rule, warning): a spec gets the warning when one of its cases meets the rule
WARNINGS = (
    (_lagrangian_least_squares_without_the_test,
     "moving least-squares particles without remeshing and without the sector test (stabilise = false): the"
     " stencils degrade as the flow strains the cloud; expect a blow-up after a few strain times"),
    (_remesh_h_unused,
     "remesh_h is used only by moving particles that are reset (or shifted with shift_correction = 'fit'):"
     " it is ignored for the other cases"),
)


@register_scene
class Convection(Scene):
    name = "convection"
    version = "7"  # 2: rounded phase times, GMRES rtol 1e-9, estimated max_cond, n_searches and skin; 3: per-method h; 4: dt = 0 automatic, reversing flows, materials for every method, the sector test; 5: side steps to output times (dt = 0, operators that repeat); 6: the material as a level function, area_error for every material; 7: reset and shift limit each level value to its support's range
    params = PARAMS  # from the typed parts of pipeline.scenes.convection_options
    summary_dims = ("time", "particle")  # particle fields too: the profile figures need them
    share_keys = ("peclet", "period", "label", "conductivity")
    rtol = 1e-5
    #: a carried material's misclassified area is what a materials run is about
    headline = ("err_*", "label_error")
    #: relative tolerance of the stored mean GMRES iteration count: a Krylov solve that meets
    #: its tolerance at k or at k + 1 iterations turns on rounding, so a run's mean moves by
    #: a fraction of an iteration between processes (measured: 58.57 in a two-worker sweep
    #: against 58.10 in a one-worker recheck, a purely Lagrangian n = 64 run) while every
    #: field agrees to 1e-5
    ITERATIONS_RTOL = 0.05
    #: absolute tolerance of a relative error (``err_*``, ``lapT_scatter``) in a row whose
    #: implicit stages were solved by GMRES: its state is converged to a relative residual of
    #: 1e-9, and which iterate meets that turns on the rounding of the machine's BLAS.
    #: Measured: grid IDO at n = 64 (72 iterations per solve) recomputed on another machine
    #: moved err_T by 2e-10 and err_lapT by 8e-10 (3e-4 of an err_T of 7e-7) while every
    #: Nusselt number agreed to 1e-5; ten times the solver's tolerance bounds that
    KRYLOV_ATOL = 1e-8

    def tolerance(self, row, column):
        """The scene's rtol and atol; :attr:`ITERATIONS_RTOL` for ``gmres_iterations``, and
        at least :attr:`KRYLOV_ATOL` for a relative error of a row that used GMRES."""
        base = column.partition("@")[0]
        if base == "gmres_iterations":
            return max(self.rtol, self.ITERATIONS_RTOL), self.atol
        if base.startswith("err_") or base == "lapT_scatter":
            try:
                iterative = float(row.get("gmres_iterations", "nan")) > 0
            except ValueError:
                iterative = False
            if iterative:
                return self.rtol, max(self.atol, self.KRYLOV_ATOL)
        return self.rtol, self.atol

    conventions = __doc__.split("Conventions (also written to every summary's ``conventions`` attribute):")[1].strip()
    variables = {
        "nu_top": VarMeta("1", "Nusselt number at the top plate, -mean dT/dz at z = 1"),
        "nu_bot": VarMeta("1", "Nusselt number at the bottom plate, -mean dT/dz at z = 0"),
        "nu_ref": VarMeta("1", "reference Nusselt number (Galerkin: equal on both plates by symmetry; with a "
                               "conductivity jump the finite-element reference's top plate)"),
        "nu_ref_bot": VarMeta("1", "the finite-element reference's Nusselt number at the bottom plate (conductivity != 1)"),
        "err_nu": VarMeta("1", "relative error of the mean of nu_top and nu_bot against nu_ref (conductivity != 1: the "
                               "larger of err_nu_top and err_nu_bot)"),
        "err_nu_top": VarMeta("1", "relative error of nu_top against the reference's (conductivity != 1)"),
        "err_nu_bot": VarMeta("1", "relative error of nu_bot against the reference's (conductivity != 1)"),
        "mean_T": VarMeta("1", "mean temperature over the particles"),
        "err_T": VarMeta("1", "relative L2 error of T against the reference at the particles"),
        "err_lapT": VarMeta("1", "relative L2 error of the Laplacian of T against the reference at the particles"),
        "lapT_scatter": VarMeta("1", "particle-to-particle noise of the Laplacian of T (see conventions)"),
        "label_error": VarMeta("1", "misclassified area fraction of the passive label, counted at the method's own points (NaN without a label)"),
        "area_error": VarMeta("1", "misclassified area of the material on the lattice of 512 x 512 cell centres, "
                                   "each method classifying with its own reconstruction (the least-squares "
                                   "interpolant of its level values or its transported field; marker-in-cell: the "
                                   "nearest marker)"),
        "area_error_nearest": VarMeta("1", "moving particles that carry level values: area_error with the nearest "
                                           "particle's label instead (the baseline)"),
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
        return ConvectionCase.of(case).problem()

    #: what the choices of stabilise were called before they became booleans
    STABILISE_WORDS = {"off": "false", "sector": "true", "on": "true"}

    def choice_hint(self, key, value):
        if key == "stabilise" and isinstance(value, str) and value.lower() in self.STABILISE_WORDS:
            return f"Write stabilise = {self.STABILISE_WORDS[value.lower()]} (a TOML boolean, no quotes)"
        return None

    def warnings(self, spec):
        """One line per parameter the spec gives that its cases ignore (:data:`IGNORED`), and
        per rule that some case of the spec meets (:data:`WARNINGS`)."""
        given = spec.given
        cases = [ConvectionCase.of(self.case(case.params if hasattr(case, "params") else case))
                 for case in spec.cases()]
        out = []
        for key, ignores, text in IGNORED:
            hit = [ignores(cc) for cc in cases]
            if key in given and any(hit) and (key in spec.sweep or all(hit)):
                out.append(text)
        return out + [text for rule, text in WARNINGS if any(rule(cc, given) for cc in cases)]

    def equivalent(self, case):
        """A grid method (fd, ido) runs on its lattice whatever the cloud's start (noise,
        seed, motion) and regularisation say: those take their defaults."""
        out = dict(case)
        if ConvectionCase.of(self.case(case)).lattice:
            for part in (CloudOptions, RegulariseOptions):
                for f in fields(part):
                    if f.name != "n" and f.name in out and f.default is not MISSING:
                        out[f.name] = f.default
        return out

    def is_fast(self, case):
        cc = ConvectionCase.of(self.case(case))
        # a conductivity jump's finite-element reference takes tens of seconds itself
        return cc.cloud.n <= 16 and max(cc.output_times()) <= 0.05 and not cc.material.jump

    def cost(self, case):
        cc = ConvectionCase.of(self.case(case))
        steps = max(cc.output_times()) / (cc.steps.dt or 0.25 / (np.pi * max(cc.flow.peclet, 1.0)))
        return cc.cloud.n ** 2 * steps * cc.method.the_method.step_cost

    def expected_order(self, case, variable):
        return None

    # ---------------------------------------------------------------- run
    def run(self, case, cache):
        t_end = max(ConvectionCase.of(case).output_times())

        def progress(t, steps):
            report(t, t_end, f"t = {t:.4g} of {t_end:.4g}, {steps} step{'s' if steps != 1 else ''}")

        return run_convection(case, cache, progress)
