"""In-betweens from a family through the experiment runner and the command line: an
interpolate stage of weighted members, the family_study stage, and
``clfluid interpolate --family OUT --at VALUE``."""

import json

import numpy as np
import pytest

from clfluid.config.loader import ConfigError
from clfluid.experiment.plan import load_plan
from clfluid.io.frames import list_frames, read_frame
from tests.test_experiment import REPO, SIM, TINY, clfluid, detail, run_experiment, write

TRACK = REPO / "experiments" / "interpolations" / "wind_smoke.yaml"

EXPERIMENT = f"""
name: fam
stages:
  wind:
    kind: simulate
    config: {SIM}
    set: {{wind.strength: {{kind: constant, value: 0.0}}}}
    family:
      over: {{wind.strength.value: [0, 0.2, 0.4, 0.6]}}
      labels: {{wind.strength.value: s}}
  mid:
    kind: interpolate
    config: {TRACK}
    inputs: {{members: [wind_s0.2, wind_s0.6]}}
    options: {{weights: [0.5, 0.5]}}
  pair:
    kind: interpolate
    config: {TRACK}
    inputs: {{first: wind_s0.2, second: wind_s0.6}}
    set: {{t: {{kind: constant, value: 0.5}}}}
  study:
    kind: family_study
    config: {TRACK}
    inputs: {{family: wind}}
    options: {{spacings: [1], windows: {{all: null}}}}
  study_figure:
    kind: figure
    figure: density
    inputs: {{study: study}}
"""


def _frames(folder):
    return np.stack([read_frame(p).density for p in list_frames(folder)])


@pytest.fixture(scope="module")
def family_run(tmp_path_factory):
    return run_experiment(tmp_path_factory.mktemp("family_run"), EXPERIMENT, *TINY)


def test_members_stage_equals_the_pair_stage_and_is_recorded(family_run):
    _, out = family_run
    np.testing.assert_array_equal(_frames(out / "mid"), _frames(out / "pair"))
    rec = json.loads((out / "mid" / "run.json").read_text())
    assert [m["weight"] for m in rec["inputs"]["members"]] == [0.5, 0.5]
    assert [m["dir"].rsplit("/", 1)[-1] for m in rec["inputs"]["members"]] == ["wind_s0.2", "wind_s0.6"]


def test_family_study_stage_scores_every_inner_member(family_run):
    _, out = family_run
    rec = json.loads((out / "study" / "density.json").read_text())
    assert [(r["member"], r["from"]) for r in rec["rows"]] == [(1, [0, 2]), (2, [1, 3])]
    assert rec["values"] == [0.0, 0.2, 0.4, 0.6]
    from clfluid.validation.metrics import crossfade, image_rel_l1

    for r in rec["rows"]:     # the recorded scores are those of the saved frames
        ref, out_k = _frames(out / f"wind_s{[0, 0.2, 0.4, 0.6][r['member']]:g}"), _frames(out / "study" / r["folder"])
        lo, hi = (_frames(out / f"wind_s{[0, 0.2, 0.4, 0.6][m]:g}") for m in r["from"])
        k = r["frames"][-1]
        assert r["per_frame"]["interpolation"]["image_l1"][-1] == pytest.approx(image_rel_l1(out_k[k], ref[k]))
        assert r["per_frame"]["cross-fade"]["image_l1"][-1] == pytest.approx(
            image_rel_l1(crossfade(lo[k], hi[k], r["weight"]), ref[k]))
    assert (out / "study_figure" / "density.png").stat().st_size > 10_000


def test_interpolate_from_the_family_at_a_value(family_run, tmp_path):
    """--family --at 0.3: the members 0.2 and 0.4 with weights 1/2, the same frames as
    the pair written out by hand; on a member's value, that member alone."""
    _, out = family_run
    res = clfluid("interpolate", str(TRACK), "--family", str(out), "--at", "0.3", "--out", str(tmp_path / "at"),
                  "--no-progress")
    assert res.returncode == 0, detail(res)
    assert "wind_s0.2 x 0.5, wind_s0.4 x 0.5" in res.stderr
    rec = json.loads((tmp_path / "at" / "run.json").read_text())
    assert [m["weight"] for m in rec["inputs"]["members"]] == pytest.approx([0.5, 0.5])
    hand = clfluid("interpolate", str(TRACK), "--out", str(tmp_path / "hand"), "--no-progress",
                   "--set", f"inputs={{first: {out / 'wind_s0.2'}, second: {out / 'wind_s0.4'}}}",
                   "--set", "t={kind: constant, value: 0.5}")
    assert hand.returncode == 0, detail(hand)
    np.testing.assert_array_equal(_frames(tmp_path / "at"), _frames(tmp_path / "hand"))
    on = clfluid("interpolate", str(TRACK), "--family", str(out), "--at", "0.4", "--out", str(tmp_path / "on"),
                 "--no-progress")
    assert on.returncode == 0, detail(on)
    want = _frames(out / "wind_s0.4")
    np.testing.assert_allclose(_frames(tmp_path / "on"), want, rtol=0, atol=2e-3 * want.max())


def test_a_guided_in_between_of_the_family_simulates_the_point_asked_for(family_run, tmp_path):
    """--family --at 0.3 --guide-grid: the guide is the 0.3 m/s plume (the point, not a
    member) on the coarser grid over the same box, and its frames set the in-between's
    mass at the same simulated time."""
    from clfluid.io.run_folder import RunFolder

    _, out = family_run
    res = clfluid("interpolate", str(TRACK), "--family", str(out), "--at", "0.3", "--guide-grid", "12,12,6",
                  "--out", str(tmp_path / "g"), "--no-progress")
    assert res.returncode == 0, detail(res)
    rec = json.loads((tmp_path / "g" / "run.json").read_text())
    assert [m["weight"] for m in rec["inputs"]["members"]] == pytest.approx([0.5, 0.5])
    guide = RunFolder(rec["guide"]["dir"])
    cfg = guide.record["config"]
    assert cfg["wind"]["strength"]["value"] == pytest.approx(0.3)
    assert cfg["grid"]["resolution"] == [12, 12, 6] and cfg["grid"]["cell_size"] == pytest.approx(0.08)
    # the inputs' dt 0.08 s doubled with the cell: output frame k (at (k + 1) 0.08 s) is guide frame (k - 1) / 2
    assert rec["guide"]["frame_interval_s"] == pytest.approx(0.16) and len(guide) == 4
    frames = RunFolder(tmp_path / "g")
    for k in (1, 5, 7):
        assert frames.density(k).sum(dtype=np.float64) * 0.04 ** 3 == pytest.approx(
            guide.density((k - 1) // 2).sum(dtype=np.float64) * 0.08 ** 3, rel=1e-5)


@pytest.mark.parametrize("args, words", [
    (["--at", "0.3"], "--at: needs --family"),
    (["--family", "OUT"], "--family: needs --at"),
    (["--family", "OUT", "--at", "x"], "expected numbers"),
])
def test_bad_family_arguments_exit_2_naming_the_argument(tmp_path, args, words):
    res = clfluid("interpolate", str(TRACK), "--out", str(tmp_path / "o"), *args)
    assert res.returncode == 2 and words in res.stderr, detail(res)
    assert not (tmp_path / "o").exists()


def test_interpolate_outside_the_family_exits_2(family_run, tmp_path):
    _, out = family_run
    res = clfluid("interpolate", str(TRACK), "--family", str(out), "--at", "0.9", "--out", str(tmp_path / "o"))
    assert res.returncode == 2 and "outside the family's values" in res.stderr, detail(res)


@pytest.mark.parametrize("edit, key, words", [
    (("options: {weights: [0.5, 0.5]}", "options: {weights: [0.5, 0.6]}"), "stages.mid.options.weights", "sum to 1"),
    (("options: {weights: [0.5, 0.5]}", "options: {weights: [1.0]}"), "stages.mid.options.weights", "one weight per member"),
    (("inputs: {members: [wind_s0.2, wind_s0.6]}", "inputs: {members: [wind_s0.2, wind_s0.6], first: wind_s0}"),
     "stages.mid.inputs.first", "not both"),
    (("options: {spacings: [1], windows: {all: null}}", "options: {spacings: [0]}"), "stages.study.options.spacings",
     ">= 1"),
])
def test_bad_member_and_study_stages_are_refused_before_any_work(tmp_path, edit, key, words):
    exp = write(tmp_path, EXPERIMENT.replace(*edit))
    with pytest.raises(ConfigError, match=words) as err:
        load_plan(exp, out=tmp_path / "o")
    assert key in str(err.value)
