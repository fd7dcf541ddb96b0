"""The ``vhand`` command line.

Each sub-command lives in its own module under :mod:`vhand_live.commands` and exposes
``register(subparsers)``; modules are discovered, so adding a command touches no other file.
Command modules keep heavy imports (OpenGL, numba kernels, ZeroMQ) inside their handlers so that
``vhand --help`` and unrelated commands start fast.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import pkgutil
import sys
from collections.abc import Sequence

from vhand_live import __version__
from vhand_live.errors import VHandError

log = logging.getLogger("vhand_live")


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser with every discovered sub-command."""
    import vhand_live.commands as commands_pkg

    parser = argparse.ArgumentParser(
        prog="vhand",
        description="vhand-live: a live, constrained human hand digital twin.",
    )
    parser.add_argument("--version", action="version", version=f"vhand-live {__version__}")
    parser.add_argument(
        "-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)"
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(commands_pkg.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"{commands_pkg.__name__}.{info.name}")
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``vhand`` console script; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except VHandError as exc:
        print(f"vhand {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # the reader went away (e.g. `vhand gestures list | head`): stop quietly, as cat does
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
