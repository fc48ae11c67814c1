"""Regularisers (mmsph_core.convection.regularise): a regulariser maps a cloud and a state to
new ones; the reset's interpolation (exact, not amplifying), the shift's corrections, a
vanishing shift is the purely Lagrangian run."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from mmsph_core.convection import Reset, Shift, initial_points
from mmsph_core.convection.cloud import Cloud, Mover
from mmsph_core.convection.flow import Flow, advect
from mmsph_core.convection.materials import Material
from mmsph_core.convection.regularise import MomentFit, SHIFT_CORRECTIONS
from mmsph_core.convection.shifting import Fickian
from mmsph_core.integrators import integrator
from mmsph_core.linsolve import JacobiGMRES
from mmsph_core.march import Steps, simulate

from support.convection_models import particle_model
from support.shifted import DX, RADIUS, _shifted_cloud


@pytest.mark.parametrize("make", [
    lambda r: Reset(every=1e-3, radius=r),
    lambda r: Shift(every=1e-3, radius=r, law=Fickian(h=1.3 / 8)),
])
def test_a_regulariser_maps_a_cloud_and_a_state_to_new_ones(make):
    """``apply(cloud, y) → (cloud′, y′)``: the input cloud and state are unchanged, the new
    cloud starts new trajectories at the time, carries the label on, and keeps the cache."""
    r = 3 * 1.3 / 8
    reg = make(r)
    reg.fit, reg.support, reg.mover = MomentFit(3, 4), r, Mover(Flow(100.0))
    label = Material("disk").initial(initial_points(8, 0.1, 0))
    c0 = Cloud.initial(initial_points(8, 0.1, 0), {"label": label})
    c1 = reg.mover.move(c0, 1e-3)
    y = np.concatenate([1 - c1.x[:, 1], np.zeros(64), -np.ones(64)])
    x_before, y_before = c1.x.copy(), y.copy()
    assert reg.due(c1) and not reg.due(c0)
    c2, y2, hist = reg.apply(c1, y)
    np.testing.assert_array_equal(c1.x, x_before)
    np.testing.assert_array_equal(y, y_before)
    assert c2 is not c1 and c2.t == c1.t and c2.t_start == c1.t and c2.start is c2.x and c2.cache is c1.cache
    assert c2.home is c0.home and "label" in c2.carried and hist is None
    assert not reg.due(c2)  # a fresh trajectory start
    np.testing.assert_allclose(y2[:64], 1 - c2.x[:, 1], atol=1e-9)  # T = 1 − z is carried exactly
    if isinstance(reg, Reset):
        np.testing.assert_array_equal(c2.x, c0.home)
    else:
        assert 0 < np.abs(c2.x - c1.x).max() <= 0.25 / 8 + 1e-12
        np.testing.assert_array_equal(c2.carried["label"], label)  # the particles keep theirs


def test_remesh_interpolation_does_not_amplify():
    # value-sampled order-5 interpolation from a cloud strained for two steps at U = 400 back to
    # the lattice: with the operators' cond limit (1e6) its spectral radius is 2.5 (SPH blew up
    # at t = 0.006); the remeshing's own limit (1e5) enlarges the bad targets
    from mmsph_core import Fallback, fit
    from mmsph_core.convection.problem import MIRROR_T
    n = 16
    x0 = initial_points(n, 0.0, 0)
    x1, _ = advect(x0, 0.0, 5e-4, 400.0)
    reset = Reset(every=1.0, radius=3.9 / n)  # the remeshing's own condition limit (default 1e5)
    rho = {}
    for limit in (1e6, reset.cond_max):
        R = fit(x1, ["f"], 5, "value", neighbors=3.9 / n, boundary=MIRROR_T,
                fallback=Fallback(cond_max=limit), target_points=x0).matrices["f"].toarray()
        rho[limit] = np.abs(np.linalg.eigvals(R)).max()
    assert rho[1e6] > 2
    assert rho[reset.cond_max] < 1 + 1e-6, rho


def test_a_vanishing_shift_is_the_lagrangian_run_bdf2_history_carried():
    """Shift with a negligible coefficient: the hook, the Taylor correction and the BDF2
    history carried over it give the purely Lagrangian run (to the tiny shift)."""
    pts = initial_points(8, 0.1, 0)
    out = {}
    shift = Shift(every=0.002, radius=3 * 1.3 / 8, law=Fickian(coef=1e-9, h=1.3 / 8))
    for name, regulariser in (("lagr", None), ("shift", shift)):
        run = particle_model("mado", pts, 100.0, radius=3 * 1.3 / 8, h=1.3 / 8, order=5, cond_max=1e6,
                             regulariser=regulariser)
        res = []
        simulate(run.model, integrator("bdf2", JacobiGMRES()), Steps(5e-4), [0.006],
                 lambda w, y: res.append(y.copy()), run.course)
        out[name] = (res[-1], regulariser.n_applied if regulariser is not None else 0)
    assert out["shift"][1] == 3 and out["lagr"][1] == 0
    np.testing.assert_allclose(out["shift"][0], out["lagr"][0], rtol=0, atol=1e-6)


@pytest.mark.parametrize("correction", ["taylor", "fit"])
@pytest.mark.parametrize("method", ["mado", "lsq"])
def test_model_shift_keeps_the_conduction_profile_with_mirror_walls(method, correction):
    """T = 1 − z satisfies the wall parities: both corrections are exact on it, at the walls too."""
    p, delta = _shifted_cloud()
    shift = Shift(every=1.0, radius=RADIUS, law=Fickian(h=1.3 * DX), correction=SHIFT_CORRECTIONS[correction]())
    run = particle_model(method, p, 100.0, radius=RADIUS, h=1.3 * DX, order=5, cond_max=1e6, regulariser=shift)
    y = run.model.initial_state(run.start)
    out = shift.moved(p, y, delta)
    q = p + delta
    want = 1.0 - q[:, 1]
    np.testing.assert_allclose(out[: len(p)], want, rtol=0, atol=1e-10)
    if method == "mado":
        np.testing.assert_allclose(out[len(p):], np.concatenate([np.zeros(len(p)), -np.ones(len(p))]), atol=1e-10)
    with pytest.raises(ValueError, match="allowed: taylor, fit"):
        Shift(correction="smooth")


def _quintic(p):
    x, z = p[:, 0], p[:, 1]
    f = 0.2 + x - 0.4 * z + 0.7 * x**3 * z**2 - 1.3 * x * z**4 + 0.5 * x**5
    fx = 1 + 2.1 * x**2 * z**2 - 1.3 * z**4 + 2.5 * x**4
    fz = -0.4 + 1.4 * x**3 * z - 5.2 * x * z**3
    return f, fx, fz


@pytest.mark.parametrize("scale", [1.0, 1.3 / 0.7])
def test_reset_interpolation_is_exact_on_polynomials_of_its_order_at_any_support(scale):
    """The reset's value+gradient fit of order 5 reproduces a quintic (and its gradient) on
    the lattice from a strained cloud, with the operators' support and with a wider one
    (``remesh_radius``); targets farther than the support from the walls (the mirror
    images make a polynomial that ignores the boundary conditions inexact there)."""
    n, dx = 16, 1.0 / 16
    radius = 3 * 0.7 * dx
    src, _ = advect(initial_points(n, 0.0, 0), 0.0, 0.5 / (np.pi * 100.0), 100.0)
    y = np.concatenate(_quintic(src))
    dst = initial_points(n, 0.0, 0)
    got = MomentFit(3, 5)(src, y, dst, radius=scale * radius, cond_max=1e5).reshape(3, -1)
    inner = np.all((dst > 1.6 * scale * radius) & (dst < 1 - 1.6 * scale * radius), axis=1)
    assert inner.sum() >= 16
    for g, e in zip(got, _quintic(dst)):
        np.testing.assert_allclose(g[inner], e[inner], rtol=0, atol=1e-9)


@pytest.mark.parametrize("make", [
    lambda r: Reset(every=1e-3, radius=r),
    lambda r: Shift(every=1e-3, radius=r, law=Fickian(h=1.3 / 8)),
])
def test_carried_level_values_are_interpolated_and_the_label_is_their_sign(make):
    """A cloud that carries level values (the material's ``level`` field) gets them
    interpolated at its new positions, exactly for a quartic where the fits see no wall
    image (and the value lies within its support's range), and its label becomes their sign; without level values a shift leaves the label
    with its particle."""
    n = 16
    r = 3.5 / n
    reg = make(r)
    reg.fit, reg.support, reg.mover = MomentFit(3, 4), r, Mover(Flow(100.0))
    p0 = initial_points(n, 0.1, 0)

    def level(p):  # a quartic with a curved zero set and no extremum (the values are limited to
        # their support's range, which cuts an extremum off): exact for an order-4 fit
        return (p[:, 1] - 0.6) + 2.0 * (p[:, 0] - 0.5) ** 2 + 0.3 * (p[:, 0] - 0.5) ** 4

    c1 = reg.mover.move(Cloud.initial(p0), 1e-3)  # strained, at t = 1e-3 after its start
    c1 = replace(c1, carried={"label": (level(c1.x) < 0).astype(float), "level": level(c1.x)})
    y = np.concatenate([1 - c1.x[:, 1], np.zeros(n * n), -np.ones(n * n)])
    c2, _, _ = reg.apply(c1, y)
    assert np.abs(c2.x - c1.x).max() > 0.05 / n  # the particles moved
    inner = np.all((c2.x > r + 1.0 / n) & (c2.x < 1 - r - 1.0 / n), axis=1)  # no mirror image in the fit
    assert inner.sum() > 20
    np.testing.assert_allclose(c2.carried["level"][inner], level(c2.x)[inner], atol=1e-10)
    assert np.abs(c2.carried["level"] - level(c2.x)).max() < 0.05  # the walls' even images: close
    np.testing.assert_array_equal(c2.carried["label"], (c2.carried["level"] < 0).astype(float))
    label_only = replace(c1, carried={"label": c1.carried["label"]})
    c3, _, _ = reg.apply(label_only, y)
    if isinstance(reg, Shift):
        np.testing.assert_array_equal(c3.carried["label"], label_only.carried["label"])
    assert "level" not in c3.carried


def _repeated_resets(n: int, rounds: int) -> tuple[float, list[float]]:
    """The largest start level value of the disk on the n² lattice, and the largest after
    each of ``rounds`` resets of the cloud strained a half strain time each (U = 100),
    with IDO-SPH's small support (2.1 spacings; the level fit takes at least 3.5)."""
    r = 2.1 / n
    reg = Reset(every=1.0, radius=r)
    reg.fit, reg.support, reg.mover = MomentFit(3, 5), r, Mover(Flow(100.0))
    p0 = initial_points(n, 0.0, 0)
    level = Material("disk").level(p0)["d"]
    cloud = Cloud.initial(p0, {"label": (level < 0).astype(float), "level": level})
    y = np.concatenate([1 - p0[:, 1], np.zeros(n * n), -np.ones(n * n)])
    largest = []
    for _ in range(rounds):
        cloud = reg.mover.move(cloud, cloud.t + 0.5 / (np.pi * 100.0))
        cloud, y, _ = reg.apply(cloud, y)
        largest.append(np.abs(cloud.carried["level"]).max())
    return np.abs(level).max(), largest


def test_repeated_resets_do_not_grow_the_level_values():
    """Forty resets at n = 16: the level values stay within their start's range (a
    2.1-spacing level fit grew them to 1e5)."""
    start, largest = _repeated_resets(16, 40)
    assert largest[-1] < 2 * start


@pytest.mark.parametrize("limited", [True, False])
def test_resets_keep_the_level_values_within_their_supports_range(limited, monkeypatch):
    """Twelve resets of the lattice at n = 32: each interpolated level value is limited to
    the range of the values in its support, so the largest never grows. Without the limit
    it grew to 20x its start (measured 14.4 against 0.73) and turned a sixth of the disk's
    neighbourhood over in a materials run."""
    import mmsph_core.convection.regularise as regularise

    if not limited:
        monkeypatch.setattr(regularise, "_within_support", lambda op, v: op.apply("f", v))
    start, largest = _repeated_resets(32, 12)
    if limited:
        assert max(largest) <= start
    else:
        assert largest[-1] > 5 * start
