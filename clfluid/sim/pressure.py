"""Pressure projection: make a MAC velocity field discretely divergence-free.

In grid units (velocities in m/s, no ``h`` anywhere), for every fluid cell

    div_c = (u[i+1] - u[i]) + (v[j+1] - v[j]) + (w[k+1] - w[k])

and ``L`` is the 7-point negative Laplacian on the fluid cells: Neumann across fixed
faces (walls, faces touching a solid cell), a ghost ``phi = 0`` beyond free faces on
``open`` domain faces (Dirichlet). :class:`PressureSolver` solves

    L phi = -div u        then sets        u_f <- u_f - (phi_hi - phi_lo)

on every free face; fixed faces are never modified. ``phi`` is the pressure scaled
as ``phi = p dt / (rho h)`` (m/s). Because ``div(u_new) = div(u) + L phi``, the
projected field's divergence equals minus the CG residual: a relative residual
``||r||2 / ||b||2 <= tolerance`` gives ``max|div u_new| <= ||div u_new||2 ~=
tolerance * ||div u||2`` (plus float32 rounding of the face updates,
~1e-7 * max|u| per face).

The solver is preconditioned conjugate gradient, matrix-free, with a geometric
multigrid cycle as preconditioner (MGPCG, McAdams, Sifakis & Teran 2010), or the
diagonal (``"jacobi"``) or nothing (``"none"``) for comparison. The cycle on level
``l`` (right-hand side ``b``):

1. pre-smoothing, one damped Jacobi sweep from zero: ``y = w D^-1 b`` (not stored);
2. ``res = b - L y`` (``smoothed_residual``), restricted to the coarse right-hand
   side ``b_c = P^T res / 2`` (``restrict_residual``);
3. ``e_c`` = the cycle of level ``l + 1`` on ``b_c``; for ``cycle="W"`` a second
   one on the coarse residual is added, ``e_c += cycle(b_c - L_c e_c)``; on the
   coarsest level (at most ``COARSEST_CELLS`` cells) an exact solve with a dense
   pseudo-inverse;
4. ``x = y + P e_c`` (``prolong``), then one damped Jacobi sweep (``jacobi_sweep``).

Launches. On the small levels a launch costs the device more time (~20 us between
kernels) than its work, so a visit of the level above the coarsest (13 x 13 x 7 at both
paper grids), with the W-cycle's second visit, runs as one work-item in one launch
(``coarse_visit``, the same row functions looped: the same bits); so does a visit of
the level above that (25 x 25 x 13) with its visits of the level below
(``coarse_visit2``, up to ``COARSE_VISIT2_CELLS``), and the ~60 launches
of a cycle from CG's own vectors are bound once as a
:class:`~clfluid.cl.schedule.LaunchSchedule` (no Python argument setting per launch).

Coarsening halves every axis rounding up; a coarse cell is fluid if any child is;
coarse operators are rediscretised with the same boundary kinds. ``P`` is
cell-centred trilinear interpolation (a coarse neighbour beyond an open face stands
for ``-e(parent)``, one beyond a wall or outside the system for ``e(parent)``), and
restriction is ``P^T / 2``. Same smoother before and after, restriction proportional
to ``P^T`` and a symmetric coarsest solve make the cycle a symmetric positive
(semi)definite operator, so CG stays valid (the W-cycle's second visit keeps that:
``2B - B L B`` for a symmetric convergent ``B``).

Why these choices (measured at 100 x 100 x 50 with an obstacle, CG iterations to a
relative residual of 1e-4 for a smooth right-hand side): piecewise-constant
prolongation needed 19-26, trilinear 10-11; the W-cycle 6 (the two-grid rate;
grids whose coarse levels have odd sizes suffer most from the approximate coarse
solves of a V-cycle). A W-cycle costs ~1.4 V-cycles here (the extra visits are to
small, launch-bound levels), so it is the default. Details and the reasons for the
kernel shapes are in ``kernels/pressure.cl``.

The fused dots. CG's dot products are not passes of their own: the kernels that write
the vectors write a float32 partial per work-item beside them (one per VW cells), and
:class:`~clfluid.sim.reduce.Reducer` sums those. ``divergence_residual_dots`` gives
b.b and r.r, the cycle's last finest-level sweep (``jacobi_sweep_dots``) r.z and
sum(z), ``update_search_dot`` p.q, and ``divergence_max`` the maximum of |div u| after
the projection. At (200, 200, 100) each such pass had read two arrays of 16 MB
(docs/benchmarks.md, "A fifth round").

Warm start: ``phi`` of the previous :meth:`PressureSolver.project` is the initial
guess of the next one (a smoothly changing flow needs few iterations). With
``warm_start="extrapolate"`` the guess is instead ``2 phi_n - phi_(n-1)``, the linear
extrapolation of the last two solutions: on a buoyant plume at 100 x 100 x 50 it
halved the initial residual and saved one of four iterations at tolerance 1e-3. If
the guess is worse than zero (``||b - L phi|| > ||b||``, e.g. after a large jump in
the flow or a change of dt) the solve falls back to the plain previous solution,
then to zero. :meth:`PressureSolver.reset` forgets it; :meth:`warm_start_state` /
:meth:`load_warm_start_state` save and restore it for bit-identical resumption.

Pure Neumann: when no free face lies on an open domain face, ``L`` is singular (the
constant is in its null space). The right-hand side is then projected onto the
range (its mean over the system cells removed) and the search directions are kept
mean-free, so ``phi`` stays mean-free up to rounding. This treats all system cells
as one connected region. A fluid pocket sealed off by solids (or by walls) inside a
domain that is open elsewhere is singular on its own and is *not* projected
separately: if the velocities prescribed on its fixed faces have a net flux, its
residual cannot vanish and the solve reports ``converged=False``.

Cells outside the system: solid cells, and fluid cells whose six faces are all fixed.
They keep ``phi = 0``; such a fluid cell's divergence cannot be changed and still
counts in ``max_divergence``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from clfluid.cl import load_kernels
# update_solution's group size and chunk, passed to pressure.cl as -D
from clfluid.cl.constants import (CG_SLOTS, CGS_BREAKDOWN, CGS_CONVERGED, CGS_ITERATIONS, CGS_RR,
                                  CGS_SLOTS, CGS_TARGET, RED_CHUNK, UPD_ITEMS, UPD_WG)
from clfluid.cl.launch import device_vector_width, work_group
from clfluid.cl.profile import read_back
from clfluid.cl.schedule import LaunchSchedule
from clfluid.sim.grid import Boundaries, Grid, ndrange
from clfluid.sim.reduce import Reducer
from clfluid.cl.checks import check_field

logger = logging.getLogger(__name__)

PRECONDITIONERS = ("multigrid", "jacobi", "none")
CYCLES = ("V", "W")
WARM_STARTS = ("previous", "extrapolate")

#: the coarsest multigrid level has at most this many cells (dense pseudo-inverse)
COARSEST_CELLS = 512
#: a visit of the level above the coarsest with at most this many cells runs as one
#: work-item (``coarse_visit``): launches there were dearer than their work
COARSE_VISIT_CELLS = 4096
#: a visit of the level above that one, with at most this many cells, runs as one
#: work-item too, with its visits of the level below inside (``coarse_visit2``)
COARSE_VISIT2_CELLS = 10000
#: damped-Jacobi weight of the multigrid smoother (6/7: best smoothing factor of
#: damped Jacobi for the 7-point Laplacian)
SMOOTHER_WEIGHT = 6.0 / 7.0
#: restriction R = RESTRICTION_SCALE * P^T
RESTRICTION_SCALE = 0.5

# mask bits (pressure.cl)
_M_FACES = 0x3F
_FACE_BITS = {"xlo": 0x01, "xhi": 0x02, "ylo": 0x04, "yhi": 0x08, "zlo": 0x10, "zhi": 0x20}


@dataclass(frozen=True)
class SolveStats:
    """Outcome of one :meth:`PressureSolver.project`.

    Attributes
    ----------
    iterations : int
        CG iterations done.
    residual : float
        Final relative residual ``||r||2 / ||b||2`` of CG's (recursively updated)
        residual; ``b = -div u`` before projection. 0 when ``b`` was 0.
    converged : bool
        ``residual <= tolerance`` reached within ``max_iterations``.
    max_divergence : float
        ``max |div u|`` over the fluid cells after projection (m/s: the sum of the
        face-velocity differences of a cell), measured on the projected field.
    """

    iterations: int
    residual: float
    converged: bool
    max_divergence: float


@dataclass
class MultigridLevel:
    """One grid of the multigrid hierarchy and its device buffers.

    Attributes
    ----------
    resolution : tuple of int
        ``(nx, ny, nz)`` of this level.
    flags : pyopencl.array.Array
        uint8 ``(nz, ny, nx)``, 0 fluid / 1 solid (coarse levels: fluid if any child is).
    mask : pyopencl.array.Array
        uint8 ``(nz, ny, nx)`` cell masks (bit layout in ``kernels/pressure.cl``).
    winv, sysf : pyopencl.array.Array
        float32 ``(nz, ny, nx)``: smoother weights ``w / diag`` and the system
        indicator (1 in the system, 0 outside).
    pw : pyopencl.array.Array or None
        float32 ``(nz, ny, nx)`` parent weights of the trilinear prolongation to this
        level (None on the coarsest level).
    b, x, t : pyopencl.array.Array or None
        float32 right-hand side, solution and scratch of the cycle on this level
        (None on the finest level, which uses CG's ``r``, ``z`` and one scratch).
    b2 : pyopencl.array.Array or None
        float32 right-hand side of the W-cycle's second visit.
    """

    resolution: tuple
    flags: object
    mask: object
    winv: object
    sysf: object
    pw: object = None
    b: object = None
    x: object = None
    t: object = None
    b2: object = None

    @property
    def shape(self):
        nx, ny, nz = self.resolution
        return (nz, ny, nx)

    @property
    def ncells(self) -> int:
        nx, ny, nz = self.resolution
        return nx * ny * nz

    @property
    def nd(self):
        """NDRange of a cell-wise kernel on this level."""
        return tuple(self.resolution)

    def prolong_nd(self, vw: int):
        """NDRange of ``prolong`` onto this level: ``vw`` fine-cell pairs a work-item
        (the last work-item of a row also does the last cell of an odd ``nx``)."""
        nx, ny, nz = self.resolution
        return (max(-(-(nx // 2) // vw), 1), ny, nz)

    def row_nd(self, vw: int):
        """NDRange of the explicit-vector kernels (``kernels/pressure.cl``): ``vw``
        cells of a row per work-item."""
        nx, ny, nz = self.resolution
        return (-(-nx // vw), ny, nz)


def level_resolutions(resolution, coarsest_cells: int = COARSEST_CELLS):
    """Resolutions ``(nx, ny, nz)`` of the multigrid levels, finest first.

    Each level halves every axis, rounding up, until a level has at most
    ``coarsest_cells`` cells (or halving stops shrinking it).
    """
    levels = [tuple(int(n) for n in resolution)]
    while math.prod(levels[-1]) > coarsest_cells:
        nxt = tuple((n + 1) // 2 for n in levels[-1])
        if nxt == levels[-1]:
            break
        levels.append(nxt)
    return levels


def operator_matrix(mask: np.ndarray) -> np.ndarray:
    """Dense ``L`` (float64, ``n x n``) from host cell masks (for the coarsest level)."""
    nz, ny, nx = mask.shape
    n = mask.size
    m = mask.astype(np.int64).ravel()
    a = np.zeros((n, n))
    idx = np.arange(n)
    a[idx, idx] = sum((m >> b) & 1 for b in range(6))
    i = idx % nx
    j = (idx // nx) % ny
    k = idx // (nx * ny)
    for bit, off, inside in ((0x02, 1, i < nx - 1), (0x08, nx, j < ny - 1), (0x20, nx * ny, k < nz - 1)):
        c = idx[inside & ((m & bit) != 0)]
        a[c, c + off] = -1.0
        a[c + off, c] = -1.0
    return a


def pseudo_inverse(a: np.ndarray) -> np.ndarray:
    """Symmetric pseudo-inverse (float32) of a symmetric positive semidefinite matrix:
    eigenvalues below ``1e-9 * max`` (the constants of sealed regions, the empty rows of
    cells outside the system) are dropped."""
    lam, vec = np.linalg.eigh(a)
    keep = lam > 1e-9 * max(lam.max(initial=0.0), 1.0)
    ainv = (vec[:, keep] / lam[keep]) @ vec[:, keep].T
    return (0.5 * (ainv + ainv.T)).astype(np.float32)


def _padded_rows(a: np.ndarray) -> np.ndarray:
    """``a`` with its rows zero-padded to a multiple of 8 columns (dense_solve)."""
    n = a.shape[0]
    out = np.zeros((n, (n + 7) // 8 * 8), np.float32)
    out[:, :n] = a
    return out


class PressureSolver:
    """Matrix-free MGPCG pressure projection on the MAC grid (see module docstring).

    Parameters
    ----------
    rt : clfluid.cl.runtime.Runtime
        OpenCL runtime.
    grid : Grid
        Resolution ``(nx, ny, nz)``; ``h`` is not used (everything is in grid units).
    boundaries : Boundaries
        Kinds of the six domain faces.
    flags : numpy.ndarray or pyopencl.array.Array, optional
        uint8 ``(nz, ny, nx)``: 0 fluid, nonzero solid. None: all fluid.
    tolerance : float
        Stop when ``||r||2 / ||b||2 <= tolerance``.
    max_iterations : int
        Iteration cap; reaching it returns ``converged=False``.
    preconditioner : {"multigrid", "jacobi", "none"}
    cycle : {"W", "V"}
        Multigrid cycle: "W" visits each coarse level twice per visit of the level
        above (fewer CG iterations), "V" once.
    smoother_weight : float
        Damped-Jacobi weight of the multigrid smoother, in (0, 1) (at 1 the V-cycle
        loses definiteness on the checkerboard mode).
    warm_start : {"previous", "extrapolate"}
        Initial guess: the last solution, or the linear extrapolation of the last two.
    reduction_layout : {"chunk", "group"} or None
        Layout of CG's dot products and of the solution update with its ``r.r``
        (:class:`~clfluid.sim.reduce.Reducer`); None: the device's default (chunk on a
        CPU). The two add in different orders, so their iterates differ in the last bits.

    Attributes
    ----------
    levels : list of MultigridLevel
        The hierarchy, finest first (only the finest for "jacobi"/"none").
    singular : bool
        No free face on an open domain face: pure Neumann (see module docstring).
    defines : dict
        The ``-D`` defines of its build of ``kernels/pressure.cl`` (boundary kinds, the
        vector width, ``CG_FP64``: CG's scalars in float64 where the device has
        ``cl_khr_fp64``, else float32).

    Notes
    -----
    CG runs on the device without a wait per iteration (``kernels/pressure.cl``, "CG's
    scalars"): the host enqueues as many iterations as the last solves needed, then
    one at a time, and reads CG's state once a batch. Iterations enqueued past CG's
    stop change nothing, so the result does not depend on how many were enqueued.
    """

    def __init__(self, rt, grid: Grid, boundaries: Boundaries, flags=None, *,
                 tolerance: float = 1e-4, max_iterations: int = 200,
                 preconditioner: str = "multigrid", cycle: str = "W",
                 smoother_weight: float = SMOOTHER_WEIGHT, warm_start: str = "previous",
                 reduction_layout: str | None = None):
        import pyopencl.array as cla

        if not isinstance(grid, Grid):
            raise TypeError(f"grid: expected a clfluid.sim.grid.Grid, got {type(grid).__name__}")
        if not isinstance(boundaries, Boundaries):
            raise TypeError(f"boundaries: expected a clfluid.sim.grid.Boundaries, got {type(boundaries).__name__}")
        if not (isinstance(tolerance, (int, float)) and 0.0 < tolerance < 1.0):
            raise ValueError(f"tolerance: expected a number in (0, 1), got {tolerance!r}")
        if not (isinstance(max_iterations, (int, np.integer)) and max_iterations >= 0):
            raise ValueError(f"max_iterations: expected an integer >= 0, got {max_iterations!r}")
        if preconditioner not in PRECONDITIONERS:
            raise ValueError(f"preconditioner: expected one of {PRECONDITIONERS}, got {preconditioner!r}")
        if cycle not in CYCLES:
            raise ValueError(f"cycle: expected one of {CYCLES}, got {cycle!r}")
        if not (isinstance(smoother_weight, (int, float)) and 0.0 < smoother_weight < 1.0):
            raise ValueError(f"smoother_weight: expected a number in (0, 1), got {smoother_weight!r}")
        if warm_start not in WARM_STARTS:
            raise ValueError(f"warm_start: expected one of {WARM_STARTS}, got {warm_start!r}")

        self.rt = rt
        self.grid = grid
        self.boundaries = boundaries
        self.tolerance = float(tolerance)
        self.max_iterations = int(max_iterations)
        self.preconditioner = preconditioner
        self.cycle = cycle
        self.smoother_weight = float(smoother_weight)
        self.warm_start = warm_start
        # samples per work-item of the explicit-vector restriction (kernels/common.h)
        self._vw = device_vector_width(rt.device)
        # CG's scalars in float64 on the device where it has cl_khr_fp64 (kernels/pressure.cl)
        fp64 = "cl_khr_fp64" in rt.device.extensions
        self.defines = dict(boundaries.defines(), VW=self._vw, CG_FP64=int(fp64))  # of its pressure.cl build
        self._ks = load_kernels(rt.context, "pressure", self.defines)
        self._reducer = Reducer(rt, layout=reduction_layout)

        q = rt.queue
        self._res = tuple(np.int32(n) for n in grid.resolution)
        self._nd = ndrange(grid.shape)
        nx, ny, nz = grid.resolution
        self._rnd = (-(-nx // self._vw), ny, nz)  # the explicit-vector kernels' NDRange
        shape = grid.shape
        self._phi = cla.zeros(q, shape, np.float32)
        self._b = cla.zeros(q, shape, np.float32)
        self._r = cla.zeros(q, shape, np.float32)
        self._z = cla.zeros(q, shape, np.float32)
        self._p = cla.zeros(q, shape, np.float32)
        self._q = cla.zeros(q, shape, np.float32)
        self._t = cla.zeros(q, shape, np.float32)  # multigrid scratch on the finest level
        # the solution before the last one ("extrapolate"); valid once a solve is done
        self._phi_prev = cla.zeros(q, shape, np.float32) if warm_start == "extrapolate" else None
        self._prev_valid = False
        block = RED_CHUNK if self._reducer.layout == "chunk" else UPD_WG * UPD_ITEMS
        ngroups = -(-grid.ncells // block)
        self._upd_part = cla.empty(q, (ngroups,), np.float32)  # partials of r.r
        # CG's scalars on the device: the vector the update kernels read, the state the
        # scalar kernels keep, and its host copy (read once a solve)
        self._cg = cla.zeros(q, (CG_SLOTS,), np.float32)
        self._cg_state = cla.zeros(q, (CGS_SLOTS,), np.float64 if fp64 else np.float32)
        self._cg_host = np.zeros(CGS_SLOTS, self._cg_state.dtype)
        self._cg_start = (np.zeros(CG_SLOTS, np.float32), np.zeros(CGS_SLOTS, self._cg_state.dtype))
        self._recent_iterations = []  # of the last solves: how many to enqueue before the first wait

        resolutions = level_resolutions(grid.resolution) if preconditioner == "multigrid" else [grid.resolution]
        self.levels = []
        for li, res in enumerate(resolutions):
            lshape = (res[2], res[1], res[0])
            lev = MultigridLevel(res, cla.empty(q, lshape, np.uint8), cla.empty(q, lshape, np.uint8),
                                 cla.empty(q, lshape, np.float32), cla.empty(q, lshape, np.float32))
            if li > 0:
                lev.b, lev.x, lev.t, lev.b2 = (cla.zeros(q, lshape, np.float32) for _ in range(4))
            if li < len(resolutions) - 1:
                lev.pw = cla.empty(q, lshape, np.float32)
            self.levels.append(lev)
        self._ainv = None
        self._schedule, self._schedule_key = None, None
        # the fused dots: a partial per work-item of the finest level's row kernels (one
        # float per VW cells), written by the kernels that produce the vectors
        # (divergence_residual_dots, update_search_dot and, when the cycle ends in a
        # finest-level sweep, jacobi_sweep_dots), reduced by the Reducer's sum
        items = int(np.prod(self._rnd))
        self._bb_items, self._rr_items, self._pq_items, self._rz_items, self._zs_items, self._dmax_items = (
            cla.zeros(q, (items,), np.float32) for _ in range(6))
        self._fused_rz = (preconditioner == "multigrid" and len(self.levels) > 1
                          and not self._visit_in_one(0))
        self.set_flags(flags)

    # --- configuration -------------------------------------------------------------
    def set_flags(self, flags=None) -> None:
        """Install new obstacle flags (rebuilds masks and the multigrid hierarchy).

        Parameters
        ----------
        flags : numpy.ndarray or pyopencl.array.Array, optional
            uint8 ``(nz, ny, nx)``: 0 fluid, nonzero solid. None: all fluid.

        Notes
        -----
        Also resets the warm start (``phi`` must be 0 on newly solid cells).
        """
        import pyopencl as cl
        import pyopencl.array as cla

        q = self.rt.queue
        shape = self.grid.shape
        lev0 = self.levels[0]
        if flags is None:
            lev0.flags.fill(np.uint8(0))
        elif isinstance(flags, cla.Array):
            check_field("flags", flags, shape, np.uint8)
            cl.enqueue_copy(q, lev0.flags.data, flags.data, byte_count=flags.nbytes)
        else:
            arr = np.asarray(flags)
            if arr.dtype != np.uint8:
                raise TypeError(f"flags: expected dtype uint8, got {arr.dtype}")
            if arr.shape != shape:
                raise ValueError(f"flags: expected shape {shape}, got {arr.shape}")
            lev0.flags.set(np.ascontiguousarray(arr))
        ks = self._ks
        for li, lev in enumerate(self.levels):
            if li > 0:
                fine = self.levels[li - 1]
                ks.coarsen_flags(q, lev.nd, work_group(lev.nd), fine.flags.data, lev.flags.data,
                                 *fine.resolution, *lev.resolution)
            ks.build_masks(q, lev.nd, work_group(lev.nd), lev.flags.data, lev.mask.data, *lev.resolution)
            ks.level_weights(q, lev.nd, work_group(lev.nd), lev.mask.data, lev.winv.data, lev.sysf.data,
                             self.smoother_weight, *lev.resolution)
        for fine, coarse in zip(self.levels[:-1], self.levels[1:]):
            ks.parent_weights(q, fine.nd, work_group(fine.nd), fine.mask.data, coarse.sysf.data, fine.pw.data,
                              *fine.resolution, *coarse.resolution)

        mask0 = lev0.mask.get()
        self._n_system = int(np.count_nonzero(mask0 & _M_FACES))
        # open ghost bits sit on the domain faces only
        ghosts = ((mask0[:, :, 0] & _FACE_BITS["xlo"]).any() or (mask0[:, :, -1] & _FACE_BITS["xhi"]).any()
                  or (mask0[:, 0, :] & _FACE_BITS["ylo"]).any() or (mask0[:, -1, :] & _FACE_BITS["yhi"]).any()
                  or (mask0[0] & _FACE_BITS["zlo"]).any() or (mask0[-1] & _FACE_BITS["zhi"]).any())
        self.singular = not ghosts
        if self.preconditioner == "multigrid":
            cmask = mask0 if len(self.levels) == 1 else self.levels[-1].mask.get()
            self._ainv = cla.to_device(q, _padded_rows(pseudo_inverse(operator_matrix(cmask))))
        self._schedule = None  # bound to the old coarsest inverse
        logger.debug("pressure: %d system cells of %d, singular=%s, levels %s", self._n_system,
                     self.grid.ncells, self.singular, [lv.resolution for lv in self.levels])
        self.reset()

    def reset(self) -> None:
        """Forget the warm start: the next solve starts from ``phi = 0``."""
        self._phi.fill(np.float32(0))
        if self._phi_prev is not None:
            self._phi_prev.fill(np.float32(0))
        self._prev_valid = False

    @property
    def phi(self):
        """float32 ``(nz, ny, nx)`` device array: the last solution ``p dt / (rho h)``
        (m/s), 0 outside the system. Read it; writing it changes the warm start."""
        return self._phi

    def warm_start_state(self) -> np.ndarray:
        """Host copy of the warm start, for checkpoints: ``phi``, float32
        ``(nz, ny, nx)``; with ``warm_start="extrapolate"`` the stack ``(2, nz, ny, nx)``
        of ``phi`` and the solution before it."""
        phi = self._phi.get()
        if self._phi_prev is None:
            return phi
        return np.stack([phi, self._phi_prev.get() if self._prev_valid else phi])

    def load_warm_start_state(self, state) -> None:
        """Restore the warm start from :meth:`warm_start_state` (resumes bit-identically).

        Accepts ``(nz, ny, nx)`` or, for "extrapolate", ``(2, nz, ny, nx)``; a single
        field there stands for both solutions. Values outside the system are set to 0.
        """
        arr = np.asarray(state)
        shape = self.grid.shape
        if arr.shape == shape:
            arr = arr[None]
        if arr.shape[1:] != shape or arr.shape[0] not in (1, 2) or (arr.shape[0] == 2 and self._phi_prev is None):
            expected = f"{shape}" + (f" or {(2, *shape)}" if self._phi_prev is not None else "")
            raise ValueError(f"state: expected shape {expected}, got {np.asarray(state).shape}")
        system = (self.levels[0].mask.get() & _M_FACES) != 0
        fields = [np.ascontiguousarray(np.where(system, a, 0), dtype=np.float32) for a in arr]
        self._phi.set(fields[0])
        if self._phi_prev is not None:
            self._phi_prev.set(fields[-1])
            self._prev_valid = True

    # --- public helpers -------------------------------------------------------------
    def _check_velocity(self, u, v, w):
        g = self.grid
        check_field("u", u, g.u_shape)
        check_field("v", v, g.v_shape)
        check_field("w", w, g.w_shape)

    def _out(self, out, shape=None):
        import pyopencl.array as cla

        shape = self.grid.shape if shape is None else shape
        if out is None:
            return cla.empty(self.rt.queue, shape, np.float32)
        check_field("out", out, shape)
        return out

    def divergence(self, u, v, w, *, out=None):
        """Cell divergence ``(u[i+1]-u[i]) + (v[j+1]-v[j]) + (w[k+1]-w[k])``.

        Parameters
        ----------
        u, v, w : pyopencl.array.Array
            float32 face velocities (m/s), shapes ``grid.u_shape``, ``v_shape``,
            ``w_shape``.
        out : pyopencl.array.Array, optional
            float32 ``(nz, ny, nx)``.

        Returns
        -------
        out : pyopencl.array.Array
            float32 ``(nz, ny, nx)`` (m/s per cell); 0 on solid cells.
        """
        self._check_velocity(u, v, w)
        out = self._out(out)
        self._ks.divergence(self.rt.queue, self._rnd, work_group(self._rnd), u.data, v.data, w.data,
                            self.levels[0].mask.data, out.data, *self._res)
        return out

    def max_divergence(self, u, v, w) -> float:
        """``max |div|`` over the fluid cells (m/s), see :meth:`divergence`: each
        work-item's maximum (``divergence_max``), then the maximum of those."""
        self._check_velocity(u, v, w)
        self._ks.divergence_max(self.rt.queue, self._rnd, work_group(self._rnd), u.data, v.data, w.data,
                                self.levels[0].mask.data, self._dmax_items.data, *self._res)
        return self._reducer.max_abs(self._dmax_items)

    def apply_operator(self, x, *, out=None):
        """``L x`` (7-point negative Laplacian with the solver's boundary rules).

        Parameters
        ----------
        x : pyopencl.array.Array
            float32 ``(nz, ny, nx)``; must be 0 outside the system (solid cells).
        out : pyopencl.array.Array, optional

        Returns
        -------
        out : pyopencl.array.Array
            float32 ``(nz, ny, nx)``.
        """
        check_field("x", x, self.grid.shape)
        out = self._out(out)
        self._ks.apply_operator(self.rt.queue, self._rnd, work_group(self._rnd), x.data, self.levels[0].mask.data,
                                out.data, *self._res)
        return out

    def apply_preconditioner(self, r, *, out=None):
        """``z = M^-1 r`` for the configured preconditioner (one V-cycle for multigrid).

        Parameters
        ----------
        r : pyopencl.array.Array
            float32 ``(nz, ny, nx)``, 0 outside the system.
        out : pyopencl.array.Array, optional
            Must not be ``r``.

        Returns
        -------
        out : pyopencl.array.Array
            float32 ``(nz, ny, nx)``, 0 outside the system.
        """
        check_field("r", r, self.grid.shape)
        out = self._out(out)
        if out is r:
            raise ValueError("out: must not be the input r")
        self._precondition(r, out)
        return out

    # --- preconditioners ------------------------------------------------------------
    def _precondition(self, r, z):
        """z = M^-1 r."""
        import pyopencl as cl

        q = self.rt.queue
        ks = self._ks
        if self.preconditioner == "none":
            cl.enqueue_copy(q, z.data, r.data, byte_count=r.nbytes)
            return
        if self.preconditioner == "jacobi":
            ks.jacobi_precondition(q, self._nd, work_group(self._nd), r.data, self.levels[0].mask.data, z.data,
                                   *self._res)
            return
        if len(self.levels) == 1:  # tiny grid: the dense solve is the whole preconditioner
            self._dense_solve(r, z)
        elif r is self._r and z is self._z:  # CG's own vectors: the bound cycle
            self._cycle_schedule().enqueue(self.rt.queue)
        else:
            self._cycle(0, r, z)

    def _cycle_schedule(self):
        """The multigrid cycle from CG's r into z as a :class:`LaunchSchedule` (its ~100
        launches bound once: on the coarse levels the host's per-launch cost exceeded the
        device's); rebuilt when the cycle or the smoother weight change, and dropped by
        :meth:`set_flags` (new coarsest inverse)."""
        key = (self.cycle, self.smoother_weight)
        if self._schedule is None or self._schedule_key != key:
            ks = self._ks
            try:
                self._schedule = LaunchSchedule(ks, lambda rec: self._cycle_with(rec, 0, self._r, self._z))
                # (with the fused dots when the cycle ends in a finest-level sweep: _cycle_with)
            finally:
                self._ks = ks
            self._schedule_key = key
        return self._schedule

    def _cycle_with(self, kernels, li, b, x):
        """_cycle with ``kernels`` standing in for the program (LaunchSchedule), CG's
        r into z with the fused dots where the cycle allows them."""
        self._ks = kernels
        self._cycle(li, b, x, dots=self._fused_rz)

    def _dense_solve(self, b, x):
        n = self.levels[-1].ncells
        self._ks.dense_solve(self.rt.queue, (self._ainv.shape[1] // 8,), None, self._ainv.data,
                             b.data, x.data, n, self._ainv.shape[1])

    def _cycle(self, li, b, x, accumulate=False, dots=False):
        """Multigrid cycle on level li: x ~= L^-1 b (see the module docstring);
        ``accumulate``: x += that instead; ``dots`` (the finest level, CG's own r and z):
        the last sweep also writes the partials of b.x and sum(x) (jacobi_sweep_dots)."""
        q = self.rt.queue
        ks = self._ks
        levels = self.levels
        if li == len(levels) - 1:  # (never with accumulate: see the W-cycle test below)
            self._dense_solve(b, x)
            return
        fine, coarse = levels[li], levels[li + 1]
        t = self._t if li == 0 else fine.t
        omega = self.smoother_weight
        if self._visit_in_one(li):
            self._coarse_visit(li, b, x, accumulate=accumulate, twice=False)
            return
        if self._visit2_in_one(li):
            self._coarse_visit2(li, b, x, accumulate=accumulate, twice=False)
            return
        fnd = fine.row_nd(self._vw)
        ks.smoothed_residual(q, fnd, work_group(fnd), b.data, fine.winv.data, fine.mask.data, t.data,
                             *fine.resolution, omega)
        rnd = coarse.row_nd(self._vw)
        ks.restrict_residual(q, rnd, work_group(rnd), t.data, fine.pw.data, coarse.sysf.data,
                             coarse.b.data, *fine.resolution, *coarse.resolution, RESTRICTION_SCALE)
        # W: a second coarse correction, x_c += cycle(b_c - L_c x_c)
        second = self.cycle == "W" and li + 1 < len(levels) - 1
        if self._visit_in_one(li + 1):
            self._coarse_visit(li + 1, coarse.b, coarse.x, accumulate=False, twice=second)
        elif self._visit2_in_one(li + 1):
            self._coarse_visit2(li + 1, coarse.b, coarse.x, accumulate=False, twice=second)
        else:
            self._cycle(li + 1, coarse.b, coarse.x)
            if second:
                cnd = coarse.row_nd(self._vw)
                ks.residual(q, cnd, work_group(cnd), coarse.b.data, coarse.x.data, coarse.mask.data,
                            coarse.b2.data, *coarse.resolution)
                self._cycle(li + 1, coarse.b2, coarse.x, accumulate=True)
        args = (b.data, fine.winv.data, fine.mask.data, fine.pw.data, coarse.x.data, t.data,
                *fine.resolution, *coarse.resolution)
        pnd = fine.prolong_nd(self._vw)
        ks.prolong(q, pnd, work_group(pnd), *args)
        if dots:
            ks.jacobi_sweep_dots(q, fnd, work_group(fnd), t.data, b.data, fine.winv.data, fine.mask.data,
                                 x.data, self._rz_items.data, self._zs_items.data, *fine.resolution)
            return
        sweep = ks.jacobi_sweep_add if accumulate else ks.jacobi_sweep
        sweep(q, fnd, work_group(fnd), t.data, b.data, fine.winv.data, fine.mask.data,
              x.data, *fine.resolution)

    def _visit_in_one(self, li) -> bool:
        """Whether a visit of level li runs as one work-item (coarse_visit): li is the
        level above the coarsest and small."""
        return li == len(self.levels) - 2 and self.levels[li].ncells <= COARSE_VISIT_CELLS

    def _visit2_in_one(self, li) -> bool:
        """Whether a visit of level li runs as one work-item with its visits of the
        level below (coarse_visit2): li is two above the coarsest, small, and the level
        below it runs as one work-item itself. Not the finest level (the CG's dots
        come from its last sweep, and its visit is not repeated)."""
        return (li > 0 and li == len(self.levels) - 3 and self.levels[li].ncells <= COARSE_VISIT2_CELLS
                and self._visit_in_one(li + 1))

    def _coarse_visit2(self, li, b, x, *, accumulate, twice):
        """The visit of level li (two above the coarsest) in one launch, with the
        W-cycle's visits of the level below; ``twice``: its own second, accumulating
        visit on ``b - L x`` as well."""
        f, m, c = self.levels[li], self.levels[li + 1], self.levels[li + 2]
        twice_m = self.cycle == "W"       # (li + 1 < len(levels) - 1: the level below is not the coarsest)
        self._ks.coarse_visit2(self.rt.queue, (1,), (1,), b.data, x.data, f.t.data, f.winv.data, f.mask.data,
                               f.pw.data, f.b2.data, m.sysf.data, m.b.data, m.x.data, m.t.data, m.winv.data,
                               m.mask.data, m.pw.data, m.b2.data, c.sysf.data, c.b.data, c.x.data,
                               self._ainv.data, *f.resolution, *m.resolution, *c.resolution,
                               self.smoother_weight, RESTRICTION_SCALE, self._ainv.shape[1], int(accumulate),
                               int(twice), int(twice_m))

    def _coarse_visit(self, li, b, x, *, accumulate, twice):
        """The visit of level li (above the coarsest) in one launch; ``twice``: the
        W-cycle's second, accumulating visit on ``b - L x`` as well."""
        fine, coarse = self.levels[li], self.levels[li + 1]
        t = self._t if li == 0 else fine.t
        b2 = fine.b2 if fine.b2 is not None else t  # (twice is only asked on coarse levels)
        self._ks.coarse_visit(self.rt.queue, (1,), (1,), b.data, x.data, t.data, fine.winv.data,
                              fine.mask.data, fine.pw.data, coarse.sysf.data, coarse.b.data, coarse.x.data,
                              self._ainv.data, b2.data, *fine.resolution, *coarse.resolution,
                              self.smoother_weight, RESTRICTION_SCALE, self._ainv.shape[1], int(accumulate),
                              int(twice))

    # --- the projection -------------------------------------------------------------
    def _enqueue_update_solution(self):
        """phi += alpha p, r -= alpha q with alpha from CG's scalars (nothing once CG has
        stopped), and the partials of r.r into ``_upd_part``."""
        q = self.rt.queue
        n = self.grid.ncells
        ngroups = self._upd_part.size
        args = (self._p.data, self._q.data, self._phi.data, self._r.data, self._cg.data, self._upd_part.data, n)
        if self._reducer.layout == "chunk":
            self._ks.update_solution_chunk(q, (ngroups,), None, *args)
        else:
            full = n // (UPD_WG * UPD_ITEMS)  # groups wholly inside the n cells, then the partial one
            if full:
                self._ks.update_solution_full(q, (full * UPD_WG,), (UPD_WG,), *args, 0)
            if ngroups > full:
                self._ks.update_solution(q, (UPD_WG,), (UPD_WG,), *args, full)

    def _enqueue_iteration(self, first: bool) -> None:
        """One CG iteration, its scalars computed on the device (``kernels/pressure.cl``,
        "CG's scalars"): nothing in it waits for the device. Its r.r is checked by the
        next iteration's ``cg_search``, or by the ``cg_check`` that ends a batch."""
        q, ks, red = self.rt.queue, self._ks, self._reducer
        r, p, qv, st, cg = self._r, self._p, self._q, self._cg_state.data, self._cg.data
        none = self.preconditioner == "none"
        z = r if none else self._z
        if not none:
            self._precondition(r, z)
        # the partials of r.z and sum(z): from the cycle's last sweep (the fused dots: multigrid
        # only) or a pass of their own
        fused = self._fused_rz
        singular = self.singular and self._n_system > 0
        if none:
            rz_part, n_rz = self._upd_part.data, 0
        elif fused:
            rz_part, n_rz = red.partial_sum(self._rz_items, slot=10)
        else:
            rz_part, n_rz = red.partial_dot(r, z, slot=10)
        if not singular:
            z_part, n_z = self._upd_part.data, 0
        else:
            z_part, n_z = red.partial_sum(self._zs_items if fused else z, slot=11)
        n_rr = self._upd_part.size
        ks.cg_search(q, (1,), None, self._upd_part.data, n_rr, rz_part, n_rz, z_part, n_z, self._n_system,
                     int(first), st, cg)
        ks.update_search_dot(q, self._rnd, work_group(self._rnd), z.data, self.levels[0].mask.data, p.data,
                             qv.data, self._pq_items.data, cg, int(first), *self._res)
        pq_part, n_pq = red.partial_sum(self._pq_items, slot=12)
        ks.cg_alpha(q, (1,), None, pq_part, n_pq, st, cg)
        self._enqueue_update_solution()

    def _conjugate_gradient(self, rr: float, target: float):
        """CG from the residual in ``r`` (``r.r = rr``) until ``sqrt(r.r) <= target``, a
        breakdown or ``max_iterations``: returns (iterations, r.r, converged).

        The iterations are enqueued without waiting: as many as the last solves needed
        (the fewest of the last two), then one at a time, the state read after each
        batch. Iterations enqueued past CG's stop change nothing (CG's scalars tell the
        update kernels to skip), so the result does not depend on how many were."""
        import pyopencl as cl

        q = self.rt.queue
        cg0, st0 = self._cg_start
        st0[:] = 0
        st0[CGS_RR], st0[CGS_TARGET] = rr, target
        cl.enqueue_copy(q, self._cg.data, cg0, is_blocking=False)
        cl.enqueue_copy(q, self._cg_state.data, st0, is_blocking=False)
        st = self._cg_host
        batch = min(min(self._recent_iterations, default=1) or 1, self.max_iterations)
        enqueued = 0
        while True:
            for _ in range(batch):
                self._enqueue_iteration(first=enqueued == 0)
                enqueued += 1
            self._ks.cg_check(q, (1,), None, self._upd_part.data, self._upd_part.size, self._cg_state.data,
                              self._cg.data)
            read_back(q, st, self._cg_state.data)
            if st[CGS_CONVERGED] or st[CGS_BREAKDOWN] or enqueued >= self.max_iterations:
                break
            batch = 1
        it = int(st[CGS_ITERATIONS])
        if st[CGS_BREAKDOWN]:
            logger.debug("pressure CG breakdown at iteration %d (rounding level reached)", it)
        self._recent_iterations = [*self._recent_iterations[-1:], it]
        return it, float(st[CGS_RR]), bool(st[CGS_CONVERGED])

    def _divergence_residual(self, u, v, w):
        """b = -div u, r = b - L phi and their squared norms, from the partials the same
        pass writes (one blocking read-back for both)."""
        self._ks.divergence_residual_dots(self.rt.queue, self._rnd, work_group(self._rnd), u.data, v.data, w.data,
                                          self.levels[0].mask.data, self._phi.data, self._b.data, self._r.data,
                                          self._bb_items.data, self._rr_items.data, *self._res)
        return tuple(self._reducer.sum_each([self._bb_items, self._rr_items]))

    def _residual(self, u, v, w):
        """b = -div u, r = b - L phi (after the warm-start check and the pure-Neumann
        projection); returns (b.b, r.r)."""
        import pyopencl as cl

        q = self.rt.queue
        red = self._reducer
        mask = self.levels[0].mask
        bb, rr = self._divergence_residual(u, v, w)
        if rr > bb and self._phi_prev is not None and self._prev_valid:
            # the extrapolated guess is worse than zero: try the plain previous solution
            cl.enqueue_copy(q, self._phi.data, self._phi_prev.data, byte_count=self._phi.nbytes)
            _, rr = self._divergence_residual(u, v, w)
        if rr > bb:  # the warm start is worse than starting from zero
            self._phi.fill(np.float32(0))
            cl.enqueue_copy(q, self._r.data, self._b.data, byte_count=self._b.nbytes)
            rr = bb
        if self.singular and self._n_system:
            # sum(L phi) = 0 without open faces, so sum(r) = sum(b)
            mean = red.sum(self._b) / self._n_system
            self._ks.add_on_system(q, self._nd, work_group(self._nd), self._r.data, mask.data, -mean, *self._res)
            bb = max(bb - self._n_system * mean * mean, 0.0)
            rr = red.dot(self._r, self._r)
        return bb, rr

    def project(self, u, v, w) -> SolveStats:
        """Make ``(u, v, w)`` discretely divergence-free on the fluid cells, in place.

        Parameters
        ----------
        u, v, w : pyopencl.array.Array
            float32 face velocities (m/s), shapes ``grid.u_shape``, ``grid.v_shape``,
            ``grid.w_shape``; modified in place on the free faces only.

        Returns
        -------
        SolveStats
        """
        self._check_velocity(u, v, w)
        q = self.rt.queue
        ks = self._ks
        mask = self.levels[0].mask
        if self._phi_prev is not None and self._prev_valid:
            ks.extrapolate_guess(q, self._nd, work_group(self._nd), self._phi.data, self._phi_prev.data,
                                 *self._res)
        bb, rr = self._residual(u, v, w)
        bnorm = math.sqrt(bb)
        target = self.tolerance * bnorm
        it = 0
        converged = bb == 0.0 or math.sqrt(rr) <= target
        if not converged and self.max_iterations > 0:
            it, rr, converged = self._conjugate_gradient(rr, target)
        ks.subtract_gradient(q, self._rnd, work_group(self._rnd), u.data, v.data, w.data, mask.data,
                             self._phi.data, *self._res)
        if self._phi_prev is not None and not self._prev_valid:
            # after the first solve the only history is this solution: guess it next time
            import pyopencl as cl

            cl.enqueue_copy(q, self._phi_prev.data, self._phi.data, byte_count=self._phi.nbytes)
            self._prev_valid = True
        dmax = self.max_divergence(u, v, w)
        residual = math.sqrt(rr) / bnorm if bnorm > 0.0 else 0.0
        return SolveStats(iterations=it, residual=residual, converged=bool(converged),
                          max_divergence=float(dmax))
