"""Stages on Dask distributed: a tiny family run serially, on a LocalCluster (--workers 2) and on
a real `dask scheduler` with two `dask worker` processes gives the same frames, byte for byte,
the same records, skips what is done, and stops cleanly on Ctrl-C, as the serial runner does."""

import contextlib
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from tests.test_experiment import INTERP, REPO, SIM, TINY, detail
from tests.test_family import WIND_FAMILY

distributed = pytest.importorskip("distributed")

FAMILY = f"""
name: dask_family
stages:{WIND_FAMILY.format(config=SIM)}
  interp:
    kind: interpolate
    config: {INTERP}
    inputs: {{first: wind_s0, second: wind_s0.6}}
  timing:
    kind: report
    inputs: {{inputs: wind, interpolation: interp}}
"""


def clfluid(*args, timeout=300, env=None):
    return subprocess.run([sys.executable, "-m", "clfluid", *map(str, args)], cwd=REPO, capture_output=True,
                          text=True, timeout=timeout, env=env)


def frame_bytes(out: Path, stages=None) -> dict[str, bytes]:
    """Every frame of every simulate and interpolate stage (of ``stages``, default all), by path."""
    return {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted(out.glob("*/frames/*"))
            if stages is None or p.parent.parent.name in stages}


def check_same_run(serial: Path, other: Path, stages=None):
    """``other`` ran ``stages`` (default: all) of the serial run's experiment to the same frames and records."""
    ref, got = frame_bytes(serial, stages), frame_bytes(other)
    assert ref and set(got) == set(ref)
    differ = [k for k in ref if ref[k] != got[k]]
    assert not differ, f"frames differ from the serial run: {differ[:5]}"
    a, b = (json.loads((d / "experiment.json").read_text()) for d in (serial, other))
    assert a["stages"].keys() == b["stages"].keys()
    for name in stages or a["stages"]:
        st = a["stages"][name]
        assert b["stages"][name]["hash"] == st["hash"]
        assert b["runs"][name]["status"] == "complete", (name, b["runs"][name])
        rec = json.loads((other / name / "stage.json").read_text())
        assert rec["hash"] == st["hash"] and rec["provenance"]["device"]
    if stages is None:
        assert (other / "timing" / "timing.md").is_file()


@pytest.fixture(scope="module")
def experiment(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("dask")
    exp = tmp / "family.yaml"
    exp.write_text(textwrap.dedent(FAMILY))
    serial = tmp / "serial"
    res = clfluid("run", exp, "--out", serial, "--no-progress", *TINY)
    assert res.returncode == 0, detail(res)
    return exp, serial


def test_a_local_cluster_writes_the_serial_frames_and_a_rerun_skips_them(experiment, tmp_path):
    exp, serial = experiment
    out = tmp_path / "local"
    res = clfluid("run", exp, "--out", out, "--no-progress", "--workers", 2, *TINY)
    assert res.returncode == 0, detail(res)
    assert "(on the cluster)" in res.stdout
    check_same_run(serial, out)
    again = clfluid("run", exp, "--out", out, "--no-progress", "--workers", 2, *TINY)
    assert again.returncode == 0, detail(again)
    assert again.stdout.count("up to date") == 5, again.stdout


@pytest.fixture
def dask_cluster(tmp_path):
    """A real `dask scheduler` and two `dask worker` processes on localhost, on random ports."""
    bindir = Path(sys.executable).parent
    sched_file = tmp_path / "scheduler.json"
    env = {**os.environ, "POCL_MAX_PTHREAD_COUNT": "1", "POCL_CPU_MAX_CU_COUNT": "1"}
    procs = [subprocess.Popen([bindir / "dask", "scheduler", "--host", "127.0.0.1", "--port", "0",
                               "--no-dashboard", "--scheduler-file", sched_file],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        deadline = time.monotonic() + 60
        while not sched_file.is_file() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert sched_file.is_file(), "dask scheduler did not start"
        address = json.loads(sched_file.read_text())["address"]
        for _ in range(2):
            procs.append(subprocess.Popen([bindir / "dask", "worker", address, "--nthreads", "1", "--nworkers", "1",
                                           "--no-dashboard", "--host", "127.0.0.1"],
                                          env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        with distributed.Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=60)
        yield address
    finally:
        # workers first, each waited for, then the scheduler: a worker stopped while the scheduler
        # closes beside it retries the closed connection for seconds before it exits
        for p in procs[:0:-1]:
            p.terminate()
        for p in [*procs[:0:-1], procs[0]]:
            if p is procs[0]:
                p.terminate()
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


def test_an_external_scheduler_with_two_workers_writes_the_serial_frames(experiment, tmp_path, dask_cluster):
    exp, serial = experiment
    out = tmp_path / "external"
    res = clfluid("run", exp, "--out", out, "--no-progress", "--scheduler", dask_cluster, *TINY)
    assert res.returncode == 0, detail(res)
    check_same_run(serial, out)


HOLD = 3     # the step after which the test hook holds every simulation (CLFLUID_TEST_HOLD)
MEMBERS = ["wind_s0", "wind_s0.3", "wind_s0.6"]


def ctrl_c_when_held(cmd, gate: Path, count: int):
    """Run ``cmd`` as a terminal does (in a process group of its own) with the test hook holding
    every simulation after step HOLD until it is asked to stop; once ``count`` of them wait there,
    send SIGINT to the whole group, as Ctrl-C does. Return the exit status, the simulations that
    were held, stdout and stderr."""
    gate.mkdir()
    # unbuffered, and with faulthandler: a run that does not stop is made to print where each of
    # its threads waits (SIGABRT below), so that a failure says more than "timed out"
    env = {**os.environ, "CLFLUID_TEST_HOLD": f"{HOLD}:{gate}", "PYTHONUNBUFFERED": "1", "PYTHONFAULTHANDLER": "1"}
    # started with SIGINT ignored, as a script's background job is (an ignored signal stays ignored
    # across exec; a preexec_fn would not be safe in this process's threads): clfluid stops on it
    # all the same
    ignoring = "import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_IGN); os.execv(sys.argv[1], sys.argv[1:])"
    proc = subprocess.Popen([sys.executable, "-c", ignoring, *map(str, cmd)], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True, env=env)
    deadline = time.monotonic() + 120
    while len(list(gate.glob("*.held"))) < count:
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            stdout, stderr = proc.communicate()
            pytest.fail(f"{count} simulation(s) never held at step {HOLD}:\n{stdout}\n{stderr[-3000:]}")
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)
    try:
        stdout, stderr = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        os.kill(proc.pid, signal.SIGABRT)
        try:
            stdout, stderr = proc.communicate(timeout=30)
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
        pytest.fail(f"the run did not stop within 120 s of SIGINT; its output, then its threads:\n{stdout}\n"
                    f"{stderr[-6000:]}")
    return proc.returncode, sorted(p.stem for p in gate.glob("*.held")), stdout, stderr


@pytest.mark.parametrize("workers", [2, None], ids=["workers", "serial"])
def test_ctrl_c_stops_the_members_after_a_step_and_the_same_command_resumes(experiment, tmp_path, workers):
    exp, serial = experiment
    out = tmp_path / "stopped"
    args = ["run", exp, "--out", out, "--no-progress", "--stages", "wind", *(["--workers", workers] if workers else []),
            *TINY]
    code, held, stdout, stderr = ctrl_c_when_held([sys.executable, "-m", "clfluid", *map(str, args)],
                                                  tmp_path / "gate", workers or 1)
    assert code == 130, f"{stdout}\n{stderr[-3000:]}"
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr[-3000:]
    assert f"run the same command again to resume: `clfluid run {exp} --out {out} --no-progress --stages wind" \
        in stderr, stderr[-3000:]
    runs = json.loads((out / "experiment.json").read_text())["runs"]
    assert set(runs) <= set(MEMBERS), runs
    for name in MEMBERS:
        assert not (out / name / "stage.json").exists(), name
        if name in held:      # stopped after step HOLD: its checkpoint, and a record that says so
            assert runs[name]["status"] == "interrupted", runs[name]
            run = json.loads((out / name / "run.json").read_text())
            assert run["status"] == "interrupted" and run["steps_done"] == HOLD, (name, run["status"])
            assert (out / name / "checkpoint.npz").is_file(), name
        else:                 # never started: recorded so on the cluster, not reached serially
            assert runs.get(name, {}).get("status") == ("interrupted" if workers else None), runs.get(name)
            assert not (out / name / "run.json").exists(), name
    assert not list(tmp_path.rglob(".*.lock")), "locks left behind"

    res = clfluid(*args)
    assert res.returncode == 0, detail(res)
    assert sorted(n for n in MEMBERS if f"simulate {n}: resuming" in res.stdout) == held, res.stdout
    check_same_run(serial, out, MEMBERS)


def test_without_dask_the_option_names_the_extra(tmp_path, experiment):
    exp, _ = experiment
    code = ("import sys; sys.modules['distributed'] = None; from clfluid.cli.main import main; "
            f"sys.exit(main(['run', {str(exp)!r}, '--out', {str(tmp_path / 'o')!r}, '--workers', '2']))")
    res = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert res.returncode == 2, detail(res)
    assert "pip install 'clfluid[dask]'" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "o").exists()


def test_a_scheduler_that_is_not_there_is_a_clear_error(experiment, tmp_path):
    import socket

    exp, _ = experiment
    with socket.socket() as s:            # a free port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    res = clfluid("run", exp, "--out", tmp_path / "o", "--scheduler", f"tcp://127.0.0.1:{port}",
                  "--connect-timeout", "1", timeout=120)
    assert res.returncode == 2, detail(res)
    assert f"--scheduler tcp://127.0.0.1:{port}: cannot connect" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "o").exists()


def test_the_local_workers_log_nothing_below_critical_unless_verbose(tmp_path):
    """What Dask logs in a worker process at shutdown (a heartbeat meeting the closed scheduler, an
    ERROR with its traceback) must not reach clfluid's stderr; the worker configures its logging when
    it imports distributed, so this checks the process as it is spawned, not only its handlers."""
    code = textwrap.dedent("""
        import logging, sys
        from clfluid.experiment.distributed import connect

        def shout():
            log = logging.getLogger("distributed.worker")
            log.error("an error in the worker")
            log.critical("a critical one in the worker")

        if __name__ == "__main__":
            if sys.argv[1] == "verbose":
                logging.basicConfig(level=logging.DEBUG)
            cluster = connect(workers=1)
            try:
                cluster.client.run(shout)
            finally:
                cluster.close()
    """)
    script = tmp_path / "probe.py"        # a file, not -c: the spawned workers import the main module
    script.write_text(code)
    runs = {mode: subprocess.run([sys.executable, str(script), mode], cwd=REPO, capture_output=True, text=True,
                                 timeout=120) for mode in ("quiet", "verbose")}
    quiet, verbose = runs["quiet"], runs["verbose"]
    assert quiet.returncode == 0 and verbose.returncode == 0, (detail(quiet), detail(verbose))
    assert "a critical one in the worker" in quiet.stderr          # the worker's stderr does reach ours
    assert "an error in the worker" not in quiet.stderr, quiet.stderr[-2000:]
    assert "an error in the worker" in verbose.stderr, verbose.stderr[-2000:]   # -v shows Dask's own log
