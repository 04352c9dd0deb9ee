"""``b14d sim --pty``: serve a simulated B14r on a pseudo-terminal (hardware-in-the-loop without hardware).

The first line on stdout is ``pty: /dev/pts/N`` (flushed at once), so a script or test can read the path
and open it like a serial port: ``b14d run --base pty:///dev/pts/N?speed=X`` (use the same ``--speed``).
The simulator then runs until SIGTERM or SIGINT and exits 0. ``--world`` takes a built-in name
(bu-lab, office, corridor) or a world-file path. Fault knobs inject the glitches of a real link; they add
to ``--faults SPEC`` (``drivers.sim.faults`` grammar, e.g. ``corrupt:0.001,split:8``).
Exit status: 0 after a signal, 2 on bad arguments or a world that does not load.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import logging
import signal
import sys

from drivers.clock import ScaledClock
from drivers.errors import DriverError
from drivers.sim.faults import FaultConfig
from drivers.sim.firmware import Firmware, FirmwareConfig
from drivers.sim.pty_server import PtyServer
from drivers.sim.robot import SimRobot
from drivers.sim.world import load_world

_log = logging.getLogger(__name__)


def _link_drop(text: str) -> tuple[float, float]:
    down, sep, up = text.partition(":")
    try:
        interval = (float(down), float(up))
    except ValueError:
        interval = (-1.0, -1.0)
    if not sep or not 0 <= interval[0] < interval[1]:
        raise argparse.ArgumentTypeError(f"link drop must be DOWN:UP simulated seconds with DOWN < UP, got {text!r}")
    return interval


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser("sim", help="serve a simulated B14r on a pseudo-terminal",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--pty", action="store_true", required=True, help="serve on a pseudo-terminal (required)")
    p.add_argument("--world", default="bu-lab", metavar="W", help="built-in world name or TOML path (default bu-lab)")
    p.add_argument("--speed", type=float, default=1.0, metavar="X",
                   help="real-time factor of the simulation (default 1; the host must use the same)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="random seed (default 0)")
    p.add_argument("--dt", type=float, default=0.005, metavar="S", help="simulation step, seconds (default 0.005)")
    p.add_argument("--failsafe", type=float, default=0.5, metavar="S",
                   help="the base stops after S seconds without motion commands (default 0.5)")
    g = p.add_argument_group("fault injection")
    g.add_argument("--faults", default="", metavar="SPEC", help="fault spec, key:value,... (see drivers.sim.faults)")
    g.add_argument("--corrupt", type=float, metavar="P", help="probability an output byte is corrupted")
    g.add_argument("--drop", type=float, metavar="P", help="probability an output byte is lost")
    g.add_argument("--split", type=int, metavar="N", help="write output in random chunks of 1..N bytes")
    g.add_argument("--garbage", type=float, metavar="P", help="probability of a garbage burst before a frame")
    g.add_argument("--glitch", type=float, metavar="P", help="probability of an absurd odometry jump per report")
    g.add_argument("--link-drop", type=_link_drop, action="append", default=[], metavar="DOWN:UP",
                   help="the link is silent from DOWN to UP simulated seconds (repeatable)")
    p.set_defaults(func=run)


def fault_config(args: argparse.Namespace) -> FaultConfig | None:
    """The faults the arguments ask for (None for a perfect link). Raises ConfigError for a bad value."""
    cfg = FaultConfig.from_spec(args.faults)
    knobs = {"corrupt_p": args.corrupt, "drop_p": args.drop, "split_max_bytes": args.split,
             "garbage_p": args.garbage, "odom_glitch_p": args.glitch}
    changes: dict[str, object] = {k: v for k, v in knobs.items() if v is not None}
    if args.link_drop:
        changes["link_drops"] = cfg.link_drops + tuple(args.link_drop)
    cfg = dataclasses.replace(cfg, **changes)  # type: ignore[arg-type]
    return None if cfg == FaultConfig() else cfg


async def _serve(server: PtyServer) -> None:
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    try:
        async with asyncio.TaskGroup() as tg:
            sim = tg.create_task(server.serve(), name="sim.pty")
            await stop.wait()
            sim.cancel()
    finally:
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.remove_signal_handler(sig)


def run(args: argparse.Namespace) -> int:
    try:
        if not args.speed > 0:
            raise DriverError(f"--speed must be > 0, got {args.speed}")
        world = load_world(args.world)
        faults = fault_config(args)
        robot = SimRobot(world, seed=args.seed)
        firmware = Firmware(robot, faults=faults, seed=args.seed, config=FirmwareConfig(failsafe_s=args.failsafe))
        server = PtyServer(firmware, ScaledClock(args.speed), dt_s=args.dt)
        path = server.open()
    except (DriverError, ValueError) as exc:
        print(f"b14d sim: {exc}", file=sys.stderr)
        return 2
    print(f"pty: {path}", flush=True)
    _log.info("world %s, speed %gx, seed %d, faults %s", world.name, args.speed, args.seed, faults)
    try:
        with contextlib.suppress(KeyboardInterrupt):
            asyncio.run(_serve(server))
    finally:
        server.close()
        _log.info("stopped at t=%.1f s simulated (%.2f s skipped in stalls); firmware %s; pty in %d B, out %d B, "
                  "dropped %d B", firmware.time_s, server.slipped_s, firmware.stats, server.bytes_in, server.bytes_out,
                  server.dropped_bytes)
    return 0
