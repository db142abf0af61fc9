"""The validation table of one case, from its saved ``validation.json`` only.

One table per frame window: rows the candidates (each interpolation, the cross-fade, D1,
D2), columns every metric's median over the window; beside it the window's mass-loss
floor, which a mass-preserving method cannot beat in image L1. ``validation.md`` is the Markdown,
``validation_table.json`` the same numbers as rows.
"""

from __future__ import annotations

import json
from pathlib import Path

from clfluid.io.atomic import atomic_write_bytes
from clfluid.validation.metrics import METRIC_LABELS, METRICS
from clfluid.validation.study import read_validation

COLUMNS = (*METRICS, "fold_fraction")
SHORT = {"image_l1": "image L1", "above_floor": "image L1 - floor", "volume_l1": "3D L1", "iou": "IoU",
         "centroid_cells": "centroid (cells)", "mass_ratio": "mass ratio", "detail": "detail", "fold_fraction": "folds"}
SHOWN = ("image_l1", "above_floor", "detail", "volume_l1", "iou", "centroid_cells", "mass_ratio", "fold_fraction")


def _fmt(x, metric):
    if x is None:
        return "n/a"
    return f"{x:.1f}" if metric == "centroid_cells" else f"{x:.2f}"


def table(rec: dict) -> dict:
    """The rows of the table: one per candidate, values keyed ``window -> metric``."""
    floor = rec["mass_loss_floor"]["median"]
    rows = []
    for key, c in rec["candidates"].items():
        values = {}
        for w in rec["windows"]:
            v = {m: c["median"][w].get(m) for m in COLUMNS}
            v["above_floor"] = None if v["image_l1"] is None or floor[w] is None else v["image_l1"] - floor[w]
            values[w] = v
        rows.append({"candidate": key, "label": c["label"], "kind": c["kind"], "values": values})
    labels = {**{m: METRIC_LABELS[m] for m in COLUMNS}, "above_floor": "image rel. L1 minus the mass-loss floor"}
    return {"case": rec["case"], "title": rec["title"], "stages": rec["stages"],
            "windows": rec["windows"], "metrics": list(SHOWN), "labels": labels,
            "rows": rows, "mass_loss_floor": rec["mass_loss_floor"]["median"], "mask_fraction": rec["mask_fraction"],
            "reference_frames": rec["reference_frames"], "every": _every(rec["frames"])}


def _every(frames):
    return frames[1] - frames[0] if len(frames) > 1 else 1


def markdown(tab: dict) -> str:
    scored = "" if tab["every"] == 1 else f", every {tab['every']}th scored"
    lines = [f"## Validation: {tab['title']}", "",
             f"Against the held-out simulation `{tab['stages']['reference']}` ({tab['reference_frames']} frames"
             f"{scored}); inputs `{tab['stages']['first']}` (D1) and `{tab['stages']['second']}` (D2). Medians "
             "over the frames of each window.", ""]
    head = ["candidate"] + [SHORT[m] for m in tab["metrics"]]
    for w, win in tab["windows"].items():
        lo, hi = win["frames"]
        given = ""
        if win.get("given") is not None and list(win["given"]) != [lo, hi]:
            given = f"; {win['given'][0]}..{win['given'][1]} of {win.get('given_at')} frames, scaled"
        lines += [f"**{w}**: frames {lo}..{hi}{given}. Mass-loss floor "
                  f"**{_fmt(tab['mass_loss_floor'][w], 'image_l1')}**.", "",
                  "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for r in tab["rows"]:
            lines.append("| " + " | ".join([r["label"]] + [_fmt(r["values"][w][m], m) for m in tab["metrics"]]) + " |")
        lines.append("")
    lines += [f"image L1: `sum |I - I_ref| / sum I_ref` of the depth-integrated images (summed over z); 3D L1: the "
              f"same on the fields; IoU: of the image masks `I > {tab['mask_fraction']:g} max(I_ref)`; centroid: "
              "distance of the density-weighted centres; mass ratio: `sum D / sum D_ref`; detail: `hf(I) / hf(I_ref)`, "
              "`hf(I) = sum |I - G(I)| / sum I` with a Gaussian blur G of 2 pixels (under 1: blurred); folds: the "
              "interpolation's fold fraction (`diagnostics.fold_fraction` in its run.json; n/a: not recorded; 0 "
              "for the undeformed cross-fade and inputs). Mass-loss floor: `1 - ((1 - t) M1 + t M2) / M_ref`, the "
              "image L1 a method that keeps the inputs' mass cannot go below where it is positive.", ""]
    return "\n".join(lines)


def write_table(folder) -> list[Path]:
    """Write ``validation.md`` and ``validation_table.json`` into a validate stage's folder."""
    folder = Path(folder)
    tab = table(read_validation(folder))
    md = atomic_write_bytes(folder / "validation.md", markdown(tab).encode())
    js = atomic_write_bytes(folder / "validation_table.json", (json.dumps(tab, indent=2) + "\n").encode())
    return [Path(md), Path(js)]


__all__ = ["COLUMNS", "SHOWN", "markdown", "table", "write_table"]
