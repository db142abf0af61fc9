"""NumPy references of :mod:`clfluid.sim.reduce`, computed in float64."""

from __future__ import annotations

import numpy as np


def dot(a, b) -> float:
    """``sum(a * b)`` in float64."""
    return float(np.dot(np.ravel(a).astype(np.float64), np.ravel(b).astype(np.float64)))


def total(a) -> float:
    """Sum of all elements in float64."""
    return float(np.sum(np.asarray(a, dtype=np.float64)))


def max_abs(a) -> float:
    """``max |a|`` over the non-NaN elements; 0 for an empty or all-NaN array."""
    a = np.abs(np.asarray(a, dtype=np.float64)).ravel()
    a = a[~np.isnan(a)]
    return float(a.max()) if a.size else 0.0


def count_nonfinite(a) -> int:
    """Number of NaN or infinite elements."""
    return int(np.count_nonzero(~np.isfinite(np.asarray(a))))
