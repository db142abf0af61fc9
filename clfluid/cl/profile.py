"""Where a step's time goes: OpenCL profiling events per kernel, and the host's read-backs.

While a :class:`KernelProfile` is active (``with KernelProfile() as prof:``), every
kernel bound by :class:`clfluid.cl.loader.KernelSet` records the event of each launch
under ``program.kernel``, with the bytes of the buffers it was given, and every blocking
read-back made through :func:`read_back` is counted. The queue must have been created
with profiling enabled (``get_runtime(profiling=True)``); outside a profile nothing is
recorded and a launch costs what it did before.

The bytes of a launch are the sizes of its buffer arguments, each counted once (read or
written): a lower bound of its traffic (a buffer updated in place moves twice that), and
the figure ``clfluid bench sim --profile`` turns into GB/s beside the copy kernel's.
"""

from __future__ import annotations

import time
from collections import defaultdict
from dataclasses import dataclass, field

_ACTIVE: list = []


def active():
    """The innermost active :class:`KernelProfile`, or None."""
    return _ACTIVE[-1] if _ACTIVE else None


@dataclass
class KernelStats:
    """One kernel's launches, device nanoseconds and buffer bytes over a profile."""

    launches: int = 0
    ns: int = 0
    bytes: int = 0


@dataclass
class KernelProfile:
    """Records kernel events and read-backs while active (a context manager)."""

    events: list = field(default_factory=list)
    read_backs: int = 0
    read_back_bytes: int = 0
    read_back_s: float = 0.0

    def __enter__(self):
        _ACTIVE.append(self)
        return self

    def __exit__(self, *exc):
        _ACTIVE.remove(self)
        return False

    def record(self, name: str, event, nbytes: int) -> None:
        self.events.append((name, event, nbytes))

    def kernels(self) -> dict[str, KernelStats]:
        """Per kernel name: launches, device time (ns) and buffer bytes; waits for the
        recorded events."""
        out: dict[str, KernelStats] = defaultdict(KernelStats)
        for name, ev, nbytes in self.events:
            ev.wait()
            st = out[name]
            st.launches += 1
            st.ns += ev.profile.end - ev.profile.start
            st.bytes += nbytes
        return dict(out)

    def busy_ns(self) -> int:
        """Device time covered by at least one recorded kernel (the union of their
        [start, end] intervals), in ns."""
        spans = []
        for _, ev, _ in self.events:
            ev.wait()
            spans.append((ev.profile.start, ev.profile.end))
        spans.sort()
        total, cur_s, cur_e = 0, None, None
        for s, e in spans:
            if cur_e is None or s > cur_e:
                if cur_e is not None:
                    total += cur_e - cur_s
                cur_s, cur_e = s, e
            else:
                cur_e = max(cur_e, e)
        if cur_e is not None:
            total += cur_e - cur_s
        return total


class TimedKernel:
    """A bound kernel that records each launch in the active profile."""

    __slots__ = ("kernel", "name")

    def __init__(self, kernel, name: str):
        self.kernel = kernel
        self.name = name

    def __call__(self, queue, global_size, local_size, *args, **kwargs):
        import pyopencl as cl

        ev = self.kernel(queue, global_size, local_size, *args, **kwargs)
        prof = active()
        if prof is not None:
            nbytes = sum(a.size for a in args if isinstance(a, cl.MemoryObject))
            prof.record(self.name, ev, nbytes)
        return ev

    def __getattr__(self, item):
        return getattr(self.kernel, item)


def read_back(queue, host, buffer) -> None:
    """Blocking copy of ``buffer`` into the NumPy array ``host`` (counted in a profile)."""
    read_back_all(queue, [(host, buffer)])


def read_back_all(queue, pairs) -> None:
    """Copies of each ``(host, buffer)`` pair, then one wait for all of them: a single
    blocking read-back (one synchronisation of the queue) however many pairs."""
    import pyopencl as cl

    prof = active()
    t0 = time.perf_counter() if prof is not None else 0.0
    for host, buffer in pairs:
        cl.enqueue_copy(queue, host, buffer, is_blocking=False)
    queue.finish()
    if prof is not None:
        prof.read_backs += 1
        prof.read_back_bytes += sum(h.nbytes for h, _ in pairs)
        prof.read_back_s += time.perf_counter() - t0
