"""The interpolation core: one in-between frame of two density fields (METHOD.md 4).

Given D1 with centre-line control points ``p`` and D2 with ``q`` (same count, matched
by order along the line), and ``t`` in [0, 1]:

1. the intermediate line ``r = (1 - t) p + t q`` (equation 7);
2. two 2D MLS maps over the view plane, evaluated at every cell centre ``v``:
   ``map1 = f_{r -> p}(v)`` and ``map2 = f_{r -> q}(v)``;
3. ``D_c = (1 - t) warp(D1, map1) + t warp(D2, map2)`` (equation 8), each map applied
   unchanged to every depth slice (:class:`clfluid.deform.warp.SliceWarp`).

Why backward maps. The paper deforms D1 so that ``p`` goes to ``r`` (a forward map
``p -> r``). Pushing every voxel forward would scatter values to non-grid positions,
leaving holes where the map stretches and collisions where it compresses. Instead the
handles are swapped: MLS with handles ``r -> p`` tells, for every *output* cell, where
to read in D1, so every output voxel gets exactly one (bilinearly sampled) value and
there are no holes. ``f_{r -> p}`` is not the exact inverse of ``f_{p -> r}`` — MLS maps
do not compose to the identity in general — but it is an approximate inverse that is
exact at the control points: ``f_{r -> p}(r_i) = p_i``, so the voxel on the
intermediate line at ``r_i`` reads D1 exactly on its line at ``p_i``. How close it is,
measured by composing the two maps (a vertical line bent into a curve, n = 32, on a
100 x 100 plane; ``tests/test_interpolate.py``): ``|f_{p->r}(f_{r->p}(v)) - v|`` has a
median of 0.02 cells within 2 cells of the line, 0.07 cells within 10 cells, and at
most 0.9 cells far from it, where the smoke is thin.

Special cases. At ``t = 0``, ``r = p`` exactly (bit for bit), ``map1`` is the MLS map
with identical handles — the identity up to float32 rounding (about 1e-6 cells) — and
``D2`` has weight 0, so the result is D1 up to that rounding; ``t = 1`` likewise gives
D2.
"""

from __future__ import annotations

import numpy as np
import pyopencl.array as cla

from clfluid.deform.mls import MLSMap, check_alpha, check_points2d, check_variant
from clfluid.deform.warp import SliceWarp
from clfluid.cl.checks import check_distinct, check_field, check_fraction


def _check_lines(p, q):
    p = check_points2d("p", p, min_count=2)
    q = check_points2d("q", q, min_count=2)
    if p.shape != q.shape:
        raise ValueError(
            f"q: expected as many control points as p ({p.shape[0]}), got {q.shape[0]}")
    return p, q


def intermediate_line(p, q, t):
    """The intermediate centre line ``r = (1 - t) p + t q`` (equation 7).

    Parameters
    ----------
    p, q : array_like, (n, 2), cells, n >= 2
        Control points ``(x, y)`` on D1's and D2's centre lines, matched by order.
    t : float in [0, 1]

    Returns
    -------
    numpy.ndarray, (n, 2) float32, cells
        Computed in float64 and rounded once, so ``t = 0`` returns ``p`` and ``t = 1``
        returns ``q`` exactly (as float32).
    """
    p, q = _check_lines(p, q)
    t = check_fraction("t", t)
    r = (1.0 - t) * p.astype(np.float64) + t * q.astype(np.float64)
    return r.astype(np.float32)


def frame_handles(p, q, t):
    """One output frame's MLS handles ``[r; p; q]`` as (3n, 2) float32 rows, ``r`` the
    intermediate line at ``t`` (:func:`intermediate_line`), for
    :meth:`Interpolator.frame_device`; stack several frames' with ``numpy.concatenate``
    (frame ``k`` then starts at row ``3 n k``).

    Raises ValueError as :meth:`Interpolator.maps` does (lines that differ in length,
    ``t`` outside [0, 1], ``r`` collapsing to one point).
    """
    r = intermediate_line(p, q, t)
    p, q = _check_lines(p, q)
    if np.all(r == r[0]):
        raise ValueError(
            f"t: the intermediate line r = (1 - t) p + t q collapses to one point at t={t!r}; "
            "expected at least 2 distinct control points")
    return np.concatenate([r, p, q])


class Interpolator:
    """In-between frames of two density fields on one grid (paper section 6).

    Holds the MLS and warp kernels and the two map buffers, so repeated calls (one per
    output frame) allocate only their output.

    Parameters
    ----------
    rt : clfluid.cl.runtime.Runtime
    shape : tuple of 3 int
        ``(nz, ny, nx)`` of the fields, NumPy order; the view plane is ``nx`` x ``ny``.
    variant : {"rigid", "similarity", "affine"}
        MLS variant; rigid (default) is the paper's choice.
    alpha : float > 0
        MLS weight exponent.
    """

    def __init__(self, rt, shape, *, variant="rigid", alpha=1.0):
        shape = tuple(shape) if isinstance(shape, (tuple, list)) else shape
        if (not isinstance(shape, tuple) or len(shape) != 3
                or any(isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 1
                       for s in shape)):
            raise ValueError(f"shape: expected (nz, ny, nx) of 3 positive ints, got {shape!r}")
        self.rt = rt
        self.shape = tuple(int(s) for s in shape)
        self.variant = check_variant(variant)
        self.alpha = check_alpha(alpha)
        self.mls = MLSMap(rt)
        self.warper = SliceWarp(rt)
        _, ny, nx = self.shape
        self.map1 = cla.empty(rt.queue, (ny, nx, 2), np.float32)
        self.map2 = cla.empty(rt.queue, (ny, nx, 2), np.float32)

    intermediate_line = staticmethod(intermediate_line)

    def maps(self, p, q, t):
        """The backward maps of the in-between frame at ``t``.

        Parameters
        ----------
        p, q : array_like, (n, 2), cells
            Control points on D1's and D2's centre lines.
        t : float in [0, 1]

        Returns
        -------
        map1, map2 : pyopencl.array.Array, (ny, nx, 2) float32, cells
            ``map1[j, i] = f_{r -> p}(i + 0.5, j + 0.5)``: where output cell ``(i, j)``
            reads in D1; ``map2`` likewise with ``r -> q`` for D2. These are the
            object's buffers, overwritten by the next call.
        """
        r, p, q = np.split(frame_handles(p, q, t), 3)   # checked: lengths, t, r not one point
        _, ny, nx = self.shape
        # both maps in one pass over the shared handles r (kernels/mls.cl: mls_grid_pair)
        self.mls.evaluate_grid_pair(nx, ny, r, p, q, out=(self.map1, self.map2),
                                    variant=self.variant, alpha=self.alpha)
        return self.map1, self.map2

    def maps_device(self, handles, first, n):
        """:meth:`maps` from handles already on the device (see :func:`frame_handles`).

        Parameters
        ----------
        handles : pyopencl.array.Array, (m, 2) float32, cells
            Rows ``first .. first + 3n``: ``r``, ``p``, ``q`` of one output frame.
        first : int
            Row of that frame's ``r[0]``.
        n : int
            Control points per line.

        Returns
        -------
        map1, map2 : pyopencl.array.Array, (ny, nx, 2) float32, cells
            As :meth:`maps` (the object's buffers).
        """
        _, ny, nx = self.shape
        self.mls.evaluate_grid_pair_device(nx, ny, handles, first, n, out=(self.map1, self.map2),
                                           variant=self.variant, alpha=self.alpha)
        return self.map1, self.map2

    def frame_device(self, d1, d2, handles, first, n, t, *, out=None, occupied=None):
        """:meth:`frame` with the control points of the frame already on the device.

        ``handles[first:first + 3n]`` must be :func:`frame_handles` ``(p, q, t)`` for
        the same ``t``; the result is then :meth:`frame` ``(d1, d2, p, q, t)`` bit for
        bit (one upload of every frame's handles replaces one per frame). ``occupied``:
        the row occupancy of ``d1`` and ``d2``, as :meth:`frame` takes it.
        """
        check_field("d1", d1, self.shape)
        check_field("d2", d2, self.shape)
        if out is not None:
            check_field("out", out, self.shape)
            check_distinct({"out": out}, {"d1": d1, "d2": d2})
        t = check_fraction("t", t)
        map1, map2 = self.maps_device(handles, first, n)
        return self.warper.warp_blend(d1, map1, d2, map2, t, out=out, occupied=occupied)

    def frame(self, d1, d2, p, q, t, *, out=None, occupied=None):
        """The in-between density ``D_c = (1 - t) D1' + t D2'`` (equations 7-8).

        Parameters
        ----------
        d1, d2 : pyopencl.array.Array, (nz, ny, nx) float32
            The two densities (one frame of each sequence; any units).
        p : array_like, (n, 2), cells, n >= 2
            Control points ``(x, y)`` on D1's centre line (cell centres at ``i + 0.5``).
        q : array_like, (n, 2), cells
            Control points on D2's centre line, the same ``n``, matched to ``p`` by order.
        t : float in [0, 1]
            0 gives D1 (up to float rounding of the identity warp), 1 gives D2.
        out : pyopencl.array.Array, (nz, ny, nx) float32, optional
            Written in place; must be neither ``d1`` nor ``d2``.
        occupied : (pyopencl.array.Array, pyopencl.array.Array), optional
            Which rows of ``d1`` and ``d2`` hold smoke, (nz, ny) uint8 each (see
            :meth:`clfluid.deform.warp.SliceWarp.warp_blend`): the same result, faster
            on large fields.

        Returns
        -------
        out : pyopencl.array.Array, (nz, ny, nx) float32
            D1 deformed so its line ``p`` lies on ``r``, D2 so ``q`` lies on ``r``, both
            through backward maps (see the module docstring), blended with weights
            ``1 - t`` and ``t``; the same 2D map for every depth slice.
        """
        check_field("d1", d1, self.shape)
        check_field("d2", d2, self.shape)
        if out is not None:
            check_field("out", out, self.shape)
            check_distinct({"out": out}, {"d1": d1, "d2": d2})
        _check_lines(p, q)
        t = check_fraction("t", t)
        map1, map2 = self.maps(p, q, t)
        return self.warper.warp_blend(d1, map1, d2, map2, t, out=out, occupied=occupied)
