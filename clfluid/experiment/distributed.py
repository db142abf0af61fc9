"""Stages on Dask distributed: ``clfluid run EXPERIMENT --workers N`` or ``--scheduler ADDRESS``.

The process that runs ``clfluid run`` keeps what the serial runner keeps: the lock on
the output folder, the plan, the decisions (up to date, resume) and ``experiment.json``.
It submits each stage whose inputs are done to the cluster as one task; the worker
selects its own OpenCL device, runs the stage exactly as the serial runner does
(:func:`clfluid.experiment.runner.execute_stage`: the same kernels, the same frames, its
``stage.json``) and returns the stage's record. Stages that read nothing from each other
run at the same time, as many as there are workers.

``--workers N`` starts a :class:`distributed.LocalCluster` of ``N`` processes with one
thread each and gives each worker's PoCL ``cores // N`` threads (``POCL_MAX_PTHREAD_COUNT``,
which PoCL 3 honours, and ``POCL_CPU_MAX_CU_COUNT``, its name from PoCL 4 on), so the
workers share the cores instead of each spawning a thread per core. With ``--scheduler``
the workers are someone else's: start them with those variables set (docs/dask.md).

Ctrl-C cancels the stages not yet started and stops the local cluster (its workers, and
the stages they run, with it); every stage writes through a staging folder or a
checkpoint, so nothing half-written is left as a result, and the same command again
resumes: complete stages are skipped, an interrupted simulation resumes from its
checkpoint. On an external cluster a stage already running finishes on its worker.

Dask is optional: ``pip install 'clfluid[dask]'``.
"""

from __future__ import annotations

import logging
import os
import time as _time

from clfluid.errors import ClfluidError, Interrupted, exit_code_of

logger = logging.getLogger(__name__)

INSTALL_HINT = "pip install 'clfluid[dask]'"


class DaskNotInstalledError(ClfluidError):
    """--workers or --scheduler was asked for without Dask distributed installed."""


class ClusterError(ClfluidError):
    """The Dask cluster cannot be reached or started."""


class StageFailed(ClfluidError):
    """A stage failed on a worker; the message is the worker's, the exit code its error's."""

    def __init__(self, message, exit_code):
        super().__init__(message)
        self.exit_code = exit_code


#: what a stage.json holds beyond the stage's record in experiment.json
_STAGE_ONLY = ("stage", "kind", "experiment", "resolved", "inputs", "provenance")


def pocl_env(threads: int) -> dict[str, str]:
    """Environment variables that limit a PoCL CPU device to ``threads`` threads."""
    return {"POCL_MAX_PTHREAD_COUNT": str(threads), "POCL_CPU_MAX_CU_COUNT": str(threads)}


def _distributed():
    try:
        import distributed
    except ImportError:
        raise DaskNotInstalledError(f"--workers and --scheduler run stages on Dask distributed, which is not "
                                    f"installed; install it with: {INSTALL_HINT}") from None
    return distributed


class Cluster:
    """A Dask client, and the local cluster it owns if it started one."""

    def __init__(self, client, local=None):
        self.client = client
        self.local = local

    def close(self):
        """Close the client and the local cluster, if any (again: nothing)."""
        if self.client is not None:
            self.client.close()
            self.client = None
        if self.local is not None:
            self.local.close()
            self.local = None


def connect(*, workers: int | None = None, scheduler: str | None = None, timeout: float = 10.0,
            worker_timeout: float = 60.0) -> Cluster:
    """A :class:`Cluster`: a new local one of ``workers`` processes, or the one at ``scheduler``."""
    distributed = _distributed()
    if (workers is None) == (scheduler is None):
        raise ClusterError("give either --workers N (a local cluster) or --scheduler ADDRESS, not both")
    if scheduler is not None:
        try:
            client = distributed.Client(scheduler, timeout=timeout)
        except (OSError, TimeoutError) as exc:
            raise ClusterError(f"--scheduler {scheduler}: cannot connect ({exc}); is `dask scheduler` running "
                               "there, and is the address tcp://HOST:PORT?") from None
        try:
            client.wait_for_workers(1, timeout=worker_timeout)
        except TimeoutError:
            client.close()
            raise ClusterError(f"--scheduler {scheduler}: no worker joined within {worker_timeout:.0f} s; start some "
                               f"with `dask worker {scheduler} --nthreads 1`") from None
        return Cluster(client)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ClusterError(f"--workers: expected a positive number of worker processes, got {workers!r}")
    if logging.getLogger().getEffectiveLevel() > logging.DEBUG:   # clfluid -v shows Dask's own log too
        logging.getLogger("distributed").setLevel(logging.ERROR)
    threads = max(1, (os.cpu_count() or 1) // workers)
    # the workers' own chatter (connections opened and closed) stays out of clfluid's output
    quiet = {"DASK_LOGGING__DISTRIBUTED": "error"}
    local = distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                     env={**pocl_env(threads), **quiet}, dashboard_address=None,
                                     silence_logs=logging.ERROR)
    return Cluster(distributed.Client(local), local)


def run_stage(plan, name: str, resume: bool, device: str | None) -> dict:
    """On a worker: run stage ``name`` of ``plan`` with this worker's own OpenCL device.

    Returns ``{"done": record}`` or, when the stage fails, ``{"error": ..., "exit_code":
    ..., "interrupted": ...}`` (clfluid's errors are returned as text, not pickled)."""
    from clfluid.cl import get_runtime
    from clfluid.experiment.runner import execute_stage

    t0 = _time.perf_counter()
    try:
        rt = get_runtime(device)
        return {"done": execute_stage(plan, plan.stages[name], rt, resume=resume, progress=False,
                                      log=logger.info, head=name)}
    except BaseException as exc:   # noqa: BLE001 - every failure goes back to the runner as a record
        return {"error": str(exc) or type(exc).__name__, "exit_code": exit_code_of(exc),
                "interrupted": isinstance(exc, (Interrupted, KeyboardInterrupt)), "wall_s": _time.perf_counter() - t0}


def run_on_cluster(cluster: Cluster, plan, todo, forced, records, log, *, device=None) -> dict:
    """Run stages ``todo`` of ``plan`` on ``cluster``: each as soon as the stages it reads are done."""
    distributed = _distributed()
    client = cluster.client
    heads = {st.name: f"[{i}/{len(todo)}] {st.kind} {st.name}" for i, st in enumerate(todo, 1)}
    waiting = {st.name: st for st in todo if not records.skip(st, forced, log, heads[st.name])}
    futures: dict = {}                # future -> stage

    def submit_ready():
        for name, st in list(waiting.items()):
            busy = set(waiting) | {s.name for s in futures.values()}
            if busy.intersection(st.upstream()):
                continue
            resume = records.start(st, log, heads[name], where=" (on the cluster)")
            futures[client.submit(run_stage, plan, name, resume, device, pure=False,
                                  key=f"clfluid-{name}-{st.hash}-{_time.time_ns()}")] = st
            del waiting[name]

    try:
        submit_ready()
        pending = distributed.as_completed(list(futures))
        for fut in pending:
            st = futures.pop(fut)
            out = fut.result()
            if "error" in out:
                records.failed(st, interrupted=out["interrupted"], wall_s=out["wall_s"], error=out["error"])
                raise StageFailed(f"stage {st.name}: {out['error']}", out["exit_code"])
            records.done(st, out["done"], log, heads[st.name])
            before = set(futures)
            submit_ready()
            pending.update([f for f in futures if f not in before])
    except BaseException as exc:
        from clfluid.experiment.runner import STAGE_JSON, is_up_to_date
        from clfluid.io.run_folder import read_json

        running = list(futures.values()) + [st for st in waiting.values()
                                            if records.runs.get(st.name, {}).get("status") == "running"]
        client.cancel(list(futures), force=True)
        cluster.close()          # a local cluster's workers stop here, and the stages they ran
        for st in running:
            if is_up_to_date(st):     # it finished before the workers stopped
                rec = read_json(st.folder / STAGE_JSON)
                records.done(st, {k: v for k, v in rec.items() if k not in _STAGE_ONLY}, log, heads[st.name])
            else:
                records.failed(st, interrupted=True, wall_s=0.0, error="cancelled: " + (str(exc) or type(exc).__name__))
        raise
    if waiting:     # cannot happen with a valid plan: every upstream stage is in todo or up to date
        raise AssertionError(f"stages never became ready: {sorted(waiting)}")
    records.save()
    return records.record


__all__ = ["Cluster", "ClusterError", "DaskNotInstalledError", "StageFailed", "connect", "pocl_env",
           "run_on_cluster", "run_stage"]
