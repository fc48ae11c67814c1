"""Scene ``inclusion``: steady conduction across a circular inclusion, each method against the exact solution.

One case = one steady solve of ``∇·(κ∇T) = 0`` by one method and interface treatment
(:func:`mmsph_core.inclusion.solve_inclusion`), scored against the exact 2-D Maxwell
(Rayleigh) solution.

Conventions (also written to every summary's ``conventions`` attribute):

* Problem: the unit box, ``κ = k`` (``conductivity``) inside the circle of ``radius`` a about
  (``centre_x``, ``centre_z``), ``κ = 1`` outside; Dirichlet walls carrying the exact T of the uniform
  far field ``T = ½ − (z − c_z)`` disturbed by the circle (:class:`mmsph_core.inclusion.Inclusion`).
  The circle must lie strictly inside the box.
* Points: ``n`` per side, the cell-centred lattice ``x_i = (i + ½)/n`` (spacing ``dx = 1/n``,
  walls half a spacing outside). The meshfree methods (lsq, mado, sph) take it jittered by
  ``noise`` (each coordinate by a uniform value in ``[−noise·dx, noise·dx]``, reflected at the
  walls, seed ``seed``); the grid methods (fd, ido) run on the lattice only, so noise > 0 is
  a spec error for them. The meshfree methods add ``4n`` Dirichlet wall nodes at spacing
  ``dx``; sph mirrors its particles across the walls.
* ``h`` is the smoothing length in spacings (sph: ``h·dx``; least squares: support radius
  ``support·h·dx``). ``h``, ``support``, ``order``, ``one_sided`` = 0 and ``interface =
  "auto"`` mean the method's own default in :mod:`mmsph_core.inclusion` (fd, sph: harmonic
  mean; ido, lsq, mado: one-sided stencils with interface nodes); ``none`` is untreated (κ
  pointwise).
* Measures: ``err_T_max`` and ``err_T_rms``, the largest and the RMS absolute error of T over
  the points (T is O(1): 0 to 1 across the box); ``err_flux``, ``|Q − Q_exact|/|Q_exact|`` of
  the heat through the top wall ``Q = ∫ −κ ∂T/∂z dx`` at z = 1
  (:func:`mmsph_core.inclusion.inclusion_errors`); ``cond1``, the 1-norm condition estimate
  of the assembled matrix with its rows scaled to unit max-norm (Hager–Higham, from random
  start vectors: numpy's global random state is seeded with ``seed`` for the solve, so a
  case repeats its estimate); ``time_build`` and
  ``time_solve``, the assembly and the sparse LU solve (the condition estimate and the
  spectrum excluded).
* Spectrum (``spectrum = true``, up to ``spectrum_limit`` dynamic unknowns): ``max_real_eig``,
  the largest real part of the eigenvalues of the operator that would evolve the point
  moments (interface unknowns eliminated, :func:`mmsph_core.inclusion.dynamic_operator`);
  ≤ 0 means no growing mode. NaN when skipped; the case attribute ``spectrum`` says
  ``dense``, ``off`` or ``skipped: ...``.
* A solve the core refuses (a ``ValueError``: a fit it cannot make, no interface node found;
  a ``SteadyError``: a singular or non-finite system) is a case result: ``solve_failed = 1``,
  every measure NaN, the error in the attributes ``reason``/``error_type`` of ``solve_failed``.
"""
from __future__ import annotations

import time
from contextlib import contextmanager

import numpy as np

from mmsph_core.inclusion import SteadyError, inclusion_errors, max_real_eigenvalue, solve_inclusion
from mmsph_core.lsq import compile_kernels
from pipeline.progress import before_warm_up
from pipeline.scene import Scene, register_scene
from pipeline.scenes.inclusion_options import PARAMS, InclusionCase
from pipeline.variables import VarMeta

__all__ = ["InclusionScene", "UNIT_ROUNDOFF", "measures", "seeded_global_rng"]

UNIT_ROUNDOFF = 2.0 ** -53
#: the measures of a case, in the order of its table's columns (NaN until measured)
_MEASURES = ("err_T_max", "err_T_rms", "err_flux", "heat_top", "cond1", "max_stencil_cond", "max_real_eig",
             "min_abs_eig")


def _stencil_diagnostics(diag: dict) -> tuple[float, int]:
    """The largest condition number of the least-squares stencils (NaN: the method fits
    none) and the number of stencils enlarged, over the blocks the core reports."""
    conds = [v for k, v in diag.items() if k.startswith("max_cond_")]
    grown = [v for k, v in diag.items() if k.startswith("n_enlarged_")]
    return (float(max(conds)) if conds else float("nan")), int(sum(grown))


@contextmanager
def seeded_global_rng(seed: int):
    """Within the block numpy's global random state is seeded with ``seed``, and restored
    after: the condition estimate (scipy's ``onenormest``) starts from random sign vectors
    drawn from it, so without a seed ``cond1`` moves between runs (measured: up to 19 %
    between two recomputations of the stored tables)."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def measures(result, inclusion) -> dict:
    """Every measure of a solved case (module docstring), the spectrum excluded."""
    d = result.diagnostics
    max_cond, n_enlarged = _stencil_diagnostics(d)
    return {**inclusion_errors(result, inclusion), "heat_top": float(result.heat_top),
            "cond1": float(d.get("cond1", np.nan)), "max_stencil_cond": max_cond, "n_enlarged": n_enlarged,
            "n_unknowns": int(result.matrix.shape[0]), "n_dynamic": int(result.n_dynamic),
            "n_interface": int(d.get("n_interface", 0)), "n_slaved": int(d.get("n_slaved", 0)),
            "time_build": float(result.timings["build"]), "time_solve": float(result.timings["solve"])}


@register_scene
class InclusionScene(Scene):
    name = "inclusion"
    version = "1"
    params = PARAMS  # from the typed parts of pipeline.scenes.inclusion_options
    share_keys = ("n", "noise", "seed")
    rtol = 1e-6
    conventions = __doc__.split("Conventions (also written to every summary's ``conventions`` attribute):")[1].strip()
    variables = {
        "err_T_max": VarMeta("1", "largest absolute error of T over the points"),
        "err_T_rms": VarMeta("1", "RMS absolute error of T over the points"),
        "err_flux": VarMeta("1", "relative error of the heat through the top wall"),
        "heat_top": VarMeta("1", "heat through the top wall, integral of -kappa dT/dz at z = 1"),
        "cond1": VarMeta("1", "1-norm condition estimate of the assembled matrix, rows scaled to unit max-norm "
                              "(NaN: conditioning = false)"),
        "max_stencil_cond": VarMeta("1", "largest condition number of a least-squares stencil (NaN: the method "
                                         "fits none)"),
        "n_enlarged": VarMeta("1", "least-squares stencils whose radius was enlarged"),
        "n_unknowns": VarMeta("1", "unknowns of the assembled system (moments of the free points and interface "
                                   "unknowns)"),
        "n_dynamic": VarMeta("1", "unknowns of the dynamic operator: the moments of the points with an equation of "
                                  "their own"),
        "n_interface": VarMeta("1", "interface nodes (one-sided treatment)"),
        "n_slaved": VarMeta("1", "points slaved to the interface (one-sided treatment)"),
        "max_real_eig": VarMeta("1", "largest real part of the eigenvalues of the dynamic operator (<= 0: no "
                                     "growing mode; NaN: not computed)"),
        "min_abs_eig": VarMeta("1", "smallest eigenvalue modulus of the dynamic operator (NaN: not computed)"),
        "solve_failed": VarMeta("1", "1 if the core refused the solve (its measures are then NaN)"),
        "time_build": VarMeta("s", "wall time of assembling the steady system", timing=True),
        "time_solve": VarMeta("s", "wall time of the sparse LU solve (condition estimate excluded)", timing=True),
    }

    def check_case(self, case):
        return InclusionCase.of(case).problem()

    def is_fast(self, case):
        """The default check's subset: n <= 16."""
        return case["n"] <= 16

    def cost(self, case):
        return float(case["n"] ** 2)

    #: ``mmx check`` accepts the errors within this many rounding floors ``cond1 · u`` (see :meth:`tolerance`)
    ROUNDING_FACTOR = 1.0
    #: relative tolerance of the stored condition estimate ``cond1`` (see :meth:`tolerance`)
    COND_RTOL = 0.5

    def tolerance(self, row, column):
        """``(rtol, atol)`` for one stored value: the scene's rtol (1e-6), and for the errors of
        T (``err_T_max``, ``err_T_rms``; T is O(1)) an absolute tolerance of
        ``ROUNDING_FACTOR · cond1 · u`` (``u = 2⁻⁵³``), how far the rounding of a backward-stable
        solve can move T by the row's own condition estimate. Where cond1 is missing or NaN
        the comparison stays relative. ``cond1`` itself within :attr:`COND_RTOL`: it is a
        Hager–Higham estimate (a lower bound of κ₁, usually within a factor 3) whose choice
        of columns is discrete; seeded (:func:`seeded_global_rng`) it repeats exactly on
        one machine, but rounding elsewhere may flip a choice, and unseeded it moved by up to
        19 % between runs. It tells the order of magnitude, not a result."""
        rtol, atol = self.rtol, self.atol
        if column == "cond1":
            return max(rtol, self.COND_RTOL), atol
        if column in ("err_T_max", "err_T_rms"):
            try:
                cond = float(row.get("cond1", "nan"))
            except ValueError:
                cond = float("nan")
            if np.isfinite(cond):
                atol = max(atol, self.ROUNDING_FACTOR * cond * UNIT_ROUNDOFF)
        return rtol, atol

    def run(self, case, cache):
        # the least-squares kernels (the interface fits use them) are compiled or loaded once
        # per process, before the timers (attribute time_compile)
        import xarray as xr  # here, not at import: mmx scenes and validate stay light
        before_warm_up(True)
        t_compile = compile_kernels()
        t0 = time.perf_counter()
        ic = InclusionCase.of(case)
        key = (ic.cloud.n, ic.cloud.noise, ic.cloud.seed)
        if cache.get("points_key") != key:
            cache.clear()
            cache["points_key"], cache["points"] = key, ic.cloud.points()
        pts = cache["points"]
        inclusion = ic.problem_options.inclusion()
        nan = float("nan")
        out = {"n_particles": len(pts), **{k: nan for k in _MEASURES}, "n_enlarged": 0, "n_unknowns": 0,
               "n_dynamic": 0, "n_interface": 0, "n_slaved": 0, "solve_failed": 0, "time_build": nan,
               "time_solve": nan}
        message, kind, spectrum = "none", "none", "skipped: the solve failed"
        try:
            with seeded_global_rng(ic.cloud.seed):
                result = solve_inclusion(ic.method.method, pts, ic.problem_options.material(), inclusion.walls(),
                                         1.0 / ic.cloud.n, interface=ic.method.treatment,
                                         options=ic.method.steady_options())
        except (ValueError, SteadyError) as e:  # the core's well-defined refusals (FitError is a ValueError)
            out["solve_failed"] = 1
            message, kind = str(e), type(e).__name__
        else:
            out.update(measures(result, inclusion))
            spectrum = ic.spectrum.how(result.n_dynamic)
            if spectrum == "dense":
                out["max_real_eig"], out["min_abs_eig"] = max_real_eigenvalue(result)
        out["time_total"] = time.perf_counter() - t0
        ds = xr.Dataset({k: ((), v) for k, v in out.items()})
        ds["solve_failed"].attrs.update(reason=message, error_type=kind)
        ds.attrs.update(treatment=ic.method.treatment, spectrum=spectrum, time_compile=float(t_compile))
        return ds
