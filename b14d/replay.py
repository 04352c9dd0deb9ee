"""Offline replay for ``b14d map``: the scans a live :class:`b14d.mapper.Mapper` would integrate, rebuilt
from a dataset CSV or a ``b14d run --record`` MCAP file, and painted with the same rule and parameters — so a
recording replays to exactly the grid the daemon streamed.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from b14d.mapper import stamps_from_record
from b14d.painting import MapPainter, MapperParams, Scan, ScanSelector

if TYPE_CHECKING:
    from b14d.fusion import VirtualSensors

__all__ = ["ReplayError", "load_scans", "paint_scans", "params_from_record", "recorded_params", "replay_scans"]


def replay_scans(
    items: Iterable[tuple[str, Mapping[str, Any]]], params: MapperParams
) -> Iterable[Scan]:
    """The :class:`Scan` s the live mapper would integrate for a recorded ``odom``/``sonar`` message stream."""
    selector = ScanSelector(params)
    for topic, msg in items:
        if topic == "odom":
            selector.odom(float(msg["x_m"]), float(msg["y_m"]), float(msg["theta_rad"]))
        elif topic == "sonar":
            scan = selector.sonar(float(msg["stamp_s"]), msg["ranges_m"], stamps_from_record(msg))
            if scan is not None:
                yield scan


def params_from_record(msg: Mapping[str, Any], base: MapperParams | None = None) -> MapperParams:
    """Inverse of :func:`params_to_record` (unknown keys ignored: newer recordings stay readable)."""
    known = {f.name for f in dataclasses.fields(MapperParams)}
    kwargs: dict[str, Any] = {k: v for k, v in msg.items() if k in known}
    if "origin_m" in kwargs and kwargs["origin_m"] is not None:
        kwargs["origin_m"] = (float(kwargs["origin_m"][0]), float(kwargs["origin_m"][1]))
    return dataclasses.replace(base or MapperParams(), **kwargs)


class ReplayError(ValueError):
    """A file ``b14d map`` cannot replay (the message names the file and what is wrong)."""


def recorded_params(path: str | Path) -> MapperParams | None:
    """The live mapper's parameters stored in a b14d recording, ``None`` if it has none."""
    from b14d.recorder import iter_recording

    try:
        for _topic, msg in iter_recording(path, {"map_params"}):
            return params_from_record(msg)
    except (TypeError, KeyError) as exc:
        raise ReplayError(f"{path}: malformed map_params message ({exc!r})") from exc
    except ValueError as exc:
        raise ReplayError(str(exc)) from exc
    return None


def load_scans(path: str | Path, params: MapperParams) -> list[Scan]:
    """The scans a live mapper with ``params`` would integrate, from a dataset CSV or a b14d ``.mcap``.

    A dataset row is a pose and a 16-sonar ring (S1..S16; every reading fresh, ``t_s`` as the time). A
    recording's ``odom`` and ``sonar`` messages go through the same :class:`ScanSelector` as live.
    Raises :class:`ReplayError` for a missing, unreadable or empty file.
    """
    p = Path(path)
    if not p.is_file():
        raise ReplayError(f"{p}: no such file")
    if p.suffix.lower() == ".mcap":
        from b14d.recorder import iter_recording

        try:
            scans = list(replay_scans(iter_recording(p, {"odom", "sonar"}), params))
        except (KeyError, TypeError) as exc:
            raise ReplayError(f"{p}: malformed odom/sonar message ({exc!r})") from exc
        except ValueError as exc:
            raise ReplayError(str(exc)) from exc
    else:
        from b14d.dataset import DatasetError, read_dataset
        from drivers.geometry import dataset_to_ring_order

        try:
            ds = read_dataset(p)
        except DatasetError as exc:
            raise ReplayError(f"{p}: not a b14d dataset CSV or .mcap recording: {exc}") from exc
        selector = ScanSelector(params)
        rings = dataset_to_ring_order(ds.S)
        scans = []
        for i in range(len(ds)):
            x, y, th = (float(v) for v in ds.pose[i])
            selector.odom(x, y, th)
            scan = selector.sonar(float(ds.t_s[i]), rings[i], None)
            if scan is not None:
                scans.append(scan)
    if not scans:
        raise ReplayError(f"{p}: no sonar scan with a pose to integrate")
    return scans


def paint_scans(scans: Iterable[Scan], params: MapperParams, *, sensors: VirtualSensors | None = None,
                limit: int | None = None) -> MapPainter:
    """Paint ``scans`` (the first ``limit`` of them) into a raw grid and, with ``sensors``, a fused one."""
    painter: MapPainter | None = None
    for n, scan in enumerate(scans):
        if limit is not None and n >= limit:
            break
        if painter is None:
            painter = MapPainter(params, params.origin_for(scan.pose))
        painter.paint_raw(scan)
        if sensors is not None:
            painter.paint_fused(scan, sensors)
    if painter is None:
        raise ReplayError("no scans to paint")
    return painter
