"""Assembling the stencils of a fit (mmsph_core.lsq.assemble): only the requested targets, and
lists longer than the radius give the same matrices without stored zeros."""
from __future__ import annotations

import numpy as np
import pytest

from mmsph_core import fit, jitter, lattice

from support.clouds import jittered_cloud


@pytest.mark.parametrize("sampling", ["value", "value+gradient"])
def test_lists_longer_than_the_radius_give_the_same_matrices_without_stored_zeros(sampling):
    from mmsph_core.neighbors import find_neighbors
    pts = jitter(lattice(12, 2), 0.2, 1 / 12, np.random.default_rng(3))
    re = 3.9 / 12
    plain = fit(pts, ["lap", "fx"], 4, sampling, neighbors=re)
    wide = fit(pts, ["lap", "fx"], 4, sampling, neighbors=find_neighbors(pts, radius=1.5 * re).with_radius(re))
    for t in ("lap", "fx"):
        A, B = plain.matrices[t], wide.matrices[t]
        assert A.nnz == B.nnz
        np.testing.assert_allclose(B.toarray(), A.toarray(), rtol=0, atol=1e-9 * abs(A).max())


def test_only_requested_targets_are_assembled():
    pts = jittered_cloud(12)
    op = fit(pts, ["fxx"], 4, neighbors=4.2 / 12)
    assert op.targets == ("fxx",)
    both = fit(pts, ["fxx", "lap"], 4, neighbors=4.2 / 12)
    np.testing.assert_allclose(both.matrices["fxx"].toarray(), op.matrices["fxx"].toarray(), rtol=0, atol=1e-12 * abs(op.matrices["fxx"]).max())
