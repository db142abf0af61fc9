"""Render the frames of a run folder (``clfluid render RUN_DIR --out DIR``).

Any run folder written by ``clfluid simulate`` or ``clfluid interpolate``, in any frame
format (:class:`~clfluid.io.run_folder.RunFolder`), can be rendered. Output::

    DIR/images/frame_NNNN.exr   linear premultiplied RGBA (NNNN = the source frame index)
    DIR/images/frame_NNNN.png   8-bit sRGB RGBA
    DIR/animation.gif / .mp4    when cfg.animation asks for them
    DIR/render.json             resolved config, source folder, frames, camera, the obstacle
                                boxes drawn (scene.obstacles), timings

Everything is checked (config, frame selection, first frame) before any file is
written; images are written into a staging folder beside DIR, which is renamed into
place only when every frame is rendered, so a broken frame found half-way (or a
Ctrl-C) leaves DIR as it was.
"""

from __future__ import annotations

import logging
import time as _time
from concurrent.futures import ThreadPoolExecutor
from contextlib import closing
from pathlib import Path

import numpy as np

from clfluid.config.loader import to_dict
from clfluid.config.render import RenderConfig
from clfluid.errors import ClfluidError
from clfluid.io.atomic import staged_folder
from clfluid.io.formats import FrameError
from clfluid.io.pipeline import FrameReader
from clfluid.io.run_folder import RunFolder, config_hash, provenance, write_json
from clfluid.io.selection import select_frames
from clfluid.io.guard import check_not_being_written, claim_output_folder, staged_disk_full
from clfluid.errors import RunFolderError  # noqa: F401 - imported from here by callers

logger = logging.getLogger(__name__)

RENDER_JSON = "render.json"
WRITE_AHEAD = 2          # rendered frames that may wait for the writer thread


class RenderError(ClfluidError, ValueError):
    """The run folder or the frame selection cannot be rendered as asked."""


def image_name(index: int, ext: str) -> str:
    return f"frame_{index:04d}.{ext}"


def source_frames(run_dir) -> RunFolder:
    """The run folder ``run_dir``, refused when it is missing or holds no frames."""
    try:
        return RunFolder.with_frames(run_dir)
    except FrameError as exc:
        raise RenderError(str(exc)) from None


def render_run(run_dir, out_dir, cfg: RenderConfig, rt, frames=None, overwrite=False, progress=True,
               label=None) -> dict:
    """Render frames of ``run_dir`` into ``out_dir``; returns the record also written to
    ``out_dir/render.json``.

    Parameters
    ----------
    run_dir : path
        A run folder written by clfluid simulate or interpolate, in any frame format.
    out_dir : path
        Created (its parent too); must be empty unless ``overwrite``.
    cfg : clfluid.config.render.RenderConfig
    rt : clfluid.cl.runtime.Runtime
    frames : None, slice or list of int
        None: every frame; a slice: over the run's frames in order; a list: frame indices.
    overwrite : bool
        Replace a non-empty ``out_dir`` (only once every frame is rendered).
    progress : bool
        Show a progress bar.
    label : str, optional
        The progress bar's name (default: ``out_dir``'s folder name, e.g. the stage).
    """
    if not isinstance(cfg, RenderConfig):
        raise TypeError(f"cfg: expected a RenderConfig, got {type(cfg).__name__}")
    t_start = _time.perf_counter()
    run_dir, out = Path(run_dir), Path(out_dir)
    available = source_frames(run_dir)
    chosen = select_frames(available.indices(), frames)
    with staged_disk_full(out), \
            claim_output_folder(out, overwrite=overwrite, inputs=[run_dir], replaces_whole=True) as real:
        return _render_claimed(run_dir, real, cfg, rt, available, chosen, progress, t_start,
                               label or Path(out).name)


def _render_claimed(run_dir, out, cfg, rt, available, chosen, progress, t_start, label) -> dict:
    """:func:`render_run` once its output folder ``out`` is checked and locked."""
    from tqdm import tqdm

    from clfluid.cl.memory import MemoryEstimate, check_fits
    from clfluid.render.camera import make_camera
    from clfluid.render.images import write_exr, write_png
    from clfluid.render.render import VolumeRenderer, obstacle_boxes, render_frame

    check_not_being_written(run_dir, what="run folder")
    first = available.read(chosen[0])
    cells = int(first.density.size)
    pixels = int(cfg.image.width) * int(cfg.image.height)
    check_fits(MemoryEstimate(device=16 * cells + 64 * pixels + (2 << 20), largest_buffer=4 * max(cells, 4 * pixels),
                              host=12 * cells + 64 * pixels * (WRITE_AHEAD + 2),
                              what=f"a render of grid (nz, ny, nx) = {first.density.shape} to {cfg.image.width} x "
                                   f"{cfg.image.height} images"), rt, hint="use smaller images")
    shape = first.density.shape
    voxel = first.voxel_size
    if not (len(set(voxel)) == 1 and voxel[0] > 0):
        raise FrameError(f"{available.location(chosen[0])}: voxelSize {voxel} is not a cube of positive edge")
    h = float(voxel[0])
    source = available.record if available.has_record() else {}
    absolute = RunFolder(run_dir.resolve(), format=available.format.name)     # where render.json says frames came from
    cam = make_camera(cfg.camera, cfg.image, shape)
    solids = None
    if cfg.scene.obstacles:     # the solid cells of the run's own simulation config
        try:
            solids = obstacle_boxes((source.get("config") or {}).get("obstacles") or [], shape, h)
        except ValueError as exc:
            raise RenderError(f"{available.record_path}: config.{exc}") from None
        if not len(solids):
            logger.warning("scene.obstacles: %s has no obstacles in its run.json config: none drawn", run_dir)
    renderer = VolumeRenderer(rt, shape, block=cfg.march.block)
    resolved = to_dict(cfg)

    per_frame = []
    io_s = 0.0
    pngs = []

    def write(stage, idx, rgba, meta):
        """Encode and write one frame's images (in the writer thread); returns seconds."""
        t0 = _time.perf_counter()
        if cfg.output.exr:
            write_exr(stage / "images" / image_name(idx, "exr"), rgba, meta)
        if cfg.output.png:
            write_png(stage / "images" / image_name(idx, "png"), rgba, meta, exposure=cfg.output.exposure)
        return _time.perf_counter() - t0

    # Images are encoded in one writer thread while the next frame renders (zlib and the
    # PNG encoder release the GIL); at most WRITE_AHEAD frames wait, and a failed write
    # surfaces at the next frame and removes the staging folder.
    # The next frames are read (and checked: shape, finite) by a reader thread while this
    # one renders.
    later = [(idx, (lambda idx=idx: available.read(idx))) for idx in chosen[1:]]
    with staged_folder(out) as stage, ThreadPoolExecutor(1, thread_name_prefix="clfluid-render-writer") as pool, \
            closing(FrameReader(later, depth=2)) as reader:
        (stage / "images").mkdir()
        pending = []
        for idx in tqdm(chosen, desc=f"render {label}", unit="frame", disable=not progress, dynamic_ncols=True):
            t0 = _time.perf_counter()
            fr = first if idx == chosen[0] else reader.get(idx)
            d = fr.density
            t1 = _time.perf_counter()
            rgba, t = render_frame(renderer, d, h, cfg, cam, solids=solids)
            meta = {"frame": idx, "source": absolute.location(idx), "time_s": fr.time,
                    "voxel_size_m": h, "camera": cam.to_dict(), "config_hash": config_hash(resolved)}
            pending.append(pool.submit(write, stage, idx, rgba, meta))
            if cfg.output.png:
                pngs.append(stage / "images" / image_name(idx, "png"))
            io_s += t1 - t0
            while len(pending) > WRITE_AHEAD:
                io_s += pending.pop(0).result()
            per_frame.append({"frame": idx, "light_ms": t["light_ms"], "view_ms": t["view_ms"]})
        for f in pending:
            io_s += f.result()
        anim = {}
        t0 = _time.perf_counter()
        if cfg.animation.gif or cfg.animation.mp4:
            from clfluid.render.animation import write_gif, write_mp4

            if cfg.animation.gif:
                write_gif(stage / "animation.gif", pngs, cfg.animation.fps)
                anim["gif"] = "animation.gif"
            if cfg.animation.mp4:
                write_mp4(stage / "animation.mp4", pngs, cfg.animation.fps)
                anim["mp4"] = "animation.mp4"
        anim_s = _time.perf_counter() - t0
        light = [p["light_ms"] for p in per_frame]
        view = [p["view_ms"] for p in per_frame]
        rec = {
            "kind": "render",
            "config": resolved,
            "config_hash": config_hash(resolved),
            "source": {"run_dir": str(run_dir.resolve()), "kind": source.get("kind"),
                       "name": (source.get("config") or {}).get("name"),
                       "volume_shape_zyx": list(shape), "voxel_size_m": h},
            "frames": {"indices": chosen, "count": len(chosen),
                       "images": [f"images/{image_name(i, e)}" for i in chosen
                                  for e, on in (("exr", cfg.output.exr), ("png", cfg.output.png)) if on]},
            "camera": cam.to_dict(),
            "scene": {"obstacles_voxels": [] if solids is None else solids.tolist(), "box": cfg.scene.box},
            "animation": anim,
            "provenance": provenance(rt),
            "timings": {
                "per_frame_ms": per_frame,
                "light_ms_median": float(np.median(light)), "view_ms_median": float(np.median(view)),
                "render_s": 1e-3 * (sum(light) + sum(view)), "io_s": io_s, "animation_s": anim_s,
                "total_s": _time.perf_counter() - t_start,
            },
        }
        write_json(stage / RENDER_JSON, rec)
    return rec
