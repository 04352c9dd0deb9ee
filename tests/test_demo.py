"""``b14d demo`` (what ``make run`` runs), shrunk: warm-up collection, live run, maps, model, recording."""

from __future__ import annotations

from pathlib import Path

from b14d.artmap import VotingARTMAP
from b14d.cli import main
from b14d.dataset import read_dataset, validate
from b14d.recorder import iter_recording
from mapping import read_map_yaml


def test_demo_leaves_dataset_model_recording_and_both_maps(tmp_path: Path, capsys: object) -> None:
    status = main(["-q", "demo", "--warmup-samples", "40", "--sim-seconds", "200", "--min-samples", "20",
                   "--speed", "20", "--runs-dir", str(tmp_path), "--pub", f"ipc://{tmp_path}/pub",
                   "--rpc", f"ipc://{tmp_path}/rpc"])
    assert status == 0
    (run_dir,) = tmp_path.glob("2*")
    dataset = run_dir / "dataset.csv"
    assert validate(dataset) == []
    assert len(read_dataset(dataset)) >= 40  # the warm-up's samples, then the live run's
    model = VotingARTMAP.load(run_dir / "model.npz")
    assert model.n_categories_ > 0
    topics = {topic for topic, _ in iter_recording(run_dir / "session.mcap")}
    assert {"odom", "sonar", "grid"} <= topics
    for name in ("map_raw", "map_fused"):
        assert (run_dir / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert read_map_yaml(run_dir / f"{name}.yaml").trinary.size > 0
    summary = (run_dir / "summary.txt").read_text()
    assert "map_raw" in summary and "map_fused" in summary
