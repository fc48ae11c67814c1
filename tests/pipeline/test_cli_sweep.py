"""``mmx sweep`` (pipeline.cli_sweep) as a user meets it: its warnings, its progress display (in
a log and in a terminal), Ctrl-C and the resume line, the distributed options."""
from __future__ import annotations

import re
import signal
import subprocess
import time
from pathlib import Path

import pytest
import xarray as xr
from typer.testing import CliRunner

from pipeline import distributed as dist_mod
from pipeline.cli import app
from pipeline.runner import RunFolder, SweepEvent, run_sweep
from pipeline.spec import load_spec

from support.cli import cli, sweep
from support.toy import MMX_CMD, OTHER, TOY_SPEC, logged_cases, mmx_env


def test_sweep_prints_the_warnings_too_and_still_runs(tmp_path):
    spec = tmp_path / "w.toml"
    spec.write_text(TOY_SPEC + 'tags = ["u", "v"]\n')
    res = sweep(spec, tmp_path / "out")
    assert "warning: times cannot give v: err_v will be NaN" in res.output
    assert (tmp_path / "out" / "summary.nc").exists()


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


@pytest.mark.parametrize("args, message", [
    (["--workers", "0"], "--workers must be a whole number >= 1, not 0"),
    (["--workers", "-3"], "--workers must be a whole number >= 1, not -3"),
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:8786"],
     "give either --workers or --scheduler, not both"),
    (["--scheduler", " "], "--scheduler needs an address"),
    (["--scheduler", "no-port-here"], "invalid Dask scheduler address 'no-port-here'"),
])
def test_bad_distributed_options_exit_2(args, message, toy_spec, tmp_path):
    res = cli("sweep", toy_spec, "--out", tmp_path / "run", *args)
    assert res.exit_code == 2, res.output
    assert message in res.output and "Traceback" not in res.output
    assert not (tmp_path / "run" / "summary.nc").exists()


def test_serial_default_starts_no_cluster(toy_spec, tmp_path, monkeypatch):
    import distributed

    def forbidden(*args, **kwargs):
        raise AssertionError("the serial path must not start or reach a Dask cluster")

    monkeypatch.setattr(dist_mod, "dask_client", forbidden)
    monkeypatch.setattr(distributed, "LocalCluster", forbidden)
    monkeypatch.setattr(distributed.Client, "__init__", forbidden)
    res = cli("sweep", toy_spec, "--out", tmp_path / "run")
    assert res.exit_code == 0, res.output
    assert "Dask" not in res.output and (tmp_path / "run" / "summary.nc").is_file()
