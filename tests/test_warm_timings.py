"""Topic: warm timings across the scenes. Every scene compiles the least-squares kernels once,
before its first timer (the derivatives scene through each method's warm-up, the convection
and stability scenes through ``compile_kernels``), and records the compile time apart."""
from __future__ import annotations

import numpy as np
import pytest

import mmsph_core.lsq as lsq
from pipeline.cases import run_case

from support.cases import defaults


def _timer_log(monkeypatch, module, log):
    """Make ``module.time.perf_counter`` write 'timer' into ``log`` (the module's own name only)."""
    import time as real_time

    class Clock:
        def __getattr__(self, name):
            return getattr(real_time, name)

        @staticmethod
        def perf_counter():
            log.append("timer")
            return real_time.perf_counter()

    monkeypatch.setattr(module, "time", Clock())


@pytest.mark.parametrize("method", ["lsq", "mado", "fd"])
def test_derivatives_scene_warms_up_before_its_first_timer(monkeypatch, method):
    from mmsph_core.methods import get_method
    from pipeline.scenes import derivatives
    log = []
    cls = type(get_method(method))
    real = cls.warm_up

    def warm(self, *args):
        log.append("warm")
        real(self, *args)
        return 0.25

    monkeypatch.setattr(cls, "warm_up", warm)
    _timer_log(monkeypatch, derivatives, log)
    ds = run_case("derivatives", {**defaults("derivatives"), "method": method, "n": 10, "order": 4})
    assert log[0] == "warm" and log.count("warm") == 1 and "timer" in log[1:]
    assert ds.attrs["time_compile"] == 0.25
    assert np.isfinite(float(ds.time_total)) and np.isfinite(float(ds.err_lap))


@pytest.mark.parametrize("scene, module, params", [
    ("convection", "convection_case", {"method": "mado", "n": 8, "peclet": 100.0, "output_times": [0.002]}),
    ("stability", "stability", {"method": "lsq", "n": 8, "spectrum": False}),
])
def test_other_scenes_compile_before_their_first_timer(monkeypatch, scene, module, params):
    import importlib
    from mmsph_core.methods import LeastSquares
    mod = importlib.import_module(f"pipeline.scenes.{module}")  # the module that times the case
    log = []

    def warm(*args):
        log.append("warm")
        lsq.compile_kernels()
        return 0.5

    if hasattr(mod, "compile_kernels"):
        monkeypatch.setattr(mod, "compile_kernels", warm)
    monkeypatch.setattr(LeastSquares, "warm_up", warm)
    _timer_log(monkeypatch, mod, log)
    ds = run_case(scene, {**defaults(scene), **params})
    assert log[0] == "warm" and "timer" in log[1:]
    assert ds.attrs["time_compile"] == 0.5
