"""Run an interpolation into a run folder (``clfluid interpolate``).

Streaming: every input frame is read once (by a reader thread, in the order needed) and
kept in one of three device slots per input; output frames are read back into reused
host buffers and written atomically by a writer thread as they are produced
(:mod:`clfluid.deform.pipeline`), then ``run.json`` with the resolved config, t and the
fractional source indices of every output frame, the centre lines, speeds and timings
(``compute_s``, ``io_s`` = ``read_s`` + ``write_s`` of the threads, ``io_wait_s``,
``frame_loop_wall_s``). When both centre lines are known before the loop (polylines,
key frames, time-averaged ``auto``), every frame's MLS handles go to the device in one
upload.
"""

from __future__ import annotations

import logging
import shutil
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
from clfluid.io.frames import FrameError, frame_name, list_frames, read_frame
from clfluid.io.run_folder import RUN_JSON, config_hash, provenance, read_json, write_json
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
    nz, ny, nx = seq.shape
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
    work (True, default) or in the frame loop between frames (False). Measured on the
    2-core test machine (180 frames of 100 x 100 x 50): the frame loop took 4.5-5.7 s
    with threads, 6.7-7.4 s without; but there the threads share the two cores with
    the OpenCL workers, so ``compute_s`` with threads (2.8-3.5 s) holds that contention,
    and the serial run's ``compute_s`` (1.8-2.1 s) is the cost of the computation itself.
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
    stage = out.parent / f".{out.name}.partial"
    if stage.exists():
        shutil.rmtree(stage)
    stage.mkdir(parents=True)
    try:
        rec = _interpolate_into(cfg, stage, rt, fk, s1, s2, v1, v2, t_all, index1, index2, line1, line2,
                                desc1, desc2, progress, t_start, io_threads)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    if out.exists():
        shutil.rmtree(out)
    stage.rename(out)
    return rec


def _load_plan(seqs, indices, capacity):
    """Which input frames to read, in order, and where each output frame finds its own.

    Each sequence keeps ``capacity`` frames on the device (least recently used out).
    Returns ``loads`` = [(sequence number, frame index, device slot), ...] in reading
    order, ``per_frame`` = for every output frame and sequence ``(loads before it
    is computed, slot of i0, slot of i0 + 1 or None, s)``.
    """
    loads, per_frame = [], []
    cache = [[] for _ in seqs]      # per sequence: [frame index, slot], most recent last
    for k in range(len(indices[0])):
        row = []
        for j, seq in enumerate(seqs):
            i0, w = seq.split(indices[j][k])
            need = [i0] + ([i0 + 1] if w else [])
            slots = []
            for i in need:
                hit = next((e for e in cache[j] if e[0] == i), None)
                if hit is None:
                    if len(cache[j]) < capacity:
                        hit = [i, len(cache[j])]
                    else:                       # evict the least recently used not needed now
                        victim = next(e for e in cache[j] if e[0] not in need)
                        cache[j].remove(victim)
                        hit = [i, victim[1]]
                    loads.append((j, i, hit[1]))
                else:
                    cache[j].remove(hit)
                cache[j].append(hit)
                slots.append(hit[1])
            row.append((len(loads), slots[0], slots[1] if w else None, w))
        per_frame.append(row)
    return loads, per_frame


def _interpolate_into(cfg, out, rt, fk, s1, s2, v1, v2, t_all, index1, index2, line1, line2, desc1, desc2,
                      progress, t_start, io_threads=True):
    """The frame loop. Input frames are read by a reader thread (each once, in the order
    needed) and uploaded without blocking into a few device slots per sequence; output
    frames are read back into host buffers and written by a writer thread
    (:mod:`clfluid.deform.pipeline`). Each frame is finished on the device before the
    next starts, so ``compute_s`` (the main thread's time, its waits for the two threads
    excluded) holds every device step of the frame: uploads, the fractional-frame blend,
    the centre-line profiles and lines, the MLS maps, the warp+blend and the read-back."""
    import pyopencl as cl
    from tqdm import tqdm

    from clfluid.deform.interpolate import frame_handles
    from clfluid.deform.pipeline import FrameReader, FrameWriter, SerialReader, SerialWriter

    seqs, lines = (s1, s2), (line1, line2)
    n = cfg.centre_lines.control_points
    axis = cfg.centre_lines.auto.axis
    per_frame_lines = [getattr(fn, "from_profile", None) for fn in lines]
    interp = Interpolator(rt, s1.shape, variant=cfg.deformation.variant, alpha=cfg.deformation.alpha)
    q = rt.queue
    nz, ny, nx = s1.shape
    n_out = len(t_all)
    capacity = 3
    slots = [[cla.empty(q, s1.shape, np.float32) for _ in range(capacity)] for _ in seqs]
    lerped = [cla.empty(q, s1.shape, np.float32) for _ in seqs]
    result = cla.empty(q, s1.shape, np.float32)
    images = [cla.empty(q, (ny, nx), np.float32) for _ in seqs]
    n_lines = ny if axis == "y" else nx
    profiles = [(cla.empty(q, (n_lines,), np.float32), cla.empty(q, (n_lines,), np.float32)) for _ in seqs]
    profile_host = [(np.empty(n_lines, np.float32), np.empty(n_lines, np.float32)) for _ in seqs]
    loads, plan = _load_plan(seqs, (index1, index2), capacity)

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
    in_flight = []             # (event, host array) of uploads not known to be complete
    wait_s = 0.0
    n_loaded = 0
    t_loop = _time.perf_counter()
    try:
        for k in tqdm(range(n_out), desc=f"interpolate {cfg.name}", unit="frame", disable=not progress,
                      dynamic_ncols=True):
            for _ in range(plan[k][-1][0] - n_loaded):       # the input frames this one needs first
                j, i, slot = loads[n_loaded]
                t0 = _time.perf_counter()
                host = reader.get((j, i))
                wait_s += _time.perf_counter() - t0
                in_flight.append((cl.enqueue_copy(q, slots[j][slot].data, host, is_blocking=False), host))
                n_loaded += 1
            fields = []
            for j, (_, lo, hi, w) in enumerate(plan[k]):
                a = slots[j][lo]
                profile = per_frame_lines[j] is not None
                field = fk.frame_lerp(a, slots[j][hi], w, out=lerped[j]) if w else a
                fields.append(field)
                if profile:
                    fk.depth_integral(field, out=images[j])
                    fk.line_centroids(images[j], axis, out=profiles[j])
            pq = []
            for j, idx in enumerate((index1, index2)):
                if per_frame_lines[j] is None:
                    pq.append(lines[j](idx[k], None))
                    continue
                mass, centroid = profile_host[j]
                cl.enqueue_copy(q, mass, profiles[j][0].data, is_blocking=False)
                cl.enqueue_copy(q, centroid, profiles[j][1].data, is_blocking=True)
                pq.append(per_frame_lines[j](mass.astype(np.float64), centroid.astype(np.float64)))
            if static_handles is not None:
                interp.frame_device(fields[0], fields[1], static_handles, 3 * n * k, n, float(t_all[k]), out=result)
            else:
                interp.frame(fields[0], fields[1], pq[0], pq[1], float(t_all[k]), out=result)
                lines_p.append(np.asarray(pq[0]))
                lines_q.append(np.asarray(pq[1]))
            host = writer.free_buffer()
            if host is None:
                host = np.empty(s1.shape, np.float32)
            cl.enqueue_copy(q, host, result.data, is_blocking=True)   # the frame is done
            in_flight.clear()                                          # and so are its uploads
            t0 = _time.perf_counter()
            writer.put(out / "frames" / frame_name(k), host, voxel_size=s1.voxel_size, frame=k,
                       time=float(k), step=-1)
            wait_s += _time.perf_counter() - t0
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
                    "read_s": reader.busy_s, "write_s": writer.busy_s, "io_wait_s": wait_s + tail_s,
                    "frame_loop_wall_s": loop_s},
    }
    write_json(out / RUN_JSON, rec)
    return rec
