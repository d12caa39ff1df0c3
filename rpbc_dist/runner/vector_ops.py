"""Small array helpers of the vector engine: tests and reductions by the cheapest numpy call
that gives the same answer (``ndarray.any()`` / ``numpy.flatnonzero`` / ``numpy.cumsum`` /
``numpy.argsort`` cost 0.7–1.8 µs each through their Python layers; ``count_nonzero``, the
ufunc methods and the ndarray methods 0.2–0.5 µs), which the engine pays hundreds of times per
network period."""

from __future__ import annotations

import numpy as np

_cnz = np.count_nonzero
_maximum = np.maximum.reduce
_minimum = np.minimum.reduce
_SMALL = 48  #: integer arrays up to this size are reduced as Python lists

#: 0-d operands: numpy takes ≈ 0.2 µs longer per call for a Python scalar operand than for a
#: 0-d array of the same value (the same operation, element by element)
F0, F05, F1E9 = np.array(0.0), np.array(0.5), np.array(1e9)
I0, I1 = np.array(0), np.array(1)


def _any(a: np.ndarray) -> bool:
    """Whether any element of ``a`` is true (nonzero; any shape)."""
    return _cnz(a) != 0


def _all(a: np.ndarray) -> bool:
    """Whether every element of ``a`` is true (nonzero; any shape)."""
    return _cnz(a) == a.size


def _nz(a: np.ndarray) -> np.ndarray:
    """Indices of the true elements of the 1-D array ``a``."""
    return a.nonzero()[0]


def _max(a: np.ndarray):
    """The largest element of ``a`` (any shape, not empty; NaN if any is NaN)."""
    return _maximum(a, axis=None)


def _min(a: np.ndarray):
    """The smallest element of ``a`` (any shape, not empty; NaN if any is NaN)."""
    return _minimum(a, axis=None)


def _imax(a: np.ndarray) -> int:
    """The largest element of the 1-D integer array ``a`` (not empty) as an int."""
    return max(a.tolist()) if a.size <= _SMALL else int(_maximum(a))


def _imin(a: np.ndarray) -> int:
    """The smallest element of the 1-D integer array ``a`` (not empty) as an int."""
    return min(a.tolist()) if a.size <= _SMALL else int(_minimum(a))


def _starts(counts: np.ndarray) -> np.ndarray:
    """Exclusive prefix sums of the 1-D integer array ``counts`` (``cumsum(counts) − counts``)."""
    return np.add.accumulate(counts) - counts
