"""clfluid's one exception base and the exit status of every failure class.

Every error clfluid raises for the user derives from :class:`ClfluidError`, whose
``exit_code`` says how the command line ends: ``clfluid.cli.main`` catches this one type
(plus the operating system's ``OSError`` and ``MemoryError``, see :func:`exit_code_of`)
and prints ``str(err)``, never a traceback.

========  =================================================================
exit      meaning
========  =================================================================
0         success
1         the computation failed (a field became non-finite)
2         bad input or environment: config, arguments, output folder, locks,
          permissions, a file where a folder should be, disk full, memory
130, 143  interrupted by SIGINT / SIGTERM, with a checkpoint where one exists
========  =================================================================
"""

from __future__ import annotations

import errno
import signal

EXIT_COMPUTATION = 1
EXIT_INPUT = 2
EXIT_SIGINT = 128 + signal.SIGINT      # 130
EXIT_SIGTERM = 128 + signal.SIGTERM    # 143


class ClfluidError(Exception):
    """Base of every error meant for the user; ``str(err)`` is the message."""

    exit_code = EXIT_INPUT


class ComputationError(ClfluidError):
    """The computation itself failed (e.g. a field became NaN or infinite)."""

    exit_code = EXIT_COMPUTATION


class RunFolderError(ClfluidError, RuntimeError):
    """An output or run folder cannot be used as asked (exists, is a file, holds an input,
    nothing to resume, ...)."""


class RecordError(RunFolderError, ValueError):
    """A record clfluid wrote (``run.json``, a checkpoint, ...) is damaged or not clfluid's."""


class FolderLockedError(RunFolderError):
    """Another clfluid process is writing the same output folder."""


class ExperimentError(ClfluidError, ValueError):
    """A stage of an experiment cannot be done from what is on disk (a figure, report or
    validation input is missing or not what it needs)."""


class DiskFullError(ClfluidError):
    """The disk (or quota) is full; the message says what was kept and how to go on."""


class ResourceError(ClfluidError):
    """The run would need more memory than the device or the host has."""


class UsageError(ClfluidError):
    """Command-line arguments that do not go together or do not parse."""


class Interrupted(ClfluidError):
    """The run stopped on SIGINT or SIGTERM after saving a checkpoint."""

    def __init__(self, message, signum=signal.SIGINT):
        super().__init__(message)
        self.signum = signum

    @property
    def exit_code(self):
        return 128 + int(self.signum)


class Terminated(KeyboardInterrupt):
    """SIGTERM outside a simulation's step loop: unwinds like Ctrl-C (staging folders are
    removed, locks released) and exits with 143."""


#: errno values that mean "no space left": the disk, or the user's quota
DISK_FULL_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT})


def is_disk_full(exc: BaseException) -> bool:
    """Whether ``exc`` (an ``OSError``, or an error a library raised with its text) says
    the disk or quota is full."""
    if isinstance(exc, OSError) and exc.errno in DISK_FULL_ERRNOS:
        return True
    text = str(exc).lower()
    return "no space left" in text or "disk quota exceeded" in text


def describe_os_error(exc: OSError) -> str:
    """A one-line message for an ``OSError``: the path(s), what went wrong and a hint."""
    where = " -> ".join(str(p) for p in (exc.filename, exc.filename2) if p is not None)
    what = exc.strerror or str(exc)
    hint = {
        errno.EACCES: "check the folder's permissions, or choose another --out",
        errno.EPERM: "check the folder's permissions, or choose another --out",
        errno.EROFS: "the file system is read-only; choose another --out",
        errno.ENOTDIR: "a part of this path is a file, not a folder",
        errno.EISDIR: "this is a folder, not a file",
        errno.EEXIST: "something is already there",
        errno.ENOSPC: "free some space and run again",
        errno.EDQUOT: "free some space and run again",
    }.get(exc.errno)
    return (f"{where}: " if where else "") + what + (f" ({hint})" if hint else "")


def exit_code_of(exc: BaseException) -> int:
    """The exit status for ``exc``: the one place where failure classes meet exit codes."""
    if isinstance(exc, ClfluidError):
        return exc.exit_code
    if isinstance(exc, Terminated):
        return EXIT_SIGTERM
    if isinstance(exc, KeyboardInterrupt):
        return EXIT_SIGINT
    if isinstance(exc, FloatingPointError):
        return EXIT_COMPUTATION
    return EXIT_INPUT          # OSError, MemoryError: the environment, not the computation


__all__ = ["ClfluidError", "ComputationError", "DiskFullError", "ExperimentError", "FolderLockedError", "Interrupted",
           "RecordError", "ResourceError", "RunFolderError", "Terminated", "UsageError", "describe_os_error",
           "exit_code_of",
           "is_disk_full", "EXIT_COMPUTATION", "EXIT_INPUT", "EXIT_SIGINT", "EXIT_SIGTERM"]
