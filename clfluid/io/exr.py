"""Writing an OpenEXR file safely: the one place frames and rendered images go to disk.

The OpenEXR bindings write to a file name and do not always report a failed write: when
the disk fills during the last chunks, ``File.write`` can return normally and leave a
truncated file (reading it then fails with ``EXR_ERR_BAD_CHUNK_LEADER``). So
:func:`write_exr` writes to a temporary name, checks the file it got against the file's
own chunk offset table (:func:`exr_is_whole`), and only then renames it to the final
name; a truncated file is removed and reported as a full disk (or as a failed write when
the disk is not full).
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

from clfluid.errors import DiskFullError, is_disk_full
from clfluid.io.atomic import atomic_path

#: scanlines per chunk of each OpenEXR compression (its header code, 0..9)
_LINES_PER_CHUNK = {0: 1, 1: 1, 2: 1, 3: 16, 4: 32, 5: 16, 6: 32, 7: 32, 8: 32, 9: 256}
_MAGIC = 20000630
_TILED, _MULTIPART, _DEEP = 0x200, 0x1000, 0x800


def exr_is_whole(path) -> bool:
    """Whether a single-part scanline OpenEXR file holds every chunk its offset table
    lists: each offset inside the file and the last chunk's data ending within it.

    Files of other kinds (tiled, multi-part, deep, an unknown compression) are not
    checked and count as whole; a file too short for its own header is not whole.
    """
    size = os.path.getsize(path)
    with open(path, "rb") as fh:
        data = fh.read(1 << 20)     # the header and the offset table (a few KiB)
        try:
            return _chunks_fit(data, size, fh)
        except (struct.error, ValueError, KeyError, IndexError):
            return False


def _chunks_fit(data: bytes, size: int, fh) -> bool:
    """exr_is_whole on the file's first bytes ``data``, its ``size`` and open ``fh``."""
    magic, version = struct.unpack_from("<ii", data, 0)
    if magic != _MAGIC:
        return False
    if version & (_TILED | _MULTIPART | _DEEP):
        return True
    pos, attrs = 8, {}
    while True:                         # attributes: name\0 type\0 int32 size, value
        end = data.index(b"\0", pos)
        name, pos = data[pos:end], end + 1
        if not name:                    # an empty name ends the header
            break
        pos = data.index(b"\0", pos) + 1
        (length,) = struct.unpack_from("<i", data, pos)
        pos += 4
        if name in (b"dataWindow", b"compression"):
            attrs[name] = data[pos:pos + length]
        pos += length
    compression = attrs[b"compression"][0]
    if compression not in _LINES_PER_CHUNK:
        return True
    _, ymin, _, ymax = struct.unpack("<iiii", attrs[b"dataWindow"])
    lines = _LINES_PER_CHUNK[compression]
    chunks = (ymax - ymin + lines) // lines
    if pos + 8 * chunks > len(data):
        fh.seek(0)
        data = fh.read()
    offsets = struct.unpack_from(f"<{chunks}Q", data, pos)
    if any(o < pos + 8 * chunks or o + 8 > size for o in offsets):
        return False
    last = max(offsets)                 # a chunk: int32 y, int32 packed size, the data
    fh.seek(last + 4)
    (packed,) = struct.unpack("<i", fh.read(4))
    return last + 8 + packed <= size


def write_exr(path, header: dict, channels: dict, *, what: str, error) -> Path:
    """Write ``channels`` with ``header`` as the OpenEXR file ``path``, atomically.

    Parameters
    ----------
    path : path-like
        The final file name; it only ever holds a whole file.
    header, channels : dict
        As ``OpenEXR.File`` takes them.
    what : str
        What the file is, for messages ("frame", "image").
    error : type
        The exception raised when the write fails otherwise than by a full disk.

    Raises
    ------
    DiskFullError
        No space left (reported by OpenEXR, or a truncated file on a full disk).
    error
        Any other failure, or a truncated file on a disk that is not full.
    """
    import OpenEXR

    with atomic_path(path) as tmp:
        try:
            with OpenEXR.File(header, channels) as f:
                f.write(tmp)
        except RuntimeError as exc:     # OpenEXR reports I/O failures as RuntimeError
            if is_disk_full(exc):
                raise DiskFullError(f"{path}: no space left on device while writing the {what}") from None
            raise error(f"{path}: cannot write the OpenEXR {what} ({str(exc)[:300]})") from None
        if not exr_is_whole(tmp):       # the write failed without saying so
            if _disk_full(tmp):
                raise DiskFullError(f"{path}: no space left on device while writing the {what}")
            raise error(f"{path}: the OpenEXR {what} was written incompletely ({os.path.getsize(tmp)} bytes)")
    return Path(path)


def _disk_full(path) -> bool:
    """Whether the file system of ``path`` has (almost) no block left for a user."""
    st = os.statvfs(path)
    return st.f_bavail * st.f_frsize < 64 * 1024
