"""Run a simulation into a run folder: frames as they are produced, checkpoints, run.json.

Memory stays bounded by the device state plus one host frame, whatever the number of
steps; it is estimated and checked against the device and the host before anything is
allocated. The output folder is claimed (checked and locked) for the whole run
(:mod:`clfluid.io.guard`). The first Ctrl-C (or SIGTERM) finishes the current step,
writes its frame and a checkpoint and stops (exit status 130, or 143); resuming (``clfluid
simulate --resume``, a ``clfluid run`` of the same experiment) continues from the last checkpoint and gives the same frames as an uninterrupted run
(all kernels are deterministic). A schedule that runs "to the end of the run" is
resolved to absolute times when the run starts, so extending a run cannot change the
steps already taken: such an extension is refused with the explicit value to set.

Before the timed run, :func:`warm_up` steps a throwaway simulation of the same config
twice. On a fresh PoCL cache that is where the kernels compile: each program at its build
and each kernel's work-group function at its first launch (seconds per kernel, once per
grid size; later runs read them from the cache on disk). Its wall time is recorded apart
as ``timings.compile_s``, so the step timings and the timing report measure simulation
only.
"""

from __future__ import annotations

import contextvars
import copy
import dataclasses
import gc
import logging
import os
import signal
import sys
import time as _time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from tqdm import tqdm

from clfluid.cl.loader import build_seconds
from clfluid.cl.memory import check_fits
from clfluid.config.loader import to_dict
from clfluid.config.simulation import SimulationConfig
from clfluid.errors import (ComputationError, DiskFullError, Interrupted, RecordError, RunFolderError, Terminated,
                            is_disk_full)
from clfluid.io.guard import claim_output_folder
from clfluid.io.pipeline import FrameWriter
from clfluid.io.run_folder import CHECKPOINT, RUN_JSON, RunFolder, config_hash, provenance, read_json

logger = logging.getLogger(__name__)


__all__ = ["Interrupted", "NextCommands", "RunFolderError", "load_run", "prepare_out_dir", "resolve_schedules",
           "run_simulation", "stop_requested_by"]


@dataclasses.dataclass(frozen=True)
class NextCommands:
    """What the messages of :func:`run_simulation` tell the user to do next.

    ``resume`` continues the run from its checkpoint, ``restart`` replaces what the folder
    holds, ``start`` runs into a folder that holds no run yet. The command line passes the
    commands to type (``clfluid simulate ... --resume``; for an experiment's stage the
    ``clfluid run`` command, which resumes by itself); the defaults name the Python call.
    """

    resume: str = "run_simulation(..., resume=True)"
    restart: str = "run_simulation(..., overwrite=True)"
    start: str = "run_simulation(...) without resume"

_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextmanager
def _deferred_sigint():
    """The first SIGINT or SIGTERM sets a flag (checked between steps) and records which;
    a second one interrupts at once."""
    state = {"hit": False, "signum": None}
    previous = {s: signal.getsignal(s) for s in _SIGNALS}

    def handler(signum, frame):
        if state["hit"]:
            for s, h in previous.items():
                signal.signal(s, h)
            raise Terminated if signum == signal.SIGTERM else KeyboardInterrupt
        state["hit"], state["signum"] = True, signum
        logger.warning("%s: finishing the current step and writing a checkpoint (again to abort)",
                       signal.Signals(signum).name)

    try:
        for s in _SIGNALS:
            signal.signal(s, handler)
    except ValueError:  # not in the main thread
        yield state
        return
    try:
        yield state
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


#: what a simulation outside the main thread polls between steps (see :func:`stop_requested_by`)
_stop_request = contextvars.ContextVar("clfluid_stop_request", default=None)


@contextmanager
def stop_requested_by(check):
    """While the block runs, a simulation run in it also stops after its current step, as on a
    first SIGINT (checkpoint, ``run.json`` status ``interrupted``, :class:`Interrupted`), once
    ``check()`` returns a signal number (``None`` until then).

    For simulations in a thread other than the main one, where no signal handler can be
    installed: a Dask worker's stage, whose client asks it to stop
    (:mod:`clfluid.experiment.distributed`)."""
    token = _stop_request.set(check)
    try:
        yield
    finally:
        _stop_request.reset(token)


def _stopping(sig) -> bool:
    """Whether the run stops after this step: a signal arrived, or a stop was requested."""
    check = _stop_request.get()
    if not sig["hit"] and check is not None:
        signum = check()
        if signum:
            sig["hit"], sig["signum"] = True, signum
    return sig["hit"]


#: Test hook, for tests that interrupt a run at a known step whatever the machine's speed
#: (tests/test_distributed.py): with ``CLFLUID_TEST_HOLD=N:DIR`` every simulation, after its
#: step N, creates ``DIR/NAME.held`` (NAME: its run folder's name) and waits there until it is
#: asked to stop (a signal, or :func:`stop_requested_by`). Unset, as outside tests, it does nothing.
TEST_HOLD_ENV = "CLFLUID_TEST_HOLD"


def _test_hold() -> tuple[int, Path] | None:
    spec = os.environ.get(TEST_HOLD_ENV)
    if not spec:
        return None
    step, _, folder = spec.partition(":")
    return int(step), Path(folder)


def _hold(marker: Path, sig):
    marker.touch()
    while not _stopping(sig):
        _time.sleep(0.02)


def resolve_schedules(config: SimulationConfig) -> SimulationConfig:
    """``config`` with every time tied to the run's length made absolute: a wind ramp with
    ``t1: null`` ("to the end of the run") gets ``t1 = dt * steps``. The run uses and
    records this config, so its record says what held throughout."""
    s = config.wind.strength
    if s.kind == "ramp" and s.t1 is None:
        strength = dataclasses.replace(s, t1=config.end_time)
        return dataclasses.replace(config, wind=dataclasses.replace(config.wind, strength=strength))
    return config


def _resume_key(resolved: dict) -> str:
    """Hash of everything that must match to resume (time.steps may grow)."""
    r = copy.deepcopy(resolved)
    r["time"].pop("steps", None)
    return config_hash(r)


def prepare_out_dir(out: Path, *, resume: bool, overwrite: bool, shown=None, commands=NextCommands()):
    """Under the folder's lock: check there is something to resume, or remove the
    previous run's frames, checkpoint and run.json (``overwrite``; the claim has checked
    the folder is clfluid's)."""
    out = Path(out)
    shown = out if shown is None else shown
    if resume:
        if not (out / CHECKPOINT).is_file():
            if not (out / RUN_JSON).is_file():
                how = f"to start it: {commands.start}"
            elif _status(out) == "complete":
                how = f"the run is complete, and a completed run is not resumable; to run it again: {commands.restart}"
            else:
                how = f"to start it over: {commands.restart}"
            raise RunFolderError(f"{shown}: nothing to resume (no {CHECKPOINT}); {how}")
        return
    if overwrite and out.is_dir():
        RunFolder(out).remove_frames()
        for name in (CHECKPOINT, RUN_JSON):
            if (out / name).exists():
                (out / name).unlink()


def _status(out: Path):
    """The status ``run.json`` records, None where it cannot be read."""
    try:
        return read_json(out / RUN_JSON).get("status")
    except (OSError, ValueError, AttributeError):
        return None


WARM_UP_STEPS = 2   # the second step launches what the first cannot (the solver's extrapolated warm start)

COMPILING = "compiling OpenCL kernels (first run of a grid size only, then cached)"


def warm_up(config: SimulationConfig, rt, steps: int = WARM_UP_STEPS) -> dict:
    """Build and first-launch every kernel ``config`` uses, on a throwaway simulation.

    Runs ``steps`` steps of a separate :class:`~clfluid.sim.simulation.Simulation` of
    ``config`` (deleted afterwards, so the real run starts from its own untouched
    state). Kernels that only launch later (a source that starts late, wind that is
    zero at t = 0) compile when first launched. Returns ``{"compile_s": wall seconds,
    "kernel_build_s": the part spent building programs}``.
    """
    from clfluid.sim.simulation import Simulation   # pyopencl: see SimulationRun.start

    t0, b0 = _time.perf_counter(), build_seconds()
    sim = Simulation(config, rt)
    for _ in range(min(steps, config.time.steps)):
        sim.step()
    rt.queue.finish()
    del sim
    gc.collect()   # free its device fields now (a cycle would keep them until later), before the real run allocates
    return {"compile_s": _time.perf_counter() - t0, "kernel_build_s": build_seconds() - b0}


def run_simulation(config: SimulationConfig, out, rt, *, resume=False, overwrite=False,
                   progress=True, max_steps=None, extra_meta=None, label=None,
                   warm_up_steps=WARM_UP_STEPS, commands: NextCommands = NextCommands()) -> dict:
    """Run ``config`` into folder ``out``; return the run record (also in ``out/run.json``).

    ``label`` names the progress bar (default: the folder's name, e.g. the stage).
    ``warm_up_steps`` throwaway steps first (:func:`warm_up`; 0: none), timed apart as
    ``timings.compile_s``. ``max_steps`` stops after that many steps of this call (tests
    use it to simulate an interruption); the run can then be resumed. ``commands``: what
    the messages name to resume or replace the run (:class:`NextCommands`).
    """
    from clfluid.sim.simulation import memory_estimate   # pyopencl: see SimulationRun.start

    check_fits(memory_estimate(config), rt, hint="use a smaller grid.resolution (or fewer time.steps)")
    shown = out
    hint = f"to replace its frames: {commands.restart}"
    if (Path(out) / CHECKPOINT).is_file():
        hint = f"to continue the interrupted run: {commands.resume}; {hint}"
    with claim_output_folder(out, overwrite=overwrite and not resume, keep_contents=resume, hint=hint) as real:
        prepare_out_dir(real, resume=resume, overwrite=overwrite, shown=shown, commands=commands)
        return SimulationRun(config, real, shown, rt, resume=resume, progress=progress, max_steps=max_steps,
                             extra_meta=extra_meta, label=label, warm_up_steps=warm_up_steps, commands=commands).run()


def _check_resumable(config: SimulationConfig, meta: dict, shown, commands: NextCommands) -> None:
    """Refuse a resume whose config differs from the checkpoint's beyond ``time.steps``,
    naming the first key that differs; and an extension of a schedule tied to the run's
    length, with the explicit value that keeps it."""
    before = (meta.get("record") or {}).get("config") or {}
    s = config.wind.strength
    t1_then = ((before.get("wind") or {}).get("strength") or {}).get("t1")
    if s.kind == "ramp" and s.t1 is None and t1_then is not None and t1_then != config.end_time:
        raise RunFolderError(
            f"{shown}: wind.strength ramps to the end of the run (t1: null), which for this run was "
            f"t1 = {t1_then!r} s when it started; resuming with time.steps = {config.time.steps} would move the "
            f"ramp's end to {config.end_time!r} s and change the wind of the steps already taken. To extend the "
            f"run with the ramp as it ran, add --set wind.strength.t1={t1_then!r}; or start again: {commands.restart}")
    now = to_dict(resolve_schedules(config))
    if meta.get("resume_key") == _resume_key(now):
        return
    diff = _first_difference(before, now, skip={("time", "steps")})
    raise RunFolderError(f"{shown}: the checkpoint was made with a different config (only time.steps may change "
                         f"to resume)" + (f": {diff}" if diff else "") + f"; to start again: {commands.restart}")


def _first_difference(a, b, skip=(), prefix=()):
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if prefix + (k,) in skip:
                continue
            d = _first_difference(a.get(k), b.get(k), skip, prefix + (k,))
            if d:
                return d
        return None
    if a != b:
        return f"{'.'.join(map(str, prefix))} was {str(a)[:60]}, is now {str(b)[:60]}"
    return None


@dataclasses.dataclass
class StepRecord:
    """What ``run.json`` accumulates step by step: the per-step series and the timing
    totals, continued from the record of the run a resumed call takes up."""

    iterations: list
    residuals: list
    divergences: list
    step_ms: list
    substeps: list
    #: per stage, the seconds of the calls before this one (this call's: the simulation's timer)
    stages_s: dict
    #: the steps' wait for frames: the calls before this one, plus this call's copies to the
    #: host (the writer times this call's other waits)
    frame_io_s: float
    #: the writer thread's busy time in the calls before this one
    frame_write_s: float

    @classmethod
    def continuing(cls, previous: dict) -> "StepRecord":
        """The record of a run that continues ``previous`` (a run record; ``{}``: a new run)."""
        solver, timings = previous.get("solver", {}), previous.get("timings", {})
        return cls(iterations=list(solver.get("iterations", [])), residuals=list(solver.get("residual", [])),
                   divergences=list(solver.get("max_divergence_cells_per_step", [])),
                   step_ms=list(timings.get("step_ms", [])), substeps=list(previous.get("substeps", [])),
                   stages_s=timings.get("stages_s", {}), frame_io_s=float(timings.get("frame_io_s", 0.0)),
                   frame_write_s=float(timings.get("frame_write_s", 0.0)))

    def add(self, rec, ms: float) -> None:
        """One step: its solver record ``rec`` and its wall time ``ms``."""
        self.step_ms.append(ms)
        self.iterations.append(rec.iterations)
        self.residuals.append(rec.residual)
        self.divergences.append(rec.max_divergence)
        self.substeps.append(rec.substeps)


class SimulationRun:
    """One call of :func:`run_simulation`, once its output folder is claimed: the
    simulation, its frame writer and its :class:`StepRecord` in one object, each step a
    method: :meth:`resume_point` (the checkpoint a resumed run takes up, checked),
    :meth:`warm_up` (the kernels compiled before the timed run), :meth:`start` (the
    simulation, at the checkpoint's step when resuming), :meth:`step` (one step, and its
    frame when one is due: :meth:`save_frame`), :meth:`checkpoint`, :meth:`record` (what
    ``run.json`` holds) and :meth:`finish`; :meth:`run` drives them.

    Frames are written by a thread while the simulation steps on
    (:mod:`clfluid.io.pipeline`); every frame is on disk before a checkpoint or a record
    counts it (the writer's ``flush``).
    """

    def __init__(self, config: SimulationConfig, out: Path, shown, rt, *, resume, progress, max_steps, extra_meta,
                 label, warm_up_steps, commands: NextCommands):
        self.out, self.shown, self.rt = out, shown, rt
        self.resume, self.progress, self.max_steps, self.extra_meta = resume, progress, max_steps, extra_meta
        self.warm_up_steps, self.commands = warm_up_steps, commands
        self.folder = RunFolder(out, format=config.output.format, codec=config.output.codec)
        self.state, meta = self.resume_point(config) if resume else (None, None)
        self.config = resolve_schedules(config)
        self.resolved = to_dict(self.config)
        self.key = _resume_key(self.resolved)
        self.label = f"simulate {label or Path(shown).name}"
        self.previous = meta.get("record", {}) if resume else {}
        self.compile_rec = {"compile_s": 0.0, "kernel_build_s": 0.0}
        self.sim = self.writer = self.provenance = self.hold = None
        self.stage_names: tuple = ()
        self.history: StepRecord | None = None
        self.setup_s = 0.0
        self.steps_this_call = 0
        self.status = "running"

    def resume_point(self, config: SimulationConfig) -> tuple:
        """The checkpoint's state and metadata, checked against ``config`` (as given: its
        schedules not yet resolved) and its number of steps."""
        try:
            state, meta = self.folder.load_checkpoint()
        except RecordError as exc:
            raise RecordError(f"{exc}; to start over: {self.commands.restart}") from None
        _check_resumable(config, meta, self.shown, self.commands)
        if "step_index" not in state:
            raise RecordError(f"{self.shown}/{CHECKPOINT}: the checkpoint is damaged (no step_index); "
                              f"to start over: {self.commands.restart}")
        if int(state["step_index"]) > config.time.steps:
            raise RunFolderError(f"{self.shown}: checkpoint is at step {int(state['step_index'])}, beyond "
                                 f"time.steps = {config.time.steps}; resume with time.steps >= {int(state['step_index'])}")
        return state, meta

    def warm_up(self) -> None:
        """:func:`warm_up` before the timed run, said on stderr; a config that fails there
        leaves a failed record (a new run; a resumed one keeps its own)."""
        if self.warm_up_steps <= 0:
            return
        if self.progress:
            print(f"{self.label}: {COMPILING} ...", end="", file=sys.stderr, flush=True)
        try:
            self.compile_rec = warm_up(self.config, self.rt, self.warm_up_steps)
        except ComputationError as exc:     # the config itself fails: the record says why
            if self.progress:
                print(" failed", file=sys.stderr, flush=True)
            if not self.resume:
                self.folder.write_record({"kind": "simulation", "status": "failed", "config": self.resolved,
                                          "config_hash": config_hash(self.resolved), "provenance": provenance(self.rt),
                                          "steps_done": 0, "error": f"{exc} (in the warm-up before the run)"})
            raise
        except BaseException:
            if self.progress:    # the message starts a line of its own
                print(file=sys.stderr, flush=True)
            raise
        if self.progress:
            print(f" {self.compile_rec['compile_s']:.1f} s", file=sys.stderr, flush=True)
        logger.info("%s: kernels ready in %.2f s", self.label, self.compile_rec["compile_s"])

    def start(self) -> None:
        """The simulation (at the checkpoint's state when resuming), the frame format
        prepared for the run's frames, and the frame writer."""
        # here, not at the top: the simulation loads pyopencl (0.2 s of import), which the
        # experiment layer importing this module does not need
        from clfluid.sim.simulation import STAGES, Simulation

        self.stage_names = STAGES
        t_setup = _time.perf_counter()
        self.sim = Simulation(self.config, self.rt)
        self.setup_s = _time.perf_counter() - t_setup
        if self.resume:
            try:
                self.sim.load_state(self.state)
            except (KeyError, ValueError, TypeError) as exc:
                raise RecordError(f"{self.shown}/{CHECKPOINT}: the checkpoint is damaged ({type(exc).__name__}: "
                                  f"{str(exc)[:200]}); to start over: {self.commands.restart}") from None
            logger.info("resuming %s at step %d", self.out, self.sim.step_index)
        self.folder.format.prepare(self.out, frames=self.config.time.steps // self.config.time.save_every)
        self.history = StepRecord.continuing(self.previous)
        self.provenance = provenance(self.rt)
        self.writer = FrameWriter(depth=2, write=self.folder.write_frame)
        self.hold = _test_hold()

    def step(self):
        """One step of the simulation, recorded, and its frame handed to the writer when
        one is due; returns the step's solver record."""
        t_step = _time.perf_counter()
        rec = self.sim.step()
        self.history.add(rec, 1e3 * (_time.perf_counter() - t_step))
        if self.sim.step_index % self.config.time.save_every == 0:
            self.save_frame()
        self.steps_this_call += 1
        return rec

    def save_frame(self) -> None:
        """The current state's frame, copied to the host and handed to the writer."""
        sim = self.sim
        t0 = _time.perf_counter()
        idx = sim.step_index // self.config.time.save_every - 1
        vel = sim.cell_velocity() if self.config.output.save_velocity else None
        density = sim.density.get()
        self.history.frame_io_s += _time.perf_counter() - t0     # the copy to the host; the writer times its waits
        self.writer.put(idx, density, voxel_size=self.config.grid.cell_size, time=sim.time, step=sim.step_index,
                        velocity=vel)

    def record(self, status: str) -> dict:
        """The run record (``run.json``) as it stands, with ``status``."""
        sim, config, history = self.sim, self.config, self.history
        cfg_t = config.time
        probe = sim.probe_record()
        stages = {s: sim.timer.totals.get(s, 0.0) + float(history.stages_s.get(s, 0.0)) for s in self.stage_names}
        sim_s = sum(stages.values())
        n = max(sim.step_index, 1)
        step_ms, iterations = history.step_ms, history.iterations
        rec = {
            "kind": "simulation",
            "status": status,
            "config": self.resolved,
            "config_hash": config_hash(self.resolved),
            "resume_key": self.key,
            "provenance": self.provenance,
            "grid": {"resolution": list(config.grid.resolution), "cell_size_m": config.grid.cell_size,
                     "array_shape_zyx": list(sim.grid.shape)},
            "steps_done": sim.step_index,
            "time_s": sim.time,
            "frames": self.folder.frames_record(sim.step_index // cfg_t.save_every, save_every=cfg_t.save_every,
                                                channels=["density"] + (["vx", "vy", "vz"] if config.output.save_velocity else [])),
            # compile_s: the warm-up of this call (kernel builds and first launches), not in the others
            # frame_io_s: the steps' wait for frames (copy to the host, a full writer queue,
            # flushes); frame_write_s: the writer thread's encoding and writing, beside the steps
            "timings": {"stages_s": stages, "simulate_s": sim_s, "frame_io_s": history.frame_io_s + self.writer.wait_s,
                        "frame_write_s": history.frame_write_s + self.writer.busy_s, "setup_s": self.setup_s,
                        **self.compile_rec,
                        "ms_per_step": 1e3 * sim_s / n, "stages_ms_per_step": {s: 1e3 * v / n for s, v in stages.items()},
                        "step_ms": step_ms,
                        "median_ms_per_step": float(np.median(step_ms)) if step_ms else float("nan")},
            "solver": {"tolerance": config.pressure.tolerance, "preconditioner": config.pressure.preconditioner,
                       "iterations": iterations, "residual": history.residuals,
                       "max_divergence_cells_per_step": history.divergences,
                       "mean_iterations": float(np.mean(iterations)) if iterations else 0.0},
            "substeps": history.substeps,
            "probe": {"cell": list(sim.probe_cell), "speed_m_s": probe.tolist(),
                      "mean_speed_m_s": float(probe.mean()) if probe.size else float("nan")},
        }
        if self.extra_meta:
            rec.update(self.extra_meta)
        return rec

    def checkpoint(self, status: str) -> dict:
        """Every frame so far on disk, then the checkpoint (the state and the record with
        ``status``); returns that record."""
        self.writer.flush()
        rec = self.record(status)
        self.folder.save_checkpoint(self.sim.state(), {"resume_key": self.key, "record": rec})
        return rec

    def steps(self, sig, bar) -> None:
        """Step to ``time.steps``, or until a stop (a signal or stop request ``sig``, or
        ``max_steps``) with a checkpoint; checkpoints every ``output.checkpoint_every``
        steps; sets :attr:`status`."""
        total = self.config.time.steps
        while self.sim.step_index < total:
            rec = self.step()
            bar.update(1)
            bar.set_postfix(it=rec.iterations, refresh=False)
            if self.hold is not None and self.sim.step_index == self.hold[0]:
                _hold(self.hold[1] / f"{self.out.name}.held", sig)
            stop = _stopping(sig) or (self.max_steps is not None and self.steps_this_call >= self.max_steps)
            if self.sim.step_index % self.config.output.checkpoint_every == 0 or (stop and self.sim.step_index < total):
                self.checkpoint("interrupted" if stop else "running")
            if stop and self.sim.step_index < total:
                self.status = "interrupted"
                return
        self.status = "complete"

    def run(self) -> dict:
        """Warm up, start and step the run to its end or a stop; returns the run record
        (also in ``run.json``). A stop by a signal is :class:`Interrupted`; a full disk a
        :class:`DiskFullError` saying what was kept."""
        self.warm_up()
        self.start()
        try:
            if not self.resume:       # the folder's record from the start: --overwrite recognises it
                self.folder.write_record(self.record("running"))
            with _deferred_sigint() as sig, tqdm(total=self.config.time.steps, initial=self.sim.step_index,
                                                 unit="step", desc=self.label, disable=not self.progress,
                                                 dynamic_ncols=True) as bar:
                self.steps(sig, bar)
            self.writer.close()
            rec = self.record(self.status)
            self.folder.write_record(rec)
        except (OSError, DiskFullError) as exc:
            if isinstance(exc, DiskFullError) or is_disk_full(exc):
                raise DiskFullError(_disk_full_message(exc, self.folder, self.shown, self.commands)) from None
            raise
        except ComputationError as exc:       # the record says why the frames stop where they do
            self.writer.close()
            self.folder.write_record({**self.record("failed"), "error": str(exc)})
            raise
        finally:
            self.writer.abort()
        return self.finish(rec, sig)

    def finish(self, rec: dict, sig) -> dict:
        """A complete run's checkpoint removed; a run stopped by a signal :class:`Interrupted`."""
        if self.status == "complete" and (self.out / CHECKPOINT).exists():
            (self.out / CHECKPOINT).unlink()
        if self.status == "interrupted" and sig["hit"]:
            raise Interrupted(f"interrupted ({signal.Signals(sig['signum']).name}) at step {self.sim.step_index}; "
                              f"continue with {self.commands.resume}", signum=sig["signum"])
        return rec


def _disk_full_message(exc, folder: RunFolder, shown, commands: NextCommands) -> str:
    """What was kept and how to go on, after the disk filled up."""
    kept = f"{len(folder.format.indices(folder.path))} complete frame(s) kept in {shown}/{folder.pattern.split('/')[0]}"
    if folder.checkpoint_path.is_file():
        try:
            _, meta = folder.load_checkpoint()
            at = f" (step {meta.get('record', {}).get('steps_done', '?')})"
        except Exception:       # noqa: BLE001 - the message itself must not fail
            at = ""
        how = f"the last checkpoint{at} is intact: free some space and continue with {commands.resume}"
    else:
        how = f"no checkpoint was written yet: free some space and start again with {commands.restart}"
    return f"disk full: {exc}; {kept}; {how}"


def load_run(run_dir) -> dict:
    path = Path(run_dir) / RUN_JSON
    if not path.is_file():
        raise RunFolderError(f"{run_dir}: not a run folder (no {RUN_JSON})")
    return read_json(path)
