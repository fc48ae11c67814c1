"""The one operator type (mmsph_core.operator): what the grid builders return is an Operator
(shape-checked apply, the algebra) whose terms are Affine and still unpack as (A, c)."""
from __future__ import annotations

import numpy as np
import pytest

from mmsph_core.grid import fd_operators, ido_operators

from support.grid import ALL_EVEN


def test_grid_builders_return_operators_like_every_builder():
    """fd_operators and ido_operators give an Operator (shape-checked apply, the algebra),
    whose terms still unpack as (A, c)."""
    from mmsph_core.operator import Affine, Operator
    n = 8
    x = (np.arange(n) + 0.5) / n
    X, Y = np.meshgrid(x, x, indexing="ij")
    f = (X ** 2 + X * Y).ravel()
    fd = fd_operators(n, 2, ["fxx", "lap"], order=4)
    assert isinstance(fd, Operator) and fd.method == "fd" and fd.n_moments == 1 and list(fd) == ["fxx", "lap"]
    A, c = fd["lap"]
    assert isinstance(fd["lap"], Affine)
    np.testing.assert_allclose(fd.apply("lap", f), A @ f + c)
    np.testing.assert_allclose(fd.apply("lap", f), 2.0, atol=1e-9)
    ido = ido_operators(n, 2, ["lap"], parity=ALL_EVEN)
    assert ido.method == "ido" and ido.n_moments == 4
    u = np.array([f, (2 * X + Y).ravel(), X.ravel(), np.ones(n * n)])
    with pytest.raises(ValueError, match="transposed"):
        ido.apply("lap", u.T)
    interior = ((X > 0.2) & (X < 0.8) & (Y > 0.2) & (Y < 0.8)).ravel()
    np.testing.assert_allclose(ido.apply("lap", u)[interior], 2.0, atol=1e-9)
