"""Profiling: the SingleStream timing loop and its settings (``timing``), its inputs
(``inputs``), the runners that time a runtime in this process or a child
(``runners``), host metadata (``host``), one profile's windows and figures
(``session``), the profile and its files read and written (``store``), what a profile
file must hold to be read (``validation``), and profiles measured on boards over SSH
(``remote``)."""
