"""Profiles measured on a board from the workstation (``profile --remote DEST``).

The board needs no sg2vec-edge: the package's board side (``sg2vec_edge/board/``,
copied there) has a supervisor (Python 3.5's standard library) that runs each model's
windows there, the board's meter sampling on the board's monotonic clock as the
runtime runs; the runtime is the board's own (a small ONNX Runtime runner,
``board/runner.py``, for Python 3.6+ with NumPy and ONNX Runtime; the C++ harness
built there; its trtexec). The raw data comes back, and the workstation computes
statistics, power and energy with the code of a local run, into the same profile,
with a ``remote`` block saying how it got there.

By job: the system's OpenSSH client (``ssh``); one board's jobs, commands and copies
(``transport``); reaching a board and reading what it is (``connect``); one model
measured there (``measure``); every board of a run at once (``fleet``).
"""
