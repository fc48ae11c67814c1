"""Scene ``derivatives``: accuracy of derivative operators on (jittered) points (paper section 5, Fig. 1).

One case = one method on one point set: build the operators for the requested targets,
apply them to the exact moments of an analytic field, score each target with the error of
eq 38 over all particles and over the interior.

Conventions (also written to every summary's ``conventions`` attribute):

* Points: ``n`` per side in the unit box ``[0,1]^dim``, cell-centred lattice
  ``x_i = (i + 1/2)/n`` (spacing ``dx = 1/n``), each coordinate jittered by a uniform
  value in ``[-noise dx, noise dx]`` (reflected at the walls). ``fd`` and ``ido`` run on
  the unperturbed lattice: their ``noise_applied`` is 0.
* ``h`` is the smoothing length in particle spacings. Least squares use the support
  radius ``re = support · h · dx`` (default support 3: the paper's ``h = 1.3`` is
  ``re = 3.9 dx``). Classic SPH uses its kernel's own support ``2 h dx``.
* ``k > 0``: lsq, mado and pycompadre use the ``k`` nearest neighbours instead (each
  particle's radius 1.0001 × its k-th distance); ``re`` above still defines the interior
  of the ``_interior`` errors. The other methods ignore ``k``.
* Boundaries: no mirror images; near the walls least-squares neighbourhoods are
  one-sided, FD and IDO use one-sided stencils of the same order, SPH kernels are
  truncated (its known boundary deficiency).
* ``order`` is the Taylor order p of lsq and mado. ``fd`` uses 4th-order stencils for
  p >= 4 and 2nd-order ones otherwise; ``ido`` is the quintic Hermite scheme (4th order)
  whatever p; ``sph`` has no order.
* Errors (eq 38): ``sqrt(Σ (g_i − g_ex,i)² / Σ g_ex,i²)`` over all particles
  (``err_<t>``) and over particles farther than ``re`` from every wall
  (``err_<t>_interior``). A target a method cannot give is NaN.
"""
from __future__ import annotations

import time

import numpy as np

from mmsph_core import Box, FitError, jitter, lattice
from mmsph_core.basis import parse_target
from mmsph_core.diagnostics import rel_l2, rounding_floor
from mmsph_core.fields import make_field
from mmsph_core.methods import METHODS, LeastSquaresSettings, get_method
from mmsph_core.operator import Operator
from pipeline import peers  # noqa: F401  (registers the pycompadre peer among the methods)
from pipeline.memory import PeakMemory
from pipeline.params import Resolution, shared
from pipeline.progress import before_warm_up
from pipeline.scene import Param, Registered, Scene, at_least, between, param_table, register_scene
from pipeline.variables import VarMeta


def _check_function(v):
    try:
        make_field(v, 2)
    except ValueError as e:
        return str(e).split("; allowed")[0]  # what is allowed the spec's error says once
    return None


_check_function.allowed = "'sinsin' or 'poly:D' (D a whole number >= 0)"  # type: ignore[attr-defined]


def _check_targets(v):
    if not v:
        return "must list at least one target"
    for t in v:
        try:
            parse_target(t, 3)
        except ValueError as e:
            return str(e)
    if len(set(v)) != len(v):
        return "lists a target twice"
    return None


_check_targets.allowed = "naming targets such as 'fx', 'fxx', 'fxy', 'lap', 'lap_x'"  # type: ignore[attr-defined]


def resolution(case, dx: float) -> Resolution:
    """How finely a case asks its method to discretise (exact condition numbers, no fd_order:
    the fd stencils' order follows ``order``, the largest accepted condition number 1e10)."""
    return Resolution(order=case["order"], dx=dx, h=case["h"], support=case["support"], weight=case["weight"],
                      kernel=case["kernel"], k=case["k"], cond_max=1e10, fallback=case["fallback"],
                      solver=case["solver"], n=case["n"])


def settings(case, dx: float):
    """The settings of the case's method (its family's: least squares, kernel sums, lattice)."""
    return resolution(case, dx).settings(get_method(case["method"]))


def _points(case, noise: float, cache: dict) -> np.ndarray:
    """The case's points: the lattice of ``n`` per side, jittered by ``noise``; kept in
    ``cache`` for the next cases of the same cloud (the sweep orders them so)."""
    dim, n = case["dim"], case["n"]
    key = (dim, n, noise, case["seed"])
    if cache.get("points_key") != key:
        pts = lattice(n, dim)
        if noise > 0:
            pts = jitter(pts, noise, 1.0 / n, np.random.default_rng(case["seed"]))
        cache.clear()
        cache["points_key"], cache["points"] = key, pts
    return cache["points"]


def _scores(t: str, got, field, pts, interior, A, moments) -> dict:
    """``err_<t>`` over every point and the interior (eq 38), and its rounding floor; NaN
    when the target was not computed (``got`` None)."""
    if got is None:
        return {f"err_{t}": np.nan, f"err_{t}_interior": np.nan, f"round_{t}": np.nan}
    exact = field.target(pts, t)
    return {f"err_{t}": rel_l2(got, exact),
            f"err_{t}_interior": rel_l2(got[interior], exact[interior]) if interior.any() else np.nan,
            f"round_{t}": rounding_floor(A, moments, exact) if A is not None else np.nan}


@register_scene
class Derivatives(Scene):
    name = "derivatives"
    version = "1"
    params = param_table(
        shared("method", choices=Registered(METHODS), doc="derivative operator (Table 1; peers: pycompadre)"),
        shared("n", doc="particles per side (N = n**dim)"),
        shared("h"),
        shared("noise"),
        shared("order"),
        shared("seed", doc="random seed of the jitter (and of poly:D)"),
        Param("dim", int, default=2, check=between(1, 3), doc="space dimension", units="1"),
        Param("function", str, default="sinsin", check=_check_function, doc="test field: \"sinsin\" = prod_k sin(pi x_k) (eq 37), or \"poly:D\" = a polynomial of "
              "total degree D in x - 0.5 (every monomial up to degree D, normal random coefficients drawn "
              "from seed, those of degree D at least 0.5 in magnitude) for exactness tests: lsq and mado "
              "of order >= D reproduce its derivatives to round-off"),
        Param("targets", list, default=["fxx", "lap"], check=_check_targets, sweepable=False, item_type=str,
              doc="derivatives to compute and score"),
        shared("support"),
        Param("k", int, default=0, check=at_least(0),
              doc="least squares on the k nearest neighbours instead of the radius re (0: the radius)", units="1"),
        shared("weight"),
        shared("fallback"),
        shared("kernel"),
        shared("solver"),
    )
    share_keys = ("dim", "n", "noise", "seed", "h", "support", "k")
    conventions = __doc__.split("Conventions (also written to every summary's ``conventions`` attribute):")[1].strip()
    variables = {
        "noise_applied": VarMeta("1", "jitter amplitude actually applied (0: grid methods run on the unperturbed lattice)"),
        "mean_neighbors": VarMeta("1", "mean neighbour count per particle"),
        "max_radius_factor": VarMeta("1", "largest radius enlargement factor"),
        "time_neighbors": VarMeta("s", "wall time of the neighbour search (0 if reused from the previous case)", timing=True),
        "time_weights": VarMeta("s", "wall time of building the stencils (assembly and solve)", timing=True),
        "time_apply": VarMeta("s", "wall time of applying the operators", timing=True),
        "time_build": VarMeta("s", "wall time of building the operators as if alone: neighbour search (even when reused from the previous case) and stencils", timing=True),
        "mem_build_mb": VarMeta("MiB", "peak resident memory of building the operators above the case's start (Linux VmHWM; NaN elsewhere)", timing=True),
    }

    def error_meta(self, target: str, interior: bool) -> VarMeta:
        where = "particles farther than re from the walls" if interior else "all particles"
        return VarMeta("1", f"relative L2 error (eq 38) of {target} over {where}")

    def meta(self, var):
        if var.startswith("round_"):
            return VarMeta("1", f"rounding floor of err_{var[6:]}: u RMS_i(sum_j |A_ij m_j|) / RMS(exact), how far "
                                "floating-point rounding alone can move that error (mmx check's absolute tolerance)")
        if var.startswith("err_"):
            body = var[4:]
            interior = body.endswith("_interior")
            return self.error_meta(body[: -len("_interior")] if interior else body, interior)
        return super().meta(var)

    def check_case(self, case):
        method = get_method(case["method"])
        if case["dim"] not in method.dims:
            return f"method {method.name!r} exists in {', '.join(f'{d}-D' for d in method.dims)} only"
        if case["order"] < method.min_order:
            return f"method {method.name!r} needs order >= {method.min_order}"
        return method.settings_problem(settings(case, 1.0 / case["n"]))

    def unavailable_value(self, key, value):
        if key == "method":
            return get_method(value).unavailable()
        return None

    def warnings(self, spec):
        out = []
        seen = set()
        for case in spec.cases():
            p = case.params
            for t in p["targets"]:
                why = get_method(p["method"]).why_not(t, p["dim"], p["order"])
                key = (p["method"], t, why)
                if why and key not in seen:
                    seen.add(key)
                    out.append(f"{p['method']} cannot give {t} ({why}): err_{t} will be NaN for method={p['method']}")
        methods = [get_method(m) for m in spec.values("method")]
        for m in methods:
            if (why := m.unavailable()):
                out.append(f"{why}: the cases with method={m.name} will be skipped")
        lattice_only = [m.name for m in methods if m.lattice]
        if lattice_only:
            out.append(f"{' and '.join(lattice_only)} run{'s' if len(lattice_only) == 1 else ''} on the unperturbed "
                       "lattice: noise is not applied (noise_applied = 0)")
        return out

    def is_fast(self, case):
        return case["n"] ** case["dim"] <= 80 * 80

    def cost(self, case):
        return float(case["n"] ** case["dim"])

    #: ``mmx check`` accepts err_<t> within this many rounding floors round_<t> (see :meth:`tolerance`)
    ROUNDING_FACTOR = 1.0

    def tolerance(self, row, column):
        """``(rtol, atol)`` for one stored value: the scene's rtol (1e-6), and for an error
        ``err_<t>`` or ``err_<t>_interior`` an absolute tolerance of
        ``ROUNDING_FACTOR · round_<t>``, the row's recorded rounding floor.

        An error sum is known only to within its rounding floor
        (:func:`mmsph_core.diagnostics.rounding_floor`, about u·Σ|a_ij f_j| relative to the
        exact values): the stencil coefficients of a second derivative grow like 1/re² ∝ n²
        while the error falls like n⁻⁴, so at n = 320 the last five digits of err_fxx are
        rounding, and they differ between the compiled kernels, the LAPACK path, chunk
        sizes and CPUs. The floor is a bound, and measured as one: across those code paths
        (compiled lanes, LAPACK, numpy, one thread, small chunks) the spread of every err_*
        of fig1a, fig1b and methods used at most 8.5 % of ``1e-6 |err| + round_<t>``, so the
        factor is 1 (README.md, "How the stored tables are checked")."""
        rtol, atol = self.rtol, self.atol
        if column.startswith("err_"):
            target = column[4:].removesuffix("_interior")
            try:
                floor = float(row.get(f"round_{target}", "nan"))
            except ValueError:
                floor = float("nan")
            if np.isfinite(floor):
                atol = max(atol, self.ROUNDING_FACTOR * floor)
        return rtol, atol

    def expected_order(self, case, variable):
        if not variable.startswith("err_"):
            return None
        t = variable[4:].removesuffix("_interior")
        try:
            return get_method(case["method"]).expected_order(t, case["dim"], case["order"])
        except ValueError:
            return None

    # ---------------------------------------------------------------- run
    def run(self, case, cache):
        import xarray as xr  # here, not at import: mmx scenes and validate stay light
        dim, n = case["dim"], case["n"]
        method = get_method(case["method"])
        # compilation and the peer's start-up are one-off costs of the process, not of the
        # case: done before the first timer, recorded apart (attribute time_compile)
        before_warm_up(method.uses_neighbors)
        t_compile = method.warm_up(dim, case["order"])
        t_start = time.perf_counter()
        dx = 1.0 / n
        noise = 0.0 if method.lattice else case["noise"]
        pts = _points(case, noise, cache)
        field = make_field(case["function"], dim, case["seed"])
        re = case["support"] * case["h"] * dx
        targets = list(case["targets"])
        why_not = {t: method.why_not(t, dim, case["order"]) for t in targets}
        possible = [t for t in targets if why_not[t] is None]
        timings = {"neighbors": 0.0, "weights": 0.0}
        op: Operator | None = None
        failed = 0
        mem = PeakMemory()
        if possible:
            try:
                with mem:
                    op = self._build(method, pts, possible, case, dx, cache)
                timings.update(op.timings)
            except FitError:
                failed = 1
        t0 = time.perf_counter()
        results = {}
        if op is not None:
            moments = np.array([field.target(pts, m) for m in method.moments(dim)])
            for t in possible:
                results[t] = op.apply(t, moments)
        t_apply = time.perf_counter() - t0

        interior = Box.unit(dim).distance_to_wall(pts) > re
        data = {}
        for t in targets:
            data.update(_scores(t, results.get(t), field, pts, interior,
                                op.matrices.get(t) if op is not None else None, moments if op is not None else None))
        d = op.diagnostics if op is not None else None
        data.update({
            "n_particles": len(pts),
            "noise_applied": noise,
            "fit_failed": failed,
            "n_fallback": d.n_fallback if d is not None else 0,
            "min_neighbors": d.min_neighbors if d is not None else 0,
            "mean_neighbors": float(d.n_neighbors.mean()) if d is not None else 0.0,
            "max_cond": d.max_cond if d is not None else np.nan,
            "max_radius_factor": float(d.radius_factor.max()) if d is not None else np.nan,
            "time_neighbors": timings["neighbors"],
            "time_weights": timings["weights"],
            "time_apply": t_apply,
            "time_total": time.perf_counter() - t_start,
            "time_build": timings.get("search", timings["neighbors"]) + timings["weights"],
            "mem_build_mb": mem.extra_mb,
        })
        ds = xr.Dataset({k: ((), v) for k, v in data.items()})
        ds.attrs["time_compile"] = float(t_compile)
        for t in targets:
            if why_not[t]:
                ds[f"err_{t}"].attrs["comment"] = f"NaN: {why_not[t]}"
                ds[f"err_{t}_interior"].attrs["comment"] = f"NaN: {why_not[t]}"
        return ds

    def _build(self, method, pts, targets, case, dx, cache) -> Operator:
        s = settings(case, dx)
        if not (method.uses_neighbors and isinstance(s, LeastSquaresSettings)):
            return method.build(pts, targets, s)
        # methods that fit on neighbour lists share one search per cloud and radius (or k)
        nb_key = ("nb_k", case["k"]) if case["k"] else ("nb", case["support"] * case["h"] * dx)
        t_nb = 0.0
        if nb_key not in cache:
            t0 = time.perf_counter()
            nb = s.neighborhood(pts)
            t_nb = time.perf_counter() - t0
            cache[nb_key] = nb
            cache[("nb_seconds",) + nb_key] = t_nb
        search = cache[("nb_seconds",) + nb_key]  # what the search cost whoever paid it
        op = method.build(pts, targets, s.with_(neighbors=cache[nb_key]))
        op.timings["search"] = search + op.timings["neighbors"]  # own re-queries included
        op.timings["neighbors"] += t_nb  # plus any re-queries of enlarged points inside the fit
        return op
