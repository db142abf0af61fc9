"""Stage kinds: what each kind of experiment stage checks, reads, runs and redraws.

A kind is one :class:`StageKind` subclass in a module of this package plus one
:func:`register` call; the plan (:mod:`clfluid.experiment.plan`, which also makes the
checks of a stage entry that depend on its kind), the runner
(:mod:`clfluid.experiment.runner`) and the command line (:mod:`clfluid.cli.experiment`)
ask the registry, never a kind's name; the experiment schema
(:mod:`clfluid.config.experiment`) does not ask it at all. Importing a kind module is
cheap: the heavy imports (pyopencl, the paper's figures and matplotlib) are made by the
methods that need them, and say so.
"""

from __future__ import annotations

from pathlib import Path

from clfluid.config.loader import to_dict


class StageKind:
    """One kind of stage. Subclasses set the class attributes and override the hooks."""

    #: the ``kind:`` value in an experiment file
    name: str = ""
    #: a line for the schema's documentation
    description: str = ""
    #: the stage entry must give ``config`` (a YAML of the kind's own config)
    needs_config = False
    #: the kind has a config object of its own, loaded from ``config`` plus ``set``
    #: (and the ``--set``/``quick`` overrides), validated by :meth:`load_config`
    has_config = False
    #: the roles every stage of this kind must name in ``inputs``
    required_inputs: tuple = ()
    #: roles that name exactly one stage
    single_inputs: tuple = ()
    #: the kinds an input may name: a tuple for every role, or role -> tuple;
    #: ``None``: the kind reads no other stage
    input_kinds: tuple | dict | None = None
    #: stage-entry fields only this kind uses (``frames``, ``figure``)
    fields: tuple = ()
    #: a stage entry may carry ``family`` (one stage per parameter value, see
    #: :mod:`clfluid.experiment.family`)
    forms_families = False
    #: a stage stopped by Ctrl-C keeps a checkpoint that the next run resumes from
    resumable = False
    #: the kernels are compiled by :meth:`warm_up` before the stage is timed
    warms_up = False
    #: ``clfluid run`` prints the files a completed stage made
    lists_files = False
    #: the commands (``figures``, ``report``) that redraw it from saved outputs
    redrawn_by: tuple = ()
    #: top-level keys of the kind's config that :meth:`config_data` fills in from the
    #: plan (``set`` and ``--set`` may not give them: they would be ignored)
    filled_keys: tuple = ()

    def allowed_input_kinds(self, role: str) -> tuple:
        """The stage kinds that input ``role`` may name."""
        allowed = self.input_kinds or ()
        return allowed.get(role, ()) if isinstance(allowed, dict) else allowed

    def check_entry(self, spec) -> None:
        """Checks of one stage entry on its own; raise ``ValueError((key, message))``."""
        if self.needs_config and spec.config is None:
            raise ValueError(("config", f"a {self.name} stage needs its config YAML"))
        inputs = spec.inputs or {}
        if self.input_kinds is None and inputs:
            raise ValueError(("inputs", f"a {self.name} stage reads no other stage"))
        for role in self.required_inputs:
            if role not in inputs:
                raise ValueError((f"inputs.{role}", f"missing: a {self.name} stage needs inputs {list(self.required_inputs)}"))
        for role, ref in inputs.items():
            names = ref if isinstance(ref, list) else [ref]
            if role in self.single_inputs and len(names) != 1:
                raise ValueError((f"inputs.{role}", f"a {self.name} stage reads exactly one stage as {role}, got {ref!r}"))
        for field in ("frames", "figure"):
            if getattr(spec, field, None) is not None and field not in self.fields:
                takers = [k.name for k in KINDS.values() if field in k.fields]
                raise ValueError((field, f"only {' or '.join(takers)} stages take {field} (this is a {self.name} stage)"))

    def config_schema(self):
        """The config dataclass of the kind's ``config`` file (its paths and kind switches,
        :mod:`clfluid.config.loader`), or None."""
        return None

    def load_config(self, data: dict, src):
        """The kind's validated config object from the merged mapping ``data``."""
        return None

    def config_data(self, data: dict, inputs: dict[str, list[str]], out: Path, spec=None) -> dict:
        """``data`` completed from the plan (e.g. input folders) and the stage entry
        ``spec`` before validation."""
        return data

    def hashed_config(self, config, inputs: dict[str, list[str]]) -> dict:
        """What the stage hash covers of its config (not where the outputs happen to live)."""
        return to_dict(config) if config is not None else {}

    def check_plan(self, src, name: str, spec, specs: dict) -> None:
        """Checks across stages, once all entries are read; raise ``ConfigError``."""

    def check_inputs(self, src, stage, stages: dict) -> None:
        """Checks of ``stage`` against the stages it reads (``stages``: name -> planned
        stage, their configs loaded), before anything runs; raise ``ConfigError``."""

    def warm_up(self, stage, plan, rt) -> float:
        """Compile the stage's kernels before it is timed; return the seconds spent."""
        return 0.0

    def run(self, stage, plan, rt, *, resume: bool, progress: bool) -> dict:
        """Run ``stage`` into ``stage.folder``; return a summary for the records."""
        raise NotImplementedError(self.name)

    def redraw(self, inputs: dict[str, list[Path]], entry: dict, folder: Path, title: str) -> list[Path]:
        """Draw the stage's files again from saved outputs (``entry``: its experiment.json record)."""
        raise NotImplementedError(self.name)


KINDS: dict[str, StageKind] = {}


def register(kind: StageKind) -> StageKind:
    """Add ``kind`` to the registry (replacing one of the same name); return it."""
    if not kind.name:
        raise ValueError(f"{type(kind).__name__}: a stage kind needs a name")
    KINDS[kind.name] = kind
    return kind


def get_kind(name: str) -> StageKind:
    return KINDS[name]


def kind_names() -> tuple:
    return tuple(KINDS)


def stage_inputs(plan, stage) -> dict[str, list[Path]]:
    """role -> the folders of the stages ``stage`` reads."""
    return {role: [plan.stages[n].folder for n in names] for role, names in stage.inputs.items()}


def entry_of(stage) -> dict:
    """The parts of a stage entry that its saved record keeps (see ``experiment.json``)."""
    return {"figure": stage.spec.figure, "options": stage.spec.options}


def _register_builtins():
    # here, not at the top: the kind modules import this package (StageKind) and are
    # imported once it is defined
    from clfluid.experiment.kinds import (budget_study, family_study, figure, interpolate, render, report, simulate,
                                          validate)

    for module in (simulate, interpolate, render, figure, report, validate, family_study, budget_study):
        register(module.KIND)


_register_builtins()

__all__ = ["KINDS", "StageKind", "entry_of", "get_kind", "kind_names", "register", "stage_inputs"]
