"""Every experiments/*.yaml runs end to end (on a tiny grid) and every figure it names is drawn."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from clfluid.experiment.plan import load_plan
from paper_figures.common import figure_words, method_label

REPO = Path(__file__).resolve().parents[1]
EXPERIMENTS = sorted((REPO / "experiments").glob("*.yaml"))
# cell sizes that keep each experiment's physical box on a (24, 24, 12) grid: one for all
# simulate stages, or a mapping of override target (a stage kind or name) -> cell size
TINY_CELL = {"wind_smoke": 0.04, "locomotive": 0.08, "wind_family": 0.04, "family_grid": 0.08, "family_density": 0.04,
             "validation": {"simulate": 0.04, "loco_slow": 0.08, "loco_mid": 0.08, "loco_fast": 0.08,
                            # the guides: coarser grids over the same boxes, (cell, grid)
                            "wind_guide": (0.06, [16, 16, 8]), "loco_guide": (0.12, [16, 16, 8])},
             "budget": {"simulate": 0.04, "loco": 0.08,
                        **{f"wind_c{n}": (0.06, [16, 16, 8]) for n in (48, 64, 80)},
                        **{f"loco_c{n}": (0.12, [16, 16, 8]) for n in (96, 128, 160)}}}
# the grid of every simulate stage at full size: one for all, or stage-name prefix -> grid
PAPER_GRID = {"wind_smoke": (100, 100, 50), "locomotive": (200, 200, 100),
              "wind_family": (100, 100, 50), "family_grid": (200, 200, 100), "family_density": (100, 100, 50),
              "validation": {"wind_guide": (64, 64, 32), "loco_guide": (128, 128, 64), "wind_": (100, 100, 50),
                             "wide_": (180, 180, 50), "depth_": (100, 100, 50), "loco_": (200, 200, 100)},
              "budget": {"wind_c48": (48, 48, 24), "wind_c64": (64, 64, 32), "wind_c80": (80, 80, 40),
                         "wind_": (100, 100, 50), "loco_c96": (96, 96, 48), "loco_c128": (128, 128, 64),
                         "loco_c160": (160, 160, 80), "loco_": (200, 200, 100)}}
# the figures (and report or validate stages) each experiment must have
FIGURES = {"wind_smoke": {"overview", "strip"}, "locomotive": {"overview", "strip"}, "validation": {"validation"},
           "wind_family": set(), "family_grid": {"family_plane"}, "family_density": {"density"}, "budget": {"budget"}}
SUMMARY_KIND = {"wind_smoke": "report", "locomotive": "report", "validation": "validate",
                "wind_family": "report", "family_grid": "report", "family_density": "family_study",
                "budget": "budget_study"}


def tiny(name):
    cells = TINY_CELL[name] if isinstance(TINY_CELL[name], dict) else {"simulate": TINY_CELL[name]}
    grid = []
    for target, cell in cells.items():
        cell, res = cell if isinstance(cell, tuple) else (cell, [24, 24, 12])
        grid += ["--set", f"{target}.grid.resolution={res}", "--set", f"{target}.grid.cell_size={cell}"]
    return [*grid, "--set", "simulate.time.dt=0.08", "--set", "simulate.time.steps=8",
            "--set", "render.image.width=40", "--set", "render.image.height=32"]


def paper_grid(name, stage):
    grids = PAPER_GRID[name]
    if isinstance(grids, tuple):
        return grids
    return next(g for prefix, g in grids.items() if stage.startswith(prefix))


def test_the_paper_experiments_are_here():
    assert {p.stem for p in EXPERIMENTS} >= {"wind_smoke", "locomotive", "validation"}
    assert set(TINY_CELL) == set(PAPER_GRID) == set(FIGURES) == {p.stem for p in EXPERIMENTS}


@pytest.mark.parametrize("path", EXPERIMENTS, ids=[p.stem for p in EXPERIMENTS])
def test_experiment_plans_at_paper_and_quick_size(path):
    full = load_plan(path)
    quick = load_plan(path, quick=True)
    sims = [s for s in full.stages.values() if s.kind == "simulate"]
    assert len(sims) >= 3 and any(s.kind in ("interpolate", "family_study", "budget_study") for s in full.stages.values())
    for s in sims:
        expected = paper_grid(path.stem, s.name)
        assert s.config.grid.resolution == expected
        q = quick.stages[s.name].config
        assert q.grid.resolution != expected
        # quick keeps the physical box: the sources stay where they are
        assert q.grid.resolution[0] * q.grid.cell_size == pytest.approx(expected[0] * s.config.grid.cell_size, rel=0.01)
    assert str(quick.out).endswith("-quick")
    figures = {s.spec.figure for s in full.stages.values() if s.kind == "figure"}
    assert FIGURES[path.stem] <= figures
    assert any(s.kind == SUMMARY_KIND[path.stem] for s in full.stages.values())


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
            if st["figure"] == "overview":       # the NumPy reference gives the frame OpenCL wrote
                check = json.loads((folder / "overview.json").read_text())
                assert check["max_abs_difference_recomputed_vs_saved"] <= 1e-3 * max(check["saved_frame_max_density"], 1e-6), name
                # its title names the method the interpolation ran, e.g. overview_default clfluid's default
                label = method_label(json.loads((out / st["inputs"]["interpolation"][0] / "run.json").read_text()))
                assert label in figure_words(folder / "overview.png"), name
                if name == "overview_default":
                    assert label.startswith("clfluid's default"), label
        elif st["kind"] == "validate":
            val = json.loads((folder / "validation.json").read_text())
            assert set(val["candidates"]) >= {"cross-fade", "D1", "D2", *st["inputs"]["interpolation"]}
            assert "| cross-fade" in (folder / "validation.md").read_text()
        elif st["kind"] == "family_study":
            study = json.loads((folder / "density.json").read_text())
            assert {r["spacing"] for r in study["rows"]} == {1, 2, 4}
            assert "| spacing | held out |" in (folder / "density.md").read_text()
        elif st["kind"] == "budget_study":
            study = json.loads((folder / "budget.json").read_text())
            assert {r["route"] for r in study["routes"]} == {"coarse", "inbetween", "guided"}
            assert len([r for r in study["routes"] if r["route"] == "coarse"]) == 3
            assert all(r["cost_fraction"] > 0 for r in study["routes"])
            assert "| route | compute (s) |" in (folder / "budget.md").read_text()
        else:
            assert "| deformation + interpolation |" in (folder / "timing.md").read_text()

    # the figures come back from the saved outputs alone
    figs = subprocess.run([sys.executable, "-m", "clfluid", "figures", str(out), "--to", str(tmp_path / "copies")],
                          cwd=REPO, capture_output=True, text=True, timeout=300)
    assert figs.returncode == 0, figs.stderr
    drawn = {p.name for p in (tmp_path / "copies").iterdir()}
    wanted = {f"{rec['name']}-quick_{n}.png" for n, s in rec["stages"].items() if s["kind"] in ("figure", "report")}
    assert drawn == wanted
