"""Curve tracking on OpenCL (``kernels/track.cl``): the steps of
:func:`clfluid.deform.curves.track` for one curve in one launch.

The host's tracker spends its time in NumPy call overhead (a dozen calls on ~60
samples per step); the kernel runs the same steps in double precision as a plain loop.
:func:`clfluid.deform.curves.track` and :func:`~clfluid.deform.curves.track_many` take a
:class:`DeviceTracker` as ``device`` (``track_many``: all curves in one launch) and keep
the smoothing and resampling on the host.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import pyopencl as cl

from clfluid.cl import load_kernels
from clfluid.deform.curves import track_capacity
from clfluid.errors import ClfluidError


log = logging.getLogger(__name__)

#: doubles before the stations in track_curve's output (count, leaving, last and start direction)
HEADER = 6


class DeviceTrackerError(ClfluidError, RuntimeError):
    """The OpenCL device cannot run the tracker (it lacks double precision)."""


class DeviceTracker:
    """``kernels/track.cl: track_curve`` with its reused buffers.

    Parameters
    ----------
    rt : clfluid.cl.runtime.Runtime
    """

    def __init__(self, rt):
        dev = rt.queue.device
        if "cl_khr_fp64" not in dev.extensions:
            raise DeviceTrackerError(f"device {dev.name!r}: curve tracking on the device needs cl_khr_fp64 "
                                     "(double precision); track on the host instead")
        self.rt = rt
        self.k = load_kernels(rt.context, "track")
        self._img = self._jobs = self._out = None

    def _buffer(self, current, nbytes):
        if current is None or current.size < nbytes:
            current = cl.Buffer(self.rt.context, cl.mem_flags.READ_WRITE, nbytes)
        return current

    def follow_many(self, jobs, *, half_width, threshold, step, max_turn, max_length):
        """The tracker's steps (:func:`clfluid.deform.curves._follow`) for each job
        ``(image, start, direction, start_radius)`` in one launch, one work-item a
        curve, the images all of one shape; with ``start_radius`` > 0 the direction is
        found on the device (:func:`clfluid.deform.curves._start_direction` of that
        radius). Blocks until the curves are read back; returns ``_follow``'s tuple per
        job."""
        imgs = np.ascontiguousarray(np.stack([np.asarray(j[0], np.float64) for j in jobs]))
        n, ny, nx = imgs.shape
        params = np.array([[c[0], c[1], *((0.0, 1.0) if r > 0 else (d[0], d[1])), r] for _, c, d, r in jobs],
                          np.float64)
        cap = track_capacity(max_length, step)
        row = HEADER + 4 * cap
        q = self.rt.queue
        self._img = self._buffer(self._img, imgs.nbytes)
        self._jobs = self._buffer(self._jobs, params.nbytes)
        self._out = self._buffer(self._out, 8 * n * row)
        cl.enqueue_copy(q, self._img, imgs, is_blocking=False)
        cl.enqueue_copy(q, self._jobs, params, is_blocking=False)
        n_off = len(np.arange(-half_width, half_width + 1e-9, 0.5))
        self.k.track_curve(q, (n,), (1,), np.int32(nx), np.int32(ny), self._img, self._jobs, np.float64(half_width),
                           np.int32(n_off), np.int32(math.ceil(half_width) + 2), np.float64(threshold),
                           np.float64(step), np.float64(math.cos(max_turn)), np.float64(math.sin(max_turn)),
                           np.float64(max_length), np.int32(cap), np.int32(math.ceil(2.0 * half_width / step)),
                           np.float64(0.5 * half_width), self._out)
        outs = np.empty((n, row))
        cl.enqueue_copy(q, outs, self._out, is_blocking=True)
        results = []
        for out in outs:
            count = int(out[0])
            pts = out[HEADER:HEADER + 2 * count].reshape(count, 2).copy()
            widths = out[HEADER + 2 * cap:HEADER + 2 * cap + count].tolist()
            masses = out[HEADER + 3 * cap:HEADER + 3 * cap + count].tolist()
            last = out[2:4].copy() if count < 3 else out[4:6].copy()
            results.append((pts, widths, masses, "leaving" if out[1] else "ended", last))
        return results


def device_tracker(rt):
    """A :class:`DeviceTracker` on ``rt``'s device, or None (tracking stays on the host)
    where the device lacks double precision."""
    try:
        return DeviceTracker(rt)
    except DeviceTrackerError as exc:
        log.info("%s", exc)
        return None
