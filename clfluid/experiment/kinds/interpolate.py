"""``interpolate``: the deformation and blend of two simulate stages (``inputs: {first:
STAGE, second: STAGE}``, ``config``: an interpolation YAML), or of two or more with
weights (``inputs: {members: [STAGE, ...]}``, ``options: {weights: [W, ...]}``, summing
to 1: a point inside a family, see :mod:`clfluid.deform.members`). Either form may add
``guide: STAGE``: a simulation of the target parameter on a coarser grid over the same
box (:mod:`clfluid.deform.guide`)."""

from __future__ import annotations

from clfluid.config.interpolation import InterpolationConfig, interpolation_config_from_dict
from clfluid.config.loader import ConfigError
from clfluid.experiment.kinds import StageKind

PAIR = ("first", "second")
#: an optional input of either form: a simulate stage of the target parameter on a coarser grid
GUIDE = "guide"


def _weights(spec):
    return list((spec.options or {}).get("weights") or [])


class Interpolate(StageKind):
    name = "interpolate"
    description = "the deformation and blend of two simulations (or of several, with weights)"
    needs_config = True
    has_config = True
    filled_keys = ("inputs",)
    single_inputs = (*PAIR, GUIDE)
    input_kinds = ("simulate",)
    warms_up = True

    def check_entry(self, spec):
        super().check_entry(spec)
        inputs = spec.inputs or {}
        if "members" in inputs:
            extra = sorted(set(inputs) - {"members", GUIDE})
            if extra:
                raise ValueError((f"inputs.{extra[0]}", "give either first and second or members, not both"))
            names = inputs["members"] if isinstance(inputs["members"], list) else [inputs["members"]]
            weights = _weights(spec)
            if len(weights) != len(names):
                raise ValueError(("options.weights", f"expected one weight per member ({len(names)}: "
                                                     f"{', '.join(map(str, names))}), got {weights!r}"))
            if any(isinstance(w, bool) or not isinstance(w, (int, float)) or w < 0 for w in weights):
                raise ValueError(("options.weights", f"expected non-negative numbers, got {weights!r}"))
            if abs(sum(weights) - 1.0) > 1e-6:
                raise ValueError(("options.weights", f"the weights must sum to 1, got {sum(weights):.9g}"))
            return
        extra = sorted(set(inputs) - {*PAIR, GUIDE})
        if extra:
            raise ValueError((f"inputs.{extra[0]}", f"an interpolate stage reads first and second (or members) "
                                                    f"and optionally a guide, got {extra[0]!r}"))
        for role in PAIR:
            if role not in inputs:
                raise ValueError((f"inputs.{role}", "missing: an interpolate stage needs inputs first and second "
                                                    "(or members, with options.weights)"))
        if spec.options:
            raise ValueError(("options", "only an interpolate stage of members takes options (weights)"))

    def check_inputs(self, src, stage, stages):
        # the interpolation needs one grid: found here, not after both simulations have run
        guide = stage.inputs.get(GUIDE, [])
        grids = {n: list(stages[n].config.grid.resolution) for n in stage.upstream() if n not in guide}
        if len({tuple(g) for g in grids.values()}) > 1:
            names = [n for role, names in stage.inputs.items() if role != GUIDE for n in names]
            found = ", ".join(f"stage {n!r} simulates grid.resolution {grids[n]}" for n in names)
            raise ConfigError(src, f"stages.{stage.name}.inputs",
                              f"the inputs' grids differ: {found}; an interpolation needs inputs of one grid")

    def config_schema(self):
        return InterpolationConfig

    def load_config(self, data, src):
        return interpolation_config_from_dict(data, src=src)

    def config_data(self, data, inputs, out, spec=None):
        # the interpolation reads its inputs from the stage folders, not from paths in its YAML
        guide = {GUIDE: str(out / inputs[GUIDE][0])} if GUIDE in inputs else {}
        if "members" in inputs:
            weights = _weights(spec) if spec is not None else []
            return {**data, "inputs": {"members": [{"run": str(out / n), "weight": w}
                                                   for n, w in zip(inputs["members"], weights)], **guide}}
        return {**data, "inputs": {**{r: str(out / inputs[r][0]) for r in PAIR}, **guide}}

    def hashed_config(self, config, inputs):
        resolved = super().hashed_config(config, inputs)
        if "members" in inputs:
            resolved["inputs"] = {"members": [{"run": f"stage:{n}", "weight": m.weight}
                                              for n, m in zip(inputs["members"], config.inputs.members)]}
        else:
            resolved["inputs"] = {r: f"stage:{inputs[r][0]}" for r in PAIR}
        if GUIDE in inputs:
            resolved["inputs"][GUIDE] = f"stage:{inputs[GUIDE][0]}"
        else:   # an unguided stage hashes as it did before guides existed
            resolved.pop(GUIDE, None)
        return resolved

    def warm_up(self, stage, plan, rt):
        # here and in run, not at the top: the interpolation loads pyopencl (0.25 s of import)
        from clfluid.deform.runner import warm_up_interpolation

        return warm_up_interpolation(stage.config, rt, src=f"{plan.path}: stage '{stage.name}'")

    def run(self, stage, plan, rt, *, resume, progress):
        from clfluid.deform.runner import run_interpolation

        rec = run_interpolation(stage.config, stage.folder, rt, src=f"{plan.path}: stage '{stage.name}'",
                                overwrite=True, progress=progress)
        t = rec["timings"]
        return {"compute_s": t["compute_s"], "io_s": t["io_s"], "frames": rec["frames"]["count"]}


KIND = Interpolate()
