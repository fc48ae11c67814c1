"""The scene interface (pipeline.scene): a case is frozen, typed and complete."""
from __future__ import annotations

import pytest


def test_a_case_is_frozen_typed_and_complete():
    from pipeline.registry import get_scene
    from pipeline.scene import Case
    scene = get_scene("derivatives")
    case = scene.case({"method": "mado", "n": 8, "h": 1})
    assert isinstance(case, Case) and set(case) == set(scene.params)
    assert case.n == case["n"] == 8 and case["h"] == 1.0 and isinstance(case["h"], float)
    assert isinstance(case["targets"], tuple)  # lists are frozen too
    with pytest.raises(KeyError, match="did you mean 'order'"):
        case["ordr"]
    with pytest.raises(AttributeError, match="frozen"):
        case.n = 9
    with pytest.raises(TypeError, match="frozen"):
        case["n"] = 9
    assert dict({**case, "n": 9})["n"] == 9
    with pytest.raises(KeyError, match="no parameter"):
        scene.case({"method": "mado", "nn": 8})
