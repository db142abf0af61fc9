"""A fixed sequence of kernel launches, bound once and replayed.

Calling a bound ``pyopencl.Kernel`` sets all of its arguments and then enqueues it:
about 10-20 us of Python per launch, which is as long as a launch on a coarse
multigrid level runs on the device, so there the device waits for the host. A
:class:`LaunchSchedule` records such a sequence once (through a stand-in for the
:class:`~clfluid.cl.loader.KernelSet`, which enqueues nothing), gives every launch
its own ``pyopencl.Kernel`` with the arguments set, and replays it with
``enqueue_nd_range_kernel`` alone (~3 us a launch). The arguments are fixed: a replay
reads and writes the buffers that were recorded. Inside a
:class:`~clfluid.cl.profile.KernelProfile` every replayed launch is recorded as the
bound kernel would record it.
"""

from __future__ import annotations

from clfluid.cl import profile


class _Recorder:
    """Stands in for a KernelSet: ``rec.name(queue, global, local, *args)`` is noted."""

    def __init__(self, kernel_set):
        self._ks = kernel_set
        self.launches = []

    def __getattr__(self, name):
        if name not in self._ks.kernels:
            raise AttributeError(f"kernels/{self._ks.name}.cl has no kernel {name!r}")

        def note(queue, global_size, local_size, *args):
            self.launches.append((name, tuple(global_size),
                                  None if local_size is None else tuple(local_size), args))

        return note


class LaunchSchedule:
    """Launches recorded by ``body(recorder)``, replayed by :meth:`enqueue`.

    Parameters
    ----------
    kernel_set : clfluid.cl.loader.KernelSet
        The program whose kernels ``body`` launches.
    body : callable
        Called once with the recorder in place of ``kernel_set``; it makes the launches
        as it would on the real kernel set (its own Python logic runs once, here).
    """

    def __init__(self, kernel_set, body):
        import pyopencl as cl

        rec = _Recorder(kernel_set)
        body(rec)
        self.entries = []
        for name, gsize, lsize, args in rec.launches:
            knl = cl.Kernel(kernel_set.program, name)
            knl.set_scalar_arg_dtypes(list(kernel_set.arg_dtypes[name]))
            knl.set_args(*args)
            nbytes = sum(a.size for a in args if isinstance(a, cl.MemoryObject))
            self.entries.append((knl, gsize, lsize, f"{kernel_set.name}.{name}", nbytes))

    def __len__(self) -> int:
        return len(self.entries)

    def enqueue(self, queue) -> None:
        """Enqueue every launch, in the recorded order."""
        import pyopencl as cl

        prof = profile.active()
        for knl, gsize, lsize, name, nbytes in self.entries:
            ev = cl.enqueue_nd_range_kernel(queue, knl, gsize, lsize)
            if prof is not None:
                prof.record(name, ev, nbytes)
