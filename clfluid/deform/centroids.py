"""Device steps of the interpolation pipeline between whole frames (METHOD.md 4).

* :func:`frame_lerp` / :meth:`FrameKernels.frame_lerp`: ``(1 - s) a + s b``, the linear
  interpolation of two neighbouring source frames at a fractional frame index. It is
  :meth:`clfluid.deform.warp.SliceWarp.blend` (``kernels/warp.cl: blend``, FP
  contraction off, so ``s = 0`` gives ``a`` and ``s = 1`` gives ``b`` bit for bit);
  no second kernel does the same thing.
* :meth:`FrameKernels.row_centroids`: the profile the automatic centre line is found
  from (``clfluid.deform.centre_line.line_from_profile``): the depth-integrated image
  ``I[y, x] = sum_z max(field, 0)`` and per row its mass ``sum_x I`` and
  density-weighted ``x`` (or per column, ``axis="x"``, the weighted ``y``), in cell
  units, cell centres at ``i + 0.5`` (``kernels/centroids.cl``).

``row_centroids`` costs a few milliseconds per frame at the paper's grids, including the
read-back of both profiles, well under the NumPy float64 reference
(``clfluid.reference.centroids``; timings in docs/benchmarks.md). The depth sums are
plain float32 and the line sums Kahan-compensated (``kernels/centroids.cl`` says why);
against float64 the mass is within 7e-8 and the centroid within 1.1e-7 relative at
(200, 200, 100).
"""

from __future__ import annotations

import numpy as np
import pyopencl.array as cla

from clfluid.cl import get_runtime, load_kernels
from clfluid.cl.launch import work_group
from clfluid.cl.loader import FLUSH_DENORMALS
from clfluid.deform.warp import SliceWarp
from clfluid.cl.checks import check_distinct, check_field, check_fraction, check_volume


def _check_axis(axis):
    if axis not in ("x", "y"):
        raise ValueError(f"axis: expected 'x' or 'y', got {axis!r}")
    return axis


class FrameKernels:
    """Kernels of ``kernels/centroids.cl`` (and the blend of ``kernels/warp.cl``).

    Parameters
    ----------
    rt : clfluid.cl.runtime.Runtime
        Context and queue the kernels are built for and launched on.
    """

    def __init__(self, rt):
        self.rt = rt
        self.k = load_kernels(rt.context, "centroids", options=(FLUSH_DENORMALS,))   # see clfluid.cl.loader
        self._warp = SliceWarp(rt)

    def frame_lerp(self, a, b, s, *, out=None):
        """Elementwise ``(1 - s) a + s b`` (two frames at fractional index ``s``).

        Parameters
        ----------
        a, b : pyopencl.array.Array, same shape (any), float32
            The frames before and after the fractional index.
        s : float in [0, 1]
            Fraction past ``a``: 0 gives ``a`` exactly, 1 gives ``b`` exactly.
        out : pyopencl.array.Array, same shape, float32, optional
            Written in place; may be ``a`` or ``b``.

        Returns
        -------
        out : pyopencl.array.Array, same shape as ``a``, float32
        """
        s = check_fraction("s", s)
        return self._warp.blend(a, b, s, out=out)

    def depth_integral(self, field, *, out=None, occupied=None):
        """``I[y, x] = sum_z max(field[z, y, x], 0)``: the smoke seen along the view axis.

        Parameters
        ----------
        field : pyopencl.array.Array, (nz, ny, nx), float32
            Density (negative values count as 0).
        out : pyopencl.array.Array, (ny, nx), float32, optional
        occupied : pyopencl.array.Array, (nz, ny), uint8, optional
            Also filled, in the same pass: 1 where the row ``field[z, y, :]`` holds a
            value that is not +0 (a denormal, a negative zero or a NaN counts), else 0;
            what :meth:`clfluid.deform.warp.SliceWarp.warp_blend` takes to skip rows.

        Returns
        -------
        out : pyopencl.array.Array, (ny, nx), float32
            Density times cells of depth.
        """
        nz, ny, nx = check_volume("field", field)
        if out is None:
            out = cla.empty(self.rt.queue, (ny, nx), np.float32)
        check_field("out", out, (ny, nx))
        self._integrate(field, out, occupied)
        return out

    def row_occupancy(self, field, *, out=None):
        """Only the ``occupied`` flags of :meth:`depth_integral`, (nz, ny) uint8."""
        nz, ny, _ = check_volume("field", field)
        if out is None:
            out = cla.empty(self.rt.queue, (nz, ny), np.uint8)
        self._integrate(field, None, out)
        return out

    def _integrate(self, field, image, occupied):
        nz, ny, nx = (int(n) for n in field.shape)
        if occupied is not None:
            check_field("occupied", occupied, (nz, ny), dtype=np.uint8)
        # one work-item per row, each its own work-group: PoCL then runs each row's
        # loops as written (contiguous, vectorised along x), not interleaved across rows
        self.k.depth_integral(self.rt.queue, (ny,), (1,), field.data, nx, ny, nz,
                              None if image is None else image.data,
                              None if occupied is None else occupied.data)

    def line_centroids(self, image, axis="y", *, out=None):
        """Per-line mass and weighted position of a depth-integrated ``image`` (ny, nx);
        the second pass of :meth:`row_centroids_device`, for an image computed by
        :meth:`depth_integral` (the interpolation runner keeps the image and the profile
        in its own buffers). ``out``: a (mass, centroid) pair of (n,) float32 arrays,
        optional. (A kernel fusing frame_lerp with depth_integral measured slower than
        the two: the blend's 1D NDRange vectorises fully, the fused depth loop does not.)"""
        axis = _check_axis(axis)
        if not isinstance(image, cla.Array) or image.ndim != 2:
            raise TypeError(f"image: expected a 2D pyopencl array (ny, nx), got {type(image).__name__} "
                            f"{getattr(image, 'shape', '')}")
        check_field("image", image, image.shape)
        ny, nx = image.shape
        if axis == "y":
            n_lines, n_elem, line_stride, elem_stride = ny, nx, nx, 1
        else:
            n_lines, n_elem, line_stride, elem_stride = nx, ny, 1, nx
        if out is None:
            out = (cla.empty(self.rt.queue, (n_lines,), np.float32),
                   cla.empty(self.rt.queue, (n_lines,), np.float32))
        if not isinstance(out, (tuple, list)) or len(out) != 2:
            raise TypeError(f"out: expected a (mass, centroid) pair of arrays, got {type(out).__name__}")
        mass, centroid = out
        check_field("out[0] (mass)", mass, (n_lines,))
        check_field("out[1] (centroid)", centroid, (n_lines,))
        check_distinct({"out[0] (mass)": mass, "out[1] (centroid)": centroid}, {"image": image})
        self.k.line_centroids(self.rt.queue, (n_lines,), work_group((n_lines,)), image.data,
                              n_lines, n_elem, line_stride, elem_stride,
                              mass.data, centroid.data)
        return mass, centroid

    def row_centroids_device(self, field, axis="y", *, out=None):
        """Per-line smoke mass and weighted position, left on the device.

        Parameters
        ----------
        field : pyopencl.array.Array, (nz, ny, nx), float32
            Density (negative values count as 0).
        axis : {"y", "x"}
            ``"y"``: one value per row ``y`` (sums over ``x``, centroid in ``x``);
            ``"x"``: one per column ``x`` (sums over ``y``, centroid in ``y``).
        out : tuple of two pyopencl.array.Array, (n,), float32, optional
            ``(mass, centroid)`` written in place, ``n = ny`` (axis "y") or ``nx``.

        Returns
        -------
        mass : pyopencl.array.Array, (n,), float32
            Sum of the depth-integrated image along the line (density x cells^2).
        centroid : pyopencl.array.Array, (n,), float32, cell units
            ``sum I (e + 0.5) / mass`` along the line; 0 where ``mass`` is 0.
        """
        axis = _check_axis(axis)
        if out is not None and isinstance(out, (tuple, list)) and len(out) == 2:
            check_distinct({"out[0] (mass)": out[0], "out[1] (centroid)": out[1]}, {"field": field})
        return self.line_centroids(self.depth_integral(field), axis, out=out)

    def row_centroids(self, field, axis="y"):
        """Per-line smoke mass and weighted position, read back to the host.

        Same as :meth:`row_centroids_device`, returned as host float64 arrays for
        ``clfluid.deform.centre_line.line_from_profile``.

        Returns
        -------
        mass : ndarray, (ny,) for axis "y" or (nx,) for "x", float64
        centroid : ndarray, same shape, float64, cell units (0 where mass is 0)
        """
        mass, centroid = self.row_centroids_device(field, axis)
        return mass.get().astype(np.float64), centroid.get().astype(np.float64)


def frame_lerp(a, b, s, *, out=None, rt=None):
    """Elementwise ``(1 - s) a + s b``; see :meth:`FrameKernels.frame_lerp`.

    ``rt`` (default :func:`clfluid.cl.get_runtime`) must be the runtime ``a`` and
    ``b`` live on.
    """
    if rt is None:
        rt = get_runtime()
    s = check_fraction("s", s)
    return SliceWarp(rt).blend(a, b, s, out=out)


def row_centroids(field, *, axis="y", rt=None):
    """Host float64 ``(mass, centroid)`` profiles; see :meth:`FrameKernels.row_centroids`."""
    if rt is None:
        rt = get_runtime()
    return FrameKernels(rt).row_centroids(field, axis)
