"""Is the volume tube in-between of a calm and a depth-wind plume closer to the
half-wind simulation than a cross-fade? (issue #13 part 5, the real case)

Runs ``experiments/simulations/depth_quick.yaml`` three times, with the wind ramping to
0 (D1), ``--wind`` (D2) and half of it (the reference), then at each checked frame:
centre lines of D1 and D2 (``clfluid.deform.centre_line.extract``), lifted to 3D
(``clfluid.deform.depth_curve.DepthCurve.lift``), target r = (p + q) / 2, the volume
tube in-between at t = 0.5 (``VolumeTubeDeform.frame``), and the 3D relative L1
distance to the reference of: the volume tube, the same tube with the depth ignored
(both curves at mid-depth), and the cross-fade 0.5 D1 + 0.5 D2.

    python experiments/checks/depth_inbetween.py --out runs/depth_inbetween
    python experiments/checks/depth_inbetween.py --out runs/depth_tiny --set grid.resolution=[24,24,12] --set time.steps=40
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "experiments" / "simulations" / "depth_quick.yaml"


def simulate(out, end, sets):
    cmd = [sys.executable, "-m", "clfluid", "simulate", str(CONFIG), "--out", str(out), "--overwrite",
           "--no-progress", "--set", f"wind.strength.end={end}"]
    for s in sets:
        cmd += ["--set", s]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="folder for the three runs and results.json")
    ap.add_argument("--wind", type=float, default=0.2, help="D2's final wind, m/s^2 (default 0.2)")
    ap.add_argument("--set", action="append", default=[], help="override for all three runs (repeatable)")
    ap.add_argument("--frames", default=None, help="frames to check, comma separated (default: 1/3, 1/2, 3/4, last)")
    ap.add_argument("--lattice", type=int, default=None, help="map lattice step (default: VolumeTubeDeform's)")
    args = ap.parse_args(argv)

    import pyopencl.array as cla

    from clfluid.cl import get_runtime
    from clfluid.deform import centre_line
    from clfluid.deform.depth_curve import DepthCurve
    from clfluid.deform.tube_volume import DEFAULT_LATTICE, VolumeTubeDeform
    from clfluid.io.frames import list_frames, read_frame

    out = Path(args.out)
    lattice = DEFAULT_LATTICE if args.lattice is None else args.lattice
    runs = {"calm": 0.0, "windy": args.wind, "reference": args.wind / 2}
    for name, end in runs.items():
        simulate(out / name, end, args.set)
    paths = {name: list_frames(out / name) for name in runs}
    n = len(paths["calm"])
    frames = [int(f) for f in args.frames.split(",")] if args.frames else sorted({n // 3, n // 2, 3 * n // 4, n - 1})
    rt = get_runtime()
    dc = DepthCurve(rt)
    rows = []
    for fi in frames:
        d1, d2, dr = (np.maximum(read_frame(paths[k][fi]).density, 0).astype(np.float32) for k in runs)
        shape = d1.shape
        nz = shape[0]
        dev = [cla.to_device(rt.queue, d) for d in (d1, d2)]
        m = max(16, shape[1])
        p, q = (dc.lift(x, centre_line.resample(centre_line.extract(d, axis="y"), m)) for x, d in zip(dev, (d1, d2)))
        vt = VolumeTubeDeform(rt, shape, lattice=lattice)
        fall = dict(inner=shape[2] / 8, outer=shape[2] / 2.4)
        tube, fold = vt.frame(dev[0], dev[1], 0.5 * (p + q), p, q, 0.5, **fall)
        tube = tube.get()
        p0, q0 = p.copy(), q.copy()
        p0[:, 2] = q0[:, 2] = nz / 2
        flat, _ = vt.frame(dev[0], dev[1], 0.5 * (p0 + q0), p0, q0, 0.5, **fall)

        def rel(a):
            return float(np.abs(a.astype(np.float64) - dr).sum() / dr.sum())

        def zc(d):
            return float((d.sum((1, 2)) * (np.arange(nz) + 0.5)).sum() / d.sum())

        row = {"frame": fi, "volume_tube": rel(tube), "tube_without_depth": rel(flat.get()),
               "cross_fade": rel(0.5 * d1 + 0.5 * d2), "fold_fraction": fold,
               "z_centroid": {"calm": zc(d1), "windy": zc(d2), "reference": zc(dr), "volume_tube": zc(tube)}}
        rows.append(row)
        print(f"frame {fi:3d}: 3D relative L1 to the reference: volume tube {row['volume_tube']:.3f}, "
              f"without depth {row['tube_without_depth']:.3f}, cross-fade {row['cross_fade']:.3f} "
              f"(fold {fold:.4f}); z centroid calm {zc(d1):.2f} windy {zc(d2):.2f} reference {zc(dr):.2f} "
              f"tube {zc(tube):.2f}")
    (out / "results.json").write_text(json.dumps({"frames": rows, "lattice": lattice, "wind": args.wind}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
