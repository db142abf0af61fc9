"""Run folders: provenance, atomic JSON and checkpoints.

A run folder holds ``run.json`` (provenance, timings, records), ``frames/`` and, while a
run can still be resumed, ``checkpoint.npz``. Every file is written to a temporary name
in the same folder and renamed into place, so a reader never sees half a file.
"""

from __future__ import annotations

import hashlib
import json
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np

from clfluid.errors import RecordError
from clfluid.io.atomic import atomic_write_bytes

RUN_JSON = "run.json"
CHECKPOINT = "checkpoint.npz"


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
    import pyopencl as cl

    import clfluid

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
    import io

    buf = io.BytesIO()
    np.savez(buf, __meta__=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8), **state)
    return atomic_write_bytes(path, buf.getvalue())


def load_checkpoint(path):
    """``(state, meta)`` saved by :func:`save_checkpoint`; a damaged file raises
    :class:`~clfluid.errors.RecordError`."""
    import zipfile

    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(bytes(z["__meta__"]).decode())
            state = {k: z[k].copy() for k in z.files if k != "__meta__"}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        if isinstance(exc, OSError) and exc.errno is not None:
            raise
        raise RecordError(f"{path}: the checkpoint is damaged ({type(exc).__name__}: {str(exc)[:200]}); "
                          "it cannot be resumed: run again with --overwrite") from None
    if not isinstance(meta, dict):
        raise RecordError(f"{path}: the checkpoint's metadata is not a JSON object; run again with --overwrite")
    return state, meta
