"""The validation study at a glance: one row per case, drawn from saved outputs only.

Inputs: ``cases``, a list of validate stages. Each row shows the depth-integrated density
at one frame of D1, D2, the held-out reference, the interpolation, the cross-fade
``(1 - t) D1 + t D2`` and the difference interpolation - reference (red: too much smoke,
blue: missing), and a small panel of every candidate's image relative L1 over the frames,
read from the stage's ``validation.json``. The frames come from the run folders of the
stages that validation.json names, found beside the validate stage's own folder.

Options: ``frame`` (an index, or a fraction in [0, 1) of the reference's frames; default
0.75), ``interpolation`` (which interpolation stage to show; default the case's first),
``title``.
"""

from __future__ import annotations

import numpy as np

from clfluid.validation.metrics import crossfade, depth_integrated
from clfluid.validation.study import CROSSFADE, read_validation
from paper_figures.common import density, figure_error, pyplot, save, save_json, show_column

STYLES = {"interpolation": "-", "cross-fade": "--", "input": ":", "guide": "-."}


def _frame(option, count) -> int:
    if isinstance(option, float) and 0.0 <= option < 1.0:
        return int(round(option * (count - 1)))
    return int(np.clip(int(option), 0, count - 1))


def draw(inputs, options, out, name="validation"):
    cases = inputs.get("cases") or []
    if not cases:
        raise figure_error("the validation figure needs input 'cases': a list of validate stages")
    plt = pyplot()
    ncol = 7
    fig = plt.figure(figsize=(2.0 * ncol + 3.2, 2.3 * len(cases) + 0.5), dpi=110)
    grid = fig.add_gridspec(len(cases), ncol, width_ratios=[1] * 6 + [1.6])
    shown = []
    for row, folder in enumerate(cases):
        rec = read_validation(folder)
        base = folder.parent
        stages = rec["stages"]
        which = options.get("interpolation") or stages["interpolation"][0]
        if which not in stages["interpolation"]:
            raise figure_error(f"option interpolation: {which!r} is not an interpolation of {folder} "
                               f"({stages['interpolation']})")
        k = _frame(options.get("frame", 0.75), rec["reference_frames"])
        i = int(np.argmin(np.abs(np.asarray(rec["frames"]) - k)))
        k = rec["frames"][i]
        t = rec["t"][i] if rec["t"][i] is not None else 0.5
        d1, d2 = density(base / stages["first"], k), density(base / stages["second"], k)
        ref = density(base / stages["reference"], k)
        interp = density(base / which, k)
        images = {"D1": depth_integrated(d1), "D2": depth_integrated(d2), "reference": depth_integrated(ref),
                  "interpolation": depth_integrated(interp), "cross-fade": depth_integrated(crossfade(d1, d2, t))}
        vmax = max(float(images["reference"].max()), 1e-12)
        l1 = rec["candidates"][which]["per_frame"]["image_l1"][i]
        titles = {"D1": f"D1 ({stages['first']})", "D2": f"D2 ({stages['second']})",
                  "reference": f"reference ({stages['reference']})",
                  "interpolation": f"{rec['candidates'][which]['label']}\nL1 {_num(l1)}",
                  "cross-fade": f"cross-fade, t = {t:g}\nL1 {_num(rec['candidates'][CROSSFADE]['per_frame']['image_l1'][i])}"}
        for col, key in enumerate(images):
            ax = fig.add_subplot(grid[row, col])
            show_column(ax, images[key], vmax, titles[key])
            if col == 0:
                ax.set_ylabel(f"{rec['case']}\nframe {k}", fontsize=8)
        ax = fig.add_subplot(grid[row, 5])
        diff = images["interpolation"] - images["reference"]
        lim = max(float(np.abs(diff).max()), 1e-12)
        ny, nx = diff.shape
        ax.imshow(diff, origin="lower", cmap="RdBu_r", vmin=-lim, vmax=lim, extent=(0, nx, 0, ny))
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title("interpolation - reference", fontsize=8)
        ax = fig.add_subplot(grid[row, 6])
        for key, c in rec["candidates"].items():
            vals = [np.nan if v is None else v for v in c["per_frame"]["image_l1"]]
            ax.plot(rec["frames"], vals, STYLES.get(c["kind"], "-"), lw=1.1, label=c["label"])
        ax.axvline(k, color="#718096", lw=0.6)
        for j, (wname, w) in enumerate(rec["windows"].items()):    # each window a bracket under the axis top
            y = 0.98 - 0.05 * j
            ax.plot(w["frames"], [y, y], "-|", color="#a0aec0", lw=0.8, ms=3, transform=ax.get_xaxis_transform())
            ax.text(w["frames"][1], y, f" {wname}", transform=ax.get_xaxis_transform(), fontsize=5,
                    va="center", color="#718096")
        ax.set_xlabel("frame", fontsize=7)
        ax.set_ylabel("image rel. L1", fontsize=7)
        ax.set_title(rec["title"], fontsize=7)
        ax.tick_params(labelsize=6)
        ax.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.02, 1.0), frameon=False)
        shown.append({"case": rec["case"], "frame": k, "t": t, "interpolation": which,
                      "image_l1": {key: c["per_frame"]["image_l1"][i] for key, c in rec["candidates"].items()}})
    if options.get("title"):
        fig.suptitle(options["title"], fontsize=10)
    fig.tight_layout()
    png = save(fig, out / f"{name}.png")
    js = save_json({"cases": shown}, out / f"{name}.json")
    return [png, js]


def _num(x):
    return "n/a" if x is None else f"{x:.2f}"
