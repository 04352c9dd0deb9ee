"""Table 1 of paper 000 from an :class:`~b14d.evaluation.crossval.EvalResult`: printed, Markdown and CSV.

Files written by :func:`write_report` into ``DIR`` (the CSV layouts are a contract):

- ``table1.csv``: header ``visual,sonar0,sonar2,sonar4,sonar8``; one row per visual count 0, 2, 4, 8; cells
  ζ in cm (bin-centre output, as the paper), two decimals; the 0 + 0 cell and combinations not evaluated
  are empty.
- ``table1.md``: the same laid out like the paper (best cell in bold), plus the continuous-range table.
- ``table1_range.csv``: as ``table1.csv`` for the continuous-range output (beyond the paper).
- ``baselines.csv``: header ``name,zeta_cm``; rows ``min_s4_s5``, ``s4``, ``s5``.
- ``results.csv``: one row per combination: ``combination,n_sonar,n_visual,zeta_cm,zeta_range_cm,
  categories_mean,categories_voters_mean`` (categories of one network, and summed over one fold's voters).
"""

from __future__ import annotations

import csv
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from b14d.evaluation.crossval import BASELINES, SENSOR_COUNTS, Combination, CombinationResult, EvalResult

TABLE_HEADER: tuple[str, ...] = ("visual", *(f"sonar{s}" for s in SENSOR_COUNTS))
BASELINE_LABELS = {"min_s4_s5": "min(S4, S5)", "s4": "S4", "s5": "S5"}

# Paper 000 Table 1 (cm), for side-by-side printing: (visual, sonar) -> ζ.
PAPER_TABLE1: dict[tuple[int, int], float] = {
    (0, 2): 31.1, (0, 4): 15.5, (0, 8): 13.1,
    (2, 0): 34.7, (2, 2): 12.6, (2, 4): 11.2, (2, 8): 11.1,
    (4, 0): 25.0, (4, 2): 10.3, (4, 4): 10.5, (4, 8): 10.7,
    (8, 0): 16.7, (8, 2): 10.6, (8, 4): 10.7, (8, 8): 10.7,
}

Metric = Callable[[CombinationResult], float]


def _bin_metric(r: CombinationResult) -> float:
    return r.zeta_cm


def _range_metric(r: CombinationResult) -> float:
    return r.zeta_range_cm


def table_cells(result: EvalResult, metric: Metric = _bin_metric) -> dict[tuple[int, int], float]:
    """(visual, sonar) -> ζ (cm) of every evaluated combination."""
    return {(c.n_visual, c.n_sonar): metric(r) for c, r in result.results.items()}


def format_table(cells: dict[tuple[int, int], float], *, title: str = "", decimals: int = 1) -> str:
    """A plain-text table laid out like the paper's Table 1 (visual rows × sonar columns)."""
    lines = [title] if title else []
    lines.append(f"{'':>10}{'Sonar':^32}")
    lines.append(f"{'':>10}" + "".join(f"{s:>8}" for s in SENSOR_COUNTS))
    for v in SENSOR_COUNTS:
        label = "Visual  " if v == 0 else ""
        row = "".join(f"{cells[(v, s)]:>8.{decimals}f}" if (v, s) in cells else f"{'':>8}" for s in SENSOR_COUNTS)
        lines.append(f"{label:>8}{v:>2}{row}")
    return "\n".join(lines)


def format_markdown(cells: dict[tuple[int, int], float], *, decimals: int = 1) -> str:
    """A Markdown table, best (lowest) cell in bold."""
    best = min(cells, key=lambda k: cells[k]) if cells else None
    out = ["| Visual \\ Sonar | " + " | ".join(str(s) for s in SENSOR_COUNTS) + " |",
           "|---:|" + "---:|" * len(SENSOR_COUNTS)]
    for v in SENSOR_COUNTS:
        row = []
        for s in SENSOR_COUNTS:
            if (v, s) not in cells:
                row.append("")
                continue
            text = f"{cells[(v, s)]:.{decimals}f}"
            row.append(f"**{text}**" if (v, s) == best else text)
        out.append(f"| {v} | " + " | ".join(row) + " |")
    return "\n".join(out)


def format_baselines(result: EvalResult) -> str:
    return "\n".join(f"{BASELINE_LABELS[n]:>12}: {result.baselines[n]:6.1f} cm" for n in BASELINES
                     if n in result.baselines)


def format_report(result: EvalResult, *, with_paper: bool = True) -> str:
    """The printed report: Table 1 (paper's bin-centre output), the continuous-range table, the baselines."""
    cfg = result.config
    parts = [
        f"{result.n_samples} samples ({result.n_dropped} dropped), {cfg.n_folds}-fold cross-validation x "
        f"{cfg.n_orderings} orderings, {cfg.combine} of votes, target {cfg.target}, seed {cfg.seed}, "
        f"network {_params_text(cfg.network_params)}",
        format_table(table_cells(result), title="Table 1: average absolute error (cm), bin-centre output"),
        format_table(table_cells(result, _range_metric), title="Continuous-range output (cm)"),
    ]
    if with_paper:
        parts.append(format_table(PAPER_TABLE1, title="Paper 000 Table 1 (cm), for comparison"))
    if result.baselines:
        parts.append("Raw sonar baselines:\n" + format_baselines(result))
    if result.results:
        best, fusion = result.best(), result.best_fusion()
        parts.append(f"Best: {best.name} {result.results[best].zeta_cm:.1f} cm; best fusion: {fusion.name} "
                     f"{result.results[fusion].zeta_cm:.1f} cm")
    if result.skipped:
        parts.append("Not evaluated (modality missing): " + ", ".join(c.name for c in result.skipped))
    return "\n\n".join(parts)


def _write_table_csv(path: Path, cells: dict[tuple[int, int], float]) -> None:
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(TABLE_HEADER)
        for v in SENSOR_COUNTS:
            w.writerow([v, *(f"{cells[(v, s)]:.2f}" if (v, s) in cells else "" for s in SENSOR_COUNTS)])


def write_report(result: EvalResult, out_dir: str | Path) -> list[Path]:
    """Write the table and baseline files (see the module docstring); returns their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cells, range_cells = table_cells(result), table_cells(result, _range_metric)
    written = []

    p = out / "table1.csv"
    _write_table_csv(p, cells)
    written.append(p)
    p = out / "table1_range.csv"
    _write_table_csv(p, range_cells)
    written.append(p)

    p = out / "table1.md"
    cfg = result.config
    md = [
        "# Table 1: average absolute error ζ (cm) for the fused combinations of sonar and visual sensors",
        "",
        f"{result.n_samples} samples, {cfg.n_folds}-fold cross-validation × {cfg.n_orderings} orderings "
        f"({cfg.n_folds * cfg.n_orderings} networks per combination), {cfg.combine} of the votes, "
        f"target `{cfg.target}`, seed {cfg.seed}, network {_params_text(cfg.network_params)}. "
        "Output: centre of the predicted distance bin (as the paper).",
        "",
        format_markdown(cells),
        "",
        "## Continuous-range output (score-weighted mean of bin centres)",
        "",
        format_markdown(range_cells),
        "",
        "## Raw sonar baselines",
        "",
        "| name | ζ (cm) |",
        "|---|---:|",
        *(f"| {BASELINE_LABELS[n]} | {result.baselines[n]:.1f} |" for n in BASELINES if n in result.baselines),
        "",
        "## Paper 000, Table 1 (for comparison)",
        "",
        format_markdown(PAPER_TABLE1),
        "",
    ]
    p.write_text("\n".join(md), encoding="utf-8")
    written.append(p)

    p = out / "baselines.csv"
    with p.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(("name", "zeta_cm"))
        for name in BASELINES:
            w.writerow((name, f"{result.baselines[name]:.2f}" if name in result.baselines else ""))
    written.append(p)

    p = out / "results.csv"
    with p.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(("combination", "n_sonar", "n_visual", "zeta_cm", "zeta_range_cm", "categories_mean",
                    "categories_voters_mean"))
        for c in sorted(result.results, key=_table_order):
            r = result.results[c]
            w.writerow((c.name, c.n_sonar, c.n_visual, f"{r.zeta_cm:.2f}", f"{r.zeta_range_cm:.2f}",
                        f"{r.n_categories.mean():.1f}", f"{r.n_categories.sum(axis=1).mean():.1f}"))
    written.append(p)
    return written


def _params_text(params: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={v}" for k, v in sorted(params.items())) if params else "defaults"


def _table_order(c: Combination) -> tuple[int, int]:
    return (c.n_visual, c.n_sonar)
