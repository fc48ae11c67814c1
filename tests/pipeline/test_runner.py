"""Running a sweep (pipeline.runner.run_sweep): the order of the cases, progress events, a
resumed sweep, and Ctrl-C wherever it lands (a finalizer, a case file being written, the
NetCDF library)."""
from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

from pipeline.cli import app
from pipeline.registry import SCENES
from pipeline.runner import SweepEvent, order_cases, run_sweep
from pipeline.spec import case_id, load_spec, parse_spec
from pipeline.store import case_path

from support.toy import MMX_CMD, TOY_SPEC, logged_cases, mmx_env


ToyScene = type(SCENES["toy"])  # the toy scene, as tests/conftest.py registered it


def test_order_cases_groups_share_keys():
    spec = parse_spec(TOY_SPEC)
    ordered = order_cases(spec, spec.cases())
    a_values = [c.params["a"] for c in ordered]
    assert a_values == [1, 1, 2, 2, 4, 4, 8, 8]  # share key a runs consecutively
    assert sorted(c.id for c in ordered) == sorted(c.id for c in spec.cases())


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


def test_a_listener_around_the_sweep_hears_the_scene_from_the_case_thread(toy_spec, tmp_path,
                                                                           monkeypatch):
    """A case runs in a thread of its own (Ctrl-C); the scene's progress reports from there
    still reach ``listening`` around run_sweep, each between its case's running and
    computed events, and ``computed`` says how long the case took."""
    import threading

    from pipeline.progress import listening, report

    original = ToyScene.run

    def run(self, case, cache):
        report(0.5, 1.0, f"half of a={case['a']}")
        return original(self, case, cache)

    monkeypatch.setattr(ToyScene, "run", run)
    heard: list[tuple] = []
    events: list[tuple] = []

    def listener(done, total, text):
        heard.append((done, total, text, threading.current_thread() is threading.main_thread()))
        events.append(("inside", text))

    with listening(listener):
        run_sweep(load_spec(toy_spec), tmp_path / "run",
                  progress=lambda ev: events.append((ev.kind, ev.seconds)))
    assert len(heard) == 8 and heard[0] == (0.5, 1.0, "half of a=1", False)
    kinds = [e[0] for e in events]
    assert kinds[1:4] == ["running", "inside", "computed"]
    assert all(e[1] is None for e in events if e[0] in ("start", "running"))
    assert all(0 <= e[1] < 60 for e in events if e[0] == "computed")
    # nobody listening: the reports go nowhere
    run_sweep(load_spec(toy_spec), tmp_path / "run2")
    assert len(heard) == 8


@pytest.fixture
def sigint_raises():
    """SIGINT raises KeyboardInterrupt in this process, as in an interactive ``mmx`` (a test
    run in the background of a shell inherits SIGINT ignored)."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")  # the discarded interrupt
def test_ctrl_c_that_lands_in_a_finalizer_still_stops_the_sweep(toy_spec, tmp_path, sigint_raises):
    """Python discards an exception raised inside a finalizer (``__del__``, a weakref
    callback): a Ctrl-C whose KeyboardInterrupt is raised there must still stop the sweep
    (it once ran to the end and exited 0)."""
    from pipeline.runner import SweepInterrupted

    class Dropped:
        def __del__(self):
            signal.raise_signal(signal.SIGINT)  # the handler runs here, inside the finalizer

    def progress(ev: SweepEvent) -> None:
        if ev.kind == "computed" and ev.done == 2:
            Dropped()

    with pytest.raises(SweepInterrupted) as err:
        run_sweep(load_spec(toy_spec), tmp_path / "run", progress=progress)
    assert len(err.value.kept) == 2 and err.value.total == 8
    assert not (tmp_path / "run" / "summary.nc").exists()


def test_ctrl_c_while_a_case_file_is_written_lets_the_write_finish(toy_spec, tmp_path, monkeypatch, sigint_raises):
    """A SIGINT that arrives while a case file is being written stops the sweep after the
    file is complete: it is kept, and no temporary file is left."""
    import pipeline.folders as cases  # where case files are written
    from pipeline.runner import SweepInterrupted

    original = cases.write_atomic
    written = []

    def write_atomic(ds, path):
        if len(written) == 2:
            signal.raise_signal(signal.SIGINT)
        out = original(ds, path)
        written.append(path)
        return out

    monkeypatch.setattr(cases, "write_atomic", write_atomic)
    out = tmp_path / "run"
    with pytest.raises(SweepInterrupted) as err:
        run_sweep(load_spec(toy_spec), out)
    assert len(written) == 3 and len(err.value.kept) == 3
    assert sorted(p.name for p in (out / "cases").iterdir()) == sorted(p.name for p in written)
    for p in written:
        xr.load_dataset(p)  # complete files


INJECT = """\
import signal, sys
sys.path.insert(0, {tests!r})
import conftest  # the toy scene
import xarray.backends.locks as locks
from pipeline.runner import SweepInterrupted, run_sweep
from pipeline.spec import parse_spec

original, count, at = locks.acquire, [0], [0]

def acquire(lock, blocking=True):
    got = original(lock, blocking)
    count[0] += 1
    if count[0] == at[0]:
        signal.raise_signal(signal.SIGINT)  # Ctrl-C just after xarray took this lock
    return got

locks.acquire = acquire
for k in range(1, {last} + 1):
    count[0], at[0] = 0, k
    try:
        run_sweep(parse_spec(conftest.TOY_SPEC), {out!r} + f"/{{k}}")
        print(k, "completed", flush=True)
    except SweepInterrupted as e:
        print(k, "interrupted", len(e.kept), flush=True)
"""


def test_ctrl_c_inside_the_netcdf_library_never_hangs_the_sweep(tmp_path):
    """A SIGINT just after xarray took one of its file locks, at each of the first 60 lock
    acquisitions of a sweep (writing and reading back the first case files): the sweep
    ends interrupted every time. It used to deadlock there, the interrupt leaving a lock
    held that the cleanup of the write then waited for."""
    script = tmp_path / "inject.py"
    last = 60
    script.write_text(INJECT.format(tests=str(Path(__file__).resolve().parents[1]), last=last, out=str(tmp_path)))
    # SIGINT must not be ignored in the child (it is in a background job of a shell)
    res = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=60,
                         env=mmx_env(), cwd=tmp_path,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    lines = res.stdout.splitlines()
    assert res.returncode == 0 and len(lines) == last, (res.stdout, res.stderr)
    assert all(line.split()[1] == "interrupted" for line in lines), res.stdout


def test_killed_sweep_resumes_to_identical_summary(toy_spec, tmp_path, monkeypatch):
    """Kill a real `mmx sweep` subprocess midway, resume, compare with an uninterrupted run."""
    spec = load_spec(toy_spec)
    ref_dir, run_dir = tmp_path / "ref", tmp_path / "run"
    assert run_sweep(spec, ref_dir).computed  # uninterrupted reference

    log1 = tmp_path / "log1"
    proc = subprocess.Popen(MMX_CMD + ["sweep", str(toy_spec), "--out", str(run_dir)],
                            env=mmx_env(MMX_TOY_SLEEP="0.4", MMX_TOY_LOG=str(log1)),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.time() + 60
    try:
        while len(list((run_dir / "cases").glob("*.nc"))) < 3:
            if proc.poll() is not None:
                pytest.fail(f"sweep ended early: {proc.stderr.read().decode()}")
            assert time.time() < deadline, "sweep did not progress"
            time.sleep(0.05)
    finally:
        proc.kill()
        proc.wait()
    done = {p.stem for p in (run_dir / "cases").glob("*.nc")}
    assert 3 <= len(done) < spec.n_cases
    assert not (run_dir / "summary.nc").exists()

    log2 = tmp_path / "log2"
    monkeypatch.setenv("MMX_TOY_LOG", str(log2))
    res = CliRunner().invoke(app, ["sweep", str(toy_spec), "--out", str(run_dir)])
    assert res.exit_code == 0, res.output
    recomputed = {c.id for c in spec.cases()
                  if any(c.params == logged for logged in logged_cases(log2))}
    assert recomputed == {c.id for c in spec.cases()} - done  # only the missing cases
    assert len(logged_cases(log2)) == spec.n_cases - len(done)

    ref = xr.load_dataset(ref_dir / "summary.nc")
    new = xr.load_dataset(run_dir / "summary.nc")
    assert ref.attrs.pop("date") and new.attrs.pop("date")
    xr.testing.assert_identical(ref, new)
    for c in spec.cases():  # the case files agree too
        a = xr.load_dataset(case_path(ref_dir, c))
        b = xr.load_dataset(case_path(run_dir, c))
        xr.testing.assert_identical(a, b)


# ------------------------------------------------------------------ equivalent cases
TWIN_SPEC = TOY_SPEC.replace("[params]\nb = 0.5\n", "b = [0.5, 1.0]\n")


@pytest.mark.parametrize("workers", [0, 2])
def test_cases_with_equal_equivalents_are_computed_once(tmp_path, monkeypatch, toy_log, workers):
    """A scene that says a parameter does not decide a case (here: the toy's method
    "times" ignores b) gets one computation per equivalent case, the serial way and on
    workers; the others are stored as copies that carry their own parameters and name the
    case computed (``mmx_same_as``), and the summary holds every case."""
    def equivalent(self, case):
        return dict(case, b=0.5) if case["method"] == "times" else dict(case)

    monkeypatch.setattr(ToyScene, "equivalent", equivalent)
    spec = parse_spec(TWIN_SPEC)
    if workers:  # worker threads of this process, which knows the toy scene and its patch
        from distributed import Client

        from pipeline.executors import DaskExecutor
        with Client(processes=False, n_workers=1, threads_per_worker=workers, set_as_default=False) as client:
            res = run_sweep(spec, tmp_path / "run", DaskExecutor(client))
    else:
        res = run_sweep(spec, tmp_path / "run")
    computed = logged_cases(toy_log)
    assert len(computed) == 4 * 2 + 4  # plus: every (a, b); times: every a once
    assert len(res.computed) == 12 and len(res.reused) == 4  # the copies are taken from files
    times = [c for c in spec.cases() if c.params["method"] == "times"]
    for c in times:
        ds = xr.open_dataset(case_path(tmp_path / "run", c))
        first = case_id("toy", dict(c.params, b=0.5))
        if c.params["b"] == 1.0:
            assert ds.attrs["mmx_same_as"] == first
            assert '"b":1.0' in ds.attrs["mmx_case_params"]
        else:
            assert "mmx_same_as" not in ds.attrs
        ds.close()
    s = res.summary
    def err(method, b):  # (sel's own keyword is called method)
        return s["err_u"].sel({"method": method, "b": b}).values

    np.testing.assert_array_equal(err("times", 1.0), err("times", 0.5))
    assert not np.array_equal(err("plus", 1.0), err("plus", 0.5))


def test_a_resumed_sweep_copies_a_stored_equivalent_case(tmp_path, monkeypatch, toy_log):
    """A case whose equivalent is already stored (an earlier, smaller sweep) is a copy of
    that file, not a new computation."""
    def equivalent(self, case):
        return dict(case, b=0.5) if case["method"] == "times" else dict(case)

    monkeypatch.setattr(ToyScene, "equivalent", equivalent)
    run_sweep(parse_spec(TOY_SPEC), tmp_path / "run")  # b = 0.5 only
    toy_log.unlink()
    res = run_sweep(parse_spec(TWIN_SPEC), tmp_path / "run")
    assert sorted((c["method"], c["b"]) for c in logged_cases(toy_log)) == [("plus", 1.0)] * 4
    assert len(res.reused) == 12 and len(res.computed) == 4
