"""Model files: ``.npz`` archives of plain arrays (``allow_pickle=False``: a model file cannot run code).

Layout, format version 1 — every member is a plain (non-object) numpy array:

=================  ==========================================================================
``format``         the string ``"b14d-artmap"``
``format_version`` int64 scalar, :data:`FORMAT_VERSION`
``kind``           ``"FuzzyARTMAP"`` or ``"VotingARTMAP"``
``params_json``    the estimator's ``get_params()`` as a JSON string
``n_features``     int64 scalar M
``classes``        the sorted class labels (integer, float, bool or unicode array)
``weights``        float32 ``(N, 2M)`` category boxes (voting: all voters end to end)
``labels``         int32 ``(N,)`` class index of each category
``counts``         int64 ``(N,)`` instance counts
``offsets``        int64 ``(V + 1,)`` voter v owns rows ``offsets[v]:offsets[v+1]`` (voting only)
=================  ==========================================================================

Loading checks all of it and raises :class:`~b14d.artmap.errors.ModelFileError` naming the file and the
problem (missing, truncated or not a zip, wrong format or version, wrong kind, inconsistent arrays).
Saving writes a temporary file in the same directory, fsyncs it and renames it over the target.
"""

from __future__ import annotations

import json
import os
import zipfile
import zlib
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from b14d.artmap.errors import ArtmapError, ModelFileError

if TYPE_CHECKING:
    from b14d.artmap.network import FuzzyARTMAP
    from b14d.artmap.voting import VotingARTMAP

FORMAT_NAME = "b14d-artmap"
FORMAT_VERSION = 1

_NetState = tuple[int, npt.NDArray[Any], npt.NDArray[np.float32], npt.NDArray[np.int32], npt.NDArray[np.int64]]


def _write(path: Path, kind: str, params: dict[str, Any], arrays: dict[str, npt.NDArray[Any]]) -> None:
    members: dict[str, npt.NDArray[Any]] = {
        "format": np.array(FORMAT_NAME),
        "format_version": np.array(FORMAT_VERSION, dtype=np.int64),
        "kind": np.array(kind),
        "params_json": np.array(json.dumps(params, sort_keys=True)),
        **arrays,
    }
    for name, arr in members.items():
        if arr.dtype.kind == "O":  # would need pickle to load
            raise ArtmapError(f"cannot save member {name!r} of object dtype")
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("wb") as fh:
        np.savez(fh, **members)  # type: ignore[arg-type]
        fh.flush()
        os.fsync(fh.fileno())
    tmp.replace(path)


def _read(path: Path, kind: str) -> tuple[dict[str, Any], dict[str, npt.NDArray[Any]]]:
    """Open, check format/version/kind, parse params; return (params, all arrays loaded in memory)."""
    if not path.is_file():
        raise ModelFileError(f"{path}: model file does not exist")
    try:
        # our own handle: np.load leaks its file when the archive is corrupt
        with path.open("rb") as fh:
            loaded = np.load(fh, allow_pickle=False)
            if not isinstance(loaded, np.lib.npyio.NpzFile):
                raise ModelFileError(f"{path}: a single .npy array, not an .npz model archive")
            with loaded as npz:
                arrays = {name: npz[name] for name in npz.files}
    except (OSError, EOFError, ValueError, zipfile.BadZipFile, zlib.error, KeyError) as exc:
        raise ModelFileError(f"{path}: not a readable .npz model file (truncated or corrupt?): {exc}") from exc
    if "format" not in arrays or str(arrays["format"]) != FORMAT_NAME:
        raise ModelFileError(f"{path}: not a b14d ARTMAP model (no 'format' = {FORMAT_NAME!r} member)")
    try:
        version = int(arrays["format_version"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(f"{path}: missing or bad 'format_version'") from exc
    if version != FORMAT_VERSION:
        raise ModelFileError(f"{path}: format version {version} is not supported (this b14d reads {FORMAT_VERSION})")
    found_kind = str(arrays.get("kind", ""))
    if found_kind != kind:
        raise ModelFileError(f"{path}: holds a {found_kind or 'unknown'} model, expected {kind}")
    try:
        params = json.loads(str(arrays["params_json"]))
    except (KeyError, json.JSONDecodeError) as exc:
        raise ModelFileError(f"{path}: missing or bad 'params_json': {exc}") from exc
    if not isinstance(params, dict):
        raise ModelFileError(f"{path}: 'params_json' is not an object")
    return params, arrays


def _member(path: Path, arrays: dict[str, npt.NDArray[Any]], name: str, kinds: str, ndim: int) -> npt.NDArray[Any]:
    if name not in arrays:
        raise ModelFileError(f"{path}: missing member {name!r}")
    arr = arrays[name]
    if arr.dtype.kind not in kinds or arr.ndim != ndim:
        raise ModelFileError(f"{path}: member {name!r} has dtype {arr.dtype} and {arr.ndim} dimension(s)")
    return arr


def _read_state(path: Path, arrays: dict[str, npt.NDArray[Any]]) -> tuple[_NetState, npt.NDArray[np.int64]]:
    m = int(_member(path, arrays, "n_features", "iu", 0))
    classes = _member(path, arrays, "classes", "biufU", 1)
    weights = _member(path, arrays, "weights", "f", 2).astype(np.float32)
    labels = _member(path, arrays, "labels", "iu", 1).astype(np.int32)
    counts = _member(path, arrays, "counts", "iu", 1).astype(np.int64)
    n = weights.shape[0]
    if m < 1 or weights.shape[1] != 2 * m:
        raise ModelFileError(f"{path}: weights have {weights.shape[1]} columns, expected 2 × {m} features")
    if labels.shape[0] != n or counts.shape[0] != n:
        raise ModelFileError(f"{path}: {n} weight rows but {labels.shape[0]} labels and {counts.shape[0]} counts")
    if classes.shape[0] == 0 or not np.all(classes[1:] > classes[:-1]):
        raise ModelFileError(f"{path}: classes must be a non-empty sorted array of distinct labels")
    if not np.isfinite(weights).all() or (weights < 0).any() or (weights > 1).any():
        raise ModelFileError(f"{path}: weights must be finite and in [0, 1]")
    if n and (labels.min() < 0 or labels.max() >= classes.shape[0]):
        raise ModelFileError(f"{path}: category labels must index the {classes.shape[0]} classes")
    if n and counts.min() < 1:
        raise ModelFileError(f"{path}: instance counts must be >= 1")
    offsets = arrays.get("offsets", np.array([0, n], dtype=np.int64))
    if offsets.dtype.kind not in "iu" or offsets.ndim != 1 or offsets.shape[0] < 2:
        raise ModelFileError(f"{path}: bad 'offsets' member")
    offsets = offsets.astype(np.int64)
    if offsets[0] != 0 or offsets[-1] != n or (np.diff(offsets) < 0).any():
        raise ModelFileError(f"{path}: 'offsets' must rise from 0 to {n}")
    return (m, classes, weights, labels, counts), offsets


def _state_arrays(net: FuzzyARTMAP) -> dict[str, npt.NDArray[Any]]:
    return {
        "n_features": np.array(net.n_features_in_, dtype=np.int64),
        "classes": np.asarray(net.classes_),
        "weights": np.ascontiguousarray(net.weights_, dtype=np.float32),
        "labels": np.searchsorted(net.classes_, net.category_labels_).astype(np.int32),
        "counts": np.asarray(net.instance_counts_, dtype=np.int64),
    }


def _params_for(path: Path, params: dict[str, Any], names: list[str]) -> dict[str, Any]:
    missing = [n for n in names if n not in params]
    if missing:
        raise ModelFileError(f"{path}: parameters {missing} missing from 'params_json'")
    return {n: params[n] for n in names}


def save_network(net: FuzzyARTMAP, path: Path) -> None:
    """Write a fitted :class:`FuzzyARTMAP` to ``path``."""
    _write(path, "FuzzyARTMAP", net.get_params(), _state_arrays(net))


def load_network(path: Path) -> FuzzyARTMAP:
    """Read a :class:`FuzzyARTMAP` written by :func:`save_network`."""
    from b14d.artmap.network import FuzzyARTMAP

    params, arrays = _read(path, "FuzzyARTMAP")
    state, _offsets = _read_state(path, arrays)
    try:
        net = FuzzyARTMAP(**_params_for(path, params, list(FuzzyARTMAP().get_params())))
    except (ArtmapError, TypeError) as exc:
        raise ModelFileError(f"{path}: bad parameters: {exc}") from exc
    net._set_state(*state)
    return net


def save_voting(model: VotingARTMAP, path: Path) -> None:
    """Write a fitted :class:`VotingARTMAP` (all voters end to end) to ``path``."""
    parts = [_state_arrays(net) for net in model.estimators_]
    sizes = [p["weights"].shape[0] for p in parts]
    arrays = {
        "n_features": parts[0]["n_features"],
        "classes": parts[0]["classes"],
        "weights": np.concatenate([p["weights"] for p in parts]),
        "labels": np.concatenate([p["labels"] for p in parts]),
        "counts": np.concatenate([p["counts"] for p in parts]),
        "offsets": np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64),
    }
    _write(path, "VotingARTMAP", model.get_params(), arrays)


def load_voting(path: Path) -> VotingARTMAP:
    """Read a :class:`VotingARTMAP` written by :func:`save_voting`."""
    from b14d.artmap.voting import VotingARTMAP

    params, arrays = _read(path, "VotingARTMAP")
    (m, classes, weights, labels, counts), offsets = _read_state(path, arrays)
    try:
        model = VotingARTMAP(**_params_for(path, params, list(VotingARTMAP().get_params())))
    except (ArtmapError, TypeError) as exc:
        raise ModelFileError(f"{path}: bad parameters: {exc}") from exc
    if offsets.shape[0] - 1 != model.n_voters:
        raise ModelFileError(f"{path}: {offsets.shape[0] - 1} voters stored but n_voters = {model.n_voters}")
    nets = []
    for v in range(model.n_voters):
        a, b = int(offsets[v]), int(offsets[v + 1])
        net = model.make_voter()
        net._set_state(m, classes, weights[a:b], labels[a:b], counts[a:b])
        nets.append(net)
    model._install(nets)
    return model
