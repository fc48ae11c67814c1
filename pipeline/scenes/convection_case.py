"""One case of the convection scene: its model from the case's parameters, the run, and
the dataset of what it measured (see :mod:`pipeline.scenes.convection` for the
conventions and the variables)."""
from __future__ import annotations

import time

from typing import TYPE_CHECKING

import numpy as np

from mmsph_core.convection import GridModel, ParticleModel, Reset, Shift, initial_points
from mmsph_core.convection.flow import Flow
from mmsph_core.convection.materials import Material
from mmsph_core.convection.reference import ConvectionReference
from mmsph_core.convection.shifting import min_spacing
from mmsph_core.diagnostics import roughness
from mmsph_core.lsq import compile_kernels
from mmsph_core.march import SimulationError, auto_steps, simulate, stepper_for
from mmsph_core.methods import PAPER_H, get_method
from pipeline.params import build_settings
from pipeline.progress import before_warm_up

if TYPE_CHECKING:  # pragma: no cover
    import xarray as xr

__all__ = ["smoothing_length", "regulariser", "build_model", "flow_of", "material_of", "run_convection",
           "lap_scatter"]


def smoothing_length(case) -> float:
    """The smoothing length of a case in spacings: ``case["h"]``, or, when it is 0, the
    method's measured default (:attr:`Method.lattice_h <mmsph_core.methods.Method>`: mado
    0.7, the others 1.3) on clouds that stay on their lattice (fixed, or reset onto it at
    an interval), ``Method.lagrangian_h`` (mado 1.0, the others 1.3) on purely Lagrangian
    clouds with the sector test (``regularise = "none"`` or ``remesh = 0``), and the paper's
    1.3 otherwise (shifted; Lagrangian without the test). Measured (table ``support_h``): on a fixed
    cloud mado's err_T is 7.7e-4 at h = 0.7 against 1.0e-2 at 1.3 (n = 32); clouds that
    leave the lattice need the wide support (a shifted run blew up at h = 0.7 at n = 16
    and 32, and at 1.0 at n = 32, not at 1.3); lsq (21 unknowns at order 5) blows up at h =
    0.7-1.0 on moving clouds; classic SPH keeps its textbook 1.3."""
    h = float(case["h"])
    if h > 0:
        return h
    method = get_method(case["method"])
    lattice_like = not case["moving"] or (case["regularise"] == "reset" and case["remesh"] > 0)
    if lattice_like:
        return method.lattice_h
    return method.lagrangian_h if stabilises(case) and lagrangian(case) else PAPER_H


def regulariser(case, h: float):
    """The case's regulariser (None: purely Lagrangian, ``regularise = "none"``): every
    ``remesh / (π U)`` time units (0: only the cloud-quality trigger)."""
    if case["regularise"] == "none":
        return None
    U, n = float(case["peclet"]), case["n"]
    dx = 1.0 / n
    every = case["remesh"] / (np.pi * U) if (U > 0 and case["remesh"] > 0) else 0.0
    common = dict(every=every, min_distance=case["regularise_min_distance"], cond_max=case["remesh_cond_max"],
                  radius=case["support"] * (case["remesh_h"] or h) * dx)
    if case["regularise"] == "reset":
        return Reset(**common)
    return Shift(**common, law=case["shift_law"], coef=case["shift_coef"], cap=case["shift_max"],
                 sweeps=case["shift_sweeps"], h=case["shift_h"] * dx, kernel=case["kernel"],
                 correction=case["shift_correction"])


def build_model(case):
    """``(model, h)``: the case's grid or particle model and the smoothing length (in
    spacings) it runs at."""
    n = case["n"]
    dx = 1.0 / n
    method = get_method(case["method"])
    h = smoothing_length(case)
    settings = build_settings(case, dx, h=h, exact_cond=False)
    flow, material = flow_of(case), material_of(case)
    if method.lattice:
        return GridModel(method, n, flow, settings, material=material), h
    model = ParticleModel(method, initial_points(n, case["noise"], case["seed"]), flow, settings,
                          moving=bool(case["moving"]), skin=case["skin"] * dx, regulariser=regulariser(case, h),
                          reuse_phases=case["reuse"], material=material, stabilise=stabilises(case))
    return model, h


def lagrangian(case) -> bool:
    """Purely Lagrangian: moving particles never regularised (``regularise = "none"``, or
    ``remesh = 0`` without a cloud-quality trigger)."""
    return bool(case["moving"]) and (case["regularise"] == "none" or (
        case["remesh"] == 0 and case.get("regularise_min_distance", 0.0) == 0))


def stabilises(case) -> bool:
    """Whether the case's stencils get the sector test: ``stabilise = "sector"``, or ``auto``
    on purely Lagrangian clouds (:func:`lagrangian`)."""
    choice = case.get("stabilise", "off")
    return choice == "sector" or (choice == "auto" and lagrangian(case))


def flow_of(case) -> Flow:
    """The case's flow: amplitude ``peclet``, reversing with ``period`` (0: steady)."""
    return Flow(float(case["peclet"]), float(case.get("period", 0.0)))


def material_of(case) -> Material | None:
    """The case's material: ``label = true`` is the layer, a name is that shape, false none."""
    label = case.get("label", False)
    if label is False:
        return None
    return Material("layer" if label is True else label)


def interval_of(case) -> float:
    """τ, the interval a step plan divides: the remesh interval ``remesh/(πU)`` of reset
    moving clouds, the half strain time ``0.5/(πU)`` otherwise (``1/π²``, the slowest
    diffusion time, at U = 0)."""
    U = float(case["peclet"])
    if U == 0:
        return 1.0 / np.pi**2
    resets = case["moving"] and case["regularise"] == "reset" and case["remesh"] > 0
    return (case["remesh"] if resets else 0.5) / (np.pi * U)


def output_times(case) -> list[float]:
    """The output times in time units: ``output_times``, or with ``time_unit = "period"``
    those fractions of the reversing flow's period."""
    scale = float(case["period"]) if case.get("time_unit", "absolute") == "period" else 1.0
    return [float(t) * scale for t in case["output_times"]]


def integrator_of(case) -> str:
    """The case's integrator: ``integrator``, or for ``auto`` esdirk4 with the automatic
    step and esdirk3 with a given dt."""
    if case["integrator"] != "auto":
        return case["integrator"]
    return "esdirk4" if case["dt"] == 0 else "esdirk3"


def resolve_dt(case) -> tuple[float, int, float, tuple | None]:
    """``(dt, k, norm, built)``: the case's ``dt``, or with ``dt = 0`` the interval over k
    steps (``steps_per_interval``, or :func:`mmsph_core.march.auto_steps` at ``dt_tol``,
    whose error norm is ``norm``, NaN when not estimated, and whose accepted probe's
    ``(model, stepper)``, rewound, is ``built``; else None)."""
    if case["dt"] > 0:
        return float(case["dt"]), 0, float("nan"), None
    tau = interval_of(case)
    if case.get("tol", 0.0) > 0:  # adaptive steps: the controller sizes them, at most the interval
        return tau, 0, float("nan"), None
    if case.get("steps_per_interval", 0) > 0:
        k = int(case["steps_per_interval"])
        return tau / k, k, float("nan"), None

    def build(dt):
        model, _ = build_model(case)
        return model, stepper_for(model, integrator_of(case), dt, case["linear_solver"])

    # the estimate measures T and its moments: a carried material is passive (a sharp indicator
    # advected without diffusion would ask for tiny steps that T does not need)
    n_T = get_method(case["method"]).n_moments(2) * case["n"] ** 2
    k, norm, model, stepper = auto_steps(build, tau, float(case.get("dt_tol", 1.5e-5)), measured=slice(0, n_T))
    model.rewind()
    return tau / k, k, norm, (model, stepper)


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

    SERIES = ("nu_top", "nu_bot", "mean_T", "err_T", "err_lapT", "lapT_scatter", "label_error", "min_spacing")

    def __init__(self, model, ref, times, n):
        self.model, self.ref, self.n = model, ref, n
        N, nt = n * n, len(times)
        self.series = {k: np.full(nt, np.nan) for k in self.SERIES}
        names = ["px", "pz", "T", "lapT", "T_ref", "lapT_ref"]
        self.carries_label = model.material is not None
        names += ["label_carried", "label_exact"] if self.carries_label else []
        names += ["Tx", "Tz"] if model.n_moments >= 3 else []
        self.fields = {k: np.full((nt, N), np.nan) for k in names}
        self.done = 0
        self.seconds = 0.0

    def __call__(self, t, y):
        t0 = time.perf_counter()
        k, model, N, s, f = self.done, self.model, self.n * self.n, self.series, self.fields
        pts = model.positions(t)
        r = self.ref.evaluate(pts, t, ("T", "lapT"))
        T = y[:N]
        lap = model.laplacian(t, y)
        s["nu_top"][k], s["nu_bot"][k] = model.nusselt(t, y, 4 * self.n)
        s["mean_T"][k] = float(T.mean())
        s["err_T"][k] = _rel(T, r["T"])
        s["err_lapT"][k] = _rel(lap, r["lapT"])
        s["lapT_scatter"][k] = lap_scatter(pts, lap, r["lapT"])
        s["min_spacing"][k] = min_spacing(pts) * self.n
        if self.carries_label:
            f["label_exact"][k] = exact = model.material.exact(pts, t, model.flow)
            f["label_carried"][k] = label = model.material_label(t, y)
            s["label_error"][k] = float(np.mean(label != exact))  # misclassified area fraction
        f["px"][k], f["pz"][k] = pts[:, 0], pts[:, 1]
        f["T"][k], f["lapT"][k] = T, lap
        f["T_ref"][k], f["lapT_ref"][k] = r["T"], r["lapT"]
        if "Tx" in f:
            f["Tx"][k], f["Tz"][k] = y[N:2 * N], y[2 * N:3 * N]
        self.done += 1
        self.seconds += time.perf_counter() - t0


def _run(case, ref, dt, times, progress, built=None):
    """March the case's model with steps ≤ dt (``built``: a ``(model, stepper)`` to use,
    rewound): ``(outputs, model, stepper, steps, stats, (blew_up, t_blowup, diagnostic))``."""
    if built is not None:
        model, stepper = built
    else:
        model, _ = build_model(case)
        stepper = stepper_for(model, integrator_of(case), dt, case["linear_solver"])
    out = _Outputs(model, ref, times, case["n"])
    blew, t_blow, diagnostic, steps = 0, np.nan, "", 0
    step_stats = {}
    try:
        steps = simulate(model, stepper, dt, times, out, tol=case.get("tol", 0.0) or None,
                         stats=step_stats, remesh_sync=case.get("remesh_sync", False), on_step=progress)
    except SimulationError as e:
        blew, t_blow, diagnostic = 1, float(e.info.get("time", np.nan)), str(e)
    return out, model, stepper, steps, step_stats, (blew, t_blow, diagnostic)


def _time_reference(case, ref, cache, times):
    """T and Nu at the output times of the case run with ``time_reference`` ESDIRK4 steps per
    interval (kept in ``cache`` for the cases that differ only in their time stepping)."""
    k = int(case["time_reference"])
    fine = dict(case, dt=0.0, steps_per_interval=k, integrator="esdirk4", time_reference=0, tol=0.0)
    key = ("time_reference", tuple(sorted((p, repr(v)) for p, v in fine.items())))
    if key not in cache:
        out = _run(fine, ref, interval_of(fine) / k, times, None)[0]  # steps_per_interval: nothing built
        nu = 0.5 * (out.series["nu_top"] + out.series["nu_bot"])
        cache[key] = (out.fields["T"].copy(), nu)
    return cache[key]


def run_convection(case, cache, progress=None) -> xr.Dataset:
    """Run one case (the reference solution shared through ``cache`` by the cases of one U)
    and return its dataset; ``progress(t, steps)`` is called after every step."""
    import xarray as xr  # here, not at import: mmx scenes and validate stay light
    n, U, P = case["n"], float(case["peclet"]), float(case.get("period", 0.0))
    ref = cache.get(("ref", U, P))
    if ref is None:
        cache.clear()
        ref = cache[("ref", U, P)] = ConvectionReference(U, period=P)
    # every method fits least squares (the Nusselt numbers; remeshing, the particle
    # operators): compiling or loading the kernels is a one-off cost of the process,
    # done before the timers and recorded apart (attribute time_compile)
    before_warm_up()
    t_compile = compile_kernels()
    t_start = time.perf_counter()  # the reference is not part of a method's cost
    dt, k_steps, norm, built = resolve_dt(case)
    t_dt = time.perf_counter() - t_start
    times = output_times(case)
    out, model, stepper, steps, step_stats, (blew, t_blow, diagnostic) = _run(case, ref, dt, times, progress, built)
    nu_ref = np.array([ref.nusselt(t)[0] for t in times])
    total = time.perf_counter() - t_start
    tm = model.timings
    series = out.series
    data = {k: (("time",), v) for k, v in series.items()}
    data["nu_ref"] = (("time",), nu_ref)
    data["err_nu"] = (("time",), np.abs(0.5 * (series["nu_top"] + series["nu_bot"]) - nu_ref) / nu_ref)
    scalars = {
        "n_particles": n * n, "n_steps": steps if not blew else -1, "n_refits": model.n_refits,
        "n_reused": getattr(model, "n_reused", 0),
        "n_remesh": getattr(model, "n_remesh", 0), "n_clipped": model.n_clipped,
        "n_triggered": getattr(model, "n_triggered", 0), "max_shift": getattr(model, "max_shift", 0.0),
        "n_searches": model.n_searches,
        "n_fallback": model.n_fallback_max,
        "min_neighbors": int(model.min_neighbors) if model.min_neighbors < np.iinfo(np.int64).max else 0,
        "max_cond": float(model.max_cond), "blew_up": blew, "t_blowup": t_blow,
        "gmres_iterations": stepper.solver.stats.mean_iterations,
        "time_neighbors": tm.get("neighbors", 0.0), "time_weights": tm.get("weights", 0.0),
        "time_advect": tm.get("advect", 0.0), "time_remesh": tm.get("remesh", 0.0),
        "time_output": out.seconds, "time_total": total, "time_run": total - out.seconds,
    }
    scalars["time_solve"] = max(0.0, total - out.seconds
                                - sum(tm.get(k, 0.0) for k in ("neighbors", "weights", "advect", "remesh")))
    # the cloud-quality and label outputs only where the case regularises by shifting or
    # by cloud quality, or carries a label (skip what a case does not need; the stored
    # tables of the reset runs keep their columns)
    if not (out.carries_label or case["regularise"] == "shift" or case["regularise_min_distance"] > 0):
        for k in ("label_error", "min_spacing"):
            del data[k]
        for k in ("n_triggered", "max_shift"):
            del scalars[k]
    if getattr(model, "stabilise", False) and model.method.uses_neighbors:
        scalars.update(n_stabilised=model.n_stabilised, max_radius_factor=model.max_radius_factor)
    if case["dt"] == 0:  # the step the case chose, and what choosing it cost (part of time_run)
        scalars.update(dt_used=dt, steps_per_interval_used=k_steps, dt_norm=norm, time_dt=t_dt)
    if case.get("time_reference", 0) > 0:
        T_fine, nu_fine = _time_reference(case, ref, cache, times)
        T = out.fields["T"]
        t_rms = np.sqrt(np.mean(out.fields["T_ref"] ** 2, axis=1))
        nu = 0.5 * (series["nu_top"] + series["nu_bot"])
        data["time_err_T"] = (("time",), np.sqrt(np.mean((T - T_fine) ** 2, axis=1)) / t_rms)
        data["time_err_nu"] = (("time",), np.abs(nu - nu_fine) / nu_ref)
    for k, v in scalars.items():
        data[k] = ((), v)
    for k, v in out.fields.items():
        data[k] = (("time", "particle"), v)
    coord = np.array([float(t) for t in case["output_times"]])  # as the spec gives them (absolute or in periods)
    ds = xr.Dataset(data, coords={"time": ("time", coord), "particle": ("particle", np.arange(n * n))})
    ds.attrs["diagnostic"] = diagnostic or "none"
    ds.attrs["moving"] = int(model.moving)
    ds.attrs["time_compile"] = float(t_compile)
    ds.attrs["h_used"] = smoothing_length(case)  # the smoothing length in spacings the case ran at (h = 0: the method's default)
    if case.get("tol", 0.0) > 0:
        ds.attrs["n_rejected"] = int(step_stats.get("rejected", -1))
    return ds
