"""Schema of an interpolation config (``clfluid interpolate CONFIG.yaml``).

Two simulated sequences D1 and D2 (run folders written by ``clfluid simulate``) are
deformed to a common, interpolated centre line and blended with ratio t (METHOD.md
section 4). Lengths are in cells of the view plane (x horizontal, y up; cell i's
centre at x = i + 0.5); frame indices count the inputs' saved frames.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, Optional

from clfluid.config.loader import apply_overrides, build_dataclass, load_config, option as _f, read_config
from clfluid.config.simulation import FrameOutputConfig


@dataclass(frozen=True)
class MemberConfig:
    run: str = _f(None, "run folder of this input, as written by clfluid simulate", path=True)
    weight: float = _f(None, "its weight in the blend (the weights of all members sum to 1)", min=0.0, max=1.0)

    def validate(self):
        for name in ("run", "weight"):
            if getattr(self, name) is None:
                raise ValueError((name, "missing"))


#: how far the members' weights may sum away from 1
WEIGHT_SUM_TOLERANCE = 1e-6


@dataclass(frozen=True)
class InputsConfig:
    first: Optional[str] = _f(None, "run folder of D1 (t = 0), as written by clfluid simulate", path=True)
    second: Optional[str] = _f(None, "run folder of D2 (t = 1)", path=True)
    members: Optional[tuple[MemberConfig, ...]] = _f(None, "instead of first and second: two or more inputs with weights that sum to 1, e.g. the four members around a point of a 2D parameter family ([{run: DIR, weight: W}, ...]; the tube deformation only, t is not used, speed.mode none); `clfluid interpolate --family` fills it in")
    guide: Optional[str] = _f(None, "a simulation of the target parameter on a coarser grid over the same box (a run folder of clfluid simulate; `clfluid interpolate --guide-grid` runs one): it sets the large-scale smoke and the inputs add the fine structure, frame by frame at the same simulated time (the `guide` section; clfluid/deform/guide.py)", path=True)

    def validate(self):
        if self.members is not None:
            if self.first is not None or self.second is not None:
                raise ValueError(("members", "give either first and second or members, not both"))
            if len(self.members) < 2:
                raise ValueError(("members", f"expected at least 2 members, got {len(self.members)}"))
            total = sum(m.weight for m in self.members)
            if abs(total - 1.0) > WEIGHT_SUM_TOLERANCE:
                raise ValueError(("members", f"the weights must sum to 1, got {total:.9g}"))
            return
        for name in ("first", "second"):
            if getattr(self, name) is None:
                raise ValueError((name, "missing: give the run folder written by `clfluid simulate`"))

    def roles(self) -> list[str]:
        """The config keys of the inputs (``first``, ``second``, or ``members``), then ``guide``
        where one is given."""
        return (["members"] if self.members is not None else ["first", "second"]) + \
            (["guide"] if self.guide is not None else [])

    def runs(self) -> list[str]:
        """Every input's run folder, in order (first, second; or the members)."""
        if self.members is not None:
            return [m.run for m in self.members]
        return [self.first, self.second]


@dataclass(frozen=True)
class AutoLineConfig:
    method: str = _f("track", "track: follow the plume from its source in any direction, to where the smoke ends or leaves the grid (clfluid/deform/curves.py); rows: one density-weighted point per height row or column (axis), the paper's setting", choices=("track", "rows"))
    threshold: float = _f(0.1, "track: the curve ends where the smoke's line density falls below this fraction of its largest; rows: rows whose integrated density exceeds this fraction of the densest row's form the line (the paper's setting uses 0.02)", exclusive_min=0.0, max=1.0)
    smooth: float = _f(2.0, "Gaussian smoothing of the line, in rows (rows) or stations (track)", min=0.0)
    axis: str = _f("y", "rows only: y, one point per height row (rising plumes); x, one per column (trailing smoke)", choices=("x", "y"))
    per_frame: bool = _f(True, "extract from every frame (true) or once from the time-averaged density (false)")
    start: Optional[tuple[float, float]] = _f(None, "track: where each curve starts, (x, y) in cells (null: the input simulation's first source, where it is at that frame)")
    half_width: float = _f(0.15, "track: how far across the curve a cross-section looks, as a fraction of the view plane's larger side", exclusive_min=0.0, max=1.0)
    min_radius: float = _f(0.125, "track: the tightest bend the curve may take, radius as a fraction of the view plane's larger side (a plume's rolled-up cap is not followed)", exclusive_min=0.0)

    READS: ClassVar[dict] = {"method": {"track": ("start", "min_radius"), "rows": ("axis",)}}


@dataclass(frozen=True)
class CentreLinesConfig:
    first: Any = _f("auto", "D1's centre line: 'auto', a polyline [[x, y], ...] in cells, or key frames [{frame: F, line: [[x, y], ...]}, ...]")
    second: Any = _f("auto", "D2's centre line, same forms")
    auto: AutoLineConfig = _f(AutoLineConfig(), "how 'auto' lines are extracted")
    control_points: int = _f(32, "mls: n control points per line, equally spaced in arc length", min=2)
    correspondence: str = _f("fraction", "tube: which stations of the two curves meet: fraction, the same fraction of each curve's length (fronts meet fronts); arc, the same arc length from the source, the shorter curve continued straight", choices=("fraction", "arc"))
    step: float = _f(2.0, "tube: spacing of the curves' stations, cells", exclusive_min=0.0)
    stretch_leaving: bool = _f(True, "tube: as a curve reaches the grid's edge, stretch the in-between curve towards the blend of the inputs' curve lengths (the point blend of two curves heading different ways is shorter than either, and the smoke beyond the edge is not seen)")


@dataclass(frozen=True)
class DeformationConfig:
    method: str = _f("tube", "tube: each cell keeps its station, side and distance along the centre curves, fold-free near them (clfluid/deform/tube.py); mls: the paper's moving-least-squares map over control points", choices=("tube", "mls"))
    variant: str = _f("rigid", "mls: variant, rigid (the paper's), similarity or affine", choices=("rigid", "similarity", "affine"))
    alpha: float = _f(1.0, "mls: weight exponent alpha of w_i = 1 / |p_i - v|^(2 alpha)", exclusive_min=0.0)
    width: bool = _f(True, "tube: scale each input's distances from its curve to the in-between plume's width (widths measured along the curves)")
    conserve_mass: bool = _f(True, "tube: weight each warped input by its map's area change |det J|, so the blend's mass is the blend of the inputs' masses")
    falloff: tuple[float, float] = _f((3.0, 6.0), "tube: [inner, outer] distances from the curve, in plume widths (standard deviations across the curve): the tube rule holds within inner and gives way to a smooth translation by outer", exclusive_min=0.0)
    space: str = _f("view-plane", "view-plane: one 2D map applied to every depth slice (the paper's); volume: a 3D map on 3D centre curves (depth motion)", choices=("view-plane", "volume"))

    READS: ClassVar[dict] = {"method": {"tube": ("width", "conserve_mass", "falloff", "space"),
                                        "mls": ("variant", "alpha")}}

    def validate(self):
        if self.falloff[1] <= self.falloff[0]:
            raise ValueError(("falloff", f"expected inner < outer, got {list(self.falloff)}"))
        if self.space == "volume" and self.method != "tube":
            raise ValueError(("space", f"volume needs method: tube (the volume tube map), got method: {self.method}"))


@dataclass(frozen=True)
class TScheduleConfig:
    kind: str = _f("constant", "constant: value; ramp: start -> end over the output frames; keys: [[frame, t], ...] linearly interpolated", choices=("constant", "ramp", "keys"))
    value: float = _f(0.5, "t for kind constant", min=0.0, max=1.0)
    start: float = _f(0.0, "t at the first output frame (kind ramp)", min=0.0, max=1.0)
    end: float = _f(1.0, "t at the last output frame (kind ramp)", min=0.0, max=1.0)
    keys: tuple[tuple[float, float], ...] = _f((), "(output frame, t) pairs (kind keys), frames increasing")

    READS: ClassVar[dict] = {"kind": {"constant": ("value",), "ramp": ("start", "end"), "keys": ("keys",)}}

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
    mode: str = _f("none", "none: the frames of the same simulated time from both (frame k of each where they were saved at the same interval, else at the coarser input's interval; the best measured for inputs whose sources start together: docs/validation.md); paper: D1 played at v2/v1 times its speed (section 6.2), v from the probe; interpolated: both resampled to (1 - t) v1 + t v2", choices=("none", "paper", "interpolated"))
    v1: Optional[float] = _f(None, "D1's mean probe speed, m/s (null: read from its run.json)", exclusive_min=0.0)
    v2: Optional[float] = _f(None, "D2's mean probe speed, m/s (null: read from its run.json)", exclusive_min=0.0)

    READS: ClassVar[dict] = {"mode": {"none": (), "paper": ("v1", "v2"), "interpolated": ("v1", "v2")}}


@dataclass(frozen=True)
class GuideConfig:
    sharpen: Optional[float] = _f(None, "a: how much contrast the guide gets back, g + a (g - G g) with G a Gaussian of 1.5 cells (null: 1.8 times the guide's coarseness h_guide / h - 1)", min=0.0)
    detail: Optional[float] = _f(None, "lam: the weight of the in-between's structure finer than 1 cell, placed where the guide has smoke (null: the guide's coarseness, at most 1; 0: the sharpened guide alone)", min=0.0)


@dataclass(frozen=True)
class InterpolationConfig:
    """Deformation and interpolation of two simulated density sequences."""

    name: str = _f("interpolation", "a label for the run")
    inputs: InputsConfig = _f(InputsConfig(), "the input run folders: first and second, or members with weights")
    centre_lines: CentreLinesConfig = _f(CentreLinesConfig(), "centre curves (tracked by default), and the paper's control points")
    deformation: DeformationConfig = _f(DeformationConfig(), "the deformation: the tube map (default) or the paper's MLS map")
    t: TScheduleConfig = _f(TScheduleConfig(), "blend ratio over the output frames")
    speed: SpeedConfig = _f(SpeedConfig(), "which input frames are blended: the same simulated time (default) or speed-matched (the paper's)")
    frames: Optional[int] = _f(None, "number of output frames (null: as many as the inputs supply)", min=1)
    output: FrameOutputConfig = _f(FrameOutputConfig(), "how the output frames are stored")
    guide: GuideConfig = _f(GuideConfig(), "how a guide (inputs.guide) and the in-between combine: out = max(0, g + a (g - G1.5 g) + lam (I - G1 I) G1 g / G1 I), scaled to the guide's mass")

    # the centre-line keys that only one deformation reads (half_width: the tube's
    # cross-sections, of tracked and of hand-given curves alike)
    READS: ClassVar[dict] = {"deformation.method": {
        "tube": ("centre_lines.correspondence", "centre_lines.step", "centre_lines.stretch_leaving",
                 "centre_lines.auto.half_width"),
        "mls": ("centre_lines.control_points",)}}

    def validate(self):
        if self.inputs.members is None:
            return
        n = len(self.inputs.members)
        if self.deformation.method != "tube":
            raise ValueError(("deformation.method", f"{n} inputs (inputs.members) need the tube deformation, got {self.deformation.method!r}"))
        if self.deformation.space != "view-plane":
            raise ValueError(("deformation.space", f"{n} inputs (inputs.members) are deformed in the view plane only, got {self.deformation.space!r}"))
        if self.speed.mode != "none":
            raise ValueError(("speed.mode", f"{n} inputs (inputs.members) are played frame k with frame k: expected 'none', got {self.speed.mode!r}"))
        for name in ("first", "second"):
            if getattr(self.centre_lines, name) != "auto":
                raise ValueError((f"centre_lines.{name}", "with inputs.members every member's curve is tracked: expected 'auto'"))
        if self.centre_lines.auto.method != "track" or not self.centre_lines.auto.per_frame:
            raise ValueError(("centre_lines.auto", "with inputs.members the curves are tracked per frame: expected method track, per_frame true"))


def load_interpolation_config(path, overrides=(), *, members=None) -> InterpolationConfig:
    """The interpolation config of file ``path`` with ``--set`` ``overrides``; with
    ``members`` (``[(run folder, weight), ...]``) its inputs are those members instead
    of whatever the file says (``clfluid interpolate --family``, the density study)."""
    if members is None:
        return load_config(InterpolationConfig, path, overrides)
    data = apply_overrides(read_config(InterpolationConfig, path), overrides, schema=InterpolationConfig)
    return config_with_members(data, members, src=path)


def config_with_members(data: dict, members, src="<dict>") -> InterpolationConfig:
    """The interpolation config of mapping ``data`` with ``inputs.members`` set to
    ``members``, ``[(run folder, weight), ...]``, whatever inputs ``data`` names."""
    guide = (data.get("inputs") or {}).get("guide")
    data = {**data, "inputs": {"members": [{"run": str(run), "weight": float(w)} for run, w in members],
                               **({"guide": guide} if guide is not None else {})}}
    return interpolation_config_from_dict(data, src=src)


def interpolation_config_from_dict(data: dict, src="<dict>") -> InterpolationConfig:
    return build_dataclass(InterpolationConfig, data, src=src)
