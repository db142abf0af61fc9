"""Plain-NumPy reference of advection on the MAC grid (float64, vectorised).

Written from the formulas, independently of ``kernels/advect.cl``: trilinear sampling is
``scipy.ndimage.map_coordinates(order=1, mode="nearest")`` (clamp-to-edge), the velocity
at any point is the trilinear interpolation of each MAC component on its own lattice.

Positions are in cell units (cell ``(i, j, k)`` centred at ``(i+.5, j+.5, k+.5)``,
u-face ``i`` at ``x = i``); arrays are ``[z, y, x]``.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import map_coordinates

SCHEMES = ("semi-lagrangian", "maccormack")

# position of sample [0, 0, 0] of each lattice, as (x, y, z) in cell units
OFFSETS = {
    "scalar": (0.5, 0.5, 0.5),
    "u": (0.0, 0.5, 0.5),
    "v": (0.5, 0.0, 0.5),
    "w": (0.5, 0.5, 0.0),
}


def sample_positions(shape, offset):
    """Positions ``(x, y, z)`` of every sample of a lattice of NumPy ``shape``."""
    nz, ny, nx = shape
    z, y, x = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    return (x + offset[0], y + offset[1], z + offset[2])


def sample(field, pos, offset):
    """Trilinear sample of ``field`` (lattice with ``offset``) at positions ``pos``.

    Outside the lattice the nearest edge sample is used (clamp-to-edge).
    """
    coords = [pos[2] - offset[2], pos[1] - offset[1], pos[0] - offset[0]]
    return map_coordinates(np.asarray(field, np.float64), coords, order=1, mode="nearest")


def sample_bounds(field, pos, offset):
    """Min and max of the 8 lattice samples around ``pos`` that trilinear sampling reads
    (indices clamped to the lattice)."""
    f = np.asarray(field, np.float64)
    lo = []
    hi = []
    for axis, p, o in ((2, pos[0], offset[0]), (1, pos[1], offset[1]), (0, pos[2], offset[2])):
        n = f.shape[axis]
        c = np.clip(p - o, 0, n - 1)
        i0 = np.floor(c).astype(np.intp)
        lo.append(i0)
        hi.append(np.minimum(i0 + 1, n - 1))
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    corners = np.stack([f[zz, yy, xx] for zz in (z0, z1) for yy in (y0, y1) for xx in (x0, x1)])
    return corners.min(axis=0), corners.max(axis=0)


def velocity_at(u, v, w, pos):
    """Velocity ``(U, V, W)`` in m/s at positions ``pos`` (cell units)."""
    return tuple(sample(c, pos, OFFSETS[name]) for c, name in ((u, "u"), (v, "v"), (w, "w")))


def backtrace(u, v, w, pos, dt_h):
    """RK2 (midpoint) departure point of ``pos``; ``dt_h = dt / h`` in s/m."""
    vel = velocity_at(u, v, w, pos)
    mid = tuple(p - 0.5 * dt_h * c for p, c in zip(pos, vel))
    vel = velocity_at(u, v, w, mid)
    return tuple(p - dt_h * c for p, c in zip(pos, vel))


def _advect(q, offset, u, v, w, dt_h, scheme, solid=None):
    if scheme not in SCHEMES:
        raise ValueError(f"scheme: expected one of {SCHEMES}, got {scheme!r}")

    def mask(f):
        return f if solid is None else np.where(solid, 0.0, f)

    pos = sample_positions(q.shape, offset)
    src = backtrace(u, v, w, pos, dt_h)
    fwd = mask(sample(q, src, offset))
    if scheme == "semi-lagrangian":
        return fwd
    # MacCormack: advect fwd back with -dt, correct by half the round-trip error, and
    # clamp into the range of the samples the forward step interpolated
    back = sample(fwd, backtrace(u, v, w, pos, -dt_h), offset)
    lo, hi = sample_bounds(q, src, offset)
    return mask(np.clip(fwd + 0.5 * (q - back), lo, hi))


def advect_scalar(q, u, v, w, dt, h, *, scheme="semi-lagrangian", flags=None):
    """Advect the cell-centred scalar ``q`` (nz, ny, nx) by the MAC velocity (m/s) over
    ``dt`` seconds on cells of size ``h`` metres.

    With ``flags`` (uint8, (nz, ny, nx)), cells flagged 1 (solid) are 0 in the result,
    and, for MacCormack, already in the forward step that the backward step samples.
    """
    solid = None if flags is None else np.asarray(flags) == 1
    return _advect(np.asarray(q, np.float64), OFFSETS["scalar"], u, v, w, dt / h, scheme, solid)


def cell_midpoint_velocity(u, v, w, dt_h):
    """``velocity_trace="cells"``: the velocity at every cell's RK2 midpoint,
    ``M = U(x_c - dt_h / 2 * U(x_c))``, three arrays of the cells' shape."""
    nz, ny, nx = np.shape(w)[0] - 1, np.shape(u)[1], np.shape(v)[2]
    pos = sample_positions((nz, ny, nx), OFFSETS["scalar"])
    vel = velocity_at(u, v, w, pos)
    return velocity_at(u, v, w, tuple(p - 0.5 * dt_h * c for p, c in zip(pos, vel)))


def face_midpoint_velocity(mid, name):
    """The midpoint velocity of every face of lattice ``name`` ("u", "v" or "w") under
    ``velocity_trace="cells"``: the mean of the cells' ``mid`` over the two cells the face
    separates, the cells padded by their edge values (a domain face has one cell)."""
    axis = {"u": 2, "v": 1, "w": 0}[name]
    out = []
    for m in mid:
        width = [(0, 0)] * 3
        width[axis] = (1, 1)
        p = np.pad(np.asarray(m, np.float64), width, mode="edge")
        lo = [slice(None)] * 3
        hi = [slice(None)] * 3
        lo[axis], hi[axis] = slice(0, -1), slice(1, None)
        out.append(0.5 * (p[tuple(lo)] + p[tuple(hi)]))
    return tuple(out)


def advect_velocity(u, v, w, dt, h, *, scheme="semi-lagrangian", velocity_trace="faces"):
    """Self-advection of the MAC velocity; returns the new ``(u, v, w)``.

    ``velocity_trace="faces"``: each face traces its own RK2 path; ``"cells"``
    (semi-Lagrangian): each face departs from ``x - dt/h * F`` with ``F`` its
    :func:`face_midpoint_velocity`."""
    u, v, w = (np.asarray(c, np.float64) for c in (u, v, w))
    if velocity_trace == "faces":
        return tuple(
            _advect(c, OFFSETS[name], u, v, w, dt / h, scheme)
            for c, name in ((u, "u"), (v, "v"), (w, "w"))
        )
    if velocity_trace != "cells" or scheme != "semi-lagrangian":
        raise ValueError(f"velocity_trace {velocity_trace!r} with scheme {scheme!r}")
    mid = cell_midpoint_velocity(u, v, w, dt / h)
    out = []
    for c, name in ((u, "u"), (v, "v"), (w, "w")):
        pos = sample_positions(c.shape, OFFSETS[name])
        face = face_midpoint_velocity(mid, name)
        out.append(sample(c, tuple(p - dt / h * f for p, f in zip(pos, face)), OFFSETS[name]))
    return tuple(out)
