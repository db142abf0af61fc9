"""The validate stage: planning and hashing, scores on synthetic run folders against values
computed here, the table, the figure from saved outputs, skipping when up to date."""

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from clfluid.config.loader import ConfigError
from clfluid.experiment.plan import load_plan
from clfluid.io.frames import frame_name, write_frame
from clfluid.validation.study import ValidationError, scale_windows, validate
from clfluid.validation import metrics as M
from clfluid.validation.table import markdown, table, write_table
from paper_figures import draw_figure

REPO = Path(__file__).resolve().parents[1]
SIM = REPO / "experiments" / "simulations" / "wind_paper.yaml"
INTERP = REPO / "experiments" / "interpolations" / "wind_smoke.yaml"
SHAPE = (5, 12, 17)      # (nz, ny, nx)
N = 6                    # frames

EXPERIMENT = f"""
name: tiny_validation
stages:
  calm: {{kind: simulate, config: {SIM}, set: {{wind.strength: {{kind: constant, value: 0.0}}}}}}
  mid: {{kind: simulate, config: {SIM}, set: {{wind.strength: {{kind: constant, value: 0.3}}}}}}
  windy: {{kind: simulate, config: {SIM}, set: {{wind.strength: {{kind: constant, value: 0.6}}}}}}
  interp:
    kind: interpolate
    config: {INTERP}
    inputs: {{first: calm, second: windy}}
    set: {{t: {{kind: constant, value: 0.5}}, speed.mode: none}}
  check:
    kind: validate
    inputs: {{first: calm, second: windy, reference: mid, interpolation: [interp]}}
    options: {{windows: {{early: [1, 3], all: [0, 7]}}, windows_at: 8}}
  fig:
    kind: figure
    figure: validation
    inputs: {{cases: [check]}}
"""
TINY = ["--set", "simulate.grid.resolution=[24, 24, 12]", "--set", "simulate.grid.cell_size=0.04",
        "--set", "simulate.time.dt=0.08", "--set", "simulate.time.steps=8"]


def write(tmp_path, text):
    path = tmp_path / "exp.yaml"
    path.write_text(textwrap.dedent(text))
    return path


# --- planning -------------------------------------------------------------------------------


def test_a_validate_stage_plans_and_its_hash_follows_its_inputs_and_options(tmp_path):
    exp = write(tmp_path, EXPERIMENT)
    base = load_plan(exp, out=tmp_path / "o")
    order = list(base.stages)
    assert order.index("check") > max(order.index(n) for n in ("calm", "mid", "windy", "interp"))
    assert order.index("fig") > order.index("check")
    assert base.stages["check"].inputs == {"first": ["calm"], "second": ["windy"], "reference": ["mid"],
                                           "interpolation": ["interp"]}
    h = {n: s.hash for n, s in base.stages.items()}
    ref_changed = load_plan(exp, out=tmp_path / "o", overrides=["mid.wind.strength.value=0.25"])
    assert ref_changed.stages["check"].hash != h["check"] and ref_changed.stages["fig"].hash != h["fig"]
    assert ref_changed.stages["interp"].hash == h["interp"]          # the reference is not the interpolation's
    opt_changed = load_plan(exp, out=tmp_path / "o", overrides=["check.stage.options.every=2"])
    assert opt_changed.stages["check"].hash != h["check"]
    assert all(opt_changed.stages[n].hash == h[n] for n in ("calm", "mid", "windy", "interp"))
    assert load_plan(exp, out=tmp_path / "moved").stages["check"].hash == h["check"]


@pytest.mark.parametrize("edit, key, words", [
    (lambda t: t.replace("reference: mid,", "reference: interp,"), "stages.check.inputs.reference",
     "a validate stage reads simulate stages; 'interp' is an interpolate stage"),
    (lambda t: t.replace("interpolation: [interp]", "interpolation: [mid]"), "stages.check.inputs.interpolation",
     "reads interpolate stages; 'mid' is a simulate stage"),
    (lambda t: t.replace("reference: mid, ", ""), "stages.check.inputs.reference", "missing"),
    (lambda t: t.replace("reference: mid,", "reference: [mid, calm],"), "stages.check.inputs.reference",
     "exactly one stage"),
    (lambda t: t.replace("first: calm, second: windy, reference", "first: mid, second: windy, reference"),
     "stages.check.inputs.first", "the interpolation 'interp' it scores reads first = 'calm'"),
    (lambda t: t.replace("early: [1, 3]", "early: [3, 1]"), "stages.check.options.windows.early", "0 <= first <= last"),
    (lambda t: t.replace("windows_at: 8", "windows_at: 8, colour: red"), "stages.check.options.colour",
     "unknown option"),
    (lambda t: t.replace("windows_at: 8", "windows_at: 0"), "stages.check.options.windows_at", "frame count >= 1"),
])
def test_bad_validate_stages_are_refused_at_planning(tmp_path, edit, key, words):
    exp = write(tmp_path, edit(textwrap.dedent(EXPERIMENT)))
    with pytest.raises(ConfigError) as err:
        load_plan(exp, out=tmp_path / "o")
    assert key in str(err.value) and words in str(err.value), str(err.value)


def test_windows_are_scaled_to_the_frame_count():
    w = {"early": [30, 75], "late": [30, 177], "whole": None}
    assert scale_windows(w, 180, 180) == {"early": [30, 75], "late": [30, 177], "whole": [0, 179]}
    assert scale_windows(w, 180, 90) == {"early": [15, 38], "late": [15, 89], "whole": [0, 89]}
    assert scale_windows(w, 180, 8) == {"early": [1, 3], "late": [1, 7], "whole": [0, 7]}
    assert scale_windows(w, None, 50) == {"early": [30, 49], "late": [30, 49], "whole": [0, 49]}   # unscaled, clamped


# --- scores on synthetic run folders --------------------------------------------------------


def _blob(cx, cy, cz=2.0, amp=1.0, width=1.5):
    z, y, x = np.indices(SHAPE)
    return (amp * np.exp(-((x - cx) ** 2 + (y - cy) ** 2 + (z - cz) ** 2) / (2 * width ** 2))).astype(np.float32)


def _run(folder, frames, kind, **record):
    for i, d in enumerate(frames):
        write_frame(folder / "frames" / frame_name(i), d, voxel_size=0.1, frame=i, time=0.1 * i)
    (folder / "run.json").write_text(json.dumps({"kind": kind, "status": "complete", **record}))
    return folder


@pytest.fixture
def case(tmp_path):
    """D1 drifts left, D2 right and loses smoke, the reference sits in the middle; 'exact'
    is the reference itself, 'shifted' the reference one cell off."""
    ref = [_blob(8, 4 + 0.5 * k) for k in range(N)]
    d1 = [_blob(4, 4 + 0.5 * k) for k in range(N)]
    d2 = [_blob(12, 4 + 0.5 * k, amp=1.0 - 0.1 * k) for k in range(N)]
    folders = {
        "d1": _run(tmp_path / "d1", d1, "simulation"),
        "d2": _run(tmp_path / "d2", d2, "simulation"),
        "ref": _run(tmp_path / "ref", ref, "simulation"),
        "exact": _run(tmp_path / "exact", ref, "interpolation", t=[0.5] * N,
                      diagnostics={"fold_fraction": [0.0, 0.1, 0.2, 0.3, 0.4, 0.5]}),
        "shifted": _run(tmp_path / "shifted", [np.roll(f, 1, axis=2) for f in ref[:4]], "interpolation", t=[0.5] * 4),
    }
    inputs = {"first": [folders["d1"]], "second": [folders["d2"]], "reference": [folders["ref"]],
              "interpolation": [folders["exact"], folders["shifted"]]}
    return {"folders": folders, "inputs": inputs, "ref": ref, "d1": d1, "d2": d2, "root": tmp_path}


def test_validation_scores_against_independent_computations(case):
    out = case["root"] / "check"
    rec = validate(case["inputs"], {"windows": {"early": [0, 2], "all": None}, "labels": {"exact": "the method"}}, out)
    assert json.loads((out / "validation.json").read_text()) == json.loads(json.dumps(rec))
    c = rec["candidates"]
    assert list(c) == ["exact", "shifted", "cross-fade", "D1", "D2"]
    assert c["exact"]["label"] == "the method"
    exact = c["exact"]["per_frame"]
    assert exact["image_l1"] == [0.0] * N and exact["iou"] == [1.0] * N and exact["mass_ratio"] == [1.0] * N
    # the shifted candidate has 4 frames: the rest are missing, not zero
    assert c["shifted"]["per_frame"]["image_l1"][4:] == [None, None]
    assert all(abs(d - 1.0) < 1e-3 for d in c["shifted"]["per_frame"]["centroid_cells"][:4])
    # the cross-fade at frame 3, computed here from the frames written
    k = 3
    r, fade = case["ref"][k].astype(np.float64), 0.5 * case["d1"][k].astype(np.float64) + 0.5 * case["d2"][k]
    want = np.abs(fade.sum(0) - r.sum(0)).sum() / r.sum(0).sum()
    assert c["cross-fade"]["per_frame"]["image_l1"][k] == pytest.approx(want, rel=1e-6)
    assert c["D2"]["per_frame"]["mass_ratio"][k] == pytest.approx(case["d2"][k].sum() / r.sum(), rel=1e-5)
    assert exact["detail"] == [1.0] * N
    assert c["cross-fade"]["per_frame"]["detail"][k] == pytest.approx(M.detail(fade, r), rel=1e-9)
    # the floor: D2 keeps 1 - 0.1 k of its smoke
    floor = rec["mass_loss_floor"]["per_frame"]
    np.testing.assert_allclose(floor, [1 - (0.5 + 0.5 * (1 - 0.1 * k)) * case["d1"][k].sum() / case["ref"][k].sum()
                                       for k in range(N)], rtol=1e-5)
    assert rec["mass_loss_floor"]["median"]["early"] == pytest.approx(float(np.median(floor[:3])))
    # medians per window; fold fraction from the run.json, n/a when absent, 0 for the undeformed
    assert c["exact"]["median"]["early"]["fold_fraction"] == pytest.approx(0.1)
    assert c["exact"]["median"]["all"]["fold_fraction"] == pytest.approx(0.25)
    assert c["shifted"]["median"]["all"]["fold_fraction"] is None
    assert c["cross-fade"]["median"]["all"]["fold_fraction"] == 0.0
    assert c["D1"]["median"]["all"]["image_l1"] == pytest.approx(float(np.median(c["D1"]["per_frame"]["image_l1"])))
    assert rec["windows"]["all"]["frames"] == [0, N - 1]
    assert rec["stages"] == {"first": "d1", "second": "d2", "reference": "ref", "interpolation": ["exact", "shifted"]}

    tab = table(rec)
    md = markdown(tab)
    assert "| the method | 0.00 |" in md and "| cross-fade (1 - t) D1 + t D2 |" in md
    assert "| candidate | image L1 | image L1 - floor | detail |" in md  # beside image L1
    row = next(r for r in tab["rows"] if r["candidate"] == "shifted")
    assert row["values"]["all"]["fold_fraction"] is None and " n/a |" in md
    fade_row = next(r for r in tab["rows"] if r["candidate"] == "cross-fade")
    assert fade_row["values"]["early"]["above_floor"] == pytest.approx(
        c["cross-fade"]["median"]["early"]["image_l1"] - rec["mass_loss_floor"]["median"]["early"])
    assert f"Mass-loss floor **{rec['mass_loss_floor']['median']['all']:.2f}**" in md
    files = write_table(out)
    assert [f.name for f in files] == ["validation.md", "validation_table.json"] and files[0].read_text() == md


def test_a_guide_is_scored_alone_at_the_reference_frames_times(case):
    """The guide candidate: its frames paired with the reference's by simulated time
    (frame i at (i + 1) dt save_every), blended between two, the first before its
    first; here a guide of the reference's own frames 1, 3, 5 saved every 0.2 s against
    the reference's every 0.1 s, and a guide on a grid twice as coarse that is constant."""
    root = case["root"]
    sim = {"config": {"time": {"dt": 0.1, "save_every": 1}}}
    ref = _run(root / "ref_t", case["ref"], "simulation", **sim)
    guide = _run(root / "guide", [case["ref"][k] for k in (1, 3, 5)], "simulation",
                 config={"time": {"dt": 0.2, "save_every": 1}, "grid": {"resolution": [17, 12, 5]}})
    inputs = {**case["inputs"], "reference": [ref], "guide": [guide]}
    rec = validate(inputs, {}, root / "guided")
    c = rec["candidates"]["guide"]
    assert c["kind"] == "guide" and c["label"] == "the guide alone (guide, 17 x 12 x 5)"
    assert rec["stages"]["guide"] == "guide"
    l1 = c["per_frame"]["image_l1"]
    assert l1[1] == l1[3] == l1[5] == 0.0                       # the guide's frames are those times
    r = [f.astype(np.float64) for f in case["ref"]]
    for k, want in ((0, r[1]), (2, 0.5 * r[1] + 0.5 * r[3]), (4, 0.5 * r[3] + 0.5 * r[5])):
        assert l1[k] == pytest.approx(np.abs(want.sum(0) - r[k].sum(0)).sum() / r[k].sum(0).sum(), rel=1e-6)
    # a constant guide on half the cells resamples to the same constant on the reference's grid
    flat = _run(root / "flat", [np.full((3, 6, 9), 0.25, np.float32)] * 3, "simulation",
                config={"time": {"dt": 0.2, "save_every": 1}})
    rec = validate({**inputs, "guide": [flat]}, {}, root / "flat_check")
    mass = rec["candidates"]["guide"]["per_frame"]["mass_ratio"]
    np.testing.assert_allclose(mass, [0.25 * np.prod(SHAPE) / f.sum() for f in r], rtol=1e-6)


def test_validation_refuses_inputs_that_do_not_fit(case):
    inputs = dict(case["inputs"])
    with pytest.raises(ValidationError, match="input 'reference' must be a complete simulation run"):
        validate({**inputs, "reference": [case["folders"]["exact"]]}, {}, case["root"] / "c1")
    with pytest.raises(ValidationError, match="no run.json"):
        validate({**inputs, "first": [case["root"] / "nowhere"]}, {}, case["root"] / "c2")
    odd = _run(case["root"] / "odd", [f * 2 for f in case["ref"]], "interpolation", t=[0.3] * N)
    with pytest.raises(ValidationError, match="must share t: odd has t = 0.3 at frame 0"):
        validate({**inputs, "interpolation": [case["folders"]["exact"], odd]}, {}, case["root"] / "c3")
    small = _run(case["root"] / "small", [np.zeros((5, 12, 9), np.float32)] * N, "interpolation", t=[0.5] * N)
    with pytest.raises(ValidationError, match=r"frame 0 of small against .*ref: candidate has shape \(5, 12, 9\)"):
        validate({**inputs, "interpolation": [small]}, {}, case["root"] / "c4")


def test_the_figure_is_drawn_from_saved_outputs_only(case):
    out = case["root"] / "check"
    validate(case["inputs"], {"title": "synthetic"}, out)
    files = draw_figure("validation", {"cases": [out, out]}, {"frame": 2, "interpolation": "shifted"},
                        case["root"] / "fig")
    assert files[0].stat().st_size > 5000
    shown = json.loads(files[1].read_text())["cases"]
    assert len(shown) == 2 and shown[0]["frame"] == 2 and shown[0]["interpolation"] == "shifted"
    assert shown[0]["image_l1"]["exact"] == 0.0
    from paper_figures import FigureError
    with pytest.raises(FigureError, match="'nope' is not an interpolation of"):
        draw_figure("validation", {"cases": [out]}, {"interpolation": "nope"}, case["root"] / "fig2")
    with pytest.raises(Exception, match="no validation.json; run its validate stage first"):
        draw_figure("validation", {"cases": [case["root"] / "d1"]}, {}, case["root"] / "fig3")


# --- running --------------------------------------------------------------------------------


def test_a_validate_stage_runs_is_skipped_when_up_to_date_and_reruns_alone(tmp_path):
    exp = write(tmp_path, EXPERIMENT)
    out = tmp_path / "out"

    def run(*extra):
        res = subprocess.run([sys.executable, "-m", "clfluid", "run", str(exp), "--out", str(out), "--no-progress",
                              *TINY, *extra], cwd=REPO, capture_output=True, text=True, timeout=600)
        assert res.returncode == 0, f"stdout:\n{res.stdout[-3000:]}\nstderr:\n{res.stderr[-3000:]}"
        return {line.split(":")[0].split()[-1] for line in res.stdout.splitlines() if ": running" in line}

    assert run() == {"calm", "mid", "windy", "interp", "check", "fig"}
    rec = json.loads((out / "check" / "validation.json").read_text())
    assert rec["windows"]["early"]["frames"] == [1, 3] and rec["frames"] == list(range(8))
    assert (out / "fig" / "validation.png").is_file() and "| interp |" in (out / "check" / "validation.md").read_text()
    assert run() == set()
    assert run("--set", "check.stage.options.every=2") == {"check", "fig"}
    assert json.loads((out / "check" / "validation.json").read_text())["frames"] == [0, 2, 4, 6]
    (out / "check" / "validation.md").unlink()
    rep = subprocess.run([sys.executable, "-m", "clfluid", "report", str(out)], cwd=REPO, capture_output=True,
                         text=True, timeout=120)
    assert rep.returncode == 0, rep.stderr
    assert "## Validation: check" in rep.stdout and (out / "check" / "validation.md").is_file()


def test_frames_an_input_lacks_are_missing_not_scored(case):
    short = _run(case["root"] / "short", case["d1"][:4], "simulation")
    rec = validate({**case["inputs"], "first": [short]}, {}, case["root"] / "check")
    c = rec["candidates"]
    assert c["D1"]["per_frame"]["image_l1"][4:] == [None, None]
    assert c["cross-fade"]["per_frame"]["image_l1"][4:] == [None, None]
    assert rec["mass_loss_floor"]["per_frame"][4:] == [None, None]
    assert c["exact"]["per_frame"]["image_l1"] == [0.0] * N       # the interpolation has them all
