"""Particle shifting laws (mmsph_core.convection.shifting): the Fickian shift (capped, in the
box, evening the cloud) and the Taylor correction (exact on polynomials of its degree)."""
from __future__ import annotations

import numpy as np
import pytest

from mmsph_core.convection import initial_points
from mmsph_core.convection.shifting import fickian_shift, min_spacing, taylor_correct

from support.shifted import DX, FITS, N_SIDE, _shifted_cloud


def _quad(p):
    x, z = p[:, 0], p[:, 1]
    f = 0.3 + 1.2 * x - 0.7 * z + 0.5 * x * x - 1.1 * x * z + 0.8 * z * z
    return f, 1.2 + x - 1.1 * z, -0.7 - 1.1 * x + 1.6 * z


def _lin(p):
    x, z = p[:, 0], p[:, 1]
    return 0.3 + 1.2 * x - 0.7 * z, np.full_like(x, 1.2), np.full_like(x, -0.7)


def test_fickian_shift_is_capped_stays_in_the_box_and_evens_the_cloud():
    p, delta = _shifted_cloud()
    assert np.max(np.linalg.norm(delta, axis=1)) <= 0.25 * DX * (1 + 1e-12)
    q = p + delta
    assert np.all((q >= 0) & (q <= 1))
    assert min_spacing(q) > min_spacing(p)
    # a regular lattice is an equilibrium: no shift (wall images included)
    assert np.max(np.abs(fickian_shift(initial_points(N_SIDE, 0.0, 0), 1.3 * DX, DX))) < 1e-14


@pytest.mark.parametrize("taylor_order,poly", [(2, _quad), (1, _lin)])
def test_mado_taylor_correction_is_exact_on_polynomials_of_its_degree(taylor_order, poly):
    p, delta = _shifted_cloud()
    assert np.max(np.linalg.norm(delta, axis=1)) > 0.1 * DX  # a real shift
    y = np.concatenate(poly(p))
    out = taylor_correct(p, y, delta, 3, FITS, taylor_order=taylor_order).reshape(3, -1)
    want = poly(p + delta)
    for k in range(3 if taylor_order == 2 else 1):  # order 1 keeps the gradients (exact: constant)
        np.testing.assert_allclose(out[k], want[k], rtol=0, atol=1e-10)
    if taylor_order == 1:
        np.testing.assert_allclose(out[1:], np.array(want[1:]), rtol=0, atol=1e-12)


def test_mado_second_order_correction_is_not_exact_on_cubics():
    """The test above can fail: on a cubic the correction leaves the δ³ term."""
    p, delta = _shifted_cloud()
    f = p[:, 0] ** 3
    y = np.concatenate([f, 3 * p[:, 0] ** 2, np.zeros(len(p))])
    out = taylor_correct(p, y, delta, 3, FITS)[: len(p)]
    err = np.abs(out - (p[:, 0] + delta[:, 0]) ** 3)
    np.testing.assert_allclose(err, np.abs(delta[:, 0]) ** 3, rtol=1e-6, atol=1e-12)  # exactly δ³
    assert err.max() > 1e-6


@pytest.mark.parametrize("taylor_order,poly", [(2, _quad), (1, _lin)])
def test_value_only_taylor_correction_is_exact_on_polynomials_of_its_degree(taylor_order, poly):
    p, delta = _shifted_cloud()
    T = poly(p)[0]
    out = taylor_correct(p, T, delta, 1, FITS, taylor_order=taylor_order)
    np.testing.assert_allclose(out, poly(p + delta)[0], rtol=0, atol=1e-10)
    if taylor_order == 1:  # and not on quadratics
        out = taylor_correct(p, _quad(p)[0], delta, 1, FITS, taylor_order=1)
        assert np.max(np.abs(out - _quad(p + delta)[0])) > 1e-6
