"""mmx experiment pipeline: TOML spec -> cartesian sweep of cases -> NetCDF summary ->
figures and regression tables.

Modules: :mod:`~pipeline.scene` (scene interface and registry), :mod:`~pipeline.scenes`
(registered scenes), :mod:`~pipeline.variables` (central variable metadata),
:mod:`~pipeline.spec` (spec loading/validation), :mod:`~pipeline.points` (sweep points),
:mod:`~pipeline.runner` (sweeps) and :mod:`~pipeline.executors` (serial, Dask),
:mod:`~pipeline.store` (NetCDF files), :mod:`~pipeline.tables`, :mod:`~pipeline.check`,
:mod:`~pipeline.plots`, :mod:`~pipeline.cli` (the ``mmx`` command).

Importing the package registers the ``ds.mmx`` accessor of xarray Datasets
(:mod:`~pipeline.accessor`): ``ds.mmx.sel(method="mado", n=80)``. It imports neither
xarray nor the package metadata (``__version__`` is looked up when first read), so that
``mmx --help`` starts at once.
"""
from pipeline import accessor as _accessor  # noqa: F401  (registers ds.mmx)


def __getattr__(name: str):
    if name == "__version__":
        from pipeline.provenance import mmx_version

        return mmx_version()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
