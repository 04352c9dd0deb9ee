"""Circle-in-the-square (Carpenter et al. 1992): one epoch, fast learning, ρ̄ = 0, fuzzy ARTMAP (Weber, WTA).

Published single-network figures: 88.6 % (12 categories) at 100 points, 92.5 % (21) at 1,000.
Averaged over several training sets we must land within about 4 points, and five voters must beat one.
"""

from __future__ import annotations

import numpy as np

from b14d.artmap import FuzzyARTMAP, VotingARTMAP

RADIUS = np.sqrt(0.5 / np.pi)  # circle of area 1/2 centred in the unit square
FUZZY_ARTMAP_1992 = {"choice": "weber", "alpha": 0.001, "epsilon": 0.0001, "test": "wta"}


def circle_in_square(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    X = np.random.default_rng(seed).random((n, 2))
    return X, (((X - 0.5) ** 2).sum(axis=1) < RADIUS**2).astype(int)


def _run(n: int, seeds: range) -> tuple[float, float, float]:
    Xt, yt = circle_in_square(5000, 12345)
    single, cats, voted = [], [], []
    for seed in seeds:
        X, y = circle_in_square(n, seed)
        net = FuzzyARTMAP(**FUZZY_ARTMAP_1992).fit(X, y)  # type: ignore[arg-type]
        single.append(np.mean(net.predict(Xt) == yt))
        cats.append(net.n_categories_)
        vote = VotingARTMAP(n_voters=5, seed=seed, **FUZZY_ARTMAP_1992).fit(X, y)
        voted.append(np.mean(vote.predict(Xt) == yt))
    return 100 * float(np.mean(single)), float(np.mean(cats)), 100 * float(np.mean(voted))


def test_circle_in_square_100_points() -> None:
    acc, cats, voted = _run(100, range(10))
    assert abs(acc - 88.6) <= 4.0, acc
    assert 5 <= cats <= 16, cats
    assert voted > acc


def test_circle_in_square_1000_points() -> None:
    acc, cats, voted = _run(1000, range(6))
    assert abs(acc - 92.5) <= 3.0, acc
    assert 12 <= cats <= 30, cats
    assert voted > acc


def test_default_artmap_also_learns_the_circle() -> None:
    Xt, yt = circle_in_square(5000, 54321)
    accs = [np.mean(FuzzyARTMAP().fit(*circle_in_square(1000, s)).predict(Xt) == yt) for s in range(4)]
    assert 100 * np.mean(accs) >= 89.0
