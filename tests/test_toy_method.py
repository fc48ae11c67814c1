"""A method of a new family, registered from outside the package, runs through a spec.

The toy is everything a new method is: one class with its own settings (here, in this
module), one :func:`register_method` line, and one line telling the scenes how their
resolution becomes its settings (:data:`pipeline.params.SETTINGS_MAKERS`). Nothing in
``mmsph_core`` or ``pipeline`` changes: the derivatives scene offers it at once (its
choices are read from the registry when asked) and sweeps it beside ``lsq``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from mmsph_core import fit
from mmsph_core.basis import parse_target
from mmsph_core.lsq import Radius
from mmsph_core.methods import METHODS, Method, register_method
from pipeline.params import SETTINGS_MAKERS


@dataclass(frozen=True)
class ToySettings:
    """The toy's own settings: the Taylor order and the absolute support radius."""

    order: int = 2
    radius: float = 0.1


@dataclass(frozen=True)
class UniformLeastSquares(Method):
    """Least squares of values with the uniform weight: every neighbour within the radius
    counts the same (the toy; consistent to its order, like lsq)."""

    min_order: int = 1  # it searches its own neighbours: no shared lists (uses_neighbors stays False)
    settings_type = ToySettings

    def _why_not(self, target, key, dim, order):
        deg = max(sum(a) for a, _ in key)
        return f"toy of order {order} gives derivatives up to order {order}" if deg > order else None

    def expected_order(self, target, dim, order):
        return float(order + 1 - max(sum(a) for a in parse_target(target, dim)))

    def _build(self, points, targets, s):
        return fit(points, targets, s.order, "value", neighbors=Radius(s.radius), weight="uniform", method=self.name)


@pytest.fixture
def toy():
    """The toy registered (and its settings maker), then removed: other tests iterate over
    the registry."""
    method = register_method(UniformLeastSquares("toy", "uniform least squares", "toy: least squares, values"))
    SETTINGS_MAKERS[ToySettings] = lambda res, boundary: ToySettings(order=res.order, radius=res.radius)
    yield method
    METHODS.pop("toy")
    SETTINGS_MAKERS.pop(ToySettings)


def test_a_toy_method_registered_from_outside_runs_through_a_spec_beside_lsq(toy, tmp_path):
    from pipeline.runner import run_sweep
    from pipeline.spec import parse_spec

    spec = parse_spec('name = "toy"\nscene = "derivatives"\n[sweep]\nmethod = ["toy", "lsq"]\nn = [16, 32, 64]\n'
                      '[params]\norder = 4\nh = 1.6\nnoise = 0.2\ntargets = ["fxx", "lap"]\n')
    ds = run_sweep(spec, tmp_path / "toy").summary
    assert list(ds["method"].values) == ["toy", "lsq"]
    err = ds["err_fxx_interior"].sel({"method": "toy"}).values
    assert np.all(np.isfinite(err)) and np.all(np.diff(err) < 0), err
    # its own order: p + 1 − 2 = 3 for fxx at p = 4 (observed over n = 32 → 64), as lsq
    observed = np.log2(err[1] / err[2])
    assert abs(observed - toy.expected_order("fxx", 2, 4)) < 0.6, observed
    # a different operator from lsq (the weight differs), as accurate to a factor 10
    lsq = ds["err_fxx_interior"].sel({"method": "lsq"}).values
    assert np.all(err != lsq) and np.all(err < 10 * lsq) and np.all(lsq < 10 * err), (err, lsq)


def test_without_its_settings_maker_a_new_family_is_a_clear_error(toy):
    from pipeline.spec import SpecError, parse_spec

    SETTINGS_MAKERS.pop(ToySettings)
    try:
        with pytest.raises((SpecError, ValueError), match="ToySettings.*SETTINGS_MAKERS"):
            parse_spec('name = "toy"\nscene = "derivatives"\n[params]\nmethod = "toy"\n')
    finally:
        SETTINGS_MAKERS[ToySettings] = lambda res, boundary: ToySettings(order=res.order, radius=res.radius)


def test_an_unregistered_method_is_not_a_choice():
    from pipeline.spec import SpecError, parse_spec

    assert "toy" not in METHODS
    with pytest.raises(SpecError, match="params.method"):
        parse_spec('name = "toy"\nscene = "derivatives"\n[params]\nmethod = "toy"\n')
