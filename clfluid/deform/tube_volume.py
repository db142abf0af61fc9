"""The tube deformation of a volume (``kernels/tube_volume.cl``; issue #13 part 5).

The view-plane deformation of the paper (``clfluid.deform.warp``) applies one 2D map
to every depth slice, so smoke that moves along the depth axis cannot be followed.
Here both backward maps are 3D: for every output cell centre ``x`` the map of
:func:`clfluid.reference.tube.tube_map` on 3D centre curves (the target ``r`` of the
in-between, the sources ``p`` of input 1 and ``q`` of input 2, sampled at the same
stations), then

    ``out = (1 - t) |J1| D1(phi1) + t |J2| D2(phi2)``

with trilinear samples that read zero outside the grid (the rule of
``kernels/warp.cl``, per corner) and ``|J|`` the determinant of each map's Jacobian
by central differences (one-sided on the grid's faces, as
:func:`clfluid.reference.tube.jacobian_det`): a map that spreads a source over a larger
volume dilutes it by the same factor, so the mass of smoke well inside the grid is
kept. The nearest-foot search is pruned per tile of nodes by a bound that cannot drop
the nearest segment (``kernels/tube_volume.cl`` says why), so at the nodes the maps
match the float64 reference to float rounding.

Lattice. The foot search and the map formula (the whole cost) are evaluated at the
nodes of a lattice of step ``lattice`` cells (cells 0, L, 2L, ... and the last cell of
each axis) and interpolated trilinearly to the cells between; ``lattice=1`` evaluates
every cell (exact). The map is smooth inside the tube and in the far field, so the
interpolation error is second order in the step, but the step is not small against
sharp bends or a narrow fall-off: on the test's short, sharply bent curves at
(33, 17, 65) and (13, 11, 7) with ``inner = 3``, ``outer = 8`` cells, ``lattice=2`` gave
map errors of 0.01-0.16 cells at the 90th percentile and 0.05-0.29 at the 99th (the
largest, up to several cells, on the medial surfaces where the nearest foot jumps
between branches of the curve and the exact map is discontinuous anyway), the nodes
exact, and frames of smooth fields within 0.5-2.6 % (3D relative L1) of the reference;
tests/test_tube_volume.py holds these tolerances.
The default, ``lattice=3``, is what the
paper's grid affords in time with room to spare (``clfluid bench deform --space volume``;
the table is on docs/deformation-3d.md) at an accuracy the smooth plume-scale maps allow: map error 0.04 cells at the 90th and 0.09
at the 99th percentile, the frame within 0.03 % (3D relative L1) of the exact map's;
0.17 cells and 0.1 % at half that grid (tests). For sharp bends or a narrow fall-off
(a few cells), pass ``lattice=1`` or 2. The Jacobian is taken from the interpolated map, so mass
conservation and the fold count refer to the map actually used.

The fold fraction of a frame: among the smoke-carrying cells (output above 1e-3 of
the frame's maximum), the fraction where a map of non-zero weight has ``det J <= 0``.

Identity shortcut: a source curve equal to ``r`` (bit for bit) with no width scale
gives the identity map, which is stored as the cell centres without evaluating the
formula, so ``r = p = q`` returns the inputs' blend bit for bit (and ``t = 0`` costs one
map: ``r = p`` there). A map of zero weight (``t = 0`` or ``t = 1``) is not computed.
"""

from __future__ import annotations

import numpy as np
import pyopencl.array as cla

from clfluid.cl import load_kernels
from clfluid.cl.launch import work_group
from clfluid.cl.loader import FLUSH_DENORMALS
from clfluid.deform.warp import split_groups
from clfluid.cl.checks import check_distinct, check_field, check_fraction

_INT32_MAX = 2**31 - 1
#: tile of the foot-search pruning = work-group of ``tube_foot`` (x, y, z), lattice nodes
TILE = (8, 4, 4)
#: a smoke-carrying cell holds more than this fraction of the frame's maximum
SMOKE_FRACTION = 1e-3
#: candidate segments per barrier step of the foot search (kernels/tube_volume.cl)
UNROLL = 4
#: default cells between map nodes (see the module docstring, "Lattice")
DEFAULT_LATTICE = 3
_SEG, _STA = 8, 24


def check_curve(name, curve, m=None):
    """A finite ``(m, 3)`` array of stations, ``m >= 2`` (or the given ``m``); float64."""
    c = np.asarray(curve, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] != 3:
        raise ValueError(f"{name}: expected an (m, 3) array of (x, y, z) stations, got shape {c.shape}")
    if m is None and c.shape[0] < 2:
        raise ValueError(f"{name}: expected at least 2 stations, got {c.shape[0]}")
    if m is not None and c.shape[0] != m:
        raise ValueError(f"{name}: expected {m} stations (as r), got {c.shape[0]}")
    if not np.all(np.isfinite(c)):
        raise ValueError(f"{name}: expected finite positions, got a NaN or infinity")
    return c


def _per_station(name, value, m, *, positive):
    if value is None:
        return None
    v = np.asarray(value, dtype=np.float64)
    if v.ndim == 0:
        v = np.full(m, float(v))
    if v.shape != (m,):
        raise ValueError(f"{name}: expected a scalar or ({m},) per station, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{name}: expected finite values, got a NaN or infinity")
    if positive and np.any(v <= 0):
        raise ValueError(f"{name}: expected values > 0, got min {v.min()}")
    if not positive and np.any(v < 0):
        raise ValueError(f"{name}: expected values >= 0, got min {v.min()}")
    return v


def unit_tangents(curve):
    """Unit vertex tangents ``(m, 3)`` of ``curve``: central differences inside,
    one-sided at the ends; a station with a zero difference takes the previous
    tangent (the first non-zero one at the start), as the reference defines it."""
    d = np.gradient(curve, axis=0) * 2.0
    d[0], d[-1] = curve[1] - curve[0], curve[-1] - curve[-2]
    n = np.linalg.norm(d, axis=1)
    ok = np.flatnonzero(n > 0)
    if ok.size == 0:
        raise ValueError("curve: every station coincides; expected a curve of non-zero length")
    # index of the last good station at or before each one (the first good one before it)
    src = np.maximum.accumulate(np.where(n > 0, np.arange(len(n)), -1))
    src[src < 0] = ok[0]
    return d[src] / n[src, None]


class VolumeTubeDeform:
    """Volume tube deformation of one grid: maps, warps, blend and fold count.

    Parameters
    ----------
    rt : clfluid.cl.runtime.Runtime
        Context and queue the kernels are built for and launched on.
    shape : (nz, ny, nx)
        Grid of the fields, every extent >= 2 (the Jacobian's differences need two
        cells per axis).

    lattice : int
        Cells between the nodes where the maps are evaluated (the foot search and the
        map formula); the cells between nodes get the maps' trilinear interpolation
        (module docstring: "Lattice"). 1: every cell, exact.

    Attributes
    ----------
    map1, map2 : pyopencl.array.Array, (3, nz, ny, nx), float32
        The last maps computed, structure of arrays: ``map[0]`` the source x,
        ``map[1]`` y, ``map[2]`` z, cell units (:meth:`maps_xyz` for (nz, ny, nx, 3)).
    """

    def __init__(self, rt, shape, *, lattice=DEFAULT_LATTICE):
        try:
            nz, ny, nx = (int(n) for n in shape)
        except (TypeError, ValueError):
            raise ValueError(f"shape: expected (nz, ny, nx), got {shape!r}") from None
        if min(nz, ny, nx) < 2:
            raise ValueError(f"shape: expected every extent >= 2, got {tuple(shape)}")
        if 3 * nz * ny * nx > _INT32_MAX:
            raise ValueError(f"shape: expected fewer than 2**31 / 3 cells, got {nz * ny * nx}")
        if isinstance(lattice, bool) or not isinstance(lattice, (int, np.integer)) or lattice < 1:
            raise ValueError(f"lattice: expected an integer >= 1 (cells between map nodes), got {lattice!r}")
        self.rt = rt
        self.shape = (nz, ny, nx)
        self.lattice = L = int(lattice)
        # nodes: cells 0, L, 2L, ... and the last cell
        self.nodes = tuple(-(-(n - 1) // L) + 1 for n in (nz, ny, nx))
        nnz, nny, nnx = self.nodes
        tx, ty, tz = TILE
        self.k = load_kernels(rt.context, "tube_volume",
                              {"TX": tx, "TY": ty, "TZ": tz, "LATTICE": L, "UNROLL": UNROLL},
                              options=(FLUSH_DENORMALS,))   # see clfluid.cl.loader
        self.tiles = (-(-nnx // tx), -(-nny // ty), -(-nnz // tz))
        q = rt.queue
        self.map1 = cla.empty(q, (3,) + self.shape, np.float32)
        self.map2 = cla.empty(q, (3,) + self.shape, np.float32)
        if L > 1:
            self._node1 = cla.empty(q, (3,) + self.nodes, np.float32)
            self._node2 = cla.empty(q, (3,) + self.nodes, np.float32)
            self._up_a = cla.empty(q, (3 * nnz * nny * nx,), np.float32)
            self._up_b = cla.empty(q, (3 * nnz * ny * nx,), np.float32)
        n_nodes = nnz * nny * nnx
        self._fk = cla.empty(q, (n_nodes,), np.int32)
        self._fu = cla.empty(q, (n_nodes,), np.float32)
        self._fd2 = cla.empty(q, (n_nodes,), np.float32)
        self._fold = cla.empty(q, self.shape, np.uint8)
        n_rows = ny * nz
        self._rmax = cla.empty(q, (n_rows,), np.float32)
        self._smoke = cla.empty(q, (n_rows,), np.int32)
        self._folded = cla.empty(q, (n_rows,), np.int32)
        self._cand = None
        self._ncand = cla.empty(q, (int(np.prod(self.tiles)),), np.int32)

    def maps_xyz(self):
        """The last maps as host ``(nz, ny, nx, 3)`` arrays of (x, y, z) (for tests and
        figures; the device layout is (3, nz, ny, nx), see :attr:`map1`)."""
        return (np.moveaxis(self.map1.get(), 0, -1), np.moveaxis(self.map2.get(), 0, -1))

    # ------------------------------------------------------------------ maps ----
    def maps(self, r, p, q, *, scale_p=None, scale_q=None, inner=None, outer=None,
             rays=False, need=(True, True)):
        """Both backward maps into :attr:`map1`, :attr:`map2`.

        Parameters
        ----------
        r, p, q : array_like, (m, 3), cell units
            Target curve and the source curves of input 1 and 2, ``(x, y, z)`` at the
            same stations, ``m >= 2``; host arrays (a few kB, uploaded per call).
        scale_p, scale_q : scalar or (m,), optional
            Width of each source over the target's per station (> 0; None: 1).
        inner, outer : scalar or (m,), optional, cells
            Far-field fall-off: the tube rule within ``inner`` of ``r``, a translation
            beyond ``outer`` (``0 <= inner <= outer``). Both or neither (None: the tube
            rule everywhere).
        rays : bool
            Continue the end segments of ``r`` as rays (``clfluid.reference.tube``'s
            ``rays``); False (default, as the reference's default): the foot of a point
            beyond an end is the end station.
        need : (bool, bool)
            Which maps are used; an unneeded one is not evaluated (left as the
            identity).

        Returns
        -------
        (map1, map2) : pyopencl.array.Array, (3, nz, ny, nx), float32
            Source x, y, z planes of each map (structure of arrays).
        """
        r = check_curve("r", r)
        m = r.shape[0]
        p = check_curve("p", p, m)
        q = check_curve("q", q, m)
        sp = _per_station("scale_p", scale_p, m, positive=True)
        sq = _per_station("scale_q", scale_q, m, positive=True)
        if (inner is None) != (outer is None):
            raise ValueError(f"inner, outer: expected both or neither, got inner={inner!r}, outer={outer!r}")
        lo = _per_station("inner", inner, m, positive=False)
        hi = _per_station("outer", outer, m, positive=False)
        if lo is not None and np.any(hi < lo):
            raise ValueError(f"outer: expected outer >= inner at every station, got outer - inner min {np.min(hi - lo)}")
        if 3 * m * m > _INT32_MAX // 8:
            raise ValueError(f"r: expected fewer stations, got {m}")
        tr = unit_tangents(r)

        def is_identity(src, scale):
            return np.array_equal(src, r) and (scale is None or np.all(scale == 1.0))

        do1 = bool(need[0]) and not is_identity(p, sp)
        do2 = bool(need[1]) and not is_identity(q, sq)
        seg = np.zeros((m - 1, _SEG), np.float64)
        seg[:, 0:3] = r[:-1]
        e = np.diff(r, axis=0)
        seg[:, 3:6] = e
        ee = np.sum(e * e, axis=1)
        seg[:, 6] = np.where(ee > 0, 1.0 / np.where(ee > 0, ee, 1.0), 0.0)
        sta = np.zeros((m, _STA), np.float64)
        sta[:, 0:3], sta[:, 3:6], sta[:, 6:9] = r, p, q
        sta[:, 9:12] = tr
        sta[:, 12:15] = unit_tangents(p) if do1 else tr
        sta[:, 15:18] = unit_tangents(q) if do2 else tr
        sta[:, 18] = 1.0 if sp is None else sp
        sta[:, 19] = 1.0 if sq is None else sq
        if lo is not None:
            sta[:, 20], sta[:, 21] = lo, hi
        queue = self.rt.queue
        seg_d = cla.to_device(queue, seg.astype(np.float32))
        sta_d = cla.to_device(queue, sta.astype(np.float32))
        n_tiles = int(np.prod(self.tiles))
        stride = m - 1 + UNROLL - 1                   # kernels/tube_volume.cl: CAND_STRIDE
        if self._cand is None or self._cand.size < n_tiles * stride:
            self._cand = cla.empty(queue, (n_tiles * stride,), np.int32)
        nz, ny, nx = self.shape
        nnz, nny, nnx = self.nodes
        L = self.lattice
        ntx, nty, ntz = self.tiles
        self.k.tube_tiles(queue, (n_tiles,), work_group((n_tiles,), cap=64), seg_d.data, m,
                          nx, ny, nz, nnx, nny, nnz, ntx, nty, ntz, int(bool(rays)),
                          self._cand.data, self._ncand.data)
        tx, ty, tz = TILE
        self.k.tube_foot(queue, (ntx * tx, nty * ty, ntz * tz), TILE, seg_d.data,
                         self._cand.data, self._ncand.data, m, nx, ny, nz, nnx, nny, nnz,
                         ntx, nty, int(bool(rays)), self._fk.data, self._fu.data, self._fd2.data)
        n1, n2 = (self.map1, self.map2) if L == 1 else (self._node1, self._node2)
        g = (nnx, nny, nnz)
        self.k.tube_eval(queue, g, split_groups(g), sta_d.data, self._fk.data, self._fu.data,
                         self._fd2.data, nx, ny, nz, nnx, nny, nnz, int(lo is not None),
                         int(do1), int(do2), n1.data, n2.data)
        if L > 1:
            for node, fine, needed in ((n1, self.map1, need[0]), (n2, self.map2, need[1])):
                if needed:
                    self._upsample(node, fine)
        return self.map1, self.map2

    def _upsample(self, node, fine):
        """Trilinear interpolation of a lattice map (3, nnz, nny, nnx) to the cells
        (3, nz, ny, nx): three one-axis passes per component."""
        nz, ny, nx = self.shape
        nnz, nny, nnx = self.nodes
        q = self.rt.queue
        a, b = self._up_a, self._up_b
        for c in range(3):
            g = (nx, nny, nnz)
            self.k.upsample_x(q, g, split_groups(g), node.data, c * nnx * nny * nnz, nnx, nx,
                              nny, nnz, a.data, c * nx * nny * nnz)
            g = (nx, ny, nnz)
            self.k.upsample_y(q, g, split_groups(g), a.data, c * nx * nny * nnz, nny, ny,
                              nx, nnz, b.data, c * nx * ny * nnz)
            g = (nx, ny, nz)
            self.k.upsample_z(q, g, split_groups(g), b.data, c * nx * ny * nnz, nnz, nz,
                              nx, ny, fine.data, c * nx * ny * nz)

    # --------------------------------------------------------- warp and blend ----
    def warp_blend(self, d1, d2, t, *, conserve_mass=True, out=None):
        """``(1 - t) |J1| D1(map1) + t |J2| D2(map2)`` with the maps of the last
        :meth:`maps`, and the fold fraction.

        Parameters
        ----------
        d1, d2 : pyopencl.array.Array, (nz, ny, nx), float32
            The two inputs (density, any units).
        t : float in [0, 1]
            Blend weight; a map of zero weight is not read.
        conserve_mass : bool
            Weight each warped input by ``|det J|`` of its map (default); False: the
            plain blend of the warps.
        out : pyopencl.array.Array, (nz, ny, nx), float32, optional
            Written in place; must not be an input.

        Returns
        -------
        out : pyopencl.array.Array, (nz, ny, nx), float32
        fold_fraction : float
            Among cells with ``out > 1e-3 max(out)``, the fraction where a map of non-zero
            weight has ``det J <= 0`` (0.0 when no cell carries smoke).
        """
        shape = self.shape
        check_field("d1", d1, shape)
        check_field("d2", d2, shape)
        t = check_fraction("t", t)
        if out is None:
            out = cla.empty(self.rt.queue, shape, np.float32)
        check_field("out", out, shape)
        check_distinct({"out": out}, {"d1": d1, "d2": d2})
        nz, ny, nx = shape
        queue = self.rt.queue
        gsize = (nx, ny, nz)
        self.k.tube_warp_blend(queue, gsize, split_groups(gsize), d1.data, self.map1.data,
                               d2.data, self.map2.data, 1.0 - t, t, int(bool(conserve_mass)),
                               nx, ny, nz, out.data, self._fold.data)
        return out, self._fold_fraction(out)

    def _fold_fraction(self, out):
        nz, ny, nx = self.shape
        n_rows = ny * nz
        queue = self.rt.queue
        lws = work_group((n_rows,), cap=64)
        self.k.row_max(queue, (n_rows,), lws, out.data, nx, n_rows, self._rmax.data)
        peak = float(self._rmax.get().max())
        if not peak > 0.0:
            return 0.0
        self.k.fold_rows(queue, (n_rows,), lws, out.data, self._fold.data,
                         np.float32(SMOKE_FRACTION * peak), nx, n_rows,
                         self._smoke.data, self._folded.data)
        smoke = int(self._smoke.get().sum())
        return int(self._folded.get().sum()) / smoke if smoke else 0.0

    # ------------------------------------------------------------------ frame ----
    def frame(self, d1, d2, r, p, q, t, *, scale_p=None, scale_q=None, inner=None,
              outer=None, rays=False, conserve_mass=True, out=None):
        """One in-between frame: :meth:`maps` then :meth:`warp_blend`.

        Parameters
        ----------
        d1, d2 : pyopencl.array.Array, (nz, ny, nx), float32
            The inputs at this output frame.
        r, p, q : array_like, (m, 3), cell units
            The in-between's centre curve and the inputs' (same stations).
        t : float in [0, 1]
            Blend weight of input 2.
        scale_p, scale_q, inner, outer, rays :
            As in :meth:`maps`.
        conserve_mass : bool
            ``|det J|`` weighting (default True).
        out : pyopencl.array.Array, (nz, ny, nx), float32, optional

        Returns
        -------
        out : pyopencl.array.Array, (nz, ny, nx), float32
        fold_fraction : float
        """
        check_field("d1", d1, self.shape)
        check_field("d2", d2, self.shape)
        t = check_fraction("t", t)
        self.maps(r, p, q, scale_p=scale_p, scale_q=scale_q, inner=inner, outer=outer,
                  rays=rays, need=(t != 1.0, t != 0.0))
        return self.warp_blend(d1, d2, t, conserve_mass=conserve_mass, out=out)


def cell_centres_3d(shape):
    """The identity volume map: cell centres ``(x, y, z)``, ``(nz, ny, nx, 3)`` float32."""
    nz, ny, nx = shape
    z, y, x = np.meshgrid(np.arange(nz) + 0.5, np.arange(ny) + 0.5, np.arange(nx) + 0.5, indexing="ij")
    return np.stack([x, y, z], axis=-1).astype(np.float32)
