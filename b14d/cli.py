"""The ``b14d`` console script: a thin dispatcher over ``b14d.commands.*``.

Logging is configured here and only here (library modules use ``logging.getLogger(__name__)``).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

from b14d import __version__

# Subcommand modules in help order. Each is ``b14d.commands.<name>`` with ``register(subparsers)``.
COMMANDS: tuple[str, ...] = ("run", "sim", "tap", "collect", "eval", "map", "vsonar", "demo")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The argument parser; ``only`` registers just that subcommand (so ``b14d run`` does not import the
    simulator's numba kernels or OpenCV just to build ``b14d sim``'s and ``b14d vsonar``'s parsers)."""
    parser = argparse.ArgumentParser(
        prog="b14d", description="Runtime daemon and tools for RWI B14-class mobile robots."
    )
    parser.add_argument("--version", action="version", version=f"b14d {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv: debug)")
    parser.add_argument("-q", "--quiet", action="store_true", help="only warnings and errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS if only is None else (only,):
        importlib.import_module(f"b14d.commands.{name}").register(sub)
    return parser


def _setup_logging(verbose: int, quiet: bool) -> None:
    level = logging.WARNING if quiet else (logging.DEBUG if verbose >= 2 else logging.INFO)
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)-7s %(name)s: %(message)s",
                        stream=sys.stderr)


def _chosen_command(argv: Sequence[str]) -> str | None:
    """The subcommand named in ``argv`` (the first argument that is not a global option), if known."""
    for arg in argv:
        if arg.startswith("-"):
            continue
        return arg if arg in COMMANDS else None
    return None


def main(argv: Sequence[str] | None = None) -> int:
    args_list = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(_chosen_command(args_list))
    args = parser.parse_args(args_list)
    _setup_logging(args.verbose, args.quiet)
    status: int = args.func(args)
    return status


if __name__ == "__main__":
    sys.exit(main())
