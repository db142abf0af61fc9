"""Frame formats of a run folder, behind one small interface and a registry.

A format stores the frames of one run folder: each frame is a density volume
``[z, y, x]`` float32 with, optionally, the cell-centred velocity ``vx, vy, vz`` (m/s),
and per frame its index, simulated time (s) and step; per run the voxel size (m).
:class:`clfluid.io.run_folder.RunFolder` is the only caller; everything else goes
through it.

=========  ==========================================  ================================
name       where the frames are                        codecs (first: the default)
=========  ==========================================  ================================
``exr``    ``frames/density_NNNN.exr``, one per frame  ``zip``, ``zips``, ``piz``,
                                                       ``rle``, ``none``, ``zip-half``,
                                                       ``piz-half`` (half: lossy)
``zarr``   ``frames.zarr``, one store per run, one     ``lz4``, ``zstd``, ``none``
           chunk per frame
``vdb``    ``frames/density_NNNN.vdb``, one per frame  ``default``
=========  ==========================================  ================================

Adding a format: one module with a subclass of :class:`FrameFormat` (a format with one
file per frame needs only :class:`FilePerFrame`'s ``write_file`` and ``read_file``),
one line in :data:`_BUILTIN`, and its test.
"""

from __future__ import annotations

import importlib
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from clfluid.errors import ClfluidError

VELOCITY_CHANNELS = ("vx", "vy", "vz")


class FrameError(ClfluidError, ValueError):
    """A frame file is missing, truncated or not in clfluid's layout."""


class FormatError(ClfluidError, ValueError):
    """An unknown frame format or codec, or a folder whose format cannot be told."""


@dataclass
class Frame:
    """One volume frame read back from disk."""

    density: np.ndarray            # (nz, ny, nx) float32
    voxel_size: tuple
    frame: int
    time: float
    step: int = -1
    velocity: dict = field(default_factory=dict)   # name -> (nz, ny, nx) float32
    path: Path | None = None


def check_volume(density, velocity=None):
    """``density`` as a float32 array ``(nz, ny, nx)`` and ``velocity`` as a dict of
    three of the same shape (or empty); ``ValueError`` naming what is wrong."""
    density = np.asarray(density)
    if density.ndim != 3:
        raise ValueError(f"density: expected a 3D array (nz, ny, nx), got shape {density.shape}")
    vel = {}
    if velocity is not None:
        for name, comp in zip(VELOCITY_CHANNELS, velocity):
            comp = np.asarray(comp)
            if comp.shape != density.shape:
                raise ValueError(f"velocity {name}: expected shape {density.shape}, got {comp.shape}")
            vel[name] = comp
    return density, vel


class FrameFormat:
    """How the frames of a run folder are stored; subclasses set ``name``, ``codecs``
    (the first is the default), ``lossy`` (the codecs that do not keep float32 exactly)
    and implement the methods below."""

    name = ""
    codecs: tuple = ()
    lossy: frozenset = frozenset()
    #: what run.json records as ``frames.pattern``
    pattern = ""

    def codec(self, codec=None) -> str:
        """``codec`` checked against :attr:`codecs` (None: the default)."""
        if codec is None:
            return self.codecs[0]
        if codec not in self.codecs:
            raise FormatError(f"codec: the {self.name} format takes one of {', '.join(self.codecs)}, got {codec!r}")
        return codec

    def detect(self, folder: Path) -> bool:
        """Whether ``folder`` holds frames in this format."""
        raise NotImplementedError

    def indices(self, folder: Path) -> list[int]:
        """The indices of the complete frames in ``folder``, sorted."""
        raise NotImplementedError

    def location(self, folder: Path, index: int) -> str:
        """Where frame ``index`` lives, for messages."""
        raise NotImplementedError

    def write(self, folder: Path, index: int, density, *, voxel_size, time, step=-1, velocity=None, codec=None):
        """Write frame ``index`` (a crash leaves no partial frame among :meth:`indices`)."""
        raise NotImplementedError

    def read(self, folder: Path, index: int, *, velocity=False) -> Frame:
        """Read frame ``index``; :class:`FrameError` naming the frame when it is broken."""
        raise NotImplementedError

    def remove_all(self, folder: Path):
        """Remove every frame of this format from ``folder`` (``--overwrite``)."""
        raise NotImplementedError

    def prepare(self, folder: Path, frames: int | None = None):
        """Make what an empty run of this format holds before its first frame;
        ``frames``, when known, is how many frames the run will write (a hint a format
        may use to size its storage once)."""


class FilePerFrame(FrameFormat):
    """A format with one file ``frames/density_NNNN.SUFFIX`` per frame, each written
    atomically (a temporary name, then a rename). Subclasses set ``suffix`` and
    implement :meth:`write_file` and :meth:`read_file`."""

    suffix = ""

    @property
    def pattern(self):
        return f"frames/density_%04d.{self.suffix}"

    def path(self, folder: Path, index: int) -> Path:
        return Path(folder) / "frames" / f"density_{int(index):04d}.{self.suffix}"

    def files(self, folder: Path) -> list[Path]:
        return sorted((Path(folder) / "frames").glob(f"density_[0-9][0-9][0-9][0-9]*.{self.suffix}"))

    def detect(self, folder):
        return bool(self.files(folder))

    def indices(self, folder):
        out = []
        for p in self.files(folder):
            m = re.fullmatch(rf"density_(\d+)\.{self.suffix}", p.name)
            if m is None:
                raise FrameError(f"{p}: frame file name is not density_NNNN.{self.suffix}")
            out.append(int(m.group(1)))
        return sorted(out)

    def location(self, folder, index):
        return str(self.path(folder, index))

    def write(self, folder, index, density, *, voxel_size, time, step=-1, velocity=None, codec=None):
        return self.write_file(self.path(folder, index), density, voxel_size=voxel_size, frame=index, time=time,
                               step=step, velocity=velocity, codec=self.codec(codec))

    def read(self, folder, index, *, velocity=False):
        return self.read_file(self.path(folder, index), velocity=velocity)

    def remove_all(self, folder):
        for p in self.files(folder):
            p.unlink()

    def prepare(self, folder, frames=None):
        (Path(folder) / "frames").mkdir(parents=True, exist_ok=True)

    def write_file(self, path: Path, density, *, voxel_size, frame, time, step, velocity, codec):
        raise NotImplementedError

    def read_file(self, path: Path, *, velocity=False) -> Frame:
        raise NotImplementedError


#: name -> "module:class"; imported on first use, so a format whose library is missing
#: costs nothing until it is asked for
_BUILTIN = {
    "exr": "clfluid.io.formats.exr:ExrFormat",
    "zarr": "clfluid.io.formats.zarr_store:ZarrFormat",
    # VDB: clfluid/io/formats/vdb.py (class VdbFormat(FilePerFrame), suffix "vdb"),
    # written beside this module; until it is there, asking for it names what is missing
    "vdb": "clfluid.io.formats.vdb:VdbFormat",
}
_LOADED: dict[str, FrameFormat] = {}

#: format names in the order :func:`detect_format` tries them
FORMAT_NAMES = tuple(_BUILTIN)
DEFAULT_FORMAT = "exr"


def register(name: str, target: str):
    """Register format ``name`` as ``"module:class"`` (for plug-ins and tests)."""
    global FORMAT_NAMES
    _BUILTIN[name] = target
    _LOADED.pop(name, None)
    FORMAT_NAMES = tuple(_BUILTIN)


def get_format(name: str) -> FrameFormat:
    """The format registered as ``name``; :class:`FormatError` when unknown or when its
    module cannot be imported (a missing library)."""
    if name in _LOADED:
        return _LOADED[name]
    if name not in _BUILTIN:
        raise FormatError(f"format: expected one of {', '.join(_BUILTIN)}, got {name!r}")
    module, cls = _BUILTIN[name].split(":")
    try:
        fmt = getattr(importlib.import_module(module), cls)()
    except ImportError as exc:
        raise FormatError(f"format {name!r} is not available here ({exc}); install what it needs or choose "
                          f"another of {', '.join(n for n in _BUILTIN if n != name)}") from None
    _LOADED[name] = fmt
    return fmt


def detect_format(folder, record: dict | None = None) -> FrameFormat:
    """The format of the frames in run folder ``folder``: the one ``run.json`` names
    (``frames.format``; a record without it predates formats and means ``exr``) when its
    frames are there, else the first format whose frames are found."""
    folder = Path(folder)
    named = ((record or {}).get("frames") or {}).get("format")
    if named is None and (record or {}).get("frames"):
        named = DEFAULT_FORMAT
    if named is not None:
        fmt = get_format(named)
        if fmt.detect(folder):
            return fmt
    for name in FORMAT_NAMES:
        try:
            fmt = get_format(name)
        except FormatError:
            continue
        if fmt.detect(folder):
            return fmt
    raise FrameError(f"{folder}: no frames (expected {folder}/frames/density_NNNN.exr, .vdb or {folder}/frames.zarr, "
                     "as written by clfluid simulate or clfluid interpolate)")
