"""Lift a view-plane centre curve to 3D: the depth of the smoke along it.

The automatic centre line (:mod:`clfluid.deform.centre_line`) lives in the view plane
``(x, y)``; the volume tube deformation (:mod:`clfluid.deform.tube_volume`) needs the
curve in 3D. For each station ``(x_s, y_s)`` of the 2D curve the depth is the
density-weighted mean depth of the smoke seen near it:

    ``z_s = sum_pix g_s M1 / sum_pix g_s M0``

with ``M0[y, x] = sum_z max(rho, 0)`` and ``M1[y, x] = sum_z max(rho, 0) (z + 0.5)``
(``kernels/depth_curve.cl``, cell units) and ``g_s`` a Gaussian window of
``radius`` cells around the station. Stations with (almost) no smoke in their window
(``sum g_s M0`` below ``min_mass`` of the largest) take their depth by linear
interpolation from their neighbours along the curve (held at the ends; the grid's
mid-depth if no station sees smoke). The depths are then smoothed along the curve by a
mass-weighted Gaussian of ``smooth`` stations (a normalised convolution, so a
faint station leans on its well-lit neighbours rather than pulling them).

Resampling. The tube map pairs the stations of the target and the source curves by
index (the same fraction of the curve), and the in-between curve is
``r = (1 - t) p + t q``. Lifting a 2D curve that is equally spaced in the view plane
leaves it unequally spaced in 3D wherever the smoke moves in depth; so by default the
lifted curve is resampled to ``m`` stations equally spaced in 3D arc length (linear
along the lifted polyline), which makes station ``k`` the same fraction of 3D length
on both inputs. ``resample=False`` keeps the input's stations (its ``(x, y)`` exactly).

The host lift is two matrix products ((m x ny) @ (ny x nx) and the like): the window
is separable. Timings are on docs/deformation-3d.md.
"""

from __future__ import annotations

import numpy as np
import pyopencl.array as cla

from clfluid.cl import load_kernels
from clfluid.cl.loader import FLUSH_DENORMALS
from clfluid.deform.warp import split_groups
from clfluid.cl.checks import check_field, check_scalar, check_volume



def resample_3d(curve, m):
    """``m`` stations equally spaced in arc length along the polyline ``curve`` (n, 3)
    (linear between its stations; the ends are kept)."""
    c = np.asarray(curve, np.float64)
    seg = np.linalg.norm(np.diff(c, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] == 0.0:
        return np.repeat(c[:1], m, axis=0)
    keep = np.concatenate([[True], seg > 0])        # drop repeated stations (np.interp needs increasing s)
    s, c = s[keep], c[keep]
    target = np.linspace(0.0, s[-1], m)
    return np.stack([np.interp(target, s, c[:, a]) for a in range(3)], axis=1)


def lift_from_moments(mass, moment, curve, *, depth, radius=3.0, smooth=2.0,
                      min_mass=1e-3, resample=True):
    """Host part of :meth:`DepthCurve.lift` on the moment images (NumPy arrays).

    Parameters
    ----------
    mass, moment : ndarray, (ny, nx)
        ``sum_z max(rho, 0)`` and ``sum_z max(rho, 0) (z + 0.5)``.
    curve : array_like, (m, 2)
        View-plane stations ``(x, y)``, cell units.
    depth : int
        ``nz`` of the field (the fallback depth is ``nz / 2``).
    radius, smooth, min_mass, resample :
        As in :meth:`DepthCurve.lift`.

    Returns
    -------
    ndarray, (m, 3), float64
    """
    c2 = np.asarray(curve, np.float64)
    if c2.ndim != 2 or c2.shape[1] != 2 or c2.shape[0] < 2:
        raise ValueError(f"curve: expected an (m, 2) array of (x, y) stations, m >= 2, got shape {c2.shape}")
    if not np.all(np.isfinite(c2)):
        raise ValueError("curve: expected finite stations, got a NaN or infinity")
    radius = check_scalar("radius", radius)
    if radius <= 0:
        raise ValueError(f"radius: expected > 0 cells, got {radius}")
    smooth = check_scalar("smooth", smooth, min_value=0.0)
    min_mass = check_scalar("min_mass", min_mass, min_value=0.0)
    m0 = np.asarray(mass, np.float64)
    m1 = np.asarray(moment, np.float64)
    ny, nx = m0.shape
    m = c2.shape[0]
    # the window is separable, g_s[y, x] = gy_s[y] gx_s[x], so the windowed sums of
    # all stations are two small matrix products: (gy @ M) summed against gx
    gx = np.exp(-0.5 * ((np.arange(nx) + 0.5)[None, :] - c2[:, :1]) ** 2 / radius ** 2)   # (m, nx)
    gy = np.exp(-0.5 * ((np.arange(ny) + 0.5)[None, :] - c2[:, 1:]) ** 2 / radius ** 2)   # (m, ny)
    w0 = np.sum((gy @ m0) * gx, axis=1)
    w1 = np.sum((gy @ m1) * gx, axis=1)
    ok = w0 > min_mass * w0.max() if w0.max() > 0 else np.zeros(m, bool)
    if not ok.any():
        z = np.full(m, depth / 2.0)
    else:
        idx = np.arange(m)
        z = np.interp(idx, idx[ok], w1[ok] / w0[ok])
        if smooth > 0:
            from scipy.ndimage import gaussian_filter1d  # local: SciPy costs ~0.4 s of import, for this smoothing only

            w = np.where(ok, w0, 0.0)
            num = gaussian_filter1d(w * z, smooth, mode="nearest")
            den = gaussian_filter1d(w, smooth, mode="nearest")
            z = np.where(den > 0, num / np.where(den > 0, den, 1.0), z)
    out = np.column_stack([c2, z])
    return resample_3d(out, m) if resample else out


class DepthCurve:
    """Kernel of ``kernels/depth_curve.cl`` and the lift of a 2D curve to 3D.

    Parameters
    ----------
    rt : clfluid.cl.runtime.Runtime
        Context and queue the kernel is built for and launched on.
    """

    def __init__(self, rt):
        self.rt = rt
        self.k = load_kernels(rt.context, "depth_curve", options=(FLUSH_DENORMALS,))

    def moments(self, field, *, out=None):
        """Per-pixel depth moments of ``field``.

        Parameters
        ----------
        field : pyopencl.array.Array, (nz, ny, nx), float32
            Density (negative values count as 0).
        out : (mass, moment) pair of pyopencl.array.Array, (ny, nx), float32, optional

        Returns
        -------
        mass : pyopencl.array.Array, (ny, nx), float32
            ``sum_z max(field, 0)`` (density x cells).
        moment : pyopencl.array.Array, (ny, nx), float32
            ``sum_z max(field, 0) (z + 0.5)`` (density x cells^2); ``moment / mass`` is
            the mean depth in cell units.
        """
        nz, ny, nx = check_volume("field", field)
        if out is None:
            out = (cla.empty(self.rt.queue, (ny, nx), np.float32),
                   cla.empty(self.rt.queue, (ny, nx), np.float32))
        if not isinstance(out, (tuple, list)) or len(out) != 2:
            raise TypeError(f"out: expected a (mass, moment) pair of arrays, got {type(out).__name__}")
        mass, moment = out
        check_field("out[0] (mass)", mass, (ny, nx))
        check_field("out[1] (moment)", moment, (ny, nx))
        g = (nx, ny)
        self.k.depth_moments(self.rt.queue, g, split_groups(g), field.data, nx, ny, nz,
                             mass.data, moment.data)
        return mass, moment

    def lift(self, field, curve, *, radius=3.0, smooth=2.0, min_mass=1e-3, resample=True):
        """The 3D centre curve of the smoke along a view-plane curve.

        Parameters
        ----------
        field : pyopencl.array.Array, (nz, ny, nx), float32
            The frame's density.
        curve : array_like, (m, 2)
            View-plane stations ``(x, y)`` in cell units (e.g. the automatic centre line).
        radius : float
            Gaussian window around each station, cells (> 0).
        smooth : float
            Smoothing of the depths along the curve, stations (0: none).
        min_mass : float
            A station whose window holds less than this fraction of the best-lit
            station's mass takes its depth from its neighbours.
        resample : bool
            Resample to ``m`` stations equally spaced in 3D arc length (module docstring);
            False keeps the input's stations.

        Returns
        -------
        ndarray, (m, 3), float64
            ``(x, y, z)`` stations, cell units.
        """
        mass, moment = self.moments(field)
        return lift_from_moments(mass.get(), moment.get(), curve, depth=int(field.shape[0]),
                                 radius=radius, smooth=smooth, min_mass=min_mass,
                                 resample=resample)
