"""`run_sweep` and `mmx sweep` as a user meets them: progress reports and Ctrl-C."""
from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from conftest import MMX_CMD, ToyScene, logged_cases, mmx_env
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
