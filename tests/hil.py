"""The hardware-in-the-loop harness: a simulated B14r on a pseudo-terminal in a subprocess.

Reusable by any test (the runtime's too)::

    from hil import sim_pty            # tests/ is on sys.path under pytest

    with sim_pty(speed=20, seed=1) as sim:
        port = serial.Serial(sim.path, 115200, timeout=0.05)   # or BaseDriver(sim.url, ScaledClock(20))
        ...
    # leaving the block sends SIGTERM and checks the simulator exited 0 (AssertionError with its stderr if not)

It starts ``sys.executable -m b14d.cli sim --pty ...`` (the real command-line entry point), waits for the
``pty: /dev/pts/N`` line (the command's first stdout line), and yields a :class:`SimPty` with the path and
the matching ``pty://`` URL.
"""

from __future__ import annotations

import os
import selectors
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent
START_TIMEOUT_S = 60.0  # importing numpy/numba on a loaded CI machine can take a while
STOP_TIMEOUT_S = 15.0


@dataclass(frozen=True)
class SimPty:
    """A running ``b14d sim --pty``: ``path`` is the device, ``url`` the host's ``pty://`` URL (with the speed)."""

    path: str
    url: str
    speed: float
    process: subprocess.Popen[bytes]


@contextmanager
def sim_pty(*extra_args: str, world: str = "bu-lab", speed: float = 10.0, seed: int = 0) -> Iterator[SimPty]:
    """Run the simulator on a pty for the duration of the ``with`` block (see the module docstring).

    ``extra_args`` go to ``b14d sim`` as they are (e.g. ``"--corrupt", "0.001"``). Raises RuntimeError if the
    simulator does not print its pty line within ``START_TIMEOUT_S``, AssertionError if it does not exit 0
    on SIGTERM.
    """
    cmd = [sys.executable, "-m", "b14d.cli", "sim", "--pty", "--world", world, "--speed", str(speed),
           "--seed", str(seed), *extra_args]
    with tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, stdin=subprocess.DEVNULL, cwd=REPO_ROOT)
        try:
            assert proc.stdout is not None
            line = _read_line(proc, proc.stdout.fileno(), START_TIMEOUT_S)
            if not line.startswith("pty: "):
                raise RuntimeError(f"b14d sim printed {line!r} first, expected 'pty: /dev/pts/N'; {_stderr(err)}")
            path = line.removeprefix("pty: ").strip()
            try:
                yield SimPty(path=path, url=f"pty://{path}?speed={speed:g}", speed=speed, process=proc)
            except BaseException as exc:
                # The simulator's log (its firmware stats at exit) explains most failures: attach it.
                _stop(proc)
                exc.add_note(f"b14d sim {_stderr(err)}")
                raise
        finally:
            status = _stop(proc)
            if proc.stdout is not None:
                proc.stdout.close()
        if status != 0:
            raise AssertionError(f"b14d sim exited {status} after SIGTERM, expected 0; {_stderr(err)}")


def _read_line(proc: subprocess.Popen[bytes], fd: int, timeout_s: float) -> str:
    """The first line of the child's stdout, without blocking past ``timeout_s``."""
    buf = b""
    deadline = time.monotonic() + timeout_s
    with selectors.DefaultSelector() as sel:
        sel.register(fd, selectors.EVENT_READ)
        while b"\n" not in buf:
            left = deadline - time.monotonic()
            if left <= 0:
                raise RuntimeError(f"b14d sim printed no pty line within {timeout_s} s")
            if sel.select(left):
                chunk = os.read(fd, 4096)
                if not chunk:
                    raise RuntimeError(f"b14d sim exited (status {proc.wait()}) before printing its pty line")
                buf += chunk
    return buf.split(b"\n", 1)[0].decode()


def _stop(proc: subprocess.Popen[bytes]) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            return proc.wait(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            return -9
    return proc.returncode


def _stderr(err: object) -> str:
    assert hasattr(err, "seek") and hasattr(err, "read")
    err.seek(0)
    text = err.read().decode(errors="replace").strip()
    return f"stderr:\n{text}" if text else "no stderr"
