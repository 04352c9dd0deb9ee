"""ARTMAP virtual range sensors (paper 000, sections 4.2 and 5.2).

Sixteen virtual sensors spread around the robot, one per sonar direction: virtual sensor m points at
bearing ``22.5° · m`` and is the trained *sonar* network fed the eight sonars centred on that
direction — the same S1…S8 window the network was trained on (straight ahead), rotated by m sonars.
Each scan therefore costs one batched prediction of 16 inputs through the voters, combined by mean or
median of their continuous ranges (or summed class scores).

:class:`OnlineFusion` learns online from the labelled samples of the collection behaviour
(``partial_fit``) and reports when enough samples have been learnt to trust the virtual sensors.

Confidence (:meth:`VirtualSensors.predict_with_sigma`): besides the range, each virtual reading gets a predictive
spread ``sigma_m`` — the standard deviation of the five voters' combined range distribution, i.e.
``sqrt(mean over voters of the within-voter variance of the bin centres under its class scores + the variance
of the voters' ranges between them)``. Measured on the simulator (the bench_maplive 2.25 m run, five voters
trained on 10,000 collected samples): the readings in the lower half of ``sigma_m`` have a median error of
4.4 cm, all readings 6.1 cm; the spread is largest at 1-3 m, where the 3.5 x 2 m training room gives few labels. The
mapper can paint only confident readings (:class:`b14d.painting.MapperParams` ``virtual_max_sigma_m``; demo, bench).

Sonar refinement (:func:`refine_with_sonar`, beyond the paper; off unless ``virtual_sonar_gate`` is set): the network
knows *whether* a pattern of eight sonars means a wall at about ``r``, but answers in range bins (12-30 cm wide
beyond 0.5 m) learnt from noisy labels, while the two sonars at the centre of its window, when they heard the
wall itself, measure it to a few centimetres. So each virtual reading is checked against ``c = min`` of those
two sonars, as a Kalman filter validates a measurement by its innovation: when ``|c - r| <= k · max(sigma,
5 cm)``, the sonar is taken as a measurement of the same wall and the two are combined by inverse variance
(sonar spread ``SONAR_SIGMA_M``), which mostly keeps the sonar's value and shrinks ``sigma``; otherwise (the
sonar missed the wall, heard a second bounce or another transducer's ping) the network's answer stands.
Measured (40 recordings of the paper's 2.25 m run, voters trained on three independently collected 10,000-sample
sets, ``k = 1``, confidence gate 0.2 m): the fused map beat raw sonar on both cell accuracy and wall coverage
(:func:`mapping.map_quality` with the start as free-space seed) in 40, 29 and 39 of the 40 runs, against 28, 15
and 9 without it (coverage decides: the fused map's accuracy is the higher either way). The median error along
the axis hardly changes (5.6-6.3 cm either way): what changes is that walls the centre sonars heard are painted
sharp and confident, so the confidence gate lets them through.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import numpy.typing as npt

from b14d.artmap import DistanceBins, VotingARTMAP, scale_sonar
from drivers.geometry import N_SONARS, dataset_to_ring_index

log = logging.getLogger(__name__)

# Ring indices of S1..S8 (the paper's frontal eight, centred straight ahead).
_FRONTAL_RING = np.array([dataset_to_ring_index(n) for n in range(1, 9)], dtype=np.int64)
# Row m: the ring indices of the eight sonars centred on bearing 22.5° · m (counter-clockwise).
WINDOWS = (_FRONTAL_RING[None, :] + np.arange(N_SONARS)[:, None]) % N_SONARS
VIRTUAL_BEARINGS_RAD = np.array([math.remainder(math.radians(22.5 * m), 2 * math.pi) for m in range(N_SONARS)])
# Row m: the two sonars at the centre of virtual sensor m's window (S4, S5 of the rotated S1..S8).
CENTRE_SONARS = WINDOWS[:, 3:5]


def sonar_windows(ring_ranges_m: npt.ArrayLike, max_range_m: float = 6.0) -> npt.NDArray[np.float64]:
    """The (16, 8) network inputs of one 16-sonar ring (ring order), scaled to [0, 1]."""
    ring = np.asarray(ring_ranges_m, dtype=np.float64)
    if ring.shape != (N_SONARS,):
        raise ValueError(f"expected 16 ring-ordered sonar ranges, got shape {ring.shape}")
    ring = np.where(np.isfinite(ring), ring, max_range_m)
    return np.asarray(scale_sonar(ring[WINDOWS], max_range_m), dtype=np.float64)


@dataclass(frozen=True, slots=True)
class FusionParams:
    combine: Literal["mean", "median", "scores"] = "median"  # over the voters (paper figure 11: median)
    n_voters: int = 5
    prune_min_count: int = 0  # 0 = keep every category (section 5.3 pruning otherwise)
    min_samples: int = 300  # samples learnt before the virtual sensors replace raw sonar
    d_max_m: float = 3.25
    n_bins: int = 20
    seed: int = 0


SONAR_SIGMA_M = 0.04  # spread of a sonar reading that heard the wall itself (sim: 1.6 cm < 0.5 m, ~5 cm at 1 m)
_GATE_FLOOR_M = 0.05  # the validation window never narrower than this (a confident network is still binned)
_NET_FLOOR_M = 0.02  # inverse-variance weights never from a spread below this


def refine_with_sonar(
    ring_ranges_m: npt.ArrayLike, ranges_m: npt.ArrayLike, sigma_m: npt.ArrayLike, gate_k: float,
    sonar_sigma_m: float = SONAR_SIGMA_M,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.bool_]]:
    """Validate the 16 virtual readings against their windows' centre sonars (module docstring).

    ``ring_ranges_m``: the 16 ring-ordered sonar ranges the readings were predicted from; ``ranges_m``/``sigma_m``:
    :meth:`VirtualSensors.predict_with_sigma`. Returns the refined ranges, their spreads and which readings took
    the sonar's measurement. ``gate_k`` 0 accepts nothing (the network's readings unchanged).
    """
    if not (math.isfinite(gate_k) and gate_k >= 0):
        raise ValueError(f"gate_k must be a finite number >= 0, got {gate_k!r}")
    ring = np.asarray(ring_ranges_m, dtype=np.float64)
    r = np.asarray(ranges_m, dtype=np.float64)
    sigma = np.asarray(sigma_m, dtype=np.float64)
    if ring.shape != (N_SONARS,) or r.shape != (N_SONARS,) or sigma.shape != (N_SONARS,):
        raise ValueError(f"expected 16 sonar ranges, 16 virtual ranges and 16 spreads, got {ring.shape}, "
                         f"{r.shape}, {sigma.shape}")
    centre = np.fmin(ring[CENTRE_SONARS[:, 0]], ring[CENTRE_SONARS[:, 1]])  # fmin: a never-read (NaN) sonar is skipped
    accepted = np.isfinite(centre) & (centre > 0) & (np.abs(centre - r) <= gate_k * np.maximum(sigma, _GATE_FLOOR_M))
    w_net = 1.0 / np.maximum(sigma, _NET_FLOOR_M) ** 2
    w_sonar = 1.0 / sonar_sigma_m**2
    combined = (w_net * r + w_sonar * np.where(accepted, centre, 0.0)) / (w_net + w_sonar)
    out_r = np.where(accepted, combined, r)
    out_sigma = np.where(accepted, np.sqrt(1.0 / (w_net + w_sonar)), sigma)
    return out_r, out_sigma, accepted


class VirtualSensors:
    """Sixteen ARTMAP range predictions per sonar scan from a trained voting ensemble."""

    def __init__(self, model: VotingARTMAP, bins: DistanceBins, *, max_range_m: float = 6.0) -> None:
        self.model = model
        self.bins = bins
        self.max_range_m = max_range_m
        self.bearings_rad = VIRTUAL_BEARINGS_RAD

    @classmethod
    def from_file(
        cls,
        path: str | Path,
        *,
        combine: Literal["mean", "median", "scores"] | None = None,
        prune_min_count: int = 0,
        bins: DistanceBins | None = None,
    ) -> VirtualSensors:
        """Virtual sensors over a saved :class:`VotingARTMAP` (``.npz``); optionally re-combined and pruned.

        Raises ``b14d.artmap.errors.ModelFileError`` (a ``ValueError``) naming the file when it cannot be loaded.
        """
        model = VotingARTMAP.load(path)
        if combine is not None:
            model.set_params(combine=combine)
        if prune_min_count > 0:
            model.prune(prune_min_count)
        return cls(model, bins or DistanceBins())

    def predict(self, ring_ranges_m: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Sixteen virtual ranges (metres) in virtual-sensor order (bearing 22.5° · m)."""
        x = sonar_windows(ring_ranges_m, self.max_range_m)
        return np.asarray(self.model.predict_range(x, self.bins.centres_m), dtype=np.float64)

    def predict_with_sigma(
        self, ring_ranges_m: npt.ArrayLike
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """The sixteen virtual ranges (as :meth:`predict`) and their predictive spreads ``sigma_m`` (module doc).

        One pass through the voters: ranges identical to :meth:`predict` for every ``combine``.
        """
        x = sonar_windows(ring_ranges_m, self.max_range_m)
        scores = self.model.voter_scores(x)  # (V, 16, C)
        centres = self.bins.centres_m[np.asarray(self.model.classes_, dtype=np.int64)]
        per_voter = scores @ centres  # (V, 16): each voter's score-weighted mean range
        within = (scores * (centres[None, None, :] - per_voter[..., None]) ** 2).sum(axis=2)  # (V, 16)
        sigma = np.sqrt(within.mean(axis=0) + per_voter.var(axis=0))
        combine = self.model.combine
        if combine == "scores":
            ranges = scores.sum(axis=0) @ centres / scores.shape[0]
        elif combine == "median":
            ranges = np.median(per_voter, axis=0)
        else:
            ranges = per_voter.mean(axis=0)
        return np.asarray(ranges, dtype=np.float64), np.asarray(sigma, dtype=np.float64)


class OnlineFusion:
    """Learns the frontal sonar network online and serves virtual sensors once trained enough."""

    def __init__(self, params: FusionParams | None = None) -> None:
        self.params = params or FusionParams()
        p = self.params
        self.bins = DistanceBins(d_max_m=p.d_max_m, n_bins=p.n_bins)
        self.model = VotingARTMAP(n_voters=p.n_voters, seed=p.seed, combine=p.combine)
        self.samples_learnt = 0
        self._sensors = VirtualSensors(self.model, self.bins)

    @property
    def ready(self) -> bool:
        return self.samples_learnt >= self.params.min_samples

    def learn(self, frontal_sonar_m: npt.ArrayLike | Sequence[Sequence[float]], d_m: npt.ArrayLike) -> None:
        """One-shot learning of labelled samples: rows of S1…S8 (metres) and their distances."""
        s = np.asarray(frontal_sonar_m, dtype=np.float64)
        if s.ndim != 2 or s.shape[1] != 8:
            raise ValueError(f"expected rows of 8 frontal sonars (S1..S8), got shape {s.shape}")
        s = np.where(np.isfinite(s), s, 6.0)
        y = self.bins.bin_index(np.asarray(d_m, dtype=np.float64))
        # Every bin is declared up front so the first runs (all near walls) do not fix classes_ too early.
        self.model.partial_fit(np.asarray(scale_sonar(s, 6.0), dtype=np.float64), y,
                               classes=np.arange(self.params.n_bins))
        self.samples_learnt += len(y)

    @property
    def sensors(self) -> VirtualSensors:
        """The virtual sensors over the model being learnt (meaningful once :attr:`ready`)."""
        return self._sensors

    def predict(self, ring_ranges_m: npt.ArrayLike) -> npt.NDArray[np.float64]:
        return self._sensors.predict(ring_ranges_m)
