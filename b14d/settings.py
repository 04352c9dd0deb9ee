"""Typed settings in frozen dataclasses, built from TOML-shaped tables: the mechanism under :mod:`b14d.config`.

A section is a frozen dataclass whose fields are declared with :func:`setting` (default, doc string, bounds,
an optional extra check) or with :func:`raw_table` metadata (a table validated by the code that owns it).
:func:`build` turns a table into the dataclass and *collects* problems as ``(dotted_key, reason)`` pairs
instead of raising, so the caller can report every bad key at once.

Supported field types: ``bool``, ``int``, ``float`` (an integer is accepted), ``str``, ``tuple[T, ...]``, fixed
``tuple[T1, T2]``, ``T | None`` (``None`` only as a default: TOML has no null), nested section dataclasses
(sub-tables) and raw tables (``dict[str, Any]``).
"""

from __future__ import annotations

import dataclasses
import math
import re
import types
import typing
from collections.abc import Callable, Iterator, Mapping
from dataclasses import field
from typing import Any

from drivers import errors

Problems = list[tuple[str, str]]
CrossCheck = Callable[[Any, str, Problems], None]

__all__ = ["CrossCheck", "Problems", "build", "deep_copy", "iter_settings", "raw_table", "setting", "to_dict"]


def setting(
    default: Any,
    doc: str,
    *,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    choices: tuple[str, ...] | None = None,
    pattern: str | None = None,
    check: Callable[[Any], str | None] | None = None,
) -> Any:
    """A dataclass field with its documentation and bounds (checked by :func:`build`).

    Bounds apply to numbers and to each element of a tuple of numbers; ``choices``/``pattern`` to strings;
    ``check`` gets the converted value and returns what is wrong with it, or ``None``.
    """
    meta = {"doc": doc, "ge": ge, "gt": gt, "le": le, "choices": choices, "pattern": pattern, "check": check}
    if isinstance(default, (tuple, list, dict)):
        frozen = tuple(default) if isinstance(default, list) else default
        return field(default_factory=lambda: frozen, metadata=meta)
    return field(default=default, metadata=meta)


def raw_table(doc: str, validate: Callable[[Mapping[str, Any]], None]) -> dict[str, Any]:
    """Metadata of a ``dict[str, Any]`` field, a table its owner validates (``validate`` raises
    ``drivers.errors.ConfigError``): ``field(default_factory=dict, metadata=raw_table(doc, validate))``."""
    return {"doc": doc, "validate": validate}


def deep_copy(data: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of a nested table (sub-tables copied, values shared)."""
    return {k: deep_copy(v) if isinstance(v, Mapping) else v for k, v in data.items()}


def build(cls: type[Any], data: Any, prefix: str, problems: Problems, cross_check: CrossCheck | None = None) -> Any:
    """Build dataclass ``cls`` from table ``data``, appending problems (keys under ``prefix``) instead of raising.

    ``cross_check(obj, prefix, problems)`` runs on every section built (checks that involve several keys).
    A section that cannot be built is replaced by its defaults (the problems say why).
    """
    where = prefix.rstrip(".") or "<top level>"
    if not isinstance(data, Mapping):
        problems.append((where, f"must be a table, got {_tname(data)}"))
        return cls()
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in data:
        if key not in fields:
            known = ", ".join(sorted(fields))
            what = "section" if not prefix else "key"
            problems.append((f"{prefix}{key}", f"unknown {what} (known: {known})"))
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        if name not in data:
            continue
        path = f"{prefix}{name}"
        hint = hints[name]
        if typing.get_origin(hint) is dict:  # a raw table validated by its owner
            value = data[name]
            if not isinstance(value, Mapping):
                problems.append((path, f"must be a table, got {_tname(value)}"))
                continue
            try:
                f.metadata["validate"](value)
            except errors.ConfigError as exc:
                problems.append((path, str(exc).removeprefix(f"{path}: ")))
                continue
            kwargs[name] = deep_copy(value)
            continue
        if dataclasses.is_dataclass(hint):
            kwargs[name] = build(typing.cast(type[Any], hint), data[name], f"{path}.", problems, cross_check)
            continue
        try:
            value = _convert(data[name], hint)
            _check_bounds(value, f.metadata)
            check = f.metadata.get("check")
            bad = check(value) if check is not None and value is not None else None
            if bad:
                raise _BadValueError(bad)
        except _BadValueError as exc:
            problems.append((path, str(exc)))
            continue
        kwargs[name] = value
    try:
        obj = cls(**kwargs)
    except (TypeError, ValueError) as exc:  # a section's own __post_init__ cross-checks
        problems.append((where, str(exc)))
        return cls()
    if cross_check is not None:
        cross_check(obj, prefix, problems)
    return obj


def to_dict(obj: Any) -> dict[str, Any]:
    """A section as plain TOML-shaped data (tuples as lists, ``None`` values left out)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            out[f.name] = to_dict(value)
        elif isinstance(value, dict):
            out[f.name] = deep_copy(value)
        elif value is not None:
            out[f.name] = list(value) if isinstance(value, tuple) else value
    return out


def iter_settings(cls: type[Any], prefix: str = "") -> Iterator[tuple[str, Any, str]]:
    """Every leaf setting as ``(dotted_key, default, doc)``, in declaration order (for docs and samples)."""
    defaults = cls()
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if dataclasses.is_dataclass(hints[f.name]):
            yield from iter_settings(hints[f.name], f"{prefix}{f.name}.")
        elif typing.get_origin(hints[f.name]) is dict:
            continue  # an owner-validated raw table: documented by its owner
        else:
            yield f"{prefix}{f.name}", getattr(defaults, f.name), str(f.metadata.get("doc", ""))


class _BadValueError(Exception):
    """A value that does not fit its field (internal: becomes a problem entry)."""


def _tname(value: Any) -> str:
    return {bool: "a boolean", int: "an integer", float: "a float", str: "a string", list: "an array",
            dict: "a table"}.get(type(value), type(value).__name__)


def _convert(value: Any, hint: Any) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (types.UnionType, typing.Union):
        inner = [a for a in args if a is not type(None)]
        if len(inner) != 1:
            raise TypeError(f"unsupported config type {hint!r}")
        return _convert(value, inner[0])
    if hint is bool:
        if not isinstance(value, bool):
            raise _BadValueError(f"must be true or false, got {_tname(value)} {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise _BadValueError(f"must be an integer, got {_tname(value)} {value!r}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise _BadValueError(f"must be a number, got {_tname(value)} {value!r}")
        if not math.isfinite(value):
            raise _BadValueError(f"must be finite, got {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise _BadValueError(f"must be a string, got {_tname(value)} {value!r}")
        return value
    if origin is tuple:
        if not isinstance(value, list):
            raise _BadValueError(f"must be an array, got {_tname(value)} {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            elem_hints = [args[0]] * len(value)
        else:
            if len(value) != len(args):
                raise _BadValueError(f"must be an array of {len(args)} values, got {len(value)}")
            elem_hints = list(args)
        out = []
        for i, (item, h) in enumerate(zip(value, elem_hints, strict=True)):
            try:
                out.append(_convert(item, h))
            except _BadValueError as bad:
                raise _BadValueError(f"element {i}: {bad}") from None
        return tuple(out)
    raise TypeError(f"unsupported config type {hint!r}")


def _check_bounds(value: Any, meta: Mapping[str, Any]) -> None:
    if value is None:
        return
    if isinstance(value, tuple):
        for i, item in enumerate(value):
            try:
                _check_bounds(item, meta)
            except _BadValueError as bad:
                raise _BadValueError(f"element {i}: {bad}") from None
        return
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if meta.get("gt") is not None and not value > meta["gt"]:
            raise _BadValueError(f"must be > {meta['gt']}, got {value}")
        if meta.get("ge") is not None and not value >= meta["ge"]:
            raise _BadValueError(f"must be >= {meta['ge']}, got {value}")
        if meta.get("le") is not None and not value <= meta["le"]:
            raise _BadValueError(f"must be <= {meta['le']}, got {value}")
    if isinstance(value, str):
        choices = meta.get("choices")
        if choices and value not in choices:
            raise _BadValueError(f"must be one of {', '.join(choices)}, got {value!r}")
        pattern = meta.get("pattern")
        if pattern and not re.match(pattern, value):
            raise _BadValueError(f"malformed value {value!r}")
