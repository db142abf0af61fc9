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
import time as _time
from datetime import datetime, timezone
from pathlib import Path

from clfluid.errors import Interrupted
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


def run_experiment(plan: Plan, rt, *, stages=None, force=None, progress=True, log=print) -> dict:
    """Run ``plan`` (or the ``stages`` named and what they need); return experiment.json's record.

    ``force``: stage names to re-run even when up to date (with everything downstream of
    them); an empty list forces every selected stage.
    """
    todo = plan.order(stages)
    if force is not None:
        names = []
        for f in force:
            if f in plan.families:
                names += list(plan.families[f].members)
            elif f in plan.stages:
                names.append(f)
            else:
                from clfluid.config.loader import ConfigError
                raise ConfigError("--force", None, f"unknown stage {f!r} (stages of {plan.path}: {', '.join(plan.stages)})")
        forced = downstream(plan, names) if force else {s.name for s in todo}
    else:
        forced = set()
    with claim_output_folder(plan.out, keep_contents=True):
        return _run_todo(plan, rt, todo, forced, progress, log)


def _run_todo(plan: Plan, rt, todo, forced, progress, log) -> dict:
    """Run stages ``todo`` of ``plan`` while holding the lock of its output folder."""
    plan.out.mkdir(parents=True, exist_ok=True)
    exp_path = plan.out / EXPERIMENT_JSON
    previous = read_json(exp_path) if exp_path.is_file() else {}
    runs = dict(previous.get("runs", {}))
    record = {**plan_record(plan), "provenance": provenance(rt), "runs": runs}

    def save():
        record["updated"] = _now()
        write_json(exp_path, record)

    for i, st in enumerate(todo, 1):
        head = f"[{i}/{len(todo)}] {st.kind} {st.name}"
        if st.name not in forced and is_up_to_date(st):
            log(f"{head}: up to date (hash {st.hash}), skipped")
            runs[st.name] = {**runs.get(st.name, {}), "skipped_at": _now()}
            continue
        prev = runs.get(st.name, {})
        kind = st.kind_of
        resume = (kind.resumable and prev.get("hash") == st.hash and prev.get("status") == "interrupted"
                  and (st.folder / CHECKPOINT).is_file())
        log(f"{head}: {'resuming' if resume else 'running'} -> {st.folder}")
        runs[st.name] = {"hash": st.hash, "status": "running", "started": _now()}
        (st.folder / STAGE_JSON).unlink(missing_ok=True)   # never up to date while half redone
        save()
        warmup_s = None
        t0 = _time.perf_counter()
        try:
            if kind.warms_up:   # compile its kernels before the stage is timed
                if progress:
                    log(f"{head}: compiling OpenCL kernels (first run of a grid size only, then cached) ...")
                warmup_s = kind.warm_up(st, plan, rt)
                t0 = _time.perf_counter()
            summary = kind.run(st, plan, rt, resume=resume, progress=progress)
        except BaseException as exc:
            interrupted = isinstance(exc, (Interrupted, KeyboardInterrupt))
            runs[st.name].update(status="interrupted" if interrupted else "failed",
                                 wall_s=_time.perf_counter() - t0, error=str(exc) or type(exc).__name__)
            save()
            raise
        wall = _time.perf_counter() - t0
        done = {"hash": st.hash, "status": "complete", "started": runs[st.name]["started"], "finished": _now(),
                "wall_s": wall, **summary}
        if warmup_s is not None:
            done["warmup_s"] = warmup_s
        runs[st.name] = done
        write_json(st.folder / STAGE_JSON, {"stage": st.name, "kind": st.kind, "experiment": str(plan.path),
                                            "resolved": st.resolved, "inputs": st.inputs,
                                            "provenance": record["provenance"], **done})
        save()
        compiled = done.get("compile_s") or done.get("warmup_s") or 0.0
        log(f"{head}: done in {wall:.1f} s" + (f" (+ {compiled:.1f} s compiling kernels, not timed)"
                                               if "warmup_s" in done else
                                               f" ({compiled:.1f} s of it compiling kernels)" if compiled >= 0.5 else ""))
    save()
    return record
