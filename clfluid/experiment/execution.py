"""One stage run into its folder, and the error a run of stages ends with when stopped.

Kernel compilation is kept out of the stage times the report compares: a simulation
warms up inside :func:`clfluid.sim.runner.run_simulation` (``run.json``
``timings.compile_s``, part of the stage's ``wall_s``), and a stage whose kind
:attr:`~clfluid.experiment.kinds.StageKind.warms_up` (an interpolation:
:func:`clfluid.deform.runner.warm_up_interpolation`) is preceded by its
:meth:`~clfluid.experiment.kinds.StageKind.warm_up`, timed apart as ``stage.json``
``warmup_s`` and not part of its ``wall_s``.
"""

from __future__ import annotations

import signal
import time as _time

from clfluid.errors import Interrupted, Terminated
from clfluid.experiment.plan import Plan, Stage
from clfluid.experiment.records import now
from clfluid.io.run_folder import STAGE_JSON, provenance, write_json


def execute_stage(plan: Plan, st: Stage, rt, *, resume: bool, progress: bool, log=print, head="") -> dict:
    """Run one stage into its folder and write its ``stage.json``; return its record.

    Exceptions propagate; the caller records the failure. This is what a Dask worker runs
    (:func:`clfluid.experiment.distributed.run_stage`), in its own process, with its own
    ``rt``, so the records and the frames are those of a serial run.
    """
    kind = st.kind_of
    started = now()
    warmup_s = None
    if kind.warms_up:   # compile its kernels before the stage is timed
        if progress:
            log(f"{head}: compiling OpenCL kernels (first run of a grid size only, then cached) ...")
        warmup_s = kind.warm_up(st, plan, rt)
    t0 = _time.perf_counter()
    summary = kind.run(st, plan, rt, resume=resume, progress=progress)
    done = {"hash": st.hash, "status": "complete", "started": started, "finished": now(),
            "wall_s": _time.perf_counter() - t0, **summary}
    if warmup_s is not None:
        done["warmup_s"] = warmup_s
    write_json(st.folder / STAGE_JSON, {"stage": st.name, "kind": st.kind, "experiment": str(plan.path),
                                        "resolved": st.resolved, "inputs": st.inputs,
                                        "provenance": provenance(rt), **done})
    return done


def is_interruption(exc: BaseException) -> bool:
    """Whether ``exc`` is a stop by SIGINT or SIGTERM (a simulation's checkpointed stop, or an unwinding)."""
    return isinstance(exc, (Interrupted, KeyboardInterrupt))


def interruption(exc: BaseException, stopped) -> Interrupted:
    """The error a run of stages ends with after interruption ``exc``, naming the stages
    ``stopped``: the same command resumes them (the CLI adds which command that is)."""
    signum = getattr(exc, "signum", signal.SIGTERM if isinstance(exc, Terminated) else signal.SIGINT)
    return Interrupted(f"interrupted ({signal.Signals(signum).name}); stopped: {', '.join(stopped) or 'none'}; "
                       "run the same command again to resume", signum=signum)


__all__ = ["execute_stage", "interruption", "is_interruption"]
