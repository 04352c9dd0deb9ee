"""Cross-validated evaluation of the ARTMAP virtual range sensor: paper 000 section 3 (Table 1).

Procedure (section 3.2), for each of the fifteen input combinations {0, 2, 4, 8 sonars} × {0, 2, 4, 8 visual}
(central sensors first: 2 = S4, S5; 4 = S3…S6; 8 = S1…S8; likewise V):

- the usable rows are split once, at random (``seed``), into five disjoint partitions; each in turn is the
  test set while the other four train;
- for every fold, five networks are trained, each on its own random ordering of the training set
  (``n_orderings``); the orderings depend on (seed, fold, voter) only, so every combination sees the very
  same folds and orderings and the table compares inputs, not luck;
- a network's predicted distance is the centre of its predicted distance bin (the paper's output, used for
  the table) and, beyond the paper, the continuous range: the score-weighted mean of the bin centres;
  the five networks' predictions are averaged (``combine="mean"``, the paper) or their median taken;
- ζ = mean absolute error against the recorded distance, in centimetres (equation 1).

Targets are the :class:`~b14d.artmap.DistanceBins` bins of ``d_m`` (or ``d_raw_m``); sonar inputs are scaled
by :func:`~b14d.artmap.scale_sonar` (clip at 6 m, divide by 6); visual sonar is already in [0, 1].
The raw baselines ``min(S4, S5)``, ``S4`` and ``S5`` predict the sonar reading itself (section 3.4–3.5).

Rows with a missing reading in a used column are dropped (counted in ``EvalResult.n_dropped``); a modality
absent from the whole file drops the combinations that need it instead of every row.

Work is split into (combination, fold) tasks, run inline or on a ``ProcessPoolExecutor`` (``jobs``); results
do not depend on ``jobs``.
"""

from __future__ import annotations

import copy
import logging
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

import numpy as np
import numpy.typing as npt

from b14d.dataset import Dataset

logger = logging.getLogger(__name__)

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
Combine = Literal["mean", "median"]
Target = Literal["d", "d_raw"]
ProgressFn = Callable[[int, int], None]

SENSOR_COUNTS: tuple[int, ...] = (0, 2, 4, 8)
# 1-based sensor numbers, central first (paper section 3.1).
CENTRAL_SENSORS: Mapping[int, tuple[int, ...]] = {0: (), 2: (4, 5), 4: (3, 4, 5, 6), 8: (1, 2, 3, 4, 5, 6, 7, 8)}
BASELINES: tuple[str, ...] = ("min_s4_s5", "s4", "s5")


class Classifier(Protocol):
    """What the evaluation needs of a network (``b14d.artmap.FuzzyARTMAP`` satisfies it)."""

    @property
    def classes_(self) -> Any: ...

    @property
    def n_categories_(self) -> int: ...

    def fit(self, X: Any, y: Any) -> Any: ...

    def predict_proba(self, X: Any) -> Any: ...


ModelFactory = Callable[..., Classifier]


@dataclass(frozen=True, order=True)
class Combination:
    """An input combination: the ``n_sonar`` central sonars and ``n_visual`` central visual sonars."""

    n_sonar: int
    n_visual: int

    def __post_init__(self) -> None:
        if self.n_sonar not in CENTRAL_SENSORS or self.n_visual not in CENTRAL_SENSORS:
            raise ValueError(f"sensor counts must be in {SENSOR_COUNTS}, got {self.n_sonar}, {self.n_visual}")
        if self.n_sonar == 0 and self.n_visual == 0:
            raise ValueError("a combination needs at least one input")

    @property
    def name(self) -> str:
        """The paper's notation: ``2S``, ``4V``, ``2S+4V``."""
        parts = [f"{self.n_sonar}S"] if self.n_sonar else []
        if self.n_visual:
            parts.append(f"{self.n_visual}V")
        return "+".join(parts)

    @property
    def sonar_numbers(self) -> tuple[int, ...]:
        return CENTRAL_SENSORS[self.n_sonar]

    @property
    def visual_numbers(self) -> tuple[int, ...]:
        return CENTRAL_SENSORS[self.n_visual]

    def inputs(self, S: F64, V: F64, *, sonar_max_m: float = 6.0) -> npt.NDArray[np.float32]:
        """The network input matrix (n, n_sonar + n_visual) in [0, 1]: scaled sonar columns, then visual."""
        from b14d.artmap import scale_sonar

        cols: list[npt.NDArray[Any]] = []
        if self.n_sonar:
            idx = [k - 1 for k in self.sonar_numbers]
            cols.append(np.asarray(scale_sonar(S[:, idx], max_m=sonar_max_m), dtype=np.float64))
        if self.n_visual:
            idx = [k - 1 for k in self.visual_numbers]
            cols.append(np.clip(V[:, idx], 0.0, 1.0))
        return np.ascontiguousarray(np.hstack(cols), dtype=np.float32)


ALL_COMBINATIONS: tuple[Combination, ...] = tuple(
    Combination(s, v) for v in SENSOR_COUNTS for s in SENSOR_COUNTS if s or v
)


@dataclass(frozen=True)
class EvalConfig:
    """Settings of one evaluation; the defaults are the paper's."""

    n_folds: int = 5
    n_orderings: int = 5
    seed: int = 0
    combine: Combine = "mean"
    target: Target = "d"
    d_max_m: float = 3.25
    n_bins: int = 20
    sonar_max_m: float = 6.0
    network_params: Mapping[str, Any] = field(default_factory=dict)
    combinations: tuple[Combination, ...] = ALL_COMBINATIONS

    def __post_init__(self) -> None:
        if self.n_folds < 2:
            raise ValueError(f"n_folds must be >= 2, got {self.n_folds}")
        if self.n_orderings < 1:
            raise ValueError(f"n_orderings must be >= 1, got {self.n_orderings}")
        if self.combine not in ("mean", "median"):
            raise ValueError(f"combine must be 'mean' or 'median', got {self.combine!r}")
        if self.target not in ("d", "d_raw"):
            raise ValueError(f"target must be 'd' or 'd_raw', got {self.target!r}")


@dataclass(frozen=True)
class CombinationResult:
    """Cross-validated predictions of one combination for every usable row."""

    combination: Combination
    pred_bin_m: F64        # (n,) combined bin-centre predictions (the paper's output)
    pred_range_m: F64      # (n,) combined continuous-range predictions
    n_categories: I64      # (n_folds, n_orderings) categories of each network
    zeta_cm: float         # ζ of pred_bin_m
    zeta_range_cm: float   # ζ of pred_range_m


@dataclass(frozen=True)
class EvalResult:
    """Everything an evaluation produced; rows are the usable rows of the dataset, in file order."""

    config: EvalConfig
    d_m: F64                           # (n,) the target distances (d_m or d_raw_m)
    ir: I64                            # (n,) impact IR 1..8 (0 = unknown)
    S: F64                             # (n, 16) raw sonar of the usable rows
    fold: I64                          # (n,) the test fold of each row
    n_dropped: int                     # rows dropped for missing readings
    results: Mapping[Combination, CombinationResult]
    baselines: Mapping[str, float]     # ζ (cm) of min_s4_s5, s4, s5
    skipped: tuple[Combination, ...]   # combinations whose modality is absent from the file
    elapsed_s: float

    @property
    def n_samples(self) -> int:
        return int(self.d_m.shape[0])

    def baseline_prediction(self, name: str) -> F64:
        """Per-row prediction (m) of a raw baseline: ``min_s4_s5``, ``s4`` or ``s5``."""
        return baseline_predictions(self.S)[name]

    def best(self) -> Combination:
        """The combination with the lowest ζ (bin-centre output); ties to the fewer inputs."""
        if not self.results:
            raise ValueError("no combination was evaluated")
        return min(self.results, key=lambda c: (self.results[c].zeta_cm, c.n_sonar + c.n_visual, c))

    def best_fusion(self) -> Combination:
        """The best combination using both sonar and visual inputs (falls back to :meth:`best`)."""
        fused = [c for c in self.results if c.n_sonar and c.n_visual]
        if not fused:
            return self.best()
        return min(fused, key=lambda c: (self.results[c].zeta_cm, c.n_sonar + c.n_visual, c))


def zeta_cm(pred_m: npt.ArrayLike, d_m: npt.ArrayLike) -> float:
    """ζ, the mean absolute error in centimetres (paper equation 1)."""
    p = np.asarray(pred_m, dtype=np.float64)
    d = np.asarray(d_m, dtype=np.float64)
    if p.shape != d.shape or p.size == 0:
        raise ValueError(f"need equal, non-empty shapes, got {p.shape} and {d.shape}")
    return float(np.mean(np.abs(p - d)) * 100.0)


def baseline_predictions(S: F64) -> dict[str, F64]:
    """Raw-sonar baselines (m) from S1..S16 columns: ``min_s4_s5``, ``s4``, ``s5``."""
    s4, s5 = S[:, 3], S[:, 4]
    return {"min_s4_s5": np.minimum(s4, s5), "s4": s4.copy(), "s5": s5.copy()}


def fold_assignment(n: int, n_folds: int, seed: int) -> I64:
    """Each row's test fold: a seeded random partition into ``n_folds`` nearly equal parts."""
    if n < n_folds:
        raise ValueError(f"need at least {n_folds} samples for {n_folds}-fold cross-validation, got {n}")
    perm = np.random.default_rng([seed, 0x5EED]).permutation(n)
    fold = np.empty(n, dtype=np.int64)
    for k, part in enumerate(np.array_split(perm, n_folds)):
        fold[part] = k
    return fold


def ordering(n_train: int, seed: int, fold: int, voter: int) -> I64:
    """The training-set ordering of one voter of one fold (same for every combination)."""
    return np.random.default_rng([seed, fold, voter]).permutation(n_train).astype(np.int64)


def _default_factory(**params: Any) -> Classifier:
    from b14d.artmap import FuzzyARTMAP

    model: Classifier = FuzzyARTMAP(**params)
    return model


def train_voters(X: npt.NDArray[np.float32], y: I64, *, seed: int, fold: int, n_orderings: int,
                 network_params: Mapping[str, Any], factory: ModelFactory | None = None) -> list[Classifier]:
    """Train ``n_orderings`` networks, each on its own ordering of (X, y)."""
    make = factory or _default_factory
    voters = []
    for v in range(n_orderings):
        order = ordering(len(y), seed, fold, v)
        voters.append(make(**dict(network_params)).fit(X[order], y[order]))
    return voters


def voter_predictions(voters: Sequence[Classifier], X: npt.NDArray[np.float32],
                      centres_m: F64) -> tuple[F64, F64]:
    """Per-voter (bin-centre, continuous-range) predictions, each (n_voters, n)."""
    bins = np.empty((len(voters), X.shape[0]))
    ranges = np.empty_like(bins)
    for v, model in enumerate(voters):
        scores = np.asarray(model.predict_proba(X), dtype=np.float64)
        classes = np.asarray(model.classes_, dtype=np.int64)
        centres = centres_m[classes]
        bins[v] = centres[np.argmax(scores, axis=1)]  # argmax: ties to the lowest class, like predict
        total = scores.sum(axis=1)
        safe = np.where(total > 0, total, 1.0)
        ranges[v] = np.where(total > 0, scores @ centres / safe, bins[v])
    return bins, ranges


def combine_votes(pred: F64, how: Combine) -> F64:
    """Combine (n_voters, n) predictions over voters."""
    return np.median(pred, axis=0) if how == "median" else np.mean(pred, axis=0)


@dataclass(frozen=True)
class _FoldTask:
    combo: Combination
    fold: int
    X_train: npt.NDArray[np.float32]
    y_train: I64
    X_test: npt.NDArray[np.float32]
    centres_m: F64
    seed: int
    n_orderings: int
    network_params: Mapping[str, Any]
    factory: ModelFactory | None


@dataclass(frozen=True)
class _FoldOutput:
    combo: Combination
    fold: int
    bins: F64       # (n_orderings, n_test)
    ranges: F64     # (n_orderings, n_test)
    n_categories: I64


def _run_fold(task: _FoldTask) -> _FoldOutput:
    """One (combination, fold): train the voters, predict the held-out partition. Runs in a worker."""
    voters = train_voters(task.X_train, task.y_train, seed=task.seed, fold=task.fold,
                          n_orderings=task.n_orderings, network_params=task.network_params, factory=task.factory)
    bins, ranges = voter_predictions(voters, task.X_test, task.centres_m)
    cats = np.array([int(m.n_categories_) for m in voters], dtype=np.int64)
    return _FoldOutput(task.combo, task.fold, bins, ranges, cats)


def usable_rows(ds: Dataset, combos: Sequence[Combination], target: Target = "d"
                ) -> tuple[npt.NDArray[np.bool_], tuple[Combination, ...], tuple[Combination, ...]]:
    """(row mask, combinations kept, combinations skipped) — see the module docstring."""
    sonar_cols = [k - 1 for k in CENTRAL_SENSORS[8]]
    has_sonar = bool(np.any(np.isfinite(ds.S[:, sonar_cols])))
    has_visual = bool(np.any(np.isfinite(ds.V)))
    kept = tuple(c for c in combos if (has_sonar or not c.n_sonar) and (has_visual or not c.n_visual))
    skipped = tuple(c for c in combos if c not in kept)
    d = ds.d_m if target == "d" else ds.d_raw_m
    mask = np.isfinite(d)
    max_s = max((c.n_sonar for c in kept), default=0)
    max_v = max((c.n_visual for c in kept), default=0)
    # The raw baselines always need S4 and S5 when sonar exists.
    s_needed = [k - 1 for k in CENTRAL_SENSORS[max(max_s, 2 if has_sonar else 0)]]
    v_needed = [k - 1 for k in CENTRAL_SENSORS[max_v]]
    if s_needed:
        mask &= np.all(np.isfinite(ds.S[:, s_needed]), axis=1)
    if v_needed:
        mask &= np.all(np.isfinite(ds.V[:, v_needed]), axis=1)
    return mask, kept, skipped


def _warm_up(factory: ModelFactory | None, params: Mapping[str, Any]) -> None:
    """Compile/load the numba kernels once in the parent, so forked workers inherit them."""
    rng = np.random.default_rng(0)
    X = rng.random((8, 2)).astype(np.float32)
    y = np.arange(8, dtype=np.int64) % 2
    (factory or _default_factory)(**dict(params)).fit(X, y).predict_proba(X)


def evaluate(ds: Dataset, config: EvalConfig | None = None, *, jobs: int = 1,
             progress: ProgressFn | None = None, factory: ModelFactory | None = None) -> EvalResult:
    """Run the whole Table-1 evaluation of ``ds``. ``progress(done, total)`` is called per finished task.

    Raises ``ValueError`` when there are too few usable rows or nothing to evaluate.
    """
    from b14d.artmap import DistanceBins

    cfg = config or EvalConfig()
    t0 = time.perf_counter()
    mask, combos, skipped = usable_rows(ds, cfg.combinations, cfg.target)
    for c in skipped:
        logger.warning("skipping %s: its modality is missing from the whole dataset", c.name)
    if not combos:
        raise ValueError("no input combination can be evaluated: the dataset has neither sonar nor visual data")
    n_dropped = int(np.count_nonzero(~mask))
    if n_dropped:
        logger.warning("dropping %d of %d rows with missing readings in the evaluated columns", n_dropped, len(ds))
    d = (ds.d_m if cfg.target == "d" else ds.d_raw_m)[mask]
    S, V = ds.S[mask], ds.V[mask]
    n = int(d.shape[0])
    fold = fold_assignment(n, cfg.n_folds, cfg.seed)
    bins_def = DistanceBins(d_max_m=cfg.d_max_m, n_bins=cfg.n_bins)
    centres = np.asarray(bins_def.centres_m, dtype=np.float64)
    y = np.asarray(bins_def.bin_index(d), dtype=np.int64)

    tasks: list[_FoldTask] = []
    for combo in combos:
        X = combo.inputs(S, V, sonar_max_m=cfg.sonar_max_m)
        for k in range(cfg.n_folds):
            train, test = fold != k, fold == k
            tasks.append(_FoldTask(combo, k, X[train], y[train], X[test], centres, cfg.seed, cfg.n_orderings,
                                   cfg.network_params, factory))

    outputs: list[_FoldOutput] = []
    total = len(tasks)
    if progress:
        progress(0, total)
    if jobs <= 1:
        for task in tasks:
            outputs.append(_run_fold(task))
            if progress:
                progress(len(outputs), total)
    else:
        _warm_up(factory, cfg.network_params)
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            # Slowest first, so no long task starts last: few inputs make the most categories (2V ~3500
            # per network on 8,000 samples, 8S+8V ~800), and training time follows the categories.
            order = sorted(tasks, key=lambda t: t.combo.n_sonar + t.combo.n_visual)
            pending: set[Future[_FoldOutput]] = {pool.submit(_run_fold, t) for t in order}
            try:
                while pending:
                    done, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in done:
                        outputs.append(fut.result())
                    if progress:
                        progress(len(outputs), total)
            except BaseException:
                # A failed task or Ctrl-C: do not sit through the remaining queue on the way out.
                pool.shutdown(wait=False, cancel_futures=True)
                raise

    results: dict[Combination, CombinationResult] = {}
    for combo in combos:
        pred_bin = np.empty(n)
        pred_range = np.empty(n)
        cats = np.zeros((cfg.n_folds, cfg.n_orderings), dtype=np.int64)
        for out in (o for o in outputs if o.combo == combo):
            idx = fold == out.fold
            pred_bin[idx] = combine_votes(out.bins, cfg.combine)
            pred_range[idx] = combine_votes(out.ranges, cfg.combine)
            cats[out.fold] = out.n_categories
        results[combo] = CombinationResult(combo, pred_bin, pred_range, cats, zeta_cm(pred_bin, d),
                                           zeta_cm(pred_range, d))
    baselines: dict[str, float] = {}
    if np.all(np.isfinite(S[:, 3:5])):
        baselines = {name: zeta_cm(p, d) for name, p in baseline_predictions(S).items()}
    return EvalResult(cfg, d, ds.ir[mask].astype(np.int64), S, fold, n_dropped, results, baselines, skipped,
                      time.perf_counter() - t0)


@dataclass(frozen=True)
class PruningPoint:
    """ζ and categories after removing categories with instance counts below ``min_count``."""

    min_count: int
    zeta_cm: float
    zeta_range_cm: float
    categories: int          # summed over the voters (paper section 5.3 counts across the five networks)


def pruning_curve(ds: Dataset, combo: Combination, config: EvalConfig | None = None,
                  min_counts: Sequence[int] = (1, 2, 3, 4, 6, 8), *, test_fold: int = 0,
                  factory: ModelFactory | None = None) -> list[PruningPoint]:
    """Effect of instance-count pruning (paper section 5.3): train the voters of one fold once, then prune
    copies at each threshold and test on the held-out partition. ``min_count=1`` is the unpruned network.
    The curve ends before a threshold that would leave a voter with no category at all."""
    from b14d.artmap import DistanceBins

    cfg = config or EvalConfig()
    mask, kept, _ = usable_rows(ds, [combo], cfg.target)
    if not kept:
        raise ValueError(f"{combo.name} cannot be evaluated on this dataset")
    d = (ds.d_m if cfg.target == "d" else ds.d_raw_m)[mask]
    X = combo.inputs(ds.S[mask], ds.V[mask], sonar_max_m=cfg.sonar_max_m)
    fold = fold_assignment(len(d), cfg.n_folds, cfg.seed)
    bins_def = DistanceBins(d_max_m=cfg.d_max_m, n_bins=cfg.n_bins)
    centres = np.asarray(bins_def.centres_m, dtype=np.float64)
    y = np.asarray(bins_def.bin_index(d), dtype=np.int64)
    train, test = fold != test_fold, fold == test_fold
    voters = train_voters(X[train], y[train], seed=cfg.seed, fold=test_fold, n_orderings=cfg.n_orderings,
                          network_params=cfg.network_params, factory=factory)
    points = []
    for mc in min_counts:
        pruned: list[Classifier] = []
        try:
            for model in voters:
                m = copy.deepcopy(model)
                if mc > 1:
                    m.prune(mc)  # type: ignore[attr-defined]
                pruned.append(m)
        except ValueError as exc:  # the threshold would remove every category of a voter: the curve ends
            logger.info("pruning curve stops at min_count=%d: %s", mc, exc)
            break
        bins, ranges = voter_predictions(pruned, X[test], centres)
        points.append(PruningPoint(int(mc), zeta_cm(combine_votes(bins, cfg.combine), d[test]),
                                   zeta_cm(combine_votes(ranges, cfg.combine), d[test]),
                                   sum(int(m.n_categories_) for m in pruned)))
    return points
