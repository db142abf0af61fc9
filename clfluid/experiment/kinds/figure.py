"""``figure``: a paper figure drawn from saved outputs only (``figure``: which one,
``inputs``: role -> the stages it reads, ``options``); see :mod:`paper_figures`."""

from __future__ import annotations

from clfluid.config.experiment import FIGURES
from clfluid.experiment.kinds import StageKind, entry_of, stage_inputs


class Figure(StageKind):
    name = "figure"
    description = "a paper figure from saved outputs"
    input_kinds = ("simulate", "interpolate", "render", "validate", "family_study", "budget_study")
    fields = ("figure",)
    lists_files = True
    redrawn_by = ("figures",)

    def check_entry(self, spec):
        super().check_entry(spec)
        if spec.figure is None:
            raise ValueError(("figure", f"missing: one of {list(FIGURES)}"))

    def run(self, stage, plan, rt, *, resume, progress):
        files = self.redraw(stage_inputs(plan, stage), entry_of(stage), stage.folder, plan.config.name)
        return {"files": [str(f) for f in files]}

    def redraw(self, inputs, entry, folder, title):
        # here, not at the top: importing clfluid.experiment does not load the paper's
        # figures (a layer above it, tests/test_stage_kinds.py), nor matplotlib with them
        from paper_figures import draw_figure

        return draw_figure(entry["figure"], inputs, entry.get("options") or {}, folder)


KIND = Figure()
