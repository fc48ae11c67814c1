"""One case of the convection scene: its run built from the case's typed parts
(:class:`~pipeline.scenes.convection_options.ConvectionCase`), marched, and the dataset of
what it measured (see :mod:`pipeline.scenes.convection` for the conventions and the
variables)."""
from __future__ import annotations

import time
from dataclasses import dataclass
from functools import partial
from typing import TYPE_CHECKING

import numpy as np

from mmsph_core.convection import GridModel, ParticleModel
from mmsph_core.convection.cloud import Cloud, CloudCache, Mover, PhaseCache, SkinLists, Still
from mmsph_core.convection.fe_mesh import project
from mmsph_core.convection.fe_reference import FEReference
from mmsph_core.convection.jump import JumpModel, JumpOptions, one_sided_jump
from mmsph_core.convection.grid_level import LevelGridModel
from mmsph_core.convection.markers import MarkerModel
from mmsph_core.convection.reference import ConvectionReference
from mmsph_core.convection.regularise import MomentFit
from mmsph_core.convection.shifting import min_spacing
from mmsph_core.diagnostics import roughness
from mmsph_core.lsq import compile_kernels
from mmsph_core.march import Course, SimulationError, Steps, auto_steps, simulate
from mmsph_core.points import lattice
from pipeline.progress import before_warm_up
from pipeline.scenes.convection_options import ConvectionCase

if TYPE_CHECKING:  # pragma: no cover
    import xarray as xr

__all__ = ["Run", "build_run", "resolve_dt", "run_convection", "lap_scatter"]


@dataclass
class Run:
    """What marches a case: the model, the integrator with its solver, where the state lives
    and how it moves (:class:`~mmsph_core.march.Course`), and the material to score."""

    model: object
    stepper: object
    course: Course
    material: object = None
    #: the operators come back (constant, or every remesh cycle): side steps to output times pay
    repeats: bool = False

    @property
    def cache(self) -> CloudCache:
        return self.course.start.cache


def _particles(cc: ConvectionCase, method, settings, measure, flow, material):
    """The model, the start and the course of a method on particles."""
    moving = bool(cc.cloud.moving)
    res = cc.resolution
    if cc.material.jump and one_sided_jump(method):
        model = JumpModel(method, flow, settings, measure, kappa=cc.material.conductivity, dx=res.dx,
                          stabilise=cc.stabilises, options=JumpOptions(project=partial(project, material)))
    else:
        model = ParticleModel(method, flow, settings, measure, moving=moving, material=None if moving else material,
                              stabilise=cc.stabilises, kappa=cc.material.conductivity if cc.material.jump else 1.0)
    reg = None
    if moving:
        radius = cc.method.support * (cc.regularise.remesh_h or cc.h) * res.dx
        reg = cc.regularise.regulariser(cc.every, radius, cc.method.kernel, res.dx,
                                        fit=MomentFit(model.n_moments, model.order, measure.weight),
                                        support=model.radius, mover=Mover(flow))
    # the cloud comes back only when it is reset onto its initial positions, in a steady flow
    reuse = bool(cc.cloud.reuse) and reg is not None and reg.repeats and flow.steady
    cache = CloudCache(PhaseCache(enabled=reuse), SkinLists(cc.cloud.skin * res.dx),
                       cyclic=reg is not None and reg.every > 0 and flow.steady)
    carried = {"label": material.initial(cc.cloud.points())} if (material is not None and moving) else {}
    if carried and (material.field == "level" or cc.material.jump):
        # the level value each particle keeps (exact: its start's signed distance)
        carried["level"] = material.level(cc.cloud.points())["d"]
    start = Cloud.initial(cc.cloud.points(), carried, cache)
    motion = reg.mover if reg is not None else (Mover(flow) if moving else Still())
    return model, Course(start, motion, reg)


def build_run(cc: ConvectionCase, dt: float) -> Run:
    """A fresh run of the case with steps of at most ``dt``: the model, its start, the
    motion and the regulariser, and the integrator whose solver is chosen from what the
    model's operators are like over one remesh cycle of ``dt`` steps."""
    method = cc.method.the_method
    res = cc.resolution
    flow, material = cc.flow.flow(), cc.material.material()
    measure = res.least_squares()
    settings = res.settings(method)
    if method.lattice and cc.material.jump:
        # marker-in-cell, or with markers = 0 fd's own advected level function (4 x 4 samples per cell)
        grid = MarkerModel if cc.material.markers > 0 else LevelGridModel
        model = grid(method, cc.cloud.n, flow, settings, measure, material, cc.material.conductivity,
                     cc.material.markers or 4)
        return _run(cc, model, model.traits(), Course(model.start(), Still(), None), material)
    if method.lattice:
        model = GridModel(method, cc.cloud.n, flow, settings, measure, material=material)
        return _run(cc, model, model.traits(), Course(model.start(), Still(), None), material)
    model, course = _particles(cc, method, settings, measure, flow, material)
    reg, cls = course.regulariser, cc.steps.integrator_class
    if not model.moving:
        return _run(cc, model, model.traits(), course, material)
    cycle = int(np.ceil(reg.every / dt)) if reg is not None and reg.every > 0 else 0
    phases = course.start.cache.phases
    if phases.enabled:
        phases.plan(cycle, cls.solves_per_step)
    repeats = phases.enabled and reg.min_distance == 0 and cycle > 0
    return _run(cc, model, model.traits(steps_per_cycle=cycle if repeats else 0), course, material)


def _run(cc: ConvectionCase, model, traits, course, material) -> Run:
    return Run(model, cc.steps.stepper(traits), course, material,
               repeats=traits.constant or traits.steps_per_cycle > 0)


def resolve_dt(cc: ConvectionCase) -> tuple[float, int, float, Run | None]:
    """``(dt, k, norm, run)``: the case's ``dt``, or with ``dt = 0`` the interval over k
    steps (``steps_per_interval``, or :func:`mmsph_core.march.auto_steps` at ``dt_tol``,
    whose error norm is ``norm``, NaN when not estimated, and whose accepted probe's run,
    to run from its start, is ``run``; else None)."""
    st = cc.steps
    if st.dt > 0:
        return float(st.dt), 0, float("nan"), None
    tau = cc.interval
    if st.tol > 0:  # adaptive steps: the controller sizes them, at most the interval
        return tau, 0, float("nan"), None
    if st.steps_per_interval > 0:
        k = int(st.steps_per_interval)
        return tau / k, k, float("nan"), None

    def build(dt):
        run = build_run(cc, dt)
        return run.model, run.stepper, run.course, run

    # the estimate measures T and its moments: a carried material is passive (a sharp indicator
    # advected without diffusion would ask for tiny steps that T does not need)
    n_T = cc.method.the_method.n_moments(2) * cc.cloud.n ** 2
    k, norm, built = auto_steps(build, tau, float(st.dt_tol), measured=slice(0, n_T))
    return tau / k, k, norm, built[3]


def lap_scatter(points: np.ndarray, lap: np.ndarray, lap_ref: np.ndarray) -> float:
    """Particle-to-particle noise of ∇²T: the roughness of its error, relative to RMS(∇²T_ref).

    ``RMS_i(e_i − q_i(x_i)) / RMS_i(∇²T_ref)`` with ``e = ∇²T − ∇²T_ref`` and ``q_i`` the
    least-squares quadratic through e at the 12 nearest other particles
    (:func:`mmsph_core.diagnostics.roughness`): a smooth error does not count, noise does.
    """
    rms = float(np.sqrt(np.mean(lap_ref**2)))
    return roughness(points, lap - lap_ref, k=12, degree=2, relative=False) / rms if rms > 0 else float("nan")


def _rel(a, b):
    den = np.sqrt(np.mean(b**2))
    return float(np.sqrt(np.mean((a - b) ** 2)) / den) if den > 0 else float(np.sqrt(np.mean((a - b) ** 2)))


class _Outputs:
    """What a run measures at each output time (the time series and the particle fields)."""

    SERIES = ("nu_top", "nu_bot", "mean_T", "err_T", "err_lapT", "lapT_scatter", "label_error", "min_spacing",
              "area_error", "area_error_nearest")

    def __init__(self, run: Run, ref, times, n, one_sided: bool = False, area=None):
        self.model, self.material, self.ref, self.n = run.model, run.material, ref, n
        self.one_sided, self.area = one_sided, area
        N, nt = n * n, len(times)
        self.series = {k: np.full(nt, np.nan) for k in self.SERIES}
        names = ["px", "pz", "T", "lapT", "T_ref", "lapT_ref"]
        self.carries_label = self.material is not None
        names += ["label_carried", "label_exact"] if self.carries_label else []
        names += ["Tx", "Tz"] if self.model.n_moments >= 3 else []
        self.fields = {k: np.full((nt, N), np.nan) for k in names}
        self.done = 0
        self.seconds = 0.0

    def __call__(self, cloud: Cloud, y):
        t0 = time.perf_counter()
        k, model, N, s, f = self.done, self.model, self.n * self.n, self.series, self.fields
        t, pts = cloud.t, cloud.x
        if hasattr(model, "complete"):  # moments the state does not march (slaved to an interface)
            y = model.complete(cloud, y)
        r = self.ref.evaluate(pts, t, ("T", "lapT"))
        T = y[:N]
        lap = model.laplacian(cloud, y)
        # with a conductivity jump the fits of the plates' heat see their own material only
        keep = model.material_label(cloud, y) == 0 if self.one_sided else None
        s["nu_top"][k], s["nu_bot"][k] = model.nusselt(cloud, y, 4 * self.n, keep)
        s["mean_T"][k] = float(T.mean())
        s["err_T"][k] = _rel(T, r["T"])
        s["err_lapT"][k] = _rel(lap, r["lapT"])
        s["lapT_scatter"][k] = lap_scatter(pts, lap, r["lapT"])
        s["min_spacing"][k] = min_spacing(pts) * self.n
        if self.area is not None:  # the material judged where a user looks: on a common fine lattice
            grid, exact = self.area.label(t)
            s["area_error"][k] = float(np.mean(model.classify(cloud, y, grid) != exact))
            if "level" in cloud.carried:  # the baseline of particles that carry level values
                s["area_error_nearest"][k] = float(np.mean(model.classify(cloud, y, grid, nearest=True) != exact))
        if self.carries_label:
            f["label_exact"][k] = exact = self.material.exact(pts, t, model.flow)
            f["label_carried"][k] = label = model.material_label(cloud, y)
            s["label_error"][k] = float(np.mean(label != exact))  # misclassified area fraction
        f["px"][k], f["pz"][k] = pts[:, 0], pts[:, 1]
        f["T"][k], f["lapT"][k] = T, lap
        f["T_ref"][k], f["lapT_ref"][k] = r["T"], r["lapT"]
        if "Tx" in f:
            f["Tx"][k], f["Tz"][k] = y[N:2 * N], y[2 * N:3 * N]
        self.done += 1
        self.seconds += time.perf_counter() - t0


#: the common lattice of the misclassified area, cells per side
AREA_LATTICE = 512


class _JumpReference:
    """The finite-element reference of a conductivity jump, as the outputs ask for it: T at
    points (the Laplacian NaN: it jumps with κ) and the Nusselt numbers of both plates."""

    def __init__(self, cc: ConvectionCase):
        m = cc.material
        self.fe = FEReference(cc.flow.flow(), m.material(), m.conductivity, h=m.reference_h,
                              wall_h=m.reference_wall_h or None, steps=m.reference_steps)
        self.fe.solve(cc.output_times())

    def evaluate(self, points, t, fields=("T",)):
        T = self.fe.evaluate(points, t)
        return {"T": T, "lapT": np.full_like(T, np.nan)}

    def nusselt(self, t):
        return self.fe.nusselt(t)



class _AreaLattice:
    """The common lattice of :data:`AREA_LATTICE`² cell centres and the exact material
    there at each time asked for (kept), where every method's material is judged."""

    def __init__(self, material, flow):
        self.material, self.flow = material, flow
        self.points = lattice(AREA_LATTICE, 2)
        self._exact: dict[float, np.ndarray] = {}

    def label(self, t):
        """``(points, exact material)`` at time t."""
        key = float(t)
        if key not in self._exact:
            self._exact[key] = self.material.exact_banded(self.points, t, self.flow, max_cfl=0.01)
        return self.points, self._exact[key]


def _area_lattice(cc: ConvectionCase, cache):
    """The case's :class:`_AreaLattice` (shared through ``cache`` with the cases of the same
    flow and shape), or None without a material."""
    material = cc.material.material()
    if material is None:
        return None
    key = ("area", cc.flow.peclet, cc.flow.period, material.shape)
    if key not in cache:
        cache[key] = _AreaLattice(material, cc.flow.flow())
    return cache[key]


#: references a scene cache holds (then it starts afresh): a check of several tables may
#: come back to the problem of the table before last
_KEPT_REFERENCES = 2


def _reference(cc: ConvectionCase, cache):
    """The reference of the case, shared through ``cache`` by the cases of one problem: the
    spectral one, or with a conductivity jump the finite-element one (at most
    :data:`_KEPT_REFERENCES` problems kept)."""
    U, P, m = cc.flow.peclet, cc.flow.period, cc.material
    key = ("ref", U, P) if not m.jump else ("jump", U, P, m.label, m.conductivity, m.reference_h,
                                            m.reference_wall_h, m.reference_steps, tuple(cc.output_times()))
    ref = cache.get(key)
    if ref is None:
        if sum(k[0] in ("ref", "jump") for k in cache) >= _KEPT_REFERENCES:
            cache.clear()
        ref = cache[key] = _JumpReference(cc) if m.jump else ConvectionReference(U, period=P)
    return ref


def _nusselt_errors(cc: ConvectionCase, ref, times, series) -> dict:
    """``nu_ref`` and ``err_nu``; with a conductivity jump (the plates differ) also the bottom
    plate's reference and each plate's error, ``err_nu`` the larger."""
    nu = np.array([ref.nusselt(t) for t in times]).reshape(len(times), 2)
    if not cc.material.jump:
        nu_ref = nu[:, 0]
        return {"nu_ref": (("time",), nu_ref),
                "err_nu": (("time",), np.abs(0.5 * (series["nu_top"] + series["nu_bot"]) - nu_ref) / nu_ref)}
    top = np.abs(series["nu_top"] - nu[:, 0]) / nu[:, 0]
    bot = np.abs(series["nu_bot"] - nu[:, 1]) / nu[:, 1]
    return {"nu_ref": (("time",), nu[:, 0]), "nu_ref_bot": (("time",), nu[:, 1]), "err_nu_top": (("time",), top),
            "err_nu_bot": (("time",), bot), "err_nu": (("time",), np.maximum(top, bot))}


def _march(cc: ConvectionCase, run: Run, ref, dt, progress, area=None):
    """March the run with steps ≤ dt from its start: ``(outputs, stats, (blew_up,
    t_blowup, diagnostic))``; ``area``: the :class:`_AreaLattice` to judge the material on."""
    out = _Outputs(run, ref, cc.output_times(), cc.cloud.n, one_sided=cc.material.jump, area=area)
    blew, t_blow, diagnostic = 0, np.nan, ""
    stats = {"steps": 0}
    steps = Steps(dt, tol=cc.steps.tol, sync=cc.steps.remesh_sync, side_steps=cc.steps.side_steps(run.repeats))
    try:
        stats = simulate(run.model, run.stepper, steps, cc.output_times(), out, run.course, on_step=progress)
    except SimulationError as e:
        blew, t_blow, diagnostic = 1, float(e.info.get("time", np.nan)), str(e)
    return out, stats, (blew, t_blow, diagnostic)


def _time_reference(case, cc: ConvectionCase, ref, cache):
    """T and Nu at the output times of the case run with ``time_reference`` ESDIRK4 steps per
    interval (kept in ``cache`` for the cases that differ only in their time stepping)."""
    k = int(cc.steps.time_reference)
    fine = dict(case, dt=0.0, steps_per_interval=k, integrator="esdirk4", time_reference=0, tol=0.0)
    key = ("time_reference", tuple(sorted((p, repr(v)) for p, v in fine.items())))
    if key not in cache:
        fc = ConvectionCase.of(fine)
        dt = fc.interval / k
        out = _march(fc, build_run(fc, dt), ref, dt, None)[0]
        nu = 0.5 * (out.series["nu_top"] + out.series["nu_bot"])
        cache[key] = (out.fields["T"].copy(), nu)
    return cache[key]


def _counts(cc: ConvectionCase, run: Run, stats, blown: tuple) -> dict:
    """The run's counters and timings (see the scene's variables)."""
    model, reg, motion = run.model, run.course.regulariser, run.course.motion
    cache, tm = run.cache, model.timings
    fit_reused = reg.fit.n_reused if reg is not None else 0
    searches = 0 if cc.lattice else (cache.neighbors.n_builds if cache.neighbors.skin > 0 else model.n_refits)
    out = {
        "n_particles": cc.cloud.n ** 2, "n_steps": stats["steps"] if not blown[0] else -1, "n_refits": model.n_refits,
        "n_reused": getattr(model, "n_reused", 0) + fit_reused,
        "n_remesh": reg.n_applied if reg is not None else 0, "n_clipped": motion.n_clipped,
        "n_triggered": reg.n_triggered if reg is not None else 0, "max_shift": getattr(reg, "max_shift", 0.0),
        "n_searches": searches, "n_fallback": model.n_fallback_max,
        "min_neighbors": int(model.min_neighbors) if model.min_neighbors < np.iinfo(np.int64).max else 0,
        "max_cond": float(model.max_cond), "blew_up": blown[0], "t_blowup": blown[1],
        "gmres_iterations": run.stepper.solver.stats.mean_iterations,
        "time_neighbors": tm.get("neighbors", 0.0) + cache.neighbors.seconds, "time_weights": tm.get("weights", 0.0),
        "time_advect": motion.seconds + (model.markers.seconds if isinstance(model, MarkerModel) else 0.0), "time_remesh": reg.seconds if reg is not None else 0.0,
    }
    return out


def _stabilised(cc: ConvectionCase, run: Run) -> dict:
    """What the sector test did (stencils refitted, the largest factor on a radius), where it ran."""
    model = run.model
    if cc.stabilises:
        return {"n_stabilised": model.n_stabilised, "max_radius_factor": model.max_radius_factor}
    return {}


def run_convection(case, cache, progress=None) -> xr.Dataset:
    """Run one case (the reference solution shared through ``cache`` by the cases of one U)
    and return its dataset; ``progress(t, steps)`` is called after every step."""
    import xarray as xr  # here, not at import: mmx scenes and validate stay light
    cc = ConvectionCase.of(case)
    n, U, P = cc.cloud.n, cc.flow.peclet, cc.flow.period
    ref = _reference(cc, cache)
    # every method fits least squares (the Nusselt numbers; remeshing, the particle
    # operators): compiling or loading the kernels is a one-off cost of the process,
    # done before the timers and recorded apart (attribute time_compile)
    before_warm_up()
    t_compile = compile_kernels()
    t_start = time.perf_counter()  # the reference is not part of a method's cost
    dt, k_steps, norm, run = resolve_dt(cc)
    t_dt = time.perf_counter() - t_start
    run = run if run is not None else build_run(cc, dt)
    times = cc.output_times()
    out, stats, (blew, t_blow, diagnostic) = _march(cc, run, ref, dt, progress, _area_lattice(cc, cache))
    total = time.perf_counter() - t_start
    series = out.series
    data = {k: (("time",), v) for k, v in series.items()}
    data.update(_nusselt_errors(cc, ref, times, series))
    scalars = _counts(cc, run, stats, (blew, t_blow))
    scalars.update(time_output=out.seconds, time_total=total, time_run=total - out.seconds)
    scalars["time_solve"] = max(0.0, total - out.seconds - sum(scalars[k] for k in (
        "time_neighbors", "time_weights", "time_advect", "time_remesh")))
    # the cloud-quality and label outputs only where the case regularises by shifting or
    # by cloud quality, or carries a label (skip what a case does not need; the stored
    # tables of the reset runs keep their columns)
    if cc.material.jump:  # the reference has no Laplacian across the jump
        for k in ("err_lapT", "lapT_scatter"):
            del data[k]
        del out.fields["lapT_ref"]
    material = cc.material.material()
    if material is None:
        del data["area_error"]
    if not (material is not None and cc.moving and (material.field == "level" or cc.material.jump)):
        del data["area_error_nearest"]  # the baseline of particles that carry level values
    rg = cc.regularise
    if not (out.carries_label or rg.regularise == "shift" or rg.regularise_min_distance > 0):
        for k in ("label_error", "min_spacing"):
            del data[k]
        for k in ("n_triggered", "max_shift"):
            del scalars[k]
    scalars.update(_stabilised(cc, run))
    if cc.steps.dt == 0:  # the step the case chose, and what choosing it cost (part of time_run)
        scalars.update(dt_used=dt, steps_per_interval_used=k_steps, dt_norm=norm, time_dt=t_dt)
    if cc.steps.time_reference > 0:
        T_fine, nu_fine = _time_reference(case, cc, ref, cache)
        t_rms = np.sqrt(np.mean(out.fields["T_ref"] ** 2, axis=1))
        nu = 0.5 * (series["nu_top"] + series["nu_bot"])
        data["time_err_T"] = (("time",), np.sqrt(np.mean((out.fields["T"] - T_fine) ** 2, axis=1)) / t_rms)
        data["time_err_nu"] = (("time",), np.abs(nu - nu_fine) / data["nu_ref"][1])
    for k, v in scalars.items():
        data[k] = ((), v)
    for k, v in out.fields.items():
        data[k] = (("time", "particle"), v)
    coord = np.array([float(t) for t in cc.output.output_times])  # as the spec gives them (absolute or in periods)
    ds = xr.Dataset(data, coords={"time": ("time", coord), "particle": ("particle", np.arange(n * n))})
    ds.attrs.update(diagnostic=diagnostic or "none", moving=int(run.model.moving), time_compile=float(t_compile),
                    h_used=cc.h)  # the smoothing length in spacings the case ran at (h = 0: the method's default)
    if cc.steps.tol > 0:
        ds.attrs["n_rejected"] = int(stats.get("rejected", -1))
    return ds
