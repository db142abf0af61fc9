"""Run the stages of a plan in dependency order, skipping what is up to date.

A stage is up to date when its ``stage.json`` holds the plan's hash for it
(:mod:`clfluid.experiment.records`): then it is skipped. Otherwise it runs again
(:func:`clfluid.experiment.execution.execute_stage`), replacing its folder, and
everything downstream sees a new upstream hash and runs too. A simulation stage stopped
by Ctrl-C keeps its checkpoint; the next ``clfluid run`` resumes it (same hash) and ends
with the frames an uninterrupted run would have written. Other stages write through
staging folders and are simply re-run. With ``workers`` or ``scheduler`` the stages run
on Dask distributed (:mod:`clfluid.experiment.distributed`), with the same records.
"""

from __future__ import annotations

import logging
import time as _time

from clfluid.experiment.distributed import connect, run_on_cluster
from clfluid.experiment.execution import execute_stage, interruption, is_interruption
from clfluid.experiment.plan import Plan
from clfluid.experiment.records import Records
from clfluid.io.guard import claim_output_folder

logger = logging.getLogger(__name__)


def downstream(plan: Plan, names) -> set[str]:
    """``names`` and every stage that reads them, directly or not."""
    out = set(names)
    for n, st in plan.stages.items():          # dependency order: one pass suffices
        if out.intersection(st.upstream()):
            out.add(n)
    return out


def run_experiment(plan: Plan, rt, *, stages=None, force=None, progress=True, log=print,
                   workers: int | None = None, scheduler: str | None = None, device: str | None = None,
                   connect_timeout: float = 10.0) -> dict:
    """Run ``plan`` (or the ``stages`` named and what they need); return experiment.json's record.

    ``force``: stage names to re-run even when up to date (with everything downstream of
    them); an empty list forces every selected stage. ``workers`` (a local Dask cluster of
    that many processes) or ``scheduler`` (the address of a running one) run the stages
    on Dask distributed, each as soon as what it reads is done
    (:mod:`clfluid.experiment.distributed`); ``device`` is what each worker selects;
    ``connect_timeout`` is how many seconds the scheduler has to answer.
    """
    todo = plan.order(stages)
    if force is not None:
        names = plan.stage_names(force, "--force")
        forced = downstream(plan, names) if force else {s.name for s in todo}
    else:
        forced = set()
    if workers is not None or scheduler is not None:
        cluster = connect(workers=workers, scheduler=scheduler, timeout=connect_timeout)   # before the lock: a bad address leaves nothing
    else:
        cluster = None
    try:
        with claim_output_folder(plan.out, keep_contents=True):
            records = Records(plan, rt)
            if cluster is None:
                return _run_serial(plan, rt, todo, forced, records, progress, log)
            return run_on_cluster(cluster, plan, todo, forced, records, log, device=device)
    finally:
        if cluster is not None:
            cluster.close()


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


__all__ = ["downstream", "run_experiment"]
