"""Guided in-betweens: a coarse simulation of the target parameter sets the large-scale
smoke, the deformed and blended inputs add the fine structure (issue 21).

An in-between of a sparse pair cannot know where the in-between parameter's plume goes
nor how much of its smoke is still in the box; a simulation of that parameter on a
coarser grid over the same box (the *guide*, a fraction of a full simulation's cost)
knows both, and lacks the fine structure the inputs have. Per output frame, on the
device (``kernels/guide.cl``), with ``I`` the in-between and ``g`` the guide frame of the
same simulated time (two guide frames blended linearly where the time falls between):

    out = max(0, R g + a (R g - R G_s g) + lam (I - G_d I) (R G_d g + eps) / (G_d I + eps))

then scaled to the guide frame's mass. ``R`` resamples trilinearly from the guide's grid
onto the inputs' (cell centres mapped box to box, the edge values continued). ``G_s``,
``G_d`` are Gaussian blurs of ``s`` = :data:`SHARPEN_SIGMA` and ``d`` = :data:`DETAIL_SIGMA`
cells of the inputs' grid (those of ``g`` run on the guide's own grid, in its cells, a
few times fewer of them). ``R g + a (R g - R G_s g)`` is an unsharp mask that gives back
contrast the coarse grid smoothed away; the last term is the in-between's structure
finer than ``d``, scaled by the ratio of the guide's smoke to the in-between's around
it, so the detail sits where the guide puts the smoke; ``eps`` is :data:`EPS_FRACTION`
of the guide frame's largest density. Nothing is negative, the mass is the guide's, and
with ``lam = 0`` the in-between does not matter.

The weights default to the guide's coarseness ``c = h_guide / h - 1`` (0.5625 for the
(64, 64, 32) guide of the paper's wind grid): ``a = SHARPEN_PER_COARSENESS * c`` and
``lam = min(1, c)``; ``SHARPEN_PER_COARSENESS`` was fitted on the wind case (an offline
sweep, docs/validation.md "Guided in-betweens", which has the scores).
"""

from __future__ import annotations

import math
import time as _time

import numpy as np

from clfluid.cl import load_kernels
from clfluid.cl.launch import device_vector_width, work_group
from clfluid.config.loader import ConfigError
from clfluid.deform import speed as speed_mod
from clfluid.deform.sequences import InputSequence
from clfluid.io.pipeline import FrameReader, SerialReader
from clfluid.io.run_folder import RUN_JSON, split_index
from clfluid.sim.reduce import Reducer

#: sigma (cells of the inputs' grid) of the blur whose difference sharpens the guide
SHARPEN_SIGMA = 1.5
#: sigma (cells) below which the in-between's structure is the detail added
DETAIL_SIGMA = 1.0
#: the default sharpening per unit of coarseness (h_guide / h - 1), fitted on the wind case
SHARPEN_PER_COARSENESS = 1.8
#: guide frames read (and blended) ahead of the frame loop
PREFETCH_DEPTH = 4
#: eps of the ratio, as a fraction of the guide frame's largest density
EPS_FRACTION = 1e-3
#: the blur's taps reach int(TRUNCATE * sigma + 0.5) cells (scipy.ndimage's default)
TRUNCATE = 4.0


def gaussian_weights(sigma: float) -> np.ndarray:
    """The normalised taps of a 1D Gaussian of ``sigma`` cells, radius
    ``int(TRUNCATE * sigma + 0.5)`` (scipy.ndimage.gaussian_filter1d's)."""
    if not (isinstance(sigma, (int, float)) and sigma > 0 and math.isfinite(sigma)):
        raise ValueError(f"sigma: expected a positive number of cells, got {sigma!r}")
    radius = int(TRUNCATE * float(sigma) + 0.5)
    x = np.arange(-radius, radius + 1, dtype=np.float64)
    w = np.exp(-0.5 * (x / sigma) ** 2)
    return (w / w.sum()).astype(np.float32)


def default_weights(coarseness: float, sharpen=None, detail=None):
    """``(a, lam)``: the configured ones, or those of the guide's ``coarseness``
    (``h_guide / h - 1``): ``a = SHARPEN_PER_COARSENESS * coarseness``, ``lam = min(1,
    coarseness)``."""
    a = SHARPEN_PER_COARSENESS * coarseness if sharpen is None else float(sharpen)
    lam = min(1.0, coarseness) if detail is None else float(detail)
    return a, lam


class GuideKernels:
    """``kernels/guide.cl``: separable Gaussian blurs of fields of any grid, and the
    combination of a guide with an in-between."""

    def __init__(self, rt):
        self.rt = rt
        self._vw = device_vector_width(rt.device)   # cells a work-item (common.h's row kernels)
        self._ks = load_kernels(rt.context, "guide", {"RADIUS": 0, "VW": self._vw})
        self._tmp = {}
        self._blurs = {}

    @staticmethod
    def _check_reach(sigma, w, shape):
        """Refuse a blur of taps ``w`` (of ``sigma``) that reaches past what ``shape`` reflects."""
        radius = (w.size - 1) // 2
        if radius >= min(shape):
            raise ValueError(f"sigma: a blur of {sigma:g} cells reaches {radius} cells, more than a grid of "
                             f"{shape[::-1]} cells can reflect at its smallest side")

    def _blur_of(self, sigma, shape):
        """(kernels built for the radius of ``sigma``, its weights on the device)"""
        import pyopencl.array as cla

        if sigma not in self._blurs:
            w = gaussian_weights(sigma)
            self._blurs[sigma] = (load_kernels(self.rt.context, "guide", {"RADIUS": (w.size - 1) // 2, "VW": self._vw}),
                                  cla.to_device(self.rt.queue, w))
        ks, w = self._blurs[sigma]
        self._check_reach(sigma, w, shape)
        return ks, w

    def _pair_of(self, sigmas, shape):
        """(kernels built for the radii of the two ``sigmas``, their weights on the device)"""
        import pyopencl.array as cla

        key = tuple(float(s) for s in sigmas)
        if key not in self._blurs:
            ws = [gaussian_weights(s) for s in key]
            radii = [(w.size - 1) // 2 for w in ws]
            self._blurs[key] = (load_kernels(self.rt.context, "guide", {"RADIUS": radii[0], "RADIUS2": radii[1],
                                                                         "VW": self._vw}),
                                [cla.to_device(self.rt.queue, w) for w in ws])
        ks, ws = self._blurs[key]
        for sigma, w in zip(key, ws):
            self._check_reach(sigma, w, shape)
        return ks, ws

    def _scratch(self, shape, n=1):
        import pyopencl.array as cla

        if len(self._tmp.get(shape, ())) < n:
            self._tmp[shape] = [cla.empty(self.rt.queue, shape, np.float32) for _ in range(n)]
        return self._tmp[shape]

    def _row_launch(self, shape):
        nz, ny, nx = shape
        rnd = (-(-nx // self._vw), ny, nz)
        return rnd, work_group(rnd), (np.int32(nx), np.int32(ny), np.int32(nz))

    def blur(self, a, sigma, out, *, unsharp=None):
        """``out`` = ``a`` (nz, ny, nx) blurred by a Gaussian of ``sigma`` cells along x, y
        and z, reflected at the faces (``a`` and ``out`` distinct). With ``unsharp`` = a
        number ``s``, ``out`` is the unsharp mask ``a + s (a - blur(a))`` instead."""
        ks, w = self._blur_of(sigma, a.shape)
        tmp = self._scratch(a.shape)[0]
        rnd, wg, res = self._row_launch(a.shape)
        q = self.rt.queue
        ks.blur_x(q, rnd, wg, a.data, out.data, w.data, *res)
        ks.blur_y(q, rnd, wg, out.data, tmp.data, w.data, *res)
        if unsharp is None:
            ks.blur_z(q, rnd, wg, tmp.data, out.data, w.data, *res)
        else:
            ks.blur_z_unsharp(q, rnd, wg, tmp.data, a.data, out.data, w.data, np.float32(unsharp), *res)
        return out

    def blur_pair(self, a, sigmas, unsharp, out1, out2):
        """Both blurs of a guide frame in the same passes, the same values as :meth:`blur`
        gives each: ``out1`` = ``blur(a, sigmas[0], unsharp=unsharp)``, ``out2`` =
        ``blur(a, sigmas[1])`` (``sigmas[1] <= sigmas[0]``)."""
        if not sigmas[1] <= sigmas[0]:
            raise ValueError(f"sigmas: expected the second no wider than the first, got {sigmas}")
        ks, (w1, w2) = self._pair_of(sigmas, a.shape)
        t1, t2 = self._scratch(a.shape, 2)[:2]
        rnd, wg, res = self._row_launch(a.shape)
        q = self.rt.queue
        ks.blur_pair_x(q, rnd, wg, a.data, out1.data, out2.data, w1.data, w2.data, *res)
        ks.blur_pair_y(q, rnd, wg, out1.data, out2.data, t1.data, t2.data, w1.data, w2.data, *res)
        ks.blur_pair_z_unsharp(q, rnd, wg, t1.data, t2.data, a.data, out1.data, out2.data, w1.data, w2.data,
                               np.float32(unsharp), *res)
        return out1, out2

    def blur_xy(self, a, sigma, out):
        """The first two passes (x, y) of :meth:`blur` into ``out``; :meth:`combine` does
        the third, along z."""
        ks, w = self._blur_of(sigma, a.shape)
        tmp = self._scratch(a.shape)[0]
        rnd, wg, res = self._row_launch(a.shape)
        ks.blur_x(self.rt.queue, rnd, wg, a.data, tmp.data, w.data, *res)
        ks.blur_y(self.rt.queue, rnd, wg, tmp.data, out.data, w.data, *res)
        return out

    def resample_pair_xy(self, coarse1, coarse2, fine_shape, tmp1, tmp2, out1, out2):
        """The first two passes of the trilinear resampling of ``coarse1`` and ``coarse2``
        (nzc, nyc, nxc) onto a grid of ``fine_shape`` over the same box: ``tmp1``, ``tmp2``
        (nzc, nyc, nx), then ``out1``, ``out2`` (nzc, ny, nx); :meth:`combine` does the
        third, along z."""
        nzc, nyc, nxc = coarse1.shape
        _, ny, nx = fine_shape
        q, rows = self.rt.queue, -(-nx // self._vw)
        nd = (rows, nyc, nzc)
        self._ks.resample_pair_x(q, nd, work_group(nd), coarse1.data, coarse2.data, np.int32(nxc), tmp1.data,
                                 tmp2.data, np.int32(nx), np.int32(nyc), np.int32(nzc))
        nd = (rows, ny, nzc)
        self._ks.resample_pair_y(q, nd, work_group(nd), tmp1.data, tmp2.data, np.int32(nyc), out1.data,
                                 out2.data, np.int32(nx), np.int32(ny), np.int32(nzc))
        return out1, out2

    def combine(self, h, gd, inbetween, ixy, out, lam, eps, sigma=DETAIL_SIGMA):
        """``out = max(0, R h + lam (I - id) (R gd + eps) / (id + eps))``: ``h`` (the
        guide's unsharp mask) and ``gd`` after :meth:`resample_pair_xy` (nzc, ny, nx);
        ``ixy`` the in-between blurred by ``sigma`` along x and y (:meth:`blur_xy`), whose
        blur along z, ``id``, is taken here; the rest on the grid of ``inbetween``."""
        ks, w = self._blur_of(sigma, inbetween.shape)
        nzc = h.shape[0]
        rnd, wg, (nx, ny, nz) = self._row_launch(inbetween.shape)
        ks.combine_guided(self.rt.queue, rnd, wg, h.data, gd.data, np.int32(nzc), inbetween.data, ixy.data,
                          w.data, out.data, np.float32(lam), np.float32(eps), nx, ny, nz)
        return out

    def mass_factor(self, part, n, target, factor):
        """``factor[0] = target / sum(part[:n])`` on the device (1 where the sum is not
        positive)."""
        self._ks.mass_factor(self.rt.queue, (1,), None, part, n, float(target), factor.data)
        return factor

    def scale_into(self, a, out, factor):
        """``out = factor[0] a``, ``factor`` a device array."""
        nz, ny, nx = a.shape
        nd = (-(-nx // self._vw), ny, nz)
        self._ks.scale_into(self.rt.queue, nd, work_group(nd), a.data, out.data, factor.data, nx, ny, nz)
        return out


class Guide:
    """The guide run of an interpolation, combined with each in-between frame.

    Parameters
    ----------
    run_dir : path
        A simulation run folder: the target parameter on a coarser grid over the same box.
    rt : Runtime
    shape, cell_size : the inputs' array shape ``(nz, ny, nx)`` and cell size (m).
    sharpen, detail : float or None
        ``a`` and ``lam`` of the module docstring (None: from the guide's coarseness).
    src : str
        The config file, for error messages.
    """

    def __init__(self, run_dir, rt, shape, cell_size, *, sharpen=None, detail=None, src="<config>"):
        import pyopencl.array as cla

        self.seq = InputSequence(run_dir, "guide", src)
        self.dir = self.seq.dir
        rec = self.seq.record
        self.interval = self.seq.frame_interval()
        if rec.get("kind") != "simulation" or self.interval is None:
            raise ConfigError(src, "inputs.guide", f"{self.dir}: expected a simulation's run folder, got a "
                                                  f"{rec.get('kind')!r} run")
        try:
            self.h = float(rec["config"]["grid"]["cell_size"])
        except (KeyError, TypeError, ValueError):
            raise ConfigError(src, "inputs.guide", f"{self.dir}/{RUN_JSON} records no grid.cell_size") from None
        self.n = len(self.seq)
        self.coarse_shape = tuple(self.seq.shape)
        fine = np.asarray(shape[::-1], np.float64) * cell_size
        box = np.asarray(self.coarse_shape[::-1], np.float64) * self.h
        if np.any(np.abs(box - fine) > 0.5 * self.h):
            raise ConfigError(src, "inputs.guide",
                              f"{self.dir}: the guide must cover the inputs' box, "
                              f"{' x '.join(f'{v:g}' for v in fine)} m; got {' x '.join(f'{v:g}' for v in box)} m "
                              f"({self.coarse_shape[::-1]} cells of {self.h:g} m)")
        if not self.h > cell_size * (1 + 1e-6):
            raise ConfigError(src, "inputs.guide", f"{self.dir}: expected a grid coarser than the inputs' "
                                                  f"(cell size > {cell_size:g} m), got {self.h:g} m")
        self.rt, self.shape, self.cell_size = rt, tuple(shape), float(cell_size)
        self.coarseness = self.h / cell_size - 1.0
        self.sharpen, self.detail = default_weights(self.coarseness, sharpen, detail)
        self.kernels = GuideKernels(rt)
        self.reducer = Reducer(rt)
        # the blurs of the guide run on its own grid: sigma in its cells
        self.sigmas = (SHARPEN_SIGMA * self.cell_size / self.h, DETAIL_SIGMA * self.cell_size / self.h)
        for sigma, grid, what in ((self.sigmas[0], self.coarse_shape, "the guide's"),
                                  (DETAIL_SIGMA, self.shape, "the inputs'")):
            radius = (gaussian_weights(sigma).size - 1) // 2
            if radius >= min(grid):
                raise ConfigError(src, "inputs.guide", f"{self.dir}: {what} grid {grid[::-1]} is too thin for the "
                                                      f"guide's blur of {radius} cells: expected at least "
                                                      f"{radius + 1} cells on every axis")
        q = rt.queue
        self._coarse, self._cs, self._cd = (cla.empty(q, self.coarse_shape, np.float32) for _ in range(3))
        nzc, nyc, _ = self.coarse_shape
        _, ny, nx = self.shape
        self._rx = [cla.empty(q, (nzc, nyc, nx), np.float32) for _ in range(2)]
        self._rxy = [cla.empty(q, (nzc, ny, nx), np.float32) for _ in range(2)]
        self._ixy, self._out = (cla.empty(q, self.shape, np.float32) for _ in range(2))
        self._factor = cla.empty(q, (1,), np.float32)
        self._uploads = []      # (event, host frame): kept until the copy is done
        self._reader = None     # prefetch(): the guide frames of the output frames to come
        self._ahead = []        # their times, in the reader's order
        self._next = 0          # the index in _ahead of the next one the reader hands out
        self._serial = False
        self.wait_s = 0.0       # seconds apply() waited for its guide frame (read and prepared)
        self.read_s = 0.0       # seconds the reads and blends took, wherever they ran

    def frame_at(self, time: float) -> np.ndarray:
        """The guide's density at simulated ``time`` (s) on its own grid: frame ``i`` is
        at ``(i + 1) * interval``; between two frames their linear blend, before the
        first / after the last the first / last frame."""
        i0, s = split_index(float(time) / self.interval - 1.0, self.n, speed_mod.INDEX_TOLERANCE)
        lo = self.seq.frame(i0)
        return lo if not s else ((1.0 - s) * lo + s * self.seq.frame(i0 + 1)).astype(np.float32)

    def _prepared(self, time: float):
        """(the guide frame at ``time``, its largest density, its mass in the inputs' cells)."""
        t0 = _time.perf_counter()
        coarse = self.frame_at(time)
        out = coarse, float(coarse.max()), float(coarse.sum(dtype=np.float64)) * (self.h / self.cell_size) ** 3
        self.read_s += _time.perf_counter() - t0
        return out

    def prefetch(self, times, *, threaded=True):
        """Read and blend the guide frames of output times ``times`` ahead, in a thread
        (``threaded``; else on demand, after the device has finished, so that the read
        does not count as compute), for the calls of :meth:`apply` at those times in
        that order. Ends with :meth:`close`."""
        self.close()
        self._ahead = [float(t) for t in times]
        self._serial = not threaded
        plan = [(k, (lambda t=t: self._prepared(t))) for k, t in enumerate(self._ahead)]
        self._reader = (FrameReader if threaded else SerialReader)(plan, depth=PREFETCH_DEPTH)
        self._next = 0

    def close(self):
        """Stop the reader of :meth:`prefetch`, if any."""
        if self._reader is not None:
            self._reader.close()
            self._reader = None

    def _frame_for(self, time: float):
        t0 = _time.perf_counter()
        try:
            if self._reader is not None and self._next < len(self._ahead) and self._ahead[self._next] == float(time):
                if self._serial:
                    self.rt.queue.finish()
                    t0 = _time.perf_counter()
                self._next += 1
                return self._reader.get(self._next - 1)
            return self._prepared(time)
        finally:
            self.wait_s += _time.perf_counter() - t0

    def apply(self, time: float, inbetween):
        """The guided frame at simulated ``time`` from the in-between ``inbetween`` (a
        device array of the inputs' shape), written into ``inbetween``; returns it. The
        guide frame comes from :meth:`prefetch`'s reader when that has ``time`` next."""
        import pyopencl as cl

        coarse, peak, target = self._frame_for(time)
        self._uploads = [u for u in self._uploads if u[0].command_execution_status != cl.command_execution_status.COMPLETE]
        self._uploads.append((cl.enqueue_copy(self.rt.queue, self._coarse.data, coarse, is_blocking=False), coarse))
        k = self.kernels
        k.blur_pair(self._coarse, self.sigmas, self.sharpen, self._cs, self._cd)
        k.blur_xy(inbetween, DETAIL_SIGMA, self._ixy)
        eps = max(EPS_FRACTION * peak, 1e-30)
        rh, rgd = k.resample_pair_xy(self._cs, self._cd, self.shape, *self._rx, *self._rxy)
        k.combine(rh, rgd, inbetween, self._ixy, self._out, self.detail, eps)
        # the guide frame's mass (in the inputs' cells) scales it, on the device: nothing here waits
        part, n = self.reducer.partial_sum(self._out, slot=20)
        k.scale_into(self._out, inbetween, k.mass_factor(part, n, target, self._factor))
        return inbetween

    def record(self) -> dict:
        """What run.json records of the guide: its folder, grid, weights and cost."""
        timings = self.seq.record.get("timings") or {}
        return {"dir": str(self.dir), "resolution": list(self.coarse_shape[::-1]), "cell_size": self.h,
                "frames": self.n, "frame_interval_s": self.interval, "coarseness": self.coarseness,
                "sharpen": self.sharpen, "detail": self.detail, "sharpen_sigma_cells": SHARPEN_SIGMA,
                "detail_sigma_cells": DETAIL_SIGMA,
                "simulation_compute_s": timings.get("simulate_s"), "simulation_ms_per_step": timings.get("ms_per_step")}
