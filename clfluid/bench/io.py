"""``clfluid bench io RUN``: write and read time and size of every frame format and codec
on the frames of a real run folder, as printed figures.

``N`` frames spread evenly over the run (``--frames``, default 8) are read once (in
the run's own format), then for each case written with :class:`RunFolder` into a
temporary folder and read back, one frame at a time in one thread, as the simulator
and the interpolation's writer thread do. Printed per case: the median ms per frame
to write and to read, MB per frame on disk, the ratio to the raw float32 volume, and
the largest absolute difference to the original (0 for the lossless codecs; the half
float codecs are the lossy choice). The read-back comes from the page cache, as it
does for frames written shortly before (the interpolation reading a fresh simulation).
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
from clfluid.io.formats import FormatError
from clfluid.io.run_folder import RunFolder

#: (format, codec) cases, in the printed order
CASES = [("exr", "none"), ("exr", "rle"), ("exr", "zips"), ("exr", "zip"), ("exr", "piz"), ("exr", "zip-half"),
         ("exr", "piz-half"), ("zarr", "none"), ("zarr", "lz4"), ("zarr", "zstd")]


#: the table's columns: (title, format, row key)
COLUMNS = (("format", ">6", "format"), ("codec", ">9", lambda r: r["codec"] or "default"),
           ("write ms", "9.1f", "write_ms"), ("read ms", "8.1f", "read_ms"), ("MB/frame", "9.2f", "mb_per_frame"),
           ("ratio", "6.1f", "ratio"), ("max |err|", "10.2g", "max_abs_error"))


def _size(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def bench_case(frames, voxel, fmt, codec, workdir: Path, repeats=1) -> dict:
    """Write ``frames`` (list of (index, array)) as ``fmt``/``codec`` into a fresh folder
    under ``workdir`` and read them back; times in ms per frame (medians)."""
    write_ms, read_ms, err, size = [], [], 0.0, 0
    for _ in range(repeats):
        folder = workdir / f"{fmt}-{codec}"
        if folder.exists():
            shutil.rmtree(folder)
        out = RunFolder(folder, format=fmt, codec=codec)
        out.format.prepare(folder)
        for i, (_, d) in enumerate(frames):
            t0 = time.perf_counter()
            out.write_frame(i, d, voxel_size=voxel, time=float(i), step=i)
            write_ms.append(1e3 * (time.perf_counter() - t0))
        size = _size(folder)
        back = RunFolder(folder)
        for i, (_, d) in enumerate(frames):
            t0 = time.perf_counter()
            got = back.read(i, check=False).density
            read_ms.append(1e3 * (time.perf_counter() - t0))
            err = max(err, float(np.abs(got.astype(np.float64) - d).max()))
        shutil.rmtree(folder)
    raw = frames[0][1].nbytes
    return {"format": fmt, "codec": codec, "write_ms": statistics.median(write_ms),
            "read_ms": statistics.median(read_ms), "mb_per_frame": size / len(frames) / 1e6,
            "ratio": raw * len(frames) / max(size, 1), "max_abs_error": err,
            "lossy": codec in RunFolder(workdir, format=fmt).format.lossy}


def main(args) -> int:
    src = RunFolder(args.run)
    idx = src.indices()
    n = max(1, min(args.frames, len(idx)))
    picks = [idx[int(round(k * (len(idx) - 1) / max(n - 1, 1)))] for k in range(n)]
    frames = [(i, src.read(i).density) for i in picks]
    voxel = src.read(picks[0]).voxel_size
    shape = frames[0][1].shape
    cases = CASES
    if args.case:
        cases = [tuple(c.split(":", 1)) if ":" in c else (c, None) for c in args.case]
    rows = []
    with tempfile.TemporaryDirectory(prefix="clfluid-bench-io-", dir=args.workdir) as tmp:
        for fmt, codec in cases:
            try:
                rows.append(bench_case(frames, voxel, fmt, codec, Path(tmp), repeats=args.repeats))
            except FormatError as exc:
                print(f"{fmt}:{codec}: skipped ({exc})")
    print(f"run {args.run}: {len(idx)} frames of (nz, ny, nx) = {shape}, {frames[0][1].nbytes / 1e6:.1f} MB raw; "
          f"{n} frames timed (indices {picks[0]}..{picks[-1]}), {args.repeats} repeat(s)")
    print_table(COLUMNS, rows)
    print("\nms per frame are medians, one frame at a time in one thread; ratio = raw float32 size / size on disk; "
          "max |err| against the frames as read (0: lossless).")
    if args.json:
        Path(args.json).write_text(json.dumps({"run": str(args.run), "shape_zyx": list(shape), "frames": picks,
                                               "cases": rows}, indent=2) + "\n")
    return 0
