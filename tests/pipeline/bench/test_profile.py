"""``mmx bench profile`` (pipeline.bench.profile): the categories do not double count."""
from __future__ import annotations

import pytest


@pytest.mark.parametrize("scene, params", [
    ("derivatives", {"method": "lsq", "n": 24}),
    ("convection", {"method": "mado", "n": 8, "peclet": 100.0, "output_times": [0.004]}),
])
def test_profile_categories_do_not_double_count(scene, params):
    from pipeline.bench.profile import profile_case
    got = profile_case(scene, params)
    parts = {k: v for k, v in got.items() if k != "total"}
    assert all(v >= -1e-3 for v in parts.values()), parts  # "other" < 0 would mean nested double counting
    assert abs(sum(parts.values()) - got["total"]) < 1e-9
    assert got["stencils"] > 0
    if scene == "convection":
        assert got["solve"] > 0 and got["advect"] > 0
