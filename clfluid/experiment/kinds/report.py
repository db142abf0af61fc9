"""``report``: the timing table and bar chart (``inputs``: role -> the stages timed,
``options``: the paper's figures to compare against); see :mod:`clfluid.experiment.report`."""

from __future__ import annotations

from clfluid.experiment.kinds import StageKind, entry_of, stage_inputs
from clfluid.experiment.report import write_report


class Report(StageKind):
    name = "report"
    description = "the timing table and bar chart"
    input_kinds = ("simulate", "interpolate", "render")
    lists_files = True
    redrawn_by = ("figures", "report")

    def run(self, stage, plan, rt, *, resume, progress):
        files = self.redraw(stage_inputs(plan, stage), entry_of(stage), stage.folder, plan.config.name)
        return {"files": [str(f) for f in files]}

    def redraw(self, inputs, entry, folder, title):
        return write_report(inputs, entry.get("options") or {}, folder, title=title)


KIND = Report()
