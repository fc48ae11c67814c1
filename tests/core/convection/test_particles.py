"""The particle model (mmsph_core.convection.particles): asking it for an operator moves no
particle."""
from __future__ import annotations

import numpy as np

from mmsph_core.convection import initial_points
from mmsph_core.convection.cloud import Mover
from mmsph_core.convection.flow import Flow

from support.convection_models import particle_model


def test_asking_for_an_operator_moves_no_particle():
    run = particle_model("mado", initial_points(8, 0.1, 0), 100.0, radius=3 * 1.3 / 8, h=1.3 / 8, order=4)
    moved = Mover(Flow(100.0)).move(run.start, 1e-3)
    x0, x1 = run.start.x.copy(), moved.x.copy()
    M1, c1 = run.model.operator(moved)
    M0, c0 = run.model.operator(run.start)
    np.testing.assert_array_equal(run.start.x, x0)
    np.testing.assert_array_equal(moved.x, x1)
    assert (M0 != M1).nnz > 0  # the operators of two clouds
    assert run.model.operator(moved)[0] is M1  # the same cloud: the same operator, not a refit
    assert run.model.n_refits == 2
