"""Dask clusters (pipeline.distributed): an unreachable scheduler is an error within the timeout."""
from __future__ import annotations

import time

from pipeline import distributed as dist_mod

from support.cli import cli
from support.ports import free_port


def test_unreachable_scheduler_exits_2_within_timeout(toy_spec, tmp_path, monkeypatch):
    monkeypatch.setattr(dist_mod, "CONNECT_TIMEOUT", 1.0)
    address = f"tcp://127.0.0.1:{free_port()}"  # nothing listens there
    t0 = time.monotonic()
    res = cli("sweep", toy_spec, "--out", tmp_path / "run", "--scheduler", address)
    assert time.monotonic() - t0 < 10
    assert res.exit_code == 2, res.output
    assert f"cannot reach the Dask scheduler at '{address}' within 1 s" in res.output
    assert "Traceback" not in res.output
    assert not (tmp_path / "run" / "summary.nc").exists()
