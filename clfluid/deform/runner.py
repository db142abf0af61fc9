"""Run an interpolation into a run folder (``clfluid interpolate``): the entry points
:func:`run_interpolation` and :func:`warm_up_interpolation`.

Everything is validated first (inputs, grids, speeds, schedule, centre lines); the
frames go to a staging folder renamed into place once every frame is written; then
``run.json`` with the resolved config, t, the fractional source indices and the
simulated time (:func:`~clfluid.deform.schedules.output_times`, also the frames'
``time``) of every output frame, the centre lines, speeds and timings.

The parts live beside it: the output frames' times and source indices in
:mod:`clfluid.deform.schedules`; the streaming frame loop, and what each of its timings
in run.json means, in :mod:`clfluid.deform.frame_loop`; the deformations (the paper's
MLS maps, the tube, the members' tube) in :mod:`clfluid.deform.deformers`; the input
sequences in :mod:`clfluid.deform.sequences`.
"""

from __future__ import annotations

import dataclasses
import logging
import tempfile
import time as _time
from pathlib import Path

import numpy as np

from clfluid.cl.memory import MemoryEstimate, check_fits
from clfluid.config.interpolation import InterpolationConfig
from clfluid.config.loader import ConfigError, to_dict
from clfluid.deform.centroids import FrameKernels
from clfluid.deform.frame_loop import FrameLoop
from clfluid.deform.guide import Guide
from clfluid.deform.line_sources import line_source
from clfluid.deform.schedules import member_indices, schedule, time_alignment
from clfluid.deform.sequences import InputSequence, member_keys, member_sequences
from clfluid.io.atomic import staged_folder
from clfluid.io.guard import check_not_being_written, claim_output_folder, staged_disk_full
from clfluid.io.run_folder import config_hash, provenance

logger = logging.getLogger(__name__)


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
    idle (False: ``compute_s`` is then the computation alone). See
    :mod:`clfluid.deform.frame_loop` for what each timing means, docs/benchmarks.md
    for figures.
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
    t_all, index1, index2 = schedule(cfg, len(s1), len(s2), v1, v2,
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
    k of each (:class:`~clfluid.deform.deformers.MemberTubeFrames`)."""
    members = cfg.inputs.members
    for key, m in zip(member_keys(cfg), members):
        check_not_being_written(m.run, what=f"input {key}")
    seqs, keys = member_sequences(cfg, src)
    check_fits(interpolation_memory(seqs[0].shape, inputs=len(seqs)), rt, hint="interpolate smaller inputs")
    indices = member_indices(cfg, seqs, src)
    n = len(indices[0])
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
                        speed={"mode": "none", **time_alignment(cfg, seqs)}, centre_lines={"members": "auto"})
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
               **time_alignment(cfg, (s1, s2))},
        centre_lines={"first": src1.desc, "second": src2.desc})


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
