"""The lattice family (mmsph_core.methods.lattice): ido gives its moments and refuses what the
core cannot build; fd and ido refuse points that are not their lattice."""
from __future__ import annotations

import numpy as np
import pytest

from mmsph_core import jitter, lattice
from mmsph_core.methods import METHODS, get_method

from support.methods import _settings


def test_ido_gives_its_moments_and_refuses_what_the_core_cannot_build():
    ido = get_method("ido")
    assert ido.why_not("fx", 2, 5) is None  # IDO carries f_x: the crashing spec
    assert ido.why_not("lap_xy", 2, 5) is None and ido.why_not("fxxxy", 2, 5) is None
    assert "gives only" in ido.why_not("fxxxx", 2, 5)
    assert "1-D, 2-D" in ido.why_not("lap", 3, 5)


@pytest.mark.parametrize("name", [m for m in METHODS if METHODS[m].lattice])
@pytest.mark.parametrize("where", ["random", "jittered", "shuffled", "other box"])
def test_grid_methods_refuse_points_that_are_not_their_lattice(name, where):
    """fd and ido built an operator on any n^dim points (relative error 1e3 on random
    points) without a word; only the cell-centred lattice of the unit box, in its order,
    is theirs."""
    n = 12
    rng = np.random.default_rng(0)
    pts = {"random": rng.uniform(0, 1, (n * n, 2)),
           "jittered": jitter(lattice(n, 2), 0.2, 1.0 / n, rng),
           "shuffled": lattice(n, 2)[rng.permutation(n * n)],
           "other box": lattice(n, 2, 0.0, 2.0)}[where]
    method = get_method(name)
    with pytest.raises(ValueError, match=rf"{name} runs on the cell-centred lattice .* point \d+ is at "):
        method.build(pts, ["lap"], _settings(method, n, 5))
    op = method.build(lattice(n, 2), ["lap"], _settings(method, n, 5))  # its own lattice: built
    assert op.matrices["lap"].shape[0] == n * n
