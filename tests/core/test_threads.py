"""One owner of the cores (mmsph_core.threads): how many cores, the worker count, one BLAS
thread while the pool runs (in a fit and on a Dask worker), results independent of it."""
from __future__ import annotations

import threading

import numpy as np
import pytest

from mmsph_core import Box, FitOptions, Mirror, Parity, fit, jitter, lattice, threads
from mmsph_core.lsq import driver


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


def test_the_blas_libraries_are_looked_up_once_per_process(monkeypatch):
    """Every fit limits BLAS; the loaded libraries are found once (a kept controller), not
    at every limit, and every limit still holds BLAS at one thread and restores it."""
    import threadpoolctl

    from mmsph_core import threads

    made = []
    real = threadpoolctl.ThreadpoolController

    def counting():
        made.append(1)
        return real()

    monkeypatch.setattr(threadpoolctl, "ThreadpoolController", counting)
    monkeypatch.setattr(threads, "_controller", None)

    def blas():  # looked up apart from the count
        n = [i["num_threads"] for i in real().info() if i.get("user_api") == "blas"]
        return min(n) if n else None

    before = blas()
    if before is None:
        pytest.skip("no BLAS library found by threadpoolctl")
    for _ in range(5):
        with threads.single_blas():
            assert blas() == 1
        assert blas() == before
    assert len(made) == 1
