"""
``team-control sweep``: studies of many runs on Dask (docs/interface.md §3; docs/sweeps.md).

- :mod:`.sweep_file`: the sweep file (base scenario, grid, seeds, jitter), checked;
- :mod:`.grid`: its runs, each a scenario and a seed, keyed by a hash of both;
- :mod:`.run`: one run, a pure function (scenario, seed) → status and files;
- :mod:`.runner`: every run not yet finished on a Dask cluster, the run directories;
- :mod:`.table`: results.csv and results.parquet, one row per run;
- :mod:`.figures`: each scalar metric against each varied field.

No module here loads rclpy: a ``run: fly`` run flies in a process of its own.
"""
