"""``family_study``: how dense must a family be? Every member of a 1D family interpolated
from its neighbours at a few spacings and scored against its own simulation
(``inputs: {family: FAMILY}``, ``config``: an interpolation YAML whose inputs it
replaces, ``options``: ``spacings`` (default [1, 2, 4]), ``windows`` / ``windows_at`` /
``every`` as the validate stage's; see :mod:`clfluid.validation.density`)."""

from __future__ import annotations

import json

from clfluid.config.interpolation import InterpolationConfig, config_with_members
from clfluid.config.loader import ConfigError
from clfluid.experiment.kinds import StageKind
from clfluid.io.atomic import atomic_write_bytes
from clfluid.io.run_folder import RunFolder
from clfluid.validation.density import DENSITY_JSON, DENSITY_MD, markdown, study
from clfluid.validation.study import check_options as check_windows
from clfluid.validation.study import scale_windows

OPTIONS = ("spacings", "windows", "windows_at", "every", "title")


def spacing_list(options, key="spacings", default=(1, 2, 4)):
    """Option ``key``: a list of member spacings (whole numbers >= 1), ``default`` where it
    is not given (None: None); raises ``ValueError((key, message))``."""
    got = options.get(key, None if default is None else list(default))
    if got is None:
        return None
    if (not isinstance(got, list) or not got
            or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 1 for s in got)):
        raise ValueError((key, f"expected a list of whole numbers >= 1, got {got!r}"))
    return got


def check_options(options) -> dict:
    """The stage's options, checked; raises ``ValueError((key, message))``."""
    options = dict(options or {})
    for key in options:
        if key not in OPTIONS:
            raise ValueError((key, f"unknown option; a family_study stage takes {list(OPTIONS)}"))
    spacings = spacing_list(options)
    rest = check_windows({k: v for k, v in options.items() if k in ("windows", "windows_at", "every", "title")})
    return {**rest, "spacings": spacings}


class FamilyStudy(StageKind):
    name = "family_study"
    description = "every member of a 1D family interpolated from neighbours at a few spacings"
    needs_config = True
    has_config = True
    filled_keys = ("inputs",)
    required_inputs = ("family",)
    input_kinds = ("simulate",)
    warms_up = False
    lists_files = True
    redrawn_by = ("report",)

    def check_entry(self, spec):
        super().check_entry(spec)
        try:
            check_options(spec.options)
        except ValueError as exc:
            key, msg = exc.args[0]
            raise ValueError((f"options.{key}", msg)) from None

    def config_schema(self):
        return InterpolationConfig

    def load_config(self, data, src):
        config_with_members(data, [("<member>", 0.5), ("<member>", 0.5)], src=src)   # every key checked now
        return data

    def check_plan(self, src, name, spec, specs):
        members = spec.inputs["family"] if isinstance(spec.inputs["family"], list) else [spec.inputs["family"]]
        if len(members) < 3:
            raise ConfigError(src, f"stages.{name}.inputs.family",
                              f"expected a 1D family of at least 3 members (its name), got {members!r}")

    def _values(self, plan, stage):
        members = stage.inputs["family"]
        for fam in plan.families.values():
            if list(fam.members) == members:
                if len(fam.keys) != 1:
                    raise ConfigError(plan.path, f"stages.{stage.name}.inputs.family",
                                      f"family {fam.name} varies {len(fam.keys)} keys; the study takes a 1D family")
                return [float(fam.members[m][fam.keys[0]]) for m in members], fam.keys[0]
        raise ConfigError(plan.path, f"stages.{stage.name}.inputs.family",
                          "expected the name of a family (a simulate stage with family: {over: ...})")

    def run(self, stage, plan, rt, *, resume, progress):
        opts = check_options(stage.spec.options)
        values, key = self._values(plan, stage)
        folders = [plan.stages[m].folder for m in stage.inputs["family"]]
        count = min(len(RunFolder.with_frames(f)) for f in folders)   # frames in any format
        windows = scale_windows(opts["windows"], opts["windows_at"], count)
        study(values, folders, stage.config, stage.folder, rt, spacings=opts["spacings"], windows=windows,
              every=opts["every"], progress=progress, src=f"{plan.path}: stage '{stage.name}'")
        return {"files": [str(stage.folder / DENSITY_JSON), str(stage.folder / DENSITY_MD)], "parameter": key}

    def redraw(self, inputs, entry, folder, title):
        rec = json.loads((folder / DENSITY_JSON).read_text())
        return [atomic_write_bytes(folder / DENSITY_MD, markdown(rec).encode())]


KIND = FamilyStudy()
