"""Every message that says how to go on names the whole command, and that command works.

Each case gets a message from ``clfluid`` (run in this process), takes the command it
names between backquotes, runs that command as a user would (``python -m clfluid``, from
the same folder) and checks it does what the message says. Interruptions are delivered
by the simulation itself at a chosen step (a real SIGINT, raised in this process), so no
signal races the run.
"""

from __future__ import annotations

import json
import re
import shlex
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from clfluid.cli.main import main
from clfluid.sim.simulation import Simulation

SIM = """\
name: next
grid: {resolution: [8, 8, 8], cell_size: 0.05}
time: {dt: 0.05, steps: 6}
sources: [{shape: sphere, centre: [0.2, 0.1, 0.2], radius: 0.1}]
output: {checkpoint_every: 2}
"""


@pytest.fixture
def here(tmp_path, monkeypatch):
    """A folder to work in, with the simulation config ``sim.yaml``; paths are relative to it."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sim.yaml").write_text(SIM)
    return tmp_path


def cli(capsys, *args):
    capsys.readouterr()
    code = main(list(args))
    captured = capsys.readouterr()
    return code, captured.out + captured.err


def named(message: str, after: str) -> str:
    """The command the message names right after ``after``."""
    found = re.search(re.escape(after) + r" `(clfluid [^`]*)`", message)
    assert found, f"no command after {after!r} in: {message}"
    return found.group(1)


def type_in(command: str, cwd: Path) -> subprocess.CompletedProcess:
    """Run ``command`` as typed in a shell at ``cwd`` (``clfluid`` from this interpreter)."""
    words = shlex.split(command)
    assert words[0] == "clfluid"
    return subprocess.run([sys.executable, "-m", "clfluid", *words[1:]], cwd=cwd, capture_output=True, text=True,
                          timeout=300)


def record(folder: Path) -> dict:
    return json.loads((folder / "run.json").read_text())


@pytest.fixture
def ctrl_c_at_step(monkeypatch):
    """``ctrl_c_at_step(n)``: the next simulation that reaches step ``n`` gets a SIGINT there
    (the warm-up's throwaway simulation takes 2 steps, so ``n`` > 2)."""
    step = Simulation.step

    def arm(n):
        state = {"sent": False}

        def stepping(self):
            rec = step(self)
            if self.step_index == n and not state["sent"]:
                state["sent"] = True
                signal.raise_signal(signal.SIGINT)
            return rec

        monkeypatch.setattr(Simulation, "step", stepping)
    return arm


def test_ctrl_c_in_simulate_names_the_resume_command_and_it_works(capsys, here, ctrl_c_at_step):
    ctrl_c_at_step(3)
    code, msg = cli(capsys, "simulate", "sim.yaml", "--out", "runs/a b", "--set", "time.steps=6", "--no-progress")
    assert code == 130, msg
    command = named(msg, "continue with")
    assert "--resume" in command
    res = type_in(command, here)
    assert res.returncode == 0, res.stderr
    rec = record(here / "runs" / "a b")
    assert rec["status"] == "complete" and rec["steps_done"] == 6


def test_ctrl_c_in_run_names_the_same_command_and_it_resumes(capsys, here, ctrl_c_at_step):
    (here / "exp.yaml").write_text(textwrap.dedent("""\
        name: next
        stages:
          calm: {kind: simulate, config: sim.yaml}
        """))
    ctrl_c_at_step(3)
    code, msg = cli(capsys, "run", "exp.yaml", "--out", "out", "--no-progress")
    assert code == 130, msg
    command = named(msg, "run the same command again to resume:")
    assert "--resume" not in command
    res = type_in(command, here)
    assert res.returncode == 0, res.stderr
    assert "simulate calm: resuming" in res.stdout, res.stdout
    assert record(here / "out" / "calm")["steps_done"] == 6


def test_an_existing_folder_names_the_commands_that_continue_or_replace_it(capsys, here, ctrl_c_at_step):
    ctrl_c_at_step(3)
    assert cli(capsys, "simulate", "sim.yaml", "--out", "o", "--no-progress")[0] == 130
    code, msg = cli(capsys, "simulate", "sim.yaml", "--out", "o", "--no-progress")    # the README's "same command"
    assert code == 2 and "folder exists and is not empty" in msg, msg
    res = type_in(named(msg, "to continue the interrupted run:"), here)
    assert res.returncode == 0, res.stderr
    assert record(here / "o")["status"] == "complete"

    code, msg = cli(capsys, "simulate", "sim.yaml", "--out", "o", "--no-progress")
    assert code == 2 and "to continue" not in msg, msg      # a complete run: nothing to continue
    res = type_in(named(msg, "to replace its frames:"), here)
    assert res.returncode == 0, res.stderr
    assert record(here / "o")["status"] == "complete"


def test_resume_of_nothing_names_the_command_that_starts_or_reruns_it(capsys, here):
    code, msg = cli(capsys, "simulate", "sim.yaml", "--out", "o", "--resume", "--no-progress")
    assert code == 2 and "nothing to resume" in msg, msg
    res = type_in(named(msg, "to start it:"), here)
    assert res.returncode == 0, res.stderr

    code, msg = cli(capsys, "simulate", "sim.yaml", "--out", "o", "--res", "--no-progress")   # abbreviated, as argparse allows
    assert code == 2 and "the run is complete" in msg, msg
    command = named(msg, "to run it again:")
    assert "--res" not in command.replace("--overwrite", "")
    res = type_in(command, here)
    assert res.returncode == 0, res.stderr


def test_a_damaged_checkpoint_names_the_command_that_starts_over(capsys, here, ctrl_c_at_step):
    ctrl_c_at_step(3)
    assert cli(capsys, "simulate", "sim.yaml", "--out", "o", "--no-progress")[0] == 130
    ckpt = here / "o" / "checkpoint.npz"
    ckpt.write_bytes(ckpt.read_bytes()[:200])
    code, msg = cli(capsys, "simulate", "sim.yaml", "--out", "o", "--resume", "--no-progress")
    assert code == 2 and "the checkpoint is damaged" in msg, msg
    res = type_in(named(msg, "to start over:"), here)
    assert res.returncode == 0, res.stderr
    assert record(here / "o")["status"] == "complete" and not ckpt.exists()
