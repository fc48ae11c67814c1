"""The method registry (mmsph_core.methods.base): what each method says it can give is what its
build does, and the registry's names.

Parametrized over :data:`mmsph_core.methods.METHODS`, so a newly registered method is
covered by these tests without writing any; the pipeline's pycompadre peer is registered
here too (``pipeline.peers``), so the cases do not depend on which test file came first."""
from __future__ import annotations

import itertools
import re

import numpy as np
import pytest

from mmsph_core import Radius, jitter, lattice
from mmsph_core.fields import Polynomial
from mmsph_core.methods import METHODS, diffusion_target, get_method
from mmsph_core.walls import Box, Mirror
import pipeline.peers  # noqa: F401  (registers the pycompadre peer, a method of the registry too)

from support.methods import _points, _settings


TARGETS = ["f", "fx", "fy", "fz", "fxx", "fyy", "fxy", "fyx", "fxxx", "fxyy", "fxxy", "lap", "lap_x",
           "lap_y", "lap_xy", "fxxxy", "fq", "lap_q", "grad"]


CASES = list(itertools.product(METHODS, (1, 2, 3), (2, 3, 5)))


@pytest.mark.parametrize("name, dim, order", CASES, ids=[f"{m}-{d}d-p{p}" for m, d, p in CASES])
def test_why_not_agrees_with_build(name, dim, order):
    """Every (method, target, dim, order): the targets the registry allows build together
    into finite operators of the declared shape; each one it refuses is refused by build
    with the same reason."""
    method = METHODS[name]
    if method.unavailable():
        pytest.skip(method.unavailable())
    if dim not in method.dims:
        assert all(method.why_not(t, dim, order) for t in TARGETS)
        return
    pts, n = _points(method, dim)
    why = {t: method.why_not(t, dim, order) for t in TARGETS}
    for t in [t for t, w in why.items() if w]:
        with pytest.raises(ValueError) as e:
            method.build(pts, [t], _settings(method, n, order))
        assert why[t] in str(e.value)
    ok = [t for t, w in why.items() if w is None]
    if not ok:
        return
    op = method.build(pts, ok, _settings(method, n, order))
    assert op.method == name and op.n_moments == method.n_moments(dim) and op.targets == tuple(ok)
    field = Polynomial(dim, 2, np.random.default_rng(0))
    data = np.array([field.target(pts, m) for m in method.moments(dim)])
    for t in ok:
        got = op.apply(t, data)
        assert got.shape == (len(pts),) and np.all(np.isfinite(got)), t


@pytest.mark.parametrize("name", list(METHODS))
def test_moments_are_exact_and_quadratics_are_reproduced_where_the_method_is_consistent(name):
    """A target that is one of the method's moments is its data exactly; on a quadratic the
    consistent methods (all but classic SPH) give exact second derivatives (at the interior
    points: the pycompadre peer has no boundary fallback and loses digits at the walls)."""
    method = METHODS[name]
    if method.unavailable():
        pytest.skip(method.unavailable())
    pts, n = _points(method, 2)
    field = Polynomial(2, 2, np.random.default_rng(3))
    data = np.array([field.target(pts, m) for m in method.moments(2)])
    targets = [t for t in ("f", "fx", "lap", "fxx") if method.why_not(t, 2, 5) is None]
    op = method.build(pts, targets, _settings(method, n, 5))
    for k, m in enumerate(method.moments(2)):
        if m in targets and method.consistent:
            np.testing.assert_array_equal(op.apply(m, data), data[k])
    if method.consistent:
        inner = Box.unit(2).distance_to_wall(pts) > 3.9 / n
        for t in ("lap", "fxx"):
            np.testing.assert_allclose(op.apply(t, data)[inner], field.target(pts, t)[inner], rtol=1e-8, atol=1e-8)


def test_diffusion_targets_follow_the_moments():
    assert get_method("mado").diffusion_targets(2) == ("lap", "lap_x", "lap_y")
    assert get_method("ido").diffusion_targets(2) == ("lap", "lap_x", "lap_y", "lap_xy")
    assert get_method("lsq").diffusion_targets(3) == ("lap",)
    assert diffusion_target("fxy", 2) == "lap_xy"


def test_unknown_method_names_a_close_one():
    with pytest.raises(KeyError, match="did you mean 'mado'"):
        get_method("madoo")


@pytest.mark.parametrize("name, says", [
    ("idosph", r"IDO-SPH is get_method\('mado'\) on moving points"),
    ("IDO-SPH", r"IDO-SPH is get_method\('mado'\) on moving points"),
    ("lsqsph", r"LSQ-SPH is get_method\('lsq'\) on moving points"),
    ("lsq-fd", r"LSQ-FD is get_method\('lsq'\) on fixed points"),
])
def test_the_papers_table_1_names_get_what_they_are_here_not_a_close_spelling(name, says):
    """``get_method("idosph")`` was answered "did you mean 'sph'?", classic SPH."""
    with pytest.raises(KeyError) as err:
        get_method(name)
    assert re.search(says, err.value.args[0]) and "did you mean" not in err.value.args[0], err.value.args[0]


@pytest.mark.parametrize("name", [m for m in METHODS if 2 in METHODS[m].dims and METHODS[m].walls])
def test_mirror_walls_give_affine_operators_with_the_wall_values(name):
    """With mirror walls (Dirichlet plates at y = 0, 1, even side walls) the operators are
    affine (the plates' values enter the offsets), and a linear field with the walls'
    values, T = 1 − y, has zero Laplacian for every consistent method."""
    method = METHODS[name]
    pts, n = _points(method, 2)
    mirror = Mirror.unit(2, {"x-": "even", "x+": "even", "y-": ("odd", 1.0), "y+": ("odd", 0.0)})
    op = method.build(pts, ["lap"], _settings(method, n, 5, boundary=mirror))
    T = 1.0 - pts[:, 1]
    grads = {"f": T, "fx": np.zeros(len(pts)), "fy": -np.ones(len(pts)), "fxy": np.zeros(len(pts))}
    data = np.array([grads[m] for m in method.moments(2)])
    assert np.abs(op.offsets["lap"]).max() > 0
    if method.consistent:
        np.testing.assert_allclose(op.apply("lap", data), 0.0, atol=1e-8)


def test_one_target_may_be_given_as_a_string():
    """``fit(pts, "lap", ...)`` and ``method.build(pts, "lap", ...)`` mean the target
    ``lap`` (not the letters l, a, p), and give the operator of ``["lap"]``."""
    from mmsph_core import fit

    n = 10
    pts = jitter(lattice(n, 2), 0.2, 1.0 / n, np.random.default_rng(0))
    one = fit(pts, "lap", 4, "mado", neighbors=Radius(3.9 / n))
    listed = fit(pts, ["lap"], 4, "mado", neighbors=Radius(3.9 / n))
    assert one.targets == ("lap",)
    assert (one.matrices["lap"] != listed.matrices["lap"]).nnz == 0
    built = get_method("lsq").build(pts, "fxx", _settings(get_method("lsq"), n, 4))
    assert built.targets == ("fxx",)
