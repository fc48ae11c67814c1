"""Fake summaries' attributes for the figure tests, and the odd materials sweeps that
``tests/pipeline/plots/conftest.py`` runs once for them."""
from __future__ import annotations

import json

import numpy as np


N = np.array([5, 10, 20, 40, 80])


def _attrs(title: str, swept: list[str], fixed: dict, scene: str = "derivatives") -> dict:
    return {"scene": scene, "title": title, "spec": "", "description": "error of f_xx",
            "swept_keys": json.dumps(swept), "fixed_params": json.dumps(fixed)}


# ------------------------------------------------------------------ odd materials runs
ODD_SWEEPS = {
    # one method, purely Lagrangian (no reset), only jittered starts, one output time, two seeds
    "lagrangian": ('[sweep]\nseed = [0, 1]\n[params]\nmethod = "mado"\nregularise = "none"\nnoise = 0.2\n'
                   "period = 0.04\noutput_times = [0.5]\n"),
    # a grid and a particle method, no reset case, jittered only, two periods
    "periods": ('[sweep]\nmethod = ["ido", "mado"]\nperiod = [0.02, 0.04]\n[params]\nregularise = "none"\n'
                "noise = 0.2\noutput_times = [0.5, 1.0]\n"),
    # one grid method on the lattice, reset (ignored by it), one time
    "grid": '[sweep]\nn = [6, 8]\n[params]\nmethod = "ido"\nperiod = 0.04\noutput_times = [0.5]\n',
}
