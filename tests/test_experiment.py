"""The experiment runner: plans checked before any work, stages skipped when up to date and
re-run when they (or what they read) change, Ctrl-C resumed to the same outputs."""

import json
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from clfluid.config.loader import ConfigError
from clfluid.experiment.plan import load_plan
from paper_figures.common import figure_words, method_label

REPO = Path(__file__).resolve().parents[1]
SIM = REPO / "experiments" / "simulations" / "wind_paper.yaml"
INTERP = REPO / "experiments" / "interpolations" / "wind_smoke_paper.yaml"
TINY = ["--set", "simulate.grid.resolution=[24, 24, 12]", "--set", "simulate.grid.cell_size=0.04",
        "--set", "simulate.time.dt=0.08", "--set", "simulate.time.steps=8"]

EXPERIMENT = f"""
name: tiny
stages:
  calm:
    kind: simulate
    config: {SIM}
    set: {{wind.strength: {{kind: constant, value: 0.0}}}}
  windy:
    kind: simulate
    config: {SIM}
    set: {{wind.strength: {{kind: constant, value: 0.6}}}}
  interp:
    kind: interpolate
    config: {INTERP}
    inputs: {{first: calm, second: windy}}
  fig1:
    kind: figure
    figure: overview
    inputs: {{first: calm, second: windy, interpolation: interp}}
    options: {{t: 0.5}}
  fig2:
    kind: figure
    figure: deformation
    inputs: {{first: calm, interpolation: interp}}
  timing:
    kind: report
    inputs: {{inputs: [calm, windy], interpolation: interp}}
    options: {{paper_s: {{inputs: 367, interpolation: 40}}}}
"""


def clfluid(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "clfluid", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=timeout)


def write(tmp_path, text, name="exp.yaml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def detail(res):
    return f"exit {res.returncode}\nstdout:\n{res.stdout[-3000:]}\nstderr:\n{res.stderr[-3000:]}"


def run_experiment(tmp, text, *args, timeout=600):
    """Write experiment ``text`` into folder ``tmp`` and run it whole into ``tmp/out`` (``args``:
    more options, e.g. TINY); it must succeed. Returns the file and the output folder."""
    exp = write(tmp, text)
    out = tmp / "out"
    res = clfluid("run", str(exp), "--out", str(out), "--no-progress", *args, timeout=timeout)
    assert res.returncode == 0, detail(res)
    return exp, out


# --- the plan ------------------------------------------------------------------------------


def test_plan_orders_stages_by_dependency_and_hashes_cascade(tmp_path):
    exp = write(tmp_path, EXPERIMENT)
    plan = load_plan(exp, out=tmp_path / "o")
    order = list(plan.stages)
    for a, b in [("calm", "interp"), ("windy", "interp"), ("interp", "fig1"), ("interp", "timing")]:
        assert order.index(a) < order.index(b)
    base = {n: s.hash for n, s in plan.stages.items()}
    changed = load_plan(exp, out=tmp_path / "o", overrides=["windy.wind.strength.value=0.5"])
    new = {n: s.hash for n, s in changed.stages.items()}
    assert new["calm"] == base["calm"]                       # untouched upstream keeps its hash
    for n in ("windy", "interp", "fig1", "fig2", "timing"):  # the change and everything downstream
        assert new[n] != base[n], n
    # the output folder does not enter the hashes: moving a run keeps it up to date
    moved = load_plan(exp, out=tmp_path / "elsewhere")
    assert {n: s.hash for n, s in moved.stages.items()} == base
    assert plan.order(["fig2"]) == [plan.stages[n] for n in order if n in ("calm", "windy", "interp", "fig2")]


def test_kind_overrides_reach_every_stage_of_that_kind(tmp_path):
    plan = load_plan(write(tmp_path, EXPERIMENT), out=tmp_path / "o", overrides=TINY[1::2])
    for n in ("calm", "windy"):
        assert plan.stages[n].config.grid.resolution == (24, 24, 12)
        assert plan.stages[n].config.time.steps == 8
    assert plan.stages["calm"].config.wind.strength.value == 0.0
    assert plan.stages["windy"].config.wind.strength.value == 0.6
    # the interpolation reads its inputs from the stage folders, not from paths in its YAML
    assert plan.stages["interp"].config.inputs.first == str(tmp_path / "o" / "calm")


@pytest.mark.parametrize("edit, key, words", [
    (lambda t: t.replace("second: windy}", "second: gale}"), "stages.interp.inputs.second", "'gale', which does not exist"),
    (lambda t: t.replace("inputs: {first: calm, second: windy}", "inputs: {first: calm, second: fig1}"),
     "stages.", "dependency cycle"),
    (lambda t: t.replace("kind: report", "kind: report\n    colour: red"), "stages.timing.colour", "unknown key"),
    (lambda t: t.replace(f"config: {INTERP}", "config: nowhere.yaml"), "stages.interp.config", "file not found"),
    (lambda t: t.replace("inputs: {first: calm, second: windy, interpolation", "inputs: {first: timing, second: windy, interpolation"),
     "stages.fig1.inputs.first", "a figure stage reads simulate or interpolate or render or validate or family_study or budget_study stages; 'timing' is a report stage"),
    (lambda t: t.replace("  calm:\n", "  render:\n").replace("calm,", "render,").replace("first: calm", "first: render"),
     "stages.render", "named like a stage kind"),
    (lambda t: t.replace("set: {wind.strength: {kind: constant, value: 0.0}}", "set: {time.dt: soon}"),
     "time.dt", "stage 'calm'"),
])
def test_bad_experiment_files_fail_before_any_work(tmp_path, edit, key, words):
    exp = write(tmp_path, edit(textwrap.dedent(EXPERIMENT)))
    out = tmp_path / "out"
    res = clfluid("run", str(exp), "--out", str(out), "--no-progress", timeout=60)
    assert res.returncode == 2, detail(res)
    assert key in res.stderr and words in res.stderr, res.stderr
    assert str(exp) in res.stderr or "nowhere.yaml" in res.stderr
    assert "Traceback" not in res.stderr
    assert not out.exists()


def test_bad_overrides_name_the_target(tmp_path):
    exp = write(tmp_path, EXPERIMENT)
    with pytest.raises(ConfigError, match="'storm'.*neither a stage"):
        load_plan(exp, overrides=["storm.time.steps=3"])
    with pytest.raises(ConfigError, match="time.steps"):
        load_plan(exp, overrides=["simulate.time.steps=-1"])
    with pytest.raises(ConfigError, match="fig1.stage.KEY"):
        load_plan(exp, overrides=["fig1.frame=3"])
    with pytest.raises(ConfigError, match="unknown stage 'nope'"):
        load_plan(exp).order(["nope"])
    # --stages and --force name a stage alike: the option, the name, the stages there are
    from clfluid.experiment.runner import run_experiment

    plan = load_plan(exp)
    for option, call in (("--stages", lambda: plan.order(["nope"])),
                         ("--force", lambda: run_experiment(plan, None, force=["nope"]))):
        with pytest.raises(ConfigError) as err:
            call()
        text = str(err.value)
        assert option in text and "unknown stage 'nope'" in text and ", ".join(plan.stages) in text, text


# --- running --------------------------------------------------------------------------------


def _mtimes(out):
    return {p.relative_to(out).as_posix(): p.stat().st_mtime_ns for p in out.rglob("*")
            if p.is_file() and p.name != "experiment.json"}


def test_run_skips_what_is_up_to_date_and_reruns_what_changed(tmp_path):
    exp = write(tmp_path, EXPERIMENT)
    out = tmp_path / "out"
    res = clfluid("run", str(exp), "--out", str(out), "--no-progress", *TINY)
    assert res.returncode == 0, detail(res)
    for f in ("calm/run.json", "windy/frames/density_0007.exr", "interp/run.json", "fig1/overview.png",
              "fig2/deformation.png", "timing/timing.md", "timing/timing.png"):
        assert (out / f).is_file(), f
    rec = json.loads((out / "experiment.json").read_text())
    assert all(r["status"] == "complete" and r["wall_s"] > 0 for r in rec["runs"].values())
    prov = rec["provenance"]
    assert prov["clfluid"] and prov["pyopencl"] and "PoCL" in prov["device"]["platform_version"]
    assert "git_revision" in prov
    stage = json.loads((out / "interp" / "stage.json").read_text())
    assert stage["hash"] == rec["stages"]["interp"]["hash"] and stage["provenance"]["device"]

    # the figure's own check: recomputing the blend from the saved inputs with the NumPy
    # reference gives the frame the OpenCL interpolation wrote
    check = json.loads((out / "fig1" / "overview.json").read_text())
    assert check["max_abs_difference_recomputed_vs_saved"] < 1e-4 * max(1.0, check["saved_frame_max_density"])
    assert json.loads((out / "fig2" / "deformation.json").read_text())["max_control_point_landing_error_cells"] < 1e-3
    # the overview's title names the method the interpolation ran (here the paper's)
    label = method_label(json.loads((out / "interp" / "run.json").read_text()))
    assert label.startswith("The paper's method") and label in figure_words(out / "fig1" / "overview.png")

    before = _mtimes(out)
    again = clfluid("run", str(exp), "--out", str(out), "--no-progress", *TINY)
    assert again.returncode == 0, detail(again)
    assert again.stdout.count("up to date") == 6, again.stdout
    assert _mtimes(out) == before

    forced = clfluid("run", str(exp), "--out", str(out), "--no-progress", *TINY, "--force", "calm")
    assert forced.returncode == 0, detail(forced)
    ran = {line.split(":")[0].split()[-1] for line in forced.stdout.splitlines() if ": running" in line}
    assert ran == {"calm", "interp", "fig1", "fig2", "timing"}      # calm and what reads it
    before = _mtimes(out)

    changed = clfluid("run", str(exp), "--out", str(out), "--no-progress", *TINY,
                      "--set", "windy.wind.strength.value=0.4")
    assert changed.returncode == 0, detail(changed)
    assert "simulate calm: up to date" in changed.stdout
    after = _mtimes(out)
    assert after["calm/frames/density_0000.exr"] == before["calm/frames/density_0000.exr"]
    for f in ("windy/frames/density_0000.exr", "interp/frames/density_0000.exr", "fig1/overview.png",
              "timing/timing.md"):
        assert after[f] != before[f], f
    assert json.loads((out / "windy" / "run.json").read_text())["config"]["wind"]["strength"]["value"] == 0.4


def test_report_sums_the_stages_records(tmp_path):
    exp = write(tmp_path, EXPERIMENT)
    out = tmp_path / "out"
    res = clfluid("run", str(exp), "--out", str(out), "--no-progress", "--stages", "timing", *TINY)
    assert res.returncode == 0, detail(res)
    assert not (out / "fig1").exists()                         # --stages ran only what timing needs
    table = json.loads((out / "timing" / "timing.json").read_text())
    rows = {r["role"]: r for r in table["rows"]}
    sims = [json.loads((out / n / "run.json").read_text())["timings"] for n in ("calm", "windy")]
    interp = json.loads((out / "interp" / "run.json").read_text())["timings"]
    assert rows["inputs"]["compute_s"] == pytest.approx(sum(t["simulate_s"] for t in sims))
    assert rows["inputs"]["io_s"] == pytest.approx(sum(t["frame_io_s"] for t in sims))
    assert rows["interpolation"]["compute_s"] == pytest.approx(interp["compute_s"])
    stages = {n: json.loads((out / n / "stage.json").read_text()) for n in ("calm", "windy", "interp")}
    # the kernels' compilation is timed apart and kept out of the walls the report compares:
    # inside a simulation's stage (its warm-up steps), before an interpolation's
    compile_s = {n: t["compile_s"] for n, t in zip(("calm", "windy"), sims)}
    assert all(c > 0 for c in compile_s.values()) and stages["interp"]["warmup_s"] > 0
    walls = {n: st["wall_s"] - compile_s.get(n, 0.0) for n, st in stages.items()}
    assert rows["inputs"]["wall_s"] == pytest.approx(walls["calm"] + walls["windy"])
    assert rows["inputs"]["compile_s"] == pytest.approx(sum(compile_s.values()))
    assert rows["interpolation"]["compile_s"] == pytest.approx(stages["interp"]["warmup_s"])
    assert rows["inputs"]["over_interpolation"] == pytest.approx(rows["inputs"]["wall_s"] / walls["interp"])
    assert rows["interpolation"]["paper_over_ours"] == pytest.approx(40 / walls["interp"])
    assert rows["inputs"]["paper_over_interpolation"] == pytest.approx(367 / 40)
    rep = clfluid("report", str(out))
    assert rep.returncode == 0, detail(rep)
    assert "| the input simulations, together | calm, windy |" in rep.stdout and "367.0 s" in rep.stdout
    assert "Kept out of the table: OpenCL kernel compilation" in rep.stdout
    # every figure stage can be drawn from the saved outputs, even those `run` skipped
    figs = clfluid("figures", str(out), "--to", str(tmp_path / "copies"))
    assert figs.returncode == 0, detail(figs)
    assert sorted(p.name for p in (tmp_path / "copies").iterdir()) == [
        "tiny_fig1.png", "tiny_fig2.png", "tiny_timing.png"]


def test_figures_need_saved_outputs(tmp_path):
    exp = write(tmp_path, EXPERIMENT)
    res = clfluid("figures", str(exp), "--out", str(tmp_path / "never"))
    assert res.returncode == 2 and "clfluid run" in res.stderr and "Traceback" not in res.stderr, detail(res)
    res = clfluid("figures", str(tmp_path))
    assert res.returncode == 2 and "experiment.json" in res.stderr, detail(res)


def test_ctrl_c_in_a_simulation_stage_resumes_to_the_uninterrupted_outputs(tmp_path):
    from clfluid.io.frames import list_frames, read_frame

    exp = write(tmp_path, EXPERIMENT)
    long = [*TINY[:-2], "--set", "simulate.time.steps=40", "--set", "simulate.output.checkpoint_every=4"]
    whole = clfluid("run", str(exp), "--out", str(tmp_path / "whole"), "--no-progress", "--stages", "interp", *long)
    assert whole.returncode == 0, detail(whole)

    out = tmp_path / "cut"
    proc = subprocess.Popen([sys.executable, "-m", "clfluid", "run", str(exp), "--out", str(out), "--no-progress",
                             "--stages", "interp", *long], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    deadline = time.monotonic() + 120
    while not (out / "calm" / "frames" / "density_0005.exr").exists():
        assert proc.poll() is None and time.monotonic() < deadline, "the run ended before it could be interrupted"
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    if proc.returncode == 0:
        pytest.skip("the run finished before the interrupt arrived")
    assert proc.returncode == 130, err
    rec = json.loads((out / "experiment.json").read_text())
    assert rec["runs"]["calm"]["status"] == "interrupted"
    assert not (out / "interp").exists()

    res = clfluid("run", str(exp), "--out", str(out), "--no-progress", "--stages", "interp", *long)
    assert res.returncode == 0, detail(res)
    assert "simulate calm: resuming" in res.stdout
    for stage in ("calm", "windy", "interp"):
        a, b = list_frames(tmp_path / "whole" / stage), list_frames(out / stage)
        assert len(a) == len(b) == 40
        for fa, fb in zip(a, b):
            np.testing.assert_array_equal(read_frame(fa).density, read_frame(fb).density)


def test_inputs_of_different_grids_are_refused_when_the_plan_is_made(tmp_path):
    exp = write(tmp_path, EXPERIMENT)
    out = tmp_path / "o"
    res = clfluid("run", str(exp), "--out", str(out), "--no-progress", *TINY,
                  "--set", "windy.grid.resolution=[30, 30, 15]")
    assert res.returncode == 2, detail(res)
    assert "stages.interp.inputs" in res.stderr and "grids differ" in res.stderr, res.stderr
    assert "'calm' simulates grid.resolution [24, 24, 12]" in res.stderr, res.stderr
    assert "'windy' simulates grid.resolution [30, 30, 15]" in res.stderr, res.stderr
    assert not out.exists() and "Traceback" not in res.stderr        # nothing ran
    load_plan(exp, out=out, overrides=TINY[1::2])                     # one grid: accepted


def test_list_shows_every_stage_with_its_folder_in_aligned_columns(tmp_path):
    exp = REPO / "experiments" / "wind_smoke.yaml"     # holds render_interp_paper, the longest name
    res = clfluid("run", str(exp), "--quick", "--out", str(tmp_path / "o"), "--list")
    assert res.returncode == 0, detail(res)
    assert not (tmp_path / "o").exists()                 # --list runs nothing
    plan = load_plan(exp, out=tmp_path / "o", quick=True)
    rows = {line.split()[0]: line for line in res.stdout.splitlines() if line[:1] != " "}
    assert set(plan.stages) <= set(rows), res.stdout
    for column in ("hash", "folder"):
        starts = set()
        for name, st in plan.stages.items():
            value = st.hash if column == "hash" else str(st.folder)
            assert value in rows[name], f"{name}: no {column} {value} in {rows[name]!r}"
            starts.add(rows[name].index(value))
        assert len(starts) == 1, f"the {column} column starts at {sorted(starts)}:\n{res.stdout}"


def test_a_bad_render_frame_range_is_refused_with_the_stage_key():
    exp = REPO / "experiments" / "wind_smoke.yaml"
    with pytest.raises(ConfigError, match=r"stages.render_calm.frames'.*a:b:step.*'abc'"):
        load_plan(exp, overrides=["render_calm.stage.frames=abc"])
