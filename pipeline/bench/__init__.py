"""The benchmarks of ``mmx bench`` (time against error, measured): one module per family.

Usage (``mmx bench --help``; each subcommand has ``--help``)::

    mmx bench derivatives [--n 320] [--repeats 5] [--out results/bench/bench_peer.csv]
    mmx bench derivatives3d [--n 24,40] [--orders 4,5] [--repeats 3] [--out results/bench/bench_3d.csv]
    mmx bench pair [--spec experiments/bench_3d.toml] [--copies 2] [--repeats 5] [--checkout DIR]
    mmx bench warm [--repeats 3] [--checkout DIR]
    mmx bench core [--n 320] [--repeats 3] [--out results/bench/bench_core.csv]
    mmx bench reach [--target 1e-8] [--out results/bench/bench_reach.csv]
    mmx bench profile [--cases derivatives-lsq,...] [--label COMMIT] [--out results/bench/bench_profile.csv]
    mmx bench dask [--repeats 3] [--workers 2] [--n 160] [--keep DIR]
    mmx bench convection [--cases u10-defaults,...] [--repeats 3] [--out results/bench/bench_convection_ratio.csv]

=================  =====================================================================
module             role
=================  =====================================================================
``fresh``          each measurement in a fresh process: tasks, and the command line of a checkout
``report``         the one CSV writer (declared columns), medians of repeated records
``build``          one operator build measured (:class:`~pipeline.bench.build.Build` of a ``Variant``)
``derivatives``    ``derivatives`` and ``derivatives3d``: mmx against the pycompadre peer
``core``           ``core``: numba or numpy, targets, QR against Cholesky
``reach``          ``reach``: the n at which lsq and mado reach an error
``pair``           ``pair``: copies of a sweep at once (oversubscription)
``warm``           ``warm``: the same case twice in one process
``profile``        ``profile``: where the time of a case goes
``dask_sweep``     ``dask``: ``mmx sweep --workers K`` against the serial sweep
``convection``     ``convection``: IDO-SPH's time loop against grid IDO's, the ratio per repeat
=================  =====================================================================

Each family exposes a plain ``run`` function (``derivatives``: ``run_2d``, ``run_3d``) with
typed arguments that returns its rows and writes its CSV; :mod:`pipeline.cli_bench` is
only their command line. Every least-squares build goes through the method registry
(``get_method(name).build(points, targets, LeastSquaresSettings(...))``).

The CSVs go to ``results/bench/`` (not ``results/tables/``: every CSV there must be an mmx
sweep table that ``mmx check`` can recompute, and timings are not reproducible).
"""
