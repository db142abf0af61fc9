"""Reductions of float32 device arrays: dot product, sum, max |a|, non-finite count.

Two stages: the kernels of ``kernels/reduce.cl`` reduce blocks of 1024 consecutive
elements to one float32 partial each; the host adds the ``ceil(n / 1024)`` partials in
float64. Two layouts of the first stage, chosen from the device:

- ``"chunk"`` (CPU devices): one work-item reduces a block alone, in float8 vectors, in
  one launch without barriers (on the 2-core CPU a dot of 0.5 M elements in a step: 49
  against 66 µs in the group layout, 197 against 464 µs in a loaded phase; see
  docs/benchmarks.md);
- ``"group"`` (other devices): a work-group of 128 work-items reduces a block, each
  adding 8 elements, then work-item 0 the 128 values in 8 interleaved chains (full
  groups and the last, partial one are two launches).

Either way the result's error is a few float32 ulps of the sum of the magnitudes of the
terms, independent of ``n`` (about 1e-6 relative to ``sum |a_i b_i|`` measured on 2e6
elements), so it is fine for CG scalars and for diagnostics of fields up to tens of
millions of cells. The two layouts add in different orders, so their dots and sums
differ in the last bits; max, counts are the same.
"""

from __future__ import annotations

import logging

import numpy as np

from clfluid.cl import load_kernels
from clfluid.cl.constants import RED_CHUNK, RED_ITEMS, RED_WG
from clfluid.cl.profile import read_back, read_back_all

logger = logging.getLogger(__name__)

WORK_GROUP = RED_WG  # work-items per group of the stage-1 kernels
BLOCK = RED_WG * RED_ITEMS  # RED_BLOCK in reduce.cl: elements reduced by one work-group
LAYOUTS = ("chunk", "group")


def default_layout(device) -> str:
    """The first-stage layout for ``device``: ``"chunk"`` on a CPU (its work-items are
    loop iterations, and a barrier costs more than the arithmetic), ``"group"`` elsewhere
    (a GPU's work-items are SIMD lanes, and one work-item per block would leave most of
    them idle)."""
    import pyopencl as cl  # local, as in the loader: the CLI's --help does not load OpenCL

    return "chunk" if device.type & cl.device_type.CPU else "group"


def _check_array(arr, name: str):
    import pyopencl.array as cla

    if not isinstance(arr, cla.Array):
        raise TypeError(f"{name}: expected a pyopencl.array.Array, got {type(arr).__name__}")
    if arr.dtype != np.float32:
        raise TypeError(f"{name}: expected dtype float32, got {arr.dtype}")
    if not (arr.flags.c_contiguous or arr.size <= 1):
        raise ValueError(f"{name}: expected a C-contiguous array, got strides {arr.strides}")
    if arr.size >= 2**31 - BLOCK:
        raise ValueError(f"{name}: at most 2**31 - {BLOCK} elements are supported, got {arr.size}")


class Reducer:
    """Reductions of float32 ``pyopencl.array.Array`` of any shape and size.

    Parameters
    ----------
    rt : clfluid.cl.runtime.Runtime
        Context and queue the arrays live on.
    work_group : int
        Work-items per group of the stage-1 kernels of the group layout, a multiple of
        8 (default :data:`WORK_GROUP`); built into the kernels as ``-D RED_WG``.
    layout : {"chunk", "group"} or None
        The stage-1 layout (see the module docstring); None: :func:`default_layout` of
        the queue's device.

    Notes
    -----
    Arrays must be C-contiguous; views with an offset are fine. Every method blocks
    until its (small) partials have been read back, so the returned value is a plain
    Python number.
    """

    def __init__(self, rt, *, work_group: int = WORK_GROUP, layout: str | None = None):
        if isinstance(work_group, bool) or not isinstance(work_group, int) or work_group < 8 or work_group % 8:
            raise ValueError(f"work_group: expected a positive multiple of 8, got {work_group!r}")
        if layout is None:
            layout = default_layout(rt.queue.device)
        if layout not in LAYOUTS:
            raise ValueError(f"layout: expected one of {LAYOUTS} or None, got {layout!r}")
        self.rt = rt
        self.work_group = work_group
        self.layout = layout
        self._block = work_group * RED_ITEMS
        self._ks = load_kernels(rt.context, "reduce", {"RED_WG": work_group})
        self._partials: dict = {}

    def _partial_buffer(self, ngroups: int, dtype, slot: int = 0):
        import pyopencl.array as cla

        key = (np.dtype(dtype).str, slot)
        buf = self._partials.get(key)
        if buf is None or buf.size < ngroups:
            buf = cla.empty(self.rt.queue, (max(ngroups, 64),), dtype)
            self._partials[key] = buf
        return buf

    def _launch(self, names, arrays, dtype, slot=0):
        """Enqueue the stage-1 kernels of reduction ``names`` = (the full groups' kernel,
        the last partial group's, the chunk layout's kernel) over ``arrays``; returns
        (host array to fill, the device partials)."""
        n = arrays[0].size
        args = []
        for a in arrays:
            args += [a.base_data, a.offset // 4]
        q, wg = self.rt.queue, self.work_group
        if self.layout == "chunk":
            nchunks = (n + RED_CHUNK - 1) // RED_CHUNK
            partial = self._partial_buffer(nchunks, dtype, slot)
            getattr(self._ks, names[2])(q, (nchunks,), None, *args, partial.data, n)
            return np.empty(nchunks, dtype), partial.data
        ngroups = (n + self._block - 1) // self._block
        full = n // self._block
        partial = self._partial_buffer(ngroups, dtype, slot)
        if full:
            getattr(self._ks, names[0])(q, (full * wg,), (wg,), *args, partial.data, n, 0)
        if ngroups > full:
            getattr(self._ks, names[1])(q, (wg,), (wg,), *args, partial.data, n, full)
        return np.empty(ngroups, dtype), partial.data

    def partial_dot(self, a, b, *, slot: int = 0):
        """Enqueue the first stage of ``a . b`` only, for a kernel that adds the partials on
        the device (CG's scalars, ``kernels/pressure.cl``): returns ``(buffer, count)``,
        the device buffer whose first ``count`` float32 values sum to the dot product.
        Each ``slot`` has a buffer of its own, overwritten by the next reduction in it."""
        return self._enqueue(("partial_dot", "partial_dot_tail", "chunk_dot"), (a, b), slot)

    def partial_sum(self, a, *, slot: int = 0):
        """:meth:`partial_dot` for ``sum(a)``."""
        return self._enqueue(("partial_sum", "partial_sum_tail", "chunk_sum"), (a,), slot)

    def _enqueue(self, names, arrays, slot):
        for i, a in enumerate(arrays):
            _check_array(a, "ab"[i])
        if arrays[-1].size != arrays[0].size:
            raise ValueError(f"b: expected {arrays[0].size} elements (the size of a), got {arrays[-1].size}")
        if arrays[0].size == 0:
            raise ValueError("a: expected at least one element, got an empty array")
        host, partial = self._launch(names, arrays, np.float32, slot)
        return partial, host.size

    def _run(self, kernel, arrays, dtype):
        """Run one stage-1 kernel over ``arrays`` and return the host partials."""
        host, partial = self._launch(kernel, arrays, dtype)
        read_back(self.rt.queue, host, partial)
        return host

    def dot(self, a, b) -> float:
        """Dot product ``sum(a * b)`` of two float32 arrays of the same size.

        Parameters
        ----------
        a, b : pyopencl.array.Array
            float32, C-contiguous, same number of elements (shapes may differ).

        Returns
        -------
        float
        """
        _check_array(a, "a")
        _check_array(b, "b")
        if a.size != b.size:
            raise ValueError(f"b: expected {a.size} elements (the size of a), got {b.size}")
        if a.size == 0:
            return 0.0
        return float(self._run(("partial_dot", "partial_dot_tail", "chunk_dot"), (a, b), np.float32).sum(dtype=np.float64))

    def sum(self, a) -> float:
        """Sum of the elements of a float32 array."""
        _check_array(a, "a")
        if a.size == 0:
            return 0.0
        return float(self._run(("partial_sum", "partial_sum_tail", "chunk_sum"), (a,), np.float32).sum(dtype=np.float64))

    def max_abs(self, a) -> float:
        """``max |a|`` (0 for an empty array). NaNs are ignored, infinities count."""
        _check_array(a, "a")
        if a.size == 0:
            return 0.0
        return float(self._run(("partial_max_abs", "partial_max_abs_tail", "chunk_max_abs"), (a,), np.float32).max())

    def count_nonfinite(self, a) -> int:
        """Number of elements that are NaN or +-inf."""
        _check_array(a, "a")
        if a.size == 0:
            return 0
        counts = self._run(("partial_count_nonfinite", "partial_count_nonfinite_tail", "chunk_count_nonfinite"), (a,), np.uint32)
        return int(counts.sum(dtype=np.int64))

    def count_nonfinite_each(self, arrays) -> list[int]:
        """:meth:`count_nonfinite` of each array, with one read-back (one wait on the
        queue) for all of them: the simulator checks five fields every step."""
        names = ("partial_count_nonfinite", "partial_count_nonfinite_tail", "chunk_count_nonfinite")
        return [int(h.sum(dtype=np.int64)) if h is not None else 0 for h in self._each(names, arrays, np.uint32)]

    def sum_each(self, arrays) -> list[float]:
        """:meth:`sum` of each array, with one read-back for all of them (the pressure
        solver's b.b and r.r from their fused partials)."""
        names = ("partial_sum", "partial_sum_tail", "chunk_sum")
        return [float(h.sum(dtype=np.float64)) if h is not None else 0.0 for h in self._each(names, arrays, np.float32)]

    def _each(self, names, arrays, dtype) -> list:
        """The host partials of one stage-1 kernel over each array (None for an empty
        one), each in a slot of its own, read back together."""
        for i, a in enumerate(arrays):
            _check_array(a, f"arrays[{i}]")
        launched = {i: self._launch(names, (a,), dtype, slot=i) for i, a in enumerate(arrays) if a.size}
        read_back_all(self.rt.queue, list(launched.values()))
        return [launched[i][0] if i in launched else None for i in range(len(arrays))]
