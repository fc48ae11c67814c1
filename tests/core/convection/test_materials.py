"""Materials carried by the flow (mmsph_core.convection.materials): the shapes, their exact
positions, the level function, the label at time zero."""
from __future__ import annotations

import numpy as np
import pytest

from mmsph_core.convection import initial_points
from mmsph_core.convection.flow import Flow
from mmsph_core.convection.materials import Material, exact_label, initial_label, label_error


# ------------------------------------------------------------------ the materials
def test_material_shapes_and_their_exact_positions():
    disk = Material("disk")
    pts = initial_points(200, 0.0, 0)
    assert abs(disk.initial(pts).mean() - disk.area) < 2e-3 and abs(disk.area - np.pi * 0.0225) < 1e-15
    assert abs(Material("layer").initial(pts).mean() - 0.5) < 3e-3
    flow = Flow(100.0, 0.04)
    # at t = P the exact material is the initial one; at P/2 it has moved but kept its area
    np.testing.assert_array_equal(disk.exact(pts, 0.04, flow), disk.initial(pts))
    half = disk.exact(pts, 0.02, flow)
    assert np.mean(half != disk.initial(pts)) > 0.02 and abs(half.mean() - disk.area) < 3e-3
    with pytest.raises(ValueError, match="unknown material 'cube'; allowed: layer, disk"):
        Material("cube")


# ------------------------------------------------------------------ the indicator's start
@pytest.mark.parametrize("shape", ["disk", "layer"])
def test_a_materials_level_function_is_its_shape_and_its_derivatives_are_exact(shape):
    """``level`` is negative exactly inside the shape (``initial``), the disk's is the
    signed distance (−0.15 at the centre (0.5, 0.75), unit gradient), and d_x, d_z, d_xz are
    the derivatives of d (central differences agree to 1e-6)."""
    m = Material(shape)
    pts = initial_points(64, 0.3, 1)
    lv = m.level(pts)
    np.testing.assert_array_equal(lv["d"] < 0, m.initial(pts) == 1)
    h = 1e-5
    shifted = {(a, b): m.level(pts + np.array([a * h, b * h]))["d"] for a in (-1, 0, 1) for b in (-1, 0, 1)}
    np.testing.assert_allclose(lv["dx"], (shifted[1, 0] - shifted[-1, 0]) / (2 * h), rtol=0, atol=1e-6)
    np.testing.assert_allclose(lv["dz"], (shifted[0, 1] - shifted[0, -1]) / (2 * h), rtol=0, atol=1e-6)
    dxz = (shifted[1, 1] - shifted[1, -1] - shifted[-1, 1] + shifted[-1, -1]) / (4 * h * h)
    np.testing.assert_allclose(lv["dxz"], dxz, rtol=1e-4, atol=1e-3)
    if shape == "disk":
        assert m.level(np.array([[0.5, 0.75]]) + 1e-12)["d"][0] == pytest.approx(-0.15)
        np.testing.assert_allclose(np.hypot(lv["dx"], lv["dz"]), 1.0, rtol=1e-12)


def test_exact_label_at_time_zero_is_the_initial_label():
    p = initial_points(16, 0.2, 3)
    np.testing.assert_array_equal(exact_label(p, 0.0, 100.0), initial_label(p))
    lab = initial_label(p)
    assert 0.3 < lab.mean() < 0.7
    assert label_error(p, lab, 0.0, 100.0) == 0.0


@pytest.mark.parametrize("shape", ["disk", "layer"])
def test_the_banded_exact_material_is_the_exact_one(shape):
    """Traced back coarsely everywhere and finely near the interface, the exact material on
    a fine lattice is the finely traced one, point for point (U = 100 at P/2)."""
    from mmsph_core.points import lattice

    m, flow = Material(shape), Flow(100.0, 0.04)
    pts = lattice(160, 2)
    fine = m.exact(pts, 0.02, flow, max_cfl=0.01)
    np.testing.assert_array_equal(m.exact_banded(pts, 0.02, flow, max_cfl=0.01), fine)
    # the coarse trace alone is not it: the band does the work
    coarse = m.exact(pts, 0.02, flow, max_cfl=1.0)
    assert np.any(coarse != fine)
