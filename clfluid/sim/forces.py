"""External forces on the MAC velocity (``kernels/forces.cl``).

Buoyancy and vorticity confinement follow Fedkiw, Stam, Jensen, "Visual Simulation of
Smoke" (SIGGRAPH 2001); the wind is a horizontal acceleration (along +x unless a
direction ``(dx, dz)`` tilts it towards the depth axis) whose strength the caller
schedules. Every operation adds ``dt * acceleration`` in place, and only to
interior faces between two fluid cells: fixed faces (wall domain faces, faces touching
a solid cell) and faces on open domain faces are left to
:class:`clfluid.sim.boundary.BoundaryConditions` and the projection.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import pyopencl.array as cla

from clfluid.cl import load_kernels
from clfluid.cl.launch import device_vector_width, work_group
from clfluid.sim.boundary import device_flags_or_zeros
from clfluid.cl.checks import check_field, check_scalar
from clfluid.sim.grid import Boundaries, Grid

logger = logging.getLogger(__name__)


class Forces:
    """Force kernels of one grid, with the scratch buffer of vorticity confinement.

    Parameters
    ----------
    rt : clfluid.cl.Runtime
    grid : Grid
    boundaries : Boundaries
        Kind of each domain face (built in as ``BC_*`` defines; the forces never touch
        domain-boundary faces of either kind).
    flags : array_like or pyopencl.array.Array, optional
        uint8 ``(nz, ny, nx)``, 0 fluid / 1 solid; faces touching a solid cell are not
        forced. ``None``: no obstacles.
    """

    def __init__(self, rt, grid: Grid, boundaries: Boundaries, flags=None):
        self.rt = rt
        self.grid = grid
        self.boundaries = boundaries
        self.flags = device_flags_or_zeros(rt, grid, flags)
        # cells per work-item of the row kernels (kernels/forces.cl, common.h)
        self._vw = device_vector_width(rt.device)
        self.k = load_kernels(rt.context, "forces", dict(boundaries.defines(), VW=self._vw))
        self._scratch = None  # vorticity confinement: omega x, y, z and |omega|

    def _row_nd(self):
        """NDRange of the row kernels: VW cells of a row per work-item."""
        g = self.grid
        return (-(-g.nx // self._vw), g.ny, g.nz)

    def _check_velocity(self, u, v, w):
        g = self.grid
        check_field("u", u, g.u_shape)
        check_field("v", v, g.v_shape)
        check_field("w", w, g.w_shape)

    def buoyancy(self, v, density, temperature, *, alpha, beta, ambient, dt):
        """``v += dt * (beta * (T - ambient) - alpha * D)`` on interior y-faces, in place.

        D and T are the averages of the two cells below and above each face (y is up).

        Parameters
        ----------
        v : pyopencl.array.Array
            float32 ``grid.v_shape``, m/s.
        density : pyopencl.array.Array
            float32 ``grid.shape``, smoke density (arbitrary units).
        temperature : pyopencl.array.Array
            float32 ``grid.shape``, kelvin (same offset as ``ambient``).
        alpha : float
            Downward acceleration per unit density, m/s^2.
        beta : float
            Upward acceleration per kelvin above ambient, m/s^2/K.
        ambient : float
            Ambient temperature T_amb, kelvin.
        dt : float
            Time step, seconds (>= 0).

        Returns
        -------
        v
        """
        g = self.grid
        check_field("v", v, g.v_shape)
        check_field("density", density, g.shape)
        check_field("temperature", temperature, g.shape)
        alpha = check_scalar("alpha", alpha)
        beta = check_scalar("beta", beta)
        ambient = check_scalar("ambient", ambient)
        dt = check_scalar("dt", dt, min_value=0.0)
        nd = (-(-g.nx // self._vw), g.ny - 1, g.nz)
        self.k.buoyancy(self.rt.queue, nd, work_group(nd), v.data, density.data,
                        temperature.data, self.flags.data, g.nx, g.ny, g.nz,
                        alpha, beta, ambient, dt)
        return v

    def vorticity(self, u, v, w, *, out=None):
        """Cell-centred vorticity and its magnitude (pass 1 of the confinement).

        Parameters
        ----------
        u, v, w : pyopencl.array.Array
            float32 face velocities, m/s, MAC shapes.
        out : tuple of 4 pyopencl.array.Array, optional
            float32 ``grid.shape`` each.

        Returns
        -------
        (omega_x, omega_y, omega_z, magnitude) : tuple of pyopencl.array.Array
            float32 ``(nz, ny, nx)`` each, 1/s: omega = curl of the cell-centred velocity
            (face averages) by central differences, one-sided on the first and last cell
            of each axis; magnitude = |omega|.
        """
        g = self.grid
        self._check_velocity(u, v, w)
        if out is None:
            out = tuple(cla.empty(self.rt.queue, g.shape, np.float32) for _ in range(4))
        if len(out) != 4:
            raise ValueError(f"out: expected 4 arrays (omega x, y, z, |omega|), got {len(out)}")
        for name, o in zip(("omega_x", "omega_y", "omega_z", "magnitude"), out):
            check_field(f"out {name}", o, g.shape)
        nd = self._row_nd()
        self.k.vorticity(self.rt.queue, nd, work_group(nd), u.data, v.data, w.data,
                         *(o.data for o in out), g.nx, g.ny, g.nz, 1.0 / g.h)
        return tuple(out)

    def vorticity_confinement(self, u, v, w, *, epsilon, dt):
        """Add ``dt * epsilon * h * (N x omega)`` to the interior fluid faces, in place.

        Discretisation: omega as in :meth:`vorticity`; ``N = grad|omega| /
        (|grad|omega|| + 1e-20)`` with the same differences; ``f = epsilon * h * (N x
        omega)`` (m/s^2) at cell centres; a face gets ``dt`` times the average of the
        matching component of f in its two cells. A flow with uniform vorticity (zero,
        uniform or rigidly rotating flow) gets exactly no force. Three kernel passes
        over four scratch arrays of ``grid.shape`` held by this object.

        Parameters
        ----------
        u, v, w : pyopencl.array.Array
            float32 face velocities, m/s, MAC shapes.
        epsilon : float
            Confinement strength (dimensionless, >= 0).
        dt : float
            Time step, seconds (>= 0).

        Returns
        -------
        (u, v, w)
        """
        g = self.grid
        self._check_velocity(u, v, w)
        epsilon = check_scalar("epsilon", epsilon, min_value=0.0)
        dt = check_scalar("dt", dt, min_value=0.0)
        if epsilon == 0.0 or dt == 0.0:
            return u, v, w
        if self._scratch is None:
            self._scratch = tuple(cla.empty(self.rt.queue, g.shape, np.float32) for _ in range(4))
        ox, oy, oz, om = self.vorticity(u, v, w, out=self._scratch)
        q, rng = self.rt.queue, self._row_nd()
        # omega components are overwritten with N x omega
        self.k.confinement_force(q, rng, work_group(rng), ox.data, oy.data, oz.data, om.data,
                                 g.nx, g.ny, g.nz, 1.0 / g.h)
        self.k.add_cell_force(q, rng, work_group(rng), u.data, v.data, w.data, ox.data, oy.data, oz.data,
                              self.flags.data, g.nx, g.ny, g.nz, 0.5 * epsilon * g.h * dt)
        return u, v, w

    def wind(self, u, *, acceleration, dt, y_range=None, direction=(1.0, 0.0), w=None):
        """``u += dt * acceleration * dx`` on the interior x-faces and ``w += dt *
        acceleration * dz`` on the interior z-faces, in place, ``(dx, dz)`` the unit
        horizontal ``direction``.

        Parameters
        ----------
        u : pyopencl.array.Array
            float32 ``grid.u_shape``, m/s.
        acceleration : float
            Current wind strength, m/s^2 (along ``direction``).
        dt : float
            Time step, seconds (>= 0).
        y_range : (float, float), optional
            ``(lo, hi)`` in cell units: only rows j whose centre height ``j + 0.5``
            lies in ``[lo, hi]`` are forced (from metres: divide by ``grid.h``).
            ``None``: every row.
        direction : (float, float)
            ``(dx, dz)``, the horizontal direction the wind blows towards (+x: from the
            left; +z: away from the camera, which looks along +z from z = 0), any
            non-zero length, normalised here. The default ``(1, 0)`` is the +x wind,
            bit for bit (``dx = 1`` exactly, no z-face is touched).
        w : pyopencl.array.Array, optional
            float32 ``grid.w_shape``, m/s; required when ``direction`` has a non-zero
            z component.

        Returns
        -------
        u
        """
        g = self.grid
        check_field("u", u, g.u_shape)
        acceleration = check_scalar("acceleration", acceleration)
        dt = check_scalar("dt", dt, min_value=0.0)
        dx, dz = unit_direction("direction", direction)
        if dz != 0.0:
            if w is None:
                raise ValueError(f"w: expected the z-face velocity {g.w_shape} for a wind direction "
                                 f"with a z component, got None (direction {tuple(direction)!r})")
            check_field("w", w, g.w_shape)
        if y_range is None:
            j_lo, j_hi = 0, g.ny
        else:
            try:
                lo, hi = (check_scalar("y_range", y) for y in y_range)
            except ValueError as exc:
                raise ValueError(f"y_range: expected (lo, hi) in cells, got {y_range!r}") from exc
            if hi < lo:
                raise ValueError(f"y_range: expected lo <= hi, got {y_range!r}")
            # rows with lo <= j + 0.5 <= hi
            j_lo = min(max(math.ceil(lo - 0.5), 0), g.ny)
            j_hi = min(max(math.floor(hi - 0.5) + 1, 0), g.ny)
        a = dt * acceleration
        if a == 0.0 or j_hi <= j_lo:
            return u
        du, dw = a * dx, a * dz
        if du != 0.0 and g.nx > 1:
            rng = (g.nx - 1, j_hi - j_lo, g.nz)
            self.k.wind(self.rt.queue, rng, work_group(rng), u.data,
                        self.flags.data, g.nx, g.ny, g.nz, j_lo, du)
        if dw != 0.0 and g.nz > 1:
            rng = (g.nx, j_hi - j_lo, g.nz - 1)
            self.k.wind_z(self.rt.queue, rng, work_group(rng), w.data,
                          self.flags.data, g.nx, g.ny, g.nz, j_lo, dw)
        return u


def unit_direction(name, direction):
    """``(dx, dz)`` normalised to unit length (Python floats); ``(1, 0)`` stays exactly
    ``(1.0, 0.0)``. Raises ``ValueError`` naming ``name`` for anything but two finite
    numbers of non-zero length."""
    try:
        dx, dz = (float(c) for c in direction)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected two numbers (dx, dz), got {direction!r}") from None
    n = math.hypot(dx, dz)
    if not math.isfinite(n) or n == 0.0:
        raise ValueError(f"{name}: expected a finite non-zero horizontal direction (dx, dz), got {direction!r}")
    return dx / n, dz / n
