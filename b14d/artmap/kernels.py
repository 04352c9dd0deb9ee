"""Numba kernels of fuzzy ARTMAP: one whole training epoch, and batched testing, each in one call.

Conventions shared by every kernel (the Python classes guarantee them; the kernels do not re-check):

- ``X`` is ``float32 (n, M)`` in [0, 1]; complement coding ``A = (a, 1 - a)`` is done here, in float32.
- The network state is a set of capacity arrays, of which the first ``n_cat`` rows are live:
  ``W float32 (cap, 2M)`` category boxes, ``wsum float32 (cap,)`` = ``|w_j|`` (kept up to date
  incrementally: with fast learning the new ``|w_J|`` is the ``|A ∧ w_J|`` already computed for the choice),
  ``labels int32 (cap,)`` class index of each category, ``counts int64 (cap,)`` instance counts.
- ``choice`` is ``CHOICE_CBD`` (0) or ``CHOICE_WEBER`` (1).

Speed tricks that mattered (see ``benchmarks/bench_artmap.py``): the whole epoch inside one njit call;
float32 contiguous rows so the ``|A ∧ w_j|`` reduction vectorises (``fastmath`` with re-association only —
no ``nnan``/``ninf``, which would break the marker values); no sort — the search walks the candidates by
repeated max-selection in (T descending, index ascending) order, which costs one cheap scan per reset;
``|w_j|`` cached; arrays grown by doubling inside the kernel.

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

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
I32 = npt.NDArray[np.int32]
I64 = npt.NDArray[np.int64]

_Fn = TypeVar("_Fn", bound=Callable[..., Any])


def _jit(fast: bool = True) -> Callable[[_Fn], _Fn]:
    """``numba.njit(cache=True)``, typed for mypy (numba ships no stubs)."""
    return cast(Callable[[_Fn], _Fn], nb.njit(cache=True, fastmath=_FASTMATH if fast else False))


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
    n_mt = 0
    n_skipped = 0
    for k in range(order.shape[0]):
        idx = order[k]
        cls = y[idx]
        _complement(X[idx], A)
        _choice_one(A, W, wsum, n_cat, alpha, choice, match, T)
        rho_m = rho_bar * m  # vigilance as a bound on |A ∧ w| (avoids a division per node)
        last_t = np.inf
        last_j = -1
        chosen = -1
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


@_jit()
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
    y = np.empty(n_cat, dtype=np.float64)
    base = np.empty(n_cat, dtype=np.float64)
    A = np.empty(2 * m, dtype=np.float32)
    zero = np.float32(0.0)
    if choice == CHOICE_CBD:
        t_max = float(m)
        d_limit = (1.0 - alpha) * m  # T_j > αM  ⇔  d_j < (1 − α)M
    else:
        t_max = m / (alpha + m)
        d_limit = t_max - m / (alpha + 2.0 * m)
    ip = int(power)
    integral = ip == power and 0 < ip <= 64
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
        dmin = np.inf
        if choice == CHOICE_CBD:
            for j in range(n_cat):
                dj = e[j] + alpha * size[j]
                d[j] = dj
                dmin = min(dmin, dj)
        else:
            for j in range(n_cat):
                wj = m - size[j]
                dj = t_max - (wj - e[j]) / (alpha + wj)
                d[j] = dj
                dmin = min(dmin, dj)
        if not distributed or dmin >= d_limit:
            best = -1
            for j in range(n_cat):
                if d[j] == dmin and (best < 0 or orig[j] < orig[best]):
                    best = j
            for c in range(n_classes):
                if seg[c] <= best < seg[c + 1]:
                    out[k, c] = 1.0
            continue
        if dmin <= point_tol:
            for j in range(n_cat):
                y[j] = weight[j] if d[j] <= point_tol else 0.0
        else:
            # y_j = (dmin / d_j)^p ≤ 1 (no overflow for any p); integer p by squaring, one vectorised
            # pass over the categories per step
            for j in range(n_cat):
                r = dmin / d[j] if d[j] < d_limit else 0.0
                base[j] = r
                y[j] = weight[j] * r if integral else weight[j] * r**power
            if integral:
                q = ip >> 1
                for j in range(n_cat):
                    base[j] *= base[j]
                while q > 0:
                    if q & 1:
                        for j in range(n_cat):
                            y[j] *= base[j]
                    q >>= 1
                    if q > 0:
                        for j in range(n_cat):
                            base[j] *= base[j]
        total = 0.0
        for c in range(n_classes):
            sc = 0.0
            for j in range(seg[c], seg[c + 1]):
                sc += y[j]
            out[k, c] = sc
            total += sc
        for c in range(n_classes):
            out[k, c] /= total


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
