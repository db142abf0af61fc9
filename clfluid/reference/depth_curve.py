"""NumPy reference of the per-pixel depth moments (``kernels/depth_curve.cl``), float64."""

from __future__ import annotations

import numpy as np


def depth_moments(field):
    """``(mass, moment)``, each (ny, nx): ``sum_z max(field, 0)`` and
    ``sum_z max(field, 0) (z + 0.5)`` of a field (nz, ny, nx)."""
    f = np.maximum(np.nan_to_num(np.asarray(field, np.float64), nan=0.0), 0.0)
    z = np.arange(f.shape[0]) + 0.5
    return f.sum(axis=0), np.tensordot(z, f, axes=(0, 0))
