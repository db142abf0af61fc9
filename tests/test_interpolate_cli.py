"""`clfluid interpolate` end to end on two small simulated plumes, and its input checks."""

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from clfluid.deform.centre_line import extract
from clfluid.io.frames import list_frames, read_frame, write_frame

REPO = Path(__file__).resolve().parents[1]

SIM = """
name: {name}
grid: {{resolution: [24, 24, 8], cell_size: 0.04}}
time: {{dt: 0.04, steps: 24}}
boundaries: {{xlo: wall, xhi: open, ylo: wall, yhi: open, zlo: wall, zhi: wall}}
fluid: {{buoyancy_beta: 2.0, vorticity_epsilon: 0.1}}
wind: {{mode: inflow, strength: {{kind: constant, value: {wind}}}}}
sources: [{{shape: sphere, centre: [0.3, 0.12, 0.16], radius: 0.08, density_rate: 4.0, temperature: 1.0}}]
pressure: {{tolerance: 1.0e-4}}
probe: {{cell: [8, 8, 4]}}
"""


def clfluid(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "clfluid", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope="module")
def two_plumes(tmp_path_factory):
    root = tmp_path_factory.mktemp("plumes")
    for name, wind in (("calm", 0.0), ("windy", 0.6)):
        cfg = root / f"{name}.yaml"
        cfg.write_text(textwrap.dedent(SIM.format(name=name, wind=wind)))
        res = clfluid("simulate", str(cfg), "--out", str(root / name), "--no-progress")
        assert res.returncode == 0, res.stderr
    return root


def interp_config(root, **extra):
    lines = {"name": "test", "inputs": f"{{first: {root / 'calm'}, second: {root / 'windy'}}}",
             "centre_lines": "{first: auto, second: auto}",
             "t": "{kind: constant, value: 0.5}", "speed": "{mode: none}", **extra}
    data = "".join(f"{key}: {value}\n" for key, value in lines.items())
    path = root / "interp.yaml"
    path.write_text(data)
    return path


def mean_x(line, y_lo, y_hi):
    sel = (line[:, 1] >= y_lo) & (line[:, 1] <= y_hi)
    return float(line[sel, 0].mean())


#: the default (tracked curves, tube deformation) and the paper's setting (rows, rigid MLS)
SETTINGS = {"tube": {}, "mls": {"deformation": "{method: mls}",
                                "centre_lines": "{first: auto, second: auto, control_points: 16, "
                                                "auto: {method: rows, threshold: 0.02}}"}}


@pytest.mark.parametrize("method", ["tube", "mls"])
def test_interpolated_plume_lies_between_its_inputs(two_plumes, tmp_path, method):
    root = two_plumes
    res = clfluid("interpolate", str(interp_config(root, **SETTINGS[method])), "--out", str(tmp_path / "mid"),
                  "--no-progress")
    assert res.returncode == 0, res.stderr
    rec = json.loads((tmp_path / "mid" / "run.json").read_text())
    assert rec["frames"]["count"] == 24 and rec["t"] == [0.5] * 24
    folds = rec["diagnostics"]["fold_fraction"]
    assert len(folds) == 24 and all(0.0 <= f <= 1.0 for f in folds)     # recorded for both deformations
    if method == "mls":
        assert len(rec["centre_lines"]["intermediate"][0]) == 16
    else:
        assert len(rec["centre_lines"]["intermediate"][0]) >= 3
        assert rec["diagnostics"]["max_fold_fraction"] == 0.0
    last = [read_frame(list_frames(root / name)[-1]).density for name in ("calm", "windy")]
    mid = read_frame(list_frames(tmp_path / "mid")[-1]).density
    lines = [extract(d) for d in last + [mid]]
    y_lo = max(l[:, 1].min() for l in lines) + 2
    y_hi = min(l[:, 1].max() for l in lines) - 2
    x_calm, x_windy, x_mid = (mean_x(l, y_lo, y_hi) for l in lines)
    assert x_windy > x_calm + 1.0, "the wind did not bend the second plume"
    assert x_calm + 0.25 * (x_windy - x_calm) < x_mid < x_windy - 0.25 * (x_windy - x_calm)


def test_t_zero_reproduces_the_first_input(two_plumes, tmp_path):
    root = two_plumes
    res = clfluid("interpolate", str(interp_config(root)), "--out", str(tmp_path / "t0"), "--no-progress",
                  "--set", "t.value=0.0", "--set", "frames=3")
    assert res.returncode == 0, res.stderr
    for k in range(3):
        got = read_frame(list_frames(tmp_path / "t0")[k]).density
        want = read_frame(list_frames(root / "calm")[k]).density
        assert np.abs(got - want).max() <= 1e-4 * max(want.max(), 1e-6)


def test_paper_speed_matching_plays_the_first_input_at_v2_over_v1(two_plumes, tmp_path):
    root = two_plumes
    res = clfluid("interpolate", str(interp_config(root)), "--out", str(tmp_path / "sp"), "--no-progress",
                  "--set", "speed={mode: paper, v1: 2.0, v2: 1.0}")
    assert res.returncode == 0, res.stderr
    rec = json.loads((tmp_path / "sp" / "run.json").read_text())
    idx = rec["source_index"]
    assert idx["first"][:4] == [0.0, 0.5, 1.0, 1.5] and idx["second"][:4] == [0.0, 1.0, 2.0, 3.0]
    assert rec["frames"]["count"] == 24


def test_bad_inputs_are_refused_before_anything_is_written(two_plumes, tmp_path):
    root = two_plumes
    cfg = interp_config(root)
    out = tmp_path / "never"
    cases = [
        (["--set", f"inputs.second={tmp_path / 'nowhere'}"], "not a run folder"),
        (["--set", "centre_lines.first=[[1, 1], [30, 5]]"], "leaves the view plane"),
        (["--set", "centre_lines.first=[[3, 3]]"], "at least 2 points"),
        (["--set", "deformation.method=mls", "--set", "centre_lines.control_points=1"], "centre_lines.control_points"),
        (["--set", "t.value=1.5"], "t.value"),
    ]
    for args, message in cases:
        res = clfluid("interpolate", str(cfg), "--out", str(out), "--no-progress", *args)
        assert res.returncode == 2, (args, res.stderr)
        assert message in res.stderr and "Traceback" not in res.stderr, (args, res.stderr)
        assert not out.exists()


def test_an_error_after_the_compiling_line_starts_a_line_of_its_own(tmp_path):
    res = clfluid("interpolate", str(REPO / "experiments" / "interpolations" / "wind_quick.yaml"),
                  "--out", str(tmp_path / "never"), "--set", f"inputs.first={tmp_path / 'missing'}")   # with progress
    assert res.returncode == 2, res.stderr
    lines = res.stderr.splitlines()
    assert any("compiling OpenCL kernels" in line for line in lines), res.stderr
    errors = [line for line in lines if "error:" in line]
    assert errors and all(line.startswith("clfluid: error:") for line in errors), res.stderr
    assert "missing is not a run folder" in errors[0] and not (tmp_path / "never").exists()


def test_grids_that_differ_and_broken_frames_are_refused(two_plumes, tmp_path):
    import shutil

    root = two_plumes
    other = tmp_path / "other"
    shutil.copytree(root / "windy", other)
    for p in list_frames(other):
        write_frame(p, np.zeros((8, 24, 20), np.float32), voxel_size=0.04, frame=0, time=0)
    res = clfluid("interpolate", str(interp_config(root)), "--out", str(tmp_path / "o"), "--no-progress",
                  "--set", f"inputs.second={other}")
    assert res.returncode == 2 and "grids differ" in res.stderr, res.stderr
    broken = tmp_path / "broken"
    shutil.copytree(root / "windy", broken)
    frames = list_frames(broken)
    d = read_frame(frames[5]).density
    d[1, 2, 3] = np.nan
    write_frame(frames[5], d, voxel_size=0.04, frame=5, time=0)
    res = clfluid("interpolate", str(interp_config(root)), "--out", str(tmp_path / "o2"), "--no-progress",
                  "--set", f"inputs.second={broken}", "--set", "centre_lines.second=[[8, 1], [12, 20]]")
    assert res.returncode == 2 and "density_0005.exr" in res.stderr and "NaN" in res.stderr, res.stderr
    assert not (tmp_path / "o2").exists() and not (tmp_path / ".o2.partial").exists()


def test_a_truncated_input_frame_is_refused_and_leaves_no_output(two_plumes, tmp_path):
    import shutil

    root = two_plumes
    cut = tmp_path / "cut"
    shutil.copytree(root / "windy", cut)
    frame = list_frames(cut)[7]
    frame.write_bytes(frame.read_bytes()[:300])
    res = clfluid("interpolate", str(interp_config(root)), "--out", str(tmp_path / "o"), "--no-progress",
                  "--set", f"inputs.second={cut}", "--set", "centre_lines.second=[[8, 1], [12, 20]]")
    assert res.returncode == 2 and "density_0007.exr" in res.stderr and "Traceback" not in res.stderr, res.stderr
    assert not (tmp_path / "o").exists()
