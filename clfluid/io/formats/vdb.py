"""OpenVDB frames: one ``.vdb`` file per frame, for Blender, Houdini and OpenVDB itself.

Layout of a frame file written by :func:`write_vdb`:

* one float grid per field, ``density`` first (grid class ``fog volume``), then the
  others in the order given (e.g. ``vx``, ``vy``, ``vz``, m/s; class ``unknown``);
* index ``(i, j, k) = (x, y, z)``: the array ``[z, y, x]`` goes in transposed, so the
  grid's voxel ``(i, j, k)`` is the frame's cell ``[k, j, i]``;
* the transform scales by the voxel size ``h`` (metres) and puts voxel centres at
  ``((i + 1/2) h, (j + 1/2) h, (k + 1/2) h)``, so the volume fills
  ``[0, nx h] x [0, ny h] x [0, nz h]`` in world metres, as in the simulation (y up);
* sparse: cells equal to 0 are inactive (the background, 0) and read back as 0;
  stored values are float32, unchanged;
* every grid carries the metadata ``frame``, ``time`` (seconds), ``resolution``
  (``(nx, ny, nz)``, the full grid: the active box may be smaller) and the caller's
  ``metadata``. Numbers are stored as OpenVDB ``double`` (``resolution`` as ``vec3d``):
  xuvdb 1.4 tags integers ``int64_t``, a type name OpenVDB does not know (its own is
  ``int64``), so OpenVDB and the tools built on it would see them as unreadable.
  Integers up to 2**53 stay exact; :func:`read_vdb` gives ``frame`` back as an int.

The writer is the PyPI package ``xuvdb`` (the ``vdb`` extra: ``pip install
'clfluid[vdb]'``), imported only when a VDB file is read or written. It writes the
OpenVDB stream format (file version 224, active values, no zip or Blosc): OpenVDB 10,
Blender and Houdini read it; docs/renderers.md says why this library.
"""

from __future__ import annotations

import math
import numbers
import os
import warnings
from pathlib import Path

import numpy as np

from clfluid.errors import DiskFullError, describe_os_error, is_disk_full
from clfluid.io.atomic import atomic_path
from clfluid.io.formats import VELOCITY_CHANNELS, FilePerFrame, Frame, FrameError, check_volume
from clfluid.io.frames import list_frames, read_frame

#: the grid every frame file holds; the others are optional
DENSITY = "density"
#: metadata keys this module writes on every grid (the caller's may not reuse them)
FRAME_KEYS = ("frame", "time", "resolution")
_EXACT_INT = 2 ** 53
#: keys OpenVDB's writer itself uses
_VDB_RESERVED = ("name", "class", "file_compression", "file_bbox_min", "file_bbox_max", "file_voxel_count",
                 "file_delayed_load", "file_mem_bytes")


class VdbError(FrameError):
    """A VDB frame cannot be written (bad arguments, missing library) or read (not a
    clfluid frame, damaged)."""


def _xuvdb():
    """The ``xuvdb`` module, or :class:`VdbError` naming the extra that installs it."""
    # quadrants (xuvdb's kernel language) prints a banner on import unless told not to
    os.environ.setdefault("ENABLE_QUADRANTS_HEADER_PRINT", "0")
    try:
        import xuvdb
    except ImportError as exc:
        raise VdbError(f"OpenVDB output needs the package xuvdb ({exc}); install it with "
                       "pip install 'clfluid[vdb]'") from None
    return xuvdb


def _voxel_size(voxel_size) -> tuple:
    try:
        vs = np.broadcast_to(np.asarray(voxel_size, dtype=np.float64), (3,))
    except (TypeError, ValueError):
        raise VdbError(f"voxel_size: expected a positive number of metres (or 3), got {voxel_size!r}") from None
    if not np.all(np.isfinite(vs)) or not np.all(vs > 0):
        raise VdbError(f"voxel_size: expected a positive number of metres (or 3), got {voxel_size!r}")
    return tuple(float(v) for v in vs)


def _check_fields(fields) -> dict:
    """``fields`` as ``{name: float32 [z, y, x]}``, density first; :class:`VdbError` naming
    the field that is wrong."""
    if not isinstance(fields, dict) or DENSITY not in fields:
        got = sorted(fields) if isinstance(fields, dict) else type(fields).__name__
        raise VdbError(f"fields: expected a dict of arrays with a {DENSITY!r} entry, got {got}")
    shape = None
    out = {}
    for name in (DENSITY, *(n for n in fields if n != DENSITY)):
        if not isinstance(name, str) or not name or "\x1e" in name:
            raise VdbError(f"fields: expected grid names as non-empty strings, got {name!r}")
        a = np.asarray(fields[name])
        if a.ndim != 3 or a.dtype.kind not in "fiu":
            raise VdbError(f"fields[{name!r}]: expected a 3D real array [z, y, x], got {a.dtype} of shape {a.shape}")
        shape = shape or a.shape
        if a.shape != shape:
            raise VdbError(f"fields[{name!r}]: expected the shape of {DENSITY!r} {shape}, got {a.shape}")
        a = a.astype(np.float32, copy=False)
        if not np.isfinite(a).all():
            bad = tuple(int(i) for i in np.argwhere(~np.isfinite(a))[0])
            raise VdbError(f"fields[{name!r}]: expected finite values, got {a[bad]} at [z, y, x] = {bad}")
        out[name] = a
    return out


def _check_metadata(metadata) -> dict:
    out = {}
    for key, value in (metadata or {}).items():
        if not isinstance(key, str) or key in FRAME_KEYS or key in _VDB_RESERVED:
            raise VdbError(f"metadata: key {key!r} is written by clfluid or OpenVDB itself; "
                           f"choose another (reserved: {', '.join(FRAME_KEYS + _VDB_RESERVED)})")
        if isinstance(value, (str, bool)):
            out[key] = value
        elif isinstance(value, numbers.Integral) and abs(int(value)) <= _EXACT_INT:
            out[key] = float(value)
        elif isinstance(value, numbers.Real) and not isinstance(value, numbers.Integral):
            out[key] = float(value)
        else:
            raise VdbError(f"metadata[{key!r}]: expected a str, bool, float or int up to 2**53, got {value!r}")
    return out


def write_vdb(path, fields, *, voxel_size, time, frame, metadata=None) -> Path:
    """Write one frame as an OpenVDB file, atomically (a temporary name, then a rename).

    Parameters
    ----------
    path : path-like
        The file, ending in ``.vdb`` (the suffix volume tools recognise).
    fields : dict of str to ndarray, each shape (nz, ny, nx)
        ``density`` and any other fields (e.g. ``vx``, ``vy``, ``vz`` in m/s), stored as
        float32 grids of those names.
    voxel_size : float (or 3 floats)
        Cell size in metres.
    time : float
        Simulated time in seconds.
    frame : int
        Frame index.
    metadata : dict, optional
        More grid metadata (str, bool, float or int values; numbers are stored as
        doubles), e.g. ``{"step": 40}``.

    Returns the path. Raises :class:`VdbError` for bad arguments (nothing is written) and
    :class:`~clfluid.errors.DiskFullError` when the disk fills (nothing is left behind).
    """
    path = Path(path)
    if path.suffix.lower() != ".vdb":
        raise VdbError(f"{path}: expected a file name ending in .vdb, got suffix {path.suffix!r}")
    arrays = _check_fields(fields)
    vs = _voxel_size(voxel_size)
    if not isinstance(frame, numbers.Integral) or frame < 0:
        raise VdbError(f"frame: expected an integer >= 0, got {frame!r}")
    if not isinstance(time, numbers.Real) or not math.isfinite(time):
        raise VdbError(f"time: expected a finite number of seconds, got {time!r}")
    nz, ny, nx = arrays[DENSITY].shape
    meta = {"frame": float(frame), "time": float(time), "resolution": np.array([nx, ny, nz], dtype=np.float64),
            **_check_metadata(metadata)}

    xuvdb = _xuvdb()
    grids = []
    for name, a in arrays.items():
        grid = xuvdb.VdbGrid.from_dense(np.ascontiguousarray(a.transpose(2, 1, 0)), voxel_size=vs,
                                        origin_world=tuple(v / 2 for v in vs), name=name,
                                        grid_class="fog volume" if name == DENSITY else "unknown")
        grid.metadata.update(meta)
        grids.append(grid)
    with atomic_path(path) as tmp:
        try:
            with warnings.catch_warnings():
                # the temporary name does not end in .vdb; the final one does (checked above)
                warnings.filterwarnings("ignore", message=".*without the '.vdb' suffix")
                xuvdb.write_vdb(tmp, grids)
        except OSError as exc:
            if is_disk_full(exc):
                raise DiskFullError(f"{path}: no space left on device while writing the VDB frame") from None
            raise VdbError(f"{path}: cannot write the VDB frame ({describe_os_error(exc)})") from None
    return path


def read_vdb(path):
    """Read a frame written by :func:`write_vdb`.

    Returns ``(fields, voxel_size, metadata)``: ``{name: float32 [z, y, x]}`` in the file's
    order (``density`` first), the voxel size in metres (a float; 3 floats if the file's
    voxels are not cubes) and the metadata of the ``density`` grid (``frame``, ``time`` and
    whatever the writer added, numbers as floats; ``resolution`` gives the shape and
    is dropped). Raises :class:`VdbError` naming the file when it is missing, damaged or
    not a frame of this layout.
    """
    path = Path(path)
    if not path.is_file():
        raise VdbError(f"{path}: VDB frame file not found")
    xuvdb = _xuvdb()
    try:
        grids = xuvdb.read_vdb(str(path))
    except OSError as exc:
        raise VdbError(f"{path}: cannot read the VDB frame ({describe_os_error(exc)})") from None
    except Exception as exc:   # xuvdb raises ValueError, KeyError, struct.error, ... on damaged files
        raise VdbError(f"{path}: not a readable OpenVDB file ({type(exc).__name__}: {str(exc)[:300]})") from None
    by_name = {g.name: g for g in grids}
    if DENSITY not in by_name:
        raise VdbError(f"{path}: no {DENSITY!r} grid (has {sorted(by_name)})")
    first = by_name[DENSITY]
    meta = dict(first.metadata)
    missing = [k for k in FRAME_KEYS if k not in meta]
    if missing:
        raise VdbError(f"{path}: grid {DENSITY!r} has no {', '.join(missing)} metadata; not a clfluid VDB frame")
    shape = tuple(int(n) for n in np.ravel(meta.pop("resolution")))
    if len(shape) != 3 or min(shape) < 1:
        raise VdbError(f"{path}: metadata resolution {shape}: expected 3 positive integers (nx, ny, nz)")
    meta["frame"] = int(meta["frame"])
    vs = tuple(float(v) for v in first.voxel_size)
    fields = {}
    for name in (DENSITY, *(n for n in by_name if n != DENSITY)):
        g = by_name[name]
        if np.dtype(g.dtype) != np.float32:
            raise VdbError(f"{path}: grid {name!r} holds {np.dtype(g.dtype)} values; expected float32")
        if (tuple(float(v) for v in g.voxel_size) != vs or not g.is_axis_aligned
                or not np.allclose(g.origin_world, np.asarray(vs) / 2)):
            raise VdbError(f"{path}: grid {name!r} has another transform than {DENSITY!r} "
                           f"(voxel size {tuple(g.voxel_size)} vs {vs}); not a clfluid VDB frame")
        bbox = g.bbox()
        if bbox is not None and (min(bbox[0]) < 0 or any(hi >= n for hi, n in zip(bbox[1], shape))):
            raise VdbError(f"{path}: grid {name!r} has voxels at {bbox}, outside the resolution {shape}")
        dense, _ = g.to_dense(bbox=((0, 0, 0), tuple(n - 1 for n in shape)))
        fields[name] = np.ascontiguousarray(dense.transpose(2, 1, 0), dtype=np.float32)
    voxel_size = vs[0] if vs[0] == vs[1] == vs[2] else vs
    return fields, voxel_size, meta


def export_vdb_sequence(run_dir, out_dir, frames=None) -> list[Path]:
    """Write the frames of run folder ``run_dir`` as ``out_dir/density_NNNN.vdb``, one
    file per frame, with the velocity grids ``vx, vy, vz`` when the run saved them.

    ``frames``: the frame indices to export (default: all). Returns the paths written.
    """
    files = {int(p.stem.split("_")[1]): p for p in list_frames(run_dir)}
    if not files:
        raise FrameError(f"{run_dir}: no frames (expected {Path(run_dir) / 'frames' / 'density_NNNN.exr'})")
    wanted = sorted(files) if frames is None else [int(i) for i in frames]
    missing = [i for i in wanted if i not in files]
    if missing:
        raise FrameError(f"frames: {run_dir} has frames {min(files)}..{max(files)}; no frame {missing[:5]}")
    with_velocity = bool(wanted) and _has_velocity(files[wanted[0]])
    written = []
    for index in wanted:
        fr = read_frame(files[index], velocity=with_velocity)
        written.append(write_vdb(Path(out_dir) / f"density_{index:04d}.vdb", {DENSITY: fr.density, **fr.velocity},
                                 voxel_size=fr.voxel_size, time=fr.time, frame=fr.frame, metadata={"step": fr.step}))
    return written


def _has_velocity(path) -> bool:
    try:
        read_frame(path, velocity=True)
    except FrameError:
        return False
    return True


class VdbFormat(FilePerFrame):
    """The ``vdb`` frame format of a run folder (``output.format: vdb``):
    ``frames/density_NNNN.vdb``, one OpenVDB file per frame written by :func:`write_vdb`."""

    name = "vdb"
    suffix = "vdb"
    codecs = ("default",)

    def write_file(self, path, density, *, voxel_size, frame, time, step, velocity, codec):
        density, velocity = check_volume(density, velocity)
        return write_vdb(path, {DENSITY: density, **velocity}, voxel_size=voxel_size, time=time, frame=frame,
                         metadata={"step": step})

    def read_file(self, path, *, velocity=False):
        fields, h, meta = read_vdb(path)
        missing = [n for n in VELOCITY_CHANNELS if n not in fields]
        if velocity and missing:
            raise FrameError(f"{path}: velocity grid {missing[0]!r} missing (run with output.save_velocity: true)")
        return Frame(density=fields[DENSITY], voxel_size=h if isinstance(h, tuple) else (h, h, h),
                     frame=int(meta.get("frame", -1)),
                     time=float(meta.get("time", float("nan"))), step=int(meta.get("step", -1)),
                     velocity={n: fields[n] for n in VELOCITY_CHANNELS} if velocity else {}, path=Path(path))


__all__ = ["DENSITY", "VdbError", "VdbFormat", "export_vdb_sequence", "read_vdb", "write_vdb"]
