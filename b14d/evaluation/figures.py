"""Figures like paper 000's figures 3–6 and 12, as PNG files (matplotlib, Agg backend, chosen at call time).

- :func:`plot_bin_counts` — samples per distance bin, column width = bin width (figure 3a);
- :func:`plot_sectors` — the semicircle sector plot: one ring per distance bin (radii at the bin edges,
  so the nonlinear binning shows), one sector per impact angle I1 (left) … I8 (right), coloured by a value
  per cell: sample counts (figure 3b) or mean absolute error (figures 4a, 5a, 6a); unsampled cells blank;
- :func:`plot_error_vs_distance` — absolute error per sample (dots), and per distance bin its mean with
  one-standard-deviation error bars, for several predictors side by side (figures 5b, 6b);
- :func:`plot_signed_error_by_angle` — figure 4's dot plots of signed error, one panel per impact angle;
- :func:`plot_categories` — categories per network for every input combination;
- :func:`plot_pruning` — ζ and the categories left versus the instance-count threshold (section 5.3).

Only the object-oriented ``Figure`` API is used (no pyplot state): figures are closed by going out of scope.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from b14d.evaluation.crossval import EvalResult, PruningPoint

F64 = npt.NDArray[np.float64]
N_IMPACT = 8


def _figure(width_in: float, height_in: float, *, margins: tuple[float, float, float, float] = (0.1, 0.12, 0.9, 0.9)
            ) -> Figure:
    """A figure with fixed margins (left, bottom, right, top): a layout engine would draw everything twice."""
    import matplotlib

    matplotlib.use("Agg")  # at call time, never at import: no GUI backend, safe in a daemon
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=90)
    left, bottom, right, top = margins
    fig.subplots_adjust(left=left, bottom=bottom, right=right, top=top)
    return fig


def _save(fig: Figure, path: str | Path) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, format="png")
    return p


def bin_of(d_m: F64, edges_m: F64) -> npt.NDArray[np.int64]:
    """Distance bin of each value for plotting (values beyond the last edge go to the last bin)."""
    n_bins = len(edges_m) - 1
    return np.clip(np.searchsorted(edges_m, d_m, side="right") - 1, 0, n_bins - 1).astype(np.int64)


def sector_matrix(d_m: F64, ir: npt.NDArray[np.int64], edges_m: F64, values: F64 | None = None
                  ) -> tuple[F64, npt.NDArray[np.int64]]:
    """(per-cell mean of ``values`` — or counts when None —, per-cell counts), shape (n_bins, 8).

    Cells without samples are NaN in the first array; rows with an unknown ``ir`` (0) are left out.
    """
    n_bins = len(edges_m) - 1
    ok = (ir >= 1) & (ir <= N_IMPACT)
    b, a = bin_of(d_m[ok], edges_m), ir[ok] - 1
    counts = np.zeros((n_bins, N_IMPACT), dtype=np.int64)
    np.add.at(counts, (b, a), 1)
    if values is None:
        return np.where(counts > 0, counts.astype(np.float64), np.nan), counts
    sums = np.zeros((n_bins, N_IMPACT))
    np.add.at(sums, (b, a), values[ok])
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(counts > 0, sums / np.maximum(counts, 1), np.nan), counts


def plot_bin_counts(d_m: F64, edges_m: F64, path: str | Path, *, title: str = "Samples per distance bin") -> Path:
    """Figure 3(a): the number of samples per distance bin; column width = bin width."""
    counts = np.bincount(bin_of(d_m, edges_m), minlength=len(edges_m) - 1)
    fig = _figure(7, 4)
    ax = fig.add_subplot()
    widths = np.diff(edges_m) * 100
    ax.bar(edges_m[:-1] * 100, counts, width=widths, align="edge", edgecolor="black", color="0.7")
    ax.set_xlabel("distance (cm)")
    ax.set_ylabel("samples")
    ax.set_xlim(0, edges_m[-1] * 100)
    ax.set_title(title)
    return _save(fig, path)


def plot_sectors(cell_values: F64, edges_m: F64, path: str | Path, *, title: str, label: str,
                 vmax: float | None = None, cmap: str = "viridis") -> Path:
    """Semicircle sector plot: ring i spans the distance bin [edges_m[i], edges_m[i+1]), sector k the impact
    angle I(k+1) (I1 leftmost). ``cell_values`` is (n_bins, 8); NaN cells are not drawn."""
    from matplotlib import colormaps
    from matplotlib.colors import Normalize

    n_bins = len(edges_m) - 1
    if cell_values.shape != (n_bins, N_IMPACT):
        raise ValueError(f"cell_values must be ({n_bins}, {N_IMPACT}), got {cell_values.shape}")
    fig = _figure(7, 4.4)
    from matplotlib.projections.polar import PolarAxes

    ax = fig.add_axes((0.04, 0.2, 0.92, 0.7), projection="polar")
    assert isinstance(ax, PolarAxes)
    ax.set_thetamin(0)
    ax.set_thetamax(180)
    finite = cell_values[np.isfinite(cell_values)]
    top = vmax if vmax is not None else (float(finite.max()) if finite.size else 1.0)
    norm = Normalize(vmin=0.0, vmax=top if top > 0 else 1.0)
    colours = colormaps[cmap]
    width = math.pi / N_IMPACT
    radii = edges_m * 100
    # One QuadMesh (not 160 patches: ~50x faster to draw); each sector split into arcs of 5.6 deg so the
    # straight quad edges follow the circle.
    sub = 4
    theta_edges = math.pi - np.arange(N_IMPACT * sub + 1) * (width / sub)  # I1 at the left end
    fine = np.ma.masked_invalid(np.repeat(cell_values, sub, axis=1))
    ax.pcolormesh(theta_edges, radii, fine, cmap=colours, norm=norm, shading="flat")
    for i in range(N_IMPACT + 1):  # sector borders
        ax.plot([math.pi - i * width] * 2, [0, radii[-1]], color="white", lw=0.6)
    ax.set_rmax(radii[-1])
    ax.set_xticks([math.pi - (k + 0.5) * width for k in range(N_IMPACT)],
                  labels=[f"I{k + 1}" for k in range(N_IMPACT)])
    ax.set_rticks([r for r in (100, 200, 300) if r < radii[-1]])
    ax.set_yticklabels([f"{r // 100} m" for r in (100, 200, 300) if r < radii[-1]], fontsize=7)
    ax.grid(alpha=0.3)
    ax.set_title(title)
    from matplotlib.cm import ScalarMappable

    cax = fig.add_axes((0.25, 0.12, 0.5, 0.035))
    fig.colorbar(ScalarMappable(norm=norm, cmap=colours), cax=cax, orientation="horizontal", label=label)
    return _save(fig, path)


def plot_error_vs_distance(d_m: F64, predictions: Mapping[str, F64], edges_m: F64, path: str | Path, *,
                           title: str = "Absolute error by distance") -> Path:
    """Figures 5(b)/6(b): |error| per sample (dots) and per-bin mean ± one standard deviation, one panel each."""
    names = list(predictions)
    fig = _figure(5.0 * len(names), 4, margins=(0.08, 0.12, 0.98, 0.85))
    axes = fig.subplots(1, len(names), sharey=True, squeeze=False)[0]
    b = bin_of(d_m, edges_m)
    n_bins = len(edges_m) - 1
    centres = (edges_m[:-1] + edges_m[1:]) / 2 * 100
    for ax, name in zip(axes, names, strict=True):
        err = np.abs(predictions[name] - d_m) * 100
        ax.plot(d_m * 100, err, ".", ms=1.5, color="0.6", alpha=0.5, rasterized=True)
        means = np.full(n_bins, np.nan)
        stds = np.full(n_bins, np.nan)
        for i in range(n_bins):
            sel = err[b == i]
            if sel.size:
                means[i], stds[i] = sel.mean(), sel.std()
        ax.errorbar(centres, means, yerr=stds, fmt="o:", color="black", ms=3, capsize=2)
        ax.set_title(f"{name}: ζ = {err.mean():.1f} cm")
        ax.set_xlabel("recorded distance (cm)")
        ax.set_xlim(0, edges_m[-1] * 100)
    axes[0].set_ylabel("absolute error (cm)")
    fig.suptitle(title)
    return _save(fig, path)


def plot_signed_error_by_angle(d_m: F64, predictions: Mapping[str, F64], ir: npt.NDArray[np.int64],
                               path: str | Path) -> Path:
    """Figure 4's small dot plots: predicted minus recorded distance against distance, one panel per impact
    angle I1…I8 (left to right), one row per predictor; axes [0, 325] × [−200, 300] cm as in the paper."""
    names = list(predictions)
    fig = _figure(12, 1.7 * len(names) + 0.6, margins=(0.06, 0.16 if len(names) == 1 else 0.1, 0.99, 0.88))
    axes = fig.subplots(len(names), N_IMPACT, sharex=True, sharey=True, squeeze=False)
    for row, name in enumerate(names):
        err = (predictions[name] - d_m) * 100
        for k in range(N_IMPACT):
            ax = axes[row][k]
            sel = ir == k + 1
            ax.plot(d_m[sel] * 100, err[sel], ".", ms=1.2, color="black", rasterized=True)
            ax.axhline(0.0, color="0.5", lw=0.6)
            ax.set_xlim(0, 325)
            ax.set_ylim(-200, 300)
            ax.tick_params(labelsize=6)
            if row == 0:
                ax.set_title(f"I{k + 1}", fontsize=8)
        axes[row][0].set_ylabel(f"{name}\npred − rec (cm)", fontsize=7)
    fig.suptitle("Signed error by impact angle (x: recorded distance, cm)", fontsize=9)
    return _save(fig, path)


def plot_categories(result: EvalResult, path: str | Path) -> Path:
    """Mean categories per network (bars) and ζ (line) for every combination."""
    combos = sorted(result.results, key=lambda c: (c.n_visual, c.n_sonar))
    cats = [float(result.results[c].n_categories.mean()) for c in combos]
    zetas = [result.results[c].zeta_cm for c in combos]
    fig = _figure(8, 4, margins=(0.08, 0.22, 0.92, 0.92))
    ax = fig.add_subplot()
    x = np.arange(len(combos))
    ax.bar(x, cats, color="0.7", edgecolor="black")
    ax.set_xticks(x, labels=[c.name for c in combos], rotation=60)
    ax.set_ylabel("categories per network")
    ax2 = ax.twinx()
    ax2.plot(x, zetas, "o-", color="tab:red")
    ax2.set_ylabel("ζ (cm)", color="tab:red")
    ax.set_title("Categories and error per input combination")
    return _save(fig, path)


def plot_pruning(points: Sequence[PruningPoint], path: str | Path, *, title: str) -> Path:
    """ζ (bin-centre and continuous outputs) and categories left versus the instance-count threshold."""
    mc = [p.min_count for p in points]
    fig = _figure(6, 4, margins=(0.11, 0.12, 0.87, 0.92))
    ax = fig.add_subplot()
    ax.plot(mc, [p.zeta_cm for p in points], "o-", color="tab:red", label="ζ, bin centre")
    ax.plot(mc, [p.zeta_range_cm for p in points], "s--", color="tab:orange", label="ζ, continuous")
    ax.set_xlabel("instance-count threshold (min_count)")
    ax.set_ylabel("ζ (cm)")
    ax.legend(loc="upper left")
    ax2 = ax.twinx()
    ax2.plot(mc, [p.categories for p in points], "^-", color="tab:blue")
    ax2.set_ylabel("categories (all voters)", color="tab:blue")
    ax.set_title(title)
    return _save(fig, path)


def write_figures(result: EvalResult, out_dir: str | Path, edges_m: F64, *,
                  pruning: Sequence[PruningPoint] | None = None, pruning_combo: str = "") -> list[Path]:
    """All evaluation figures into ``out_dir``; returns the paths written."""
    out = Path(out_dir)
    d, ir = result.d_m, result.ir
    written = [plot_bin_counts(d, edges_m, out / "fig3a_bin_counts.png")]
    counts, _ = sector_matrix(d, ir, edges_m)
    written.append(plot_sectors(counts, edges_m, out / "fig3b_sector_counts.png",
                                title="Samples by distance bin and impact angle", label="samples"))
    preds: dict[str, F64] = {}
    errors: dict[str, Any] = {}
    if result.baselines:
        for name, fname, label in (("s4", "fig4a_sector_error_s4.png", "S4"),
                                   ("s5", "fig4b_sector_error_s5.png", "S5"),
                                   ("min_s4_s5", "fig5a_sector_error_min_s4_s5.png", "min(S4, S5)")):
            p = result.baseline_prediction(name)
            errors[label] = (fname, np.abs(p - d) * 100)
        preds["min(S4, S5)"] = result.baseline_prediction("min_s4_s5")
    if result.results:
        best = result.best_fusion()
        bp = result.results[best].pred_bin_m
        errors[f"ARTMAP {best.name}"] = ("fig6a_sector_error_best_fusion.png", np.abs(bp - d) * 100)
        preds[f"ARTMAP {best.name}"] = bp
    cell_sets = {label: sector_matrix(d, ir, edges_m, err)[0] for label, (_, err) in errors.items()}
    finite = [m[np.isfinite(m)] for m in cell_sets.values()]
    shared_vmax = max((float(np.percentile(f, 98)) for f in finite if f.size), default=1.0)
    for label, (fname, _) in errors.items():
        written.append(plot_sectors(cell_sets[label], edges_m, out / fname, title=f"Mean absolute error: {label}",
                                    label="mean |error| (cm)", vmax=shared_vmax, cmap="magma_r"))
    if preds:
        written.append(plot_error_vs_distance(d, preds, edges_m, out / "fig5b_6b_error_vs_distance.png"))
    if result.baselines:
        written.append(plot_signed_error_by_angle(
            d, {"S4": result.baseline_prediction("s4"), "S5": result.baseline_prediction("s5")}, ir,
            out / "fig4_signed_error_s4_s5.png"))
    if result.results:
        written.append(plot_categories(result, out / "categories.png"))
    if pruning:
        written.append(plot_pruning(pruning, out / "pruning.png",
                                    title=f"Instance-count pruning ({pruning_combo})" if pruning_combo
                                    else "Instance-count pruning"))
    return written
