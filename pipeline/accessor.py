"""The ``ds.mmx`` accessor of :class:`xarray.Dataset`, registered on ``import pipeline``.

xarray's ``Dataset.sel`` takes ``method`` as its own keyword (the fill method of inexact
selection), so ``ds.sel(method="mado")`` does not select the ``method`` dimension. Either
pass a dict, ``ds.sel({"method": "mado", "n": 80})``, or use
``ds.mmx.sel(method="mado", n=80)``.

Importing this module does not import xarray (``mmx --help`` need not pay for it):
:func:`register` registers the accessor at once if xarray is loaded, else the moment
xarray is first imported (a one-shot import hook on ``sys.meta_path``).
"""
from __future__ import annotations

import importlib.abc
import importlib.util
import sys
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    import xarray as xr

__all__ = ["MmxAccessor", "register"]


class MmxAccessor:
    """``ds.mmx.sel(method="mado", n=80)``: label selection by keyword for any dimension
    name, including ``method`` (which ``Dataset.sel`` takes as its own fill-method keyword;
    the plain spelling is ``ds.sel({"method": "mado", "n": 80})``)."""

    def __init__(self, ds: "xr.Dataset") -> None:
        self._ds = ds

    def sel(self, **labels: Any) -> "xr.Dataset":
        return self._ds.sel(labels)


def _register_now(xarray_module) -> None:
    if getattr(xarray_module.Dataset, "mmx", None) is not MmxAccessor:
        xarray_module.register_dataset_accessor("mmx")(MmxAccessor)


class _Loader(importlib.abc.Loader):
    """xarray's own loader, then the accessor's registration."""

    def __init__(self, loader):
        self._loader = loader

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, module) -> None:
        self._loader.exec_module(module)
        _HOOK.remove()
        _register_now(module)


class _Hook(importlib.abc.MetaPathFinder):
    """Finds xarray with the other finders and wraps its loader (see :class:`_Loader`)."""

    def __init__(self):
        self._busy = False

    def find_spec(self, fullname, path=None, target=None):
        if fullname != "xarray" or self._busy:
            return None
        self._busy = True  # the lookup below asks every finder again, this one included
        try:
            spec = importlib.util.find_spec("xarray")
        finally:
            self._busy = False
        if spec is None or spec.loader is None:
            return None
        spec.loader = _Loader(spec.loader)
        return spec

    def install(self) -> None:
        if self not in sys.meta_path:
            sys.meta_path.insert(0, self)

    def remove(self) -> None:
        # after the import, not inside find_spec: the import system iterates this list
        if self in sys.meta_path:
            sys.meta_path.remove(self)


_HOOK = _Hook()


def register() -> None:
    """Register ``ds.mmx`` now if xarray is imported, else as soon as it is."""
    xarray_module = sys.modules.get("xarray")
    if xarray_module is not None and hasattr(xarray_module, "register_dataset_accessor"):
        _register_now(xarray_module)
    else:
        _HOOK.install()


register()
