"""Shared fixtures and the toy scene used to test the pipeline.

The toy scene is registered on import of this file. The tests see it directly;
subprocesses get it through ``MMX_EXTRA_SCENES=<this file>`` (``support.toy.mmx_env``, which
also puts ``tests/`` on their ``PYTHONPATH`` for the import of ``support`` below). Its spec
text, failing value and case log are in ``support/toy.py``; the helpers the test files share
are the modules of ``support/``.

Environment knobs read by the toy scene at run time:

* ``MMX_TOY_LOG``: file to which each computed case appends one JSON line (proves which
  cases ran);
* ``MMX_TOY_SLEEP``: seconds to sleep per case (lets a test kill a sweep midway);
* ``MMX_TOY_NATIVE``: seconds that each case with ``a >= 2`` spends in a stand-in for a
  long native call (numpy, LAPACK, numba code that releases the GIL): a sleep with SIGINT
  blocked in the sleeping thread, so KeyboardInterrupt cannot reach that thread before
  the sleep ends.

The toy scene raises ``ValueError`` for ``a = 13`` (a deterministic failing case).
"""
from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from pipeline.plots import register_plot
from pipeline.plots.common import convergence_figure, save_figure
from pipeline.scene import (Param, Scene, at_least, param_table,
                            register_scene)
from pipeline.variables import VarMeta

pytest.register_assert_rewrite("support")  # before support is imported: its asserts explain themselves
from support.toy import FAILING_A, TOY_SPEC  # noqa: E402


@register_scene
class ToyScene(Scene):
    """Toy scene: err_u = b * a**-2 ('plus') or b * a**-3 ('times'), deterministic."""

    name = "toy"
    version = "1"
    params = param_table(
        Param("method", str, default="plus", choices=("plus", "times"), doc="toy method"),
        Param("a", int, check=at_least(1), doc="resolution a (>= 1)"),
        Param("b", float, default=1.0, doc="amplitude b"),
        Param("tags", list, default=["u"], item_type=str, choices=("u", "v"),
              sweepable=False, doc="outputs to compute"),
    )
    variables = {
        "err_u": VarMeta("1", "toy error of u"),
        "err_v": VarMeta("1", "toy error of v"),
        "series": VarMeta("1", "toy series along time"),
        "field": VarMeta("1", "toy per-particle field"),
    }
    summary_dims = ("time",)
    share_keys = ("a",)
    conventions = "toy conventions: err = b * a^-p"

    def check_case(self, case):
        if case["method"] == "times" and case["b"] < 0:
            return "method 'times' needs b >= 0"
        return None

    def warnings(self, spec):
        if "times" in spec.values("method") and "v" in spec.fixed["tags"]:
            return ["times cannot give v: err_v will be NaN"]
        return []

    def run(self, case, cache):
        log = os.environ.get("MMX_TOY_LOG")
        if log:
            with open(log, "a") as f:
                f.write(json.dumps(dict(case), sort_keys=True) + "\n")
        delay = float(os.environ.get("MMX_TOY_SLEEP", "0") or 0)
        if delay:
            time.sleep(delay)
        native = float(os.environ.get("MMX_TOY_NATIVE", "0") or 0)
        if native and case["a"] >= 2:
            blocked = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
            try:
                time.sleep(native)
            finally:
                signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
        if case["a"] == FAILING_A:
            raise ValueError(f"toy scene fails for a = {FAILING_A} (on purpose)")
        cache["points"] = cache.get("points", 0) + 1
        p = 2 if case["method"] == "plus" else 3
        a, b = case["a"], case["b"]
        t = np.array([0.0, 0.5, 1.0])
        data = {
            "err_u": b * float(a) ** -p,
            "n_fallback": np.int64(a % 2),
            "time_total": 1e-3 * a,  # deterministic stand-in for a timing
            "series": ("time", b * (1 + t) / a),
            "field": ("particle", np.arange(a, dtype=float) * b),
        }
        if "v" in case["tags"]:
            data["err_v"] = np.nan if case["method"] == "times" else 0.5 * b / a**p
        return xr.Dataset(data, coords={"time": t})

    def is_fast(self, case):
        return case["a"] <= 4

    def expected_order(self, case, variable):
        return 2.0 if case["method"] == "plus" else 3.0


@register_plot("toy")
def toy_figures(ds, out_dir, stem):
    variables = [v for v in ds.data_vars if str(v).startswith("err_") and "time" not in ds[v].dims]
    fig = convergence_figure(ds, variables, "a", order_of=lambda v, c: None)
    return save_figure(fig, out_dir, f"{stem}_err_vs_a")


@pytest.fixture
def toy_spec(tmp_path: Path) -> Path:
    p = tmp_path / "toy.toml"
    p.write_text(TOY_SPEC)
    return p


@pytest.fixture
def toy_log(tmp_path: Path, monkeypatch) -> Path:
    """Log file of computed toy cases (one JSON line per computed case)."""
    log = tmp_path / "toy_cases.log"
    monkeypatch.setenv("MMX_TOY_LOG", str(log))
    return log
