"""Velocity boundary conditions on the fixed faces of the MAC grid (``kernels/boundary.cl``).

A face is *fixed* when it lies on a domain face of kind ``"wall"`` or when one of the
cells it separates is solid (``flags == 1``). Fixed faces carry a prescribed normal
velocity: 0 (no flow through walls and obstacles), or, on the ``xlo`` wall, an inflow
speed (the wind blowing in from the left: a wall with a prescribed normal velocity).
Tangential velocities are left alone (free slip). Faces on ``"open"`` domain faces are
free: the pressure projection updates them.
"""

from __future__ import annotations

import logging

import numpy as np
import pyopencl.array as cla

from clfluid.cl import load_kernels
from clfluid.cl.launch import work_group
from clfluid.sim.grid import Boundaries, Grid
from clfluid.cl.checks import check_field, check_scalar, device_flags

logger = logging.getLogger(__name__)


def device_flags_or_zeros(rt, grid: Grid, flags):
    """Cell flags on the device; ``None`` becomes an all-fluid array."""
    dev = device_flags(rt.queue, grid.shape, flags)
    return cla.zeros(rt.queue, grid.shape, np.uint8) if dev is None else dev


class BoundaryConditions:
    """The fixed-face velocity conditions of one grid, boundary kinds and obstacles.

    Parameters
    ----------
    rt : clfluid.cl.Runtime
    grid : Grid
    boundaries : Boundaries
        Kind of each domain face; built into the kernels as ``BC_*`` defines.
    flags : array_like or pyopencl.array.Array, optional
        uint8 ``(nz, ny, nx)``, 0 fluid / 1 solid; ``None``: no obstacles.
    """

    def __init__(self, rt, grid: Grid, boundaries: Boundaries, flags=None):
        self.rt = rt
        self.grid = grid
        self.boundaries = boundaries
        self.flags = device_flags_or_zeros(rt, grid, flags)
        self.k = load_kernels(rt.context, "boundary", boundaries.defines())
        self._list_fixed_faces()

    def _list_fixed_faces(self):
        """The fixed faces, listed once (the flags do not change): their indices in the
        u, then v, then w arrays, and which u-faces are the inflow (the xlo face of a
        fluid cell)."""
        mu, mv, mw = self.fixed_face_masks()
        iu, iv, iw = (np.flatnonzero(m).astype(np.int32) for m in (mu, mv, mw))
        g = self.grid
        fluid0 = self.flags.get()[:, :, 0] == 0  # (nz, ny): cell 0 of each row is fluid
        k, rest = np.divmod(iu, (g.nx + 1) * g.ny)
        j, i = np.divmod(rest, g.nx + 1)
        inflow = ((i == 0) & fluid0[k, j]).astype(np.uint8)
        q = self.rt.queue
        self._n = (len(iu), len(iv), len(iu) + len(iv) + len(iw))
        faces = np.concatenate([iu, iv, iw]) if self._n[2] else np.zeros(1, np.int32)
        self._faces = cla.to_device(q, faces)
        self._inflow = cla.to_device(q, inflow if len(iu) else np.zeros(1, np.uint8))

    def _range(self):
        g = self.grid
        return (g.nx + 1, g.ny + 1, g.nz + 1)

    def apply(self, u, v, w, *, inflow_u=0.0):
        """Set the normal velocity of every fixed face, in place.

        Parameters
        ----------
        u, v, w : pyopencl.array.Array
            float32 face velocities in m/s, shapes ``grid.u_shape``, ``grid.v_shape``,
            ``grid.w_shape``.
        inflow_u : float, optional
            Normal velocity (m/s, +x into the domain) given to the ``xlo`` faces of fluid
            cells; needs ``boundaries.xlo == "wall"`` when nonzero. Every other fixed face
            gets 0.

        Returns
        -------
        (u, v, w)
        """
        g = self.grid
        check_field("u", u, g.u_shape)
        check_field("v", v, g.v_shape)
        check_field("w", w, g.w_shape)
        inflow_u = check_scalar("inflow_u", inflow_u)
        if inflow_u != 0.0 and self.boundaries.is_open("xlo"):
            raise ValueError("inflow_u: the inflow face xlo must be of kind 'wall', got 'open'")
        nu, nv, n_all = self._n
        if n_all:
            nd = (-(-n_all // 256) * 256,)
            self.k.enforce_listed_faces(self.rt.queue, nd, (256,), u.data, v.data, w.data, self._faces.data,
                                        self._inflow.data, nu, nv, n_all, inflow_u)
        return u, v, w

    def fixed_face_masks(self):
        """Which faces are fixed, as computed by the kernels' own predicates.

        Returns
        -------
        (mu, mv, mw) : tuple of numpy.ndarray
            bool arrays of shapes ``grid.u_shape``, ``grid.v_shape``, ``grid.w_shape``;
            True on fixed faces (wall domain faces and faces touching a solid cell).
        """
        g = self.grid
        q = self.rt.queue
        masks = [cla.empty(q, s, np.uint8) for s in (g.u_shape, g.v_shape, g.w_shape)]
        self.k.fixed_face_masks(q, self._range(), work_group(self._range()), *(m.data for m in masks),
                                self.flags.data, g.nx, g.ny, g.nz)
        return tuple(m.get().astype(bool) for m in masks)
