"""The dataset CSV contract: round trip, empty cells, malformed rows, crash recovery, durable append, dedup."""

from __future__ import annotations

import logging
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from b14d.dataset import (
    COLUMNS,
    HEADER_LINE,
    Dataset,
    DatasetError,
    DatasetWriter,
    Sample,
    read_dataset,
    validate,
)
from drivers import geometry


def make_sample(i: int, *, vsonar: bool = True, sonar: bool = True, ir: int | None = 4) -> Sample:
    ring = np.linspace(0.3, 5.9, 16) + 0.001 * i
    return Sample.from_ring(
        t_s=10.0 + 0.5 * i, x_m=0.1 * i, y_m=-0.2 * i, theta_rad=0.3,
        sonar_ring_m=ring if sonar else None,
        vsonar=np.linspace(0.1, 0.8, 8) if vsonar else None,
        ir=ir, d_raw_m=2.0 - 0.2 * (i % 10), d_m=2.05 - 0.2 * (i % 10),
    )


def assert_same(a: Dataset, b: Dataset) -> None:
    for name in ("t_s", "pose", "S", "V", "ir", "d_raw_m", "d_m"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_header_is_the_contract() -> None:
    expected = ("t_s,x_m,y_m,theta_rad," + ",".join(f"S{i}" for i in range(1, 17)) + ","
                + ",".join(f"V{i}" for i in range(1, 9)) + ",ir,d_raw_m,d_m")
    assert expected == HEADER_LINE
    assert len(COLUMNS) == 31


def test_from_ring_puts_sonar_in_dataset_order() -> None:
    ring = np.arange(16, dtype=float)
    s = Sample.from_ring(t_s=0, x_m=0, y_m=0, theta_rad=0, sonar_ring_m=ring, vsonar=None, ir=1,
                         d_raw_m=1, d_m=1)
    # S4 is ring 0 (11.25 deg left), S5 ring 15, S1 ring 3 (78.75 deg left), S8 ring 12
    assert s.sonar_m[3] == 0.0 and s.sonar_m[4] == 15.0
    assert s.sonar_m[0] == 3.0 and s.sonar_m[7] == 12.0
    np.testing.assert_array_equal(s.sonar_ring_m, ring)
    assert all(math.isnan(v) for v in s.vsonar)


def test_round_trip_exact(tmp_path: Path) -> None:
    samples = [make_sample(i) for i in range(25)]
    samples.append(Sample(1e-7, -3.141592653589793, 1 / 3, 2.5e10, (0.1,) * 16, (1.0,) * 8, 8, 0.0, 3.3))
    path = tmp_path / "d.csv"
    with DatasetWriter(path) as w:
        assert w.append_run(samples[:10]) == 10
        assert w.append_run(samples[10:]) == 16
    ds = read_dataset(path)
    assert len(ds) == 26
    assert_same(ds, Dataset.from_samples(samples))
    assert list(ds.samples()) == samples  # all finite here, so == is exact equality
    assert path.read_text().splitlines()[0] == HEADER_LINE


def test_empty_cells_for_missing_modalities(tmp_path: Path) -> None:
    path = tmp_path / "d.csv"
    with DatasetWriter(path) as w:
        w.append_run([make_sample(0, vsonar=False), make_sample(1, sonar=False, ir=None), make_sample(2)])
    rows = path.read_text().splitlines()
    fields0 = rows[1].split(",")
    assert fields0[COLUMNS.index("V1"):COLUMNS.index("V8") + 1] == [""] * 8
    fields1 = rows[2].split(",")
    assert fields1[COLUMNS.index("S1"):COLUMNS.index("S16") + 1] == [""] * 16
    assert fields1[COLUMNS.index("ir")] == ""
    ds = read_dataset(path)
    assert np.isnan(ds.V[0]).all() and np.isfinite(ds.S[0]).all()
    assert np.isnan(ds.S[1]).all() and ds.ir[1] == 0
    assert np.isfinite(ds.S[2]).all() and np.isfinite(ds.V[2]).all() and ds.ir[2] == 4


def _good_row() -> list[str]:
    return make_sample(3).to_row().split(",")


def _with(column: str, value: str) -> str:
    fields = _good_row()
    fields[COLUMNS.index(column)] = value
    return ",".join(fields)


@pytest.mark.parametrize(
    ("row", "expected"),
    [
        (",".join(_good_row()[:-1]), "expected 31 fields, got 30"),
        (",".join([*_good_row(), "1"]), "expected 31 fields, got 32"),
        (_with("S4", "abc"), "S4 is not a number"),
        (_with("V2", "1.5"), "V2 must be in [0, 1]"),
        (_with("ir", "9"), "ir must be a frontal IR number"),
        (_with("ir", "2.5"), "ir is not an integer"),
        (_with("d_m", ""), "d_m is empty but required"),
        (_with("t_s", "nan"), "t_s must be finite"),
        (_with("S1", "-0.5"), "S1 must be a range >= 0"),
        ("", "empty line"),
    ],
)
def test_malformed_row_names_line_and_problem(tmp_path: Path, row: str, expected: str) -> None:
    path = tmp_path / "bad.csv"
    good = make_sample(0).to_row()
    path.write_text("\n".join([HEADER_LINE, good, good.replace("10.0,", "10.25,", 1), row, good]) + "\n")
    with pytest.raises(DatasetError) as exc:
        read_dataset(path)
    assert exc.value.line == 4
    assert f"{path}, line 4: " in str(exc.value)
    assert expected in str(exc.value)
    problems = validate(path)
    assert any("line 4" in p and expected in p for p in problems)


def test_reader_rejects_wrong_header(tmp_path: Path) -> None:
    path = tmp_path / "h.csv"
    path.write_text(HEADER_LINE.replace("S16", "S17") + "\n")
    with pytest.raises(DatasetError, match=r"line 1: .*missing columns S16; unexpected columns 'S17'"):
        read_dataset(path)


def test_writer_refuses_header_mismatch_naming_columns(tmp_path: Path) -> None:
    path = tmp_path / "h.csv"
    swapped = HEADER_LINE.replace("x_m,y_m", "y_m,x_m")
    path.write_text(swapped + "\n" + "1,2\n")
    with pytest.raises(DatasetError, match=r"column 2 is 'y_m', expected 'x_m'.*refusing to append"):
        DatasetWriter(path)
    assert path.read_text() == swapped + "\n1,2\n"  # untouched
    other = tmp_path / "o.csv"
    other.write_text("a,b,c\n")
    with pytest.raises(DatasetError, match="missing columns t_s, x_m"):
        DatasetWriter(other)


def test_partial_last_line_is_truncated_on_open(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    path = tmp_path / "d.csv"
    run1 = [make_sample(i) for i in range(5)]
    with DatasetWriter(path) as w:
        w.append_run(run1)
    complete = path.read_bytes()
    # A crash in the middle of writing the next row.
    with path.open("ab") as f:
        f.write(make_sample(99).to_row().encode()[:40])
    with pytest.raises(DatasetError, match=r"line 7: .*partial write from a crash"):
        read_dataset(path)
    assert any("does not end with a newline" in p for p in validate(path))
    with caplog.at_level(logging.WARNING, logger="b14d.dataset"), DatasetWriter(path) as w:
        assert w.truncated_bytes == 40
        assert w.rows_in_file == 5
        assert path.read_bytes() == complete
        w.append_run([make_sample(i) for i in range(5, 8)])
    assert "truncated a partial last line" in caplog.text
    ds = read_dataset(path)
    assert len(ds) == 8
    assert validate(path) == []


def test_partial_header_is_rewritten(tmp_path: Path) -> None:
    path = tmp_path / "d.csv"
    path.write_text(HEADER_LINE[:17])  # crash while creating the file
    with DatasetWriter(path) as w:
        w.append_run([make_sample(0)])
    assert len(read_dataset(path)) == 1


def test_append_is_durable_and_visible_before_close(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "d.csv"
    synced: list[int] = []
    real_fsync = os.fsync

    def counting_fsync(fd: int) -> None:
        synced.append(fd)
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", counting_fsync)
    w = DatasetWriter(path)
    try:
        synced.clear()
        w.append_run([make_sample(i) for i in range(3)])
        assert len(synced) == 1  # one fsync per run
        assert len(read_dataset(path)) == 3  # on disk without closing: nothing buffered
        assert w.append_run([]) == 0
        assert len(synced) == 1  # an empty run writes nothing
    finally:
        w.close()
    w.close()  # idempotent
    with pytest.raises(DatasetError, match="closed"):
        w.append_run([make_sample(5)])


def test_dedup_within_batch_and_across_restarts(tmp_path: Path) -> None:
    path = tmp_path / "d.csv"
    run = [make_sample(i) for i in range(4)]
    with DatasetWriter(path) as w:
        assert w.append_run([*run, run[0]]) == 4
        assert w.duplicates_skipped == 1
        assert w.append_run(run) == 0
    with DatasetWriter(path) as w:  # a restarted collector re-sends the last run
        assert w.append_run([*run[2:], make_sample(10)]) == 1
        assert w.duplicates_skipped == 2
    assert len(read_dataset(path)) == 5
    with DatasetWriter(path, dedup=False) as w:
        assert w.append_run(run[:1]) == 1
    problems = validate(path)
    assert len(problems) == 1 and "line 7" in problems[0] and "duplicate of line 2" in problems[0]


def test_second_writer_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "d.csv"
    with DatasetWriter(path), pytest.raises(DatasetError, match="already open for writing"):
        DatasetWriter(path)
    with DatasetWriter(path) as w:  # the lock went with the first writer
        w.append_run([make_sample(0)])


def test_sample_checks_its_fields() -> None:
    with pytest.raises(DatasetError, match="sonar_m needs 16"):
        Sample(0, 0, 0, 0, (1.0,) * 15, (0.5,) * 8, 1, 1, 1)
    with pytest.raises(DatasetError, match="V3 must be in"):
        Sample(0, 0, 0, 0, (1.0,) * 16, (0.5, 0.5, -0.1, 0.5, 0.5, 0.5, 0.5, 0.5), 1, 1, 1)
    with pytest.raises(DatasetError, match="d_m must be a finite"):
        Sample(0, 0, 0, 0, (1.0,) * 16, (0.5,) * 8, 1, 1, math.inf)
    with pytest.raises(DatasetError, match="distances must be >= 0"):
        Sample(0, 0, 0, 0, (1.0,) * 16, (0.5,) * 8, 1, -0.1, 1)
    with pytest.raises(DatasetError, match="ir must be"):
        Sample(0, 0, 0, 0, (1.0,) * 16, (0.5,) * 8, 0, 1, 1)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="no such dataset file"):
        read_dataset(tmp_path / "nope.csv")


_KILLED_WRITER = textwrap.dedent("""
    import sys
    from b14d.dataset import DatasetWriter, Sample
    path, run_len = sys.argv[1], int(sys.argv[2])
    with DatasetWriter(path) as w:
        k = 0
        while True:
            run = [Sample(float(k * run_len + i), 0.0, 0.0, 0.0, (1.5,) * 16, (0.25,) * 8, 4, 1.0, 1.0)
                   for i in range(run_len)]
            w.append_run(run)
            k += 1
""")


def test_killed_writer_leaves_whole_runs_and_resumes(tmp_path: Path) -> None:
    """SIGKILL a writer in the middle of its loop: every row is whole, rows come in whole runs, and a
    restarted writer appends after them."""
    path = tmp_path / "d.csv"
    run_len = 7
    proc = subprocess.Popen([sys.executable, "-c", _KILLED_WRITER, str(path), str(run_len)])
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if path.exists() and path.stat().st_size > 20_000:
                break
            time.sleep(0.02)
        else:
            pytest.fail("writer subprocess produced no data")
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    with DatasetWriter(path) as w:
        n = w.rows_in_file
        assert n > 0 and n % run_len == 0
        w.append_run([Sample(-1.0, 0.0, 0.0, 0.0, (1.5,) * 16, (0.25,) * 8, 4, 1.0, 1.0)])
    ds = read_dataset(path)
    assert len(ds) == n + 1
    np.testing.assert_array_equal(ds.t_s[:n], np.arange(n, dtype=float))
    assert validate(path) == []


def test_geometry_consistency_of_dataset_order() -> None:
    # The frontal eight are S1..S8, from 78.75 deg left to 78.75 deg right.
    bearings = np.degrees(geometry.ring_bearings_rad())
    got = [bearings[geometry.dataset_to_ring_index(k)] for k in range(1, 9)]
    np.testing.assert_allclose(got, 78.75 - 22.5 * np.arange(8))


def test_sample_normalises_numpy_values() -> None:
    s = Sample(np.float32(1.5), np.float64(0), 0, 0, np.full(16, 2.0), [0.5] * 8, np.int64(3), 1, 1)
    assert type(s.t_s) is float and s.t_s == 1.5
    assert type(s.ir) is int and s.ir == 3
    assert s.sonar_m == (2.0,) * 16 and isinstance(s.vsonar, tuple)
    hash(s)
    with pytest.raises(DatasetError, match="must be numbers"):
        Sample("x", 0, 0, 0, (1.0,) * 16, (0.5,) * 8, 1, 1, 1)  # type: ignore[arg-type]
