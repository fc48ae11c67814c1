"""Stability scene: spectra of the assembled diffusion operators and explicit step limits."""
from __future__ import annotations

import numpy as np
import pytest

from mmsph_core.points import POINT_SETS, point_set
from pipeline.runner import run_case
from pipeline.scenes import SCENES
from pipeline.scenes.stability import predicted_dt


def _case(**kw):
    case = {k: p.default for k, p in SCENES["stability"].params.items()}
    case.update(kw)
    return case


def test_predicted_dt_of_known_spectra():
    # Heun on the real axis: stable for dt |λ| <= 2
    assert abs(predicted_dt(np.array([-1.0, -4.0])) - 0.5) < 1e-9
    assert predicted_dt(np.array([-1.0, 0.5])) == 0.0


def test_spectrum_predicts_the_measured_explicit_limit():
    ds = run_case("stability", _case(method="lsq", points="jitter", n=12))
    assert float(ds.max_real_eig) < 0
    assert abs(float(ds.dt_meas) / float(ds.dt_pred) - 1) < 0.05


def test_near_collinear_points_make_lsq_unstable_but_not_mado():
    lsq = run_case("stability", _case(method="lsq", points="lines", n=16))
    mado = run_case("stability", _case(method="mado", points="lines", n=16))
    assert float(lsq.max_real_eig) > 0 and float(lsq.dt_pred) == 0.0
    assert float(mado.max_real_eig) < 0 and float(mado.dt_pred) > 0


def test_failed_fit_is_reported_not_returned():
    ds = run_case("stability", _case(method="lsq", points="lines", n=16, fallback="error", spectrum=False))
    assert int(ds.fit_failed) == 1 and np.isnan(float(ds.err_lap))
    assert "neighbour" in ds.attrs["fit_error"]


@pytest.mark.parametrize("kind", POINT_SETS)
def test_point_sets_stay_in_the_box(kind):
    p = point_set(kind, 12, 0.5, np.random.default_rng(0))
    assert p.shape[1] == 2 and len(p) > 10
    assert np.all((p >= 0) & (p <= 1))
