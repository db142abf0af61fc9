"""Diagnostics of the MAC velocity: the speed probe (paper 6.2) and cell-centred velocity."""

from __future__ import annotations

import numpy as np
import pyopencl.array as cla

from clfluid.cl import load_kernels
from clfluid.cl.launch import work_group
from clfluid.sim.grid import Grid, ndrange
from clfluid.cl.checks import check_field


class Diagnostics:
    """Kernels of ``kernels/diagnostics.cl`` for one grid."""

    def __init__(self, rt, grid: Grid):
        self.rt = rt
        self.grid = grid
        self.k = load_kernels(rt.context, "diagnostics")

    def _check_velocity(self, u, v, w):
        g = self.grid
        check_field("u", u, g.u_shape)
        check_field("v", v, g.v_shape)
        check_field("w", w, g.w_shape)

    def probe_speed(self, u, v, w, cell, record, slot):
        """Write the speed |u| (m/s) at ``cell`` = (i, j, k) into ``record[slot]`` on the device.

        Parameters
        ----------
        u, v, w : pyopencl.array.Array, MAC shapes, float32, m/s
        cell : 3 ints, cell index (x, y, z)
        record : pyopencl.array.Array, float32, 1D
        slot : int, index into ``record``
        """
        g = self.grid
        i, j, k = (int(c) for c in cell)
        if not (0 <= i < g.nx and 0 <= j < g.ny and 0 <= k < g.nz):
            raise ValueError(f"probe cell: expected an index inside {g.resolution}, got {cell}")
        if not 0 <= slot < record.size:
            raise ValueError(f"probe slot: expected 0 <= slot < {record.size}, got {slot}")
        self._check_velocity(u, v, w)
        self.k.probe_speed(self.rt.queue, (1,), None, u.data, v.data, w.data,
                           g.nx, g.ny, g.nz, i, j, k, record.data, int(slot))
        return record

    def cell_centred_velocity(self, u, v, w, *, out=None):
        """Cell-centred ``(vx, vy, vz)``, each (nz, ny, nx) float32 in m/s."""
        g = self.grid
        self._check_velocity(u, v, w)
        if out is None:
            out = tuple(cla.empty(self.rt.queue, g.shape, np.float32) for _ in range(3))
        for name, o in zip(("vx", "vy", "vz"), out):
            check_field(f"out {name}", o, g.shape)
        self.k.cell_centred_velocity(self.rt.queue, ndrange(g.shape), work_group(ndrange(g.shape)), u.data, v.data, w.data,
                                     g.nx, g.ny, g.nz, out[0].data, out[1].data, out[2].data)
        return out
