"""Small helpers every room uses: the filesystem as an input (``files``), typed readers
of declarative tables (``typed``, ``tomlfile``) and the versions that make a result
what it is (``versions``)."""
