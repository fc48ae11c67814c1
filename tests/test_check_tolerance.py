"""The tolerances ``mmx check`` (and tests/test_regression.py) compares stored tables with.

A regression check is only as strong as its tolerance: loosening a scene's ``rtol`` to,
say, 1e-1 would let every stored table drift by 10 % unnoticed, and no other test would
fail. So the values are pinned here, each with the reason it has, and one behavioural
test shows that :func:`pipeline.check._compare` applies exactly that tolerance.

Why these values:

* ``derivatives``, rtol 1e-6: a case is a direct computation (neighbour search, one QR
  per point, a sparse product), deterministic to ~1e-13 relative on this machine; only
  points whose least-squares system is ill conditioned (κ₂ up to ``cond_max`` = 1e10)
  can move by more across BLAS builds, so the margin is κ₂·ε ≈ 1e-6.
* ``convection``, rtol 1e-5: each implicit step solves its linear system by GMRES to a
  relative residual of 1e-9 (``integrators._Solver``), over hundreds of steps, with
  iteration counts that may differ between machines; the state moved by up to 3e-8 in
  the measurement quoted there, and derived quantities (Nusselt numbers, errors against
  the reference) amplify that.
* ``stability``, rtol 1e-5: the largest real eigenvalue comes from ARPACK (``eigs``,
  ``tol=1e-8``, a random start vector) and the step limits from a bisection on 400
  explicit steps: iterative results, reproducible to well below 1e-5 but not to 1e-13.
* ``atol`` 0 as the scene default: a value's own size sets its tolerance (the stored values range
  from 1e-13, errors, to 1e10, condition numbers; a fixed atol would switch the check
  off for the small ones). Two per-value exceptions, each derived from what the row
  records: a derivative error within its rounding floor ``round_<t>``
  (``Derivatives.tolerance``, tests/test_check.py), and a largest eigenvalue that is zero
  in exact arithmetic within ``1e-9·|λ|max`` (``Stability.tolerance``, below).
"""
from __future__ import annotations

import math

import pytest

from pipeline.check import _compare
from pipeline.registry import SCENES

EXPECTED = {"derivatives": (1e-6, 0.0), "convection": (1e-5, 0.0), "stability": (1e-5, 0.0)}


def test_every_builtin_scene_has_its_tolerance_pinned():
    from pipeline.registry import BUILTIN
    assert set(BUILTIN) <= set(SCENES)
    assert set(EXPECTED) == set(BUILTIN)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_scene_tolerance_is_the_stated_one(name):
    rtol, atol = EXPECTED[name]
    scene = SCENES[name]
    assert scene.rtol == rtol, f"{name}: rtol {scene.rtol} (see the module docstring for why {rtol})"
    assert scene.atol == atol


@pytest.mark.parametrize("name", sorted(EXPECTED))
@pytest.mark.parametrize("stored", [2.9e-9, 0.5, 6.0565017467, -1.32, 12.8])
def test_compare_accepts_half_the_tolerance_and_rejects_twice_it(name, stored):
    """With the scene's own (rtol, atol): a relative change of 0.5·rtol passes, 2·rtol fails.

    Uses the scene's values, not EXPECTED, so that this also tests the comparison rule
    ``|new − old| <= atol + rtol·|old|`` itself (a rule that ignored rtol, or compared
    against the new value's text, would fail here).
    """
    scene = SCENES[name]
    rtol, atol = scene.rtol, scene.atol
    text = repr(stored)
    for sign in (1, -1):
        assert _compare(text, stored * (1 + sign * 0.5 * rtol), rtol, atol) is None
        why = _compare(text, stored * (1 + sign * 2.0 * rtol), rtol, atol)
        assert why is not None and "rtol" in why
    # the exact value passes, and a loosened tolerance is what it takes to accept 2·rtol
    assert _compare(text, stored, rtol, atol) is None
    assert _compare(text, stored * (1 + 2.0 * rtol), 10 * rtol, atol) is None


def test_compare_special_values():
    assert _compare("nan", math.nan, 1e-6, 0.0) is None
    assert _compare("1.0", math.nan, 1e-6, 0.0) is not None
    assert _compare("inf", math.inf, 1e-6, 0.0) is None
    assert _compare("inf", 1e300, 1e-6, 0.0) is not None
    assert _compare("3", 3, 1e-6, 0.0) is None  # integers exactly
    assert _compare("3", 4, 0.5, 0.0) is not None  # whatever the tolerance
    assert _compare("true", True, 1e-6, 0.0) is None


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
