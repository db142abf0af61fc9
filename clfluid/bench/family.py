"""A family's simulations serially and on a local Dask cluster: wall time and kernel cost.

``python -m clfluid.bench.family EXPERIMENT FAMILY [--workers 2] [--quick] [--out DIR]``
runs the family's members (``clfluid run EXPERIMENT --stages FAMILY``) once one after
another and once on ``--workers`` local Dask workers, each into a fresh folder, and
prints per mode: the wall time of the whole command, the summed stage wall times, and
the members' median milliseconds per simulation step (total and projection), which show
what one worker's share of the cores costs the kernels. The frames of the two runs are
compared byte for byte. Results: docs/dask.md.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path


def run_mode(experiment, family, out: Path, extra, quick) -> dict:
    cmd = [sys.executable, "-m", "clfluid", "run", str(experiment), "--stages", family, "--out", str(out),
           "--no-progress", *(["--quick"] if quick else []), *extra]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    rec = json.loads((out / "experiment.json").read_text())
    members = rec["families"][family]["members"]
    ms, proj, stage_wall = [], [], []
    for m in members:
        t = json.loads((out / m / "run.json").read_text())["timings"]
        ms.append(t["median_ms_per_step"])
        proj.append(t["stages_ms_per_step"]["projection"])
        stage_wall.append(rec["runs"][m]["wall_s"])
    return {"wall_s": wall, "stage_wall_s": sum(stage_wall), "ms_per_step": statistics.median(ms),
            "projection_ms_per_step": statistics.median(proj), "members": len(members)}


def frames(out: Path) -> dict:
    return {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted(out.glob("*/frames/*"))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m clfluid.bench.family", description=__doc__.split("\n\n")[0])
    ap.add_argument("experiment")
    ap.add_argument("family")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default="runs/bench-family", help="folder for the two runs (replaced)")
    args = ap.parse_args(argv)
    root = Path(args.out)
    shutil.rmtree(root, ignore_errors=True)
    serial = run_mode(args.experiment, args.family, root / "serial", [], args.quick)
    dask = run_mode(args.experiment, args.family, root / "dask", ["--workers", str(args.workers)], args.quick)
    same = frames(root / "serial") == frames(root / "dask")
    print(f"{serial['members']} members of {args.family} ({args.experiment}{', --quick' if args.quick else ''})")
    print("| run | wall s | sum of stage walls s | median ms/step | projection ms/step |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for label, r in (("serial", serial), (f"--workers {args.workers}", dask)):
        print(f"| {label} | {r['wall_s']:.1f} | {r['stage_wall_s']:.1f} | {r['ms_per_step']:.1f} | "
              f"{r['projection_ms_per_step']:.1f} |")
    print(f"wall time ratio serial / workers: {serial['wall_s'] / dask['wall_s']:.2f}; frames byte-identical: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
