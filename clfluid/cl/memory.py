"""Will it fit? Memory estimates checked before anything is allocated.

A grid too large for the machine must be refused with a message, not end in a
``MemoryError`` traceback or, under a memory limit, in a segfault inside the OpenCL
driver. Each command estimates what it will allocate (device buffers, the largest single
buffer, host arrays) from the grid and the enabled fields and calls :func:`check_fits`
before its first allocation. The limits are the device's ``global_mem_size`` and
``max_mem_alloc_size`` and, for the host, the smallest of ``MemAvailable``
(``/proc/meminfo``), the cgroup's ``memory.max`` less its ``memory.current``, and the
address-space limit (``ulimit -v``) less what the process already maps. On a CPU device
(PoCL) the device's buffers live in host memory, so both needs count against the host.
"""

from __future__ import annotations

import resource
from dataclasses import dataclass
from pathlib import Path

from clfluid.errors import ResourceError

MiB = 1 << 20


@dataclass(frozen=True)
class MemoryEstimate:
    """Bytes a command will allocate: on the device, its largest single buffer, on the host."""

    device: int
    largest_buffer: int
    host: int
    what: str                    # e.g. "simulation of grid (nx, ny, nz) = (...)"


def _read_int(path) -> int | None:
    try:
        text = Path(path).read_text().strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None


def _vm_size() -> int:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return 0


def host_limits() -> dict[str, int]:
    """The host's memory limits in bytes, by name (only those that apply here)."""
    out = {}
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                out["available memory (MemAvailable)"] = int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    cg_max, cg_cur = _read_int("/sys/fs/cgroup/memory.max"), _read_int("/sys/fs/cgroup/memory.current")
    if cg_max is not None and cg_cur is not None:
        out["cgroup memory.max less memory.current"] = max(cg_max - cg_cur, 0)
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY:
        out["address-space limit (ulimit -v) less what is mapped"] = max(soft - _vm_size(), 0)
    return out


def _fmt(n: int) -> str:
    return f"{n / MiB:,.0f} MiB" if n >= 10 * MiB else f"{n / MiB:.1f} MiB"


def check_fits(est: MemoryEstimate, rt=None, *, hint="use a smaller grid.resolution"):
    """Raise :class:`~clfluid.errors.ResourceError` with the estimate and the limit when
    ``est`` does not fit the device of runtime ``rt`` (None: the host only) or the host."""
    import pyopencl as cl

    host_need = est.host
    if rt is not None:
        dev = rt.device
        if est.device > dev.global_mem_size:
            raise ResourceError(f"{est.what} needs about {_fmt(est.device)} of device memory; "
                                f"the device {dev.name.strip()} has {_fmt(dev.global_mem_size)}; {hint}")
        if est.largest_buffer > dev.max_mem_alloc_size:
            raise ResourceError(f"{est.what} needs one device buffer of {_fmt(est.largest_buffer)}; "
                                f"the device {dev.name.strip()} allocates at most {_fmt(dev.max_mem_alloc_size)} "
                                f"at once; {hint}")
        try:
            unified = bool(dev.host_unified_memory)
        except (cl.Error, AttributeError):
            unified = False
        if dev.type & cl.device_type.CPU or unified:
            host_need += est.device
    margin = 64 * MiB               # the interpreter, the OpenCL driver's own allocations
    for name, limit in host_limits().items():
        if host_need + margin > limit:
            raise ResourceError(f"{est.what} needs about {_fmt(host_need)} of host memory; "
                                f"the {name} is {_fmt(limit)}; {hint}")
