"""Progress inside a running case (pipeline.progress): the one-off compile is said once."""
from __future__ import annotations

import pytest

from pipeline.cases import run_case
from pipeline.registry import SCENES


@pytest.mark.parametrize("scene, case", [
    ("derivatives", {"method": "mado", "n": 8}),
    ("convection", {"method": "fd", "n": 4, "dt": 1e-3, "output_times": [0.002]}),
])
def test_the_one_off_compile_shows_in_the_progress_line(scene, case, monkeypatch):
    """A new machine's first case spends most of its time compiling the kernels (14 s of
    15.4 s measured): the progress line says so, once per process."""
    import mmsph_core.lsq.warmup as warmup
    from pipeline.progress import COMPILING, listening

    monkeypatch.setattr(warmup, "_STATE", warmup._State())  # as in a new process
    heard = []
    params = {k: p.default for k, p in SCENES[scene].params.items()} | case
    with listening(lambda done, total, text: heard.append(text)):
        run_case(scene, params)
        run_case(scene, params)
    assert heard.count(COMPILING) == 1 and heard[0] == COMPILING, heard
    assert "compiling kernels, once" in COMPILING
