"""``b14d run``: the daemon. Without ``--config`` it runs on the defaults: the in-process simulator in bu-lab.

Exit status: 0 after SIGTERM/SIGINT (motors stopped, files flushed); 2 for a bad configuration (every bad
key named); 1 for a fatal runtime error, e.g. a base URL whose port does not open (never a fall-back to the
simulator). ``--check-config`` validates the configuration (and the base URL's form) without starting
anything, prints a summary and exits 0, or reports the bad keys and exits 2.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import os
import signal
import sys

from b14d.config import Config, ConfigError, load_config
from drivers import errors
from drivers.errors import DriverError

log = logging.getLogger(__name__)


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser("run", help="run the daemon (default: on the in-process simulator)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", metavar="FILE", default=None, help="TOML configuration (default: built-in defaults)")
    p.add_argument("--base", metavar="URL", default=None, help="override [base] url (serial://, pty://, sim://)")
    p.add_argument("--pub", metavar="ENDPOINT", default=None, help="override [zmq] pub (telemetry PUB endpoint)")
    p.add_argument("--rpc", metavar="ENDPOINT", default=None, help="override [zmq] rpc (command endpoint)")
    p.add_argument("--record", metavar="FILE.mcap", default=None,
                   help="override [record] path: record odometry, sonar, IR, visual sonar, virtual ranges, grids and "
                        "status into this MCAP file (turns [mapping] on; b14d map FILE.mcap rebuilds the map)")
    p.add_argument("--foxglove", metavar="PORT", nargs="?", type=int, const=8765, default=None,
                   help="override [record] foxglove_port: serve the live stream to the Foxglove app over its "
                        "WebSocket on [record] foxglove_host (loopback by default), PORT default 8765")
    p.add_argument("--check-config", action="store_true", help="validate the configuration and exit")
    p.set_defaults(func=run)


def _load(args: argparse.Namespace) -> Config:
    overrides = {"base.url": args.base, "zmq.pub": args.pub, "zmq.rpc": args.rpc,
                 "record.path": getattr(args, "record", None), "record.foxglove_port": getattr(args, "foxglove", None),
                 "mapping.enabled": True if getattr(args, "record", None) else None}
    cfg = load_config(args.config, overrides)
    _check_base_url(cfg.base.url)
    return cfg


def _check_base_url(url: str) -> None:
    """The URL's form and scheme (opening it is the daemon's job: --check-config must not touch hardware)."""
    from drivers.transport import SCHEMES, SPY_PREFIX, known_schemes, parse_url, url_speed

    bare = url.removeprefix(SPY_PREFIX)
    try:
        parsed = parse_url(bare)
        url_speed(parsed)
    except DriverError as exc:
        raise ConfigError([("base.url", str(exc))]) from exc
    if parsed.scheme not in SCHEMES:
        raise ConfigError([("base.url", f"unknown scheme {parsed.scheme!r} (known: {', '.join(known_schemes())})")])


def _summary(cfg: Config, source: str | None) -> str:
    camera = cfg.camera.url or "none"
    return "\n".join([
        f"configuration OK ({source or 'built-in defaults'})",
        f"  base.url         = {cfg.base.url}",
        f"  base.model       = {cfg.base.model} (max {cfg.base.max_v_mps} m/s, {cfg.base.max_w_radps} rad/s)",
        f"  zmq.pub          = {cfg.zmq.pub}",
        f"  zmq.rpc          = {cfg.zmq.rpc}",
        f"  camera.url       = {camera}",
        f"  behavior.initial = {cfg.behavior.initial}",
    ])


def run(args: argparse.Namespace) -> int:
    try:
        cfg = _load(args)
    except ConfigError as exc:
        print(f"b14d run: bad configuration:\n{_indent(str(exc))}", file=sys.stderr)
        return 2
    if args.check_config:
        print(_summary(cfg, args.config))
        return 0
    try:
        asyncio.run(_serve(cfg))
    except (DriverError, BaseExceptionGroup) as exc:
        leaves = _leaves(exc)
        if not all(isinstance(leaf, DriverError) for leaf in leaves):
            raise  # a bug: let the traceback show
        for leaf in leaves:
            if isinstance(leaf, errors.ConfigError):
                print(f"b14d run: bad configuration:\n{_indent(str(leaf))}", file=sys.stderr)
                return 2
        for leaf in leaves:
            print(f"b14d run: fatal: {type(leaf).__name__}: {leaf}", file=sys.stderr)
        return 1
    return 0


async def _serve(cfg: Config) -> None:
    from b14d.collection import install as install_collection
    from b14d.config import wander_params
    from b14d.dataset import DatasetWriter
    from b14d.mapper import install_mapper
    from b14d.notify import Notifier
    from b14d.runtime import Daemon
    from b14d.session import session_from_config

    # The environment is read here, at start-up, and handed down (no module reads it on its own).
    daemon = Daemon(cfg, notifier=Notifier.from_env(os.environ))
    session = session_from_config(cfg)  # [record]: MCAP file and/or Foxglove WebSocket (raises ConfigError)
    # [collect]: the wander_collect behaviour is always selectable; its runs go to the dataset when one is set.
    writer = DatasetWriter(cfg.collect.dataset) if cfg.collect.dataset else None
    try:
        install_collection(daemon, writer, wander_params(cfg.wander))
        if session is not None:
            session.attach(daemon)  # before the mapper, so it records every value the mapper integrates
        install_mapper(daemon, cfg, record=session.record if session is not None else None)
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.add_signal_handler(sig, daemon.request_stop)
        try:
            await daemon.run()
        finally:
            for sig in (signal.SIGTERM, signal.SIGINT):
                loop.remove_signal_handler(sig)
    finally:
        if session is not None:
            session.close()
        if writer is not None:
            writer.close()


def _leaves(exc: BaseException) -> list[BaseException]:
    if isinstance(exc, BaseExceptionGroup):
        return [leaf for sub in exc.exceptions for leaf in _leaves(sub)]
    return [exc]


def _indent(text: str) -> str:
    return "\n".join(f"  {line}" for line in text.splitlines())
