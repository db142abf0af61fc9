"""Run a simulation into a run folder: frames as they are produced, checkpoints, run.json.

Memory stays bounded by the device state plus one host frame, whatever the number of
steps. The first Ctrl-C finishes the current step, writes its frame and a checkpoint and
stops (exit status 130); ``--resume`` then continues from the last checkpoint and gives
the same frames as an uninterrupted run (all kernels are deterministic).

Before the timed run, :func:`warm_up` steps a throwaway simulation of the same config
twice. On a fresh PoCL cache that is where the kernels compile: each program at its build
and each kernel's work-group function at its first launch (seconds per kernel, once per
grid size; later runs read them from the cache on disk). Its wall time is recorded apart
as ``timings.compile_s``, so the step timings and the timing report measure simulation
only.
"""

from __future__ import annotations

import gc
import logging
import signal
import time as _time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from clfluid.config.loader import to_dict
from clfluid.config.simulation import SimulationConfig
from clfluid.io.frames import frame_name, write_frame
from clfluid.io.run_folder import (CHECKPOINT, RUN_JSON, config_hash, load_checkpoint, provenance,
                                   read_json, save_checkpoint, write_json)

logger = logging.getLogger(__name__)


class RunFolderError(RuntimeError):
    """The output folder cannot be used as asked (exists, or nothing to resume)."""


class Interrupted(Exception):
    """The run stopped on Ctrl-C after saving a checkpoint."""


@contextmanager
def _deferred_sigint():
    """First SIGINT sets a flag (checked between steps); a second one interrupts at once."""
    state = {"hit": False}
    previous = signal.getsignal(signal.SIGINT)

    def handler(signum, frame):
        if state["hit"]:
            signal.signal(signal.SIGINT, previous)
            raise KeyboardInterrupt
        state["hit"] = True
        logger.warning("interrupt: finishing the current step and writing a checkpoint (Ctrl-C again to abort)")

    try:
        signal.signal(signal.SIGINT, handler)
    except ValueError:  # not in the main thread
        yield state
        return
    try:
        yield state
    finally:
        signal.signal(signal.SIGINT, previous)


def _resume_key(resolved: dict) -> str:
    """Hash of everything that must match to resume (time.steps may grow)."""
    import copy

    r = copy.deepcopy(resolved)
    r["time"].pop("steps", None)
    return config_hash(r)


def prepare_out_dir(out: Path, *, resume: bool, overwrite: bool):
    out = Path(out)
    if resume:
        if not (out / CHECKPOINT).is_file():
            raise RunFolderError(f"{out}: nothing to resume (no {CHECKPOINT}); run without --resume")
        return
    if out.exists() and any(out.iterdir()):
        if not overwrite:
            raise RunFolderError(
                f"{out}: folder exists and is not empty; use --resume to continue it or --overwrite to replace its frames"
            )
        for f in (out / "frames").glob("*.exr"):
            f.unlink()
        for name in (CHECKPOINT, RUN_JSON):
            if (out / name).exists():
                (out / name).unlink()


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
    from clfluid.cl.loader import build_seconds
    from clfluid.sim.simulation import Simulation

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
                   warm_up_steps=WARM_UP_STEPS) -> dict:
    """Run ``config`` into folder ``out``; return the run record (also in ``out/run.json``).

    ``label`` names the progress bar (default: the folder's name, e.g. the stage).
    ``warm_up_steps`` throwaway steps first (:func:`warm_up`; 0: none), timed apart as
    ``timings.compile_s``. ``max_steps`` stops after that many steps of this call (tests
    use it to simulate an interruption); the run can then be resumed.
    """
    import sys

    from tqdm import tqdm

    from clfluid.sim.simulation import STAGES, Simulation

    out = Path(out)
    prepare_out_dir(out, resume=resume, overwrite=overwrite)
    resolved = to_dict(config)
    key = _resume_key(resolved)
    label = f"simulate {label or out.name}"
    compile_rec = {"compile_s": 0.0, "kernel_build_s": 0.0}
    if warm_up_steps > 0:
        if progress:
            print(f"{label}: {COMPILING} ...", end="", file=sys.stderr, flush=True)
        compile_rec = warm_up(config, rt, warm_up_steps)
        if progress:
            print(f" {compile_rec['compile_s']:.1f} s", file=sys.stderr, flush=True)
        logger.info("%s: kernels ready in %.2f s", label, compile_rec["compile_s"])
    t_setup = _time.perf_counter()
    sim = Simulation(config, rt)
    setup_s = _time.perf_counter() - t_setup

    previous = {}
    if resume:
        state, meta = load_checkpoint(out / CHECKPOINT)
        if meta.get("resume_key") != key:
            raise RunFolderError(
                f"{out}: the checkpoint was made with a different config (only time.steps may change to resume)"
            )
        if int(state["step_index"]) > config.time.steps:
            raise RunFolderError(f"{out}: checkpoint is at step {int(state['step_index'])}, beyond time.steps = {config.time.steps}")
        sim.load_state(state)
        previous = meta.get("record", {})
        logger.info("resuming %s at step %d", out, sim.step_index)

    frames_dir = out / "frames"
    frames_dir.mkdir(parents=True, exist_ok=True)
    cfg_t = config.time
    h = config.grid.cell_size
    iterations = list(previous.get("solver", {}).get("iterations", []))
    residuals = list(previous.get("solver", {}).get("residual", []))
    divergences = list(previous.get("solver", {}).get("max_divergence_cells_per_step", []))
    step_ms = list(previous.get("timings", {}).get("step_ms", []))
    substeps = list(previous.get("substeps", []))
    stage_prev = previous.get("timings", {}).get("stages_s", {})
    io_s = float(previous.get("timings", {}).get("frame_io_s", 0.0))

    prov = provenance(rt)

    def record(status):
        probe = sim.probe_record()
        stages = {s: sim.timer.totals.get(s, 0.0) + float(stage_prev.get(s, 0.0)) for s in STAGES}
        sim_s = sum(stages.values())
        n = max(sim.step_index, 1)
        rec = {
            "kind": "simulation",
            "status": status,
            "config": resolved,
            "config_hash": config_hash(resolved),
            "resume_key": key,
            "provenance": prov,
            "grid": {"resolution": list(config.grid.resolution), "cell_size_m": h,
                     "array_shape_zyx": list(sim.grid.shape)},
            "steps_done": sim.step_index,
            "time_s": sim.time,
            "frames": {"count": sim.step_index // cfg_t.save_every, "pattern": "frames/density_%04d.exr",
                       "save_every": cfg_t.save_every, "channels": ["density"] + (["vx", "vy", "vz"] if config.output.save_velocity else [])},
            # compile_s: the warm-up of this call (kernel builds and first launches), not in the others
            "timings": {"stages_s": stages, "simulate_s": sim_s, "frame_io_s": io_s, "setup_s": setup_s,
                        **compile_rec,
                        "ms_per_step": 1e3 * sim_s / n, "stages_ms_per_step": {s: 1e3 * v / n for s, v in stages.items()},
                        "step_ms": step_ms,
                        "median_ms_per_step": float(np.median(step_ms)) if step_ms else float("nan")},
            "solver": {"tolerance": config.pressure.tolerance, "preconditioner": config.pressure.preconditioner,
                       "iterations": iterations, "residual": residuals,
                       "max_divergence_cells_per_step": divergences,
                       "mean_iterations": float(np.mean(iterations)) if iterations else 0.0},
            "substeps": substeps,
            "probe": {"cell": list(sim.probe_cell), "speed_m_s": probe.tolist(),
                      "mean_speed_m_s": float(probe.mean()) if probe.size else float("nan")},
        }
        if extra_meta:
            rec.update(extra_meta)
        return rec

    def checkpoint(status):
        rec = record(status)
        save_checkpoint(out / CHECKPOINT, sim.state(), {"resume_key": key, "record": rec})
        return rec

    total = cfg_t.steps
    done_this_call = 0
    status = "running"
    with _deferred_sigint() as sig, tqdm(total=total, initial=sim.step_index, unit="step",
                                         desc=label, disable=not progress,
                                         dynamic_ncols=True) as bar:
        while sim.step_index < total:
            t_step = _time.perf_counter()
            rec = sim.step()
            step_ms.append(1e3 * (_time.perf_counter() - t_step))
            iterations.append(rec.iterations)
            residuals.append(rec.residual)
            divergences.append(rec.max_divergence)
            substeps.append(rec.substeps)
            if sim.step_index % cfg_t.save_every == 0:
                t0 = _time.perf_counter()
                idx = sim.step_index // cfg_t.save_every - 1
                vel = sim.cell_velocity() if config.output.save_velocity else None
                write_frame(frames_dir / frame_name(idx), sim.density.get(), voxel_size=h,
                            frame=idx, time=sim.time, step=sim.step_index, velocity=vel)
                io_s += _time.perf_counter() - t0
            bar.update(1)
            bar.set_postfix(it=rec.iterations, refresh=False)
            done_this_call += 1
            stop = sig["hit"] or (max_steps is not None and done_this_call >= max_steps)
            if sim.step_index % config.output.checkpoint_every == 0 or (stop and sim.step_index < total):
                checkpoint("interrupted" if stop else "running")
            if stop and sim.step_index < total:
                status = "interrupted"
                break
        else:
            status = "complete"

    rec = record(status)
    write_json(out / RUN_JSON, rec)
    if status == "complete" and (out / CHECKPOINT).exists():
        (out / CHECKPOINT).unlink()
    if status == "interrupted" and sig["hit"]:
        raise Interrupted(f"interrupted at step {sim.step_index}; continue with --resume")
    return rec


def load_run(run_dir) -> dict:
    path = Path(run_dir) / RUN_JSON
    if not path.is_file():
        raise RunFolderError(f"{run_dir}: not a run folder (no {RUN_JSON})")
    return read_json(path)
