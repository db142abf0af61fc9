"""NumPy reference of the fixed-face velocity conditions (``kernels/boundary.cl``)."""

import numpy as np


def fixed_face_masks(grid, boundaries, flags=None):
    """Bool masks ``(mu, mv, mw)`` of the fixed faces: wall domain faces, and faces that
    touch a solid cell (a cell outside the domain counts as not solid)."""
    solid = np.zeros(grid.shape, bool) if flags is None else np.asarray(flags) == 1
    masks = []
    for axis, (lo, hi) in zip((2, 1, 0), (("xlo", "xhi"), ("ylo", "yhi"), ("zlo", "zhi"))):
        # pad one non-solid layer on both ends along the face axis: face f then sits
        # between padded cells f and f+1
        pad = [(0, 0)] * 3
        pad[axis] = (1, 1)
        s = np.pad(solid, pad)
        n = s.shape[axis]
        m = np.take(s, range(0, n - 1), axis=axis) | np.take(s, range(1, n), axis=axis)
        first = [slice(None)] * 3
        first[axis] = 0
        last = [slice(None)] * 3
        last[axis] = -1
        if getattr(boundaries, lo) == "wall":
            m[tuple(first)] = True
        if getattr(boundaries, hi) == "wall":
            m[tuple(last)] = True
        masks.append(m)
    return tuple(masks)


def apply(u, v, w, grid, boundaries, flags=None, inflow_u=0.0):
    """Copies of ``u, v, w`` with fixed faces set: 0, except ``u = inflow_u`` on the xlo
    faces whose cell 0 is fluid."""
    mu, mv, mw = fixed_face_masks(grid, boundaries, flags)
    u, v, w = (np.array(a, dtype=np.float32, copy=True) for a in (u, v, w))
    u[mu] = 0.0
    v[mv] = 0.0
    w[mw] = 0.0
    if inflow_u != 0.0:
        fluid0 = np.ones(grid.shape[:2], bool) if flags is None else np.asarray(flags)[:, :, 0] == 0
        u[:, :, 0][fluid0] = inflow_u
    return u, v, w
