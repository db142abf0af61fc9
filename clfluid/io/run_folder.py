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

from clfluid.io.atomic import atomic_write_bytes

RUN_JSON = "run.json"
CHECKPOINT = "checkpoint.npz"


def write_json(path, obj):
    return atomic_write_bytes(path, (json.dumps(obj, indent=2, allow_nan=True) + "\n").encode())


def read_json(path):
    return json.loads(Path(path).read_text())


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
    with np.load(path) as z:
        meta = json.loads(bytes(z["__meta__"]).decode())
        state = {k: z[k].copy() for k in z.files if k != "__meta__"}
    return state, meta
