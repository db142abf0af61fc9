"""What ``clfluid studio SOURCE`` opens: two simulation run folders, or an interpolation
config (YAML) with two inputs."""

from __future__ import annotations

from pathlib import Path

from clfluid.config.interpolation import interpolation_config_from_dict, load_interpolation_config
from clfluid.config.loader import apply_overrides
from clfluid.config.interpolation import InterpolationConfig
from clfluid.errors import UsageError

SOURCE_FORMS = ("RUN_A RUN_B (two simulation run folders)", "CONFIG.yaml (an interpolation config with two inputs)")


def source_config(source, overrides=()) -> tuple:
    """``(config, src)``: the interpolation config of ``source`` (a list of one or two
    command-line words) with ``--set`` ``overrides``, and what messages name as its file.
    Two run folders get the defaults (clfluid's tube deformation, the same simulated time,
    t = 0.5)."""
    source = [str(s) for s in source]
    expected = " or ".join(SOURCE_FORMS)
    if len(source) == 2:
        for word in source:
            if not Path(word).is_dir():
                raise UsageError(f"SOURCE: expected {expected}; {word!r} is not a folder")
        data = {"name": "studio", "inputs": {"first": str(Path(source[0]).resolve()),
                                             "second": str(Path(source[1]).resolve())},
                "t": {"kind": "constant", "value": 0.5}, "speed": {"mode": "none"}}
        data = apply_overrides(data, overrides, schema=InterpolationConfig)
        return interpolation_config_from_dict(data, src="SOURCE"), "SOURCE"
    if len(source) == 1 and Path(source[0]).suffix in (".yaml", ".yml"):
        return load_interpolation_config(source[0], overrides), source[0]
    got = " ".join(source) if source else "nothing"
    if len(source) == 1 and Path(source[0]).is_dir():
        got += " (one folder: give the second input too)"
    raise UsageError(f"SOURCE: expected {expected}, got {got}")


__all__ = ["SOURCE_FORMS", "source_config"]
