"""What every room uses to meet the world outside the process: the filesystem as an
input (``files``), child processes through the board side's (``children``), tasks
in worker processes or on a Dask cluster (``workers``), the signals that stop a run
(``signals``), typed readers of declarative tables (``typed``, ``tomlfile``) and the
versions that make a result what it is (``versions``)."""
