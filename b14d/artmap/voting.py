"""Voting ARTMAP: V fuzzy ARTMAP networks trained on different orderings of the same data (paper 000, 3.2/5.2).

Voter v sees the training rows in the order ``numpy.random.default_rng([seed, v]).permutation(n)``, so an
ensemble is reproducible from ``seed`` and the voters do not depend on ``n_voters``.

Combining (``combine``):

- ``"mean"`` / ``"median"``: :meth:`VotingARTMAP.predict_range` takes each voter's range estimate and
  combines them by the mean (the paper's Table 1) or the median (its figure 11, robust to one wild voter).
- ``"scores"``: class scores summed over voters, then one range from the summed scores.

:meth:`predict` and :meth:`predict_proba` always use the summed class scores (default ARTMAP voting).
Prediction of a batch runs all voters in one kernel call over their packed weights.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from b14d.artmap import kernels
from b14d.artmap.errors import ArtmapError, NotFittedError
from b14d.artmap.network import (
    POINT_TOL,
    FuzzyARTMAP,
    check_centres,
    check_features,
    check_labels,
    validate_params,
)

Combine = Literal["mean", "median", "scores"]

_NETWORK_DEFAULTS: dict[str, Any] = FuzzyARTMAP().get_params()


class VotingARTMAP:
    """An ensemble of :class:`FuzzyARTMAP` voters (scikit-learn estimator conventions).

    ``network_params`` are passed to every voter (``rho_bar``, ``alpha``, ``beta``, ``epsilon``,
    ``choice``, ``test``, ``power``, ``use_counts``). Fitted attributes: ``estimators_`` (the voters),
    ``classes_``, ``n_features_in_``, ``n_categories_`` (total over voters).
    """

    def __init__(self, n_voters: int = 5, seed: int = 0, combine: Combine = "mean", **network_params: Any) -> None:
        unknown = sorted(set(network_params) - set(_NETWORK_DEFAULTS))
        if unknown:
            raise ArtmapError(f"unknown network parameter(s) {unknown}; valid: {sorted(_NETWORK_DEFAULTS)}")
        self.n_voters = n_voters
        self.seed = seed
        self.combine: Combine = combine
        self.network_params: dict[str, Any] = {**_NETWORK_DEFAULTS, **network_params}
        self._check()
        self._voters: list[FuzzyARTMAP] | None = None
        self._packed: tuple[Any, ...] | None = None
        self._packed_key: tuple[int, ...] = ()

    def _check(self) -> None:
        if int(self.n_voters) != self.n_voters or self.n_voters < 1:
            raise ArtmapError(f"n_voters must be a positive integer, got {self.n_voters!r}")
        if int(self.seed) != self.seed or self.seed < 0:
            raise ArtmapError(f"seed must be a non-negative integer, got {self.seed!r}")
        if self.combine not in ("mean", "median", "scores"):
            raise ArtmapError(f"combine must be 'mean', 'median' or 'scores', got {self.combine!r}")
        validate_params(self.network_params)

    # ------------------------------------------------------------------ parameters
    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """``n_voters``, ``seed``, ``combine`` and the network parameters, flat (scikit-learn style)."""
        return {"n_voters": self.n_voters, "seed": self.seed, "combine": self.combine, **self.network_params}

    def set_params(self, **params: Any) -> VotingARTMAP:
        """Set parameters; network parameters are applied to the fitted voters as well.

        Changing ``n_voters`` or ``seed`` takes effect at the next :meth:`fit`.
        """
        own = {"n_voters", "seed", "combine"}
        unknown = sorted(set(params) - own - set(_NETWORK_DEFAULTS))
        if unknown:
            raise ArtmapError(f"unknown parameter(s) {unknown}")
        old = (self.n_voters, self.seed, self.combine, dict(self.network_params))
        for name in own & set(params):
            setattr(self, name, params[name])
        self.network_params.update({k: v for k, v in params.items() if k not in own})
        try:
            self._check()
        except ArtmapError:
            self.n_voters, self.seed, self.combine, self.network_params = old
            raise
        net_changes = {k: v for k, v in params.items() if k not in own}
        if self._voters is not None and net_changes:
            for net in self._voters:
                net.set_params(**net_changes)
        return self

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"VotingARTMAP({args})"

    # ------------------------------------------------------------------ state
    def make_voter(self) -> FuzzyARTMAP:
        """A fresh, unfitted network with this ensemble's network parameters."""
        return FuzzyARTMAP(**self.network_params)

    def _install(self, voters: list[FuzzyARTMAP]) -> None:
        self._voters = voters
        self._packed = None

    def _order(self, v: int, n: int) -> npt.NDArray[np.int64]:
        return np.random.default_rng([int(self.seed), v]).permutation(n).astype(np.int64)

    @property
    def estimators_(self) -> list[FuzzyARTMAP]:
        if self._voters is None:
            raise NotFittedError("this VotingARTMAP is not fitted yet: call fit or partial_fit first")
        return self._voters

    @property
    def classes_(self) -> npt.NDArray[Any]:
        return self.estimators_[0].classes_

    @property
    def n_features_in_(self) -> int:
        return self.estimators_[0].n_features_in_

    @property
    def n_categories_(self) -> int:
        return sum(net.n_categories_ for net in self.estimators_)

    # ------------------------------------------------------------------ learning
    def fit(self, X: npt.ArrayLike, y: npt.ArrayLike) -> VotingARTMAP:
        """Train ``n_voters`` fresh networks, voter v on ordering v (one epoch each)."""
        Xc = check_features(X, allow_empty=False)
        yc = check_labels(y, Xc.shape[0])
        voters = []
        for v in range(int(self.n_voters)):
            net = self.make_voter()
            net.fit(Xc, yc, order=self._order(v, Xc.shape[0]))
            voters.append(net)
        self._install(voters)
        return self

    def partial_fit(self, X: npt.ArrayLike, y: npt.ArrayLike, classes: npt.ArrayLike | None = None) -> VotingARTMAP:
        """Teach every voter the new samples (each in its own ordering of the batch)."""
        if self._voters is None:
            self._install([self.make_voter() for _ in range(int(self.n_voters))])
        assert self._voters is not None
        n_features = None if self._voters[0]._n_features is None else self._voters[0].n_features_in_
        Xc = check_features(X, n_features, allow_empty=False)
        yc = check_labels(y, Xc.shape[0])
        for v, net in enumerate(self._voters):
            net.partial_fit(Xc, yc, classes=classes, order=self._order(v, Xc.shape[0]))
        self._packed = None
        return self

    def prune(self, min_count: int) -> VotingARTMAP:
        """Prune every voter (see :meth:`FuzzyARTMAP.prune`)."""
        for net in self.estimators_:
            net.prune(min_count)
        return self

    # ------------------------------------------------------------------ prediction
    def _pack(self) -> tuple[Any, ...]:
        """All voters' live state end to end, cached until a voter changes."""
        voters = self.estimators_
        key = tuple(id(net) for net in voters) + tuple(net.state_version for net in voters)
        if self._packed is None or key != self._packed_key:
            classes = voters[0].classes_
            for net in voters[1:]:
                if not np.array_equal(net.classes_, classes):
                    raise ArtmapError("the voters disagree on classes_ (were they trained on different data?)")
            parts = [net._kernel_args() for net in voters]
            sizes = [p[1].shape[0] for p in parts]
            params = voters[0].get_params()
            self._packed = (
                np.concatenate([p[0].ravel() for p in parts]),  # each voter's (2M, n_v) block, C order
                np.concatenate([p[1] for p in parts]),
                np.concatenate([p[2] for p in parts]),
                np.concatenate([p[3] for p in parts]),
                np.ascontiguousarray(np.stack([p[4] for p in parts])),
                np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64),
                float(params["alpha"]),
                kernels.CHOICE_CBD if params["choice"] == "cbd" else kernels.CHOICE_WEBER,
                params["test"] == "distributed",
                float(params["power"]),
            )
            self._packed_key = key
        return self._packed

    def voter_scores(self, X: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Class scores of every voter, ``(n_voters, n, n_classes)``; columns in ``classes_`` order."""
        voters = self.estimators_
        if any(net.n_categories_ == 0 for net in voters):
            raise NotFittedError("a voter has no categories")
        Xc = check_features(X, voters[0].n_features_in_)
        WT, size, weight, orig, seg, offsets, alpha, choice, distributed, power = self._pack()
        out = np.empty((len(voters), Xc.shape[0], seg.shape[1] - 1), dtype=np.float64)
        kernels.predict_scores_multi(
            Xc, WT, size, weight, orig, seg, offsets, alpha, choice, distributed, power, POINT_TOL, out
        )
        return out

    def predict_proba(self, X: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Mean class scores over the voters ``(n, n_classes)`` (rows sum to 1)."""
        return np.asarray(self.voter_scores(X).mean(axis=0), dtype=np.float64)

    def predict(self, X: npt.ArrayLike) -> npt.NDArray[Any]:
        """Labels by summed class scores (ties: the smaller label)."""
        labels: npt.NDArray[Any] = self.classes_[np.argmax(self.voter_scores(X).sum(axis=0), axis=1)]
        return labels

    def predict_range(
        self, X: npt.ArrayLike, centres_m: npt.ArrayLike, *, discrete: bool = False
    ) -> npt.NDArray[np.float64]:
        """Range estimate (m) per input, for voters trained on integer bin labels indexing ``centres_m``.

        Each voter's estimate is the score-weighted mean of bin centres (``discrete=True``: the centre of
        its predicted bin); they are combined by ``combine`` (mean / median over voters, or — ``"scores"`` —
        one estimate from the summed scores).
        """
        scores = self.voter_scores(X)
        centres = check_centres(centres_m, self.classes_)
        if self.combine == "scores":
            summed = scores.sum(axis=0)
            if discrete:
                return np.asarray(centres[np.argmax(summed, axis=1)], dtype=np.float64)
            return np.asarray(summed @ centres / scores.shape[0], dtype=np.float64)
        per_voter = centres[np.argmax(scores, axis=2)] if discrete else scores @ centres
        if self.combine == "median":
            return np.asarray(np.median(per_voter, axis=0), dtype=np.float64)
        return np.asarray(per_voter.mean(axis=0), dtype=np.float64)

    # ------------------------------------------------------------------ files
    def save(self, path: str | Path) -> None:
        """Write the ensemble to ``path`` (``.npz``, no pickle) atomically."""
        from b14d.artmap import persist

        persist.save_voting(self, Path(path))

    @classmethod
    def load(cls, path: str | Path) -> VotingARTMAP:
        """Read an ensemble written by :meth:`save`; raises :class:`~b14d.artmap.errors.ModelFileError`."""
        from b14d.artmap import persist

        return persist.load_voting(Path(path))
