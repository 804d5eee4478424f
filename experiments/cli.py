"""The `optigeo` console script: one subcommand per module, each a thin call into
an importable function.

A command module defines `HELP` (one line), `add_arguments(parser)` and
`run(args) -> int`. Modules import heavy dependencies (torch, mujoco) inside
`run`, so `optigeo --help` stays fast and inference commands never load torch.
The error boundary: expected failures (bad arguments, unreadable or corrupt
files, a full or read-only disk, a user module that raises; ValueError,
FileNotFoundError, PermissionError, OSErrors of those kinds) become one line on
stderr naming the file or argument, and exit code 2. Anything else is a bug and
keeps its traceback.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import os
import sys

# command -> module, or command -> {subcommand -> module}
COMMANDS: dict[str, str | dict[str, str]] = {
    "worlds": "experiments.commands.worlds",
    "render": "experiments.commands.render",
    "demo": "experiments.commands.demo",
    "study": "experiments.commands.study",
    "gen-data": "experiments.commands.gen_data",
    "gen-targeted": "experiments.commands.gen_targeted",
    "bench": {
        "sim": "experiments.bench.sim",
        "model": "experiments.bench.model",
        "pbr": "experiments.bench.pbr",
        "nav": "experiments.bench.nav",
        "env": "experiments.bench.env",
    },
    "calibrate-real": "experiments.commands.calibrate_real",
    "calibrate-sensor": "experiments.commands.calibrate_sensor",
    "calibrate-range": "experiments.commands.calibrate_range",
    "calibrate-pbr": "experiments.commands.calibrate_pbr",
    "train": "experiments.commands.train",
    "export": "experiments.commands.export",
    "eval": "experiments.commands.eval",
    "nav-check": "experiments.commands.nav_check",
    "rehab": "experiments.commands.rehab",
    "pipeline": "experiments.commands.pipeline",
    "rl": "experiments.commands.rl",
    "stress": "experiments.commands.stress",
    "regress": "experiments.commands.regress",
}

USER_ERRORS = (ValueError, FileNotFoundError, FileExistsError, PermissionError, NotADirectoryError,
               IsADirectoryError)
# OSErrors that are the machine's or the user's doing, not a bug: a full or read-only
# disk, a missing or unreadable path. Any other OSError shows its traceback.
EXPECTED_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM, errno.EFBIG,
                             errno.ENAMETOOLONG, errno.ENOENT, errno.ENOTDIR, errno.EISDIR, errno.EEXIST,
                             errno.ELOOP, errno.EIO})


class UsageError(Exception):
    """Raised by a command for bad input that is not a ValueError."""


def _add(subparsers, name: str, module_name: str) -> None:
    module = importlib.import_module(module_name)  # a missing command module is a bug: let it raise
    parser = subparsers.add_parser(name, help=module.HELP, description=module.HELP)
    module.add_arguments(parser)
    parser.set_defaults(_run=module.run)


def _expected(exc: BaseException) -> bool:
    """Whether `exc` is an expected failure (one line, exit 2) rather than a bug (traceback)."""
    if isinstance(exc, (UsageError, *USER_ERRORS)):
        return True
    return isinstance(exc, OSError) and exc.errno in EXPECTED_ERRNOS


def error_line(exc: BaseException) -> str:
    """One line naming the file or argument and the problem."""
    if isinstance(exc, OSError) and exc.strerror:
        name = exc.filename
        text = exc.strerror if name is None or str(name) in exc.strerror else f"{name}: {exc.strerror}"
    else:
        text = str(exc)
    return " ".join(text.split())  # a message that spans lines stays one line


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="optigeo", description="OptiGeo testbed: worlds, sensors, navigation study, training core")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, target in COMMANDS.items():
        if isinstance(target, str):
            _add(sub, name, target)
            continue
        group = sub.add_parser(name, help=f"{name}: " + ", ".join(target))
        group_sub = group.add_subparsers(dest="subcommand", required=True, metavar="WHAT")
        for sub_name, module_name in target.items():
            _add(group_sub, sub_name, module_name)
    return parser


def _name(args: argparse.Namespace) -> str:
    sub = getattr(args, "subcommand", None)
    return f"{args.command} {sub}" if sub else args.command


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except Exception as exc:
        if not _expected(exc):
            raise
        print(f"optigeo {_name(args)}: error: {error_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"optigeo {_name(args)}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
