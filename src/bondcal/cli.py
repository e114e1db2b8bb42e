"""``bondcal`` command line.

Each sub-command lives in its own module under :mod:`bondcal.commands` and exposes
``register(subparsers)``, which adds its parser and sets ``func`` to a callable
``(args) -> int``. A :class:`bondcal.core.errors.BondcalError` becomes one line on stderr and exit
status 2; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import re
import signal
import sys
import threading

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
    "sensitivity",
    "design",
    "anova",
    "ascent",
    "train",
    "invert",
    "export_design",
    "import_results",
    "advise",
]


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (the usage is in ``--help``), as every other bad input."""

    # argparse reads "-5" and "-0.5" as values but "-1e9" as an option (and then "expected one
    # argument"); negative numbers in scientific notation are common here (a step, an offset)
    # (also a comma-separated list that starts with one: --weights -1,1)
    _NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?(,[^,\s]*)*$")

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = self._NEGATIVE_NUMBER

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


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is, so that it stops as on Ctrl-C (stored results kept)."""


def _terminate(signum, frame):
    raise Terminated()


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _terminate) if main_thread else None
    try:
        return _call(args, sys.argv[1:] if argv is None else list(argv))
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)


def _call(args, argv: list[str]) -> int:
    try:
        return int(args.func(args) or 0)
    except BondcalError as exc:  # one line, even when a file name it quotes holds a line break
        text = str(exc).replace("\r", "\\r").replace("\n", "\\n")
        print(f"bondcal {args.command}: error: {text}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `bondcal design ... | head`: the reader left; say nothing more
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except OSError as exc:
        if exc.errno != errno.ENAMETOOLONG:
            raise
        # a path given on the command line with a name longer than the file system allows: every
        # command's first look at it (is_dir, stat, mkdir) raised this as a traceback
        print(f"bondcal {args.command}: error: {_path_too_long(argv, exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM (a kill, a batch system's time limit)
        how = "terminated (SIGTERM)" if isinstance(exc, Terminated) else "interrupted"
        print(f"bondcal {args.command}: {how}; stored results are kept.", file=sys.stderr)
        return 143 if isinstance(exc, Terminated) else 130


def _path_too_long(argv: list[str], exc: OSError) -> str:
    """The one line for ``ENAMETOOLONG``: the option (when one gave it) and the word of the command
    line that holds the path's longest name, else the path the file system refused."""
    name, option = str(exc.filename or ""), ""
    longest = max(name.split("/"), key=len)
    for i, word in enumerate(argv[1:], start=1):
        flag, _, value = word.partition("=") if word.startswith("--") else ("", "", word)
        if longest and longest in value:
            name, option = value, flag or (argv[i - 1] if argv[i - 1].startswith("-") else "")
            break
    text = (f"{option + ' ' if option else ''}{name!r}: a name in this path is longer than the file system "
            f"allows ({exc.strerror or exc}).")
    return text.replace("\r", "\\r").replace("\n", "\\n")


if __name__ == "__main__":
    sys.exit(main())
