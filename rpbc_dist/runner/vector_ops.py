"""Small array helpers of the vector engine: reductions called as ufunc reductions, without
the Python layers of ``ndarray.any()`` / ``numpy.flatnonzero`` (about a microsecond each,
which the engine pays hundreds of times per network period)."""

from __future__ import annotations

import numpy as np

_or = np.logical_or.reduce
_and = np.logical_and.reduce


def _any(a: np.ndarray) -> bool:
    """Whether any element of ``a`` is true (any shape)."""
    return bool(_or(a, axis=None))


def _all(a: np.ndarray) -> bool:
    """Whether every element of ``a`` is true (any shape)."""
    return bool(_and(a, axis=None))


def _nz(a: np.ndarray) -> np.ndarray:
    """Indices of the true elements of the 1-D array ``a``."""
    return a.nonzero()[0]


_maximum = np.maximum.reduce
_minimum = np.minimum.reduce


def _max(a: np.ndarray):
    """The largest element of ``a`` (any shape, not empty)."""
    return _maximum(a, axis=None)


def _min(a: np.ndarray):
    """The smallest element of ``a`` (any shape, not empty)."""
    return _minimum(a, axis=None)
