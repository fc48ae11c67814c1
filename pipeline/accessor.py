"""The ``ds.mmx`` accessor of :class:`xarray.Dataset`, registered on ``import pipeline``.

xarray's ``Dataset.sel`` takes ``method`` as its own keyword (the fill method of inexact
selection), so ``ds.sel(method="mado")`` does not select the ``method`` dimension. Either
pass a dict, ``ds.sel({"method": "mado", "n": 80})``, or use
``ds.mmx.sel(method="mado", n=80)``.
"""
from __future__ import annotations

from typing import Any

import xarray as xr

__all__ = ["MmxAccessor"]


@xr.register_dataset_accessor("mmx")
class MmxAccessor:
    """``ds.mmx.sel(method="mado", n=80)``: label selection by keyword for any dimension
    name, including ``method`` (which ``Dataset.sel`` takes as its own fill-method keyword;
    the plain spelling is ``ds.sel({"method": "mado", "n": 80})``)."""

    def __init__(self, ds: xr.Dataset) -> None:
        self._ds = ds

    def sel(self, **labels: Any) -> xr.Dataset:
        return self._ds.sel(labels)
