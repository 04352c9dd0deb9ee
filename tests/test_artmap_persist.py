"""Model files: round trips give equal predictions; bad files fail with ModelFileError naming the file."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from b14d.artmap import FORMAT_VERSION, FuzzyARTMAP, ModelFileError, NotFittedError, VotingARTMAP


def _data(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    X = rng.random((300, 3))
    return X, (X.sum(axis=1) * 2).astype(int)


def test_network_round_trip(tmp_path: Path) -> None:
    X, y = _data()
    net = FuzzyARTMAP(power=4.0, use_counts=True, epsilon=0.001).fit(X, y)
    path = tmp_path / "net.npz"
    net.save(path)
    assert path.exists() and not (tmp_path / "net.npz.tmp").exists()
    back = FuzzyARTMAP.load(path)
    assert back.get_params() == net.get_params()
    np.testing.assert_array_equal(back.weights_, net.weights_)
    np.testing.assert_array_equal(back.category_labels_, net.category_labels_)
    np.testing.assert_array_equal(back.instance_counts_, net.instance_counts_)
    np.testing.assert_array_equal(back.predict_proba(X), net.predict_proba(X))
    # a loaded network keeps learning exactly like the original
    Xn, yn = _data(1)
    np.testing.assert_array_equal(back.partial_fit(Xn, yn).weights_, net.partial_fit(Xn, yn).weights_)


def test_string_labels_and_no_suffix(tmp_path: Path) -> None:
    net = FuzzyARTMAP().fit([[0.1], [0.9]], ["near", "far"])
    path = tmp_path / "model"  # saved under exactly this name
    net.save(path)
    np.testing.assert_array_equal(FuzzyARTMAP.load(path).predict([[0.1], [0.9]]), ["near", "far"])


def test_voting_round_trip(tmp_path: Path) -> None:
    X, y = _data(2)
    vote = VotingARTMAP(n_voters=3, seed=5, combine="median", power=2.0).fit(X, y)
    vote.save(tmp_path / "vote.npz")
    back = VotingARTMAP.load(tmp_path / "vote.npz")
    assert back.get_params() == vote.get_params()
    np.testing.assert_array_equal(back.voter_scores(X), vote.voter_scores(X))
    centres = np.linspace(0, 3, 20)
    np.testing.assert_array_equal(back.predict_range(X, centres), vote.predict_range(X, centres))
    with pytest.raises(ModelFileError, match="holds a VotingARTMAP model, expected FuzzyARTMAP"):
        FuzzyARTMAP.load(tmp_path / "vote.npz")


def test_unfitted_cannot_be_saved(tmp_path: Path) -> None:
    with pytest.raises(NotFittedError):
        FuzzyARTMAP().save(tmp_path / "x.npz")


@pytest.fixture
def saved(tmp_path: Path) -> Path:
    X, y = _data(3)
    path = tmp_path / "good.npz"
    FuzzyARTMAP().fit(X, y).save(path)
    return path


def _rewrite(src: Path, dst: Path, **changes: np.ndarray | None) -> Path:
    with np.load(src) as npz:
        members = {k: npz[k] for k in npz.files}
    for k, v in changes.items():
        if v is None:
            members.pop(k)
        else:
            members[k] = v
    with dst.open("wb") as fh:
        np.savez(fh, **members)  # type: ignore[arg-type]
    return dst


def test_missing_truncated_and_garbage_files(tmp_path: Path, saved: Path) -> None:
    with pytest.raises(ModelFileError, match=r"nope\.npz: model file does not exist"):
        FuzzyARTMAP.load(tmp_path / "nope.npz")
    data = saved.read_bytes()
    for cut in (10, len(data) // 2, len(data) - 30):
        bad = tmp_path / f"cut{cut}.npz"
        bad.write_bytes(data[:cut])
        with pytest.raises(ModelFileError, match=f"cut{cut}.npz"):
            FuzzyARTMAP.load(bad)
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"\x00" * 200)
    with pytest.raises(ModelFileError, match=r"junk\.npz: not a readable"):
        FuzzyARTMAP.load(junk)
    npy = tmp_path / "array.npz"
    with npy.open("wb") as fh:
        np.save(fh, np.zeros(3))
    with pytest.raises(ModelFileError, match=r"array\.npz: a single \.npy array"):
        FuzzyARTMAP.load(npy)
    flipped = bytearray(data)
    flipped[len(data) // 2] ^= 0xFF
    (tmp_path / "flip.npz").write_bytes(bytes(flipped))
    with pytest.raises(ModelFileError, match=r"flip\.npz"):
        FuzzyARTMAP.load(tmp_path / "flip.npz")


def test_pickled_member_is_refused(tmp_path: Path, saved: Path) -> None:
    bad = _rewrite(saved, tmp_path / "pickled.npz", classes=np.array([object(), 1], dtype=object))
    with pytest.raises(ModelFileError, match=r"pickled\.npz"):
        FuzzyARTMAP.load(bad)


def test_wrong_version_format_and_inconsistent_arrays(tmp_path: Path, saved: Path) -> None:
    cases: dict[str, tuple[dict[str, np.ndarray | None], str]] = {
        "v2": ({"format_version": np.array(FORMAT_VERSION + 1)}, "format version 2 is not supported"),
        "noformat": ({"format": None}, "not a b14d ARTMAP model"),
        "other": ({"format": np.array("something-else")}, "not a b14d ARTMAP model"),
        "params": ({"params_json": np.array("{bad json")}, "params_json"),
        "badparam": ({"params_json": np.array(json.dumps({**FuzzyARTMAP().get_params(), "alpha": 7.0}))}, "alpha"),
        "noweights": ({"weights": None}, "missing member 'weights'"),
        "cols": ({"weights": np.zeros((3, 5), np.float32)}, "columns"),
        "range": ({"weights": np.full((1, 6), 2.0, np.float32), "labels": np.zeros(1, np.int32),
                   "counts": np.ones(1, np.int64)}, r"in \[0, 1\]"),
        "labels": ({"labels": np.zeros(2, np.int32)}, "labels and"),
        "counts": ({"counts": np.zeros(0, np.int64)}, "counts"),
    }
    for name, (changes, message) in cases.items():
        bad = _rewrite(saved, tmp_path / f"{name}.npz", **changes)
        with pytest.raises(ModelFileError, match=message) as info:
            FuzzyARTMAP.load(bad)
        assert f"{name}.npz" in str(info.value)
        assert isinstance(info.value, ValueError)
