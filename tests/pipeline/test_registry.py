"""The registry of scenes (pipeline.registry): an unknown scene's message names the close one."""
from __future__ import annotations

from support.cli import mmx


def test_unknown_scene_suggests_the_close_name():
    from pipeline.registry import SCENES

    res = mmx("scenes", "derivative")
    assert res.exit_code == 2
    assert (f"unknown scene 'derivative'; did you mean 'derivatives'? registered: "
            f"{', '.join(sorted(SCENES))}") in res.output
    assert "invalid spec" not in res.output and "Traceback" not in res.output
    res = mmx("scenes", "qqqq")
    assert res.exit_code == 2 and "unknown scene 'qqqq'; registered:" in res.output
