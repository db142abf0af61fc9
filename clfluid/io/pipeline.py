"""Frame I/O beside the device work: a reader and a writer thread.

``clfluid interpolate`` can spend more time decoding and encoding frames than in the
computation (docs/benchmarks.md). The codecs (OpenEXR, Blosc) release the GIL (two
threads read or write a sequence in about half the time of one), so the interpolation
reads the next input frames and writes the finished output frames in two threads while
the main thread drives the device, and the simulator writes its frames in a writer
thread while it steps on (it waits for them, :meth:`FrameWriter.flush`, before every
checkpoint, so a checkpoint never counts a frame that is not on disk).

* :class:`FrameReader`: reads a fixed list of ``(sequence, index)`` frames in order into
  a bounded queue (at most ``depth`` frames ahead); a read error (missing, truncated,
  NaN) is handed over in place of the frame and raised where the main thread asks for
  that frame, with the reader's message.
* :class:`FrameWriter`: writes ``(target, array, event, ...)`` jobs in order, each after
  its device read-back ``event`` completes, through its ``write`` function (the
  runner's: :meth:`clfluid.io.run_folder.RunFolder.write_frame`, frame index as the
  target; default :func:`clfluid.io.frames.write_frame`, a path as the target; atomic). The first error stops the writer; the main
  thread sees it at its next :meth:`FrameWriter.put` or at :meth:`FrameWriter.close`
  (the run then fails and the runner removes its staging folder, so nothing half-written
  is left). With ``recycle`` (the interpolation, which reads its frames back into reused
  host buffers) the written buffers come back through :meth:`FrameWriter.free_buffer`;
  without it (the simulator and the renderer, which hand over a new array per frame) the
  writer lets go of each once it is written, so it holds at most ``depth`` frames plus the
  one it writes, whatever the number of frames.

Both record the seconds they were busy (``busy_s``); the writer also the seconds its
callers waited in :meth:`FrameWriter.put`, :meth:`~FrameWriter.flush` and
:meth:`~FrameWriter.close` (``wait_s``); the interpolation measures its own waits.
"""

from __future__ import annotations

import queue
import threading
import time

from clfluid.io.frames import write_frame

_STOP = object()


def _check_next(plan, nxt, key):
    """Frames must be asked for in the plan's order."""
    if nxt >= len(plan) or plan[nxt][0] != key:
        want = plan[nxt][0] if nxt < len(plan) else None
        raise RuntimeError(f"frame reader: asked for {key!r}, the plan has {want!r} next")


def _write(write, target, host, event, kwargs):
    """One write job: wait for the device copy into ``host`` (if any), then write the frame."""
    if event is not None:
        event.wait()
    (write or write_frame)(target, host, **kwargs)


class FrameReader:
    """Read ``plan`` = [(key, load), ...] in order in a thread.

    Parameters
    ----------
    plan : list of (hashable, callable)
        ``load()`` returns the frame (a host array) or raises.
    depth : int
        Frames read ahead at most.
    """

    def __init__(self, plan, depth=3):
        self._plan = list(plan)
        self._q = queue.Queue(maxsize=max(1, int(depth)))
        self._cancel = threading.Event()
        self.busy_s = 0.0
        self._next = 0
        self._thread = threading.Thread(target=self._run, name="clfluid-frame-reader", daemon=True)
        self._thread.start()

    def _run(self):
        for key, load in self._plan:
            if self._cancel.is_set():
                return
            t0 = time.perf_counter()
            try:
                item = (key, load(), None)
            except BaseException as exc:  # handed to the main thread, raised there
                item = (key, None, exc)
            self.busy_s += time.perf_counter() - t0
            while not self._cancel.is_set():
                try:
                    self._q.put(item, timeout=0.1)
                    break
                except queue.Full:
                    continue
            if item[2] is not None:
                return

    def get(self, key):
        """The next frame of the plan, which must be ``key``; raises its read error."""
        _check_next(self._plan, self._next, key)
        self._next += 1
        got, arr, exc = self._q.get()
        if exc is not None:
            raise exc
        return arr

    def close(self):
        self._cancel.set()
        self._thread.join()


class FrameWriter:
    """Write frames in order in a thread; see the module docstring.

    Parameters
    ----------
    depth : int
        Jobs queued at most; :meth:`put` blocks while the queue is full.
    write : callable, optional
        ``write(target, array, **kwargs)`` writes one frame (default
        :func:`clfluid.io.frames.write_frame`, ``target`` a path).
    recycle : bool
        Keep each written array for :meth:`free_buffer` (False: let go of it).
    """

    def __init__(self, depth=3, write=None, recycle=False):
        self._write = write
        self._recycle = bool(recycle)
        self._q = queue.Queue(maxsize=max(1, int(depth)))
        self._free = queue.Queue()
        self.error = None
        self.busy_s = 0.0
        self.wait_s = 0.0
        self.written = []
        self._thread = threading.Thread(target=self._run, name="clfluid-frame-writer", daemon=True)
        self._thread.start()

    def _run(self):
        while True:
            job = self._q.get()
            if job is _STOP:
                self._q.task_done()
                return
            try:
                if self.error is not None:        # drain after a failure, write nothing more
                    continue
                path, host, event, kwargs = job
                t0 = time.perf_counter()
                try:
                    _write(self._write, path, host, event, kwargs)
                    self.written.append(path)
                except BaseException as exc:
                    self.error = exc
                self.busy_s += time.perf_counter() - t0
                if self._recycle:
                    self._free.put(host)
            finally:
                self._q.task_done()

    def _raise(self):
        if self.error is not None:
            raise self.error

    def put(self, path, host, event=None, **kwargs):
        """Queue ``write(path, host, **kwargs)`` after ``event``; raises the writer's
        first error, if any."""
        self._raise()
        t0 = time.perf_counter()
        self._q.put((path, host, event, kwargs))
        self.wait_s += time.perf_counter() - t0

    def free_buffer(self, block=False):
        """A host buffer whose frame is written (None if none is free and not ``block``;
        always None without ``recycle``)."""
        if not self._recycle:
            return None
        try:
            return self._free.get(block=block)
        except queue.Empty:
            return None

    def flush(self):
        """Wait until every frame queued so far is written; raises the writer's first
        error, if any."""
        t0 = time.perf_counter()
        self._q.join()
        self.wait_s += time.perf_counter() - t0
        self._raise()

    def close(self):
        """Wait for every queued frame; raises the writer's first error, if any."""
        t0 = time.perf_counter()
        if self._thread.is_alive():
            self._q.put(_STOP)
            self._thread.join()
        self.wait_s += time.perf_counter() - t0
        self._raise()

    def abort(self):
        """Stop after the current frame (after an error elsewhere); raises nothing."""
        if self._thread.is_alive():
            self.error = self.error or RuntimeError("aborted")
            self._q.put(_STOP)
            self._thread.join()


class SerialReader:
    """:class:`FrameReader`'s interface, reading in the caller's thread on :meth:`get`."""

    def __init__(self, plan, depth=None):
        self._plan = list(plan)
        self._next = 0
        self.busy_s = 0.0

    def get(self, key):
        _check_next(self._plan, self._next, key)
        load = self._plan[self._next][1]
        self._next += 1
        t0 = time.perf_counter()
        try:
            return load()
        finally:
            self.busy_s += time.perf_counter() - t0

    def close(self):
        pass


class SerialWriter:
    """:class:`FrameWriter`'s interface, writing in the caller's thread on :meth:`put`."""

    def __init__(self, depth=None, write=None, recycle=False):
        self._write = write
        self._recycle = bool(recycle)
        self.error = None
        self.busy_s = 0.0
        self.wait_s = 0.0
        self.written = []
        self._free = []

    def put(self, path, host, event=None, **kwargs):
        t0 = time.perf_counter()
        try:
            _write(self._write, path, host, event, kwargs)
            self.written.append(path)
        finally:
            self.busy_s += time.perf_counter() - t0
        if self._recycle:
            self._free.append(host)

    def free_buffer(self, block=False):
        return self._free.pop() if self._free else None

    def flush(self):
        pass

    def close(self):
        pass

    def abort(self):
        pass
