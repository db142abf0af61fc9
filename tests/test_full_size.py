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
