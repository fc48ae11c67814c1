"""`run_sweep` and `mmx sweep` as a user meets them: progress reports."""
from __future__ import annotations

from typer.testing import CliRunner

from conftest import ToyScene
from pipeline.cli import app
from pipeline.runner import SweepEvent, run_sweep
from pipeline.spec import case_id, load_spec
from pipeline.store import case_path


def cli(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


# ------------------------------------------------------------------ progress reports
def test_progress_announces_each_case_before_it_runs(toy_spec, tmp_path, monkeypatch):
    calls: list[tuple] = []
    original = ToyScene.run

    def run(self, case, cache):
        calls.append(("scene runs", case_id("toy", case)))
        return original(self, case, cache)

    monkeypatch.setattr(ToyScene, "run", run)

    def progress(ev: SweepEvent) -> None:
        calls.append((ev.kind, ev.case.id if ev.case else None, ev.done, ev.total))

    spec = load_spec(toy_spec)
    run_sweep(spec, tmp_path / "run", progress=progress)
    assert calls[0] == ("start", None, 0, 8)
    rest = calls[1:]
    assert len(rest) == 3 * 8
    for k in range(8):  # announced, then run, then reported finished
        (kind, cid, done, total), ran, (kind2, cid2, done2, _) = rest[3 * k: 3 * k + 3]
        assert (kind, done, total) == ("running", k, 8)
        assert ran == ("scene runs", cid)
        assert (kind2, cid2, done2) == ("computed", cid, k + 1)
    assert sorted(c[1] for c in rest if c[0] == "running") == sorted(c.id for c in spec.cases())

    # a rerun computes nothing: every case is reported reused, none announced as running
    calls.clear()
    run_sweep(spec, tmp_path / "run", progress=progress)
    assert calls[0][0] == "start" and [c[0] for c in calls[1:]] == ["reused"] * 8
    assert [c[2] for c in calls[1:]] == list(range(1, 9))

    # one missing case: it alone is announced, and before it runs
    gone = spec.cases()[3]
    case_path(tmp_path / "run", gone).unlink()
    calls.clear()
    run_sweep(spec, tmp_path / "run", progress=progress)
    kinds = [c[0] for c in calls]
    i = kinds.index("running")
    assert calls[i][1] == gone.id and calls[i + 1] == ("scene runs", gone.id)
    assert calls[i + 2][:2] == ("computed", gone.id)
    assert kinds.count("running") == 1 and kinds.count("reused") == 7
