"""``budget_study``: what a budget buys for one held-out member of a 1D family.

``inputs: {family: FAMILY, coarse: [STAGE, ...]}``: the family (its member at
``options.target`` is the reference and its compute the unit of cost) and simulations of
that member on coarser grids over the same box. ``config``: the interpolation YAML whose
inputs it replaces. Options: ``target`` (the held-out member's parameter value),
``spacings`` (default [1, 2, 4]: the in-betweens' neighbours, in members), ``guided_spacings``
(default: the largest spacing), ``windows`` / ``windows_at`` / ``every`` / ``title`` as the
validate stage's. See :mod:`clfluid.validation.budget`."""

from __future__ import annotations

import json

from clfluid.config.loader import ConfigError, to_dict
from clfluid.experiment.kinds.family_study import FamilyStudy, spacing_list
from clfluid.io.atomic import atomic_write_bytes
from clfluid.io.run_folder import RunFolder
from clfluid.validation.budget import BUDGET_JSON, BUDGET_MD, markdown, study, target_index
from clfluid.validation.study import check_options as check_windows
from clfluid.validation.study import scale_windows

OPTIONS = ("target", "spacings", "guided_spacings", "windows", "windows_at", "every", "title")
#: what a coarse simulation may change of its member's config: the grid and the time step
GRID_KEYS = ("grid", "time")


def check_options(options) -> dict:
    """The stage's options, checked; raises ``ValueError((key, message))``."""
    options = dict(options or {})
    for key in options:
        if key not in OPTIONS:
            raise ValueError((key, f"unknown option; a budget_study stage takes {list(OPTIONS)}"))
    target = options.get("target")
    if not isinstance(target, (int, float)) or isinstance(target, bool):
        raise ValueError(("target", f"expected the held-out member's parameter value (a number), got {target!r}"))
    rest = check_windows({k: v for k, v in options.items() if k in ("windows", "windows_at", "every", "title")})
    return {**rest, "target": float(target), "spacings": spacing_list(options),
            "guided_spacings": spacing_list(options, "guided_spacings", None)}


def _flat(d, prefix=""):
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def differences(member, coarse) -> list[str]:
    """The config keys (dotted) in which simulation config ``coarse`` differs from ``member``,
    beyond the grid and the time step."""
    a, b = (_flat({k: v for k, v in to_dict(c).items() if k not in GRID_KEYS}) for c in (member, coarse))
    return sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))


class BudgetStudy(FamilyStudy):
    name = "budget_study"
    description = "one held-out family member: coarse simulations, in-betweens and guided in-betweens against cost"
    required_inputs = ("family", "coarse")
    input_kinds = ("simulate",)

    def check_entry(self, spec):
        super(FamilyStudy, self).check_entry(spec)
        try:
            check_options(spec.options)
        except ValueError as exc:
            key, msg = exc.args[0]
            raise ValueError((f"options.{key}", msg)) from None

    def check_inputs(self, src, stage, stages):
        members = stage.inputs["family"]
        for name in stage.inputs["coarse"]:
            if name in members:
                raise ConfigError(src, f"stages.{stage.name}.inputs.coarse",
                                  f"stage {name!r} is a member of the family; expected a simulation on a coarser grid")
            coarse = stages[name].config
            diffs = {m: differences(stages[m].config, coarse) for m in members}
            if not any(not d for d in diffs.values()):
                nearest = min(diffs, key=lambda m: len(diffs[m]))
                raise ConfigError(src, f"stages.{stage.name}.inputs.coarse",
                                  f"stage {name!r} simulates none of the family's members on another grid: it differs "
                                  f"from the nearest, {nearest!r}, in {diffs[nearest]} (only grid and time may differ)")

    def _check_target(self, plan, stage, values, target):
        """Every coarse stage simulates the target member (options.target) on another grid."""
        member = plan.stages[stage.inputs["family"][target_index(values, target)]]
        for name in stage.inputs["coarse"]:
            diffs = differences(member.config, plan.stages[name].config)
            if diffs:
                raise ConfigError(plan.path, f"stages.{stage.name}.inputs.coarse",
                                  f"stage {name!r} does not simulate the target ({member.name}, options.target "
                                  f"{target:g}): it differs in {diffs}")

    def run(self, stage, plan, rt, *, resume, progress):
        opts = check_options(stage.spec.options)
        values, key = self._values(plan, stage)
        members = [plan.stages[m].folder for m in stage.inputs["family"]]
        coarse = [plan.stages[c].folder for c in stage.inputs["coarse"]]
        self._check_target(plan, stage, values, opts["target"])
        count = len(RunFolder.with_frames(members[0]))
        windows = scale_windows(opts["windows"], opts["windows_at"], count)
        study(values, members, coarse, stage.config, stage.folder, rt, target=opts["target"],
              spacings=opts["spacings"], guided_spacings=opts["guided_spacings"], windows=windows,
              every=opts["every"], progress=progress, src=f"{plan.path}: stage '{stage.name}'")
        return {"files": [str(stage.folder / BUDGET_JSON), str(stage.folder / BUDGET_MD)], "parameter": key}

    def redraw(self, inputs, entry, folder, title):
        rec = json.loads((folder / BUDGET_JSON).read_text())
        return [atomic_write_bytes(folder / BUDGET_MD, markdown(rec).encode())]


KIND = BudgetStudy()
