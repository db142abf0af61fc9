"""Output-folder safety: what an output folder may be, what ``--overwrite`` may remove, and
one writer at a time.

Every command that writes a folder (simulate, interpolate, render, run) claims it with
:func:`claim_output_folder`, which

1. resolves the path (``.``, ``..``, symlinks) and refuses a file, a path under a file, a
   dangling symlink, and a folder that is, holds or lies inside one of the command's
   inputs;
2. takes an exclusive lock (:func:`folder_lock`, ``fcntl.flock`` on ``.NAME.lock`` beside
   the folder) for as long as the command runs, so a second writer is refused, naming
   the process that holds the lock. The kernel drops the lock when its process dies,
   so the lock file of a killed run never blocks a resume;
3. under the lock, refuses a non-empty folder unless ``overwrite``, and with
   ``overwrite`` removes nothing but a folder clfluid wrote (recognised by its record
   file), never the file system root, the home folder, the working folder or one of its
   ancestors.

Folders created on the way to the output are removed again when the claim fails, so a
refused command leaves nothing behind.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import sys
import time
from contextlib import contextmanager
from pathlib import Path

from clfluid.errors import DiskFullError, FolderLockedError, RunFolderError, is_disk_full

#: files whose presence (a JSON object naming clfluid in its provenance) marks a folder as clfluid's
RECORD_FILES = ("run.json", "render.json", "stage.json", "experiment.json")
#: a resumable simulation that has not written its run.json yet holds this
CHECKPOINT_FILE = "checkpoint.npz"


def _shown(given, real: Path) -> str:
    given = str(given)
    return given if Path(given).absolute() == real else f"{given} (-> {real})"


def lock_path(folder: Path) -> Path:
    return folder.parent / f".{folder.name}.lock"


def resolve_output(out, *, inputs=(), removing=False, replaces_whole=False) -> Path:
    """``out`` resolved, after the checks that need no lock (see the module docstring).

    ``removing``: the command may delete what is in the folder (``--overwrite``);
    ``replaces_whole``: the finished output replaces the folder itself (staged commands).
    """
    given = out
    out = Path(out)
    if str(given) == "":
        raise RunFolderError("--out: expected a folder path, got an empty string")
    if out.is_symlink() and not out.exists():
        raise RunFolderError(f"{given}: is a symbolic link to {os.readlink(out)}, which does not exist; "
                             "remove the link or point it at a folder")
    real = Path(os.path.realpath(out))
    shown = _shown(given, real)
    if real.exists() and not real.is_dir():
        raise RunFolderError(f"{shown}: exists and is a file, not a folder; choose another --out")
    for parent in real.parents:
        if parent.exists():
            if not parent.is_dir():
                raise RunFolderError(f"{shown}: {parent} is a file, not a folder; choose another --out")
            break
    if removing or replaces_whole:
        cwd = Path(os.path.realpath(os.getcwd()))
        home = Path(os.path.realpath(os.path.expanduser("~")))
        if real == Path(real.anchor):
            raise RunFolderError(f"{shown}: refusing to replace the root of the file system; choose a subfolder")
        if real == home:
            raise RunFolderError(f"{shown}: refusing to replace the home folder; choose a subfolder")
        if real == cwd or real in cwd.parents:
            raise RunFolderError(f"{shown}: refusing to replace the working folder or one of its ancestors; "
                                 "choose a subfolder")
    for inp in inputs:
        if inp is None:
            continue
        r = Path(os.path.realpath(inp))
        if r == real or real in r.parents or r in real.parents:
            kind = "config file" if r.is_file() else "run folder"
            raise RunFolderError(f"{shown}: the output folder must lie outside the {kind} {inp} this command "
                                 "reads (and not contain it); choose another --out")
    return real


def _is_record(p: Path) -> bool:
    """Whether file ``p`` is a record clfluid wrote: a JSON object whose ``provenance``
    names the clfluid version (every record carries it)."""
    try:
        if p.is_symlink() or not p.is_file() or p.stat().st_size > 64 << 20:
            return False
        obj = json.loads(p.read_bytes())
    except (OSError, ValueError):
        return False
    return isinstance(obj, dict) and isinstance(obj.get("provenance"), dict) and "clfluid" in obj["provenance"]


def _is_checkpoint(p: Path) -> bool:
    """Whether ``p`` is a simulation checkpoint (an .npz holding clfluid's metadata and
    step index), without reading its arrays."""
    import zipfile

    try:
        with zipfile.ZipFile(p) as z:
            names = set(z.namelist())
    except (OSError, zipfile.BadZipFile, ValueError):
        return False
    return {"__meta__.npy", "step_index.npy"} <= names


def is_clfluid_folder(folder: Path) -> bool:
    """Whether ``folder`` holds a record clfluid writes (one of :data:`RECORD_FILES`, see
    :func:`_is_record`, or a simulation checkpoint)."""
    folder = Path(folder)
    return (_is_checkpoint(folder / CHECKPOINT_FILE) and not (folder / CHECKPOINT_FILE).is_symlink()) \
        or any(_is_record(folder / name) for name in RECORD_FILES)


def damaged_records(folder: Path) -> list[str]:
    """The record files of ``folder`` that exist but are not valid JSON objects."""
    out = []
    for name in RECORD_FILES:
        p = Path(folder) / name
        try:
            if p.is_file():
                if not isinstance(json.loads(p.read_bytes()), dict):
                    out.append(name)
        except (OSError, ValueError):
            out.append(name)
    return out


def check_not_being_written(folder, what="input"):
    """Refuse to read ``folder`` while another clfluid command holds its lock (its frames
    would be those of a run still going on)."""
    real = Path(os.path.realpath(folder))
    path = lock_path(real)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError:
        return                       # no lock file (or unreadable): nobody holds it
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError as exc:
        if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
            raise FolderLockedError(f"{folder}: the {what} is being written by {_holder(path)}; "
                                    "wait for it to finish") from None
        raise
    finally:
        os.close(fd)


def check_contents(real: Path, given, *, overwrite: bool, hint="use --overwrite to replace it"):
    """Refuse a non-empty folder unless ``overwrite``, and one clfluid did not write."""
    if not real.is_dir():
        return
    entries = sorted(p.name for p in real.iterdir())
    if not entries:
        return
    shown = _shown(given, real)
    if not overwrite:
        raise RunFolderError(f"{shown}: folder exists and is not empty; {hint}")
    if not is_clfluid_folder(real):
        damaged = damaged_records(real)
        if damaged:
            raise RunFolderError(
                f"{shown}: its {', '.join(damaged)} is damaged (not a JSON object), so clfluid cannot tell the "
                "folder is its own and --overwrite leaves it alone; remove the folder yourself or choose another --out")
        listing = ", ".join(entries[:5]) + (", ..." if len(entries) > 5 else "")
        raise RunFolderError(
            f"{shown}: --overwrite replaces only a folder clfluid wrote (holding one of {', '.join(RECORD_FILES)}); "
            f"this one holds {len(entries)} other entr{'y' if len(entries) == 1 else 'ies'} ({listing}); "
            "remove it yourself or choose another --out")


def _holder(path: Path) -> str:
    try:
        info = json.loads(path.read_text())
        return (f"process {info.get('pid')} (`{info.get('command', '?')}`, since {info.get('started', '?')})")
    except (OSError, ValueError):
        return "another process"


@contextmanager
def folder_lock(folder: Path, given=None):
    """Hold an exclusive lock on output folder ``folder`` (resolved) for the block.

    Raises :class:`~clfluid.errors.FolderLockedError` naming the holder when another
    process has it. The lock file is removed on release.
    """
    folder = Path(folder)
    path = lock_path(folder)
    shown = _shown(given if given is not None else folder, folder)
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise
            raise FolderLockedError(f"{shown}: another clfluid command is writing this folder: {_holder(path)} "
                                    f"holds {path}; wait for it to finish or stop it") from None
        try:      # the holder before us may have removed the file after we opened it
            same = os.fstat(fd).st_ino == os.stat(path, follow_symlinks=False).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        info = {"pid": os.getpid(), "command": " ".join(["clfluid", *sys.argv[1:]])[:300],
                "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        os.ftruncate(fd, 0)
        os.write(fd, json.dumps(info).encode())
        yield path
    finally:
        try:
            os.unlink(path)
        except FileNotFoundError:
            pass
        os.close(fd)


def _make_parents(folder: Path) -> list[Path]:
    """Create the missing ancestors of ``folder``; return the ones created (outermost first)."""
    missing = [p for p in reversed(folder.parents) if not p.exists()]
    for p in missing:
        try:
            p.mkdir()
        except FileExistsError:
            pass
    return missing


@contextmanager
def claim_output_folder(out, *, overwrite=False, keep_contents=False, inputs=(), replaces_whole=False,
                        hint="use --overwrite to replace it"):
    """Check, lock and (under the lock) check the contents of output folder ``out``;
    yield its resolved path. See the module docstring.

    ``keep_contents``: the command continues what the folder holds (``--resume``, an
    experiment's output), so a non-empty folder is not refused."""
    real = resolve_output(out, inputs=inputs, removing=overwrite, replaces_whole=replaces_whole)
    created = _make_parents(real)
    try:
        with folder_lock(real, out):
            if not keep_contents:
                check_contents(real, out, overwrite=overwrite, hint=hint)
            yield real
    except BaseException:
        for p in reversed(created):        # leave no empty folders behind a refused command
            try:
                p.rmdir()
            except OSError:
                break
        raise


@contextmanager
def staged_disk_full(given):
    """For commands that write through a staging folder: a full disk ends in a
    :class:`~clfluid.errors.DiskFullError` that says the output folder ``given`` is as it
    was, and how to go on."""
    try:
        yield
    except (OSError, DiskFullError) as exc:
        if isinstance(exc, DiskFullError) or is_disk_full(exc):
            raise DiskFullError(f"disk full while writing {given}: {exc}; {given} is as it was before (nothing "
                                "was replaced, the partial output is removed); free some space and run the same "
                                "command again") from None
        raise
