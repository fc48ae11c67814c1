"""How the time loop steps: fixed or adaptive steps (:class:`Steps`), the step controller on
an embedded error estimate (:class:`StepController`, its :class:`Gains`), and the times the
steps must end on (:func:`step_plan`; :func:`side_step_plan` when output times are reached
by side steps). :func:`mmsph_core.march.simulate` takes a :class:`Steps` and uses the rest.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Gains", "StepController", "Steps", "step_plan", "side_step_plan"]


@dataclass(frozen=True)
class Gains:
    """The step controller's constants: the safety factor, the bounds on a step's growth
    factor, and the PI exponents (``beta2 = 0``: the I controller)."""

    safety: float = 0.9
    min_factor: float = 0.2
    max_factor: float = 5.0
    beta1: float = 0.7
    beta2: float = 0.4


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

    def __init__(self, rtol: float, atol: float | None = None, order: int = 2, gains: Gains = Gains(),
                 dt_min: float = 1e-12):
        if not (rtol > 0 and np.isfinite(rtol)):
            raise ValueError(f"tol must be finite and > 0, got {rtol}")
        self.rtol = float(rtol)
        self.atol = float(rtol if atol is None else atol)
        self.q = int(order) + 1
        self.safety, self.min_factor, self.max_factor = gains.safety, gains.min_factor, gains.max_factor
        self.beta1, self.beta2 = gains.beta1, gains.beta2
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


@dataclass(frozen=True)
class Steps:
    """How :func:`simulate` steps.

    Attributes:
        dt: the largest step (fixed steps: every step ≤ dt; adaptive: the first and largest).
        tol: > 0: adaptive steps on the integrator's embedded error estimate, ``rtol = tol``
            (integrators with an estimate); 0: fixed steps.
        atol: the adaptive steps' absolute tolerance (None: ``tol``).
        sync: the regularisation times ``k · every`` are stops too (:func:`step_plan`).
        side_steps: an output time inside a step is reached by a side step from that
            step's start, after which the integrator's state is put back: no step is cut to
            land on an output time, so the main steps and their operators are those of a
            run without outputs. False: every output time ends a step.
        max_steps: a guard against a run that never ends.
    """

    dt: float
    tol: float = 0.0
    atol: float | None = None
    sync: bool = False
    side_steps: bool = False
    max_steps: int = 10_000_000

    def __post_init__(self):
        if not np.isfinite(self.dt) or self.dt <= 0:
            raise ValueError(f"dt must be finite and > 0, got {self.dt}")

    @property
    def adaptive(self) -> bool:
        return self.tol is not None and self.tol > 0


def side_step_plan(output_times, interval: float = 0.0, sync: bool = False) -> list[tuple[float, bool]]:
    """The stops of a run whose outputs are side steps: with ``sync``, every multiple of
    the regularisation ``interval`` up to the first at or past the last output time; then
    an open end (``inf``: the loop steps on until every output time is given). The output
    times are not stops."""
    times = [float(t) for t in output_times]
    stops: list[tuple[float, bool]] = []
    if sync and interval > 0 and times:
        last = int(np.ceil(times[-1] / interval - 1e-9))
        stops = [(k * interval, False) for k in range(1, last + 1)]
    return stops + [(np.inf, False)]
