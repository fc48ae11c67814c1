"""The time loop: march a model with an integrator to its output times.

:func:`simulate` knows nothing of particles or of the convection problem. What it is
handed are objects: a model (:class:`Model`: the initial state where the state lives, the
operator there, ``dy/dt = M y + c``, and a finiteness check), an integrator with its
linear solver (:mod:`mmsph_core.integrators`, :mod:`mmsph_core.linsolve`), how it steps
(:class:`Steps`, :mod:`mmsph_core.stepping`), and where the state lives and how that
moves (:class:`Course`: a start, a :class:`Motion`, a :class:`Regularisation`). Each step is explicit: the loop moves the
points to the integrator's stage times, the integrator solves on the model's operators
there, the model checks the new state, and the regulariser, when due, maps the points and
the state to new ones (the integrator's history handed over and back). Nothing calls back
into the loop or into the model. Steps are fixed (``≤ dt``, ending on every output time
and, with ``sync``, on every regularisation time) or adaptive (:class:`StepController` on
the integrator's embedded error estimate); with ``Steps.side_steps`` an output time inside
a step is reached by a side step from that step's start instead of ending a step.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np
import scipy.sparse as sp

from .integrators import EMBEDDED, Integrator
from .stepping import Gains, StepController, Steps, side_step_plan, step_plan

__all__ = ["Model", "Motion", "Regularisation", "SimulationError", "Gains", "StepController", "Steps", "Course", "Instant",
           "Clock", "simulate", "step_plan", "side_step_plan", "first_interval_error", "auto_steps"]


class SimulationError(RuntimeError):
    """The run went non-finite or otherwise broke; carries a diagnostic dict."""

    def __init__(self, message: str, info: dict):
        super().__init__(message)
        self.info = info


class Model(Protocol):
    """What :func:`simulate` asks of a model; ``where`` is where the state lives at a time
    (a particle cloud, or an :class:`Instant`), ``where.t`` its time."""

    def initial_state(self, where) -> np.ndarray:
        """The stacked moments at ``where`` (t = 0)."""

    def operator(self, where) -> tuple[sp.csr_matrix, np.ndarray]:
        """``(M, c)`` of ``dy/dt = M y + c`` at ``where``, at its time."""

    def check_finite(self, where, y: np.ndarray) -> None:
        """Raise :class:`SimulationError` if ``y`` is non-finite or unbounded."""


class Motion(Protocol):
    """How the points the state lives on get to another time."""

    def move(self, where, t: float):
        """``where`` at time ``t`` (a new value; the old one is unchanged)."""


class Regularisation(Protocol):
    """What keeps moving points usable: when, and how (e.g.
    :class:`~mmsph_core.convection.regularise.Reset`)."""

    #: the interval of the regularisations (0: none at fixed times)
    every: float

    def due(self, where) -> bool:
        """Whether to regularise after the step that ended at ``where``."""

    def apply(self, where, y: np.ndarray, history, previous):
        """``(where′, y′, history′)`` (``history`` is the integrator's, e.g. BDF2's
        ``(y_{n−1}, Δt_{n−1})``, or None; ``previous`` where the last step started)."""


@dataclass(frozen=True)
class Instant:
    """Where a system without points is: only its time (the ``where`` of :class:`Model`)."""

    t: float = 0.0


class Clock:
    """The motion of a system without points: time passes, nothing moves."""

    moving = False

    def move(self, where: Instant, t: float) -> Instant:
        return where if t == where.t else Instant(t)


@dataclass
class Course:
    """Where the state lives and how it gets from one time to the next.

    Attributes:
        start: where the state lives at t = 0: a particle cloud
            (:class:`~mmsph_core.convection.cloud.Cloud`), or an :class:`Instant`.
        motion: takes ``where`` to another time (``motion.move(where, t)``): the loop moves
            the points explicitly before each step, to every time the integrator asks for.
        regulariser: maps ``(where, y)`` to new ones when due (``due(where)``,
            ``apply(where, y, history, previous)``, ``every``), or None.
    """

    start: object = field(default_factory=Instant)
    motion: Motion = field(default_factory=Clock)
    regulariser: Regularisation | None = None

    @property
    def every(self) -> float:
        return float(self.regulariser.every) if self.regulariser is not None else 0.0


class _Stages:
    """The system an integrator steps in one step: ``operator(t)`` of the model where the
    loop moved the points to for each of the step's stage times (nothing moves here)."""

    def __init__(self, model: Model, where: dict):
        self.model, self.where = model, where

    def operator(self, t: float):
        return self.model.operator(self.where[t])


def simulate(model: Model, stepper: Integrator, steps: Steps, output_times, on_output,
             course: Course | None = None, on_step: Callable[[float, int], None] | None = None) -> dict:
    """March ``model`` with ``stepper`` to each output time, calling ``on_output(where, y)``
    there (``where.t`` is the time).

    Fixed steps (``steps.tol`` 0): between two stops the step is ``span / ceil(span / dt)``
    (never above ``dt``), so every output time is hit exactly. Adaptive steps (``tol`` >
    0, integrators with an embedded error estimate, ``esdirk3`` and ``esdirk4``): the first
    step is ``dt`` and every step at most ``dt``; a :class:`StepController` (PI, mixed norm
    with ``rtol = tol``, ``atol`` = ``tol`` unless given) sizes the others and rejects steps
    whose error norm exceeds 1; the step before a stop is cut (or stretched by at most
    10 %) to end on it exactly. ``on_step(t, steps)`` (optional) is called after every
    accepted step (progress reports).

    Before each step the loop moves the points (``course.motion``) to every time the
    integrator will ask an operator for (:meth:`Integrator.stage_times`), in that order;
    the integrator then sees the model's operators there and nothing else.

    ``steps.sync``: the regularisation times ``k · every`` are stops too (:func:`step_plan`),
    so the regularisation schedule, hence the phase of the remesh cycle at each output
    time, does not depend on ``dt``. Without it a regularisation happens at the end of the
    first step past the interval: the effective interval is the interval rounded up to
    whole steps and changes with ``dt`` (measured: IDO-SPH's err_T varies by a factor 5
    within one remesh cycle, which made its err_T at a fixed output time look
    dt-dependent).

    After each step the model checks its state (a non-finite state raises
    :class:`SimulationError` with the time, the first bad particle and its neighbourhood
    diagnostics; outputs already delivered stay delivered) and the regulariser, when it
    says it is due, maps the points and the state to new ones, taking the integrator's
    history and giving back the new one.

    Returns
    -------
    dict : ``steps`` (accepted steps), ``accepted``, ``rejected``
    """
    times = [float(t) for t in output_times]
    if any(b < a for a, b in zip(times, times[1:])) or (times and times[0] < 0):
        raise ValueError(f"output_times must be >= 0 and increasing, got {times}")
    if steps.adaptive and stepper.embedded_order <= 0:
        raise ValueError(f"adaptive steps (tol > 0) need an integrator with an error estimate; allowed: {list(EMBEDDED)},"
                         f" got {stepper.name!r}")
    course = course if course is not None else Course()
    stepper.reset()
    state = _March(model, stepper, course, on_step, steps.max_steps)
    if steps.side_steps:
        state.outputs = _SideOutputs(times, on_output)
        stops = side_step_plan(times, course.every, steps.sync)
        state.outputs.reached(state.where, state.y)  # output times at the start
    else:
        stops = step_plan(times, course.every, steps.sync)
    if steps.adaptive:
        ctl = StepController(steps.tol, steps.atol, order=stepper.embedded_order)
        state.adaptive(stops, steps.dt, ctl, on_output)
        out = {"steps": state.steps, "accepted": ctl.n_accepted, "rejected": ctl.n_rejected}
    else:
        state.fixed(stops, steps.dt, on_output)
        out = {"steps": state.steps, "accepted": state.steps, "rejected": 0}
    out["side_steps"] = state.outputs.n_side if steps.side_steps else 0
    return out


class _SideOutputs:
    """The output times still to come of a run whose outputs are side steps, and how each
    is given: inside a step by a side step from its start, on a step's end by the state there."""

    def __init__(self, times, on_output):
        self.pending = list(times)
        self.on_output = on_output
        self.n_side = 0

    @property
    def done(self) -> bool:
        return not self.pending

    def near(self, t: float, h: float) -> float | None:
        """The next output time if it is within ``1e-9 h`` of ``t`` (the step then ends on it)."""
        if self.pending and abs(self.pending[0] - t) <= 1e-9 * h:
            return self.pending[0]
        return None

    def inside(self, march: "_March", t_end: float, before):
        """Give every output time strictly inside the accepted step from ``march.t`` to
        ``t_end`` by a side step from the step's start (the integrator's state ``before``
        it), then put the integrator's state back as the step left it."""
        if not (self.pending and self.pending[0] < t_end):
            return
        after = march.stepper.save()
        while self.pending and self.pending[0] < t_end:
            t_o = self.pending.pop(0)
            march.stepper.restore(before)
            where, y = march.step(t_o - march.t)
            where = march.at(where, t_o)
            march.model.check_finite(where, y)
            self.on_output(where, y)
            self.n_side += 1
        march.stepper.restore(after)

    def reached(self, where, y):
        """Give the output times the run has reached (a step ended on them) by its state."""
        while self.pending and self.pending[0] <= where.t:
            self.pending.pop(0)
            self.on_output(where, y)


class _March:
    """One run of :func:`simulate`: where the state lives, the state, the step count, and
    what follows a step; ``outputs`` (:class:`_SideOutputs`) when outputs are side steps
    (None: every output time is a stop)."""

    def __init__(self, model, stepper, course, on_step=None, max_steps=10_000_000):
        self.model, self.stepper, self.course = model, stepper, course
        self.on_step, self.max_steps = on_step, max_steps
        self.where = course.start
        self.y = model.initial_state(self.where)
        self.steps = 0
        self.outputs: _SideOutputs | None = None

    @property
    def t(self) -> float:
        return self.where.t

    @property
    def done(self) -> bool:
        """Every output given (side-step outputs: the loop stops there, before its open end)."""
        return self.outputs is not None and self.outputs.done

    def land(self, t_next: float, h: float) -> float:
        """The step's end: ``t_next``, or a pending output time within ``1e-9 h`` of it."""
        if self.outputs is not None:
            t_o = self.outputs.near(t_next, h)
            if t_o is not None:
                return t_o
        return t_next

    def step(self, h: float):
        """``(where, y)`` after one step of length h from the current state (not accepted
        yet); the integrator's state before it is kept in ``before``."""
        self.before = self.stepper.save()
        path = {self.t: self.where}
        cur = self.where
        for ti in self.stepper.stage_times(self.t, h):
            if ti not in path:
                cur = self.course.motion.move(cur, ti)
                path[ti] = cur
        y = self.stepper.step(_Stages(self.model, path), self.t, h, self.y)
        return path[self.t + h], y

    def at(self, where, t_end: float):
        """``where`` at ``t_end``, which it may miss in the last bit (``t + (t_end − t)``)."""
        return where if where.t == t_end else self.course.motion.move(where, t_end)

    def _accept(self, where, y, t_end: float):
        """The step ended at ``where`` with state y: check it, give the output times inside
        it (side steps), regularise if due, count it, give an output time it ended on.
        ``t_end`` is the stop the step was aimed at (``t + (t_end − t)`` can differ from it
        in the last bit: the points are then moved on to it)."""
        where = self.at(where, t_end)
        self.model.check_finite(where, y)
        if self.outputs is not None:
            self.outputs.inside(self, t_end, self.before)
        reg = self.course.regulariser
        if reg is not None and not self.done and reg.due(where):  # nothing regularised past the last output
            where, y, history = reg.apply(where, y, self.stepper.history(), previous=self.where)
            self.stepper.set_history(history)
        self.where, self.y = where, y
        self.steps += 1
        if self.on_step is not None:
            self.on_step(where.t, self.steps)
        if self.outputs is not None:
            self.outputs.reached(self.where, self.y)

    def _count(self, extra: int = 0):
        if self.steps + extra > self.max_steps:
            raise SimulationError(f"more than {self.max_steps} steps", {"time": self.t})

    def fixed(self, stops, dt, on_output):
        for t_out, is_output in stops:
            span = t_out - self.t
            if span > 0:
                k = int(np.ceil(span / dt - 1e-9)) if np.isfinite(span) else -1
                h = span / k if k > 0 else dt
                i = 0
                while i != k and not self.done:
                    t_next = self.land(t_out if i == k - 1 else self.t + h, h)
                    where, y = self.step(t_next - self.t)
                    self._accept(where, y, t_next)
                    self._count()
                    i += 1
            if self.done:
                return
            if is_output:
                on_output(self.where, self.y)

    def adaptive(self, stops, dt, ctl, on_output):
        h = dt
        for t_out, is_output in stops:
            while self.t < t_out and not self.done:
                rest = t_out - self.t
                last = h * 1.1 >= rest
                h_try = rest if last else h
                aimed = t_out if last else self.t + h_try
                t_end = self.land(aimed, h_try)
                if t_end != aimed:
                    h_try = t_end - self.t
                where, y_new = self.step(h_try)
                err = ctl.norm(self.stepper.error, self.y, y_new) if np.all(np.isfinite(y_new)) else np.inf
                try:
                    ok, h_next = ctl.judge(err, h_try)
                except RuntimeError as e:
                    raise SimulationError(str(e), {"time": self.t}) from None
                if ok:
                    self._accept(where, y_new, t_end)
                    h = min(dt, max(h_next, h) if last else h_next)
                else:
                    h = h_next
                self._count(ctl.n_rejected)
            if self.done:
                return
            if is_output:
                on_output(self.where, self.y)


def first_interval_error(model: Model, stepper: Integrator, span: float, k: int, tol: float,
                         measured: slice = slice(None), course: Course | None = None) -> float:
    """The largest embedded error norm (:meth:`StepController.norm`, ``rtol = atol = tol``,
    over the state components ``measured``) of ``k`` equal steps of ``stepper`` from the
    model's initial state to ``span`` (``inf`` if the state goes non-finite); the points
    move as in a run (``course``), nothing is regularised."""
    if stepper.embedded_order <= 0:
        raise ValueError(f"the error estimate needs an integrator with one; allowed: {list(EMBEDDED)},"
                         f" got {stepper.name!r}")
    ctl = StepController(tol)
    stepper.reset()
    march = _March(model, stepper, course if course is not None else Course())
    worst = 0.0
    for i in range(k):
        t1 = span if i == k - 1 else march.t + span / k
        where, y1 = march.step(t1 - march.t)
        if not np.all(np.isfinite(y1)):
            return float("inf")
        worst = max(worst, ctl.norm(stepper.error[measured], march.y[measured], y1[measured]))
        march.where, march.y = march.at(where, t1), y1
    return worst


def auto_steps(build: Callable[[float], tuple], interval: float, tol: float,
               k_max: int = 64, measured: slice = slice(None)) -> tuple[int, float, tuple]:
    """``(k, norm, built)``: the fewest steps a power of 2 up to ``k_max``, for which the first
    ``interval`` marched in ``k`` equal steps has an embedded error norm ≤ 1 at ``tol``
    (:func:`first_interval_error`), and that norm; ``build(dt)`` makes a fresh ``(model,
    integrator, course)`` for steps of ``dt``; ``measured``: the state components the norm
    covers. If even ``k_max`` steps miss the tolerance, ``k_max``. What the accepted march
    was built from is returned too (``built``): a run from the course's start with it
    reuses what the march built (a reset cloud's operators of the first interval, kept in
    the cloud's cache; the solver's first uses).

    A whole number of steps per interval keeps what repeats every interval (a reset cloud's
    operators and their kept factors) repeating; measured (n = 32, ESDIRK4, U = 1 … 400,
    tol = 1.5e-5): the first interval's norm is within 1.2× of the largest over three, and
    on grids and fixed clouds the time error is 0.13-2.5 times it.
    """
    k, norm = 1, float("inf")
    while True:
        built = build(interval / k)
        norm = first_interval_error(built[0], built[1], interval, k, tol, measured, built[2])
        if norm <= 1.0 or k >= k_max:
            return k, norm, built
        k *= 2
