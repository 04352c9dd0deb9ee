"""Typed daemon configuration: frozen dataclasses loaded from TOML (``tomllib``) and validated once.

The file has one table per section (``[base]``, ``[zmq]``, ``[camera]``, ``[behavior]``, ``[record]``,
``[mapping]``, ``[fusion]``, ``[collect]``); each section is one frozen dataclass below, and :class:`Config` holds them.
``[vsonar]`` is a flat table whose keys belong to ``drivers.vsonar`` (validated by its
``params_from_mapping``, still here and still once); likewise ``[wander]`` belongs to
``behaviors.wander_collect`` (:func:`wander_params`).
A missing key takes its default, so an empty file (or no file) is the default daemon: the in-process
simulator in ``bu-lab``.

Validation happens in exactly one place, :func:`parse_config` (on the typed-settings mechanism of
:mod:`b14d.settings`), and collects every problem into one
:class:`ConfigError` whose message names each bad key by its dotted path (``zmq.pub``) and says what was
wrong. Unknown keys and unknown sections are errors (a typo must not silently fall back to a default).
Command-line overrides (``--base``, ``--pub``, ``--rpc``) are applied to the raw table *before*
validation, so they are checked exactly like file values.

Extending: a later issue adds a field to its section's dataclass (with :func:`b14d.settings.setting`
metadata: a doc string, bounds, an optional check), or adds a new section dataclass and one field on
:class:`Config`; :mod:`b14d.settings` lists the supported field types.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
import typing
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from b14d import settings
from b14d.settings import raw_table, setting
from drivers import errors

if typing.TYPE_CHECKING:
    from drivers.base import BaseConfig

__all__ = [
    "BaseSection",
    "BehaviorSection",
    "CameraSection",
    "Config",
    "ConfigError",
    "FusionSection",
    "MappingSection",
    "ModelOverrides",
    "RecordSection",
    "ZmqSection",
    "apply_overrides",
    "config_to_dict",
    "iter_settings",
    "load_config",
    "parse_config",
]

class ConfigError(errors.ConfigError):
    """One or more bad settings.

    ``problems`` lists ``(key_path, reason)`` pairs, e.g. ``("zmq.pub", "must be a ZeroMQ endpoint ...")``;
    ``source`` is the file they came from (``None`` for in-memory tables). ``str()`` names every one.
    """

    def __init__(self, problems: list[tuple[str, str]], source: str | None = None) -> None:
        self.problems = list(problems)
        self.source = source
        where = f"{source}: " if source else ""
        lines = [f"{where}{key}: {reason}" for key, reason in self.problems]
        super().__init__("\n".join(lines) if lines else f"{where}invalid configuration")

    @property
    def key(self) -> str:
        """The dotted path of the first bad key."""
        return self.problems[0][0] if self.problems else ""


# ZeroMQ endpoints the daemon binds: tcp://HOST:PORT (PORT may be 0 or *: any free port), ipc://PATH, inproc://NAME.
_ENDPOINT_RE = re.compile(r"^(tcp://[^\s:]+:(\d{1,5}|\*)|ipc://\S+|inproc://\S+)$")
_URL_RE = re.compile(r"^[a-z][a-z0-9+.-]*://\S*$")
_NAME_RE = r"^[a-z][a-z0-9_]*$"


def _check_endpoint(value: str) -> str | None:
    m = _ENDPOINT_RE.match(value)
    if not m:
        return (f"must be a ZeroMQ endpoint like tcp://127.0.0.1:5555, ipc:///run/b14d/pub or inproc://name, "
                f"got {value!r}")
    port = m.group(2)
    if port and port != "*" and int(port) > 65535:
        return f"TCP port must be 0..65535, got {port}"
    return None


# --------------------------------------------------------------------------------------------- sections


@dataclass(frozen=True)
class ModelOverrides:
    """``[base.constants]``: per-robot calibration overriding the ``base.model`` preset (unset = preset)."""

    trans_counts_per_m: float | None = setting(None, "translation encoder counts per metre", gt=0)
    rot_counts_per_rad: float | None = setting(None, "rotation encoder counts per radian", gt=0)
    sonar_counts_per_m: float | None = setting(None, "raw sonar counts per metre", gt=0)
    voltage_offset_v: float | None = setting(None, "added to SYS_STATUS raw/100 to get volts")
    trans_torque: int | None = setting(None, "translation axis torque limit (counts)", ge=0)
    rot_torque: int | None = setting(None, "rotation axis torque limit (counts)", ge=0)
    sonar_no_echo_raw: tuple[int, ...] | None = setting(None, "raw sonar values meaning no echo", ge=0)


@dataclass(frozen=True)
class BaseSection:
    """``[base]``: the rFLEX base and its driver (mapped into ``drivers.base.BaseConfig``)."""

    url: str = setting(
        "sim://bu-lab?speed=1",
        "device URL: serial:///dev/ttyUSB0?baud=115200, pty:///dev/pts/N, sim://WORLD?speed=X (simulator)",
        pattern=_URL_RE.pattern,
    )
    model: str = setting("B14r", "model preset for the constants below", choices=("B14r", "B21r"))
    sonar_banks: tuple[int, ...] = setting((8, 8), "sonars per bank; ids bank*16+i map to a contiguous ring", ge=0)
    ir_banks: tuple[int, ...] = setting((8, 8), "IR sensors per bank (IR_REPORT blocks) in ring order", ge=0)
    max_v_mps: float = setting(0.5, "translation speed limit; commands are clamped to +-this", gt=0, le=5.0)
    max_w_radps: float = setting(1.0, "rotation speed limit; commands are clamped to +-this", gt=0, le=10.0)
    accel_mps2: float = setting(0.5, "translation acceleration sent with axis commands", gt=0)
    accel_radps2: float = setting(1.5, "rotation acceleration sent with axis commands", gt=0)
    command_period_s: float = setting(0.1, "axis commands are resent this often (zeros included)", gt=0, le=1.0)
    command_timeout_s: float = setting(1.0, "host-side watchdog: stop when no command arrives for this long", gt=0)
    write_gap_s: float = setting(0.01, "quiet time between frames written to the base", ge=0, le=1.0)
    stuff_host_frames: bool = setting(True, "byte-stuff frames sent to the base")
    odom_glitch_m: float = setting(1.0, "odometry steps larger than this per report are discarded", gt=0)
    odom_glitch_rad: float = setting(math.pi / 2, "rotation steps larger than this per report are discarded", gt=0)
    sonar_max_range_m: float = setting(6.0, "sonar range reported where no echo was heard", gt=0)
    handshake_timeout_s: float = setting(3.0, "first motor reports must arrive within this", gt=0)
    reconnect_backoff_s: tuple[float, float] = setting((0.5, 5.0), "reconnect delay: first, maximum", gt=0)
    shutdown_timeout_s: float = setting(1.0, "zero velocity + shutdown sequence get at most this long at exit",
                                        gt=0, le=1.5)
    status_period_s: float = setting(1.0, "SYS_STATUS (battery, brake) is polled this often", gt=0)
    bump_stops_reverse: bool = setting(True, "a rear bumper contact also stops backward motion")
    event_queue_size: int = setting(256, "driver events buffered per consumer (oldest dropped when full)", ge=1)
    link_silence_s: float = setting(2.0, "no byte at all for this long while running counts as a lost link", gt=0)
    # A sub-table ([base.constants]); last, so that in TOML it follows the plain [base] keys.
    constants: ModelOverrides = field(default_factory=ModelOverrides)

    def to_base_config(self) -> BaseConfig:
        """The driver's config (``drivers.base.BaseConfig``) for this section."""
        from drivers.base import BaseConfig
        from drivers.rflex.model import B14R, B21R, IrLayout, SonarBankTable

        preset = {"B14r": B14R, "B21r": B21R}[self.model]
        overrides = {k: v for k, v in dataclasses.asdict(self.constants).items() if v is not None}
        model = dataclasses.replace(preset, **overrides)
        return BaseConfig(
            model=model,
            sonar_banks=SonarBankTable(banks=self.sonar_banks),
            ir_layout=IrLayout(banks=self.ir_banks),
            max_v_mps=self.max_v_mps,
            max_w_radps=self.max_w_radps,
            accel_mps2=self.accel_mps2,
            accel_radps2=self.accel_radps2,
            command_period_s=self.command_period_s,
            command_timeout_s=self.command_timeout_s,
            write_gap_s=self.write_gap_s,
            stuff_host_frames=self.stuff_host_frames,
            odom_glitch_m=self.odom_glitch_m,
            odom_glitch_rad=self.odom_glitch_rad,
            sonar_max_range_m=self.sonar_max_range_m,
            handshake_timeout_s=self.handshake_timeout_s,
            reconnect_backoff_s=self.reconnect_backoff_s,
            shutdown_timeout_s=self.shutdown_timeout_s,
            status_period_s=self.status_period_s,
            bump_stops_reverse=self.bump_stops_reverse,
            event_queue_size=self.event_queue_size,
            link_silence_s=self.link_silence_s,
        )


@dataclass(frozen=True)
class ZmqSection:
    """``[zmq]``: telemetry (PUB) and command (ROUTER) sockets, and per-topic publication rates.

    A rate is the most messages per clock second on that topic on average (0 = every message); two may go
    out back to back, and when messages come faster the newest one is sent as soon as the rate allows
    (latest wins, nothing is queued: :mod:`b14d.publisher`).
    """

    pub: str = setting("tcp://127.0.0.1:5555", "telemetry PUB endpoint (bound)", check=_check_endpoint)
    rpc: str = setting("tcp://127.0.0.1:5556", "command ROUTER endpoint (bound); plain REQ clients work",
                       check=_check_endpoint)
    linger_ms: int = setting(100, "how long close() may wait to flush unsent messages", ge=0, le=10000)
    sndhwm: int = setting(1000, "PUB high-water mark (messages queued per slow subscriber before dropping)", ge=1)
    max_request_bytes: int = setting(65536, "larger command requests are refused (the peer is dropped)", ge=256)
    rpc_timeout_s: float = setting(5.0, "a command handler taking longer than this gets an error reply", gt=0)
    odom_hz: float = setting(20.0, "odom topic rate limit (0 = every report)", ge=0)
    sonar_hz: float = setting(10.0, "sonar topic rate limit (0 = every scan)", ge=0)
    ir_hz: float = setting(10.0, "ir topic rate limit (0 = every report)", ge=0)
    bump_hz: float = setting(20.0, "bump topic rate limit (0 = every report)", ge=0)
    vsonar_hz: float = setting(10.0, "vsonar topic rate limit (0 = every extraction)", ge=0)
    status_hz: float = setting(1.0, "status is published this often, and at once on a state change", gt=0)

    def rates_hz(self) -> dict[str, float]:
        """Per-topic rate limits for :class:`b14d.publisher.Publisher` (topics not listed are unlimited)."""
        return {
            "odom": self.odom_hz,
            "sonar": self.sonar_hz,
            "ir": self.ir_hz,
            "bump": self.bump_hz,
            "vsonar": self.vsonar_hz,
            "status": 0.0,  # the status task already paces itself; state changes must not wait
        }


@dataclass(frozen=True)
class CameraSection:
    """``[camera]``: the camera feeding visual sonar. An empty URL means no camera (sonar only)."""

    url: str = setting("", "camera URL: v4l2:///dev/video0?width=320&height=240&fps=15, file://PATH, sim://; '' = none")
    vsonar_period_s: float = setting(0.1, "visual sonar is extracted from the latest frame this often", gt=0)
    stale_after_s: float = setting(1.0, "a camera with no new frame for this long is reported stale", gt=0)
    image_hz: float = setting(0.0, "publish a downscaled JPEG of the camera on topic image this often; 0 = off",
                              ge=0, le=30)
    image_width_px: int = setting(160, "width of the image topic's JPEG (the height keeps the aspect)", ge=16,
                                  le=1920)


@dataclass(frozen=True)
class BehaviorSection:
    """``[behavior]``: the one active behaviour and the control loop that runs it."""

    initial: str = setting("idle", "behaviour active at start (idle, teleop, ...)", pattern=_NAME_RE)
    period_s: float = setting(0.1, "the control loop steps the active behaviour this often", gt=0, le=1.0)
    command_ttl_s: float = setting(0.5, "each behaviour command expires after this unless renewed", gt=0)
    teleop_ttl_s: float = setting(1.0, "a velocity RPC without ttl_s holds for this long", gt=0)
    teleop_max_ttl_s: float = setting(10.0, "longer ttl_s requests are clamped to this", gt=0)


@dataclass(frozen=True)
class RecordSection:
    """``[record]``: session recording into MCAP and the live Foxglove WebSocket (``b14d.session``)."""

    path: str = setting("", "MCAP file to record into; '' = no recording")
    foxglove_port: int = setting(0, "serve the live stream to the Foxglove app on this WebSocket port; 0 = off",
                                 ge=0, le=65535)
    foxglove_host: str = setting("127.0.0.1", "address the Foxglove WebSocket binds (loopback by default)")


@dataclass(frozen=True)
class MappingSection:
    """``[mapping]``: the live occupancy grid in the odometry frame (``b14d.mapper``; topic ``grid``)."""

    enabled: bool = setting(False, "build and stream an occupancy grid (topic grid, commands grid and save_map)")
    width_m: float = setting(8.0, "grid extent along x", gt=0)
    height_m: float = setting(8.0, "grid extent along y", gt=0)
    resolution_m: float = setting(0.05, "cell size", gt=0)
    centred: bool = setting(True, "centre the grid on the first odometry pose (false: use origin_m)")
    origin_m: tuple[float, float] = setting((0.0, 0.0), "lower-left corner [x, y] in the odometry frame")
    min_travel_m: float = setting(0.05, "a scan is integrated after this much travel ...", gt=0)
    min_turn_rad: float = setting(0.0873, "... or this much turning ...", gt=0)
    period_s: float = setting(1.0, "... or this long since the last integration (fresh readings only)", gt=0)
    grid_hz: float = setting(2.0, "grid topic rate (latest wins); 0 = after every integration", ge=0)
    drift_radpm: float = setting(0.0, "constant-curvature odometry correction, rad per metre (0 = off)")
    virtual_max_sigma_m: float = setting(0.0, "virtual sensors: skip readings whose voters spread more than "
                                              "this (0 = paint every reading, as the paper)", ge=0)
    virtual_sonar_gate: float = setting(0.0, "virtual sensors: validate each reading against its window's two centre "
                                             "sonars within this many spreads and combine them (0 = off, as the "
                                             "paper; b14d demo uses 1)", ge=0)


@dataclass(frozen=True)
class FusionSection:
    """``[fusion]``: the 16 ARTMAP virtual sensors the map is painted from (``b14d.fusion``; topic ``range``)."""

    model: str = setting("", "trained VotingARTMAP .npz file; '' = raw sonar (unless online)")
    online: bool = setting(False, "learn online from the collector's labelled runs (sample stream)")
    min_samples: int = setting(300, "online: samples learnt before mapping switches to the virtual sensors", ge=1)
    combine: str = setting("median", "how the voters are combined", choices=("mean", "median", "scores"))
    prune_min_count: int = setting(0, "drop categories with fewer instances than this (0 = keep all)", ge=0)


@dataclass(frozen=True)
class CollectSection:
    """``[collect]``: where the ``wander_collect`` behaviour's labelled runs go (``b14d.collection``)."""

    dataset: str = setting("", "dataset CSV the labelled runs are appended to (durably, one run at a time); "
                               "'' = publish them on topic sample only")


def wander_params(table: Mapping[str, Any]) -> Any:
    """``WanderCollectParams`` from the ``[wander]`` table; raises ``ValueError`` naming a bad key."""
    from behaviors.wander_collect import WanderCollectParams

    known = {f.name for f in dataclasses.fields(WanderCollectParams)}
    for key, value in table.items():
        if key not in known:
            raise ValueError(f"unknown key {key!r} (known: {', '.join(sorted(known))})")
        if isinstance(value, bool) != isinstance(getattr(WanderCollectParams(), key), bool) or not isinstance(
                value, (int, float, bool)):
            raise ValueError(f"{key}: expected a {type(getattr(WanderCollectParams(), key)).__name__}, "
                             f"got {value!r}")
    return WanderCollectParams(**dict(table))


def _validate_wander(table: Mapping[str, Any]) -> None:
    try:
        wander_params(table)
    except ValueError as exc:
        raise errors.ConfigError(f"wander: {exc}") from exc


def _validate_vsonar(table: Mapping[str, Any]) -> None:
    if table:  # importing OpenCV only when there is something to check
        from drivers.vsonar import params_from_mapping

        params_from_mapping(table, where="vsonar")


@dataclass(frozen=True)
class Config:
    """The whole daemon configuration: one field per TOML section."""

    base: BaseSection = field(default_factory=BaseSection)
    zmq: ZmqSection = field(default_factory=ZmqSection)
    camera: CameraSection = field(default_factory=CameraSection)
    behavior: BehaviorSection = field(default_factory=BehaviorSection)
    record: RecordSection = field(default_factory=RecordSection)
    mapping: MappingSection = field(default_factory=MappingSection)
    fusion: FusionSection = field(default_factory=FusionSection)
    collect: CollectSection = field(default_factory=CollectSection)
    # The random-wander collector's parameters are owned and validated by behaviors.wander_collect.
    wander: dict[str, Any] = field(default_factory=dict, metadata=raw_table(
        "random-wander collection parameters (behaviors.wander_collect.WanderCollectParams fields)", _validate_wander))
    # Visual sonar parameters are owned and validated by drivers.vsonar (params_from_mapping): a flat table.
    vsonar: dict[str, Any] = field(default_factory=dict, metadata=raw_table(
        "visual sonar parameters (drivers.vsonar.params_from_mapping keys)", _validate_vsonar))


# --------------------------------------------------------------------------------------------- loading


def load_config(path: str | Path | None = None, overrides: Mapping[str, Any] | None = None) -> Config:
    """Read ``path`` (TOML; ``None`` = defaults only), apply dotted ``overrides``, validate once.

    Raises :class:`ConfigError` for an unreadable file, bad TOML, or any bad key.
    """
    source = str(path) if path is not None else None
    data: dict[str, Any] = {}
    if path is not None:
        try:
            with Path(path).open("rb") as fh:
                data = tomllib.load(fh)
        except OSError as exc:
            raise ConfigError([("<file>", f"cannot read: {exc.strerror or exc}")], source) from exc
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError([("<file>", f"not valid TOML: {exc}")], source) from exc
    return parse_config(apply_overrides(data, overrides or {}, source=source), source=source)


def apply_overrides(
    data: Mapping[str, Any], overrides: Mapping[str, Any], *, source: str | None = None
) -> dict[str, Any]:
    """A deep copy of ``data`` with each ``"section.key": value`` override set (``None`` values skipped)."""
    out = settings.deep_copy(data)
    for dotted, value in overrides.items():
        if value is None:
            continue
        parts = dotted.split(".")
        node = out
        for part in parts[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError([(dotted, f"cannot override: {part!r} is not a table")], source)
            node = child
        node[parts[-1]] = value
    return out


def parse_config(data: Mapping[str, Any], *, source: str | None = None) -> Config:
    """Validate a TOML-shaped table into a :class:`Config`; every problem goes into one ConfigError."""
    problems: list[tuple[str, str]] = []
    cfg = settings.build(Config, data, "", problems, _cross_check)
    if problems:
        raise ConfigError(problems, source)
    assert isinstance(cfg, Config)
    return cfg


def _cross_check(obj: Any, prefix: str, problems: list[tuple[str, str]]) -> None:
    """Checks that involve more than one key."""
    if isinstance(obj, BaseSection):
        lo, hi = obj.reconnect_backoff_s
        if lo > hi:
            problems.append((f"{prefix}reconnect_backoff_s", f"first delay {lo} must not exceed maximum {hi}"))
        if sum(obj.sonar_banks) == 0:
            problems.append((f"{prefix}sonar_banks", "at least one sonar is needed"))
        if not obj.write_gap_s < obj.command_period_s / 2:
            problems.append((f"{prefix}write_gap_s", f"must be < command_period_s / 2 ({obj.command_period_s / 2})"))
        if not any(p[0].startswith(prefix) for p in problems):
            try:  # the driver's own checks, so that --check-config finds everything the driver would refuse
                obj.to_base_config()
            except errors.ConfigError as exc:
                problems.append((prefix.rstrip("."), str(exc)))
            except ImportError:  # the driver package is incomplete (a partial install): the daemon reports it
                pass
    if isinstance(obj, BehaviorSection) and obj.teleop_ttl_s > obj.teleop_max_ttl_s:
        problems.append((f"{prefix}teleop_ttl_s", f"must not exceed teleop_max_ttl_s ({obj.teleop_max_ttl_s})"))
    if isinstance(obj, Config) and obj.zmq.pub == obj.zmq.rpc:
        problems.append(("zmq.rpc", f"must differ from zmq.pub ({obj.zmq.pub})"))


# --------------------------------------------------------------------------------------------- reporting


def config_to_dict(cfg: Any) -> dict[str, Any]:
    """The config as plain TOML-shaped data (tuples as lists, unset overrides left out)."""
    return settings.to_dict(cfg)


def iter_settings(cls: type[Any] | None = None, prefix: str = "") -> Iterator[tuple[str, Any, str]]:
    """Every leaf setting of :class:`Config` (or a section) as ``(dotted_key, default, doc)``, in declaration
    order (for docs and samples)."""
    return settings.iter_settings(Config if cls is None else cls, prefix)
