"""NumPy reference of the velocity diagnostics."""

import numpy as np


def cell_centred_velocity(u, v, w):
    """Average of the two bounding faces along each axis: ((nz,ny,nx),)*3."""
    return 0.5 * (u[:, :, :-1] + u[:, :, 1:]), 0.5 * (v[:, :-1, :] + v[:, 1:, :]), 0.5 * (w[:-1] + w[1:])


def probe_speed(u, v, w, cell):
    i, j, k = cell
    vx, vy, vz = cell_centred_velocity(u, v, w)
    return float(np.sqrt(vx[k, j, i] ** 2 + vy[k, j, i] ** 2 + vz[k, j, i] ** 2))
