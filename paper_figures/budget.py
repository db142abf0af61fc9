"""What a budget buys: each budget study's routes to its held-out member, error and detail
against compute cost, drawn from the saved ``budget.json`` only
(:mod:`clfluid.validation.budget`).

Inputs: ``studies``, one or more budget_study folders (one row each). Per row, one panel per
frame window with the median image relative L1 against the route's compute as a share of
the full simulation (log axis), then the detail (the high-pass ratio to the reference; 1 is
the reference's own) of the last window. Coarse simulations: squares joined in grid order;
in-betweens: circles, labelled with how far their members are from the target (+-);
guided in-betweens: triangles, joined in grid order, one line per spacing of their members.

Options: ``titles`` (study folder name -> row title), ``title``.
"""

from __future__ import annotations

from clfluid.validation.budget import BudgetStudyError, read_budget
from paper_figures.common import figure_error, pyplot, save, save_json

MARKERS = {"coarse": "s", "inbetween": "o", "guided": "^"}
NAMES = {"coarse": "coarse simulation", "inbetween": "in-between of members", "guided": "guided in-between"}


def _cells(r):
    return 0 if r["grid"] is None else r["grid"][0] * r["grid"][1] * r["grid"][2]


def _half(r) -> str:
    """How far a route's members are from the target, in the family's parameter."""
    return f"±{(r['from_values'][1] - r['from_values'][0]) / 2:g}"


def _lines(routes):
    """(route, label, colour, the routes drawn as one line): the coarse ones in grid order,
    the guided ones per spacing in grid order, and the in-betweens as points."""
    coarse = sorted((r for r in routes if r["route"] == "coarse"), key=_cells)
    out = [("coarse", NAMES["coarse"], "C2", coarse)] if coarse else []
    guided = sorted({r["spacing"] for r in routes if r["route"] == "guided"}, reverse=True)
    for n, s in enumerate(guided):
        group = sorted((r for r in routes if r["route"] == "guided" and r["spacing"] == s), key=_cells)
        out.append(("guided", f"{NAMES['guided']}, members {_half(group[0])}", ("C3", "C1", "C4", "C5")[n % 4], group))
    out.append(("inbetween", NAMES["inbetween"], "C0", [r for r in routes if r["route"] == "inbetween"]))
    return out


def _cost_axis(ax, xs):
    """A log axis of the cost with plain tick labels (0.1, 0.2, 0.5, 1, 2)."""
    from matplotlib.ticker import FixedLocator, NullFormatter, NullLocator

    ax.set_xscale("log")
    xs = [x for x in xs if x]
    lo, hi = min(xs + [1.0]) / 1.3, max(xs + [1.0]) * 1.3
    ticks = [t for t in (0.02, 0.05, 0.1, 0.2, 0.3, 0.5, 1, 2, 3, 5) if lo <= t <= hi]
    ax.set_xlim(lo, hi)
    ax.xaxis.set_major_locator(FixedLocator(ticks))
    ax.xaxis.set_minor_locator(NullLocator())
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xticklabels([f"{t:g}" for t in ticks])


def draw(inputs, options, out, name="budget"):
    folders = inputs.get("studies") or []
    if not folders:
        raise figure_error("the budget figure needs inputs.studies: one or more budget_study stages")
    try:
        recs = [(f, read_budget(f)) for f in folders]
    except BudgetStudyError as exc:
        raise figure_error(str(exc)) from None
    titles = options.get("titles") or {}
    windows = list(recs[0][1]["windows"])
    plt = pyplot()
    ncol = len(windows) + 1
    fig, axes = plt.subplots(len(recs), ncol, figsize=(3.6 * ncol, 3.2 * len(recs)), dpi=110, squeeze=False)
    for row, (folder, rec) in zip(axes, recs):
        shown = {}
        panels = [(w, "image_l1") for w in windows] + [(windows[-1], "detail")]
        for ax, (w, metric) in zip(row, panels):
            for route, label, colour, group in _lines(rec["routes"]):
                xs = [r["cost_fraction"] for r in group]
                ys = [r["median"][w][metric] for r in group]
                line, = ax.plot(xs, ys, ls="none" if route == "inbetween" else "-", ms=6, marker=MARKERS[route],
                                color=colour)
                shown.setdefault(label, line)
                if route == "inbetween":
                    for r, x, y in zip(group, xs, ys):
                        if y is not None:
                            ax.annotate(_half(r), (x, y), textcoords="offset points", xytext=(5, 2), fontsize=7,
                                        color=colour)
            _cost_axis(ax, [r["cost_fraction"] for r in rec["routes"]])
            ax.axvline(1.0, color="0.6", lw=0.8, ls=":")
            span = f"frames {rec['windows'][w][0]}..{rec['windows'][w][1]}"
            if metric == "detail":
                ax.axhline(1.0, color="0.6", lw=0.8, ls="--")
                ax.set_ylabel(f"detail, {span}")
            else:
                ax.set_ylabel(f"image L1, {span}")
            ax.set_xlabel("compute / full simulation")
        row[0].set_title(titles.get(folder.name, f"{folder.name}: target {rec['target']:g}"), loc="left", fontsize=9)
        row[-1].legend(handles=list(shown.values()), labels=list(shown), fontsize=7, frameon=False, loc="best")
    fig.suptitle(options.get("title", "what a budget buys: the routes to a held-out member"))
    fig.tight_layout()
    png = save(fig, out / f"{name}.png")
    js = save_json({f.name: [{k: r[k] for k in ("route", "label", "spacing", "grid", "cost_s", "cost_fraction")}
                             | {"median": r["median"]} for r in rec["routes"]] for f, rec in recs}, out / f"{name}.json")
    return [png, js]
