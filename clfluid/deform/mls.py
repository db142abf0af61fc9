"""The 2D moving-least-squares map (Schaefer, McPhail, Warren 2006; METHOD.md section 3).

:class:`MLSMap` evaluates f(v) for handles ``p_i -> q_i`` at arbitrary points or at the
cell centres of a view plane, with the rigid (default, the paper's choice), similarity
or affine variant, on the device (``kernels/mls.cl``).

Direction. The map sends ``p`` to ``q``; it is evaluated wherever asked. To resample a
field (the warp), evaluate it with the handles swapped, target -> source: for every
output cell it then gives where to read in the input (backward mapping, an approximate
inverse that is exact at the handles). That choice is the caller's.

:meth:`MLSMap.evaluate_grid_pair` evaluates two maps that share the handle positions
(the interpolation's ``r -> p`` and ``r -> q``) in one pass: bit for bit the two
single maps, and cheaper, since the weights depend only on the shared positions and are
computed once (timings in docs/benchmarks.md).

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
import pyopencl as cl
import pyopencl.array as cla

from clfluid.cl import load_kernels
from clfluid.cl.constants import MLS_LANES
from clfluid.cl.launch import work_group
from clfluid.deform.warp import split_groups
from clfluid.cl.checks import check_field, check_scalar

VARIANTS = {"rigid": 0, "similarity": 1, "affine": 2}
LANES = MLS_LANES  # points per work-item (kernels/mls.cl gets it as -D)
KERNELS = ("mls_points", "mls_grid", "mls_grid_pair")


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
        self._staging = None     # device buffer reused for the handles of evaluate_grid_pair
        self._pending = None     # (event, host array) of its last non-blocking upload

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
        self._kernels[variant].mls_grid(queue, gsize, split_groups(gsize), nx, ny,
                                        pd.data, qd.data, n, alpha, out.data)
        return out

    def evaluate_grid_pair(self, nx, ny, r, a, b, *, variant="rigid", alpha=1.0, out=None):
        """Both maps ``f_{r -> a}`` and ``f_{r -> b}`` at the cell centres, in one pass.

        The same values as ``evaluate_grid(nx, ny, r, a)`` and ``evaluate_grid(nx, ny,
        r, b)`` up to float32 rounding (the kernel forms the sums over the shared
        positions ``r`` once, ``kernels/mls.cl: mls_grid_pair``). The handles go to a
        device buffer this object reuses, uploaded without blocking.

        Parameters
        ----------
        nx, ny : int
            View-plane size in cells.
        r : numpy.ndarray, (n, 2), cells, n >= 2
            Shared handle positions (at least 2 distinct).
        a, b : numpy.ndarray, (n, 2), cells
            Their images under the first and the second map.
        variant, alpha
            As for :meth:`evaluate`.
        out : pair of pyopencl.array.Array, (ny, nx, 2) float32, optional

        Returns
        -------
        (map_a, map_b) : pyopencl.array.Array, (ny, nx, 2) float32, cells
        """
        r, a = check_handles(r, a)
        _, b = check_handles(r, b)
        packed = np.concatenate([r, a, b])
        n = r.shape[0]
        if self._pending is not None:
            self._pending[0].wait()
        if self._staging is None or self._staging.shape[0] < packed.shape[0]:
            self._staging = cla.empty(self.rt.queue, packed.shape, np.float32)
        ev = cl.enqueue_copy(self.rt.queue, self._staging.data, packed, is_blocking=False)
        self._pending = (ev, packed)
        return self.evaluate_grid_pair_device(nx, ny, self._staging, 0, n, variant=variant, alpha=alpha, out=out)

    def evaluate_grid_pair_device(self, nx, ny, handles, first, n, *, variant="rigid", alpha=1.0, out=None):
        """:meth:`evaluate_grid_pair` with the handles already on the device.

        Parameters
        ----------
        handles : pyopencl.array.Array, (m, 2) float32, cells
            Rows ``first .. first + 3n``: ``r`` (n rows), then ``a``, then ``b``; e.g.
            every output frame's handles, uploaded once (:func:`pack_pair`). Not
            validated on the device (the host arrays were, when packed).
        first : int >= 0
            Row of ``r[0]``.
        n : int >= 2
            Handles per set.

        Returns
        -------
        (map_a, map_b) : pyopencl.array.Array, (ny, nx, 2) float32, cells
        """
        nx, ny = _check_size("nx", nx), _check_size("ny", ny)
        check_variant(variant)
        alpha = check_alpha(alpha)
        if not isinstance(handles, cla.Array) or handles.ndim != 2 or handles.shape[1] != 2:
            raise TypeError(f"handles: expected a pyopencl array of shape (m, 2), got {type(handles).__name__} "
                            f"{getattr(handles, 'shape', '')}")
        check_field("handles", handles, handles.shape)
        if isinstance(first, bool) or not isinstance(first, (int, np.integer)) or first < 0:
            raise ValueError(f"first: expected an int >= 0, got {first!r}")
        first = int(first)
        n = _check_size("n", n)
        if n < 2:
            raise ValueError(f"n: expected at least 2 handles, got {n}")
        if first + 3 * n > handles.shape[0]:
            raise ValueError(f"handles: rows {first}..{first + 3 * n} needed (r, a, b of {n}), "
                             f"the array has {handles.shape[0]}")
        queue = self.rt.queue
        if out is None:
            out = (cla.empty(queue, (ny, nx, 2), np.float32), cla.empty(queue, (ny, nx, 2), np.float32))
        if not isinstance(out, (tuple, list)) or len(out) != 2:
            raise TypeError(f"out: expected a pair of arrays, got {type(out).__name__}")
        check_field("out[0]", out[0], (ny, nx, 2))
        check_field("out[1]", out[1], (ny, nx, 2))
        if out[0].data.int_ptr == out[1].data.int_ptr:
            raise ValueError("out: expected two distinct arrays, got the same one twice")
        gsize = (-(-nx // LANES), ny)
        self._kernels[variant].mls_grid_pair(queue, gsize, split_groups(gsize), nx, ny, handles.data,
                                             first, n, alpha, out[0].data, out[1].data)
        return out[0], out[1]


def pack_pair(r, a, b):
    """Rows ``r``, ``a``, ``b`` stacked as one (3n, 2) float32 array for
    :meth:`MLSMap.evaluate_grid_pair_device` (validated as handles)."""
    r, a = check_handles(r, a)
    _, b = check_handles(r, b)
    return np.concatenate([r, a, b])
