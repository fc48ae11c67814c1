"""mmx experiment pipeline: TOML spec -> cartesian sweep of cases -> NetCDF summary ->
figures and regression tables.

Modules: :mod:`~pipeline.scene` (scene interface and registry), :mod:`~pipeline.scenes`
(registered scenes), :mod:`~pipeline.variables` (central variable metadata),
:mod:`~pipeline.spec` (spec loading/validation), :mod:`~pipeline.points` (sweep points),
:mod:`~pipeline.runner` (sweeps) and :mod:`~pipeline.executors` (serial, Dask),
:mod:`~pipeline.store` (NetCDF files), :mod:`~pipeline.tables`, :mod:`~pipeline.check`,
:mod:`~pipeline.plots`, :mod:`~pipeline.cli` (the ``mmx`` command).

Importing the package registers the ``ds.mmx`` accessor of xarray Datasets
(:mod:`~pipeline.accessor`): ``ds.mmx.sel(method="mado", n=80)``.
"""
from pipeline import accessor as _accessor  # noqa: F401  (registers ds.mmx)
from pipeline.provenance import mmx_version

__version__ = mmx_version()
