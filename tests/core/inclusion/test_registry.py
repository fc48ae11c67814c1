"""The steady solvers across a conductivity jump: exact where they must be (a linear field
at k = 1, a piecewise-linear field across a straight interface), convergent at the orders
claimed, stable, and strict about bad input."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from mmsph_core import jitter, lattice
from mmsph_core.inclusion import (SOLVERS, Inclusion, MaterialPair, SteadyError, SteadyOptions, WallData, inclusion_errors,
                                  max_real_eigenvalue, solve_inclusion, solve_system, treatments)
from mmsph_core.operator import FitError

FAST = SteadyOptions(conditioning=False)
GRID = {name for name, entry in SOLVERS.items() if entry.lattice}


def _points(n, noise, seed=0):
    return lattice(n, 2) if noise == 0 else jitter(lattice(n, 2), noise, 1 / n, np.random.default_rng(seed))


def _linear():
    g = np.array([0.7, -0.4])
    return WallData(lambda P: 0.3 + P @ g, lambda P: np.tile(g, (len(P), 1))), (lambda P: 0.3 + P @ g)


CASES = [(m, t) for m in SOLVERS for t in treatments(m)]


@pytest.mark.parametrize("method, interface", CASES)
@pytest.mark.parametrize("noise", [0.0, 0.2])
def test_k_one_is_exact_on_a_linear_field(method, interface, noise):
    """With κ = 1 on both sides of a circle every method and treatment reproduces a linear
    T to rounding (classic SPH only on the lattice: eq 36 is not exact on irregular points)."""
    if noise and method in GRID:
        pytest.skip("grid methods run on the lattice")
    n = 16
    walls, T = _linear()
    inc = Inclusion(2.0, 0.2, (0.5, 0.5))
    P = _points(n, noise)
    res = solve_inclusion(method, P, MaterialPair(inc.level, (1.0, 1.0)), walls, 1 / n, interface=interface, options=FAST)
    err = np.max(np.abs(res.T - T(P)))
    if method == "sph" and noise:
        assert err > 1e-4                                # not consistent off the lattice: this can fail
    else:
        assert err < 1e-10
        assert res.heat_top == pytest.approx(0.4, rel=2e-2 if method == "sph" else 1e-10)


def _piecewise(normal, point, kappa, gn=0.9, gt=0.4):
    """A piecewise-linear T across the line through ``point`` with ``normal`` that meets the
    jump conditions: the same tangential slope, normal slopes ``gn/κ_s`` (the same flux)."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    t = np.array([-n[1], n[0]])
    g = [gn / kappa[s] * n + gt * t for s in (0, 1)]
    level = lambda P: (P - point) @ n

    def T(P):
        side = level(P) >= 0
        return 0.3 + np.where(side, (P - point) @ g[1], (P - point) @ g[0])

    def G(P):
        return np.where((level(P) >= 0)[:, None], g[1], g[0])

    return MaterialPair(level, kappa), WallData(T, G), T


@pytest.mark.parametrize("method", ["lsq", "mado", "ido"])
@pytest.mark.parametrize("noise", [0.0, 0.2])
def test_one_sided_is_exact_across_a_straight_interface(method, noise):
    if noise and method in GRID:
        pytest.skip("grid methods run on the lattice")
    n = 16
    material, walls, T = _piecewise((0.6, 0.8), np.array([0.5, 0.43]), (7.0, 1.0))
    P = _points(n, noise, seed=2)
    res = solve_inclusion(method, P, material, walls, 1 / n, interface="one-sided", options=FAST)
    assert np.max(np.abs(res.T - T(P))) < 1e-10
    assert res.diagnostics["n_interface"] > 10 and res.diagnostics["n_slaved"] >= 0


@pytest.mark.parametrize("method", ["fd", "sph"])
def test_harmonic_means_are_exact_across_an_interface_on_a_cell_face(method):
    """An interface on a cell face (x = 1/2, normal to an axis): the harmonic face mean of
    finite volumes, and the harmonic pair mean of SPH whose support reaches one column
    across (h = 0.9 dx), give the exact flux; the arithmetic mean does not."""
    n = 16
    material, walls, T = _piecewise((1.0, 0.0), np.array([0.5, 0.5]), (7.0, 1.0))
    P = lattice(n, 2)
    opts = SteadyOptions(conditioning=False, h=0.9)
    good = solve_inclusion(method, P, material, walls, 1 / n, interface="harmonic", options=opts)
    bad = solve_inclusion(method, P, material, walls, 1 / n, interface="none", options=opts)
    assert np.max(np.abs(good.T - T(P))) < 1e-12
    assert np.max(np.abs(bad.T - T(P))) > 1e-3


def _errors(method, interface, k, a, noise, ns):
    inc = Inclusion(k, a, (0.5, 0.5))
    out = []
    for n in ns:
        res = solve_inclusion(method, _points(n, noise), MaterialPair(inc.level, (k, 1.0)), inc.walls(), 1 / n,
                              interface=interface, options=FAST)
        out.append(inclusion_errors(res, inc)["err_T_max"])
    return np.array(out)


def test_the_grid_baseline_reproduces_the_measured_table():
    """Cell-centred FV, 16 × 16 harmonic markers, a = 0.15 centred, k = 10 and 0.1: the
    published three digits."""
    for k, table in ((10.0, [1.99e-2, 1.19e-2, 7.08e-3]), (0.1, [2.60e-2, 1.61e-2, 8.85e-3])):
        e = _errors("fd", "harmonic", k, 0.15, 0.0, (16, 32, 64))
        assert [float(f"{x:.3g}") for x in e] == table


@pytest.mark.parametrize("method, noise, k, lowest", [
    ("mado", 0.0, 0.1, 4.0), ("mado", 0.2, 10.0, 4.0), ("lsq", 0.0, 10.0, 3.0), ("lsq", 0.2, 0.1, 3.0),
    ("ido", 0.0, 10.0, 4.0)])
def test_one_sided_converges_fast(method, noise, k, lowest):
    """Observed order of max err_T from n = 16 to 32 on a resolved inclusion (a = 0.3)."""
    e = _errors(method, "one-sided", k, 0.3, noise, (16, 32))
    assert np.log2(e[0] / e[1]) > lowest


@pytest.mark.parametrize("method, interface", [("fd", "harmonic"), ("fd", "none"), ("sph", "harmonic"),
                                               ("lsq", "none")])
def test_the_untreated_kink_and_the_baseline_are_first_order_at_best(method, interface):
    e = _errors(method, interface, 10.0, 0.15, 0.0, (16, 32, 64))
    assert e[-1] > 1e-3 and np.log2(e[0] / e[-1]) / 2 < 1.6


@pytest.mark.parametrize("method, noise", [("fd", 0.0), ("sph", 0.0), ("lsq", 0.2), ("mado", 0.0), ("mado", 0.2),
                                           ("ido", 0.0)])
def test_no_growing_mode(method, noise):
    """The steady operator (interface unknowns eliminated) has no eigenvalue with a positive
    real part, at k = 10 and 0.1 (n = 16)."""
    for k in (10.0, 0.1):
        inc = Inclusion(k, 0.15, (0.5, 0.5))
        res = solve_inclusion(method, _points(16, noise), MaterialPair(inc.level, (k, 1.0)), inc.walls(), 1 / 16,
                              options=FAST)
        assert max_real_eigenvalue(res)[0] < 0


# ---------------------------------------------------------------------------- bad input
def _one(method="mado", interface=None, points=None, material=None, options=FAST):
    inc = Inclusion(10.0, 0.15, (0.5, 0.5))
    P = _points(8, 0.0) if points is None else points
    return solve_inclusion(method, P, material or MaterialPair(inc.level, (10.0, 1.0)), inc.walls(), 1 / 8,
                           interface=interface, options=options)


@pytest.mark.parametrize("method, interface", [("mado", "harmonic"), ("lsq", "harmonic"), ("fd", "one-sided"),
                                               ("sph", "one-sided"), ("ido", "harmonic")])
def test_a_treatment_the_method_cannot_do(method, interface):
    with pytest.raises(ValueError, match=f"cannot do the interface treatment '{interface}'; it can do"):
        _one(method, interface)


def test_unknown_method_and_points_off_the_lattice():
    with pytest.raises(ValueError, match="no steady solver for method 'fdx'; allowed"):
        _one("fdx")
    with pytest.raises(ValueError, match="cell-centred lattice"):
        _one("fd", points=_points(8, 0.2))


@pytest.mark.parametrize("kappa", [(0.0, 1.0), (-1.0, 1.0), (np.inf, 1.0), (np.nan, 1.0), (1.0,)])
def test_bad_conductivities(kappa):
    inc = Inclusion(10.0, 0.15)
    with pytest.raises(ValueError, match="conductivit"):
        MaterialPair(inc.level, kappa)


def test_bad_options():
    for bad in (dict(order=0), dict(h=-1.0), dict(slave_band=np.nan), dict(markers=0)):
        with pytest.raises(ValueError):
            SteadyOptions(**bad)


def test_an_interface_without_same_side_neighbours_is_an_error():
    """An inclusion of the size of the spacing (a = 0.72 dx) holds four points, all within the
    slaved band: its interface stencils see interface nodes only, which cannot fix them,
    and the error says so (after enlarging the support)."""
    inc = Inclusion(10.0, 0.045, (0.5, 0.5))
    with pytest.raises(FitError, match="stay degenerate"):
        solve_inclusion("mado", lattice(16, 2), MaterialPair(inc.level, (10.0, 1.0)), inc.walls(), 1 / 16, options=FAST)


def test_singular_and_non_finite_systems():
    with pytest.raises(SteadyError, match="singular"):
        solve_system(sp.csr_matrix(np.array([[1.0, 1.0], [1.0, 1.0]])), np.ones(2))
    with pytest.raises(SteadyError, match="non-finite"):
        solve_system(sp.csr_matrix(np.array([[np.nan, 0.0], [0.0, 1.0]])), np.ones(2))
