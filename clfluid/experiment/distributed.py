"""Stages on Dask distributed: ``clfluid run EXPERIMENT --workers N`` or ``--scheduler ADDRESS``.

The process that runs ``clfluid run`` keeps what the serial runner keeps: the lock on
the output folder, the plan, the decisions (up to date, resume) and ``experiment.json``.
It submits each stage whose inputs are done to the cluster as one task; the worker
selects its own OpenCL device, runs the stage exactly as the serial runner does
(:func:`clfluid.experiment.execution.execute_stage`: the same kernels, the same frames, its
``stage.json``) and returns the stage's record. Stages that read nothing from each other
run at the same time, as many as there are workers.

``--workers N`` starts a :class:`distributed.LocalCluster` of ``N`` processes with one
thread each and gives each worker's PoCL ``cores // N`` threads (``POCL_MAX_PTHREAD_COUNT``,
which PoCL 3 honours, and ``POCL_CPU_MAX_CU_COUNT``, its name from PoCL 4 on), so the
workers share the cores instead of each spawning a thread per core. With ``--scheduler``
the workers are someone else's: start them with those variables set (docs/dask.md).

Ctrl-C (or SIGTERM) in ``clfluid run`` asks the stages of this run to stop: a simulation
running on a worker stops after its current step, with its checkpoint and a ``run.json``
that says ``interrupted`` (:func:`clfluid.sim.runner.stop_requested_by`), a stage not yet
started returns without touching its folder, and other stages (which write through
staging folders) run to their end. The client records each outcome, the workers release
their locks, and the command exits with 130 (143); the same command again skips what is
complete and resumes the rest. A second Ctrl-C aborts at once, stopping the local
cluster's workers where they are. The local cluster's worker processes ignore SIGINT and
SIGTERM, so that a Ctrl-C in the terminal, which reaches the whole process group, stops
them only through their client, never in the middle of writing a frame.

Dask is optional: ``pip install 'clfluid[dask]'``.
"""

from __future__ import annotations

import logging
import os
import signal
import time as _time
import uuid
from contextlib import contextmanager

from clfluid.cl import get_runtime
from clfluid.errors import ClfluidError, Terminated, exit_code_of
from clfluid.experiment.execution import execute_stage, interruption, is_interruption
from clfluid.experiment.records import is_up_to_date
from clfluid.io.run_folder import STAGE_JSON, read_json
from clfluid.sim.runner import stop_requested_by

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
    try:   # here, not at the top: Dask is optional, and only --workers and --scheduler need it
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


@contextmanager
def _environ(variables: dict[str, str]):
    """``os.environ`` with ``variables`` set for the block (processes spawned in it inherit them)."""
    before = {k: os.environ.get(k) for k in variables}
    os.environ.update(variables)
    try:
        yield
    finally:
        for k, v in before.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


@contextmanager
def _stop_signals_ignored():
    """SIGINT and SIGTERM ignored for the block (outside the main thread: left alone).

    A process started meanwhile keeps them ignored: Python leaves an ignored SIGINT alone
    at start-up instead of turning it into ``KeyboardInterrupt``. The local cluster's
    worker processes start here (:func:`connect`), so a Ctrl-C in the terminal, which
    reaches the whole process group, reaches their stages only through the client. The
    price: a Ctrl-C while they start (seconds) is lost. Blocking the signals instead
    (``pthread_sigmask``, inherited the same way) does not hold: multiprocessing's
    resource tracker unblocks both in the thread that starts the workers."""
    try:
        previous = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGTERM)}
    except ValueError:   # not in the main thread
        yield
        return
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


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
    verbose = logging.getLogger().getEffectiveLevel() <= logging.DEBUG   # clfluid -v shows Dask's own log too
    if not verbose:
        logging.getLogger("distributed").setLevel(logging.ERROR)
    threads = max(1, (os.cpu_count() or 1) // workers)
    # the workers' own chatter (connections opened and closed; at shutdown, a heartbeat that meets the
    # scheduler closing, which Dask logs as an ERROR with its traceback) stays out of clfluid's output:
    # a stage's failure comes back as its record. The worker process configures its logging when it
    # imports distributed, before LocalCluster's env= reaches it, so the level goes in through the
    # environment it is spawned with; silence_logs covers the worker's own handlers while it runs
    quiet = logging.WARNING if verbose else logging.CRITICAL
    with _stop_signals_ignored(), _environ({} if verbose else {"DASK_LOGGING__DISTRIBUTED": "critical"}):
        local = distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                         env=pocl_env(threads), dashboard_address=None, silence_logs=quiet)
    return Cluster(distributed.Client(local), local)


#: on a worker: the runs (their tokens) whose client asked their stages to stop, and the signal
_STOPPED: dict[str, int] = {}


def request_stop(token: str, signum: int):
    """On a worker (``client.run``): the stages of run ``token`` stop after their current step,
    and those that have not started return at once."""
    _STOPPED[token] = signum


def run_stage(plan, name: str, resume: bool, device: str | None, token: str) -> dict:
    """On a worker: run stage ``name`` of ``plan`` with this worker's own OpenCL device.

    Returns ``{"done": record}``; ``{"unstarted": True}`` when run ``token`` was asked to
    stop before the stage began; or, when the stage fails or stops, ``{"error": ...,
    "exit_code": ..., "interrupted": ...}`` (clfluid's errors are returned as text, not pickled)."""
    if token in _STOPPED:
        return {"unstarted": True}
    t0 = _time.perf_counter()
    try:
        rt = get_runtime(device)
        with stop_requested_by(lambda: _STOPPED.get(token)):
            return {"done": execute_stage(plan, plan.stages[name], rt, resume=resume, progress=False,
                                          log=logger.info, head=name)}
    except BaseException as exc:   # noqa: BLE001 - every failure goes back to the runner as a record
        return {"error": str(exc) or type(exc).__name__, "exit_code": exit_code_of(exc),
                "interrupted": is_interruption(exc), "wall_s": _time.perf_counter() - t0}


def run_on_cluster(cluster: Cluster, plan, todo, forced, records, log, *, device=None) -> dict:
    """Run stages ``todo`` of ``plan`` on ``cluster``: each as soon as the stages it reads are done."""
    distributed = _distributed()
    client = cluster.client
    token = uuid.uuid4().hex          # this run, for request_stop
    heads = {st.name: f"[{i}/{len(todo)}] {st.kind} {st.name}" for i, st in enumerate(todo, 1)}
    waiting = {st.name: st for st in todo if not records.skip(st, forced, log, heads[st.name])}
    futures: dict = {}                # future -> stage

    def submit_ready():
        for name, st in list(waiting.items()):
            busy = set(waiting) | {s.name for s in futures.values()}
            if busy.intersection(st.upstream()):
                continue
            resume = records.start(st, log, heads[name], where=" (on the cluster)")
            futures[client.submit(run_stage, plan, name, resume, device, token, pure=False,
                                  key=f"clfluid-{name}-{st.hash}-{_time.time_ns()}")] = st
            del waiting[name]

    def record(st, out) -> StageFailed | None:
        """Record what stage ``st`` returned; the error to raise if it failed."""
        if "done" in out:
            records.done(st, out["done"], log, heads[st.name])
            return None
        if "unstarted" in out:
            records.failed(st, interrupted=True, wall_s=0.0, error="not started: the run was stopped")
            return None
        records.failed(st, interrupted=out["interrupted"], wall_s=out["wall_s"], error=out["error"])
        return StageFailed(f"stage {st.name}: {out['error']}", out["exit_code"])

    try:
        submit_ready()
        pending = distributed.as_completed(list(futures))
        for fut in pending:
            failed = record(futures[fut], _outcome(fut))
            del futures[fut]      # only once recorded: an interrupt in between leaves it to _stop_running
            if failed:
                raise failed
            before = set(futures)
            submit_ready()
            pending.update([f for f in futures if f not in before])
    except BaseException as exc:
        signum = signal.SIGTERM if isinstance(exc, Terminated) else signal.SIGINT
        why = signal.Signals(signum).name if is_interruption(exc) else "a stage failed"
        stopped = _stop_running(client, token, futures, record, records, log, signum, why)
        for st in todo:     # marked running, but not (yet) submitted when the interrupt came
            if records.runs.get(st.name, {}).get("status") == "running":
                records.failed(st, interrupted=True, wall_s=0.0, error="not started: the run was stopped")
                stopped.append(st.name)
        if is_interruption(exc):
            raise interruption(exc, stopped) from None
        raise
    if waiting:     # cannot happen with a valid plan: every upstream stage is in todo or up to date
        raise AssertionError(f"stages never became ready: {sorted(waiting)}")
    records.save()
    return records.record


def _outcome(fut) -> dict:
    """What a stage's future returned (see :func:`run_stage`); a future that failed itself
    (its worker died) as a failure record."""
    try:
        return fut.result()
    except Exception as exc:     # noqa: BLE001 - the stage did not finish, and the record says why
        return {"error": f"its worker failed: {str(exc) or type(exc).__name__}", "exit_code": exit_code_of(exc),
                "interrupted": False, "wall_s": 0.0}


def _stop_running(client, token, futures, record, records, log, signum, why) -> list[str]:
    """After an interrupt or a failed stage: ask the stages of run ``token`` to stop after
    their current step (those not started return at once), wait for each and ``record``
    it; return the names of those that did not complete. A second interrupt (or a cluster
    that no longer answers) cancels what still runs; the cluster's close then stops it
    where it is."""
    distributed = _distributed()
    stopped = []
    if not futures:
        return stopped
    log(f"{why}: stopping {len(futures)} stage(s) after their current step (Ctrl-C to abort at once)")
    try:
        client.run(request_stop, token, int(signum))
        for fut in distributed.as_completed(list(futures)):
            st = futures[fut]
            record(st, _outcome(fut))
            del futures[fut]
            if records.runs[st.name]["status"] != "complete":
                stopped.append(st.name)
    except BaseException as exc:
        client.cancel(list(futures), force=True)
        for st in futures.values():
            if is_up_to_date(st):     # it finished before the abort
                rec = read_json(st.folder / STAGE_JSON)
                records.done(st, {k: v for k, v in rec.items() if k not in _STAGE_ONLY}, log, st.name)
            else:
                records.failed(st, interrupted=True, wall_s=0.0, error=f"aborted ({str(exc) or type(exc).__name__})")
                stopped.append(st.name)
        if isinstance(exc, KeyboardInterrupt):
            raise
        logger.warning("the cluster did not answer the request to stop (%s); its stages were cancelled", exc)
    return stopped


__all__ = ["Cluster", "ClusterError", "DaskNotInstalledError", "StageFailed", "connect", "pocl_env",
           "request_stop", "run_on_cluster", "run_stage"]
