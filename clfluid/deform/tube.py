"""The view-plane tube deformation on OpenCL (``kernels/tube.cl``).

The interpolation's default deformation. Where the paper's rigid MLS map bends the
whole view plane around a few handles (and folds the smoke beyond the end of a line),
the tube map is built on the centre curves themselves: every output cell is located by
its nearest foot point on the in-between curve ``r`` (station, side, distance) and
reads the input at the same station of that input's curve, at the same side and at
the distance scaled by the ratio of the two plumes' widths, blending to a plain
translation far from the curve. :mod:`clfluid.reference.tube` states the map in full
and is the NumPy reference of these kernels.

Mass: a backward map ``phi`` that stretches the smoke thins it. Each warped input is
weighted by ``|det J_phi|`` per view-plane column (``map_weights``), so the warp keeps
each input's mass and the blend's total is the blend of the inputs' totals (up to smoke
mapped in from outside the grid, which reads 0). A column where a map's determinant is
<= 0 is a fold. Near the curves the tube rule is one-to-one, but the polyline's vertex
wedges and the blend to the far field can still fold a few columns in a tight bend;
there the map's displacement is smoothed (Jacobi steps on the folded neighbourhood
only, :meth:`TubeDeform.unfold`) until no column folds, and :func:`fold_fraction`
reports the share of smoke-carrying cells in any column still folded.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyopencl as cl
import pyopencl.array as cla

from clfluid.cl import load_kernels
from clfluid.cl.checks import check_distinct, check_field, check_fraction
from clfluid.cl.constants import TUBE_LANES
from clfluid.cl.loader import FLUSH_DENORMALS
from clfluid.deform.mls import MLSMap
from clfluid.deform.warp import SliceWarp, split_groups

#: floats per station in the packed station buffer (kernels/tube.cl TUBE_STRIDE)
STRIDE = 16
#: cells of a row per work-item of tube_map_pair (passed to kernels/tube.cl as -D TUBE_LANES)
LANES = TUBE_LANES
#: a cell carries smoke (for the fold fraction) above this fraction of the frame's maximum
SMOKE_FRACTION = 1e-3
#: every this many stations is a handle of the far field's MLS map (and the last one)
FAR_EVERY = 4
#: the far field's side handles sit this many plume widths off the curve
FAR_OFFSET = 2.0
#: width scales are kept within [1 / MAX_SCALE, MAX_SCALE]
MAX_SCALE = 2.0
#: unfolding smooths a map around cells whose determinant is at most this
UNFOLD_MIN_DET = 0.05
#: unfolding runs in chunks of this many steps, up to UNFOLD_MAX_STEPS
UNFOLD_CHUNK = 8
UNFOLD_MAX_STEPS = 64


def unit_tangents(curve):
    """Unit vertex tangents of stations ``curve`` (m, 2): central differences inside,
    one-sided at the ends; a repeated station keeps its neighbour's tangent."""
    c = np.asarray(curve, np.float64)
    d = np.empty_like(c)
    d[1:-1] = c[2:] - c[:-2]
    d[0], d[-1] = c[1] - c[0], c[-1] - c[-2]
    n = np.hypot(d[:, 0], d[:, 1])
    if n.all():
        return d / n[:, None]
    good = np.flatnonzero(n > 0)
    if good.size == 0:
        raise ValueError("curve: every station coincides; expected a curve of non-zero length")
    t = np.zeros_like(d)
    t[good] = d[good] / n[good, None]
    # repeated stations take the nearest earlier good tangent (the first good one at the start)
    fill = np.maximum.accumulate(np.where(n > 0, np.arange(len(n)), good[0]))
    return t[fill]


def pack_stations(r, p, q, *, scale_p=None, scale_q=None, inner=None, outer=None, tangents=None):
    """One frame's stations as the (m, 16) float32 rows ``kernels/tube.cl`` reads.

    Parameters
    ----------
    r, p, q : (m, 2) arrays, cells: the in-between curve and the two inputs' curves at
        the same stations (m >= 2)
    scale_p, scale_q : (m,) or None: each input's width over the in-between's (1)
    inner, outer : (m,) or None, cells: far-field fall-off (None: no fall-off)
    tangents : three (m, 2) arrays or None: :func:`unit_tangents` of r, p, q, if known
    """
    r, p, q = (np.asarray(a, np.float64) for a in (r, p, q))
    for name, a in (("r", r), ("p", p), ("q", q)):
        if a.ndim != 2 or a.shape[1] != 2 or a.shape[0] < 2:
            raise ValueError(f"{name}: expected (m, 2) stations with m >= 2, got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name}: stations must be finite")
    if not (r.shape == p.shape == q.shape):
        raise ValueError(f"r, p, q: expected the same number of stations, got {r.shape[0]}, {p.shape[0]}, {q.shape[0]}")
    m = r.shape[0]

    def per_station(name, v, default):
        if v is None:
            return np.full(m, default)
        v = np.broadcast_to(np.asarray(v, np.float64), (m,))
        if not np.all(np.isfinite(v)) or np.any(v < 0):
            raise ValueError(f"{name}: expected {m} finite values >= 0")
        return v

    far = inner is None or outer is None
    st = np.empty((m, STRIDE), np.float64)
    st[:, 0:2], st[:, 2:4], st[:, 4:6] = r, p, q
    st[:, 6:8], st[:, 8:10], st[:, 10:12] = tangents or (unit_tangents(r), unit_tangents(p), unit_tangents(q))
    st[:, 12] = per_station("scale_p", scale_p, 1.0)
    st[:, 13] = per_station("scale_q", scale_q, 1.0)
    st[:, 14] = np.inf if far else per_station("inner", inner, 0.0)
    st[:, 15] = np.inf if far else per_station("outer", outer, 0.0)
    return st.astype(np.float32)


def _normal(t):
    return np.stack([-t[:, 1], t[:, 0]], axis=1)


def far_handles(r, p, q, width, scale_p, scale_q, *, every=FAR_EVERY, offset=FAR_OFFSET, tangents=None):
    """The far field's MLS handles ``[H; G1; G2]`` (3n, 2) float32: every ``every``-th
    station of ``r`` and two points ``offset`` widths either side of it, and where the
    tube rule sends them on ``p`` and on ``q`` (their stations, the normals rotated with
    the tangents, the distances scaled). The rigid MLS map of these handles agrees with
    the tube rule near the curve and is smooth everywhere, so the blend from one to the
    other over the fall-off zone does not tear the smoke. ``tangents``: the
    :func:`unit_tangents` of r, p, q, if known."""
    m = len(r)
    sel = np.unique(np.r_[np.arange(0, m, every), m - 1])
    off = (offset * np.maximum(np.asarray(width, np.float64), 1.0))[sel, None]
    tr, tp, tq = tangents or (unit_tangents(r), unit_tangents(p), unit_tangents(q))
    nr, n1, n2 = _normal(tr[sel]), _normal(tp[sel]), _normal(tq[sel])
    s1 = np.broadcast_to(np.asarray(scale_p, np.float64), (m,))[sel, None]
    s2 = np.broadcast_to(np.asarray(scale_q, np.float64), (m,))[sel, None]
    rs, ps, qs = np.asarray(r)[sel], np.asarray(p)[sel], np.asarray(q)[sel]
    h = np.concatenate([rs, rs + off * nr, rs - off * nr])
    g1 = np.concatenate([ps, ps + s1 * off * n1, ps - s1 * off * n1])
    g2 = np.concatenate([qs, qs + s2 * off * n2, qs - s2 * off * n2])
    return np.concatenate([h, g1, g2]).astype(np.float32)


@dataclass
class TubeFrame:
    """One output frame's geometry: the in-between curve ``r`` and the inputs' curves
    ``p``, ``q`` at common stations, the packed ``stations`` (m, 16) and the far
    field's ``handles`` (3n, 2), as :meth:`TubeDeform.frame` takes them."""

    r: np.ndarray
    p: np.ndarray
    q: np.ndarray
    width: np.ndarray
    stations: np.ndarray
    handles: np.ndarray


def _length(curve):
    return float(np.sum(np.linalg.norm(np.diff(curve, axis=0), axis=1)))


def blended_curve(p, q, t, stretch=0.0):
    """The in-between curve ``(1 - t) p + t q`` of two curves at common stations (2D or
    3D), scaled about its first station part of the way (``stretch`` in [0, 1]) to the
    blend of the two curves' lengths (see :func:`frame_geometry`)."""
    p, q = np.asarray(p, np.float64), np.asarray(q, np.float64)
    r = (1.0 - t) * p + t * q
    if stretch > 0:
        lr = _length(r)
        if lr > 0:
            factor = 1.0 + float(stretch) * (((1.0 - t) * _length(p) + t * _length(q)) / lr - 1.0)
            r = r[0] + (r - r[0]) * factor
    return r


def frame_geometry(p, q, w1, w2, t, *, width=True, falloff=(3.0, 6.0), stretch=0.0) -> TubeFrame:
    """The tube deformation of one frame from the two inputs' curves at common stations
    (:func:`clfluid.deform.curves.correspond`) and their widths: the in-between curve
    ``r = (1 - t) p + t q`` and width ``(1 - t) w1 + t w2``; each input's width scale
    ``w / w_r`` (clipped to [1/2, 2]; 1 without ``width``); the fall-off distances
    ``falloff`` x the in-between width (at least one cell).

    ``stretch`` in [0, 1]: the point blend of two curves that head different ways is
    shorter than either; with ``stretch`` 1, ``r`` is scaled about its first station to
    the blend of the two curves' lengths, ``(1 - t) |p| + t |q|`` (0: not at all; in
    between, part of the way). The interpolation stretches as far as a curve has
    reached the grid's edge (:func:`clfluid.deform.curves.leaving_degree`): there the
    inputs' smoke beyond the edge is not seen and the blended curve would stop short."""
    p, q = np.asarray(p, np.float64), np.asarray(q, np.float64)
    t = check_fraction("t", t)
    r = blended_curve(p, q, t, stretch)
    w1, w2 = np.asarray(w1, np.float64), np.asarray(w2, np.float64)
    return geometry_towards(r, (1.0 - t) * w1 + t * w2, p, q, w1, w2, width=width, falloff=falloff)


def geometry_towards(r, wr, p, q, w1, w2, *, width=True, falloff=(3.0, 6.0)) -> TubeFrame:
    """The tube deformation of two inputs' curves ``p``, ``q`` (widths ``w1``, ``w2``) to
    a given in-between curve ``r`` of width ``wr``, all at common stations: the width
    scales and fall-off of :func:`frame_geometry`, which calls it with the blend of
    the two; an in-between of more inputs (:mod:`clfluid.deform.members`) gives the
    blend of all of them."""
    r, p, q = (np.asarray(a, np.float64) for a in (r, p, q))
    w1, w2, wr = (np.asarray(a, np.float64) for a in (w1, w2, wr))
    base = np.maximum(wr, 1.0)
    if width:
        sp = np.clip(np.maximum(w1, 1e-6) / np.maximum(wr, 1e-6), 1.0 / MAX_SCALE, MAX_SCALE)
        sq = np.clip(np.maximum(w2, 1e-6) / np.maximum(wr, 1e-6), 1.0 / MAX_SCALE, MAX_SCALE)
    else:
        sp = sq = np.ones(len(r))
    inner, outer = falloff[0] * base, falloff[1] * base
    tangents = (unit_tangents(r), unit_tangents(p), unit_tangents(q))
    st = pack_stations(r, p, q, scale_p=sp, scale_q=sq, inner=inner, outer=outer, tangents=tangents)
    return TubeFrame(r, p, q, wr, st, far_handles(r, p, q, wr, sp, sq, tangents=tangents))


class MapWeights:
    """``kernels/tube.cl: map_weights`` for any pair of view-plane backward maps (the
    tube's or the paper's MLS maps): per-column blend weights and fold flags, in this
    object's buffers ``w1``, ``w2`` (float32) and ``fold`` (uint8), (ny, nx)."""

    def __init__(self, rt, shape, kernels=None):
        self.rt = rt
        _, ny, nx = (int(s) for s in shape)
        self.nx, self.ny = nx, ny
        self.k = kernels if kernels is not None else load_kernels(rt.context, "tube", options=(FLUSH_DENORMALS,))
        q = rt.queue
        self.w1 = cla.empty(q, (ny, nx), np.float32)
        self.w2 = cla.empty(q, (ny, nx), np.float32)
        self.fold = cla.empty(q, (ny, nx), np.uint8)

    def __call__(self, map1, map2, t, *, conserve_mass=True):
        """``(w1, w2, fold)``: ``w1 = (1 - t) |det J1|``, ``w2 = t |det J2|`` (``1 - t``
        and ``t`` without mass conservation); a column folds where a map of non-zero
        weight has ``det J <= 0``."""
        nx, ny = self.nx, self.ny
        check_field("map1", map1, (ny, nx, 2))
        check_field("map2", map2, (ny, nx, 2))
        t = check_fraction("t", t)
        gsize = (nx, ny)
        self.k.map_weights(self.rt.queue, gsize, split_groups(gsize), nx, ny, map1.data, map2.data, t,
                           1 if conserve_mass else 0, self.w1.data, self.w2.data, self.fold.data)
        return self.w1, self.w2, self.fold


class TubeDeform:
    """Kernels of ``kernels/tube.cl`` and the weighted warp of ``kernels/warp.cl``.

    Parameters
    ----------
    rt : clfluid.cl.runtime.Runtime
    shape : (nz, ny, nx) of the fields
    """

    def __init__(self, rt, shape):
        self.rt = rt
        self.shape = tuple(int(s) for s in shape)
        nz, ny, nx = self.shape
        self.k = load_kernels(rt.context, "tube", options=(FLUSH_DENORMALS,))
        self.warper = SliceWarp(rt)
        self.mls = MLSMap(rt)
        q = rt.queue
        self.map1 = cla.empty(q, (ny, nx, 2), np.float32)
        self.map2 = cla.empty(q, (ny, nx, 2), np.float32)
        self._weights = MapWeights(rt, shape, self.k)
        self._scratch = (cla.empty(q, (ny, nx, 2), np.float32), cla.empty(q, (ny, nx, 2), np.float32))
        self._low = cla.empty(q, (ny, nx), np.uint8)
        self._steps = cla.empty(q, (1,), np.int32)
        # unfold_maps runs as one work-group of the size it was compiled for
        self._unfold_wg = self.k.unfold_maps.get_work_group_info(
            cl.kernel_work_group_info.COMPILE_WORK_GROUP_SIZE, rt.queue.device)[0]
        self._stations = None
        self._pending = None
        self._steps_event = None

    def _upload(self, st):
        """Stations to a reused device buffer without blocking (the previous upload is
        waited for first, so its host array may be dropped)."""
        if self._pending is not None:
            self._pending[0].wait()
        if self._stations is None or self._stations.shape[0] < st.shape[0]:
            self._stations = cla.empty(self.rt.queue, (max(st.shape[0], 64), STRIDE), np.float32)
        ev = cl.enqueue_copy(self.rt.queue, self._stations.data, np.ascontiguousarray(st), is_blocking=False)
        self._pending = (ev, st)
        return self._stations

    def far_maps(self, handles):
        """The far field: the rigid MLS maps of ``handles`` ``[H; G1; G2]`` (3n, 2)
        (:func:`far_handles`) into :attr:`map1`, :attr:`map2`."""
        h = np.asarray(handles, np.float32)
        if h.ndim != 2 or h.shape[1] != 2 or h.shape[0] % 3 or h.shape[0] < 6:
            raise ValueError(f"handles: expected (3n, 2) rows from far_handles with n >= 2, got {h.shape}")
        _, ny, nx = self.shape
        r, a, b = np.split(h, 3)
        return self.mls.evaluate_grid_pair(nx, ny, r, a, b, variant="rigid", out=(self.map1, self.map2))

    def maps(self, stations, handles=None):
        """Both backward maps ``(map1, map2)`` (ny, nx, 2) for packed ``stations``
        (:func:`pack_stations`) over the far field of ``handles`` (None: the maps
        already in :attr:`map1`, :attr:`map2`); the object's buffers."""
        st = np.asarray(stations, np.float32)
        if st.ndim != 2 or st.shape[1] != STRIDE or st.shape[0] < 2:
            raise ValueError(f"stations: expected (m, {STRIDE}) rows from pack_stations with m >= 2, got {st.shape}")
        _, ny, nx = self.shape
        if handles is not None:
            self.far_maps(handles)
        dev = self._upload(st)
        gsize = (-(-nx // LANES), ny)
        self.k.tube_map_pair(self.rt.queue, gsize, split_groups(gsize), nx, ny, dev.data, st.shape[0],
                             self.map1.data, self.map2.data)
        return self.map1, self.map2

    def weights(self, map1, map2, t, *, conserve_mass=True):
        """Per-column blend weights ``(w1, w2)`` and the fold flags (ny, nx) uint8
        (:class:`MapWeights`); the object's buffers."""
        return self._weights(map1, map2, t, conserve_mass=conserve_mass)

    def _unfold(self, t, chunk, max_steps, until_free, min_det):
        """Enqueue ``kernels/tube.cl: unfold_maps`` on both maps in place; the steps it
        takes land in :attr:`_steps`."""
        _, ny, nx = self.shape
        wg = (self._unfold_wg,)
        self.k.unfold_maps(self.rt.queue, wg, wg, nx, ny, self.map1.data, self.map2.data, self._scratch[0].data,
                           self._scratch[1].data, self._low.data, np.float32(t), np.float32(min_det),
                           np.int32(chunk), np.int32(max_steps), np.int32(1 if until_free else 0),
                           self._steps.data)

    def unfold(self, steps=UNFOLD_CHUNK, min_det=UNFOLD_MIN_DET):
        """``steps`` (even) Jacobi steps of unfolding on both maps in place, folded or
        not: each map's displacement is smoothed around its cells of determinant <=
        ``min_det`` only; a map without such cells is unchanged."""
        if steps % 2 or steps < 0:
            raise ValueError(f"steps: expected an even number >= 0, got {steps!r}")
        if steps:
            self._unfold(0.5, steps, steps, False, min_det)
        return self.map1, self.map2

    def _fold_free_weights(self, t, conserve_mass, max_steps):
        """Enqueue the unfolding and the weights; returns ``(w1, w2)`` on the device."""
        t = check_fraction("t", t)
        self._unfold(t, UNFOLD_CHUNK, max_steps, True, UNFOLD_MIN_DET)
        w1, w2, _ = self.weights(self.map1, self.map2, t, conserve_mass=conserve_mass)
        return w1, w2

    def _read_folds(self, blocking):
        """The fold flags (ny, nx) uint8 and the unfolding steps (a 0-d int32 array) into
        new host arrays; returns ``(fold, steps, event)``, both filled once ``event``
        is complete (at once when ``blocking``)."""
        fold = np.empty(self._weights.fold.shape, np.uint8)
        steps = np.empty((), np.int32)
        q = self.rt.queue
        self._steps_event = cl.enqueue_copy(q, steps, self._steps.data, is_blocking=False)
        event = cl.enqueue_copy(q, fold, self._weights.fold.data, is_blocking=blocking)
        return fold, steps, event

    def fold_free_weights(self, t, *, conserve_mass=True, max_steps=UNFOLD_MAX_STEPS):
        """:meth:`weights` of the current maps, unfolding them first where they fold
        (chunks of :data:`UNFOLD_CHUNK` steps while a map of non-zero weight folds, at
        most ``max_steps``; all of it in one launch, ``kernels/tube.cl: unfold_maps``).
        Waits for the maps. Returns ``(w1, w2, fold mask on the host, steps taken)``."""
        w1, w2 = self._fold_free_weights(t, conserve_mass, max_steps)
        fold, steps, _ = self._read_folds(True)
        return w1, w2, fold, int(steps)

    def frame(self, d1, d2, geometry: TubeFrame, t, *, conserve_mass=True, out=None, wait=True, occupied=None):
        """The in-between density ``w1 D1(phi1) + w2 D2(phi2)`` (device, (nz, ny, nx))
        for one frame's ``geometry`` (:func:`frame_geometry` at the same ``t``), its maps
        unfolded where they fold (:meth:`fold_free_weights`).

        The frame's fold flags stay in :attr:`fold_host` (what is left after unfolding)
        and the unfolding steps in :attr:`unfold_steps` (an int; with ``wait=False`` a
        0-d int32 array) until the next call. ``wait=False`` waits for nothing: both are
        read back behind the warp and filled once :attr:`fold_event` is complete.
        ``occupied``: the row occupancy of ``d1`` and ``d2`` (see
        :meth:`clfluid.deform.warp.SliceWarp.warp_blend`), the same result faster on
        large fields."""
        check_field("d1", d1, self.shape)
        check_field("d2", d2, self.shape)
        if out is None:
            out = cla.empty(self.rt.queue, self.shape, np.float32)
        check_field("out", out, self.shape)
        check_distinct({"out": out}, {"d1": d1, "d2": d2})
        map1, map2 = self.maps(geometry.stations, geometry.handles)
        w1, w2 = self._fold_free_weights(t, conserve_mass, UNFOLD_MAX_STEPS)
        self.warper.warp_blend_weighted(d1, map1, w1, d2, map2, w2, out=out, occupied=occupied)
        self.fold_host, steps, self.fold_event = self._read_folds(wait)
        self.unfold_steps = int(steps) if wait else steps
        return out


def fold_fraction(volume, fold_columns, *, smoke_fraction=SMOKE_FRACTION):
    """Share of the smoke-carrying cells of ``volume`` (nz, ny, nx) (above
    ``smoke_fraction`` of its maximum) that lie in a folded view-plane column
    (``fold_columns`` (ny, nx), non-zero = folded). 0 when nothing carries smoke."""
    fold = np.asarray(fold_columns) != 0
    if not fold.any():
        return 0.0
    v = np.asarray(volume)
    peak = float(v.max()) if v.size else 0.0
    if not peak > 0:
        return 0.0
    smoke = np.count_nonzero(v > smoke_fraction * peak, axis=0)
    total = int(smoke.sum())
    return float(smoke[fold].sum()) / total if total else 0.0
