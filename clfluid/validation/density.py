"""How dense must a family be? Each member of a 1D family interpolated from neighbours.

For a family of simulations at parameter values ``v_0 < v_1 < ... < v_{n-1}`` and a
spacing ``s``, every member ``i`` with ``i - s >= 0`` and ``i + s < n`` is held out and
interpolated from members ``i - s`` and ``i + s`` (``inputs.members`` with the linear
weights of ``v_i`` between them: :mod:`clfluid.deform.members`); each output frame ``k``
is scored against member ``i``'s frame ``k`` with
:func:`clfluid.validation.metrics.frame_metrics`, and so is the cross-fade of the two
neighbours with the same weights. ``density.json`` holds every score and the medians
over each frame window per (spacing, member) and per spacing; ``density.md`` the table.
The figure (``paper_figures/density.py``) draws the error against the spacing.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
from tqdm import tqdm

from clfluid.config.interpolation import config_with_members
from clfluid.config.loader import read_yaml
from clfluid.errors import ClfluidError
from clfluid.io.atomic import atomic_write_bytes
from clfluid.io.formats import FrameError
from clfluid.io.run_folder import RunFolder, write_json
from clfluid.validation import metrics as M

logger = logging.getLogger(__name__)

DENSITY_JSON = "density.json"
DENSITY_MD = "density.md"
#: the candidates scored per held-out member
CANDIDATES = ("interpolation", "cross-fade")


class DensityStudyError(ClfluidError, ValueError):
    """A family that cannot be studied (too few members, unordered values)."""


def held_out(n: int, spacings) -> list[tuple[int, int, int, int]]:
    """``(spacing, member, lower, upper)`` for every member of a family of ``n`` that has
    neighbours ``spacing`` members away on both sides."""
    out = []
    for s in spacings:
        s = int(s)
        if s < 1:
            raise DensityStudyError(f"spacings: expected whole numbers >= 1, got {s}")
        out += [(s, i, i - s, i + s) for i in range(s, n - s)]
    return out


def linear_weight(values, lo, i, hi) -> float:
    """The weight of member ``hi`` for the in-between at ``values[i]``."""
    return float((values[i] - values[lo]) / (values[hi] - values[lo]))


def _frames(folder):
    """The frames of a run folder in whichever format they are (EXR, Zarr, VDB), as a
    list of readers of their densities (float64), in frame order."""
    try:
        run = RunFolder.with_frames(folder)
    except FrameError as exc:
        raise DensityStudyError(str(exc)) from None
    return [_DensityOf(run, i) for i in run.indices()]


class _DensityOf:
    """Frame ``index`` of ``run``, read when called."""

    def __init__(self, run, index):
        self.run, self.index = run, index

    def __call__(self) -> np.ndarray:
        return self.run.density(self.index).astype(np.float64)


def _density(frame):
    return frame()


def study(values, members, interpolation, out, rt, *, spacings=(1, 2, 4), windows=None, every=1,
          progress=False, src=None) -> dict:
    """Run the study of the family ``members`` (run folders) at parameter ``values``
    into folder ``out``: one interpolation folder ``out/s{S}_m{I}`` per held-out member
    (``interpolation``, an interpolation YAML file or its mapping, with its inputs
    replaced; ``src`` names it in errors), then ``density.json`` and
    ``density.md``. ``windows``: name -> ``[first, last]`` frames (inclusive) to take
    medians over (default ``{"all": every frame}``). Returns the record."""
    # here, not at the top: the interpolation costs 0.2 s of import (pyopencl and the
    # deformation's modules), and `clfluid run --list` imports this module (the
    # family_study stage kind) without running anything
    from clfluid.deform.runner import run_interpolation

    values = np.asarray(values, np.float64)
    members = [Path(m) for m in members]
    if len(values) != len(members):
        raise DensityStudyError(f"{len(values)} parameter values for {len(members)} members")
    if len(members) < 3:
        raise DensityStudyError(f"a family of {len(members)} members has none with neighbours on both sides: "
                                "expected at least 3")
    if np.any(np.diff(values) <= 0):
        raise DensityStudyError(f"the family's values must increase, got {values.tolist()}")
    cases = held_out(len(members), spacings)
    if not cases:
        raise DensityStudyError(f"no member of {len(members)} has neighbours at spacings {list(spacings)}")
    if not isinstance(interpolation, dict):
        src = src or str(interpolation)
        interpolation = read_yaml(interpolation)
    src = src or "<interpolation config>"
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    bar = None
    if progress:
        bar = tqdm(total=len(cases), desc=f"family study {out.name}", unit="member", dynamic_ncols=True)
    for s, i, lo, hi in cases:
        w = linear_weight(values, lo, i, hi)
        cfg = config_with_members(interpolation, [(members[lo], 1.0 - w), (members[hi], w)], src=src)
        folder = out / f"s{s}_m{i}"
        logger.info("density study: member %d (%g) from %d and %d, weight %.3f", i, values[i], lo, hi, w)
        run_interpolation(cfg, folder, rt, overwrite=True, progress=False)
        rows.append(_score(s, i, lo, hi, w, values, members, folder, windows, every))
        if bar is not None:
            bar.update()
    if bar is not None:
        bar.close()
    rec = {"kind": "density-study", "values": values.tolist(), "members": [str(m) for m in members],
           "spacings": sorted({r["spacing"] for r in rows}), "windows": rows[0]["windows"], "rows": rows,
           "by_spacing": _by_spacing(rows)}
    write_json(out / DENSITY_JSON, rec)
    atomic_write_bytes(out / DENSITY_MD, markdown(rec).encode())
    return rec


def window_frames(windows, count: int, every=1):
    """``(windows, frames)`` for runs of ``count`` frames: each window ``[first, last]``
    clamped to the run (default ``{"all": every frame}``), and every ``every``-th frame from
    the first window's start to the last one's end, the frames scored."""
    windows = {"all": [0, count - 1]} if not windows else {n: [int(a), min(int(b), count - 1)]
                                                            for n, (a, b) in windows.items()}
    frames = list(range(min(a for a, _ in windows.values()), max(b for _, b in windows.values()) + 1,
                        max(int(every), 1)))
    return windows, frames


def _score(s, i, lo, hi, w, values, members, folder, windows, every):
    ref_paths, lo_paths, hi_paths, out_paths = (_frames(f) for f in (members[i], members[lo], members[hi], folder))
    count = min(len(ref_paths), len(lo_paths), len(hi_paths), len(out_paths))
    windows, frames = window_frames(windows, count, every)
    scores = {c: {m: [] for m in M.METRICS} for c in CANDIDATES}
    for k in frames:
        ref = M.Reference(_density(ref_paths[k]))
        fields = {"interpolation": _density(out_paths[k]),
                  "cross-fade": M.crossfade(_density(lo_paths[k]), _density(hi_paths[k]), w)}
        for c, f in fields.items():
            got = M.frame_metrics(f, ref)
            for m in M.METRICS:
                scores[c][m].append(got[m])
    median = {n: {c: {m: M.window_median(v, frames, span) for m, v in scores[c].items()} for c in CANDIDATES}
              for n, span in windows.items()}
    return {"spacing": s, "member": i, "value": float(values[i]), "from": [lo, hi],
            "from_values": [float(values[lo]), float(values[hi])], "weight": w, "frames": frames,
            "windows": windows, "per_frame": scores, "median": median, "folder": folder.name}


def _median(v):
    v = [x for x in v if x is not None and np.isfinite(x)]
    return float(np.median(v)) if v else None


def _by_spacing(rows):
    out = {}
    for s in sorted({r["spacing"] for r in rows}):
        mine = [r for r in rows if r["spacing"] == s]
        out[str(s)] = {n: {c: {m: _median([r["median"][n][c][m] for r in mine]) for m in M.METRICS}
                           for c in CANDIDATES} for n in rows[0]["windows"]}
        out[str(s)]["members"] = len(mine)
    return out


def markdown(rec) -> str:
    """The study's tables, one per frame window: per spacing and held-out member, image
    L1, IoU and mass ratio of the interpolation and the cross-fade's image L1 (medians
    over the window's frames), then the medians over the members per spacing."""
    def f(x, d=2):
        return "n/a" if x is None else f"{x:.{d}f}"

    lines = []
    for n, span in rec["windows"].items():
        lines += [f"Frames {span[0]}..{span[1]} ({n}):", "",
                  "| spacing | held out | from | image L1 | IoU | mass ratio | cross-fade image L1 |",
                  "| --- | --- | --- | --- | --- | --- | --- |"]
        for r in rec["rows"]:
            a, b = r["median"][n]["interpolation"], r["median"][n]["cross-fade"]
            lines.append(f"| {r['spacing']} | {r['value']:g} | {r['from_values'][0]:g}, {r['from_values'][1]:g} | "
                         f"{f(a['image_l1'])} | {f(a['iou'])} | {f(a['mass_ratio'])} | {f(b['image_l1'])} |")
        lines += ["", "| spacing | members | median image L1 | median cross-fade image L1 |",
                  "| --- | --- | --- | --- |"]
        for s, v in rec["by_spacing"].items():
            lines.append(f"| {s} | {v['members']} | {f(v[n]['interpolation']['image_l1'])} | "
                         f"{f(v[n]['cross-fade']['image_l1'])} |")
        lines.append("")
    return "\n".join(lines)
