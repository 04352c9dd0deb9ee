"""Fault injection for the simulated rFLEX link: the glitches real B14r/B21r bases show (``../shared/specs/rflex.md``,
"Glitches seen on real robots"), as knobs.

:class:`FaultConfig` is the frozen, validated setting; :class:`FaultInjector` holds the random state and
applies it. The firmware emulation (:mod:`drivers.sim.firmware`) calls the injector on every frame it
sends and every byte it receives; the transports call :meth:`FaultInjector.split` to deliver output in
random chunks. All times are simulated seconds.

Spec grammar (``sim://bu-lab?faults=...``, ``b14d sim --faults ...``): comma-separated ``key:value``::

    corrupt:P      probability that an output byte is replaced by another value
    drop:P         probability that an output byte is lost
    split:N        deliver output in random chunks of 1..N bytes (0 = off)
    garbage:P      probability of a burst of random bytes before an output frame
    garbage_max:N  longest garbage burst (bytes, default 16)
    glitch:P       probability that a motor report carries an absurd position (odometry glitch)
    volt0:P        probability that a SYS_STATUS reply says voltage_raw 0 (a known glitch)
    irbyte:P       probability of a stray extra byte in an IR report (Magellan)
    sonar_empty:P  probability that a sonar report carries no readings (LEN 8)
    in_corrupt:P   probability that an input (host -> base) byte is corrupted
    in_drop:P      probability that an input byte is lost
    link:A-B       the link is down from A to B simulated seconds (repeat with '+': link:5-6+20-22)
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, fields

from drivers.errors import ConfigError

# How many bytes a random odometry glitch moves a counter: absurd (kilometres), as on real robots.
_GLITCH_MIN_COUNTS = 1 << 24
_GLITCH_MAX_COUNTS = 1 << 30

_SPEC_KEYS: dict[str, str] = {
    "corrupt": "corrupt_p",
    "drop": "drop_p",
    "split": "split_max_bytes",
    "garbage": "garbage_p",
    "garbage_max": "garbage_max_bytes",
    "glitch": "odom_glitch_p",
    "volt0": "voltage_glitch_p",
    "irbyte": "ir_extra_byte_p",
    "sonar_empty": "sonar_empty_p",
    "in_corrupt": "input_corrupt_p",
    "in_drop": "input_drop_p",
    "link": "link_drops",
}


@dataclass(frozen=True, slots=True)
class FaultConfig:
    """What goes wrong on the simulated link. The default is a perfect link.

    Probabilities are per byte (``corrupt_p``, ``drop_p``, ``input_*``), per frame (``garbage_p``), or per
    message of the kind named. ``link_drops`` are ``(down_s, up_s)`` intervals of simulated time during
    which the link is silent in both directions (a pulled cable); the in-process transport additionally
    raises :class:`drivers.errors.LinkLostError` then, like an unplugged USB adapter.

    Raises :class:`ConfigError` naming the field when a value is out of range.
    """

    corrupt_p: float = 0.0
    drop_p: float = 0.0
    split_max_bytes: int = 0
    garbage_p: float = 0.0
    garbage_max_bytes: int = 16
    odom_glitch_p: float = 0.0
    voltage_glitch_p: float = 0.0
    ir_extra_byte_p: float = 0.0
    sonar_empty_p: float = 0.0
    input_corrupt_p: float = 0.0
    input_drop_p: float = 0.0
    link_drops: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name.endswith("_p"):
                value = getattr(self, f.name)
                if not 0.0 <= value <= 1.0:
                    raise ConfigError(f"fault {f.name} must be a probability in [0, 1], got {value!r}")
        if self.split_max_bytes < 0:
            raise ConfigError(f"fault split_max_bytes must be >= 0, got {self.split_max_bytes}")
        if self.garbage_max_bytes < 1:
            raise ConfigError(f"fault garbage_max_bytes must be >= 1, got {self.garbage_max_bytes}")
        for down_s, up_s in self.link_drops:
            if not 0.0 <= down_s < up_s:
                raise ConfigError(f"fault link_drops interval ({down_s}, {up_s}) must satisfy 0 <= down < up")

    @property
    def any_output_byte_faults(self) -> bool:
        """True when output frames need per-byte mangling."""
        return self.corrupt_p > 0 or self.drop_p > 0 or self.garbage_p > 0

    @classmethod
    def from_spec(cls, spec: str) -> FaultConfig:
        """Parse the ``key:value,...`` grammar in the module docstring ('' = no faults)."""
        kwargs: dict[str, object] = {}
        for item in filter(None, (s.strip() for s in spec.split(","))):
            key, sep, value = item.partition(":")
            if not sep or key not in _SPEC_KEYS:
                raise ConfigError(f"fault spec item {item!r}: expected key:value with key one of {sorted(_SPEC_KEYS)}")
            name = _SPEC_KEYS[key]
            try:
                if name == "link_drops":
                    kwargs[name] = tuple(_parse_interval(part) for part in value.split("+"))
                elif name.endswith("_bytes"):
                    kwargs[name] = int(value)
                else:
                    kwargs[name] = float(value)
            except ValueError as exc:
                raise ConfigError(f"fault spec item {item!r}: bad value ({exc})") from exc
        return cls(**kwargs)  # type: ignore[arg-type]


def _parse_interval(text: str) -> tuple[float, float]:
    down, sep, up = text.partition("-")
    if not sep:
        raise ValueError(f"link drop {text!r} must be DOWN-UP in seconds")
    return float(down), float(up)


class FaultInjector:
    """Applies a :class:`FaultConfig` with its own random generator (deterministic for a seed).

    Per-byte faults use geometric gaps between events, so a perfect stretch costs one comparison per
    frame rather than one random draw per byte.
    """

    def __init__(self, config: FaultConfig, *, seed: int = 0) -> None:
        self.config = config
        self._rng = random.Random(seed)
        self._corrupt_gap = self._gap(config.corrupt_p)
        self._drop_gap = self._gap(config.drop_p)
        self._in_corrupt_gap = self._gap(config.input_corrupt_p)
        self._in_drop_gap = self._gap(config.input_drop_p)
        self.counts: dict[str, int] = {
            "corrupted": 0, "dropped": 0, "garbage_bursts": 0, "in_corrupted": 0, "in_dropped": 0,
        }

    def _gap(self, p: float) -> float:
        """Bytes until the next event of probability ``p`` per byte (inf when p is 0)."""
        if p <= 0.0:
            return math.inf
        if p >= 1.0:
            return 0.0
        return math.floor(math.log(1.0 - self._rng.random()) / math.log(1.0 - p))

    def chance(self, p: float) -> bool:
        """One Bernoulli draw (False without a draw when ``p`` is 0)."""
        return p > 0.0 and self._rng.random() < p

    def link_up(self, t_s: float) -> bool:
        """Whether the link carries bytes at simulated time ``t_s``."""
        return not any(down <= t_s < up for down, up in self.config.link_drops)

    def odometry_glitch(self) -> int:
        """A counter offset for this motor report: 0 normally, an absurd jump with ``odom_glitch_p``."""
        if not self.chance(self.config.odom_glitch_p):
            return 0
        jump = self._rng.randint(_GLITCH_MIN_COUNTS, _GLITCH_MAX_COUNTS)
        return jump if self._rng.random() < 0.5 else -jump

    def random_bytes(self, n: int) -> bytes:
        return self._rng.randbytes(n)

    def mangle_output(self, frame_bytes: bytes) -> bytes:
        """One output frame as it reaches the host: maybe garbage before it, bytes corrupted or lost."""
        cfg = self.config
        out = frame_bytes
        if cfg.corrupt_p > 0 or cfg.drop_p > 0:
            out, self._corrupt_gap, self._drop_gap, nc, nd = self._mangle(
                out, self._corrupt_gap, self._drop_gap, cfg.corrupt_p, cfg.drop_p
            )
            self.counts["corrupted"] += nc
            self.counts["dropped"] += nd
        if self.chance(cfg.garbage_p):
            self.counts["garbage_bursts"] += 1
            out = self._rng.randbytes(self._rng.randint(1, cfg.garbage_max_bytes)) + out
        return out

    def mangle_input(self, data: bytes) -> bytes:
        """Host bytes as they reach the firmware: maybe corrupted or lost."""
        cfg = self.config
        if cfg.input_corrupt_p <= 0 and cfg.input_drop_p <= 0:
            return data
        out, self._in_corrupt_gap, self._in_drop_gap, nc, nd = self._mangle(
            data, self._in_corrupt_gap, self._in_drop_gap, cfg.input_corrupt_p, cfg.input_drop_p
        )
        self.counts["in_corrupted"] += nc
        self.counts["in_dropped"] += nd
        return out

    def _mangle(
        self, data: bytes, corrupt_gap: float, drop_gap: float, corrupt_p: float, drop_p: float
    ) -> tuple[bytes, float, float, int, int]:
        n = len(data)
        if corrupt_gap >= n and drop_gap >= n:
            return data, corrupt_gap - n, drop_gap - n, 0, 0
        buf = bytearray(data)
        n_corrupt = 0
        pos = corrupt_gap
        while pos < n:
            k = int(pos)
            buf[k] ^= self._rng.randint(1, 255)  # a different value, never the same byte
            n_corrupt += 1
            pos += 1 + self._gap(corrupt_p)
        corrupt_gap = pos - n
        drops: list[int] = []
        pos = drop_gap
        while pos < n:
            drops.append(int(pos))
            pos += 1 + self._gap(drop_p)
        drop_gap = pos - n
        for k in reversed(drops):
            del buf[k]
        return bytes(buf), corrupt_gap, drop_gap, n_corrupt, len(drops)

    def split(self, data: bytes) -> list[bytes]:
        """``data`` cut into the chunks the host's reads will return (one chunk when splitting is off)."""
        m = self.config.split_max_bytes
        if m <= 0 or len(data) <= 1:
            return [data] if data else []
        chunks: list[bytes] = []
        i = 0
        n = len(data)
        while i < n:
            k = self._rng.randint(1, m)
            chunks.append(data[i : i + k])
            i += k
        return chunks
