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
from contextlib import closing
from pathlib import Path

import numpy as np
from tqdm import tqdm

from clfluid.cl.memory import MemoryEstimate, check_fits
from clfluid.config.loader import to_dict
from clfluid.config.render import RenderConfig
from clfluid.errors import ClfluidError
from clfluid.io.atomic import staged_folder
from clfluid.io.formats import FrameError
from clfluid.io.pipeline import FrameReader, FrameWriter
from clfluid.io.run_folder import RunFolder, config_hash, provenance, write_json
from clfluid.io.selection import select_frames
from clfluid.io.guard import check_not_being_written, claim_output_folder, staged_disk_full
from clfluid.errors import RunFolderError  # noqa: F401 - imported from here by callers
from clfluid.render.animation import write_gif, write_mp4
from clfluid.render.camera import make_camera
from clfluid.render.images import write_exr, write_png

logger = logging.getLogger(__name__)

RENDER_JSON = "render.json"
WRITE_AHEAD = 2          # rendered frames that may wait for the writer thread (beside the one it writes)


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
        return RenderRun(run_dir, cfg, rt, available, chosen, label or Path(out).name).run(real, progress, t_start)


class RenderRun:
    """One call of :func:`render_run`, once its output folder is claimed: the first
    frame read and checked, the camera, the obstacles and the renderer in one object,
    each step a method: :meth:`render` (one frame's images, handed to the frame writer),
    :meth:`write_images` (the writer's job), :meth:`animation` and :meth:`record` (what
    ``render.json`` holds); :meth:`run` drives them.

    Images are encoded in the frame writer's thread (:class:`clfluid.io.pipeline.FrameWriter`,
    as the simulation's and the interpolation's frames) while the next frame renders (zlib
    and the PNG encoder release the GIL); at most :data:`WRITE_AHEAD` frames wait, and a
    failed write surfaces at the next frame and removes the staging folder. The next frames
    are read (and checked: shape, finite) by a reader thread while this one renders.
    """

    def __init__(self, run_dir: Path, cfg: RenderConfig, rt, available: RunFolder, chosen: list, label: str):
        check_not_being_written(run_dir, what="run folder")
        self.run_dir, self.cfg, self.rt, self.available, self.chosen, self.label = \
            run_dir, cfg, rt, available, chosen, label
        self.first = first = available.read(chosen[0])
        cells = int(first.density.size)
        pixels = int(cfg.image.width) * int(cfg.image.height)
        check_fits(MemoryEstimate(device=16 * cells + 64 * pixels + (2 << 20), largest_buffer=4 * max(cells, 4 * pixels),
                                  host=12 * cells + 64 * pixels * (WRITE_AHEAD + 2),
                                  what=f"a render of grid (nz, ny, nx) = {first.density.shape} to {cfg.image.width} x "
                                       f"{cfg.image.height} images"), rt, hint="use smaller images")
        self.shape = shape = first.density.shape
        voxel = first.voxel_size
        if not (len(set(voxel)) == 1 and voxel[0] > 0):
            raise FrameError(f"{available.location(chosen[0])}: voxelSize {voxel} is not a cube of positive edge")
        self.h = float(voxel[0])
        self.source = available.record if available.has_record() else {}
        # where render.json says the frames came from
        self.absolute = RunFolder(run_dir.resolve(), format=available.format.name)
        self.camera = make_camera(cfg.camera, cfg.image, shape)
        self.solids = self._obstacles()
        # here, not at the top: the renderer loads pyopencl (0.15 s of import), which the
        # experiment layer importing this module does not need
        from clfluid.render.render import VolumeRenderer

        self.renderer = VolumeRenderer(rt, shape, block=cfg.march.block)
        self.resolved = to_dict(cfg)
        self.per_frame = []          # per frame: its light and view pass times
        self.pngs = []               # the PNG images written, for the animation
        self.io_s = 0.0              # the waits for frames read; the writer's busy time is added at the end
        self.stage = None            # the staging folder, set by run()

    def _obstacles(self):
        """The obstacle boxes to draw: the solid cells of the run's own simulation config
        (None: ``scene.obstacles`` is off)."""
        if not self.cfg.scene.obstacles:
            return None
        try:
            # here, not at the top: pyopencl, as the renderer (see __init__)
            from clfluid.render.render import obstacle_boxes

            solids = obstacle_boxes((self.source.get("config") or {}).get("obstacles") or [], self.shape, self.h)
        except ValueError as exc:
            raise RenderError(f"{self.available.record_path}: config.{exc}") from None
        if not len(solids):
            logger.warning("scene.obstacles: %s has no obstacles in its run.json config: none drawn", self.run_dir)
        return solids

    def write_images(self, idx: int, rgba, meta: dict) -> None:
        """The writer's job: frame ``idx``'s images (EXR, PNG, as the config asks)."""
        images = self.stage / "images"
        if self.cfg.output.exr:
            write_exr(images / image_name(idx, "exr"), rgba, meta)
        if self.cfg.output.png:
            write_png(images / image_name(idx, "png"), rgba, meta, exposure=self.cfg.output.exposure)

    def render(self, idx: int, reader, writer) -> None:
        """Frame ``idx`` read (the first: already), rendered and handed to ``writer``."""
        from clfluid.render.render import render_frame   # pyopencl, as the renderer (see __init__)

        cfg = self.cfg
        t0 = _time.perf_counter()
        fr = self.first if idx == self.chosen[0] else reader.get(idx)
        t1 = _time.perf_counter()
        rgba, t = render_frame(self.renderer, fr.density, self.h, cfg, self.camera, solids=self.solids)
        meta = {"frame": idx, "source": self.absolute.location(idx), "time_s": fr.time,
                "voxel_size_m": self.h, "camera": self.camera.to_dict(), "config_hash": config_hash(self.resolved)}
        writer.put(idx, rgba, meta=meta)
        if cfg.output.png:
            self.pngs.append(self.stage / "images" / image_name(idx, "png"))
        self.io_s += t1 - t0
        self.per_frame.append({"frame": idx, "light_ms": t["light_ms"], "view_ms": t["view_ms"]})

    def animation(self) -> dict:
        """The GIF and MP4 the config asks for, from the PNG images; their file names by kind."""
        anim = {}
        if self.cfg.animation.gif:
            write_gif(self.stage / "animation.gif", self.pngs, self.cfg.animation.fps)
            anim["gif"] = "animation.gif"
        if self.cfg.animation.mp4:
            write_mp4(self.stage / "animation.mp4", self.pngs, self.cfg.animation.fps)
            anim["mp4"] = "animation.mp4"
        return anim

    def record(self, anim: dict, anim_s: float, t_start: float) -> dict:
        """What ``render.json`` holds (``t_start``: when :func:`render_run` was called)."""
        cfg, chosen, solids = self.cfg, self.chosen, self.solids
        light = [p["light_ms"] for p in self.per_frame]
        view = [p["view_ms"] for p in self.per_frame]
        return {
            "kind": "render",
            "config": self.resolved,
            "config_hash": config_hash(self.resolved),
            "source": {"run_dir": str(self.run_dir.resolve()), "kind": self.source.get("kind"),
                       "name": (self.source.get("config") or {}).get("name"),
                       "volume_shape_zyx": list(self.shape), "voxel_size_m": self.h},
            "frames": {"indices": chosen, "count": len(chosen),
                       "images": [f"images/{image_name(i, e)}" for i in chosen
                                  for e, on in (("exr", cfg.output.exr), ("png", cfg.output.png)) if on]},
            "camera": self.camera.to_dict(),
            "scene": {"obstacles_voxels": [] if solids is None else solids.tolist(), "box": cfg.scene.box},
            "animation": anim,
            "provenance": provenance(self.rt),
            "timings": {
                "per_frame_ms": self.per_frame,
                "light_ms_median": float(np.median(light)), "view_ms_median": float(np.median(view)),
                "render_s": 1e-3 * (sum(light) + sum(view)), "io_s": self.io_s, "animation_s": anim_s,
                "total_s": _time.perf_counter() - t_start,
            },
        }

    def run(self, out: Path, progress: bool, t_start: float) -> dict:
        """Every chosen frame's images, the animation and ``render.json`` into a staging
        folder renamed to ``out`` once all are written; returns the record."""
        later = [(idx, (lambda idx=idx: self.available.read(idx))) for idx in self.chosen[1:]]
        with staged_folder(out) as stage, closing(FrameReader(later, depth=2)) as reader:
            self.stage = stage
            (stage / "images").mkdir()
            writer = FrameWriter(depth=WRITE_AHEAD, write=self.write_images)
            try:
                for idx in tqdm(self.chosen, desc=f"render {self.label}", unit="frame", disable=not progress,
                                dynamic_ncols=True):
                    self.render(idx, reader, writer)
                writer.close()
            finally:
                writer.abort()      # after a failure: stops before the staging folder is removed
            self.io_s += writer.busy_s
            t0 = _time.perf_counter()
            anim = self.animation()
            rec = self.record(anim, _time.perf_counter() - t0, t_start)
            write_json(stage / RENDER_JSON, rec)
        return rec
