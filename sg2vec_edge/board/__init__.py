"""The board side of ``profile --remote``: the code that runs on a board, where
sg2vec-edge is not installed, copied there as these files are; the workstation imports
the same modules, so that what executes is written once.

- ``children``: a child run to its end with a time limit, a child whose lines are
  stamped as printed, each ended with its process group.
- ``poller``: a reading taken every few milliseconds on a thread.
- ``facts``: what a profile's ``host`` says of a machine.
- ``sampling``: a meter sampled as it declares itself (a command, files polled),
  started, its first line awaited, stopped past the windows.
- ``supervisor``: the board's jobs (a profile's windows, a meter's probe, a command,
  the facts), read as a JSON line on standard input.
- ``runner``: the ONNX Runtime runner, the C++ harness's protocol in Python.
- ``build-harness.sh``: the C++ harness built on the board.

``runner`` needs Python 3.6 with NumPy and ONNX Runtime (JetPack 4's); the rest needs
Python 3.5's standard library only (a DRIVE PX 2's): no f-strings or annotations, no
import of sg2vec-edge's other rooms (a test holds both to that).
"""

import os

FOLDER = os.path.dirname(os.path.abspath(__file__))  # this package's files, which a board's board/ holds
# What a board's folder holds of this package, under board/.
SUPERVISOR = ("__init__.py", "children.py", "poller.py", "facts.py", "sampling.py", "supervisor.py")
RUNNER = "runner.py"
HARNESS_BUILD = "build-harness.sh"
