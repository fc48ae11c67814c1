"""Topic: ``mmx sweep --workers K`` / ``--scheduler ADDRESS``, the sweep on Dask distributed, end to end.

A real scheduler and two workers (``dask scheduler`` / ``dask worker`` as subprocesses on
127.0.0.1, with the toy scene visible through MMX_EXTRA_SCENES) are shared by the tests of
this module; each distributed sweep runs as an ``mmx`` subprocess and its summary is
compared with a serial (in-process) run of the same spec. (The distributed options and an
unreachable scheduler, which need no cluster: tests/pipeline/test_cli_sweep.py and
tests/pipeline/test_distributed.py.)"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import psutil
import pytest
import xarray as xr
from distributed import Client

from pipeline.cases import CaseFailure, run_case
from pipeline.executors import DaskExecutor
from pipeline.registry import SCENES
from pipeline.spec import canonical_json, load_spec, parse_spec

from support.cli import cli
from support.ports import free_port
from support.toy import FAILING_A, MMX_CMD, TOY_SPEC, logged_cases, mmx_env


TOY_SLEEP = "0.25"  # seconds per toy case on the shared cluster (lets a test kill a worker)


def run_mmx(*args, env: dict[str, str], timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([*MMX_CMD, *map(str, args)], env=env, capture_output=True,
                          text=True, timeout=timeout)


def comparable(ds: xr.Dataset) -> xr.Dataset:
    """``ds`` without timing variables and the date attribute."""
    scene = SCENES[ds.attrs["scene"]]
    timing = [v for v in ds.data_vars if (m := scene.meta(str(v))) is not None and m.timing]
    ds = ds.drop_vars(timing)
    ds.attrs.pop("date", None)
    return ds


def serial_summary(spec: Path, out: Path) -> xr.Dataset:
    res = cli("sweep", spec, "--out", out)
    assert res.exit_code == 0, res.output
    return xr.load_dataset(out / "summary.nc")


def assert_same_run(serial_dir: Path, other_dir: Path) -> None:
    """Same summary (timings and date aside) and identical case files."""
    xr.testing.assert_identical(comparable(xr.load_dataset(serial_dir / "summary.nc")),
                                comparable(xr.load_dataset(other_dir / "summary.nc")))
    names = sorted(p.name for p in (serial_dir / "cases").glob("*.nc"))
    assert names == sorted(p.name for p in (other_dir / "cases").glob("*.nc"))
    for name in names:
        xr.testing.assert_identical(comparable_case(serial_dir / "cases" / name),
                                    comparable_case(other_dir / "cases" / name))


def comparable_case(path: Path) -> xr.Dataset:
    ds = xr.load_dataset(path)
    scene = SCENES[ds.attrs["mmx_scene"]]
    return ds.drop_vars([v for v in ds.data_vars
                         if (m := scene.meta(str(v))) is not None and m.timing])


# ------------------------------------------------------------------ the shared cluster
@dataclass
class DaskCluster:
    address: str
    client: Client
    log: Path
    env: dict[str, str]  # environment for `mmx` client subprocesses

    def ready(self) -> "DaskCluster":
        """Wait for both workers (one may be restarting after a kill) and clear the log."""
        self.client.wait_for_workers(2, timeout=60)
        self.log.unlink(missing_ok=True)
        return self


def _stop(procs: list[subprocess.Popen]) -> None:
    """Terminate the processes and everything they started; nothing may be left."""
    family: list[psutil.Process] = []
    for p in procs:
        try:
            family += [psutil.Process(p.pid), *psutil.Process(p.pid).children(recursive=True)]
        except psutil.NoSuchProcess:
            pass
    workers, scheduler = procs[1:], procs[:1]
    for group in (workers, scheduler):  # workers first, so none tries to reconnect
        for p in group:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in group:
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=5)
    _, alive = psutil.wait_procs(family, timeout=10)
    for p in alive:
        p.kill()
    psutil.wait_procs(alive, timeout=5)
    assert not [p for p in alive if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]


@pytest.fixture(scope="module")
def cluster_env(tmp_path_factory):
    base = tmp_path_factory.mktemp("dask")
    log = base / "worker_cases.log"
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = mmx_env(MMX_TOY_SLEEP=TOY_SLEEP, MMX_TOY_LOG=str(log),
                  DASK_TEMPORARY_DIRECTORY=str(base))  # no dask-scratch-space left in /tmp
    procs: list[subprocess.Popen] = []
    client = None

    def start(name: str, *args: str) -> None:
        with open(base / f"{name}.log", "wb") as out:
            procs.append(subprocess.Popen([sys.executable, "-m", *args], env=env, cwd=base,
                                          stdout=out, stderr=subprocess.STDOUT,
                                          start_new_session=True))

    try:
        start("scheduler", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
              "--port", str(port), "--no-dashboard")
        for i in range(2):
            start(f"worker{i}", "distributed.cli.dask_worker", address, "--nworkers", "1",
                  "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard")
        client = Client(address, timeout=30, set_as_default=False)
        client.wait_for_workers(2, timeout=60)
        yield DaskCluster(address, client, log, mmx_env(DASK_TEMPORARY_DIRECTORY=str(base)))
    finally:
        if client is not None:
            client.close()
        _stop(procs)


@pytest.fixture
def dask_cluster(cluster_env) -> DaskCluster:
    return cluster_env.ready()


# ------------------------------------------------------------------ tests
def test_scheduler_sweep_matches_serial(dask_cluster, toy_spec, tmp_path):
    serial_summary(toy_spec, tmp_path / "serial")
    res = run_mmx("sweep", toy_spec, "--out", tmp_path / "dask", "--scheduler",
                  dask_cluster.address, env=dask_cluster.env)
    assert res.returncode == 0, res.stderr
    assert "(8 computed, 0 reused)" in res.stdout
    assert f"connected to the Dask scheduler at {dask_cluster.address} (2 workers)" in res.stderr
    assert_same_run(tmp_path / "serial", tmp_path / "dask")
    assert len(logged_cases(dask_cluster.log)) == 8  # computed by the workers


def test_dask_executor_yields_each_point_once_with_its_result_or_failure(dask_cluster, tmp_path,
                                                                        monkeypatch):
    """The executor only computes: every point comes back once, with the Dataset a serial
    run_case gives or a failure record naming the error; nothing is written here."""
    monkeypatch.chdir(tmp_path)
    points = parse_spec(TOY_SPEC.replace("[1, 2, 4, 8]", f"[1, {FAILING_A}, 2]")).cases()
    got = list(DaskExecutor(dask_cluster.client).run("toy", iter(points)))
    assert sorted(p.id for p, _ in got) == sorted(p.id for p in points)
    for point, result in got:
        if point.params["a"] == FAILING_A:
            assert isinstance(result, CaseFailure) and result.case == point
            assert result.error.startswith(f"ValueError: toy scene fails for a = {FAILING_A}")
            assert "conftest.py" in result.where
        else:
            xr.testing.assert_identical(result, run_case("toy", point.params))
    assert list(tmp_path.iterdir()) == []
    assert not any(dask_cluster.client.processing().values())


def test_worker_killed_mid_case_is_retried_and_sweep_completes(dask_cluster, tmp_path):
    # 48 cases (about 6 s on two workers), so that a case is still running when the test
    # looks, also on a loaded machine; a = 13 is the toy scene's failing value
    values = [a for a in range(1, 26) if a != FAILING_A]
    toy_spec = tmp_path / "toy.toml"
    toy_spec.write_text(TOY_SPEC.replace("[1, 2, 4, 8]", str(values)))
    out = tmp_path / "dask"
    client = dask_cluster.client
    sweep = subprocess.Popen([*MMX_CMD, "sweep", str(toy_spec), "--out", str(out),
                              "--scheduler", dask_cluster.address], env=dask_cluster.env,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not list((out / "cases").glob("*.nc")):
            assert sweep.poll() is None and time.monotonic() < deadline, "no case finished"
            time.sleep(0.02)
        # a worker busy with a case (polled: on a loaded machine the scheduler may be
        # between two tasks at the moment the first file appears)
        busy = []
        while not busy:
            assert sweep.poll() is None and time.monotonic() < deadline, "no worker seen running a case"
            busy = [w for w, keys in client.processing().items()
                    if any(str(k).startswith("run_case-") for k in keys)]
            time.sleep(0.01)
        pid = client.run(os.getpid, workers=busy[:1])[busy[0]]
        os.kill(pid, signal.SIGKILL)  # the worker process dies mid-case (its nanny restarts it)
        stdout, stderr = sweep.communicate(timeout=120)
    finally:
        if sweep.poll() is None:
            sweep.kill()
            sweep.wait()
    assert sweep.returncode == 0, stderr
    assert f"({2 * len(values)} computed, 0 reused)" in stdout
    # the case the dead worker was running was started again elsewhere
    started = logged_cases(dask_cluster.log)
    assert len(started) > 2 * len(values)
    assert {canonical_json(c) for c in started} == {
        canonical_json(c.params) for c in load_spec(toy_spec).cases()}
    serial_summary(toy_spec, tmp_path / "serial")
    assert_same_run(tmp_path / "serial", out)


def test_failing_case_is_reported_by_name_others_kept_exit_1(dask_cluster, tmp_path):
    spec = tmp_path / "fail.toml"
    spec.write_text(TOY_SPEC.replace("[1, 2, 4, 8]", f"[1, 2, {FAILING_A}]"))
    out = tmp_path / "dask"
    args = ("sweep", spec, "--out", out, "--scheduler", dask_cluster.address)
    res = run_mmx(*args, env=dask_cluster.env)
    assert res.returncode == 1, res.stdout + res.stderr
    assert "Traceback" not in res.stderr
    bad = [c for c in load_spec(spec).cases() if c.params["a"] == FAILING_A]
    for c in bad:
        assert (f"case {c.id} ({c.label()}): ValueError: toy scene fails for a = {FAILING_A}"
                in res.stderr)
    assert "2 of 6 cases failed" in res.stderr and "summary.nc was not written" in res.stderr
    assert "never written" in res.stderr and "recomputes only the failed cases" in res.stderr
    assert not (out / "summary.nc").exists()
    good = {c.id for c in load_spec(spec).cases()} - {c.id for c in bad}
    assert {p.stem for p in (out / "cases").glob("*.nc")} == good
    # a rerun recomputes only the failed cases (which still fail)
    dask_cluster.log.unlink()
    res = run_mmx(*args, env=dask_cluster.env)
    assert res.returncode == 1 and "(0 computed, 4 reused)" in res.stderr
    assert sorted(c["method"] for c in logged_cases(dask_cluster.log)) == ["plus", "times"]
    assert all(c["a"] == FAILING_A for c in logged_cases(dask_cluster.log))
    # once fixed, the summary is complete and the good cases are reused (here by a
    # serial run: the case files do not depend on where they were computed)
    spec.write_text(TOY_SPEC.replace("[1, 2, 4, 8]", "[1, 2, 4]"))
    res = cli("sweep", spec, "--out", out)
    assert res.exit_code == 0 and "(2 computed, 4 reused)" in res.output, res.output
    serial_summary(spec, tmp_path / "serial")
    assert_same_run(tmp_path / "serial", out)


def test_local_cluster_two_workers_matches_serial(toy_spec, tmp_path):
    log = tmp_path / "cases.log"
    res = run_mmx("sweep", toy_spec, "--out", tmp_path / "dask", "--workers", "2",
                  env=mmx_env(MMX_TOY_LOG=str(log), DASK_TEMPORARY_DIRECTORY=str(tmp_path)))
    assert res.returncode == 0, res.stderr
    assert "started a local Dask cluster: 2 worker processes, 1 thread each" in res.stderr
    assert "(8 computed, 0 reused)" in res.stdout and len(logged_cases(log)) == 8
    serial_summary(toy_spec, tmp_path / "serial")
    assert_same_run(tmp_path / "serial", tmp_path / "dask")


def test_ctrl_c_on_the_cluster_keeps_stored_cases_and_says_how_to_resume(dask_cluster,
                                                                        tmp_path):
    spec = tmp_path / "many.toml"
    values = [a for a in range(1, 41) if a != FAILING_A]  # 78 cases of 0.25 s on 2 workers
    spec.write_text(TOY_SPEC.replace("[1, 2, 4, 8]", str(values)))
    out = tmp_path / "dask"
    sweep = subprocess.Popen([*MMX_CMD, "sweep", str(spec), "--out", str(out),
                              "--scheduler", dask_cluster.address], env=dask_cluster.env,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 60
        while len(list((out / "cases").glob("*.nc"))) < 2:
            assert sweep.poll() is None and time.monotonic() < deadline, "no case finished"
            time.sleep(0.02)
        sweep.send_signal(signal.SIGINT)
        stdout, stderr = sweep.communicate(timeout=30)
    finally:
        if sweep.poll() is None:
            sweep.kill()
            sweep.wait()
        # let the workers finish what they had started before the next test clears the log
        deadline = time.monotonic() + 30
        while any(dask_cluster.client.processing().values()) and time.monotonic() < deadline:
            time.sleep(0.05)
    assert sweep.returncode == 130, stderr
    kept = len(list((out / "cases").glob("*.nc")))
    assert 2 <= kept < 78
    lines = [x for x in stderr.splitlines() if x.startswith("interrupted")]
    assert lines == [f"interrupted: {kept} of 78 cases kept in {out / 'cases'}; resume with: "
                     f"mmx sweep {spec} --out {out}"], stderr
    assert "Traceback" not in stderr and not (out / "summary.nc").exists()
    assert not list((out / "cases").glob(".*"))  # no temporary file left
    # the resume (here serial) reuses the kept cases
    res = cli("sweep", spec, "--out", out)
    assert res.exit_code == 0 and f"({78 - kept} computed, {kept} reused)" in res.output, res.output
