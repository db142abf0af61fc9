"""Run an interpolation into a run folder (``clfluid interpolate``).

Streaming: every input frame is read once (by a reader thread, in the order needed) and
kept in one of three device slots per input; output frames are read back into reused
host buffers and written atomically by a writer thread as they are produced
(:mod:`clfluid.deform.pipeline`), then ``run.json`` with the resolved config, t and the
fractional source indices of every output frame, the centre lines, speeds and timings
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
  encoding, checks); ``io_s`` their sum; ``io_hidden_s = io_s - io_wait_s``, the I/O
  that ran beside the computation (0 without threads);
* ``total_s``: the whole call, validation and run.json included.
"""

from __future__ import annotations

import logging
import time as _time
from functools import lru_cache
from pathlib import Path

import numpy as np
import pyopencl.array as cla

from clfluid.config.interpolation import InterpolationConfig
from clfluid.config.loader import ConfigError, to_dict
from clfluid.deform import centre_line as cl_line
from clfluid.deform import speed as speed_mod
from clfluid.deform.centroids import FrameKernels
from clfluid.deform.interpolate import Interpolator
from clfluid.io.atomic import staged_folder
from clfluid.io.frames import FrameError, frame_name, list_frames, read_frame
from clfluid.io.run_folder import (
    RUN_JSON,
    config_hash,
    provenance,
    read_json,
    write_json,
)
from clfluid.sim.runner import RunFolderError

logger = logging.getLogger(__name__)


class InputSequence:
    """One input run folder: its frames, read on demand (two cached)."""

    def __init__(self, run_dir, label, src):
        self.dir = Path(run_dir)
        self.label = label
        if not (self.dir / RUN_JSON).is_file():
            raise ConfigError(src, f"inputs.{label}", f"{self.dir} is not a run folder (no {RUN_JSON}); run `clfluid simulate` first")
        self.record = read_json(self.dir / RUN_JSON)
        self.paths = list_frames(self.dir)
        if not self.paths:
            raise ConfigError(src, f"inputs.{label}", f"{self.dir} has no frames (frames/density_NNNN.exr)")
        expected = [frame_name(i) for i in range(len(self.paths))]
        if [p.name for p in self.paths] != expected:
            missing = sorted(set(expected) - {p.name for p in self.paths})
            raise FrameError(f"{self.dir}/frames: frames are not numbered 0..{len(self.paths) - 1} (missing {missing[:3]})")
        first = read_frame(self.paths[0])
        self.shape = first.density.shape
        self.voxel_size = first.voxel_size
        self._read = lru_cache(maxsize=2)(self._read_uncached)

    def __len__(self):
        return len(self.paths)

    def _read_uncached(self, i: int) -> np.ndarray:
        d = read_frame(self.paths[i]).density
        if d.shape != self.shape:
            raise FrameError(f"{self.paths[i]}: volume shape {d.shape} differs from frame 0's {self.shape}")
        if not np.all(np.isfinite(d)):
            raise FrameError(f"{self.paths[i]}: density holds NaN or infinite values")
        return d

    def frame(self, i: int) -> np.ndarray:
        return self._read(int(i))

    def read(self, i: int) -> np.ndarray:
        """Frame ``i`` read from disk and checked (shape, finite), not cached."""
        return self._read_uncached(int(i))

    def split(self, index: float):
        """``(i0, s)``: the frame before fractional ``index`` and the weight of the next
        one (0 when the next is not needed), as :meth:`upload` uses them."""
        i0 = min(int(np.floor(index + speed_mod.INDEX_TOLERANCE)), len(self) - 1)
        s = float(index) - i0
        if s <= speed_mod.INDEX_TOLERANCE or i0 == len(self) - 1:
            return i0, 0.0
        return i0, s

    def upload(self, index: float, lo, hi):
        """Copy the two frames around ``index`` into device arrays ``lo``, ``hi``;
        return the weight ``s`` of ``hi`` (0: ``hi`` was not needed and not copied)."""
        i0 = min(int(np.floor(index + speed_mod.INDEX_TOLERANCE)), len(self) - 1)
        s = float(index) - i0
        lo.set(self.frame(i0))
        if s <= speed_mod.INDEX_TOLERANCE or i0 == len(self) - 1:
            return 0.0
        hi.set(self.frame(i0 + 1))
        return s

    def mean_speed(self):
        return self.record.get("probe", {}).get("mean_speed_m_s")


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


def _schedule(cfg, n1, n2, v1, v2):
    """(t, index1, index2) per output frame."""
    mode = cfg.speed.mode
    if mode == "none":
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


def _lines(spec, seq: InputSequence, cfg: InterpolationConfig, label, src, fk):
    """A function frame_index -> control points (n, 2), and a description for run.json."""
    n = cfg.centre_lines.control_points
    _, ny, nx = seq.shape
    key = f"centre_lines.{label}"
    auto = cfg.centre_lines.auto

    def checked(points, what):
        try:
            cl_line.check_inside(points, nx, ny, f"{key}{what}")
        except cl_line.CentreLineError as exc:
            raise ConfigError(src, None, str(exc)) from None
        return points

    if spec == "auto":
        if auto.per_frame:
            def line_at(index, field):   # the depth profile on the device, the line on the host
                mass, centroid = fk.row_centroids(field, axis=auto.axis)
                return line_from(mass, centroid)

            def line_from(mass, centroid):
                return cl_line.resample(cl_line.line_from_profile(
                    mass, centroid, threshold=auto.threshold, smooth=auto.smooth, axis=auto.axis), n)
            line_at.from_profile = line_from   # the runner computes the profile itself
            return line_at, {"kind": "auto", "per_frame": True}
        total = np.zeros(seq.shape)
        for i in range(len(seq)):
            total += seq.frame(i)
        try:
            poly = cl_line.extract(total / len(seq), threshold=auto.threshold, smooth=auto.smooth, axis=auto.axis)
        except cl_line.CentreLineError as exc:
            raise ConfigError(src, key, f"auto extraction from {seq.dir}: {exc}") from None
        pts = cl_line.resample(poly, n)
        return (lambda index, field: pts), {"kind": "auto", "per_frame": False, "polyline": poly.tolist()}
    try:
        if isinstance(spec, (list, tuple)) and spec and isinstance(spec[0], dict):
            keys = []
            for i, item in enumerate(spec):
                if set(item) != {"frame", "line"}:
                    raise ConfigError(src, f"{key}[{i}]", f"expected keys frame and line, got {sorted(item)}")
                keys.append((item["frame"], checked(cl_line.as_polyline(item["line"], f"{key}[{i}].line"), f"[{i}]")))
            kf = cl_line.KeyframedLine(keys, key)
            return (lambda index, field: kf.at(index, n)), {"kind": "keys", "keys": [[f, np.asarray(l).tolist()] for f, l in keys]}
        poly = checked(cl_line.as_polyline(spec, key), "")
    except cl_line.CentreLineError as exc:
        raise ConfigError(src, None, str(exc)) from None
    pts = cl_line.resample(poly, n)
    return (lambda index, field: pts), {"kind": "polyline", "polyline": poly.tolist()}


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
    s1 = InputSequence(cfg.inputs.first, "first", src)
    s2 = InputSequence(cfg.inputs.second, "second", src)
    if s1.shape != s2.shape:
        raise ConfigError(src, "inputs", f"the two inputs' grids differ: {s1.dir} has (nz, ny, nx) = {s1.shape}, "
                                         f"{s2.dir} has {s2.shape}")
    v1 = cfg.speed.v1 if cfg.speed.v1 is not None else s1.mean_speed()
    v2 = cfg.speed.v2 if cfg.speed.v2 is not None else s2.mean_speed()
    if cfg.speed.mode != "none":
        for name, v in (("v1", v1), ("v2", v2)):
            if v is None or not np.isfinite(v) or v <= 0:
                raise ConfigError(src, f"speed.{name}", f"expected a positive probe speed (from the config or run.json), got {v!r}")
    t_all, index1, index2 = _schedule(cfg, len(s1), len(s2), v1, v2)
    if index1 is None or (len(index1) and (index1[-1] > len(s1) - 1 + 1e-9 or index2[-1] > len(s2) - 1 + 1e-9)):
        raise ConfigError(src, "frames", f"{cfg.frames} output frames would read past the inputs' "
                                         f"{len(s1)} and {len(s2)} frames at these speeds")
    fk = FrameKernels(rt)
    line1, desc1 = _lines(cfg.centre_lines.first, s1, cfg, "first", src, fk)
    line2, desc2 = _lines(cfg.centre_lines.second, s2, cfg, "second", src, fk)

    out = Path(out)
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise RunFolderError(f"{out}: folder exists and is not empty; use --overwrite to replace it")
    # Frames go to a staging folder beside DIR, renamed into place only when every frame
    # is written: an input frame found broken half-way leaves DIR untouched.
    with staged_folder(out) as stage:
        rec = _interpolate_into(cfg, stage, rt, fk, s1, s2, v1, v2, t_all, index1, index2, line1, line2,
                                desc1, desc2, progress, t_start, io_threads)
    return rec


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


def _interpolate_into(cfg, out, rt, fk, s1, s2, v1, v2, t_all, index1, index2, line1, line2, desc1, desc2,
                      progress, t_start, io_threads=True, lookahead=None):
    """The frame loop.

    Input frames are read by a reader thread (each once, in the order needed) and
    uploaded without blocking into a few device slots per sequence; output frames are
    read back without blocking into host buffers that a writer thread writes once the
    read-back completes (:mod:`clfluid.deform.pipeline`).

    Per-frame centre lines: the depth profile (per line of the view plane the mass and
    the first moment of the depth-integrated image) is computed ONCE per input frame,
    right after its upload, and read back without blocking (2 x 100 floats). The
    profile of a fractional frame ``(1 - s) D[i] + s D[i + 1]`` is the same blend of
    the two frames' mass and moment, on the host in float64 (the depth integral and the
    line sums are linear; for non-negative densities, as the simulator writes, this is
    the profile of the blended field up to float rounding; a negative density counts
    as 0 in each input frame's integral instead of in the blend's).

    Loads run ``lookahead`` output frames ahead: after frame ``k``'s warp is enqueued,
    the input frames of frame ``k + lookahead`` are read, uploaded and profiled. With
    ``lookahead = 2`` the profiles frame ``k + 1`` needs were queued before frame
    ``k``'s warp, so the host fits frame ``k + 1``'s lines while the device warps
    frame ``k``, and the only blocking wait per frame is for those two small profiles.
    ``lookahead = 0`` loads each frame's inputs when it starts (device idle while the
    host fits lines).
    """
    import pyopencl as cl
    from tqdm import tqdm

    from clfluid.deform.interpolate import frame_handles
    from clfluid.deform.pipeline import (
        FrameReader,
        FrameWriter,
        SerialReader,
        SerialWriter,
    )

    seqs, lines = (s1, s2), (line1, line2)
    n = cfg.centre_lines.control_points
    axis = cfg.centre_lines.auto.axis
    per_frame_lines = [getattr(fn, "from_profile", None) for fn in lines]
    interp = Interpolator(rt, s1.shape, variant=cfg.deformation.variant, alpha=cfg.deformation.alpha)
    q = rt.queue
    _, ny, nx = s1.shape
    n_out = len(t_all)
    lookahead = max(0, int(LOOKAHEAD if lookahead is None else lookahead))
    protect = max(1, lookahead)
    capacity = 2 * protect + 1
    slots = [[cla.empty(q, s1.shape, np.float32) for _ in range(capacity)] for _ in seqs]
    lerped = [cla.empty(q, s1.shape, np.float32) for _ in seqs]
    result = cla.empty(q, s1.shape, np.float32)
    image = cla.empty(q, (ny, nx), np.float32)
    n_lines = ny if axis == "y" else nx
    # per sequence and slot: the device profile of the frame in that slot
    dev_profiles = [[(cla.empty(q, (n_lines,), np.float32), cla.empty(q, (n_lines,), np.float32))
                     for _ in range(capacity)] if per_frame_lines[j] is not None else None
                    for j in range(len(seqs))]
    profiles = [{}, {}]          # per sequence: frame index -> (events, mass, centroid) on the host
    in_slot = [[None] * capacity for _ in seqs]
    loads, plan = _load_plan(seqs, (index1, index2), capacity, protect)

    static_handles = None
    if not any(per_frame_lines):   # every frame's lines are known: one upload for all of them
        lines_p = [np.asarray(line1(index1[k], None)) for k in range(n_out)]
        lines_q = [np.asarray(line2(index2[k], None)) for k in range(n_out)]
        static_handles = cla.to_device(q, np.concatenate(
            [frame_handles(lines_p[k], lines_q[k], float(t_all[k])) for k in range(n_out)]))
    else:
        lines_p, lines_q = [], []

    threaded = bool(io_threads)
    reader = (FrameReader if threaded else SerialReader)(
        [((j, i), (lambda seq=seqs[j], i=i: seq.read(i))) for j, i, _ in loads], depth=4)
    writer = (FrameWriter if threaded else SerialWriter)(depth=3)
    # pyopencl's transfer events keep the host array alive and wait for the transfer
    # when dropped, so every non-blocking copy's event is kept until it is complete
    uploads = []               # (event, host array) of uploads not known to be complete
    wait_s = 0.0
    n_loaded = 0

    def issue(f):
        """Read, upload and profile the input frames output frame f needs first."""
        nonlocal n_loaded, wait_s
        for _ in range(plan[f][-1][0] - n_loaded):
            j, i, slot = loads[n_loaded]
            if not threaded:
                q.finish()     # serial: no device work hides behind the read (see compute_s)
            t0 = _time.perf_counter()
            host = reader.get((j, i))
            wait_s += _time.perf_counter() - t0
            uploads.append((cl.enqueue_copy(q, slots[j][slot].data, host, is_blocking=False), host))
            profiles[j].pop(in_slot[j][slot], None)      # the evicted frame's profile
            in_slot[j][slot] = i
            if dev_profiles[j] is not None:
                mass_d, cen_d = dev_profiles[j][slot]
                fk.depth_integral(slots[j][slot], out=image)
                fk.line_centroids(image, axis, out=(mass_d, cen_d))
                mass_h, cen_h = np.empty(n_lines, np.float32), np.empty(n_lines, np.float32)
                ev_m = cl.enqueue_copy(q, mass_h, mass_d.data, is_blocking=False)
                ev_c = cl.enqueue_copy(q, cen_h, cen_d.data, is_blocking=False)
                profiles[j][i] = ((ev_m, ev_c), mass_h, cen_h)
            n_loaded += 1

    def profile_at(j, k):
        """(mass, centroid) float64 of sequence j's (fractional) frame at output frame k."""
        w = plan[k][j][3]
        i0, _ = seqs[j].split((index1, index2)[j][k])
        parts = []
        for i in ([i0, i0 + 1] if w else [i0, i0]):
            events, mass_h, cen_h = profiles[j][i]
            cl.wait_for_events(list(events))
            parts += [mass_h, cen_h]
        return blend_profiles(*parts, w)

    t_loop = _time.perf_counter()
    try:
        for f in range(min(lookahead, n_out)):
            issue(f)
        for k in tqdm(range(n_out), desc=f"interpolate {cfg.name}", unit="frame", disable=not progress,
                      dynamic_ncols=True):
            if lookahead == 0:
                issue(k)
            pq = []
            for j, idx in enumerate((index1, index2)):
                if per_frame_lines[j] is None:
                    pq.append(lines[j](idx[k], None))
                else:
                    pq.append(per_frame_lines[j](*profile_at(j, k)))
            uploads[:] = [u for u in uploads if u[0].command_execution_status != cl.command_execution_status.COMPLETE]
            fields = []
            for j, (_, lo, hi, w) in enumerate(plan[k]):
                fields.append(fk.frame_lerp(slots[j][lo], slots[j][hi], w, out=lerped[j]) if w else slots[j][lo])
            if static_handles is not None:
                interp.frame_device(fields[0], fields[1], static_handles, 3 * n * k, n, float(t_all[k]), out=result)
            else:
                interp.frame(fields[0], fields[1], pq[0], pq[1], float(t_all[k]), out=result)
                lines_p.append(np.asarray(pq[0]))
                lines_q.append(np.asarray(pq[1]))
            host = writer.free_buffer()
            if host is None:
                host = np.empty(s1.shape, np.float32)
            done = cl.enqueue_copy(q, host, result.data, is_blocking=False)
            if lookahead and k + lookahead < n_out:
                issue(k + lookahead)       # queued behind this frame's warp
            if not threaded:
                done.wait()                # serial: the frame's device work counts as compute
            t0 = _time.perf_counter()
            writer.put(out / "frames" / frame_name(k), host, event=done, voxel_size=s1.voxel_size, frame=k,
                       time=float(k), step=-1)
            wait_s += _time.perf_counter() - t0
        q.finish()
        uploads.clear()
        for p in profiles:
            p.clear()
        t0 = _time.perf_counter()
        writer.close()
        tail_s = _time.perf_counter() - t0
    except BaseException:
        writer.abort()
        raise
    finally:
        reader.close()
    loop_s = _time.perf_counter() - t_loop
    compute_s = loop_s - wait_s - tail_s
    io_s = reader.busy_s + writer.busy_s
    io_wait_s = wait_s + tail_s
    lines_p = [np.asarray(x).tolist() for x in lines_p]
    lines_q = [np.asarray(x).tolist() for x in lines_q]
    resolved = to_dict(cfg)
    rec = {
        "kind": "interpolation",
        "status": "complete",
        "config": resolved,
        "config_hash": config_hash(resolved),
        "provenance": provenance(rt),
        "inputs": {"first": {"dir": str(s1.dir), "frames": len(s1), "mean_speed_m_s": v1},
                   "second": {"dir": str(s2.dir), "frames": len(s2), "mean_speed_m_s": v2}},
        "frames": {"count": len(t_all), "pattern": "frames/density_%04d.exr", "channels": ["density"]},
        "t": t_all.tolist(),
        "source_index": {"first": np.asarray(index1).tolist(), "second": np.asarray(index2).tolist()},
        "speed": {"mode": cfg.speed.mode, "v1": v1, "v2": v2,
                  "rate_first": (v2 / v1) if cfg.speed.mode == "paper" else None},
        "centre_lines": {"first": desc1, "second": desc2, "control_points_first": lines_p,
                         "control_points_second": lines_q,
                         "intermediate": [((1 - t) * np.asarray(p) + t * np.asarray(qq)).tolist()
                                          for t, p, qq in zip(t_all, lines_p, lines_q)]},
        "timings": {"compute_s": compute_s, "io_s": io_s, "total_s": _time.perf_counter() - t_start,
                    "compute_ms_per_frame": 1e3 * compute_s / max(len(t_all), 1),
                    "read_s": reader.busy_s, "write_s": writer.busy_s, "io_wait_s": io_wait_s,
                    "io_hidden_s": max(io_s - io_wait_s, 0.0), "frame_loop_wall_s": loop_s,
                    "io_threads": threaded},
    }
    write_json(out / RUN_JSON, rec)
    return rec
