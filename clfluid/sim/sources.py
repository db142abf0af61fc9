"""Smoke sources and static obstacles (``kernels/sources.cl``).

A :class:`SourceShape` is a sphere or a box, optionally moving at a constant velocity
(the locomotive's chimney: ``centre(t) = centre + moving_velocity * t``). Each step,
inside it:

* density grows by ``density_rate * dt * c``,
* the temperature relaxes towards the source's: ``T += c * (temperature - T)``,
* optionally the face velocities relax towards ``velocity``: ``u += c * (velocity_x - u)``,

where ``c`` in [0, 1] is the anti-aliased coverage of the sample point (cell centre,
or face centre for velocities): for a box the exact volume fraction of the cell-sized
box around the point inside the source, for a sphere a linear ramp of the signed
distance to the surface across one cell width, ``clamp(1/2 - d/h, 0, 1)``. The total
injected density is therefore ``density_rate * dt * V`` with V the box volume, or the
sphere volume times ``1 + (h/r)^2 / 4``; and a moving source slides through the grid
smoothly rather than from cell to cell.

The sources do not know the obstacles or the boundary kinds: apply
:class:`clfluid.sim.boundary.BoundaryConditions` after :meth:`Sources.inject` so that a
source overlapping a wall or an obstacle cannot set velocity on a fixed face.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Optional

import numpy as np

from clfluid.cl import load_kernels
from clfluid.cl.checks import check_field, check_scalar
from clfluid.sim.grid import Grid

logger = logging.getLogger(__name__)

SHAPES = {"sphere": 0, "box": 1}  # the SHAPE_* codes of kernels/sources.cl

Vec3 = tuple[float, float, float]


def _vec3(name, value):
    try:
        vec = tuple(float(x) for x in value)
    except TypeError:
        raise TypeError(f"{name}: expected 3 numbers (x, y, z), got {value!r}") from None
    if len(vec) != 3 or not all(math.isfinite(x) for x in vec):
        raise ValueError(f"{name}: expected 3 finite numbers (x, y, z), got {value!r}")
    return vec


@dataclass(frozen=True)
class SourceShape:
    """One smoke source.

    Parameters
    ----------
    shape : {"sphere", "box"}
    centre : (float, float, float)
        Centre at time 0, metres (x, y, z).
    radius : float
        Sphere radius, metres (sphere only).
    half_size : (float, float, float)
        Box half extents, metres (box only).
    density_rate : float
        Smoke density added per second where the coverage is 1 (>= 0).
    temperature : float or None
        Source temperature, kelvin, in the same offset as the temperature field and the
        buoyancy's ambient; the temperature inside relaxes to it. None: not touched.
    velocity : (float, float, float) or None
        Velocity imposed inside, m/s (absolute, not relative to the moving source).
        None: velocity not touched.
    moving_velocity : (float, float, float)
        Velocity of the source itself, m/s: ``centre(t) = centre + moving_velocity * t``.
    """

    shape: str
    centre: Vec3
    radius: float = 0.0
    half_size: Optional[Vec3] = None
    density_rate: float = 0.0
    temperature: Optional[float] = None
    velocity: Optional[Vec3] = None
    moving_velocity: Vec3 = (0.0, 0.0, 0.0)

    def __post_init__(self):
        if self.shape not in SHAPES:
            raise ValueError(f"SourceShape.shape: expected one of {sorted(SHAPES)}, got {self.shape!r}")
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        set_("centre", _vec3("SourceShape.centre", self.centre))
        set_("moving_velocity", _vec3("SourceShape.moving_velocity", self.moving_velocity))
        if self.velocity is not None:
            set_("velocity", _vec3("SourceShape.velocity", self.velocity))
        if self.shape == "sphere":
            set_("radius", check_scalar("SourceShape.radius", self.radius))
            if not self.radius > 0:
                raise ValueError(f"SourceShape.radius: expected > 0 metres for a sphere, got {self.radius!r}")
        else:
            if self.half_size is None:
                raise ValueError("SourceShape.half_size: required for a box, got None")
            set_("half_size", _vec3("SourceShape.half_size", self.half_size))
            if not all(x > 0 for x in self.half_size):
                raise ValueError(f"SourceShape.half_size: expected > 0 metres, got {self.half_size!r}")
        set_("density_rate", check_scalar("SourceShape.density_rate", self.density_rate, min_value=0.0))
        if self.temperature is not None:
            set_("temperature", check_scalar("SourceShape.temperature", self.temperature))

    def centre_at(self, time: float) -> Vec3:
        """Centre at ``time`` seconds, metres."""
        return tuple(c + m * time for c, m in zip(self.centre, self.moving_velocity))

    def extent(self) -> Vec3:
        """Half extents of the region the source covers, metres (without anti-aliasing)."""
        return (self.radius,) * 3 if self.shape == "sphere" else self.half_size


def _cell_box(grid: Grid, centre, extent):
    """Cells ``[lo, hi)`` per axis whose centre may have nonzero coverage, clipped."""
    h = grid.h
    lo, hi = [], []
    for c, e, n in zip(centre, extent, grid.resolution):
        reach = e + h  # the coverage ramp reaches h/2 beyond the surface; h/2 of margin
        lo.append(min(max(math.floor((c - reach) / h - 0.5), 0), n))
        hi.append(min(max(math.ceil((c + reach) / h - 0.5) + 1, 0), n))
    return lo, hi


class Sources:
    """Source injection kernels of one grid.

    Parameters
    ----------
    rt : clfluid.cl.Runtime
    grid : Grid
    """

    def __init__(self, rt, grid: Grid):
        self.rt = rt
        self.grid = grid
        self.k = load_kernels(rt.context, "sources")

    def inject(self, density, temperature, u, v, w, sources, time, dt):
        """Inject every source at its position at ``time`` over one step ``dt``, in place.

        Parameters
        ----------
        density : pyopencl.array.Array
            float32 ``grid.shape``, smoke density.
        temperature : pyopencl.array.Array or None
            float32 ``grid.shape``, kelvin; may be None if no source has a temperature.
        u, v, w : pyopencl.array.Array or None
            float32 face velocities, m/s, MAC shapes; may be None if no source has a
            velocity.
        sources : sequence of SourceShape
        time : float
            Simulation time, seconds: moving sources sit at ``centre + moving_velocity * time``.
        dt : float
            Time step, seconds (>= 0).

        Returns
        -------
        (density, temperature, u, v, w)
        """
        g = self.grid
        sources = list(sources)
        for n, s in enumerate(sources):
            if not isinstance(s, SourceShape):
                raise TypeError(f"sources[{n}]: expected a SourceShape, got {type(s).__name__}")
        check_field("density", density, g.shape)
        if temperature is not None:
            check_field("temperature", temperature, g.shape)
        elif any(s.temperature is not None for s in sources):
            raise ValueError("temperature: a source sets a temperature, got temperature=None")
        if any(s.velocity is not None for s in sources):
            for name, arr, shape in (("u", u, g.u_shape), ("v", v, g.v_shape), ("w", w, g.w_shape)):
                if arr is None:
                    raise ValueError(f"{name}: a source sets a velocity, got {name}=None")
                check_field(name, arr, shape)
        time = check_scalar("time", time)
        dt = check_scalar("dt", dt, min_value=0.0)
        q = self.rt.queue
        t_buf = (temperature if temperature is not None else density).data
        for s in sources:
            centre = s.centre_at(time)
            half = s.extent()
            lo, hi = _cell_box(g, centre, half)
            ext = [b - a for a, b in zip(lo, hi)]
            if min(ext) <= 0:
                logger.debug("source at %s lies outside the grid at t=%g", centre, time)
                continue
            geometry = (g.h, SHAPES[s.shape], *centre, *half)
            set_t = s.temperature is not None
            if s.density_rate > 0.0 or set_t:
                self.k.inject_cells(q, tuple(ext), None, density.data, t_buf, g.nx, g.ny, g.nz,
                                    *lo, *geometry, s.density_rate * dt, int(set_t),
                                    s.temperature if set_t else 0.0)
            if s.velocity is not None:
                self.k.inject_faces(q, tuple(e + 1 for e in ext), None, u.data, v.data, w.data,
                                    g.nx, g.ny, g.nz, *lo, *ext, *geometry, *s.velocity)
        return density, temperature, u, v, w


def obstacle_flags(grid: Grid, boxes) -> np.ndarray:
    """Cell flags with the cells whose centre lies inside any of ``boxes`` solid.

    Parameters
    ----------
    grid : Grid
    boxes : iterable
        Each a ``(centre, half_size)`` pair or an object with ``.centre`` and
        ``.half_size`` (e.g. the obstacle config), both (x, y, z) in metres.

    Returns
    -------
    numpy.ndarray
        uint8 ``(nz, ny, nx)``: 1 (solid) inside a box (closed), 0 (fluid) elsewhere.
    """
    flags = np.zeros(grid.shape, np.uint8)
    # cell centres in metres along each axis
    x, y, z = ((np.arange(n) + 0.5) * grid.h for n in grid.resolution)
    for n, box in enumerate(boxes):
        if hasattr(box, "centre"):
            centre, half = box.centre, box.half_size
        else:
            centre, half = box
        centre = _vec3(f"boxes[{n}] centre", centre)
        half = _vec3(f"boxes[{n}] half_size", half)
        if not all(hs >= 0 for hs in half):
            raise ValueError(f"boxes[{n}] half_size: expected >= 0 metres, got {half}")
        inside = [np.abs(a - c) <= hs for a, c, hs in zip((x, y, z), centre, half)]
        flags[np.ix_(inside[2], inside[1], inside[0])] = 1
    return flags
