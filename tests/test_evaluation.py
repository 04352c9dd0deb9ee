"""The Table-1 evaluation (paper 000 section 3) on small synthetic datasets, and ``b14d eval`` end to end."""

from __future__ import annotations

import functools
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import synthdata

from b14d.artmap import DistanceBins
from b14d.cli import main
from b14d.dataset import Dataset, DatasetWriter, Sample, read_dataset
from b14d.evaluation import ALL_COMBINATIONS, Combination, EvalConfig, EvalResult, evaluate, pruning_curve, zeta_cm
from b14d.evaluation.crossval import fold_assignment, ordering, usable_rows
from b14d.evaluation.report import write_report
from b14d.evaluation.summary import CollectionSummary, estimate_runs, summary_paths, write_summary

N = 600
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def synth() -> Dataset:
    return synthdata.make_dataset(N, seed=7)


@pytest.fixture(scope="module")
def result(synth: Dataset) -> EvalResult:
    return evaluate(synth, EvalConfig(seed=3))


def test_fifteen_combinations_central_sensors_first() -> None:
    assert len(ALL_COMBINATIONS) == 15
    assert len(set(ALL_COMBINATIONS)) == 15
    assert all(c.n_sonar + c.n_visual > 0 for c in ALL_COMBINATIONS)
    c = Combination(2, 4)
    assert c.name == "2S+4V"
    assert c.sonar_numbers == (4, 5) and c.visual_numbers == (3, 4, 5, 6)
    assert Combination(4, 0).sonar_numbers == (3, 4, 5, 6)
    assert Combination(8, 0).sonar_numbers == tuple(range(1, 9))
    S = np.tile(np.arange(1.0, 17.0) * 0.3, (2, 1))
    V = np.tile(np.linspace(0.1, 0.8, 8), (2, 1))
    X = Combination(2, 2).inputs(S, V)
    np.testing.assert_allclose(X[0], [1.2 / 6, 1.5 / 6, V[0, 3], V[0, 4]], rtol=1e-6)
    X8 = Combination(8, 0).inputs(np.full((1, 16), 9.0), V[:1])
    np.testing.assert_array_equal(X8, np.ones((1, 8), dtype=np.float32))  # clipped at 6 m
    with pytest.raises(ValueError, match="at least one input"):
        Combination(0, 0)


def test_folds_partition_and_orderings_are_seeded() -> None:
    fold = fold_assignment(103, 5, seed=1)
    counts = np.bincount(fold)
    assert len(counts) == 5 and counts.max() - counts.min() <= 1 and counts.sum() == 103
    np.testing.assert_array_equal(fold, fold_assignment(103, 5, seed=1))
    assert not np.array_equal(fold, fold_assignment(103, 5, seed=2))
    orders = [ordering(80, 1, 0, v) for v in range(5)]
    assert all(sorted(o) == list(range(80)) for o in orders)
    assert len({tuple(o) for o in orders}) == 5
    with pytest.raises(ValueError, match="at least 5 samples"):
        fold_assignment(4, 5, 0)


class RecordingClassifier:
    """A stand-in network: predicts the training set's most common class; records what it saw."""

    def __init__(self, log: list[dict[str, Any]], **params: Any) -> None:
        self.log = log
        self.params = params

    def fit(self, X: np.ndarray, y: np.ndarray) -> RecordingClassifier:
        self.classes_ = np.unique(y)
        self._cls = int(np.bincount(y).argmax())
        self.n_categories_ = 1
        self.entry: dict[str, Any] = {"train": {tuple(r) for r in X}, "first": tuple(X[0]), "params": self.params,
                                      "test": set()}
        self.log.append(self.entry)
        return self

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        out = np.zeros((len(X), len(self.classes_)))
        out[:, int(np.searchsorted(self.classes_, self._cls))] = 1.0
        self.entry["test"].update(tuple(r) for r in X)
        return out


def test_procedure_is_five_folds_by_five_orderings() -> None:
    ds = synthdata.make_dataset(150, seed=1)
    log: list[dict[str, Any]] = []
    factory = functools.partial(RecordingClassifier, log)
    cfg = EvalConfig(seed=5, combinations=(Combination(8, 8),), network_params={"rho_bar": 0.0})
    res = evaluate(ds, cfg, factory=factory)
    assert len(log) == 25  # 5 folds x 5 orderings for the one combination
    for entry in log:
        assert entry["params"] == {"rho_bar": 0.0}
        assert not entry["train"] & entry["test"]  # training and test sets are disjoint
        assert len(entry["train"]) + len(entry["test"]) == 150
    # The five voters of a fold see the same set in different orders.
    fold0 = log[:5]
    assert all(e["train"] == fold0[0]["train"] for e in fold0)
    assert len({e["first"] for e in fold0}) > 1
    # Every row is predicted exactly once, as the bin centre of the majority training class.
    centres = DistanceBins().centres_m
    r = res.results[Combination(8, 8)]
    assert set(np.round(r.pred_bin_m, 9)) <= set(np.round(centres, 9))
    assert r.zeta_cm == pytest.approx(zeta_cm(r.pred_bin_m, res.d_m))
    np.testing.assert_allclose(r.pred_range_m, r.pred_bin_m)  # one-hot scores: range = bin centre
    assert r.n_categories.shape == (5, 5)


def test_table_values_are_sane_and_fusion_beats_raw_sonar(result: EvalResult, synth: Dataset) -> None:
    assert set(result.results) == set(ALL_COMBINATIONS)
    assert result.n_samples == N and result.n_dropped == 0
    for combo, r in result.results.items():
        assert 1.0 < r.zeta_cm < 60.0, combo.name
        assert 1.0 < r.zeta_range_cm < 100.0, combo.name
        assert np.all(r.n_categories > 0)
    s4, s5 = synth.S[:, 3], synth.S[:, 4]
    assert result.baselines["min_s4_s5"] == pytest.approx(np.mean(np.abs(np.minimum(s4, s5) - synth.d_m)) * 100)
    assert result.baselines["s4"] == pytest.approx(np.mean(np.abs(s4 - synth.d_m)) * 100)
    fusion = result.best_fusion()
    assert fusion.n_sonar and fusion.n_visual
    assert result.results[fusion].zeta_cm < 0.8 * result.baselines["min_s4_s5"]
    # Within a modality, more sensors do not make the best fusion worse than the sonar-only 2S.
    assert result.results[fusion].zeta_cm < result.results[Combination(2, 0)].zeta_cm


def test_reproducible_and_independent_of_jobs(synth: Dataset) -> None:
    small = Dataset(synth.t_s[:300], synth.pose[:300], synth.S[:300], synth.V[:300], synth.ir[:300],
                    synth.d_raw_m[:300], synth.d_m[:300])
    cfg = EvalConfig(seed=11, combinations=(Combination(2, 0), Combination(2, 4)))
    a = evaluate(small, cfg)
    b = evaluate(small, cfg, jobs=2)
    for combo in cfg.combinations:
        np.testing.assert_array_equal(a.results[combo].pred_bin_m, b.results[combo].pred_bin_m)
        np.testing.assert_array_equal(a.results[combo].n_categories, b.results[combo].n_categories)
    c = evaluate(small, EvalConfig(seed=12, combinations=cfg.combinations))
    assert not np.array_equal(a.fold, c.fold)
    med = evaluate(small, EvalConfig(seed=11, combine="median", combinations=cfg.combinations))
    assert med.results[Combination(2, 4)].zeta_cm != pytest.approx(a.results[Combination(2, 4)].zeta_cm, abs=1e-9)


class FailingClassifier(RecordingClassifier):
    """Fails to train on 4-feature inputs (and works on the parent's 2-feature warm-up)."""

    def __init__(self, **params: Any) -> None:
        super().__init__([], **params)

    def fit(self, X: np.ndarray, y: np.ndarray) -> RecordingClassifier:
        if X.shape[1] == 4:
            raise ValueError("stand-in network refuses 4 features")
        return super().fit(X, y)


def test_worker_failure_surfaces(synth: Dataset) -> None:
    cfg = EvalConfig(combinations=(Combination(2, 0), Combination(2, 2)))
    with pytest.raises(ValueError, match="refuses 4 features"):
        evaluate(synth, cfg, jobs=2, factory=FailingClassifier)


def test_missing_modality_and_missing_cells(synth: Dataset) -> None:
    n = 200
    V = synth.V[:n].copy()
    V[:] = np.nan
    S = synth.S[:n].copy()
    S[5, 3] = np.nan  # a missing S4 reading
    ds = Dataset(synth.t_s[:n], synth.pose[:n], S, V, synth.ir[:n], synth.d_raw_m[:n], synth.d_m[:n])
    mask, kept, skipped = usable_rows(ds, ALL_COMBINATIONS)
    assert kept == tuple(c for c in ALL_COMBINATIONS if c.n_visual == 0)
    assert len(skipped) == 12 and mask.sum() == n - 1
    res = evaluate(ds, EvalConfig(combinations=(Combination(2, 0), Combination(2, 2))))
    assert res.n_dropped == 1 and res.skipped == (Combination(2, 2),)
    assert set(res.results) == {Combination(2, 0)}


def test_report_files_have_exact_layout(result: EvalResult, tmp_path: Path) -> None:
    write_report(result, tmp_path)
    rows = (tmp_path / "table1.csv").read_text().splitlines()
    assert rows[0] == "visual,sonar0,sonar2,sonar4,sonar8"
    assert [r.split(",")[0] for r in rows[1:]] == ["0", "2", "4", "8"]
    cells = [r.split(",")[1:] for r in rows[1:]]
    assert cells[0][0] == ""  # the empty 0 + 0 cell
    for v_i, v in enumerate((0, 2, 4, 8)):
        for s_i, s in enumerate((0, 2, 4, 8)):
            if v == s == 0:
                continue
            assert float(cells[v_i][s_i]) == pytest.approx(result.results[Combination(s, v)].zeta_cm, abs=0.005)
    base = (tmp_path / "baselines.csv").read_text().splitlines()
    assert base[0] == "name,zeta_cm"
    assert [b.split(",")[0] for b in base[1:]] == ["min_s4_s5", "s4", "s5"]
    assert float(base[1].split(",")[1]) == pytest.approx(result.baselines["min_s4_s5"], abs=0.005)
    md = (tmp_path / "table1.md").read_text()
    best = result.best()
    assert f"**{result.results[best].zeta_cm:.1f}**" in md
    assert (tmp_path / "table1_range.csv").read_text().splitlines()[0] == rows[0]
    assert len((tmp_path / "results.csv").read_text().splitlines()) == 16


def test_pruning_curve_removes_categories(synth: Dataset) -> None:
    points = pruning_curve(synth, Combination(2, 4), EvalConfig(seed=3), min_counts=(1, 2, 4))
    assert [p.min_count for p in points] == [1, 2, 4]
    cats = [p.categories for p in points]
    assert cats[0] > cats[1] > cats[2] > 0
    assert all(math.isfinite(p.zeta_cm) and p.zeta_cm > 0 for p in points)


def test_eval_cli_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = synthdata.write_csv(tmp_path / "synth.csv", N, seed=7)
    out = tmp_path / "out"
    status = main(["-q", "eval", str(data), "--out", str(out), "--jobs", "1", "--seed", "3", "--combine", "mean"])
    assert status == 0
    captured = capsys.readouterr()
    assert "Table 1" in captured.out and "min(S4, S5)" in captured.out
    assert "75/75" in captured.err  # the progress bar
    assert (out / "table1.csv").read_text().splitlines()[0] == "visual,sonar0,sonar2,sonar4,sonar8"
    assert (out / "baselines.csv").read_text().splitlines()[0] == "name,zeta_cm"
    for name in ("fig3a_bin_counts.png", "fig3b_sector_counts.png", "fig4a_sector_error_s4.png",
                 "fig5a_sector_error_min_s4_s5.png", "fig6a_sector_error_best_fusion.png",
                 "fig5b_6b_error_vs_distance.png", "fig4_signed_error_s4_s5.png", "categories.png", "pruning.png"):
        assert (out / name).read_bytes()[:8] == PNG_MAGIC, name


def test_eval_cli_rejects_bad_dataset(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,x_m\n1,2\n")
    assert main(["-q", "eval", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "header does not match" in capsys.readouterr().err
    tiny = synthdata.write_csv(tmp_path / "tiny.csv", 3, seed=0)
    assert main(["-q", "eval", str(tiny), "--no-figures"]) == 2
    assert "at least 5 samples" in capsys.readouterr().err


def test_progress_bar_reports_done_total_and_eta() -> None:
    from b14d.commands.eval import ProgressBar

    stream = io.StringIO()
    bar = ProgressBar("eval", stream=stream)
    for done in range(21):
        bar(done, 20)
    lines = stream.getvalue().splitlines()
    assert len(lines) == 11  # not a tty: one line per 10 %
    assert "0/20" in lines[0] and "20/20" in lines[-1] and "ETA" in lines[5]


def _run(start_t: float, n: int, ir: int) -> list[Sample]:
    return [Sample(start_t + i, 0.0, 0.0, 0.0, (1.0,) * 16, (0.5,) * 8, ir, 0.1 + 0.2 * (n - 1 - i),
                   0.1 + 0.2 * (n - 1 - i)) for i in range(n)]


def test_collection_summary_files(tmp_path: Path) -> None:
    path = tmp_path / "coll.csv"
    with DatasetWriter(path) as w:
        for k, (n, ir) in enumerate([(5, 4), (3, 4), (8, 1), (2, 8)]):
            w.append_run(_run(100.0 * k, n, ir))
    ds = read_dataset(path)
    assert estimate_runs(ds) == 4
    summary = CollectionSummary(samples=len(ds), runs=4, discards={"bumper": 2, "short_run": 1}, elapsed_s=60.0)
    assert "discarded: 3" in summary.format() and "bumper: 2" in summary.format()
    paths = write_summary(path, summary, dataset=ds)
    assert paths == {**summary_paths(path), "sectors": tmp_path / "coll_impact_angles_sectors.png"}
    info = json.loads(paths["json"].read_text())
    assert info["samples"] == 18 and info["runs"] == 4 and info["discards"] == {"bumper": 2, "short_run": 1}
    assert info["impact_counts"]["I4"] == 8 and info["impact_counts"]["I1"] == 8 and info["impact_counts"]["I8"] == 2
    for key in ("distances", "impact_angles", "sectors"):
        assert paths[key].read_bytes()[:8] == PNG_MAGIC
    # Without a summary, it is derived from the file.
    info2 = json.loads(write_summary(path)["json"].read_text())
    assert info2["runs"] == 4 and info2["discarded"] == 0
