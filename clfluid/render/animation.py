"""Animations of a rendered sequence: GIF (Pillow through imageio) and MP4.

MP4 is H.264 (libx264, yuv420p) written by the ffmpeg executable that the
``imageio-ffmpeg`` wheel ships inside the package: ``pip install imageio-ffmpeg`` from
PyPI is all it needs, no system ffmpeg and no download at run time. Frames are the
PNG pixels (8-bit sRGB); transparent pixels are composited over black, and an odd
width or height is padded by one black column or row (yuv420p needs even sizes).
Both files are written to a temporary name beside the target and renamed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from clfluid.io.atomic import atomic_path


def _rgb8(frame) -> np.ndarray:
    """A frame (path to a PNG, or an (H, W, 3|4) uint8 / float [0, 1] array) as (H, W, 3) uint8."""
    if isinstance(frame, (str, Path)):
        import imageio.v3 as iio

        frame = iio.imread(frame)
    a = np.asarray(frame)
    if a.ndim != 3 or a.shape[2] not in (3, 4):
        raise ValueError(f"frame: expected an (height, width, 3 or 4) image, got shape {a.shape}")
    if a.dtype != np.uint8:
        a = np.round(np.clip(a.astype(np.float64), 0.0, 1.0) * 255.0).astype(np.uint8)
    if a.shape[2] == 4:
        alpha = a[..., 3:4].astype(np.float64) / 255.0
        a = np.round(a[..., :3] * alpha).astype(np.uint8)
    return np.ascontiguousarray(a)


def _frames(frames):
    out = [_rgb8(f) for f in frames]
    if not out:
        raise ValueError("frames: expected at least one frame")
    shapes = {f.shape for f in out}
    if len(shapes) != 1:
        raise ValueError(f"frames: expected frames of one size, got {sorted(shapes)}")
    return out


def write_gif(path, frames, fps=24.0):
    """Write ``frames`` (PNG paths or arrays) as a looping GIF at ``fps`` frames per second."""
    import imageio.v3 as iio

    if not fps > 0:
        raise ValueError(f"fps: expected > 0, got {fps!r}")
    stack = np.stack(_frames(frames))
    with atomic_path(path) as tmp:
        # Pillow stores durations in milliseconds (GIF itself in hundredths of a second)
        iio.imwrite(tmp, stack, extension=".gif", plugin="pillow", duration=1000.0 / fps, loop=0)
    return Path(path)


def write_mp4(path, frames, fps=24.0, quality=8):
    """Write ``frames`` as H.264 MP4 through imageio-ffmpeg's bundled ffmpeg.

    ``quality`` is imageio-ffmpeg's 0-10 scale (10 best)."""
    import imageio_ffmpeg

    if not fps > 0:
        raise ValueError(f"fps: expected > 0, got {fps!r}")
    fr = _frames(frames)
    h, w = fr[0].shape[:2]
    ph, pw = h + h % 2, w + w % 2
    with atomic_path(path) as tmp:
        writer = imageio_ffmpeg.write_frames(
            tmp, (pw, ph), fps=float(fps), codec="libx264", pix_fmt_in="rgb24", pix_fmt_out="yuv420p",
            quality=quality, macro_block_size=2, output_params=["-f", "mp4"], ffmpeg_log_level="error")
        writer.send(None)
        try:
            for f in fr:
                if (ph, pw) != (h, w):
                    f = np.pad(f, ((0, ph - h), (0, pw - w), (0, 0)))
                writer.send(np.ascontiguousarray(f))
        finally:
            writer.close()
    return Path(path)
