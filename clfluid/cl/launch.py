"""Launch geometry shared by every kernel wrapper."""

from __future__ import annotations

import functools


@functools.cache
def work_group(global_size, cap: int = 256, cap_xy: int = 2048):
    """Local size for a cell-wise NDRange: ``(lx, ly, 1)``, ``lx`` the largest divisor
    of the x extent up to ``cap`` and ``ly`` the largest divisor of the y extent with
    ``lx * ly <= cap_xy``.

    PoCL vectorises along dimension 0 of a work-group, but its own choice for
    ``local_size=None`` puts 1 there for some extents (``(50, 100, 50)`` and
    ``(101, 100, 50)`` get ``(1, 100, 1)``), which made kernels 2x slower; and
    small groups cost scheduling time on the coarse levels (a ``(50, 50, 25)`` pass
    took 157 us in groups of 50 work-items, 101 us in groups of 2500). ``None``
    (PoCL's choice) only when the x extent has no divisor between 8 and ``cap``.
    """
    gx = int(global_size[0])
    lx = next(d for d in range(min(gx, cap), 0, -1) if gx % d == 0)
    if lx < 8 and gx > cap:
        return None
    if len(global_size) == 1:
        return (lx,)
    gy = int(global_size[1])
    ly = next(d for d in range(max(1, min(gy, cap_xy // lx)), 0, -1) if gy % d == 0)
    return (lx, ly) + (1,) * (len(global_size) - 2)


VECTOR_WIDTHS = (1, 2, 4, 8)


def device_vector_width(device) -> int:
    """Samples per work-item of the explicit-vector kernels on ``device`` (``-DVW``):
    the advection and the multigrid restriction (``kernels/common.h``).

    On a CPU the kernels are written as vectors of the device's preferred float width
    (``CL_DEVICE_PREFERRED_VECTOR_WIDTH_FLOAT``), since PoCL's own vectorisation of the
    work-item loop is at the mercy of LLVM's cost model for gathers (scalar code on a
    target without fast gathers); at most 8, the width of the AVX2 code PoCL generates
    where it reports 16 (measured: docs/benchmarks.md). On a GPU, one sample per
    work-item: its SIMD lanes are the work-items already.
    """
    import pyopencl as cl  # local, as in the loader: the CLI's --help does not load OpenCL

    if not device.type & cl.device_type.CPU:
        return 1
    pref = int(device.preferred_vector_width_float)
    return max(w for w in VECTOR_WIDTHS if w <= min(max(pref, 1), 8))
