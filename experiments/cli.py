"""The `optigeo` console script: one subcommand per module, each a thin call into
an importable function.

A command module defines `HELP` (one line), `add_arguments(parser)` and
`run(args) -> int`. Modules import heavy dependencies (torch, mujoco) inside
`run`, so `optigeo --help` stays fast and inference commands never load torch.
User errors (ValueError, FileNotFoundError, PermissionError, ...) become one
line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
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
    },
    "calibrate-real": "experiments.commands.calibrate_real",
    "calibrate-sensor": "experiments.commands.calibrate_sensor",
    "calibrate-range": "experiments.commands.calibrate_range",
    "calibrate-pbr": "experiments.commands.calibrate_pbr",
    "train": "experiments.commands.train",
    "export": "experiments.commands.export",
    "eval": "experiments.commands.eval",
    "rehab": "experiments.commands.rehab",
}

USER_ERRORS = (ValueError, FileNotFoundError, FileExistsError, PermissionError,
               NotADirectoryError, IsADirectoryError, KeyError)


class UsageError(Exception):
    """Raised by a command for bad input that is not a ValueError."""


def _add(subparsers, name: str, module_name: str) -> None:
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name != module_name:
            raise
        return  # command not built yet
    parser = subparsers.add_parser(name, help=module.HELP, description=module.HELP)
    module.add_arguments(parser)
    parser.set_defaults(_run=module.run)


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


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except (UsageError, *USER_ERRORS) as exc:
        message = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"optigeo {args.command}: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"optigeo {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
