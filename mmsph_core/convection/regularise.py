"""Regularisers: how a moving cloud is kept usable as the flow strains it.

A regulariser says when it is due (:meth:`Regulariser.due`: every ``every`` time units
since the cloud's trajectories started, and, with ``min_distance`` > 0, whenever the
smallest particle distance, wall images included, falls below ``min_distance · dx``) and
maps a cloud and its state to new ones (:meth:`Regulariser.apply`: ``(cloud, y) →
(cloud′, y′)``, the integrator's history carried over). It never calls back into a model:
what it fits with (:class:`MomentFit`: the moments, the order, the weight) and how it
traces particles back (a :class:`~.cloud.Mover`) are given to it.

* :class:`Reset` puts the particles back on their initial cloud, interpolating the
  moments there (an unanchored order-p least-squares fit through the current particles,
  values plus gradients for mado, with the mirror images: exact on polynomials of degree
  p, the boundary conditions kept). The material the cloud carries follows
  (:meth:`Regulariser.carry`): level values are interpolated like the moments (a value
  fit of order min(p, 4) with even mirror images), each limited to the range of the values
  in its support (repeated resets neither create an extremum nor grow the largest value),
  and the label is their sign; a label alone (the indicator route) is interpolated by a value fit
  of order 2 with even mirror images and rounded at ½. The cloud then repeats every cycle
  (steady flow), so its operators do too.
* :class:`Shift` displaces each particle by a shifting law (:mod:`.shifting`: Fickian or
  repulsion) and corrects its moments by a Taylor expansion about the old position (or by
  the reset's interpolation evaluated at the shifted positions). Level values are
  interpolated at the new positions as by the reset; a label alone moves with its particle.

A BDF2 history ``(y_old, dt_old)`` is carried over by both: the new particles' values at
``t − dt_old`` come from the old state at the back-advected new positions, so the
multistep method continues at second order (no restart).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..lsq import Fallback, FitOptions, Radius, fit
from ..lsq.options import LeastSquaresSettings
from .cloud import Cloud, Mover, PhaseCache
from .problem import MIRROR_EVEN, MIRROR_T
from .shifting import SHIFT_LAWS, Fickian, min_spacing, taylor_correct

__all__ = ["MomentFit", "Regulariser", "Reset", "Shift", "TaylorCorrection", "FitCorrection", "REGULARISATIONS",
           "SHIFT_LAWS", "SHIFT_CORRECTIONS"]

#: the regularisations (and ``none``: purely Lagrangian) of a spec
REGULARISATIONS = ("reset", "shift")


@dataclass
class MomentFit:
    """The moments of a method moved from one set of points to another: an unanchored
    least-squares fit of order ``max(order, 2)`` (values, plus gradients for value+gradient
    moments) with the mirror images of T (exact on polynomials of that degree, the
    boundary conditions kept).

    Attributes:
        n_moments: the moments per point (1: ``T``; 3: ``T, T_x, T_z``).
        order: the Taylor order of the method's fits.
        weight: the least-squares weight function.
        n_reused: fits taken from the cloud's phases instead of fitted again.
    """

    n_moments: int
    order: int
    weight: str = "quadratic"
    n_reused: int = field(default=0, init=False)

    def __call__(self, src, y, dst, radius: float, cond_max: float, phases: PhaseCache | None = None,
                 tag=None) -> np.ndarray:
        """The moments ``y`` at ``src`` evaluated at ``dst``; with ``phases`` and a ``tag`` the
        fit is kept as a phase and reused when ``src`` and ``dst`` come back bit for bit."""
        multi = self.n_moments == 3
        targets = ["f", "fx", "fy"] if multi else ["f"]
        hit = phases.get(("interp", tag)) if phases is not None and tag is not None else None
        if hit is not None and np.array_equal(hit[0], src) and np.array_equal(hit[1], dst):
            op = hit[2]
            self.n_reused += 1
        else:
            op = fit(src, targets, max(self.order, 2), "value+gradient" if multi else "value",
                     neighbors=Radius(radius), weight=self.weight, target_points=dst, boundary=MIRROR_T,
                     fallback=Fallback(cond_max=cond_max), options=FitOptions(exact_cond=False))
            if phases is not None and tag is not None:
                phases.put(("interp", tag), (src.copy(), dst.copy(), op))
        mom = np.reshape(y, (op.n_moments, -1))
        return np.concatenate([op.apply(k, mom) for k in targets])


#: the smallest support, in spacings, of the fits that carry level values over
_LEVEL_SUPPORT = 3.5


def _within_support(op, values: np.ndarray) -> np.ndarray:
    """The interpolant ``op`` of ``values`` at its targets, each limited to the range of the
    values in its support (a target whose every neighbour is outside stays outside): no
    repetition of the interpolation creates an extremum or grows the largest value."""
    out = op.apply("f", values)
    A = op.matrices["f"].tocsr()
    near = values[A.indices]
    lo = np.minimum.reduceat(near, A.indptr[:-1])
    hi = np.maximum.reduceat(near, A.indptr[:-1])
    return np.clip(out, lo, hi)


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
        fit: how the moments are interpolated (:class:`MomentFit`; None: values of order 5).
        support: the operators' support radius (absolute): the radius of the fits of a
            carried label and of a Taylor correction (0: ``radius``).
        mover: how particles are traced back to the previous step (a BDF2 history); None:
            a history is not carried over (the integrator restarts).
    """

    every: float = 0.0
    min_distance: float = 0.0
    radius: float = 1.0
    cond_max: float = 1e5
    fit: MomentFit | None = None
    support: float = 0.0
    mover: Mover | None = None
    #: regularisations triggered by the cloud quality (not the interval)
    n_triggered: int = field(default=0, init=False)
    #: regularisations applied, and their wall time
    n_applied: int = field(default=0, init=False)
    seconds: float = field(default=0.0, init=False)
    #: whether the cloud comes back to configurations seen before
    repeats = False

    def carry(self, cloud, targets: np.ndarray, label_moves: bool) -> dict:
        """What the particles at ``targets`` carry after the regularisation: the cloud's
        level values interpolated there (a value fit of order ``min(fit.order, 4)`` through
        the particles, even mirror images, a support of at least 3.5 spacings, each value
        limited to its support's range) and their sign as the label; without level values a
        label interpolated (order 2, even mirror images, rounded at ½), or with
        ``label_moves`` (the particles keep their identity) the label as it is."""
        carried = dict(cloud.carried)
        common = dict(weight=self.fit.weight, target_points=targets, fallback=Fallback(cond_max=self.cond_max),
                      options=FitOptions(exact_cond=False))
        if "level" in carried:
            # order 4 with even mirror images and at least 3.5 spacings of support: a spectral
            # radius of 1 (measured on the cloud a half strain time strains at U = 100, n = 32;
            # order 5 gave 1.23, mado's 2.1-spacing support grew the level values to 1e5 in
            # 40 resets, and without the mirror images corner targets found no fit below the
            # condition limit); still, on the lattice start at n = 32 the values grew (0.73 to
            # 14 in 12 resets of a half strain time each) until limited to their support's range
            radius = max(self.support, _LEVEL_SUPPORT / np.sqrt(cloud.n))
            op = fit(cloud.x, ["f"], min(self.fit.order, 4), "value", boundary=MIRROR_EVEN,
                     neighbors=Radius(radius), **common)
            carried["level"] = level = _within_support(op, np.asarray(carried["level"], float))
            if "label" in carried:
                carried["label"] = (level < 0).astype(float)
        elif "label" in carried and not label_moves:
            op = fit(cloud.x, ["f"], 2, "value", boundary=MIRROR_EVEN, neighbors=Radius(self.support), **common)
            carried["label"] = (op.apply("f", carried["label"]) >= 0.5).astype(float)
        return carried

    def __post_init__(self):
        if not (self.radius > 0 and np.isfinite(self.radius)):
            raise ValueError(f"the interpolation radius must be finite and > 0, got {self.radius}")
        if self.fit is None:
            self.fit = MomentFit(1, 5)
        if not self.support > 0:
            self.support = self.radius

    def due(self, cloud: Cloud) -> bool:
        """Whether the cloud, at the end of a step, is to be regularised."""
        if self.every > 0 and cloud.t - cloud.t_start >= self.every * (1 - 1e-9):
            return True
        if self.min_distance > 0 and min_spacing(cloud.x) < self.min_distance * (1.0 / np.sqrt(cloud.n)):
            self.n_triggered += 1
            return True
        return False

    def apply(self, cloud: Cloud, y: np.ndarray, history=None, previous: Cloud | None = None):
        """``(cloud′, y′, history′)``: the regularised cloud (new trajectories from its time),
        the moments there and the integrator's history on it (``previous``: the cloud at the
        start of the last step, where the history's state lives)."""
        t0 = time.perf_counter()
        out = self._apply(cloud, y, history, previous)
        self.n_applied += 1
        self.seconds += time.perf_counter() - t0
        return out

    def _apply(self, cloud, y, history, previous):  # pragma: no cover - every regulariser has its own
        raise NotImplementedError

    def _history(self, cloud, history, previous, correct):
        """The history on the new cloud: ``correct(x_prev, y_old, lag)`` with ``lag`` the
        history's step (None when it does not match the previous cloud, or there is none)."""
        if history is None or previous is None or self.mover is None:
            return None
        y_old, dt_old = history
        t = cloud.t
        if abs((t - dt_old) - previous.t) > 1e-12 * max(1.0, abs(t)):
            return None
        return correct(previous.x, y_old, t - previous.t), dt_old


@dataclass
class Reset(Regulariser):
    """Back onto the initial cloud (see the module docstring)."""

    repeats = True

    def _apply(self, cloud, y, history, previous):
        pts, x0, phase = cloud.x, cloud.home, cloud.phase
        phases = cloud.cache.phases
        y_new = self.fit(pts, y, x0, self.radius, self.cond_max, phases, tag=("now", phase))
        carried = self.carry(cloud, x0, label_moves=False)

        def correct(x_prev, y_old, lag):
            back = self.mover.back(x0, cloud.t, round(lag, 12))
            return self.fit(x_prev, y_old, back, self.radius, self.cond_max, phases,
                            tag=("old", phase, round(history[1], 15)))

        hist = self._history(cloud, history, previous, correct)
        return cloud.restarted(x0.copy(), carried), y_new, hist


@dataclass(frozen=True)
class TaylorCorrection:
    """The moments after a shift by a Taylor expansion about the old position (IDO-SPH: T
    to second order with the carried gradient and the fitted Hessian, T_x, T_z with the
    Hessian; value-only methods: the fitted gradient and Hessian), to ``order``
    (:func:`~.shifting.taylor_correct`)."""

    order: int = 2

    def __call__(self, shift: "Shift", pts, y, delta):
        fits = LeastSquaresSettings(order=shift.fit.order, neighbors=Radius(shift.support), weight=shift.fit.weight,
                                    boundary=MIRROR_T, fallback=Fallback(cond_max=shift.cond_max))
        return taylor_correct(pts, y, delta, shift.fit.n_moments, fits, taylor_order=self.order)


@dataclass(frozen=True)
class FitCorrection:
    """The moments after a shift by the reset's interpolation evaluated at the shifted positions."""

    def __call__(self, shift: "Shift", pts, y, delta):
        return shift.fit(pts, y, pts + delta, shift.radius, shift.cond_max)


#: how the moments follow a shift, by name (the ``shift_correction`` choices of a spec)
SHIFT_CORRECTIONS = {"taylor": TaylorCorrection, "fit": FitCorrection}


@dataclass
class Shift(Regulariser):
    """Shift the particles; correct their moments (see the module docstring).

    Attributes:
        law: how far each particle moves (:class:`~.shifting.Fickian`: ``δr = −coef h² ∇C``,
            or :class:`~.shifting.Repulsion`: a soft-sphere push of pairs closer than dx).
        correction: how the moments follow (:class:`TaylorCorrection`, :class:`FitCorrection`).
    """

    law: Fickian | object = field(default_factory=Fickian)
    correction: TaylorCorrection | FitCorrection = field(default_factory=TaylorCorrection)
    #: largest shift applied, fraction of dx
    max_shift: float = field(default=0.0, init=False)

    def __post_init__(self):
        super().__post_init__()
        if not callable(getattr(self.law, "displacement", None)):
            raise ValueError(f"Shift(law={self.law!r}): a shifting law, allowed: {', '.join(SHIFT_LAWS)} "
                             f"({', '.join(c.__name__ + '()' for c in SHIFT_LAWS.values())})")
        if not isinstance(self.correction, tuple(SHIFT_CORRECTIONS.values())):
            raise ValueError(f"Shift(correction={self.correction!r}): allowed: {', '.join(SHIFT_CORRECTIONS)} "
                             f"({', '.join(c.__name__ + '()' for c in SHIFT_CORRECTIONS.values())})")

    def moved(self, pts, y, delta):
        """The moments ``y`` of particles at ``pts`` after they moved by ``delta``."""
        return self.correction(self, pts, y, delta)

    def _apply(self, cloud, y, history, previous):
        pts = cloud.x
        dx = 1.0 / np.sqrt(cloud.n)
        delta = self.law.displacement(pts, dx)
        self.max_shift = max(self.max_shift, float(np.max(np.linalg.norm(delta, axis=1))) / dx)
        y_new = self.moved(pts, y, delta)
        x_new = pts + delta

        def correct(x_prev, y_old, lag):
            back = self.mover.back(x_new, cloud.t, lag)
            return self.moved(x_prev, y_old, back - x_prev)

        hist = self._history(cloud, history, previous, correct)
        return cloud.restarted(x_new, self.carry(cloud, x_new, label_moves=True)), y_new, hist
