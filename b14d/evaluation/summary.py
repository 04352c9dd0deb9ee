"""The short summary at the end of a collection (issue 6 item 6; paper 000 figure 3).

:func:`write_summary` writes, next to the dataset ``DIR/NAME.csv``:

- ``NAME_summary.json``: ``{"samples", "runs", "discards": {reason: count}, "discarded", "elapsed_s",
  "distance_m": {"min", "max", "mean"}, "impact_counts": {"I1": n, …}}``;
- ``NAME_distances.png``: samples per distance bin (figure 3a, column width = bin width);
- ``NAME_impact_angles.png``: samples per impact angle I1…I8;
- ``NAME_impact_angles_sectors.png``: the sector plot of figure 3(b), samples by distance bin × impact angle.

The collector knows its runs and discards and passes them in; for a file alone, :func:`estimate_runs`
counts runs from the rows (a run's snapshots approach the wall, so its distances decrease; a new run
starts where the distance does not decrease or the impact IR changes).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from b14d.dataset import Dataset, read_dataset


@dataclass(frozen=True)
class CollectionSummary:
    """Counts of a collection. ``discards`` maps a reason (e.g. ``"bumper"``, ``"short_run"``) to a count."""

    samples: int
    runs: int
    discards: Mapping[str, int] = field(default_factory=dict)
    elapsed_s: float | None = None

    @property
    def discarded(self) -> int:
        return sum(self.discards.values())

    def format(self) -> str:
        """Human-readable lines for the end of ``b14d collect``."""
        lines = [f"samples: {self.samples}", f"runs: {self.runs}"]
        if self.elapsed_s is not None and self.elapsed_s > 0:
            lines.append(f"elapsed: {self.elapsed_s:.1f} s ({self.samples / self.elapsed_s * 60:.0f} samples/min)")
        if self.discards:
            lines.append(f"discarded: {self.discarded}")
            lines += [f"  {reason}: {count}" for reason, count in sorted(self.discards.items())]
        else:
            lines.append("discarded: 0")
        return "\n".join(lines)


def estimate_runs(ds: Dataset) -> int:
    """Number of runs in a file, from the rows alone (see the module docstring)."""
    n = len(ds)
    if n == 0:
        return 0
    d = ds.d_raw_m
    new_run = (d[1:] >= d[:-1]) | (ds.ir[1:] != ds.ir[:-1])
    return 1 + int(np.count_nonzero(new_run))


def summarize_dataset(ds: Dataset, *, runs: int | None = None, discards: Mapping[str, int] | None = None,
                      elapsed_s: float | None = None) -> CollectionSummary:
    """A summary of a dataset; ``runs`` defaults to :func:`estimate_runs`."""
    return CollectionSummary(len(ds), estimate_runs(ds) if runs is None else runs, dict(discards or {}), elapsed_s)


def summary_paths(csv_path: str | Path) -> dict[str, Path]:
    """Where :func:`write_summary` puts its files for a dataset path."""
    p = Path(csv_path)
    stem = p.with_suffix("") if p.suffix == ".csv" else p
    return {"json": Path(f"{stem}_summary.json"), "distances": Path(f"{stem}_distances.png"),
            "impact_angles": Path(f"{stem}_impact_angles.png")}


def write_summary(csv_path: str | Path, summary: CollectionSummary | None = None, *,
                  dataset: Dataset | None = None, d_max_m: float = 3.25, n_bins: int = 20) -> dict[str, Path]:
    """Write the summary JSON and the two histogram PNGs next to ``csv_path``; returns their paths.

    ``dataset`` defaults to reading ``csv_path``; ``summary`` to :func:`summarize_dataset` of it.
    Bins follow paper 000 section 2.2 (edges ``d_max·(i/n)²``), as :class:`b14d.artmap.DistanceBins`.
    """
    from b14d.evaluation.figures import _figure, _save, plot_bin_counts, plot_sectors, sector_matrix

    ds = dataset if dataset is not None else read_dataset(csv_path)
    summ = summary if summary is not None else summarize_dataset(ds)
    paths = summary_paths(csv_path)
    edges = d_max_m * (np.arange(n_bins + 1) / n_bins) ** 2
    impact = np.bincount(ds.ir[(ds.ir >= 1) & (ds.ir <= 8)], minlength=9)[1:]
    info = {
        "samples": summ.samples,
        "runs": summ.runs,
        "discards": dict(summ.discards),
        "discarded": summ.discarded,
        "elapsed_s": summ.elapsed_s,
        "distance_m": _stats(ds.d_m),
        "impact_counts": {f"I{k + 1}": int(c) for k, c in enumerate(impact)},
    }
    paths["json"].write_text(json.dumps(info, indent=2) + "\n", encoding="utf-8")
    plot_bin_counts(ds.d_m, edges, paths["distances"], title=f"Samples per distance bin ({len(ds)} samples)")

    fig = _figure(6, 4)
    ax = fig.add_subplot()
    ax.bar(np.arange(1, 9), impact, color="0.7", edgecolor="black")
    ax.set_xticks(np.arange(1, 9), labels=[f"I{k}" for k in range(1, 9)])
    ax.set_xlabel("impact IR (I1 leftmost)")
    ax.set_ylabel("samples")
    ax.set_title("Samples per impact angle")
    _save(fig, paths["impact_angles"])
    if len(ds):
        counts, _ = sector_matrix(ds.d_m, ds.ir, edges)
        sector_path = paths["impact_angles"].with_name(paths["impact_angles"].stem + "_sectors.png")
        plot_sectors(counts, edges, sector_path, title="Samples by distance bin and impact angle", label="samples")
        paths["sectors"] = sector_path
    return paths


def _stats(d: np.ndarray) -> dict[str, float | None]:
    if d.size == 0:
        return {"min": None, "max": None, "mean": None}
    return {k: (float(v) if math.isfinite(float(v)) else None)
            for k, v in (("min", d.min()), ("max", d.max()), ("mean", d.mean()))}
