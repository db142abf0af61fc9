"""``clfluid studio SOURCE``: the studio's web server (uvicorn), its URL and token.

The server listens on 127.0.0.1 unless ``--host`` says otherwise (then with a warning),
prints ``http://HOST:PORT/?token=...`` once it accepts requests, and stops on Ctrl-C
(SIGINT) or SIGTERM after the requests in flight. :class:`StudioServer` is the same server
for tests and notebooks: :meth:`StudioServer.start` runs it in a thread and returns once
it is ready.
"""

from __future__ import annotations

import contextlib
import secrets
import signal
import socket
import sys
import threading
from pathlib import Path

import uvicorn

from clfluid.errors import EXIT_SIGINT, EXIT_SIGTERM, UsageError, exit_code_of
from clfluid.io.run_folder import EXPERIMENT_JSON
from clfluid.studio.app import create_app
from clfluid.studio.export import Exports

LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")
DEFAULT_PORT = 8642
DEFAULT_ROOT = "runs/studio"


class _Server(uvicorn.Server):
    """uvicorn's server, keeping the signal that stopped it (``signal_received``) instead
    of raising it again after the shutdown, as uvicorn does: raised again inside asyncio's
    runner, which has its own SIGINT handler, a Ctrl-C came out as an exit status of 0 or
    130 by a race between the handler's cancellation and the end of the serving task."""

    signal_received = None

    @contextlib.contextmanager
    def capture_signals(self):
        if threading.current_thread() is not threading.main_thread():   # a test's thread: none to catch
            yield
            return

        def handle(sig, frame):
            if self.signal_received is None:
                self.signal_received = sig
            self.handle_exit(sig, frame)         # uvicorn's own: should_exit (a second Ctrl-C: force_exit)

        original = {sig: signal.signal(sig, handle) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield
        finally:
            for sig, handler in original.items():
                signal.signal(sig, handler)


def bind(host: str, port: int) -> socket.socket:
    """A TCP socket listening on ``host:port`` (0: any free port), refused with the option
    to change where it cannot be."""
    try:
        family = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0][0]
    except socket.gaierror as exc:
        raise UsageError(f"--host: expected an address or host name of this machine, got {host!r} ({exc})") from None
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
        # listening from here on: a request sent once the URL is printed (from the app's
        # start-up, which uvicorn runs before it serves) waits in the backlog
        sock.listen(128)
    except OSError as exc:
        sock.close()
        raise UsageError(f"--port: cannot listen on {host}:{port} ({exc.strerror}); give another port "
                         "(--port 0: any free one)") from None
    return sock


class StudioServer:
    """A :class:`~clfluid.studio.session.Studio` served on ``host:port``.

    Parameters
    ----------
    studio : Studio
    host, port : where to listen (port 0: a free one, see :attr:`port`)
    root : path
        Where exports go (new folders only).
    token : str, optional
        The session's token (default: a new random one).
    device : str, optional
        The OpenCL device the exports' ``clfluid interpolate`` is given.
    """

    def __init__(self, studio, *, host="127.0.0.1", port=0, root=DEFAULT_ROOT, token=None, device=None,
                 on_ready=None):
        self.studio, self.host = studio, host
        self.token = token or secrets.token_urlsafe(24)
        self.sock = bind(host, port)
        self.port = self.sock.getsockname()[1]
        self.ready = threading.Event()
        self.exports = Exports(studio, root, device=device)

        def ready():
            self.ready.set()
            if on_ready is not None:
                on_ready(self)

        app = create_app(studio, self.token, exports=self.exports, on_ready=ready)
        self.server = _Server(uvicorn.Config(app, log_level="warning", lifespan="on", access_log=False))
        self._thread = None

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/?token={self.token}"

    @property
    def base(self) -> str:
        """The URL without the token (what a request without it is sent to)."""
        return self.url.split("?", 1)[0].rstrip("/")

    def run(self):
        """Serve in this thread until Ctrl-C / SIGTERM; returns the signal that stopped it
        (None: stopped otherwise)."""
        self.server.run(sockets=[self.sock])
        return self.server.signal_received

    def start(self, timeout=60.0) -> "StudioServer":
        """Serve in a thread; return once the server accepts requests."""
        self._thread = threading.Thread(target=self.server.run, kwargs={"sockets": [self.sock]}, daemon=True,
                                        name="clfluid-studio")
        self._thread.start()
        if not self.ready.wait(timeout):
            raise RuntimeError(f"the studio server did not start within {timeout} s")
        return self

    def stop(self, timeout=30.0):
        self.server.should_exit = True
        if self._thread is not None:
            self._thread.join(timeout)


def main(args) -> int:
    """``clfluid studio`` (arguments: see :func:`clfluid.cli.main._parser`)."""
    from clfluid.cl import get_runtime
    from clfluid.studio.session import Studio
    from clfluid.studio.sources import experiment_reference, source_config

    if bool(args.source) == bool(args.family):
        raise UsageError("studio: give SOURCE (run folders, a config, a run or an experiment folder) or "
                         f"--family OUT[:NAME], one of them; got {'both' if args.source else 'neither'}")
    reference = args.reference
    if args.family:
        from clfluid.studio.family import family_studio

        return _serve(_prepared("the family", lambda: family_studio(args.family, get_runtime(args.device),
                                                                    overrides=args.overrides, reference=reference)),
                      args)
    cfg, src = source_config(args.source, args.overrides, stage=args.stage)
    if reference is None and len(args.source) == 1 and (Path(args.source[0]) / EXPERIMENT_JSON).is_file():
        found = experiment_reference(Path(args.source[0]), args.stage)
        if found is not None:
            reference = found[0]
            print(f"clfluid studio: the reference is {reference} (validate stage {found[1]}; --reference "
                  "gives another)", file=sys.stderr)
    return _serve(_prepared("the inputs", lambda: Studio(cfg, get_runtime(args.device), src=src,
                                                         reference=reference)), args)


def _prepared(what, make):
    """The studio ``make()`` returns, its first image made (the kernels compiled) before
    the server starts, saying so."""
    from clfluid.sim.runner import COMPILING
    from clfluid.studio.session import DEFAULT_SIZE, View

    print(f"clfluid studio: reading {what}; {COMPILING} ...", end="", file=sys.stderr, flush=True)
    try:
        studio = make()
        studio.image(View(0, studio.describe()["t"], studio.default_method, size=DEFAULT_SIZE))
    finally:
        print(file=sys.stderr, flush=True)
    return studio


def _serve(studio, args) -> int:
    """Serve ``studio`` until Ctrl-C / SIGTERM (the exit status of either)."""
    if args.host not in LOCAL_HOSTS:
        print(f"clfluid studio: warning: --host {args.host}: the studio is reachable from other machines; whoever "
              "has the URL's token can see the runs and write runs under --out", file=sys.stderr)

    def announce(server):
        print(f"clfluid studio: {studio.n_frames} frames of {' and '.join(studio.input_dirs)}; exports go to "
              f"{server.exports.root}/\n  open {server.url}\n  (Ctrl-C stops it)", flush=True)

    server = StudioServer(studio, host=args.host, port=args.port, root=args.out, device=args.device,
                          on_ready=announce)
    try:
        sig = server.run()
    except KeyboardInterrupt as exc:     # before the server took the signals over
        print("clfluid studio: stopped", file=sys.stderr)
        return exit_code_of(exc)
    print("clfluid studio: stopped", file=sys.stderr)
    return {signal.SIGINT: EXIT_SIGINT, signal.SIGTERM: EXIT_SIGTERM}.get(sig, 0)


__all__ = ["DEFAULT_PORT", "DEFAULT_ROOT", "StudioServer", "bind", "main"]
