"""Scene ``stability``: numerical stability of the assembled diffusion operators on stress point sets.

One case = one method on one point set: build the Laplacian with the convection scene's
mirror walls (Dirichlet plates odd, side walls even; the homogeneous version, wall values
0, for the spectrum), then measure

* ``err_lap``: relative L2 error of ∇²f for ``f = 1 − y + cos πx sin πy`` (a field with the
  walls' symmetry, so the mirror closure is exact) over all points;
* conditioning: ``max_cond``, ``n_fallback``, ``min_neighbors``; ``fit_failed = 1`` when
  the fit raised (``fallback = "error"`` or a neighbourhood beyond rescue) — a
  well-defined error instead of an answer;
* ``max_real_eig``: the largest real part of the spectrum of the semi-discrete diffusion
  operator (``lsq``/``sph``: the Laplacian; ``mado``: the block operator of
  ``d(T, T_x, T_y)/dt = (∇²T, ∂_x∇²T, ∂_y∇²T)``), from ARPACK (``eigs``, which='LR').
  Positive means the semi-discrete diffusion grows;
* ``dt_pred``: the largest explicit (Heun, ``rk2``) step allowed by the whole spectrum
  (dense eigenvalues; 0 if an eigenvalue has positive real part), and ``dt_meas``: the
  largest step found by bisection (12 halvings) for which 400 Heun steps from random
  data do not grow the state by more than 10×.

``points = "reversing"`` is the convection scene's particle cloud in its reversing flow:
the cell-centred lattice (jittered by ``noise`` with the same ``seed``) moved by the exact
flow map of ``u(x) cos(πt/P)`` at ``U = peclet`` to ``t = phase · P`` (``period`` P): the
cloud is most strained at ``phase = 0.5`` and back on its start at 0 and 1. ``stabilise =
true`` applies the sector test of :mod:`mmsph_core.stabilise` (what purely Lagrangian
convection runs use) to both operators, so the spectrum shown is that of the operator a
run would step with (the reversing cloud's operators are built as a convection run builds
them, with estimated condition numbers); the case attribute ``n_stabilised`` counts the
refitted stencils.

The spectrum (``max_real_eig``, ``dt_pred``, ``dt_meas``) is skipped, NaN, when
``spectrum = false`` or when the operator has more than ``spectrum_limit`` unknowns
(0: no limit); the case attribute ``spectrum`` says which of ``dense``, ``arpack`` or
``skipped ...`` applied.

A request the fit cannot satisfy (order 1 gives no Laplacian; ``mado`` needs order ≥ 3,
since its block operator holds the third derivatives ``∂_x∇²``, ``∂_y∇²``) or a
neighbourhood beyond rescue is a case result, not a crash: ``fit_failed = 1``, every
measure NaN, and the error (``FitError`` or ``ValueError`` raised by the fit) in the case
attribute ``fit_error`` and in the attributes ``reason``/``error_type`` of ``fit_failed``.

Hyperviscosity (``hyperviscosity = ε``, 0 = off): the assembled operator ``L`` is replaced
by ``L − ε dx² L·L`` (an added ``−ε dx² ∇⁴``, consistent, with a relative error
``ε dx² 2π²`` on this field). For ``mado`` it is applied to the whole block operator
``A`` (``A − ε dx² A·A``): ``A`` maps the moments ``(T, T_x, T_y)`` to the moments of ``∇²T``,
so ``A·A`` maps them to the moments of ``∇⁴T`` and the value and gradient moments keep
evolving consistently (a term on the value block alone would need ``∇⁴T`` from ``L·A``
and leave ``T_x`` evolving without it). The inner application uses the homogeneous
operator (``∇²f`` vanishes on the plates), so the measured ``err_lap`` includes the added
term; the spectrum is that of the modified operator, each eigenvalue ``λ`` of ``L``
becoming ``λ − ε dx² λ²``.
"""
from __future__ import annotations

import time

import numpy as np
import scipy.linalg as sla
import scipy.sparse.linalg as spla

from mmsph_core.convection import Flow
from mmsph_core.convection.problem import BOX, PARITY_T, PARITY_T_HOMOGENEOUS, initial_points
from mmsph_core.diagnostics import rel_l2
from mmsph_core.methods import METHODS, get_method
from mmsph_core.operator import FitError
from mmsph_core.points import POINT_SETS, point_set
from mmsph_core.stabilise import applies as stabilise_applies
from mmsph_core.stabilise import stabilised_build
from mmsph_core.walls import Mirror
from pipeline.params import Resolution, shared
from pipeline.progress import before_warm_up
from pipeline.scene import Param, Registered, Scene, at_least, between, greater_than, param_table, register_scene
from pipeline.variables import VarMeta

REVERSING = "reversing"
#: the methods that run on scattered points with mirror walls (read from the registry when asked)
STRESS_METHODS = Registered(METHODS, lambda m: not m.lattice and m.walls and 2 in m.dims)
#: the walls of the convection scene's T: Dirichlet plates odd (values 1 and 0), side walls even
PARITY = PARITY_T
#: the same with the plates at 0: the linear part, whose spectrum is measured
HOMOGENEOUS = PARITY_T_HOMOGENEOUS
DENSE_LIMIT = 3000  # dense eigenvalues (dt_pred) up to this many unknowns


def _points(case, rng: np.random.Generator) -> np.ndarray:
    """The case's point set; the reversing cloud from the convection scene's start."""
    if case["points"] != REVERSING:
        return point_set(case["points"], case["n"], case["noise"], rng)
    start = initial_points(case["n"], case["noise"], case["seed"])
    moved, _ = Flow(case["peclet"], case["period"]).advect(start, 0.0, case["phase"] * case["period"])
    return moved


def _field(p):
    x, y = p[:, 0], p[:, 1]
    pi = np.pi
    f = 1 - y + np.cos(pi * x) * np.sin(pi * y)
    fx = -pi * np.sin(pi * x) * np.sin(pi * y)
    fy = -1 + pi * np.cos(pi * x) * np.cos(pi * y)
    lap = -2 * pi**2 * np.cos(pi * x) * np.sin(pi * y)
    return np.array([f, fx, fy]), lap


def heun_factor(z: np.ndarray) -> np.ndarray:
    """Amplification |1 + z + z²/2| of Heun's method."""
    return np.abs(1 + z + 0.5 * z * z)


def predicted_dt(eigs: np.ndarray) -> float:
    """Largest dt with |R(dt λ)| ≤ 1 for every eigenvalue λ (Heun); 0 if some Re λ > 0."""
    lam = eigs[np.abs(eigs) > 0]
    if np.any(lam.real > 1e-9 * np.abs(lam).max()):
        return 0.0
    lo, hi = 0.0, 1.0
    while np.all(heun_factor(hi * lam) <= 1 + 1e-12):
        hi *= 2
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if np.all(heun_factor(mid * lam) <= 1 + 1e-12):
            lo = mid
        else:
            hi = mid
    return lo


def measured_dt(M, rng, steps: int = 400, growth: float = 10.0, hi: float = 1.0) -> float:
    y0 = rng.normal(size=M.shape[0])

    def stable(dt):
        y = y0.copy()
        n0 = np.linalg.norm(y0)
        for _ in range(steps):
            k1 = M @ y
            y = y + 0.5 * dt * (k1 + M @ (y + dt * k1))
            if not np.isfinite(y).all() or np.linalg.norm(y) > growth * n0:
                return False
        return True

    lo = 0.0
    while stable(hi):
        lo, hi = hi, 2 * hi
        if hi > 1e3:
            return hi
    for _ in range(12):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo


def dense_spectrum(M0) -> tuple[float, float]:
    """``(max_real_eig, dt_pred)`` from every eigenvalue (LAPACK)."""
    ev = sla.eigvals(M0.toarray())
    return float(ev.real.max()), predicted_dt(ev)


def arpack_spectrum(M0) -> tuple[float, float]:
    """``(max_real_eig, NaN)``: the six eigenvalues of largest real part (ARPACK, tol 1e-8);
    the step limit needs them all."""
    ev = spla.eigs(M0, k=6, which="LR", return_eigenvectors=False, maxiter=20000, tol=1e-8)
    return float(ev.real.max()), float("nan")


def _spectrum_of(case, n_unknowns: int):
    """``(measure, text)``: how the case's spectrum is measured (None: it is not) and what
    the case attribute ``spectrum`` says."""
    limit = case["spectrum_limit"]
    if not case["spectrum"]:
        return None, "off"
    if 0 < limit < n_unknowns:
        return None, f"skipped: {n_unknowns} unknowns > spectrum_limit = {limit}"
    if n_unknowns <= DENSE_LIMIT:
        return dense_spectrum, "dense"
    return arpack_spectrum, "arpack"


def _hyperviscous(M, c, M0, k: float):
    """``L − k L·L`` of the operator ``(M, c)`` and of its homogeneous part ``M0`` (the
    inner ``L`` is the homogeneous one: ``∇²f`` vanishes on the plates)."""
    c = c - k * (M0 @ c)
    M = (M - k * (M0 @ M)).tocsr()
    M0 = (M0 - k * (M0 @ M0)).tocsr()
    return M, c, M0


def _laplacian(op, M, c, pts, eps: float) -> np.ndarray:
    """∇² of the test field by the case's operator (with hyperviscosity, the modified one)."""
    mom = _field(pts)[0]
    if eps > 0:
        return (M @ mom[: op.n_moments].ravel() + c)[: len(pts)]
    return op.apply("lap", mom[: op.n_moments])


@register_scene
class Stability(Scene):
    name = "stability"
    version = "1"
    params = param_table(
        shared("method", choices=STRESS_METHODS, doc="operator"),
        Param("points", str, default="jitter", choices=POINT_SETS + (REVERSING,),
              doc="stress point set; reversing: the convection cloud moved by its reversing flow to t = phase * period"),
        shared("n", default=20, check=at_least(3), doc="points per side"),
        shared("h"),
        shared("noise"),
        shared("order", check=between(1, 8)),
        shared("support"),
        shared("weight"),
        shared("kernel"),
        shared("fallback"),
        Param("cond_max", float, default=1e10, check=greater_than(1), doc="accepted condition number", units="1"),
        Param("spectrum", bool, default=True, doc="compute eigenvalues and explicit step limits"),
        Param("spectrum_limit", int, default=0, check=at_least(0),
              doc="skip the spectrum and step limits above this many unknowns (0: no limit)", units="1"),
        Param("hyperviscosity", float, default=0.0, check=at_least(0.0),
              doc="epsilon: the operator L becomes L - epsilon dx^2 L L (0: off)", units="1"),
        Param("peclet", float, default=100.0, check=at_least(0.0), doc="U of the reversing flow (points = reversing)", units="1"),
        Param("period", float, default=0.04, check=greater_than(0.0), doc="P of the reversing flow (points = reversing)", units="1"),
        Param("phase", float, default=0.5, check=between(0.0, 1.0),
              doc="the reversing cloud at t = phase * period (0.5: most strained; points = reversing)", units="1"),
        shared("stabilise", doc="refit the stencils that fail the sector test with a larger radius, as purely "
                                "Lagrangian runs do"),
        shared("seed"),
    )
    share_keys = ("points", "n", "noise", "seed", "peclet", "period", "phase")
    rtol = 1e-5
    #: ``max_real_eig`` is compared within this fraction of the spectrum's size (see :meth:`tolerance`)
    EIG_ZERO = 1e-9

    def tolerance(self, row, column):
        """``(rtol, atol)`` for one stored value: the scene's rtol (1e-5), and for
        ``max_real_eig`` an absolute tolerance of ``EIG_ZERO · |λ|_max``. An eigenvalue that
        is zero in exact arithmetic (the constant mode of SPH's Laplacian) comes out of
        LAPACK as ±1e-13·|λ|_max, different between runs; :func:`predicted_dt` already
        treats real parts below ``1e-9 |λ|_max`` as zero. ``|λ|_max`` is taken from the
        row's ``dt_pred`` (Heun's real-axis limit ``2 / |λ|_max``); where that is 0 (an
        unstable spectrum) or missing, the comparison stays relative."""
        rtol, atol = self.rtol, self.atol
        if column == "max_real_eig":
            try:
                dt_pred = float(row.get("dt_pred", "nan"))
            except ValueError:
                dt_pred = float("nan")
            if np.isfinite(dt_pred) and dt_pred > 0:
                atol = max(atol, self.EIG_ZERO * 2.0 / dt_pred)
        return rtol, atol

    conventions = __doc__.split("then measure")[0].strip()
    variables = {
        "err_lap": VarMeta("1", "relative L2 error of the Laplacian over all points"),
        "max_real_eig": VarMeta("1", "largest real part of the semi-discrete diffusion spectrum"),
        "dt_pred": VarMeta("1", "largest stable Heun step predicted from the spectrum (0: unstable)"),
        "dt_meas": VarMeta("1", "largest Heun step found stable by bisection (400 steps, growth <= 10x)"),
        "dt_pred_dx2": VarMeta("1", "dt_pred / dx^2"),
        "dt_meas_dx2": VarMeta("1", "dt_meas / dx^2"),
    }

    def is_fast(self, case):
        """The CI subset: n <= 20, h in {0.5, 1.0, 1.3} and hyperviscosity in {0, 1} — every case
        of stability_points, _jitter and _remedy, and a cross-section of the h, order, n and
        hyperviscosity sweeps (their failing cases included)."""
        return case["n"] <= 20 and case["h"] in (0.5, 1.0, 1.3) and case["hyperviscosity"] in (0.0, 1.0)

    def cost(self, case):
        return float(case["n"] ** 2)

    def warnings(self, spec):
        out = []
        given = spec.given
        unused = sorted(given & {"peclet", "period", "phase"})
        if REVERSING not in spec.values("points") and unused:
            out.append(f"{', '.join(unused)} appl{'ies' if len(unused) == 1 else 'y'} to points = "
                       f"'{REVERSING}' only: the other point sets ignore {'it' if len(unused) == 1 else 'them'}")
        if True in spec.values("stabilise"):
            plain = [m for m in spec.values("method") if not stabilise_applies(get_method(m))]
            if plain:
                out.append(f"stabilise applies to the least-squares methods: {', '.join(plain)} "
                           f"ignore{'s' if len(plain) == 1 else ''} it")
        for name in spec.values("method"):
            m = get_method(name)
            why = {o: next((w for t in m.diffusion_targets(2) if (w := m.why_not(t, 2, o))), None)
                   for o in spec.values("order")}
            low = [o for o, w in why.items() if w]
            if low:
                out.append(f"{name} cannot build its diffusion operator at order {', '.join(map(str, low))} "
                           f"({why[low[-1]]}): those cases record fit_failed = 1 and NaN measures, with the "
                           "fit's error text")
        return out

    def _build(self, case, pts, parity):
        """The method's diffusion operator with the mirror walls ``parity``: ``(op, M, c, n_stabilised)``
        with ``d(moments)/dt = M moments + c`` (for mado the block of ``(∇²T, ∂_x∇²T, ∂_y∇²T)``
        on ``(T, T_x, T_y)``), and the number of stencils the sector test refitted."""
        method = get_method(case["method"])
        dx = 1.0 / case["n"]
        # the reversing cloud's operator is built as a convection run builds it: condition
        # numbers estimated, not recomputed from singular values (this decides which stencils
        # the fallback enlarges, and so the spectrum)
        res = Resolution(order=case["order"], dx=dx, h=case["h"], support=case["support"], weight=case["weight"],
                         kernel=case["kernel"], cond_max=case["cond_max"], fallback=case["fallback"],
                         exact_cond=case["points"] != REVERSING, n=case["n"])
        settings = res.settings(method, boundary=Mirror(BOX, parity))
        targets = method.diffusion_targets(2)
        op = method.build(pts, targets, settings)
        flagged = 0
        if case["stabilise"] and stabilise_applies(method):
            op, report = stabilised_build(method, pts, targets, settings, op)
            flagged = report.n_flagged
        block = op.block(targets)
        return op, block.A, block.c, flagged

    def run(self, case, cache):
        # compiling or loading the least-squares kernels is a one-off cost of the process:
        # before the timer, recorded apart (attribute time_compile)
        import xarray as xr  # here, not at import: mmx scenes and validate stay light
        before_warm_up(get_method(case["method"]).uses_neighbors)
        t_compile = get_method(case["method"]).warm_up(2, case["order"])
        t0 = time.perf_counter()
        rng = np.random.default_rng(case["seed"])
        pts = _points(case, rng)
        dx = 1.0 / case["n"]
        eps = case["hyperviscosity"]
        nan = float("nan")
        out = {"n_particles": len(pts), "err_lap": nan, "fit_failed": 0, "n_fallback": 0, "min_neighbors": 0,
               "max_cond": nan, "max_real_eig": nan, "dt_pred": nan, "dt_meas": nan}
        message, kind, spectrum, n_stabilised = "none", "none", "off", 0
        try:
            op, M, c, n_stabilised = self._build(case, pts, PARITY)
        except (FitError, ValueError) as e:  # the fit's well-defined refusals (FitError is a ValueError)
            out["fit_failed"] = 1
            message, kind = str(e), type(e).__name__
            spectrum = "skipped: the fit failed"
        else:
            measure, spectrum = _spectrum_of(case, M.shape[0])
            M0 = self._build(case, pts, HOMOGENEOUS)[1] if (eps > 0 or measure is not None) else None
            if eps > 0:  # L -> L - eps dx² L·L; the inner L acts on ∇²f, which vanishes on the plates
                M, c, M0 = _hyperviscous(M, c, M0, eps * dx * dx)
            out["err_lap"] = rel_l2(_laplacian(op, M, c, pts, eps), _field(pts)[1])
            d = op.diagnostics
            out.update(n_fallback=d.n_fallback, min_neighbors=d.min_neighbors, max_cond=d.max_cond)
            if measure is not None:
                out["max_real_eig"], out["dt_pred"] = measure(M0)
                scale = float(np.abs(M0.diagonal()).max()) or 1.0
                out["dt_meas"] = measured_dt(M0, np.random.default_rng(case["seed"] + 1), hi=4.0 / scale)
        out["dt_pred_dx2"] = out["dt_pred"] / dx**2
        out["dt_meas_dx2"] = out["dt_meas"] / dx**2
        out["time_total"] = time.perf_counter() - t0
        ds = xr.Dataset({k: ((), v) for k, v in out.items()})
        ds["fit_failed"].attrs.update(reason=message, error_type=kind)
        ds.attrs["fit_error"] = message
        ds.attrs["spectrum"] = spectrum
        ds.attrs["n_stabilised"] = int(n_stabilised)
        ds.attrs["time_compile"] = float(t_compile)
        return ds


