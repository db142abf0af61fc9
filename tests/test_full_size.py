"""Full-size runs at the paper's resolution: slow, excluded from the default run (-m slow)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_wind_paper_runs_180_steps_with_divergence_free_velocity(tmp_path):
    res = subprocess.run([sys.executable, "-m", "clfluid", "simulate",
                          str(REPO / "experiments" / "simulations" / "wind_paper.yaml"),
                          "--out", str(tmp_path / "run"), "--no-progress"],
                         cwd=REPO, capture_output=True, text=True, timeout=1800)
    assert res.returncode == 0, res.stderr
    rec = json.loads((tmp_path / "run" / "run.json").read_text())
    assert rec["status"] == "complete" and rec["frames"]["count"] == 180
    assert max(rec["solver"]["residual"]) <= rec["config"]["pressure"]["tolerance"]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["wind_smoke", "locomotive"])
def test_paper_experiments_run_at_full_size(tmp_path, name):
    out = tmp_path / name
    res = subprocess.run([sys.executable, "-m", "clfluid", "run", str(REPO / "experiments" / f"{name}.yaml"),
                          "--out", str(out), "--no-progress"], cwd=REPO, capture_output=True, text=True,
                         timeout=3600)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    rec = json.loads((out / "experiment.json").read_text())
    assert all(r["status"] == "complete" for r in rec["runs"].values())
    table = json.loads((out / "timing" / "timing.json").read_text())
    rows = {r["role"]: r for r in table["rows"]}
    # the point of the paper: the interpolation costs a fraction of the simulation it replaces
    replaced = rows.get("varying") or rows["reference"]
    assert rows["interpolation"]["wall_s"] < replaced["wall_s"]
    compare = json.loads((out / "compare" / "compare.json").read_text())["median"]
    assert compare["interpolation"]["image"] < compare["cross-fade"]["image"]
