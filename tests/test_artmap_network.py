"""FuzzyARTMAP: the equations on hand-worked 1-D and 2-D cases, match tracking, pruning, inputs, determinism."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from b14d.artmap import ArtmapError, FuzzyARTMAP, NotFittedError, kernels

ALPHA = 0.01


def test_commit_resonate_and_match_track_2d() -> None:
    net = FuzzyARTMAP()
    X = np.array([[0.25, 0.25], [0.5, 0.5], [0.75, 0.75]])
    net.fit(X[:1], [0])
    assert net.n_categories_ == 1
    np.testing.assert_array_equal(net.weights_, [[0.25, 0.25, 0.75, 0.75]])  # new category: w = A
    # (0.5, 0.5): |A∧w0| = 0.25+0.25+0.5+0.5 = 1.5, |w0| = 2 → T0 = 1.5 + 0.99·0 = 1.5 > T_u = αM = 0.02
    np.testing.assert_allclose(net.choice_values(X[1:2]), [[1.5]])
    assert net.uncommitted_value() == pytest.approx(0.02)
    net.partial_fit(X[1:2], [0])
    assert net.n_categories_ == 1
    np.testing.assert_array_equal(net.weights_, [[0.25, 0.25, 0.5, 0.5]])  # w ← A ∧ w
    np.testing.assert_array_equal(net.instance_counts_, [2])
    # (0.75, 0.75) class 1: |A∧w0| = 1.0, T0 = 1.0 + 0.99·0.5 = 1.495 → wrong class → ρ = 0.5 − 0.001,
    # nothing else to search → commit category 1
    np.testing.assert_allclose(net.choice_values(X[2:3]), [[1.495]])
    net.partial_fit(X[2:3], [1])
    assert net.n_categories_ == 2
    assert net.n_match_tracking_ == 1
    np.testing.assert_array_equal(net.weights_[1], [0.75, 0.75, 0.25, 0.25])
    np.testing.assert_array_equal(net.category_labels_, [0, 1])
    np.testing.assert_array_equal(net.instance_counts_, [2, 1])
    # T at (0.5, 0.75): |A∧w0| = 1.25 → 1.25 + 0.99·0.5 = 1.745; |A∧w1| = 1.75, |w1| = 2 → 1.75
    np.testing.assert_allclose(net.choice_values([[0.5, 0.75]]), [[1.745, 1.75]])
    np.testing.assert_allclose(net.match_values([[0.5, 0.75]]), [[1.25 / 2, 1.75 / 2]])


def test_fit_equals_the_same_steps_online() -> None:
    X = np.array([[0.25, 0.25], [0.5, 0.5], [0.75, 0.75]])
    a = FuzzyARTMAP().fit(X, [0, 0, 1])
    b = FuzzyARTMAP()
    for row, label in zip(X, [0, 0, 1], strict=True):
        b.partial_fit(row[None, :], [label])
    np.testing.assert_array_equal(a.weights_, b.weights_)
    np.testing.assert_array_equal(a.instance_counts_, b.instance_counts_)


def test_weber_choice_values() -> None:
    net = FuzzyARTMAP(choice="weber").fit([[0.25, 0.25], [0.5, 0.5]], [0, 0])
    # w0 = (0.25, 0.25, 0.5, 0.5), |w0| = 1.5; at (0.75, 0.75): |A∧w0| = 1.0 → T = 1.0 / (0.01 + 1.5)
    np.testing.assert_allclose(net.choice_values([[0.75, 0.75]]), [[1.0 / 1.51]], rtol=1e-6)
    assert net.uncommitted_value() == pytest.approx(2 / (0.01 + 4))


def _mt_sequence() -> tuple[np.ndarray, np.ndarray]:
    # 1-D. After four inputs: category 0 = box [0, 0.5] (class 0), category 1 = box [0, 0.25] (class 1).
    # Fifth input 0.75 (class 1): |A∧w| = 0.25 for both; T0 = 0.25 + 0.99·0.5 = 0.745 (wrong class)
    # > T1 = 0.25 + 0.99·0.25 = 0.4975. Match tracking sets ρ = 0.25 + ε: MT− lets category 1 resonate,
    # MT+ resets it and commits a new category.
    return np.array([[0.0], [0.5], [0.25], [0.0], [0.75]]), np.array([0, 0, 1, 1, 1])


def test_mt_minus_resonates_at_equal_match() -> None:
    X, y = _mt_sequence()
    net = FuzzyARTMAP(epsilon=-0.001).fit(X[:4], y[:4])
    np.testing.assert_array_equal(net.weights_, [[0.0, 0.5], [0.0, 0.75]])
    np.testing.assert_allclose(net.choice_values(X[4:]), [[0.745, 0.4975]])
    net.partial_fit(X[4:], y[4:])
    assert net.n_categories_ == 2
    np.testing.assert_array_equal(net.weights_, [[0.0, 0.5], [0.0, 0.25]])
    np.testing.assert_array_equal(net.instance_counts_, [2, 3])
    assert net.n_match_tracking_ == 3


def test_mt_plus_resets_at_equal_match() -> None:
    X, y = _mt_sequence()
    net = FuzzyARTMAP(epsilon=0.001).fit(X, y)
    assert net.n_categories_ == 3
    np.testing.assert_array_equal(net.weights_, [[0.0, 0.5], [0.0, 0.75], [0.75, 0.25]])
    np.testing.assert_array_equal(net.category_labels_, [0, 1, 1])
    np.testing.assert_array_equal(net.instance_counts_, [2, 2, 1])


def test_conflicting_duplicates_mt_minus_vs_plus() -> None:
    X = np.array([[0.5, 0.5], [0.5, 0.5]])
    minus = FuzzyARTMAP(epsilon=-0.001).fit(X, [0, 1])
    assert minus.n_categories_ == 2  # ρ = 1 − 0.001: the uncommitted node still passes
    plus = FuzzyARTMAP(epsilon=0.001).fit(X, [0, 1])
    assert plus.n_categories_ == 1  # ρ = 1 + 0.001 > 1: nothing can code it (1992 behaviour)
    # ties go to the lowest index: the same input again walks past category 0 (T tie) to category 1
    minus.partial_fit(X[:1], [1])
    assert minus.n_categories_ == 2
    np.testing.assert_array_equal(minus.instance_counts_, [1, 2])
    wta = FuzzyARTMAP(test="wta").fit(X, [0, 1])
    assert wta.predict(X[:1])[0] == 0  # equal T: the lower index wins
    np.testing.assert_allclose(minus.predict_proba(X[:1]), [[0.5, 0.5]])  # point boxes share


def test_vigilance_reset_commits_new_category() -> None:
    X = np.array([[0.0], [0.5], [0.625]])
    loose = FuzzyARTMAP(rho_bar=0.0).fit(X, [0, 0, 0])
    assert loose.n_categories_ == 1
    strict = FuzzyARTMAP(rho_bar=0.875).fit(X, [0, 0, 0])
    # 0.5 vs box [0,0]: |A∧w|/M = 0.5 < 0.875 → reset → new; 0.625 vs [0.5]: 0.875 ≥ 0.875 → resonates
    assert strict.n_categories_ == 2
    np.testing.assert_array_equal(strict.weights_, [[0.0, 1.0], [0.5, 0.375]])
    assert strict.n_match_tracking_ == 0


def test_slow_learning() -> None:
    net = FuzzyARTMAP(beta=0.5).fit([[0.25, 0.25], [0.5, 0.5]], [0, 0])
    np.testing.assert_allclose(net.weights_, [[0.25, 0.25, 0.625, 0.625]])  # ½(A∧w) + ½w


def _two_category_net(**params: object) -> FuzzyARTMAP:
    # category 0 = box [0.25, 0.5]² (class 0, count 2); category 1 = point (0.75, 0.75) (class 1, count 1)
    return FuzzyARTMAP(**params).fit([[0.25, 0.25], [0.5, 0.5], [0.75, 0.75]], [0, 0, 1])  # type: ignore[arg-type]


def test_distributed_cam_rule_hand_worked() -> None:
    q = [[0.5, 0.75]]
    # M − T0 = d0 = 0.25 + α·0.5 = 0.255, d1 = 0.25 (point box, outside it by 0.25)
    y0, y1 = 1 / 0.255, 1 / 0.25
    np.testing.assert_allclose(_two_category_net(power=1.0).predict_proba(q), [[y0 / (y0 + y1), y1 / (y0 + y1)]])
    y0, y1 = 1 / 0.255**2, 1 / 0.25**2
    np.testing.assert_allclose(_two_category_net(power=2.0).predict_proba(q), [[y0 / (y0 + y1), y1 / (y0 + y1)]])
    y0, y1 = 2 / 0.255, 1 / 0.25  # instance counts 2 and 1
    np.testing.assert_allclose(
        _two_category_net(power=1.0, use_counts=True).predict_proba(q), [[y0 / (y0 + y1), y1 / (y0 + y1)]]
    )
    for p in (2.5, 3.0, 4.0, 8.0, 16.0, 32.0):  # the unrolled powers and the general one
        expected = 0.25**-p / (0.25**-p + 0.255**-p)
        np.testing.assert_allclose(_two_category_net(power=p).predict_proba(q)[0, 1], expected, rtol=1e-9)
    np.testing.assert_array_equal(_two_category_net(test="wta").predict_proba(q), [[0.0, 1.0]])
    # inside the class-0 box: M − T0 = α·0.5, far below d1 → class 0 dominates
    assert _two_category_net().predict([[0.3, 0.4]])[0] == 0
    # exactly on the point box: y shared among point boxes only
    np.testing.assert_array_equal(_two_category_net().predict_proba([[0.75, 0.75]]), [[0.0, 1.0]])


def test_distributed_weber_uses_distance_to_the_point_box_value() -> None:
    net = _two_category_net(choice="weber", power=2.0)
    q = [[0.5, 0.75]]
    d = 2 / (ALPHA + 2) - net.choice_values(q)[0]  # T_max − T_j
    y = d**-2.0
    np.testing.assert_allclose(net.predict_proba(q)[0], y / y.sum(), rtol=1e-6)
    np.testing.assert_array_equal(net.predict_proba([[0.75, 0.75]]), [[0.0, 1.0]])


def test_default_power_is_the_measured_one() -> None:
    assert FuzzyARTMAP().power == 4.0 and FuzzyARTMAP().use_counts is False


def test_distributed_excludes_categories_at_or_below_uncommitted_value() -> None:
    net = FuzzyARTMAP().fit([[0.0], [0.75]], [0, 1])
    # at a = 1: T0 = 0 + 0.99·0 = 0 ≤ αM (excluded); T1 = 0.75 > αM → class 1 gets everything
    np.testing.assert_allclose(net.choice_values([[1.0]]), [[0.0, 0.75]])
    np.testing.assert_array_equal(net.predict_proba([[1.0]]), [[0.0, 1.0]])
    lone = FuzzyARTMAP().fit([[0.0]], [3])
    np.testing.assert_array_equal(lone.predict_proba([[1.0]]), [[1.0]])  # Λ empty → winner-take-all
    np.testing.assert_array_equal(lone.predict([[1.0]]), [3])


def test_predict_range_continuous_and_discrete() -> None:
    net = _two_category_net(power=1.0)
    centres = np.array([1.0, 3.0])
    p = net.predict_proba([[0.5, 0.75]])[0]
    np.testing.assert_allclose(net.predict_range([[0.5, 0.75]], centres), [p[0] * 1.0 + p[1] * 3.0])
    np.testing.assert_allclose(net.predict_range([[0.5, 0.75]], centres, discrete=True), [3.0])
    with pytest.raises(ArtmapError, match="do not index"):
        net.predict_range([[0.5, 0.75]], [1.0])


def test_prune_by_instance_count() -> None:
    net = _two_category_net()
    net.prune(1)
    assert net.n_categories_ == 2
    net.prune(2)
    assert net.n_categories_ == 1
    np.testing.assert_array_equal(net.category_labels_, [0])
    assert net.predict([[0.75, 0.75]])[0] == 0
    with pytest.raises(ArtmapError, match="remove all 1"):
        net.prune(3)
    net.partial_fit([[0.9, 0.9]], [1])  # still learns after pruning
    assert net.n_categories_ == 2


def test_string_labels_and_new_classes_online() -> None:
    net = FuzzyARTMAP().partial_fit([[0.1]], ["near"])
    net.partial_fit([[0.9]], ["far"])
    np.testing.assert_array_equal(net.classes_, ["far", "near"])
    np.testing.assert_array_equal(net.category_labels_, ["near", "far"])
    np.testing.assert_array_equal(net.predict([[0.1], [0.9]]), ["near", "far"])
    assert net.predict_proba([[0.5]]).shape == (1, 2)
    declared = FuzzyARTMAP().partial_fit([[0.1]], [1], classes=[0, 1, 2])
    assert declared.predict_proba([[0.1]]).shape == (1, 3)


def test_growth_online_matches_batch() -> None:
    rng = np.random.default_rng(3)
    X = rng.random((300, 3))
    y = rng.integers(0, 7, 300)
    batch = FuzzyARTMAP().fit(X, y)
    online = FuzzyARTMAP()
    for i in range(300):
        online.partial_fit(X[i : i + 1], y[i : i + 1])
    assert batch.n_categories_ > 16  # beyond the first capacity
    np.testing.assert_array_equal(batch.weights_, online.weights_)
    np.testing.assert_array_equal(batch.category_labels_, online.category_labels_)
    np.testing.assert_array_equal(batch.instance_counts_, online.instance_counts_)
    assert int(batch.instance_counts_.sum()) == 300


def test_deterministic_and_order_dependent() -> None:
    rng = np.random.default_rng(0)
    X = rng.random((400, 4))
    y = (X[:, 0] + X[:, 1] > 1).astype(int)
    a = FuzzyARTMAP().fit(X, y)
    b = FuzzyARTMAP().fit(X.copy(), y.copy())
    np.testing.assert_array_equal(a.weights_, b.weights_)
    np.testing.assert_array_equal(a.predict_proba(X), b.predict_proba(X))
    order = rng.permutation(400)
    c = FuzzyARTMAP().fit(X, y, order=order)
    d = FuzzyARTMAP().fit(X[order], y[order])
    np.testing.assert_array_equal(c.weights_, d.weights_)
    assert c.n_categories_ != a.n_categories_ or not np.array_equal(c.weights_, a.weights_)


def test_bad_inputs_name_the_problem() -> None:
    net = FuzzyARTMAP()
    with pytest.raises(NotFittedError, match="not fitted"):
        net.predict([[0.5]])
    with pytest.raises(ValueError, match="not fitted"):  # NotFittedError is a ValueError
        _ = net.weights_
    with pytest.raises(ArtmapError, match=r"\[0, 1\].*1.5 at row 1, column 0"):
        net.fit([[0.5], [1.5]], [0, 1])
    with pytest.raises(ArtmapError, match=r"-0\.1"):
        net.fit([[-0.1]], [0])
    with pytest.raises(ArtmapError, match=r"non-finite.*row 0, column 1"):
        net.fit([[0.5, np.nan]], [0])
    with pytest.raises(ArtmapError, match="2-D"):
        net.fit([0.5, 0.2], [0, 1])
    with pytest.raises(ArtmapError, match="2 labels but X has 1 rows"):
        net.fit([[0.5]], [0, 1])
    with pytest.raises(ArtmapError, match="dtype object"):
        net.fit([[0.5]], np.array([None]))
    with pytest.raises(ArtmapError, match="no rows"):
        net.fit(np.zeros((0, 2)), [])
    with pytest.raises(ArtmapError, match="permutation"):
        net.fit([[0.5], [0.6]], [0, 1], order=[0, 0])
    net.fit([[0.5, 0.5]], [0])
    with pytest.raises(ArtmapError, match="3 features but the network was fitted with 2"):
        net.predict([[0.5, 0.5, 0.5]])
    with pytest.raises(ArtmapError, match="3 features"):
        net.partial_fit([[0.5, 0.5, 0.5]], [0])
    for bad in ({"alpha": 0.0}, {"beta": 0.0}, {"rho_bar": 1.5}, {"choice": "max"}, {"test": "vote"},
                {"power": -1.0}, {"power": 64.0}, {"epsilon": 2.0}):
        with pytest.raises(ArtmapError, match=next(iter(bad))):
            FuzzyARTMAP(**bad)  # type: ignore[arg-type]


def test_get_set_params() -> None:
    net = FuzzyARTMAP(power=4.0, use_counts=True)
    params = net.get_params()
    assert params == {"rho_bar": 0.0, "alpha": 0.01, "beta": 1.0, "epsilon": -0.001, "choice": "cbd",
                      "test": "distributed", "power": 4.0, "use_counts": True}
    assert FuzzyARTMAP(**params).get_params() == params
    net = _two_category_net()
    before = net.predict_proba([[0.5, 0.75]])
    net.set_params(test="wta")
    assert net.test == "wta"
    assert not np.array_equal(before, net.predict_proba([[0.5, 0.75]]))  # kept categories, new rule
    with pytest.raises(ArtmapError, match="unknown parameter"):
        net.set_params(gamma=1)
    with pytest.raises(ArtmapError, match="alpha"):
        net.set_params(alpha=5.0)
    assert net.alpha == 0.01


def _reference_fit(X: np.ndarray, y: np.ndarray, rho_bar: float, alpha: float, eps: float, choice: str) -> tuple:
    """The spec's training algorithm written plainly: sort, walk, match-track, commit (fast learning)."""
    m = X.shape[1]
    W: list[np.ndarray] = []
    labels: list[int] = []
    counts: list[int] = []
    longest_walk = 0
    t_u = alpha * m if choice == "cbd" else m / (alpha + 2 * m)
    for a, cls in zip(X, y, strict=True):
        A = np.concatenate([a, 1 - a])
        match = [float(np.minimum(A, w).sum()) for w in W]
        if choice == "cbd":
            T = [s + (1 - alpha) * (m - float(w.sum())) for s, w in zip(match, W, strict=True)]
        else:
            T = [s / (alpha + float(w.sum())) for s, w in zip(match, W, strict=True)]
        order = sorted((j for j in range(len(W)) if T[j] > t_u), key=lambda j: (-T[j], j))
        rho_m = rho_bar * m
        for step, j in enumerate(order):
            longest_walk = max(longest_walk, step + 1)
            if match[j] < rho_m:
                continue
            if labels[j] == cls:
                W[j] = np.minimum(A, W[j])
                counts[j] += 1
                break
            rho_m = match[j] + eps * m
        else:
            if rho_m <= m:
                W.append(A.copy())
                labels.append(int(cls))
                counts.append(1)
    return np.array(W), np.array(labels), np.array(counts), longest_walk


@pytest.mark.parametrize(
    ("rho_bar", "eps", "choice"),
    [(0.0, -0.001, "cbd"), (0.0, 0.001, "cbd"), (0.5, -0.001, "cbd"), (0.0, 0.0001, "weber"), (0.3, -0.01, "weber")],
)
def test_kernel_matches_plain_reference(rho_bar: float, eps: float, choice: str) -> None:
    # inputs on a 1/8 grid: sums are exact in float32, and ties (equal T) are frequent
    rng = np.random.default_rng(11)
    X = rng.integers(0, 9, (400, 3)) / 8
    y = rng.integers(0, 3, 400)
    W, labels, counts, longest_walk = _reference_fit(X, y, rho_bar, ALPHA, eps, choice)
    assert longest_walk > kernels.TOP_K  # the search also runs past the partial selection
    net = FuzzyARTMAP(rho_bar=rho_bar, epsilon=eps, choice=choice).fit(X, y)  # type: ignore[arg-type]
    assert net.n_categories_ == len(W)
    np.testing.assert_array_equal(net.weights_, W)
    np.testing.assert_array_equal(net.category_labels_, labels)
    np.testing.assert_array_equal(net.instance_counts_, counts)


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    n=st.integers(1, 60),
    m=st.integers(1, 4),
    rho_bar=st.sampled_from([0.0, 0.5, 0.9]),
    choice=st.sampled_from(["cbd", "weber"]),
    test=st.sampled_from(["distributed", "wta"]),
    power=st.sampled_from([1.0, 2.5, 4.0, 16.0]),
    use_counts=st.booleans(),
)
def test_learning_invariants(
    seed: int, n: int, m: int, rho_bar: float, choice: str, test: str, power: float, use_counts: bool
) -> None:
    rng = np.random.default_rng(seed)
    X = rng.integers(0, 5, (n, m)) / 4 if seed % 2 else rng.random((n, m))
    y = rng.integers(0, 3, n)
    net = FuzzyARTMAP(rho_bar=rho_bar, choice=choice, test=test, power=power,  # type: ignore[arg-type]
                      use_counts=use_counts).fit(X, y)
    W = np.asarray(net.weights_, dtype=np.float64)
    assert ((W >= 0) & (W <= 1)).all()
    assert (W[:, :m] + W[:, m:] <= 1 + 1e-6).all()  # boxes: lower corner u ≤ upper corner v = 1 − w_c
    assert int(net.instance_counts_.sum()) == n  # MT−: every input is coded exactly once
    # every training input lies in a box of its own class (boxes only grow)
    inside = ((W[None, :, :m] <= X[:, None, :] + 1e-6) & (X[:, None, :] <= 1 - W[None, :, m:] + 1e-6)).all(axis=2)
    same = net.category_labels_[None, :] == y[:, None]
    assert (inside & same).any(axis=1).all()
    P = net.predict_proba(X)
    assert P.shape == (n, len(net.classes_))
    assert (P >= 0).all()
    np.testing.assert_allclose(P.sum(axis=1), 1.0, rtol=1e-9)
