"""The benchmarks' one timing helper."""

from __future__ import annotations

import statistics
import time


def median_ms(fn, repeats: int, *, queue=None, warm_up: bool = False) -> float:
    """Median wall time of ``fn()`` over ``repeats`` calls, in ms. With an OpenCL
    ``queue`` each call is timed up to ``queue.finish()`` (the kernels it enqueued have
    run); ``warm_up`` makes one untimed call first (kernel compilation, caches)."""
    if warm_up:
        fn()
        if queue is not None:
            queue.finish()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        if queue is not None:
            queue.finish()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def device_median_ms(rt, fn, repeats: int) -> float:
    """:func:`median_ms` of ``fn`` on the runtime ``rt``'s queue, after a warm-up call."""
    return median_ms(fn, repeats, queue=rt.queue, warm_up=True)
