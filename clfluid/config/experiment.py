"""Schema of an experiment file (``clfluid run EXPERIMENT.yaml``).

An experiment is a set of named **stages** that refer to each other by name:

* ``simulate``: a smoke simulation (``config``: a simulation YAML, plus ``set`` overrides);
* ``interpolate``: the paper's deformation and blend of two simulate stages
  (``inputs: {first: STAGE, second: STAGE}``, ``config``: an interpolation YAML);
* ``render``: images of one run stage (``inputs: {run: STAGE}``, optional render ``config``);
* ``figure``: a paper figure drawn from saved outputs only (``figure``: which one,
  ``inputs``: the stages it reads, ``options``);
* ``report``: the timing table and bar chart (``inputs``: the stages timed, ``options``:
  the paper's figures to compare against);
* ``validate``: interpolations scored against a held-out simulation, beside a cross-fade
  and the inputs (``inputs: {first, second, reference: STAGE, interpolation: STAGE or
  list}``, ``options``: frame windows and labels; see :mod:`clfluid.validation.study`).

The kinds are registered in :mod:`clfluid.experiment.kinds` (one module each). This schema
checks what every stage entry shares; the checks that depend on its kind (that the kind
exists, required inputs, which kinds they may name, ``frames``, ``figure``, ``family``, a
stage not named like a kind) are the plan's (:func:`clfluid.experiment.plan.check_stage`),
which asks the registry.

Every stage writes into ``OUT/STAGE_NAME/``. Paths in ``config`` are relative to the
experiment file's folder (``--set STAGE.stage.config=PATH``, given on the command line:
to the working folder). ``set`` maps dotted keys of the stage's own config to values,
exactly like ``--set`` on ``clfluid simulate``. ``quick`` holds the overrides that
``--quick`` applies, keyed ``TARGET.dotted.key`` where TARGET is a stage name or a stage
kind (all stages of that kind), e.g. ``simulate.time.steps: 30``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

from clfluid.config.loader import ConfigError, build_dataclass, option as _f, read_yaml, resolve_paths

#: the paper's figures a figure stage may draw, each the module of that name in
#: :mod:`paper_figures` (which takes this list: importing clfluid.experiment does not load it)
FIGURES = (
    "overview",       # Fig. 1
    "deformation",    # Fig. 2
    "strip",          # Fig. 3 and 4: rendered frames side by side
    "compare",        # the interpolation against the simulation it replaces
    "validation",     # the validation study's cases, one row each
    "density",        # the family-density study: error against the spacing
    "family_plane",   # in-betweens on a 2D family's plane beside held-out members
    "budget",         # the budget study: error and detail against compute cost
)


@dataclass(frozen=True)
class StageConfig:
    kind: str = _f(None, "what the stage does: simulate, interpolate, render, figure, report, validate or a registered kind (clfluid.experiment.kinds)")
    config: Optional[str] = _f(None, "path of the stage's own config YAML, relative to the experiment file (render: optional)", path=True)
    set: Any = _f(None, "overrides of the stage's config: a mapping of dotted keys to values, as with --set")
    inputs: Any = _f(None, "the stages this one reads, by name: interpolate {first, second}; render {run}; validate {first, second, reference, interpolation (one or a list)}; figure/report: role -> stage name or list of names")
    frames: Optional[str] = _f(None, "render: which frames, 'a:b:step' like a Python slice (null: all)")
    figure: Optional[str] = _f(None, f"figure: which figure to draw, one of {list(FIGURES)}", choices=FIGURES)
    options: Any = _f(None, "figure/report/validate: options (title, frame choices, labels, paper timings, frame windows); see paper_figures/README.md and clfluid/validation/study.py")
    description: str = _f("", "a line saying what the stage is for (shown by clfluid run --list)")
    family: Any = _f(None, "simulate: one stage per value of a list or grid, {over: {dotted.key: [numbers], ...}, labels: {dotted.key: short}}; see clfluid/experiment/family.py")

    def validate(self):
        """The checks every stage entry shares, whatever its kind (those of its kind: the plan's)."""
        if self.set is not None and not isinstance(self.set, dict):
            raise ValueError(("set", f"expected a mapping of dotted keys to values, got {type(self.set).__name__}"))
        if self.options is not None and not isinstance(self.options, dict):
            raise ValueError(("options", f"expected a mapping, got {type(self.options).__name__}"))
        inputs = self.inputs or {}
        if not isinstance(inputs, dict):
            raise ValueError(("inputs", f"expected a mapping of role -> stage name, got {type(self.inputs).__name__}"))
        for role, ref in inputs.items():
            names = ref if isinstance(ref, list) else [ref]
            if not names or not all(isinstance(n, str) for n in names):
                raise ValueError((f"inputs.{role}", f"expected a stage name or a list of names, got {ref!r}"))

    def input_names(self) -> list[tuple[str, str]]:
        """(role, stage name) pairs, lists flattened."""
        out = []
        for role, ref in (self.inputs or {}).items():
            for name in (ref if isinstance(ref, list) else [ref]):
                out.append((role, name))
        return out


@dataclass(frozen=True)
class ExperimentConfig:
    """Stages of one experiment, in any order; they refer to each other by name."""

    name: str = _f("experiment", "a label; the default output folder is runs/NAME (runs/NAME-quick with --quick)")
    description: str = _f("", "what the experiment reproduces")
    stages: dict = _f(None, "stage name -> stage (see StageConfig); names are letters, digits, '_' and '-'")
    quick: Any = _f(None, "overrides --quick applies: TARGET.dotted.key -> value, TARGET a stage name or kind")

    def validate(self):
        if not self.stages:
            raise ValueError(("stages", "missing: an experiment needs at least one stage"))
        if self.quick is not None and not isinstance(self.quick, dict):
            raise ValueError(("quick", f"expected a mapping of TARGET.key -> value, got {type(self.quick).__name__}"))


def _check_name(src, name):
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_-]*", name):
        raise ConfigError(src, f"stages.{name}", "a stage name must be letters, digits, '_' or '-' (it names a folder)")


def build_experiment(data: dict, src) -> ExperimentConfig:
    """Validate the raw mapping; stages become :class:`StageConfig` objects."""
    cfg = build_dataclass(ExperimentConfig, data, src=src)
    if not isinstance(cfg.stages, dict):
        raise ConfigError(src, "stages", f"expected a mapping of stage name -> stage, got {type(cfg.stages).__name__}")
    stages = {}
    for name, raw in cfg.stages.items():
        _check_name(src, name)
        if not isinstance(raw, dict):
            raise ConfigError(src, f"stages.{name}", f"expected a mapping, got {type(raw).__name__}")
        stages[name] = build_dataclass(StageConfig, raw, src=src, prefix=f"stages.{name}")
    object.__setattr__(cfg, "stages", stages)
    return cfg


def read_experiment(path) -> dict:
    """The raw mapping of experiment file ``path``, each stage's ``config`` path made
    relative to the file's folder (absolute)."""
    raw = read_yaml(path)
    if isinstance(raw.get("stages"), dict):
        raw["stages"] = {name: resolve_paths(StageConfig, entry, Path(path).parent)
                         for name, entry in raw["stages"].items()}
    return raw


def load_experiment_config(path) -> ExperimentConfig:
    return build_experiment(read_experiment(path), src=path)


__all__ = ["ExperimentConfig", "StageConfig", "FIGURES",
           "build_experiment", "load_experiment_config", "read_experiment"]
