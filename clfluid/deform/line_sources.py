"""Where each input's centre line (MLS) or centre curve (tube) comes from, per frame.

One object per input, built from the config's ``centre_lines.first`` / ``second`` and
``centre_lines.auto``, before any frame is written (errors name the config key):

* given by hand: a polyline, or key frames ``[{frame, line}, ...]``;
* ``auto`` from the data: once from the time-averaged density, or per frame.

``needs`` says what the frame loop must hand over for each (fractional) input frame:
``None`` (nothing: the line is known), ``"profile"`` (the per-row mass and centroid of
the depth-integrated image, ``auto.method: rows``) or ``"image"`` (the depth-integrated
image itself: ``auto.method: track``, and hand-given curves for the tube deformation,
whose widths are measured in it).
"""

from __future__ import annotations

import numpy as np

from clfluid.config.loader import ConfigError
from clfluid.deform import centre_line as cl_line
from clfluid.deform import curves


class LineSource:
    """One input's centre line / curve over its frames."""

    needs = None

    def __init__(self, desc):
        self.desc = desc

    def line(self, index, data):
        """MLS: the control points (n, 2) at (fractional) input frame ``index``."""
        raise NotImplementedError

    def curve(self, index, data):
        """Tube: the :class:`~clfluid.deform.curves.Curve` at input frame ``index``."""
        raise NotImplementedError


class _Tracking:
    """Settings of curve tracking and width measurement, in cells of this view plane."""

    def __init__(self, cfg, shape, seq):
        auto = cfg.centre_lines.auto
        _, ny, nx = shape
        side = max(nx, ny)
        self.half_width = auto.half_width * side
        self.max_turn = min(cfg.centre_lines.step / (auto.min_radius * side), 1.0)
        self.threshold = auto.threshold
        self.smooth = auto.smooth
        self.step = cfg.centre_lines.step
        self.start = auto.start
        self.seq = seq
        self.device = None      # a clfluid.deform.track.DeviceTracker: track on the device

    def on_device(self, tracker):
        """Track with ``tracker`` (:class:`~clfluid.deform.track.DeviceTracker`) from now on."""
        self.device = tracker

    def start_at(self, index):
        if self.start is not None:
            return np.asarray(self.start, np.float64)
        return self.seq.source_xy(index)

    def start_in(self, image, index):
        """Where the curve starts at input frame ``index``: the source (the densest cell
        of ``image`` where no source is recorded)."""
        start = self.start_at(index)
        if start is None:
            j, i = np.unravel_index(int(np.argmax(image)), image.shape)
            start = np.array([i + 0.5, j + 0.5])
        return start

    def settings(self):
        """:func:`~clfluid.deform.curves.track`'s keyword arguments."""
        return {"half_width": self.half_width, "threshold": self.threshold, "step": self.step,
                "smooth": self.smooth, "max_turn": self.max_turn}

    def track(self, image, index):
        return curves.track(image, self.start_in(image, index), device=self.device, **self.settings())


class FixedLine(LineSource):
    """A polyline known before the loop (by hand, or from the time average)."""

    def __init__(self, poly, n, desc, tracking=None, tube=False):
        super().__init__(desc)
        self.poly = np.asarray(poly, np.float64)
        self.points = cl_line.resample(self.poly, n)
        self.tracking = tracking
        self.needs = "image" if tube else None

    def line(self, index, data):
        return self.points

    def curve(self, index, data):
        return curves.measured(data, self.poly, half_width=self.tracking.half_width, step=self.tracking.step)


class KeyedLine(LineSource):
    """Key-framed polylines, linearly interpolated between key frames."""

    def __init__(self, keyed, n, desc, tracking=None, tube=False):
        super().__init__(desc)
        self.keyed, self.n = keyed, n
        self.tracking = tracking
        self.needs = "image" if tube else None

    def line(self, index, data):
        return self.keyed.at(index, self.n)

    def curve(self, index, data):
        poly = self.keyed.at(index, max(self.n, 64))
        return curves.measured(data, poly, half_width=self.tracking.half_width, step=self.tracking.step)


class RowsPerFrame(LineSource):
    """The paper's extraction, per frame, from the device profile (mass, centroid)."""

    needs = "profile"

    def __init__(self, cfg):
        super().__init__({"kind": "auto", "method": "rows", "per_frame": True})
        self.auto = cfg.centre_lines.auto
        self.n = cfg.centre_lines.control_points

    def line(self, index, data):
        mass, centroid = data
        return cl_line.resample(cl_line.line_from_profile(
            mass, centroid, threshold=self.auto.threshold, smooth=self.auto.smooth, axis=self.auto.axis), self.n)


class TrackPerFrame(LineSource):
    """Curve tracking in every frame's depth-integrated image."""

    needs = "image"

    def __init__(self, tracking):
        super().__init__({"kind": "auto", "method": "track", "per_frame": True})
        self.tracking = tracking

    def curve(self, index, data):
        return self.tracking.track(data, index)


class TrackedOnce(LineSource):
    """One curve tracked in the time-averaged image, for every frame."""

    def __init__(self, curve, tracking, desc):
        super().__init__(desc)
        self.fixed = curve
        self.tracking = tracking

    def curve(self, index, data):
        return self.fixed


def curves_at(sources, indices, data):
    """Each source's :class:`~clfluid.deform.curves.Curve` at its input frame
    ``indices[j]`` from ``data[j]`` (:meth:`LineSource.curve`); sources that track per
    frame on one device tracker with the same settings track in one launch
    (:func:`~clfluid.deform.curves.track_many`)."""
    tracks = [s.tracking for s in sources if isinstance(s, TrackPerFrame)]
    if len(tracks) == len(sources) > 1 and tracks[0].device is not None and \
            all(t.device is tracks[0].device and t.settings() == tracks[0].settings() for t in tracks):
        starts = [t.start_in(image, i) for t, i, image in zip(tracks, indices, data)]
        return curves.track_many(data, starts, device=tracks[0].device, **tracks[0].settings())
    return [s.curve(i, d) for s, i, d in zip(sources, indices, data)]


def line_source(spec, seq, cfg, label, src) -> LineSource:
    """The :class:`LineSource` of input ``label`` (``"first"``/``"second"``) for the
    config value ``spec``; raises :class:`ConfigError` naming ``centre_lines.LABEL``."""
    n = cfg.centre_lines.control_points
    _, ny, nx = seq.shape
    key = f"centre_lines.{label}"
    auto = cfg.centre_lines.auto
    tube = cfg.deformation.method == "tube"
    tracking = _Tracking(cfg, seq.shape, seq)

    def checked(points, what):
        try:
            cl_line.check_inside(points, nx, ny, f"{key}{what}")
        except cl_line.CentreLineError as exc:
            raise ConfigError(src, None, str(exc)) from None
        return points

    if spec == "auto":
        if auto.method == "track" and not tube:
            raise ConfigError(src, "centre_lines.auto.method", "track gives curves for deformation.method: tube; "
                                                               "use method: rows with deformation.method: mls")
        if auto.method == "rows" and tube:
            raise ConfigError(src, "centre_lines.auto.method", "rows gives the paper's MLS control points; "
                                                               "use method: track with deformation.method: tube")
        if auto.per_frame:
            return RowsPerFrame(cfg) if auto.method == "rows" else TrackPerFrame(tracking)
        total = np.zeros(seq.shape)
        for i in range(len(seq)):
            total += seq.frame(i)
        mean = total / len(seq)
        try:
            if auto.method == "track":
                c = tracking.track(np.clip(mean, 0, None).sum(axis=0), 0.5 * (len(seq) - 1))
                return TrackedOnce(c, tracking, {"kind": "auto", "method": "track", "per_frame": False,
                                                 "curve": c.to_record()})
            poly = cl_line.extract(mean, threshold=auto.threshold, smooth=auto.smooth, axis=auto.axis)
        except cl_line.CentreLineError as exc:
            raise ConfigError(src, key, f"auto extraction from {seq.dir}: {exc}") from None
        return FixedLine(poly, n, {"kind": "auto", "method": "rows", "per_frame": False, "polyline": poly.tolist()})
    try:
        if isinstance(spec, (list, tuple)) and spec and isinstance(spec[0], dict):
            keys = []
            for i, item in enumerate(spec):
                if set(item) != {"frame", "line"}:
                    raise ConfigError(src, f"{key}[{i}]", f"expected keys frame and line, got {sorted(item)}")
                keys.append((item["frame"], checked(cl_line.as_polyline(item["line"], f"{key}[{i}].line"), f"[{i}]")))
            kf = cl_line.KeyframedLine(keys, key)
            return KeyedLine(kf, n, {"kind": "keys", "keys": [[f, np.asarray(ln).tolist()] for f, ln in keys]},
                             tracking, tube)
        poly = checked(cl_line.as_polyline(spec, key), "")
    except cl_line.CentreLineError as exc:
        raise ConfigError(src, None, str(exc)) from None
    return FixedLine(poly, n, {"kind": "polyline", "polyline": poly.tolist()}, tracking, tube)
