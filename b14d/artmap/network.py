"""Fuzzy ARTMAP with choice-by-difference, instance counting and distributed prediction.

Equations: ``/work/shared/specs/artmap.md`` (Carpenter et al. 1992; default ARTMAP, Carpenter 2003;
ARTMAP-IC, Carpenter & Markuzon 1998). Inputs are feature vectors ``a ∈ [0, 1]^M``, complement coded
``A = (a, 1 − a)``; each category j is a box ``w_j ∈ [0, 1]^{2M}`` predicting one class.

- Choice: CBD ``T_j = |A ∧ w_j| + (1 − α)(M − |w_j|)`` (default, uncommitted value ``αM``) or Weber
  ``T_j = |A ∧ w_j| / (α + |w_j|)`` (uncommitted value ``M / (α + 2M)``).
- Training (one pass over the given order, deterministic): search committed nodes with ``T_j > T_u`` in
  descending T (ties: lower index), skip nodes failing vigilance ``|A ∧ w_j| / M ≥ ρ``, match-track on a
  wrong class ``ρ = |A ∧ w_J| / M + ε`` (MT− for ε < 0, the default ε = −0.001; MT+ for ε > 0), else commit
  ``w = A``. Learning ``w_J ← β(A ∧ w_J) + (1 − β)w_J``; ``c_J += 1``.
- Testing: ``test="wta"`` (fuzzy ARTMAP: the class of the highest-T category) or ``"distributed"``
  (increased-gradient CAM rule over Λ = {j : T_j > T_u}, ``y_j ∝ (1 / (M − T_j))^p``, point boxes share
  equally), optionally weighted by instance counts ``Y_j ∝ c_j y_j`` (``use_counts``).

Choosing ``power`` and ``use_counts`` (``benchmarks/bench_artmap.py``, ``bench_cam_power``): synthetic
range-like data (sonar-like features ``d / cos(φ − b_k)`` with distance-growing noise and 15 % + oblique
wrong echoes, visual-sonar-like features ``1 − exp(−d / 1.2)`` with noise and floor-mark outliers; 20
square-law bins to 3.25 m), 3,000 training / 2,000 test samples, one network, mean of 3 seeds. Mean
absolute error (cm) of the continuous range (score-weighted bin centres) | bin accuracy (%):

    =========  ============  ============  ============
    test       2S+4V         8S            8S+8V
    =========  ============  ============  ============
    WTA        20.4 | 39.6   40.8 | 31.0   17.8 | 44.9
    p=1        41.8 | 41.9   59.5 | 31.4   41.9 | 42.8
    p=2        17.7 | 42.0   35.1 | 32.4   18.9 | 46.0
    p=4        17.2 | 40.5   34.3 | 31.6   14.2 | 45.8
    p=8        18.4 | 40.0   36.4 | 31.1   14.6 | 45.8
    p=16       19.3 | 39.8   38.1 | 31.1   15.6 | 45.3
    p=1  +IC   30.6 | 37.8   55.8 | 15.5   35.4 | 36.1
    p=2  +IC   18.8 | 40.0   48.4 | 21.0   19.5 | 40.7
    p=4  +IC   17.9 | 39.9   43.1 | 29.2   15.8 | 44.3
    p=8  +IC   18.6 | 39.6   39.4 | 30.1   15.3 | 45.2
    p=16 +IC   19.4 | 39.6   39.4 | 30.6   15.9 | 45.3
    =========  ============  ============  ============

With CBD almost every category is in Λ, so p = 1 spreads the activation over the whole code and pulls the
continuous range towards the mean; instance counts at p = 1 hurt bin accuracy badly (8S: 31 → 16 %),
larger p recovers most of it, but counts never beat the count-free test here. Defaults: ``power=4``
(lowest range error in every combination, within a point of the best bin accuracy), ``use_counts=False``.

Thread safety: none. Prediction only reads, but it must not overlap learning on the same network.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from b14d.artmap import kernels
from b14d.artmap.errors import ArtmapError, NotFittedError

log = logging.getLogger(__name__)

Choice = Literal["cbd", "weber"]
TestRule = Literal["distributed", "wta"]

# Point boxes are found from d_j = Σ max(w − A, 0) + α·size, which is exactly 0 for an input equal to a
# training sample; the tolerance only absorbs float32 rounding of boxes learned from several equal inputs.
POINT_TOL = 1e-6

# Measured (module docstring): p = 4 gives the lowest range error; counts do not help at any p.
DEFAULT_POWER = 4.0

_PARAM_NAMES = ("rho_bar", "alpha", "beta", "epsilon", "choice", "test", "power", "use_counts")


def check_features(
    X: npt.ArrayLike, n_features: int | None = None, *, name: str = "X", allow_empty: bool = True
) -> npt.NDArray[np.float32]:
    """Validate a ``(n, M)`` feature array in [0, 1] and return it as contiguous float32.

    Raises :class:`ArtmapError` naming the problem: wrong dimensionality, wrong feature count, no rows
    (unless ``allow_empty``), NaN/infinite values, values outside [0, 1] (with the first offending row
    and column).
    """
    arr = np.asarray(X)
    if arr.ndim == 2 and arr.shape[0] == 0 and not allow_empty:
        raise ArtmapError(f"{name} has no rows")
    if arr.dtype.kind not in "biuf":
        raise ArtmapError(f"{name} must be numeric, got dtype {arr.dtype}")
    if arr.ndim != 2:
        raise ArtmapError(f"{name} must be 2-D (n_samples, n_features), got shape {arr.shape}")
    if arr.shape[1] == 0:
        raise ArtmapError(f"{name} has no features (shape {arr.shape})")
    if n_features is not None and arr.shape[1] != n_features:
        raise ArtmapError(f"{name} has {arr.shape[1]} features but the network was fitted with {n_features}")
    bad = ~np.isfinite(arr)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise ArtmapError(f"{name} has a non-finite value ({arr[r, c]}) at row {r}, column {c}")
    out_of_range = (arr < 0) | (arr > 1)
    if out_of_range.any():
        r, c = np.argwhere(out_of_range)[0]
        raise ArtmapError(f"{name} values must be in [0, 1]: found {arr[r, c]} at row {r}, column {c}")
    return np.ascontiguousarray(arr, dtype=np.float32)


def check_labels(y: npt.ArrayLike, n_rows: int) -> npt.NDArray[Any]:
    """Validate a 1-D label array of ``n_rows`` integers, booleans or strings (no objects, no NaN)."""
    arr = np.asarray(y)
    if arr.ndim != 1:
        raise ArtmapError(f"y must be 1-D, got shape {arr.shape}")
    if arr.shape[0] != n_rows:
        raise ArtmapError(f"y has {arr.shape[0]} labels but X has {n_rows} rows")
    if arr.dtype.kind not in "biufU":
        raise ArtmapError(f"y must hold integers, floats or strings, got dtype {arr.dtype}")
    if arr.dtype.kind == "f" and not np.isfinite(arr).all():
        raise ArtmapError(f"y has a non-finite label at row {int(np.argmin(np.isfinite(arr)))}")
    return arr


def check_order(order: npt.ArrayLike | None, n: int) -> npt.NDArray[np.int64]:
    """A presentation order: ``None`` → 0…n−1, else a permutation of 0…n−1."""
    if order is None:
        return np.arange(n, dtype=np.int64)
    arr = np.asarray(order)
    if arr.ndim != 1 or arr.shape[0] != n or arr.dtype.kind not in "iu":
        raise ArtmapError(f"order must be a 1-D integer permutation of {n} rows, got shape {arr.shape} {arr.dtype}")
    if not np.array_equal(np.sort(arr), np.arange(n)):
        raise ArtmapError(f"order must be a permutation of 0..{n - 1}")
    return np.ascontiguousarray(arr, dtype=np.int64)


def check_centres(centres_m: npt.ArrayLike, classes: npt.NDArray[Any]) -> npt.NDArray[np.float64]:
    """Bin centres per class: ``centres_m[c]`` for each class label ``c`` (labels must index ``centres_m``)."""
    centres = np.asarray(centres_m, dtype=np.float64)
    if centres.ndim != 1 or not np.isfinite(centres).all():
        raise ArtmapError(f"centres_m must be a 1-D finite array, got shape {centres.shape}")
    if classes.dtype.kind not in "iu":
        raise ArtmapError(f"predict_range needs integer bin labels, the classes are {classes.dtype}")
    if classes.size and (classes.min() < 0 or classes.max() >= centres.shape[0]):
        raise ArtmapError(
            f"class labels {classes.min()}..{classes.max()} do not index {centres.shape[0]} bin centres"
        )
    return centres[classes.astype(np.int64)]


def validate_params(params: Mapping[str, Any]) -> None:
    """Raise :class:`ArtmapError` naming the first bad network parameter."""
    rho_bar = params["rho_bar"]
    if not 0.0 <= rho_bar <= 1.0:
        raise ArtmapError(f"rho_bar must be in [0, 1], got {rho_bar}")
    alpha = params["alpha"]
    if not 0.0 < alpha < 1.0:
        raise ArtmapError(f"alpha must be in (0, 1), got {alpha}")
    beta = params["beta"]
    if not 0.0 < beta <= 1.0:
        raise ArtmapError(f"beta must be in (0, 1], got {beta}")
    epsilon = params["epsilon"]
    if not -1.0 < epsilon < 1.0:
        raise ArtmapError(f"epsilon must be in (-1, 1), got {epsilon}")
    if params["choice"] not in ("cbd", "weber"):
        raise ArtmapError(f"choice must be 'cbd' or 'weber', got {params['choice']!r}")
    if params["test"] not in ("distributed", "wta"):
        raise ArtmapError(f"test must be 'distributed' or 'wta', got {params['test']!r}")
    power = params["power"]
    if not (np.isfinite(power) and 0 < power <= kernels.MAX_POWER):
        raise ArtmapError(f"power must be in (0, {kernels.MAX_POWER:g}], got {power}")
    if not isinstance(params["use_counts"], bool | np.bool_):
        raise ArtmapError(f"use_counts must be a bool, got {params['use_counts']!r}")


class FuzzyARTMAP:
    """Fuzzy ARTMAP classifier (scikit-learn estimator conventions, no scikit-learn dependency).

    Parameters
    ----------
    rho_bar: baseline vigilance ρ̄ ∈ [0, 1].
    alpha: choice parameter α ∈ (0, 1).
    beta: learning rate β ∈ (0, 1]; 1 is fast learning.
    epsilon: match-tracking ε; negative is MT− (default −0.001), positive MT+ (fuzzy ARTMAP 1992).
    choice: ``"cbd"`` (choice-by-difference, default) or ``"weber"``.
    test: ``"distributed"`` (default ARTMAP CAM rule) or ``"wta"`` (winner-take-all).
    power: gradient power p of the CAM rule (distributed test only).
    use_counts: weight the distributed activation by instance counts (ARTMAP-IC).

    Fitted attributes: ``classes_`` (sorted labels), ``n_features_in_``, ``n_categories_``, ``weights_``
    (float32 ``(n_categories_, 2M)``, read-only view), ``category_labels_``, ``instance_counts_``,
    ``n_match_tracking_`` (match-tracking resets over all training so far).

    Every method that takes data raises :class:`~b14d.artmap.errors.ArtmapError` (a ``ValueError``) on
    bad input, and :class:`~b14d.artmap.errors.NotFittedError` before anything was learned.
    """

    def __init__(
        self,
        *,
        rho_bar: float = 0.0,
        alpha: float = 0.01,
        beta: float = 1.0,
        epsilon: float = -0.001,
        choice: Choice = "cbd",
        test: TestRule = "distributed",
        power: float = DEFAULT_POWER,
        use_counts: bool = False,
    ) -> None:
        self.rho_bar = float(rho_bar)
        self.alpha = float(alpha)
        self.beta = float(beta)
        self.epsilon = float(epsilon)
        self.choice: Choice = choice
        self.test: TestRule = test
        self.power = float(power)
        self.use_counts = use_counts
        validate_params(self.get_params())
        self._reset()

    # ------------------------------------------------------------------ parameters
    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """The constructor parameters (scikit-learn convention)."""
        return {name: getattr(self, name) for name in _PARAM_NAMES}

    def set_params(self, **params: Any) -> FuzzyARTMAP:
        """Set constructor parameters; unknown names or bad values raise :class:`ArtmapError`.

        Learned categories are kept (so a test rule or power can be changed on a trained network).
        """
        unknown = sorted(set(params) - set(_PARAM_NAMES))
        if unknown:
            raise ArtmapError(f"unknown parameter(s) {unknown}; valid: {list(_PARAM_NAMES)}")
        merged = {**self.get_params(), **params}
        validate_params(merged)
        for name, value in params.items():
            setattr(self, name, value)
        self._version += 1
        return self

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"FuzzyARTMAP({args})"

    # ------------------------------------------------------------------ state
    def _reset(self) -> None:
        self._n_features: int | None = None
        self._classes: npt.NDArray[Any] | None = None
        self._W = np.ones((0, 0), dtype=np.float32)
        self._wsum = np.zeros(0, dtype=np.float32)
        self._labels = np.zeros(0, dtype=np.int32)
        self._counts = np.zeros(0, dtype=np.int64)
        self._n = 0
        self._n_mt = 0
        self._version = getattr(self, "_version", 0) + 1
        self._kernel_cache: tuple[int, tuple[Any, ...]] | None = None

    def _require_fitted(self) -> None:
        if self._classes is None or self._n_features is None:
            raise NotFittedError("this FuzzyARTMAP is not fitted yet: call fit or partial_fit first")

    @property
    def classes_(self) -> npt.NDArray[Any]:
        self._require_fitted()
        assert self._classes is not None
        return self._classes

    @property
    def n_features_in_(self) -> int:
        self._require_fitted()
        assert self._n_features is not None
        return self._n_features

    @property
    def n_categories_(self) -> int:
        self._require_fitted()
        return self._n

    @property
    def weights_(self) -> npt.NDArray[np.float32]:
        self._require_fitted()
        view = self._W[: self._n].view()
        view.flags.writeable = False
        return view

    @property
    def category_labels_(self) -> npt.NDArray[Any]:
        return self.classes_[self._labels[: self._n]]

    @property
    def instance_counts_(self) -> npt.NDArray[np.int64]:
        self._require_fitted()
        view = self._counts[: self._n].view()
        view.flags.writeable = False
        return view

    @property
    def n_match_tracking_(self) -> int:
        self._require_fitted()
        return self._n_mt

    @property
    def state_version(self) -> int:
        """Incremented on every change of the learned state or parameters (for caches built on it)."""
        return self._version

    def _set_state(
        self,
        n_features: int,
        classes: npt.NDArray[Any],
        weights: npt.NDArray[np.float32],
        labels: npt.NDArray[np.int32],
        counts: npt.NDArray[np.int64],
    ) -> None:
        """Install a learned state (used by loading); arrays are trusted to be validated."""
        self._reset()
        self._n_features = n_features
        self._classes = classes
        self._W = np.ascontiguousarray(weights, dtype=np.float32).copy()
        self._wsum = self._W.sum(axis=1, dtype=np.float32) if self._W.size else np.zeros(0, np.float32)
        self._labels = np.ascontiguousarray(labels, dtype=np.int32).copy()
        self._counts = np.ascontiguousarray(counts, dtype=np.int64).copy()
        self._n = int(self._W.shape[0])

    # ------------------------------------------------------------------ learning
    def fit(self, X: npt.ArrayLike, y: npt.ArrayLike, order: npt.ArrayLike | None = None) -> FuzzyARTMAP:
        """Forget everything, then learn ``(X, y)`` in one epoch, presented in ``order`` (default: row order).

        ``order`` (an extension) is a permutation of the row indices; the result depends only on it.
        """
        Xc = check_features(X, allow_empty=False)
        yc = check_labels(y, Xc.shape[0])
        order_c = check_order(order, Xc.shape[0])
        self._reset()
        self._learn(Xc, yc, order_c, None)
        return self

    def partial_fit(
        self,
        X: npt.ArrayLike,
        y: npt.ArrayLike,
        classes: npt.ArrayLike | None = None,
        order: npt.ArrayLike | None = None,
    ) -> FuzzyARTMAP:
        """Learn more samples on top of what is known (online one-shot learning; new classes allowed).

        ``classes`` optionally declares labels up front (scikit-learn convention) so that
        ``predict_proba`` columns do not change later.
        """
        Xc = check_features(X, self._n_features, allow_empty=False)
        yc = check_labels(y, Xc.shape[0])
        order_c = check_order(order, Xc.shape[0])
        extra = None if classes is None else check_labels(classes, np.asarray(classes).shape[0])
        self._learn(Xc, yc, order_c, extra)
        return self

    def _merge_classes(self, y: npt.NDArray[Any], extra: npt.NDArray[Any] | None) -> npt.NDArray[np.int32]:
        """Grow ``classes_`` (kept sorted) with new labels; remap category labels; return y as indices."""
        new = np.unique(y) if extra is None else np.unique(np.concatenate([np.unique(y), extra]))
        if self._classes is None:
            merged = new
        else:
            if new.dtype.kind != self._classes.dtype.kind and not (
                new.dtype.kind in "biuf" and self._classes.dtype.kind in "biuf"
            ):
                raise ArtmapError(
                    f"labels of dtype {new.dtype} do not match the classes of dtype {self._classes.dtype}"
                )
            merged = np.union1d(self._classes, new)
            if merged.shape[0] != self._classes.shape[0]:
                remap = np.searchsorted(merged, self._classes).astype(np.int32)
                self._labels[: self._n] = remap[self._labels[: self._n]]
        self._classes = merged
        return np.searchsorted(merged, y).astype(np.int32)

    def _learn(
        self,
        X: npt.NDArray[np.float32],
        y: npt.NDArray[Any],
        order: npt.NDArray[np.int64],
        extra_classes: npt.NDArray[Any] | None,
    ) -> None:
        yi = self._merge_classes(y, extra_classes)
        m = X.shape[1]
        if self._n_features is None:
            self._n_features = m
            cap = max(16, min(X.shape[0], 1024))
            self._W = np.ones((cap, 2 * m), dtype=np.float32)
            self._wsum = np.zeros(cap, dtype=np.float32)
            self._labels = np.zeros(cap, dtype=np.int32)
            self._counts = np.zeros(cap, dtype=np.int64)
        W, wsum, labels, counts, n_cat, n_mt, n_skipped = kernels.train_epoch(
            X, yi, order, self._W, self._wsum, self._labels, self._counts, self._n,
            self.alpha, self.beta, self.epsilon, self.rho_bar, kernels.CHOICE_CBD if self.choice == "cbd"
            else kernels.CHOICE_WEBER,
        )
        self._W, self._wsum, self._labels, self._counts = W, wsum, labels, counts
        self._n = int(n_cat)
        self._n_mt += int(n_mt)
        self._version += 1
        if n_skipped:
            log.debug("%d inputs not learned (MT+ raised vigilance above 1 on conflicting duplicates)", n_skipped)

    # ------------------------------------------------------------------ inspection
    def choice_values(self, X: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """``T_j`` of every category for each input, ``(n, n_categories_)`` — the values training uses."""
        self._require_fitted()
        Xc = check_features(X, self._n_features)
        T, _match = kernels.choice_values(Xc, self._W, self._wsum, self._n, self.alpha, self._choice_code())
        out: npt.NDArray[np.float64] = T
        return out

    def match_values(self, X: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """``|A ∧ w_j| / M`` of every category for each input, ``(n, n_categories_)``."""
        self._require_fitted()
        Xc = check_features(X, self._n_features)
        _T, match = kernels.choice_values(Xc, self._W, self._wsum, self._n, self.alpha, self._choice_code())
        out: npt.NDArray[np.float64] = match / Xc.shape[1]
        return out

    def uncommitted_value(self) -> float:
        """``T_u``: ``αM`` (CBD) or ``M / (α + 2M)`` (Weber)."""
        m = self.n_features_in_
        return self.alpha * m if self.choice == "cbd" else m / (self.alpha + 2.0 * m)

    def _choice_code(self) -> int:
        return kernels.CHOICE_CBD if self.choice == "cbd" else kernels.CHOICE_WEBER

    # ------------------------------------------------------------------ prediction
    def _kernel_args(self) -> tuple[Any, ...]:
        """``(WT, size, weight, orig, seg)`` for the test kernels (:func:`kernels.pack_for_test`), cached
        until the state or the parameters change."""
        cached = self._kernel_cache
        if cached is not None and cached[0] == self._version:
            return cached[1]
        assert self._classes is not None
        n = self._n
        args = kernels.pack_for_test(
            self._W[:n], self._labels[:n], self._counts[:n], self._classes.shape[0], bool(self.use_counts)
        )
        self._kernel_cache = (self._version, args)
        return args

    def predict_proba(self, X: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Class scores ``(n, n_classes)``, columns in ``classes_`` order, each row summing to 1."""
        self._require_fitted()
        if self._n == 0:
            raise NotFittedError("this FuzzyARTMAP has no categories (all pruned?)")
        assert self._classes is not None
        Xc = check_features(X, self._n_features)
        out = np.empty((Xc.shape[0], self._classes.shape[0]), dtype=np.float64)
        WT, size, weight, orig, seg = self._kernel_args()
        kernels.predict_scores(
            Xc, WT, size, weight, orig, seg, self.alpha, self._choice_code(), self.test == "distributed",
            self.power, POINT_TOL, out,
        )
        return out

    def predict(self, X: npt.ArrayLike) -> npt.NDArray[Any]:
        """Predicted labels: the class with the highest score (ties: the smaller label)."""
        scores = self.predict_proba(X)
        labels: npt.NDArray[Any] = self.classes_[np.argmax(scores, axis=1)]
        return labels

    def predict_range(
        self, X: npt.ArrayLike, centres_m: npt.ArrayLike, *, discrete: bool = False
    ) -> npt.NDArray[np.float64]:
        """Range estimate (m) per input for a network trained on integer bin labels.

        Continuous (default): ``Σ_k score_k · centres_m[class_k]``; ``discrete=True``: the centre of the
        predicted bin (the paper's output).
        """
        scores = self.predict_proba(X)
        centres = check_centres(centres_m, self.classes_)
        if discrete:
            return np.asarray(centres[np.argmax(scores, axis=1)], dtype=np.float64)
        return np.asarray(scores @ centres, dtype=np.float64)

    # ------------------------------------------------------------------ pruning and files
    def prune(self, min_count: int) -> FuzzyARTMAP:
        """Remove categories whose instance count is below ``min_count`` (paper 000 section 5.3).

        Raises :class:`ArtmapError` if that would remove every category.
        """
        self._require_fitted()
        if int(min_count) != min_count:
            raise ArtmapError(f"min_count must be an integer, got {min_count!r}")
        keep = self._counts[: self._n] >= int(min_count)
        n_keep = int(keep.sum())
        if n_keep == 0 and self._n > 0:
            raise ArtmapError(f"prune({min_count}) would remove all {self._n} categories")
        if n_keep == self._n:
            return self
        log.debug("pruning %d of %d categories (instance count < %d)", self._n - n_keep, self._n, min_count)
        self._W = np.ascontiguousarray(self._W[: self._n][keep])
        self._wsum = np.ascontiguousarray(self._wsum[: self._n][keep])
        self._labels = np.ascontiguousarray(self._labels[: self._n][keep])
        self._counts = np.ascontiguousarray(self._counts[: self._n][keep])
        self._n = n_keep
        self._version += 1
        return self

    def save(self, path: str | Path) -> None:
        """Write the network to ``path`` (``.npz``, no pickle) atomically."""
        from b14d.artmap import persist

        persist.save_network(self, Path(path))

    @classmethod
    def load(cls, path: str | Path) -> FuzzyARTMAP:
        """Read a network written by :meth:`save`; raises :class:`~b14d.artmap.errors.ModelFileError`."""
        from b14d.artmap import persist

        return persist.load_network(Path(path))
