"""Fig. 3 and Fig. 4: rendered frames of several runs side by side, one run per row.

Inputs: ``rows``, a list of render stages (their ``images/frame_NNNN.png``). Options:
``columns`` (how many frames, evenly spaced over each row's frames, default 6) or
``fractions`` (positions in [0, 1] along each row's sequence), ``labels`` (one per row),
``title``. Each panel is labelled with its source frame and, for an interpolated run,
its t. ``strip.json`` lists the frames shown.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from paper_figures.common import figure_error, save, save_json


def _row(folder: Path):
    path = folder / "render.json"
    if not path.is_file():
        raise figure_error(f"{folder}: no render.json; run its render stage first")
    rec = json.loads(path.read_text())
    indices = list(rec["frames"]["indices"])
    if not indices:
        raise figure_error(f"{path}: no rendered frames")
    source = Path(rec["source"]["run_dir"])
    t = None
    if rec["source"].get("kind") == "interpolation" and (source / "run.json").is_file():
        t = json.loads((source / "run.json").read_text()).get("t")
    return indices, t


def draw(inputs, options, out, name="strip"):
    from clfluid.render.layout import grid

    rows = inputs.get("rows") or []
    if not rows:
        raise figure_error("a strip needs inputs {rows: [render stages ...]}")
    labels = options.get("labels")
    if labels is not None and len(labels) != len(rows):
        raise figure_error(f"options.labels: expected one label per row ({len(rows)}), got {len(labels)}")
    if "fractions" in options:
        fractions = [float(f) for f in options["fractions"]]
        if not all(0.0 <= f <= 1.0 for f in fractions):
            raise figure_error(f"options.fractions: expected values in [0, 1], got {fractions}")
    else:
        fractions = list(np.linspace(0.0, 1.0, int(options.get("columns", 6))))
    images, panel_labels, shown = [], [], []
    for folder in rows:
        indices, t = _row(folder)
        picks = [indices[int(round(f * (len(indices) - 1)))] for f in fractions]
        for k in picks:
            png = folder / "images" / f"frame_{k:04d}.png"
            if not png.is_file():
                raise figure_error(f"{png}: missing; re-run the render stage")
            images.append(png)
            panel_labels.append(f"frame {k}" + (f", t = {t[k]:.2f}" if t is not None and k < len(t) else ""))
        shown.append({"render": str(folder), "frames": picks})
    fig = grid(images, len(rows), len(fractions), panel_labels, row_labels=labels, title=options.get("title"),
               panel_width=float(options.get("panel_width", 1.5)), fontsize=7)
    png = save(fig, out / f"{name}.png")
    return [png, save_json({"rows": shown, "fractions": fractions}, out / f"{name}.json")]
