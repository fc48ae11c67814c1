"""mmx experiment pipeline: TOML spec -> cartesian sweep of cases -> NetCDF summary ->
figures and regression tables.

Modules: :mod:`~pipeline.scene` (scene interface and registry), :mod:`~pipeline.scenes`
(registered scenes), :mod:`~pipeline.variables` (central variable metadata),
:mod:`~pipeline.spec` (spec loading/validation), :mod:`~pipeline.runner` (sweeps),
:mod:`~pipeline.store` (NetCDF files), :mod:`~pipeline.tables`, :mod:`~pipeline.check`,
:mod:`~pipeline.plots`, :mod:`~pipeline.cli` (the ``mmx`` command).
"""
from pipeline.provenance import mmx_version

__version__ = mmx_version()
