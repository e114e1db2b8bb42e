"""``bondcal`` command line.

Each sub-command lives in its own module under :mod:`bondcal.commands` and exposes
``register(subparsers)``, which adds its parser and sets ``func`` to a callable
``(args) -> int``. A :class:`bondcal.core.errors.BondcalError` becomes one line on stderr and exit
status 2; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from . import __version__
from .core.errors import BondcalError

#: Sub-command modules, in the order ``bondcal --help`` lists them.
COMMAND_MODULES = [
    "init",
    "run",
    "status",
    "export",
    "report",
    "simulate",
    "warmup",
    "packing",
    "target",
    "design",
    "anova",
    "ascent",
    "train",
    "invert",
    "export_design",
    "import_results",
]


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (the usage is in ``--help``), as every other bad input."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`).\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="bondcal",
        description="Calibrate DEM bonded-particle model parameters against compression tests.",
    )
    parser.add_argument("--version", action="version", version=f"bondcal {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        modname = f"{__package__}.commands.{name}"
        try:
            module = importlib.import_module(modname)
        except ModuleNotFoundError as exc:
            if exc.name == modname:
                continue  # command not built yet
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except BondcalError as exc:
        print(f"bondcal {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `bondcal design ... | head`: the reader left; say nothing more
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except KeyboardInterrupt:
        print(f"bondcal {args.command}: interrupted; stored results are kept.", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
