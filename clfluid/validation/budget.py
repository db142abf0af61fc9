"""What a budget buys: the routes to one held-out member of a family, scored against its
simulation and priced in compute.

The target is member ``i`` of a 1D family (parameter values ``v_0 < ... < v_{n-1}``), whose
own simulation is the reference and whose compute (``run.json`` ``timings.simulate_s``) is
the unit of cost. The routes:

* ``coarse``: a simulation of the target parameter on a coarser grid over the same box (a
  stage of ``inputs.coarse``), scored alone: its frames at each reference frame's simulated
  time, resampled trilinearly onto the reference's grid (as the validate stage scores a
  guide, :class:`clfluid.validation.study.GuideOnReference`). Cost: its own compute.
* ``inbetween``: the default interpolation (the stage's ``config``) of members ``i - s`` and
  ``i + s`` with the linear weights of ``v_i`` between them, for each spacing ``s``. Cost:
  the interpolation's compute (``run.json`` ``timings.compute_s``, run without I/O
  threads so that it is the computation alone, the queue finished before every read and
  write); the members are taken as given (they are the family).
* ``guided``: the same in-between with the coarse simulation as ``inputs.guide``
  (:mod:`clfluid.deform.guide`), for each coarse grid and each of the ``guided_spacings``.
  Cost: the coarse simulation's compute plus the guided interpolation's.

Every route's frame ``k`` is scored against reference frame ``k`` with
:func:`clfluid.validation.metrics.frame_metrics` (image L1 and ``detail`` among them);
medians over each frame window go to ``budget.json`` with each route's cost in seconds and
as a fraction of the reference's; ``budget.md`` holds the table and
``paper_figures/budget.py`` draws error and detail against cost. Compute times are single
runs on the machine the study ran on: the fractions are what it measured, not a model.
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
from clfluid.io.run_folder import RUN_JSON, compute_seconds, read_json, write_json
from clfluid.validation import metrics as M
from clfluid.validation.density import linear_weight, window_frames
from clfluid.validation.study import GuideOnReference, RunInput, ValidationError

logger = logging.getLogger(__name__)

BUDGET_JSON = "budget.json"
BUDGET_MD = "budget.md"
ROUTES = ("coarse", "inbetween", "guided")


class BudgetStudyError(ClfluidError, ValueError):
    """A budget study whose target, spacings or coarse runs do not fit its family."""


def target_index(values, target: float) -> int:
    """The index of the member at parameter value ``target``."""
    values = [float(v) for v in values]
    hits = [i for i, v in enumerate(values) if abs(v - float(target)) <= 1e-9 * max(1.0, abs(v))]
    if not hits:
        raise BudgetStudyError(f"options.target: {target:g} is not a member of the family; its values are {values}")
    return hits[0]


def check_spacings(n: int, i: int, spacings, key: str = "spacings") -> list[int]:
    """``spacings`` (member counts), each with members on both sides of member ``i`` of ``n``."""
    out = []
    for s in spacings:
        if not (isinstance(s, int) and not isinstance(s, bool) and s >= 1):
            raise BudgetStudyError(f"options.{key}: expected whole numbers >= 1, got {s!r}")
        if i - s < 0 or i + s >= n:
            raise BudgetStudyError(f"options.{key}: spacing {s} needs members {i - s} and {i + s} around the target "
                                   f"(member {i}), but the family has members 0..{n - 1}")
        out.append(s)
    return out


def _compute_s(folder: Path) -> float:
    """The compute seconds the complete run in ``folder`` recorded (:func:`~clfluid.io.run_folder.compute_seconds`)."""
    try:
        return compute_seconds(read_json(Path(folder) / RUN_JSON))
    except (KeyError, TypeError, ValueError) as exc:
        raise BudgetStudyError(f"{Path(folder) / RUN_JSON}: no compute time recorded ({exc})") from None


def _grid(run: RunInput) -> list[int]:
    return list(run.record.get("config", {}).get("grid", {}).get("resolution", []))


def study(values, members, coarse, interpolation, out, rt, *, target, spacings=(1, 2, 4), guided_spacings=None,
          windows=None, every=1, progress=False, src=None) -> dict:
    """Run the study into folder ``out`` and return its record (``budget.json``).

    ``values``, ``members``: the family's parameter values and run folders; ``coarse``: run
    folders of simulations of the ``target`` value on coarser grids; ``interpolation``: an
    interpolation YAML file or its mapping, whose inputs are replaced (``src`` names it in
    errors); ``spacings``: the in-betweens' member spacings; ``guided_spacings`` (default:
    the largest spacing): those of the guided ones; ``windows``: name -> ``[first, last]``
    frame (inclusive, default every frame)."""
    from clfluid.deform.runner import run_interpolation   # here: 0.2 s of import, not needed by --list

    values = [float(v) for v in values]
    members = [Path(m) for m in members]
    coarse = [Path(c) for c in coarse]
    if len(values) != len(members):
        raise BudgetStudyError(f"{len(values)} parameter values for {len(members)} members")
    if np.any(np.diff(values) <= 0):
        raise BudgetStudyError(f"the family's values must increase, got {values}")
    i = target_index(values, target)
    spacings = check_spacings(len(members), i, spacings)
    guided_spacings = check_spacings(len(members), i, guided_spacings or [max(spacings)], "guided_spacings")
    if not coarse:
        raise BudgetStudyError("inputs.coarse: expected at least one simulation of the target on a coarser grid")
    interpolation, src = _interpolation_mapping(interpolation, src)
    try:
        reference = RunInput("reference", members[i], "simulation")
        coarse_runs = [RunInput("coarse", c, "simulation") for c in coarse]
    except ValidationError as exc:
        raise BudgetStudyError(str(exc)) from None
    full_s = _compute_s(members[i])
    coarse_s = {c.folder: _compute_s(c.folder) for c in coarse_runs}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)

    routes = [{"route": "coarse", "label": f"coarse {tuple(_grid(c))}", "grid": _grid(c), "spacing": None,
               "folder": str(c.folder), "cost_s": coarse_s[c.folder]} for c in coarse_runs]
    readers = [GuideOnReference(c, reference) for c in coarse_runs]     # one per route: what it scores
    jobs = [(s, None) for s in spacings] + [(s, c) for c in coarse_runs for s in guided_spacings]
    bar = tqdm(total=len(jobs), desc=f"budget study {out.name}", unit="run", dynamic_ncols=True) if progress else None
    for s, c in jobs:
        row, reader = _inbetween(run_interpolation, interpolation, src, values, members, i, s, c, out, rt)
        if c is not None:
            row["cost_s"] += coarse_s[c.folder]
        routes.append(row)
        readers.append(reader)
        if bar is not None:
            bar.update()
    if bar is not None:
        bar.close()
    for r in routes:
        r["cost_fraction"] = r["cost_s"] / full_s if full_s > 0 else None

    _score(routes, readers, reference, windows, every)
    rec = {"kind": "budget-study", "target": values[i], "target_member": str(members[i]), "values": values,
           "reference_compute_s": full_s, "reference_grid": _grid(reference), "spacings": spacings,
           "guided_spacings": guided_spacings, "windows": routes[0]["windows"], "routes": routes}
    write_json(out / BUDGET_JSON, rec)
    atomic_write_bytes(out / BUDGET_MD, markdown(rec).encode())
    return rec


def _interpolation_mapping(interpolation, src):
    """(the interpolation config as a mapping, the name errors give it); a guide of its own
    is refused: the study sets each coarse run as the guide."""
    if not isinstance(interpolation, dict):
        src = src or str(interpolation)
        interpolation = read_yaml(interpolation)
    src = src or "<interpolation config>"
    guide = (interpolation.get("inputs") or {}).get("guide")
    if guide is not None:
        raise BudgetStudyError(f"{src}: inputs.guide: the study sets the guide itself (each of inputs.coarse); "
                               f"got {guide!r}")
    return interpolation, src


def _inbetween(run_interpolation, interpolation, src, values, members, i, s, coarse, out, rt):
    """The in-between of members ``i - s`` and ``i + s`` (guided by run ``coarse``, or None)
    into ``out``: its route record, costed by its own compute, and its frames' reader."""
    lo, hi = i - s, i + s
    w = linear_weight(np.asarray(values), lo, i, hi)
    data = interpolation if coarse is None else {
        **interpolation, "inputs": {**(interpolation.get("inputs") or {}), "guide": str(coarse.folder)}}
    cfg = config_with_members(data, [(members[lo], 1.0 - w), (members[hi], w)], src=src)
    name = f"s{s}" if coarse is None else f"guided_{coarse.folder.name}_s{s}"
    logger.info("budget study: %s, members %g and %g, weight %.3f", name, values[lo], values[hi], w)
    # without I/O threads: the device finishes before every read and write, so compute_s
    # is the computation alone, as a simulation's simulate_s is (clfluid/deform/frame_loop.py)
    run_interpolation(cfg, out / name, rt, overwrite=True, progress=False, io_threads=False)
    cost = _compute_s(out / name)
    pair = f"{values[lo]:g} / {values[hi]:g}"
    row = {"route": "inbetween" if coarse is None else "guided", "spacing": s, "from_values": [values[lo], values[hi]],
           "folder": name, "interpolation_s": cost, "cost_s": cost}
    if coarse is None:
        row.update(label=f"in-between of {pair}", grid=None)
    else:
        row.update(label=f"guided by {tuple(_grid(coarse))}, of {pair}", grid=_grid(coarse), guide=str(coarse.folder))
    try:
        return row, RunInput(row["route"], out / name, "interpolation")
    except ValidationError as exc:
        raise BudgetStudyError(str(exc)) from None


def _score(routes, readers, reference: RunInput, windows, every):
    """Each route's per-frame metrics against the reference and their window medians, in
    place; ``readers``: per route its frames (an interpolation's run, or a coarse run on
    the reference's grid, :class:`~clfluid.validation.study.GuideOnReference`)."""
    count = min([reference.count] + [x.count for x in readers if isinstance(x, RunInput)])
    spans, frames = window_frames(windows, count, every)
    scores = [{m: [] for m in M.METRICS} for _ in routes]
    for k in frames:
        ref = reference.density(k)
        ref_k = M.Reference(ref)
        for reader, score in zip(readers, scores):
            field = reader.density(k, ref.shape) if isinstance(reader, GuideOnReference) else reader.density(k)
            got = M.frame_metrics(np.asarray(field, np.float64), ref_k)
            for m in M.METRICS:
                score[m].append(got[m])
    for r, score in zip(routes, scores):
        r.update(frames=frames, windows=spans, per_frame=score,
                 median={n: {m: M.window_median(v, frames, span) for m, v in score.items()}
                         for n, span in spans.items()})


def markdown(rec) -> str:
    """The study's table: per route its cost (s, and as a share of the full simulation) and,
    per frame window, the median image L1 and detail."""
    def f(x, d=2):
        return "n/a" if x is None else f"{x:.{d}f}"

    names = list(rec["windows"])
    head = " | ".join(f"image L1, {n} ({rec['windows'][n][0]}..{rec['windows'][n][1]}) | detail, {n}" for n in names)
    lines = [f"Target {rec['target']:g} (its simulation on {tuple(rec['reference_grid'])}: "
             f"{rec['reference_compute_s']:.1f} s of compute, the unit of cost)", "",
             f"| route | compute (s) | share of the full simulation | {head} |",
             "| --- | --- | --- | " + " | ".join(["---", "---"] * len(names)) + " |"]
    for r in sorted(rec["routes"], key=lambda r: r["cost_s"]):
        cells = " | ".join(f"{f(r['median'][n]['image_l1'])} | {f(r['median'][n]['detail'])}" for n in names)
        share = "n/a" if r["cost_fraction"] is None else f"{100 * r['cost_fraction']:.0f} %"
        lines.append(f"| {r['label']} | {r['cost_s']:.1f} | {share} | {cells} |")
    lines.append("")
    return "\n".join(lines)


def read_budget(folder) -> dict:
    """``budget.json`` of a budget_study stage's folder."""
    path = Path(folder) / BUDGET_JSON
    if not path.is_file():
        raise BudgetStudyError(f"{folder}: no {BUDGET_JSON}; run its budget_study stage first")
    rec = read_json(path)
    if rec.get("kind") != "budget-study":
        raise BudgetStudyError(f"{path}: expected kind 'budget-study', got {rec.get('kind')!r}")
    return rec


__all__ = ["BUDGET_JSON", "BUDGET_MD", "BudgetStudyError", "check_spacings", "markdown", "read_budget", "study",
           "target_index"]
