"""What ``clfluid studio SOURCE`` opens: two simulation run folders, an interpolation
config (YAML) with two inputs, an interpolation run folder (the config in its run.json),
or an experiment's output folder (one of its interpolate stages, with its inputs: the
stages' folders there)."""

from __future__ import annotations

from pathlib import Path

from clfluid.config.interpolation import interpolation_config_from_dict, load_interpolation_config
from clfluid.config.loader import apply_overrides, drop_unread
from clfluid.config.interpolation import InterpolationConfig
from clfluid.errors import UsageError
from clfluid.io.run_folder import EXPERIMENT_JSON, RUN_JSON, read_json

SOURCE_FORMS = ("RUN_A RUN_B (two simulation run folders)", "CONFIG.yaml (an interpolation config with two inputs)",
                "RUN (an interpolation run folder)", "OUT (an experiment's output folder, --stage NAME)")


def with_overrides(data, overrides, src):
    """``(config, src)`` of mapping ``data`` with ``--set`` ``overrides``."""
    data = apply_overrides(data, overrides, schema=InterpolationConfig)
    return interpolation_config_from_dict(data, src=src), src


def experiment_stage(out: Path, stage=None) -> tuple:
    """``(name, stages)``: interpolate stage ``stage`` of two inputs of the experiment
    whose output folder is ``out`` (None: the first), refused naming the choices; its
    ``experiment.json`` stages."""
    stages = read_json(out / EXPERIMENT_JSON).get("stages") or {}
    pairs = [n for n, st in stages.items() if st.get("kind") == "interpolate"
             and "members" not in ((st.get("resolved") or {}).get("config") or {}).get("inputs", {})]
    if stage is None:
        if not pairs:
            raise UsageError(f"SOURCE: {out / EXPERIMENT_JSON} has no interpolate stage of two inputs "
                             f"(stages: {', '.join(stages) or 'none'})")
        return pairs[0], stages
    if stage not in pairs:
        raise UsageError(f"--stage: expected an interpolate stage of two inputs of {out}: {', '.join(pairs) or 'none'}; "
                         f"got {stage!r}")
    return stage, stages


def _stage_folder(out: Path, stages: dict, name: str) -> str:
    return str((out / (stages.get(name) or {}).get("folder", name)).resolve())


def experiment_reference(out: Path, stage=None):
    """``(folder, validate stage)`` of the reference that a validate stage of the experiment
    in ``out`` scores interpolate stage ``stage`` (None: the first) against, or None."""
    name, stages = experiment_stage(out, stage)
    for vname, st in stages.items():
        inputs = st.get("inputs") or {}
        if st.get("kind") == "validate" and name in (inputs.get("interpolation") or []) and inputs.get("reference"):
            return _stage_folder(out, stages, inputs["reference"][0]), vname
    return None


def _experiment_stage(out: Path, stage, overrides) -> tuple:
    """The config of interpolate stage ``stage`` (see :func:`experiment_stage`), its
    inputs the stages' folders in ``out``."""
    stage, stages = experiment_stage(out, stage)
    data = drop_unread(InterpolationConfig, stages[stage]["resolved"]["config"])

    def folder(value):
        if isinstance(value, str) and value.startswith("stage:"):
            return _stage_folder(out, stages, value[len("stage:"):])
        return value

    data["inputs"] = {key: folder(v) for key, v in (data.get("inputs") or {}).items()}
    return with_overrides(data, overrides, f"{out / EXPERIMENT_JSON}: stages.{stage}")


def source_config(source, overrides=(), stage=None) -> tuple:
    """``(config, src)``: the interpolation config of ``source`` (a list of one or two
    command-line words) with ``--set`` ``overrides``, and what messages name as its file.
    Two run folders get the defaults (clfluid's tube deformation, the same simulated time,
    t = 0.5); an experiment's output folder its interpolate stage ``stage`` (default: the
    first with two inputs)."""
    source = [str(s) for s in source]
    expected = " or ".join(SOURCE_FORMS)
    if stage is not None and not (len(source) == 1 and (Path(source[0]) / EXPERIMENT_JSON).is_file()):
        raise UsageError(f"--stage: only with an experiment's output folder as SOURCE, got {' '.join(source)}")
    if len(source) == 2:
        for word in source:
            if not Path(word).is_dir():
                raise UsageError(f"SOURCE: expected {expected}; {word!r} is not a folder")
        data = {"name": "studio", "inputs": {"first": str(Path(source[0]).resolve()),
                                             "second": str(Path(source[1]).resolve())},
                "t": {"kind": "constant", "value": 0.5}, "speed": {"mode": "none"}}
        return with_overrides(data, overrides, "SOURCE")
    if len(source) == 1 and Path(source[0]).suffix in (".yaml", ".yml"):
        return load_interpolation_config(source[0], overrides), source[0]
    got = " ".join(source) if source else "nothing"
    if len(source) == 1 and Path(source[0]).is_dir():
        one = Path(source[0])
        if (one / EXPERIMENT_JSON).is_file():
            return _experiment_stage(one, stage, overrides)
        rec = read_json(one / RUN_JSON) if (one / RUN_JSON).is_file() else {}
        if rec.get("kind") == "interpolation" and isinstance(rec.get("config"), dict):
            return with_overrides(drop_unread(InterpolationConfig, rec["config"]), overrides, str(one / RUN_JSON))
        got += (" (a simulation run folder: give the second input too)" if rec.get("kind") == "simulation"
                else f" (a folder with neither {RUN_JSON} of an interpolation nor {EXPERIMENT_JSON})")
    raise UsageError(f"SOURCE: expected {expected}, got {got}")


__all__ = ["SOURCE_FORMS", "experiment_reference", "experiment_stage", "source_config", "with_overrides"]
