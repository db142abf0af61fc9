"""How dense must a family be: the family-density study's errors against the spacing,
drawn from its saved ``density.json`` only (:mod:`clfluid.validation.density`).

Inputs: ``study``, the study's folder. Left: every held-out member's median image
relative L1 (interpolation: filled, cross-fade of the same neighbours: open) against the
spacing of the neighbours it was interpolated from, and the medians per spacing as lines.
Right: the same per held-out parameter value, one line per spacing.

Options: ``metric`` (``image_l1``, ``volume_l1``, ``iou``, ``mass_ratio``; default
``image_l1``), ``window`` (which of the study's frame windows; default its last),
``parameter`` (the axis label of the family's parameter), ``title``.
"""

from __future__ import annotations

import json

from clfluid.validation.density import DENSITY_JSON
from clfluid.validation.metrics import METRICS
from paper_figures.common import figure_error, one, pyplot, save, save_json

LABELS = {"image_l1": "image relative L1", "volume_l1": "3D relative L1", "iou": "IoU of the smoke masks",
          "centroid_cells": "centroid distance (cells)", "mass_ratio": "mass ratio"}


def draw(inputs, options, out, name="density"):
    folder = one(inputs, "study")
    path = folder / DENSITY_JSON
    if not path.is_file():
        raise figure_error(f"{folder}: no {DENSITY_JSON}; run the family-density study first")
    rec = json.loads(path.read_text())
    metric = options.get("metric", "image_l1")
    if metric not in METRICS:
        raise figure_error(f"option metric: expected one of {list(METRICS)}, got {metric!r}")
    window = options.get("window", list(rec["windows"])[-1])
    if window not in rec["windows"]:
        raise figure_error(f"option window: expected one of {list(rec['windows'])}, got {window!r}")
    plt = pyplot()
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 3.8), dpi=110)
    spacings = rec["spacings"]
    for cand, style in (("interpolation", dict(marker="o")), ("cross-fade", dict(marker="o", mfc="none"))):
        xs = [r["spacing"] for r in rec["rows"]]
        ys = [r["median"][window][cand][metric] for r in rec["rows"]]
        ax.plot(xs, ys, ls="none", color="C0" if cand == "interpolation" else "C3", alpha=0.6, **style)
        ax.plot(spacings, [rec["by_spacing"][str(s)][window][cand][metric] for s in spacings],
                color="C0" if cand == "interpolation" else "C3", label=cand)
    ax.set_xticks(spacings)
    ax.set_xlabel("spacing of the neighbours (members on each side)")
    ax.set_ylabel(LABELS[metric])
    ax.legend(frameon=False)
    for n, s in enumerate(spacings):
        rows = [r for r in rec["rows"] if r["spacing"] == s]
        bx.plot([r["value"] for r in rows], [r["median"][window]["interpolation"][metric] for r in rows], "o-",
                color=f"C{n}", label=f"spacing {s}")
    bx.set_xlabel(options.get("parameter", "parameter value of the held-out member"))
    bx.set_ylabel(LABELS[metric])
    bx.legend(frameon=False)
    span = rec["windows"][window]
    fig.suptitle(options.get("title", "interpolating a held-out member from neighbours further apart")
                 + f" (medians over frames {span[0]}..{span[1]})")
    fig.tight_layout()
    png = save(fig, out / f"{name}.png")
    js = save_json({"metric": metric, "window": window,
                    "by_spacing": {s: rec["by_spacing"][str(s)][window] for s in spacings}},
                   out / f"{name}.json")
    return [png, js]
