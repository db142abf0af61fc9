"""The ``exr`` format: one OpenEXR file per frame, ``frames/density_NNNN.exr``
(layout: :mod:`clfluid.io.frames`)."""

from __future__ import annotations

from clfluid.io import frames
from clfluid.io.formats import FilePerFrame


class ExrFormat(FilePerFrame):
    name = "exr"
    suffix = "exr"
    codecs = tuple(frames.CODECS)
    lossy = frozenset(c for c in frames.CODECS if c.endswith("-half"))

    def write_file(self, path, density, *, voxel_size, frame, time, step, velocity, codec):
        return frames.write_frame(path, density, voxel_size=voxel_size, frame=frame, time=time, step=step,
                                  velocity=velocity, codec=codec)

    def read_file(self, path, *, velocity=False):
        return frames.read_frame(path, velocity=velocity)
