"""Turn an experiment file into a checked plan: stage order, resolved configs, content hashes.

Everything that can be wrong with an experiment file is found here, before any stage
runs: unknown keys, a stage naming a stage that does not exist or of the wrong kind, a
dependency cycle, a stage config that does not validate (with the stage, the file and
the key in the message). The plan holds, for every stage, its resolved config and a
content hash over that config and the hashes of the stages it reads, so a change
anywhere upstream changes the hash of everything downstream.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from graphlib import CycleError, TopologicalSorter
from pathlib import Path
from typing import Any, Optional

from clfluid.config.experiment import ExperimentConfig, StageConfig, build_experiment, read_experiment
from clfluid.config.loader import (ConfigError, apply_overrides, build_dataclass, did_you_mean, parse_override,
                                   read_config, read_dict, read_yaml)
from clfluid.experiment.family import FAMILY_NAME_NOTE, FamilySpec, check_family_keys, expand_families
from clfluid.experiment.kinds import KINDS, StageKind
from clfluid.io.run_folder import config_hash


@dataclass
class Stage:
    """One stage of a plan."""

    name: str
    spec: StageConfig
    folder: Path
    inputs: dict[str, list[str]]          # role -> upstream stage names
    config: Any = None                    # the stage's validated config object (simulate/interpolate/render)
    resolved: dict = field(default_factory=dict)   # what the hash covers
    hash: str = ""

    @property
    def kind(self) -> str:
        return self.spec.kind

    @property
    def kind_of(self) -> StageKind:
        """The registered :class:`~clfluid.experiment.kinds.StageKind` of this stage."""
        return KINDS[self.spec.kind]

    def upstream(self) -> list[str]:
        return sorted({n for names in self.inputs.values() for n in names})


@dataclass
class Plan:
    """A validated experiment: stages in dependency order."""

    path: Path
    config: ExperimentConfig
    out: Path
    quick: bool
    overrides: list[str]
    stages: dict[str, Stage]              # in dependency order
    families: dict[str, FamilySpec] = field(default_factory=dict)
    #: what messages name to go on after an interruption: running the plan again resumes
    #: it (the command line sets the ``clfluid run`` command that made the plan)
    command: str = "run_experiment(plan, rt) again"

    def stage_names(self, given, option: str) -> list[str]:
        """The stage names ``given`` on the command line (``option``: ``--stages``,
        ``--force``), a family's name standing for all its members; an unknown name is a
        :class:`ConfigError` naming the option and listing the stages and families."""
        names = []
        for g in given:
            if g in self.families:
                names += list(self.families[g].members)
            elif g in self.stages:
                names.append(g)
            else:
                raise ConfigError(option, None, f"unknown stage {g!r} (stages of {self.path}: "
                                                f"{', '.join(list(self.stages) + list(self.families))})")
        return names

    def order(self, wanted: Optional[list[str]] = None) -> list[Stage]:
        """Stages to run: all, or ``wanted`` (stage or family names) and everything upstream
        of them, in order."""
        if not wanted:
            return list(self.stages.values())
        todo = self.stage_names(wanted, "--stages")
        need = set()
        while todo:
            n = todo.pop()
            if n not in need:
                need.add(n)
                todo.extend(self.stages[n].upstream())
        return [s for n, s in self.stages.items() if n in need]


def _split_overrides(items, src, names=()) -> dict[str, list[str]]:
    """``TARGET.key=value`` texts -> {TARGET: ["key=value", ...]}; a target among ``names``
    may hold dots (a family member such as ``wind_s0.15``)."""
    out: dict[str, list[str]] = {}
    dotted = sorted((n for n in names if "." in n), key=len, reverse=True)
    for text in items:
        path, _ = parse_override(text, src)
        if len(path) < 2:
            raise ConfigError(src, None, f"expected TARGET.KEY=VALUE with TARGET a stage name or kind, got {text!r}")
        target = next((n for n in dotted if text.startswith(n + ".")), None)
        if target is not None:
            out.setdefault(target, []).append(text[len(target) + 1:])
            continue
        target, rest = text.split(".", 1)
        out.setdefault(target.strip(), []).append(rest)
    return out


def _quick_items(cfg: ExperimentConfig) -> list[str]:
    return [f"{k}={json.dumps(v)}" for k, v in (cfg.quick or {}).items()]


def _dotted_items(mapping: dict) -> list[str]:
    return [f"{k}={json.dumps(v)}" for k, v in (mapping or {}).items()]


def _check_not_filled(kind: StageKind, name: str, spec: StageConfig, items, src) -> None:
    """Refuse an override of a key the plan fills in for ``kind`` (it would be ignored)."""
    for where, prefix, texts in ((src, f"stages.{name}.set", _dotted_items(spec.set)), ("--set", name, items)):
        for text in texts:
            key = text.split("=", 1)[0].strip()
            if key.split(".")[0] in kind.filled_keys:
                raise ConfigError(where, f"{prefix}.{key}",
                                  f"{_article(kind.name)} {kind.name} stage takes its {key.split('.')[0]} from the "
                                  "stages its entry names (inputs: ...); a value set here would be ignored")


def _article(word: str) -> str:
    return "an" if word[0] in "aeiou" else "a"


def _check_kind(name: str, spec: StageConfig) -> None:
    """:func:`check_stage`'s checks; raise ``ValueError((key, message))`` (key: under the stage)."""
    if name in KINDS:
        raise ValueError(("", f"a stage may not be named like a stage kind {list(KINDS)} (--set and quick use "
                              "those for all stages of a kind)"))
    if spec.kind is None:
        raise ValueError(("kind", f"missing: one of {list(KINDS)}"))
    if spec.kind not in KINDS:
        raise ValueError(("kind", f"expected one of {list(KINDS)}, got {spec.kind!r}"))
    kind = KINDS[spec.kind]
    if spec.family is not None and not kind.forms_families:
        takers = [k for k, v in KINDS.items() if v.forms_families]
        raise ValueError(("family", f"only {' or '.join(takers)} stages form families (this is a {spec.kind} stage)"))
    kind.check_entry(spec)


def check_stage(src, name: str, spec: StageConfig, note: str = "") -> None:
    """The checks of stage entry ``name`` that depend on its kind, which the registry
    (:mod:`clfluid.experiment.kinds`) decides: a stage not named like a kind, a kind that
    exists, ``family`` only where the kind forms families, and the kind's own
    :meth:`~clfluid.experiment.kinds.StageKind.check_entry`. A failure is a
    :class:`ConfigError` at ``stages.NAME.KEY``, its message ending in ``note``."""
    try:
        _check_kind(name, spec)
    except ValueError as exc:
        key, msg = exc.args[0] if exc.args and isinstance(exc.args[0], tuple) else ("", str(exc))
        raise ConfigError(src, f"stages.{name}.{key}" if key else f"stages.{name}", msg + note) from None


def _expanded_entries(src, cfg: ExperimentConfig, raw: dict):
    """:func:`~clfluid.experiment.family.expand_families` of ``cfg``'s stage entries, each
    entry checked for its kind (:func:`check_stage`) before, and those naming a family
    again after (they then read all its members)."""
    for name, spec in cfg.stages.items():
        check_stage(src, name, spec)
    entries, raw_entries, families = expand_families(cfg.stages, raw["stages"], src)
    for name, spec in entries.items():
        if name in cfg.stages and any(ref in families for _, ref in cfg.stages[name].input_names()):
            check_stage(src, name, spec, note=FAMILY_NAME_NOTE)
    return entries, raw_entries, families


def _toposort(src, stages: dict[str, StageConfig]) -> list[str]:
    """Stage names in dependency order; a missing stage, a cycle or an input of the wrong
    kind is a :class:`ConfigError` naming the stages."""
    for name, st in stages.items():
        for role, ref in st.input_names():
            if ref not in stages:
                raise ConfigError(src, f"stages.{name}.inputs.{role}",
                                  f"names stage {ref!r}, which does not exist (stages: {', '.join(stages)})")
    sorter = TopologicalSorter({name: [ref for _, ref in st.input_names()] for name, st in stages.items()})
    try:
        order = list(sorter.static_order())
    except CycleError as exc:
        cycle = exc.args[1]           # [a, b, ..., a]: each reads the one after it
        raise ConfigError(src, f"stages.{cycle[0]}.inputs", f"dependency cycle: {' -> '.join(cycle)}") from None
    for name in order:           # cycles first: they say more than a wrong kind on the way round
        st = stages[name]
        for role, ref in st.input_names():
            allowed = KINDS[st.kind].allowed_input_kinds(role)
            if stages[ref].kind not in allowed:
                raise ConfigError(src, f"stages.{name}.inputs.{role}",
                                  f"{_article(st.kind)} {st.kind} stage reads {' or '.join(allowed)} stages; "
                                  f"{ref!r} is {_article(stages[ref].kind)} {stages[ref].kind} stage")
    return order


def load_plan(path, *, out=None, quick=False, overrides=()) -> Plan:
    """Read and check the experiment at ``path``; nothing is run or written."""
    path = Path(path)
    raw = read_experiment(path)
    cfg = build_experiment(raw, src=path)
    out = Path(out) if out is not None else Path("runs") / (cfg.name + ("-quick" if quick else ""))

    entries, raw_entries, families = _expanded_entries(path, cfg, raw)
    family_of = {m: f for f, fam in families.items() for m in fam.members}
    targets = list(entries) + list(families)

    by_target: dict[str, list[str]] = {}
    for src_name, items in ((f"{path}: quick", _quick_items(cfg) if quick else []), ("--set", list(overrides))):
        for target, rest in _split_overrides(items, src_name, entries).items():
            if target not in targets and target not in KINDS:
                raise ConfigError(src_name, target, f"is neither a stage or family{did_you_mean(target, [*targets, *KINDS])} "
                                                    f"({', '.join(targets)}) nor a stage kind ({', '.join(KINDS)})")
            by_target.setdefault(target, []).extend(rest)

    # stage-level overrides (TARGET.stage.key=value) rebuild the stage entry itself
    specs: dict[str, StageConfig] = {}
    stage_items: dict[str, list[str]] = {}
    for name, spec in entries.items():
        items = (by_target.get(spec.kind, []) + by_target.get(family_of.get(name), [])
                 + by_target.get(name, []))
        own = [i[len("stage."):] for i in items if i.startswith("stage.")]
        stage_items[name] = [i for i in items if not i.startswith("stage.")]
        if own:
            entry = apply_overrides(raw_entries[name], own, src=f"--set {name}.stage")
            spec = build_dataclass(StageConfig, entry, src=path, prefix=f"stages.{name}")
            check_stage(path, name, spec)
        specs[name] = spec

    order = _toposort(path, specs)
    stages: dict[str, Stage] = {}
    for name in order:
        spec = specs[name]
        inputs: dict[str, list[str]] = {}
        for role, ref in spec.input_names():
            inputs.setdefault(role, []).append(ref)
        st = Stage(name=name, spec=spec, folder=out / name, inputs=inputs)
        kind = st.kind_of
        items = stage_items[name]
        if kind.has_config:
            data = {}
            cfg_src = f"{path}: stage '{name}'"
            schema = kind.config_schema()
            if spec.config is not None:
                cfg_path = Path(spec.config)      # the file's own entry: relative to it (read_experiment)
                if not cfg_path.is_file():
                    raise ConfigError(path, f"stages.{name}.config", f"file not found: {cfg_path}")
                data = read_config(schema, cfg_path) if schema is not None else read_yaml(cfg_path)
                cfg_src = f"{path}: stage '{name}' ({cfg_path})"
            _check_not_filled(kind, name, spec, items, path)
            fam = families.get(family_of.get(name))
            if fam is not None and name == next(iter(fam.members)):   # the keys it varies, once per family
                common = {k: v for k, v in (spec.set or {}).items() if k not in fam.keys}
                common = apply_overrides(apply_overrides(data, _dotted_items(common), src=f"{path}: stages.{fam.name}.set",
                                                         schema=schema),
                                         items, src=f"{cfg_src} overrides", schema=schema)
                # only the keys its kinds read: a family over a key its kind ignores would be one simulation
                check_family_keys(path, fam, read_dict(kind.load_config(kind.config_data(common, inputs, out, spec),
                                                                        cfg_src)))
            data = apply_overrides(data, _dotted_items(spec.set), src=f"{path}: stages.{name}.set", schema=schema)
            data = apply_overrides(data, items, src=f"{cfg_src} overrides", schema=schema)
            st.config = kind.load_config(kind.config_data(data, inputs, out, spec), cfg_src)
        elif items:
            raise ConfigError("--set", name, f"a {spec.kind} stage has no config of its own; set its entry with {name}.stage.KEY=VALUE")
        kind.check_plan(path, name, spec, specs)
        kind.check_inputs(path, st, stages)
        resolved = kind.hashed_config(st.config, inputs)
        st.resolved = {
            "kind": spec.kind,
            "config": resolved,
            "stage": {"frames": spec.frames, "figure": spec.figure, "options": spec.options},
            "upstream": {role: [stages[n].hash for n in names] for role, names in sorted(inputs.items())},
        }
        st.hash = config_hash(st.resolved)
        stages[name] = st
    return Plan(path=path, config=cfg, out=out, quick=quick, overrides=list(overrides), stages=stages,
                families=families)
