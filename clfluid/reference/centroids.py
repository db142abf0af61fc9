"""NumPy float64 references for kernels/centroids.cl, from the formulas (METHOD.md 4)."""

from __future__ import annotations

import numpy as np


def frame_lerp(a, b, s):
    """``(1 - s) a + s b`` in float64."""
    return (1.0 - s) * np.asarray(a, np.float64) + s * np.asarray(b, np.float64)


def depth_integral(field):
    """``I[y, x] = sum_z max(field, 0)`` for ``field`` (nz, ny, nx); float64 (ny, nx)."""
    return np.maximum(np.asarray(field, np.float64), 0.0).sum(axis=0)


def row_centroids(field, axis="y"):
    """``(mass, centroid)`` per row (axis "y": weighted x) or per column (axis "x":
    weighted y) of the depth-integrated image; centroid 0 where mass is 0. float64."""
    image = depth_integral(field)                  # (ny, nx)
    lines = image if axis == "y" else image.T      # (n_lines, n_elem)
    pos = np.arange(lines.shape[1]) + 0.5          # cell centres along the line
    mass = lines.sum(axis=1)
    moment = lines @ pos
    safe = np.where(mass > 0, mass, 1.0)
    return mass, np.where(mass > 0, moment / safe, 0.0)
