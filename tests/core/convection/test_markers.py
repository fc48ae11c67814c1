"""Marker-in-cell: the cells' conductivities from passive markers, the finite-volume
diffusion with insulated side walls, and the markers' return in a reversing flow."""
import numpy as np
import pytest

from mmsph_core.convection import Flow
from mmsph_core.convection.markers import PLATES, SIDES, MarkerCells
from mmsph_core.convection.materials import Material
from mmsph_core.inclusion.finite_volume import fv_system
from mmsph_core.interface.means import harmonic_mean


def test_cells_are_harmonic_means_of_their_markers():
    n, m, k = 16, 4, 10.0
    cells = MarkerCells(Material("disk"), k, n, m, Flow(10.0, 0.04))
    kc, label = cells.cells(0.0)
    inside = cells.label.reshape(n, m, n, m).transpose(0, 2, 1, 3).reshape(n, n, m * m)
    frac = inside.mean(axis=2)
    np.testing.assert_allclose(kc, 1.0 / (frac / k + (1 - frac)), rtol=1e-14)
    assert np.allclose(kc[frac == 1], k, rtol=1e-14) and np.all(kc[frac == 0] == 1.0)
    np.testing.assert_array_equal(label.reshape(n, n), (frac > 0.5).astype(float))
    # the markers sample the disk's area
    assert abs(cells.label.mean() - np.pi * 0.15**2) < 2e-3


def test_markers_come_back_at_the_period():
    flow = Flow(10.0, 0.04)
    cells = MarkerCells(Material("disk"), 10.0, 16, 4, flow)
    start = cells.x.copy()
    k0 = cells.cells(0.0)[0].copy()
    for t in np.linspace(0.0, 0.04, 9)[1:]:
        cells.cells(t)
    assert np.abs(cells.x - start).max() < 1e-9
    np.testing.assert_array_equal(cells.cells(0.04)[0], k0)
    assert cells.n_empty == 0


def test_fv_diffusion_is_exact_across_a_face_aligned_layer():
    # κ = k below z = 1/2 (on a cell face): T piecewise linear with a continuous flux is
    # a steady state of the harmonic-mean balance, with the plates' T and insulated sides
    n, k = 8, 7.0
    kc = np.ones((n, n))
    kc[:, : n // 2] = k
    z = (np.arange(n) + 0.5) / n
    # flux q through both layers: T(0) = 1, T(1) = 0, T(1/2) = 1 − q/(2k)
    q = 1.0 / (0.5 / k + 0.5)
    T = np.where(z < 0.5, 1.0 - q * z / k, (1.0 - q * 0.5 / k) - q * (z - 0.5))
    A, c, _ = fv_system(kc, PLATES, harmonic_mean, insulated=SIDES)
    field = np.tile(T, (n, 1)).ravel()
    np.testing.assert_allclose(A @ field + c, 0.0, atol=1e-12)
    # the side walls pass nothing: a field varying in x alone has no wall term there
    A1, c1, _ = fv_system(np.ones((n, n)), PLATES, harmonic_mean, insulated=SIDES)
    x = (np.arange(n) + 0.5) / n
    assert np.abs((A1 @ np.repeat(np.cos(np.pi * x), n))[::n]).max() > 0  # interior coupling only
    assert np.allclose(c1.reshape(n, n)[:, 0], 2.0) and np.allclose(c1.reshape(n, n)[:, -1], 0.0)


def test_bad_marker_count():
    with pytest.raises(ValueError, match="markers per cell side"):
        MarkerCells(Material("disk"), 10.0, 8, 0, Flow(10.0))
