"""Numba kernels of fuzzy ARTMAP: one whole training epoch, and batched testing, each in one call.

Conventions shared by every kernel (the Python classes guarantee them; the kernels do not re-check):

- ``X`` is ``float32 (n, M)`` in [0, 1]; complement coding ``A = (a, 1 - a)`` is done here, in float32.
- The network state is a set of capacity arrays, of which the first ``n_cat`` rows are live:
  ``W float32 (cap, 2M)`` category boxes, ``wsum float32 (cap,)`` = ``|w_j|`` (kept up to date
  incrementally: with fast learning the new ``|w_J|`` is the ``|A ∧ w_J|`` already computed for the choice),
  ``labels int32 (cap,)`` class index of each category, ``counts int64 (cap,)`` instance counts.
- ``choice`` is ``CHOICE_CBD`` (0) or ``CHOICE_WEBER`` (1).

Speed (``benchmarks/bench_artmap.py``; 2 shared cores, busy with other jobs, so figures are best-of-N):

- Training, one epoch of 10,000 × 16 features × 20 classes (844 categories, ~2 match-tracking resets per
  input): plain numba reference (float64, argsort per input, |w_j| recomputed) 0.86–1.5 s; this kernel
  0.06–0.08 s. What mattered: the whole epoch in one njit call; float32 rows (|A ∧ w_j| is then a short
  vectorised reduction — only ~0.02 s of the epoch); ``|w_j|`` cached (with fast learning the new value is
  the ``|A ∧ w_J|`` already computed); no sort — a one-pass partial selection of the TOP_K best candidates,
  falling back to repeated max-scans from the K-th position for long searches (the walk, not the
  arithmetic, was most of the time: 0.09 → 0.07 s); arrays grown by doubling inside the kernel.
  A transposed (feature-major) training layout was measured and gave nothing.
- Testing, 16 inputs × 8 features through 5 voters × 1,684 categories, distributed test: 0.85 ms (first
  version: row layout, scatter into class scores) → 0.37 ms. What mattered: all voters in one call; the
  weights *transposed* ``(2M, n)`` so the box distances accumulate in long vectorised loops over
  categories, both halves of a feature per pass; ``error_model="numpy"`` (numba's default inserts a
  ZeroDivisionError check per division, which blocks vectorisation — 2× on the CAM pass); categories
  pre-sorted by class, so class scores are segment sums instead of a scatter (a store-to-load dependency
  per category); the usual powers unrolled.
- ``fastmath`` with re-association only (training: no ``nnan``/``ninf``, which would break the ``inf``
  start values; testing may add ``nnan`` since its inputs are validated). Results are deterministic for a
  given machine; another CPU's vector width may change the last bit of a sum, hence of a T tie.

Testing measures the distance to each box directly, ``d_j = Σ max(w_j − A, 0) + α·size_j`` (exactly
``M − T_j`` for CBD), so the point-box case ``d_j = 0`` is not lost to float32 cancellation.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba as nb
import numpy as np
import numpy.typing as npt

CHOICE_CBD = 0
CHOICE_WEBER = 1

# Re-association lets LLVM vectorise the float reductions; results are deterministic for a given machine.
_FASTMATH = {"reassoc", "contract", "nsz"}
# Testing kernels see only validated finite inputs and weights and use no NaN markers, so they may also
# assume no NaNs: that lets the min-reductions vectorise.
_FASTMATH_TEST = {"reassoc", "contract", "nsz", "nnan"}

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
I32 = npt.NDArray[np.int32]
I64 = npt.NDArray[np.int64]

_Fn = TypeVar("_Fn", bound=Callable[..., Any])


def _jit(fast: bool = True, *, test: bool = False, inline: bool = False) -> Callable[[_Fn], _Fn]:
    """``numba.njit(cache=True)``, typed for mypy (numba ships no stubs); ``inline`` inlines it at numba IR
    level into every jitted caller (so constant arguments propagate into its loops)."""
    flags: set[str] | bool = (_FASTMATH_TEST if test else _FASTMATH) if fast else False
    # error_model="numpy": no ZeroDivisionError check per division, which would stop vectorisation
    return cast(
        Callable[[_Fn], _Fn],
        nb.njit(cache=True, fastmath=flags, error_model="numpy", inline="always" if inline else "never"),
    )


@_jit()
def _complement(x: F32, A: F32) -> None:  # pragma: no cover - compiled
    m = x.shape[0]
    for i in range(m):
        A[i] = x[i]
        A[m + i] = np.float32(1.0) - x[i]


@_jit()
def _choice_one(  # noqa: PLR0917
    A: F32, W: F32, wsum: F32, n_cat: int, alpha: float, choice: int, match: F32, T: F64
) -> None:  # pragma: no cover - compiled
    """``match[j] = |A ∧ w_j|`` and ``T[j]`` (CBD or Weber) for the live categories."""
    two_m = A.shape[0]
    m = two_m // 2
    one_minus_alpha = 1.0 - alpha
    for j in range(n_cat):
        s = np.float32(0.0)
        for i in range(two_m):
            a = A[i]
            w = W[j, i]
            s += a if a < w else w
        match[j] = s
        if choice == CHOICE_CBD:
            T[j] = s + one_minus_alpha * (m - wsum[j])
        else:
            T[j] = s / (alpha + wsum[j])


@_jit(fast=False)
def choice_values(  # noqa: PLR0917
    X: F32, W: F32, wsum: F32, n_cat: int, alpha: float, choice: int
) -> tuple[F64, F64]:
    """``(T, match)`` arrays ``(n, n_cat)`` for inputs ``X`` — the exact values training compares."""
    n, m = X.shape
    T = np.empty((n, n_cat), dtype=np.float64)
    match = np.empty((n, n_cat), dtype=np.float64)
    A = np.empty(2 * m, dtype=np.float32)
    mb = np.empty(max(n_cat, 1), dtype=np.float32)
    tb = np.empty(max(n_cat, 1), dtype=np.float64)
    for k in range(n):
        _complement(X[k], A)
        _choice_one(A, W, wsum, n_cat, alpha, choice, mb, tb)
        for j in range(n_cat):
            T[k, j] = tb[j]
            match[k, j] = mb[j]
    return T, match


TOP_K = 8  # candidates kept by the partial selection of the training search


@_jit()
def _top_k(T: F64, n_cat: int, t_u: float, top_t: F64, top_j: I64) -> int:  # pragma: no cover - compiled
    """Fill ``top_t/top_j`` with the best ``TOP_K`` nodes with ``T > t_u`` in (T desc, index asc) order.

    Returns how many were found. One pass; the insertion branch is rarely taken once the list is full.
    """
    n_top = 0
    thr = t_u
    for j in range(n_cat):
        tj = T[j]
        if tj > thr:  # strict: a later index never beats an equal T
            p = n_top if n_top < TOP_K else TOP_K - 1
            while p > 0 and top_t[p - 1] < tj:
                top_t[p] = top_t[p - 1]
                top_j[p] = top_j[p - 1]
                p -= 1
            top_t[p] = tj
            top_j[p] = j
            if n_top < TOP_K:
                n_top += 1
            if n_top == TOP_K:
                thr = top_t[TOP_K - 1]
    return n_top


@_jit(fast=False)
def _grow(W: F32, wsum: F32, labels: I32, counts: I64) -> tuple[F32, F32, I32, I64]:  # pragma: no cover
    cap = W.shape[0]
    new_cap = max(16, 2 * cap)
    W2 = np.ones((new_cap, W.shape[1]), dtype=np.float32)
    W2[:cap] = W
    s2 = np.zeros(new_cap, dtype=np.float32)
    s2[:cap] = wsum
    l2 = np.zeros(new_cap, dtype=np.int32)
    l2[:cap] = labels
    c2 = np.zeros(new_cap, dtype=np.int64)
    c2[:cap] = counts
    return W2, s2, l2, c2


@_jit()
def train_epoch(  # noqa: PLR0917
    X: F32,
    y: I32,
    order: I64,
    W: F32,
    wsum: F32,
    labels: I32,
    counts: I64,
    n_cat: int,
    alpha: float,
    beta: float,
    epsilon: float,
    rho_bar: float,
    choice: int,
) -> tuple[F32, F32, I32, I64, int, int, int]:
    """Present ``X[order[k]]`` with class ``y[order[k]]`` for k = 0, 1, … once each (one epoch).

    Returns ``(W, wsum, labels, counts, n_cat, n_match_tracking, n_skipped)`` — the arrays may be new
    (grown) ones. ``n_skipped`` counts inputs that could not be learned at all (MT+ pushed ρ above 1 on
    an input identical to a box of another class: the uncommitted node fails vigilance too, as in 1992).

    Search (default ARTMAP training): candidates are committed nodes with ``T_j > T_u``, visited in
    descending T, ties to the lower index; a node with ``|A ∧ w_j| / M < ρ`` is skipped (reset); a node of
    the right class resonates and learns; a node of the wrong class raises ``ρ = |A ∧ w_J| / M + ε``
    (match tracking) and the walk continues past it — so MT− (ε < 0) never revisits the rejected node.
    When the list runs out a new node is committed with ``w = A``.
    """
    m = X.shape[1]
    two_m = 2 * m
    A = np.empty(two_m, dtype=np.float32)
    cap = W.shape[0]
    match = np.empty(max(cap, 16), dtype=np.float32)
    T = np.empty(max(cap, 16), dtype=np.float64)
    t_u = alpha * m if choice == CHOICE_CBD else m / (alpha + 2.0 * m)
    top_t = np.empty(TOP_K, dtype=np.float64)
    top_j = np.empty(TOP_K, dtype=np.int64)
    n_mt = 0
    n_skipped = 0
    for k in range(order.shape[0]):
        idx = order[k]
        cls = y[idx]
        _complement(X[idx], A)
        _choice_one(A, W, wsum, n_cat, alpha, choice, match, T)
        rho_m = rho_bar * m  # vigilance as a bound on |A ∧ w| (avoids a division per node)
        # The K best candidates (T desc, index asc) in one predictable pass; the walk almost always
        # ends among them, and continues with full scans from the K-th position when it does not.
        n_top = _top_k(T, n_cat, t_u, top_t, top_j)
        chosen = -1
        for q in range(n_top):
            j = top_j[q]
            if match[j] < rho_m:  # reset: fails vigilance
                continue
            if labels[j] == cls:
                chosen = j
                break
            n_mt += 1
            rho_m = match[j] + epsilon * m
        if chosen < 0 and n_top == TOP_K:
            last_t = top_t[TOP_K - 1]
            last_j = top_j[TOP_K - 1]
            while True:
                best = -1
                best_t = t_u
                for j in range(n_cat):
                    tj = T[j]
                    # strictly after the previous position in (T desc, index asc) order …
                    if tj > last_t or (tj == last_t and j <= last_j):
                        continue
                    # … beating the uncommitted node (and the best so far; '>' keeps the lowest index) …
                    if tj > best_t and match[j] >= rho_m:  # … and passing vigilance
                        best_t = tj
                        best = j
                if best < 0:
                    break
                last_t = best_t
                last_j = best
                if labels[best] == cls:
                    chosen = best
                    break
                n_mt += 1
                rho_m = match[best] + epsilon * m
        if chosen >= 0:
            J = chosen
            if beta >= 1.0:
                for i in range(two_m):
                    W[J, i] = min(W[J, i], A[i])
                wsum[J] = match[J]
            else:
                s = np.float32(0.0)
                for i in range(two_m):
                    a = A[i]
                    w = W[J, i]
                    mn = a if a < w else w
                    nw = np.float32(beta * mn + (1.0 - beta) * w)
                    W[J, i] = nw
                    s += nw
                wsum[J] = s
            counts[J] += 1
        elif rho_m <= m:  # the uncommitted node (|A ∧ 1| = M) passes vigilance
            if n_cat == W.shape[0]:
                W, wsum, labels, counts = _grow(W, wsum, labels, counts)
                match = np.empty(W.shape[0], dtype=np.float32)
                T = np.empty(W.shape[0], dtype=np.float64)
            s = np.float32(0.0)
            for i in range(two_m):
                W[n_cat, i] = A[i]
                s += A[i]
            wsum[n_cat] = s
            labels[n_cat] = cls
            counts[n_cat] = 1
            n_cat += 1
        else:
            n_skipped += 1
    return W, wsum, labels, counts, n_cat, n_mt, n_skipped


@_jit()
def box_sizes(W: F32, n_cat: int) -> F64:
    """``size_j = Σ_i (v_i − u_i) = M − |w_j|`` computed without cancellation, float64 (n_cat,)."""
    m = W.shape[1] // 2
    out = np.empty(n_cat, dtype=np.float64)
    for j in range(n_cat):
        s = 0.0
        for i in range(m):
            s += (1.0 - W[j, m + i]) - W[j, i]
        out[j] = s if s > 0.0 else 0.0
    return out


MAX_POWER = 32.0  # (1 / point_tol)^p must stay far below the float64 limit


@_jit(test=True)
def _winner_class(d: F64, orig: I64, seg: I64, out_row: F64) -> None:  # pragma: no cover - compiled
    """Winner-take-all: class of the smallest ``d`` (largest T), lowest original index on ties."""
    n_cat = d.shape[0]
    # four partial minima let the reduction vectorise
    m0 = m1 = m2 = m3 = np.inf
    j = 0
    while j + 4 <= n_cat:
        m0 = d[j] if d[j] < m0 else m0
        m1 = d[j + 1] if d[j + 1] < m1 else m1
        m2 = d[j + 2] if d[j + 2] < m2 else m2
        m3 = d[j + 3] if d[j + 3] < m3 else m3
        j += 4
    while j < n_cat:
        m0 = d[j] if d[j] < m0 else m0
        j += 1
    dmin = min(m0, m1, m2, m3)
    best = -1
    for j in range(n_cat):
        if d[j] == dmin and (best < 0 or orig[j] < orig[best]):
            best = j
    for c in range(seg.shape[0] - 1):
        out_row[c] = 1.0 if seg[c] <= best < seg[c + 1] else 0.0


@_jit(test=True, inline=True)
def _segment_sum_inv_pow2k(  # noqa: PLR0917
    d: F64, weight: F64, a: int, b: int, d_limit: float, squarings: int
) -> float:
    """``Σ_{a <= j < b, d_j < d_limit} weight_j·(1 / d_j)^p`` for ``p = 2^(squarings + 1)``, by repeated squaring.

    Inlined into :func:`_cam_class_sums` with a literal ``squarings``, so the squaring loop unrolls away.
    """
    sc = 0.0
    for j in range(a, b):
        t = 1.0 / d[j]
        for _ in range(squarings):
            t = t * t
        sc += weight[j] * t * t if d[j] < d_limit else 0.0
    return sc


@_jit(test=True)
def _cam_class_sums(  # noqa: PLR0917
    d: F64, weight: F64, seg: I64, d_limit: float, power: float, out_row: F64
) -> None:
    """``out_row[c] = Σ_{j in class c, d_j < d_limit} weight_j·(1 / d_j)^p`` (unnormalised).

    ``d_j > point_tol`` and ``p ≤ MAX_POWER`` keep every term finite without rescaling. The usual powers
    get their own loop with the power unrolled, so each class segment is one vectorised reduction.
    """
    for c in range(seg.shape[0] - 1):
        a = seg[c]
        b = seg[c + 1]
        sc = 0.0
        if power == 1.0:
            for j in range(a, b):
                sc += weight[j] / d[j] if d[j] < d_limit else 0.0
        # The constant squaring counts reach the inlined helper, so each loop is unrolled and vectorised.
        elif power == 2.0:
            sc = _segment_sum_inv_pow2k(d, weight, a, b, d_limit, 0)
        elif power == 4.0:
            sc = _segment_sum_inv_pow2k(d, weight, a, b, d_limit, 1)
        elif power == 8.0:
            sc = _segment_sum_inv_pow2k(d, weight, a, b, d_limit, 2)
        elif power == 16.0:
            sc = _segment_sum_inv_pow2k(d, weight, a, b, d_limit, 3)
        else:
            for j in range(a, b):
                sc += weight[j] * (1.0 / d[j]) ** power if d[j] < d_limit else 0.0
        out_row[c] = sc


@_jit(test=True)
def predict_scores(  # noqa: PLR0917
    X: F32,
    WT: F32,
    size: F64,
    weight: F64,
    orig: I64,
    seg: I64,
    alpha: float,
    choice: int,
    distributed: bool,
    power: float,
    point_tol: float,
    out: F64,
) -> None:
    """Write class scores ``out[k, c]`` (each row sums to 1) for inputs ``X``.

    Layout (see :func:`pack_for_test`): the live categories are reordered by class, class c owning
    columns ``seg[c]:seg[c+1]``; ``WT`` is their *transposed* float32 weights ``(2M, n_cat)`` so the
    distance to all boxes accumulates in long vectorised loops; ``size`` the box sizes, ``weight`` the
    multiplier of y (instance counts, or ones), ``orig`` the original category index (for ties).

    Winner-take-all: the category with the largest T (lowest original index on ties) gives its class 1.
    Distributed (default ARTMAP / ARTMAP-IC): over Λ = {j : T_j > T_u}, point boxes (``d_j ≤ point_tol``)
    share y equally if there are any; else ``y_j ∝ (1 / d_j)^p`` with ``d_j = T_max − T_j`` (CBD: T_max = M;
    Weber, an extension: T_max = M / (α + M), the point-box value). ``Y_j ∝ weight_j·y_j``.
    If Λ is empty the winner-take-all answer is used.
    """
    n, m = X.shape
    n_cat = WT.shape[1]
    n_classes = seg.shape[0] - 1
    e = np.empty(n_cat, dtype=np.float32)
    d = np.empty(n_cat, dtype=np.float64)
    A = np.empty(2 * m, dtype=np.float32)
    zero = np.float32(0.0)
    if choice == CHOICE_CBD:
        t_max = float(m)
        d_limit = (1.0 - alpha) * m  # T_j > αM  ⇔  d_j < (1 − α)M
    else:
        t_max = m / (alpha + m)
        d_limit = t_max - m / (alpha + 2.0 * m)
    for k in range(n):
        for c in range(n_classes):
            out[k, c] = 0.0
        if n_cat == 0:
            continue
        _complement(X[k], A)
        for j in range(n_cat):
            e[j] = zero
        # d_j = Σ max(w − A, 0): both halves of a feature in one pass (halves the traffic on e); each term
        # is exactly 0 for an input equal to the box corner it was learned from
        for i in range(m):
            a = A[i]
            ac = A[m + i]
            row_u = WT[i]
            row_c = WT[m + i]
            for j in range(n_cat):
                du = row_u[j] - a
                dc = row_c[j] - ac
                e[j] += (du if du > zero else zero) + (dc if dc > zero else zero)
        if choice == CHOICE_CBD:
            for j in range(n_cat):
                d[j] = e[j] + alpha * size[j]
        else:
            for j in range(n_cat):
                wj = m - size[j]
                d[j] = t_max - (wj - e[j]) / (alpha + wj)
        if not distributed:
            _winner_class(d, orig, seg, out[k])
            continue
        n_point = 0
        for j in range(n_cat):
            n_point += 1 if d[j] <= point_tol else 0
        if n_point > 0:
            for c in range(n_classes):
                sc = 0.0
                for j in range(seg[c], seg[c + 1]):
                    sc += weight[j] if d[j] <= point_tol else 0.0
                out[k, c] = sc
        else:
            _cam_class_sums(d, weight, seg, d_limit, power, out[k])
        total = 0.0
        for c in range(n_classes):
            total += out[k, c]
        if total > 0.0:
            for c in range(n_classes):
                out[k, c] /= total
        else:  # Λ empty: no category beats the uncommitted node
            _winner_class(d, orig, seg, out[k])


@_jit(fast=False)
def predict_scores_multi(  # noqa: PLR0917
    X: F32,
    WT_flat: F32,
    size_all: F64,
    weight_all: F64,
    orig_all: I64,
    seg_all: I64,
    offsets: I64,
    alpha: float,
    choice: int,
    distributed: bool,
    power: float,
    point_tol: float,
    out: F64,
) -> None:
    """``predict_scores`` for V networks packed end to end; ``out`` is ``(V, n, K)``.

    Voter v owns categories ``offsets[v]:offsets[v+1]``; its transposed weights ``(2M, n_v)`` are stored
    C-contiguous in ``WT_flat[2M·offsets[v] : 2M·offsets[v+1]]`` and its class segments in
    ``seg_all[v]`` (``(V, K + 1)``). One call per control cycle for the whole ensemble.
    """
    two_m = 2 * X.shape[1]
    for v in range(offsets.shape[0] - 1):
        a = offsets[v]
        b = offsets[v + 1]
        WT = WT_flat[two_m * a : two_m * b].reshape((two_m, b - a))
        predict_scores(
            X, WT, size_all[a:b], weight_all[a:b], orig_all[a:b], seg_all[v], alpha, choice, distributed, power,
            point_tol, out[v],
        )


def pack_for_test(
    W: F32, labels: I32, counts: I64, n_classes: int, use_counts: bool
) -> tuple[F32, F64, F64, I64, I64]:
    """Reorder live categories by class for :func:`predict_scores`: ``(WT, size, weight, orig, seg)``."""
    orig = np.argsort(labels, kind="stable").astype(np.int64)
    Ws = np.ascontiguousarray(W[orig])
    seg = np.searchsorted(labels[orig], np.arange(n_classes + 1), side="left").astype(np.int64)
    weight = counts[orig].astype(np.float64) if use_counts else np.ones(orig.shape[0], dtype=np.float64)
    return np.ascontiguousarray(Ws.T), box_sizes(Ws, Ws.shape[0]), weight, orig, seg
