"""``check``: will these ONNX files parse on a target's runtime? One line per problem."""

from __future__ import annotations

from ..errors import UserError, first_line
from ..exporters.check import check_model, summary
from ..targets import load_target
from ..util.files import read_input
from .arguments import given_path


def register(commands) -> None:
    check = commands.add_parser(
        "check", help="will these ONNX files parse on a target's runtime? one line per problem, exit 1 if any"
    )
    check.add_argument("--target", required=True, help="a shipped target's name or a target .toml path")
    check.add_argument("files", nargs="+", type=given_path, metavar="FILE.onnx")
    check.set_defaults(run=run)


def run(args) -> int:
    import onnx  # kept off a board install, which has ONNX Runtime but not onnx
    from google.protobuf.message import DecodeError

    target = load_target(args.target)
    models = {}
    for path in args.files:  # every file is read before any is reported on
        data = read_input(path, "ONNX file")  # a FIFO or device refused, not read for ever
        try:
            # As protobuf whatever the name: onnx.load reads a .json or .txt one as protobuf's
            # JSON or text format, which no board runtime reads.
            models[path] = onnx.load_model_from_string(data, format="protobuf")
        except (DecodeError, ValueError, RuntimeError) as exc:
            raise UserError(f"{path} is not an ONNX file ({first_line(exc)}): give a .onnx model") from exc
    failed = False
    for path, model in models.items():
        problems = check_model(model, target, path)
        for problem in problems:
            print(f"{path}: {problem}")
        if not problems:
            print(f"{path}: {summary(model, target)}")
        failed = failed or bool(problems)
    return 1 if failed else 0
