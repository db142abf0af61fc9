"""Schema of a smoke simulation config (``clfluid simulate CONFIG.yaml``).

Units: lengths in metres, times in seconds, velocities in m/s, densities in arbitrary
"smoke units", temperatures in kelvin relative to an arbitrary offset. Grid indices
(the probe) are cell indices ``(i, j, k)`` = ``(x, y, z)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, Optional

from clfluid.config.loader import build_dataclass, load_config, option as _f, to_dict
from clfluid.io.formats import FORMAT_NAMES, FormatError, get_format  # the format registry and its names

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class GridConfig:
    resolution: tuple[int, int, int] = _f((48, 48, 24), "cells (nx, ny, nz): x horizontal/wind axis, y up, z depth (view axis)", min=2)
    cell_size: float = _f(0.02, "edge length h of a cubic cell, metres", exclusive_min=0.0)


@dataclass(frozen=True)
class TimeConfig:
    dt: float = _f(0.04, "time step, seconds", exclusive_min=0.0)
    steps: int = _f(90, "number of time steps", min=1)
    save_every: int = _f(1, "write a frame every this many steps", min=1)
    cfl: Optional[float] = _f(None, "optional CFL limit: max cells moved per sub-step; a step whose max velocity*dt/h exceeds it is split into equal sub-steps (null: no limit)", exclusive_min=0.0)
    max_substeps: int = _f(8, "upper bound on sub-steps per step when cfl is set", min=1)

    def validate(self):
        if self.save_every > self.steps:
            raise ValueError(("save_every", f"expected at most time.steps = {self.steps} (else no frame is written), "
                                            f"got {self.save_every}"))


@dataclass(frozen=True)
class BoundaryConfig:
    xlo: str = _f("wall", "x = 0 face: wall (no flow through) or open (pressure 0 outside)", choices=("wall", "open"))
    xhi: str = _f("open", "x = nx face", choices=("wall", "open"))
    ylo: str = _f("wall", "floor (y = 0)", choices=("wall", "open"))
    yhi: str = _f("open", "ceiling (y = ny)", choices=("wall", "open"))
    zlo: str = _f("wall", "front (z = 0)", choices=("wall", "open"))
    zhi: str = _f("wall", "back (z = nz)", choices=("wall", "open"))


@dataclass(frozen=True)
class AdvectionConfig:
    scheme: str = _f("semi-lagrangian", "semi-lagrangian (RK2 back-trace, trilinear) or maccormack (with clamping)", choices=("semi-lagrangian", "maccormack"))
    velocity_trace: str = _f("auto", "where the velocity faces' RK2 midpoint velocity comes from: faces, each face interpolates it at its own midpoint "
                             "(the trace of clfluid before 2026-12-25); cells (semi-lagrangian only), the mean of its two cells' midpoint velocities, "
                             "traced once per cell with the scalars (second order still, the advection about 40 % cheaper; docs/benchmarks.md); "
                             "auto, cells under semi-lagrangian and faces under maccormack", choices=("auto", "faces", "cells"))

    def validate(self):
        if self.velocity_trace == "cells" and self.scheme != "semi-lagrangian":
            raise ValueError(("velocity_trace", f"cells needs scheme: semi-lagrangian, got scheme: {self.scheme} "
                              "(MacCormack traces every face both ways; use velocity_trace: faces or auto)"))

    def resolved_velocity_trace(self) -> str:
        """``faces`` or ``cells``: what ``auto`` stands for under this scheme."""
        if self.velocity_trace != "auto":
            return self.velocity_trace
        return "cells" if self.scheme == "semi-lagrangian" else "faces"


@dataclass(frozen=True)
class FluidConfig:
    buoyancy_alpha: float = _f(0.0, "alpha of Fedkiw 2001: downward acceleration per unit smoke density, m/s^2")
    buoyancy_beta: float = _f(1.0, "beta of Fedkiw 2001: upward acceleration per kelvin above ambient, m/s^2/K")
    ambient_temperature: float = _f(0.0, "T_amb, kelvin (same offset as the sources' temperature)")
    vorticity_epsilon: float = _f(0.3, "vorticity confinement strength epsilon (dimensionless; force = epsilon*h*(N x omega))", min=0.0)


@dataclass(frozen=True)
class ScheduleConfig:
    kind: str = _f("constant", "constant: value; ramp: linear from start to end between times t0 and t1, held outside", choices=("constant", "ramp"))
    value: float = _f(0.0, "constant strength (kind: constant)")
    start: float = _f(0.0, "strength at and before t0 (kind: ramp)")
    end: float = _f(0.0, "strength at and after t1 (kind: ramp)")
    t0: float = _f(0.0, "ramp start time, seconds", min=0.0)
    t1: Optional[float] = _f(None, "ramp end time, seconds (null: the end of the run)", min=0.0)

    READS: ClassVar[dict] = {"kind": {"constant": ("value",), "ramp": ("start", "end", "t0", "t1")}}

    def at(self, time: float, end_time: float) -> float:
        """Strength at ``time`` (seconds); ``end_time`` stands in for a null ``t1``."""
        if self.kind == "constant":
            return self.value
        t1 = end_time if self.t1 is None else self.t1
        if time <= self.t0 or t1 <= self.t0:
            return self.start if time <= self.t0 else self.end
        if time >= t1:
            return self.end
        s = (time - self.t0) / (t1 - self.t0)
        return (1.0 - s) * self.start + s * self.end

    def validate(self):
        if self.kind == "ramp" and self.t1 is not None and self.t1 < self.t0:
            raise ValueError(("t1", f"expected t1 >= t0 = {self.t0}, got {self.t1}"))


@dataclass(frozen=True)
class WindConfig:
    mode: str = _f("force", "force: horizontal acceleration (m/s^2) on the flow; inflow: the x = 0 face (must be a wall) blows in at the scheduled speed (m/s)", choices=("force", "inflow"))
    strength: ScheduleConfig = _f(ScheduleConfig(), "wind strength over time: m/s^2 (force) or m/s (inflow), +x blows from the left")
    y_range: Optional[tuple[float, float]] = _f(None, "force mode: only cells whose centre height (metres) lies in [lo, hi] (null: everywhere)")
    direction: tuple[float, float] = _f((1.0, 0.0), "force mode: horizontal direction (dx, dz) the wind blows towards, normalised (+z: away from the camera at z = 0, -z: towards it); inflow blows along +x, through the x = 0 face")

    READS: ClassVar[dict] = {"mode": {"force": ("y_range", "direction"), "inflow": ()}}

    def validate(self):
        dx, dz = self.direction
        if not (math.isfinite(dx) and math.isfinite(dz)) or math.hypot(dx, dz) == 0.0:
            raise ValueError(("direction", f"expected a finite non-zero horizontal direction [dx, dz], got {list(self.direction)}"))
        if self.mode == "inflow" and tuple(self.direction) != (1.0, 0.0):
            raise ValueError(("direction", f"inflow blows in through the x = 0 face, so it needs direction [1, 0], got {list(self.direction)}"))


@dataclass(frozen=True)
class SourceConfig:
    shape: str = _f("sphere", "sphere or box", choices=("sphere", "box"))
    centre: Vec3 = _f((0.48, 0.12, 0.24), "centre at time 0, metres (x, y, z)")
    radius: float = _f(0.06, "sphere radius, metres", exclusive_min=0.0)
    half_size: Vec3 = _f((0.05, 0.05, 0.05), "box half extents, metres (x, y, z)", exclusive_min=0.0)
    density_rate: float = _f(4.0, "smoke density injected per second inside the source", min=0.0)
    temperature: float = _f(1.0, "source temperature, kelvin (same offset as ambient); cells inside are heated to it")
    velocity: Vec3 = _f((0.0, 0.0, 0.0), "velocity imposed inside the source, m/s (all zero: none)")
    moving_velocity: Vec3 = _f((0.0, 0.0, 0.0), "velocity of the source itself, m/s: centre(t) = centre + moving_velocity*t")
    start: float = _f(0.0, "emission starts at this time, seconds", min=0.0)
    stop: Optional[float] = _f(None, "emission stops at this time, seconds (null: never)", min=0.0)

    READS: ClassVar[dict] = {"shape": {"sphere": ("radius",), "box": ("half_size",)}}


@dataclass(frozen=True)
class ObstacleConfig:
    centre: Vec3 = _f((0.0, 0.0, 0.0), "box centre, metres")
    half_size: Vec3 = _f((0.1, 0.1, 0.1), "box half extents, metres", exclusive_min=0.0)


@dataclass(frozen=True)
class PressureConfig:
    tolerance: float = _f(1e-4, "stop when ||r||2 / ||b||2 <= tolerance (relative residual)", exclusive_min=0.0, max=1.0)
    max_iterations: int = _f(100, "iteration cap of the preconditioned conjugate gradient", min=1)
    preconditioner: str = _f("multigrid", "multigrid (geometric W-cycle, MGPCG), jacobi, or none", choices=("multigrid", "jacobi", "none"))
    warm_start: str = _f("extrapolate", "initial guess: previous (last step's pressure) or extrapolate (2 p_n - p_(n-1)); either falls back to zero when that is better", choices=("previous", "extrapolate"))


@dataclass(frozen=True)
class ProbeConfig:
    cell: Optional[tuple[int, int, int]] = _f(None, "cell index (i, j, k) = (x, y, z) whose speed |u| is recorded every step (null: see position)", min=0)
    position: Optional[Vec3] = _f(None, "or the probe's position in metres (x, y, z), which stays put when the resolution changes (null and no cell: the first source's initial centre)", min=0.0)

    def validate(self):
        if self.cell is not None and self.position is not None:
            raise ValueError(("position", "give the probe as cell or as position, not both"))


def check_frame_format(fmt, codec):
    """Refuse a codec the frame format does not take (``validate`` of the output sections)."""
    try:
        frame_format = get_format(fmt)
    except FormatError as exc:
        raise ValueError(("format", str(exc))) from None
    try:
        frame_format.codec(codec)
    except FormatError as exc:
        raise ValueError(("codec", str(exc).removeprefix("codec: "))) from None


FORMAT_DOC = ("how the frames are stored: exr, one OpenEXR file per frame (frames/density_NNNN.exr, float32); "
              "zarr, one Zarr store per run (frames.zarr, one chunk per frame, opened lazily by xarray and Dask); "
              "vdb, one OpenVDB file per frame (frames/density_NNNN.vdb); docs/run-folders.md")
CODEC_DOC = ("the format's compression (null: its default, lossless): exr zip (default), zips, piz, rle (twice as fast to write as zip, a "
             "little larger), none, or "
             "zip-half / piz-half (half floats: lossy, ~3 significant digits); zarr lz4 (default), zstd, none; "
             "sizes and speeds in docs/benchmarks.md")


@dataclass(frozen=True)
class FrameOutputConfig:
    """How a run's frames are stored: an interpolation's ``output``, and the frame part of
    a simulation's (:class:`OutputConfig`)."""

    format: str = _f("exr", FORMAT_DOC, choices=FORMAT_NAMES)
    codec: Optional[str] = _f(None, CODEC_DOC)

    def validate(self):
        check_frame_format(self.format, self.codec)


@dataclass(frozen=True)
class OutputConfig(FrameOutputConfig):
    """What a simulation writes: its frames (:class:`FrameOutputConfig`), and more."""

    save_velocity: bool = _f(False, "also write cell-centred velocity channels vx, vy, vz (m/s) into each frame")
    checkpoint_every: int = _f(20, "write a resumable checkpoint every this many steps", min=1)


@dataclass(frozen=True)
class SimulationConfig:
    """A smoke simulation. Every physical parameter lives here; see each field's doc."""

    name: str = _f("smoke", "a label for the run")
    grid: GridConfig = _f(GridConfig(), "the grid")
    time: TimeConfig = _f(TimeConfig(), "time stepping")
    boundaries: BoundaryConfig = _f(BoundaryConfig(), "kind of each domain face")
    advection: AdvectionConfig = _f(AdvectionConfig(), "advection scheme")
    fluid: FluidConfig = _f(FluidConfig(), "buoyancy and vorticity confinement")
    wind: WindConfig = _f(WindConfig(), "horizontal wind (+x unless wind.direction says otherwise)")
    sources: tuple[SourceConfig, ...] = _f((SourceConfig(),), "smoke sources")
    obstacles: tuple[ObstacleConfig, ...] = _f((), "static solid boxes")
    pressure: PressureConfig = _f(PressureConfig(), "pressure projection solver")
    probe: ProbeConfig = _f(ProbeConfig(), "speed probe (paper section 6.2)")
    output: OutputConfig = _f(OutputConfig(), "what is written")

    def validate(self):
        nx, ny, nz = self.grid.resolution
        h = self.grid.cell_size
        if self.probe.cell is not None:
            for axis, (c, n) in enumerate(zip(self.probe.cell, (nx, ny, nz))):
                if not 0 <= c < n:
                    raise ValueError((f"probe.cell[{axis}]", f"expected 0 <= index < {n} (grid resolution {list(self.grid.resolution)}), got {c}"))
        if self.wind.mode == "inflow" and self.boundaries.xlo != "wall":
            raise ValueError(("wind.mode", "inflow needs boundaries.xlo: wall (the inflow face), got xlo: open"))
        extent = (nx * h, ny * h, nz * h)
        if self.probe.position is not None and not all(0.0 <= c <= e for c, e in zip(self.probe.position, extent)):
            raise ValueError(("probe.position", f"expected a point inside the domain [0, {extent}] metres, got {list(self.probe.position)}"))
        for i, s in enumerate(self.sources):
            if s.stop is not None and s.stop < s.start:
                raise ValueError((f"sources[{i}].stop", f"expected stop >= start = {s.start}, got {s.stop}"))
            if not all(0.0 <= c <= e for c, e in zip(s.centre, extent)):
                raise ValueError((f"sources[{i}].centre", f"expected a point inside the domain [0, {extent}] metres, got {list(s.centre)}"))

    @property
    def end_time(self) -> float:
        return self.time.dt * self.time.steps

    def probe_cell(self) -> tuple[int, int, int]:
        if self.probe.cell is not None:
            return self.probe.cell
        h = self.grid.cell_size
        c = self.probe.position
        if c is None:
            c = self.sources[0].centre if self.sources else tuple(n * h / 2 for n in self.grid.resolution)
        return tuple(min(max(int(ci / h), 0), n - 1) for ci, n in zip(c, self.grid.resolution))


def load_simulation_config(path, overrides=()) -> SimulationConfig:
    """Read, override (``--set a.b=value``) and validate a simulation config."""
    return load_config(SimulationConfig, path, overrides)


def simulation_config_from_dict(data: dict, src="<dict>") -> SimulationConfig:
    return build_dataclass(SimulationConfig, data, src=src)


__all__ = ["SimulationConfig", "load_simulation_config", "simulation_config_from_dict", "to_dict"]
