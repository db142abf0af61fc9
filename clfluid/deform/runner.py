"""Run an interpolation into a run folder (``clfluid interpolate``).

Streaming: every input frame is read once (by a reader thread, in the order needed) and
kept in one of three device slots per input; output frames are read back into reused
host buffers and written atomically by a writer thread as they are produced
(:mod:`clfluid.io.pipeline`), then ``run.json`` with the resolved config, t, the
fractional source indices and the simulated time (:func:`output_times`, also the
frames' ``time``) of every output frame, the centre lines, speeds and timings
(below). When both centre lines are known before the loop (polylines, key frames,
time-averaged ``auto``), every frame's MLS handles go to the device in one upload.

Timings in run.json (seconds, wall clock):

* ``frame_loop_wall_s``: the frame loop, first read to last frame written;
* ``io_wait_s``: the part of it the main thread spent waiting for frame I/O (the
  reader or writer thread, or the reads and writes themselves without threads);
* ``compute_s`` = ``frame_loop_wall_s - io_wait_s``. Without I/O threads
  (``io_threads=False``, ``clfluid interpolate --no-io-threads``) the device queue is
  finished before every read and write, so this is the computation alone: uploads,
  blends, profiles, host line fitting, maps, warps, read-backs. With I/O threads it
  is the main thread's time outside those waits: device work queued before a wait
  runs on during it and the codec threads compete for the 2 cores, so it is neither
  the computation's cost nor comparable with the serial figure; use the wall times;
* ``read_s``, ``write_s``: busy time of the reader / writer (OpenEXR decoding and
  encoding, checks); with a guide, ``guide_read_s``: its frames' reads and blends, which
  a reader of their own runs ahead as well; ``io_s`` their sum; ``io_hidden_s = io_s -
  io_wait_s``, the I/O that ran beside the computation (0 without threads);
* ``total_s``: the whole call, validation and run.json included.
"""

from __future__ import annotations

import dataclasses
import logging
import tempfile
import time as _time
from pathlib import Path

import numpy as np
import pyopencl as cl
import pyopencl.array as cla
from tqdm import tqdm

from clfluid.cl.memory import MemoryEstimate, check_fits
from clfluid.config.interpolation import InterpolationConfig
from clfluid.config.loader import ConfigError, to_dict
from clfluid.deform import curves
from clfluid.deform import speed as speed_mod
from clfluid.deform.centroids import FrameKernels
from clfluid.deform.depth_curve import DepthCurve
from clfluid.deform.guide import Guide
from clfluid.deform.interpolate import Interpolator, frame_handles
from clfluid.deform.line_sources import TrackPerFrame, curves_at, line_source
from clfluid.deform.members import member_geometry, pairs
from clfluid.deform.sequences import InputSequence
from clfluid.deform.track import device_tracker
from clfluid.deform.tube import MapWeights, TubeDeform, blended_curve, fold_fraction, frame_geometry
from clfluid.deform.tube_volume import VolumeTubeDeform
from clfluid.deform.warp import row_order_min_cells
from clfluid.io.atomic import staged_folder
from clfluid.io.guard import check_not_being_written, claim_output_folder, staged_disk_full
from clfluid.io.pipeline import FrameReader, FrameWriter, SerialReader, SerialWriter
from clfluid.io.run_folder import RunFolder, config_hash, provenance

logger = logging.getLogger(__name__)


def _t_values(cfg: InterpolationConfig, n: int) -> np.ndarray:
    t = cfg.t
    k = np.arange(n, dtype=np.float64)
    if t.kind == "constant":
        return np.full(n, t.value)
    if t.kind == "ramp":
        return np.full(n, t.start) if n == 1 else t.start + (t.end - t.start) * k / (n - 1)
    frames = np.array([f for f, _ in t.keys])
    values = np.array([v for _, v in t.keys])
    return np.interp(k, frames, values)


def same_time_indices(intervals, lengths, frames=None):
    """The inputs' (fractional) frame indices at the same simulated times, for inputs
    whose frames are ``intervals`` seconds apart (``lengths`` frames each; frame ``i``
    of input ``j`` is at ``(i + 1) * intervals[j]``): output frame ``k`` is at
    ``(k + 1) * max(intervals)``, the coarsest input's frames, so no index is below 0.
    Returns ``(indices per input, output interval)``, ``frames`` output frames (None:
    as many as every input covers); None where every interval is the same or one is
    not known: then frame ``k`` of each is frame ``k`` of the output."""
    if any(d is None for d in intervals) or max(intervals) <= min(intervals) * (1.0 + 1e-9):
        return None
    step = max(intervals)
    n = min(int(np.floor(length * d / step + 1e-9)) for length, d in zip(lengths, intervals))
    n = n if frames is None else int(frames)
    k = np.arange(n, dtype=np.float64)
    indices = []
    for d in intervals:
        idx = (k + 1.0) * step / d - 1.0
        near = np.rint(idx)
        indices.append(np.where(np.abs(idx - near) <= speed_mod.INDEX_TOLERANCE, near, idx))
    return indices, step


def _clock(times, index):
    """The time at (fractional) frame ``index`` of frames at ``times``: linear between
    two frames, and past the last one at the last frame interval."""
    index = np.asarray(index, np.float64)
    last = len(times) - 1
    inside = np.interp(np.minimum(index, last), np.arange(len(times)), times)
    step = times[-1] - times[-2] if len(times) > 1 else 0.0
    return np.where(index > last, times[-1] + (index - last) * step, inside)


def output_times(clocks, at, weights):
    """The simulated time, s, that each output frame stands for.

    ``clocks``: per input the times of its frames (:meth:`InputSequence.frame_times`);
    ``at``: per input the (fractional) frame index of every output frame; ``weights``:
    per input and output frame its weight (``(1 - t, t)``, or the members' weights).
    Where the inputs' times agree (to 1e-9 relative) that time, otherwise their
    weighted mean; None when any input's times are not known.
    """
    if any(c is None for c in clocks):
        return None
    per = np.stack([_clock(c, x) for c, x in zip(clocks, at)])
    blend = np.sum(np.asarray(weights, np.float64) * per, axis=0)
    agree = np.all(np.isclose(per, per[0], rtol=1e-9, atol=0.0), axis=0)
    return np.where(agree, per[0], blend)


def _frame_times(cfg, seqs, t_all, indices, weights=None):
    """``(time of every output frame, where it came from)`` for run.json and the frames.

    With ``speed.mode: none`` (and for members) output frame ``k`` is made from input
    frames of the same simulated time, which is its time. The speed modes play the
    inputs at other rates: output frame ``k`` then stands for the inputs' frame ``k``
    (the output advances one input frame interval per frame). Where an input's record
    gives no frame times (an interpolation written before clfluid recorded them), the
    frame index, as the frames are then paired."""
    n = len(t_all)
    at = indices if cfg.speed.mode == "none" else [np.arange(n, dtype=np.float64)] * len(seqs)
    if weights is None:
        weights = np.stack([1.0 - np.asarray(t_all, np.float64), np.asarray(t_all, np.float64)])
    else:
        weights = np.broadcast_to(np.asarray(weights, np.float64)[:, None], (len(seqs), n))
    times = output_times([seq.frame_times() for seq in seqs], at, weights)
    if times is None:
        return np.arange(n, dtype=np.float64), "frame index (an input's run.json gives no frame times)"
    return times, "the inputs' simulated time"


def _schedule(cfg, n1, n2, v1, v2, intervals=(None, None)):
    """(t, index1, index2) per output frame."""
    mode = cfg.speed.mode
    if mode == "none":
        aligned = same_time_indices(intervals, (n1, n2), cfg.frames)
        if aligned is not None:
            (i1, i2), _ = aligned
            return _t_values(cfg, len(i1)), i1, i2
        n = min(n1, n2) if cfg.frames is None else cfg.frames
        k = np.arange(n, dtype=np.float64)
        return _t_values(cfg, n), k, k
    if mode == "paper":
        sched = speed_mod.playback_indices(n1, n2, v1, v2, mode="paper")
        n = sched.n_out if cfg.frames is None else cfg.frames
        return _t_values(cfg, n), sched.index1[:n] if n <= sched.n_out else None, sched.index2[:n] if n <= sched.n_out else None
    # interpolated: the output length depends on t, and a ramp of t on the length
    n = min(n1, n2) if cfg.frames is None else cfg.frames
    for _ in range(50):
        t = _t_values(cfg, n)
        sched = speed_mod.playback_indices(n1, n2, v1, v2, mode="interpolated", t=t, n_out=n)
        if sched.n_out == n or cfg.frames is not None:
            return t, sched.index1, sched.index2
        n = sched.n_out
    return t, sched.index1, sched.index2


def guide_of(cfg: InterpolationConfig, seq: InputSequence, rt, src):
    """The :class:`~clfluid.deform.guide.Guide` of ``cfg.inputs.guide`` on the grid of the
    input ``seq`` (checked: a simulation over the same box, coarser), or None."""
    if cfg.inputs.guide is None:
        return None
    check_not_being_written(cfg.inputs.guide, what="input inputs.guide")
    try:
        h = float(seq.record["config"]["grid"]["cell_size"])
    except (KeyError, TypeError, ValueError):
        h = float(np.asarray(seq.voxel_size, np.float64).ravel()[0])
    return Guide(cfg.inputs.guide, rt, seq.shape, h, sharpen=cfg.guide.sharpen, detail=cfg.guide.detail, src=src)


def run_interpolation(cfg: InterpolationConfig, out, rt, *, src="<config>", overwrite=False, progress=True,
                      io_threads=True) -> dict:
    """Deform and blend ``cfg.inputs`` into folder ``out``; returns the run record.

    Everything is validated (inputs, grids, speeds, schedule, centre lines) before any
    file is written.

    ``io_threads``: read and write the OpenEXR frames in two threads beside the device
    work (True, default: the fastest wall time) or in the frame loop with the device
    idle (False: ``compute_s`` is then the computation alone). See the module
    docstring for what each timing means, docs/benchmarks.md for figures.
    """
    t_start = _time.perf_counter()
    inputs = cfg.inputs.runs() + ([cfg.inputs.guide] if cfg.inputs.guide is not None else []) \
        + ([src] if Path(str(src)).is_file() else [])
    with staged_disk_full(out), \
            claim_output_folder(out, overwrite=overwrite, inputs=inputs, replaces_whole=True) as real:
        return _run_claimed(cfg, real, rt, src=src, progress=progress, io_threads=io_threads, t_start=t_start,
                            label=f"interpolate {Path(out).name}")


WARM_UP_FRAMES = 2


def warm_up_interpolation(cfg: InterpolationConfig, rt, src="<config>") -> float:
    """Run ``cfg`` for :data:`WARM_UP_FRAMES` output frames into a temporary folder (deleted)
    so that its kernels are built and first launched; return the wall seconds.

    On a fresh PoCL cache this is where the interpolation's kernels compile (see
    :mod:`clfluid.sim.runner`); with a warm cache it costs two frames and their reads.
    """
    t0 = _time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="clfluid-warm-up-") as tmp:
        for n in range(WARM_UP_FRAMES, 0, -1):
            try:
                run_interpolation(dataclasses.replace(cfg, frames=n), Path(tmp) / f"run{n}", rt,
                                  src=src, progress=False)
                break
            except ConfigError:   # short inputs played at a ratio of speeds may give fewer frames
                if n == 1:
                    raise
    return _time.perf_counter() - t0


def _run_claimed(cfg, real, rt, *, src, progress, io_threads, t_start, label):
    """:func:`run_interpolation` once its output folder ``real`` is checked and locked."""
    if cfg.inputs.members is not None:
        return _run_members(cfg, real, rt, src=src, progress=progress, io_threads=io_threads, t_start=t_start,
                            label=label)
    for which in ("first", "second"):
        check_not_being_written(getattr(cfg.inputs, which), what=f"input inputs.{which}")
    s1 = InputSequence(cfg.inputs.first, "first", src)
    s2 = InputSequence(cfg.inputs.second, "second", src)
    check_fits(interpolation_memory(s1.shape), rt, hint="interpolate smaller inputs")
    if s1.shape != s2.shape:
        raise ConfigError(src, "inputs", f"the two inputs' grids differ: {s1.dir} has (nz, ny, nx) = {s1.shape}, "
                                         f"{s2.dir} has {s2.shape}")
    v1 = cfg.speed.v1 if cfg.speed.v1 is not None else s1.mean_speed()
    v2 = cfg.speed.v2 if cfg.speed.v2 is not None else s2.mean_speed()
    if cfg.speed.mode != "none":
        for name, v in (("v1", v1), ("v2", v2)):
            if v is None or not np.isfinite(v) or v <= 0:
                raise ConfigError(src, f"speed.{name}", f"expected a positive probe speed (from the config or run.json), got {v!r}")
    t_all, index1, index2 = _schedule(cfg, len(s1), len(s2), v1, v2,
                                      intervals=(s1.frame_interval(), s2.frame_interval()))
    if index1 is None or (len(index1) and (index1[-1] > len(s1) - 1 + 1e-9 or index2[-1] > len(s2) - 1 + 1e-9)):
        raise ConfigError(src, "frames", f"{cfg.frames} output frames would read past the inputs' "
                                         f"{len(s1)} and {len(s2)} frames at these speeds")
    fk = FrameKernels(rt)
    src1 = line_source(cfg.centre_lines.first, s1, cfg, "first", src)
    src2 = line_source(cfg.centre_lines.second, s2, cfg, "second", src)
    guide = guide_of(cfg, s1, rt, src)

    # Frames go to a staging folder beside DIR, renamed into place only when every frame
    # is written: an input frame found broken half-way leaves DIR untouched.
    with staged_folder(real) as stage:
        rec = _interpolate_into(cfg, stage, rt, fk, s1, s2, v1, v2, t_all, index1, index2, src1, src2,
                                progress, t_start, io_threads, label=label, guide=guide)
    return rec


def _run_members(cfg, real, rt, *, src, progress, io_threads, t_start, label):
    """:func:`_run_claimed` for ``inputs.members``: two or more inputs with weights, frame
    k of each (:class:`MemberTubeFrames`)."""
    members = cfg.inputs.members
    keys = [f"inputs.members[{i}].run" for i in range(len(members))]
    for key, m in zip(keys, members):
        check_not_being_written(m.run, what=f"input {key}")
    seqs = [InputSequence(m.run, key.removeprefix("inputs."), src) for key, m in zip(keys, members)]
    check_fits(interpolation_memory(seqs[0].shape, inputs=len(seqs)), rt, hint="interpolate smaller inputs")
    for key, seq in zip(keys[1:], seqs[1:]):
        if seq.shape != seqs[0].shape:
            raise ConfigError(src, key, f"the inputs' grids differ: {seqs[0].dir} has (nz, ny, nx) = "
                                        f"{seqs[0].shape}, {seq.dir} has {seq.shape}")
    aligned = same_time_indices([seq.frame_interval() for seq in seqs], [len(seq) for seq in seqs])
    available = min(len(seq) for seq in seqs) if aligned is None else len(aligned[0][0])
    n = available if cfg.frames is None else cfg.frames
    if n > available:
        raise ConfigError(src, "frames", f"{n} output frames: the inputs cover {available} frames "
                                         "(the shortest input, at the coarsest input's frame interval)")
    k = np.arange(n, dtype=np.float64)
    indices = [k] * len(seqs) if aligned is None else [idx[:n] for idx in aligned[0]]
    fk = FrameKernels(rt)
    sources = [line_source("auto", seq, cfg, key, src) for key, seq in zip(keys, seqs)]
    guide = guide_of(cfg, seqs[0], rt, src)
    with staged_folder(real) as stage:
        loop = FrameLoop(cfg, rt, fk, seqs, np.zeros(n), indices, sources, weights=[m.weight for m in members],
                         io_threads=io_threads, guide=guide)
        rec = _run_loop(loop, cfg, rt, stage, t_start, progress=progress, label=label,
                        inputs={"members": [{"dir": str(seq.dir), "frames": len(seq), "weight": m.weight}
                                            for seq, m in zip(seqs, members)]},
                        weights=[m.weight for m in members],
                        source_index={"members": [np.asarray(i).tolist() for i in indices]},
                        speed={"mode": "none", **_time_alignment(cfg, seqs)}, centre_lines={"members": "auto"})
    return rec


def interpolation_memory(shape, inputs=2):
    """What the frame loop allocates for ``inputs`` inputs of ``shape`` (nz, ny, nx): on
    the device 5 input slots and a blended input each, the result and the MLS scratch
    (~16 floats per cell for two); on the host the reader's and writer's queues, the
    cached frames and the time-averaged centre-line sum (~20 floats per cell for two)."""
    cells = int(np.prod([int(n) for n in shape]))
    extra = max(int(inputs) - 2, 0)
    return MemoryEstimate(device=(64 + 28 * extra) * cells + (2 << 20), largest_buffer=4 * cells,
                          host=(80 + 24 * extra) * cells,
                          what=f"an interpolation of grid (nz, ny, nx) = {tuple(int(n) for n in shape)}")


def _pair(occupied, a, b):
    """The row occupancy of inputs ``a`` and ``b`` for a warp, or None (column order)."""
    return None if occupied[a] is None else (occupied[a], occupied[b])


def _load_plan(seqs, indices, capacity, protect=1):
    """Which input frames to read, in order, and where each output frame finds its own.

    Each sequence keeps ``capacity`` frames on the device (least recently used out);
    the frames output frame ``k`` needs are loaded while the frames of the ``protect - 1``
    output frames before it may still be waiting to be used (the runner issues loads
    ahead of the warps, the queue is in order), so a frame those need is never evicted:
    ``capacity >= 2 * protect``. Returns ``loads`` = [(sequence number, frame index,
    device slot), ...] in reading order, ``per_frame`` = for every output frame and
    sequence ``(loads before it is computed, slot of i0, slot of i0 + 1 or None, s)``.
    """
    if capacity < 2 * protect:
        raise ValueError(f"capacity: expected at least 2 * protect = {2 * protect} slots, got {capacity}")
    loads, per_frame, needs = [], [], []
    cache = [[] for _ in seqs]      # per sequence: [frame index, slot], most recent last
    for k in range(len(indices[0])):
        row, need_k = [], []
        for j, seq in enumerate(seqs):
            i0, w = seq.split(indices[j][k])
            need = [i0] + ([i0 + 1] if w else [])
            need_k.append(need)
            keep = set(need).union(*(needs[m][j] for m in range(max(0, k - protect + 1), k)))
            slots = []
            for i in need:
                hit = next((e for e in cache[j] if e[0] == i), None)
                if hit is None:
                    if len(cache[j]) < capacity:
                        hit = [i, len(cache[j])]
                    else:                       # evict the least recently used not needed soon
                        victim = next(e for e in cache[j] if e[0] not in keep)
                        cache[j].remove(victim)
                        hit = [i, victim[1]]
                    loads.append((j, i, hit[1]))
                else:
                    cache[j].remove(hit)
                cache[j].append(hit)
                slots.append(hit[1])
            row.append((len(loads), slots[0], slots[1] if w else None, w))
        per_frame.append(row)
        needs.append(need_k)
    return loads, per_frame


def blend_profiles(mass_lo, centroid_lo, mass_hi, centroid_hi, w):
    """The depth profile of the fractional frame ``(1 - w) D[i] + w D[i + 1]`` from the
    profiles (:meth:`~clfluid.deform.centroids.FrameKernels.row_centroids`) of the two
    frames: mass and first moment (mass x centroid) are linear in the field, so they are
    blended, in float64, and the centroid is their ratio (0 where the mass is 0). For
    non-negative fields this is the profile of the blended field up to float rounding;
    ``w = 0`` returns the first profile unchanged."""
    mass_lo, centroid_lo = np.asarray(mass_lo, np.float64), np.asarray(centroid_lo, np.float64)
    if w == 0:
        return mass_lo, centroid_lo
    mass_hi, centroid_hi = np.asarray(mass_hi, np.float64), np.asarray(centroid_hi, np.float64)
    mass = (1.0 - w) * mass_lo + w * mass_hi
    moment = (1.0 - w) * mass_lo * centroid_lo + w * mass_hi * centroid_hi
    safe = np.where(mass > 0, mass, 1.0)
    return mass, np.where(mass > 0, moment / safe, 0.0)


#: output frames whose input frames are uploaded (and profiled) ahead of the frame
#: being computed; see :func:`_interpolate_into`
LOOKAHEAD = 2


def blend_analyses(needs, parts, w):
    """The analysis of the fractional frame ``(1 - w) D[i] + w D[i + 1]`` from ``parts``,
    the host analyses of ``D[i]`` (and of ``D[i + 1]`` where ``w``): ``(mass, centroid)``
    float64 for ``needs == "profile"``, the depth-integrated image float64 for ``"image"``
    (see :class:`FrameLoop`)."""
    if needs == "profile":
        lo = parts[0]
        hi = parts[1] if w else parts[0]
        return blend_profiles(lo[0], lo[1], hi[0], hi[1], w)
    img = parts[0][0].astype(np.float64)
    return img if not w else (1.0 - w) * img + w * parts[1][0].astype(np.float64)


class FrameLoop:
    """The frame loop of one interpolation, its state in one object and each step a
    method: :meth:`issue` (read, upload and analyse the input frames an output frame
    needs), :meth:`analysis` (an input's profile or image at an output frame),
    :meth:`fields` (the inputs on the device, fractional frames blended),
    :meth:`deform` (the deformation and blend of one output frame) and :meth:`emit`
    (its read-back and write); :meth:`run` drives them.

    Input frames are read by a reader thread (each once, in the order needed) and
    uploaded without blocking into a few device slots per sequence; output frames are
    read back without blocking into host buffers that a writer thread writes once the
    read-back completes (:mod:`clfluid.io.pipeline`).

    Per-frame centre lines need, per input frame, either the depth profile (per line of
    the view plane the mass and first moment of the depth-integrated image: the paper's
    ``rows`` extraction) or the depth-integrated image itself (curve tracking, and the
    tube deformation's width measurement). Either is computed ONCE per input frame,
    right after its upload, and read back without blocking. That of a fractional frame
    ``(1 - s) D[i] + s D[i + 1]`` is the same blend of the two frames' (the depth
    integral and the line sums are linear; for non-negative densities, as the
    simulator writes, this is exact up to float rounding; a negative density counts
    as 0 in each input frame's integral instead of in the blend's).

    Loads run ``lookahead`` output frames ahead: after frame ``k``'s warp is enqueued,
    the input frames of frame ``k + lookahead`` are read, uploaded and analysed. With
    ``lookahead = 2`` the analyses frame ``k + 1`` needs were queued before frame
    ``k``'s warp, so the host fits frame ``k + 1``'s lines while the device warps frame
    ``k``, and the only blocking wait per frame is for those small read-backs.
    ``lookahead = 0`` loads each frame's inputs when it starts (device idle while the
    host fits lines).
    """

    def __init__(self, cfg, rt, fk, seqs, t_all, indices, sources, *, weights=None, io_threads=True,
                 lookahead=None, guide=None):
        self.cfg, self.rt, self.fk, self.q = cfg, rt, fk, rt.queue
        self.guide = guide   # a clfluid.deform.guide.Guide, applied to every output frame, or None
        self.seqs, self.t_all, self.indices, self.sources = seqs, t_all, indices, sources
        # the simulated time of every output frame (s) and where it came from; ``weights``:
        # the members' (None: (1 - t, t) of two inputs)
        self.times, self.time_from = _frame_times(cfg, seqs, t_all, indices, weights)
        self.shape = seqs[0].shape
        _, ny, nx = self.shape
        self.n_out = len(t_all)
        self.axis = cfg.centre_lines.auto.axis
        self.n_lines = ny if self.axis == "y" else nx
        self.lookahead = max(0, int(LOOKAHEAD if lookahead is None else lookahead))
        protect = max(1, self.lookahead)
        capacity = 2 * protect + 1
        q = self.q
        self.slots = [[cla.empty(q, self.shape, np.float32) for _ in range(capacity)] for _ in seqs]
        self.lerped = [cla.empty(q, self.shape, np.float32) for _ in seqs]
        # per sequence and slot: which rows (z, y) of the frame hold smoke, for the
        # row-order warp of large fields (clfluid.deform.warp.ROW_ORDER_MIN_CELLS)
        self.rows = int(np.prod(self.shape)) >= row_order_min_cells()
        nz = self.shape[0]
        self.occupied = [[cla.empty(q, (nz, ny), np.uint8) for _ in range(capacity)] for _ in seqs] \
            if self.rows else None
        self.lerped_occupied = [cla.empty(q, (nz, ny), np.uint8) for _ in seqs] if self.rows else None
        self.result = cla.empty(q, self.shape, np.float32)
        # one device image serves every analysis: the queue is in order, so its read-back
        # completes before the next depth integral overwrites it
        self.image = cla.empty(q, (ny, nx), np.float32)
        # per sequence and slot: the device profile of the frame in that slot
        self.dev_profiles = [[(cla.empty(q, (self.n_lines,), np.float32), cla.empty(q, (self.n_lines,), np.float32))
                              for _ in range(capacity)] if src.needs == "profile" else None for src in sources]
        self.analyses = [{} for _ in seqs]     # per sequence: frame index -> (events, host arrays)
        self.in_slot = [[None] * capacity for _ in seqs]
        self.loads, self.plan = _load_plan(seqs, indices, capacity, protect)
        self.threaded = bool(io_threads)
        self.reader = (FrameReader if self.threaded else SerialReader)(
            [((j, i), (lambda seq=seqs[j], i=i: seq.read(i))) for j, i, _ in self.loads], depth=4)
        self.writer = (FrameWriter if self.threaded else SerialWriter)(depth=3, write=self._write_frame, recycle=True)
        self.out = None              # the output RunFolder, set by run()
        # pyopencl's transfer events keep the host array alive and wait for the transfer
        # when dropped, so every non-blocking copy's event is kept until it is complete
        self.uploads = []
        self.wait_s = 0.0
        self.n_loaded = 0
        if cfg.inputs.members is not None:
            self.deformer = MemberTubeFrames(self)
        else:
            self.deformer = (TubeFrames if cfg.deformation.method == "tube" else MLSFrames)(self)

    # -- input frames ---------------------------------------------------------------
    def _analyse(self, j, i, slot):
        """Queue the profile or image of input frame ``i`` (in ``slot``) and its read-back."""
        needs = self.sources[j].needs
        field = self.slots[j][slot]
        occupied = self.occupied[j][slot] if self.rows else None
        if needs is None:
            if occupied is not None:
                self.fk.row_occupancy(field, out=occupied)
            return
        if needs == "profile":
            mass_d, cen_d = self.dev_profiles[j][slot]
            self.fk.depth_integral(field, out=self.image, occupied=occupied)
            self.fk.line_centroids(self.image, self.axis, out=(mass_d, cen_d))
            host = (np.empty(self.n_lines, np.float32), np.empty(self.n_lines, np.float32))
            events = (cl.enqueue_copy(self.q, host[0], mass_d.data, is_blocking=False),
                      cl.enqueue_copy(self.q, host[1], cen_d.data, is_blocking=False))
        else:
            self.fk.depth_integral(field, out=self.image, occupied=occupied)
            host = (np.empty(self.image.shape, np.float32),)
            events = (cl.enqueue_copy(self.q, host[0], self.image.data, is_blocking=False),)
        self.analyses[j][i] = (events, host)

    def issue(self, f):
        """Read, upload and analyse the input frames output frame ``f`` needs first."""
        for _ in range(self.plan[f][-1][0] - self.n_loaded):
            j, i, slot = self.loads[self.n_loaded]
            if not self.threaded:
                self.q.finish()     # serial: no device work hides behind the read (see compute_s)
            t0 = _time.perf_counter()
            host = self.reader.get((j, i))
            self.wait_s += _time.perf_counter() - t0
            self.uploads.append((cl.enqueue_copy(self.q, self.slots[j][slot].data, host, is_blocking=False), host))
            self.analyses[j].pop(self.in_slot[j][slot], None)      # the evicted frame's
            self.in_slot[j][slot] = i
            self._analyse(j, i, slot)
            self.n_loaded += 1

    def analysis(self, j, k):
        """Sequence ``j``'s analysis at output frame ``k`` (a fractional frame's is the
        blend of its two frames'): ``(mass, centroid)`` float64 for ``profile``, the
        depth-integrated image float64 for ``image``, None when nothing is needed."""
        needs = self.sources[j].needs
        if needs is None:
            return None
        w = self.plan[k][j][3]
        i0, _ = self.seqs[j].split(self.indices[j][k])
        parts = []
        for i in ([i0, i0 + 1] if w else [i0]):
            events, host = self.analyses[j][i]
            cl.wait_for_events(list(events))
            parts.append(host)
        return blend_analyses(needs, parts, w)

    def fields(self, k):
        """The inputs at output frame ``k`` on the device (fractional: blended), and
        per input its row occupancy (or None: the warps run in column order)."""
        out, occupied = [], []
        for j, (_, lo, hi, w) in enumerate(self.plan[k]):
            if w:
                out.append(self.fk.frame_lerp(self.slots[j][lo], self.slots[j][hi], w, out=self.lerped[j]))
                occupied.append(self.fk.row_occupancy(out[-1], out=self.lerped_occupied[j]) if self.rows else None)
            else:
                out.append(self.slots[j][lo])
                occupied.append(self.occupied[j][lo] if self.rows else None)
        return out, occupied

    # -- output frames --------------------------------------------------------------
    def emit(self, k, out_dir):
        """Read frame ``k`` back without blocking and hand it to the writer."""
        host = self.writer.free_buffer()
        if host is None:
            host = np.empty(self.shape, np.float32)
        done = cl.enqueue_copy(self.q, host, self.result.data, is_blocking=False)
        self.deformer.after_readback(k, host, done)
        if self.lookahead and k + self.lookahead < self.n_out:
            self.issue(k + self.lookahead)       # queued behind this frame's warp
        if not self.threaded:
            done.wait()                          # serial: the frame's device work counts as compute
        t0 = _time.perf_counter()
        self.writer.put(k, host, event=done, voxel_size=self.seqs[0].voxel_size, time=float(self.times[k]),
                        step=-1)
        self.wait_s += _time.perf_counter() - t0

    def _write_frame(self, k, host, **kwargs):
        """The writer's job: output frame ``k`` into the run folder, in its format."""
        return self.out.write_frame(k, host, **kwargs)

    def run(self, out_dir, progress=True, label="interpolate"):
        """All output frames into ``out_dir``; returns the timings (see the module doc)."""
        self.out = RunFolder(out_dir, format=self.cfg.output.format, codec=self.cfg.output.codec)
        self.out.format.prepare(out_dir, frames=self.n_out)
        t_loop = _time.perf_counter()
        if self.guide is not None:      # its frames read ahead like the inputs'
            self.guide.prefetch(self.times, threaded=self.threaded)
        try:
            for f in range(min(self.lookahead, self.n_out)):
                self.issue(f)
            for k in tqdm(range(self.n_out), desc=label, unit="frame", disable=not progress, dynamic_ncols=True):
                if self.lookahead == 0:
                    self.issue(k)
                data = [self.analysis(j, k) for j in range(len(self.seqs))]
                self.uploads[:] = [u for u in self.uploads
                                   if u[0].command_execution_status != cl.command_execution_status.COMPLETE]
                self.deformer.deform(k, *self.fields(k), data)
                if self.guide is not None:
                    self.guide.apply(self.times[k], self.result)
                self.emit(k, out_dir)
            self.deformer.finish()
            self.q.finish()
            self.uploads.clear()
            for a in self.analyses:
                a.clear()
            t0 = _time.perf_counter()
            self.writer.close()
            tail_s = _time.perf_counter() - t0
        except BaseException:
            self.writer.abort()
            raise
        finally:
            self.reader.close()
            if self.guide is not None:
                self.guide.close()
        loop_s = _time.perf_counter() - t_loop
        guide_read_s, guide_wait_s = (self.guide.read_s, self.guide.wait_s) if self.guide is not None else (0.0, 0.0)
        io_s = self.reader.busy_s + self.writer.busy_s + guide_read_s
        io_wait_s = self.wait_s + tail_s + guide_wait_s
        compute_s = loop_s - io_wait_s
        return {"compute_s": compute_s, "io_s": io_s, "compute_ms_per_frame": 1e3 * compute_s / max(self.n_out, 1),
                "read_s": self.reader.busy_s, "write_s": self.writer.busy_s, "io_wait_s": io_wait_s,
                "io_hidden_s": max(io_s - io_wait_s, 0.0), "frame_loop_wall_s": loop_s,
                "io_threads": self.threaded, **({"guide_read_s": guide_read_s} if self.guide is not None else {})}


class FoldRecord:
    """The fold fraction of every output frame (:func:`clfluid.deform.tube.fold_fraction`)
    from its fold mask, resolved with the frame itself only when some column folded,
    and only before the next frame's read-back is issued, so the writer cannot have
    handed the frame's host buffer out again."""

    def __init__(self):
        self.values = []          # per output frame: [fold mask, its read-back event or None], then the fraction
        self._pending = None      # (k, host frame, its read-back event)

    def add(self, fold, event=None):
        self.values.append([fold, event])

    def add_value(self, fraction):
        """A frame whose fold fraction is known already (the volume deformation counts it)."""
        self.values.append(float(fraction))

    def read_back(self, k, host, event):
        self._pending = (k, host, event)

    def resolve(self):
        if self._pending is None:
            return
        k, host, event = self._pending
        self._pending = None
        if isinstance(self.values[k], float):
            return
        fold, ev = self.values[k]
        if ev is not None:
            ev.wait()
        if fold.any():
            event.wait()
            self.values[k] = fold_fraction(host, fold)
        else:
            self.values[k] = 0.0

    def record(self):
        folds = [float(f) for f in self.values]
        return {"fold_fraction": folds, "max_fold_fraction": max(folds) if folds else 0.0}


class MLSFrames:
    """The paper's deformation: rigid (or similarity, affine) MLS maps of the control
    points, both maps in one pass, the fused warp and blend (:class:`Interpolator`).
    When both lines are known before the loop, every frame's handles go to the device
    in one upload."""

    def __init__(self, loop):
        cfg = loop.cfg
        self.loop = loop
        self.n = cfg.centre_lines.control_points
        self.interp = Interpolator(loop.rt, loop.shape, variant=cfg.deformation.variant, alpha=cfg.deformation.alpha)
        self.lines_p, self.lines_q = [], []
        self.static = None
        self.folds = FoldRecord()
        self.weights = MapWeights(loop.rt, loop.shape)
        if all(src.needs is None for src in loop.sources):
            self.lines_p = [np.asarray(loop.sources[0].line(loop.indices[0][k], None)) for k in range(loop.n_out)]
            self.lines_q = [np.asarray(loop.sources[1].line(loop.indices[1][k], None)) for k in range(loop.n_out)]
            self.static = cla.to_device(loop.q, np.concatenate(
                [frame_handles(self.lines_p[k], self.lines_q[k], float(loop.t_all[k])) for k in range(loop.n_out)]))

    def deform(self, k, fields, occupied, data):
        loop = self.loop
        t = float(loop.t_all[k])
        if self.static is not None:
            self.folds.resolve()      # the previous frame's, now that its device work had time
            self.interp.frame_device(fields[0], fields[1], self.static, 3 * self.n * k, self.n, t, out=loop.result,
                                     occupied=_pair(occupied, 0, 1))
        else:
            p = np.asarray(loop.sources[0].line(loop.indices[0][k], data[0]))
            q = np.asarray(loop.sources[1].line(loop.indices[1][k], data[1]))
            self.folds.resolve()
            self.interp.frame(fields[0], fields[1], p, q, t, out=loop.result, occupied=_pair(occupied, 0, 1))
            self.lines_p.append(p)
            self.lines_q.append(q)
        # the MLS maps' folds (their weights are not used: the paper's blend is (1 - t), t)
        _, _, fold_d = self.weights(self.interp.map1, self.interp.map2, t, conserve_mass=False)
        fold = np.empty(fold_d.shape, np.uint8)
        self.folds.add(fold, cl.enqueue_copy(loop.q, fold, fold_d.data, is_blocking=False))

    def after_readback(self, k, host, event):
        self.folds.read_back(k, host, event)

    def finish(self):
        self.folds.resolve()

    def record(self):
        t_all = self.loop.t_all
        lines_p = [np.asarray(x).tolist() for x in self.lines_p]
        lines_q = [np.asarray(x).tolist() for x in self.lines_q]
        return {"control_points_first": lines_p, "control_points_second": lines_q,
                "intermediate": [((1 - t) * np.asarray(p) + t * np.asarray(qq)).tolist()
                                 for t, p, qq in zip(t_all, lines_p, lines_q)]}, self.folds.record()


def _track_on_device(loop):
    """Per-frame curve tracking on the device (kernels/track.cl) where it can."""
    per_frame = [src for src in loop.sources if isinstance(src, TrackPerFrame)]
    if per_frame:
        tracker = device_tracker(loop.rt)
        for src in per_frame:
            src.tracking.on_device(tracker)


class TubeFrames:
    """The tube deformation (:mod:`clfluid.deform.tube`): per output frame the two
    inputs' centre curves, matched station by station, the in-between curve and
    widths, both maps over an MLS far field, the |det J| weights and the weighted
    warp and blend; the fold fraction of every frame."""

    def __init__(self, loop):
        self.loop = loop
        self.cfg = loop.cfg
        self.td = self.volume = None
        if self.cfg.deformation.space == "volume":
            self.volume = (VolumeTubeDeform(loop.rt, loop.shape), DepthCurve(loop.rt))
        else:
            self.td = TubeDeform(loop.rt, loop.shape)
        _track_on_device(loop)
        self.curves = []          # per output frame: (curve first, curve second, in-between r)
        self.folds = FoldRecord()  # the fold masks left after unfolding
        self.unfold_steps = []    # per output frame: unfolding steps taken
        self.stretch = []         # per output frame: how far the in-between curve was stretched (0..1)
        self.depth_curves = []    # space volume, per output frame: the 3D curves (first, second, in-between)

    def deform(self, k, fields, occupied, data):
        loop, cfg = self.loop, self.cfg
        t = float(loop.t_all[k])
        c1, c2 = curves_at(loop.sources, (loop.indices[0][k], loop.indices[1][k]), data)   # one launch
        p, q, w1, w2 = curves.correspond(c1, c2, rule=cfg.centre_lines.correspondence)
        stretch = 0.0
        if cfg.centre_lines.stretch_leaving:     # as far as a curve has reached the grid's edge
            _, ny, nx = loop.shape
            reach = cfg.centre_lines.auto.half_width * max(nx, ny)
            stretch = max(curves.leaving_degree(c, nx, ny, reach) for c in (c1, c2))
        geo = frame_geometry(p, q, w1, w2, t, width=cfg.deformation.width, falloff=cfg.deformation.falloff,
                             stretch=stretch)
        self.folds.resolve()      # the previous frame's, now that its device work had time
        self.curves.append((c1, c2, geo.r))
        self.stretch.append(stretch)
        if self.volume is not None:
            self._deform_volume(fields, geo, t, stretch)
            return
        self.td.frame(fields[0], fields[1], geo, t, conserve_mass=cfg.deformation.conserve_mass, out=loop.result,
                      wait=False, occupied=_pair(occupied, 0, 1))     # the fold flags and steps come back behind the warp
        self.folds.add(self.td.fold_host, self.td.fold_event)
        self.unfold_steps.append(self.td.unfold_steps)

    def _deform_volume(self, fields, geo, t, stretch):
        """``deformation.space: volume``: the view-plane curves lifted to 3D by the smoke's
        depth along them (:class:`~clfluid.deform.depth_curve.DepthCurve`), the volume
        tube map (:class:`~clfluid.deform.tube_volume.VolumeTubeDeform`) with the view
        plane's width scales and fall-off, the |det J| weighted trilinear blend."""
        vt, dc = self.volume
        p3 = dc.lift(fields[0], geo.p)
        q3 = dc.lift(fields[1], geo.q)
        r3 = blended_curve(p3, q3, t, stretch)
        st = geo.stations.astype(np.float64)
        _, fraction = vt.frame(fields[0], fields[1], r3, p3, q3, t, scale_p=st[:, 12], scale_q=st[:, 13],
                               inner=st[:, 14], outer=st[:, 15], conserve_mass=self.cfg.deformation.conserve_mass,
                               out=self.loop.result)
        self.folds.add_value(fraction)
        self.unfold_steps.append(0)
        self.depth_curves.append((p3, q3, r3))

    def after_readback(self, k, host, event):
        self.folds.read_back(k, host, event)

    def finish(self):
        self.folds.resolve()

    def record(self):
        rec = {"curves_first": [c1.to_record() for c1, _, _ in self.curves],
               "curves_second": [c2.to_record() for _, c2, _ in self.curves],
               "intermediate": [np.round(r, 4).tolist() for _, _, r in self.curves],
               "stretch": [round(float(g), 6) for g in self.stretch]}
        if self.depth_curves:
            rec["curves_3d"] = [{"first": np.round(a, 4).tolist(), "second": np.round(b, 4).tolist(),
                                 "intermediate": np.round(c, 4).tolist()} for a, b, c in self.depth_curves]
        return rec, {**self.folds.record(), "unfold_steps": [int(s) for s in self.unfold_steps]}


class MemberTubeFrames:
    """The tube deformation of two or more inputs with weights (``inputs.members``, a
    point inside a parameter family: :mod:`clfluid.deform.members`): per output frame
    every member's tracked curve at common stations, the weighted in-between curve and
    width, the members deformed to it in pairs and the pairs' results summed with
    their total weights; the fold fraction of every frame (any pair's folds)."""

    def __init__(self, loop):
        self.loop = loop
        self.cfg = loop.cfg
        self.weights = np.array([m.weight for m in self.cfg.inputs.members], np.float64)
        self.pairs = pairs(self.weights)
        self.tds = [TubeDeform(loop.rt, loop.shape) for _ in self.pairs]
        self.part = cla.empty(loop.q, loop.shape, np.float32) if len(self.pairs) > 1 else None
        _track_on_device(loop)
        self.curves = []          # per output frame: every member's curve, then the in-between r
        self.folds = FoldRecord()
        self.unfold_steps = []
        self.stretch = []

    def deform(self, k, fields, occupied, data):
        loop, cfg = self.loop, self.cfg
        cs = curves_at(loop.sources, [loop.indices[j][k] for j in range(len(loop.seqs))], data)   # one launch
        stretch = 0.0
        if cfg.centre_lines.stretch_leaving:
            _, ny, nx = loop.shape
            reach = cfg.centre_lines.auto.half_width * max(nx, ny)
            stretch = max(curves.leaving_degree(c, nx, ny, reach) for c in cs)
        geo = member_geometry(cs, self.weights, rule=cfg.centre_lines.correspondence, width=cfg.deformation.width,
                              falloff=cfg.deformation.falloff, stretch=stretch)
        self.folds.resolve()
        self.curves.append((cs, geo.r))
        self.stretch.append(stretch)
        fold, steps = None, 0
        for n, ((a, b, total, t, g), td) in enumerate(zip(geo.pairs, self.tds)):
            target = loop.result if n == 0 else self.part
            td.frame(fields[a], fields[b], g, t, conserve_mass=cfg.deformation.conserve_mass, out=target,
                     occupied=_pair(occupied, a, b))
            if len(geo.pairs) > 1:      # sum the pairs with their total weights
                if n == 0:
                    loop.result *= np.float32(total)
                else:
                    loop.result += np.float32(total) * self.part
            fold = td.fold_host if fold is None else (fold | td.fold_host)
            steps = max(steps, td.unfold_steps)
        self.folds.add(fold)
        self.unfold_steps.append(steps)

    def after_readback(self, k, host, event):
        self.folds.read_back(k, host, event)

    def finish(self):
        self.folds.resolve()

    def record(self):
        rec = {"curves_members": [[c.to_record() for c in cs] for cs, _ in self.curves],
               "intermediate": [np.round(r, 4).tolist() for _, r in self.curves],
               "stretch": [round(float(g), 6) for g in self.stretch],
               "pairs": [{"members": [a, b], "weight": total, "t": t} for a, b, total, t in self.pairs]}
        return rec, {**self.folds.record(), "unfold_steps": self.unfold_steps}


def _interpolate_into(cfg, out, rt, fk, s1, s2, v1, v2, t_all, index1, index2, src1, src2,
                      progress, t_start, io_threads=True, lookahead=None, label=None, guide=None):
    """Run the :class:`FrameLoop` into staging folder ``out`` and write its run.json."""
    loop = FrameLoop(cfg, rt, fk, (s1, s2), t_all, (index1, index2), (src1, src2),
                     io_threads=io_threads, lookahead=lookahead, guide=guide)
    return _run_loop(
        loop, cfg, rt, out, t_start, progress=progress, label=label,
        inputs={"first": {"dir": str(s1.dir), "frames": len(s1), "mean_speed_m_s": v1},
                "second": {"dir": str(s2.dir), "frames": len(s2), "mean_speed_m_s": v2}},
        t=t_all.tolist(),
        source_index={"first": np.asarray(index1).tolist(), "second": np.asarray(index2).tolist()},
        speed={"mode": cfg.speed.mode, "v1": v1, "v2": v2,
               "rate_first": (v2 / v1) if cfg.speed.mode == "paper" else None,
               **_time_alignment(cfg, (s1, s2))},
        centre_lines={"first": src1.desc, "second": src2.desc})


def _time_alignment(cfg, seqs):
    """What run.json records of how ``speed.mode: none`` aligned the inputs in time."""
    intervals = [seq.frame_interval() for seq in seqs]
    if cfg.speed.mode != "none":
        return {}
    aligned = same_time_indices(intervals, [len(seq) for seq in seqs])
    return {"aligned_by": "simulated time" if aligned is not None else "frame index",
            "input_frame_interval_s": intervals,
            "frame_interval_s": aligned[1] if aligned is not None else intervals[0]}


def _run_loop(loop, cfg, rt, out, t_start, *, progress, label, centre_lines, **what):
    """Run ``loop`` into staging folder ``out`` and write its run.json: the common
    record, ``what`` (inputs, t or weights, source indices, speed) and the deformer's
    centre lines and diagnostics."""
    timings = loop.run(out, progress=progress, label=label or f"interpolate {cfg.name}")
    lines, diagnostics = loop.deformer.record()
    resolved = to_dict(cfg)
    timings["total_s"] = _time.perf_counter() - t_start
    rec = {
        "kind": "interpolation",
        "status": "complete",
        "config": resolved,
        "config_hash": config_hash(resolved),
        "provenance": provenance(rt),
        "inputs": what.pop("inputs"),
        "frames": loop.out.frames_record(loop.n_out, channels=["density"], time_s=loop.times.tolist(),
                                         time_from=loop.time_from),
        **what,
        "centre_lines": {**centre_lines, **lines},
        **({"guide": loop.guide.record()} if loop.guide is not None else {}),
        "diagnostics": diagnostics,
        "timings": timings,
    }
    loop.out.write_record(rec)
    return rec
