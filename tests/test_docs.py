"""Every command and YAML file shown in README.md and docs/*.md runs.

The pages are read as a user would follow them: the fenced blocks of each page in order,
from the repository root of a scratch copy (its own ``experiments/`` and ``runs/``).

* ``bash`` blocks: each line is a command. ``.venv/bin/clfluid`` and ``.venv/bin/python``
  become this interpreter's ``python -m clfluid`` / ``python``; the set-up steps of the
  quick start (``python3 -m venv``, ``pip install``) are stood in for by the installed
  test environment, and the test command is checked against ``.ci/run`` rather than run
  inside the tests. A command whose comment says ``full size`` or ``slow`` runs only with
  ``-m slow``; by default its arguments are parsed by the CLI and its files checked.
* ``yaml`` blocks: the first line is a comment naming the file (``# experiments/x.yaml``);
  the block is written there and loaded through the loader its keys call for
  (experiment, simulation, interpolation or render), then later commands use it.
* ``python`` blocks run as scripts.
* ``text`` blocks are shown output or layout and are not run; any other language fails.

The README's page runs first: it makes ``runs/wind_smoke-quick``, which the docs pages
read through a link in their own scratch copies. New pages in ``docs/`` are picked up
as they are added, and must be listed in ``docs/README.md``.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
DOCS = sorted((REPO / "docs").glob("*.md"))
FENCE = re.compile(r"^```([^\n`]*)\n(.*?)^```[ \t]*$", re.M | re.S)
LANGUAGES = {"bash", "yaml", "python", "text"}
SLOW_MARKS = ("full size", "slow")
TIMEOUT = 900


def fenced_blocks(page: Path):
    """``(language, text, line number)`` of every fenced block of ``page``."""
    text = page.read_text()
    return [(m.group(1).strip().split(" ")[0], m.group(2), text.count("\n", 0, m.start()) + 1)
            for m in FENCE.finditer(text)]


def commands(block: str):
    """``(line, words, slow)`` for each command line of a bash block."""
    out = []
    for line in block.replace("\\\n", " ").splitlines():
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        words = shlex.split(line, comments=True)
        comment = line[len(line.split("#")[0]):] if "#" in line else ""
        out.append((line.strip(), words, any(m in comment for m in SLOW_MARKS)))
    return out


def split_and(words):
    parts, cur = [], []
    for w in words:
        if w == "&&":
            parts.append(cur)
            cur = []
        else:
            cur.append(w)
    return parts + [cur]


def is_setup(argv) -> bool:
    return argv[:3] == ["python3", "-m", "venv"] or argv[:2] in ([".venv/bin/pip", "install"], ["pip", "install"])


def to_process(argv):
    """The environment additions and the argv this test runs for a documented command."""
    env = {}
    while argv and re.fullmatch(r"[A-Z_][A-Z0-9_]*=.*", argv[0]):
        key, value = argv[0].split("=", 1)
        env[key] = value
        argv = argv[1:]
    if argv[0] in (".venv/bin/clfluid", "clfluid"):
        return env, [sys.executable, "-m", "clfluid", *argv[1:]]
    if argv[0] in (".venv/bin/python", "python", "python3"):
        return env, [sys.executable, *argv[1:]]
    raise AssertionError(f"don't know how to run {shlex.join(argv)!r}: document clfluid or python commands")


def ci_command() -> str:
    lines = [ln for ln in (REPO / ".ci" / "run").read_text().splitlines() if ln.strip() and not ln.startswith(("#", "set ", "cd "))]
    assert len(lines) == 1, f".ci/run: expected one command after the set-up lines, got {lines}"
    return lines[0].strip()


def load_yaml_file(path: Path, sandbox: Path):
    """Load ``path`` through the project's loader for what it holds."""
    from clfluid.config.interpolation import load_interpolation_config
    from clfluid.config.render import load_render_config
    from clfluid.config.simulation import load_simulation_config
    from clfluid.experiment.plan import load_plan

    data = yaml.safe_load(path.read_text())
    assert isinstance(data, dict), f"{path}: expected a mapping"
    if "stages" in data:
        return load_plan(path, out=sandbox / "runs" / "loaded")
    if "grid" in data:
        return load_simulation_config(path)
    if {"inputs", "centre_lines", "deformation", "t", "speed"} & set(data):
        return load_interpolation_config(path)
    return load_render_config(path)


def check_parses(argv, where):
    """A command not run here: the CLI must accept its arguments and its input files exist."""
    from clfluid.cli.main import _parser

    if argv[:3] != [sys.executable, "-m", "clfluid"]:
        return
    try:
        args = _parser().parse_args(argv[3:])
    except SystemExit as exc:
        raise AssertionError(f"{where}: the CLI refuses the arguments of {shlex.join(argv[3:])!r}") from exc
    for name in ("config", "experiment"):
        value = getattr(args, name, None)
        if value:
            assert (REPO / value).is_file(), f"{where}: {value} does not exist"


def run_page(page: Path, sandbox: Path, *, slow: bool):
    """Follow ``page`` in ``sandbox``: write its YAML files, run its commands and scripts."""
    rel = page.relative_to(REPO)
    blocks = fenced_blocks(page)
    for lang, text, line in blocks:
        where = f"{rel}:{line}"
        assert lang in LANGUAGES, f"{where}: fenced block language {lang!r}, expected one of {sorted(LANGUAGES)}"
        if lang == "yaml":
            first = text.splitlines()[0] if text.strip() else ""
            m = re.match(r"#\s*(\S+\.ya?ml)\b", first)
            assert m, f"{where}: a YAML block starts with a comment naming its file, got {first!r}"
            target = sandbox / m.group(1)
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_text(text)
            load_yaml_file(target, sandbox)
        elif lang == "python":
            script = sandbox / f"_block_{rel.stem}_{line}.py"
            script.write_text(text)
            res = subprocess.run([sys.executable, str(script)], cwd=sandbox, capture_output=True, text=True,
                                 timeout=TIMEOUT)
            assert res.returncode == 0, f"{where}: python block failed\n{text}\nstdout:\n{res.stdout[-3000:]}\nstderr:\n{res.stderr[-3000:]}"
        elif lang == "bash":
            for shown, words, is_slow in commands(text):
                for argv in split_and(words):
                    if is_setup(argv):
                        continue     # the installed test environment stands in for the set-up
                    env, proc = to_process(argv)
                    if proc[1:3] == ["-m", "pytest"]:
                        assert shown == ci_command() or shown.endswith(ci_command()), (
                            f"{where}: the test command {shown!r} differs from .ci/run's {ci_command()!r}")
                        continue     # the suite does not run itself
                    if is_slow and not slow:
                        check_parses(proc, where)
                        continue
                    res = subprocess.run(proc, cwd=sandbox, capture_output=True, text=True, timeout=TIMEOUT,
                                         env={**os.environ, **env})
                    assert res.returncode == 0, (f"{where}: `{shown}` exited {res.returncode}\nstdout:\n"
                                                 f"{res.stdout[-3000:]}\nstderr:\n{res.stderr[-3000:]}")


def make_sandbox(root: Path) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    shutil.copytree(REPO / "experiments", root / "experiments")
    (root / "runs").mkdir()
    return root


@pytest.fixture(scope="module")
def readme_sandbox(tmp_path_factory):
    """A scratch root where the README has been followed (the quick start's outputs)."""
    box = make_sandbox(tmp_path_factory.mktemp("readme"))
    run_page(README, box, slow=False)
    return box


def test_readme_commands_and_snippets_run(readme_sandbox):
    out = readme_sandbox / "runs" / "wind_smoke-quick"
    for name in ("fig1_overview/overview.png", "fig2_deformation/deformation.png", "fig3_strips/strip.png",
                 "inputs_strips/strip.png", "compare/compare.png", "timing/timing.md", "timing/timing.png"):
        assert (out / name).is_file(), f"README's list of written files: {name} missing"
    # the README lists every figure and report stage the quick run writes
    text = README.read_text()
    for stage in (p.parent.name for p in out.glob("*/stage.json")):
        if (out / stage / "run.json").is_file() or stage.startswith("render_"):
            continue
        assert f"`{stage}/" in text, f"README: the output folder {stage}/ is not listed"


def test_the_readme_quick_start_is_two_commands_and_ci_runs_the_second():
    blocks = [b for b in fenced_blocks(README) if b[0] == "bash"][:2]
    first, second = ([c for c in commands(text)] for _, text, _ in blocks)
    assert len(first) == 1 and len(second) == 1
    assert first[0][0] == ("python3 -m venv .venv && .venv/bin/pip install . && "
                           ".venv/bin/clfluid run experiments/wind_smoke.yaml --quick")
    assert second[0][0] == ci_command()


@pytest.mark.parametrize("page", DOCS, ids=[p.name for p in DOCS])
def test_docs_commands_and_snippets_run(page, readme_sandbox, tmp_path):
    box = make_sandbox(tmp_path / "root")
    (box / "runs" / "wind_smoke-quick").symlink_to(readme_sandbox / "runs" / "wind_smoke-quick")
    run_page(page, box, slow=False)


def test_every_docs_page_is_listed_and_links_resolve():
    index = (REPO / "docs" / "README.md").read_text()
    for page in DOCS:
        if page.name != "README.md":
            assert f"({page.name})" in index, f"docs/README.md does not list {page.name}"
    for page in [README, *DOCS]:
        text = FENCE.sub("", page.read_text())
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text):
            if "://" in target:
                continue
            assert (page.parent / target).exists(), f"{page.relative_to(REPO)}: link to {target} is broken"


def test_no_page_names_a_path_of_one_machine():
    for page in [README, *DOCS, *sorted((REPO / "experiments").rglob("*.yaml"))]:
        text = page.read_text()
        for bad in ("/work/", "/tmp/", "/root/", "/home/"):
            assert bad not in text, f"{page.relative_to(REPO)} names {bad}"


def test_the_runner_finds_blocks_and_marks_slow_commands():
    cmds = commands(".venv/bin/clfluid bench sim   # full size\nX=1 .venv/bin/clfluid devices\n# a comment\n")
    assert [c[2] for c in cmds] == [True, False]
    assert to_process(cmds[1][1]) == ({"X": "1"}, [sys.executable, "-m", "clfluid", "devices"])
    assert split_and(["a", "&&", "b", "c"]) == [["a"], ["b", "c"]]
    with pytest.raises(AssertionError, match="don't know how to run"):
        to_process(["rm", "-rf", "runs"])


@pytest.mark.slow
@pytest.mark.parametrize("page", [README, *DOCS], ids=["README.md", *(p.name for p in DOCS)])
def test_every_command_runs_at_full_size(page, tmp_path):
    box = make_sandbox(tmp_path / "root")
    if page != README:
        run_page(README, box, slow=False)
    run_page(page, box, slow=True)


@pytest.mark.slow
def test_the_quick_start_runs_verbatim_in_a_fresh_copy(tmp_path):
    files = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True, check=True).stdout.split()
    for f in files:
        (tmp_path / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / f, tmp_path / f)
    (_, text, _) = [b for b in fenced_blocks(README) if b[0] == "bash"][0]
    (shown, _, _), = commands(text)
    res = subprocess.run(["bash", "-c", shown], cwd=tmp_path, capture_output=True, text=True, timeout=3600)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert (tmp_path / "runs" / "wind_smoke-quick" / "timing" / "timing.md").is_file()
