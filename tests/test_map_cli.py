"""``b14d map``: a dataset CSV through the grid (raw sonar and a trained model) to map files; bad inputs."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from b14d.artmap import DistanceBins, VotingARTMAP, scale_sonar
from b14d.cli import main as cli_main
from b14d.dataset import Sample, write_dataset
from drivers.geometry import B14_RING_RADIUS_M, ring_bearings_rad
from mapping import read_map_yaml

HALF_WIDTH_M = 1.0  # a corridor along x, walls at y = +-1


def _corridor_ring(x: float, y: float, theta: float) -> np.ndarray:
    """Ranges from the 0.18 m ring to the corridor walls (6 m where a beam meets nothing)."""
    out = np.full(16, 6.0)
    for k, b in enumerate(ring_bearings_rad()):
        a = theta + b
        sy = y + B14_RING_RADIUS_M * math.sin(a)
        s = math.sin(a)
        if abs(s) > 1e-6:
            wall = HALF_WIDTH_M if s > 0 else -HALF_WIDTH_M
            out[k] = min(6.0, (wall - sy) / s)
    return out


def _dataset(path: Path, n: int = 25) -> Path:
    samples = [
        Sample.from_ring(t_s=float(i), x_m=0.1 * i, y_m=0.0, theta_rad=0.0, sonar_ring_m=_corridor_ring(0.1 * i, 0, 0),
                         vsonar=None, ir=4, d_raw_m=1.0, d_m=1.0)
        for i in range(n)
    ]
    write_dataset(path, samples)
    return path


def test_dataset_to_map_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    ds = _dataset(tmp_path / "dataset.csv")
    out = tmp_path / "out"
    assert cli_main(["map", str(ds), "--out", str(out), "--resolution-m", "0.1"]) == 0
    printed = capsys.readouterr().out
    for name in ("map.pgm", "map.yaml", "map.png"):
        assert (out / name).is_file() and name in printed
    m = read_map_yaml(out / "map.yaml")
    assert m.resolution_m == 0.1
    occ_rows = np.flatnonzero((m.trinary == 1).any(axis=1))
    ox, oy, _ = m.origin
    occ_y = oy + (occ_rows + 0.5) * m.resolution_m
    # Obstacles only near the two walls; free space along the corridor's centre line.
    assert occ_y.size and np.all(np.abs(np.abs(occ_y) - HALF_WIDTH_M) <= 0.25)
    assert np.any(occ_y > 0) and np.any(occ_y < 0)
    centre_row = math.floor((0.0 - oy) / m.resolution_m)
    centre_col = math.floor((1.2 - ox) / m.resolution_m)
    assert m.trinary[centre_row, centre_col] == -1


def test_dataset_through_a_trained_model(tmp_path: Path) -> None:
    ds = _dataset(tmp_path / "dataset.csv")
    rng = np.random.default_rng(1)
    bins = DistanceBins()
    d = rng.uniform(0.2, 3.0, 300)
    X = np.tile(d[:, None] + 0.05, (1, 8))
    model = VotingARTMAP(n_voters=2).fit(scale_sonar(X), bins.bin_index(d))
    model_path = tmp_path / "model.npz"
    model.save(model_path)
    out = tmp_path / "fused"
    assert cli_main(["map", str(ds), "--out", str(out), "--model", str(model_path), "--combine", "median"]) == 0
    m = read_map_yaml(out / "map.yaml")
    assert (m.trinary != 0).any() and (out / "map.png").is_file()
    # the demo's gates: the side sensors' centre sonars read the walls exactly and refine the virtual readings
    gated = tmp_path / "gated"
    assert cli_main(["map", str(ds), "--out", str(gated), "--model", str(model_path), "--sonar-gate", "1",
                     "--max-sigma-m", "0.2"]) == 0
    assert (gated / "map.pgm").read_bytes() != (out / "map.pgm").read_bytes()


@pytest.mark.parametrize("kind", ["missing", "garbage_csv", "garbage_mcap", "bad_model", "bad_resolution",
                                  "bad_gate"])
def test_bad_inputs_exit_2_naming_the_problem(tmp_path: Path, kind: str, capsys: pytest.CaptureFixture[str]) -> None:
    ds = _dataset(tmp_path / "dataset.csv", n=5)
    args = ["map", str(ds), "--out", str(tmp_path / "out")]
    expect = "dataset.csv"
    if kind == "missing":
        args[1] = str(tmp_path / "nope.csv")
        expect = "nope.csv"
    elif kind == "garbage_csv":
        (tmp_path / "junk.csv").write_text("hello,world\n1,2\n")
        args[1] = str(tmp_path / "junk.csv")
        expect = "junk.csv"
    elif kind == "garbage_mcap":
        (tmp_path / "junk.mcap").write_bytes(b"\x00not an mcap" * 20)
        args[1] = str(tmp_path / "junk.mcap")
        expect = "junk.mcap"
    elif kind == "bad_model":
        (tmp_path / "model.npz").write_bytes(b"not a model")
        args += ["--model", str(tmp_path / "model.npz")]
        expect = "model.npz"
    elif kind == "bad_gate":
        args += ["--sonar-gate", "-1"]
        expect = "--sonar-gate"
    else:
        args += ["--resolution-m", "-1"]
        expect = "resolution_m"
    assert cli_main(args) == 2
    err = capsys.readouterr().err
    assert expect in err
    assert not (tmp_path / "out" / "map.pgm").exists()
