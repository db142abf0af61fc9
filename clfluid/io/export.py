"""``clfluid export RUN --format FORMAT --out DIR``: a run folder's frames in another
frame format (:mod:`clfluid.io.formats`).

Any run folder written by ``clfluid simulate`` or ``clfluid interpolate`` (in any format)
can be exported, all its frames or a selection. The frames keep their indices, time,
step, voxel size and, when the run saved it, velocity; lossless codecs copy the values
exactly, so exporting back gives the same arrays. ``DIR/run.json`` is the source's
record with ``frames`` describing the new frames and ``export`` saying where they came
from. The output is written into a staging folder beside ``DIR`` and renamed into place
only when every frame is written, so a failure or a Ctrl-C leaves ``DIR`` as it was.
"""

from __future__ import annotations

import time as _time
from pathlib import Path

from tqdm import tqdm

import clfluid
from clfluid.errors import ClfluidError
from clfluid.io.formats import FrameError
from clfluid.io.guard import check_not_being_written
from clfluid.io.pipeline import FrameWriter
from clfluid.io.run_folder import RunFolder, create_run_folder
from clfluid.io.selection import FrameSelectionError, select_frames


class ExportError(ClfluidError, ValueError):
    """The run folder or the frame selection cannot be exported as asked."""


def export_run(run_dir, out, *, format, codec=None, frames=None, overwrite=False, progress=True) -> dict:
    """Write the frames ``frames`` of ``run_dir`` into run folder ``out`` as ``format``.

    Parameters
    ----------
    run_dir : path-like
        A run folder (any frame format).
    out : path-like
        The new run folder (created; ``overwrite`` replaces one clfluid wrote).
    format, codec : str
        The frame format (``exr``, ``zarr``, ``vdb``) and its codec (None: its default).
    frames : None, slice or list of int
        None: every frame; a slice: over the run's frames in order; a list: frame indices.

    Returns the record written to ``out/run.json``.
    """
    t0 = _time.perf_counter()
    run_dir = Path(run_dir)
    try:
        src = RunFolder.with_frames(run_dir)
    except FrameError as exc:
        raise ExportError(str(exc)) from None
    available = src.indices()
    try:
        chosen = select_frames(available, frames)
    except FrameSelectionError as exc:
        raise ExportError(str(exc).replace("frames:", "--frames:", 1)) from None
    record = src.record if src.has_record() else {}
    channels = (record.get("frames") or {}).get("channels") or ["density"]
    velocity = "vx" in channels
    RunFolder(out, format=format, codec=codec)          # an unknown format or codec fails here, before any claim
    check_not_being_written(run_dir, what="run folder")
    with create_run_folder(out, format=format, codec=codec, overwrite=overwrite, inputs=[run_dir]) as dst:
        dst.format.prepare(dst.path, frames=len(chosen))
        writer = FrameWriter(depth=2, write=dst.write_frame)     # encodes frame k while frame k + 1 is read
        try:
            for idx in tqdm(chosen, desc=f"export {Path(out).name} ({format})", unit="frame",
                            disable=not progress, dynamic_ncols=True):
                fr = src.read(idx, velocity=velocity)
                vel = tuple(fr.velocity[c] for c in ("vx", "vy", "vz")) if velocity else None
                writer.put(idx, fr.density, voxel_size=fr.voxel_size, time=fr.time, step=fr.step, velocity=vel)
            writer.close()
        finally:
            writer.abort()
        rec = {**record,
               "frames": dst.frames_record(len(chosen), channels=channels,
                                           **{k: v for k, v in (record.get("frames") or {}).items()
                                              if k not in ("count", "format", "codec", "pattern", "channels")}),
               "export": {"source": str(run_dir.resolve()), "source_format": src.format.name,
                          "frames": chosen, "seconds": _time.perf_counter() - t0}}
        if "provenance" not in rec:         # --overwrite recognises the folder by it
            rec["provenance"] = {"clfluid": clfluid.__version__}
        dst.write_record(rec)
    return rec
