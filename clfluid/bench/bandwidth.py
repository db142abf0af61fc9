"""Copy-kernel memory bandwidth, measured in the same run as the benchmarks it scales."""

from __future__ import annotations

import time

import numpy as np
import pyopencl.array as cla

from clfluid.cl import load_kernels


def copy(rt, src, *, out=None):
    """Copy a float32 device array (size a multiple of 4) with ``copy_float4``."""
    if src.dtype != np.float32 or src.size % 4:
        raise ValueError(f"src: expected float32 with a size divisible by 4, got {src.dtype} size {src.size}")
    if out is None:
        out = cla.empty_like(src)
    if out.shape != src.shape or out.dtype != src.dtype:
        raise ValueError(f"out: expected {src.dtype} {src.shape}, got {out.dtype} {out.shape}")
    k = load_kernels(rt.context, "bandwidth")
    n4 = src.size // 4
    k.copy_float4(rt.queue, (n4,), None, src.data, out.data, n4)
    return out


def copy_bandwidth(rt, *, mbytes=64, repeats=9) -> float:
    """Median copy bandwidth in GB/s (bytes read + bytes written per second)."""
    n = (mbytes * 2**20 // 4) // 4 * 4
    src = cla.to_device(rt.queue, np.ones(n, np.float32))
    dst = cla.empty_like(src)
    copy(rt, src, out=dst)
    rt.queue.finish()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        copy(rt, src, out=dst)
        rt.queue.finish()
        times.append(time.perf_counter() - t0)
    return 2 * n * 4 / float(np.median(times)) / 1e9
