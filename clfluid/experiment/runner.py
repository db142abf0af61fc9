"""Run the stages of a plan in dependency order, skipping what is up to date.

A stage is up to date when its folder holds a ``stage.json`` whose hash equals the
plan's hash for it (its resolved config and the hashes of everything it reads): then it
is skipped. Otherwise it runs again, replacing its folder, and everything downstream
sees a new upstream hash and runs too. A simulation stage stopped by Ctrl-C keeps its
checkpoint; the next ``clfluid run`` resumes it (same hash) and ends with the frames an
uninterrupted run would have written. Other stages write through staging folders and are
simply re-run.

``OUT/experiment.json`` records the plan (stages, kinds, inputs, hashes), provenance and,
for every stage, its status and wall time; each stage folder holds its own
``stage.json`` and, for simulations and interpolations, the ``run.json`` they write.

Kernel compilation is kept out of the stage times the report compares: a simulation
warms up inside :func:`clfluid.sim.runner.run_simulation` (``run.json``
``timings.compile_s``, part of the stage's ``wall_s``), and an interpolation stage is
preceded by :func:`warm_up_interpolation`, timed apart as ``stage.json`` ``warmup_s``
and not part of its ``wall_s``.
"""

from __future__ import annotations

import logging
import signal
import time as _time
from datetime import datetime, timezone
from pathlib import Path

from clfluid.errors import Interrupted, Terminated
from clfluid.experiment.plan import Plan, Stage
from clfluid.io.guard import claim_output_folder
from clfluid.io.run_folder import CHECKPOINT, provenance, read_json, write_json

logger = logging.getLogger(__name__)

STAGE_JSON = "stage.json"
EXPERIMENT_JSON = "experiment.json"


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def stage_record(stage: Stage) -> dict | None:
    path = stage.folder / STAGE_JSON
    try:
        return read_json(path) if path.is_file() else None
    except ValueError:
        return None


def is_up_to_date(stage: Stage) -> bool:
    rec = stage_record(stage)
    return bool(rec) and rec.get("hash") == stage.hash and rec.get("status") == "complete"


WARM_UP_FRAMES = 2


def warm_up_interpolation(cfg, rt, src="<config>") -> float:
    """Run ``cfg`` for :data:`WARM_UP_FRAMES` output frames into a temporary folder (deleted)
    so that its kernels are built and first launched; return the wall seconds.

    On a fresh PoCL cache this is where the interpolation's kernels compile (see
    :mod:`clfluid.sim.runner`); with a warm cache it costs two frames and their reads.
    """
    import dataclasses
    import tempfile

    from clfluid.deform.runner import run_interpolation

    from clfluid.config.loader import ConfigError

    t0 = _time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="clfluid-warm-up-") as tmp:
        for n in range(WARM_UP_FRAMES, 0, -1):
            try:
                run_interpolation(dataclasses.replace(cfg, frames=n), Path(tmp) / f"run{n}", rt,
                                  src=src, progress=False)
                break
            except ConfigError:   # short inputs played at a ratio of speeds may give fewer frames
                if n == 1:
                    raise
    return _time.perf_counter() - t0


def plan_record(plan: Plan) -> dict:
    return {
        "experiment": str(plan.path),
        "name": plan.config.name,
        "quick": plan.quick,
        "overrides": plan.overrides,
        "stages": {n: {"kind": s.kind, "hash": s.hash, "folder": s.folder.name, "inputs": s.inputs,
                       "figure": s.spec.figure, "options": s.spec.options, "description": s.spec.description,
                       "resolved": s.resolved}
                   for n, s in plan.stages.items()},
        "families": {n: f.record() for n, f in plan.families.items()},
    }


def downstream(plan: Plan, names) -> set[str]:
    """``names`` and every stage that reads them, directly or not."""
    out = set(names)
    for n, st in plan.stages.items():          # dependency order: one pass suffices
        if out.intersection(st.upstream()):
            out.add(n)
    return out


def run_experiment(plan: Plan, rt, *, stages=None, force=None, progress=True, log=print,
                   workers: int | None = None, scheduler: str | None = None, device: str | None = None) -> dict:
    """Run ``plan`` (or the ``stages`` named and what they need); return experiment.json's record.

    ``force``: stage names to re-run even when up to date (with everything downstream of
    them); an empty list forces every selected stage. ``workers`` (a local Dask cluster of
    that many processes) or ``scheduler`` (the address of a running one) run the stages
    on Dask distributed, each as soon as what it reads is done
    (:mod:`clfluid.experiment.distributed`); ``device`` is what each worker selects.
    """
    todo = plan.order(stages)
    if force is not None:
        names = plan.stage_names(force, "--force")
        forced = downstream(plan, names) if force else {s.name for s in todo}
    else:
        forced = set()
    if workers is not None or scheduler is not None:
        from clfluid.experiment.distributed import connect

        cluster = connect(workers=workers, scheduler=scheduler)   # before the lock: a bad address leaves nothing
    else:
        cluster = None
    try:
        with claim_output_folder(plan.out, keep_contents=True):
            records = Records(plan, rt)
            if cluster is None:
                return _run_serial(plan, rt, todo, forced, records, progress, log)
            from clfluid.experiment.distributed import run_on_cluster

            return run_on_cluster(cluster, plan, todo, forced, records, log, device=device)
    finally:
        if cluster is not None:
            cluster.close()


class Records:
    """``OUT/experiment.json`` while stages run: the plan, provenance and each stage's status."""

    def __init__(self, plan: Plan, rt):
        plan.out.mkdir(parents=True, exist_ok=True)
        self.path = plan.out / EXPERIMENT_JSON
        previous = read_json(self.path) if self.path.is_file() else {}
        self.runs = dict(previous.get("runs", {}))
        self.record = {**plan_record(plan), "provenance": provenance(rt), "runs": self.runs}

    def save(self):
        self.record["updated"] = _now()
        write_json(self.path, self.record)

    def skip(self, st: Stage, forced, log, head) -> bool:
        """Record and say so if ``st`` is up to date (and not forced)."""
        if st.name in forced or not is_up_to_date(st):
            return False
        log(f"{head}: up to date (hash {st.hash}), skipped")
        self.runs[st.name] = {**self.runs.get(st.name, {}), "skipped_at": _now()}
        return True

    def start(self, st: Stage, log, head, where="") -> bool:
        """Mark ``st`` running (its stage.json removed: never up to date while half redone);
        return whether it resumes from a checkpoint."""
        prev = self.runs.get(st.name, {})
        resume = (st.kind_of.resumable and prev.get("hash") == st.hash and prev.get("status") == "interrupted"
                  and (st.folder / CHECKPOINT).is_file())
        log(f"{head}: {'resuming' if resume else 'running'} -> {st.folder}{where}")
        self.runs[st.name] = {"hash": st.hash, "status": "running", "started": _now()}
        (st.folder / STAGE_JSON).unlink(missing_ok=True)
        self.save()
        return resume

    def failed(self, st: Stage, *, interrupted: bool, wall_s: float, error: str):
        self.runs[st.name].update(status="interrupted" if interrupted else "failed", wall_s=wall_s, error=error)
        self.save()

    def done(self, st: Stage, done: dict, log, head):
        self.runs[st.name] = {**done, "started": self.runs[st.name]["started"]}
        self.save()
        compiled = done.get("compile_s") or done.get("warmup_s") or 0.0
        log(f"{head}: done in {done['wall_s']:.1f} s" + (f" (+ {compiled:.1f} s compiling kernels, not timed)"
                                                         if "warmup_s" in done else
                                                         f" ({compiled:.1f} s of it compiling kernels)" if compiled >= 0.5 else ""))


def execute_stage(plan: Plan, st: Stage, rt, *, resume: bool, progress: bool, log=print, head="") -> dict:
    """Run one stage into its folder and write its ``stage.json``; return its record.

    Exceptions propagate; the caller records the failure. This is what a Dask worker runs
    (:func:`clfluid.experiment.distributed.run_stage`), in its own process, with its own
    ``rt``, so the records and the frames are those of a serial run.
    """
    kind = st.kind_of
    started = _now()
    warmup_s = None
    if kind.warms_up:   # compile its kernels before the stage is timed
        if progress:
            log(f"{head}: compiling OpenCL kernels (first run of a grid size only, then cached) ...")
        warmup_s = kind.warm_up(st, plan, rt)
    t0 = _time.perf_counter()
    summary = kind.run(st, plan, rt, resume=resume, progress=progress)
    done = {"hash": st.hash, "status": "complete", "started": started, "finished": _now(),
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


def _run_serial(plan: Plan, rt, todo, forced, records: Records, progress, log) -> dict:
    """Run stages ``todo`` of ``plan`` one after another, in order."""
    for i, st in enumerate(todo, 1):
        head = f"[{i}/{len(todo)}] {st.kind} {st.name}"
        if records.skip(st, forced, log, head):
            continue
        resume = records.start(st, log, head)
        t0 = _time.perf_counter()
        try:
            done = execute_stage(plan, st, rt, resume=resume, progress=progress, log=log, head=head)
        except BaseException as exc:
            records.failed(st, interrupted=is_interruption(exc), wall_s=_time.perf_counter() - t0,
                           error=str(exc) or type(exc).__name__)
            if is_interruption(exc):
                raise interruption(exc, [st.name]) from None
            raise
        records.done(st, done, log, head)
    records.save()
    return records.record
