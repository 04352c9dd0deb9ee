"""Fuzzy ARTMAP for sensor fusion (paper 000): networks, voting ensembles, model files, range helpers.

``from b14d.artmap import FuzzyARTMAP, VotingARTMAP, DistanceBins``. Equations in
``/work/shared/specs/artmap.md``; numba kernels in :mod:`b14d.artmap.kernels`.
"""

from __future__ import annotations

from b14d.artmap.errors import ArtmapError, ModelFileError, NotFittedError
from b14d.artmap.network import FuzzyARTMAP
from b14d.artmap.persist import FORMAT_VERSION
from b14d.artmap.ranges import DEFAULT_TANGENT_C_M, DistanceBins, scale_sonar, tangent_correction
from b14d.artmap.voting import VotingARTMAP

__all__ = [
    "DEFAULT_TANGENT_C_M",
    "FORMAT_VERSION",
    "ArtmapError",
    "DistanceBins",
    "FuzzyARTMAP",
    "ModelFileError",
    "NotFittedError",
    "VotingARTMAP",
    "scale_sonar",
    "tangent_correction",
]
