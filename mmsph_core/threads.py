"""Who owns the cores: one thread pool per process.

The least-squares build (:func:`mmsph_core.lsq.fit`) solves its targets in chunks on a pool
of threads, and inside every chunk numpy calls LAPACK (the batched Householder QR). The
BLAS library under numpy (OpenBLAS) has a thread pool of its own, sized to every CPU of
the machine, whose threads busy-wait for work. Both pools at once put several threads on
each core; with a second process on the same cores (two sweeps, ``--workers``, a shared
node) each process's BLAS threads spin on the cores the other one needs, and a build
became 10-60 times slower.

The rules, in one place:

* **How many cores** (:func:`available_cores`): the CPUs this process may run on
  (``os.sched_getaffinity``, which ``taskset`` and cpusets set), further bounded by a
  cgroup CPU quota (cgroup v2 ``cpu.max``, cgroup v1 ``cpu.cfs_quota_us`` /
  ``cpu.cfs_period_us``; a quota of 1.5 CPUs counts as 2), never ``os.cpu_count()``
  (the whole machine).
* **How many threads mmx uses** (:func:`workers`), first that applies: an explicit
  setting (``override``: a fit's ``FitOptions(workers=...)``), the environment variable
  ``MMX_WORKERS``, 1 inside a Dask worker (Dask's worker threads already are the pool:
  one task per thread), else :func:`available_cores`.
* **BLAS threads** (:func:`single_blas`): while mmx's pool runs (every ``fit``, also with
  one thread), the BLAS library's threads are limited to 1 with threadpoolctl, and
  restored afterwards; mmx's threads are then the only ones computing. Outside ``fit``
  BLAS keeps its own setting (``OPENBLAS_NUM_THREADS``). Without threadpoolctl installed
  nothing is limited (set ``OPENBLAS_NUM_THREADS=1`` by hand).

Results never depend on the thread count: every chunk is solved alone, in a fixed order,
by the same serial arithmetic.
"""
from __future__ import annotations

import math
import os
import sys
import threading
from contextlib import contextmanager
from pathlib import Path

__all__ = ["available_cores", "cgroup_cpu_limit", "workers", "single_blas", "in_dask_worker"]

CGROUP_ROOT = Path("/sys/fs/cgroup")


def _affinity() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - not on Linux
        return os.cpu_count() or 1


def _read(path: Path) -> str | None:
    try:
        return path.read_text().strip()
    except OSError:
        return None


def _quota(text_quota: str | None, text_period: str | None) -> float | None:
    """CPUs of a quota/period pair (None: no limit)."""
    if not text_quota or not text_period:
        return None
    try:
        q, p = float(text_quota), float(text_period)
    except ValueError:
        return None
    if q <= 0 or p <= 0:  # v1 writes -1 for "no limit"
        return None
    return q / p


def _own_cgroup_dirs(root: Path, proc_cgroup: str | None) -> list[Path]:
    """The cgroup folders of this process from /proc/self/cgroup, innermost first, then the root.

    A quota anywhere on the path applies, so every level up to the root is looked at."""
    out: list[Path] = []
    for line in (proc_cgroup or "").splitlines():
        parts = line.split(":", 2)
        if len(parts) != 3:
            continue
        _, controllers, rel = parts
        rel = rel.strip().lstrip("/")
        if controllers == "":  # cgroup v2
            base = root
        elif "cpu" in controllers.split(","):  # cgroup v1 cpu controller (cpu or cpu,cpuacct)
            base = next((root / c for c in (controllers, "cpu,cpuacct", "cpu") if (root / c).is_dir()), root / "cpu")
        else:
            continue
        p = base / rel if rel else base
        while True:
            out.append(p)
            if p == base:
                break
            p = p.parent
    out.append(root)
    return list(dict.fromkeys(out))


def cgroup_cpu_limit(root: Path | str = CGROUP_ROOT, proc_cgroup: str | None = None) -> float | None:
    """CPUs allowed by a cgroup CPU quota on this process (None: no quota).

    ``root`` and ``proc_cgroup`` (the text of /proc/self/cgroup) are for tests."""
    root = Path(root)
    if proc_cgroup is None:
        proc_cgroup = _read(Path("/proc/self/cgroup"))
    best = None
    for d in _own_cgroup_dirs(root, proc_cgroup):
        v2 = _read(d / "cpu.max")  # "max 100000" or "150000 100000"
        if v2:
            q = v2.split()
            lim = _quota(q[0] if q[0] != "max" else None, q[1] if len(q) > 1 else "100000")
        else:
            lim = _quota(_read(d / "cpu.cfs_quota_us"), _read(d / "cpu.cfs_period_us"))
        if lim is not None:
            best = lim if best is None else min(best, lim)
    return best


def available_cores() -> int:
    """Cores this process may use: its CPU affinity, bounded by a cgroup CPU quota (at least 1)."""
    n = _affinity()
    lim = cgroup_cpu_limit()
    if lim is not None:
        n = min(n, max(1, math.ceil(lim - 1e-9)))
    return max(1, n)


def in_dask_worker() -> bool:
    """Whether this thread runs a task of a Dask (distributed) worker."""
    if "distributed" not in sys.modules:
        return False
    try:
        from distributed import get_worker
        get_worker()
    except Exception:  # ValueError outside a worker; anything else: not a usable worker
        return False
    return True


def _env_workers() -> int | None:
    env = os.environ.get("MMX_WORKERS", "").strip()
    if not env:
        return None
    try:
        n = int(env)
    except ValueError:
        raise ValueError(f"MMX_WORKERS must be a whole number of threads, not {env!r}") from None
    return max(1, n)


def workers(override: int | None = None) -> int:
    """Threads of mmx's pool: ``override`` (a fit's ``FitOptions.workers``), else ``MMX_WORKERS``,
    else 1 in a Dask worker, else :func:`available_cores`."""
    if override is not None:
        return max(1, int(override))
    env = _env_workers()
    if env is not None:
        return env
    if in_dask_worker():
        return 1
    return available_cores()


_lock = threading.Lock()
_depth = 0
_limiter = None
_controller = None  # threadpoolctl's view of the loaded thread pools, found once per process


def _blas_limiter():
    """A limit of one BLAS thread, set now (``restore_original_limits()`` undoes it).

    The libraries are looked up once per process (a ``ThreadpoolController`` kept): looking
    them up at every limit read the process's memory map each time, 4 ms a fit, 1.8 s of a
    26 s purely Lagrangian run of 446 fits (measured). numpy's BLAS is loaded with numpy,
    before the first fit."""
    global _controller
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:  # pragma: no cover - threadpoolctl is a dependency
        return None
    if _controller is None:
        _controller = ThreadpoolController()
    return _controller.limit(limits=1, user_api="blas")


@contextmanager
def single_blas():
    """Hold the BLAS library's thread pool at one thread inside the block (process-wide).

    Re-entrant and thread-safe: blocks may nest or overlap in several threads; the first to
    enter sets the limit, the last to leave restores what was there before."""
    global _depth, _limiter
    with _lock:
        if _depth == 0:
            _limiter = _blas_limiter()
        _depth += 1
    try:
        yield
    finally:
        with _lock:
            _depth -= 1
            if _depth == 0 and _limiter is not None:
                _limiter.restore_original_limits()
                _limiter = None


def blas_threads() -> int | None:
    """Current thread count of the BLAS library under numpy (None without threadpoolctl)."""
    try:
        from threadpoolctl import threadpool_info
    except ImportError:  # pragma: no cover
        return None
    n = [i["num_threads"] for i in threadpool_info() if i.get("user_api") == "blas"]
    return min(n) if n else None
