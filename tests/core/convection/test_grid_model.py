"""The grid model (mmsph_core.convection.grid_model): the material starts as its level
function (classified by its sign) or as the indicator smoothed over one spacing
(classified at one half)."""
from __future__ import annotations

import numpy as np
import pytest

from mmsph_core.convection.flow import Flow
from mmsph_core.convection.materials import Material

from support.convection_models import grid_model


@pytest.mark.parametrize("method", ["fd", "ido"])
def test_a_grid_method_starts_from_the_material_smoothed_over_one_spacing_and_classifies_at_one_half(method):
    """The Eulerian indicator starts smoothed over one spacing with its exact derivative
    moments (Material.smooth), so that classified at ½ it is the material exactly; a value
    just below ½ is outside, ½ and above inside."""
    n = 24
    run = grid_model(method, n, Flow(100.0, 0.04), radius=3.9 / n, material=Material("disk", "indicator"))
    model, start = run.model, run.start
    pts = start.x
    N = n * n
    y = model.initial_state(start)
    nT = model.n_moments * N
    smooth = Material("disk").smooth(pts, 1.0 / n)
    for k, moment in enumerate(model.method.moments(2)):
        np.testing.assert_array_equal(y[nT + k * N: nT + (k + 1) * N], smooth[moment])
    indicator = y[nT:nT + N]
    assert np.any((indicator > 0.05) & (indicator < 0.95))  # smooth across the interface, not a step
    np.testing.assert_array_equal(model.material_label(start, y), Material("disk").initial(pts))
    probe = y.copy()
    probe[nT:nT + 4] = [0.45, 0.4999, 0.5, 0.55]
    np.testing.assert_array_equal(model.material_label(start, probe)[:4], [0.0, 0.0, 1.0, 1.0])


@pytest.mark.parametrize("method", ["fd", "ido"])
def test_a_grid_method_starts_from_the_level_function_and_classifies_by_its_sign(method):
    """The level field starts as Material.level_moments (for ido with its gradient and
    cross moments), its sign is the material; a value just above 0 is outside."""
    n = 24
    material = Material("disk")
    run = grid_model(method, n, Flow(100.0, 0.04), radius=3.9 / n, material=material)
    model, start = run.model, run.start
    pts, N = start.x, n * n
    y = model.initial_state(start)
    nT = model.n_moments * N
    level = material.level_moments(pts)
    for k, moment in enumerate(model.method.moments(2)):
        np.testing.assert_array_equal(y[nT + k * N: nT + (k + 1) * N], level[moment])
    np.testing.assert_array_equal(model.material_label(start, y), material.initial(pts))
    probe = y.copy()
    probe[nT:nT + 3] = [-1e-12, 0.0, 1e-12]
    np.testing.assert_array_equal(model.material_label(start, probe)[:3], [1.0, 0.0, 0.0])


@pytest.mark.parametrize("method", ["fd", "ido"])
def test_the_grid_classifies_a_fine_lattice_with_its_interpolant_of_the_level_function(method):
    """At t = 0 the interpolant of the level function puts the disk's circle within a
    small fraction of a spacing: the misclassified area on a 256² lattice is far below the
    nearest-node label's (the baseline)."""
    from mmsph_core.points import lattice

    n = 16
    material = Material("disk")
    run = grid_model(method, n, Flow(100.0, 0.04), radius=3.9 / n, material=material)
    model, start = run.model, run.start
    y = model.initial_state(start)
    fine = lattice(256, 2)
    exact = material.initial(fine)
    area = np.mean(model.classify(start, y, fine) != exact)
    nearest = np.mean(model.classify(start, y, fine, nearest=True) != exact)
    assert area < 2e-4 < 0.1 * nearest, (area, nearest)
