"""Scene ``stability`` (pipeline.scenes.stability): spectra of the assembled diffusion operators
and explicit step limits, refusals recorded, hyperviscosity, the reversing cloud, warnings,
and the tolerance of a zero eigenvalue."""
from __future__ import annotations

import numpy as np
import pytest

from pipeline.cases import run_case
from pipeline.check import _compare
from pipeline.registry import SCENES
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


@pytest.mark.parametrize("method, order, why", [("lsq", 1, "lap needs 2"), ("mado", 1, "order >= 2"),
                                                ("mado", 2, "lap_x")])
def test_an_order_that_cannot_give_the_operator_is_recorded_not_raised(method, order, why):
    ds = run_case("stability", _case(method=method, order=order, n=8))
    assert int(ds.fit_failed) == 1
    for v in ("err_lap", "max_cond", "max_real_eig", "dt_pred", "dt_meas"):
        assert np.isnan(float(ds[v])), v
    assert ds.fit_failed.attrs["error_type"] == "ValueError"
    assert why in ds.fit_failed.attrs["reason"] and ds.attrs["fit_error"] == ds.fit_failed.attrs["reason"]


def test_order_two_lsq_gives_a_laplacian():
    ds = run_case("stability", _case(method="lsq", order=2, n=8, spectrum=False))
    assert int(ds.fit_failed) == 0 and np.isfinite(float(ds.err_lap))
    assert ds.fit_failed.attrs["reason"] == "none"


def test_other_exceptions_are_not_swallowed(monkeypatch):
    scene = SCENES["stability"]

    def broken(*a, **k):
        raise RuntimeError("a bug, not a refusal")

    monkeypatch.setattr(scene, "_build", broken)
    with pytest.raises(RuntimeError, match="a bug"):
        run_case("stability", _case(n=8))


def test_low_orders_are_a_warning_not_a_spec_error(tmp_path):
    from pipeline.spec import load_spec

    f = tmp_path / "s.toml"
    f.write_text('name = "s"\nscene = "stability"\n[sweep]\nmethod = ["lsq", "mado"]\norder = [1, 2, 5]\n')
    spec = load_spec(f)
    text = " ".join(SCENES["stability"].warnings(spec))
    assert "lsq cannot build its diffusion operator at order 1 (" in text and "lap needs 2" in text
    assert "mado cannot build its diffusion operator at order 1, 2 (" in text and "lap_x needs 3" in text


def test_spectrum_limit_skips_only_the_spectrum():
    ds = run_case("stability", _case(method="lsq", n=8, spectrum_limit=63))
    assert np.isfinite(float(ds.err_lap)) and int(ds.fit_failed) == 0
    assert np.isnan(float(ds.max_real_eig)) and np.isnan(float(ds.dt_meas))
    assert ds.attrs["spectrum"].startswith("skipped: 64 unknowns")
    assert run_case("stability", _case(method="lsq", n=8, spectrum_limit=64)).attrs["spectrum"] == "dense"


def test_hyperviscosity_zero_reproduces_the_stored_table():
    from pathlib import Path

    from pipeline.tables import read_table

    table = read_table(Path(__file__).resolve().parents[3] / "results" / "tables" / "stability_points.csv")
    row = next(r for r in table.rows if r[:3] == ["lsq", "clustered", "1.0"])
    stored = dict(zip(table.columns, row))
    ds = run_case("stability", _case(method="lsq", points="clustered", h=1.0, n=16, noise=0.2, hyperviscosity=0.0))
    for v in ("n_fallback", "min_neighbors"):
        assert str(ds[v].values.item()) == stored[v], v
    # to rounding: the batch size of the least-squares solves and the BLAS thread count of
    # the dense eigenvalues change the last bits (measured: 7e-12 relative in err_lap)
    for v in ("err_lap", "max_cond", "dt_meas", "max_real_eig", "dt_pred"):
        assert abs(float(ds[v]) - float(stored[v])) <= 1e-10 * abs(float(stored[v])), v


def test_hyperviscosity_removes_a_positive_eigenvalue_at_an_o_dx2_error():
    # lsq on the clustered set at h = 1.0 has an eigenvalue +860 (stability_points);
    # L - eps dx² L L maps it to 860 - eps dx² 860², negative from eps ≈ 0.3 at n = 16
    base = run_case("stability", _case(method="lsq", points="clustered", h=1.0, n=16))
    hv = run_case("stability", _case(method="lsq", points="clustered", h=1.0, n=16, hyperviscosity=1.0))
    assert float(base.max_real_eig) > 100 and float(base.dt_pred) == 0
    assert float(hv.max_real_eig) < 0 and float(hv.dt_pred) > 0
    assert abs(float(hv.dt_meas) / float(hv.dt_pred) - 1) < 0.05
    # the added term is the consistent -eps dx² ∇⁴f: relative error eps dx² 2π² on this field
    expected = 1.0 * (1 / 16) ** 2 * 2 * np.pi**2
    assert 0.8 * expected < float(hv.err_lap) < 1.2 * expected


def test_hyperviscosity_on_the_mado_block_operator_is_consistent():
    # A - eps dx² A·A on (T, T_x, T_y): the value row then carries -eps dx² ∇⁴f (up to the fit error)
    eps, n = 1.0, 12
    base = run_case("stability", _case(method="mado", n=n, spectrum=False))
    hv = run_case("stability", _case(method="mado", n=n, spectrum=False, hyperviscosity=eps))
    expected = eps * (1 / n) ** 2 * 2 * np.pi**2
    assert float(base.err_lap) < 0.05 * expected
    assert abs(float(hv.err_lap) - expected) < 0.05 * expected


def test_the_reversing_cloud_is_the_convection_start_moved_along_its_exact_paths():
    """At phases 0 and 1 the convection start itself; at 0.25 and 0.5 (the most strained) the
    start moved by the reversing flow, against an independent integration of the paths
    (scipy's DOP853 on dx/dt = u(x) cos(πt/P), rtol 1e-12) to 1e-8 (measured 1.3e-9)."""
    from mmsph_core.convection import initial_points
    from mmsph_core.convection.flow import Flow
    from pipeline.scenes.stability import _points
    from support.flow import _paths

    start = initial_points(16, 0.2, 3)
    for phase, tol in ((0.0, 0.0), (1.0, 1e-9)):
        pts = _points(_case(points="reversing", n=16, noise=0.2, seed=3, phase=phase), None)
        assert np.abs(pts - start).max() <= tol
    flow = Flow(100.0, 0.04)
    for phase in (0.25, 0.5):
        pts = _points(_case(points="reversing", n=16, noise=0.2, seed=3, phase=phase, peclet=100.0, period=0.04),
                      None)
        assert np.abs(pts - start).max() > 0.05  # moved
        np.testing.assert_allclose(pts, _paths(start, 0.0, phase * 0.04, flow), rtol=0, atol=1e-8)


def test_the_sector_test_removes_the_growing_mode_of_the_most_strained_cloud():
    """n = 16, h = 0.7, the lattice at P/2 of P = 0.04 (U = 100): the plain mado block grows
    (measured +9.7e3), the stabilised one's largest real part is the slowest decay −π²; the
    unstrained start is left alone."""
    got = {}
    for stab in (False, True):
        for phase in (0.0, 0.5):
            ds = run_case("stability", _case(method="mado", points="reversing", n=16, h=0.7, noise=0.0,
                                             cond_max=1e6, stabilise=stab, phase=phase))
            got[stab, phase] = (float(ds.max_real_eig), int(ds.attrs["n_stabilised"]))
    assert got[False, 0.5][0] > 1e3, got
    assert abs(got[True, 0.5][0] + np.pi**2) < 1e-2 and got[True, 0.5][1] > 0, got
    assert got[True, 0.0] == got[False, 0.0] and got[True, 0.0][1] == 0, got


def test_reversing_parameters_without_the_reversing_cloud_are_a_warning(tmp_path):
    from pipeline.spec import parse_spec

    text = 'name = "w"\nscene = "stability"\n[sweep]\nphase = [0.25, 0.5]\n[params]\nmethod = "mado"\nstabilise = true\n'
    spec = parse_spec(text, tmp_path / "w.toml")
    warned = " ".join(SCENES["stability"].warnings(spec))
    assert "phase applies to points = 'reversing' only: the other point sets ignore it" in warned


def test_stability_compares_a_zero_eigenvalue_within_the_spectrum_size():
    """``max_real_eig`` of a spectrum whose top eigenvalue is 0 in exact arithmetic (SPH's
    constant mode) is rounding, ±1e-13·|λ|max; it is compared within 1e-9·|λ|max, the
    threshold below which :func:`predicted_dt` calls a real part zero. Elsewhere, and
    where the row recorded an unstable spectrum (dt_pred 0), the check stays relative."""
    from pipeline.scenes.stability import predicted_dt
    import numpy as np

    scene = SCENES["stability"]
    assert scene.EIG_ZERO == 1e-9
    row = {"max_real_eig": "1.6107073784257128e-13", "dt_pred": "0.0007420821143498801"}
    rtol, atol = scene.tolerance(row, "max_real_eig")
    assert rtol == scene.rtol and atol == pytest.approx(1e-9 * 2 / 7.420821143498801e-4)
    assert _compare(row["max_real_eig"], 2.659789095722865e-13, rtol, atol) is None  # measured rerun
    assert _compare(row["max_real_eig"], 1e-3, rtol, atol) is not None  # a real positive eigenvalue
    assert scene.tolerance({"max_real_eig": "5.0", "dt_pred": "0.0"}, "max_real_eig") == (scene.rtol, scene.atol)
    assert scene.tolerance(row, "err_lap") == (scene.rtol, scene.atol)
    # the same threshold as predicted_dt: a spectrum {-2700, +2e-7} is stable there, {-2700, +3e-6} not
    assert predicted_dt(np.array([-2700.0, 2e-7])) > 0 and predicted_dt(np.array([-2700.0, 3e-6])) == 0
