"""What the grid builders share (mmsph_core.grid.common): the offsets of summed targets
(f_xx + f_yy) add up, whichever walls carry the values."""
from __future__ import annotations

import numpy as np
import pytest

from mmsph_core.grid import fd_operators, ido_operators
from mmsph_core.points import lattice

from support.grid import mix_field, wall_adjacent_mask


def _transposed_mix(p):
    """mix_field with x and y swapped: f = 1 − x + sin(πx) cos(πy), valued walls at x = 0, 1."""
    d = mix_field(p[:, ::-1])
    swap = str.maketrans("xy", "yx")
    def renamed(k):
        head, tail = ("lap", k[3:]) if k.startswith("lap") else ("f", k[1:])
        return head + "".join(sorted(tail.translate(swap)))
    return {renamed(k): v for k, v in d.items()}


PARITY_X_VALUED = {"x-": ("odd", 1.0), "x+": ("odd", 0.0), "y-": "even", "y+": "even"}


@pytest.mark.parametrize("builder", ["fd", "ido"])
def test_the_walls_of_x_carry_their_values_into_summed_targets_as_those_of_y_do(builder):
    """The Laplacian is a sum of pieces (f_xx + f_yy), each with its own offset; the field
    of test_fd_mirror_full_order_at_walls with x and y swapped puts the wall values on the
    x walls, whose piece is not the last: the offsets must add up, and the operator is of
    full order at the walls."""
    errs = []
    for n in (20, 40):
        p = lattice(n, 2)
        d = _transposed_mix(p)
        if builder == "fd":
            A, c = fd_operators(n, 2, ["lap"], order=4, closure="mirror", parity=PARITY_X_VALUED)["lap"]
            got = A @ d["f"] + c
        else:
            A, c = ido_operators(n, 2, ["lap"], parity=PARITY_X_VALUED)["lap"]
            got = A @ np.concatenate([d["f"], d["fx"], d["fy"], d["fxy"]]) + c
        assert np.abs(c).max() > 0
        errs.append(np.abs(got - d["lap"])[wall_adjacent_mask(n, 2)].max())
    assert errs[1] < 1e-3 and np.log2(errs[0] / errs[1]) >= 3.8, errs
