"""VotingARTMAP: orderings, combination rules, online learning, agreement with the single networks."""

from __future__ import annotations

import numpy as np
import pytest

from b14d.artmap import ArtmapError, DistanceBins, FuzzyARTMAP, NotFittedError, VotingARTMAP


def _range_data(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Two noisy features monotone in a hidden distance; labels are distance bins."""
    rng = np.random.default_rng(seed)
    d = rng.uniform(0.05, 3.2, n)
    x = np.column_stack([d / 3.25 + rng.normal(0, 0.03, n), 1 - np.exp(-d) + rng.normal(0, 0.03, n)])
    return np.clip(x, 0, 1), DistanceBins().bin_index(d)


def test_voters_are_networks_on_seeded_orderings() -> None:
    X, y = _range_data(300, 0)
    vote = VotingARTMAP(n_voters=3, seed=7).fit(X, y)
    assert len(vote.estimators_) == 3
    for v, net in enumerate(vote.estimators_):
        order = np.random.default_rng([7, v]).permutation(300)
        ref = FuzzyARTMAP().fit(X[order], y[order])
        np.testing.assert_array_equal(net.weights_, ref.weights_)
    assert vote.n_categories_ == sum(net.n_categories_ for net in vote.estimators_)
    again = VotingARTMAP(n_voters=3, seed=7).fit(X, y)
    np.testing.assert_array_equal(vote.voter_scores(X), again.voter_scores(X))
    other = VotingARTMAP(n_voters=3, seed=8).fit(X, y)
    assert not np.array_equal(vote.voter_scores(X), other.voter_scores(X))


def test_packed_kernel_equals_each_network() -> None:
    X, y = _range_data(400, 1)
    for params in ({}, {"test": "wta"}, {"use_counts": True, "power": 4.0}, {"choice": "weber"}):
        vote = VotingARTMAP(n_voters=4, seed=1, **params).fit(X, y)
        scores = vote.voter_scores(X[:50])
        for v, net in enumerate(vote.estimators_):
            np.testing.assert_allclose(scores[v], net.predict_proba(X[:50]), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(vote.predict_proba(X[:50]), scores.mean(axis=0))
        np.testing.assert_array_equal(vote.predict(X[:50]), vote.classes_[np.argmax(scores.sum(axis=0), axis=1)])


def test_range_combination_rules() -> None:
    X, y = _range_data(400, 2)
    bins = DistanceBins()
    vote = VotingARTMAP(n_voters=5, seed=0).fit(X, y)
    scores = vote.voter_scores(X[:40])
    centres = bins.centres_m[vote.classes_]
    per_voter = scores @ centres
    np.testing.assert_allclose(vote.predict_range(X[:40], bins.centres_m), per_voter.mean(axis=0))
    vote.set_params(combine="median")
    np.testing.assert_allclose(vote.predict_range(X[:40], bins.centres_m), np.median(per_voter, axis=0))
    discrete = centres[np.argmax(scores, axis=2)]
    np.testing.assert_allclose(vote.predict_range(X[:40], bins.centres_m, discrete=True), np.median(discrete, axis=0))
    vote.set_params(combine="scores")
    summed = scores.sum(axis=0)
    np.testing.assert_allclose(vote.predict_range(X[:40], bins.centres_m, discrete=True),
                               centres[np.argmax(summed, axis=1)])
    np.testing.assert_allclose(vote.predict_range(X[:40], bins.centres_m), per_voter.mean(axis=0))


def test_voting_reduces_range_error() -> None:
    bins = DistanceBins()
    single, voted = [], []
    for seed in range(3):
        X, y = _range_data(1500, seed)
        Xt, yt = _range_data(1000, 100 + seed)
        truth = bins.centres_m[yt]
        vote = VotingARTMAP(n_voters=5, seed=seed).fit(X, y)
        voted.append(np.abs(vote.predict_range(Xt, bins.centres_m) - truth).mean())
        single.append(np.mean([np.abs(n.predict_range(Xt, bins.centres_m) - truth).mean() for n in vote.estimators_]))
    assert np.mean(voted) < np.mean(single)


def test_partial_fit_and_prune_invalidate_the_pack() -> None:
    X, y = _range_data(200, 3)
    vote = VotingARTMAP(n_voters=2).fit(X, y)
    before = vote.predict_proba(X[:5])
    vote.partial_fit([[0.99, 0.01]], [19])
    assert 19 in vote.classes_
    assert vote.predict_proba(X[:5]).shape[1] == before.shape[1] + (0 if 19 in y else 1)
    assert vote.predict([[0.99, 0.01]])[0] == 19  # one-shot: a point box of its own
    n_before = vote.n_categories_
    vote.prune(2)
    assert vote.n_categories_ < n_before
    for v, net in enumerate(vote.estimators_):
        np.testing.assert_allclose(vote.voter_scores(X[:5])[v], net.predict_proba(X[:5]))
    fresh = VotingARTMAP(n_voters=2).partial_fit(X, y)
    assert fresh.n_categories_ > 0


def test_params_and_errors() -> None:
    vote = VotingARTMAP(n_voters=3, seed=2, combine="median", power=4.0)
    params = vote.get_params()
    assert params["n_voters"] == 3 and params["power"] == 4.0 and params["combine"] == "median"
    assert VotingARTMAP(**params).get_params() == params
    with pytest.raises(NotFittedError):
        vote.predict([[0.5, 0.5]])
    with pytest.raises(ArtmapError, match="unknown network parameter"):
        VotingARTMAP(gamma=3)
    with pytest.raises(ArtmapError, match="combine"):
        VotingARTMAP(combine="vote")  # type: ignore[arg-type]
    with pytest.raises(ArtmapError, match="n_voters"):
        VotingARTMAP(n_voters=0)
    with pytest.raises(ArtmapError, match="alpha"):
        vote.set_params(alpha=-1.0)
    assert vote.network_params["alpha"] == 0.01
    X, y = _range_data(50, 4)
    vote.fit(X, y)
    vote.set_params(test="wta")
    assert all(net.test == "wta" for net in vote.estimators_)
    with pytest.raises(ArtmapError, match="features"):
        vote.predict([[0.5]])
    with pytest.raises(ArtmapError, match=r"\[0, 1\]"):
        vote.predict([[0.5, 2.0]])
