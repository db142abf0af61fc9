"""NumPy/SciPy reference of the slice-wise warp and blend (kernels/warp.cl).

``scipy.ndimage.map_coordinates`` works in sample indices, so a position ``(x, y)`` in
cell units (centres at ``i + 0.5``) is index ``(row, col) = (y - 0.5, x - 0.5)``.
``mode="grid-constant"`` is the "outside reads zero, per corner" rule (a point within
one cell beyond the outermost centres still interpolates towards 0); SciPy's
``mode="constant"`` would return 0 for every point beyond the outermost centres.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage as ndi


def warp(field, source_xy):
    """``out[k] = field[k]`` sampled bilinearly at ``source_xy`` (ny, nx, 2), zero outside."""
    field = np.asarray(field, dtype=np.float64)
    source_xy = np.asarray(source_xy, dtype=np.float64)
    coords = np.stack([source_xy[..., 1] - 0.5, source_xy[..., 0] - 0.5])  # (2, ny, nx)
    out = np.empty(field.shape, dtype=np.float64)
    for k in range(field.shape[0]):
        out[k] = ndi.map_coordinates(field[k], coords, order=1, mode="grid-constant", cval=0.0)
    return out.astype(np.float32)


def blend(a, b, t):
    """``(1 - t) a + t b`` (float32)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    return ((1.0 - t) * a + t * b).astype(np.float32)


def warp_blend(field1, map1, field2, map2, t):
    """The paper's ``D_c = (1 - t) D1' + t D2'`` from the two warps."""
    return blend(warp(field1, map1), warp(field2, map2), t)
