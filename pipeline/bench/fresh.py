"""Each measurement in a fresh process: how the benchmarks start and talk to their subprocesses.

Two kinds of subprocess, and nothing else starts one:

* a **task**: a frozen dataclass of a benchmark module (``pipeline.bench.*``) with a
  ``run() -> dict`` method. :func:`measure` runs it in a fresh interpreter
  (``python -m pipeline.bench.fresh TASK_JSON``, this checkout first on the path) and
  returns the record it printed as the last line of JSON; :func:`measure_together` starts
  several at once. The peak memory a task reports is then that process's own, and nothing
  a previous measurement loaded or compiled is warm.
* the **command line of a checkout** (:class:`Checkout`): ``python -m pipeline.cli ...``
  run in that folder with it first on the path, this checkout's or another's (e.g. the
  code before a change: ``git archive COMMIT | tar -x -C DIR``), so that another version
  of mmx is timed through its own normal interface.
"""
from __future__ import annotations

import dataclasses
import importlib
import json
import os
import subprocess
import sys
import time
import typing
from dataclasses import dataclass
from pathlib import Path

__all__ = ["Checkout", "MeasurementError", "load_average", "measure", "measure_together", "run_together",
           "seconds_since_start"]

_PACKAGE = "pipeline.bench."
_ROOT = Path(__file__).resolve().parents[2]
_started: float | None = None  # time.time() at which the parent started this worker (set in main)


class MeasurementError(RuntimeError):
    """A subprocess of a benchmark failed; the message ends with its stderr."""


def load_average() -> list[float]:
    """The 1, 5 and 15 minute load averages, rounded (other work on the machine shows here)."""
    return [round(v, 2) for v in os.getloadavg()]


# ----------------------------------------------------------------------------- tasks
def _encode(task, started: float) -> str:
    cls = type(task)
    if not (dataclasses.is_dataclass(task) and cls.__module__.startswith(_PACKAGE) and hasattr(task, "run")):
        raise TypeError(f"{task!r} is not a benchmark task (a dataclass of {_PACKAGE}* with run())")
    return json.dumps({"task": f"{cls.__module__}:{cls.__qualname__}", "fields": dataclasses.asdict(task),
                       "started": started})


def _decode(cls, fields: dict):
    """``cls(**fields)`` with nested dataclasses rebuilt and JSON lists back to tuples."""
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for f in dataclasses.fields(cls):
        value, kind = fields[f.name], hints[f.name]
        if dataclasses.is_dataclass(kind):
            value = _decode(kind, value)
        elif isinstance(value, list):
            value = tuple(value)
        kwargs[f.name] = value
    return cls(**kwargs)


def _env() -> dict:
    env = dict(os.environ)
    env.setdefault("OMP_PROC_BIND", "false")
    env["PYTHONPATH"] = os.pathsep.join([str(_ROOT)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    return env


def _start(task) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "pipeline.bench.fresh", _encode(task, time.time())],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(), cwd=_ROOT)


def _result(task, proc: subprocess.Popen) -> dict:
    out, err = proc.communicate()
    for line in reversed(out.splitlines()):
        if line.startswith("{"):
            return json.loads(line)
    raise MeasurementError(f"measurement {task} failed (exit {proc.returncode}):\n{err[-3000:]}")


def measure(task) -> dict:
    """Run ``task`` in a fresh interpreter; its record (a dict of plain values)."""
    return _result(task, _start(task))


def measure_together(tasks) -> list[dict]:
    """Start one fresh interpreter per task at once, then collect their records in order."""
    procs = [_start(t) for t in tasks]
    return [_result(t, p) for t, p in zip(tasks, procs)]


def seconds_since_start() -> float:
    """In a task: seconds since the parent started this interpreter (interpreter start-up
    and every import included)."""
    if _started is None:
        raise RuntimeError("seconds_since_start() is for a task run by pipeline.bench.fresh.measure")
    return time.time() - _started


def main(argv: list[str] | None = None) -> int:
    """``python -m pipeline.bench.fresh TASK_JSON``: run one task here and print its record as JSON."""
    global _started
    (text,) = sys.argv[1:] if argv is None else argv
    msg = json.loads(text)
    module, _, name = msg["task"].partition(":")
    if not module.startswith(_PACKAGE):
        raise SystemExit(f"pipeline.bench.fresh runs the tasks of {_PACKAGE}* only, not {msg['task']!r}")
    _started = msg["started"]
    task = _decode(getattr(importlib.import_module(module), name), msg["fields"])
    print(json.dumps(task.run()), flush=True)
    return 0


# ----------------------------------------------------------------------------- command lines
@dataclass(frozen=True)
class Checkout:
    """A checkout of mmx whose command line a benchmark runs.

    Attributes:
        root: the checkout's folder (the one holding ``pipeline/``).
    """

    root: Path

    @classmethod
    def of(cls, folder: str | Path | None) -> "Checkout":
        """The checkout in ``folder``, or this one (None or empty)."""
        if not folder:
            return cls(_ROOT)
        root = Path(folder).resolve()
        if not (root / "pipeline" / "cli.py").is_file():
            raise FileNotFoundError(f"{root} is not a checkout of mmx (no pipeline/cli.py)")
        return cls(root)

    @property
    def is_this(self) -> bool:
        return self.root == _ROOT

    def command(self, *args: str) -> list[str]:
        """``python -m pipeline.cli ARGS`` (run it with :meth:`env`, in :attr:`root`)."""
        return [sys.executable, "-m", "pipeline.cli", *map(str, args)]

    def env(self, base: dict | None = None, **extra: str) -> dict:
        """``base`` (default: this environment) with the checkout first on the path, plus ``extra``."""
        env = dict(os.environ if base is None else base)
        env["PYTHONPATH"] = os.pathsep.join([str(self.root)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
        return {**env, **extra}

    def run(self, *args: str, env: dict | None = None, capture: bool = True) -> subprocess.CompletedProcess:
        """Run its command line in its folder (``python -m`` puts the working folder first on
        the path); :class:`MeasurementError` if it fails."""
        cmd = self.command(*args)
        res = subprocess.run(cmd, cwd=self.root, env=self.env() if env is None else env, text=True,
                             capture_output=capture)
        if res.returncode != 0:
            raise MeasurementError(f"{' '.join(cmd)} failed (exit {res.returncode}):\n{(res.stderr or '')[-3000:]}")
        return res

    def commit(self) -> str:
        """The short commit of its HEAD ('' if it is not a git checkout)."""
        try:
            return subprocess.run(["git", "-C", str(self.root), "rev-parse", "--short", "HEAD"], capture_output=True,
                                  text=True, timeout=10).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""


def run_together(checkout: Checkout, commands: list[list[str]], env: dict) -> tuple[list[float], float]:
    """Start ``checkout``'s command line with each argument list of ``commands`` at once;
    the seconds each took and the wall time until the last finished."""
    t0 = time.perf_counter()
    procs = [(subprocess.Popen(checkout.command(*args), env=env, cwd=checkout.root, stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE, text=True), time.perf_counter()) for args in commands]
    took = []
    for (proc, start), args in zip(procs, commands):
        _, err = proc.communicate()
        took.append(time.perf_counter() - start)
        if proc.returncode != 0:
            raise MeasurementError(f"{' '.join(checkout.command(*args))} failed (exit {proc.returncode}):\n"
                                   f"{err[-3000:]}")
    return took, time.perf_counter() - t0


if __name__ == "__main__":
    from pipeline.bench import fresh  # this file as the module the tasks import, not its copy named __main__

    sys.exit(fresh.main())
