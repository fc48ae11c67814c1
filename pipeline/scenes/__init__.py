"""Registry of scenes: ``SCENES: dict[str, Scene]``.

Importing this package imports the built-in scene modules (``pipeline.scenes.derivatives``,
``pipeline.scenes.convection``; a module that does not exist yet is skipped, one that
fails to import raises) and then every entry of the environment variable
``MMX_EXTRA_SCENES``: a ``os.pathsep``-separated list of importable module names
(``mypkg.myscene``) or paths to ``.py`` files, each registering scenes with
:func:`pipeline.scene.register_scene` on import. The tests use it to make their toy
scene visible to ``mmx`` subprocesses.
"""
from __future__ import annotations

import importlib
import importlib.util
import os
import sys
from pathlib import Path

from pipeline.scene import SCENES, Scene, register_scene

__all__ = ["SCENES", "Scene", "register_scene", "load_extra_scenes", "BUILTIN"]

BUILTIN = ("derivatives", "convection", "stability")
ENV_VAR = "MMX_EXTRA_SCENES"


def _import_builtin(name: str) -> None:
    modname = f"{__name__}.{name}"
    if importlib.util.find_spec(modname) is None:
        return
    importlib.import_module(modname)


def _import_entry(entry: str) -> None:
    if entry.endswith(".py") or os.sep in entry or "/" in entry:
        path = Path(entry).resolve()
        modname = "mmx_extra_" + path.stem
        if modname in sys.modules:
            return
        spec = importlib.util.spec_from_file_location(modname, path)
        if spec is None or spec.loader is None:
            raise ImportError(f"{ENV_VAR}: cannot import {entry!r}")
        module = importlib.util.module_from_spec(spec)
        sys.modules[modname] = module
        spec.loader.exec_module(module)
    else:
        importlib.import_module(entry)


def load_extra_scenes(value: str | None = None) -> None:
    """Import the modules listed in ``value`` (default: ``$MMX_EXTRA_SCENES``)."""
    value = os.environ.get(ENV_VAR, "") if value is None else value
    for entry in filter(None, (e.strip() for e in value.split(os.pathsep))):
        _import_entry(entry)


for _name in BUILTIN:
    _import_builtin(_name)
load_extra_scenes()
