"""The CLI as a user meets it: help, bad configs refused with exit 2 and nothing written."""

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

GOOD = """
name: cli
grid: {resolution: [12, 12, 6], cell_size: 0.05}
time: {dt: 0.05, steps: 2}
sources: [{shape: sphere, centre: [0.3, 0.1, 0.15], radius: 0.08}]
"""


def clfluid(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "clfluid", *args], cwd=REPO, capture_output=True,
                          text=True, timeout=timeout)


def test_help_explains_the_commands():
    out = clfluid("--help")
    assert out.returncode == 0
    assert "simulate" in out.stdout and "CLFLUID_DEVICE" in out.stdout
    sim = clfluid("simulate", "--help")
    assert sim.returncode == 0 and "--resume" in sim.stdout and "run.json" in sim.stdout


def test_interpolate_help_names_the_default_interpolation():
    import re

    import yaml

    from clfluid.config.interpolation import InterpolationConfig

    out = clfluid("interpolate", "--help")
    text = " ".join(out.stdout.split())
    default = re.search(r"The default \(([^)]*)\)", text)
    assert out.returncode == 0 and default, text
    stated = dict(item.split(": ") for item in default.group(1).split(", "))
    assert {"centre_lines.auto.method", "deformation.method", "speed.mode"} <= set(stated), stated
    for key, value in stated.items():
        schema = InterpolationConfig()
        for part in key.split("."):
            schema = getattr(schema, part)
        assert schema == value, f"help says {key}: {value}, the config's default is {schema}"
        for path in sorted((REPO / "experiments" / "interpolations").glob("*.yaml")):
            if path.stem.endswith("_paper"):
                continue
            node = yaml.safe_load(path.read_text())
            for part in key.split("."):
                node = (node or {}).get(part, value) if isinstance(node, dict) else node
            assert node == value, f"{path.name}: {key} is {node}, the help's default says {value}"
    assert "speed-matched" not in text.split("The paper's method")[0]


def test_version_and_each_benchmark_has_its_own_options():
    from importlib.metadata import version

    out = clfluid("--version")
    assert out.returncode == 0 and out.stdout.strip() == f"clfluid {version('clfluid')}"
    sim, deform, render = (clfluid("bench", what, "--help") for what in ("sim", "deform", "render"))
    assert all(r.returncode == 0 for r in (sim, deform, render))
    assert "--steps" in sim.stdout and "--points" not in sim.stdout and "--image" not in sim.stdout
    assert "--points" in deform.stdout and "--steps" not in deform.stdout
    assert "--image" in render.stdout and "--points" not in render.stdout
    bad = clfluid("bench", "sim", "--points", "8")
    assert bad.returncode == 2 and "unrecognized arguments: --points" in bad.stderr


@pytest.mark.parametrize("args", [("--help",), ("bench", "deform", "--help"), ("run", "--help"),
                                  ("run", "experiments/wind_smoke.yaml", "--list")])
def test_help_and_run_list_load_neither_pyopencl_nor_matplotlib_nor_scipy(args):
    # what the CLI's modules import at their tops: these cost 0.05-1 s of import each
    res = subprocess.run([sys.executable, "-X", "importtime", "-m", "clfluid", *args], cwd=REPO,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    loaded = {line.rsplit("|", 1)[-1].strip() for line in res.stderr.splitlines() if line.startswith("import time:")}
    assert "clfluid.cli.main" in loaded
    heavy = sorted(m for m in loaded if m.split(".")[0] in ("pyopencl", "matplotlib", "scipy"))
    assert not heavy, heavy


def test_every_page_the_help_points_at_exists():
    import re

    pages = set()
    for cmd in ([], ["run"], ["simulate"], ["interpolate"], ["render"], ["bench"]):
        out = clfluid(*cmd, "--help")
        assert out.returncode == 0, out.stderr
        pages |= set(re.findall(r"docs/[\w.-]+\.md", out.stdout.replace("\n", " ")))
        assert "README '" not in out.stdout          # no section names that can go stale
    assert pages and all((REPO / p).is_file() for p in pages), sorted(pages)


@pytest.mark.parametrize("name, text, expected", [
    ("unknown key", GOOD + "colour: blue\n", "key 'colour': unknown key"),
    ("wrong type", GOOD.replace("dt: 0.05", "dt: soon"), "key 'time.dt': expected a number"),
    ("negative resolution", GOOD.replace("[12, 12, 6]", "[12, -12, 6]"), "key 'grid.resolution[1]'"),
    ("probe outside", GOOD + "probe: {cell: [3, 40, 2]}\n", "key 'probe.cell[1]'"),
])
def test_bad_config_exits_2_with_a_message_and_writes_nothing(tmp_path, name, text, expected):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(textwrap.dedent(text))
    out_dir = tmp_path / "out"
    res = clfluid("simulate", str(cfg), "--out", str(out_dir), "--no-progress")
    assert res.returncode == 2, res.stderr
    assert str(cfg) in res.stderr and expected in res.stderr
    assert "Traceback" not in res.stderr
    assert not out_dir.exists()


def test_missing_config_file(tmp_path):
    res = clfluid("simulate", str(tmp_path / "absent.yaml"), "--out", str(tmp_path / "o"))
    assert res.returncode == 2 and "absent.yaml: file not found" in res.stderr
    assert "Traceback" not in res.stderr


def test_bad_override_and_occupied_out_dir(tmp_path):
    cfg = tmp_path / "good.yaml"
    cfg.write_text(GOOD)
    res = clfluid("simulate", str(cfg), "--out", str(tmp_path / "o"), "--set", "time.steps=zero")
    assert res.returncode == 2 and "time.steps" in res.stderr
    occupied = tmp_path / "occupied"
    occupied.mkdir()
    (occupied / "something").write_text("x")
    res = clfluid("simulate", str(cfg), "--out", str(occupied), "--no-progress")
    assert res.returncode == 2 and "--overwrite" in res.stderr


def test_unknown_device_is_a_clear_error(tmp_path):
    cfg = tmp_path / "good.yaml"
    cfg.write_text(GOOD)
    res = clfluid("simulate", str(cfg), "--out", str(tmp_path / "o"), "--device", "no-such-gpu")
    assert res.returncode == 2 and "matches nothing" in res.stderr and "found:" in res.stderr
    assert not (tmp_path / "o").exists()


def test_simulate_writes_frames_and_run_json(tmp_path):
    import json

    cfg = tmp_path / "good.yaml"
    cfg.write_text(GOOD)
    res = clfluid("simulate", str(cfg), "--out", str(tmp_path / "o"), "--no-progress", "--set", "time.steps=3")
    assert res.returncode == 0, res.stderr
    rec = json.loads((tmp_path / "o" / "run.json").read_text())
    assert rec["status"] == "complete" and rec["steps_done"] == 3
    assert rec["config"]["time"]["steps"] == 3
    assert len(rec["solver"]["iterations"]) == 3 and len(rec["probe"]["speed_m_s"]) == 3
    divs = rec["solver"]["max_divergence_cells_per_step"]
    assert len(divs) == 3 and all(0.0 <= d < 1e-2 for d in divs)
    assert rec["probe"]["mean_speed_m_s"] == pytest.approx(sum(rec["probe"]["speed_m_s"]) / 3)
    assert set(rec["timings"]["stages_s"]) >= {"advection", "forces", "projection"}
    assert rec["provenance"]["device"]["platform"]
    assert sorted(p.name for p in (tmp_path / "o" / "frames").iterdir()) == [f"density_000{i}.exr" for i in range(3)]


def test_ctrl_c_leaves_complete_frames_and_resume_matches_an_uninterrupted_run(tmp_path):
    import signal
    import time

    import numpy as np

    from clfluid.io.frames import list_frames, read_frame

    cfg = tmp_path / "long.yaml"
    cfg.write_text(GOOD.replace("steps: 2", "steps: 40") + "output: {checkpoint_every: 5}\n")
    whole = clfluid("simulate", str(cfg), "--out", str(tmp_path / "whole"), "--no-progress")
    assert whole.returncode == 0, whole.stderr

    out = tmp_path / "cut"
    proc = subprocess.Popen([sys.executable, "-m", "clfluid", "simulate", str(cfg), "--out", str(out), "--no-progress"],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not (out / "frames" / "density_0003.exr").exists():
        assert proc.poll() is None and time.monotonic() < deadline, "the run ended before it could be interrupted"
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    frames = list_frames(out)
    if proc.returncode == 0:
        pytest.skip("the run finished before the interrupt arrived")
    assert proc.returncode == 130, err
    assert "--resume" in err and "Traceback" not in err
    assert 4 <= len(frames) < 40
    for f in frames:                      # every frame on disk is complete and readable
        read_frame(f)
    assert not [p for p in (out / "frames").iterdir() if not p.name.startswith("density_")]

    res = clfluid("simulate", str(cfg), "--out", str(out), "--resume", "--no-progress")
    assert res.returncode == 0, res.stderr
    a, b = list_frames(tmp_path / "whole"), list_frames(out)
    assert len(a) == len(b) == 40
    for fa, fb in zip(a, b):
        np.testing.assert_array_equal(read_frame(fa).density, read_frame(fb).density)


@pytest.mark.parametrize("value", ["0", "-3", "soon", "inf"])
def test_a_connect_timeout_that_is_no_positive_number_is_refused(tmp_path, value):
    res = clfluid("run", "experiments/wind_smoke.yaml", "--out", str(tmp_path / "o"), "--scheduler",
                  "tcp://127.0.0.1:1", "--connect-timeout", value)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert f"--connect-timeout: expected a positive number of seconds, got '{value}'" in res.stderr
    assert not (tmp_path / "o").exists()
