"""The filled registry of scenes: ``SCENES: dict[str, Scene]``.

This is the one module that loads the scenes. Importing it imports the built-in scene
modules (``pipeline.scenes.derivatives``, ``.convection``, ``.stability``, ``.inclusion``;
one that fails to import raises) and then every entry of the environment variable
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

import difflib

from pipeline.scene import SCENES, Scene, register_scene

__all__ = ["SCENES", "Scene", "register_scene", "load_extra_scenes", "BUILTIN", "ENV_VAR", "get_scene",
           "unknown_scene_message"]

BUILTIN = ("derivatives", "convection", "stability", "inclusion")
ENV_VAR = "MMX_EXTRA_SCENES"


def _import_builtin(name: str) -> None:
    importlib.import_module(f"pipeline.scenes.{name}")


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


def unknown_scene_message(name: str, registered=None) -> str:
    """``unknown scene 'x'; did you mean 'y'? registered: ...``."""
    names = sorted(SCENES if registered is None else registered)
    close = difflib.get_close_matches(name, names, n=1, cutoff=0.6)
    hint = f"; did you mean {close[0]!r}?" if close else ";"
    return f"unknown scene {name!r}{hint} registered: {', '.join(names) or 'none'}"


def get_scene(name: str) -> Scene:
    """The registered scene ``name``; ``KeyError`` with :func:`unknown_scene_message`."""
    try:
        return SCENES[name]
    except KeyError:
        raise KeyError(unknown_scene_message(name)) from None


for _name in BUILTIN:
    _import_builtin(_name)
load_extra_scenes()
