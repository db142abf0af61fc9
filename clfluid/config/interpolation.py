"""Schema of an interpolation config (``clfluid interpolate CONFIG.yaml``).

Two simulated sequences D1 and D2 (run folders written by ``clfluid simulate``) are
deformed to a common, interpolated centre line and blended with ratio t (METHOD.md
section 4). Lengths are in cells of the view plane (x horizontal, y up; cell i's
centre at x = i + 0.5); frame indices count the inputs' saved frames.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional

from clfluid.config.loader import load_config, option as _f


@dataclass(frozen=True)
class InputsConfig:
    first: str = _f(None, "run folder of D1 (t = 0), as written by clfluid simulate")
    second: str = _f(None, "run folder of D2 (t = 1)")

    def validate(self):
        for name in ("first", "second"):
            if getattr(self, name) is None:
                raise ValueError((name, "missing: give the run folder written by `clfluid simulate`"))


@dataclass(frozen=True)
class AutoLineConfig:
    threshold: float = _f(0.02, "rows whose integrated density exceeds this fraction of the densest row's form the line", exclusive_min=0.0, max=1.0)
    smooth: float = _f(2.0, "Gaussian smoothing of the line, in rows", min=0.0)
    axis: str = _f("y", "y: one point per height row (rising plumes); x: one per column (trailing smoke)", choices=("x", "y"))
    per_frame: bool = _f(False, "extract from every frame (true) or once from the time-averaged density (false)")


@dataclass(frozen=True)
class CentreLinesConfig:
    first: Any = _f("auto", "D1's centre line: 'auto', a polyline [[x, y], ...] in cells, or key frames [{frame: F, line: [[x, y], ...]}, ...]")
    second: Any = _f("auto", "D2's centre line, same forms")
    auto: AutoLineConfig = _f(AutoLineConfig(), "how 'auto' lines are extracted")
    control_points: int = _f(32, "n: control points per line, equally spaced in arc length", min=2)


@dataclass(frozen=True)
class DeformationConfig:
    variant: str = _f("rigid", "MLS variant: rigid (the paper's), similarity or affine", choices=("rigid", "similarity", "affine"))
    alpha: float = _f(1.0, "weight exponent alpha of w_i = 1 / |p_i - v|^(2 alpha)", exclusive_min=0.0)


@dataclass(frozen=True)
class TScheduleConfig:
    kind: str = _f("constant", "constant: value; ramp: start -> end over the output frames; keys: [[frame, t], ...] linearly interpolated", choices=("constant", "ramp", "keys"))
    value: float = _f(0.5, "t for kind constant", min=0.0, max=1.0)
    start: float = _f(0.0, "t at the first output frame (kind ramp)", min=0.0, max=1.0)
    end: float = _f(1.0, "t at the last output frame (kind ramp)", min=0.0, max=1.0)
    keys: tuple[tuple[float, float], ...] = _f((), "(output frame, t) pairs (kind keys), frames increasing")

    def validate(self):
        if self.kind == "keys":
            if not self.keys:
                raise ValueError(("keys", "kind keys needs at least one [frame, t] pair"))
            frames = [k[0] for k in self.keys]
            if any(b <= a for a, b in zip(frames, frames[1:])):
                raise ValueError(("keys", f"frames must increase strictly, got {frames}"))
            for i, (_, t) in enumerate(self.keys):
                if not 0.0 <= t <= 1.0:
                    raise ValueError((f"keys[{i}]", f"expected t in [0, 1], got {t}"))


@dataclass(frozen=True)
class SpeedConfig:
    mode: str = _f("paper", "none: frame k of both; paper: D1 played at v2/v1 times its speed (section 6.2); interpolated: both resampled to (1 - t) v1 + t v2", choices=("none", "paper", "interpolated"))
    v1: Optional[float] = _f(None, "D1's mean probe speed, m/s (null: read from its run.json)", exclusive_min=0.0)
    v2: Optional[float] = _f(None, "D2's mean probe speed, m/s (null: read from its run.json)", exclusive_min=0.0)


@dataclass(frozen=True)
class InterpolationConfig:
    """Deformation and interpolation of two simulated density sequences."""

    name: str = _f("interpolation", "a label for the run")
    inputs: InputsConfig = _f(InputsConfig(), "the two input run folders")
    centre_lines: CentreLinesConfig = _f(CentreLinesConfig(), "centre lines and control points")
    deformation: DeformationConfig = _f(DeformationConfig(), "the MLS deformation")
    t: TScheduleConfig = _f(TScheduleConfig(), "blend ratio over the output frames")
    speed: SpeedConfig = _f(SpeedConfig(), "playback-speed matching")
    frames: Optional[int] = _f(None, "number of output frames (null: as many as the inputs supply)", min=1)


def load_interpolation_config(path, overrides=()) -> InterpolationConfig:
    return load_config(InterpolationConfig, path, overrides)


def interpolation_config_from_dict(data: dict, src="<dict>") -> InterpolationConfig:
    from clfluid.config.loader import build_dataclass

    return build_dataclass(InterpolationConfig, data, src=src)
