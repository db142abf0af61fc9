"""One input of an interpolation: a run folder's frames, read on demand, and what its
record says of their simulated times (the interpolation's inputs, a guide)."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from clfluid.config.loader import ConfigError
from clfluid.deform import speed as speed_mod
from clfluid.io.formats import FrameError
from clfluid.io.run_folder import RUN_JSON, RunFolder, split_index


class InputSequence:
    """One input run folder (:class:`~clfluid.io.run_folder.RunFolder`, any format): its
    frames, read on demand (two cached)."""

    def __init__(self, run_dir, label, src):
        self.dir = Path(run_dir)
        self.label = label
        self.folder = RunFolder(self.dir)
        if not self.folder.has_record():
            raise ConfigError(src, f"inputs.{label}", f"{self.dir} is not a run folder (no {RUN_JSON}); run `clfluid simulate` first")
        self.record = self.folder.record
        try:
            n = len(self.folder)
        except FrameError as exc:
            raise ConfigError(src, f"inputs.{label}", str(exc)) from None
        if not n:
            raise ConfigError(src, f"inputs.{label}", f"{self.dir} has no frames ({self.folder.pattern})")
        self.folder.check_numbered()
        first = self.folder.read(0)
        self.shape = first.density.shape
        self.voxel_size = first.voxel_size
        self._read = lru_cache(maxsize=2)(self._read_uncached)

    def __len__(self):
        return len(self.folder)

    def _read_uncached(self, i: int) -> np.ndarray:
        return self.folder.density(i)

    def frame(self, i: int) -> np.ndarray:
        return self._read(int(i))

    def read(self, i: int) -> np.ndarray:
        """Frame ``i`` read from disk and checked (shape, finite), not cached."""
        return self._read_uncached(int(i))

    def split(self, index: float):
        """``(i0, s)``: the frame before fractional ``index`` and the weight of the next
        one (0 when the next is not needed), as :meth:`upload` uses them."""
        return split_index(index, len(self), speed_mod.INDEX_TOLERANCE)

    def upload(self, index: float, lo, hi):
        """Copy the two frames around ``index`` into device arrays ``lo``, ``hi``;
        return the weight ``s`` of ``hi`` (0: ``hi`` was not needed and not copied)."""
        i0, s = self.split(index)
        lo.set(self.frame(i0))
        if s:
            hi.set(self.frame(i0 + 1))
        return s

    def mean_speed(self):
        return self.record.get("probe", {}).get("mean_speed_m_s")

    def _saving(self):
        """``(dt, save_every)`` of the simulation that wrote the frames, or None where the
        record does not say (an interpolation's frames)."""
        if self.record.get("kind") != "simulation":
            return None
        try:
            t = (self.record.get("config") or {})["time"]
            dt, every = float(t["dt"]), int(t.get("save_every", 1))
        except (KeyError, TypeError, ValueError):
            return None
        return (dt, every) if dt > 0 and every >= 1 and np.isfinite(dt) else None

    def frame_interval(self):
        """Simulated seconds from one frame to the next (``time.dt * time.save_every`` of
        the simulation that wrote them), or None where the record does not say (an
        interpolation's frames)."""
        saving = self._saving()
        return None if saving is None else saving[0] * saving[1]

    def frame_times(self):
        """The simulated time of every frame, s (float64, one per frame), or None where
        the record does not say. A simulation's frame ``i`` is taken after step
        ``(i + 1) * save_every``, at that step times ``dt`` (the time its frame
        carries); an interpolation's times are in its run.json (``frames.time_s``)."""
        n = len(self)
        saving = self._saving()
        if saving is not None:
            dt, every = saving
            return np.arange(1, n + 1, dtype=np.int64) * every * dt
        times = (self.record.get("frames") or {}).get("time_s")
        try:
            times = np.asarray(times, np.float64)
        except (TypeError, ValueError):
            return None
        if times.ndim != 1 or times.size < n or not np.all(np.isfinite(times[:n])):
            return None
        return times[:n]

    def source_xy(self, index):
        """Where the simulation's first source is at (fractional) frame ``index``, in
        view-plane cells ``(x, y)``, or None when the run records no source. Frame ``i``
        of a simulation is taken after step ``(i + 1) * save_every``."""
        cfg = self.record.get("config") or {}
        sources = cfg.get("sources") or []
        try:
            h = float(cfg["grid"]["cell_size"])
            dt = float(cfg["time"]["dt"])
            every = int(cfg["time"].get("save_every", 1))
            centre = np.asarray(sources[0]["centre"], np.float64)
            moving = np.asarray(sources[0].get("moving_velocity", (0.0, 0.0, 0.0)), np.float64)
        except (KeyError, IndexError, TypeError, ValueError):
            return None
        time = (float(index) + 1.0) * every * dt
        pos = (centre + moving * time) / h
        _, ny, nx = self.shape
        return np.array([min(max(pos[0], 0.0), nx), min(max(pos[1], 0.0), ny)])


def member_keys(cfg) -> list[str]:
    """The config keys of ``inputs.members``' runs, as messages name them."""
    return [f"inputs.members[{i}].run" for i in range(len(cfg.inputs.members))]


def member_sequences(cfg, src="<config>") -> tuple[list, list[str]]:
    """``(an InputSequence per member of inputs.members, their config keys)``; members
    on different grids are a :class:`ConfigError` naming the first that differs."""
    keys = member_keys(cfg)
    seqs = [InputSequence(m.run, key.removeprefix("inputs."), src) for key, m in zip(keys, cfg.inputs.members)]
    for key, seq in zip(keys[1:], seqs[1:]):
        if seq.shape != seqs[0].shape:
            raise ConfigError(src, key, f"the inputs' grids differ: {seqs[0].dir} has (nz, ny, nx) = "
                                        f"{seqs[0].shape}, {seq.dir} has {seq.shape}")
    return seqs, keys
