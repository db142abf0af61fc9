"""The fault suite: bad and hostile inputs, output-folder mistakes, locks, damaged records,
signals and a full disk. Every case asserts the exit status, the message, and that nothing
was written (or lost): the folders involved are compared file by file before and after.

Most cases call ``clfluid.cli.main.main`` in this process (an uncaught exception fails the
test, so "no traceback" is asserted by construction); signals, concurrent writers, memory
limits and hangs run ``python -m clfluid`` as a subprocess with a timeout.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from clfluid.cli.main import main
from clfluid.io.frames import list_frames, read_frame

REPO = Path(__file__).resolve().parents[1]

SIM = """\
name: fault
grid: {resolution: [8, 8, 8], cell_size: 0.05}
time: {dt: 0.05, steps: 3}
sources: [{shape: sphere, centre: [0.2, 0.1, 0.2], radius: 0.1}]
"""


# --- helpers -------------------------------------------------------------------------

def cli(capsys, *args):
    """Run ``clfluid ARGS`` in this process; return (exit status, stderr)."""
    capsys.readouterr()
    code = main([str(a) for a in args])
    err = capsys.readouterr().err
    return code, err


def proc(*args, timeout=120, **kw):
    return subprocess.run([sys.executable, "-m", "clfluid", *map(str, args)], cwd=kw.pop("cwd", REPO),
                          capture_output=True, text=True, timeout=timeout, **kw)


def snapshot(*roots) -> dict:
    """Every file and folder under ``roots``: relative path -> content hash (None for folders)."""
    out = {}
    for root in roots:
        root = Path(root)
        out[str(root)] = "missing" if not root.exists() else None
        if root.is_dir():
            for p in sorted(root.rglob("*")):
                out[str(p)] = None if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
        elif root.is_file():
            out[str(root)] = hashlib.sha256(root.read_bytes()).hexdigest()
    return out


def no_leftovers(folder: Path):
    """No staging, old-copy or lock files beside or inside ``folder``'s parent."""
    return [p.name for p in folder.parent.iterdir() if p.name.endswith((".partial", ".old", ".lock"))]


def write(path: Path, text) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(textwrap.dedent(text))
    return path


def densities(run):
    return [read_frame(p).density for p in list_frames(run)]


@pytest.fixture(scope="module")
def runs(tmp_path_factory, rt):
    """Two tiny simulation run folders (calm, windy), never modified by the tests."""
    from clfluid.config.simulation import simulation_config_from_dict
    from clfluid.sim.runner import run_simulation

    import yaml

    root = tmp_path_factory.mktemp("runs")
    base = yaml.safe_load(SIM)
    for name, wind in (("calm", 0.0), ("windy", 2.0)):
        data = {**base, "wind": {"strength": {"kind": "constant", "value": wind}}}
        run_simulation(simulation_config_from_dict(data), root / name, rt, progress=False)
    return root


def copy_run(runs, name, dest: Path) -> Path:
    shutil.copytree(runs / name, dest)
    return dest


def interp_yaml(path: Path, first, second) -> Path:
    return write(path, f"""\
        name: faults
        inputs: {{first: {first}, second: {second}}}
        centre_lines: {{first: [[3, 1], [3, 6]], second: [[4, 1], [5, 6]]}}
        t: {{kind: constant, value: 0.5}}
        speed: {{mode: none}}
        """)


@pytest.fixture
def sim_yaml(tmp_path):
    return write(tmp_path / "sim.yaml", SIM)


# --- bad YAML of every kind ------------------------------------------------------------

BAD_YAML = {
    "syntax": ("grid: {resolution: [8, 8\n", "not valid YAML"),
    "tab": ("grid:\n\tresolution: [8, 8, 8]\n", "not valid YAML"),
    "top_list": ("- grid\n- time\n", "expected a mapping at the top level"),
    "top_scalar": ("42\n", "expected a mapping at the top level"),
    "empty": ("", "the file is empty"),
    "comments_only": ("# nothing here\n\n", "the file is empty"),
    "duplicate_key": ("time: {steps: 2}\ntime: {steps: 3}\n", "duplicate key 'time'"),
    "duplicate_nested": ("time: {steps: 2, steps: 3}\n", "duplicate key 'steps'"),
    "unknown_key": (SIM + "colour: red\n", "key 'colour': unknown key"),
    "wrong_type": (SIM.replace("steps: 3", "steps: three"), "key 'time.steps': expected an integer"),
    "python_tag": ("name: !!python/object/apply:os.system ['echo hacked']\n", "not valid YAML"),
    "unhashable_key": ("? [a, b]\n: 1\n", "not valid YAML"),
    "huge_integer": ("time: {steps: " + "9" * 5000 + "}\n", "not valid YAML"),
    "recursive_alias": ("name: &a [*a]\n", "recursive alias"),
    "deep_nesting": ("name: " + "[" * 200 + "]" * 200 + "\n", "nested more than"),
    "save_every_beyond_steps": (SIM.replace("steps: 3}", "steps: 3, save_every: 5}"),
                                "key 'time.save_every': expected at most time.steps = 3"),
    "negative_cell_size": (SIM.replace("cell_size: 0.05", "cell_size: -0.05"), "key 'grid.cell_size': expected a value > 0"),
    "resolution_1": (SIM.replace("[8, 8, 8]", "[1, 8, 8]"), "key 'grid.resolution[0]': expected a value >= 2"),
    "resolution_2d": (SIM.replace("[8, 8, 8]", "[8, 8]"), "key 'grid.resolution': expected a list of 3 values"),
}


@pytest.mark.parametrize("case", sorted(BAD_YAML))
def test_bad_yaml_is_refused_with_the_file_and_nothing_is_written(capsys, tmp_path, case):
    text, expected = BAD_YAML[case]
    cfg = write(tmp_path / "bad.yaml", text)
    before = snapshot(tmp_path)
    code, err = cli(capsys, "simulate", cfg, "--out", tmp_path / "out", "--no-progress")
    assert code == 2, err
    assert str(cfg) in err and expected in err, err
    assert len(err) < 1500, f"message of {len(err)} characters"
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("content, expected", [
    (bytes(range(256)) * 4, "not a text file: byte"),
    (b"name: smoke\x00\n", "NUL byte"),
    (b"# padding\n" * 120_000, "more than the 1048576 a config file may hold"),
], ids=["binary", "nul", "oversized"])
def test_non_text_or_oversized_config_files_are_refused(capsys, tmp_path, content, expected):
    cfg = write(tmp_path / "bad.yaml", content)
    code, err = cli(capsys, "simulate", cfg, "--out", tmp_path / "out", "--no-progress")
    assert code == 2 and str(cfg) in err and expected in err, err
    assert not (tmp_path / "out").exists()


def test_a_folder_or_a_missing_file_as_config(capsys, tmp_path):
    code, err = cli(capsys, "simulate", tmp_path, "--out", tmp_path / "out")
    assert code == 2 and "is a folder, expected a YAML file" in err, err
    code, err = cli(capsys, "simulate", tmp_path / "nope.yaml", "--out", tmp_path / "out")
    assert code == 2 and "nope.yaml: file not found" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def billion_laughs(levels=9, width=9):
    lines = ['a0: &a0 ["lol"]']
    for i in range(1, levels + 1):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * width) + "]")
    return lines


def test_a_yaml_alias_bomb_in_a_config_is_refused_quickly_with_a_short_message(tmp_path):
    lines = billion_laughs()              # a0 .. a9: 9 ** 9 values once expanded
    lines[-1] = "name: " + lines[-1].split(": ", 1)[1]
    cfg = write(tmp_path / "bomb.yaml", "\n".join(lines) + "\n")
    res = proc("simulate", cfg, "--out", tmp_path / "out", "--no-progress", timeout=60)
    assert res.returncode == 2, res.stderr
    assert "alias bomb" in res.stderr and res.stderr.count(str(cfg)) == 1 and "not valid YAML" not in res.stderr
    assert len(res.stderr) < 1500 and "Traceback" not in res.stderr
    assert not (tmp_path / "out").exists()


def test_a_long_bad_value_is_quoted_as_a_short_excerpt(capsys, tmp_path):
    cfg = write(tmp_path / "b.yaml", "name: [" + ", ".join(['"lol"'] * 500) + "]\n")
    code, err = cli(capsys, "simulate", cfg, "--out", tmp_path / "out")
    assert code == 2 and "key 'name': expected a string, got list" in err, err
    assert "..." in err and err.count("lol") < 20, err


def test_an_alias_bomb_or_bad_yaml_in_a_set_override(capsys, tmp_path, sim_yaml):
    # 9 x 9 values through one anchor: under the node limit, so it reaches validation
    value = "[" + ", ".join(["&x [" + ", ".join(['"lol"'] * 9) + "]"] + ["*x"] * 8) + "]"
    code, err = cli(capsys, "simulate", sim_yaml, "--out", tmp_path / "out", "--set", f"name={value}")
    assert code == 2 and "key 'name': expected a string" in err and len(err) < 600, err
    code, err = cli(capsys, "simulate", sim_yaml, "--out", tmp_path / "out", "--set", "time.steps=[1, 2")
    assert code == 2 and "--set: key 'time.steps'" in err and "is not valid YAML" in err, err
    code, err = cli(capsys, "simulate", sim_yaml, "--out", tmp_path / "out", "--set", "name=&a [*a]")
    assert code == 2 and "recursive alias" in err, err
    assert not (tmp_path / "out").exists()


# --- huge and degenerate grids ---------------------------------------------------------

@pytest.mark.parametrize("override, expected", [
    ("grid.resolution=[4000,4000,4000]", "of device memory"),
    ("grid.resolution=[1000,1000,1000]", "of device memory"),
    ("time.steps=1000000000000", "memory"),
], ids=["4000^3", "1000^3", "1e12_steps"])
def test_a_run_too_large_for_the_machine_is_refused_before_allocating(capsys, tmp_path, sim_yaml, override, expected):
    code, err = cli(capsys, "simulate", sim_yaml, "--out", tmp_path / "out", "--set", override, "--no-progress")
    assert code == 2, err
    assert "needs about" in err and "MiB" in err and expected in err, err
    assert not (tmp_path / "out").exists() and not no_leftovers(tmp_path / "out")


def test_a_grid_under_an_address_space_limit_is_refused_not_a_segfault(tmp_path, sim_yaml):
    import resource

    def limit():       # 6 GiB of address space: enough to start PoCL, not for 400^3 cells
        resource.setrlimit(resource.RLIMIT_AS, (6 << 30, 6 << 30))

    res = subprocess.run([sys.executable, "-m", "clfluid", "simulate", str(sim_yaml), "--out", str(tmp_path / "out"),
                          "--set", "grid.resolution=[400,400,400]", "--no-progress"],
                         cwd=REPO, capture_output=True, text=True, timeout=120, preexec_fn=limit)
    assert res.returncode == 2, (res.returncode, res.stderr[-2000:])
    assert "needs about" in res.stderr and "Traceback" not in res.stderr, res.stderr[-2000:]
    assert not (tmp_path / "out").exists()


def test_bench_refuses_a_grid_too_large_before_running(capsys):
    code, err = cli(capsys, "bench", "sim", "--resolution", "3000,3000,3000", "--steps", "1", "--warmup", "0")
    assert code == 2 and "needs about" in err and "--resolution" in err, err


def test_the_smallest_grid_runs(capsys, tmp_path):
    cfg = write(tmp_path / "tiny.yaml", """\
        grid: {resolution: [2, 2, 2], cell_size: 0.05}
        time: {dt: 0.05, steps: 2}
        sources: [{shape: sphere, centre: [0.05, 0.05, 0.05], radius: 0.05}]
        """)
    code, err = cli(capsys, "simulate", cfg, "--out", tmp_path / "out", "--no-progress")
    assert code == 0, err
    assert len(list_frames(tmp_path / "out")) == 2


def test_a_computation_that_fails_exits_1_and_its_record_says_why(capsys, tmp_path, sim_yaml):
    code, err = cli(capsys, "simulate", sim_yaml, "--out", tmp_path / "out", "--set", "time.dt=1e308", "--no-progress")
    assert code == 1 and "non-finite" in err and "time.dt" in err, err
    rec = json.loads((tmp_path / "out" / "run.json").read_text())
    assert rec["status"] == "failed" and "non-finite" in rec["error"]
    for f in list_frames(tmp_path / "out"):
        read_frame(f)


def test_the_memory_estimate_covers_what_a_simulation_holds(rt):
    import gc

    import pyopencl.array as cla

    from clfluid.config.simulation import simulation_config_from_dict
    from clfluid.sim.simulation import Simulation, memory_estimate

    for extra in ({}, {"advection": {"scheme": "maccormack"}}):
        cfg = simulation_config_from_dict({"grid": {"resolution": [48, 40, 24], "cell_size": 0.02},
                                           "time": {"steps": 2}, **extra})
        sim = Simulation(cfg, rt)
        sim.step()
        gc.collect()
        held = {}
        for o in gc.get_objects():
            if isinstance(o, cla.Array) and o.base_data is not None:
                held[o.base_data.int_ptr] = max(held.get(o.base_data.int_ptr, 0), o.base_data.size)
        actual = sum(held.values())
        est = memory_estimate(cfg).device
        assert actual <= est <= 2 * actual, (extra, actual, est)
        del sim
        gc.collect()


# --- output folders ----------------------------------------------------------------------

def test_render_out_dot_overwrite_refuses_and_keeps_the_working_folder(capsys, tmp_path, runs, monkeypatch):
    work = tmp_path / "work"
    write(work / "precious.txt", "mine")
    write(work / "run.json", "{}")               # even a folder that looks like clfluid's
    monkeypatch.chdir(work)
    before = snapshot(tmp_path)
    code, err = cli(capsys, "render", runs / "calm", "--out", ".", "--overwrite", "--no-progress")
    assert code == 2 and "refusing to replace the working folder" in err, err
    assert snapshot(tmp_path) == before


def test_interpolate_out_dot_or_an_ancestor_with_overwrite_refuses(capsys, tmp_path, runs, monkeypatch):
    cfg = interp_yaml(tmp_path / "i.yaml", runs / "calm", runs / "windy")
    deep = tmp_path / "a" / "b"
    write(deep / "notes.txt", "keep")
    monkeypatch.chdir(deep)
    before = snapshot(tmp_path)
    for out in (".", "..", tmp_path):
        code, err = cli(capsys, "interpolate", cfg, "--out", out, "--overwrite", "--no-progress")
        assert code == 2 and "refusing to replace the working folder or one of its ancestors" in err, (out, err)
    assert snapshot(tmp_path) == before


def test_overwrite_refuses_the_home_folder(capsys, tmp_path, runs, monkeypatch):
    home = copy_run(runs, "calm", tmp_path / "home")      # a clfluid folder, and the home folder
    monkeypatch.setenv("HOME", str(home))
    before = snapshot(home)
    code, err = cli(capsys, "render", runs / "windy", "--out", home, "--overwrite", "--no-progress")
    assert code == 2 and "refusing to replace the home folder" in err, err
    assert snapshot(home) == before


def test_interpolate_into_its_own_input_is_refused_and_the_input_kept(capsys, tmp_path, runs):
    calm = copy_run(runs, "calm", tmp_path / "calm")
    cfg = interp_yaml(tmp_path / "i.yaml", calm, runs / "windy")
    before = snapshot(calm)
    for out in (calm, calm / "frames", calm / "sub", tmp_path):
        code, err = cli(capsys, "interpolate", cfg, "--out", out, "--overwrite", "--no-progress")
        assert code == 2 and "must lie outside" in err, (out, err)
    assert snapshot(calm) == before and cfg.is_file()


def test_interpolate_refuses_an_output_that_holds_its_config(capsys, tmp_path, runs):
    old = copy_run(runs, "windy", tmp_path / "old")            # a clfluid folder holding the config
    cfg = interp_yaml(old / "i.yaml", runs / "calm", runs / "windy")
    before = snapshot(old)
    code, err = cli(capsys, "interpolate", cfg, "--out", old, "--overwrite", "--no-progress")
    assert code == 2 and "must lie outside the config file" in err, err
    assert snapshot(old) == before


def test_render_into_its_run_folder_is_refused(capsys, tmp_path, runs):
    run = copy_run(runs, "calm", tmp_path / "run")
    before = snapshot(run)
    code, err = cli(capsys, "render", run, "--out", run / "images", "--overwrite", "--no-progress")
    assert code == 2 and "must lie outside the run folder" in err, err
    assert snapshot(run) == before


@pytest.mark.parametrize("command", ["simulate", "interpolate", "render"])
def test_overwrite_removes_only_a_folder_clfluid_wrote(capsys, tmp_path, runs, sim_yaml, command):
    mine = write(tmp_path / "mine" / "thesis.tex", "years of work")
    write(tmp_path / "mine" / "frames" / "density_0000.exr", b"not a frame")
    args = {"simulate": ["simulate", sim_yaml],
            "interpolate": ["interpolate", interp_yaml(tmp_path / "i.yaml", runs / "calm", runs / "windy")],
            "render": ["render", runs / "calm", "--set", "image.width=16", "--set", "image.height=16"]}[command]
    before = snapshot(tmp_path / "mine")
    code, err = cli(capsys, *args, "--out", mine.parent, "--overwrite", "--no-progress")
    assert code == 2 and "replaces only a folder clfluid wrote" in err and "thesis.tex" in err, err
    assert snapshot(tmp_path / "mine") == before


@pytest.mark.parametrize("foreign", ["run_json", "checkpoint_npz"])
def test_overwrite_is_not_fooled_by_another_tools_files_of_the_same_name(capsys, tmp_path, runs, foreign):
    other = tmp_path / "ml_project"
    if foreign == "run_json":
        write(other / "run.json", '{"kind": "simulation", "epochs": 90}')
    else:
        other.mkdir()
        np.savez(other / "checkpoint.npz", weights=np.zeros(4), step=np.int64(3))
    write(other / "model.py", "print('years of work')")
    before = snapshot(other)
    code, err = cli(capsys, "render", runs / "calm", "--out", other, "--overwrite", "--no-progress")
    assert code == 2 and "replaces only a folder clfluid wrote" in err, err
    assert snapshot(other) == before


def test_overwrite_replaces_a_folder_clfluid_wrote(capsys, tmp_path, runs):
    """The positive control of the refusals above: a clfluid output is replaced."""
    cfg = interp_yaml(tmp_path / "i.yaml", runs / "calm", runs / "windy")
    out = copy_run(runs, "calm", tmp_path / "out")
    code, err = cli(capsys, "interpolate", cfg, "--out", out, "--overwrite", "--no-progress")
    assert code == 0, err
    assert json.loads((out / "run.json").read_text())["kind"] == "interpolation"
    assert not no_leftovers(out)


@pytest.mark.parametrize("command", ["simulate", "interpolate", "run"])
@pytest.mark.parametrize("where", ["is_a_file", "under_a_file"])
def test_out_that_is_a_file_or_lies_under_one(capsys, tmp_path, runs, sim_yaml, command, where):
    blocker = write(tmp_path / "blocker", "a file")
    out = blocker if where == "is_a_file" else blocker / "sub"
    args = {"simulate": ["simulate", sim_yaml],
            "interpolate": ["interpolate", interp_yaml(tmp_path / "i.yaml", runs / "calm", runs / "windy")],
            "run": ["run", write(tmp_path / "exp.yaml", f"name: e\nstages: {{s: {{kind: simulate, config: {sim_yaml}}}}}\n")]}[command]
    before = snapshot(tmp_path)
    code, err = cli(capsys, *args, "--out", out, "--no-progress")
    assert code == 2, err
    assert ("exists and is a file, not a folder" if where == "is_a_file" else f"{blocker} is a file, not a folder") in err, err
    assert snapshot(tmp_path) == before


def test_a_dangling_symlink_as_out_is_refused(capsys, tmp_path, sim_yaml):
    link = tmp_path / "link"
    link.symlink_to(tmp_path / "nowhere")
    code, err = cli(capsys, "simulate", sim_yaml, "--out", link, "--no-progress")
    assert code == 2 and "symbolic link" in err and "does not exist" in err, err
    assert not (tmp_path / "nowhere").exists()


@pytest.mark.parametrize("command", ["interpolate", "render"])
def test_a_symlinked_out_with_overwrite_replaces_the_target_and_leaves_nothing(capsys, tmp_path, runs, command):
    target = copy_run(runs, "windy", tmp_path / "target")
    link = tmp_path / "link"
    link.symlink_to(target)
    args = {"interpolate": ["interpolate", interp_yaml(tmp_path / "i.yaml", runs / "calm", runs / "windy")],
            "render": ["render", runs / "calm", "--set", "image.width=16", "--set", "image.height=16"]}[command]
    code, err = cli(capsys, *args, "--out", link, "--overwrite", "--no-progress")
    assert code == 0, err
    assert link.is_symlink() and link.resolve() == target
    record = "run.json" if command == "interpolate" else "render.json"
    assert json.loads((target / record).read_text())["kind"] in ("interpolation", "render")
    assert not no_leftovers(target) and not no_leftovers(link)


def test_leftovers_of_a_killed_staged_run_are_cleaned_or_restored(capsys, tmp_path, runs):
    cfg = interp_yaml(tmp_path / "i.yaml", runs / "calm", runs / "windy")
    out = tmp_path / "out"
    copy_run(runs, "calm", tmp_path / ".out.old")      # killed between its two renames: out missing
    write(tmp_path / ".out.partial" / "junk", "half")
    write(tmp_path / ".out.lock", '{"pid": 999999}')   # no process holds it
    code, err = cli(capsys, "interpolate", cfg, "--out", out, "--overwrite", "--no-progress")
    assert code == 0, err
    assert json.loads((out / "run.json").read_text())["kind"] == "interpolation"
    assert not no_leftovers(out)


def _read_only(folder: Path):
    """Make ``folder`` unwritable: chmod for a user, a read-only tmpfs for root."""
    if os.geteuid() != 0:
        folder.chmod(0o555)
        return lambda: folder.chmod(0o755)
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(folder)], capture_output=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.decode().strip()}")
    subprocess.run(["mount", "-o", "remount,ro", str(folder)], check=True)
    return lambda: subprocess.run(["umount", str(folder)], check=True)


def test_a_read_only_output_folder(capsys, tmp_path, sim_yaml):
    ro = tmp_path / "ro"
    ro.mkdir()
    undo = _read_only(ro)
    try:
        code, err = cli(capsys, "simulate", sim_yaml, "--out", ro / "out", "--no-progress")
        assert code == 2, err
        assert str(ro) in err and ("Read-only file system" in err or "Permission denied" in err), err
        assert "Traceback" not in err
        assert list(ro.iterdir()) == []
    finally:
        undo()


# --- locks -------------------------------------------------------------------------------

def test_a_second_writer_is_refused_naming_the_holder(capsys, tmp_path, sim_yaml):
    from clfluid.io.guard import folder_lock

    out = tmp_path / "out"
    out.mkdir()
    with folder_lock(out.resolve()):          # another open file description: as another process
        before = snapshot(tmp_path)
        code, err = cli(capsys, "simulate", sim_yaml, "--out", out, "--no-progress")
        assert code == 2 and "another clfluid command is writing this folder" in err, err
        assert f"process {os.getpid()}" in err
        assert snapshot(tmp_path) == before


def test_a_stale_lock_file_does_not_block(capsys, tmp_path, sim_yaml):
    write(tmp_path / ".out.lock", '{"pid": 999999, "command": "clfluid simulate (killed)"}')
    code, err = cli(capsys, "simulate", sim_yaml, "--out", tmp_path / "out", "--no-progress")
    assert code == 0, err
    assert not (tmp_path / ".out.lock").exists()


def test_two_simulations_into_one_folder_at_once(tmp_path, sim_yaml):
    """The first holds the folder (paused mid-run); the second is refused, naming it; the
    first then completes, its frames and run.json its own."""
    long = write(tmp_path / "long.yaml", SIM.replace("steps: 3", "steps: 30"))
    other = write(tmp_path / "other.yaml", SIM.replace("radius: 0.1", "radius: 0.12"))
    out = tmp_path / "out"
    first = subprocess.Popen([sys.executable, "-m", "clfluid", "simulate", str(long), "--out", str(out), "--no-progress"],
                             cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not (out / "frames" / "density_0000.exr").exists():
            assert first.poll() is None and time.monotonic() < deadline, first.communicate()
            time.sleep(0.02)
        first.send_signal(signal.SIGSTOP)
        second = proc("simulate", other, "--out", out, "--no-progress")
        assert second.returncode == 2, second.stderr
        assert f"process {first.pid}" in second.stderr and "is writing this folder" in second.stderr
        forced = proc("simulate", other, "--out", out, "--overwrite", "--no-progress")
        assert forced.returncode == 2 and f"process {first.pid}" in forced.stderr, forced.stderr
    finally:
        first.send_signal(signal.SIGCONT)
    _, err = first.communicate(timeout=120)
    assert first.returncode == 0, err
    rec = json.loads((out / "run.json").read_text())
    assert rec["status"] == "complete" and rec["config"]["time"]["steps"] == 30
    assert len(list_frames(out)) == 30 and not no_leftovers(out)


def test_clfluid_run_holds_its_output_folder(capsys, tmp_path, sim_yaml):
    from clfluid.io.guard import folder_lock

    exp = write(tmp_path / "exp.yaml", f"name: e\nstages: {{s: {{kind: simulate, config: {sim_yaml}}}}}\n")
    out = tmp_path / "exp_out"
    out.mkdir()
    with folder_lock(out.resolve()):
        code, err = cli(capsys, "run", exp, "--out", out, "--no-progress")
    assert code == 2 and "is writing this folder" in err, err
    assert list(out.iterdir()) == []
    code, err = cli(capsys, "run", exp, "--out", out, "--no-progress")
    assert code == 0, err


@pytest.mark.parametrize("command", ["interpolate", "render"])
def test_an_input_still_being_written_is_refused(capsys, tmp_path, runs, command):
    from clfluid.io.guard import folder_lock

    calm = copy_run(runs, "calm", tmp_path / "calm")
    args = {"interpolate": ["interpolate", interp_yaml(tmp_path / "i.yaml", calm, runs / "windy")],
            "render": ["render", calm]}[command]
    with folder_lock(calm.resolve()):
        code, err = cli(capsys, *args, "--out", tmp_path / "out", "--no-progress")
    assert code == 2 and "is being written by process" in err and str(calm) in err, err
    assert not (tmp_path / "out").exists() and not no_leftovers(tmp_path / "out")


# --- damaged records and inputs ----------------------------------------------------------

@pytest.mark.parametrize("damage, expected", [
    (b"{not json", "not valid JSON"),
    (b"[1, 2]", "expected a JSON object, got list"),
    (b"\xff\xfe\x00garbage", "not a text file"),
], ids=["invalid_json", "json_list", "binary"])
def test_a_damaged_run_json_of_an_input(capsys, tmp_path, runs, damage, expected):
    calm = copy_run(runs, "calm", tmp_path / "calm")
    (calm / "run.json").write_bytes(damage)
    cfg = interp_yaml(tmp_path / "i.yaml", calm, runs / "windy")
    before = snapshot(tmp_path)
    code, err = cli(capsys, "interpolate", cfg, "--out", tmp_path / "out", "--no-progress")
    assert code == 2 and f"{calm / 'run.json'}: {expected}" in err, err
    assert snapshot(tmp_path) == before
    code, err = cli(capsys, "render", calm, "--out", tmp_path / "img", "--no-progress")
    assert code == 2 and expected in err, err
    assert snapshot(tmp_path) == before


def test_a_truncated_input_frame(capsys, tmp_path, runs):
    calm = copy_run(runs, "calm", tmp_path / "calm")
    frame = list_frames(calm)[1]
    frame.write_bytes(frame.read_bytes()[:100])
    cfg = interp_yaml(tmp_path / "i.yaml", calm, runs / "windy")
    before = snapshot(tmp_path)
    code, err = cli(capsys, "interpolate", cfg, "--out", tmp_path / "out", "--no-progress")
    assert code == 2 and str(frame) in err, err
    assert snapshot(tmp_path) == before


def test_a_gap_in_the_input_frames(capsys, tmp_path, runs):
    calm = copy_run(runs, "calm", tmp_path / "calm")
    list_frames(calm)[1].unlink()
    cfg = interp_yaml(tmp_path / "i.yaml", calm, runs / "windy")
    code, err = cli(capsys, "interpolate", cfg, "--out", tmp_path / "out", "--no-progress")
    assert code == 2 and "not numbered" in err, err
    assert not (tmp_path / "out").exists()


def _interrupted_run(rt, tmp_path, text, steps_now):
    from clfluid.config.simulation import load_simulation_config
    from clfluid.sim.runner import run_simulation

    cfg = write(tmp_path / "sim.yaml", text)
    run_simulation(load_simulation_config(cfg), tmp_path / "out", rt, progress=False, max_steps=steps_now)
    return cfg, tmp_path / "out"


@pytest.mark.parametrize("damage, expected", [
    (lambda p: p.write_bytes(p.read_bytes()[:200]), "the checkpoint is damaged"),
    (lambda p: p.write_bytes(b"PK\x03\x04 nonsense"), "the checkpoint is damaged"),
], ids=["truncated", "garbage"])
def test_a_damaged_checkpoint_is_refused_on_resume(capsys, tmp_path, rt, damage, expected):
    cfg, out = _interrupted_run(rt, tmp_path, SIM.replace("steps: 3", "steps: 6"), 2)
    damage(out / "checkpoint.npz")
    before = snapshot(out)
    code, err = cli(capsys, "simulate", cfg, "--out", out, "--resume", "--no-progress")
    assert code == 2 and "checkpoint.npz" in err and expected in err and "--overwrite" in err, err
    assert snapshot(out) == before


def test_overwrite_of_a_folder_whose_record_is_damaged_says_so(capsys, tmp_path, runs, sim_yaml):
    out = copy_run(runs, "calm", tmp_path / "out")
    (out / "run.json").write_text("{truncated")
    before = snapshot(out)
    code, err = cli(capsys, "simulate", sim_yaml, "--out", out, "--overwrite", "--no-progress")
    assert code == 2 and "run.json is damaged" in err, err
    assert snapshot(out) == before


# --- overrides that would be ignored: a key the chosen kind or mode does not read ---------

EXP = REPO / "experiments"
INTERP_DEFAULT = EXP / "interpolations" / "wind_smoke.yaml"       # tube, tracked curves, t ramp, speed none
INTERP_PAPER = EXP / "interpolations" / "wind_smoke_paper.yaml"   # mls, rows
# a tiny wind_quick.yaml: inflow, the wind strength a ramp
SIM_RAMP = SIM + "wind: {mode: inflow, strength: {kind: ramp, start: 0.0, end: 1.0}}\n"
# command, its arguments before the override (SIM: SIM_RAMP's file; RUNS: the runs fixture), the
# override, the key and the kind the message names; before these were refused, each ran and exited 0
IGNORED = {
    "interpolate_help_example": ("interpolate", [INTERP_DEFAULT, "RUNS"], "t.value=0.25", "t.value", "t.kind: ramp"),
    "ramp_end_of_a_constant_t": ("interpolate", [INTERP_DEFAULT, "RUNS"], "t={kind: constant, value: 0.5, end: 1}",
                                 "t.end", "t.kind: constant"),
    "wind_value_of_a_ramp": ("simulate", ["SIM"], "wind.strength.value=0.3", "wind.strength.value",
                             "wind.strength.kind: ramp"),
    "y_range_of_inflow": ("simulate", ["SIM"], "wind.y_range=[0, 0.3]", "wind.y_range", "wind.mode: inflow"),
    "box_size_of_a_sphere": ("simulate", ["SIM"], "sources.0.half_size=[0.1, 0.1, 0.1]",
                             "sources[0].half_size", "sources[0].shape: sphere"),
    "speeds_of_mode_none": ("interpolate", [INTERP_DEFAULT, "RUNS"], "speed.v1=2.0", "speed.v1", "speed.mode: none"),
    "mls_points_of_the_tube": ("interpolate", [INTERP_DEFAULT, "RUNS"], "centre_lines.control_points=64",
                               "centre_lines.control_points", "deformation.method: tube"),
    "tube_falloff_of_mls": ("interpolate", [INTERP_PAPER, "RUNS"], "deformation.falloff=[2, 5]",
                            "deformation.falloff", "deformation.method: mls"),
    "rows_axis_of_tracking": ("interpolate", [INTERP_DEFAULT, "RUNS"], "centre_lines.auto.axis=x",
                              "centre_lines.auto.axis", "centre_lines.auto.method: track"),
    "fov_of_orthographic": ("render", ["RUNS/calm"], "camera.fov=40", "camera.fov", "camera.projection: orthographic"),
    # --list: the plan is checked as for a run, and nothing runs
    "a_kind_target_reaching_a_ramp_stage": ("run", [EXP / "wind_smoke.yaml", "--list"],
                                            "simulate.wind.strength.value=0.3", "wind.strength.value",
                                            "stage 'gradual'"),
    "inputs_of_an_interpolate_stage": ("run", [EXP / "wind_smoke.yaml", "--list"], "interp.inputs.first=elsewhere",
                                       "interp.inputs.first", "takes its inputs from the stages"),
}


@pytest.mark.parametrize("case", sorted(IGNORED))
def test_an_override_the_chosen_kind_would_ignore_exits_2_and_writes_nothing(capsys, tmp_path, runs, case):
    command, args, override, key, kind = IGNORED[case]
    sim = write(tmp_path / "sim.yaml", SIM_RAMP)
    words = {"SIM": [sim], "RUNS": ["--set", f"inputs.first={runs / 'calm'}", "--set", f"inputs.second={runs / 'windy'}"],
             "RUNS/calm": [runs / "calm"]}
    args = [w for a in args for w in words.get(a, [a])]
    before = snapshot(tmp_path, runs)
    code, err = cli(capsys, command, *args, "--out", tmp_path / "out", "--set", override, "--no-progress")
    assert code == 2 and f"key '{key}'" in err and kind in err and "Traceback" not in err, err
    assert snapshot(tmp_path, runs) == before


def test_a_family_over_a_key_its_kind_does_not_read_is_refused(capsys, tmp_path):
    """A family over the wind's value of a config whose wind is a ramp would be one
    simulation run five times."""
    exp = write(tmp_path / "exp.yaml", f"""\
        stages:
          wind:
            kind: simulate
            config: {EXP / "simulations" / "wind_quick.yaml"}
            family: {{over: {{wind.strength.value: [0, 0.3]}}}}
        """)
    code, err = cli(capsys, "run", exp, "--list", "--out", tmp_path / "out")
    assert code == 2 and "key 'stages.wind.family.over.wind.strength.value'" in err, err
    assert "a constant wind strength" in err and not (tmp_path / "out").exists()


def test_the_form_the_message_shows_is_taken(capsys, tmp_path):
    sim = write(tmp_path / "sim.yaml", SIM_RAMP)
    code, err = cli(capsys, "simulate", sim, "--out", tmp_path / "out", "--set", "wind.strength.value=0.3",
                    "--no-progress")
    assert code == 2, err
    shown = shlex.split(err.split("(--set ", 1)[1].strip().rstrip(")"))
    code, err = cli(capsys, "simulate", sim, "--out", tmp_path / "out", "--set", shown[0], "--no-progress")
    assert code == 0, err
    rec = json.loads((tmp_path / "out" / "run.json").read_text())
    assert rec["config"]["wind"]["strength"]["kind"] == "constant" and rec["config"]["wind"]["strength"]["value"] == 0.3


def test_an_interpolation_finds_the_inputs_its_file_names_from_another_folder(capsys, tmp_path, runs, monkeypatch):
    for name in ("calm", "windy"):
        copy_run(runs, name, tmp_path / "inputs" / name)
    cfg = interp_yaml(tmp_path / "configs" / "wind" / "interp.yaml", "../../inputs/calm", "../../inputs/windy")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    code, err = cli(capsys, "interpolate", os.path.relpath(cfg), "--out", "out", "--no-progress")
    assert code == 0, err
    rec = json.loads((elsewhere / "out" / "run.json").read_text())
    assert rec["inputs"]["first"]["dir"] == str((tmp_path / "inputs" / "calm").resolve())
    # on the command line a path is relative to the working folder
    shutil.move(tmp_path / "inputs" / "windy", elsewhere / "windy")
    code, err = cli(capsys, "interpolate", cfg, "--out", "out2", "--no-progress", "--set", "inputs.second=windy")
    assert code == 0, err
    assert json.loads((elsewhere / "out2" / "run.json").read_text())["inputs"]["second"]["dir"] == "windy"


# --- resume --------------------------------------------------------------------------------

RAMP = SIM.replace("steps: 3", "steps: 6") + "wind: {strength: {kind: ramp, start: 0.0, end: 3.0}}\n"


def test_a_ramp_to_the_end_of_the_run_is_recorded_with_its_absolute_end(capsys, tmp_path):
    cfg = write(tmp_path / "ramp.yaml", RAMP)
    code, err = cli(capsys, "simulate", cfg, "--out", tmp_path / "out", "--no-progress")
    assert code == 0, err
    rec = json.loads((tmp_path / "out" / "run.json").read_text())
    assert rec["config"]["wind"]["strength"]["t1"] == pytest.approx(0.05 * 6)


def test_extending_a_ramp_to_the_end_of_the_run_is_refused_then_exact_with_t1(capsys, tmp_path, rt):
    cfg, out = _interrupted_run(rt, tmp_path, RAMP, 3)
    before = snapshot(out)
    code, err = cli(capsys, "simulate", cfg, "--out", out, "--resume", "--set", "time.steps=10", "--no-progress")
    assert code == 2 and "ramps to the end of the run" in err and "--set wind.strength.t1=0.3" in err, err
    assert snapshot(out) == before

    t1 = 0.05 * 6
    code, err = cli(capsys, "simulate", cfg, "--out", out, "--resume", "--set", "time.steps=10",
                    "--set", f"wind.strength.t1={t1!r}", "--no-progress")
    assert code == 0, err
    code, err = cli(capsys, "simulate", cfg, "--out", tmp_path / "whole", "--set", "time.steps=10",
                    "--set", f"wind.strength.t1={t1!r}", "--no-progress")
    assert code == 0, err
    a, b = densities(out), densities(tmp_path / "whole")
    assert len(a) == len(b) == 10
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    # the negative control: the ramp to the end of a 10-step run is a different wind
    code, err = cli(capsys, "simulate", cfg, "--out", tmp_path / "other", "--set", "time.steps=10", "--no-progress")
    assert code == 0, err
    assert not np.array_equal(densities(tmp_path / "other")[-1], a[-1])
    assert json.loads((out / "run.json").read_text())["config"]["wind"]["strength"]["t1"] == t1


def test_resume_with_another_config_names_the_key(capsys, tmp_path, rt):
    cfg, out = _interrupted_run(rt, tmp_path, SIM.replace("steps: 3", "steps: 6"), 2)
    before = snapshot(out)
    code, err = cli(capsys, "simulate", cfg, "--out", out, "--resume", "--set", "fluid.vorticity_epsilon=0.9",
                    "--no-progress")
    assert code == 2 and "different config" in err and "fluid.vorticity_epsilon" in err, err
    assert snapshot(out) == before


def test_resume_of_a_complete_run_or_of_nothing(capsys, tmp_path, sim_yaml):
    code, err = cli(capsys, "simulate", sim_yaml, "--out", tmp_path / "out", "--resume", "--no-progress")
    assert code == 2 and "nothing to resume" in err, err
    assert not (tmp_path / "out").exists()
    assert cli(capsys, "simulate", sim_yaml, "--out", tmp_path / "out", "--no-progress")[0] == 0
    before = snapshot(tmp_path / "out")
    code, err = cli(capsys, "simulate", sim_yaml, "--out", tmp_path / "out", "--resume", "--no-progress")
    assert code == 2 and "a completed run is not resumable" in err, err
    assert snapshot(tmp_path / "out") == before


# --- signals -------------------------------------------------------------------------------

@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGKILL, -9)], ids=["SIGTERM", "SIGKILL"])
def test_a_signal_then_resume_gives_the_frames_of_an_uninterrupted_run(tmp_path, sig, code):
    cfg = write(tmp_path / "long.yaml", SIM.replace("steps: 3", "steps: 40") + "output: {checkpoint_every: 5}\n")
    whole = proc("simulate", cfg, "--out", tmp_path / "whole", "--no-progress")
    assert whole.returncode == 0, whole.stderr
    out = tmp_path / "cut"
    p = subprocess.Popen([sys.executable, "-m", "clfluid", "simulate", str(cfg), "--out", str(out), "--no-progress"],
                         cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not (out / "checkpoint.npz").exists():
        assert p.poll() is None and time.monotonic() < deadline, "the run ended before it could be interrupted"
        time.sleep(0.02)
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    if p.returncode == 0:
        pytest.skip("the run finished before the signal arrived")
    assert p.returncode == code, err
    assert "Traceback" not in err
    if sig == signal.SIGTERM:
        assert "SIGTERM" in err and "--resume" in err
    for f in list_frames(out):
        read_frame(f)
    res = proc("simulate", cfg, "--out", out, "--resume", "--no-progress")
    assert res.returncode == 0, res.stderr
    a, b = densities(tmp_path / "whole"), densities(out)
    assert len(a) == len(b) == 40
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert not no_leftovers(out)


def test_sigterm_during_a_render_leaves_the_old_output_and_no_staging_folder(tmp_path, runs):
    old = tmp_path / "out"
    write(old / "render.json", '{"kind": "render", "provenance": {"clfluid": "0"}}')   # a previous render, to be kept
    before = snapshot(old)
    p = subprocess.Popen([sys.executable, "-m", "clfluid", "render", str(runs / "calm"), "--out", str(old), "--overwrite",
                          "--set", "image.width=384", "--set", "image.height=384", "--no-progress"],
                         cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not (tmp_path / ".out.partial").exists():
        assert p.poll() is None and time.monotonic() < deadline, "the render ended before it could be stopped"
        time.sleep(0.005)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=120)
    if p.returncode == 0:
        pytest.skip("the render finished before the signal arrived")
    assert p.returncode == 143, err
    assert "terminated (SIGTERM)" in err and "Traceback" not in err, err
    assert snapshot(old) == before and not no_leftovers(old)


# --- a full disk -----------------------------------------------------------------------------

def _tmpfs(folder: Path, size: str):
    """A tmpfs of ``size`` mounted at ``folder`` for the test (a real file system that
    fills up); unmounted lazily after it, as a failed run may still hold a file."""
    if os.geteuid() != 0:
        pytest.skip("a small tmpfs needs root")
    folder.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)], capture_output=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.decode().strip()}")
    yield folder
    subprocess.run(["umount", "--lazy", str(folder)], check=True)


@pytest.fixture
def small_disk(tmp_path):
    yield from _tmpfs(tmp_path / "disk", "160k")


def test_a_full_disk_keeps_the_frames_and_the_checkpoint_resumes(capsys, tmp_path, small_disk):
    # a box of smoke filling the grid: frames that compress badly, so the 160 KiB disk fills mid-run
    cfg = write(tmp_path / "sim.yaml", """\
        grid: {resolution: [8, 8, 8], cell_size: 0.05}
        time: {dt: 0.05, steps: 60}
        sources: [{shape: box, centre: [0.2, 0.1, 0.2], half_size: [0.2, 0.1, 0.2]}]
        output: {checkpoint_every: 4}
        """)
    out = small_disk / "out"
    code, err = cli(capsys, "simulate", cfg, "--out", out, "--no-progress")
    assert code == 2, err
    assert "disk full" in err and "complete frame(s) kept" in err, err
    kept = list_frames(out)
    assert kept and len(kept) < 60
    for f in kept:
        read_frame(f)
    assert not [p for p in (out / "frames").iterdir() if not p.name.startswith("density_")]
    subprocess.run(["mount", "-o", "remount,size=64m", str(small_disk)], check=True)
    named = re.search(r"free some space and continue with `(clfluid [^`]*)`", err)   # the command the message names
    assert named and "--resume" in named.group(1), err
    code, err = cli(capsys, *shlex.split(named.group(1))[1:])
    assert code == 0, err
    code, err = cli(capsys, "simulate", cfg, "--out", tmp_path / "whole", "--no-progress")
    assert code == 0, err
    a, b = densities(tmp_path / "whole"), densities(out)
    assert len(a) == len(b) == 60
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)


@pytest.fixture
def three_mb_disk(tmp_path):
    yield from _tmpfs(tmp_path / "disk3", "3m")


def test_a_frame_cut_short_by_a_full_disk_is_not_kept_under_its_name(capsys, tmp_path, three_mb_disk):
    """The OpenEXR writer can return normally from a write the full disk cut short: the
    file must then not be renamed to a frame's name (clfluid/io/exr.py checks it against
    its chunk table). The plume of wind_quick.yaml at (48, 48, 24) fills a 3 MB disk in
    the middle of a frame; every frame kept must read, and the count the message gives
    is the number of frames on disk."""
    code, err = cli(capsys, "simulate", str(REPO / "experiments/simulations/wind_quick.yaml"),
                    "--out", three_mb_disk / "run", "--no-progress",
                    "--set", "grid={resolution: [48, 48, 24], cell_size: 0.04}",
                    "--set", "time={dt: 0.04, steps: 60}", "--set", "probe={cell: [15, 20, 12]}")
    assert code == 2, err
    kept = list_frames(three_mb_disk / "run")
    assert re.search(rf"disk full: .*; {len(kept)} complete frame\(s\) kept", err), err
    assert 0 < len(kept) < 61
    for f in kept:
        read_frame(f)
    assert not [p for p in (three_mb_disk / "run" / "frames").iterdir() if not p.name.startswith("density_")]


@pytest.mark.parametrize("command", ["interpolate", "render"])
def test_a_full_disk_during_a_staged_command_leaves_the_old_output(capsys, tmp_path, runs, small_disk, command):
    old = copy_run(runs, "calm", small_disk / "out")      # fills most of the disk: no room for another copy
    args = {"interpolate": ["interpolate", interp_yaml(tmp_path / "i.yaml", runs / "calm", runs / "windy")],
            "render": ["render", runs / "windy", "--set", "image.width=64", "--set", "image.height=64"]}[command]
    filler = small_disk / "filler"
    free = shutil.disk_usage(small_disk).free
    filler.write_bytes(b"\0" * max(free - 8192, 0))
    before = snapshot(old)
    code, err = cli(capsys, *args, "--out", old, "--overwrite", "--no-progress")
    assert code == 2, err
    assert f"disk full while writing {old}" in err and "is as it was before" in err, err
    assert snapshot(old) == before
    assert not no_leftovers(old)


# --- one error base --------------------------------------------------------------------------

def test_every_error_class_derives_from_the_one_base_with_its_exit_code():
    import ast

    from clfluid.errors import ClfluidError, exit_code_of

    found = []
    for path in (REPO / "clfluid").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef) and node.name.endswith("Error"):
                found.append((path, node.name))
    assert len(found) >= 13
    import importlib

    for path, name in found:
        mod = ".".join(path.relative_to(REPO).with_suffix("").parts)
        cls = getattr(importlib.import_module(mod), name)
        assert issubclass(cls, ClfluidError), f"{mod}.{name} does not derive from ClfluidError"
    from clfluid.errors import Interrupted
    from clfluid.sim.simulation import NonFiniteFieldError

    assert exit_code_of(NonFiniteFieldError("x")) == 1
    assert exit_code_of(Interrupted("x", signum=signal.SIGTERM)) == 143
    assert exit_code_of(Interrupted("x")) == 130
    assert exit_code_of(PermissionError(13, "Permission denied", "/x")) == 2
