"""Benchmark of the volume tube deformation per output frame.

For each grid and lattice step: both volume maps (tile pruning, foot search, map
formula, upsampling), the |det J|-weighted trilinear warps, blend and fold count
(:class:`clfluid.deform.tube_volume.VolumeTubeDeform`), as medians over repeats, with
Mcell/s of output; the same frame through the float64 NumPy/SciPy reference
(:func:`clfluid.reference.tube_volume.volume_frame`) timed in the same run (once: it
takes seconds), and the lattice's accuracy against it (90th/99th percentile of the
map error, 3D relative L1 of the frame). The case: two smoke tubes, a vertical plume
and one bent towards the camera (-z) and downwind (+x), ``m`` stations each, the
target their mean (t = 0.5), fall-off 10 -> 30 cells.

Run it as ``python -m clfluid.bench.deform_volume [--resolution NX,NY,NZ] [--lattice L]
[--points M] [--repeats N] [--json FILE]``, or through ``clfluid bench deform --space
volume`` where the CLI's ``deform`` parser has
:func:`clfluid.bench.options.volume_arguments` (``--space``, ``--lattice``).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
import pyopencl.array as cla

from clfluid.bench.options import volume_arguments
from clfluid.bench.sim import parse_resolutions
from clfluid.bench.table import grid, print_table
from clfluid.bench.timing import device_median_ms
from clfluid.cl import get_runtime
from clfluid.deform.tube_volume import VolumeTubeDeform
from clfluid.deform.warp import SliceWarp, cell_centres
from clfluid.io.run_folder import write_json
from clfluid.reference import tube_volume as ref

GRIDS = [(100, 100, 50)]
LATTICES = [1, 2, 3]
STATIONS = 150


def case_curves(shape, m=STATIONS):
    """``(r, p, q)`` (m, 3) for a grid (nz, ny, nx): p vertical, q bent towards the
    camera and downwind, r their mean."""
    nz, ny, nx = shape
    s = np.linspace(0.0, 1.0, m)
    p = np.stack([0.3 * nx + 0 * s, 0.05 * ny + 0.9 * ny * s, 0.5 * nz + 0 * s], 1)
    q = np.stack([0.3 * nx + 0.4 * nx * s ** 2, 0.05 * ny + 0.85 * ny * s, 0.5 * nz - 0.36 * nz * s ** 1.5], 1)
    return 0.5 * (p + q), p, q


def case_fields(shape, p, q, width=4.0):
    """Smoke tubes around p and q: a Gaussian of the distance to the nearest station."""
    nz, ny, nx = shape
    z, y, x = np.meshgrid(np.arange(nz) + 0.5, np.arange(ny) + 0.5, np.arange(nx) + 0.5, indexing="ij")
    pts = np.stack([x.ravel(), y.ravel(), z.ravel()], 1)
    out = []
    for c in (p, q):
        d2 = np.full(len(pts), np.inf)
        for v in c[::2]:
            d2 = np.minimum(d2, np.sum((pts - v) ** 2, axis=1))
        out.append(np.exp(-0.5 * d2 / width ** 2).reshape(shape).astype(np.float32))
    return out


def bench_volume(rt, shape, lattices, *, m=STATIONS, repeats=9, numpy=True, t=0.5) -> list:
    nz, ny, nx = shape
    r, p, q = case_curves(shape, m)
    h1, h2 = case_fields(shape, p, q)
    d1, d2 = cla.to_device(rt.queue, h1), cla.to_device(rt.queue, h2)
    out = cla.empty_like(d1)
    # rays=False (both defaults) where the reference has the option, else its rays
    kw = dict(inner=10.0, outer=30.0, rays=not ref.HAS_RAYS_OPTION)
    expected = None
    numpy_ms = float("nan")
    if numpy:
        t0 = time.perf_counter()
        expected, _, m1, _ = ref.volume_frame(h1, h2, r, p, q, t, **kw)
        numpy_ms = 1e3 * (time.perf_counter() - t0)
    # the view-plane warp+blend of the same fields (kernels/warp.cl), as a yardstick of
    # the machine's state in this run (1.5 ms at (100, 100, 50) on a quiet machine)
    sw = SliceWarp(rt)
    ident = cla.to_device(rt.queue, cell_centres(nx, ny))
    view_ms = device_median_ms(rt, lambda: sw.warp_blend(d1, ident, d2, ident, t, out=out), repeats)
    rows = []
    for lat in lattices:
        v = VolumeTubeDeform(rt, shape, lattice=lat)
        row = {"grid": [nx, ny, nz], "stations": m, "lattice": lat, "view_warp_blend_ms": view_ms}
        row["maps_ms"] = device_median_ms(rt, lambda: v.maps(r, p, q, **kw), repeats)
        row["warp_blend_fold_ms"] = device_median_ms(rt, lambda: v.warp_blend(d1, d2, t, out=out), repeats)
        row["frame_ms"] = device_median_ms(rt, lambda: v.frame(d1, d2, r, p, q, t, out=out, **kw), repeats)
        row["mcell_s"] = nx * ny * nz / (row["frame_ms"] * 1e-3) / 1e6
        _, fold = v.frame(d1, d2, r, p, q, t, out=out, **kw)
        row["fold_fraction"] = fold
        row["numpy_frame_ms"] = numpy_ms
        row["speedup"] = numpy_ms / row["frame_ms"]
        if expected is not None:
            a, _ = v.maps_xyz()
            err = np.linalg.norm(a - m1, axis=-1)
            row["map_err_p90"], row["map_err_p99"] = (float(e) for e in np.percentile(err, [90, 99]))
            row["frame_rel_l1"] = float(np.abs(out.get() - expected).sum() / np.abs(expected).sum())
        rows.append(row)
    return rows


def _or_nan(key):
    return lambda r: r.get(key, float("nan"))


#: the table's columns: (title, format, row key)
VOLUME_COLUMNS = (("grid (nx,ny,nz)", ">16", grid), ("m", "4d", "stations"), ("lat", "3d", "lattice"),
                  ("maps", "7.1f", "maps_ms"), ("warp+fold", "9.1f", "warp_blend_fold_ms"),
                  ("ms/frame", "9.1f", "frame_ms"), ("Mcell/s", "8.1f", "mcell_s"),
                  ("NumPy ms", "9.0f", "numpy_frame_ms"), ("ratio", "6.0f", "speedup"),
                  ("map p90", "8.3f", _or_nan("map_err_p90")), ("map p99", "8.3f", _or_nan("map_err_p99")),
                  ("rel L1", "7.4f", _or_nan("frame_rel_l1")), ("2D w+b", "7.2f", "view_warp_blend_ms"))


def main_volume(args) -> int:
    rt = get_runtime(args.device)
    grids = GRIDS
    if args.resolution:
        grids = parse_resolutions(args.resolution)
    lattices = args.lattice or LATTICES
    m = (args.points or [STATIONS])[0]
    rows = []
    for nx, ny, nz in grids:
        rows += bench_volume(rt, (nz, ny, nx), lattices, m=m, repeats=args.repeats)
    print(f"device: {rt.describe()['device']} ({rt.describe()['platform_version']})")
    print_table(VOLUME_COLUMNS, rows)
    print("\nms are medians; ms/frame = both volume maps + the |J|-weighted warps, blend and fold count "
          "(VolumeTubeDeform.frame); NumPy = the float64 reference frame (clfluid.reference.tube_volume), "
          "same run, once; map p90/p99 (cells) and rel L1 (3D, the frame): the lattice against that reference; "
          "2D w+b = the view-plane warp_blend of the same fields (kernels/warp.cl), a yardstick of the machine's "
          "load in this run (about 1.5 ms on a quiet machine).")
    if args.json:
        write_json(args.json, {"cases": rows, "device": rt.describe()})
    return 0


def _parser():
    ap = argparse.ArgumentParser(prog="python -m clfluid.bench.deform_volume", description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", action="append", default=None, metavar="NX,NY,NZ",
                    help="grid(s), repeatable (default 100,100,50)")
    ap.add_argument("--points", type=int, action="append", default=None, metavar="M",
                    help="stations per curve (default 150)")
    ap.add_argument("--repeats", type=int, default=9, help="timed repeats per case (default 9)")
    ap.add_argument("--json", default=None, help="also write the results to this JSON file")
    ap.add_argument("--device", default=None, help="OpenCL device (default: $CLFLUID_DEVICE, else PoCL CPU)")
    volume_arguments(ap)
    return ap


if __name__ == "__main__":
    sys.exit(main_volume(_parser().parse_args()))
