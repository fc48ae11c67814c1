"""``mmx check`` (pipeline.check): every table guarded, NOT VERIFIED when nothing was compared,
row tolerances, the comparison rule and the report's tolerance text.

On the toy scene of conftest.py (err_u = b a^-2 or b a^-3, is_fast: a <= 4)."""
from __future__ import annotations

import math
from pathlib import Path

from pipeline.check import _compare, check_table
from pipeline.registry import SCENES

from support.cli import _table_setup, mmx
from support.toy import TOY_SPEC, logged_cases


def test_check_passes_on_fresh_table_fast_subset_only(toy_spec, tmp_path, monkeypatch, toy_log):
    table = _table_setup(toy_spec, tmp_path, monkeypatch)
    toy_log.unlink()
    res = mmx("check", "--tables", table.parent)
    assert res.exit_code == 0, res.output
    assert "  tolerance: rtol 1e-6, atol 0\n" in res.output and "recomputed 6 of 8 rows" in res.output
    assert sorted({c["a"] for c in logged_cases(toy_log)}) == [1, 2, 4]  # is_fast: a <= 4
    toy_log.unlink()
    res = mmx("check", "--tables", table.parent, "--all")
    assert res.exit_code == 0 and "recomputed 8 of 8" in res.output
    assert len(logged_cases(toy_log)) == 8


def test_check_fails_with_diff_when_a_stored_value_changes(toy_spec, tmp_path, monkeypatch):
    table = _table_setup(toy_spec, tmp_path, monkeypatch)
    text = table.read_text()
    table.write_text(text.replace("plus,2,0.125,", "plus,2,0.1250002,"))
    res = mmx("check", "--tables", table.parent)
    assert res.exit_code == 1, res.output
    assert "method=plus, a=2: err_u: stored 0.1250002, recomputed 0.125" in res.output
    assert "rtol" in res.output and "Traceback" not in res.output
    # within tolerance passes
    table.write_text(text.replace("plus,2,0.125,", "plus,2,0.12500000001,"))
    assert mmx("check", "--tables", table.parent).exit_code == 0
    # an integer column is compared exactly
    table.write_text(text.replace("plus,1,0.5,1,", "plus,1,0.5,2,"))
    res = mmx("check", "--tables", table.parent)
    assert res.exit_code == 1 and "n_fallback" in res.output


def test_check_never_compares_timing_columns(toy_spec, tmp_path, monkeypatch):
    table = _table_setup(toy_spec, tmp_path, monkeypatch)
    table.write_text(table.read_text().replace("plus,1,0.5,1,0.001", "plus,1,0.5,1,7.5"))
    res = mmx("check", "--tables", table.parent)
    assert res.exit_code == 0, res.output
    assert "timing columns not compared: time_total" in res.output


def test_check_fails_when_spec_changed_since_table(toy_spec, tmp_path, monkeypatch):
    table = _table_setup(toy_spec, tmp_path, monkeypatch)
    toy_spec.write_text(TOY_SPEC.replace("b = 0.5", "b = 0.75"))
    res = mmx("check", "--tables", table.parent)
    assert res.exit_code == 1 and "changed since the table was written" in res.output


def test_check_missing_tables_dir_exits_2(tmp_path):
    res = mmx("check", "--tables", tmp_path / "none")
    assert res.exit_code == 2 and "does not exist" in res.output


def _table(tmp_path: Path, monkeypatch, text: str = TOY_SPEC) -> Path:
    monkeypatch.chdir(tmp_path)
    spec = tmp_path / "toy.toml"
    spec.write_text(text)
    res = mmx("sweep", spec, "--out", tmp_path / "run", "--table", "--tables", tmp_path / "tables")
    assert res.exit_code == 0, res.output
    return tmp_path / "tables" / "toyrun.csv"


SLOW_ONLY = TOY_SPEC.replace("a = [1, 2, 4, 8]", "a = [16, 8, 32]")


def test_table_without_a_fast_row_recomputes_its_cheapest_row(tmp_path, monkeypatch, toy_log):
    table = _table(tmp_path, monkeypatch, SLOW_ONLY)
    toy_log.unlink()
    monkeypatch.setattr(type(SCENES["toy"]), "cost", lambda self, case: case["a"] * (2 if case["method"] == "times" else 1),
                        raising=False)
    res = mmx("check", "--tables", table.parent)
    assert res.exit_code == 0, res.output
    assert "OK:" in res.output and "recomputed 1 of 6 rows (no fast row, so the cheapest one" in res.output
    assert [(c["method"], c["a"]) for c in logged_cases(toy_log)] == [("plus", 8)]


def test_a_table_with_nothing_recomputed_is_not_verified_and_fails(tmp_path, monkeypatch):
    table = _table(tmp_path, monkeypatch)
    # every method needs a package this machine lacks: no row can be recomputed
    monkeypatch.setattr(type(SCENES["toy"]), "unavailable_value",
                        lambda self, key, value: "toypkg is not installed" if key == "method" else None,
                        raising=False)
    res = check_table(table)
    assert res.n_checked == 0 and res.status == "NOT VERIFIED" and not res.ok
    assert res.skipped and "toypkg is not installed" in res.skipped[0]
    out = mmx("check", "--tables", table.parent)
    assert out.exit_code == 1, out.output
    assert "NOT VERIFIED:" in out.output and "OK:" not in out.output
    assert "nothing was compared" in out.output


def test_check_names_select_tables_and_unknown_names_exit_2(tmp_path, monkeypatch, toy_log):
    table = _table(tmp_path, monkeypatch)
    res = mmx("check", "toyrun", "--tables", table.parent)
    assert res.exit_code == 0 and "recomputed 6 of 8 rows" in res.output, res.output
    res = mmx("check", "fig9", "--tables", table.parent)
    assert res.exit_code == 2 and "no table 'fig9'" in res.output and "toyrun" in res.output


def test_row_tolerance_of_the_scene_is_used(tmp_path, monkeypatch):
    table = _table(tmp_path, monkeypatch)
    text = table.read_text()
    table.write_text(text.replace("plus,2,0.125,", "plus,2,0.12501,"))  # 8e-5 relative
    assert not check_table(table).ok
    # a scene that says this row may move by 1e-3 (e.g. from its recorded conditioning)
    monkeypatch.setattr(type(SCENES["toy"]), "tolerance",
                        lambda self, row, col: ((1e-3, 0.0) if col == "err_u" and row["err_u"] == "0.12501"
                                                else (self.rtol, self.atol)),
                        raising=False)
    res = check_table(table)
    assert res.ok, res.mismatches
    assert list(res.widened.values()) == [(1e-3, 0.0)]


def test_a_cell_a_case_does_not_produce_passes_only_when_stored_empty():
    """A grid row of a table that also holds particle rows has NaN where the particle rows
    have e.g. min_spacing; its recomputation does not produce the variable. That is a
    match; a stored number that is not produced any more is not."""
    from pipeline.check import _absent

    assert _absent("nan") and _absent("") and _absent(float("nan")) and _absent(None) and _absent(" NaN ")
    assert not _absent("0.0") and not _absent(1e-3) and not _absent("abc")


def test_an_integer_stored_as_float_text_matches_exactly_and_only_exactly():
    """An integer column with NaN in other rows is written as "0.0"; 0 recomputed matches
    it, 1 does not, and text stays exact."""
    from pipeline.check import _compare

    assert _compare("0.0", 0, 1e-5, 0.0) is None and _compare("3", 3, 1e-5, 0.0) is None
    assert _compare("0.0", 1, 1e-5, 0.0) == "exact comparison"
    assert _compare("2.5", 2, 1e-5, 0.0) == "exact comparison"
    assert _compare("mado", "lsq", 1e-5, 0.0) == "exact comparison"


def test_a_case_two_tables_hold_is_recomputed_once(tmp_path, monkeypatch, toy_log):
    """Two tables sharing the cases a = 1, 2 (method plus): one ``mmx check`` of both
    computes each shared case once and compares it with both tables; a drift in one table
    is still reported in that table alone."""
    _table(tmp_path, monkeypatch)
    other = TOY_SPEC.replace('name = "toyrun"', 'name = "toyother"').replace(
        'method = ["plus", "times"]\na = [1, 2, 4, 8]', 'method = ["plus"]\na = [1, 2]')
    (tmp_path / "other.toml").write_text(other)
    res = mmx("sweep", tmp_path / "other.toml", "--out", tmp_path / "run2", "--table", "--tables", tmp_path / "tables")
    assert res.exit_code == 0, res.output
    toy_log.unlink()
    res = mmx("check", "--tables", tmp_path / "tables")
    assert res.exit_code == 0, res.output
    computed = [(c["method"], c["a"]) for c in logged_cases(toy_log)]
    # toyrun's fast rows (a <= 4: six cases), then toyother's two, both among them
    assert sorted(computed) == sorted({(m, a) for m in ("plus", "times") for a in (1, 2, 4)}), computed
    stored = tmp_path / "tables" / "toyother.csv"
    stored.write_text(stored.read_text().replace("0.125", "0.126"))  # err_u of a = 2: 0.5 / 2**2
    res = mmx("check", "--tables", tmp_path / "tables")
    assert res.exit_code == 1
    assert "FAILED: " in res.output and "toyother.csv" in res.output.split("FAILED: ")[1].split("\n")[0]
    assert "OK: " in res.output and "toyrun.csv" in res.output.split("OK: ")[1].split("\n")[0], res.output


def test_the_cases_of_a_check_share_the_scenes_cache_in_the_sweeps_order(tmp_path, monkeypatch):
    """The recomputed cases run as a sweep runs them: one cache per scene, handed to every
    case (a reference solution, a lattice of exact labels is computed once), and in the
    sweep's order, which puts the cases of equal ``share_keys`` (the toy's: a) together."""
    import pipeline.check as check
    from pipeline.check import Recomputed

    table = _table(tmp_path, monkeypatch)
    seen = []
    real = check.run_case

    def spy(scene_name, params, cache=None):
        seen.append((params["a"], params["method"], id(cache)))
        return real(scene_name, params, cache)

    monkeypatch.setattr(check, "run_case", spy)
    recomputed = Recomputed()
    res = check_table(table, all_cases=True, recomputed=recomputed)
    assert res.status == "OK" and res.n_checked == 8
    assert [a for a, _, _ in seen] == [1, 1, 2, 2, 4, 4, 8, 8]  # the table's order is method-major
    assert len({c for _, _, c in seen}) == 1
    assert recomputed.n_reused == 0  # computed for this table: nothing taken from another
    check_table(table, all_cases=True, recomputed=recomputed)
    assert recomputed.n_reused == 8 and len(seen) == 8


def test_compare_special_values():
    assert _compare("nan", math.nan, 1e-6, 0.0) is None
    assert _compare("1.0", math.nan, 1e-6, 0.0) == "NaN against a number"
    assert _compare("nan", 0.03125, 1e-6, 0.0) == "NaN against a number"
    assert _compare("inf", math.inf, 1e-6, 0.0) is None
    assert _compare("inf", 1e300, 1e-6, 0.0) is not None
    assert _compare("3", 3, 1e-6, 0.0) is None  # integers exactly
    assert _compare("3", 4, 0.5, 0.0) is not None  # whatever the tolerance
    assert _compare("true", True, 1e-6, 0.0) is None


def test_the_report_names_row_atols_and_column_rtols_apart():
    from pathlib import Path

    from pipeline.check import TableCheck, _tolerance_text

    t = TableCheck(Path("t.csv"), rtol=1e-5, atol=0.0,
                   widened={"a: gmres_iterations": (0.05, 0.0), "b: gmres_iterations": (0.05, 0.0),
                            "a: max_real_eig": (1e-5, 3e-7)})
    text = _tolerance_text(t)
    assert text.startswith("tolerance: rtol 1e-5, atol 0; 1 value (max_real_eig) with their row's own atol (3e-7")
    assert "2 values (gmres_iterations) within their column's own rtol (0.05)" in text
    assert _tolerance_text(TableCheck(Path("t.csv"), rtol=1e-6, atol=0.0)) == "tolerance: rtol 1e-6, atol 0"


def test_a_value_whose_row_widens_both_atol_and_rtol_is_named_with_its_atol_and_its_rtol():
    """A value is in the row-atol group when its atol is its row's own, whatever its rtol
    (the split is on atol), and that group then names the other rtol too."""
    from pathlib import Path

    from pipeline.check import TableCheck, _tolerance_text

    t = TableCheck(Path("t.csv"), rtol=1e-5, atol=0.0,
                   widened={"a: gmres_iterations": (0.05, 2e-9), "b: gmres_iterations": (0.05, 0.0)})
    text = _tolerance_text(t)
    assert text == ("tolerance: rtol 1e-5, atol 0; 1 value (gmres_iterations) with their row's own atol "
                    "(2e-9, rtol 0.05, from what the row records: a rounding floor, a spectrum's size); 1 value "
                    "(gmres_iterations) within their column's own rtol (0.05)"), text
