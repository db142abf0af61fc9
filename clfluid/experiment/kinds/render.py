"""``render``: images of one run stage (``inputs: {run: STAGE}``, optional render ``config``,
``frames: 'a:b:step'``)."""

from __future__ import annotations

from clfluid.config.loader import ConfigError
from clfluid.config.render import RenderConfig, render_config_from_dict
from clfluid.experiment.kinds import StageKind
from clfluid.io.selection import FrameSelectionError, parse_frames
from clfluid.render.runner import render_run


class Render(StageKind):
    name = "render"
    description = "images of a simulation or an interpolation"
    has_config = True
    required_inputs = ("run",)
    single_inputs = ("run",)
    input_kinds = ("simulate", "interpolate")
    fields = ("frames",)

    def config_schema(self):
        return RenderConfig

    def load_config(self, data, src):
        return render_config_from_dict(data, src=src)

    def check_plan(self, src, name, spec, specs):
        if spec.frames is None:
            return
        try:
            parse_frames(spec.frames)
        except FrameSelectionError as exc:
            raise ConfigError(src, f"stages.{name}.frames", str(exc).replace("--frames: ", "")) from None

    def run(self, stage, plan, rt, *, resume, progress):
        source = plan.stages[stage.inputs["run"][0]].folder
        frames = None if stage.spec.frames is None else parse_frames(stage.spec.frames)
        rec = render_run(source, stage.folder, stage.config, rt, frames=frames,
                         overwrite=True, progress=progress, label=stage.name)
        return {"images": rec["frames"]["count"], "compute_s": rec["timings"]["render_s"],
                "io_s": rec["timings"]["io_s"]}


KIND = Render()
