"""Stages on Dask distributed: a tiny family run serially, on a LocalCluster (--workers 2) and on
a real `dask scheduler` with two `dask worker` processes gives the same frames, byte for byte,
the same records, skips what is done, and stops cleanly on Ctrl-C."""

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


def frame_bytes(out: Path) -> dict[str, bytes]:
    """Every frame of every simulate and interpolate stage, by path."""
    return {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted(out.glob("*/frames/*"))}


def check_same_run(serial: Path, other: Path):
    ref, got = frame_bytes(serial), frame_bytes(other)
    assert ref and set(got) == set(ref)
    differ = [k for k in ref if ref[k] != got[k]]
    assert not differ, f"frames differ from the serial run: {differ[:5]}"
    a, b = (json.loads((d / "experiment.json").read_text()) for d in (serial, other))
    assert a["stages"].keys() == b["stages"].keys()
    for name, st in a["stages"].items():
        assert b["stages"][name]["hash"] == st["hash"]
        assert b["runs"][name]["status"] == "complete", (name, b["runs"][name])
        rec = json.loads((other / name / "stage.json").read_text())
        assert rec["hash"] == st["hash"] and rec["provenance"]["device"]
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
        for p in procs[::-1]:
            p.terminate()
        for p in procs[::-1]:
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


def test_ctrl_c_cancels_and_the_same_command_resumes(experiment, tmp_path):
    exp, serial = experiment
    out = tmp_path / "stopped"
    longer = [*TINY[:-1], "simulate.time.steps=300"]             # members that run for several seconds
    cmd = [sys.executable, "-m", "clfluid", "run", str(exp), "--out", str(out), "--no-progress",
           "--workers", "2", *longer]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    seen = ""
    deadline = time.monotonic() + 120
    while "running" not in seen and time.monotonic() < deadline and proc.poll() is None:
        seen += proc.stdout.readline()            # until a stage has been submitted
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, f"{seen}{stdout}\n{stderr[-3000:]}"
    assert "Traceback" not in stderr, stderr[-3000:]
    rec = json.loads((out / "experiment.json").read_text())
    assert not any(r.get("status") == "running" for r in rec["runs"].values()), rec["runs"]
    assert any(r.get("status") == "interrupted" for r in rec["runs"].values()), rec["runs"]
    for name, run in rec["runs"].items():     # nothing counts as done that is not complete on disk
        assert (run.get("status") == "complete") == (out / name / "stage.json").is_file(), name
        if run.get("status") != "complete":
            assert not (out / name / "run.json").is_file()
    res = clfluid("run", exp, "--out", out, "--no-progress", "--workers", 2, *longer)
    assert res.returncode == 0, detail(res)
    rec = json.loads((out / "experiment.json").read_text())
    assert all(r["status"] == "complete" for r in rec["runs"].values()), rec["runs"]
    done_before = [n for n, r in rec["runs"].items() if "skipped_at" in r]
    assert res.stdout.count("up to date") == len(done_before)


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
    res = clfluid("run", exp, "--out", tmp_path / "o", "--scheduler", f"tcp://127.0.0.1:{port}", timeout=120)
    assert res.returncode == 2, detail(res)
    assert f"--scheduler tcp://127.0.0.1:{port}: cannot connect" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "o").exists()
