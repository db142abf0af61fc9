"""``validate``: interpolations scored against a held-out simulation, beside a cross-fade
and the inputs (``inputs: {first, second, reference: STAGE, interpolation: STAGE or
list}``, optionally ``guide: STAGE`` (scored alone too), ``options``: frame windows and
labels; see :mod:`clfluid.validation.study`)."""

from __future__ import annotations

from clfluid.config.loader import ConfigError
from clfluid.experiment.kinds import StageKind, stage_inputs
from clfluid.validation.study import VALIDATION_JSON, check_options, validate
from clfluid.validation.table import write_table


class Validate(StageKind):
    name = "validate"
    description = "interpolations scored against a held-out simulation"
    required_inputs = ("first", "second", "reference", "interpolation")
    single_inputs = ("first", "second", "reference", "guide")
    input_kinds = {"first": ("simulate",), "second": ("simulate",), "reference": ("simulate",),
                   "interpolation": ("interpolate",), "guide": ("simulate",)}
    lists_files = True
    redrawn_by = ("report",)

    def check_plan(self, src, name, spec, specs):
        """Its options, and its interpolations read its own first and second inputs."""
        try:
            check_options(spec.options)
        except ValueError as exc:
            key, msg = exc.args[0]
            raise ConfigError(src, f"stages.{name}.options.{key}", msg) from None
        ins = dict(spec.input_names())
        for _, interp in (p for p in spec.input_names() if p[0] == "interpolation"):
            reads = dict(specs[interp].input_names())
            for role in ("first", "second"):
                if reads.get(role) != ins[role]:
                    raise ConfigError(src, f"stages.{name}.inputs.{role}",
                                      f"is {ins[role]!r}, but the interpolation {interp!r} it scores reads {role} = "
                                      f"{reads.get(role)!r}: the cross-fade and the inputs must be that interpolation's")

    def run(self, stage, plan, rt, *, resume, progress):
        validate(stage_inputs(plan, stage), stage.spec.options or {}, stage.folder, progress=progress)
        files = [stage.folder / VALIDATION_JSON, *write_table(stage.folder)]
        return {"files": [str(f) for f in files]}

    def redraw(self, inputs, entry, folder, title):
        return write_table(folder)


KIND = Validate()
