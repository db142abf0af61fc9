"""In-betweens laid out on a 2D family's parameter plane, beside held-out simulations,
drawn from saved run folders only.

Inputs: ``members`` (the family's simulations; each one's position on the plane is read
from its run.json at the two dotted config keys of option ``keys``) and
``interpolations`` (interpolations of weighted members, ``inputs.members``; each one sits
at the weighted mean of its members' positions). Every node of the plane shows the
depth-integrated density at one frame: a member that no interpolation lands on is drawn
alone ("simulated"); where an interpolation lands on a member, the member held out is
drawn beside the in-between, with the image relative L1 between them at that frame.
``family_plane.json`` adds, per held-out node, the median image relative L1 over every
``every``-th frame of the in-between and of the cross-fade of the same members with the
same weights.

Options: ``keys`` (two dotted keys, x axis first), ``labels`` (axis labels), ``frame`` (an
index, or a fraction in [0, 1) of the frames; default 0.75), ``every`` (default 3),
``title``.
"""

from __future__ import annotations

import numpy as np

from clfluid.config.loader import value_at
from clfluid.validation.metrics import depth_integrated, rel_l1
from paper_figures.common import density, figure_error, pyplot, run_record, save, save_json, show_column


def _at(config: dict, key: str):
    node = value_at(config, key, None)
    return float(node) if isinstance(node, (int, float)) and not isinstance(node, bool) else None


def _frame(option, count) -> int:
    if isinstance(option, float) and 0.0 <= option < 1.0:
        return int(round(option * (count - 1)))
    return int(np.clip(int(option), 0, count - 1))


def _medians(folder, held, members, count, every):
    """Median image relative L1 over the frames of the in-between in ``folder`` and of the
    weighted cross-fade of its ``members`` against the held-out run ``held``."""
    got, fade = [], []
    for k in range(0, count, max(every, 1)):
        ref = depth_integrated(density(held, k))
        if not ref.sum() > 0:
            continue
        got.append(rel_l1(depth_integrated(density(folder, k)), ref))
        fade.append(rel_l1(sum(w * depth_integrated(density(m, k)) for m, w in members), ref))
    return {"median_image_l1": float(np.median(got)) if got else None,
            "median_crossfade_image_l1": float(np.median(fade)) if fade else None, "frames_every": every}


def draw(inputs, options, out, name="family_plane"):
    keys = options.get("keys")
    if not isinstance(keys, list) or len(keys) != 2 or not all(isinstance(k, str) for k in keys):
        raise figure_error(f"option keys: expected the family's two dotted config keys, got {keys!r}")
    members = inputs.get("members") or []
    interps = inputs.get("interpolations") or []
    if not members or not interps:
        raise figure_error("the family_plane figure needs inputs 'members' (simulations) and 'interpolations'")
    pos = {}
    for folder in members:
        cfg = run_record(folder, "simulation").get("config") or {}
        p = tuple(_at(cfg, k) for k in keys)
        if None in p:
            raise figure_error(f"{folder}/run.json: no number at config keys {keys} (got {p})")
        pos[folder.resolve()] = p
    placed = {}
    for folder in interps:
        rec = run_record(folder, "interpolation")
        ms = (rec.get("inputs") or {}).get("members")
        if not ms:
            raise figure_error(f"{folder}: not an interpolation of weighted members (inputs.members)")
        try:
            p = tuple(sum(m["weight"] * pos[type(folder)(m["dir"]).resolve()][i] for m in ms) for i in range(2))
        except KeyError as exc:
            raise figure_error(f"{folder}: member {exc.args[0]} is not among the figure's members") from None
        held = next((f for f, q in pos.items() if np.allclose(q, p, atol=1e-9)), None)
        if held is None:
            raise figure_error(f"{folder}: lands at {p}, which is no member's position: nothing to compare with")
        placed[held] = (folder, [(type(folder)(m["dir"]).resolve(), m["weight"]) for m in ms])
    xs, ys = sorted({p[0] for p in pos.values()}), sorted({p[1] for p in pos.values()})
    count = run_record(members[0])["frames"]["count"]
    k = _frame(options.get("frame", 0.75), count)
    images = {f: depth_integrated(density(f, k)) for f in pos}
    vmax = max(float(im.max()) for im in images.values()) or 1.0
    plt = pyplot()
    fig = plt.figure(figsize=(2.6 * len(xs) * 1.6, 2.6 * len(ys) + 0.8), dpi=110)
    grid = fig.add_gridspec(len(ys), 2 * len(xs), wspace=0.05, hspace=0.35)
    labels = options.get("labels") or keys
    shown = []
    for f, (x, y) in pos.items():
        row, col = len(ys) - 1 - ys.index(y), 2 * xs.index(x)
        at = f"{labels[0]} {x:g}, {labels[1]} {y:g}"
        if f in placed:
            folder, ms = placed[f]
            interp = depth_integrated(density(folder, k))
            l1 = rel_l1(interp, images[f])
            show_column(fig.add_subplot(grid[row, col]), interp, vmax, f"in-between\n{at}")
            show_column(fig.add_subplot(grid[row, col + 1]), images[f], vmax, f"held out (L1 {l1:.2f})")
            shown.append({"x": x, "y": y, "interpolation": folder.name, "held_out": f.name, "image_l1": l1,
                          **_medians(folder, f, ms, count, int(options.get("every", 3)))})
        else:
            show_column(fig.add_subplot(grid[row, col]), images[f], vmax, f"simulated\n{at}")
            shown.append({"x": x, "y": y, "simulated": f.name})
    fig.suptitle(options.get("title", f"in-betweens on the parameter plane (frame {k}): {labels[0]} across, "
                                      f"{labels[1]} up"), fontsize=10)
    png = save(fig, out / f"{name}.png")
    return [png, save_json({"frame": k, "keys": keys, "nodes": shown}, out / f"{name}.json")]
