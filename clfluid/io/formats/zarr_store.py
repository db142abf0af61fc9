"""The ``zarr`` format: one Zarr (v3) store per run, ``RUN/frames.zarr``.

Layout, so that ``xarray.open_zarr(RUN / "frames.zarr", consolidated=False)`` and
``dask.array.from_zarr(RUN / "frames.zarr", component="density")`` open a whole run
lazily:

* ``density``: float32, shape ``(frames, nz, ny, nx)``, dimensions ``frame, z, y, x``,
  one chunk per frame;
* ``vx``, ``vy``, ``vz`` (m/s, when the run saves velocity): the same;
* ``time`` (float64, s) and ``step`` (int64): one value per frame, dimension ``frame``;
  a frame's ``time`` is written last, so a frame whose time is still NaN (the fill
  value) was cut short and is not counted;
* ``x``, ``y``, ``z`` (float64, m): the cell centres ``(i + 0.5) * voxel_size_m`` along
  each axis, dimensions ``x``, ``y``, ``z``;
* group attributes ``voxel_size_m`` (the cubic cell's edge, metres), ``volume_shape_zyx``,
  ``codec`` and ``writer`` (``clfluid``).

The volumes name ``time`` as a coordinate (CF's ``coordinates`` attribute) and every
coordinate has its ``units``, so xarray opens a run with the coordinates ``time`` (s,
along ``frame``) and ``z``, ``y``, ``x`` (m); ``ds.swap_dims(frame="time")`` indexes
the frames by time. Stores written before the coordinates (no ``x``, ``y``, ``z``) are
read as before.

Codecs: Blosc with LZ4 (``lz4``, the default) or Zstandard (``zstd``), both with byte
shuffle, or ``none``; all lossless.

zarr-python makes and resizes the arrays (their metadata); the chunks of a frame are
encoded and decoded by :class:`_Chunks` with numcodecs' Blosc directly and written as
files where zarr puts them, byte for byte what zarr writes (tested). zarr's own chunk
path (its event loop, its thread pool) costs several times the codec itself on a
locomotive frame (docs/benchmarks.md); it is still used for any store whose layout
:class:`_Chunks` does not know (another chunking, codec or store).
"""

from __future__ import annotations

import shutil
import threading
from pathlib import Path

import numpy as np

from clfluid.io.formats import VELOCITY_CHANNELS, Frame, FrameError, FrameFormat, check_volume

STORE = "frames.zarr"
DIMS = ("frame", "z", "y", "x")
#: the cell-centre coordinate arrays, one per spatial dimension (metres)
COORDS = ("z", "y", "x")


def _compressors(codec):
    from zarr.codecs import BloscCodec

    if codec == "none":
        return None
    return BloscCodec(cname=codec, clevel=5 if codec == "lz4" else 3, shuffle="shuffle", typesize=4)


_SHUFFLE = {"noshuffle": 0, "shuffle": 1, "bitshuffle": 2}


class _Chunks:
    """The chunk files of one array of a local Zarr v3 store whose chunks are one frame
    each (chunk shape ``(1, *shape[1:])``) and whose codecs are little-endian bytes,
    optionally followed by Blosc: frame ``i`` is the file ``encode_chunk_key((i, 0, ...))``
    under the array's folder. :meth:`of` returns None for any other array."""

    def __init__(self, root: Path, key, shape, dtype, blosc):
        self.root, self.key, self.shape, self.dtype, self.blosc = root, key, shape, dtype, blosc

    @classmethod
    def of(cls, array):
        from zarr.codecs import BloscCodec, BytesCodec
        from zarr.storage import LocalStore

        meta = array.metadata
        store = array.store_path.store
        if getattr(meta, "zarr_format", None) != 3 or not isinstance(store, LocalStore):
            return None
        chunks = tuple(getattr(meta.chunk_grid, "chunk_shape", ()))
        if len(chunks) != array.ndim or chunks[0] != 1 or chunks[1:] != tuple(array.shape[1:]):
            return None
        dtype = np.dtype(array.dtype)
        if dtype.byteorder == ">" or dtype.kind not in "fiu":
            return None
        codecs = tuple(meta.codecs)
        if not codecs or not isinstance(codecs[0], BytesCodec) or \
                (codecs[0].endian is not None and codecs[0].endian.value != "little"):
            return None
        blosc = None
        if len(codecs) == 2 and isinstance(codecs[1], BloscCodec):
            b = codecs[1]
            if b.typesize != dtype.itemsize:
                return None
            from numcodecs import Blosc

            blosc = Blosc(cname=b.cname.value, clevel=int(b.clevel), shuffle=_SHUFFLE[b.shuffle.value],
                          blocksize=int(b.blocksize))
        elif len(codecs) != 1:
            return None
        root = Path(store.root) / array.store_path.path
        return cls(root, meta.chunk_key_encoding.encode_chunk_key, tuple(chunks[1:]), dtype.newbyteorder("<"),
                   blosc)

    def path(self, index: int) -> Path:
        return self.root / self.key((int(index),) + (0,) * len(self.shape))

    def write(self, index, values):
        values = np.ascontiguousarray(values, self.dtype).reshape(self.shape)
        data = self.blosc.encode(values) if self.blosc is not None else values.tobytes()
        path = self.path(index)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{threading.get_ident()}.tmp")
        tmp.write_bytes(data)
        tmp.replace(path)

    def read(self, index, fill):
        """Frame ``index`` as an array of :attr:`shape`; ``fill`` where the chunk was never written."""
        try:
            data = self.path(index).read_bytes()
        except FileNotFoundError:
            return np.full(self.shape, fill, self.dtype)
        out = np.empty(self.shape, self.dtype)
        if self.blosc is None:
            if len(data) != out.nbytes:
                raise FrameError(f"{self.path(index)}: {len(data)} bytes, expected {out.nbytes}")
            out.reshape(-1).view(np.uint8)[:] = np.frombuffer(data, np.uint8)
        else:
            self.blosc.decode(data, out=out)
        return out


class _Opened(dict):
    """A store's open arrays by name, its attributes (``attrs``) and the identity of
    its root metadata file when opened (``identity``)."""

    attrs: dict
    identity: tuple


def _identity(path: Path):
    try:
        st = (path / "zarr.json").stat()
    except FileNotFoundError:
        return None
    return st.st_ino, st.st_mtime_ns


class ZarrFormat(FrameFormat):
    name = "zarr"
    codecs = ("lz4", "zstd", "none")
    pattern = STORE

    def __init__(self):
        self._groups = {}          # resolved store path -> open zarr group
        self._expected = {}        # resolved store path -> the frame count prepare() was told
        self._lock = threading.Lock()

    def store(self, folder) -> Path:
        return Path(folder) / STORE

    def detect(self, folder):
        return (self.store(folder) / "zarr.json").is_file()

    def location(self, folder, index):
        return f"{self.store(folder)} (frame {int(index)})"

    def _group(self, folder, *, create=None):
        """The store's arrays (name -> zarr array, and ``.attrs``), opened once per
        process and store (opening an array reads its metadata from disk; a store made
        anew under the same path is told by its root ``zarr.json``); ``create`` =
        (shape, codec, velocity, voxel size) makes the store when it is not there yet."""
        import zarr

        path = self.store(folder).resolve()
        with self._lock:
            g = self._groups.get(path)
            if g is not None and g.identity == _identity(path):
                return g
            if not (path / "zarr.json").is_file():
                if create is None:
                    raise FrameError(f"{path}: no Zarr store (expected {STORE} written by clfluid)")
                shape, codec, velocity, voxel = create
                g = zarr.open_group(str(path), mode="w", zarr_format=3,
                                    attributes={"writer": "clfluid", "voxel_size_m": voxel,
                                                "volume_shape_zyx": list(shape), "codec": codec})
                for name in ("density", *(VELOCITY_CHANNELS if velocity else ())):
                    g.create_array(name, shape=(0, *shape), chunks=(1, *shape), dtype="float32",
                                   compressors=_compressors(codec), fill_value=0.0, dimension_names=DIMS,
                                   attributes={"coordinates": "time"})
                g.create_array("time", shape=(0,), chunks=(1,), dtype="float64", fill_value=np.nan,
                               compressors=None, dimension_names=("frame",), attributes={"units": "s"})
                g.create_array("step", shape=(0,), chunks=(1,), dtype="int64", fill_value=-1,
                               compressors=None, dimension_names=("frame",))
                for name, n in zip(COORDS, shape):
                    g.create_array(name, shape=(n,), dtype="float64", compressors=None, dimension_names=(name,),
                                   attributes={"units": "m", "long_name": f"cell centre {name}"})
                    g[name][:] = (np.arange(n) + 0.5) * voxel
            else:
                g = zarr.open_group(str(path), mode="r+")
            opened = _Opened(g.arrays())
            opened.attrs, opened.identity = dict(g.attrs), _identity(path)
            opened.chunks = {name: _Chunks.of(arr) for name, arr in opened.items() if name not in COORDS}
            self._groups[path] = opened
            return opened

    def prepare(self, folder, frames=None):
        """Remember ``frames``: the store's arrays are then sized for that many frames
        at the first write, not grown one frame at a time (each growth rewrites every
        array's metadata; slots not written yet hold a NaN time and are not counted)."""
        with self._lock:
            self._expected[self.store(folder).resolve()] = None if frames is None else int(frames)

    def indices(self, folder):
        if not self.detect(folder):
            return []
        import zarr

        g = zarr.open_group(str(self.store(folder)), mode="r")
        return [int(i) for i in np.flatnonzero(np.isfinite(g["time"][:]))]

    def write(self, folder, index, density, *, voxel_size, time, step=-1, velocity=None, codec=None):
        codec = self.codec(codec)
        density, vel = check_volume(density, velocity)
        voxel = float(np.asarray(voxel_size, np.float64).ravel()[0])
        g = self._group(folder, create=(density.shape, codec, bool(vel), voxel))
        arr = g["density"]
        if tuple(arr.shape[1:]) != density.shape:
            raise FrameError(f"{self.store(folder)}: the store holds volumes of shape {tuple(arr.shape[1:])}, "
                             f"frame {index} has {density.shape}")
        names = ["density", *vel]
        missing = [n for n in vel if n not in g]
        if missing:
            raise FrameError(f"{self.store(folder)}: the store has no {', '.join(missing)} arrays "
                             "(it was started without velocity)")
        import zarr

        n = int(index) + 1
        if g["time"].shape[0] < n:
            expected = self._expected.get(self.store(folder).resolve())
            n = max(n, expected or 0)
        for name in (*names, "time", "step"):
            if g[name].shape[0] < n:
                g[name].resize((n, *g[name].shape[1:]))
        values = {"density": density, **vel, "step": int(step), "time": float(time)}
        # a frame is written whole: skip zarr's test of whether the chunk equals the fill
        # value (it compares the whole chunk and costs twice the encoding)
        with zarr.config.set({"array.write_empty_chunks": True}):
            for name, value in values.items():    # time last: the frame is complete
                chunks = g.chunks.get(name)
                if chunks is not None:
                    chunks.write(index, value)
                else:
                    g[name][index] = np.asarray(value, g[name].dtype)
        return self.store(folder)

    @staticmethod
    def _value(g, name, index):
        chunks = g.chunks.get(name)
        if chunks is not None:
            return chunks.read(index, g[name].fill_value)
        return np.asarray(g[name][index])

    def read(self, folder, index, *, velocity=False):
        store = self.store(folder)
        if not self.detect(folder):
            raise FrameError(f"{store}: no Zarr store (expected {STORE} written by clfluid)")
        try:
            g = self._group(folder)
            if index >= g["time"].shape[0]:          # written since the store was opened here: open again
                self.forget(folder)
                g = self._group(folder)
            t = float(self._value(g, "time", index)) if index < g["time"].shape[0] else float("nan")
            if not np.isfinite(t):
                raise FrameError(f"{store}: frame {index} is not in the store (it has {g['time'].shape[0]} slots)")
            dens = np.asarray(self._value(g, "density", index), np.float32)
            vel = {}
            if velocity:
                for name in VELOCITY_CHANNELS:
                    if name not in g:
                        raise FrameError(f"{store}: velocity array {name!r} missing (run with output.save_velocity: true)")
                    vel[name] = np.asarray(self._value(g, name, index), np.float32)
            h = float(g.attrs["voxel_size_m"])
            step = int(self._value(g, "step", index))
        except FrameError:
            raise
        except Exception as exc:  # noqa: BLE001 - a damaged store raises many kinds of errors
            raise FrameError(f"{store}: cannot read frame {index} ({type(exc).__name__}: {str(exc)[:200]})") from None
        return Frame(density=dens, voxel_size=(h, h, h), frame=int(index), time=t, step=step, velocity=vel,
                     path=store)

    def forget(self, folder):
        """Drop the arrays opened for ``folder`` (they are opened again when needed)."""
        with self._lock:
            self._groups.pop(self.store(folder).resolve(), None)

    def remove_all(self, folder):
        path = self.store(folder)
        self.forget(folder)
        with self._lock:
            self._expected.pop(path.resolve(), None)
        if path.exists():
            shutil.rmtree(path)
