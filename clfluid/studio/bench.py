"""``clfluid bench studio``: the studio's latency in a real browser, input event to image.

Two procedural plume sequences (:func:`plume_run`: a column rising from its source,
straight and leaning in the wind) on a grid (default the paper's wind grid (100, 100, 50))
are served by a :class:`~clfluid.studio.server.StudioServer` in this process and opened
in Chromium (headless, the system's binary) with Playwright. The page is driven as a user
drives it and reads its own times (``window.studioLatency``: from the input event to the
decoded image, with the server's ``Server-Timing``):

* t moved and let go (``change``): the full-size in-between at a new t, nothing cached;
* t dragged (``input``): the preview (half the edge);
* playback: frames per second over a few seconds (previews, a new frame each time).

The split: ``frame`` (the inputs read, when the frame is new, and deformed and blended),
``render`` (light and view pass and the read-back), ``encode`` (sRGB and PNG), the rest
is transfer, the browser's decode and the page's work. Figures only; nothing is asserted.
"""

from __future__ import annotations

import json
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from clfluid.bench.table import print_table
from clfluid.io.frames import frame_name, write_frame
from clfluid.io.run_folder import write_json

#: the paper's wind grid (nx, ny, nz)
GRID = (100, 100, 50)
#: the image sizes the page offers (static/studio.js, SIZES)
PAGE_SIZES = (128, 256, 384, 512, 768, 1024)


def plume_run(folder, slope, count=24, shape=(24, 48, 48), broken=(), cell=0.02, dt=0.04, source_x=0.3):
    """Write ``count`` frames of a procedural plume on grid ``shape`` (nz, ny, nx) into run
    folder ``folder`` and return it.

    A column rises from a source at ``source_x`` of the width (30 %): Gaussian across (1/16 of the width)
    and in depth (1/6 of it), leaning to +x by ``slope`` cells per row (the wind), its top
    at a quarter of the height at frame 0 and 1/16 of it higher each frame. The record says
    what a simulation's says of its source and time step, so curves are tracked from the
    source and frames matched by time. Frames in ``broken`` are written as garbage: a frame
    that cannot be read.
    """
    folder = Path(folder)
    nz, ny, nx = shape
    z, y, x = np.meshgrid(*(np.arange(n) + 0.5 for n in shape), indexing="ij")
    x0, width, depth = source_x * nx, nx / 16.0, nz / 6.0
    for k in range(count):
        top = ny / 4.0 + k * ny / 16.0
        d = (np.exp(-0.5 * ((x - x0 - slope * y) / width) ** 2 - 0.5 * ((z - nz / 2) / depth) ** 2)
             / (1 + np.exp((y - top) / (ny / 32.0))))
        path = folder / "frames" / frame_name(k)
        write_frame(path, d.astype(np.float32), voxel_size=cell, frame=k, time=dt * (k + 1))
        if k in broken:
            path.write_bytes(b"not an OpenEXR file")
    config = {"grid": {"cell_size": cell}, "time": {"dt": dt, "save_every": 1},
              "sources": [{"centre": [x0 * cell, cell, nz / 2 * cell]}]}
    write_json(folder / "run.json", {"kind": "simulation", "config": config, "probe": {"mean_speed_m_s": 0.3}})
    return folder


def _split(server_timing: str) -> dict:
    out = {}
    for part in filter(None, (p.strip() for p in server_timing.split(","))):
        name, _, dur = part.partition(";dur=")
        out[name] = float(dur) if dur else 0.0
    return out


def _summary(case, samples) -> dict:
    ms = [s["ms"] for s in samples]
    parts = [_split(s["server"]) for s in samples]
    med = {k: statistics.median(p.get(k, 0.0) for p in parts) for k in ("frame", "render", "encode")}
    rest = statistics.median(s["ms"] - sum(p.get(k, 0.0) for k in ("frame", "render", "encode"))
                             for s, p in zip(samples, parts))
    return {"case": case, "n": len(ms), "size": samples[0]["size"], "median_ms": statistics.median(ms),
            "p90_ms": float(np.percentile(ms, 90)), **{f"{k}_ms": v for k, v in med.items()}, "rest_ms": rest}


def _drive(page, event, ts, what_size):
    """Set the t slider to each of ``ts`` with one ``event`` and wait for that image;
    return the page's latency records of them."""
    out = []
    for t in ts:
        page.evaluate("([t, ev]) => { const s = document.querySelector('#t'); s.value = String(t); "
                      "s.dispatchEvent(new Event(ev)); }", [t, event])
        page.wait_for_function(f"() => {{ const i = document.querySelector('#between img'); return i.dataset.state "
                               f"=== 'ready' && i.dataset.t === '{t}' && i.dataset.size === '{what_size}'; }}")
        out.append(page.evaluate("() => window.studioLatency[window.studioLatency.length - 1]"))
    return out


def main(args) -> int:
    # here, not at the top of clfluid/bench: the browser driver and the server are the
    # studio's extras (the other benchmarks do not need them)
    from playwright.sync_api import sync_playwright

    from clfluid.cl import get_runtime
    from clfluid.studio.server import StudioServer
    from clfluid.studio.session import Studio
    from clfluid.studio.sources import source_config

    if args.size not in PAGE_SIZES:
        print(f"clfluid bench studio: --size: expected one of the page's sizes {', '.join(map(str, PAGE_SIZES))}, "
              f"got {args.size}")
        return 2
    chromium = args.chromium or shutil.which("chromium")
    if not chromium:
        print("clfluid bench studio: no chromium found (apt-get install chromium, or --chromium PATH)")
        return 2
    nx, ny, nz = GRID if not args.resolution else (int(v) for v in args.resolution.split(","))
    rt = get_runtime(args.device)
    rows = []
    with tempfile.TemporaryDirectory(prefix="clfluid_bench_studio_") as tmp:
        root = Path(tmp)
        shape = (nz, ny, nx)
        t0 = time.perf_counter()
        a = plume_run(root / "calm", 0.0, count=args.frames, shape=shape)
        b = plume_run(root / "windy", 0.4, count=args.frames, shape=shape)
        cfg, src = source_config([a, b])
        studio = Studio(cfg, rt, src=src)
        server = StudioServer(studio, root=root / "exports").start()
        print(f"grid (nx, ny, nz) = {(nx, ny, nz)}, {args.frames} frames, image {args.size}^2; inputs written and "
              f"the studio ready in {time.perf_counter() - t0:.1f} s; chromium {chromium}")
        pw = sync_playwright().start()
        try:
            browser = pw.chromium.launch(executable_path=chromium, headless=True, args=["--no-sandbox"])
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.set_default_timeout(120_000)
            page.goto(server.url)
            page.wait_for_selector("body[data-ready=true]")
            page.evaluate(f"() => {{ const s = document.querySelector('#size'); s.value = '{args.size}'; "
                          "s.dispatchEvent(new Event('change')); }")
            k = args.frames // 2
            page.evaluate(f"() => {{ const s = document.querySelector('#frame'); s.value = '{k}'; "
                          "s.dispatchEvent(new Event('change')); }")
            page.wait_for_function(f"() => document.querySelector('#between img').dataset.k === '{k}'")
            preview = max(16, min(args.size, round(args.size / 2)))
            # new t values each: nothing cached (two decimals, as the slider's steps)
            full = [round(0.02 + 0.9 * i / args.moves, 2) for i in range(args.moves)]
            prev = [round(t + 0.01, 2) for t in full]
            rows.append(_summary("t let go (full)", _drive(page, "change", full, args.size)))
            rows.append(_summary("t dragged (preview)", _drive(page, "input", prev, preview)))
            n0 = page.evaluate("() => window.studioLatency.length")
            page.click("#play")
            t_play = time.perf_counter()
            page.wait_for_timeout(1000 * args.play_s)
            page.click("#play")
            played = page.evaluate(f"() => window.studioLatency.slice({n0})")
            fps = len([s for s in played if s["size"] == preview]) / (time.perf_counter() - t_play)
            browser.close()
        finally:
            pw.stop()
            server.stop()
    print_table([("case", "<22", "case"), ("n", "3d", "n"), ("size", "5d", "size"),
                 ("median ms", "10.1f", "median_ms"), ("p90 ms", "7.1f", "p90_ms"),
                 ("frame", "7.1f", "frame_ms"), ("render", "7.1f", "render_ms"), ("encode", "7.1f", "encode_ms"),
                 ("rest", "6.1f", "rest_ms")], rows)
    print(f"playback: {fps:.1f} frames per second ({args.play_s} s, previews of {preview}^2, new frames)")
    print("ms: medians over the moves, from the input event to the decoded image in the page; frame = inputs "
          "read (new frames only) + deform + blend, render = light + view pass + read-back, encode = sRGB + PNG "
          "(Server-Timing); rest = transfer, decode and the page's work")
    if args.json:
        Path(args.json).write_text(json.dumps({"grid": [nx, ny, nz], "rows": rows, "playback_fps": fps}, indent=2))
    return 0


__all__ = ["GRID", "main", "plume_run"]
