"""The one place that owns the OpenCL context and command queue.

Device selection, in order of precedence:

1. the ``device`` argument (the CLI's ``--device``),
2. the environment variable ``CLFLUID_DEVICE``,
3. the default: the first PoCL CPU device.

A device spec is either ``"PLATFORM:DEVICE"`` with integer indices (``"0:0"``) or a
case-insensitive substring matched against the platform's name, vendor and version and the device's name
(``"pocl"``, ``"nvidia"``).

PoCL keeps compiled kernels in ``POCL_CACHE_DIR``; unless the user set it, it is pointed
at a per-user cache directory (``$XDG_CACHE_HOME/clfluid/pocl`` or
``~/.cache/clfluid/pocl``) before the first context is created, never inside the
installed package. PoCL's work-group functions are compiled once per kernel, not once
per local size (``POCL_WORK_GROUP_SPECIALIZATION=0`` unless the user set it): a test
suite or a study over many grid sizes otherwise recompiled every kernel for each new
grid (about 3 s for the advection kernels alone), and the steps measured no slower
(docs/benchmarks.md).
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

from clfluid.errors import ClfluidError

logger = logging.getLogger(__name__)

DEVICE_ENV = "CLFLUID_DEVICE"


class NoOpenCLDeviceError(ClfluidError, RuntimeError):
    """No usable OpenCL platform/device matched the request."""


def user_cache_dir() -> Path:
    """Per-user cache directory of clfluid (created on demand)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    path = Path(base) / "clfluid"
    path.mkdir(parents=True, exist_ok=True)
    return path


def _configure_pocl_cache() -> None:
    os.environ.setdefault("POCL_WORK_GROUP_SPECIALIZATION", "0")
    if "POCL_CACHE_DIR" not in os.environ:
        cache = user_cache_dir() / "pocl"
        cache.mkdir(parents=True, exist_ok=True)
        os.environ["POCL_CACHE_DIR"] = str(cache)


@dataclass(frozen=True)
class Runtime:
    """An OpenCL context with its in-order command queue on one device."""

    context: object
    queue: object
    device: object

    def describe(self) -> dict:
        """Provenance of the device, for ``run.json``."""
        import pyopencl as cl

        d = self.device
        return {
            "platform": d.platform.name.strip(),
            "platform_version": d.platform.version.strip(),
            "device": d.name.strip(),
            "device_version": d.version.strip(),
            "compute_units": int(d.max_compute_units),
            "pyopencl": cl.VERSION_TEXT,
        }

    def finish(self) -> None:
        self.queue.finish()


def _list_devices(cl):
    found = []
    try:
        platforms = cl.get_platforms()
    except cl.Error:  # no ICD / no platform at all
        platforms = []
    for ip, p in enumerate(platforms):
        try:
            devices = p.get_devices()
        except cl.Error:
            devices = []
        for idev, d in enumerate(devices):
            found.append((ip, idev, p, d))
    return found


def _describe_found(found) -> str:
    if not found:
        return "no OpenCL platform was found"
    return "found: " + "; ".join(
        f"{ip}:{idev} = {p.name.strip()} / {d.name.strip()}" for ip, idev, p, d in found
    )


_FIX_HINT = (
    "install PoCL from PyPI with `pip install 'pyopencl[pocl]'` (no system packages "
    f"needed), or choose another device with --device / {DEVICE_ENV}=PLATFORM:DEVICE"
)


def select_device(spec: str | None = None):
    """Return the ``pyopencl.Device`` matching ``spec`` (see module docstring)."""
    _configure_pocl_cache()
    import pyopencl as cl

    spec = spec if spec is not None else os.environ.get(DEVICE_ENV) or None
    found = _list_devices(cl)
    if not found:
        raise NoOpenCLDeviceError(f"{_describe_found(found)}; {_FIX_HINT}")
    if spec is None:
        for _, _, p, d in found:
            if "portable computing language" in p.name.lower() or "pocl" in p.name.lower():
                if d.type & cl.device_type.CPU:
                    return d
        raise NoOpenCLDeviceError(
            f"no PoCL CPU device ({_describe_found(found)}); {_FIX_HINT}"
        )
    parts = spec.split(":")
    if len(parts) == 2 and all(s.strip().isdigit() for s in parts):
        ip, idev = (int(s) for s in parts)
        for jp, jdev, _, d in found:
            if (jp, jdev) == (ip, idev):
                return d
    else:
        needle = spec.lower()
        for _, _, p, d in found:
            if needle in f"{p.name} {p.vendor} {p.version} {d.name}".lower():
                return d
    raise NoOpenCLDeviceError(
        f"device {spec!r} (from --device or {DEVICE_ENV}) matches nothing; "
        f"{_describe_found(found)}"
    )


_RUNTIMES: dict[tuple, Runtime] = {}


def get_runtime(device: str | None = None, *, profiling: bool = False) -> Runtime:
    """The shared :class:`Runtime` for the selected device (created once per device).

    ``profiling=True`` gives a separate runtime whose queue records OpenCL profiling
    events (for :class:`clfluid.cl.profile.KernelProfile`)."""
    import pyopencl as cl

    dev = select_device(device)
    key = (dev.int_ptr, bool(profiling))
    rt = _RUNTIMES.get(key)
    if rt is None:
        ctx = cl.Context([dev])
        props = cl.command_queue_properties.PROFILING_ENABLE if profiling else 0
        queue = cl.CommandQueue(ctx, properties=props)
        rt = Runtime(context=ctx, queue=queue, device=dev)
        _RUNTIMES[key] = rt
        logger.info("OpenCL device: %s / %s", dev.platform.name.strip(), dev.name.strip())
    return rt
