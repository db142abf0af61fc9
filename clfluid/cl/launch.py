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
