"""The simulation object: owns the device state and ``step()``.

One step (Stam 1999 / Fedkiw et al. 2001 splitting), all on the device:

1. advect velocity, density and temperature with the divergence-free velocity;
2. inject the sources (density, heat, optional velocity) at their current position;
3. forces: buoyancy, vorticity confinement, wind (force mode);
4. boundary velocities (walls, obstacles, wind inflow);
5. pressure projection to the configured relative residual.

The velocity leaving a step is therefore divergence-free (to the solver tolerance),
which is what the probe records and the frames store.
"""

from __future__ import annotations

import logging
import math
import time as _time
from dataclasses import dataclass, field

import numpy as np
import pyopencl.array as cla

from clfluid.cl.memory import MemoryEstimate
from clfluid.config.simulation import SimulationConfig
from clfluid.errors import ComputationError
from clfluid.sim.advect import Advector
from clfluid.sim.boundary import BoundaryConditions
from clfluid.sim.diagnostics import Diagnostics
from clfluid.sim.forces import Forces
from clfluid.sim.grid import Boundaries, Grid
from clfluid.sim.pressure import PressureSolver
from clfluid.sim.reduce import Reducer
from clfluid.sim.sources import SourceShape, Sources, obstacle_flags

logger = logging.getLogger(__name__)

STAGES = ("advection", "sources", "forces", "projection", "checks")
FIELDS = ("u", "v", "w", "density", "temperature")


class NonFiniteFieldError(ComputationError, FloatingPointError):
    """A field became NaN or infinite; the message names the step and the field."""


@dataclass
class StepRecord:
    step: int
    time: float
    substeps: int
    iterations: int
    residual: float
    converged: bool
    max_divergence: float = float("nan")   # after projection, cells per step


@dataclass
class StageTimer:
    """Wall time per stage, measured with the queue synchronised at stage boundaries."""

    queue: object
    totals: dict = field(default_factory=lambda: {s: 0.0 for s in STAGES})

    def __post_init__(self):
        self._t = None
        self._stage = None

    def start(self, stage):
        self.queue.finish()
        now = _time.perf_counter()
        if self._stage is not None:
            self.totals[self._stage] += now - self._t
        self._stage, self._t = stage, now

    def stop(self):
        self.queue.finish()
        if self._stage is not None:
            self.totals[self._stage] += _time.perf_counter() - self._t
        self._stage = None


def grid_of(cfg: SimulationConfig) -> Grid:
    nx, ny, nz = cfg.grid.resolution
    return Grid(nx, ny, nz, cfg.grid.cell_size)


def boundaries_of(cfg: SimulationConfig) -> Boundaries:
    b = cfg.boundaries
    return Boundaries(b.xlo, b.xhi, b.ylo, b.yhi, b.zlo, b.zhi)


class Simulation:
    """A smoke simulation on one OpenCL device.

    Parameters
    ----------
    config : SimulationConfig
        The validated config (see :mod:`clfluid.config.simulation` for units).
    rt : clfluid.cl.Runtime
        Context and queue.
    """

    def __init__(self, config: SimulationConfig, rt):
        self.config = config
        self.rt = rt
        self.grid = g = grid_of(config)
        self.boundaries = b = boundaries_of(config)
        q = rt.queue
        boxes = [(o.centre, o.half_size) for o in config.obstacles]
        self.flags_host = obstacle_flags(g, boxes)
        self.flags = cla.to_device(q, self.flags_host) if boxes else None

        self.u = cla.zeros(q, g.u_shape, np.float32)
        self.v = cla.zeros(q, g.v_shape, np.float32)
        self.w = cla.zeros(q, g.w_shape, np.float32)
        self.density = cla.zeros(q, g.shape, np.float32)
        self.temperature = cla.zeros(q, g.shape, np.float32)
        self.temperature.fill(np.float32(config.fluid.ambient_temperature))
        # advection writes into these, then the pairs are swapped (no copies)
        self._u2 = cla.empty_like(self.u)
        self._v2 = cla.empty_like(self.v)
        self._w2 = cla.empty_like(self.w)
        self._d2 = cla.empty_like(self.density)
        self._t2 = cla.empty_like(self.temperature)

        self.advector = Advector(rt, g, b, scheme=config.advection.scheme, flags=self.flags,
                                 velocity_trace=config.advection.resolved_velocity_trace())
        self.forces = Forces(rt, g, b, flags=self.flags)
        self.sources = Sources(rt, g)
        self.bc = BoundaryConditions(rt, g, b, flags=self.flags)
        p = config.pressure
        self.solver = PressureSolver(rt, g, b, flags=self.flags, tolerance=p.tolerance,
                                     max_iterations=p.max_iterations, preconditioner=p.preconditioner,
                                     warm_start=p.warm_start)
        self.reducer = Reducer(rt)
        self.diagnostics = Diagnostics(rt, g)
        self.source_shapes = [
            SourceShape(shape=s.shape, centre=s.centre, radius=s.radius, half_size=s.half_size,
                        density_rate=s.density_rate, temperature=s.temperature,
                        velocity=s.velocity if any(s.velocity) else None,
                        moving_velocity=s.moving_velocity)
            for s in config.sources
        ]
        self.probe_cell = config.probe_cell()
        self._probe = cla.zeros(q, max(config.time.steps, 1), np.float32)
        self.step_index = 0
        self.time = 0.0
        self.records: list[StepRecord] = []
        self.timer = StageTimer(q)

    # --- state -----------------------------------------------------------------
    def state(self) -> dict:
        """Host copies of everything needed to resume bit-identically."""
        st = {name: getattr(self, name).get() for name in FIELDS}
        st["pressure"] = self.solver.warm_start_state()
        st["probe"] = self._probe.get()
        st["step_index"] = np.int64(self.step_index)
        st["time"] = np.float64(self.time)
        return st

    def load_state(self, st: dict) -> None:
        for name in FIELDS:
            arr = st[name]
            if arr.shape != getattr(self, name).shape:
                raise ValueError(f"checkpoint field {name}: shape {arr.shape} does not match the grid {getattr(self, name).shape}")
            getattr(self, name).set(np.ascontiguousarray(arr, dtype=np.float32))
        self.solver.load_warm_start_state(st["pressure"])
        probe = np.zeros(self._probe.size, np.float32)
        n = min(probe.size, st["probe"].size)
        probe[:n] = st["probe"][:n]
        self._probe.set(probe)
        self.step_index = int(st["step_index"])
        self.time = float(st["time"])

    def probe_record(self) -> np.ndarray:
        """Speeds (m/s) at the probe cell after each completed step."""
        return self._probe.get()[: self.step_index].astype(np.float64)

    # --- stepping ----------------------------------------------------------------
    def _active_sources(self, t):
        out = []
        for shape, cfg in zip(self.source_shapes, self.config.sources):
            if t >= cfg.start and (cfg.stop is None or t < cfg.stop):
                out.append(shape)
        return out

    def _substeps(self) -> int:
        cfl = self.config.time.cfl
        if cfl is None:
            return 1
        vmax = max(self.reducer.max_abs(self.u), self.reducer.max_abs(self.v), self.reducer.max_abs(self.w))
        cells = vmax * self.config.time.dt / self.grid.h
        return int(min(max(1, math.ceil(cells / cfl)), self.config.time.max_substeps))

    def _substep(self, dt, t, timer):
        cfg = self.config
        timer.start("advection")
        self.advector.advect_fields(self.density, self.temperature, self.u, self.v, self.w, dt,
                                    out1=self._d2, out2=self._t2,
                                    out_u=self._u2, out_v=self._v2, out_w=self._w2)
        self.u, self._u2 = self._u2, self.u
        self.v, self._v2 = self._v2, self.v
        self.w, self._w2 = self._w2, self.w
        self.density, self._d2 = self._d2, self.density
        self.temperature, self._t2 = self._t2, self.temperature

        timer.start("sources")
        active = self._active_sources(t)
        if active:
            self.sources.inject(self.density, self.temperature, self.u, self.v, self.w, active, t, dt)

        timer.start("forces")
        f = cfg.fluid
        if f.buoyancy_alpha != 0.0 or f.buoyancy_beta != 0.0:
            self.forces.buoyancy(self.v, self.density, self.temperature, alpha=f.buoyancy_alpha,
                                 beta=f.buoyancy_beta, ambient=f.ambient_temperature, dt=dt)
        if f.vorticity_epsilon > 0.0:
            self.forces.vorticity_confinement(self.u, self.v, self.w, epsilon=f.vorticity_epsilon, dt=dt)
        wind = cfg.wind.strength.at(t, cfg.end_time)
        inflow = 0.0
        if cfg.wind.mode == "force":
            if wind != 0.0:
                y_range = None if cfg.wind.y_range is None else tuple(y / self.grid.h for y in cfg.wind.y_range)
                self.forces.wind(self.u, acceleration=wind, dt=dt, y_range=y_range,
                                 direction=cfg.wind.direction, w=self.w)
        else:
            inflow = wind
        self.bc.apply(self.u, self.v, self.w, inflow_u=inflow)

        timer.start("projection")
        stats = self.solver.project(self.u, self.v, self.w)
        return stats

    def step(self) -> StepRecord:
        """Advance one configured time step (possibly in CFL sub-steps)."""
        cfg = self.config
        timer = self.timer
        n_sub = self._substeps()
        dt = cfg.time.dt / n_sub
        iterations = 0
        residual = 0.0
        converged = True
        for s in range(n_sub):
            stats = self._substep(dt, self.time + s * dt, timer)
            iterations += stats.iterations
            residual = stats.residual
            converged = converged and stats.converged
        max_div = stats.max_divergence * dt / self.grid.h
        timer.start("checks")
        self.step_index += 1
        self.time = self.step_index * cfg.time.dt
        if not converged:
            logger.warning("step %d: pressure solver stopped at %d iterations, relative residual %.3g > %.3g",
                           self.step_index, iterations, residual, cfg.pressure.tolerance)
        self.check_finite()
        if self.step_index <= self._probe.size:
            self.diagnostics.probe_speed(self.u, self.v, self.w, self.probe_cell, self._probe, self.step_index - 1)
        timer.stop()
        rec = StepRecord(self.step_index, self.time, n_sub, iterations, residual, converged, max_div)
        self.records.append(rec)
        return rec

    def check_finite(self):
        names = ("density", "temperature", "u", "v", "w")
        counts = self.reducer.count_nonfinite_each([getattr(self, n) for n in names])
        for name, bad in zip(names, counts):
            if bad:
                raise NonFiniteFieldError(
                    f"step {self.step_index} (t = {self.time:.4g} s): field '{name}' has {bad} non-finite "
                    f"values; lower time.dt, set time.cfl, or check the forces and sources"
                )

    def cell_velocity(self):
        """Host cell-centred velocity (vx, vy, vz), each (nz, ny, nx), m/s."""
        return tuple(a.get() for a in self.diagnostics.cell_centred_velocity(self.u, self.v, self.w))


def memory_estimate(config: SimulationConfig):
    """What a :class:`Simulation` of ``config`` and its runner allocate, before allocating it.

    Device: about 30 float32 arrays of the grid (velocity faces and their copies,
    density, temperature, the pressure solver's vectors and multigrid levels, force and
    diagnostic scratch; MacCormack adds 16), the probe record (one float per step) and
    about 1 MiB of small buffers. Host: one frame read back (4 velocity channels with
    ``output.save_velocity``) and a checkpoint (the state copied to the host, then
    compressed into memory: ~24 floats per cell). ``tests/test_faults.py`` checks the
    device figure against what a simulation actually holds.
    """
    nx, ny, nz = (int(n) for n in config.grid.resolution)
    cells = nx * ny * nz
    faces = (nx + 1) * ny * nz + nx * (ny + 1) * nz + nx * ny * (nz + 1)
    per_cell = (120 + (64 if config.advection.scheme == "maccormack" else 0)
                + (12 if config.advection.resolved_velocity_trace() == "cells" else 0))
    device = cells * per_cell + 8 * (faces - 3 * cells) + 4 * config.time.steps + (1 << 20)
    largest = 4 * max((nx + 1) * ny * nz, nx * (ny + 1) * nz, nx * ny * (nz + 1))
    host = cells * (4 * (4 if config.output.save_velocity else 1) + 96) + 16 * config.time.steps
    return MemoryEstimate(device=device, largest_buffer=largest, host=host,
                          what=f"a simulation of grid.resolution {[nx, ny, nz]}")
