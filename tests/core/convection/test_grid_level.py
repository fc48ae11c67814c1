"""fd with the material as its advected level function (mmsph_core.convection.grid_level):
the cubic interpolant, the cells' harmonic means of their samples, the level function
advected at fd's order and back at the period whatever steps asked for it."""
import numpy as np
import pytest

from mmsph_core.convection import Flow
from mmsph_core.convection.grid_level import LevelCells, cubic_interpolation
from mmsph_core.convection.materials import Material
from mmsph_core.methods import GridSettings, get_method
from mmsph_core.points import lattice


def _cells(n, flow, kappa=10.0, samples=4, shape="disk"):
    return LevelCells(get_method("fd"), GridSettings(order=5, fd_order=4), n, flow, Material(shape), kappa, samples)


def test_the_cubic_interpolant_is_exact_for_cubics_up_to_the_walls():
    n = 8
    x = np.linspace(0.0, 1.0, 41)
    nodes = (np.arange(n) + 0.5) / n
    R = cubic_interpolation(n, x)
    for p in (lambda s: 1.0 + 0 * s, lambda s: 2 * s - 0.3, lambda s: s**3 - 0.7 * s**2):
        np.testing.assert_allclose(R @ p(nodes), p(x), atol=1e-13)
    assert np.abs(R @ nodes**4 - x**4).max() > 1e-6  # not beyond: the test can fail
    with pytest.raises(ValueError, match="at least 4 nodes"):
        cubic_interpolation(3, x)


def test_the_interpolants_weights_are_fd_weights_bit_for_bit():
    """The weights of many points at once are those of fd_weights point by point (the same
    recurrence), and the 2-D interpolant's row is their tensor product, x slowest."""
    from mmsph_core.convection.grid_level import _interpolation
    from mmsph_core.grid.fd import fd_weights

    n = 8
    pts = np.vstack([np.random.default_rng(3).random((40, 2)), [[0.0, 0.0], [1.0, 1.0], [0.0, 1.0]]])
    R = cubic_interpolation(n, pts[:, 0]).toarray()
    R2 = _interpolation(n, pts).toarray()
    for r, (x, z) in enumerate(pts):
        wx, wz = np.zeros(n), np.zeros(n)
        for w, p in ((wx, x), (wz, z)):
            s = int(np.clip(np.floor(p * n - 0.5) - 1, 0, n - 4))
            w[s:s + 4] = fd_weights(p * n - 0.5, np.arange(s, s + 4, dtype=float), 0)
        np.testing.assert_array_equal(R[r], wx)
        np.testing.assert_array_equal(R2[r], np.outer(wx, wz).ravel())


def test_cells_are_harmonic_means_of_their_samples_and_the_disk_area_is_sampled():
    n, m, k = 32, 4, 10.0
    cells = _cells(n, Flow(10.0, 0.04), k, m)
    kc, label = cells.cells(0.0)
    # the samples' fraction inside each cell from the conductivity, inverted
    frac = (1.0 / kc - 1.0) / (1.0 / k - 1.0)
    np.testing.assert_allclose(frac * m * m, np.round(frac * m * m), atol=1e-9)  # whole samples
    assert np.allclose(kc[np.isclose(frac, 1)], k) and np.all(kc[np.isclose(frac, 0)] == 1.0)
    assert abs(frac.mean() - np.pi * 0.15**2) < 1e-3
    np.testing.assert_array_equal(label, Material("disk").initial(lattice(n, 2)))


def test_the_level_function_is_back_at_the_period_and_does_not_depend_on_the_steps_asked():
    flow = Flow(100.0, 0.04)
    a, b = _cells(16, flow), _cells(16, flow)
    phi0 = a.level(0.0).copy()
    for t in np.linspace(0.0, 0.04, 13)[1:]:  # one set of times...
        a.level(t)
    late = a.level(0.017)
    np.testing.assert_array_equal(b.level(0.017), late)  # ... or none before: the same φ
    np.testing.assert_array_equal(a.level(0.04), phi0)
    assert np.abs(a.level(0.02) - phi0).max() > 0.01  # it did move


def test_the_advected_level_function_converges_at_fds_order():
    """Against the start's level function at the foot of the backward trajectory, at P/2
    (U = 10, P = 0.04): RMS error falls at fd's order 4 (measured 1.0e-5, 6.0e-7, 3.8e-8;
    at U = 100 the walls' shear layers are not resolved below n = 128)."""
    flow = Flow(10.0, 0.04)
    err = []
    for n in (16, 32, 64):
        pts = lattice(n, 2)
        back, _ = flow.advect(pts, 0.02, 0.0, 0.002)
        exact = Material("disk").level_moments(back)["f"]
        err.append(np.sqrt(np.mean((_cells(n, flow).level(0.02) - exact) ** 2)))
    orders = np.log2(np.array(err[:-1]) / np.array(err[1:]))
    assert orders.min() > 3.5, (err, orders)


def test_the_material_elsewhere_is_the_sign_of_the_interpolant():
    cells = _cells(16, Flow(10.0, 0.04))
    fine = lattice(128, 2)
    exact = Material("disk").initial(fine)
    assert np.mean(cells.classify(fine, 0.0) != exact) < 1e-3


def test_level_cells_refuse_what_they_cannot_do():
    with pytest.raises(ValueError, match="carries moments"):
        LevelCells(get_method("ido"), GridSettings(), 16, Flow(10.0), Material("disk"), 10.0)
    with pytest.raises(ValueError, match="samples per cell side"):
        _cells(16, Flow(10.0), samples=0)
