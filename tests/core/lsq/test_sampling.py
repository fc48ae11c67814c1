"""Samplings (mmsph_core.lsq.sampling): the aliases lsq and mado translated in one place."""
from __future__ import annotations

import numpy as np
import pytest

from mmsph_core import fit
from mmsph_core.lsq.sampling import canonical, samplings

from support.clouds import PTS, RE


def test_sampling_aliases_are_translated_in_one_place():
    assert canonical("lsq") == "value" and canonical("mado") == "value+gradient"
    assert samplings("mado", 3) == [-1, 0, 1, 2] and samplings("value", 2) == [-1]
    with pytest.raises(ValueError, match=r"unknown sampling 'ido'; allowed: \('value', 'value\+gradient'\)"):
        samplings("ido", 2)
    a = fit(PTS, ["lap"], 4, "mado", neighbors=RE)
    b = fit(PTS, ["lap"], 4, "value+gradient", neighbors=RE)
    assert a.method == b.method == "mado" and a.n_moments == 3
    assert np.array_equal(a.matrices["lap"].data, b.matrices["lap"].data)
