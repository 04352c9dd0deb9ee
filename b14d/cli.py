"""The ``b14d`` console script: a thin dispatcher over ``b14d.commands.*``.

Logging is configured here and only here (library modules use ``logging.getLogger(__name__)``).
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import logging
import sys
from collections.abc import Sequence

from b14d import __version__

# Subcommand modules in help order. Each is ``b14d.commands.<name>`` with ``register(subparsers)``.
COMMANDS: tuple[str, ...] = ("run", "sim", "tap", "collect", "eval", "map", "vsonar", "demo")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="b14d", description="Runtime daemon and tools for RWI B14-class mobile robots."
    )
    parser.add_argument("--version", action="version", version=f"b14d {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv: debug)")
    parser.add_argument("-q", "--quiet", action="store_true", help="only warnings and errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        module_name = f"b14d.commands.{name}"
        if importlib.util.find_spec(module_name) is None:
            continue  # command not built yet
        importlib.import_module(module_name).register(sub)
    return parser


def _setup_logging(verbose: int, quiet: bool) -> None:
    level = logging.WARNING if quiet else (logging.DEBUG if verbose >= 2 else logging.INFO)
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)-7s %(name)s: %(message)s",
                        stream=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    _setup_logging(args.verbose, args.quiet)
    status: int = args.func(args)
    return status


if __name__ == "__main__":
    sys.exit(main())
