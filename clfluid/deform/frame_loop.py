"""The frame loop of an interpolation (:class:`FrameLoop`): which input frames to read,
in which order and into which device slot (:func:`_load_plan`), the depth profiles and
images of fractional frames blended from their two frames' (:func:`blend_analyses`),
and the loop that reads, uploads, analyses, deforms (a deformer of
:mod:`clfluid.deform.deformers`), reads back and writes every output frame.
:func:`clfluid.deform.runner.run_interpolation` runs it into a run folder and records
its timings in run.json.

Streaming: every input frame is read once (by a reader thread, in the order needed) and
kept in one of three device slots per input; output frames are read back into reused
host buffers and written atomically by a writer thread as they are produced
(:mod:`clfluid.io.pipeline`). When both centre lines are known before the loop
(polylines, key frames, time-averaged ``auto``), every frame's MLS handles go to the
device in one upload.

Timings in run.json (:meth:`FrameLoop.run`'s; seconds, wall clock):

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
* ``total_s``: the whole call, validation and run.json included (added by
  :mod:`clfluid.deform.runner`).
"""

from __future__ import annotations

import time as _time

import numpy as np
import pyopencl as cl
import pyopencl.array as cla
from tqdm import tqdm

from clfluid.deform.deformers import MemberTubeFrames, MLSFrames, TubeFrames
from clfluid.deform.schedules import frame_times
from clfluid.deform.warp import row_order_min_cells
from clfluid.io.pipeline import FrameReader, FrameWriter, SerialReader, SerialWriter
from clfluid.io.run_folder import RunFolder


def _load_plan(seqs, indices, capacity, protect=1):
    """Which input frames to read, in order, and where each output frame finds its own.

    Each sequence keeps ``capacity`` frames on the device (least recently used out);
    the frames output frame ``k`` needs are loaded while the frames of the ``protect - 1``
    output frames before it may still be waiting to be used (the frame loop issues loads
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
#: being computed; see :func:`clfluid.deform.runner._interpolate_into`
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
        self.times, self.time_from = frame_times(cfg, seqs, t_all, indices, weights)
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
