"""The grid model (mmsph_core.convection.grid_model): the material indicator starts smoothed
over one spacing and is classified at one half."""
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
    run = grid_model(method, n, Flow(100.0, 0.04), radius=3.9 / n, material=Material("disk"))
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
