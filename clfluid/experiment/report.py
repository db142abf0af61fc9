"""The timing comparison (paper section 7) from saved run records: a Markdown table and a bar chart.

Times come from the stages' own records, measured when they ran: a simulation's compute
is the sum of its stage timers (``run.json`` ``timings.simulate_s``) and its I/O the frame
writing (``frame_io_s``); an interpolation's compute is everything but reading and writing
OpenEXR files (``compute_s``) and its I/O those (``io_s``); the wall time is the stage's
whole run as ``clfluid run`` saw it (``stage.json``), less the OpenCL kernel compilation:
a simulation's warm-up (``run.json`` ``timings.compile_s``) is subtracted, an
interpolation's warm-up ran before its stage was timed (``stage.json`` ``warmup_s``).
Both are listed apart in the report. Nothing is re-run here.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from clfluid.errors import ExperimentError
from clfluid.io.atomic import atomic_write_bytes
from clfluid.io.run_folder import RUN_JSON, compute_seconds, read_json

ROLE_LABELS = {
    "varying": "simulation with the parameter varying (the reference)",
    "reference": "simulation at the in-between parameter (the reference)",
    "inputs": "the input simulations, together",
    "interpolation": "deformation + interpolation",
}


class ReportError(ExperimentError):
    """A run folder the report needs is missing or incomplete."""


def _stage_times(folder: Path) -> dict:
    run = folder / RUN_JSON
    if not run.is_file():
        raise ReportError(f"{folder}: no {RUN_JSON}; run the stage first (clfluid run ... --stages {folder.name})")
    rec = read_json(run)
    t = rec.get("timings", {})
    compile_in_wall = 0.0
    if rec.get("kind") == "simulation":
        compute, io_s = compute_seconds(rec), t["frame_io_s"]
        own_total = t["simulate_s"] + t["frame_io_s"] + t.get("setup_s", 0.0)
        size = f"{rec['steps_done']} steps"
        compile_in_wall = float(t.get("compile_s", 0.0))
    elif rec.get("kind") == "interpolation":
        compute, io_s = compute_seconds(rec), t["io_s"]
        own_total = t["total_s"]
        size = f"{rec['frames']['count']} frames"
    else:
        raise ReportError(f"{folder / RUN_JSON}: expected a simulation or interpolation record, got kind {rec.get('kind')!r}")
    wall = own_total           # the run's own end-to-end time, unless clfluid run timed the stage
    compile_s = compile_in_wall
    stage = folder / "stage.json"
    if stage.is_file():
        srec = read_json(stage)
        if "wall_s" in srec:
            wall = srec["wall_s"] - compile_in_wall
        compile_s += float(srec.get("warmup_s", 0.0))
    recorded = "compile_s" in t if rec["kind"] == "simulation" else stage.is_file() and "warmup_s" in srec
    if not recorded:       # made before clfluid timed the compilation apart: in the wall time
        compile_s = None
    res = rec.get("grid", {}).get("resolution") or rec.get("config", {}).get("grid", {}).get("resolution")
    return {"stage": folder.name, "kind": rec["kind"], "compute_s": float(compute), "io_s": float(io_s),
            "wall_s": float(wall), "compile_s": compile_s, "io_threads": bool(t.get("io_threads", False)), "size": size, "resolution": res,
            "device": rec.get("provenance", {}).get("device", {}), "machine": rec.get("provenance", {}).get("machine")}


def timing_table(inputs: dict[str, list[Path]], options: dict) -> dict:
    """Per role: the summed times of its stages and the paper's figure, with ratios."""
    paper = options.get("paper_s", {}) or {}
    labels = {**ROLE_LABELS, **(options.get("labels", {}) or {})}
    rows = []
    for role, folders in inputs.items():
        parts = [_stage_times(Path(f)) for f in folders]
        rows.append({
            "role": role, "label": labels.get(role, role), "stages": [p["stage"] for p in parts],
            "compute_s": sum(p["compute_s"] for p in parts), "io_s": sum(p["io_s"] for p in parts),
            "wall_s": sum(p["wall_s"] for p in parts), "compile_s": (None if any(p["compile_s"] is None for p in parts)
                                                        else sum(p["compile_s"] for p in parts)),
            "io_threads": any(p["io_threads"] for p in parts),
            "size": ", ".join(p["size"] for p in parts), "paper_s": paper.get(role), "parts": parts,
        })
    # ratios compare wall times: what a user waits for, and what the paper's figures are
    for r in rows:
        r["paper_over_ours"] = (r["paper_s"] / r["wall_s"]) if r["paper_s"] and r["wall_s"] > 0 else None
    interp = next((r for r in rows if r["role"] == "interpolation"), None)
    if interp is not None:
        for r in rows:
            if r is interp:
                continue
            r["over_interpolation"] = r["wall_s"] / interp["wall_s"] if interp["wall_s"] > 0 else None
            r["paper_over_interpolation"] = (r["paper_s"] / interp["paper_s"]) if r["paper_s"] and interp["paper_s"] else None
    return {"rows": rows, "paper_machine": options.get("paper_machine"), "paper_grid": options.get("paper_grid")}


def _fmt(x, unit=" s"):
    if x is None:
        return "–"
    return f"{x:.1f}{unit}" if x >= 10 else f"{x:.2f}{unit}"


def markdown(table: dict, title: str) -> str:
    rows = table["rows"]
    first = rows[0]["parts"][0] if rows and rows[0]["parts"] else {}
    dev = first.get("device", {})
    lines = [f"# Timing: {title}", "",
             f"Measured on {dev.get('device', '?')} ({dev.get('compute_units', '?')} compute units; "
             f"{dev.get('platform_version', dev.get('platform', '?'))}), "
             f"{first.get('machine', '?')}; grid {first.get('resolution')}. "
             f"Paper: {table.get('paper_machine') or 'see METHOD.md section 5'}.", ""]
    paper_grid = table.get("paper_grid")
    if paper_grid and first.get("resolution") and list(first["resolution"]) != list(paper_grid):
        lines += [f"**Not like for like:** this run's grid {list(first['resolution'])} is not the paper's "
                  f"{list(paper_grid)} (a quick run?); the paper columns are for its grid.", ""]
    lines += ["| what | stages | size | compute | I/O | wall | paper | paper / ours | x interpolation | paper: x interpolation |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['label']} | {', '.join(r['stages'])} | {r['size']} | {_fmt(r['compute_s'])} | {_fmt(r['io_s'])} | "
                     f"{_fmt(r['wall_s'])} | {_fmt(r['paper_s'])} | {_fmt(r['paper_over_ours'], 'x')} | "
                     f"{_fmt(r.get('over_interpolation'), 'x')} | {_fmt(r.get('paper_over_interpolation'), 'x')} |")
    lines += ["", "wall: the whole stage as `clfluid run` timed it, less the kernel compilation below, which "
              "the ratios compare (the paper's figures are whole runs too); compute: the kernels and host work, "
              "without OpenEXR reading and writing (I/O). 'x interpolation': how many times longer than the "
              "deformation + interpolation it replaces."]
    compiled = [(p["stage"], p["compile_s"]) for r in rows for p in r["parts"]]
    missing = [name for name, c in compiled if c is None]
    if missing:
        lines += ["", f"**Kernel compilation not recorded** for {', '.join(missing)} (made by an older clfluid): "
                  "their wall times include it, which on a fresh kernel cache is seconds per grid size."]
    else:
        lines += ["", "Kept out of the table: OpenCL kernel compilation and warm-up, "
              + ", ".join(f"{name} {_fmt(c)}" for name, c in compiled)
              + f" ({_fmt(sum(c for _, c in compiled))} in all). PoCL compiles the kernels on the first run of "
              "each grid size and caches them on disk, so a second run compiles next to nothing; each simulation "
              "first runs two throwaway steps and the interpolation two throwaway frames, timed apart, so the "
              "table measures the computation, not the compiler."]
    threaded = [r["label"] for r in rows if r["io_threads"]]
    if threaded:
        lines += ["", f"{', '.join(threaded).capitalize()}: the frames are read and written by threads that "
                  "overlap the compute and share its cores, so compute and I/O add up to more than the wall "
                  "time and compute is only the part not hidden behind I/O; `clfluid interpolate "
                  "--no-io-threads` measures the compute alone."]
    lines.append("")
    return "\n".join(lines)


def bar_chart(table: dict, title: str) -> bytes:
    # here, not at the top: matplotlib.pyplot takes about 0.9 s to import (the experiment
    # layer as a whole about 0.4 s), and only a report stage draws
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = table["rows"]
    y = np.arange(len(rows))
    fig, ax = plt.subplots(figsize=(7.5, 1.8 + 0.75 * len(rows)), dpi=110)
    wall = [r["wall_s"] for r in rows]
    compute = [r["compute_s"] for r in rows]
    paper = [r["paper_s"] or 0.0 for r in rows]
    ax.barh(y - 0.2, wall, 0.38, label="clfluid, wall", color="#90cdf4")
    ax.barh(y - 0.2, compute, 0.16, label="clfluid, compute", color="#2b6cb0")
    ax.barh(y + 0.2, paper, 0.38, label="paper (its machine, its grid)", color="#c05621")
    for yi, w in zip(y, wall):
        ax.text(w, yi - 0.2, f" {_fmt(w)}", va="center", fontsize=7)
    for yi, p in zip(y, paper):
        if p:
            ax.text(p, yi + 0.2, f" {_fmt(p)}", va="center", fontsize=7)
    ax.set_yticks(y, [r["label"] for r in rows], fontsize=8)
    ax.invert_yaxis()
    ax.set_xscale("log")
    ax.set_xlabel("seconds (log scale)")
    ax.set_title(f"Timing: {title}", fontsize=10)
    machine = table.get("paper_machine") or "its own machine"
    grid = table.get("paper_grid")
    note = (f"paper: its own times, on its machine ({machine})" + (f" and grid {list(grid)}" if grid else "")
            + ";\nclfluid: this run on this machine, kernel compilation left out")
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.28), ncol=3, frameon=False)
    fig.tight_layout(rect=(0, 0.09, 1, 1))
    fig.text(0.01, 0.01, note, fontsize=6.5, va="bottom")
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()


def write_report(inputs: dict[str, list[Path]], options: dict, out, *, title="experiment") -> list[Path]:
    """Write ``timing.md``, ``timing.json`` and ``timing.png`` into ``out``; return their paths."""
    table = timing_table(inputs, options)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    md = atomic_write_bytes(out / "timing.md", markdown(table, title).encode())
    js = atomic_write_bytes(out / "timing.json", (json.dumps(table, indent=2) + "\n").encode())
    png = atomic_write_bytes(out / "timing.png", bar_chart(table, title))
    return [Path(md), Path(js), Path(png)]
