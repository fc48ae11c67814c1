"""`run_sweep` and `mmx sweep` as a user meets them: progress reports, Ctrl-C, and run
folders that belong to one spec."""
from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import xarray as xr
from typer.testing import CliRunner

from conftest import FAILING_A, MMX_CMD, TOY_SPEC, ToyScene, logged_cases, mmx_env
from pipeline.cases import run_case
from pipeline.cli import app
from pipeline.executors import SerialExecutor
from pipeline.registry import SCENES
from pipeline.runner import FolderInUse, RunFolder, SweepEvent, run_sweep
from pipeline.spec import case_id, load_spec, parse_spec
from pipeline.store import SPEC_ATTR, case_path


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


def test_sweep_log_has_one_whole_line_per_finished_case(toy_spec, tmp_path):
    """Not a terminal (CliRunner, a log file): no bar, one line per case, never cut."""
    spec = tmp_path / "long.toml"
    spec.write_text(TOY_SPEC.replace("b = 0.5", "").replace("a = [1, 2, 4, 8]",
                                                            "a = [1, 2, 4, 8]\nb = [0.12345678901234566]"))
    narrow = {"COLUMNS": "30"}  # a rich console would wrap or cut at this width
    res = CliRunner().invoke(app, ["sweep", str(spec), "--out", str(tmp_path / "run")], env=narrow)
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    finished = [line for line in lines if line.startswith("[")]
    assert len(finished) == 8
    assert finished[0].startswith("[1/8] method=plus a=1 b=0.12345678901234566: computed in ")
    assert all(re.fullmatch(r"\[\d/8\] method=\w+ a=\d b=0.12345678901234566: computed in \d+\.\d s", line)
               for line in finished), finished
    assert lines[-1] == f"wrote {tmp_path / 'run' / 'summary.nc'} (8 computed, 0 reused)"
    assert lines[0] == f"toyrun: 8 cases into {tmp_path / 'run'}"  # where the results go, first
    assert len(lines) == 10 and not any("━" in line or "running" in line for line in lines)
    res = CliRunner().invoke(app, ["sweep", str(spec), "--out", str(tmp_path / "run")], env=narrow)
    lines = res.output.splitlines()
    assert lines[1] == "[1/8] method=plus a=1 b=0.12345678901234566: reused (stored file)" and len(lines) == 10


def test_the_first_line_of_a_sweep_says_where_its_results_go(toy_spec, tmp_path, monkeypatch):
    """A sweep from another directory writes results/runs/<name> under the current one:
    its first line names the folder, absolute, and says so."""
    monkeypatch.chdir(tmp_path)
    res = CliRunner().invoke(app, ["sweep", str(toy_spec)])
    assert res.exit_code == 0, res.output
    assert res.output.splitlines()[0] == (
        f"toyrun: 8 cases into {tmp_path / 'results' / 'runs' / 'toyrun'} (results/runs/toyrun under the "
        "current directory; --out chooses another folder)")
    assert (tmp_path / "results" / "runs" / "toyrun" / "summary.nc").is_file()


def test_a_long_case_in_a_log_gets_a_line_every_30_s(monkeypatch):
    """In a log nothing was said inside a running case: a long one was silent until it ended."""
    import io

    from rich.console import Console

    from pipeline.cli_sweep import SweepDisplay
    from pipeline.points import SweepPoint

    clock = [1000.0]
    monkeypatch.setattr(time, "monotonic", lambda: clock[0])
    lines: list[str] = []
    display = SweepDisplay("conv", 4, Console(file=io.StringIO()), terminal=False)
    monkeypatch.setattr(display, "log", lines.append)
    point = SweepPoint("0" * 16, (0, 0), {"method": "mado", "n": 16}, {}, "convection")
    display.on_event(SweepEvent("start", 0, 4))
    display.on_event(SweepEvent("running", 0, 4, point))
    for t in range(1, 95):  # a report every second for 94 s
        clock[0] = 1000.0 + t
        display.inside(t, 100, f"t = {t} of 100")
    assert lines == [f"[1/4] method=mado n=16: running for {s} s, t = {s} of 100" for s in (30, 60, 90)]
    display.on_event(SweepEvent("computed", 1, 4, point, 94.0))
    assert lines[-1] == "[1/4] method=mado n=16: computed in 94.0 s"


def test_sweep_display_in_a_terminal_shows_the_running_case_and_how_far_it_is():
    import io

    from rich.console import Console

    from pipeline.cli_sweep import SweepDisplay
    from pipeline.points import SweepPoint

    console = Console(file=io.StringIO(), force_terminal=True, width=200)
    display = SweepDisplay("conv", 4, console)
    assert display.terminal
    point = SweepPoint("0" * 16, (0, 0), {"method": "mado", "n": 16}, {}, "convection")
    field = lambda: display._progress.tasks[0].fields["case"]  # noqa: E731
    display.on_event(SweepEvent("start", 0, 4))
    try:
        display.on_event(SweepEvent("running", 0, 4, point))
        assert field() == "running method=mado n=16"
        display.inside(0.012, 0.3, "t = 0.012 of 0.3, 40 steps")
        assert field() == "running method=mado n=16  t = 0.012 of 0.3, 40 steps"
        assert display._progress.tasks[0].completed == pytest.approx(0.04)  # 0 cases + 0.012/0.3
        display.inside(0.013, 0.3, "t = 0.013 of 0.3, 41 steps")  # within 0.2 s: not redrawn
        assert field().endswith("40 steps")
        display.on_event(SweepEvent("computed", 1, 4, point, 1.5))
        display.inside(0.3, 0.3, "late")  # a report after its case: ignored
        assert field() == "computed method=mado n=16"
    finally:
        display.stop()


TICKER = """
import time
import xarray as xr
from pipeline.progress import report
from pipeline.scene import Param, Scene, param_table, register_scene
from pipeline.variables import VarMeta

@register_scene
class Ticker(Scene):
    name = "ticker"
    params = param_table(Param("n", int, default=1))
    variables = {"err_u": VarMeta("1", "nothing")}

    def run(self, case, cache):
        for i in range(6):
            report(i + 1, 6, f"tick {i + 1} of 6")
            time.sleep(0.25)
        return xr.Dataset({"err_u": 1.0 / case["n"]})
"""


def test_sweep_in_a_terminal_shows_the_progress_inside_a_case(tmp_path):
    """In a pseudo terminal, the bar names the running case and the scene's report."""
    import os
    import pty

    (tmp_path / "ticker.py").write_text(TICKER)
    spec = tmp_path / "t.toml"
    spec.write_text('name = "tick"\nscene = "ticker"\n[sweep]\nn = [1, 2]\n')
    master, slave = pty.openpty()
    env = mmx_env(MMX_EXTRA_SCENES=str(tmp_path / "ticker.py"), COLUMNS="160", TERM="xterm")
    proc = subprocess.Popen([*MMX_CMD, "sweep", str(spec), "--out", str(tmp_path / "run")], env=env,
                            stdin=subprocess.DEVNULL, stdout=slave, stderr=slave)
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 4096)
        except OSError:  # the other end closed
            break
        if not data:
            break
        chunks.append(data)
    proc.wait(timeout=120)
    os.close(master)
    text = b"".join(chunks).decode(errors="replace")
    assert proc.returncode == 0, text
    assert "running n=1  tick " in text and "of 6" in text and "running n=2" in text, text
    # the finished cases' lines remain above the bar
    assert re.search(r"\[1/2\] n=1: computed in \d+\.\d s", text) and "[2/2] n=2: computed in" in text, text


def test_serial_executor_takes_each_point_only_when_the_last_is_done(tmp_path, monkeypatch):
    """What lets the runner name the running case: the serial executor asks for the next
    point only after yielding the last one's result; it writes nothing."""
    monkeypatch.chdir(tmp_path)
    spec = parse_spec(TOY_SPEC)
    handed: list[str] = []

    def points():
        for p in spec.cases():
            handed.append(p.id)
            yield p

    got = []
    for point, ds in SerialExecutor().run("toy", points()):
        assert handed[-1] == point.id  # nothing taken ahead
        assert isinstance(ds, xr.Dataset) and ds.attrs["mmx_case_id"] == point.id
        xr.testing.assert_identical(ds, run_case("toy", point.params))
        got.append(point.id)
    assert got == [p.id for p in spec.cases()] and list(tmp_path.iterdir()) == []


def test_serial_executor_stops_at_a_failing_case_with_its_own_error():
    spec = parse_spec(TOY_SPEC.replace("[1, 2, 4, 8]", f"[1, {FAILING_A}, 2]"))
    got = []
    with pytest.raises(ValueError, match=f"toy scene fails for a = {FAILING_A}"):
        for point, _ in SerialExecutor().run("toy", spec.cases()):
            got.append(point.params["a"])
    assert got == [1]


# ------------------------------------------------------------------ Ctrl-C
def _popen(args, env) -> subprocess.Popen:
    # SIGINT must not be ignored in the child (it is in a background job of a shell)
    return subprocess.Popen([*MMX_CMD, *map(str, args)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def _wait_for(cond, proc: subprocess.Popen, what: str, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if proc.poll() is not None:
            pytest.fail(f"sweep ended before {what}: {proc.stderr.read()}")
        assert time.monotonic() < deadline, f"no {what}"
        time.sleep(0.02)


def test_ctrl_c_stops_a_case_in_native_code_keeps_finished_cases_and_resumes(
        toy_spec, tmp_path, monkeypatch):
    """The third case sits 120 s in a stand-in for a native call that never sees
    KeyboardInterrupt (MMX_TOY_NATIVE); SIGINT must still end the sweep at once."""
    out = tmp_path / "run"
    log = tmp_path / "cases.log"
    proc = _popen(["sweep", toy_spec, "--out", out],
                  mmx_env(MMX_TOY_NATIVE="120", MMX_TOY_LOG=str(log)))
    try:
        # the two a = 1 cases are stored, the third has entered its long call
        _wait_for(lambda: len(logged_cases(log)) >= 3, proc, "third case")
        assert len(list((out / "cases").glob("*.nc"))) == 2
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=10)  # not the 120 s of the case
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, stderr
    lines = [x for x in stderr.splitlines() if x.startswith("interrupted")]
    assert lines == [f"interrupted: 2 of 8 cases kept in {out / 'cases'}; resume with: "
                     f"mmx sweep {toy_spec} --out {out}"], stderr
    assert "Traceback" not in stderr and "Aborted" not in stderr and stdout == ""
    assert not (out / "summary.nc").exists()
    assert sorted(p.name for p in (out / "cases").iterdir()) == sorted(
        f"{c.id}.nc" for c in load_spec(toy_spec).cases() if c.params["a"] == 1)

    # the resume command works and reuses the kept cases
    monkeypatch.setenv("MMX_TOY_LOG", str(tmp_path / "resume.log"))
    res = cli("sweep", toy_spec, "--out", out)
    assert res.exit_code == 0, res.output
    assert "(6 computed, 2 reused)" in res.output
    assert sorted(c["a"] for c in logged_cases(tmp_path / "resume.log")) == [2, 2, 4, 4, 8, 8]


def test_ctrl_c_resume_line_for_the_default_folder(toy_spec, tmp_path):
    log = tmp_path / "cases.log"
    proc = subprocess.Popen([*MMX_CMD, "sweep", str(toy_spec), "--table"], cwd=tmp_path,
                            env=mmx_env(MMX_TOY_NATIVE="120", MMX_TOY_LOG=str(log)),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        _wait_for(lambda: len(logged_cases(log)) >= 3, proc, "third case")
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, stderr
    assert (f"interrupted: 2 of 8 cases kept in {Path('results/runs/toyrun/cases')}; "
            f"resume with: mmx sweep {toy_spec} --table\n") in stderr
    assert not (tmp_path / "results" / "tables").exists()


# ------------------------------------------------------------------ one spec per folder
OTHER = TOY_SPEC.replace('name = "toyrun"', 'name = "other"')


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


def test_sweep_into_another_specs_folder_is_refused(toy_spec, tmp_path, toy_log):
    out = tmp_path / "run"
    assert cli("sweep", toy_spec, "--out", out).exit_code == 0
    before = _files(out)
    other = tmp_path / "other.toml"
    other.write_text(OTHER)
    res = cli("sweep", other, "--out", out)
    assert res.exit_code == 2, res.output
    msg = res.output.strip()
    assert "\n" not in msg and "Traceback" not in msg  # one paragraph
    assert "spec 'toyrun'" in msg and "spec 'other'" in msg and str(other) in msg
    assert str(toy_spec.resolve()) in msg  # where the folder's spec came from
    assert "--force" in msg and str(out) in msg
    assert _files(out) == before  # nothing written
    assert len(logged_cases(toy_log)) == 8  # nothing computed either

    # the library refuses too
    with pytest.raises(FolderInUse) as err:
        run_sweep(load_spec(other), out)
    assert err.value.owner == "'toyrun'" and "--force" in str(err.value)
    assert _files(out) == before


@pytest.mark.parametrize("inside", ["cases", "figures", "figures/deeper"])
def test_sweep_into_a_folder_inside_another_run_is_refused(toy_spec, tmp_path, toy_log, inside):
    """``--out results/runs/disk16/cases`` (or ``.../figures``) wrote another spec's summary
    and cases into that run's folders; a folder inside a run folder is refused like the
    run folder itself (exit 2, nothing written), unless --force."""
    out = tmp_path / "run"
    assert cli("sweep", toy_spec, "--out", out).exit_code == 0
    before = _files(out)
    other = tmp_path / "other.toml"
    other.write_text(OTHER)
    res = cli("sweep", other, "--out", out / inside)
    assert res.exit_code == 2, res.output
    msg = res.output.strip()
    assert "\n" not in msg and "Traceback" not in msg
    assert f"{out / inside} is inside the run folder {out}" in msg and "spec 'toyrun'" in msg, msg
    assert "--force" in msg
    assert _files(out) == before and not (out / "figures").exists()
    assert len(logged_cases(toy_log)) == 8
    with pytest.raises(FolderInUse):
        run_sweep(load_spec(other), out / inside)
    assert _files(out) == before
    # the same spec inside its own folder: refused as well (its cases would nest)
    assert cli("sweep", toy_spec, "--out", out / inside).exit_code == 2
    forced = cli("sweep", other, "--out", out / inside, "--force")
    assert forced.exit_code == 0, forced.output


def test_folder_without_summary_is_judged_by_its_case_files(toy_spec, tmp_path):
    out = tmp_path / "run"
    assert cli("sweep", toy_spec, "--out", out).exit_code == 0
    (out / "summary.nc").unlink()  # e.g. an interrupted first run
    assert xr.load_dataset(next((out / "cases").glob("*.nc"))).attrs[SPEC_ATTR] == "toyrun"
    other = tmp_path / "other.toml"
    other.write_text(OTHER.replace("[1, 2, 4, 8]", "[3, 5]"))
    res = cli("sweep", other, "--out", out)
    assert res.exit_code == 2 and "spec 'toyrun' (8 case files" in res.output, res.output
    assert not (out / "summary.nc").exists()


def test_same_spec_resumes_and_changes_in_its_own_folder(toy_spec, tmp_path, toy_log):
    out = tmp_path / "run"
    assert cli("sweep", toy_spec, "--out", out).exit_code == 0
    (out / "summary.nc").unlink()
    res = cli("sweep", toy_spec, "--out", out)  # resume without a summary
    assert res.exit_code == 0 and "(0 computed, 8 reused)" in res.output, res.output
    toy_spec.write_text(TOY_SPEC.replace("[1, 2, 4, 8]", "[3, 5]"))  # same name, new values
    res = cli("sweep", toy_spec, "--out", out)
    assert res.exit_code == 0 and "(4 computed, 0 reused)" in res.output, res.output


def test_force_runs_into_another_specs_folder(toy_spec, tmp_path, toy_log):
    out = tmp_path / "run"
    assert cli("sweep", toy_spec, "--out", out).exit_code == 0
    other = tmp_path / "other.toml"
    other.write_text(OTHER.replace("[1, 2, 4, 8]", "[1, 2, 3]"))
    toy_log.unlink()
    res = cli("sweep", other, "--out", out, "--force")
    assert res.exit_code == 0, res.output
    assert "--force: running spec 'other'" in res.output and "spec 'toyrun'" in res.output
    ds = xr.load_dataset(out / "summary.nc")
    assert ds.attrs["title"] == "other" and list(ds["a"].values) == [1, 2, 3]
    # its cases are its own (the case id is the scene and the parameters, so the a = 1
    # and a = 2 files of 'toyrun' are the same cases and are reused)
    assert "(2 computed, 4 reused)" in res.output
    assert sorted(c["a"] for c in logged_cases(toy_log)) == [3, 3]
    # now the folder is 'other''s: it resumes without --force, 'toyrun' is refused
    assert cli("sweep", other, "--out", out).exit_code == 0
    res = cli("sweep", toy_spec, "--out", out)
    assert res.exit_code == 2 and "spec 'other'" in res.output
    # the library takes the folder's force as well
    result = run_sweep(load_spec(toy_spec), RunFolder(out, force=True))
    assert result.summary.attrs["title"] == "toyrun"
    assert any(m.startswith("--force:") for m in result.messages)


def test_other_scene_in_folder_is_refused(tmp_path):
    out = tmp_path / "run"
    run_sweep(parse_spec(TOY_SPEC), out)
    deriv = tmp_path / "d.toml"
    deriv.write_text('name = "toyrun"\nscene = "derivatives"\n[sweep]\nn = [4]\n')
    res = cli("sweep", deriv, "--out", out)
    assert res.exit_code == 2, res.output
    assert "scene 'toy'" in res.output and "scene 'derivatives'" in res.output


def test_interrupted_forced_sweep_says_to_resume_with_force(toy_spec, tmp_path):
    from pipeline.cli import interrupt_line
    from pipeline.cli_sweep import Invocation
    from pipeline.runner import SweepInterrupted

    out = tmp_path / "run"
    run_sweep(load_spec(toy_spec), out)
    other = tmp_path / "other.toml"
    other.write_text(OTHER.replace("[1, 2, 4, 8]", "[3, 5, 6]"))
    spec = load_spec(other)

    def stop_after_two(ev: SweepEvent) -> None:
        if ev.kind == "computed" and ev.done == 2:
            raise KeyboardInterrupt  # as Ctrl-C in the main thread would

    with pytest.raises(SweepInterrupted) as err:
        run_sweep(spec, RunFolder(out, force=True), progress=stop_after_two)
    e = err.value
    assert e.forced and e.total == 6 and len(e.kept) == 2 and e.abandoned is None
    assert set(e.kept) <= {p.stem for p in (out / "cases").glob("*.nc")}
    assert xr.load_dataset(out / "summary.nc").attrs["title"] == "toyrun"  # not replaced
    line = interrupt_line(e, spec, Invocation(other, out, force=True))
    assert line == (f"interrupted: 2 of 6 cases kept in {out / 'cases'}; resume with: "
                    f"mmx sweep {other} --out {out} --force")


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
    script.write_text(INJECT.format(tests=str(Path(__file__).parent), last=last, out=str(tmp_path)))
    # SIGINT must not be ignored in the child (it is in a background job of a shell)
    res = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=60,
                         env=mmx_env(), cwd=tmp_path,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    lines = res.stdout.splitlines()
    assert res.returncode == 0 and len(lines) == last, (res.stdout, res.stderr)
    assert all(line.split()[1] == "interrupted" for line in lines), res.stdout


@pytest.mark.parametrize("scene, case", [
    ("derivatives", {"method": "mado", "n": 8}),
    ("convection", {"method": "fd", "n": 4, "dt": 1e-3, "output_times": [0.002]}),
])
def test_the_one_off_compile_shows_in_the_progress_line(scene, case, monkeypatch):
    """A new machine's first case spends most of its time compiling the kernels (14 s of
    15.4 s measured): the progress line says so, once per process."""
    import mmsph_core.lsq.warmup as warmup
    from pipeline.progress import COMPILING, listening

    monkeypatch.setattr(warmup, "_STATE", warmup._State())  # as in a new process
    heard = []
    params = {k: p.default for k, p in SCENES[scene].params.items()} | case
    with listening(lambda done, total, text: heard.append(text)):
        run_case(scene, params)
        run_case(scene, params)
    assert heard.count(COMPILING) == 1 and heard[0] == COMPILING, heard
    assert "compiling kernels, once" in COMPILING
