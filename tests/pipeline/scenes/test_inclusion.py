"""The ``inclusion`` scene (pipeline/scenes/inclusion.py): a case scores what the core
scores, k = 1 is exact on the linear field, the spectrum and a refused solve are case
results, the check's tolerances, and the stored tables' specs."""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from mmsph_core import jitter, lattice
from mmsph_core.inclusion import (SOLVERS, Inclusion, MaterialPair, SteadyOptions, inclusion_errors, solve_inclusion,
                                  treatments)
from pipeline.registry import SCENES
from pipeline.scenes.inclusion import UNIT_ROUNDOFF, seeded_global_rng
from pipeline.spec import load_spec

ROOT = Path(__file__).resolve().parents[3]
SCENE = SCENES["inclusion"]


def run(**params):
    return SCENE.run(SCENE.case(params), {})


# ------------------------------------------------------------------ what a case measures
@pytest.mark.parametrize("method, interface, noise", [("lsq", "auto", 0.2), ("mado", "none", 0.0), ("fd", "auto", 0.0)])
def test_a_case_scores_what_the_core_scores(method, interface, noise):
    """The scene's errors are inclusion_errors of the core's own solve of the same problem:
    the same points (jittered with the seed), the same treatment and options."""
    n, k, seed = 12, 10.0, 3
    ds = run(method=method, interface=interface, n=n, conductivity=k, noise=noise, seed=seed, spectrum=False)
    inc = Inclusion(k, 0.25, (0.5, 0.5))
    pts = lattice(n, 2)
    if noise:
        pts = jitter(pts, noise, 1.0 / n, np.random.default_rng(seed))
    with seeded_global_rng(seed):
        res = solve_inclusion(method, pts, MaterialPair(inc.level, (k, 1.0)), inc.walls(), 1.0 / n,
                              interface=treatments(method)[0] if interface == "auto" else interface,
                              options=SteadyOptions())
    want = inclusion_errors(res, inc)
    assert int(ds["solve_failed"]) == 0
    for name, value in want.items():
        assert float(ds[name]) == pytest.approx(value, rel=1e-12, abs=1e-15), name
    assert 1e-6 < float(ds["err_T_max"]) < 0.2  # a real error, not a zero
    assert float(ds["err_T_rms"]) <= float(ds["err_T_max"])
    assert int(ds["n_particles"]) == n * n and int(ds["n_unknowns"]) == res.matrix.shape[0]
    assert float(ds["cond1"]) == res.diagnostics["cond1"]  # the estimate repeats: seeded
    assert ds.attrs["treatment"] == res.interface


def _linear_cases():
    for method, entry in SOLVERS.items():
        for interface in ("auto", "none"):
            for noise in (0.0,) if entry.lattice else (0.0, 0.2):
                if noise and method == "sph":
                    continue  # the kernel sum is not even linear-exact on jittered points (below)
                yield method, interface, noise


@pytest.mark.parametrize("method, interface, noise", list(_linear_cases()))
def test_k_equal_one_is_exact_on_the_linear_field(method, interface, noise):
    """With k = 1 the exact T is the linear far field: every method reproduces it to rounding
    (sph only on the lattice), whatever its treatment of the (absent) jump."""
    ds = run(method=method, interface=interface, n=12, conductivity=1.0, noise=noise, spectrum=False)
    assert int(ds["solve_failed"]) == 0
    assert float(ds["err_T_max"]) < 1e-12, float(ds["err_T_max"])
    assert float(ds["err_T_rms"]) < 1e-12


def test_sph_on_jittered_points_is_not_exact_even_at_k_equal_one():
    """The test above can fail: Brookshaw's sum is of order 0 on irregular points."""
    ds = run(method="sph", interface="auto", n=12, conductivity=1.0, noise=0.2, spectrum=False)
    assert float(ds["err_T_max"]) > 1e-3


def test_the_treatment_matters_across_the_jump():
    """At k = 10 the own treatment of a method is far more accurate than none (lsq, n = 16)."""
    own = run(method="lsq", interface="auto", n=16, conductivity=10.0, spectrum=False)
    none = run(method="lsq", interface="none", n=16, conductivity=10.0, spectrum=False)
    assert float(own["err_T_max"]) < 0.05 * float(none["err_T_max"])
    assert int(own["n_interface"]) > 0 and int(none["n_interface"]) == 0


# ------------------------------------------------------------------ spectrum and failures
def test_the_spectrum_is_computed_or_says_why_not():
    on = run(method="fd", interface="auto", n=8, conductivity=10.0)
    assert on.attrs["spectrum"] == "dense"
    assert float(on["max_real_eig"]) < 0 < float(on["min_abs_eig"])  # no growing mode
    skipped = run(method="fd", interface="auto", n=8, conductivity=10.0, spectrum_limit=10)
    assert skipped.attrs["spectrum"] == "skipped: 64 dynamic unknowns > spectrum_limit = 10"
    assert math.isnan(float(skipped["max_real_eig"])) and math.isnan(float(skipped["min_abs_eig"]))
    off = run(method="fd", interface="auto", n=8, conductivity=10.0, spectrum=False)
    assert off.attrs["spectrum"] == "off" and math.isnan(float(off["max_real_eig"]))
    assert float(off["err_T_max"]) == float(on["err_T_max"])


def test_a_solve_the_core_refuses_is_a_case_result():
    """sph with h = 0.3 at n = 4: a particle without a neighbour (a FitError, a ValueError)."""
    ds = run(method="sph", n=4, h=0.3)
    assert int(ds["solve_failed"]) == 1
    assert ds["solve_failed"].attrs["error_type"] == "FitError"
    assert "has no neighbour" in ds["solve_failed"].attrs["reason"]
    assert all(math.isnan(float(ds[v])) for v in ("err_T_max", "err_T_rms", "err_flux", "cond1", "max_real_eig"))
    assert ds.attrs["spectrum"] == "skipped: the solve failed"


def test_seeded_global_rng_restores_the_global_state():
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    with seeded_global_rng(7):
        first = np.random.rand()
    with seeded_global_rng(7):
        assert np.random.rand() == first
    assert np.array_equal(np.random.get_state()[1], before)


# ------------------------------------------------------------------ the check's tolerance
def test_tolerances_are_the_stated_ones():
    """rtol 1e-6 (a direct sparse solve); the errors of T within cond1·u; cond1 within 50 %."""
    assert (SCENE.rtol, SCENE.atol) == (1e-6, 0.0)
    assert SCENE.ROUNDING_FACTOR == 1.0 and SCENE.COND_RTOL == 0.5
    row = {"cond1": "1e6", "err_T_max": "1e-5"}
    assert SCENE.tolerance(row, "err_T_max") == (1e-6, 1e6 * UNIT_ROUNDOFF)
    assert SCENE.tolerance(row, "err_T_rms") == (1e-6, 1e6 * UNIT_ROUNDOFF)
    assert SCENE.tolerance(row, "err_flux") == (1e-6, 0.0)
    assert SCENE.tolerance(row, "cond1") == (0.5, 0.0)
    assert SCENE.tolerance({"cond1": "nan"}, "err_T_max") == (1e-6, 0.0)


# ------------------------------------------------------------------ the stored tables
def _table(name):
    lines = (ROOT / "results" / "tables" / f"{name}.csv").read_text().splitlines()
    header = dict(line[2:].split(": ", 1) for line in lines if line.startswith("# ") and ": " in line)
    rows = list(csv.DictReader(line for line in lines if not line.startswith("#")))
    return header, rows


@pytest.mark.parametrize("name, lattice_only", [("inclusion", True), ("inclusion_noise", False)])
def test_the_tables_specs_load_and_match_their_tables(name, lattice_only):
    spec = load_spec(ROOT / "experiments" / f"{name}.toml")
    assert spec.scene == "inclusion"
    assert spec.sweep["interface"] == ("auto", "none")
    assert spec.sweep["n"] == (16, 32, 64, 128) and spec.sweep["conductivity"] == (0.1, 10.0, 100.0)
    assert spec.fixed["radius"] == 0.25 and (spec.fixed["centre_x"], spec.fixed["centre_z"]) == (0.5, 0.5)
    meshfree = tuple(m for m, e in SOLVERS.items() if not e.lattice)
    if lattice_only:
        assert set(spec.sweep["method"]) == set(SOLVERS) and spec.fixed["noise"] == 0.0
    else:
        assert set(spec.sweep["method"]) == set(meshfree) and spec.fixed["noise"] == 0.2
    header, rows = _table(name)
    assert header["spec"] == f"experiments/{name}.toml" and header["spec_sha256"] == spec.sha256
    assert len(rows) == spec.n_cases
    assert all(r["solve_failed"] == "0" for r in rows)
    assert all(0 < float(r["err_T_max"]) < math.inf for r in rows)  # untreated, jittered mado at k = 100: 3.9
