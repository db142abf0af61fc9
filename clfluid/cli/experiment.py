"""``clfluid run``, ``clfluid figures`` and ``clfluid report``: experiments end to end."""

from __future__ import annotations

import argparse
import math
import shutil
import sys
from pathlib import Path

from clfluid.cl import get_runtime
from clfluid.cli.command_line import command_line
from clfluid.errors import Interrupted

RUN_HELP = """\
Run the stages of an experiment file in dependency order: simulations, the interpolation,
renders, figures and the timing report. Each stage writes OUT/STAGE; a stage whose resolved
config (and everything it reads) is unchanged since it last completed is skipped, and a
changed stage re-runs everything downstream (the hash covers configs, not clfluid's code:
use --force after changing the code). Ctrl-C stops a simulation after its current
step; running the same command again resumes it.
"""

RUN_EPILOG = """\
overrides (--set, repeatable): TARGET.KEY=VALUE, TARGET a stage name or a stage kind
(simulate, interpolate, render) for all stages of that kind; KEY a dotted key of the stage's
own config; TARGET.stage.KEY changes the stage entry itself (e.g. render_interp.stage.frames=0:40:4).

examples:
  clfluid run experiments/wind_smoke.yaml --quick
  clfluid run experiments/wind_smoke.yaml --stages fig3_strips
  clfluid run experiments/locomotive.yaml --set simulate.time.steps=60 --out runs/loco60
  clfluid run experiments/wind_family.yaml --quick --workers 2
"""


def add_parsers(sub, add_device):
    r = sub.add_parser("run", help="run an experiment file (simulations -> interpolation -> renders -> figures -> report)",
                       description=RUN_HELP, epilog=RUN_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    r.add_argument("experiment", help="experiment YAML (see experiments/*.yaml; the format: docs/experiments.md)")
    _add_location(r)
    r.add_argument("--stages", nargs="+", default=None, metavar="STAGE",
                   help="run only these stages and what they need (default: all)")
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="TARGET.KEY=VALUE",
                   help="override a stage config value (repeatable); see below")
    r.add_argument("--force", nargs="*", default=None, metavar="STAGE",
                   help="re-run these stages (and what depends on them) even if up to date, e.g. after changing "
                        "clfluid's code; no names: every selected stage")
    r.add_argument("--list", action="store_true", help="print the stages, their order, hashes and state; run nothing")
    r.add_argument("--print-config", action="store_true",
                   help="print the resolved config of each stage named by --stages (default: every stage with a "
                        "config), overrides applied, as YAML documents that `clfluid simulate`, `interpolate` "
                        "or `render --config` take; run and write nothing")
    r.add_argument("--no-progress", action="store_true", help="no progress bars")
    dask = r.add_mutually_exclusive_group()
    dask.add_argument("--workers", type=int, default=None, metavar="N",
                      help="run the stages on a local Dask cluster of N worker processes (1 thread each), "
                           "each stage as soon as what it reads is done (needs pip install 'clfluid[dask]')")
    dask.add_argument("--scheduler", default=None, metavar="ADDRESS",
                      help="run the stages on the Dask cluster whose scheduler is at ADDRESS "
                           "(e.g. tcp://10.0.0.5:8786); see docs/dask.md")
    r.add_argument("--connect-timeout", type=_seconds, default=10.0, metavar="SECONDS",
                   help="with --scheduler: how long to wait for the scheduler to answer before giving up "
                        "(default 10)")
    add_device(r)

    f = sub.add_parser("figures", help="redraw the figures of experiments from their saved outputs",
                       description="Redraw every figure and report stage of the given experiments from saved "
                                   "outputs only (nothing is simulated or rendered). Each argument is an experiment "
                                   "YAML (its output folder is found as `clfluid run` would, honouring --quick and "
                                   "--out) or an experiment output folder (holding experiment.json).",
                       epilog="example: clfluid figures experiments/wind_smoke.yaml --quick --to paper_figures/images",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    f.add_argument("targets", nargs="+", metavar="EXPERIMENT_OR_RUN_DIR")
    _add_location(f)
    f.add_argument("--to", default=None, metavar="DIR",
                   help="also copy each PNG to DIR/EXPERIMENT_STAGE.png (e.g. paper_figures/images)")

    p = sub.add_parser("report", help="write the timing and validation tables of an experiment run",
                       description="Write OUT/STAGE/timing.md, timing.json and timing.png for each report stage of "
                                   "an experiment output folder, from the stages' saved run.json and stage.json, "
                                   "and OUT/STAGE/validation.md and validation_table.json for each validate stage, "
                                   "from its saved validation.json; print the tables.",
                       epilog="example: clfluid report runs/wind_smoke-quick")
    p.add_argument("run_dir", metavar="RUN_DIR", help="an experiment output folder (holding experiment.json)")


def _seconds(text: str) -> float:
    """--connect-timeout's value: a positive number of seconds."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number of seconds, got {text!r}")
    return value


def _add_location(p):
    p.add_argument("--quick", action="store_true", help="apply the experiment's `quick` overrides (small: under a minute on 2 cores)")
    p.add_argument("--out", default=None, help="output folder (default: runs/NAME, runs/NAME-quick with --quick)")


def run(args) -> int:
    # here, not at the top (and so in the functions below): `clfluid --help` imports this
    # module for add_parsers, and the experiment layer costs 0.3 s of import (PyYAML, the
    # configs, every stage kind), the config loader alone 0.05 s, io.run_folder 0.03 s
    from clfluid.experiment.plan import load_plan
    from clfluid.experiment.runner import run_experiment

    plan = load_plan(args.experiment, out=args.out, quick=args.quick, overrides=args.overrides)
    plan.command = command_line(args.command_line)   # the same command resumes an interrupted stage
    if args.print_config:
        print(stage_configs_yaml(plan, args.stages), end="")
        return 0
    if args.list:
        print(listing(plan, args.stages))
        return 0
    rt = get_runtime(args.device)
    try:
        rec = run_experiment(plan, rt, stages=args.stages, force=args.force, progress=not args.no_progress,
                             workers=args.workers, scheduler=args.scheduler, device=args.device,
                             connect_timeout=args.connect_timeout)
    except Interrupted as exc:      # the command that resumes is this one again
        raise Interrupted(f"{exc}: {plan.command}", exc.signum) from None
    done = [n for n, r in rec["runs"].items() if r.get("status") == "complete"]
    print(f"complete: {len(done)} stage(s) in {plan.out} (record: {plan.out}/experiment.json)")
    for s in plan.order(args.stages):
        if s.kind_of.lists_files:
            for f in rec["runs"].get(s.name, {}).get("files", []):
                if f.endswith((".png", ".md")):
                    print(f"  {f}")
    return 0


def listing(plan, wanted=None) -> str:
    """The stages of ``plan`` in order, one row each: name, kind, hash, state (of those
    ``wanted`` and what they need), output folder and the stages it reads; a stage's
    description on the line below. Columns are as wide as their longest entry."""
    from clfluid.experiment.records import is_up_to_date   # local: see run

    todo = {s.name for s in plan.order(wanted)}
    rows = [("stage", "kind", "hash", "state", "folder", "reads")]
    for s in plan.stages.values():
        state = ("up to date" if is_up_to_date(s) else "to run") + ("" if s.name in todo else " (not selected)")
        rows.append((s.name, s.kind, s.hash, state, str(s.folder),
                     ", ".join(f"{r}={'+'.join(n)}" for r, n in s.inputs.items())))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]) - 1)]
    lines = []
    for row, s in zip(rows, [None, *plan.stages.values()]):
        lines.append("  ".join(f"{v:<{w}}" for v, w in zip(row, widths)) + "  " + row[-1])
        if s is not None and s.spec.description:
            lines.append(" " * (widths[0] + 2) + s.spec.description)
    return "\n".join(line.rstrip() for line in lines)


def stage_configs_yaml(plan, wanted=None) -> str:
    """The resolved configs of the stages ``wanted`` (names; a family: its members; None:
    every stage with a config of its own), one YAML document each, headed by a comment
    naming the stage."""
    from clfluid.config.loader import ConfigError, config_yaml   # local: see run

    plan.order(wanted)         # unknown names are refused here
    names = [n for w in (wanted or [n for n, s in plan.stages.items() if s.config is not None])
             for n in (plan.families[w].members if w in plan.families else [w])]
    docs = []
    for name in names:
        stage = plan.stages[name]
        if stage.config is None:
            raise ConfigError("--stages", name, f"a {stage.kind} stage has no config of its own to print")
        docs.append(f"# stage {name} ({stage.kind})\n{config_yaml(stage.config)}")
    return "---\n".join(docs)


def _experiment_record(target: str, args) -> tuple[Path, dict]:
    # local: see run
    from clfluid.config.loader import ConfigError
    from clfluid.experiment.plan import load_plan
    from clfluid.experiment.records import plan_record
    from clfluid.io.run_folder import EXPERIMENT_JSON, read_json

    path = Path(target)
    if path.is_file():
        plan = load_plan(path, out=getattr(args, "out", None), quick=getattr(args, "quick", False))
        rec = plan_record(plan)
        if not (plan.out / EXPERIMENT_JSON).is_file():
            raise ConfigError(path, None, f"no outputs yet in {plan.out}; run `clfluid run {path}"
                                          f"{' --quick' if getattr(args, 'quick', False) else ''}` first")
        return plan.out, rec
    if (path / EXPERIMENT_JSON).is_file():
        return path, read_json(path / EXPERIMENT_JSON)
    raise ConfigError(target, None, "expected an experiment YAML or an experiment output folder holding "
                                    f"{EXPERIMENT_JSON}")


def _draw(out: Path, rec: dict, command: str) -> list[tuple[str, Path]]:
    """Redraw, from saved outputs, every stage whose kind ``command`` (figures, report) redraws."""
    from clfluid.experiment.kinds import KINDS   # local: see run

    made = []
    for name, st in rec["stages"].items():
        kind = KINDS.get(st["kind"])
        if kind is None or command not in kind.redrawn_by:
            continue
        inputs = {role: [out / rec["stages"][n]["folder"] for n in names] for role, names in st["inputs"].items()}
        files = kind.redraw(inputs, st, out / st["folder"], rec["name"])
        made += [(name, Path(f)) for f in files]
    return made


def figures(args) -> int:
    for target in args.targets:
        out, rec = _experiment_record(target, args)
        made = _draw(out, rec, "figures")
        for stage, f in made:
            if f.suffix == ".png":
                print(f)
                if args.to:
                    dest = Path(args.to) / f"{rec['name']}{'-quick' if rec.get('quick') else ''}_{stage}.png"
                    dest.parent.mkdir(parents=True, exist_ok=True)
                    shutil.copyfile(f, dest)
                    print(f"  -> {dest}")
    return 0


def report(args) -> int:
    out, rec = _experiment_record(args.run_dir, args)
    made = _draw(out, rec, "report")
    if not made:
        print(f"clfluid: error: {args.run_dir}: the experiment has no report or validate stage", file=sys.stderr)
        return 2
    for _, f in made:
        if f.suffix == ".md":
            print(f.read_text())
        print(f, file=sys.stderr)
    return 0
