"""NumPy reference of the smoke sources (``kernels/sources.cl``), over the whole grid,
in float64. Each function returns new arrays."""

import numpy as np


def _points(shape, h, offset):
    """Sample points (x, y, z) in metres of an array of ``shape`` ([z, y, x]) whose
    index (i, j, k) sits at ((i, j, k) + offset) cells."""
    z, y, x = np.meshgrid(*(np.arange(n, dtype=np.float64) for n in shape), indexing="ij")
    return [(a + o) * h for a, o in zip((x, y, z), offset)]


def coverage(points, source, time, h):
    """Anti-aliased coverage in [0, 1] of the sample points by ``source`` at ``time``.

    Box: the volume fraction of the cube of side h around each point that lies inside
    the box. Sphere: clamp(1/2 - d/h, 0, 1), d the signed distance to the sphere.
    """
    centre = np.asarray(source.centre, float) + np.asarray(source.moving_velocity, float) * time
    d = [p - c for p, c in zip(points, centre)]
    if source.shape == "sphere":
        dist = np.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2) - source.radius
        return np.clip(0.5 - dist / h, 0.0, 1.0)
    c = 1.0
    for di, half in zip(d, source.half_size):
        # length of [di - h/2, di + h/2] inside [-half, half], per unit h
        overlap = np.minimum(di + h / 2, half) - np.maximum(di - h / 2, -half)
        c = c * np.clip(overlap / h, 0.0, 1.0)
    return c


def inject(density, temperature, u, v, w, sources, time, dt, h):
    """Sources applied one after the other: density += rate dt c, T += c (T_s - T), and
    face velocities relax by their own coverage towards the source velocity."""
    D = np.array(density, np.float64)
    T = None if temperature is None else np.array(temperature, np.float64)
    vel = [None if a is None else np.array(a, np.float64) for a in (u, v, w)]
    centres = _points(D.shape, h, (0.5, 0.5, 0.5))
    for s in sources:
        c = coverage(centres, s, time, h)
        D += s.density_rate * dt * c
        if s.temperature is not None:
            T += c * (s.temperature - T)
        if s.velocity is not None:
            for axis in range(3):
                offset = [0.5, 0.5, 0.5]
                offset[axis] = 0.0  # faces normal to this axis sit on cell boundaries
                cf = coverage(_points(vel[axis].shape, h, offset), s, time, h)
                vel[axis] += cf * (s.velocity[axis] - vel[axis])
    return (D, T, *vel)
