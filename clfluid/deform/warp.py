"""Slice-wise warp of density fields and their blend (paper section 6, METHOD.md 4).

The deformation is a 2D map over the view plane (x, y), applied unchanged to every
depth slice ``k`` of a field ``[z, y, x]``: for each output cell ``(i, j)`` the map
holds the *source* position ``(x, y)`` in cell units (cell centres at ``i + 0.5``) to
read from, so ``out[k, j, i] = bilinear(field[k], map[j, i])`` (backward mapping).

Outside the grid reads as zero, per corner: of the 2 x 2 cell centres around a sample
point, those outside the grid contribute 0 and the others keep their bilinear weights
(no renormalisation). A point up to one cell beyond the outermost centres fades
linearly to 0; a point further out, or a NaN position, reads 0. This is
``scipy.ndimage.map_coordinates(order=1, mode="grid-constant", cval=0)`` with index
``= position - 0.5`` (SciPy's ``mode="constant"`` instead returns 0 for every point
beyond the outermost centres, a hard edge).

Work decomposition: the map and the bilinear set-up are the same for every slice, so
one work-item loops over ``slices_per_item`` consecutive slices (NDRange
``(nx, ny, ceil(nz / slices_per_item))``). Looping over the whole depth in one
work-item was the fastest of the decompositions measured (one work-item per voxel, a
few slices per item, the whole depth), several times faster than a 3D NDRange, so it is
the default. The fused :meth:`SliceWarp.warp_blend` reads each map once for both
inputs and writes the blend directly, which beats two warps and a blend. The
measurements are in docs/benchmarks.md ("Design measurements").

Given which rows ``(k, y)`` of each input hold smoke (``occupied``, from
:meth:`clfluid.deform.centroids.FrameKernels.depth_integral`), the blends of fields of
at least :data:`ROW_ORDER_MIN_CELLS` cells run in row order instead (one work-item per
view-plane row, ``kernels/warp.cl: warp_blend_rows``): the same values bit for bit,
the field read in memory order, and an output row whose source rows are all empty
written as zeros without a gather.
"""

from __future__ import annotations

import numpy as np
import pyopencl.array as cla

from clfluid.cl import load_kernels
from clfluid.cl.launch import VECTOR_WIDTHS, device_vector_width, work_group
from clfluid.cl.loader import FLUSH_DENORMALS
from clfluid.cl.checks import check_distinct, check_field, check_fraction

_INT32_MAX = 2**31 - 1

#: work-groups a 2D/3D launch of the deform kernels is split into at least (where the
#: y extent allows): PoCL runs one work-group per worker thread at a time, so
#: :func:`clfluid.cl.launch.work_group`'s large groups left cores idle on the view
#: plane, e.g. ``mls_grid_pair`` on 100 x 100 cells was ONE group of (13, 100)
#: work-items (one core busy) and ``warp_blend`` on (100, 100, 50) five groups of
#: (100, 20); both got faster in 16-20 groups (docs/benchmarks.md).
MIN_GROUPS = 16

#: from this many cells on, :meth:`SliceWarp.warp_blend` and
#: :meth:`SliceWarp.warp_blend_weighted` given ``occupied`` run in row order: a field
#: of (200, 200, 100), 16 MB, beyond the cache, is read in memory order and its empty
#: rows skipped, several times faster; at (100, 100, 50), where a field fits in the
#: cache, the column order was as fast or faster, so small fields keep it (the
#: measurements: docs/benchmarks.md, "Design measurements").
ROW_ORDER_MIN_CELLS = 1 << 21


def row_order_min_cells(value=None) -> int:
    """``value``, or :data:`ROW_ORDER_MIN_CELLS` as the module holds it now."""
    return ROW_ORDER_MIN_CELLS if value is None else int(value)


def split_groups(global_size, min_groups=MIN_GROUPS):
    """:func:`~clfluid.cl.launch.work_group` for ``global_size``, with the y extent of
    the group cut (to a divisor of the global y extent) until there are at least
    ``min_groups`` work-groups, or one row per group."""
    local = work_group(tuple(global_size))
    if local is None or len(global_size) < 2:
        return local
    n_other = 1
    for g, l in zip(global_size, local):
        n_other *= g // l
    n_other //= global_size[1] // local[1]          # groups from the other dimensions
    gy = int(global_size[1])
    ly = local[1]
    if n_other * (gy // ly) >= min_groups:
        return local
    need = -(-min_groups // n_other)                 # groups wanted along y
    ly = next((d for d in range(min(ly, max(gy // need, 1)), 0, -1) if gy % d == 0), 1)
    return (local[0], ly) + tuple(local[2:])


def _check_volume(name, arr):
    """A 3D float32 pyopencl array ``(nz, ny, nx)``; returns its shape."""
    if not isinstance(arr, cla.Array):
        raise TypeError(f"{name}: expected a pyopencl.array.Array, got {type(arr).__name__}")
    if arr.ndim != 3:
        raise ValueError(f"{name}: expected a 3D array (nz, ny, nx), got shape {tuple(arr.shape)}")
    if arr.size > _INT32_MAX // 2:
        raise ValueError(f"{name}: expected fewer than 2**30 cells, got {arr.size}")
    check_field(name, arr, arr.shape)
    return tuple(arr.shape)


class SliceWarp:
    """Kernels of ``kernels/warp.cl``: slice-wise bilinear warp and blend.

    Parameters
    ----------
    rt : clfluid.cl.runtime.Runtime
        Context and queue the kernels are built for and launched on.
    slices_per_item : int or None
        Depth slices one work-item processes, reusing its map read and bilinear
        weights; ``None`` (default, the fastest measured) is the whole depth.
    row_order_min_cells : int or None
        Fields of at least this many cells, given ``occupied``, are blended in row
        order; None (default): :data:`ROW_ORDER_MIN_CELLS` as it is at the call; 0:
        always (tests).
    vector_width : int or None
        Columns one work-item of the column-order blends does at once (1, 2, 4 or 8; 1:
        the scalar kernels); None: :func:`~clfluid.cl.launch.device_vector_width` of the
        device. The result does not depend on it.
    """

    def __init__(self, rt, *, slices_per_item=None, row_order_min_cells=None, vector_width=None):
        if slices_per_item is not None and (
            isinstance(slices_per_item, bool) or not isinstance(slices_per_item, (int, np.integer))
            or slices_per_item < 1
        ):
            raise ValueError(f"slices_per_item: expected None or an integer >= 1, got {slices_per_item!r}")
        self.rt = rt
        self.slices_per_item = None if slices_per_item is None else int(slices_per_item)
        self.row_order_min_cells = None if row_order_min_cells is None else int(row_order_min_cells)
        vw = device_vector_width(rt.device) if vector_width is None else vector_width
        if vw not in VECTOR_WIDTHS:
            raise ValueError(f"vector_width: expected one of {VECTOR_WIDTHS}, got {vector_width!r}")
        self.vector_width = vw
        self.k = load_kernels(rt.context, "warp", {"VW": vw}, options=(FLUSH_DENORMALS,))   # see clfluid.cl.loader

    def _launch_geometry(self, shape):
        nz, ny, nx = shape
        chunk = nz if self.slices_per_item is None else min(self.slices_per_item, nz)
        gsize = (nx, ny, -(-nz // chunk))
        return chunk, gsize, split_groups(gsize)

    def _out(self, out, shape, inputs):
        if out is None:
            return cla.empty(self.rt.queue, shape, np.float32)
        check_field("out", out, shape)
        check_distinct({"out": out}, inputs)
        return out

    def warp(self, field, source_xy, *, out=None):
        """Warp every depth slice of ``field`` with the same 2D map.

        ``out[k, j, i]`` is ``field[k]`` sampled bilinearly at ``source_xy[j, i]``;
        samples outside the grid read zero (see the module docstring for the rule).

        Parameters
        ----------
        field : pyopencl.array.Array, (nz, ny, nx), float32
            Density (any units; the result has the same).
        source_xy : pyopencl.array.Array, (ny, nx, 2), float32, cell units
            For each output view-plane cell ``(i, j)`` the source position ``(x, y)``
            to read, cell centres at ``i + 0.5``, ``j + 0.5``.
        out : pyopencl.array.Array, (nz, ny, nx), float32, optional
            Written in place; must not be ``field``.

        Returns
        -------
        out : pyopencl.array.Array, (nz, ny, nx), float32
        """
        shape = _check_volume("field", field)
        nz, ny, nx = shape
        check_field("source_xy", source_xy, (ny, nx, 2))
        out = self._out(out, shape, {"field": field})
        chunk, gsize, lsize = self._launch_geometry(shape)
        self.k.warp(self.rt.queue, gsize, lsize, field.data, source_xy.data,
                    nx, ny, nz, chunk, out.data)
        return out

    def warp_blend(self, field1, map1, field2, map2, t, *, out=None, occupied=None):
        """Fused ``(1 - t) warp(field1, map1) + t warp(field2, map2)`` in one pass.

        The paper's in-between field ``D_c = (1 - t) D1' + t D2'`` (equation 8)
        without writing ``D1'`` and ``D2'``; bit for bit equal to
        ``blend(warp(field1, map1), warp(field2, map2), t)``.

        Parameters
        ----------
        field1, field2 : pyopencl.array.Array, (nz, ny, nx), float32
            The two densities.
        map1, map2 : pyopencl.array.Array, (ny, nx, 2), float32, cell units
            Source positions ``(x, y)`` for ``field1`` and ``field2`` (as in :meth:`warp`).
        t : float in [0, 1]
            Blend weight: 0 gives the warped ``field1`` exactly, 1 the warped ``field2``.
        out : pyopencl.array.Array, (nz, ny, nx), float32, optional
            Written in place; must not be an input.
        occupied : (pyopencl.array.Array, pyopencl.array.Array), optional
            Per field, (nz, ny) uint8: 1 where the row ``field[k, y, :]`` holds a
            value other than +0 (``FrameKernels.depth_integral(..., occupied=)``).
            Given, fields of :data:`ROW_ORDER_MIN_CELLS` cells or more are warped in
            row order, rows whose sources are all empty written as zeros (the same
            result; flags that call a row empty when it is not make it zero).

        Returns
        -------
        out : pyopencl.array.Array, (nz, ny, nx), float32
        """
        shape = _check_volume("field1", field1)
        check_field("field2", field2, shape)
        nz, ny, nx = shape
        check_field("map1", map1, (ny, nx, 2))
        check_field("map2", map2, (ny, nx, 2))
        t = check_fraction("t", t)
        out = self._out(out, shape, {"field1": field1, "field2": field2})
        occupied = self._occupancy(occupied, shape)
        if occupied is not None:
            chunk, gsize = self._row_geometry(shape)
            self.k.warp_blend_rows(self.rt.queue, gsize, (1, 1), field1.data, map1.data, occupied[0].data,
                                   field2.data, map2.data, occupied[1].data, t, nx, ny, nz, chunk, out.data)
            return out
        if self.vector_width > 1:        # (1 - t) in float32, as warp_blend computes it
            return self._blend_columns(field1, map1, None, field2, map2, None, shape, out,
                                       np.float32(1.0) - np.float32(t), np.float32(t))
        chunk, gsize, lsize = self._launch_geometry(shape)
        self.k.warp_blend(self.rt.queue, gsize, lsize, field1.data, map1.data,
                          field2.data, map2.data, t, nx, ny, nz, chunk, out.data)
        return out

    def _blend_columns(self, field1, map1, w1, field2, map2, w2, shape, out, wa=0.0, wb=0.0):
        """The column-order blend as explicit vectors (``warp_blend_weighted_vec``:
        :attr:`vector_width` columns a work-item), the weights ``w1``, ``w2`` per column
        or, where they are None, the constants ``wa``, ``wb``."""
        nz, ny, nx = shape
        chunk, (gx, gy, gz), _ = self._launch_geometry(shape)
        gsize = (-(-gx // self.vector_width), gy, gz)
        self.k.warp_blend_weighted_vec(self.rt.queue, gsize, split_groups(gsize), field1.data, map1.data,
                                       None if w1 is None else w1.data, field2.data, map2.data,
                                       None if w2 is None else w2.data, wa, wb, nx, ny, nz, chunk, out.data)
        return out

    def _occupancy(self, occupied, shape):
        """``occupied`` = (flags of field1, flags of field2), each (nz, ny) uint8, checked;
        None (column order) when not given or the field is below
        :data:`ROW_ORDER_MIN_CELLS`."""
        if occupied is None:
            return None
        nz, ny, nx = shape
        if len(occupied) != 2:
            raise ValueError(f"occupied: expected the flags of both fields, got {len(occupied)}")
        for name, a in zip(("occupied[0]", "occupied[1]"), occupied):
            check_field(name, a, (nz, ny), dtype=np.uint8)
        if nz * ny * nx < row_order_min_cells(self.row_order_min_cells):
            return None
        return tuple(occupied)

    def _row_geometry(self, shape):
        nz, ny, _ = shape
        chunk = nz if self.slices_per_item is None else min(self.slices_per_item, nz)
        return chunk, (ny, -(-nz // chunk))

    def warp_blend_weighted(self, field1, map1, w1, field2, map2, w2, *, out=None, occupied=None):
        """``w1 * warp(field1, map1) + w2 * warp(field2, map2)`` in one pass, with a
        weight per view-plane column: ``w1``, ``w2`` (ny, nx) float32 (the tube
        deformation's ``(1 - t) |det J|``, :mod:`clfluid.deform.tube`). Constant
        weights ``1 - t`` and ``t`` give :meth:`warp_blend` bit for bit; ``occupied``
        as for :meth:`warp_blend`."""
        shape = _check_volume("field1", field1)
        check_field("field2", field2, shape)
        nz, ny, nx = shape
        for name, a in (("map1", map1), ("map2", map2)):
            check_field(name, a, (ny, nx, 2))
        for name, a in (("w1", w1), ("w2", w2)):
            check_field(name, a, (ny, nx))
        out = self._out(out, shape, {"field1": field1, "field2": field2})
        occupied = self._occupancy(occupied, shape)
        if occupied is not None:
            chunk, gsize = self._row_geometry(shape)
            self.k.warp_blend_weighted_rows(self.rt.queue, gsize, (1, 1), field1.data, map1.data,
                                            occupied[0].data, w1.data, field2.data, map2.data,
                                            occupied[1].data, w2.data, nx, ny, nz, chunk, out.data)
            return out
        if self.vector_width > 1:
            return self._blend_columns(field1, map1, w1, field2, map2, w2, shape, out)
        chunk, gsize, lsize = self._launch_geometry(shape)
        self.k.warp_blend_weighted(self.rt.queue, gsize, lsize, field1.data, map1.data, w1.data,
                                   field2.data, map2.data, w2.data, nx, ny, nz, chunk, out.data)
        return out

    def blend(self, a, b, t, *, out=None):
        """Elementwise ``(1 - t) a + t b``.

        Parameters
        ----------
        a, b : pyopencl.array.Array, same shape (any), float32
        t : float in [0, 1]
            0 gives ``a`` exactly, 1 gives ``b`` exactly.
        out : pyopencl.array.Array, same shape, float32, optional
            Written in place; may be ``a`` or ``b`` (each element is read before it
            is written by the same work-item).

        Returns
        -------
        out : pyopencl.array.Array, same shape as ``a``, float32
        """
        if not isinstance(a, cla.Array):
            raise TypeError(f"a: expected a pyopencl.array.Array, got {type(a).__name__}")
        if a.size > _INT32_MAX:
            raise ValueError(f"a: expected fewer than 2**31 elements, got {a.size}")
        check_field("a", a, a.shape)
        check_field("b", b, a.shape)
        t = check_fraction("t", t)
        if out is None:
            out = cla.empty(self.rt.queue, a.shape, np.float32)
        check_field("out", out, a.shape)
        n = int(a.size)
        if n == 0:
            return out
        self.k.blend(self.rt.queue, (n,), work_group((n,)), a.data, b.data, t, n, out.data)
        return out


def cell_centres(nx, ny):
    """The identity map: cell-centre positions ``(i + 0.5, j + 0.5)``, (ny, nx, 2) float32."""
    x = np.arange(nx, dtype=np.float32) + np.float32(0.5)
    y = np.arange(ny, dtype=np.float32) + np.float32(0.5)
    xx, yy = np.meshgrid(x, y)
    return np.stack([xx, yy], axis=-1)
