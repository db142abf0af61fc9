"""``clfluid bench render``: ms per image with shadows, as printed figures.

For each grid: a procedural plume (:func:`plume`: a smoke column rising from the
floor and bending downwind, with a faint haze around it like simulated smoke) is
rendered with the default :class:`~clfluid.config.render.RenderConfig` (shadows on,
orthographic camera along the depth axis, step 0.5 voxel) into a 512 x 512 image.
Printed per grid, as medians over repeats: the light pass (light sweep + block flags),
the view pass (march + copy of the image to the host), their sum, and the NumPy
reference of both passes in the same run. The reference is timed on a smaller image
when the full one would take too long and scaled by the pixel count (its light pass
does not depend on the image; the output says which size it used).
"""

from __future__ import annotations

import time

import numpy as np

from clfluid.bench.bandwidth import copy_bandwidth
from clfluid.bench.sim import parse_resolutions
from clfluid.bench.timing import median_ms
from clfluid.cl import get_runtime
from clfluid.config.render import load_render_config
from clfluid.io.run_folder import write_json
from clfluid.reference import render as ref
from clfluid.render.camera import make_camera
from clfluid.render.render import VolumeRenderer, view_settings

GRIDS = [(100, 100, 50), (200, 200, 100)]
REFERENCE_MAX_PIXELS = 128 * 128


def plume(shape, seed=7) -> np.ndarray:
    """A plume-like density (nz, ny, nx) float32 in [0, ~1]: a Gaussian column whose
    centre drifts downwind (+x) with height and whose radius grows, modulated by a few
    seeded sinusoids; it falls off to ~1e-6 a few radii out, a haze like the one
    semi-Lagrangian advection leaves, and is exactly 0 beyond."""
    nz, ny, nx = shape
    rng = np.random.default_rng(seed)
    z = (np.arange(nz) + 0.5)[:, None, None] / nz
    y = (np.arange(ny) + 0.5)[None, :, None] / ny
    x = (np.arange(nx) + 0.5)[None, None, :] / nx
    cx = 0.3 + 0.45 * y ** 2
    r = 0.03 + 0.07 * y
    dz = (z - 0.5) * nz / nx                       # depth offset in units of the width
    dist2 = ((x - cx) ** 2 + dz ** 2) / r ** 2
    wobble = np.ones(shape)
    for _ in range(4):
        k = rng.uniform(4.0, 12.0, 3)
        ph = rng.uniform(0, 2 * np.pi, 3)
        wobble = wobble + 0.2 * np.sin(2 * np.pi * k[0] * x + ph[0]) * np.sin(2 * np.pi * k[1] * y + ph[1]) \
            * np.sin(2 * np.pi * k[2] * z + ph[2])
    d = 0.6 * np.exp(-dist2) * np.clip(wobble, 0.0, None) * (y < 0.95)
    d = np.where(d > 1e-6, d, 0.0)
    return np.ascontiguousarray(d, dtype=np.float32)


def bench_grid(rt, res, *, repeats=5, image=(512, 512), cfg=None) -> dict:
    nx, ny, nz = res
    shape = (nz, ny, nx)
    width, height = image
    if cfg is None:
        cfg = load_render_config(None, [f"image.width={width}", f"image.height={height}"])
    h = 0.96 / nx                                  # the paper's 0.96 m wide box
    dens = plume(shape)
    s = view_settings(cfg, h)
    cam = make_camera(cfg.camera, cfg.image, shape)
    r = VolumeRenderer(rt, shape, block=cfg.march.block)
    d_dev = r.upload(dens)
    q = rt.queue

    def light():
        r.light(d_dev, s["light_dir"], s["sigma"], shadows=cfg.light.shadows,
                skip_optical_depth=cfg.march.skip_optical_depth)
        q.finish()

    out = None

    def view():
        nonlocal out
        out = r.view(cam, **s, out=out)
        out.get()

    light()
    view()                                         # first launches compile the work-group functions
    light_ms = median_ms(light, repeats)
    view_ms = median_ms(view, repeats)
    occ = r.occ.get()

    # the NumPy reference, on a smaller image if needed, scaled by the pixel count
    scale = min(1.0, (REFERENCE_MAX_PIXELS / (width * height)) ** 0.5)
    rw, rh = max(1, round(width * scale)), max(1, round(height * scale))
    rcfg = load_render_config(None, [f"image.width={rw}", f"image.height={rh}"])
    rcam = make_camera(cfg.camera, rcfg.image, shape)
    t0 = time.perf_counter()
    lt = ref.light_transmittance(dens, s["light_dir"], s["sigma"]) if cfg.light.shadows else np.ones(shape)
    t1 = time.perf_counter()
    ref.render(dens, lt, rcam.rays(), **s)
    t2 = time.perf_counter()
    ref_light_ms = 1e3 * (t1 - t0)
    ref_view_ms = 1e3 * (t2 - t1) * (width * height) / (rw * rh)
    total = light_ms + view_ms
    return {
        "grid": [nx, ny, nz], "image": [width, height], "shadows": cfg.light.shadows,
        "step_voxels": cfg.march.step, "light_ms": light_ms, "view_ms": view_ms, "total_ms": total,
        "occupied_blocks": float(occ.mean()), "smoky_voxels": float((dens > 0).mean()),
        "numpy": {"light_ms": ref_light_ms, "view_ms": ref_view_ms, "total_ms": ref_light_ms + ref_view_ms,
                  "view_timed_on": [rw, rh], "scaled_by_pixels": (width * height) / (rw * rh)},
        "ratio": (ref_light_ms + ref_view_ms) / total,
    }


def parse_image(text) -> tuple[int, int]:
    """``"512"`` or ``"640x360"`` -> (width, height)."""
    parts = str(text).lower().split("x")
    try:
        vals = [int(p) for p in parts]
    except ValueError:
        vals = []
    if len(vals) == 1:
        vals = vals * 2
    if len(vals) != 2 or min(vals) < 1:
        raise ValueError(f"--image: expected N or WxH with positive integers, got {text!r}")
    return vals[0], vals[1]


def main(args) -> int:
    rt = get_runtime(args.device)
    grids = GRIDS
    if args.resolution:
        grids = parse_resolutions(args.resolution)
    image = parse_image(getattr(args, "image", None) or "512")
    rows = [bench_grid(rt, g, repeats=args.repeats, image=image) for g in grids]
    bw = copy_bandwidth(rt)
    d = rt.describe()
    print(f"device: {d['device']} ({d['platform_version']}); copy-kernel bandwidth {bw:.1f} GB/s")
    print(f"image {image[0]} x {image[1]}, shadows on, step {rows[0]['step_voxels']} voxel, default camera "
          f"(orthographic along z)")
    head = (f"{'grid (nx,ny,nz)':>16} {'light ms':>9} {'view ms':>8} {'total ms':>9} {'blocks':>7} "
            f"{'NumPy light':>11} {'NumPy view':>10} {'ratio':>6}")
    print(head)
    print("-" * len(head))
    for r in rows:
        n = r["numpy"]
        print(f"{tuple(r['grid'])!s:>16} {r['light_ms']:9.1f} {r['view_ms']:8.1f} {r['total_ms']:9.1f} "
              f"{100 * r['occupied_blocks']:6.0f}% {n['light_ms']:11.0f} {n['view_ms']:10.0f} {r['ratio']:6.0f}")
    vt = rows[0]["numpy"]["view_timed_on"]
    print(f"\nms are medians of {args.repeats} repeats; light = light sweep (one launch per slice) + block "
          f"flags, view = ray march + copy of the image to the host; blocks = share of the empty-space-skipping "
          f"blocks that hold smoke. NumPy = clfluid.reference.render in the same run"
          + (f", its view pass timed on a {vt[0]} x {vt[1]} image and scaled by the pixel count"
             if tuple(vt) != tuple(image) else "") + "; ratio = NumPy total / OpenCL total.")
    if args.json:
        write_json(args.json, {"grids": rows, "device": d, "copy_bandwidth_GBs": bw})
    return 0
