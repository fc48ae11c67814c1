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
import xarray as xr

from mmsph_core import Box, FitError, fit, jitter, lattice
from mmsph_core.basis import parse_target
from mmsph_core.diagnostics import rel_l2
from mmsph_core.fields import make_field
from mmsph_core.grid import fd_operators, ido_operators
from mmsph_core.lsq import Operator, compile_kernels
from mmsph_core.neighbors import find_neighbors
from mmsph_core.sph import NotAvailable, SPH_TARGETS, sph_operators
from mmsph_core.weights import KERNELS, WEIGHTS
from pipeline import peers
from pipeline.memory import PeakMemory
from pipeline.scene import Param, Scene, at_least, between, greater_than, param_table, register_scene
from pipeline.variables import VarMeta

METHODS = ("fd", "ido", "lsq", "mado", "sph", "pycompadre")
GRID_METHODS = ("fd", "ido")
IDO_TARGETS = {1: ("f", "fx", "fxx", "fxxx", "lap", "lap_x"),
               2: ("f", "fx", "fy", "fxx", "fyy", "lap", "fxxx", "fyyy", "fxyy", "fxxy", "lap_x", "lap_y")}


def _check_function(v):
    try:
        make_field(v, 2)
    except ValueError as e:
        return str(e)
    return None


_check_function.allowed = "'sinsin' or 'poly:D'"  # type: ignore[attr-defined]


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


_check_targets.allowed = "names such as 'fx', 'fxx', 'fxy', 'lap', 'lap_x'"  # type: ignore[attr-defined]


def unavailable(method: str, target: str, dim: int, order: int) -> str | None:
    """Why ``method`` cannot give ``target`` (None if it can)."""
    try:
        alpha = parse_target(target, dim)
    except ValueError as e:
        return str(e)
    deg = max(sum(a) for a in alpha)
    if method == "pycompadre" and target not in peers.PYCOMPADRE_TARGETS:
        return f"the pycompadre peer gives only {', '.join(peers.PYCOMPADRE_TARGETS)}"
    if method == "sph" and target not in SPH_TARGETS(dim):
        return f"classic SPH gives only {', '.join(SPH_TARGETS(dim))}"
    if method == "ido" and target not in IDO_TARGETS.get(dim, ()):
        return f"ido in {dim}-D gives only {', '.join(IDO_TARGETS.get(dim, ())) or 'nothing (1-D and 2-D only)'}"
    if method in ("lsq", "mado", "pycompadre") and deg > order:
        return f"{method} of order {order} gives derivatives up to order {order}, {target} needs {deg}"
    return None


def _warm_up(method: str, dim: int, order: int) -> float:
    """One-off work before any timer starts: compile (or load from numba's cache) every
    least-squares kernel for lsq and mado (:func:`mmsph_core.lsq.compile_kernels`), start
    pycompadre and check its layout for the peer (:func:`pipeline.peers.warm_up`). Returns
    the seconds this took, 0.0 when it was done before in this process (the case attribute
    ``time_compile``)."""
    seconds = 0.0
    if method in ("lsq", "mado"):
        seconds += compile_kernels()
    if method == "pycompadre" and order >= 2 and dim in peers.PYCOMPADRE_DIMS:
        seconds += peers.warm_up(order, dim)
    return seconds


@register_scene
class Derivatives(Scene):
    name = "derivatives"
    version = "1"
    params = param_table(
        Param("method", str, default="lsq", choices=METHODS, doc="derivative operator (Table 1)"),
        Param("n", int, default=40, check=at_least(2), doc="particles per side (N = n**dim)", units="1"),
        Param("h", float, default=1.3, check=greater_than(0), doc="smoothing length in particle spacings", units="1"),
        Param("noise", float, default=0.2, check=between(0.0, 0.5), doc="jitter amplitude as a fraction of the spacing", units="1"),
        Param("order", int, default=5, check=at_least(1), doc="Taylor order p", units="1"),
        Param("seed", int, default=0, check=at_least(0), doc="random seed of the jitter (and of poly:D)", units="1"),
        Param("dim", int, default=2, check=between(1, 3), doc="space dimension", units="1"),
        Param("function", str, default="sinsin", check=_check_function, doc="test field: \"sinsin\" = prod_k sin(pi x_k) (eq 37), or \"poly:D\" = a polynomial of "
              "total degree D in x - 0.5 (every monomial up to degree D, normal random coefficients drawn "
              "from seed, those of degree D at least 0.5 in magnitude) for exactness tests: lsq and mado "
              "of order >= D reproduce its derivatives to round-off"),
        Param("targets", list, default=["fxx", "lap"], check=_check_targets, sweepable=False, item_type=str,
              doc="derivatives to compute and score"),
        Param("support", float, default=3.0, check=greater_than(0), doc="least-squares support radius re / (h dx)", units="1"),
        Param("k", int, default=0, check=at_least(0),
              doc="least squares on the k nearest neighbours instead of the radius re (0: the radius)", units="1"),
        Param("weight", str, default="quadratic", choices=tuple(WEIGHTS), doc="least-squares weight function"),
        Param("fallback", str, default="enlarge", choices=("enlarge", "error"), doc="what to do with ill-conditioned neighbourhoods"),
        Param("kernel", str, default="cubic", choices=tuple(KERNELS), doc="classic SPH kernel"),
        Param("solver", str, default="qr", choices=("qr", "cholesky"), doc="least-squares solver"),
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
        if var.startswith("err_"):
            body = var[4:]
            interior = body.endswith("_interior")
            return self.error_meta(body[: -len("_interior")] if interior else body, interior)
        return super().meta(var)

    def check_case(self, case):
        if case["method"] == "ido" and case["dim"] == 3:
            return "method 'ido' exists in 1-D and 2-D only"
        if case["method"] == "mado" and case["order"] < 2:
            return "method 'mado' needs order >= 2 (orders 0 and 1 are its data)"
        if case["method"] == "pycompadre" and case["dim"] not in peers.PYCOMPADRE_DIMS:
            return "the pycompadre peer is wired for dim = 2 and 3 only"
        if case["method"] == "pycompadre" and case["order"] < 2:
            return "the pycompadre peer needs order >= 2"
        if case["method"] == "pycompadre" and case["weight"] != "quadratic":
            return "the pycompadre peer is wired for the quadratic weight only"
        return None

    def unavailable_value(self, key, value):
        if key == "method" and value == "pycompadre" and not peers.have_pycompadre():
            return f"pycompadre is not installed ({peers.PYCOMPADRE_HINT})"
        return None

    def warnings(self, spec):
        out = []
        methods = spec.sweep.get("method", [spec.params.get("method", "lsq")])
        cases = spec.cases()
        seen = set()
        for case in cases:
            p = case.params if hasattr(case, "params") else case
            for t in p["targets"]:
                why = unavailable(p["method"], t, p["dim"], p["order"])
                key = (p["method"], t, why)
                if why and key not in seen:
                    seen.add(key)
                    out.append(f"{p['method']} cannot give {t} ({why}): err_{t} will be NaN for method={p['method']}")
        if "pycompadre" in methods and (why := self.unavailable_value("method", "pycompadre")):
            out.append(f"{why}: the cases with method=pycompadre will be skipped")
        if any(m in GRID_METHODS for m in methods):
            out.append("fd and ido run on the unperturbed lattice: noise is not applied to them (noise_applied = 0)")
        return out

    def is_fast(self, case):
        return case["n"] ** case["dim"] <= 80 * 80

    def cost(self, case):
        return float(case["n"] ** case["dim"])

    #: rows whose worst point has condition number κ₂ may move by up to this many units of
    #: u·κ₂ (u = 2**-53) between code paths and machines (see :meth:`tolerance`)
    COND_TOLERANCE_FACTOR = 100.0

    def tolerance(self, row):
        """``rtol = max(1e-6, COND_TOLERANCE_FACTOR · u · max_cond)`` for a stored row.

        An error sum dominated by a few ill-conditioned points (lsq's enlarged boundary
        points at n = 320, κ₂ up to 1e10) moves with the rounding of those points'
        stencils, which the QR solve bounds by about u·κ₂ relative; the order of the
        floating-point operations differs between the compiled kernels, the LAPACK path
        and CPUs with other vector widths. The factor was measured: across those code paths
        the relative spread of every err_* value of fig1a, fig1b and methods stayed below
        that bound (README, "Stored tables and their tolerances").
        """
        try:
            cond = float(row.get("max_cond", "nan"))
        except ValueError:
            cond = float("nan")
        if not np.isfinite(cond):
            return self.rtol, self.atol
        return max(self.rtol, self.COND_TOLERANCE_FACTOR * 2.0**-53 * cond), self.atol

    def expected_order(self, case, variable):
        m, p = case["method"], case["order"]
        if not variable.startswith("err_"):
            return None
        t = variable[4:].removesuffix("_interior")
        try:
            deg = max(sum(a) for a in parse_target(t, case["dim"]))
        except ValueError:
            return None
        if m in ("lsq", "mado"):
            return p + 1 - deg
        if m == "fd":
            return 4 if p >= 4 else 2
        if m == "ido":
            return 4
        return None

    # ---------------------------------------------------------------- run
    def run(self, case, cache):
        dim, n, method = case["dim"], case["n"], case["method"]
        # compilation and the peer's start-up are one-off costs of the process, not of the
        # case: done before the first timer, recorded apart (attribute time_compile)
        t_compile = _warm_up(method, dim, case["order"])
        t_start = time.perf_counter()
        dx = 1.0 / n
        grid = method in GRID_METHODS
        noise = 0.0 if grid else case["noise"]
        key = (dim, n, noise, case["seed"])
        if cache.get("points_key") != key:
            pts = lattice(n, dim)
            if noise > 0:
                pts = jitter(pts, noise, dx, np.random.default_rng(case["seed"]))
            cache.clear()
            cache["points_key"], cache["points"] = key, pts
        pts = cache["points"]
        field = make_field(case["function"], dim, case["seed"])
        re = case["support"] * case["h"] * dx
        targets = list(case["targets"])
        possible = [t for t in targets if unavailable(method, t, dim, case["order"]) is None]
        timings = {"neighbors": 0.0, "weights": 0.0}
        op: Operator | None = None
        failed = 0
        mem = PeakMemory()
        if possible:
            try:
                with mem:
                    op = self._build(method, pts, possible, case, re, dx, cache)
                timings.update(op.timings)
            except FitError:
                failed = 1
        t0 = time.perf_counter()
        results = {}
        if op is not None:
            moments = field.moments(pts, op.n_moments) if op.n_moments <= 1 + dim else None
            if method == "ido" and dim == 2:
                moments = np.concatenate([field.moments(pts, 3), [field.derivative(pts, (1, 1))]])
            for t in possible:
                results[t] = op.apply(t, moments)
        t_apply = time.perf_counter() - t0

        interior = Box.unit(dim).distance_to_wall(pts) > re
        data = {}
        for t in targets:
            if t in results:
                exact = field.target(pts, t)
                got = results[t]
                data[f"err_{t}"] = rel_l2(got, exact)
                data[f"err_{t}_interior"] = rel_l2(got[interior], exact[interior]) if interior.any() else np.nan
            else:
                data[f"err_{t}"] = np.nan
                data[f"err_{t}_interior"] = np.nan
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
            why = unavailable(method, t, dim, case["order"])
            if why:
                ds[f"err_{t}"].attrs["comment"] = f"NaN: {why}"
                ds[f"err_{t}_interior"].attrs["comment"] = f"NaN: {why}"
        return ds

    def _build(self, method, pts, targets, case, re, dx, cache) -> Operator:
        dim, n = case["dim"], case["n"]
        if method in ("lsq", "mado", "pycompadre"):
            # lsq and mado on the same cloud and radius (or k) share one neighbour search
            k = case["k"]
            nb_key = ("nb", re) if k == 0 else ("nb_k", k)
            t_nb = 0.0
            if nb_key not in cache:
                t0 = time.perf_counter()
                nb = find_neighbors(pts, radius=re) if k == 0 else find_neighbors(pts, k=k)
                t_nb = time.perf_counter() - t0
                cache[nb_key] = nb
                cache[("nb_seconds",) + nb_key] = t_nb
            search = cache[("nb_seconds",) + nb_key]  # what the search cost whoever paid it
            if method == "pycompadre":
                # the peer on the same points, order, weight and neighbour lists as lsq
                op = peers.gmls_operator(pts, targets, case["order"], cache[nb_key].radius, cache[nb_key])
                op.timings["neighbors"] += t_nb
                op.timings["search"] = search
                return op
            op = fit(pts, targets, case["order"], "value" if method == "lsq" else "value+gradient",
                     weight=case["weight"], fallback=case["fallback"], solver=case["solver"],
                     neighborhood=cache[nb_key], method=method)
            op.timings["search"] = search + op.timings["neighbors"]  # own re-queries included
            op.timings["neighbors"] += t_nb  # plus any re-queries of enlarged points inside fit
            return op
        if method == "sph":
            return sph_operators(pts, targets, h=case["h"] * dx, kernel=case["kernel"])
        t0 = time.perf_counter()
        if method == "fd":
            ops = fd_operators(n, dim, targets, order=4 if case["order"] >= 4 else 2, closure="one-sided")
            n_mom = 1
        else:
            ops = ido_operators(n, dim, targets, closure="one-sided")
            n_mom = 2 if dim == 1 else 4
        return Operator(method=method, dim=dim, n_moments=n_mom,
                        matrices={t: A for t, (A, c) in ops.items()},
                        offsets={t: c for t, (A, c) in ops.items()},
                        timings={"neighbors": 0.0, "weights": time.perf_counter() - t0})

