"""Atomic file replacement: write to a temporary name in the same folder, then rename."""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_path(path):
    """Yield a temporary path beside ``path``; on success it is renamed to ``path``,
    on any error (or interrupt) it is removed, so ``path`` is either old or complete."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_umask())   # mkstemp makes 0600; give the usual permissions
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path, data: bytes):
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(data)
    return Path(path)


@contextmanager
def staged_folder(out):
    """Yield a staging folder ``.NAME.partial`` beside the folder ``out``; when the block
    succeeds the staging folder replaces ``out`` whole, and on any error (or interrupt)
    it is removed, so ``out`` is either what it was or complete.

    ``out`` is resolved first (a symlink is followed: the folder it points to is
    replaced). The old folder is renamed aside (``.NAME.old``) before the new one is
    renamed into place and removed only after, so no moment holds neither; a
    ``.NAME.old`` left by a process killed between the two renames is put back (or
    removed, when the new folder made it) by the next call. The caller holds the
    folder's lock (:func:`clfluid.io.guard.claim_output_folder`), so the leftovers of a
    killed run are never another live run's.
    """
    import shutil

    out = Path(os.path.realpath(out))
    stage = out.parent / f".{out.name}.partial"
    old = out.parent / f".{out.name}.old"
    if old.is_dir():
        if out.exists():
            shutil.rmtree(old)
        else:
            old.rename(out)
    if stage.is_symlink() or stage.is_file():
        stage.unlink()
    elif stage.exists():
        shutil.rmtree(stage)
    try:
        # inside the try: a signal that lands just after the folder is made removes it too
        stage.mkdir(parents=True)
        yield stage
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    try:
        if out.exists():
            out.rename(old)
        stage.rename(out)
    except BaseException:
        if old.exists() and not out.exists():
            old.rename(out)
        shutil.rmtree(stage, ignore_errors=True)
        raise
    shutil.rmtree(old, ignore_errors=True)
