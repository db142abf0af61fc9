"""``interpolate``: the paper's deformation and blend of two simulate stages
(``inputs: {first: STAGE, second: STAGE}``, ``config``: an interpolation YAML)."""

from __future__ import annotations

from clfluid.experiment.kinds import StageKind


class Interpolate(StageKind):
    name = "interpolate"
    description = "the deformation and blend of two simulations"
    needs_config = True
    has_config = True
    required_inputs = ("first", "second")
    single_inputs = ("first", "second")
    input_kinds = ("simulate",)
    warms_up = True

    def load_config(self, data, src):
        from clfluid.config.interpolation import interpolation_config_from_dict

        return interpolation_config_from_dict(data, src=src)

    def config_data(self, data, inputs, out):
        # the interpolation reads its inputs from the stage folders, not from paths in its YAML
        return {**data, "inputs": {r: str(out / inputs[r][0]) for r in ("first", "second")}}

    def hashed_config(self, config, inputs):
        resolved = super().hashed_config(config, inputs)
        resolved["inputs"] = {r: f"stage:{inputs[r][0]}" for r in ("first", "second")}
        return resolved

    def warm_up(self, stage, plan, rt):
        from clfluid.experiment.runner import warm_up_interpolation

        return warm_up_interpolation(stage.config, rt, src=f"{plan.path}: stage '{stage.name}'")

    def run(self, stage, plan, rt, *, resume, progress):
        from clfluid.deform.runner import run_interpolation

        rec = run_interpolation(stage.config, stage.folder, rt, src=f"{plan.path}: stage '{stage.name}'",
                                overwrite=True, progress=progress)
        t = rec["timings"]
        return {"compute_s": t["compute_s"], "io_s": t["io_s"], "frames": rec["frames"]["count"]}


KIND = Interpolate()
