"""Advection of scalars and of the MAC velocity: semi-Lagrangian or MacCormack.

Both schemes back-trace every sample with RK2 (midpoint) through the velocity
interpolated trilinearly from the MAC components, then sample the advected field
trilinearly at the departure point. With ``velocity_trace="cells"`` (semi-Lagrangian)
only the cells trace their midpoint, and a velocity face takes the mean of its two
cells' midpoint velocities (:class:`Advector`). A departure point outside the domain reads the
nearest sample of the field's lattice (clamp-to-edge per axis), so a constant field
stays exactly constant. MacCormack (Selle et al. 2008) adds a backward step with
``-dt`` and corrects by half the round-trip error, then clamps the result into the
[min, max] of the 8 samples the forward interpolation read, so it never creates new
extrema. Kernels: ``kernels/advect.cl``; reference: :mod:`clfluid.reference.advect`.
"""

from __future__ import annotations

import logging

import numpy as np

from clfluid.cl.loader import load_kernels
from clfluid.cl.launch import VECTOR_WIDTHS, device_vector_width, work_group
from clfluid.sim.grid import Boundaries, Grid, ndrange
from clfluid.cl.checks import check_distinct, check_field, check_scalar, device_flags

logger = logging.getLogger(__name__)

SCHEMES = ("semi-lagrangian", "maccormack")
#: how the velocity faces get their RK2 midpoint velocity (see :class:`Advector`)
VELOCITY_TRACES = ("faces", "cells")

class Advector:
    """Advects cell-centred scalars and the MAC velocity on one grid.

    Parameters
    ----------
    rt : clfluid.cl.Runtime
        OpenCL context and queue.
    grid : Grid
        Cell counts ``(nx, ny, nz)`` and cell size ``h`` (metres).
    boundaries : Boundaries
        Domain face kinds (passed to the kernels as ``BC_*`` defines; advection itself
        treats every face alike: clamp-to-edge sampling).
    scheme : {"semi-lagrangian", "maccormack"}
        Semi-Lagrangian with an RK2 back-trace, or MacCormack on top of it.
    flags : numpy.ndarray or pyopencl.array.Array, optional
        uint8, shape ``(nz, ny, nx)``; cells with ``CELL_SOLID`` (1) are set to 0 in
        every advected scalar. A device array is kept by reference (updating it in place
        moves the obstacle); a NumPy array is copied to the device once. Velocities are
        not masked: the boundary kernels set the faces of solid cells.
    vector_width : int, optional
        Samples per work-item (1, 2, 4 or 8); None chooses :func:`device_vector_width` of
        the device. The results do not depend on it.
    velocity_trace : {"faces", "cells"}
        ``"faces"``: every velocity face traces its own RK2 midpoint (the velocity
        interpolated at it: 24 gathered reads). ``"cells"`` (semi-Lagrangian only): the
        cells trace theirs, ``M_c = U(x_c - dt/2 U(x_c))``, and a face takes the mean of
        ``M`` over its two cells (the one inside on a domain face) as its midpoint
        velocity: second order still, a sixth of the reads. The scalars' trace is the
        same in both. :meth:`advect_fields` shares ``M`` with the scalars' launch.
    """

    def __init__(self, rt, grid: Grid, boundaries: Boundaries, *, scheme="semi-lagrangian",
                 flags=None, vector_width=None, velocity_trace="faces"):
        import pyopencl.array as cla

        if scheme not in SCHEMES:
            raise ValueError(f"scheme: expected one of {SCHEMES}, got {scheme!r}")
        if velocity_trace not in VELOCITY_TRACES:
            raise ValueError(
                f"velocity_trace: expected one of {VELOCITY_TRACES}, got {velocity_trace!r}")
        if velocity_trace == "cells" and scheme != "semi-lagrangian":
            raise ValueError(
                "velocity_trace: 'cells' needs scheme 'semi-lagrangian', "
                f"got scheme {scheme!r} (MacCormack traces every face both ways)")
        if not isinstance(grid, Grid):
            raise TypeError(f"grid: expected a clfluid.sim.grid.Grid, got {type(grid).__name__}")
        if not isinstance(boundaries, Boundaries):
            raise TypeError(
                "boundaries: expected a clfluid.sim.grid.Boundaries, "
                f"got {type(boundaries).__name__}"
            )
        self.rt = rt
        self.grid = grid
        self.boundaries = boundaries
        self.scheme = scheme
        self.velocity_trace = velocity_trace
        q = rt.queue
        self.flags = device_flags(q, grid.shape, flags)
        # with no flags the kernels get a placeholder argument that they never read
        self._flags_buf = cla.zeros(q, 1, np.uint8) if flags is None else self.flags
        mc = scheme == "maccormack"
        vw = device_vector_width(rt.device) if vector_width is None else vector_width
        if vw not in VECTOR_WIDTHS:
            raise ValueError(f"vector_width: expected one of {VECTOR_WIDTHS}, got {vector_width!r}")
        self.vector_width = vw
        defines = dict(boundaries.defines(), USE_FLAGS=int(flags is not None),
                       MACCORMACK_BOUNDS=int(mc), VW=vw)
        self._k = load_kernels(rt.context, "advect", defines)
        self._dims = (grid.nx, grid.ny, grid.nz)
        # MacCormack scratch, allocated once: per field (fwd, lo, hi), its forward SL
        # result and the bounds of the samples that step read. Under SL the kernels'
        # lo/hi arguments are never written and get a 1-element placeholder.
        dummy = cla.empty(q, 1, np.float32)
        self._s1, self._s2, self._su, self._sv, self._sw = (
            tuple(cla.empty(q, shape, np.float32) for _ in range(3)) if mc else (dummy,) * 3
            for shape in (grid.shape, grid.shape, grid.u_shape, grid.v_shape, grid.w_shape)
        )
        # velocity_trace "cells": the cells' midpoint velocity M, one array per component
        self._mid = (tuple(cla.empty(q, grid.shape, np.float32) for _ in range(3))
                     if velocity_trace == "cells" else None)
        logger.debug("Advector %s (%s trace) on %s, flags=%s", scheme, velocity_trace,
                     grid.resolution, flags is not None)

    def _range(self, shape):
        """Global size of a launch over an array of ``shape``: x in vectors of
        ``vector_width`` samples, then y and z."""
        r = tuple(ndrange(shape))
        return (-(-r[0] // self.vector_width),) + r[1:]

    def _local(self, shape):
        """Local size: :func:`clfluid.cl.launch.work_group` of the launch (whole rows,
        several per group; PoCL's own choice puts 1 along x for some extents)."""
        return work_group(self._range(shape))

    def _check_velocity(self, u, v, w):
        g = self.grid
        check_field("u", u, g.u_shape)
        check_field("v", v, g.v_shape)
        check_field("w", w, g.w_shape)

    def _vel_args(self, u, v, w):
        return (u.data, v.data, w.data, *self._dims)

    def _out(self, out, shape):
        import pyopencl.array as cla

        return cla.empty(self.rt.queue, shape, np.float32) if out is None else out

    def advect_scalar(self, q, u, v, w, dt, *, out=None):
        """Advect one cell-centred scalar (density or temperature).

        Parameters
        ----------
        q : pyopencl.array.Array
            float32, shape ``(nz, ny, nx)``, any units.
        u, v, w : pyopencl.array.Array
            float32 MAC velocity in m/s, shapes ``(nz, ny, nx+1)``, ``(nz, ny+1, nx)``,
            ``(nz+1, ny, nx)``.
        dt : float
            Time step in seconds.
        out : pyopencl.array.Array, optional
            float32, shape ``(nz, ny, nx)``, distinct from every input; allocated when
            None.

        Returns
        -------
        out : pyopencl.array.Array
            The advected scalar (0 in solid cells when flags were given).
        """
        g = self.grid
        check_field("q", q, g.shape)
        self._check_velocity(u, v, w)
        check_scalar("dt", dt)
        out = self._out(out, g.shape)
        check_field("out", out, g.shape)
        check_distinct({"out": out}, {"q": q, "u": u, "v": v, "w": w})
        queue, rng, loc = self.rt.queue, self._range(g.shape), self._local(g.shape)
        dt_h = float(dt) / g.h
        vel = self._vel_args(u, v, w)
        fl = self._flags_buf.data
        fwd, lo, hi = self._s1
        if self.scheme == "semi-lagrangian":
            self._k.advect_scalar(queue, rng, loc, q.data, *vel, out.data, lo.data, hi.data,
                                  fl, dt_h)
        else:
            self._k.advect_scalar(queue, rng, loc, q.data, *vel, fwd.data, lo.data, hi.data,
                                  fl, dt_h)
            self._k.maccormack_scalar(queue, rng, loc, q.data, fwd.data, lo.data, hi.data,
                                      *vel, out.data, fl, dt_h)
        return out

    def advect_scalars(self, q1, q2, u, v, w, dt, *, out1=None, out2=None):
        """Advect two cell-centred scalars (density and temperature) along one shared
        back-trace; same result as two :meth:`advect_scalar` calls, about half the cost.

        Parameters
        ----------
        q1, q2 : pyopencl.array.Array
            float32, shape ``(nz, ny, nx)``.
        u, v, w : pyopencl.array.Array
            float32 MAC velocity in m/s (see :meth:`advect_scalar`).
        dt : float
            Time step in seconds.
        out1, out2 : pyopencl.array.Array, optional
            float32, shape ``(nz, ny, nx)``, distinct from every input and each other.

        Returns
        -------
        (out1, out2) : tuple of pyopencl.array.Array
        """
        g = self.grid
        check_field("q1", q1, g.shape)
        check_field("q2", q2, g.shape)
        self._check_velocity(u, v, w)
        check_scalar("dt", dt)
        out1 = self._out(out1, g.shape)
        out2 = self._out(out2, g.shape)
        check_field("out1", out1, g.shape)
        check_field("out2", out2, g.shape)
        check_distinct({"out1": out1, "out2": out2}, {"q1": q1, "q2": q2, "u": u, "v": v, "w": w})
        queue, rng, loc = self.rt.queue, self._range(g.shape), self._local(g.shape)
        dt_h = float(dt) / g.h
        vel = self._vel_args(u, v, w)
        fl = self._flags_buf.data
        (f1, lo1, hi1), (f2, lo2, hi2) = self._s1, self._s2
        if self.scheme == "semi-lagrangian":
            f1, f2 = out1, out2
        self._k.advect_scalars2(queue, rng, loc, q1.data, q2.data, *vel,
                                f1.data, lo1.data, hi1.data, f2.data, lo2.data, hi2.data,
                                fl, dt_h)
        if self.scheme == "maccormack":
            self._k.maccormack_scalars2(queue, rng, loc,
                                        q1.data, f1.data, lo1.data, hi1.data,
                                        q2.data, f2.data, lo2.data, hi2.data,
                                        *vel, out1.data, out2.data, fl, dt_h)
        return out1, out2

    def advect_velocity(self, u, v, w, dt, *, out_u=None, out_v=None, out_w=None):
        """Self-advection of the MAC velocity, each component at its own faces.

        Parameters
        ----------
        u, v, w : pyopencl.array.Array
            float32 MAC velocity in m/s, shapes ``(nz, ny, nx+1)``, ``(nz, ny+1, nx)``,
            ``(nz+1, ny, nx)``; only read.
        dt : float
            Time step in seconds.
        out_u, out_v, out_w : pyopencl.array.Array, optional
            float32, the shapes of u, v, w, distinct from the inputs.

        Returns
        -------
        (out_u, out_v, out_w) : tuple of pyopencl.array.Array
            The advected components (fixed faces are not treated specially: apply the
            boundary conditions afterwards).
        """
        g = self.grid
        self._check_velocity(u, v, w)
        check_scalar("dt", dt)
        out_u = self._out(out_u, g.u_shape)
        out_v = self._out(out_v, g.v_shape)
        out_w = self._out(out_w, g.w_shape)
        check_field("out_u", out_u, g.u_shape)
        check_field("out_v", out_v, g.v_shape)
        check_field("out_w", out_w, g.w_shape)
        check_distinct({"out_u": out_u, "out_v": out_v, "out_w": out_w}, {"u": u, "v": v, "w": w})
        queue, dt_h = self.rt.queue, float(dt) / g.h
        vel = self._vel_args(u, v, w)
        k = self._k
        if self.velocity_trace == "cells":
            mid = tuple(m.data for m in self._mid)
            k.midpoint_velocity(queue, self._range(g.shape), self._local(g.shape), *vel, *mid,
                                dt_h)
            self._advect_faces_cells(vel, mid, dt_h, out_u, out_v, out_w)
            return out_u, out_v, out_w
        comps = (
            (k.advect_u, k.maccormack_u, g.u_shape, out_u, self._su),
            (k.advect_v, k.maccormack_v, g.v_shape, out_v, self._sv),
            (k.advect_w, k.maccormack_w, g.w_shape, out_w, self._sw),
        )
        for sl, mc, shape, out, (fwd, lo, hi) in comps:
            rng, loc = self._range(shape), self._local(shape)
            if self.scheme == "semi-lagrangian":
                sl(queue, rng, loc, *vel, out.data, lo.data, hi.data, dt_h)
            else:
                sl(queue, rng, loc, *vel, fwd.data, lo.data, hi.data, dt_h)
                mc(queue, rng, loc, *vel, fwd.data, lo.data, hi.data, out.data, dt_h)
        return out_u, out_v, out_w

    def _advect_faces_cells(self, vel, mid, dt_h, out_u, out_v, out_w):
        g, k, queue = self.grid, self._k, self.rt.queue
        for kern, shape, out in ((k.advect_u_cells, g.u_shape, out_u),
                                 (k.advect_v_cells, g.v_shape, out_v),
                                 (k.advect_w_cells, g.w_shape, out_w)):
            kern(queue, self._range(shape), self._local(shape), *vel, *mid, out.data, dt_h)

    def advect_fields(self, q1, q2, u, v, w, dt, *, out1, out2, out_u, out_v, out_w):
        """One advection of a simulation step: the two scalars (:meth:`advect_scalars`)
        and the velocity (:meth:`advect_velocity`), all by the old ``u, v, w``. With
        ``velocity_trace="cells"`` the scalars' launch also stores the cells' midpoint
        velocity, which the faces then use (4 launches, 1 velocity trace); the results
        equal the two calls'. Arguments as there; every output is required.

        Returns
        -------
        (out1, out2, out_u, out_v, out_w) : tuple of pyopencl.array.Array
        """
        if self.velocity_trace == "faces":
            self.advect_velocity(u, v, w, dt, out_u=out_u, out_v=out_v, out_w=out_w)
            self.advect_scalars(q1, q2, u, v, w, dt, out1=out1, out2=out2)
            return out1, out2, out_u, out_v, out_w
        g = self.grid
        for name, a, shape in (("q1", q1, g.shape), ("q2", q2, g.shape),
                               ("out1", out1, g.shape), ("out2", out2, g.shape),
                               ("out_u", out_u, g.u_shape), ("out_v", out_v, g.v_shape),
                               ("out_w", out_w, g.w_shape)):
            check_field(name, a, shape)
        self._check_velocity(u, v, w)
        check_scalar("dt", dt)
        check_distinct({"out1": out1, "out2": out2, "out_u": out_u, "out_v": out_v,
                        "out_w": out_w}, {"q1": q1, "q2": q2, "u": u, "v": v, "w": w})
        queue, dt_h = self.rt.queue, float(dt) / g.h
        vel = self._vel_args(u, v, w)
        mid = tuple(m.data for m in self._mid)
        self._k.advect_scalars2_mid(queue, self._range(g.shape), self._local(g.shape),
                                    q1.data, q2.data, *vel, out1.data, out2.data, *mid,
                                    self._flags_buf.data, dt_h)
        self._advect_faces_cells(vel, mid, dt_h, out_u, out_v, out_w)
        return out1, out2, out_u, out_v, out_w
