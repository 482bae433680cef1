"""Profiling: the SingleStream timing loop and its settings (``timing``), its inputs
(``inputs``), the runners that time a runtime in this process or a child
(``runners``), host metadata (``host``), one profile's windows and figures
(``session``), profile files read and written (``store``), and profiles measured on
boards over SSH (``remote``)."""
