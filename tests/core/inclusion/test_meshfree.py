"""The least-squares steady solvers (mado, and ido through the same assembly) on the
circular inclusion of radius 0.25: the convergence the one-sided treatment claims on
jittered clouds, and an operator without growing modes on the clouds where the interface
and wall stencils used to produce them."""
from __future__ import annotations

import numpy as np
import pytest

from mmsph_core import jitter, lattice
from mmsph_core.inclusion import (Inclusion, MaterialPair, SteadyOptions, inclusion_errors, max_real_eigenvalue,
                                  solve_inclusion)

FAST = SteadyOptions(conditioning=False)


def _solve(method, k, n, noise, seed, a=0.25):
    inc = Inclusion(k, a, (0.5, 0.5))
    P = lattice(n, 2) if noise == 0 else jitter(lattice(n, 2), noise, 1 / n, np.random.default_rng(seed))
    res = solve_inclusion(method, P, MaterialPair(inc.level, (k, 1.0)), inc.walls(), 1 / n, options=FAST)
    return res, inclusion_errors(res, inc)


@pytest.mark.parametrize("k", [10.0, 0.1])
def test_mado_is_third_order_at_least_and_below_1e_4_at_n_32(k):
    """Noise 0.2, seeds 1-3: the worst max err_T falls at order ≥ 3 from n = 16 to 32 and is
    ≤ 1e-4 at n = 32 (measured: k = 10 4.3e-4 → 1.8e-5, k = 0.1 9.7e-4 → 3.3e-5)."""
    e = {n: max(_solve("mado", k, n, 0.2, seed)[1]["err_T_max"] for seed in (1, 2, 3)) for n in (16, 32)}
    assert np.log2(e[16] / e[32]) >= 3.0
    assert e[32] <= 1e-4


@pytest.mark.parametrize("k", [100.0, 0.1])
def test_mado_has_no_growing_mode_on_jittered_clouds(k):
    """n = 16, noise 0.2: seeds on which the operator had eigenvalues with positive real
    parts next to a wall or the interface (up to +7e4) before the wall nodes carried their
    normal derivative and the node stencils a constant Laplacian; now every real part is
    negative (measured: at most −45 at k = 100, −8.5 at k = 0.1)."""
    worst = max(max_real_eigenvalue(_solve("mado", k, 16, 0.2, seed)[0])[0] for seed in (1, 3, 6, 7, 9, 11))
    assert worst < -1.0


@pytest.mark.parametrize("k", [10.0, 100.0])
def test_ido_has_no_growing_mode_on_the_lattice(k):
    """IDO on the lattice (n = 16) had +9.2e3 (k = 10) and +1.6e4 (k = 100); measured now −42, −43."""
    assert max_real_eigenvalue(_solve("ido", k, 16, 0.0, 0)[0])[0] < -20.0


def test_the_walls_carry_the_normal_derivative_and_the_top_heat_converges():
    """mado's wall nodes (but the corners) carry ∂T/∂n: 4n − 4 of them; the heat through the
    top wall from them converges (measured err_flux 6.6e-4 → 2.5e-5, k = 10, seed 1)."""
    (r16, e16), (r32, e32) = _solve("mado", 10.0, 16, 0.2, 1), _solve("mado", 10.0, 32, 0.2, 1)
    assert r16.diagnostics["n_wall_unknowns"] == 4 * 16 - 4
    assert e32["err_flux"] < 1e-4 and np.log2(e16["err_flux"] / e32["err_flux"]) > 3.0


@pytest.mark.parametrize("bad", [0, -1, 2.5, True])
def test_bad_node_order(bad):
    with pytest.raises(ValueError, match="node_order"):
        SteadyOptions(node_order=bad)
