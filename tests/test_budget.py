"""The budget_study stage: coarse simulations, in-betweens and guided in-betweens of one held-out
family member, scored against its simulation and priced in compute; its figure; and the checks
that name the option or input a user got wrong."""

import json

import numpy as np
import pytest

from clfluid.config.loader import ConfigError
from clfluid.experiment.plan import load_plan
from clfluid.validation.budget import BudgetStudyError, check_spacings, target_index
from clfluid.validation.metrics import frame_metrics, image_rel_l1
from tests.test_experiment import REPO, SIM, TINY, clfluid, detail, run_experiment, write
from tests.test_family_inbetweens import _frames

TRACK = REPO / "experiments" / "interpolations" / "wind_smoke.yaml"
# SIM's box on a coarser grid: (16, 16, 8) cells of 0.06 m where TINY gives (24, 24, 12) of 0.04 m
COARSE = "{wind.strength: {kind: constant, value: 0.3}, grid.resolution: [16, 16, 8], grid.cell_size: 0.06}"

EXPERIMENT = f"""
name: budget_test
stages:
  wind:
    kind: simulate
    config: {SIM}
    set: {{wind.strength: {{kind: constant, value: 0.0}}}}
    family:
      over: {{wind.strength.value: [0, 0.15, 0.3, 0.45, 0.6]}}
      labels: {{wind.strength.value: s}}
  coarse:
    kind: simulate
    config: {SIM}
    set: {COARSE}
  budget:
    kind: budget_study
    config: {TRACK}
    inputs: {{family: wind, coarse: [coarse]}}
    options: {{target: 0.3, spacings: [1, 2], windows: {{all: null}}}}
  budget_figure:
    kind: figure
    figure: budget
    inputs: {{studies: [budget]}}
"""
# TINY sets every simulate stage's grid; the coarse one gets its own back after it
COARSE_TINY = [*TINY, "--set", "coarse.grid.resolution=[16, 16, 8]", "--set", "coarse.grid.cell_size=0.06"]


def _compute(folder, key):
    return json.loads((folder / "run.json").read_text())["timings"][key]


@pytest.fixture(scope="module")
def budget_run(tmp_path_factory):
    return run_experiment(tmp_path_factory.mktemp("budget_run"), EXPERIMENT, *COARSE_TINY)


def test_every_route_is_run_scored_and_priced(budget_run):
    _, out = budget_run
    rec = json.loads((out / "budget" / "budget.json").read_text())
    assert rec["target"] == 0.3 and rec["spacings"] == [1, 2] and rec["guided_spacings"] == [2]
    routes = {(r["route"], r["spacing"]): r for r in rec["routes"]}
    assert set(routes) == {("coarse", None), ("inbetween", 1), ("inbetween", 2), ("guided", 2)}
    assert routes[("inbetween", 1)]["from_values"] == [0.15, 0.45]
    assert routes[("inbetween", 2)]["from_values"] == [0.0, 0.6]
    assert routes[("guided", 2)]["grid"] == [16, 16, 8]
    # the cost: the run records' compute, as a share of the target's own simulation
    full = _compute(out / "wind_s0.3", "simulate_s")
    assert rec["reference_compute_s"] == pytest.approx(full)
    coarse_s = _compute(out / "coarse", "simulate_s")
    assert routes[("coarse", None)]["cost_s"] == pytest.approx(coarse_s)
    for key in (("inbetween", 1), ("inbetween", 2)):
        assert routes[key]["cost_s"] == pytest.approx(_compute(out / "budget" / routes[key]["folder"], "compute_s"))
    guided = routes[("guided", 2)]
    assert guided["cost_s"] == pytest.approx(coarse_s + _compute(out / "budget" / guided["folder"], "compute_s"))
    for r in rec["routes"]:
        assert r["cost_fraction"] == pytest.approx(r["cost_s"] / full)
    # the guided in-between read the coarse run as its guide
    run = json.loads((out / "budget" / guided["folder"] / "run.json").read_text())
    assert run["guide"]["dir"] == str(out / "coarse") and run["guide"]["resolution"] == [16, 16, 8]
    assert (out / "budget_figure" / "budget.png").stat().st_size > 10_000
    md = (out / "budget" / "budget.md").read_text()
    assert "| in-between of 0 / 0.6 |" in md and "| guided by (16, 16, 8), of 0 / 0.6 |" in md


def test_the_scores_are_those_of_the_saved_frames(budget_run):
    """Recomputed here from the frames on disk: the in-between's against the target's, and the
    coarse run's resampled onto the target's grid with SciPy (cell centres mapped box to box)."""
    from scipy import ndimage

    _, out = budget_run
    rec = json.loads((out / "budget" / "budget.json").read_text())
    ref = _frames(out / "wind_s0.3")
    by = {(r["route"], r["spacing"]): r for r in rec["routes"]}
    k = by[("inbetween", 1)]["frames"][-1]
    got = _frames(out / "budget" / by[("inbetween", 1)]["folder"])
    assert by[("inbetween", 1)]["per_frame"]["image_l1"][-1] == pytest.approx(image_rel_l1(got[k], ref[k]))
    # TINY: dt 0.08 for both grids, so coarse frame k is the target's frame k in time
    coarse = _frames(out / "coarse")[k].astype(np.float64)
    axes = [(np.arange(n) + 0.5) * (nc / n) - 0.5 for n, nc in zip(ref[k].shape, coarse.shape)]
    resampled = ndimage.map_coordinates(coarse, np.meshgrid(*axes, indexing="ij"), order=1, mode="nearest")
    want = frame_metrics(resampled, ref[k])
    for m in ("image_l1", "detail"):
        assert by[("coarse", None)]["per_frame"][m][-1] == pytest.approx(want[m])
    # medians over the window are the medians of the per-frame scores
    r = by[("guided", 2)]
    assert r["median"]["all"]["image_l1"] == pytest.approx(float(np.median(r["per_frame"]["image_l1"])))


def test_target_and_spacing_errors_name_the_option():
    assert target_index([0, 0.15, 0.3], 0.3) == 2
    with pytest.raises(BudgetStudyError, match=r"options.target: 0.25 is not a member.*\[0.0, 0.15, 0.3\]"):
        target_index([0, 0.15, 0.3], 0.25)
    assert check_spacings(5, 2, [1, 2]) == [1, 2]
    with pytest.raises(BudgetStudyError, match=r"options.spacings: spacing 3 needs members -1 and 5"):
        check_spacings(5, 2, [1, 3])
    with pytest.raises(BudgetStudyError, match=r"options.guided_spacings: expected whole numbers"):
        check_spacings(5, 2, [0], "guided_spacings")


@pytest.mark.parametrize("edit, key, words", [
    (lambda t: t.replace("target: 0.3, ", ""), "stages.budget.options.target", "expected the held-out member's"),
    (lambda t: t.replace("spacings: [1, 2]", "spacing: [1, 2]"), "stages.budget.options.spacing", "unknown option"),
    (lambda t: t.replace("coarse: [coarse]", "coarse: [wind_s0.3]"), "stages.budget.inputs.coarse",
     "is a member of the family"),
    (lambda t: t.replace(COARSE, COARSE.replace("0.3}", "0.3}, fluid.vorticity_epsilon: 0.5")),
     "stages.budget.inputs.coarse", "differs from the nearest, 'wind_s0.3', in ['fluid.vorticity_epsilon']"),
    (lambda t: t.replace("inputs: {family: wind, coarse: [coarse]}", "inputs: {family: wind}"),
     "stages.budget.inputs.coarse", "missing"),
])
def test_bad_budget_stages_are_refused_before_anything_runs(tmp_path, edit, key, words):
    exp = write(tmp_path, edit(EXPERIMENT))
    with pytest.raises(ConfigError) as err:
        load_plan(exp, out=tmp_path / "o")
    assert key in str(err.value) and words in str(err.value), str(err.value)
    assert not (tmp_path / "o").exists()


def test_a_coarse_run_of_another_member_is_refused_naming_it(tmp_path):
    """A coarse simulation of 0.6 m/s is a valid simulation of a member, but not of the target:
    the stage says so before it interpolates anything."""
    exp = write(tmp_path, EXPERIMENT.replace(COARSE, COARSE.replace("value: 0.3", "value: 0.6")))
    out = tmp_path / "out"
    res = clfluid("run", str(exp), "--out", str(out), "--no-progress", *COARSE_TINY, timeout=600)
    assert res.returncode == 2, detail(res)
    assert "stages.budget.inputs.coarse" in res.stderr and "does not simulate the target (wind_s0.3" in res.stderr
    assert not (out / "budget" / "s1").exists()        # checked before the first in-between
