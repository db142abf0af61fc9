"""``clfluid bench deform``: the interpolation's cost per output frame, as printed figures.

The default deformation (the tube, :func:`bench_tube_case`), per grid: tracking both
inputs' centre curves in their depth-integrated images (``kernels/track.cl``, both in
one launch as the interpolation does, and the host's steps for comparison), matching them and building
the frame's geometry (host), both maps (far-field MLS + ``tube_map_pair``), the
unfolding (``unfold_maps``, where a map folds) with the |det J| weights and the fold
check, the weighted warp+blend, and the same frame through the NumPy references in the
same run.

The paper's deformation (MLS), for each grid and number of control points n: the two
backward MLS maps (view plane, one ``mls_grid_pair`` launch),
the two slice warps, the blend, and the fused warp+blend that the interpolation uses,
as medians over repeats; the projected compute time of a 180-frame interpolation; and
the same computation through the NumPy/SciPy references (vectorised MLS, SciPy
``map_coordinates`` per slice) timed in the same run. File I/O is not included here
(``clfluid interpolate`` reports it separately in run.json).

End to end (``--interpolation CONFIG``, :func:`bench_interpolation`): the whole
interpolation of a config, as a user runs it, with its file I/O done in the frame loop
(``--no-io-threads``), so that run.json's ``compute_ms_per_frame`` is the computation
alone; repeated into temporary folders, the median and the range printed.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import pyopencl.array as cla

from clfluid.bench.bandwidth import copy_bandwidth
from clfluid.bench.deform_volume import main_volume
from clfluid.bench.sim import parse_resolutions
from clfluid.bench.table import grid, print_table
from clfluid.bench.timing import device_median_ms
from clfluid.cl import get_runtime
from clfluid.config.interpolation import load_interpolation_config
from clfluid.deform import curves
from clfluid.deform.centre_line import resample
from clfluid.deform.interpolate import Interpolator
from clfluid.deform.runner import run_interpolation, warm_up_interpolation
from clfluid.deform.track import device_tracker
from clfluid.deform.tube import TubeDeform, frame_geometry
from clfluid.io.run_folder import write_json
from clfluid.reference import mls as ref_mls
from clfluid.reference import warp as ref_warp
from clfluid.reference.tube import view_plane_frame

GRIDS = [(100, 100, 50), (200, 200, 100)]
CONTROL_POINTS = [32, 64, 128]
PAPER_FRAMES = 180


def _plume(shape, line, width=3.0):
    nz, ny, nx = shape
    y = np.arange(ny)[:, None] + 0.5
    x = np.arange(nx)[None, :] + 0.5
    cx = np.interp(y, line[:, 1], line[:, 0])
    img = np.exp(-0.5 * ((x - cx) / width) ** 2)
    return np.ascontiguousarray(np.broadcast_to(img, shape) * np.linspace(0.5, 1.0, nz)[:, None, None],
                                dtype=np.float32)


def bench_case(rt, shape, n, *, repeats=9, numpy_repeats=1, t=0.5) -> dict:
    nz, ny, nx = shape
    p = resample([(0.3 * nx, 0.05 * ny), (0.3 * nx, 0.9 * ny)], n)
    q = resample([(0.3 * nx, 0.05 * ny), (0.55 * nx, 0.5 * ny), (0.9 * nx, 0.9 * ny)], n)
    h1, h2 = _plume(shape, p), _plume(shape, q)
    q_ = rt.queue
    d1, d2 = cla.to_device(q_, h1), cla.to_device(q_, h2)
    out = cla.empty_like(d1)
    tmp1, tmp2 = cla.empty_like(d1), cla.empty_like(d1)
    interp = Interpolator(rt, shape)
    interp.maps(p, q, t)
    m1, m2 = interp.map1, interp.map2
    w = interp.warper
    res = {
        "grid": [nx, ny, nz], "n": n,
        "map_ms": device_median_ms(rt, lambda: interp.maps(p, q, t), repeats),
        "warp_x2_ms": device_median_ms(rt, lambda: (w.warp(d1, m1, out=tmp1), w.warp(d2, m2, out=tmp2)), repeats),
        "blend_ms": device_median_ms(rt, lambda: w.blend(tmp1, tmp2, t, out=out), repeats),
        "warp_blend_ms": device_median_ms(rt, lambda: w.warp_blend(d1, m1, d2, m2, t, out=out), repeats),
    }
    # what warp_blend moves at the least: both fields and the output once, both maps
    res["warp_blend_gb_s"] = (3 * h1.nbytes + 2 * m1.nbytes) / (res["warp_blend_ms"] * 1e-3) / 1e9
    res["frame_ms"] = res["map_ms"] + res["warp_blend_ms"]
    res["projected_180_frames_s"] = PAPER_FRAMES * res["frame_ms"] / 1e3
    # the NumPy route: the same maps and warp+blend through the references
    r = (1 - t) * p + t * q
    pts = np.stack(np.meshgrid(np.arange(nx) + 0.5, np.arange(ny) + 0.5), axis=-1).reshape(-1, 2)
    times = []
    for _ in range(numpy_repeats):
        t0 = time.perf_counter()
        a = ref_mls.mls(pts, r, p).reshape(ny, nx, 2)
        b = ref_mls.mls(pts, r, q).reshape(ny, nx, 2)
        ref_warp.warp_blend(h1, a, h2, b, t)
        times.append(time.perf_counter() - t0)
    res["numpy_frame_ms"] = 1e3 * statistics.median(times)
    res["speedup"] = res["numpy_frame_ms"] / res["frame_ms"]
    return res


def bench_tube_case(rt, shape, *, repeats=9, numpy_repeats=1, t=0.5) -> dict:
    """Times of one tube-deformed output frame of two synthetic plumes (a straight and a
    bent one, as :func:`bench_case`), medians over ``repeats``; see the module doc."""
    nz, ny, nx = shape
    p = resample([(0.3 * nx, 0.05 * ny), (0.3 * nx, 0.9 * ny)], 64)
    q = resample([(0.3 * nx, 0.05 * ny), (0.55 * nx, 0.5 * ny), (0.9 * nx, 0.9 * ny)], 64)
    h1, h2 = _plume(shape, p), _plume(shape, q)
    i1, i2 = h1.sum(axis=0, dtype=np.float64), h2.sum(axis=0, dtype=np.float64)
    side = max(nx, ny)
    start = (0.3 * nx, 0.05 * ny)
    step = 2.0

    tracker = device_tracker(rt)

    def track(device=tracker):
        return curves.track_many((i1, i2), (start, start), device=device, half_width=0.15 * side, step=step,
                                 max_turn=step / (0.125 * side))

    def geometry():
        c1, c2 = track()
        pp, qq, w1, w2 = curves.correspond(c1, c2)
        return frame_geometry(pp, qq, w1, w2, t)

    q_ = rt.queue
    d1, d2 = cla.to_device(q_, h1), cla.to_device(q_, h2)
    out = cla.empty_like(d1)
    td = TubeDeform(rt, shape)
    geo = geometry()
    td.maps(geo.stations, geo.handles)
    res = {"grid": [nx, ny, nz], "stations": int(geo.stations.shape[0]),
           "curves_ms": device_median_ms(rt, track, repeats),
           "curves_host_ms": device_median_ms(rt, lambda: track(None), repeats),
           "geometry_ms": device_median_ms(rt, geometry, repeats),
           "maps_ms": device_median_ms(rt, lambda: td.maps(geo.stations, geo.handles), repeats),
           "weights_ms": device_median_ms(rt, lambda: td.fold_free_weights(t), repeats)}
    w1, w2, _, res["unfold_steps"] = td.fold_free_weights(t)
    res["warp_blend_ms"] = device_median_ms(rt, lambda: td.warper.warp_blend_weighted(
        d1, td.map1, w1, d2, td.map2, w2, out=out), repeats)
    res["frame_ms"] = res["geometry_ms"] + res["maps_ms"] + res["weights_ms"] + res["warp_blend_ms"]
    res["projected_180_frames_s"] = PAPER_FRAMES * res["frame_ms"] / 1e3
    times = []
    for _ in range(numpy_repeats):
        t0 = time.perf_counter()
        geometry()
        view_plane_frame(h1, h2, geo.stations, geo.handles, t)
        times.append(time.perf_counter() - t0)
    res["numpy_frame_ms"] = 1e3 * statistics.median(times)
    res["speedup"] = res["numpy_frame_ms"] / res["frame_ms"]
    return res


def bench_interpolation(rt, config, overrides=(), *, repeats=3) -> dict:
    """Run the interpolation ``config`` (with ``overrides``) ``repeats`` times into
    temporary folders without I/O threads, after one warm-up; returns run.json's
    ``compute_ms_per_frame`` of each run, their median and the diagnostics of the last."""
    cfg = load_interpolation_config(config, overrides)
    warm_up_interpolation(cfg, rt, src=config)
    runs = []
    with tempfile.TemporaryDirectory(prefix="clfluid-bench-") as tmp:
        for i in range(repeats):
            rec = run_interpolation(cfg, Path(tmp) / f"run{i}", rt, src=config, progress=False, io_threads=False)
            runs.append(rec)
    ms = [r["timings"]["compute_ms_per_frame"] for r in runs]
    diag = runs[-1]["diagnostics"]
    steps = diag.get("unfold_steps", [])
    return {"config": str(config), "overrides": list(overrides), "frames": runs[-1]["frames"]["count"],
            "method": cfg.deformation.method, "compute_ms_per_frame": ms, "median_ms": statistics.median(ms),
            "max_fold_fraction": diag.get("max_fold_fraction"),
            "frames_unfolded": sum(1 for s in steps if s), "unfold_steps": sum(steps)}


def main_interpolation(args) -> int:
    rt = get_runtime(args.device)
    res = bench_interpolation(rt, args.interpolation, args.overrides, repeats=max(1, args.repeats))
    ms = res["compute_ms_per_frame"]
    print(f"device: {rt.describe()['device']} ({rt.describe()['platform_version']})")
    print(f"{res['config']} ({res['method']}, {res['frames']} frames): compute {res['median_ms']:.2f} ms per output "
          f"frame, median of {len(ms)} runs (range {min(ms):.2f}-{max(ms):.2f}); file I/O in the loop, left out; "
          f"{res['frames_unfolded']} frames unfolded ({res['unfold_steps']} steps), max fold fraction "
          f"{res['max_fold_fraction']}")
    if args.json:
        write_json(args.json, {"interpolation": res, "device": rt.describe()})
    return 0


#: the tube table's columns: (title, format, row key)
TUBE_COLUMNS = (("grid (nx,ny,nz)", ">16", grid), ("stations", "8d", "stations"), ("curves", "7.2f", "curves_ms"),
                ("(host)", "7.2f", "curves_host_ms"), ("geometry", "8.2f", "geometry_ms"), ("maps", "7.2f", "maps_ms"),
                ("weights", "7.2f", "weights_ms"), ("unfold", "6d", "unfold_steps"),
                ("warp+blend", "10.2f", "warp_blend_ms"), ("ms/frame", "9.2f", "frame_ms"),
                ("180 fr (s)", "10.2f", "projected_180_frames_s"), ("NumPy ms", "9.0f", "numpy_frame_ms"),
                ("ratio", "6.0f", "speedup"))
#: the paper's MLS table's columns
MLS_COLUMNS = (("grid (nx,ny,nz)", ">16", grid), ("n", "4d", "n"), ("map", "7.2f", "map_ms"),
               ("warp x2", "8.2f", "warp_x2_ms"), ("blend", "7.2f", "blend_ms"), ("warp+blend", "10.2f", "warp_blend_ms"),
               ("ms/frame", "9.2f", "frame_ms"), ("180 fr (s)", "10.2f", "projected_180_frames_s"),
               ("NumPy ms", "9.0f", "numpy_frame_ms"), ("ratio", "6.0f", "speedup"),
               ("w+b GB/s", "8.1f", "warp_blend_gb_s"), ("of copy", "7.0%", "warp_blend_of_copy"))


def _print_tube(rows):
    print_table(TUBE_COLUMNS, rows)
    print("\ntube (the default): curves = tracking both inputs' curves (kernels/track.cl, as the interpolation "
          "does; inside geometry), (host) = the same on the host; geometry = curves + matching + stations and "
          "far-field handles; maps = far-field MLS + tube_map_pair; weights = unfolding where a map folds "
          "(unfold = its steps) + |det J| and the fold check (read back); ms/frame = geometry + maps + weights + "
          "warp+blend; NumPy = geometry + the frame through clfluid.reference.tube, same run.\n")


def main(args) -> int:
    if getattr(args, "space", "view") == "volume":
        return main_volume(args)
    if getattr(args, "interpolation", None):
        return main_interpolation(args)

    rt = get_runtime(args.device)
    grids = GRIDS
    if args.resolution:
        grids = parse_resolutions(args.resolution)
    points = args.points or CONTROL_POINTS

    tube_rows = [bench_tube_case(rt, (nz, ny, nx), repeats=args.repeats) for nx, ny, nz in grids]
    rows = [bench_case(rt, (nz, ny, nx), n, repeats=args.repeats) for nx, ny, nz in grids for n in points]
    copy_gb_s = copy_bandwidth(rt)
    for r in rows:
        r["copy_gb_s"] = copy_gb_s
        r["warp_blend_of_copy"] = r["warp_blend_gb_s"] / copy_gb_s
    print(f"device: {rt.describe()['device']} ({rt.describe()['platform_version']})")
    _print_tube(tube_rows)
    print("the paper's MLS deformation:")
    print_table(MLS_COLUMNS, rows)
    print("\nms are medians; ms/frame = the two backward MLS maps + the fused warp+blend (what an output frame "
          "costs, file I/O excluded); NumPy = the same frame through the NumPy/SciPy references, same run.")
    print(f"map = both backward maps in one kernel (mls_grid_pair); w+b GB/s = the bytes warp+blend must move "
          f"(2 fields, 2 maps, the output) per second, against the copy kernel's {copy_gb_s:.1f} GB/s in this run "
          "(the warp's 8 gathered reads per voxel, not the bandwidth, bound it).")
    if args.json:
        write_json(args.json, {"tube": tube_rows, "cases": rows, "device": rt.describe()})
    return 0
