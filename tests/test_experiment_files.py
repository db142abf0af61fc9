"""Every experiments/*.yaml runs end to end (on a tiny grid) and every figure it names is drawn."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from clfluid.experiment.plan import load_plan

REPO = Path(__file__).resolve().parents[1]
EXPERIMENTS = sorted((REPO / "experiments").glob("*.yaml"))
# cell sizes that keep each experiment's physical box on a (24, 24, 12) grid
TINY_CELL = {"wind_smoke": 0.04, "locomotive": 0.08}


def tiny(name):
    return ["--set", "simulate.grid.resolution=[24, 24, 12]", "--set", f"simulate.grid.cell_size={TINY_CELL[name]}",
            "--set", "simulate.time.dt=0.08", "--set", "simulate.time.steps=8",
            "--set", "render.image.width=40", "--set", "render.image.height=32"]


def test_the_paper_experiments_are_here():
    assert {p.stem for p in EXPERIMENTS} >= {"wind_smoke", "locomotive"}
    assert set(TINY_CELL) == {p.stem for p in EXPERIMENTS}


@pytest.mark.parametrize("path", EXPERIMENTS, ids=[p.stem for p in EXPERIMENTS])
def test_experiment_plans_at_paper_and_quick_size(path):
    full = load_plan(path)
    quick = load_plan(path, quick=True)
    sims = [s for s in full.stages.values() if s.kind == "simulate"]
    assert len(sims) >= 3 and any(s.kind == "interpolate" for s in full.stages.values())
    expected = {"wind_smoke": (100, 100, 50), "locomotive": (200, 200, 100)}[path.stem]
    for s in sims:
        assert s.config.grid.resolution == expected
        q = quick.stages[s.name].config
        assert q.grid.resolution != expected
        # quick keeps the physical box: the sources stay where they are
        assert q.grid.resolution[0] * q.grid.cell_size == pytest.approx(expected[0] * s.config.grid.cell_size, rel=0.01)
    assert str(quick.out).endswith("-quick")
    figures = {s.spec.figure for s in full.stages.values() if s.kind == "figure"}
    assert {"overview", "strip"} <= figures
    assert any(s.kind == "report" for s in full.stages.values())


@pytest.mark.parametrize("path", EXPERIMENTS, ids=[p.stem for p in EXPERIMENTS])
def test_experiment_runs_end_to_end_on_a_tiny_grid(tmp_path, path):
    out = tmp_path / path.stem
    cmd = [sys.executable, "-m", "clfluid", "run", str(path), "--quick", "--out", str(out), "--no-progress",
           *tiny(path.stem)]
    res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, f"{' '.join(cmd)}\nstdout:\n{res.stdout[-4000:]}\nstderr:\n{res.stderr[-4000:]}"
    rec = json.loads((out / "experiment.json").read_text())
    assert all(r["status"] == "complete" for r in rec["runs"].values()), rec["runs"]
    for name, st in rec["stages"].items():
        folder = out / st["folder"]
        if st["kind"] in ("simulate", "interpolate"):
            run = json.loads((folder / "run.json").read_text())
            assert run["status"] == "complete" and run["frames"]["count"] >= 1
        elif st["kind"] == "render":
            assert list((folder / "images").glob("frame_*.png")) and list((folder / "images").glob("frame_*.exr"))
        elif st["kind"] == "figure":
            assert (folder / f"{st['figure']}.png").stat().st_size > 1000, name
        else:
            assert "| deformation + interpolation |" in (folder / "timing.md").read_text()

    # the figures come back from the saved outputs alone
    figs = subprocess.run([sys.executable, "-m", "clfluid", "figures", str(out), "--to", str(tmp_path / "copies")],
                          cwd=REPO, capture_output=True, text=True, timeout=300)
    assert figs.returncode == 0, figs.stderr
    drawn = {p.name for p in (tmp_path / "copies").iterdir()}
    wanted = {f"{rec['name']}-quick_{n}.png" for n, s in rec["stages"].items() if s["kind"] in ("figure", "report")}
    assert drawn == wanted
