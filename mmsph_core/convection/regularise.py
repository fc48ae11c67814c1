"""Regularisers: how a moving cloud is kept usable as the flow strains it.

A regulariser says when it is due (:meth:`Regulariser.due`: every ``every`` time units,
and, with ``min_distance`` > 0, whenever the smallest particle distance, wall images
included, falls below ``min_distance · dx``) and what it does (:meth:`Regulariser.apply`:
the new positions, the moments there, and the integrator's history carried over).

* :class:`Reset` puts the particles back on their initial cloud, interpolating the
  moments there (an unanchored order-p least-squares fit through the current particles,
  values plus gradients for mado, with the mirror images: exact on polynomials of degree
  p, the boundary conditions kept). A carried label is interpolated (value fit of order
  2, even mirror images) and rounded at ½. The cloud then repeats every cycle (steady
  flow), so its operators do too.
* :class:`Shift` displaces each particle by a shifting law (:mod:`.shifting`: Fickian or
  repulsion) and corrects its moments by a Taylor expansion about the old position (or by
  the reset's interpolation evaluated at the shifted positions). The particles keep their
  identity: a label moves with them.

A BDF2 history ``(y_old, dt_old)`` is carried over by both: the new particles' values at
``t − dt_old`` come from the old state at the back-advected new positions, so the
multistep method continues at second order (no restart).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..lsq import Fallback, FitOptions, Radius, fit
from .problem import MIRROR_EVEN, MIRROR_T
from .shifting import fickian_shift, min_spacing, repulsion_shift, taylor_correct

__all__ = ["Regulariser", "Reset", "Shift", "REGULARISATIONS", "SHIFT_LAWS", "SHIFT_CORRECTIONS"]

#: the regularisations (and ``none``: purely Lagrangian) of a spec
REGULARISATIONS = ("reset", "shift")
#: shifting laws (:mod:`.shifting`)
SHIFT_LAWS = ("fickian", "repulsion")
#: how the moments follow a shift: Taylor expansion about the old position, or the reset's
#: unanchored least-squares interpolation evaluated at the shifted positions
SHIFT_CORRECTIONS = ("taylor", "fit")


@dataclass
class Regulariser:
    """When to regularise; subclasses say how.

    Attributes:
        every: time between regularisations (0: only the cloud-quality trigger).
        min_distance: also regularise when the smallest particle distance falls below this
            fraction of dx (0: off).
        radius: support radius of the interpolation fits (absolute).
        cond_max: condition limit of those fits (targets above it get a larger radius).
            Measured (n = 16, p = 5, value sampling, U = 400, two steps of strain): with the
            limit 1e6 of the operators, a few lattice targets near the walls get stencils
            with Σ|w| up to 18 and the interpolation matrix has spectral radius 2.5 (20,
            Σ|w| = 152, without a limit), so repeated remeshing amplifies noise (classic SPH,
            whose Laplacian damps it least, blew up at t = 0.006); with 1e5 the radius is
            0.9999 and Σ|w| ≤ 4.3 (28 of 256 targets enlarged). The value+gradient (mado)
            interpolation is well conditioned either way (Σ|w| ≤ 1.1).
    """

    every: float = 0.0
    min_distance: float = 0.0
    radius: float = 1.0
    cond_max: float = 1e5
    #: regularisations triggered by the cloud quality (not the interval)
    n_triggered: int = field(default=0, init=False)
    #: whether the cloud comes back to configurations seen before
    repeats = False

    def __post_init__(self):
        if not (self.radius > 0 and np.isfinite(self.radius)):
            raise ValueError(f"the interpolation radius must be finite and > 0, got {self.radius}")

    def due(self, model, t: float) -> bool:
        if self.every > 0 and model.since_regularised(t) >= self.every * (1 - 1e-9):
            return True
        if self.min_distance > 0 and min_spacing(model.positions(t)) < self.min_distance * model.dx:
            self.n_triggered += 1
            return True
        return False

    def apply(self, model, t: float, y: np.ndarray, history):
        """``(x_new, y_new, history_new)`` after regularising ``model`` at time t."""
        raise NotImplementedError

    @staticmethod
    def _history(model, t, history, correct):
        """The history on the new cloud: ``correct(x_prev, y_old, back)`` with ``back`` the
        new positions advected back by the history's step (None when it does not match)."""
        if history is None or model.previous is None:
            return None
        y_old, dt_old = history
        t_prev, x_prev = model.previous
        if abs((t - dt_old) - t_prev) > 1e-12 * max(1.0, abs(t)):
            return None
        return correct(x_prev, y_old, t - t_prev), dt_old


@dataclass
class Reset(Regulariser):
    """Back onto the initial cloud (see the module docstring)."""

    repeats = True

    def apply(self, model, t, y, history):
        pts = model.positions(t)
        x0 = model.initial_positions
        phase = model.phase(t)
        y_new = model.interpolate(pts, y, x0, self.radius, self.cond_max, tag=("now", phase))
        if model.label is not None:
            op = fit(pts, ["f"], 2, "value", neighbors=Radius(model.radius), weight=model.settings.weight,
                     target_points=x0, boundary=MIRROR_EVEN, fallback=Fallback(cond_max=self.cond_max),
                     options=FitOptions(exact_cond=False))
            model.label = (op.apply("f", model.label) >= 0.5).astype(float)

        def correct(x_prev, y_old, lag):
            back, _ = model.flow.advect_back(x0, t, round(lag, 12), model.max_cfl)
            return model.interpolate(x_prev, y_old, back, self.radius, self.cond_max,
                                     tag=("old", phase, round(history[1], 15)))

        return x0.copy(), y_new, self._history(model, t, history, correct)


@dataclass
class Shift(Regulariser):
    """Shift the particles; correct their moments (see the module docstring).

    Attributes:
        law: ``fickian`` (``δr = −coef h² ∇C``, ``sweeps`` passes, ``|δr| ≤ cap·dx``) or
            ``repulsion`` (a soft-sphere push of pairs closer than dx).
        coef, cap, sweeps: the law's coefficient, the largest shift in dx, the passes.
        h: smoothing length of the shifting kernel (absolute).
        kernel: the shifting kernel (Fickian).
        correction: ``taylor`` (IDO-SPH: T to second order with the carried gradient and the
            fitted Hessian, T_x, T_z with the Hessian; value-only methods: the fitted
            gradient and Hessian, to ``taylor_order``) or ``fit`` (the reset's
            interpolation at the shifted positions).
        taylor_order: order of the Taylor correction.
    """

    law: str = "fickian"
    coef: float = 0.5
    cap: float = 0.25
    sweeps: int = 3
    h: float = 1.0
    kernel: str = "cubic"
    correction: str = "taylor"
    taylor_order: int = 2
    #: largest shift applied, fraction of dx
    max_shift: float = field(default=0.0, init=False)

    def __post_init__(self):
        super().__post_init__()
        if self.law not in SHIFT_LAWS:
            raise ValueError(f"unknown shift law {self.law!r}; allowed: {', '.join(SHIFT_LAWS)}")
        if self.correction not in SHIFT_CORRECTIONS:
            raise ValueError(f"unknown shift correction {self.correction!r}; allowed: {', '.join(SHIFT_CORRECTIONS)}")

    def moved(self, model, pts, y, delta):
        """The moments ``y`` of particles at ``pts`` after they moved by ``delta``."""
        if self.correction == "fit":
            return model.interpolate(pts, y, pts + delta, self.radius, self.cond_max)
        return taylor_correct(pts, y, delta, model.n_moments, order=model.order, radius=model.radius,
                              weight=model.settings.weight, boundary=MIRROR_T, taylor_order=self.taylor_order,
                              fallback=Fallback(cond_max=self.cond_max))

    def apply(self, model, t, y, history):
        pts = model.positions(t)
        if self.law == "fickian":
            delta = fickian_shift(pts, self.h, model.dx, coef=self.coef, cap=self.cap, sweeps=self.sweeps,
                                  kernel=self.kernel)
        else:
            delta = repulsion_shift(pts, model.dx, coef=self.coef, cap=self.cap, sweeps=self.sweeps)
        self.max_shift = max(self.max_shift, float(np.max(np.linalg.norm(delta, axis=1))) / model.dx)
        y_new = self.moved(model, pts, y, delta)
        x_new = pts + delta

        def correct(x_prev, y_old, lag):
            back, _ = model.flow.advect_back(x_new, t, lag, model.max_cfl)
            return self.moved(model, x_prev, y_old, back - x_prev)

        return x_new, y_new, self._history(model, t, history, correct)
