"""One module per ``b14d`` subcommand. Each exposes ``register(subparsers)`` which adds its parser and
sets ``func`` (``(argparse.Namespace) -> int``, the exit status)."""
