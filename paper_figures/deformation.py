"""Fig. 2, the deformation: (a) the view-plane rigid MLS map drawn as a deformed grid with
the control points before (p, on D1's line) and after (r, the interpolated line); (b) the
same 2D map applied to depth slices of D1, before and after.

Inputs: ``first`` (the simulate stage of D1) and ``interpolation``. Options: ``t`` or
``frame`` (which output frame's lines), ``grid_lines`` (default 12), ``slices`` (depth
indices, default a quarter, a half and three quarters of the depth). ``grid_slices``
draws (b) alone.
"""

from __future__ import annotations

import numpy as np

from paper_figures.common import (density, draw_line, figure_error, interpolation_frame, one, pyplot, run_record, save,
                                  save_json)
from paper_figures.overview import deformed


def draw(inputs, options, out, name="deformation"):
    from clfluid.reference.mls import mls

    plt = pyplot()
    rec = run_record(one(inputs, "interpolation"), "interpolation")
    if rec["config"]["deformation"].get("method", "mls") != "mls":
        raise figure_error(f"{one(inputs, 'interpolation')}: the deformation figure draws the paper's MLS map; "
                         f"expected an interpolation with deformation.method: mls, got "
                         f"{rec['config']['deformation']['method']}")
    k = interpolation_frame(rec, options)
    t = float(rec["t"][k])
    p = np.asarray(rec["centre_lines"]["control_points_first"][k])
    r = np.asarray(rec["centre_lines"]["intermediate"][k])
    dcfg = rec["config"]["deformation"]
    d1 = density(one(inputs, "first"), rec["source_index"]["first"][k])
    nz, ny, nx = d1.shape
    d1w = deformed(d1, p, r, dcfg["variant"], dcfg["alpha"])
    slices = [int(s) for s in options.get("slices", [nz // 4, nz // 2, (3 * nz) // 4])]
    for s in slices:
        if not 0 <= s < nz:
            raise ValueError(f"options.slices: expected depth indices in [0, {nz}), got {s}")

    fig = plt.figure(figsize=(2.6 * len(slices), 2.5 * 3 + 0.4), dpi=110)
    gs = fig.add_gridspec(3, len(slices))
    a = fig.add_subplot(gs[0, :])
    n_lines = int(options.get("grid_lines", 12))
    fwd = lambda pts: mls(pts, p, r, variant=dcfg["variant"], alpha=dcfg["alpha"])  # noqa: E731
    dense = np.linspace(0, 1, 200)
    drawn = [np.array([[0.0, 0.0], [nx, ny]])]
    for g in np.linspace(0, 1, n_lines + 1):
        for pts in (np.stack([dense * nx, np.full_like(dense, g * ny)], 1),
                    np.stack([np.full_like(dense, g * nx), dense * ny], 1)):
            a.plot(pts[:, 0], pts[:, 1], color="#cbd5e0", lw=0.5)
            m = fwd(pts)
            a.plot(m[:, 0], m[:, 1], color="#4a5568", lw=0.7)
            drawn.append(m)
    draw_line(a, p, "#3182ce", "p: control points on D1's line")
    draw_line(a, r, "#38a169", f"r: their targets (t = {t:.2f})")
    landing = float(np.abs(fwd(p) - r).max())
    # the limits hold the grid and all of its image, which the map may carry past the volume
    lo, hi = np.concatenate(drawn).min(0), np.concatenate(drawn).max(0)
    pad = 0.03 * max(nx, ny)
    a.set_xlim(lo[0] - pad, hi[0] + pad)
    a.set_ylim(lo[1] - pad, hi[1] + pad)
    a.set_aspect("equal")
    a.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0), frameon=False)   # beside, not over, the grid
    a.set_title("(a) rigid MLS in the view plane: the grid (light) and its image (dark)", fontsize=8)
    vmax = float(np.percentile(d1[slices], 99.5)) or 1.0
    for j, s in enumerate(slices):
        for i, (field, label, line) in enumerate(((d1, "D1", p), (d1w, "D1'", r))):
            a = fig.add_subplot(gs[i + 1, j])
            a.imshow(field[s], origin="lower", cmap="magma", vmin=0, vmax=vmax, extent=(0, nx, 0, ny))
            draw_line(a, line, "#68d391" if i else "#63b3ed")
            a.set_xticks([])
            a.set_yticks([])
            a.set_title(f"{'(b) ' if (i, j) == (0, 0) else ''}{label}, depth slice z = {s}", fontsize=8)
    fig.suptitle("Deformation: (a) the view-plane map, (b) applied to each depth slice", fontsize=9)
    fig.tight_layout()
    png = save(fig, out / f"{name}.png")
    js = save_json({"output_frame": k, "t": t, "slices": slices,
                    "max_control_point_landing_error_cells": landing}, out / f"{name}.json")
    return [png, js]
