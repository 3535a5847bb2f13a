"""Campaigns: many flights over what is uncertain, on Dask, with paired statistics.

- ``spec``: the TOML spec, checked field by field; runs and their common random draws;
- ``runs``: one run's scenario, flight (the in-process harness) and row (a worker's task);
- ``store``: the results folder, rows kept as they arrive, one Parquet file at the end;
- ``engine``: the missing runs on an embedded local cluster or a running Dask scheduler;
- ``report``: ``report.md`` with distributions, loss-of-control intervals and paired
  differences.

``airship campaign`` (:mod:`gcs_tools.cli.campaign`) puts them together; docs/campaigns.md is
the user's guide.
"""
