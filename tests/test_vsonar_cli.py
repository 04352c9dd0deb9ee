"""``b14d vsonar`` end to end through the CLI dispatcher."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from b14d.cli import build_parser, main
from drivers.sim.camera import SimCameraParams, SimRenderer
from drivers.sim.world import FloorMark, Wall, World


def scene(path: Path, wall_m: float, tape_m: float | None = None) -> Path:
    wall = Wall(points=((wall_m, -10.0), (wall_m, 10.0)), closed=False, material="styrofoam")
    marks = (FloorMark(points=((tape_m, -5.0), (tape_m, -0.1)), width_m=0.05),) if tape_m else ()
    world = World(name="t", start=(0.0, 0.0, 0.0), walls=(wall,), floor_marks=marks)
    img = SimRenderer(world, SimCameraParams()).render((0.0, 0.0, 0.0))
    assert cv2.imwrite(str(path), img)
    return path


def lines_of(out: str) -> list[dict[str, object]]:
    return [json.loads(line) for line in out.splitlines() if line.strip()]


def test_vsonar_command_prints_json_and_writes_pngs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a = scene(tmp_path / "wall.png", 1.5)
    b = scene(tmp_path / "tape.jpg", 2.5, tape_m=1.0)
    out_dir = tmp_path / "ann"
    assert main(["vsonar", str(a), str(b), "--out", str(out_dir)]) == 0
    records = lines_of(capsys.readouterr().out)
    assert [r["image"] for r in records] == [str(a), str(b)]
    for r in records:
        assert set(r) == {"image", "heights", "ranges_m"}
        assert len(r["heights"]) == 8 and len(r["ranges_m"]) == 8  # type: ignore[arg-type]
        assert all(0.0 <= h <= 1.0 for h in r["heights"])  # type: ignore[attr-defined]
    assert all(abs(r - 1.5) < 0.15 for r in records[0]["ranges_m"])  # type: ignore[attr-defined]
    ranges_b = records[1]["ranges_m"]
    assert all(abs(r - 2.5) < 0.25 for r in ranges_b[:3])  # type: ignore[index]
    assert all(abs(r - 0.975) < 0.12 for r in ranges_b[5:])  # type: ignore[index]  # the tape, fig. 2b
    for name in ("wall.vsonar.png", "tape.vsonar.png"):
        png = cv2.imread(str(out_dir / name))
        assert png is not None and png.shape == (480, 640, 3)


def test_unreadable_image_is_named_and_the_rest_still_run(tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    good = scene(tmp_path / "good.png", 1.2)
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"\x89PNG but not really")
    missing = tmp_path / "missing.png"
    status = main(["vsonar", str(junk), str(missing), str(good), "--out", str(tmp_path / "o")])
    captured = capsys.readouterr()
    assert status == 1
    assert f"cannot read image {junk}" in captured.err and f"cannot read image {missing}" in captured.err
    assert [r["image"] for r in lines_of(captured.out)] == [str(good)]
    assert (tmp_path / "o" / "good.vsonar.png").is_file()


def test_geometry_options_change_the_ranges(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    img = scene(tmp_path / "wall.png", 1.0)
    main(["vsonar", str(img), "--out", str(tmp_path / "o")])
    base = lines_of(capsys.readouterr().out)[0]
    main(["vsonar", str(img), "--out", str(tmp_path / "o"), "--height-m", "1.5"])
    tall = lines_of(capsys.readouterr().out)[0]
    assert tall["heights"] == base["heights"]  # same image, same edges...
    ratio = np.array(tall["ranges_m"]) / np.array(base["ranges_m"])
    np.testing.assert_allclose(ratio, 2.0, rtol=1e-3)  # ...twice as high a camera: twice as far


def test_same_stem_twice_does_not_overwrite(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "x").mkdir()
    (tmp_path / "y").mkdir()
    a = scene(tmp_path / "x" / "view.png", 1.0)
    b = scene(tmp_path / "y" / "view.png", 2.0)
    assert main(["vsonar", str(a), str(b), "--out", str(tmp_path / "o")]) == 0
    capsys.readouterr()
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["view-2.vsonar.png", "view.vsonar.png"]


def test_help_documents_the_default_output_directory(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        build_parser().parse_args(["vsonar", "--help"])
    assert "vsonar-out" in capsys.readouterr().out


def test_bad_geometry_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    img = scene(tmp_path / "wall.png", 1.0)
    assert main(["vsonar", str(img), "--out", str(tmp_path / "o"), "--hfov-deg", "0"]) == 2
    assert "hfov_deg" in capsys.readouterr().err
