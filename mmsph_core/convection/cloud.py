"""A particle cloud as a value, and the motion that maps one cloud to the next.

A :class:`Cloud` is the particles at one time: their positions ``x`` at ``t``, the
positions ``start`` at ``t_start`` that their trajectories left from (the initial cloud,
or the last regularisation), the initial cloud ``home`` (where a reset puts them back),
the quantities they carry (``carried``: a material label, a level function) and the
caches that go with the cloud's history (:class:`CloudCache`: the phases of a remesh
cycle, neighbour lists with a skin). A cloud is never changed: moving it gives a new
cloud (:meth:`Cloud.moved`), regularising it gives a new trajectory start
(:meth:`Cloud.restarted`).

The time loop moves a cloud explicitly with a motion (:class:`mmsph_core.march.Motion`):
:class:`Still` for points
that do not move (grids, fixed clouds: only the time changes), :class:`Mover` for
particles advected by the flow (RK4 substeps of :meth:`~.flow.Flow.advect`). In a steady
flow with a regulariser that puts the cloud back where it started every cycle, a mover
advances by differences of phase times, so the positions repeat bit for bit every cycle,
and keeps the positions of each phase (:class:`PhaseCache`) to reuse them.
"""
from __future__ import annotations

import time
from collections import OrderedDict
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Mapping

import numpy as np

from ..neighbors import Neighborhood, find_neighbors
from .flow import Flow
from .problem import BOX

__all__ = ["PhaseCache", "SkinLists", "CloudCache", "Cloud", "Still", "Mover", "phase_of"]


def phase_of(t: float, t_start: float) -> float:
    """The time since the trajectories' start, rounded: the key of a phase of a remesh cycle."""
    return round(t - t_start, 12)


class PhaseCache:
    """Values by phase of a remesh cycle, at most ``capacity`` (first in, first out).

    ``enabled`` False: nothing is kept (``get`` finds nothing, ``put`` drops)."""

    def __init__(self, capacity: int = 64, enabled: bool = True):
        self.capacity = int(capacity)
        self.enabled = bool(enabled)
        self._items: OrderedDict = OrderedDict()

    def get(self, key):
        return self._items.get(key) if self.enabled else None

    def put(self, key, value) -> None:
        if not self.enabled:
            return
        if len(self._items) >= self.capacity:
            self._items.pop(next(iter(self._items)))
        self._items[key] = value

    def plan(self, steps_per_cycle: int, solves_per_step: int) -> None:
        """Room for one remesh cycle: positions and operators at every stage time of every
        step, plus the interpolations (measured: with 64, an esdirk3 run at dt = 1.25e-4,
        13 steps a cycle, 78 entries, evicted every phase before its reuse: n = 16, 2462
        builds, 116 s, against 22 builds at dt = 2.5e-4)."""
        self.capacity = max(64, 2 * solves_per_step * (steps_per_cycle + 1) + 8)


class SkinLists:
    """Neighbour lists within ``radius + skin``, reused while no particle has moved more
    than ``skin / 2`` since they were built (then they still hold every neighbour within
    ``radius``). ``skin`` 0: no lists are kept (each build searches).

    Attributes: ``n_builds`` searches done, ``seconds`` their wall time.
    """

    def __init__(self, skin: float = 0.0):
        self.skin = float(skin)
        self._lists: Neighborhood | None = None
        self._ref: np.ndarray | None = None
        self.n_builds = 0
        self.seconds = 0.0

    def lists(self, points: np.ndarray, radius: float) -> Neighborhood | None:
        """The lists for ``points`` with support ``radius`` (None without a skin)."""
        if self.skin <= 0:
            return None
        if self._lists is not None:
            disp = np.max(np.linalg.norm(points - self._ref, axis=1))
            if disp < 0.5 * self.skin:
                return self._lists.moved(points, BOX).with_radius(radius)
        t0 = time.perf_counter()
        self._lists = find_neighbors(points, radius=radius + self.skin, box=BOX, mirror=True)
        self._ref = points.copy()
        self.n_builds += 1
        self.seconds += time.perf_counter() - t0
        return self._lists.with_radius(radius)

    def forget(self) -> None:
        """Drop the lists (the cloud was regularised: its particles jumped)."""
        self._lists = None


@dataclass
class CloudCache:
    """What a cloud's history keeps: the phases of its remesh cycle and its neighbour lists.

    One object serves every cloud of a run (a moved or regularised cloud keeps its cache),
    and outlives a probe march of the first interval (what the probe built is reused).

    Attributes:
        phases: the values of each phase of the remesh cycle (disabled unless the cloud
            comes back to configurations seen before: reset onto its start in a steady flow).
        neighbors: the neighbour lists with a skin.
        cyclic: the flow is steady and the cloud is regularised at a fixed interval, so its
            phases are keyed by the time since the last regularisation (positions advance
            by differences of phase times and repeat bit for bit every cycle when it is
            reset).
    """

    phases: PhaseCache = field(default_factory=lambda: PhaseCache(enabled=False))
    neighbors: SkinLists = field(default_factory=SkinLists)
    cyclic: bool = False


@dataclass(frozen=True, eq=False)
class Cloud:
    """The particles at time ``t`` (see the module docstring).

    Attributes:
        x: (N, d) positions at ``t``.
        t: the time.
        start: (N, d) positions at ``t_start``, where the trajectories left from.
        t_start: the time of the last regularisation (0: the initial cloud).
        home: (N, d) the initial cloud.
        carried: quantities the particles carry, by name (read-only), e.g. ``label``.
        cache: the cloud's :class:`CloudCache`.
    """

    x: np.ndarray
    t: float = 0.0
    start: np.ndarray | None = None
    t_start: float = 0.0
    home: np.ndarray | None = None
    carried: Mapping[str, np.ndarray] = field(default_factory=dict)
    cache: CloudCache = field(default_factory=CloudCache)

    def __post_init__(self):
        x = np.asarray(self.x, dtype=float)
        if x.ndim != 2:
            raise ValueError(f"a cloud's positions have shape (N, d), got {x.shape}")
        object.__setattr__(self, "x", x)
        for name in ("start", "home"):
            if getattr(self, name) is None:
                object.__setattr__(self, name, x)
        object.__setattr__(self, "carried", MappingProxyType(dict(self.carried)))

    @classmethod
    def initial(cls, points, carried: Mapping[str, np.ndarray] | None = None,
                cache: CloudCache | None = None) -> "Cloud":
        """The cloud at t = 0 at ``points`` (a copy), its own start and home."""
        x = np.array(points, dtype=float)
        return cls(x, 0.0, x, 0.0, x, carried or {}, cache if cache is not None else CloudCache())

    @property
    def n(self) -> int:
        return len(self.x)

    @property
    def phase(self) -> float:
        """:func:`phase_of` the cloud's time."""
        return phase_of(self.t, self.t_start)

    def moved(self, x: np.ndarray, t: float) -> "Cloud":
        """The same particles at positions ``x`` at time ``t`` (the same trajectories)."""
        return Cloud(x, float(t), self.start, self.t_start, self.home, self.carried, self.cache)

    def restarted(self, x: np.ndarray, carried: Mapping[str, np.ndarray] | None = None) -> "Cloud":
        """New trajectories from ``x`` at this cloud's time (a regularisation), carrying
        ``carried`` (default: what this cloud carries)."""
        x = np.asarray(x, dtype=float)
        return Cloud(x, self.t, x, self.t, self.home, self.carried if carried is None else carried, self.cache)


class Still:
    """Points that do not move: a grid or a fixed cloud; only the time changes."""

    moving = False
    n_clipped = 0
    seconds = 0.0

    def move(self, cloud: Cloud, t: float) -> Cloud:
        return cloud if t == cloud.t else cloud.moved(cloud.x, t)


class Mover:
    """Particles advected by ``flow`` (RK4 substeps, ``π U Δt_sub ≤ max_cfl``).

    A cloud whose cache is ``cyclic`` (steady flow, regularised at a fixed interval) is
    advanced by the difference of phase times (rounded), not of absolute times, so a cloud
    reset onto its start repeats bit for bit every cycle; with the cache's phases enabled
    the mover keeps the positions of each phase and reuses them when the cloud it starts
    from is bit for bit the one it kept.

    Attributes: ``n_clipped`` positions the integration put outside the box (reflected
    back), ``seconds`` the wall time of moving.
    """

    moving = True

    def __init__(self, flow: Flow, max_cfl: float = 0.02):
        self.flow = flow
        self.max_cfl = float(max_cfl)
        self.n_clipped = 0
        self.seconds = 0.0

    def move(self, cloud: Cloud, t: float) -> Cloud:
        if t == cloud.t:
            return cloud
        t0 = time.perf_counter()
        if cloud.cache.cyclic:
            key = ("pos", cloud.phase, phase_of(t, cloud.t_start))
            if key[1] == key[2]:  # the same phase: a time that differs in its last bits
                return cloud.moved(cloud.x, t)
            hit = cloud.cache.phases.get(key)
            if hit is not None and np.array_equal(hit[0], cloud.x):
                x, n_out = hit[1], hit[2]
            else:
                x, n_out = self.flow.advect(cloud.x, key[1], key[2], self.max_cfl)
                cloud.cache.phases.put(key, (cloud.x.copy(), x, n_out))
        else:
            x, n_out = self.flow.advect(cloud.x, cloud.t, t, self.max_cfl)
        self.seconds += time.perf_counter() - t0
        self.n_clipped += n_out
        return cloud.moved(x, t)

    def back(self, points: np.ndarray, t: float, lag: float) -> np.ndarray:
        """Where the particles at ``points`` at time ``t`` were at ``t − lag``."""
        return self.flow.advect_back(points, t, lag, self.max_cfl)[0]
