"""The interface as the methods see it: nodes and normals from the sampled level function
(accurate, convergent, dimension-generic, never from the exact shape), and the stencil
engine (it agrees with ``fit``, it is exact on polynomials, it refuses bad stencils)."""
from __future__ import annotations

import numpy as np
import pytest

from mmsph_core import Radius, find_neighbors, fit, jitter, lattice
from mmsph_core.interface import FitSpec, Functionals, locate_interface, solve_stencils, tangent_basis
from mmsph_core.interface.localfit import GAMMAS
from mmsph_core.operator import FitError


def _circle_level(P, c=0.5, a=0.3):
    return np.linalg.norm(P - c, axis=1) - a


@pytest.mark.parametrize("noise", [0.0, 0.2])
def test_interface_nodes_converge_onto_the_circle(noise):
    """Node positions from the order-4 fit of the sampled signed distance: error falls
    at least 4 orders per doubling-ish (measured 5-6), normals at least 3."""
    pos, nrm = [], []
    for n in (32, 64):
        P = lattice(n, 2) if noise == 0 else jitter(lattice(n, 2), noise, 1 / n, np.random.default_rng(1))
        nodes = locate_interface(P, _circle_level(P), 1 / n)
        c = nodes.points - 0.5
        pos.append(np.max(np.abs(np.linalg.norm(c, axis=1) - 0.3)))
        nrm.append(np.max(np.abs(nodes.normals - c / np.linalg.norm(c, axis=1)[:, None])))
        gaps = np.diff(np.sort(np.arctan2(c[:, 1], c[:, 0]))) * 0.3 * n
        assert gaps.min() >= 0.6 - 1e-9 and gaps.max() < 2.0           # thinning keeps ~dx spacing
    assert pos[1] < 1e-6 and np.log2(pos[0] / pos[1]) > 4
    assert nrm[1] < 1e-4 and np.log2(nrm[0] / nrm[1]) > 3


def test_nodes_come_from_the_samples_not_the_shape():
    """A level function that is not a distance (``φ = 5(r² − a²)``) gives the same circle."""
    n = 32
    P = lattice(n, 2)
    a = locate_interface(P, _circle_level(P), 1 / n)
    b = locate_interface(P, 5 * (np.sum((P - 0.5) ** 2, axis=1) - 0.09), 1 / n)
    for nodes in (a, b):
        assert np.max(np.abs(np.linalg.norm(nodes.points - 0.5, axis=1) - 0.3)) < 1e-5


def test_sphere_in_3d():
    n = 16
    P = lattice(n, 3)
    nodes = locate_interface(P, np.linalg.norm(P - 0.5, axis=1) - 0.3, 1 / n)
    assert len(nodes) > 50
    assert np.max(np.abs(np.linalg.norm(nodes.points - 0.5, axis=1) - 0.3)) < 1e-3
    t = nodes.tangents
    assert t.shape == (len(nodes), 2, 3)
    assert np.allclose(np.einsum("mjk,mk->mj", t, nodes.normals), 0, atol=1e-12)
    assert np.allclose(np.einsum("mjk,mik->mji", t, t), np.eye(2), atol=1e-12)


def test_tangents_2d():
    n = np.array([[1.0, 0.0], [0.0, 1.0]])
    assert np.allclose(tangent_basis(n)[:, 0], [[0.0, 1.0], [-1.0, 0.0]])


def test_bad_level_values():
    P = lattice(8, 2)
    phi = _circle_level(P)
    phi[3] = np.nan
    with pytest.raises(ValueError, match="finite"):
        locate_interface(P, phi, 1 / 8)
    with pytest.raises(ValueError, match="one value per point"):
        locate_interface(P, phi[:-1], 1 / 8)
    with pytest.raises(ValueError, match="dx"):
        locate_interface(P, _circle_level(P), 0.0)


def _value_functionals(P, nb, re, nmom):
    rows, cols = nb.rows(), nb.indices
    w = (1 - np.linalg.norm(nb.offsets, axis=1) / re) ** 2
    G = GAMMAS(2)
    N = len(P)
    parts = []
    for m in range(nmom):
        for anchor, off, idx, weight, hard in ((rows, nb.offsets, cols, w, False),
                                               (np.arange(N), np.zeros((N, 2)), np.arange(N), np.ones(N), True)):
            E = len(anchor)
            gam = np.zeros((E, len(G)))
            gam[:, m] = 1
            parts.append(Functionals(anchor, off, gam, np.full(E, int(G[m].sum())), weight, np.full(E, hard),
                                     idx + m * N, np.ones(E), np.zeros(E), idx))
    return Functionals.concat(parts)


@pytest.mark.parametrize("sampling, order, nmom", [("value", 4, 1), ("mado", 5, 3)])
def test_the_engine_agrees_with_fit(sampling, order, nmom):
    """Anchored value (lsq) and value+gradient (mado) stencils of the engine equal those of
    :func:`mmsph_core.lsq.fit` with the same neighbours and weights, and so does the worst κ₂."""
    n = 12
    P = jitter(lattice(n, 2), 0.2, 1 / n, np.random.default_rng(3))
    re = 3.9 / n
    targets = ["lap", "fx"] + (["lap_x"] if nmom > 1 else [])
    op = fit(P, targets, order, sampling, neighbors=Radius(re))
    res = solve_stencils(_value_functionals(P, find_neighbors(P, radius=re), re, nmom), np.full(len(P), re), targets,
                         order, n_unknowns=nmom * len(P))
    for t in targets:
        assert abs(res.rows[t] - op.matrices[t]).max() <= 1e-9 * abs(op.matrices[t]).max()
    # fit's κ₂ are power-iteration lower bounds, exact near the largest one
    assert res.cond.max() == pytest.approx(op.diagnostics.max_cond, rel=1e-6)
    assert np.all(res.cond >= 0.999 * op.diagnostics.cond)


def test_a_degenerate_stencil_is_failed_not_returned():
    """Points on a line cannot fix a 2-D quadratic: cond = inf, the row is zero."""
    P = np.c_[np.linspace(0, 1, 9), np.full(9, 0.5)]
    re = 0.5
    res = solve_stencils(_value_functionals(P, find_neighbors(P, radius=re), re, 1), np.full(9, re), ["lap"], 2,
                         n_unknowns=9)
    assert np.all(res.failed) and np.all(np.isinf(res.cond))
    assert res.rows["lap"].nnz == 0


def test_fit_spec_checks():
    with pytest.raises(ValueError, match="radius"):
        FitSpec(order=4, radius=-1.0)
    with pytest.raises(ValueError, match="order"):
        FitSpec(order=0, radius=0.1)
    with pytest.raises(ValueError, match="weight"):
        FitSpec(order=4, radius=0.1, weight="nope")
    assert issubclass(FitError, ValueError)
