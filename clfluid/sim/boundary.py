"""Velocity boundary conditions on the fixed faces of the MAC grid (``kernels/boundary.cl``).

A face is *fixed* when it lies on a domain face of kind ``"wall"`` or when one of the
cells it separates is solid (``flags == 1``). Fixed faces carry a prescribed normal
velocity: 0 (no flow through walls and obstacles), or, on the ``xlo`` wall, an inflow
speed (the wind blowing in from the left: a wall with a prescribed normal velocity).
Tangential velocities are left alone (free slip). Faces on ``"open"`` domain faces are
free: the pressure projection updates them.

This module also holds the argument checks shared by the force and source wrappers.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import pyopencl.array as cla

from clfluid.cl import load_kernels
from clfluid.sim.grid import Boundaries, Grid

logger = logging.getLogger(__name__)


def check_field(name, arr, shape, dtype=np.float32):
    """Raise unless ``arr`` is a C-contiguous ``pyopencl.array.Array`` of ``shape``/``dtype``."""
    if not isinstance(arr, cla.Array):
        raise TypeError(f"{name}: expected a pyopencl.array.Array, got {type(arr).__name__}")
    if tuple(arr.shape) != tuple(shape) or arr.dtype != np.dtype(dtype):
        raise ValueError(
            f"{name}: expected {np.dtype(dtype)} array of shape {tuple(shape)}, "
            f"got {arr.dtype} {tuple(arr.shape)}"
        )
    if not arr.flags.c_contiguous:
        raise ValueError(f"{name}: expected a C-contiguous array, got strides {arr.strides}")


def check_scalar(name, value, *, min_value=None):
    """Return ``value`` as a finite float (``>= min_value`` if given), else raise."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise TypeError(f"{name}: expected a real number, got {value!r}") from None
    if not math.isfinite(x):
        raise ValueError(f"{name}: expected a finite number, got {value!r}")
    if min_value is not None and x < min_value:
        raise ValueError(f"{name}: expected >= {min_value}, got {value!r}")
    return x


def device_flags(rt, grid: Grid, flags):
    """Cell flags on the device: uint8 ``grid.shape``, 0 fluid / 1 solid.

    ``flags`` may be ``None`` (all fluid), a NumPy array or a ``pyopencl.array.Array``.
    """
    if flags is None:
        return cla.zeros(rt.queue, grid.shape, np.uint8)
    if isinstance(flags, cla.Array):
        check_field("flags", flags, grid.shape, np.uint8)
        return flags
    host = np.asarray(flags)
    if host.shape != grid.shape or host.dtype != np.uint8:
        raise ValueError(
            f"flags: expected uint8 array of shape {grid.shape}, got {host.dtype} {host.shape}"
        )
    if host.size and host.max() > 1:
        raise ValueError(f"flags: expected values 0 (fluid) or 1 (solid), got max {int(host.max())}")
    return cla.to_device(rt.queue, np.ascontiguousarray(host))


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
        self.flags = device_flags(rt, grid, flags)
        self.k = load_kernels(rt.context, "boundary", boundaries.defines())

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
        self.k.enforce_fixed_faces(self.rt.queue, self._range(), None, u.data, v.data, w.data,
                                   self.flags.data, g.nx, g.ny, g.nz, inflow_u)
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
        self.k.fixed_face_masks(q, self._range(), None, *(m.data for m in masks),
                                self.flags.data, g.nx, g.ny, g.nz)
        return tuple(m.get().astype(bool) for m in masks)
