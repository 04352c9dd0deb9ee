"""ARTMAP benchmarks: training and prediction speed, the CAM power / instance-count study, circle-in-the-square.

Run: ``.venv/bin/python -m benchmarks artmap`` (about a minute; the 100,000-point circle runs are the bulk).

- Training speed: one epoch of 10,000 samples × 16 features × 20 classes (~900 categories), single thread,
  compared with a plain numba reference (float64, a full argsort per input, |w_j| recomputed) that learns
  the same categories. Published anchors: artlib's C++ backend 0.78 s, a plain numba loop ~0.55 s.
- Prediction: one control cycle = 16 virtual-sensor inputs of 8 features through 5 voters of ~1,700
  categories each (target ≤ 0.5 ms).
- CAM rule: range error vs power p ∈ {1, 2, 4, 8, 16} with and without instance counts on synthetic
  range-like data (features monotone in a hidden distance, noise, outliers).
- Circle-in-the-square, fuzzy ARTMAP 1992 settings, 100 … 100,000 training points.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numba as nb
import numpy as np
import numpy.typing as npt

from b14d.artmap import DistanceBins, FuzzyARTMAP, VotingARTMAP

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

CIRCLE_PUBLISHED = {100: (88.6, 12), 1000: (92.5, 21), 10000: (96.7, 50), 100000: (98.0, 121)}
FUZZY_ARTMAP_1992: dict[str, Any] = {"choice": "weber", "alpha": 0.001, "epsilon": 0.0001, "test": "wta"}


def synthetic_range_data(
    n: int, n_sonar: int = 8, n_visual: int = 8, *, seed: int = 0, outliers: float = 0.1
) -> tuple[FloatArray, FloatArray]:
    """Sensor-like inputs in [0, 1] and the hidden distance (m).

    A robot ``d`` metres from a wall met at impact angle φ: sonar k (bearing b_k) reads ``d / cos(φ − b_k)``
    with noise growing with distance, and — more often at oblique incidence — a random wrong echo; visual
    sonar heights ``1 − exp(−d / 1.2)`` with noise, an angle-dependent bias and occasional floor marks.
    """
    rng = np.random.default_rng(seed)
    d = rng.uniform(0.0, DistanceBins().d_max_m, n)
    phi = rng.uniform(-1.37, 1.37, n)
    bearings = np.radians([-11.25, 11.25, -33.75, 33.75, -56.25, 56.25, -78.75, 78.75])[:n_sonar]
    cols = []
    for b in bearings:
        cos_r = np.cos(np.clip(phi - b, -1.4, 1.4))
        s = d / np.maximum(cos_r, 0.2) + rng.normal(0.0, 0.03 + 0.03 * d)
        wrong = rng.random(n) < outliers + 0.2 * np.abs(np.sin(phi - b))
        s = np.where(wrong, rng.uniform(0.2, 6.0, n), s)
        cols.append(np.clip(s, 0.0, 6.0) / 6.0)
    for k in range(n_visual):
        v = 1.0 - np.exp(-d / 1.2) + rng.normal(0.0, 0.04, n) + 0.05 * np.sin(phi * (k + 1))
        v = np.where(rng.random(n) < outliers / 2, rng.uniform(0.0, 0.3, n), v)
        cols.append(np.clip(v, 0.0, 1.0))
    return np.column_stack(cols), d


# ---------------------------------------------------------------------------- plain numba reference
@nb.njit(cache=True)
def _reference_epoch(X: FloatArray, y: IntArray, alpha: float, eps: float) -> tuple[FloatArray, IntArray, int]:
    """Textbook default-ARTMAP training: float64, a full stable argsort per input, |w_j| recomputed."""
    n, m = X.shape
    W = np.ones((16, 2 * m))
    labels = np.zeros(16, dtype=np.int64)
    n_cat = 0
    for k in range(n):
        A = np.concatenate((X[k], 1.0 - X[k]))
        match = np.zeros(n_cat)
        T = np.zeros(n_cat)
        for j in range(n_cat):
            match[j] = np.minimum(A, W[j]).sum()
            T[j] = match[j] + (1 - alpha) * (m - W[j].sum())
        order = np.argsort(-T, kind="mergesort")
        rho = 0.0
        chosen = -1
        for j in order:
            if T[j] <= alpha * m:
                break
            if match[j] / m < rho:
                continue
            if labels[j] == y[k]:
                chosen = j
                break
            rho = match[j] / m + eps
        if chosen >= 0:
            W[chosen] = np.minimum(A, W[chosen])
        else:
            if n_cat == W.shape[0]:
                W = np.concatenate((W, np.ones_like(W)))
                labels = np.concatenate((labels, np.zeros_like(labels)))
            W[n_cat] = A
            labels[n_cat] = y[k]
            n_cat += 1
    return W[:n_cat], labels[:n_cat], n_cat


@nb.njit(cache=True)
def _reference_scores(  # noqa: PLR0917
    X: FloatArray, W: FloatArray, labels: IntArray, n_classes: int, alpha: float, power: float
) -> FloatArray:
    """Textbook default-ARTMAP distributed test (float64, row layout, T then the CAM rule, scatter)."""
    n, m = X.shape
    out = np.zeros((n, n_classes))
    for k in range(n):
        A = np.concatenate((X[k], 1.0 - X[k]))
        T = np.empty(W.shape[0])
        for j in range(W.shape[0]):
            T[j] = np.minimum(A, W[j]).sum() + (1 - alpha) * (m - W[j].sum())
        total = 0.0
        for j in range(W.shape[0]):
            if T[j] > alpha * m:
                y = (1.0 / (m - T[j])) ** power
                out[k, labels[j]] += y
                total += y
        out[k] /= total
    return out


def _best_of(fn: Callable[[], object], repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def bench_training() -> None:
    X, d = synthetic_range_data(10_000, 8, 8, seed=1, outliers=0.35)
    y = DistanceBins().bin_index(d)
    FuzzyARTMAP().fit(X[:50], y[:50])  # load the compiled kernels
    _reference_epoch(X[:50], y[:50], 0.01, -0.001)
    net = FuzzyARTMAP().fit(X, y)
    t_fast = _best_of(lambda: FuzzyARTMAP().fit(X, y), 5)
    t_ref = _best_of(lambda: _reference_epoch(X, y, 0.01, -0.001), 2)
    W_ref, labels_ref, n_ref = _reference_epoch(X, y, 0.01, -0.001)
    same = n_ref == net.n_categories_ and np.allclose(W_ref, net.weights_, atol=1e-6) and bool(
        np.array_equal(net.classes_[labels_ref], net.category_labels_)
    )
    print(f"training: 10,000 x 16 features x {len(np.unique(y))} classes -> {net.n_categories_} categories, "
          f"{net.n_match_tracking_} match-tracking resets")
    print(f"  plain numba reference (float64, argsort per input): {t_ref:.3f} s  (same categories: {same})")
    print(f"  b14d kernel:                                        {t_fast:.3f} s  (target <= 0.1 s; "
          f"artlib C++ 0.78 s)  speed-up x{t_ref / t_fast:.1f}")


def bench_prediction() -> None:
    bins = DistanceBins()
    X, d = synthetic_range_data(8_000, 8, 0, seed=2, outliers=0.15)
    vote = VotingARTMAP(n_voters=5, seed=0).fit(X, bins.bin_index(d))
    cycle = synthetic_range_data(16, 8, 0, seed=3)[0]
    vote.predict_range(cycle, bins.centres_m)
    t = _best_of(lambda: vote.predict_range(cycle, bins.centres_m), 2000)
    nets = vote.estimators_
    t_loop = _best_of(lambda: [n.predict_proba(cycle) for n in nets], 2000)
    refs = [(np.asarray(n.weights_, dtype=np.float64), np.searchsorted(n.classes_, n.category_labels_)) for n in nets]
    k = len(vote.classes_)
    _reference_scores(cycle, refs[0][0], refs[0][1], k, 0.01, 4.0)
    t_ref = _best_of(lambda: [_reference_scores(cycle, w, lab, k, 0.01, 4.0) for w, lab in refs], 200)
    agree = np.allclose(_reference_scores(cycle, *refs[0], k, 0.01, 4.0), nets[0].predict_proba(cycle), atol=1e-6)
    print(f"prediction: 16 inputs x 8 features, 5 voters, {vote.n_categories_ / 5:.0f} categories each, p = 4")
    print(f"  plain numba reference (float64, row layout, scatter):     {t_ref * 1e3:.3f} ms  (same scores: {agree})")
    print(f"  five separate FuzzyARTMAP.predict_proba calls:            {t_loop * 1e3:.3f} ms")
    print(f"  VotingARTMAP.predict_range (one kernel call, all voters): {t * 1e3:.3f} ms  (target <= 0.5 ms)")


def bench_cam_power() -> None:
    """Range error (cm) and bin accuracy vs p, with and without instance counts."""
    bins = DistanceBins()
    combos = {"2S+4V": (2, 4), "8S": (8, 0), "8S+8V": (8, 8)}
    powers = (1.0, 2.0, 4.0, 8.0, 16.0)
    print("CAM power study: mean abs range error (cm) of the score-weighted bin-centre estimate | bin accuracy %")
    print("  3,000 train / 2,000 test, single network, mean of 3 seeds; WTA = winner-take-all test")
    for name, (ns, nv) in combos.items():
        rows: dict[str, list[tuple[float, float]]] = {}
        for seed in range(3):
            X, d = synthetic_range_data(5000, ns, nv, seed=10 + seed, outliers=0.15)
            y = bins.bin_index(d)
            net = FuzzyARTMAP().fit(X[:3000], y[:3000])
            Xt, dt, yt = X[3000:], d[3000:], y[3000:]
            settings = [("WTA", {"test": "wta"})]
            settings += [(f"p={p:g}{' +IC' if c else ''}", {"test": "distributed", "power": p, "use_counts": c})
                         for c in (False, True) for p in powers]
            for label, params in settings:
                net.set_params(**params)
                err = 100 * np.abs(net.predict_range(Xt, bins.centres_m) - dt).mean()
                acc = 100 * np.mean(net.predict(Xt) == yt)
                rows.setdefault(label, []).append((float(err), float(acc)))
        print(f"  {name}:")
        for label, vals in rows.items():
            e, a = np.mean(vals, axis=0)
            print(f"    {label:10s} {e:6.1f} cm | {a:5.1f} %")


def bench_circle() -> None:
    radius2 = 0.5 / np.pi
    rng = np.random.default_rng(999)
    Xt = rng.random((20_000, 2))
    yt = (((Xt - 0.5) ** 2).sum(axis=1) < radius2).astype(int)
    print("circle-in-the-square (fuzzy ARTMAP 1992: Weber α=0.001, MT+ ε=0.0001, WTA, one epoch, ρ̄=0)")
    print("  points | accuracy % (published) | categories (published) | 5-voter % | default ARTMAP %")
    for n, (acc_pub, cat_pub) in CIRCLE_PUBLISHED.items():
        n_sets = {100: 20, 1000: 10, 10000: 4, 100000: 2}[n]
        accs, cats, votes, dflt = [], [], [], []
        for s in range(n_sets):
            X = np.random.default_rng(s).random((n, 2))
            y = (((X - 0.5) ** 2).sum(axis=1) < radius2).astype(int)
            net = FuzzyARTMAP(**FUZZY_ARTMAP_1992).fit(X, y)
            accs.append(np.mean(net.predict(Xt) == yt))
            cats.append(net.n_categories_)
            votes.append(np.mean(VotingARTMAP(seed=s, **FUZZY_ARTMAP_1992).fit(X, y).predict(Xt) == yt))
            dflt.append(np.mean(FuzzyARTMAP().fit(X, y).predict(Xt) == yt))
        print(f"  {n:7,d} | {100 * np.mean(accs):5.1f} ({acc_pub}) | {np.mean(cats):6.1f} ({cat_pub}) | "
              f"{100 * np.mean(votes):5.1f} | {100 * np.mean(dflt):5.1f}   [{n_sets} training sets]")


def main() -> None:
    bench_training()
    bench_prediction()
    bench_cam_power()
    bench_circle()


if __name__ == "__main__":
    main()
