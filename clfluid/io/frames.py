"""OpenEXR volume frames: one file per saved frame.

Layout of ``frames/density_NNNN.exr``:

* channel ``density`` (float32): the volume ``[z, y, x]`` stacked as an image of
  ``nz * ny`` rows and ``nx`` columns (row ``k * ny + j`` holds slice ``k``, height ``j``);
* optional channels ``vx``, ``vy``, ``vz`` (float32, m/s): cell-centred velocity, same layout;
* header attributes ``volumeShape`` (V3i, ``(nz, ny, nx)``), ``voxelSize`` (V3f, metres,
  ``(h, h, h)``), ``frame`` (int, the frame index), ``time`` (float, seconds),
  ``step`` (int, the simulation step); ZIP compression (lossless) unless the codec says
  otherwise (:data:`CODECS`; ``*-half`` store half floats: lossy, about 3 significant
  digits).

Frames are written atomically (:func:`clfluid.io.exr.write_exr`): to a temporary file in
the same folder, checked whole against its own chunk table, then renamed, so an
interrupted run or a full disk never leaves a half-written frame under its final name.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from clfluid.io.exr import write_exr
from clfluid.io.formats import VELOCITY_CHANNELS, Frame, FrameError, check_volume

__all__ = ["CODECS", "Frame", "FrameError", "VELOCITY_CHANNELS", "frame_name", "list_frames", "read_frame",
           "write_frame"]

#: codec name -> (OpenEXR compression attribute name, pixel dtype); the first is the default
CODECS = {
    "zip": ("ZIP_COMPRESSION", np.float32),
    "zips": ("ZIPS_COMPRESSION", np.float32),
    "piz": ("PIZ_COMPRESSION", np.float32),
    "none": ("NO_COMPRESSION", np.float32),
    "rle": ("RLE_COMPRESSION", np.float32),
    "zip-half": ("ZIP_COMPRESSION", np.float16),
    "piz-half": ("PIZ_COMPRESSION", np.float16),
}


def frame_name(index: int, prefix: str = "density") -> str:
    return f"{prefix}_{index:04d}.exr"


def write_frame(path, density, *, voxel_size, frame, time, step=-1, velocity=None, codec="zip"):
    """Write one volume frame atomically.

    Parameters
    ----------
    path : path-like
        Final file name (``.../frames/density_0000.exr``).
    density : ndarray, shape (nz, ny, nx), float32
        Smoke density.
    voxel_size : float or 3 floats
        Cell size in metres.
    frame, step : int
        Frame index and the simulation step it was taken at.
    time : float
        Simulated time in seconds.
    velocity : tuple of 3 ndarrays (nz, ny, nx), optional
        Cell-centred velocity ``(vx, vy, vz)`` in m/s.
    codec : str
        One of :data:`CODECS` (default ``zip``: lossless).
    """
    import OpenEXR

    if codec not in CODECS:
        raise ValueError(f"codec: expected one of {', '.join(CODECS)}, got {codec!r}")
    compression, dtype = CODECS[codec]
    density, vel = check_volume(density, velocity)
    nz, ny, nx = density.shape
    channels = {name: np.ascontiguousarray(a, dtype=dtype).reshape(nz * ny, nx)
                for name, a in {"density": density, **vel}.items()}
    vs = np.broadcast_to(np.asarray(voxel_size, dtype=np.float32), (3,)).copy()
    header = {
        "compression": getattr(OpenEXR, compression),
        "type": OpenEXR.scanlineimage,
        "volumeShape": np.array([nz, ny, nx], dtype=np.int32),
        "voxelSize": vs,
        "frame": int(frame),
        "step": int(step),
        "time": float(time),
    }
    return write_exr(path, header, channels, what="frame", error=FrameError)


def read_frame(path, *, velocity=False) -> Frame:
    """Read a frame written by :func:`write_frame`; raises :class:`FrameError`."""
    import OpenEXR

    path = Path(path)
    if not path.is_file():
        raise FrameError(f"{path}: frame file not found")
    try:
        with OpenEXR.File(str(path)) as f:
            # the header mapping is only valid while the file is open: copy what we need
            header = {k: f.header()[k] for k in ("volumeShape", "voxelSize", "frame", "time", "step") if k in f.header()}
            header = {k: (np.array(v).copy() if isinstance(v, np.ndarray) else v) for k, v in header.items()}
            chans = f.channels()
            if "density" not in chans:
                raise FrameError(f"{path}: no 'density' channel (has {sorted(chans)})")
            shape = tuple(int(s) for s in np.asarray(header.get("volumeShape", ())).ravel())
            if len(shape) != 3:
                raise FrameError(f"{path}: header attribute volumeShape missing or not 3 integers")
            dens = np.asarray(chans["density"].pixels, dtype=np.float32)
            if dens.size != shape[0] * shape[1] * shape[2]:
                raise FrameError(f"{path}: density has {dens.size} values, volumeShape {shape} needs {np.prod(shape)}")
            vel = {}
            if velocity:
                for name in VELOCITY_CHANNELS:
                    if name not in chans:
                        raise FrameError(f"{path}: velocity channel {name!r} missing (run with output.save_velocity: true)")
                    vel[name] = np.asarray(chans[name].pixels, dtype=np.float32).reshape(shape)
    except FrameError:
        raise
    except Exception as exc:  # OpenEXR raises plain exceptions on truncated/corrupt files
        raise FrameError(f"{path}: cannot read OpenEXR frame ({exc})") from None
    return Frame(
        density=dens.reshape(shape).copy(),
        voxel_size=tuple(float(x) for x in np.asarray(header.get("voxelSize", (1, 1, 1))).ravel()),
        frame=int(header.get("frame", -1)),
        time=float(header.get("time", float("nan"))),
        step=int(header.get("step", -1)),
        velocity=vel,
        path=path,
    )


def list_frames(run_dir, prefix="density"):
    """Sorted frame files of a run folder (``RUN/frames/density_*.exr``)."""
    return sorted((Path(run_dir) / "frames").glob(f"{prefix}_[0-9][0-9][0-9][0-9]*.exr"))
