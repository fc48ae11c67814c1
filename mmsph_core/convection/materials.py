"""Materials carried by the flow: where a material starts, and where it is at time t.

A material is an indicator (1 inside, 0 outside) advected without diffusion. Its exact
value at a point and time follows from the backward trajectory: move the point from t
back to 0 with the flow (:meth:`~.flow.Flow.advect`) and evaluate the initial indicator
there. Two shapes (:data:`MATERIALS`):

* ``layer``: 1 below ``z = 0.5 + 0.1 sin 2πx`` (area ½);
* ``disk``: the interface-tracking literature's disk, radius 0.15 centred at (0.5, 0.75)
  (area π 0.15² ≈ 0.0707).

A method carries a material as a level function (:attr:`Material.field` ``"level"``, the
default): a smooth function negative in the material (:meth:`Material.level_moments`:
``z − (0.5 + 0.1 sin 2πx)`` for the layer, ``(r² − R²)/(2R)`` for the disk, a quadratic
whose gradient is the unit normal on the circle), whose sign is the material; or as the
indicator smoothed over one spacing, classified at ½ (``"indicator"``, the route to
compare).

The label error of a method is the misclassified area: the fraction of its points (each
of area 1/N: the flow keeps areas) whose label differs from the exact one.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .flow import Flow

__all__ = ["MATERIALS", "FIELDS", "Material", "label_curve", "initial_label", "exact_label", "label_error"]

#: the material shapes
MATERIALS = ("layer", "disk")
#: how a method carries a material: the sign of a level function, or an indicator classified at ½
FIELDS = ("level", "indicator")
DISK_CENTRE, DISK_RADIUS = (0.5, 0.75), 0.15


def label_curve(x):
    """The initial interface of the layer, ``z = 0.5 + 0.1 sin 2πx``."""
    return 0.5 + 0.1 * np.sin(2 * np.pi * np.asarray(x))


@dataclass(frozen=True)
class Material:
    """A material of one of the :data:`MATERIALS` shapes, carried as one of the :data:`FIELDS`."""

    shape: str = "layer"
    field: str = "level"

    def __post_init__(self):
        if self.shape not in MATERIALS:
            raise ValueError(f"unknown material {self.shape!r}; allowed: {', '.join(MATERIALS)}")
        if self.field not in FIELDS:
            raise ValueError(f"unknown material field {self.field!r}; allowed: {', '.join(FIELDS)}")

    @property
    def area(self) -> float:
        """The material's area (constant: the flow keeps areas)."""
        return 0.5 if self.shape == "layer" else float(np.pi * DISK_RADIUS**2)

    def initial(self, points: np.ndarray) -> np.ndarray:
        """The indicator at t = 0 (1 inside, 0 outside)."""
        p = np.asarray(points, float)
        if self.shape == "layer":
            return (p[:, 1] < label_curve(p[:, 0])).astype(float)
        r2 = (p[:, 0] - DISK_CENTRE[0]) ** 2 + (p[:, 1] - DISK_CENTRE[1]) ** 2
        return (r2 < DISK_RADIUS**2).astype(float)

    def level(self, points: np.ndarray) -> dict[str, np.ndarray]:
        """A level function ``d`` (< 0 inside, 0 on the interface; the signed distance for the
        disk, ``z − (0.5 + 0.1 sin 2πx)`` for the layer) and its derivatives ``d_x``, ``d_z``,
        ``d_xz`` at the points."""
        p = np.asarray(points, float)
        x, z = p[:, 0], p[:, 1]
        if self.shape == "layer":
            slope = 0.2 * np.pi * np.cos(2 * np.pi * x)  # of the interface z = 0.5 + 0.1 sin 2πx
            return {"d": z - label_curve(x), "dx": -slope, "dz": np.ones_like(z), "dxz": np.zeros_like(z)}
        ax, az = x - DISK_CENTRE[0], z - DISK_CENTRE[1]
        rho = np.hypot(ax, az)
        return {"d": rho - DISK_RADIUS, "dx": ax / rho, "dz": az / rho, "dxz": -ax * az / rho**3}

    def level_moments(self, points: np.ndarray) -> dict[str, np.ndarray]:
        """The level function a method carries and its derivative moments (``f``, ``fx``,
        ``fy``, ``fxy``; y is z) at the points: < 0 in the material, smooth everywhere (the
        layer's :meth:`level`; for the disk ``(r² − R²)/(2R)``, equal to the signed distance
        to first order at the circle, without its kink at the centre)."""
        p = np.asarray(points, float)
        if self.shape == "layer":
            lv = self.level(p)
            return {"f": lv["d"], "fx": lv["dx"], "fy": lv["dz"], "fxy": lv["dxz"]}
        ax, az = p[:, 0] - DISK_CENTRE[0], p[:, 1] - DISK_CENTRE[1]
        R = DISK_RADIUS
        return {"f": (ax**2 + az**2 - R**2) / (2 * R), "fx": ax / R, "fy": az / R, "fxy": np.zeros_like(ax)}

    def classify(self, values: np.ndarray) -> np.ndarray:
        """The material (1 inside, 0 outside) from values of the carried field: a level
        function's sign (< 0 inside), an indicator at ½."""
        v = np.asarray(values, float)
        return (v < 0).astype(float) if self.field == "level" else (v >= 0.5).astype(float)

    def smooth(self, points: np.ndarray, width: float) -> dict[str, np.ndarray]:
        """The smoothed indicator ``C = ½ (1 − tanh(d / width))`` and its derivative moments
        (``f``, ``fx``, ``fy``, ``fxy``; y is z) at the points: the start of an Eulerian
        transport whose moments must be smooth (``C ≥ ½`` is exactly the material)."""
        lv = self.level(points)
        th = np.tanh(lv["d"] / width)
        s2 = 1.0 - th**2
        c1 = -0.5 * s2 / width  # dC/dd
        c2 = s2 * th / width**2  # d²C/dd²
        return {"f": 0.5 * (1.0 - th), "fx": c1 * lv["dx"], "fy": c1 * lv["dz"],
                "fxy": c2 * lv["dx"] * lv["dz"] + c1 * lv["dxz"]}

    def exact(self, points: np.ndarray, t: float, flow: Flow, max_cfl: float = 0.002) -> np.ndarray:
        """The exact indicator at ``points`` at time t: the initial one at the foot of the
        backward trajectory (classic RK4 with ``π U |Δs_sub| ≤ max_cfl``)."""
        back, _ = flow.advect(np.asarray(points, float), t, 0.0, max_cfl)
        return self.initial(back)

    def exact_banded(self, points: np.ndarray, t: float, flow: Flow, max_cfl: float = 0.01, coarse_cfl: float = 0.1,
                     band: float = 0.02) -> np.ndarray:
        """:meth:`exact` at many points for the cost of few: every point traced back with
        the coarse ``coarse_cfl``, and again with ``max_cfl`` only where the coarse foot lies
        within ``band`` of the initial interface (its signed distance, :meth:`level`);
        elsewhere the coarse foot's side is the exact one (RK4's error at ``coarse_cfl =
        0.1`` is orders of magnitude below the band)."""
        p = np.asarray(points, float)
        back, _ = flow.advect(p, t, 0.0, coarse_cfl)
        label = self.initial(back)
        near = np.flatnonzero(np.abs(self.level(back)["d"]) < band)
        if len(near):
            label[near] = self.exact(p[near], t, flow, max_cfl)
        return label

    def error(self, points: np.ndarray, label: np.ndarray, t: float, flow: Flow) -> float:
        """Misclassified area: the fraction of the points whose ``label`` differs from the exact one."""
        return float(np.mean(np.asarray(label) != self.exact(points, t, flow)))


def initial_label(points: np.ndarray) -> np.ndarray:
    """The layer at t = 0: 1 below the interface (``z < 0.5 + 0.1 sin 2πx``), 0 above."""
    return Material("layer").initial(points)


def exact_label(points: np.ndarray, t: float, peclet: float, max_cfl: float = 0.002) -> np.ndarray:
    """The exact layer at ``points`` at time t in the steady flow of amplitude ``peclet``."""
    return Material("layer").exact(points, t, Flow(peclet), max_cfl)


def label_error(points: np.ndarray, label: np.ndarray, t: float, peclet: float) -> float:
    """Misclassified area of the layer in the steady flow (see :meth:`Material.error`)."""
    return Material("layer").error(points, label, t, Flow(peclet))
