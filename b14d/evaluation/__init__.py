"""Offline evaluation of the ARTMAP virtual range sensor (paper 000 section 3): Table 1, figures, summaries.

``crossval`` runs the cross-validated evaluation, ``report`` writes Table 1, ``figures`` the PNG figures,
``summary`` the end-of-collection summary. Importing this package imports neither matplotlib nor numba.
"""

from __future__ import annotations

from b14d.evaluation.crossval import (
    ALL_COMBINATIONS,
    Combination,
    CombinationResult,
    EvalConfig,
    EvalResult,
    PruningPoint,
    baseline_predictions,
    evaluate,
    pruning_curve,
    zeta_cm,
)

__all__ = [
    "ALL_COMBINATIONS",
    "Combination",
    "CombinationResult",
    "EvalConfig",
    "EvalResult",
    "PruningPoint",
    "baseline_predictions",
    "evaluate",
    "pruning_curve",
    "zeta_cm",
]
