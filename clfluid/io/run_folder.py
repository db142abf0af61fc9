"""Run folders: :class:`RunFolder`, provenance, atomic JSON and checkpoints.

A run folder holds ``run.json`` (provenance, timings, records), its frames (in one of
the formats of :mod:`clfluid.io.formats`: ``frames/density_NNNN.exr`` by default) and,
while a run can still be resumed, ``checkpoint.npz``. Every file is written to a
temporary name in the same folder and renamed into place, so a reader never sees half
a file; see docs/run-folders.md.
"""

from __future__ import annotations

import hashlib
import io
import json
import platform
import subprocess
import sys
import zipfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np

import clfluid
from clfluid.errors import RecordError
from clfluid.io import formats
from clfluid.io.atomic import atomic_write_bytes, staged_folder
from clfluid.io.formats import FormatError, FrameError, detect_format, get_format
from clfluid.io.guard import claim_output_folder, staged_disk_full

RUN_JSON = "run.json"
CHECKPOINT = "checkpoint.npz"
#: the record of one stage of an experiment, in its stage folder (:mod:`clfluid.experiment.records`)
STAGE_JSON = "stage.json"
#: the record of an experiment's plan and runs, in its output folder
EXPERIMENT_JSON = "experiment.json"


def write_json(path, obj):
    return atomic_write_bytes(path, (json.dumps(obj, indent=2, allow_nan=True) + "\n").encode())


#: a record larger than this is not one clfluid wrote (the largest are a few MB)
MAX_RECORD_BYTES = 256 << 20


def read_json(path) -> dict:
    """Read a JSON record (an object); a damaged one raises :class:`~clfluid.errors.RecordError`
    naming the file and what is wrong with it."""
    path = Path(path)
    size = path.stat().st_size
    if size > MAX_RECORD_BYTES:
        raise RecordError(f"{path}: {size} bytes, more than any record clfluid writes ({MAX_RECORD_BYTES} bytes); "
                          "not a clfluid record")
    try:
        obj = json.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise RecordError(f"{path}: not a text file (byte {exc.start} is not UTF-8); the record is damaged") from None
    except json.JSONDecodeError as exc:
        raise RecordError(f"{path}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg}); "
                          "the record is damaged") from None
    if not isinstance(obj, dict):
        raise RecordError(f"{path}: expected a JSON object, got {type(obj).__name__}; the record is damaged")
    return obj


def config_hash(resolved: dict) -> str:
    """Content hash of a resolved config (canonical JSON, SHA-256, 16 hex digits)."""
    blob = json.dumps(resolved, sort_keys=True, separators=(",", ":")).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def git_revision() -> str | None:
    """The git revision of the clfluid source tree, when it is a checkout."""
    here = Path(__file__).resolve().parents[2]
    try:
        out = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5)
        if out.returncode != 0:
            return None
        dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5).stdout.strip()
        return out.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return None


def provenance(rt) -> dict:
    # here, not at the top: pyopencl costs 0.05 s of import, and the experiment layer
    # (`clfluid run --list`) loads this module without running anything
    import pyopencl as cl

    return {
        "clfluid": clfluid.__version__,
        "git_revision": git_revision(),
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "pyopencl": cl.VERSION_TEXT,
        "machine": platform.platform(),
        "device": rt.describe(),
    }


def save_checkpoint(path, state: dict, meta: dict):
    """Write ``state`` (name -> ndarray/scalar) and ``meta`` (JSON) atomically as .npz."""
    buf = io.BytesIO()
    np.savez(buf, __meta__=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8), **state)
    return atomic_write_bytes(path, buf.getvalue())


def load_checkpoint(path):
    """``(state, meta)`` saved by :func:`save_checkpoint`; a damaged file raises
    :class:`~clfluid.errors.RecordError`."""
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(bytes(z["__meta__"]).decode())
            state = {k: z[k].copy() for k in z.files if k != "__meta__"}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        if isinstance(exc, OSError) and exc.errno is not None:
            raise
        raise RecordError(f"{path}: the checkpoint is damaged ({type(exc).__name__}: {str(exc)[:200]}); "
                          "it cannot be resumed") from None
    if not isinstance(meta, dict):
        raise RecordError(f"{path}: the checkpoint's metadata is not a JSON object; it cannot be resumed")
    return state, meta


class RunFolder:
    """One run folder: its record, its frames in whichever format they are, and the
    checks every reader needs, written once.

    Reading (``RunFolder(path)``): the format is told from ``run.json`` or the files
    (:func:`clfluid.io.formats.detect_format`); :meth:`read` returns a checked frame
    (the shape of the first frame read, finite density), :meth:`blend` a fractional
    frame. Writing (``RunFolder(path, format="zarr", codec="lz4")``): :meth:`write_frame`,
    :meth:`write_record`, :meth:`save_checkpoint`; the folder is claimed and, for staged
    commands, staged by :func:`create_run_folder`.

    Parameters
    ----------
    path : path-like
        The run folder.
    format, codec : str, optional
        For writing: the frame format (:data:`clfluid.io.formats.FORMAT_NAMES`, default
        ``exr``) and its codec (None: the format's default). For reading leave them
        None: the folder's own format is used.
    """

    def __init__(self, path, *, format=None, codec=None):
        self.path = Path(path)
        self._format = None if format is None else get_format(format)
        self.codec = None if self._format is None else self._format.codec(codec)
        self._indices = None
        self._shape = None
        self._record = None

    @classmethod
    def with_frames(cls, path):
        """The run folder ``path`` for reading; :class:`~clfluid.io.formats.FrameError`
        when it is missing or holds no frames in any format."""
        path = Path(path)
        if not path.is_dir():
            raise FrameError(f"{path}: run folder not found")
        folder = cls(path)
        if not folder.indices():
            raise FrameError(f"{path}: no frames (expected {path}/{folder.pattern}, as written by clfluid "
                             "simulate or clfluid interpolate)")
        return folder

    # -- what is there --------------------------------------------------------------
    @property
    def record_path(self) -> Path:
        return self.path / RUN_JSON

    def has_record(self) -> bool:
        return self.record_path.is_file()

    @property
    def record(self) -> dict:
        """``run.json`` (read once); :class:`~clfluid.errors.RecordError` when damaged,
        ``FileNotFoundError`` when missing."""
        if self._record is None:
            self._record = read_json(self.record_path)
        return self._record

    @property
    def format(self):
        """The frame format (:class:`clfluid.io.formats.FrameFormat`)."""
        if self._format is None:
            self._format = detect_format(self.path, self.record if self.has_record() else None)
        return self._format

    def indices(self) -> list[int]:
        """The indices of the complete frames, sorted (read once)."""
        if self._indices is None:
            self._indices = self.format.indices(self.path)
        return self._indices

    def __len__(self):
        return len(self.indices())

    def check_numbered(self):
        """Refuse frames that are not numbered ``0 .. n - 1``."""
        idx = self.indices()
        if idx != list(range(len(idx))):
            missing = sorted(set(range(max(idx) + 1)) - set(idx))
            raise FrameError(f"{self.path}/{self.format.pattern.split('/')[0]}: frames are not numbered "
                             f"0..{len(idx) - 1} (missing {[self.format.location(self.path, i) for i in missing[:3]]})")

    def location(self, index) -> str:
        return self.format.location(self.path, index)

    @property
    def pattern(self) -> str:
        return self.format.pattern

    def frames_record(self, count, **extra) -> dict:
        """The ``frames`` entry of a run record: count, format, codec, pattern."""
        return {"count": count, "format": self.format.name, "codec": self.codec or self.format.codecs[0],
                "pattern": self.pattern, **extra}

    # -- reading --------------------------------------------------------------------
    def read(self, index, *, velocity=False, check=True):
        """Frame ``index`` (:class:`clfluid.io.formats.Frame`); with ``check`` its
        density must have the shape of the first frame read and be finite."""
        fr = self.format.read(self.path, int(index), velocity=velocity)
        if check:
            d = fr.density
            if self._shape is None:
                self._shape = d.shape
            elif d.shape != self._shape:
                raise FrameError(f"{self.location(index)}: volume shape {d.shape} differs from the first frame's "
                                 f"{self._shape}")
            # a finite sum means every value is finite (a NaN or an infinity makes the
            # float32 sum NaN or infinite); only a non-finite sum, from overflow or a
            # bad value, needs the cell-by-cell test, which costs half as much again
            if not np.isfinite(d.sum()) and not np.all(np.isfinite(d)):
                raise FrameError(f"{self.location(index)}: density holds NaN or infinite values")
        return fr

    def density(self, index) -> np.ndarray:
        """The checked density of frame ``index``, (nz, ny, nx) float32."""
        return self.read(index).density

    def blend(self, index: float, *, tolerance=0.0) -> np.ndarray:
        """The density at fractional position ``index`` of the frame sequence (0 ..
        ``len - 1``, clamped): the linear blend ``(1 - w) D[i] + w D[i + 1]`` of its two
        neighbours in float64, returned as float32 (the frame itself when ``w <=
        tolerance`` or at the last frame), as the interpolation reads its inputs."""
        idx = self.indices()
        if not idx:
            raise FrameError(f"{self.path}: no frames")
        i0, w = split_index(index, len(idx), tolerance)
        d = self.density(idx[i0])
        if not w:
            return d
        return ((1.0 - w) * d.astype(np.float64) + w * self.density(idx[i0 + 1])).astype(np.float32)

    # -- writing --------------------------------------------------------------------
    def write_frame(self, index, density, *, voxel_size, time, step=-1, velocity=None, frame=None):
        """Write frame ``index`` in the folder's format and codec (``frame``, if given,
        must equal ``index``: the pipeline's writer passes it along)."""
        if frame is not None and int(frame) != int(index):
            raise ValueError(f"frame: expected {index}, got {frame}")
        self._indices = None
        return self.format.write(self.path, int(index), density, voxel_size=voxel_size, time=time, step=step,
                                 velocity=velocity, codec=self.codec)

    def remove_frames(self):
        """Remove the frames of every known format (``--overwrite`` of a run folder)."""
        for name in formats.FORMAT_NAMES:     # as it is now: formats.register adds to it
            try:
                get_format(name).remove_all(self.path)
            except FormatError:
                continue
        self._indices = None

    def write_record(self, rec: dict):
        self._record = rec
        return write_json(self.record_path, rec)

    @property
    def checkpoint_path(self) -> Path:
        return self.path / CHECKPOINT

    def save_checkpoint(self, state: dict, meta: dict):
        return save_checkpoint(self.checkpoint_path, state, meta)

    def load_checkpoint(self):
        return load_checkpoint(self.checkpoint_path)


#: where a run record keeps its compute seconds, by kind (run.json ``timings``)
COMPUTE_KEYS = {"simulation": "simulate_s", "interpolation": "compute_s"}


def compute_seconds(rec: dict) -> float:
    """The compute seconds of a simulation's or an interpolation's run record (its
    ``run.json``): the step loop's ``simulate_s``, the frame loop's ``compute_s``; KeyError
    naming what is missing."""
    key = COMPUTE_KEYS.get(rec.get("kind"))
    if key is None:
        raise KeyError(f"kind {rec.get('kind')!r} (expected one of {list(COMPUTE_KEYS)})")
    return float(rec["timings"][key])


def split_index(index: float, n: int, tolerance=0.0):
    """``(i0, w)`` of fractional position ``index`` in a sequence of ``n`` frames
    (clamped to ``0 .. n - 1``): the frame before it and the weight of the next one, 0
    when within ``tolerance`` of ``i0`` or at the last frame."""
    index = float(np.clip(index, 0.0, n - 1))
    i0 = min(int(np.floor(index + tolerance)), n - 1)
    w = index - i0
    if w <= tolerance or i0 == n - 1:
        return i0, 0.0
    return i0, w


@contextmanager
def create_run_folder(out, *, format=None, codec=None, overwrite=False, inputs=()):
    """Claim output folder ``out`` (:func:`clfluid.io.guard.claim_output_folder`),
    write into a staging folder beside it and commit it whole when the block succeeds
    (:func:`clfluid.io.atomic.staged_folder`); yields the staging :class:`RunFolder`.
    A failure, a full disk or an interrupt leaves ``out`` as it was."""
    with staged_disk_full(out), \
            claim_output_folder(out, overwrite=overwrite, inputs=inputs, replaces_whole=True) as real, \
            staged_folder(real) as stage:
        yield RunFolder(stage, format=format, codec=codec)
