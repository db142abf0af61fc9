"""The studio's web app (Starlette): the page, its images and curves, exports.

Every request carries the session's token: as ``?token=`` (the URL printed at launch),
the ``X-Studio-Token`` header, or the cookie the page gets when it is opened with the
token (so that its scripts and images need not repeat it). Without it: 403.

=====================================  ==============================================
``GET /``                              the page (``static/index.html``)
``GET /static/...``                    its scripts and style sheet
``GET /api/session``                   the source: frames, grid, inputs, methods, limits
``GET /api/image?what&k&t&method&...``  one view as PNG: ``what`` between (default),
                                       first or second (over a 2D family member0 ..
                                       member3, and ``s`` with t); ``yaw``, ``elevation`` (degrees),
                                       ``size`` (pixels), ``shadows`` (0: the preview's);
                                       its cost in ``Server-Timing``
``GET /api/curves?k&t&method&...``     the centre curves of that view, image pixels
``GET /api/compare?k&t&method``        the in-between's image L1 against the reference
                                       (``--reference``; ``what=reference`` and
                                       ``what=difference`` are its images)
``POST /api/export``                   {t, s?, method, name?, format?}: save as run (202)
``GET /api/export/{id}``               that export's progress
``POST /api/edit``                     {k, t, method, camera, size, station, x, y}: the
                                       in-between curve's station dragged to image point
                                       (x, y); key frames of both inputs (clfluid.studio.edit)
``POST /api/undo``, ``/api/reset``     {method}: the last edit taken back; all of them
=====================================  ==============================================

Requests name no file: only the source given at launch is served. A parameter that
cannot be served is a 400 whose message names it, expected versus got; a frame that
fails to compute is a 500 with the error; neither stops the server. The computing
endpoints are plain functions, which Starlette runs in its thread pool, off the event
loop; the :class:`~clfluid.studio.session.Studio` serialises the OpenCL work.
"""

from __future__ import annotations

import json
import logging
import secrets
from contextlib import asynccontextmanager
from importlib.resources import files

from starlette.applications import Starlette
from starlette.concurrency import run_in_threadpool
from starlette.middleware import Middleware
from starlette.middleware.base import BaseHTTPMiddleware
from starlette.responses import FileResponse, JSONResponse, Response
from starlette.routing import Mount, Route
from starlette.staticfiles import StaticFiles

from clfluid.studio.params import (VIEW_PARAMS, BadRequest, check_known, edit_of, export_of, method_of, view_of,
                                   what_of)
from clfluid.studio.session import EDITABLE, Refused

logger = logging.getLogger(__name__)

TOKEN_PARAM, TOKEN_HEADER = "token", "x-studio-token"


def cookie_name(port) -> str:
    """The token's cookie, one per port (cookies do not tell ports apart)."""
    return f"clfluid_studio_{port}"


class TokenCheck(BaseHTTPMiddleware):
    """403 for a request without the session's token."""

    def __init__(self, app, token: str):
        super().__init__(app)
        self.token = token.encode()

    async def dispatch(self, request, call_next):
        name = cookie_name(request.url.port)
        given = (request.query_params.get(TOKEN_PARAM) or request.headers.get(TOKEN_HEADER)
                 or request.cookies.get(name))
        if given is None or not secrets.compare_digest(given.encode(), self.token):
            why = "missing" if given is None else "wrong"
            return JSONResponse({"error": f"token: {why}; open the URL that clfluid studio printed "
                                          "(http://HOST:PORT/?token=...)", "parameter": "token"}, status_code=403)
        response = await call_next(request)
        if request.query_params.get(TOKEN_PARAM) is not None:
            response.set_cookie(name, given, httponly=True, samesite="strict")
        return response


def _bad(exc: BadRequest | Refused) -> JSONResponse:
    return JSONResponse({"error": str(exc), "parameter": exc.parameter}, status_code=400)


def _failed(what: str, exc: BaseException) -> JSONResponse:
    logger.exception("%s failed", what)
    return JSONResponse({"error": f"{what} failed: {type(exc).__name__}: {exc}"}, status_code=500)


def _view_request(request, studio, extra=()):
    params = dict(request.query_params)
    check_known(params, VIEW_PARAMS + tuple(extra))
    return params, _checked(studio, view_of(params, studio.n_frames, studio.axes))


def _checked(studio, view):
    """``view``, where ``studio`` can serve it (``held_out`` only over a 1D family)."""
    if view.held_out and not studio.holds_out:
        raise BadRequest("held_out", None, message="only over a 1D family (clfluid studio --family): a member held "
                                                   "out as the reference of its neighbours' in-between")
    return view


def _where(view) -> str:
    return f"t = {view.t:g}" + (f", s = {view.s:g}" if view.s is not None else "")


def create_app(studio, token: str, *, exports, on_ready=None) -> Starlette:
    """The app serving ``studio`` (a :class:`~clfluid.studio.session.Studio`) to holders
    of ``token``; ``exports`` (:class:`~clfluid.studio.export.Exports`) saves runs;
    ``on_ready`` is called once the server accepts requests."""

    def index(request):
        return FileResponse(_static_file("index.html"), headers={"Cache-Control": "no-store"})

    def session(request):
        return JSONResponse({**studio.describe(), "export_root": str(exports.root)})

    def image(request):
        try:
            params, view = _view_request(request, studio, extra=("what",))
            what = what_of(params, studio.whats)
        except BadRequest as exc:
            return _bad(exc)
        try:
            got = studio.image(view, what)
        except Refused as exc:
            return _bad(exc)
        except Exception as exc:  # noqa: BLE001 - any failure of a frame is the page's to show
            return _failed(f"{what} image of frame {view.k} at {_where(view)} ({view.method})", exc)
        timing = ", ".join(f"{k};dur={v:.2f}" for k, v in got.timings.items())
        return Response(got.png, media_type="image/png",
                        headers={"Server-Timing": timing, "Cache-Control": "no-store"})

    def curves(request):
        try:
            _, view = _view_request(request, studio)
        except BadRequest as exc:
            return _bad(exc)
        try:
            return JSONResponse(studio.curves(view))
        except Exception as exc:  # noqa: BLE001
            return _failed(f"curves of frame {view.k} at {_where(view)} ({view.method})", exc)

    def compare(request):
        try:
            _, view = _view_request(request, studio)
            return JSONResponse(studio.compare(view))
        except BadRequest as exc:
            return _bad(exc)
        except Refused as exc:
            return _bad(exc)
        except Exception as exc:  # noqa: BLE001
            return _failed(f"comparison of frame {view.k} with the reference", exc)

    async def _json_body(request):
        raw = await request.body()
        try:
            return json.loads(raw)
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise BadRequest("body", None, message=f"expected a JSON object, got {raw[:40]!r} ({exc})") from None

    async def export(request):
        try:
            req = export_of(await _json_body(request), studio.n_frames, studio.axes)
            job = await run_in_threadpool(exports.start, req["t"], req["method"], req["format"], req["name"],
                                          s=req["s"])
        except (BadRequest, Refused) as exc:
            return _bad(exc)
        except Exception as exc:  # noqa: BLE001
            return _failed("export", exc)
        return JSONResponse(job.to_dict(), status_code=202)

    async def edit(request):
        try:
            view, station, to, live = edit_of(await _json_body(request), studio.n_frames,
                                              axes=studio.axes)
            _checked(studio, view)
        except BadRequest as exc:
            return _bad(exc)
        try:
            return JSONResponse(await run_in_threadpool(lambda: studio.edit(view, station, to, live=live)))
        except Refused as exc:          # what cannot be edited, named (see Studio.edit)
            return _bad(exc)
        except Exception as exc:  # noqa: BLE001
            return _failed(f"curve edit of frame {view.k}", exc)

    def _edits(change):
        async def endpoint(request):
            try:
                method = method_of(await _json_body(request), EDITABLE)
            except BadRequest as exc:
                return _bad(exc)
            return JSONResponse(await run_in_threadpool(change, method))
        return endpoint

    def export_status(request):
        job = exports.get(request.path_params["job"])
        if job is None:
            return _bad(BadRequest("job", f"an export of this session (1 .. {len(exports.jobs)})",
                                   request.path_params["job"]))
        return JSONResponse(job.to_dict())

    @asynccontextmanager
    async def lifespan(app):
        if on_ready is not None:
            on_ready()
        yield
        exports.close()

    routes = [Route("/", index), Route("/api/session", session), Route("/api/image", image),
              Route("/api/curves", curves), Route("/api/compare", compare), Route("/api/export", export, methods=["POST"]),
              Route("/api/export/{job:int}", export_status),
              Route("/api/edit", edit, methods=["POST"]),
              Route("/api/undo", _edits(studio.undo), methods=["POST"]),
              Route("/api/reset", _edits(studio.reset), methods=["POST"]),
              Mount("/static", StaticFiles(packages=[("clfluid.studio", "static")]), name="static")]
    return Starlette(routes=routes, middleware=[Middleware(TokenCheck, token=token)], lifespan=lifespan)


def _static_file(name):
    return str(files("clfluid.studio") / "static" / name)


__all__ = ["TOKEN_HEADER", "TOKEN_PARAM", "cookie_name", "create_app"]
