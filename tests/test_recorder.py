from __future__ import annotations

from pathlib import Path

import pytest

from b14d.recorder import Recorder, iter_recording


def test_round_trip_of_wire_maps(tmp_path: Path) -> None:
    path = tmp_path / "session.mcap"
    rec = Recorder(path)
    odom = {"v": 1, "seq": 0, "stamp_s": 1.5, "x_m": 1.0, "y_m": 2.0, "theta_rad": 0.3, "v_mps": 0.1, "w_radps": 0.0}
    sonar = {"v": 1, "seq": 0, "stamp_s": 1.6, "ranges_m": [float(i) for i in range(16)]}
    grid = {"v": 1, "seq": 0, "stamp_s": 1.7, "resolution_m": 0.05, "origin_m": [0.0, 0.0, 0.0], "width": 2,
            "height": 2, "encoding": "int8", "data": bytes([0, 100, 156, 0])}
    rec.record("odom", odom)
    rec.record("sonar", sonar)
    rec.record("grid", grid)
    rec.close()
    rec.close()  # idempotent
    got = list(iter_recording(path))
    assert [t for t, _ in got] == ["odom", "sonar", "grid"]
    assert got[0][1] == odom
    assert got[1][1] == sonar
    assert got[2][1]["data"] == grid["data"]
    assert [t for t, _ in iter_recording(path, {"sonar"})] == ["sonar"]


def test_not_an_mcap_file_is_a_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all" * 10)
    with pytest.raises(ValueError, match=r"bad\.mcap"):
        list(iter_recording(bad))
