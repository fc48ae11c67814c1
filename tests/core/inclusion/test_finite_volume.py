"""The grid baseline (cell-centred finite volumes, marker-in-cell harmonic conductivities):
its defaults are the baseline's (harmonic, 16 × 16 markers), it reproduces the measured
table to 256 × 256, and its exactness holds on an interface along cell faces only."""
from __future__ import annotations

import numpy as np
import pytest

from mmsph_core import lattice
from mmsph_core.inclusion import Inclusion, MaterialPair, SteadyOptions, WallData, inclusion_errors, solve_inclusion, \
    treatments

FAST = SteadyOptions(conditioning=False)


def test_the_default_baseline_is_harmonic_with_16_markers_per_axis():
    assert treatments("fd")[0] == "harmonic" and SteadyOptions().markers == 16


@pytest.mark.parametrize("k, table", [(10.0, [2.63e-3, 1.59e-3]), (0.1, [4.73e-3, 2.44e-3])])
def test_the_measured_table_at_128_and_256(k, table):
    """a = 0.15 centred, the default options: max err_T to three digits at n = 128, 256 (the
    rows for n = 16-64 are checked in the solvers' tests)."""
    inc = Inclusion(k, 0.15, (0.5, 0.5))
    out = []
    for n in (128, 256):
        res = solve_inclusion("fd", lattice(n, 2), MaterialPair(inc.level, (k, 1.0)), inc.walls(), 1 / n, options=FAST)
        out.append(float(f"{inclusion_errors(res, inc)['err_T_max']:.3g}"))
    assert out == table


def test_harmonic_faces_are_not_exact_across_an_oblique_interface():
    """A piecewise-linear T that meets the jump conditions across the line through (0.5, 0.43)
    with normal (0.6, 0.8): the harmonic face mean is the series conductivity of a face only
    when the interface is parallel to it, so here the error is of the size of a cell's
    misfit (measured 1.0e-2 at n = 16; the arithmetic mean 3.0e-2), not rounding."""
    n, kappa = 16, (7.0, 1.0)
    normal = np.array([0.6, 0.8])
    t = np.array([-normal[1], normal[0]])
    point = np.array([0.5, 0.43])
    g = [0.9 / kappa[s] * normal + 0.4 * t for s in (0, 1)]
    level = lambda P: (P - point) @ normal
    T = lambda P: 0.3 + np.where(level(P) >= 0, (P - point) @ g[1], (P - point) @ g[0])
    G = lambda P: np.where((level(P) >= 0)[:, None], g[1], g[0])
    P = lattice(n, 2)
    res = solve_inclusion("fd", P, MaterialPair(level, kappa), WallData(T, G), 1 / n, options=FAST)
    assert np.max(np.abs(res.T - T(P))) > 1e-3
