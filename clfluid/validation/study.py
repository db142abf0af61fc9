"""The validate stage: score in-betweens against a held-out simulation, frame by frame.

Inputs (run folders of other stages): ``first`` and ``second`` (the simulated inputs
D1, D2), ``reference`` (a simulation of the in-between parameter, held out from the
interpolation) and ``interpolation`` (one or more interpolations of D1 and D2). For every
reference frame k the candidates are

* each interpolation's output frame k;
* the cross-fade ``(1 - t) D1 + t D2`` of the inputs' frames k, t that interpolation's t
  at frame k (what a user gets without any deformation);
* D1 and D2 alone, frame k;
* with a ``guide`` input (a simulation of the in-between parameter on a coarser grid over
  the same box, as a guided interpolation reads it): the guide alone, its frames of the
  reference frame's simulated time (two blended where the time falls between) resampled
  trilinearly onto the reference's grid;

and each is scored against reference frame k with :func:`clfluid.validation.metrics.frame_metrics`.
Medians are taken over the frame windows of the stage's options; the mass-loss floor
``1 - ((1 - t) M1 + t M2) / M_ref`` and each interpolation's fold fraction (its
``run.json`` ``diagnostics.fold_fraction``, one value per output frame, when it records
one; 0 for the cross-fade and the inputs, which are not deformed) are reported beside them.

Options (the stage entry's ``options``)::

    windows: {early: [30, 75], all: [30, 177]}   # name -> [first, last] frame, inclusive
    windows_at: 180      # the frame count the windows are given for; runs with another
                         # count (--quick) get them scaled by count / windows_at
    labels: {interp: "interpolation (default)"}   # candidate stage name -> row label
    every: 1             # score every n-th frame
    title: "wind 0 / 0.6 -> 0.3 m/s"

``validation.json`` holds the per-frame scores, the medians per window and the stage names
of every input (the figure finds their folders beside the stage's own).
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

from tqdm import tqdm

from clfluid.errors import ExperimentError
from clfluid.io.formats import FrameError
from clfluid.io.run_folder import RUN_JSON, RunFolder, read_json, split_index, write_json
from clfluid.validation import metrics as M

logger = logging.getLogger(__name__)

VALIDATION_JSON = "validation.json"
OPTIONS = ("windows", "windows_at", "labels", "every", "title")
DEFAULT_WINDOWS = {"all": None}          # None: every frame
CROSSFADE, FIRST, SECOND, GUIDE = "cross-fade", "D1", "D2", "guide"


class ValidationError(ExperimentError):
    """A validate stage's inputs are missing or do not fit together."""


def check_options(options) -> dict:
    """The options of a validate stage, checked; raises ``ValueError((key, message))``."""
    options = dict(options or {})
    for key in options:
        if key not in OPTIONS:
            raise ValueError((key, f"unknown option; a validate stage takes {list(OPTIONS)}"))
    windows = options.get("windows", DEFAULT_WINDOWS)
    if not isinstance(windows, dict) or not windows:
        raise ValueError(("windows", f"expected a mapping of name -> [first, last] frame, got {windows!r}"))
    for name, w in windows.items():
        if w is None:
            continue
        if (not isinstance(w, (list, tuple)) or len(w) != 2 or not all(isinstance(x, int) and not isinstance(x, bool) for x in w)
                or not 0 <= w[0] <= w[1]):
            raise ValueError((f"windows.{name}", f"expected [first, last] frame indices, 0 <= first <= last, got {w!r}"))
    at = options.get("windows_at")
    if at is not None and (not isinstance(at, int) or isinstance(at, bool) or at < 1):
        raise ValueError(("windows_at", f"expected a frame count >= 1, got {at!r}"))
    every = options.get("every", 1)
    if not isinstance(every, int) or isinstance(every, bool) or every < 1:
        raise ValueError(("every", f"expected an integer >= 1, got {every!r}"))
    labels = options.get("labels", {}) or {}
    if not isinstance(labels, dict) or not all(isinstance(v, str) for v in labels.values()):
        raise ValueError(("labels", f"expected a mapping of candidate stage name -> label, got {labels!r}"))
    return {"windows": windows, "windows_at": at, "labels": labels, "every": every, "title": options.get("title")}


def scale_windows(windows: dict, windows_at, count: int) -> dict:
    """Frame windows for a run of ``count`` frames: ``[first, last]`` given for
    ``windows_at`` frames scaled by ``count / windows_at`` (rounded, clamped to the run);
    a window of None is the whole run."""
    out = {}
    for name, w in windows.items():
        if w is None:
            out[name] = [0, count - 1]
            continue
        lo, hi = w
        if windows_at is not None and windows_at != count:
            s = count / windows_at
            lo, hi = math.floor(lo * s + 0.5), math.floor(hi * s + 0.5)
        lo, hi = min(lo, count - 1), min(hi, count - 1)
        out[name] = [lo, max(lo, hi)]
    return out


class RunInput:
    """The frames and record of one input run folder."""

    def __init__(self, role: str, folder: Path, kind: str):
        self.role, self.folder = role, Path(folder)
        path = self.folder / RUN_JSON
        if not path.is_file():
            raise ValidationError(f"{self.folder}: no {RUN_JSON} (input '{role}' of the validate stage); run its stage first")
        self.run = RunFolder(self.folder)
        self.record = self.run.record
        if self.record.get("kind") != kind or self.record.get("status") != "complete":
            raise ValidationError(f"{path}: input '{role}' must be a complete {kind} run, got kind "
                                  f"{self.record.get('kind')!r}, status {self.record.get('status')!r}")
        try:
            self.count = len(self.run)
        except FrameError as exc:
            raise ValidationError(f"{exc} (input '{role}')") from None
        if not self.count:
            raise ValidationError(f"{self.folder}: no frames (input '{role}')")

    @property
    def name(self) -> str:
        return self.folder.name

    def density(self, k: int):
        if k >= self.count:
            return None
        return self.run.read(self.run.indices()[k], check=False).density

    def fold_fraction(self):
        """``diagnostics.fold_fraction`` (one float per output frame), or None when not recorded."""
        ff = (self.record.get("diagnostics") or {}).get("fold_fraction")
        if ff is None:
            return None
        if not isinstance(ff, list) or not all(isinstance(x, (int, float)) for x in ff):
            raise ValidationError(f"{self.folder / 'run.json'}: diagnostics.fold_fraction must be a list of "
                                  f"numbers (one per output frame), got {type(ff).__name__}")
        return [float(x) for x in ff]


def _frame_interval(run: "RunInput") -> float:
    """Simulated seconds from one frame of a simulation run to the next."""
    try:
        t = run.record["config"]["time"]
        return float(t["dt"]) * int(t.get("save_every", 1))
    except (KeyError, TypeError, ValueError):
        raise ValidationError(f"{run.folder / RUN_JSON}: no config.time.dt (input '{run.role}')") from None


class GuideOnReference:
    """A guide run scored alone: its density at a reference frame's simulated time on the
    reference's grid (frame i at (i + 1) * interval; between two frames their linear
    blend; cell centres mapped box to box, the edge values continued)."""

    def __init__(self, run: "RunInput", reference: "RunInput"):
        self.run, self.interval, self.ref_interval = run, _frame_interval(run), _frame_interval(reference)
        self.shape = None
        self._coords = None

    def density(self, k: int, shape):
        from scipy import ndimage   # local: scoring is the only user (see metrics.high_frequency)
        import numpy as np

        i0, s = split_index((k + 1) * self.ref_interval / self.interval - 1.0, self.run.count, 1e-9)
        g = np.asarray(self.run.density(i0), np.float64)
        if s:
            g = (1.0 - s) * g + s * np.asarray(self.run.density(i0 + 1), np.float64)
        if self._coords is None or self.shape != tuple(shape):
            self.shape = tuple(shape)
            axes = [(np.arange(n) + 0.5) * (nc / n) - 0.5 for n, nc in zip(shape, g.shape)]
            self._coords = np.meshgrid(*axes, indexing="ij")
        return ndimage.map_coordinates(g, self._coords, order=1, mode="nearest")


def _one(inputs: dict, role: str) -> Path:
    got = inputs.get(role) or []
    if len(got) != 1:
        raise ValidationError(f"a validate stage needs exactly one stage for input '{role}', got {len(got)}")
    return Path(got[0])


def _t_per_frame(interps: list[RunInput], count: int) -> list:
    """t at each reference frame from the first interpolation; the others must agree."""
    ts = [list(map(float, r.record.get("t", []))) for r in interps]
    if not ts[0]:
        raise ValidationError(f"{interps[0].folder / 'run.json'}: no 't' list")
    for r, t in zip(interps[1:], ts[1:]):
        for k in range(min(len(t), len(ts[0]))):
            if abs(t[k] - ts[0][k]) > 1e-6:
                raise ValidationError(f"the interpolations of one validate stage must share t: {r.name} has t = "
                                      f"{t[k]:g} at frame {k}, {interps[0].name} {ts[0][k]:g} (the cross-fade and "
                                      "the floor use one t per frame)")
    longest = max(ts, key=len)
    return [longest[k] if k < len(longest) else None for k in range(count)]


def _nan_to_none(x):
    return None if x is None or (isinstance(x, float) and not math.isfinite(x)) else float(x)


def validate(inputs: dict, options: dict, out, *, progress=False) -> dict:
    """Score every candidate against the reference; write ``out/validation.json``; return its record."""
    opts = check_options(options)
    first = RunInput("first", _one(inputs, "first"), "simulation")
    second = RunInput("second", _one(inputs, "second"), "simulation")
    reference = RunInput("reference", _one(inputs, "reference"), "simulation")
    if not inputs.get("interpolation"):
        raise ValidationError("a validate stage needs at least one stage for input 'interpolation'")
    interps = [RunInput("interpolation", Path(f), "interpolation") for f in inputs["interpolation"]]
    guide = None
    if inputs.get("guide"):
        guide = GuideOnReference(RunInput("guide", _one(inputs, "guide"), "simulation"), reference)

    count = reference.count
    frames = list(range(0, count, opts["every"]))
    t = _t_per_frame(interps, count)
    labels = opts["labels"]
    cands = {r.name: {"label": labels.get(r.name, r.name), "kind": "interpolation", "stage": r.name} for r in interps}
    cands[CROSSFADE] = {"label": labels.get(CROSSFADE, "cross-fade (1 - t) D1 + t D2"), "kind": "cross-fade", "stage": None}
    cands[FIRST] = {"label": labels.get(FIRST, f"D1 alone ({first.name})"), "kind": "input", "stage": first.name}
    cands[SECOND] = {"label": labels.get(SECOND, f"D2 alone ({second.name})"), "kind": "input", "stage": second.name}
    if guide is not None:
        grid = " x ".join(map(str, guide.run.record.get("config", {}).get("grid", {}).get("resolution", [])))
        cands[GUIDE] = {"label": labels.get(GUIDE, f"the guide alone ({guide.run.name}, {grid})"), "kind": "guide",
                        "stage": guide.run.name}
    scores = {c: {m: [] for m in M.METRICS} for c in cands}
    masses = {"first": [], "second": [], "reference": []}

    bar = None
    if progress:
        bar = tqdm(total=len(frames), desc="validate", unit="frame", leave=False)
    for k in frames:
        ref = reference.density(k)
        d1, d2 = first.density(k), second.density(k)
        fields = {r.name: r.density(k) for r in interps}
        try:
            fields[CROSSFADE] = M.crossfade(d1, d2, t[k]) if not any(x is None for x in (d1, d2, t[k])) else None
        except ValueError as exc:
            raise ValidationError(f"frame {k} of {first.folder} and {second.folder}: {exc}") from None
        fields[FIRST], fields[SECOND] = d1, d2
        if guide is not None:
            fields[GUIDE] = guide.density(k, ref.shape) if ref is not None else None
        reference_k = M.Reference(ref)
        for c, f in fields.items():
            try:
                got = M.frame_metrics(f, reference_k) if f is not None else {}
            except ValueError as exc:
                raise ValidationError(f"frame {k} of {cands[c]['stage'] or c} against {reference.folder}: {exc}") from None
            for m in M.METRICS:
                scores[c][m].append(_nan_to_none(got.get(m)))
        masses["first"].append(M.mass(d1) if d1 is not None else None)
        masses["second"].append(M.mass(d2) if d2 is not None else None)
        masses["reference"].append(reference_k.mass)
        if bar is not None:
            bar.update()
    if bar is not None:
        bar.close()

    floor = []
    for i, k in enumerate(frames):
        m1, m2, mr = masses["first"][i], masses["second"][i], masses["reference"][i]
        floor.append(None if None in (m1, m2, t[k]) else _nan_to_none(float(M.mass_loss_floor(m1, m2, mr, t[k]))))
    folds = {}
    for r in interps:
        ff = r.fold_fraction()
        folds[r.name] = None if ff is None else [ff[k] if k < len(ff) else None for k in frames]
    for c in (CROSSFADE, FIRST, SECOND, GUIDE):
        if c in cands:
            folds[c] = [0.0] * len(frames)

    windows = scale_windows(opts["windows"], opts["windows_at"], count)
    logger.info("validate %s: %d of %d reference frames, %d candidates, windows %s", Path(out).name, len(frames),
                count, len(cands), windows)
    medians, floor_median = {}, {}
    for w, span in windows.items():
        floor_median[w] = M.window_median(floor, frames, span)
        for c in cands:
            med = {m: M.window_median(scores[c][m], frames, span) for m in M.METRICS}
            med["fold_fraction"] = None if folds[c] is None else M.window_median(folds[c], frames, span)
            medians.setdefault(c, {})[w] = med
    for c in cands:
        cands[c].update(per_frame={**scores[c], "fold_fraction": folds[c]}, median=medians[c])

    rec = {
        "kind": "validation",
        "case": Path(out).name,
        "title": opts["title"] or Path(out).name,
        "stages": {"first": first.name, "second": second.name, "reference": reference.name,
                   "interpolation": [r.name for r in interps],
                   **({"guide": guide.run.name} if guide is not None else {})},
        "reference_frames": count,
        "frames": frames,
        "t": [t[k] for k in frames],
        "windows": {w: {"given": opts["windows"][w], "given_at": opts["windows_at"], "frames": span}
                    for w, span in windows.items()},
        "mask_fraction": M.MASK_FRACTION,
        "mass": masses,
        "mass_loss_floor": {"per_frame": floor, "median": floor_median},
        "candidates": cands,
    }
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / VALIDATION_JSON, rec)
    return rec


def read_validation(folder) -> dict:
    """``validation.json`` of a validate stage's folder."""
    path = Path(folder) / VALIDATION_JSON
    if not path.is_file():
        raise ValidationError(f"{folder}: no {VALIDATION_JSON}; run its validate stage first "
                              f"(clfluid run ... --stages {Path(folder).name})")
    rec = read_json(path)
    if rec.get("kind") != "validation":
        raise ValidationError(f"{path}: expected kind 'validation', got {rec.get('kind')!r}")
    return rec


__all__ = ["VALIDATION_JSON", "GuideOnReference", "RunInput", "ValidationError", "check_options", "read_validation",
           "scale_windows", "validate"]
