"""How close the interpolation comes to the simulation it replaces, against two baselines.

Inputs: ``first`` and ``second`` (the simulated inputs), ``interpolation`` and
``reference`` (a simulation of the in-between parameter: the run a user would otherwise
make). For every ``every``-th output frame k (option, default 3), each candidate is
compared with reference frame k by the relative L1 distance ``sum |A - R| / sum |R|``
(:mod:`clfluid.validation.metrics`),
both of the depth-integrated image (what the camera sees) and of the 3D field:

* the interpolation (the stage's own method, the default or the paper's: deform, then blend);
* a plain cross-fade ``(1 - t) D1 + t D2`` at the same source frames and t, without the
  deformation (what the deformation has to beat);
* D1 and D2 alone (at the source frames the interpolation used).

The scale, said in the figure too: 0 is the reference itself, 1 is as far off as an
empty grid (no smoke at all), 2 is as much smoke as the reference with none where it is;
above 1 a candidate is further from the reference than nothing would be.

``compare.json`` holds the per-frame distances and their medians.
"""

from __future__ import annotations

import numpy as np

from clfluid.validation.metrics import crossfade, image_rel_l1, volume_rel_l1
from paper_figures.common import density, frame_count, method_label, one, pyplot, run_record, save, save_json

CANDIDATES = ("interpolation", "cross-fade", "D1 alone", "D2 alone")

#: what the values of ``sum |A - R| / sum R`` mean, printed under the plots
SCALE = ("relative L1 = sum |A - R| / sum R over the cells (image: pixels): 0 is the reference itself, "
         "1 as far off as an empty grid (no smoke at all), 2 as much smoke as the reference but none where it is")


def draw(inputs, options, out, name="compare"):
    interp_dir, ref_dir = one(inputs, "interpolation"), one(inputs, "reference")
    first, second = one(inputs, "first"), one(inputs, "second")
    rec = run_record(interp_dir, "interpolation")
    every = max(int(options.get("every", 3)), 1)
    ks = list(range(0, min(frame_count(interp_dir), frame_count(ref_dir)), every))
    dist = {c: {"image": [], "volume": []} for c in CANDIDATES}
    for k in ks:
        t = float(rec["t"][k])
        ref = density(ref_dir, k)
        d1 = density(first, rec["source_index"]["first"][k])
        d2 = density(second, rec["source_index"]["second"][k])
        fields = {"interpolation": density(interp_dir, k),
                  "cross-fade": crossfade(d1, d2, t), "D1 alone": d1, "D2 alone": d2}
        for c, f in fields.items():
            dist[c]["image"].append(image_rel_l1(f, ref))
            dist[c]["volume"].append(volume_rel_l1(f, ref))
    medians = {c: {m: float(np.median(v)) for m, v in d.items()} for c, d in dist.items()}

    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.8), dpi=110, sharey=True)
    styles = {"interpolation": ("#2b6cb0", "-"), "cross-fade": ("#c05621", "--"),
              "D1 alone": ("#718096", ":"), "D2 alone": ("#a0aec0", "-.")}
    for ax, metric, title in ((axes[0], "image", "depth-integrated image"), (axes[1], "volume", "3D density")):
        for c in CANDIDATES:
            colour, ls = styles[c]
            ax.plot(ks, dist[c][metric], ls, color=colour, lw=1.4,
                    label=f"{c} (median {medians[c][metric]:.2f})")
        ax.axhline(1.0, color="#4a5568", lw=0.8, ls=(0, (1, 3)))
        ax.annotate("1: as far off as no smoke at all", (0.99, 1.0), xycoords=("axes fraction", "data"),
                    xytext=(0, -2), textcoords="offset points", fontsize=6.5, color="#4a5568", ha="right", va="top")
        ax.set_xlabel("output frame")
        ax.set_title(f"distance to the simulated reference: {title}", fontsize=8)
        ax.legend(fontsize=7)
    axes[0].set_ylabel("relative L1 distance (0: the reference)")
    fig.suptitle(f"{method_label(rec)}, against the simulated reference", fontsize=9)
    fig.text(0.5, 0.01, SCALE, ha="center", va="bottom", fontsize=6.5, color="#4a5568", wrap=True)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    png = save(fig, out / f"{name}.png")
    js = save_json({"frames": ks, "distance": dist, "median": medians, "reference": str(ref_dir),
                    "interpolation": str(interp_dir)}, out / f"{name}.json")
    return [png, js]
