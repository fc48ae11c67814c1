"""One owner of the cores (mmsph_core.threads) and warm timings (compile_kernels, time_compile)."""
from __future__ import annotations

import threading

import numpy as np
import pytest

import mmsph_core.lsq as lsq
from mmsph_core import Box, FitOptions, Mirror, Nearest, Parity, fit, jitter, lattice, threads
from mmsph_core.lsq import driver
from mmsph_core.lsq.compiled import kernels
from pipeline.cases import run_case
from pipeline.registry import SCENES

HAVE_NUMBA = kernels() is not None


def defaults(scene):
    return {k: p.default for k, p in SCENES[scene].params.items()}


# ---------------------------------------------------------------- how many cores
def test_cgroup_v2_quota(tmp_path):
    (tmp_path / "job").mkdir()
    (tmp_path / "job" / "cpu.max").write_text("150000 100000\n")
    assert threads.cgroup_cpu_limit(tmp_path, "0::/job\n") == pytest.approx(1.5)
    (tmp_path / "job" / "cpu.max").write_text("max 100000\n")
    assert threads.cgroup_cpu_limit(tmp_path, "0::/job\n") is None
    # a quota on a parent applies to its children; the smallest wins
    (tmp_path / "cpu.max").write_text("300000 100000\n")
    (tmp_path / "job" / "inner").mkdir()
    (tmp_path / "job" / "inner" / "cpu.max").write_text("max 100000\n")
    assert threads.cgroup_cpu_limit(tmp_path, "0::/job/inner\n") == pytest.approx(3.0)


def test_cgroup_v1_quota(tmp_path):
    d = tmp_path / "cpu,cpuacct" / "docker"
    d.mkdir(parents=True)
    (d / "cpu.cfs_quota_us").write_text("50000\n")
    (d / "cpu.cfs_period_us").write_text("100000\n")
    text = "4:memory:/docker\n3:cpu,cpuacct:/docker\n"
    assert threads.cgroup_cpu_limit(tmp_path, text) == pytest.approx(0.5)
    (d / "cpu.cfs_quota_us").write_text("-1\n")
    assert threads.cgroup_cpu_limit(tmp_path, text) is None
    assert threads.cgroup_cpu_limit(tmp_path / "nothing", "") is None


def test_available_cores_takes_affinity_and_quota(monkeypatch):
    monkeypatch.setattr(threads.os, "sched_getaffinity", lambda pid: {0, 1, 2, 3}, raising=False)
    monkeypatch.setattr(threads, "cgroup_cpu_limit", lambda: None)
    assert threads.available_cores() == 4
    monkeypatch.setattr(threads, "cgroup_cpu_limit", lambda: 1.5)
    assert threads.available_cores() == 2  # 1.5 CPUs of quota: two threads
    monkeypatch.setattr(threads, "cgroup_cpu_limit", lambda: 0.2)
    assert threads.available_cores() == 1
    monkeypatch.setattr(threads.os, "sched_getaffinity", lambda pid: {3}, raising=False)
    monkeypatch.setattr(threads, "cgroup_cpu_limit", lambda: 8.0)
    assert threads.available_cores() == 1


def test_workers_rules(monkeypatch):
    monkeypatch.setattr(threads, "available_cores", lambda: 3)
    monkeypatch.delenv("MMX_WORKERS", raising=False)
    assert threads.workers() == 3 and threads.workers(None) == 3
    monkeypatch.setattr(threads, "in_dask_worker", lambda: True)
    assert threads.workers() == 1  # Dask's threads are the pool
    monkeypatch.setenv("MMX_WORKERS", "2")
    assert threads.workers() == 2  # the environment wins over the Dask default
    assert threads.workers(5) == 5  # an explicit setting (a fit's FitOptions.workers) wins
    assert threads.workers() == 2
    monkeypatch.setenv("MMX_WORKERS", "two")
    with pytest.raises(ValueError, match="MMX_WORKERS"):
        threads.workers()


# ---------------------------------------------------------------- one BLAS thread while the pool runs
def test_single_blas_limits_and_restores():
    before = threads.blas_threads()
    if before is None:
        pytest.skip("no BLAS library found by threadpoolctl")
    with threads.single_blas():
        assert threads.blas_threads() == 1
        with threads.single_blas():
            assert threads.blas_threads() == 1
        assert threads.blas_threads() == 1  # the inner block does not restore early
    assert threads.blas_threads() == before


def test_single_blas_is_counted_across_threads(monkeypatch):
    # overlapping blocks in two threads: the limit is set by the first to enter and
    # restored by the last to leave (a stand-in limiter records what happens)
    events = []

    class Limiter:
        def __init__(self):
            events.append("limit")

        def restore_original_limits(self):
            events.append("restore")

    monkeypatch.setattr(threads, "_blas_limiter", Limiter)
    inside, leave = threading.Event(), threading.Event()

    def other():
        with threads.single_blas():
            inside.set()
            leave.wait(10)

    t = threading.Thread(target=other)
    t.start()
    assert inside.wait(10)
    with threads.single_blas():
        with threads.single_blas():
            pass
    assert events == ["limit"]
    leave.set()
    t.join()
    assert events == ["limit", "restore"]
    with threads.single_blas():
        pass
    assert events == ["limit", "restore", "limit", "restore"]


@pytest.mark.parametrize("workers", [1, 2])
def test_fit_holds_blas_at_one_thread_on_its_pool(monkeypatch, workers):
    if threads.blas_threads() is None:
        pytest.skip("no BLAS library found by threadpoolctl")
    seen = []
    real = driver.solve_chunk

    def spy(*args, **kwargs):
        seen.append((threading.get_ident(), threads.blas_threads()))
        return real(*args, **kwargs)

    monkeypatch.setattr(driver, "solve_chunk", spy)
    pts = jitter(lattice(14, 2), 0.2, 1 / 14, np.random.default_rng(0))
    fit(pts, ["lap"], 5, "value+gradient", neighbors=3.9 / 14, options=FitOptions(chunk=20, workers=workers))
    assert len(seen) > 2 and {b for _, b in seen} == {1}
    assert len({t for t, _ in seen}) <= workers


def test_dask_local_worker_uses_one_mmx_and_one_blas_thread():
    pytest.importorskip("distributed")
    from pipeline.distributed import dask_client

    def probe():
        from mmsph_core import threads as th
        with th.single_blas():
            inside = th.blas_threads()
        return th.workers(), th.blas_threads(), inside

    with dask_client(workers=1) as client:
        got = client.submit(probe, pure=False).result(timeout=120)
    assert got[0] == 1
    assert got[1] in (1, None) and got[2] in (1, None)


def test_results_do_not_depend_on_blas_threads(monkeypatch):
    # the pool's arithmetic is serial per chunk: with or without the BLAS limit, same bits
    pts = jitter(lattice(16, 2), 0.3, 1 / 16, np.random.default_rng(1))
    odd = Parity({w: ("odd", 0.5) for w in ("x-", "x+", "y-", "y+")})
    lapack = FitOptions(chunk=29, lanes_max_rows=0)  # everything through LAPACK's QR
    a = fit(pts, ["lap", "fxx"], 5, "value", neighbors=3.9 / 16, boundary=Mirror(Box.unit(2), odd), options=lapack)
    monkeypatch.setattr(threads, "_blas_limiter", lambda: None)
    b = fit(pts, ["lap", "fxx"], 5, "value", neighbors=3.9 / 16, boundary=Mirror(Box.unit(2), odd), options=lapack)
    for t in a.matrices:
        assert np.array_equal(a.matrices[t].data, b.matrices[t].data)


# ---------------------------------------------------------------- compile once, before the timers
@pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")
def test_compile_kernels_covers_every_signature_the_fits_use():
    lsq.compile_kernels()
    K = kernels()
    names = ("design", "post_qr", "lanes")
    before = {name: list(getattr(K, name).signatures) for name in names}
    assert all(len(sig) >= 1 for sig in before.values()), before
    assert lsq.compile_kernels() == 0.0  # done once per process
    # 2-D and 3-D, lsq and mado, lane kernel and LAPACK path, radius / k / lists / mirror
    # images / off-cloud targets, enlarged points: no new signature is compiled
    odd = Parity({w: ("odd", 0.5) for w in ("x-", "x+", "y-", "y+")})
    p2 = jitter(lattice(12, 2), 0.3, 1 / 12, np.random.default_rng(0))
    p3 = jitter(lattice(6, 3), 0.3, 1 / 6, np.random.default_rng(0))
    for sampling in ("value", "value+gradient"):
        for rows in (64, 0):
            o = {chunk: FitOptions(chunk=chunk, lanes_max_rows=rows) for chunk in (17, 23, 31)}
            fit(p2, ["lap", "fxx"], 5, sampling, neighbors=3.6 / 12, options=o[31])
            fit(p2, ["lap"], 4, sampling, neighbors=2.2 / 12, boundary=Mirror(Box.unit(2), odd), options=o[31])
            fit(p2, ["fxx"], 3, sampling, neighbors=Nearest(14), options=o[17])
            fit(p2, ["fy"], 3, sampling, neighbors=3.5 / 12, target_points=np.c_[np.linspace(0, 1, 7), np.ones(7)],
                options=FitOptions(lanes_max_rows=rows))
            fit(p3, ["lap", "fz"], 3, sampling, neighbors=Nearest(20), options=o[23])
            fit(p3, ["lap"], 4, sampling, neighbors=3.4 / 6, options=o[23])
    after = {name: list(getattr(K, name).signatures) for name in names}
    assert after == before


def _timer_log(monkeypatch, module, log):
    """Make ``module.time.perf_counter`` write 'timer' into ``log`` (the module's own name only)."""
    import time as real_time

    class Clock:
        def __getattr__(self, name):
            return getattr(real_time, name)

        @staticmethod
        def perf_counter():
            log.append("timer")
            return real_time.perf_counter()

    monkeypatch.setattr(module, "time", Clock())


@pytest.mark.parametrize("method", ["lsq", "mado", "fd"])
def test_derivatives_scene_warms_up_before_its_first_timer(monkeypatch, method):
    from mmsph_core.methods import get_method
    from pipeline.scenes import derivatives
    log = []
    cls = type(get_method(method))
    real = cls.warm_up

    def warm(self, *args):
        log.append("warm")
        real(self, *args)
        return 0.25

    monkeypatch.setattr(cls, "warm_up", warm)
    _timer_log(monkeypatch, derivatives, log)
    ds = run_case("derivatives", {**defaults("derivatives"), "method": method, "n": 10, "order": 4})
    assert log[0] == "warm" and log.count("warm") == 1 and "timer" in log[1:]
    assert ds.attrs["time_compile"] == 0.25
    assert np.isfinite(float(ds.time_total)) and np.isfinite(float(ds.err_lap))


def test_derivatives_case_records_time_compile():
    ds = run_case("derivatives", {**defaults("derivatives"), "method": "mado", "n": 10, "order": 4})
    assert isinstance(ds.attrs["time_compile"], float) and ds.attrs["time_compile"] >= 0.0
    again = run_case("derivatives", {**defaults("derivatives"), "method": "lsq", "n": 11, "order": 4})
    assert again.attrs["time_compile"] == 0.0  # this process compiled before


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")
def test_derivatives_warm_up_leaves_every_kernel_compiled():
    from mmsph_core.methods import get_method
    get_method("lsq").warm_up(3, 5)
    K = kernels()
    assert all(len(getattr(K, name).signatures) >= 1 for name in ("design", "post_qr", "lanes"))


@pytest.mark.parametrize("scene, module, params", [
    ("convection", "convection_case", {"method": "mado", "n": 8, "peclet": 100.0, "output_times": [0.002]}),
    ("stability", "stability", {"method": "lsq", "n": 8, "spectrum": False}),
])
def test_other_scenes_compile_before_their_first_timer(monkeypatch, scene, module, params):
    import importlib
    from mmsph_core.methods import LeastSquares
    mod = importlib.import_module(f"pipeline.scenes.{module}")  # the module that times the case
    log = []

    def warm(*args):
        log.append("warm")
        lsq.compile_kernels()
        return 0.5

    if hasattr(mod, "compile_kernels"):
        monkeypatch.setattr(mod, "compile_kernels", warm)
    monkeypatch.setattr(LeastSquares, "warm_up", warm)
    _timer_log(monkeypatch, mod, log)
    ds = run_case(scene, {**defaults(scene), **params})
    assert log[0] == "warm" and "timer" in log[1:]
    assert ds.attrs["time_compile"] == 0.5
