"""NumPy/SciPy reference of the pressure projection (:mod:`clfluid.sim.pressure`).

Written from the definitions, face by face, not from the kernels' cell masks:

* a face is *free* when both cells beside it are fluid, or when it lies on an
  ``open`` domain face next to a fluid cell; every other face is *fixed*;
* ``grad phi`` lives on free faces (``phi_hi - phi_lo``, with ``phi = 0`` beyond an
  open face) and is 0 on fixed faces;
* ``L phi = -div(grad phi)``, the 7-point negative Laplacian with Neumann conditions
  across fixed faces and Dirichlet ghosts beyond open faces;
* the projection solves ``L phi = -div u`` and sets ``u <- u - grad phi``.

Arrays are ``[z, y, x]`` as everywhere in clfluid; results are float64.
"""

from __future__ import annotations

import numpy as np

from clfluid.sim.grid import Boundaries


def fluid_cells(flags, shape) -> np.ndarray:
    """Boolean ``(nz, ny, nx)``: True where the cell is fluid (flag 0)."""
    if flags is None:
        return np.ones(shape, bool)
    return np.asarray(flags) == 0


def free_faces(fluid: np.ndarray, boundaries: Boundaries):
    """Free-face masks ``(fu, fv, fw)`` of shapes u, v, w for a fluid-cell mask."""
    b = boundaries
    fu = np.zeros((fluid.shape[0], fluid.shape[1], fluid.shape[2] + 1), bool)
    fu[:, :, 1:-1] = fluid[:, :, :-1] & fluid[:, :, 1:]
    fu[:, :, 0] = fluid[:, :, 0] & b.is_open("xlo")
    fu[:, :, -1] = fluid[:, :, -1] & b.is_open("xhi")
    fv = np.zeros((fluid.shape[0], fluid.shape[1] + 1, fluid.shape[2]), bool)
    fv[:, 1:-1, :] = fluid[:, :-1, :] & fluid[:, 1:, :]
    fv[:, 0, :] = fluid[:, 0, :] & b.is_open("ylo")
    fv[:, -1, :] = fluid[:, -1, :] & b.is_open("yhi")
    fw = np.zeros((fluid.shape[0] + 1, fluid.shape[1], fluid.shape[2]), bool)
    fw[1:-1] = fluid[:-1] & fluid[1:]
    fw[0] = fluid[0] & b.is_open("zlo")
    fw[-1] = fluid[-1] & b.is_open("zhi")
    return fu, fv, fw


def divergence(u, v, w, fluid=None) -> np.ndarray:
    """Sum of face-velocity differences per cell (m/s); 0 on non-fluid cells."""
    u, v, w = (np.asarray(a, np.float64) for a in (u, v, w))
    div = np.diff(u, axis=2) + np.diff(v, axis=1) + np.diff(w, axis=0)
    if fluid is not None:
        div = np.where(fluid, div, 0.0)
    return div


def gradient(phi, fluid, boundaries):
    """``grad phi`` on the free faces (0 on fixed faces), ghost ``phi = 0`` outside."""
    fu, fv, fw = free_faces(fluid, boundaries)
    p = np.pad(np.asarray(phi, np.float64), 1)  # zero ghost layer all around
    gu = np.diff(p[1:-1, 1:-1, :], axis=2) * fu
    gv = np.diff(p[1:-1, :, 1:-1], axis=1) * fv
    gw = np.diff(p[:, 1:-1, 1:-1], axis=0) * fw
    return gu, gv, gw


def apply_operator(x, fluid, boundaries) -> np.ndarray:
    """``L x = -div(grad x)``."""
    gu, gv, gw = gradient(x, fluid, boundaries)
    return -divergence(gu, gv, gw)


def diagonal(fluid, boundaries) -> np.ndarray:
    """Diagonal of ``L``: the number of free faces of each cell."""
    fu, fv, fw = free_faces(fluid, boundaries)
    return (fu[:, :, :-1].astype(int) + fu[:, :, 1:] + fv[:, :-1, :] + fv[:, 1:, :]
            + fw[:-1] + fw[1:]).astype(np.float64)


def system_cells(fluid, boundaries) -> np.ndarray:
    """Cells in the linear system: fluid cells with at least one free face."""
    return diagonal(fluid, boundaries) > 0


def subtract_gradient(u, v, w, phi, fluid, boundaries):
    """``(u, v, w) - grad phi``; fixed faces are returned unchanged."""
    gu, gv, gw = gradient(phi, fluid, boundaries)
    return (np.asarray(u, np.float64) - gu, np.asarray(v, np.float64) - gv,
            np.asarray(w, np.float64) - gw)


def assemble_matrix(fluid, boundaries):
    """``L`` as a ``scipy.sparse.csr_matrix`` over all cells (C order of ``[z, y, x]``)."""
    import scipy.sparse as sp

    shape = fluid.shape
    idx = np.arange(fluid.size).reshape(shape)
    fu, fv, fw = free_faces(fluid, boundaries)
    rows, cols, vals = [], [], []
    # interior free faces couple two cells: +1 on both diagonals, -1 off the diagonal
    for lo, hi, free in ((idx[:, :, :-1], idx[:, :, 1:], fu[:, :, 1:-1]),
                         (idx[:, :-1, :], idx[:, 1:, :], fv[:, 1:-1, :]),
                         (idx[:-1], idx[1:], fw[1:-1])):
        a, b = lo[free], hi[free]
        rows += [a, b, a, b]
        cols += [a, b, b, a]
        vals += [np.ones(a.size), np.ones(a.size), -np.ones(a.size), -np.ones(a.size)]
    # open domain faces: a Dirichlet ghost adds 1 to the diagonal only
    for cells, free in ((idx[:, :, 0], fu[:, :, 0]), (idx[:, :, -1], fu[:, :, -1]),
                        (idx[:, 0, :], fv[:, 0, :]), (idx[:, -1, :], fv[:, -1, :]),
                        (idx[0], fw[0]), (idx[-1], fw[-1])):
        a = cells[free]
        rows.append(a)
        cols.append(a)
        vals.append(np.ones(a.size))
    n = fluid.size
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(n, n))


def solve_poisson(rhs, fluid, boundaries, rtol=1e-12) -> np.ndarray:
    """Solve ``L phi = rhs`` on the system cells (float64 conjugate gradient).

    A connected group of system cells without any open face has the constant as
    null vector: its right-hand side is first projected onto the range (its mean
    removed) and its solution made mean-free. ``phi`` is 0 outside the system.
    (scipy's conjugate gradient, not a sparse LU: the LU of a 3D Laplacian of a few
    ten thousand cells fills in and took seconds to minutes.)
    """
    from scipy.sparse.csgraph import connected_components
    from scipy.sparse.linalg import cg

    a = assemble_matrix(fluid, boundaries)
    sys_cells = np.flatnonzero(system_cells(fluid, boundaries).ravel())
    a = a[sys_cells][:, sys_cells].tocsr()
    b = np.asarray(rhs, np.float64).ravel()[sys_cells].copy()
    ncomp, labels = connected_components(a, directed=False)
    # a component is singular when its rows sum to zero (no Dirichlet ghost)
    row_sums = np.asarray(a.sum(axis=1)).ravel()
    singular = [labels == comp for comp in range(ncomp)
                if np.all(np.abs(row_sums[labels == comp]) < 1e-12)]
    for members in singular:
        b[members] -= b[members].mean()
    x, info = cg(a, b, rtol=rtol, atol=0.0, maxiter=20 * a.shape[0])
    if info != 0:
        raise RuntimeError(f"reference conjugate gradient did not converge (info={info})")
    for members in singular:
        x[members] -= x[members].mean()
    phi = np.zeros(fluid.size)
    phi[sys_cells] = x
    return phi.reshape(fluid.shape)


def project(u, v, w, fluid, boundaries):
    """Reference projection: returns ``(u, v, w, phi)`` with ``L phi = -div u``."""
    div = divergence(u, v, w, fluid) * system_cells(fluid, boundaries)
    phi = solve_poisson(-div, fluid, boundaries)
    return (*subtract_gradient(u, v, w, phi, fluid, boundaries), phi)


# --- multigrid pieces ------------------------------------------------------------

def coarse_shape(shape):
    """Coarse ``(nz, ny, nx)``: every axis halved, rounded up."""
    return tuple((n + 1) // 2 for n in shape)


def coarsen_fluid(fluid) -> np.ndarray:
    """A coarse cell is fluid when any of its (in-domain) children is fluid."""
    nz, ny, nx = fluid.shape
    padded = np.pad(fluid, ((0, nz % 2), (0, ny % 2), (0, nx % 2)), constant_values=False)
    zc, yc, xc = coarse_shape(fluid.shape)
    return padded.reshape(zc, 2, yc, 2, xc, 2).any(axis=(1, 3, 5))


def prolongation_matrix(fine_fluid, boundaries):
    """Cell-centred trilinear prolongation ``P`` (``scipy.sparse``, fine x coarse).

    For fine cell ``f`` in the fine system, with parent ``C`` and side ``s = +1`` on
    odd indices (``-1`` on even ones) per axis, ``(P e)_f`` sums, over the 8 coarse
    points ``N = C + (a sx, b sy, c sz)``, ``a, b, c in {0, 1}``, the weight
    ``prod (3/4 if unmoved else 1/4)`` times ``e(N)`` when ``N`` is inside the coarse
    grid and in the coarse system; otherwise times ``-e(C)`` when ``N`` lies outside
    the grid beyond an open face, and ``e(C)`` else. Rows of cells outside the fine
    system are empty.
    """
    import scipy.sparse as sp

    b = boundaries
    fshape = fine_fluid.shape
    cfluid = coarsen_fluid(fine_fluid)
    csys = system_cells(cfluid, b)
    fsys = system_cells(fine_fluid, b)
    cz, cy, cx = csys.shape
    cidx = np.arange(csys.size).reshape(csys.shape)
    k, j, i = np.indices(fshape)
    parent = (k // 2, j // 2, i // 2)
    side = tuple(np.where(a % 2 == 1, 1, -1) for a in (k, j, i))
    open_lo = (b.is_open("zlo"), b.is_open("ylo"), b.is_open("xlo"))
    open_hi = (b.is_open("zhi"), b.is_open("yhi"), b.is_open("xhi"))
    fidx = np.arange(fine_fluid.size).reshape(fshape)
    rows, cols, vals = [], [], []
    for moved in np.ndindex(2, 2, 2):  # (z, y, x) moved or not
        w = np.prod([0.25 if m else 0.75 for m in moved])
        n = tuple(parent[d] + moved[d] * side[d] for d in range(3))
        inside = np.ones(fshape, bool)
        beyond_open = np.zeros(fshape, bool)
        for d, extent in enumerate((cz, cy, cx)):
            inside &= (n[d] >= 0) & (n[d] < extent)
            beyond_open |= ((n[d] < 0) & open_lo[d]) | ((n[d] >= extent) & open_hi[d])
        clamped = tuple(np.clip(n[d], 0, e - 1) for d, e in enumerate((cz, cy, cx)))
        usable = inside & csys[clamped]
        target = np.where(usable, cidx[clamped], cidx[parent])
        weight = np.where(usable, w, np.where(beyond_open, -w, w))
        rows.append(fidx[fsys])
        cols.append(target[fsys])
        vals.append(weight[fsys])
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(fine_fluid.size, csys.size))


def restriction_matrix(fine_fluid, boundaries, scale=0.5):
    """Restriction ``R = scale * P^T`` (coarse x fine)."""
    return (scale * prolongation_matrix(fine_fluid, boundaries).T).tocsr()


def jacobi_sweep(x, b, fluid, boundaries, omega) -> np.ndarray:
    """One damped Jacobi sweep ``x + omega D^-1 (b - L x)`` (0 outside the system)."""
    d = diagonal(fluid, boundaries)
    res = np.asarray(b, np.float64) - apply_operator(x, fluid, boundaries)
    safe = np.where(d > 0, d, 1.0)
    return np.where(d > 0, np.asarray(x, np.float64) + omega * res / safe, 0.0)
