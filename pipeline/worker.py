"""What runs on a Dask worker: a case with the worker's own scene cache.

Imported by :class:`pipeline.executors.DaskExecutor` when it starts (it imports
``distributed``, which a serial sweep never needs) and by the workers when they unpickle
the task. Each worker keeps its scene caches in a :class:`SceneCaches` plugin (Dask's way of
per-worker state), so consecutive cases on one worker share what a scene caches (the
convection scene's reference solution of one U), as in a serial sweep; nothing is global
to the process.
"""
from __future__ import annotations

import xarray as xr
from distributed import get_worker
from distributed.diagnostics.plugin import WorkerPlugin

from pipeline.cases import run_case

__all__ = ["SceneCaches", "run_on_worker"]


class SceneCaches(WorkerPlugin):
    """One dict per scene, kept by a worker for the cases it runs."""

    name = "mmx-scene-caches"

    def setup(self, worker) -> None:
        self.caches: dict[str, dict] = {}

    def teardown(self, worker) -> None:
        self.caches = {}


def run_on_worker(scene_name: str, params: dict) -> xr.Dataset:
    """:func:`pipeline.cases.run_case` with the scene cache of the worker it runs on (none
    when the worker has no :class:`SceneCaches`)."""
    try:
        plugin = get_worker().plugins.get(SceneCaches.name)
    except ValueError:  # not on a worker (a client running its own tasks)
        plugin = None
    cache = plugin.caches.setdefault(scene_name, {}) if plugin is not None else None
    return run_case(scene_name, params, cache)
