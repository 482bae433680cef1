"""The ``sg2vec-edge`` command line, the only place that prints or exits: one module
per command group (``export``; ``profile``: profile, table, plot, energy; ``check``;
``data``: simulate, extract, convert; ``train``: train, evaluate), each with
``register(commands)``, which adds its commands, and ``run(args)``; ``arguments``
holds what they share."""

from __future__ import annotations

import sys

from .. import __version__
from ..errors import UserError, one_line
from ..util.signals import Stopped, stopped_as_ctrl_c
from . import check, data, export, profile, train
from .arguments import PROG, Parser

# In the order --help lists the commands.
GROUPS = (export, profile, check, data, train)
# What export and the torch runtimes need beyond a board install (ONNX Runtime, NumPy, psutil).
WORKSTATION_MODULES = ("torch", "onnx", "onnxscript")
# What the extras add (simulate, extract, train and evaluate; plot and profile --plot).
EXTRAS = {
    **dict.fromkeys(("highway_env", "gymnasium", "sklearn", "cv2", "tqdm"), "train"),
    "matplotlib": "plot",
    "distributed": "cluster",
}


def build_parser() -> Parser:
    parser = Parser(prog=PROG, description="Export sg2vec and DPM for edge boards, and profile them.")
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for group in GROUPS:
        group.register(commands)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        with stopped_as_ctrl_c():
            return args.run(args)
    except UserError as exc:
        print(f"{PROG}: error: {one_line(str(exc))}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as exc:
        if exc.name in EXTRAS:
            print(
                f"{PROG}: error: {args.command} needs {exc.name}, which this install lacks: "
                f"pip install 'sg2vec-edge[{EXTRAS[exc.name]}]'",
                file=sys.stderr,
            )
            return 2
        if exc.name not in WORKSTATION_MODULES:
            raise
        print(
            f"{PROG}: error: {args.command} needs {exc.name}, which this install lacks (a board install has only "
            f"ONNX Runtime): export on the workstation, or profile with --runtime onnxruntime",
            file=sys.stderr,
        )
        return 2
    except Stopped as exc:
        print(f"{PROG}: stopped by {exc}; nothing half-written was left behind", file=sys.stderr)
        return 128 + exc.number
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; nothing half-written was left behind", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
