"""Errors raised by :mod:`b14d.artmap`.

::

    ValueError
    └── ArtmapError                  any misuse of the networks: bad input, bad parameter
        ├── NotFittedError           predict/prune/save before fit (also an AttributeError, as in scikit-learn)
        └── ModelFileError           a model file that cannot be loaded: names the file and the problem
"""

from __future__ import annotations


class ArtmapError(ValueError):
    """Bad input data or parameters for an ARTMAP network; the message names the problem."""


class NotFittedError(ArtmapError, AttributeError):
    """The network has not learned anything yet."""


class ModelFileError(ArtmapError):
    """A saved model is missing, truncated, corrupt, of another kind or of an unknown format version."""
