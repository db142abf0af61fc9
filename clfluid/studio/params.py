"""The studio's request parameters, checked at the boundary: every refusal names the
parameter and says what was expected and what came (a 400 with that message)."""

from __future__ import annotations

import math
import re

from clfluid.io.formats import FORMAT_NAMES
from clfluid.studio.session import METHODS, SIZE_MAX, SIZE_MIN, WHATS, View

#: an export's run name: a folder name under ROOT, nothing that climbs out of it
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")


class BadRequest(ValueError):
    """A request parameter that cannot be served; ``str(err)`` names it."""

    def __init__(self, parameter, expected, got=None, *, message=None):
        self.parameter = parameter
        super().__init__(f"{parameter}: " + (message or f"expected {expected}, got {got!r}"))


def _number(name, raw, lo, hi, integer=False):
    what = f"{'an integer' if integer else 'a number'} {lo} <= {name} <= {hi}"
    if isinstance(raw, bool) or raw is None:
        raise BadRequest(name, what, raw)
    try:
        x = (int(raw) if not isinstance(raw, float) or raw.is_integer() else None) if integer else float(raw)
    except (TypeError, ValueError):
        x = None
    if x is None or (not integer and not math.isfinite(x)) or not lo <= x <= hi:
        raise BadRequest(name, what, raw)
    return x


def _flag(name, raw) -> bool:
    """0 or 1 (a query's "0" / "1", or a JSON body's number or boolean)."""
    if raw in ("0", "1") or (isinstance(raw, (int, bool)) and raw in (0, 1)):
        return str(int(raw)) == "1"
    raise BadRequest(name, "0 or 1", raw)


def _choice(name, raw, choices):
    if raw not in choices:
        raise BadRequest(name, f"one of {', '.join(choices)}", raw)
    return raw


def check_known(params, known):
    """Refuse a parameter the endpoint does not read (no file names, no typos)."""
    for key in params:
        if key not in known and key != "token":
            raise BadRequest(key, None, message=f"unknown parameter; expected only {', '.join(known)}")


def _position_s(params, axes):
    """``s``: required of a 2D family (``axes`` 2), refused elsewhere."""
    if axes == 2:
        if "s" not in params:
            raise BadRequest("s", None, message="missing (required: the position along the 2D family's second key)")
        return _number("s", params["s"], 0.0, 1.0)
    if "s" in params:
        raise BadRequest("s", None, message="this studio's parameter is t alone (s is the second key of a 2D "
                                            "family, clfluid studio --family)")
    return None


def view_of(params, n_frames, axes=1) -> View:
    """A :class:`~clfluid.studio.session.View` from query parameters ``k``, ``t``,
    ``method``, ``yaw``, ``elevation``, ``size``, ``shadows`` (0 or 1; ``k`` and ``t``
    required), ``s`` over a 2D family (``axes`` 2: required there, refused
    elsewhere) and ``held_out`` (0 or 1: over a 1D family, the member at ``t`` held out)."""
    for name in ("k", "t"):
        if name not in params:
            raise BadRequest(name, None, message="missing (required)")
    return View(k=_number("k", params["k"], 0, n_frames - 1, integer=True),
                t=_number("t", params["t"], 0.0, 1.0),
                s=_position_s(params, axes),
                method=_choice("method", params.get("method", "tube"), METHODS),
                yaw=_number("yaw", params.get("yaw", 0.0), -360.0, 360.0),
                elevation=_number("elevation", params.get("elevation", 0.0), -89.0, 89.0),
                size=_number("size", params.get("size", 384), SIZE_MIN, SIZE_MAX, integer=True),
                shadows=_choice("shadows", params.get("shadows", "1"), ("0", "1")) == "1",
                held_out=_flag("held_out", params.get("held_out", "0")))


#: ``rev`` is the page's count of its curve edits: a marker of which image it waits
#: for; the server serves its current edits whatever it says
VIEW_PARAMS = ("k", "t", "s", "method", "yaw", "elevation", "size", "shadows", "held_out", "rev")


def _body(body, known):
    if not isinstance(body, dict):
        raise BadRequest("body", f"a JSON object {{{', '.join(known)}}}", type(body).__name__)
    check_known(body, known)
    return body


EDIT_PARAMS = VIEW_PARAMS + ("station", "x", "y", "live")


def edit_of(body, n_frames, size_max=SIZE_MAX, axes=1):
    """A curve edit (JSON object): the view's ``k``, ``t``, ``method``, camera and
    ``size``, the in-between curve's ``station`` dragged and where to, ``x``, ``y`` (image
    pixels of that view, from its top-left corner), ``live`` (a drag under way);
    ``(view, station, (x, y), live)``."""
    body = _body(body, EDIT_PARAMS)
    view = view_of(body, n_frames, axes)
    for name in ("station", "x", "y"):
        if name not in body:
            raise BadRequest(name, None, message="missing (required)")
    station = _number("station", body["station"], 0, 100_000, integer=True)
    x = _number("x", body["x"], -view.size, 2 * view.size)
    y = _number("y", body["y"], -view.size, 2 * view.size)
    live = body.get("live", False)
    if not isinstance(live, bool):
        raise BadRequest("live", "true (a drag under way) or false", live)
    return view, station, (x, y), live


def method_of(body, choices) -> str:
    body = _body(body, ("method",))
    return _choice("method", body.get("method", choices[0]), choices)


def what_of(params, whats=WHATS) -> str:
    return _choice("what", params.get("what", "between"), whats)


def export_of(body, n_frames, axes=1) -> dict:
    """An export request (JSON object): ``t`` (and ``s`` over a 2D family), ``method``
    (tube or mls), optional ``name`` and ``format``."""
    _body(body, ("t", "s", "method", "name", "format", "k"))
    if "t" not in body:
        raise BadRequest("t", None, message="missing (required)")
    out = {"t": _number("t", body["t"], 0.0, 1.0), "s": _position_s(body, axes),
           "method": _choice("method", body.get("method", "tube"), [m for m in METHODS if m != "crossfade"])
           if body.get("method") != "crossfade" else None,
           "format": _choice("format", body.get("format", "exr"), FORMAT_NAMES)}
    if out["method"] is None:
        raise BadRequest("method", "tube or mls (a cross-fade deforms nothing: clfluid interpolate has no such "
                                   "method to save)", "crossfade")
    name = body.get("name")
    if name is not None and (not isinstance(name, str) or not NAME_PATTERN.fullmatch(name)):
        raise BadRequest("name", "a folder name of letters, digits, '_', '.', '-' (up to 64, not starting "
                                 "with '.' or '-')", name)
    out["name"] = name
    if "k" in body:
        _number("k", body["k"], 0, n_frames - 1, integer=True)
    return out


__all__ = ["BadRequest", "EDIT_PARAMS", "NAME_PATTERN", "VIEW_PARAMS", "check_known", "edit_of", "export_of",
           "method_of", "view_of", "what_of"]
