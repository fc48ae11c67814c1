"""The time loop: march a model with an integrator to its output times.

:func:`simulate` knows nothing of particles or of the convection problem. The model
declares what the loop needs (:class:`Model`): its initial state, its operator at a time
(``dy/dt = M(t) y + c(t)``), a finiteness check, and its regularisation (the hook the loop
calls after each step; the model never edits the integrator's memory, the loop hands the
integrator's history over and back), and its plan (:meth:`Model.plan`: told the step and
the integrator's stage count, it declares the traits its linear solver is chosen from,
:func:`stepper_for`). Steps are fixed (``≤ dt``, ending on every output time
and, with ``remesh_sync``, on every regularisation time) or adaptive
(:class:`StepController` on the integrator's embedded error estimate).
"""
from __future__ import annotations

from typing import Callable, Protocol

import numpy as np
import scipy.sparse as sp

from .integrators import EMBEDDED, INTEGRATORS, Integrator
from .linsolve import SolverTraits, make_solver

__all__ = ["Model", "SimulationError", "StepController", "simulate", "step_plan", "stepper_for",
           "first_interval_error", "auto_steps"]


class SimulationError(RuntimeError):
    """The run went non-finite or otherwise broke; carries a diagnostic dict."""

    def __init__(self, message: str, info: dict):
        super().__init__(message)
        self.info = info


class Model(Protocol):
    """What :func:`simulate` asks of a model.

    Attributes:
        remesh_every: the regularisation interval (0: none); with ``remesh_sync`` steps
            end on its multiples.
    """

    remesh_every: float

    def plan(self, dt: float, solves_per_step: int) -> SolverTraits:
        """Told the largest step and the integrator's implicit solves a step before a run:
        the model sizes what it keeps and declares its operators' traits."""

    def initial_state(self) -> np.ndarray:
        """The stacked moments at t = 0."""

    def operator(self, t: float) -> tuple[sp.csr_matrix, np.ndarray]:
        """``(M, c)`` of ``dy/dt = M y + c`` at time t."""

    def check_finite(self, t: float, y: np.ndarray) -> None:
        """Raise :class:`SimulationError` if ``y`` is non-finite or unbounded."""

    def regularise_due(self, t: float) -> bool:
        """Whether the model wants to regularise itself after the step that ended at t."""

    def regularise(self, t: float, y: np.ndarray, history):
        """Regularise at t: returns ``(y_new, history_new)`` (``history`` is the
        integrator's, e.g. BDF2's ``(y_{n−1}, Δt_{n−1})``, or None for one-step methods)."""

    def rewind(self) -> None:
        """Back to t = 0 (after a probe march), keeping what is valid at any time (operators
        of fixed points, a reset cloud's phases)."""


class StepController:
    """Step sizes from an embedded error estimate: PI control with a safety factor.

    ``norm(e, y0, y1) = RMS_i(e_i / (atol + rtol max(|y0_i|, |y1_i|)))``; a step is
    accepted when the norm is ≤ 1. After an accepted step the next step is
    ``Δt · clip(safety · ε_n^(−β1/q) · ε_{n−1}^(β2/q), min_factor, max_factor)`` with
    ``q = embedded order + 1`` (Gustafsson's PI controller; ``β2 = 0`` is the I
    controller), never growing right after a rejection; a rejected step is retried from
    the same state with ``Δt · max(min_factor, safety · ε^(−1/q))``. ``dt_min`` guards
    against a step-size collapse.
    """

    def __init__(self, rtol: float, atol: float | None = None, order: int = 2, safety: float = 0.9,
                 min_factor: float = 0.2, max_factor: float = 5.0, beta1: float = 0.7, beta2: float = 0.4,
                 dt_min: float = 1e-12):
        if not (rtol > 0 and np.isfinite(rtol)):
            raise ValueError(f"tol must be finite and > 0, got {rtol}")
        self.rtol = float(rtol)
        self.atol = float(rtol if atol is None else atol)
        self.q = int(order) + 1
        self.safety, self.min_factor, self.max_factor = safety, min_factor, max_factor
        self.beta1, self.beta2 = beta1, beta2
        self.dt_min = dt_min
        self.reset()

    def reset(self):
        self._err_prev = None
        self._rejected = False
        self.n_accepted = 0
        self.n_rejected = 0

    def norm(self, e, y0, y1):
        sc = self.atol + self.rtol * np.maximum(np.abs(y0), np.abs(y1))
        v = float(np.sqrt(np.mean((np.asarray(e) / sc) ** 2)))
        return v if np.isfinite(v) else np.inf

    def judge(self, err: float, dt: float) -> tuple[bool, float]:
        """``(accepted, next Δt)`` after a step of length ``dt`` with error norm ``err``."""
        q = self.q
        if err <= 1.0:
            e = max(err, 1e-10)
            fac = self.safety * e ** (-self.beta1 / q)
            if self._err_prev is not None:
                fac *= self._err_prev ** (self.beta2 / q)
            fac = min(self.max_factor, max(self.min_factor, fac))
            if self._rejected:
                fac = min(fac, 1.0)
            self._err_prev = e
            self._rejected = False
            self.n_accepted += 1
            return True, dt * fac
        fac = self.min_factor if not np.isfinite(err) else max(self.min_factor, self.safety * err ** (-1.0 / q))
        self._rejected = True
        self.n_rejected += 1
        new = dt * min(fac, 0.9)
        if new < self.dt_min:
            raise RuntimeError(f"step size {new:.3g} below dt_min = {self.dt_min:.3g} (error norm {err:.3g})")
        return False, new


def stepper_for(model: Model, name: str, dt: float, linear_solver: str = "auto", rtol: float = 1e-9) -> Integrator:
    """The integrator ``name`` for marching ``model`` with steps of at most ``dt``: the model
    is told the plan (:meth:`Model.plan`) and declares its operators' traits, from which
    the linear solver ``linear_solver`` (a name of :data:`mmsph_core.linsolve.SOLVERS` or
    ``auto``) is chosen and its caches sized."""
    try:
        cls = INTEGRATORS[name]
    except KeyError:
        raise ValueError(f"unknown time integrator {name!r}; allowed: {sorted(INTEGRATORS)}") from None
    traits = model.plan(dt, cls.solves_per_step)
    return cls(make_solver(linear_solver, traits, cls.solves_per_step, rtol))


def step_plan(output_times, interval: float = 0.0, sync: bool = False) -> list[tuple[float, bool]]:
    """The times the steps must end on, ``(time, is an output time)`` in order: every output
    time and, with ``sync``, every multiple of the regularisation ``interval`` up to the
    last output (those within 1e-9 intervals of an output time merge with it)."""
    times = [float(t) for t in output_times]
    stops = [(t_, True) for t_ in times]
    if sync and interval > 0 and times:
        eps = 1e-9 * interval
        r = [k * interval for k in range(1, int(np.floor(times[-1] / interval + 1e-9)) + 1)]
        r = [x for x in r if min(abs(x - t_) for t_ in times) > eps]
        stops = sorted(stops + [(x, False) for x in r])
    return stops


def simulate(model: Model, stepper: Integrator, dt: float, output_times, on_output, max_steps: int = 10_000_000,
             tol: float | None = None, atol: float | None = None, stats: dict | None = None,
             remesh_sync: bool = False, on_step: Callable[[float, int], None] | None = None) -> int:
    """March ``model`` with ``stepper`` to each output time, calling ``on_output(t, y)`` there.

    Fixed steps (``tol`` None or 0): between two stops the step is ``span / ceil(span / dt)``
    (never above ``dt``), so every output time is hit exactly. Adaptive steps (``tol`` > 0,
    integrators with an embedded error estimate, ``esdirk3`` and ``esdirk4``): the first
    step is ``dt`` and every step at most ``dt``; a :class:`StepController` (PI, mixed norm
    with ``rtol = tol``, ``atol`` = ``tol`` unless given) sizes the others and rejects steps
    whose error norm exceeds 1; the step before a stop is cut (or stretched by at most
    10 %) to end on it exactly. ``stats`` (a dict, optional) receives ``accepted``,
    ``rejected``. ``on_step(t, steps)`` (optional) is called after every accepted step
    (progress reports).

    ``remesh_sync``: the regularisation times ``k · model.remesh_every`` are stops too
    (:func:`step_plan`), so the regularisation schedule, hence the phase of the remesh
    cycle at each output time, does not depend on ``dt``. Without it a regularisation
    happens at the end of the first step past the interval: the effective interval is the
    interval rounded up to whole steps and changes with ``dt`` (measured: IDO-SPH's err_T
    varies by a factor 5 within one remesh cycle, which made its err_T at a fixed output
    time look dt-dependent).

    After each step the model checks its state (a non-finite state raises
    :class:`SimulationError` with the time, the first bad particle and its neighbourhood
    diagnostics; outputs already delivered stay delivered) and regularises itself when it
    says it is due, taking the integrator's history and giving back the new one.

    Returns
    -------
    int : number of (accepted) steps taken
    """
    if not np.isfinite(dt) or dt <= 0:
        raise ValueError(f"dt must be finite and > 0, got {dt}")
    times = [float(t) for t in output_times]
    if any(b < a for a, b in zip(times, times[1:])) or (times and times[0] < 0):
        raise ValueError(f"output_times must be >= 0 and increasing, got {times}")
    adaptive = tol is not None and tol > 0
    if adaptive and stepper.embedded_order <= 0:
        raise ValueError(f"adaptive steps (tol > 0) need an integrator with an error estimate; allowed: {list(EMBEDDED)},"
                         f" got {stepper.name!r}")
    stepper.reset()
    stops = step_plan(times, float(model.remesh_every or 0.0), remesh_sync)
    state = _March(model, stepper, on_step, max_steps)
    if adaptive:
        ctl = StepController(tol, atol, order=stepper.embedded_order)
        state.adaptive(stops, dt, ctl, on_output)
        if stats is not None:
            stats.update(accepted=ctl.n_accepted, rejected=ctl.n_rejected)
    else:
        state.fixed(stops, dt, on_output)
        if stats is not None:
            stats.update(accepted=state.steps, rejected=0)
    return state.steps


class _March:
    """One run of :func:`simulate`: the state, the step count, and what follows a step."""

    def __init__(self, model, stepper, on_step, max_steps):
        self.model, self.stepper, self.on_step, self.max_steps = model, stepper, on_step, max_steps
        self.y = model.initial_state()
        self.t = 0.0
        self.steps = 0

    def _accept(self, t, y):
        """The step ended at t with state y: check it, regularise if due, count it."""
        model = self.model
        model.check_finite(t, y)
        if model.regularise_due(t):
            y, history = model.regularise(t, y, self.stepper.history())
            self.stepper.set_history(history)
        self.t, self.y = t, y
        self.steps += 1
        if self.on_step is not None:
            self.on_step(t, self.steps)

    def _count(self, extra: int = 0):
        if self.steps + extra > self.max_steps:
            raise SimulationError(f"more than {self.max_steps} steps", {"time": self.t})

    def fixed(self, stops, dt, on_output):
        for t_out, is_output in stops:
            span = t_out - self.t
            if span > 0:
                k = int(np.ceil(span / dt - 1e-9))
                h = span / k
                for i in range(k):
                    t_next = t_out if i == k - 1 else self.t + h
                    y = self.stepper.step(self.model, self.t, t_next - self.t, self.y)
                    self._accept(t_next, y)
                    self._count()
            if is_output:
                on_output(self.t, self.y)

    def adaptive(self, stops, dt, ctl, on_output):
        h = dt
        for t_out, is_output in stops:
            while self.t < t_out:
                rest = t_out - self.t
                last = h * 1.1 >= rest
                h_try = rest if last else h
                y_new = self.stepper.step(self.model, self.t, h_try, self.y)
                err = ctl.norm(self.stepper.error, self.y, y_new) if np.all(np.isfinite(y_new)) else np.inf
                try:
                    ok, h_next = ctl.judge(err, h_try)
                except RuntimeError as e:
                    raise SimulationError(str(e), {"time": self.t}) from None
                if ok:
                    self._accept(t_out if last else self.t + h_try, y_new)
                    h = min(dt, max(h_next, h) if last else h_next)
                else:
                    h = h_next
                self._count(ctl.n_rejected)
            if is_output:
                on_output(self.t, self.y)


def first_interval_error(model: Model, stepper: Integrator, span: float, k: int, tol: float,
                         measured: slice = slice(None)) -> float:
    """The largest embedded error norm (:meth:`StepController.norm`, ``rtol = atol = tol``,
    over the state components ``measured``) of ``k`` equal steps of ``stepper`` from the
    model's initial state to ``span`` (``inf`` if the state goes non-finite)."""
    if stepper.embedded_order <= 0:
        raise ValueError(f"the error estimate needs an integrator with one; allowed: {list(EMBEDDED)},"
                         f" got {stepper.name!r}")
    ctl = StepController(tol)
    stepper.reset()
    y, t, worst = model.initial_state(), 0.0, 0.0
    for i in range(k):
        t1 = span if i == k - 1 else t + span / k
        y1 = stepper.step(model, t, t1 - t, y)
        if not np.all(np.isfinite(y1)):
            return float("inf")
        worst = max(worst, ctl.norm(stepper.error[measured], y[measured], y1[measured]))
        y, t = y1, t1
    return worst


def auto_steps(build: Callable[[float], tuple[Model, Integrator]], interval: float, tol: float,
               k_max: int = 64, measured: slice = slice(None)) -> tuple[int, float, Model, Integrator]:
    """``(k, norm, model, stepper)``: the fewest steps a power of 2 up to ``k_max``, for which the first
    ``interval`` marched in ``k`` equal steps has an embedded error norm ≤ 1 at ``tol``
    (:func:`first_interval_error`), and that norm; ``build(dt)`` makes a fresh model and its
    integrator for steps of ``dt``; ``measured``: the state components the norm covers. If
    even ``k_max`` steps miss the tolerance, ``k_max``. The model and integrator of the
    accepted march are returned too: rewound (``model.rewind()``), they run the case with
    what the march built (a reset cloud's operators of the first interval, the solver's
    first uses).

    A whole number of steps per interval keeps what repeats every interval (a reset cloud's
    operators and their kept factors) repeating; measured (n = 32, ESDIRK4, U = 1 … 400,
    tol = 1.5e-5): the first interval's norm is within 1.2× of the largest over three, and
    on grids and fixed clouds the time error is 0.13-2.5 times it.
    """
    k, norm = 1, float("inf")
    while True:
        model, stepper = build(interval / k)
        norm = first_interval_error(model, stepper, interval, k, tol, measured)
        if norm <= 1.0 or k >= k_max:
            return k, norm, model, stepper
        k *= 2

