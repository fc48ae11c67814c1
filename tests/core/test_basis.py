"""The Taylor basis (mmsph_core.basis): multi-index counts, value and gradient rows, target names,
the monomial table of the compiled path."""
from __future__ import annotations

import numpy as np
import pytest

from mmsph_core import multi_indices
from mmsph_core.basis import gradient_rows, monomial_table, n_monomials, parse_target, value_rows


def test_multi_index_counts():
    assert n_monomials(2, 5) == 20  # the LSQ unknowns of eq 13
    assert n_monomials(2, 5, 2) == 18  # the multi-moment unknowns
    assert n_monomials(3, 4) == 34
    a = multi_indices(2, 3)
    assert [tuple(r) for r in a[:5]] == [(1, 0), (0, 1), (2, 0), (1, 1), (0, 2)]


def test_gradient_rows_are_derivatives_of_value_rows():
    rng = np.random.default_rng(1)
    s = rng.uniform(-1, 1, size=(7, 3))
    al = multi_indices(3, 5, 0)
    eps = 1e-6
    for k in range(3):
        e = np.zeros(3)
        e[k] = eps
        fd = (value_rows(s + e, al) - value_rows(s - e, al)) / (2 * eps)
        np.testing.assert_allclose(gradient_rows(s, al, k), fd, atol=1e-8)


def test_parse_target():
    assert parse_target("lap", 3) == {(2, 0, 0): 1.0, (0, 2, 0): 1.0, (0, 0, 2): 1.0}
    assert parse_target("lap_x", 2) == {(3, 0): 1.0, (1, 2): 1.0}
    assert parse_target("fxyy", 2) == {(1, 2): 1.0}
    with pytest.raises(ValueError, match="axis"):
        parse_target("fz", 2)
    with pytest.raises(ValueError, match="unknown target"):
        parse_target("grad", 2)


def test_monomial_table_matches_value_rows():
    rng = np.random.default_rng(3)
    s = rng.uniform(-1, 1, size=(4, 9, 3))
    for d in (1, 2, 3):
        T = monomial_table([s[..., k] for k in range(d)], 6)
        np.testing.assert_allclose(np.moveaxis(T, -2, -1), value_rows(s[..., :d], multi_indices(d, 6, 0)), atol=1e-15)
