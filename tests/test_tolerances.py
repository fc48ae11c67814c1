"""Topic: the tolerances ``mmx check`` (and tests/test_regression.py) compares stored tables with.

A regression check is only as strong as its tolerance: loosening a scene's ``rtol`` to,
say, 1e-1 would let every stored table drift by 10 % unnoticed, and no other test would
fail. So the values are pinned here, for every built-in scene, each with the reason it has;
one behavioural test shows that :func:`pipeline.check._compare` applies exactly that
tolerance, and the last one that :func:`pipeline.check.check_table` does, on real
derivatives and convection tables: a stored value moved by 1.5 documented tolerances is
drift, by 0.5 it is not.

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
  (``Derivatives.tolerance``, tests/pipeline/scenes/test_derivatives.py), and a largest
  eigenvalue that is zero in exact arithmetic within ``1e-9·|λ|max`` (``Stability.tolerance``,
  tests/pipeline/scenes/test_stability.py).
* One per-column exception: the convection scene's ``gmres_iterations``, a mean iteration
  count, within 5 % (tests/pipeline/scenes/test_convection.py): a solve that stops at k or
  k + 1 iterations turns on rounding (a purely Lagrangian n = 64 run gave 58.57 and 58.10 in
  two processes whose every field agreed to 1e-5), and an iteration count is a cost, not a
  result. And in a convection row that used GMRES, a relative error (``err_*``,
  ``lapT_scatter``) within an absolute 1e-8, ten times the solver's residual: grid IDO at
  n = 64 moved err_T by 2e-10 on another machine (3e-4 of its 7e-7), pinned in the same
  file."""
from __future__ import annotations

import csv
from pathlib import Path

import pytest

from pipeline.check import _compare, check_table
from pipeline.registry import SCENES
from pipeline.runner import run_sweep
from pipeline.spec import parse_spec
from pipeline.tables import write_table


EXPECTED = {"derivatives": (1e-6, 0.0), "convection": (1e-5, 0.0), "stability": (1e-5, 0.0),
            "inclusion": (1e-6, 0.0)}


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


DOCUMENTED_ROUNDING_FACTOR = 1.0  # README: "The factor on the floor is 1"

DERIVATIVES_SPEC = """\
name = "tol_derivatives"
scene = "derivatives"
[sweep]
method = ["lsq", "mado"]
function = ["sinsin", "poly:3"]
[params]
n = 8
targets = ["fxx"]
"""
CONVECTION_SPEC = """\
name = "tol_convection"
scene = "convection"
[sweep]
method = ["fd", "mado"]
[params]
n = 8
moving = false
output_times = [0.003, 0.005]
dt = 1e-3
"""


def _table(tmp_path: Path, text: str) -> Path:
    spec = tmp_path / "spec.toml"
    spec.write_text(text)
    from pipeline.spec import load_spec

    result = run_sweep(load_spec(spec), tmp_path / "run")
    return write_table(result.summary, tmp_path / "tables" / "t.csv")


def _read(table: Path) -> tuple[list[str], list[str], list[list[str]]]:
    lines = table.read_text().splitlines(keepends=True)
    head = [line for line in lines if line.startswith("#")]
    rows = list(csv.reader(line for line in lines if not line.startswith("#")))
    return head, rows[0], rows[1:]


def _write(table: Path, head, columns, rows) -> None:
    import io

    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows([columns, *rows])
    table.write_text("".join(head) + buf.getvalue())


def _documented_tolerance(scene: str, row: dict[str, str], column: str) -> float:
    rtol, atol = EXPECTED[scene]
    stored = float(row[column])
    if scene == "derivatives" and column.startswith("err_"):
        target = column[4:].removesuffix("_interior")
        floor = row.get(f"round_{target}", "nan")
        if floor not in ("", "nan"):
            atol += DOCUMENTED_ROUNDING_FACTOR * float(floor)
    return atol + rtol * abs(stored)


def _moved(table: Path, scene: str, factor: float, cells: list[tuple[int, str]]) -> None:
    """Move each stored ``(row, column)`` by ``factor`` times its documented tolerance."""
    head, columns, rows = _read(table)
    for r, column in cells:
        row = dict(zip(columns, rows[r]))
        j = columns.index(column)
        rows[r][j] = repr(float(row[column]) + factor * _documented_tolerance(scene, row, column))
    _write(table, head, columns, rows)


@pytest.mark.parametrize("scene, text, cells", [
    # rows: lsq sinsin, lsq poly:3 (an exact fit: the error is rounding, atol = round_fxx
    # dominates), mado sinsin, mado poly:3
    ("derivatives", DERIVATIVES_SPEC, [(0, "err_fxx"), (1, "err_fxx"), (2, "err_fxx"),
                                       (3, "err_fxx")]),
    ("convection", CONVECTION_SPEC, [(0, "err_T@time=0.005"), (1, "nu_top@time=0.003"),
                                     (1, "err_lapT@time=0.005"), (0, "mean_T@time=0.003")]),
])
def test_check_table_reports_a_value_just_beyond_its_tolerance_and_not_one_just_inside(
        tmp_path, monkeypatch, scene, text, cells):
    monkeypatch.chdir(tmp_path)
    table = _table(tmp_path, text)
    original = table.read_text()
    _, columns, rows = _read(table)
    if scene == "derivatives":  # the exact fit's tolerance is its rounding floor, not rtol
        row = dict(zip(columns, rows[1]))
        assert float(row["round_fxx"]) > 10 * EXPECTED[scene][0] * float(row["err_fxx"]), row
    fresh = check_table(table, all_cases=True)
    assert fresh.ok and fresh.n_checked == len(rows), fresh.mismatches

    _moved(table, scene, 0.5, cells)  # just inside: no drift
    inside = check_table(table, all_cases=True)
    assert inside.ok, [str(m) for m in inside.mismatches]

    table.write_text(original)
    _moved(table, scene, 1.5, cells)  # just beyond: every one of them is drift
    beyond = check_table(table, all_cases=True)
    keys = len(parse_spec(text).dims)
    labels = [", ".join(f"{k}={v}" for k, v in zip(columns[:keys], rows[r])) for r, _ in cells]
    assert not beyond.ok
    assert sorted((m.label, m.column) for m in beyond.mismatches) == sorted(
        (label, column) for label, (_, column) in zip(labels, cells)), [str(m) for m in beyond.mismatches]
