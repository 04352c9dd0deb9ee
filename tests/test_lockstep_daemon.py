"""The whole daemon (default telemetry rates) under the lock-step clock: simulated time jumps ahead whenever
every task waits, and no task (the rate-limited publisher included) spins or blocks it."""

from __future__ import annotations

import asyncio
from pathlib import Path

from b14d.config import parse_config
from b14d.runtime import Daemon
from drivers.sim import lockstep


def test_daemon_runs_lock_step_with_default_rates(tmp_path: Path) -> None:
    async def main() -> tuple[float, dict[str, object]]:
        cfg = parse_config({"base": {"url": "sim://bu-lab?speed=max"},
                            "zmq": {"pub": f"ipc://{tmp_path}/pub", "rpc": f"ipc://{tmp_path}/rpc"}})
        daemon = Daemon(cfg)

        async def stop_later() -> None:
            await daemon.clock.sleep(20.0)
            daemon.request_stop()

        stopper = asyncio.ensure_future(stop_later())
        await daemon.run()
        await stopper
        return daemon.clock.now_s(), daemon.status()

    sim_s, status = lockstep.run(main())
    assert sim_s >= 20.0
    assert int(status["frames_ok"]) > 100  # type: ignore[call-overload]
