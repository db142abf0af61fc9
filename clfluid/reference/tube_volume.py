"""NumPy/SciPy reference of the volume tube deformation (``kernels/tube_volume.cl``):
the maps of :mod:`clfluid.reference.tube` on every cell centre, trilinear warps that
read zero outside the grid, the ``|det J|`` weighting and the fold fraction, float64."""

from __future__ import annotations

import inspect

import numpy as np
from scipy import ndimage as ndi

from clfluid.reference import tube

#: whether this clfluid.reference.tube takes ``rays`` (it was added on main while this
#: module was written; before, the end segments were always rays)
HAS_RAYS_OPTION = "rays" in inspect.signature(tube.foot_points).parameters


def _ray_kw(rays):
    if HAS_RAYS_OPTION:
        return {"rays": bool(rays)}
    if not rays:
        raise NotImplementedError("rays=False: this clfluid.reference.tube always continues the end segments as rays")
    return {}


def foot_points(x, r, rays=False):
    """:func:`clfluid.reference.tube.foot_points` with an explicit ``rays``."""
    return tube.foot_points(x, r, **_ray_kw(rays))


def trilinear(field, source_xyz):
    """``field`` (nz, ny, nx) sampled at ``source_xyz`` (..., 3) = (x, y, z) in cell units;
    per corner zero outside (``map_coordinates`` ``mode="grid-constant"``, index =
    position - 0.5)."""
    s = np.asarray(source_xyz, np.float64)
    coords = np.stack([s[..., 2] - 0.5, s[..., 1] - 0.5, s[..., 0] - 0.5])
    return ndi.map_coordinates(np.asarray(field, np.float64), coords, order=1,
                               mode="grid-constant", cval=0.0)


def volume_frame(d1, d2, r, p, q, t, *, scale_p=None, scale_q=None, inner=None, outer=None,
                 rays=False, conserve_mass=True, smoke_fraction=1e-3):
    """``(out, fold_fraction, map1, map2)``: ``out = (1 - t) |J1| D1(phi1) + t |J2| D2(phi2)``
    and, among cells with ``out > smoke_fraction * max(out)``, the fraction where a map of
    non-zero weight has ``det J <= 0``."""
    shape = np.shape(d1)
    kw = _ray_kw(rays)
    m1 = tube.tube_map_grid(shape, r, p, scale=scale_p, inner=inner, outer=outer, **kw)
    m2 = tube.tube_map_grid(shape, r, q, scale=scale_q, inner=inner, outer=outer, **kw)
    j1, j2 = tube.jacobian_det(m1), tube.jacobian_det(m2)
    a, b = trilinear(d1, m1), trilinear(d2, m2)
    if conserve_mass:
        a, b = np.abs(j1) * a, np.abs(j2) * b
    out = (1.0 - t) * a + t * b
    fold = np.zeros(shape, bool)
    if t != 1.0:
        fold |= j1 <= 0
    if t != 0.0:
        fold |= j2 <= 0
    peak = out.max()
    smoke = out > smoke_fraction * peak if peak > 0 else np.zeros(shape, bool)
    frac = float(np.count_nonzero(smoke & fold)) / np.count_nonzero(smoke) if smoke.any() else 0.0
    return out, frac, m1, m2
