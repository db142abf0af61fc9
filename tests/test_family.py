"""Families in experiment files: expansion into named simulate stages with today's hashing,
references by member and family name, errors at the boundary, and Family.bracket."""

import json
import textwrap
from pathlib import Path

import numpy as np
import pytest

from clfluid.config.loader import ConfigError
from clfluid.experiment.family import Family, FamilyError
from clfluid.experiment.plan import load_plan
from clfluid.experiment.runner import run_experiment

REPO = Path(__file__).resolve().parents[1]
SIM = REPO / "experiments" / "simulations" / "wind_quick.yaml"
LOCO = REPO / "experiments" / "simulations" / "locomotive.yaml"
#: a family small enough to simulate in seconds
TINY = ["simulate.grid.resolution=[16, 16, 8]", "simulate.grid.cell_size=0.06", "simulate.time.steps=4",
        "simulate.probe.cell=[8, 8, 4]"]

#: a family stage over three wind strengths of ``config`` (the stages: entry of an experiment)
WIND_FAMILY = """
  wind:
    kind: simulate
    config: {config}
    set: {{wind.strength: {{kind: constant, value: 0.0}}}}
    family:
      over: {{wind.strength.value: [0, 0.3, 0.6]}}
      labels: {{wind.strength.value: s}}"""

FAMILY = f"""
name: fam
stages:{WIND_FAMILY.format(config=SIM)}
  look:
    kind: render
    inputs: {{run: wind_s0.3}}
  timing:
    kind: report
    inputs: {{inputs: wind}}
"""

GRID = f"""
name: grid
stages:
  loco:
    kind: simulate
    config: {LOCO}
    family:
      over: {{wind.strength.value: [0, 0.2], sources.0.moving_velocity.0: [0.2, 0.3, 0.4]}}
      labels: {{wind.strength.value: s, sources.0.moving_velocity.0: v}}
"""

BY_HAND = f"""
name: fam
stages:
  mid:
    kind: simulate
    config: {SIM}
    set: {{wind.strength: {{kind: constant, value: 0.0}}, wind.strength.value: 0.3}}
"""


def write(tmp_path, text, name="exp.yaml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_a_family_expands_into_named_stages_hashed_like_stages_written_by_hand(tmp_path):
    plan = load_plan(write(tmp_path, FAMILY), out=tmp_path / "o")
    members = ["wind_s0", "wind_s0.3", "wind_s0.6"]
    assert [n for n in plan.stages if n.startswith("wind")] == members
    assert [plan.stages[m].config.wind.strength.value for m in members] == [0.0, 0.3, 0.6]
    assert plan.stages["look"].inputs == {"run": ["wind_s0.3"]}
    assert plan.stages["timing"].inputs == {"inputs": members}       # the family's name: every member
    hand = load_plan(write(tmp_path, BY_HAND, "hand.yaml"), out=tmp_path / "o")
    assert hand.stages["mid"].hash == plan.stages["wind_s0.3"].hash
    assert len({plan.stages[m].hash for m in members}) == 3
    fam = plan.families["wind"]
    assert fam.keys == ("wind.strength.value",) and fam.values == ((0, 0.3, 0.6),)


def test_overrides_and_stage_selection_reach_a_family_or_one_member(tmp_path):
    exp = write(tmp_path, FAMILY)
    plan = load_plan(exp, overrides=["wind.time.steps=7", "wind_s0.6.time.dt=0.01"])
    assert {plan.stages[m].config.time.steps for m in plan.families["wind"].members} == {7}
    assert plan.stages["wind_s0.6"].config.time.dt == 0.01 and plan.stages["wind_s0"].config.time.dt == 0.04
    assert [s.name for s in plan.order(["wind"])] == ["wind_s0", "wind_s0.3", "wind_s0.6"]
    assert [s.name for s in plan.order(["look"])] == ["wind_s0.3", "look"]


def test_a_grid_family_has_every_combination(tmp_path):
    plan = load_plan(write(tmp_path, GRID), out=tmp_path / "o")
    names = list(plan.stages)
    assert names == [f"loco_s{s}_v{v}" for s in ("0", "0.2") for v in ("0.2", "0.3", "0.4")]
    st = plan.stages["loco_s0.2_v0.4"].config
    assert st.wind.strength.value == 0.2 and st.sources[0].moving_velocity[0] == 0.4


@pytest.mark.parametrize("edit, key, words", [
    (lambda t: t.replace("wind.strength.value: [0, 0.3, 0.6]}", "wind.strenght.value: [0, 0.3]}")
                .replace("labels: {wind.strength.value: s}", "labels: {wind.strenght.value: s}"),
     "stages.wind.family.over.wind.strenght.value", "unknown key"),
    (lambda t: t.replace("[0, 0.3, 0.6]", "[]"), "stages.wind.family.over.wind.strength.value", "non-empty list"),
    (lambda t: t.replace("[0, 0.3, 0.6]", "[0, strong]"), "stages.wind.family.over.wind.strength.value",
     "finite numbers, got 'strong'"),
    (lambda t: t.replace("[0, 0.3, 0.6]", "[0, 0.3, 0.30]"), "stages.wind.family.over.wind.strength.value",
     "lists the value 0.3 twice"),
    (lambda t: t.replace("over: {wind.strength.value: [0, 0.3, 0.6]}", "over: {wind.mode: [0.3, 2]}")
                .replace("labels: {wind.strength.value: s}", "labels: {wind.mode: s}"),
     "stages.wind.family.over.wind.mode", "a family varies numbers"),
    (lambda t: t.replace("labels:", "colour: red\n      labels:"), "stages.wind.family.colour", "unknown key"),
    (lambda t: t.replace("inputs: {run: wind_s0.3}", "inputs: {run: wind}"), "stages.look.inputs.run",
     "exactly one stage"),
    (lambda t: t.replace("  look:", "  wind_s0:\n    kind: render\n    inputs: {run: wind_s0.3}\n  look:"),
     "stages.wind.family", "'wind_s0', which already exists"),
    (lambda t: t.replace("kind: report\n", "kind: report\n    family: {over: {a: [1]}}\n"), "stages.timing.family",
     "only simulate stages"),
])
def test_bad_families_are_refused_naming_the_file_and_key(tmp_path, edit, key, words):
    exp = write(tmp_path, edit(textwrap.dedent(FAMILY)))
    with pytest.raises(ConfigError) as info:
        load_plan(exp)
    msg = str(info.value)
    assert str(exp) in msg and key in msg and words in msg, msg


# --- running a family and bracketing --------------------------------------------------------


@pytest.fixture(scope="module")
def tiny_family(tmp_path_factory, rt):
    tmp = tmp_path_factory.mktemp("family")
    exp = write(tmp, FAMILY.replace("[0, 0.3, 0.6]", "[0, 0.3, 0.6]").replace(
        "  look:\n    kind: render\n    inputs: {run: wind_s0.3}\n", ""))
    out = tmp / "out"
    run_experiment(load_plan(exp, out=out, overrides=TINY), rt, progress=False, log=lambda *_: None)
    return exp, out


def test_the_family_is_recorded_and_brackets_a_value_linearly(tiny_family):
    exp, out = tiny_family
    rec = json.loads((out / "experiment.json").read_text())
    assert rec["families"]["wind"]["members"]["wind_s0.3"] == {"wind.strength.value": 0.3}
    fam = Family.load(out)
    assert list(fam.members) == ["wind_s0", "wind_s0.3", "wind_s0.6"]
    pairs = fam.bracket(0.45)
    assert [p.name for p, _ in pairs] == ["wind_s0.3", "wind_s0.6"]
    assert np.allclose([w for _, w in pairs], [0.5, 0.5])
    (lo, w0), (hi, w1) = fam.bracket(0.1)
    assert (lo.name, hi.name) == ("wind_s0", "wind_s0.3") and np.isclose(w0, 2 / 3) and np.isclose(w1, 1 / 3)
    # the weights reproduce the value: sum of w * member value
    for x in (0.0, 0.05, 0.3, 0.59, 0.6):
        got = sum(w * fam.members[p.name]["wind.strength.value"] for p, w in fam.bracket(x))
        assert np.isclose(got, x)
    assert [p.name for p, _ in fam.bracket(0.3)] == ["wind_s0.3"]
    for p, _ in fam.bracket(0.2):
        assert (p / "run.json").is_file()
    with pytest.raises(FamilyError, match=r"0.7 is outside the family's values 0 \.\. 0.6"):
        fam.bracket(0.7)
    with pytest.raises(FamilyError, match="expected a point of 1 values"):
        fam.bracket((0.1, 0.2))


def test_a_member_not_yet_simulated_is_named(tiny_family, tmp_path):
    import shutil

    exp, out = tiny_family
    copy = tmp_path / "out"
    shutil.copytree(out, copy)
    rec = json.loads((copy / "experiment.json").read_text())
    rec["runs"]["wind_s0.6"]["status"] = "interrupted"
    (copy / "experiment.json").write_text(json.dumps(rec))
    fam = Family(copy, "wind")
    assert len(fam.bracket(0.1)) == 2
    with pytest.raises(FamilyError, match="member wind_s0.6 is not simulated yet"):
        fam.bracket(0.5)


def bilinear_family(tmp_path):
    """A 2D family's record as ``clfluid run`` writes it, from its plan (nothing simulated)."""
    from clfluid.experiment.records import plan_record

    plan = load_plan(write(tmp_path, GRID), out=tmp_path / "o")
    rec = plan_record(plan)
    rec["runs"] = {n: {"status": "complete", "hash": s.hash} for n, s in plan.stages.items()}
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "experiment.json").write_text(json.dumps(rec))
    return Family(tmp_path / "o")


def test_a_grid_family_brackets_a_point_bilinearly(tmp_path):
    fam = bilinear_family(tmp_path)
    got = {p.name: w for p, w in fam.bracket((0.05, 0.35))}
    s, v = 0.05 / 0.2, 0.5
    assert got.keys() == {"loco_s0_v0.3", "loco_s0_v0.4", "loco_s0.2_v0.3", "loco_s0.2_v0.4"}
    assert np.isclose(got["loco_s0_v0.3"], (1 - s) * (1 - v)) and np.isclose(got["loco_s0.2_v0.4"], s * v)
    assert np.isclose(sum(got.values()), 1.0)
    for point in [(0.0, 0.2), (0.2, 0.4), (0.13, 0.21), (0.2, 0.3)]:
        pairs = fam.bracket(point)
        assert all(w > 0 for _, w in pairs)
        for k, x in enumerate(point):     # bilinear weights reproduce each coordinate
            key = fam.keys[k]
            assert np.isclose(sum(w * fam.members[p.name][key] for p, w in pairs), x)
    assert [p.name for p, _ in fam.bracket((0.2, 0.3))] == ["loco_s0.2_v0.3"]
    with pytest.raises(FamilyError, match="sources.0.moving_velocity.0 = 0.5 is outside"):
        fam.bracket((0.1, 0.5))
