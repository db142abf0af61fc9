"""Fig. 1, the overview: two simulated inputs with their centre lines, the interpolated
centre line, the two deformed fields and their blend, for one output frame.

Inputs: ``first`` and ``second`` (the simulate stages) and ``interpolation``. Options:
``t`` (show the output frame whose t is nearest) or ``frame``. The deformed fields D1' and
D2' are recomputed from the saved input frames and the saved control points (the
paper's MLS) or centre curves (the tube deformation) with the NumPy references
(clfluid.reference); their blend is compared with the saved output frame, and the
largest difference is written to ``overview.json``.
"""

from __future__ import annotations

import numpy as np

from paper_figures.common import (column, density, draw_line, interpolation_frame, method_label, one, pyplot,
                                  run_record, save, save_json, show_column)


def deformed(d, frm, to, variant, alpha):
    """D' = D sampled at the backward map f_{to -> frm} on every depth slice."""
    from clfluid.deform.warp import cell_centres
    from clfluid.reference.mls import mls
    from clfluid.reference.warp import warp

    _, ny, nx = d.shape
    xy = cell_centres(nx, ny).reshape(-1, 2)
    src = mls(xy, np.asarray(to), np.asarray(frm), variant=variant, alpha=alpha).reshape(ny, nx, 2)
    return warp(d, src)


def tube_deformed(d1, d2, lines, k, t, dcfg, correspondence):
    """D1', D2' (each already weighted by its |det J|, not by t) and the three curves of
    output frame ``k`` of a tube interpolation, from its recorded curves."""
    from clfluid.deform import curves
    from clfluid.deform.tube import frame_geometry
    from clfluid.reference.tube import view_plane_frame

    c1 = curves.Curve.from_record(lines["curves_first"][k])
    c2 = curves.Curve.from_record(lines["curves_second"][k])
    p, q, w1, w2 = curves.correspond(c1, c2, rule=correspondence)
    geo = frame_geometry(p, q, w1, w2, t, width=dcfg["width"], falloff=tuple(dcfg["falloff"]),
                         stretch=lines["stretch"][k])
    conserve = dcfg["conserve_mass"]
    # each input alone: the other weighted 0 (t = 0 or 1 keeps only one map)
    d1w, _ = view_plane_frame(d1, d2, geo.stations, geo.handles, 0.0, conserve_mass=conserve)
    d2w, _ = view_plane_frame(d1, d2, geo.stations, geo.handles, 1.0, conserve_mass=conserve)
    return d1w, d2w, c1.points, c2.points, geo.r


def draw(inputs, options, out, name="overview"):
    plt = pyplot()
    interp_dir = one(inputs, "interpolation")
    rec = run_record(interp_dir, "interpolation")
    k = interpolation_frame(rec, options)
    t = float(rec["t"][k])
    i1, i2 = rec["source_index"]["first"][k], rec["source_index"]["second"][k]
    lines = rec["centre_lines"]
    dcfg = rec["config"]["deformation"]
    d1 = density(one(inputs, "first"), i1)
    d2 = density(one(inputs, "second"), i2)
    if dcfg.get("method", "mls") == "tube":
        d1w, d2w, p, q, r = tube_deformed(d1, d2, lines, k, t, dcfg, rec["config"]["centre_lines"]["correspondence"])
    else:
        p = np.asarray(lines["control_points_first"][k])
        q = np.asarray(lines["control_points_second"][k])
        r = np.asarray(lines["intermediate"][k])
        d1w = deformed(d1, p, r, dcfg["variant"], dcfg["alpha"])
        d2w = deformed(d2, q, r, dcfg["variant"], dcfg["alpha"])
    blend = density(interp_dir, k)
    recomputed = (1 - t) * d1w.astype(np.float64) + t * d2w
    diff = float(np.abs(recomputed - blend).max())

    cols = [column(a) for a in (d1, d2, d1w, d2w, blend)]
    vmax = max(float(np.percentile(c, 99.5)) for c in cols) or 1.0
    fig, ax = plt.subplots(2, 3, figsize=(8.4, 6.4), dpi=110)
    show_column(ax[0, 0], cols[0], vmax, f"D1 (frame {i1:.2f}) and its line p")
    draw_line(ax[0, 0], p, "#63b3ed")
    show_column(ax[1, 0], cols[1], vmax, f"D2 (frame {i2:.2f}) and its line q")
    draw_line(ax[1, 0], q, "#f6ad55")
    show_column(ax[0, 1], cols[2], vmax, "D1' : D1 deformed so p -> r")
    draw_line(ax[0, 1], r, "#68d391")
    show_column(ax[1, 1], cols[3], vmax, "D2' : D2 deformed so q -> r")
    draw_line(ax[1, 1], r, "#68d391")
    ny, nx = cols[0].shape
    a = ax[0, 2]
    a.set_xlim(0, nx)
    a.set_ylim(0, ny)
    a.set_aspect("equal")
    draw_line(a, p, "#3182ce", "p (D1)")
    draw_line(a, q, "#dd6b20", "q (D2)")
    draw_line(a, r, "#38a169", "r = (1 - t) p + t q")
    a.legend(fontsize=7, loc="upper left")
    a.set_title(f"centre lines, t = {t:.2f}", fontsize=8)
    a.set_xticks([])
    a.set_yticks([])
    show_column(ax[1, 2], cols[4], vmax, f"blend (1 - t) D1' + t D2' (output frame {k})")
    draw_line(ax[1, 2], r, "#68d391")
    label = method_label(rec)
    fig.suptitle(f"{label}\ntwo simulations -> centre lines -> deformation -> blend "
                 "(depth-integrated density)", fontsize=9)
    fig.tight_layout()
    png = save(fig, out / f"{name}.png")
    js = save_json({"method": label, "output_frame": k, "t": t, "source_index": [i1, i2], "interpolation": str(interp_dir),
                    "max_abs_difference_recomputed_vs_saved": diff,
                    "saved_frame_max_density": float(blend.max())}, out / f"{name}.json")
    return [png, js]
