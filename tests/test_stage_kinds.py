"""Stage kinds come from one registry: a toy kind registered here runs through the plan and the
runner untouched; the stage order is graphlib's; the layers import downwards only."""

import ast
import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from clfluid.config.loader import ConfigError
from clfluid.experiment.kinds import KINDS, StageKind, register, stage_inputs
from clfluid.experiment.plan import load_plan
from clfluid.experiment.runner import run_experiment

REPO = Path(__file__).resolve().parents[1]


class Tally(StageKind):
    """A toy kind: writes how many words its inputs wrote plus its own ``options.words``."""

    name = "tally"
    input_kinds = ("tally",)
    lists_files = True

    def run(self, stage, plan, rt, *, resume, progress):
        words = list((stage.spec.options or {}).get("words", []))
        for folders in stage_inputs(plan, stage).values():
            for f in folders:
                words += (f / "words.txt").read_text().split()
        stage.folder.mkdir(parents=True, exist_ok=True)
        (stage.folder / "words.txt").write_text(" ".join(words))
        return {"files": [str(stage.folder / "words.txt")], "count": len(words)}


@pytest.fixture
def tally():
    kind = register(Tally())
    yield kind
    del KINDS["tally"]


def write(tmp_path, text):
    path = tmp_path / "exp.yaml"
    path.write_text(textwrap.dedent(text))
    return path


TOY = """
name: toy
stages:
  last:
    kind: tally
    inputs: {src: [first, middle]}
    options: {words: [c]}
  middle:
    kind: tally
    inputs: {src: first}
    options: {words: [b]}
  first:
    kind: tally
    options: {words: [a]}
"""


def test_a_registered_kind_runs_through_plan_and_runner(tmp_path, tally, rt):
    exp = write(tmp_path, TOY)
    plan = load_plan(exp, out=tmp_path / "out")
    assert list(plan.stages) == ["first", "middle", "last"]
    rec = run_experiment(plan, rt, progress=False, log=lambda *_: None)
    assert (tmp_path / "out" / "last" / "words.txt").read_text().split() == ["c", "a", "b", "a"]
    assert rec["runs"]["last"]["count"] == 4 and rec["runs"]["last"]["status"] == "complete"
    stored = json.loads((tmp_path / "out" / "experiment.json").read_text())
    assert stored["stages"]["middle"]["kind"] == "tally"
    lines = []
    run_experiment(load_plan(exp, out=tmp_path / "out"), rt, progress=False, log=lines.append)
    assert all("up to date" in line for line in lines), lines
    changed = load_plan(exp, out=tmp_path / "out", overrides=["first.stage.options.words=[z]"])
    lines = []
    run_experiment(changed, rt, progress=False, log=lines.append)
    assert (tmp_path / "out" / "last" / "words.txt").read_text().split() == ["c", "z", "b", "z"]


def test_an_unknown_kind_names_the_registered_ones(tmp_path):
    exp = write(tmp_path, TOY)
    with pytest.raises(ConfigError, match=r"stages.last.kind.*'simulate'.*got 'tally'"):
        load_plan(exp)


def test_a_cycle_names_its_stages(tmp_path, tally):
    exp = write(tmp_path, TOY.replace("kind: tally\n    options: {words: [a]}",
                                      "kind: tally\n    inputs: {src: last}\n    options: {words: [a]}"))
    with pytest.raises(ConfigError, match="dependency cycle") as info:
        load_plan(exp)
    assert "first -> last -> first" in str(info.value) or "last -> first -> last" in str(info.value)


# --- layers ---------------------------------------------------------------------------------


def imported_modules(path: Path) -> set[str]:
    """Every module a file imports, at the top or inside a function."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
    return found


def package_imports(folder: str) -> dict[str, set[str]]:
    return {str(p.relative_to(REPO)): imported_modules(p) for p in (REPO / folder).rglob("*.py")}


LAYERS = {  # a package -> what it may not import (anything above it)
    "paper_figures": ("clfluid.experiment", "clfluid.cli"),
    "clfluid/validation": ("clfluid.experiment", "clfluid.cli", "paper_figures"),
    "clfluid/sim": ("clfluid.deform", "clfluid.render", "clfluid.experiment", "clfluid.cli", "paper_figures"),
    "clfluid/deform": ("clfluid.render", "clfluid.experiment", "clfluid.cli", "paper_figures"),
    "clfluid/render": ("clfluid.experiment", "clfluid.cli", "paper_figures"),
    "clfluid/cl": ("clfluid.sim", "clfluid.deform", "clfluid.render", "clfluid.io", "clfluid.experiment",
                   "clfluid.cli", "paper_figures"),
}


@pytest.mark.parametrize("folder", sorted(LAYERS))
def test_layers_import_downwards_only(folder):
    bad = [(f, m) for f, mods in package_imports(folder).items() for m in mods
           if any(m == up or m.startswith(up + ".") for up in LAYERS[folder])]
    assert not bad, bad


@pytest.mark.parametrize("first, never", [("paper_figures", "clfluid.experiment"),
                                          ("clfluid.experiment.runner", "paper_figures"),
                                          ("clfluid.cl.checks", "clfluid.sim")])
def test_importing_one_package_does_not_load_the_other(first, never):
    code = f"import sys, {first}; print(sorted(m for m in sys.modules if m == {never!r} or m.startswith({never!r} + '.')))"
    res = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "[]", res.stdout
