"""NumPy reference of the external forces (``kernels/forces.cl``), from the formulas of
Fedkiw, Stam, Jensen 2001, in float64. Arrays are [z, y, x]; each function returns new
arrays."""

import numpy as np


def _fluid_faces(flags, shape, axis):
    """True on interior faces (along ``axis``) whose two cells are fluid."""
    fluid = np.ones(shape, bool) if flags is None else np.asarray(flags) == 0
    n = fluid.shape[axis]
    both = np.take(fluid, range(n - 1), axis=axis) & np.take(fluid, range(1, n), axis=axis)
    pad = [(0, 0)] * 3
    pad[axis] = (1, 1)
    return np.pad(both, pad)  # the two domain-boundary planes are never forced


def buoyancy(v, density, temperature, *, alpha, beta, ambient, dt, flags=None):
    """v + dt * (beta (T_face - ambient) - alpha D_face) on interior fluid y-faces."""
    D = np.asarray(density, np.float64)
    T = np.asarray(temperature, np.float64)
    acc = np.zeros(v.shape)
    acc[:, 1:-1, :] = beta * (0.5 * (T[:, 1:] + T[:, :-1]) - ambient) - alpha * 0.5 * (D[:, 1:] + D[:, :-1])
    return v + dt * acc * _fluid_faces(flags, D.shape, 1)


def wind(u, *, acceleration, dt, y_range=None, flags=None):
    """u + dt * acceleration on interior fluid x-faces of the rows whose centre height
    j + 0.5 (cells) lies in the closed interval y_range."""
    ny = u.shape[1]
    y = np.arange(ny) + 0.5
    rows = np.ones(ny, bool) if y_range is None else (y >= y_range[0]) & (y <= y_range[1])
    shape = (u.shape[0], ny, u.shape[2] - 1)
    mask = _fluid_faces(flags, shape, 2) & rows[None, :, None]
    return u + dt * acceleration * mask


def wind_direction(u, w, *, acceleration, dt, direction=(1.0, 0.0), y_range=None, flags=None):
    """(u, w) after a horizontal wind along ``direction`` = (dx, dz), normalised: u gets
    ``dt a dx`` on interior fluid x-faces, w gets ``dt a dz`` on interior fluid z-faces,
    of the rows whose centre height lies in y_range."""
    d = np.asarray(direction, np.float64)
    dx, dz = d / np.hypot(*d)
    u2 = wind(u, acceleration=acceleration * dx, dt=dt, y_range=y_range, flags=flags)
    nz1, ny, nx = w.shape
    y = np.arange(ny) + 0.5
    rows = np.ones(ny, bool) if y_range is None else (y >= y_range[0]) & (y <= y_range[1])
    mask = _fluid_faces(flags, (nz1 - 1, ny, nx), 0) & rows[None, :, None]
    return u2, w + dt * acceleration * dz * mask


def cell_velocity(u, v, w):
    """Cell-centred velocity (x, y, z components), each (nz, ny, nx)."""
    u, v, w = (np.asarray(a, np.float64) for a in (u, v, w))
    return 0.5 * (u[:, :, 1:] + u[:, :, :-1]), 0.5 * (v[:, 1:] + v[:, :-1]), 0.5 * (w[1:] + w[:-1])


def _grad(f, h):
    """(d/dx, d/dy, d/dz): central inside, one-sided on the first/last cell."""
    gz, gy, gx = np.gradient(f, h)
    return gx, gy, gz


def vorticity(u, v, w, h):
    """omega = curl of the cell-centred velocity, (nz, ny, nx, 3) in 1/s (x, y, z)."""
    uc, vc, wc = cell_velocity(u, v, w)
    du, dv, dw = _grad(uc, h), _grad(vc, h), _grad(wc, h)
    return np.stack([dw[1] - dv[2], du[2] - dw[0], dv[0] - du[1]], axis=-1)


def confinement_force(u, v, w, h, epsilon):
    """Cell-centred f = epsilon h (N x omega), N = grad|omega| / (|grad|omega|| + 1e-20)."""
    omega = vorticity(u, v, w, h)
    g = np.stack(_grad(np.linalg.norm(omega, axis=-1), h), axis=-1)
    N = g / (np.linalg.norm(g, axis=-1, keepdims=True) + 1e-20)
    return epsilon * h * np.cross(N, omega)


def vorticity_confinement(u, v, w, h, *, epsilon, dt, flags=None):
    """(u, v, w) + dt * (f averaged from the two cells of each interior fluid face)."""
    f = confinement_force(u, v, w, h, epsilon)
    shape = f.shape[:3]
    out = []
    for a, axis in zip((u, v, w), (2, 1, 0)):
        fa = f[..., 2 - axis]
        n = shape[axis]
        avg = 0.5 * (np.take(fa, range(n - 1), axis=axis) + np.take(fa, range(1, n), axis=axis))
        pad = [(0, 0)] * 3
        pad[axis] = (1, 1)
        out.append(a + dt * np.pad(avg, pad) * _fluid_faces(flags, shape, axis))
    return tuple(out)
