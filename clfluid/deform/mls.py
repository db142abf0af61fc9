"""The 2D moving-least-squares map (Schaefer, McPhail, Warren 2006; METHOD.md section 3).

:class:`MLSMap` evaluates f(v) for handles ``p_i -> q_i`` at arbitrary points or at the
cell centres of a view plane, with the rigid (default, the paper's choice), similarity
or affine variant, on the device (``kernels/mls.cl``).

Direction. The map sends ``p`` to ``q``; it is evaluated wherever asked. To resample a
field (the warp), evaluate it with the handles swapped, target -> source: for every
output cell it then gives where to read in the input (backward mapping, an approximate
inverse that is exact at the handles). That choice is the caller's.

Degenerate cases, the same in the kernel and in :mod:`clfluid.reference.mls`:

* a point within ``1e-5`` cells of a handle returns that handle's ``q`` (the map's limit
  there; the first such handle if positions repeat);
* rigid: if ``F`` has no direction (``|F|^2 <= 1e-10 |v - p*|^2 tr P tr Q``, or
  ``v = p*``, or all ``q_i`` equal to float32 rounding: ``sum w |q^|^2 <= 1e-12 sum w
  (|q*|^2 + 1)``) the point is translated: ``v - p* + q*``;
* affine: if the weighted handle covariance is singular (``det P <= 1e-5 (tr P)^2``:
  collinear handles, always so for ``n = 2``) the similarity fit is used instead.
"""

from __future__ import annotations

import numpy as np
import pyopencl.array as cla

from clfluid.cl import load_kernels
from clfluid.cl.launch import work_group
from clfluid.sim.validate import check_field, check_scalar

VARIANTS = {"rigid": 0, "similarity": 1, "affine": 2}
LANES = 8  # points per work-item (MLS_LANES in kernels/mls.cl)
KERNELS = ("mls_points", "mls_grid")


def grid(nx: int, ny: int) -> np.ndarray:
    """Cell-centre points of an ``nx`` x ``ny`` view plane.

    Returns
    -------
    numpy.ndarray, (nx*ny, 2) float32, cells
        ``(i + 0.5, j + 0.5)`` for point ``j*nx + i`` (x fastest).
    """
    nx, ny = _check_size("nx", nx), _check_size("ny", ny)
    x = np.arange(nx, dtype=np.float32) + 0.5
    y = np.arange(ny, dtype=np.float32) + 0.5
    gx, gy = np.meshgrid(x, y)
    return np.stack([gx.ravel(), gy.ravel()], axis=1)


def _check_size(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name}: expected an int, got {value!r}")
    if value < 1:
        raise ValueError(f"{name}: expected >= 1, got {value}")
    return int(value)


def check_points2d(name, arr, *, min_count=1):
    """Host (k, 2) array -> C-contiguous float32, finite."""
    if isinstance(arr, cla.Array):
        raise TypeError(f"{name}: expected a host (numpy) array of shape (n, 2), got a pyopencl array")
    a = np.asarray(arr)
    if a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"{name}: expected shape (n, 2), got {a.shape}")
    if not np.issubdtype(a.dtype, np.number) or np.iscomplexobj(a):
        raise TypeError(f"{name}: expected real numbers, got dtype {a.dtype}")
    if a.shape[0] < min_count:
        raise ValueError(f"{name}: expected at least {min_count} points, got {a.shape[0]}")
    a = np.ascontiguousarray(a, dtype=np.float32)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: expected finite coordinates, got non-finite values")
    return a


def check_handles(p, q):
    """Validate handles ``p -> q``; return them as C-contiguous float32 (n, 2)."""
    p = check_points2d("p", p, min_count=2)
    q = check_points2d("q", q, min_count=2)
    if p.shape != q.shape:
        raise ValueError(f"q: expected the shape of p {p.shape}, got {q.shape}")
    if np.all(p == p[0]):
        raise ValueError("p: expected at least 2 distinct handle positions, got all equal")
    return p, q


def check_variant(variant):
    if variant not in VARIANTS:
        raise ValueError(f"variant: expected one of {sorted(VARIANTS)}, got {variant!r}")
    return variant


def check_alpha(alpha):
    a = check_scalar("alpha", alpha)
    if a <= 0:
        raise ValueError(f"alpha: expected > 0, got {alpha!r}")
    return a


class MLSMap:
    """MLS deformation kernels (``kernels/mls.cl``), one build per variant.

    Parameters
    ----------
    rt : clfluid.cl.runtime.Runtime
    """

    def __init__(self, rt):
        self.rt = rt
        self._kernels = {v: load_kernels(rt.context, "mls", {"MLS_VARIANT": code})
                         for v, code in VARIANTS.items()}

    def _handles(self, p, q, variant, alpha):
        check_variant(variant)
        alpha = check_alpha(alpha)
        p, q = check_handles(p, q)
        queue = self.rt.queue
        return cla.to_device(queue, p), cla.to_device(queue, q), p.shape[0], alpha

    def evaluate(self, points, p, q, *, variant="rigid", alpha=1.0, out=None):
        """f(v) for every point v.

        Parameters
        ----------
        points : numpy.ndarray or pyopencl.array.Array, (m, 2), cells
            Points ``(x, y)`` in the view plane (a device array must be float32,
            C-contiguous). :func:`grid` gives the cell centres.
        p, q : numpy.ndarray, (n, 2), cells, n >= 2
            Handle positions before (``p``) and after (``q``) the deformation.
        variant : {"rigid", "similarity", "affine"}
        alpha : float > 0
            Weight exponent: ``w_i = 1 / |p_i - v|^(2 alpha)``.
        out : pyopencl.array.Array, (m, 2) float32, optional

        Returns
        -------
        pyopencl.array.Array, (m, 2) float32, cells
            ``f(v)`` per point, the same order as ``points``.
        """
        queue = self.rt.queue
        if isinstance(points, cla.Array):
            if points.ndim != 2 or points.shape[1] != 2:
                raise ValueError(f"points: expected shape (m, 2), got {tuple(points.shape)}")
            check_field("points", points, points.shape)
            if points.shape[0] < 1:
                raise ValueError("points: expected at least 1 point, got 0")
            pts = points
        else:
            pts = check_points2d("points", points)
        m = pts.shape[0]
        if out is None:
            out = cla.empty(queue, (m, 2), np.float32)
        check_field("out", out, (m, 2))
        pd, qd, n, alpha = self._handles(p, q, variant, alpha)
        if not isinstance(pts, cla.Array):
            pts = cla.to_device(queue, pts)
        # one work-item per LANES points; rounded up to a multiple of 32 work-items so
        # that work_group() finds a useful local size for any m (the kernel guards)
        groups = -(-m // LANES)
        gsize = (-(-groups // 32) * 32,)
        self._kernels[variant].mls_points(queue, gsize, work_group(gsize), pts.data, m,
                                          pd.data, qd.data, n, alpha, out.data)
        return out

    def evaluate_grid(self, nx, ny, p, q, *, variant="rigid", alpha=1.0, out=None):
        """f at the cell centres ``(i + 0.5, j + 0.5)`` of an ``nx`` x ``ny`` view plane.

        Parameters
        ----------
        nx, ny : int
            View-plane size in cells.
        p, q, variant, alpha
            As for :meth:`evaluate`.
        out : pyopencl.array.Array, (ny, nx, 2) float32, optional

        Returns
        -------
        pyopencl.array.Array, (ny, nx, 2) float32, cells
            ``out[j, i] = f(i + 0.5, j + 0.5)`` as ``(x, y)``.
        """
        nx, ny = _check_size("nx", nx), _check_size("ny", ny)
        queue = self.rt.queue
        if out is None:
            out = cla.empty(queue, (ny, nx, 2), np.float32)
        check_field("out", out, (ny, nx, 2))
        pd, qd, n, alpha = self._handles(p, q, variant, alpha)
        gsize = (-(-nx // LANES), ny)
        self._kernels[variant].mls_grid(queue, gsize, work_group(gsize), nx, ny,
                                        pd.data, qd.data, n, alpha, out.data)
        return out
