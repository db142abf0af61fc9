"""What an experiment run records, and what is up to date by those records.

``OUT/experiment.json`` records the plan (stages, kinds, inputs, hashes), provenance and,
for every stage, its status and wall time (:class:`Records`); each stage folder holds
its own ``stage.json`` (written by :func:`clfluid.experiment.execution.execute_stage`)
and, for simulations and interpolations, the ``run.json`` they write.

A stage is up to date when its folder holds a ``stage.json`` whose hash equals the
plan's hash for it (its resolved config and the hashes of everything it reads) and
which says ``complete``: then it is skipped. A simulation stage stopped by Ctrl-C keeps
its checkpoint, and its record says ``interrupted``: the next run resumes it (same hash).
"""

from __future__ import annotations

from datetime import datetime, timezone

from clfluid.experiment.plan import Plan, Stage
from clfluid.io.run_folder import CHECKPOINT, EXPERIMENT_JSON, STAGE_JSON, provenance, read_json, write_json


def now() -> str:
    """The time of day, as the records write it (UTC, to the second)."""
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def stage_record(stage: Stage) -> dict | None:
    """``stage``'s ``stage.json``, or None when it has none (or an unreadable one)."""
    path = stage.folder / STAGE_JSON
    try:
        return read_json(path) if path.is_file() else None
    except ValueError:
        return None


def is_up_to_date(stage: Stage) -> bool:
    rec = stage_record(stage)
    return bool(rec) and rec.get("hash") == stage.hash and rec.get("status") == "complete"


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


class Records:
    """``OUT/experiment.json`` while stages run: the plan, provenance and each stage's status."""

    def __init__(self, plan: Plan, rt):
        plan.out.mkdir(parents=True, exist_ok=True)
        self.path = plan.out / EXPERIMENT_JSON
        previous = read_json(self.path) if self.path.is_file() else {}
        self.runs = dict(previous.get("runs", {}))
        self.record = {**plan_record(plan), "provenance": provenance(rt), "runs": self.runs}

    def save(self):
        self.record["updated"] = now()
        write_json(self.path, self.record)

    def skip(self, st: Stage, forced, log, head) -> bool:
        """Record and say so if ``st`` is up to date (and not forced)."""
        if st.name in forced or not is_up_to_date(st):
            return False
        log(f"{head}: up to date (hash {st.hash}), skipped")
        self.runs[st.name] = {**self.runs.get(st.name, {}), "skipped_at": now()}
        return True

    def start(self, st: Stage, log, head, where="") -> bool:
        """Mark ``st`` running (its stage.json removed: never up to date while half redone);
        return whether it resumes from a checkpoint."""
        prev = self.runs.get(st.name, {})
        resume = (st.kind_of.resumable and prev.get("hash") == st.hash and prev.get("status") == "interrupted"
                  and (st.folder / CHECKPOINT).is_file())
        log(f"{head}: {'resuming' if resume else 'running'} -> {st.folder}{where}")
        self.runs[st.name] = {"hash": st.hash, "status": "running", "started": now()}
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


__all__ = ["Records", "is_up_to_date", "now", "plan_record", "stage_record"]
