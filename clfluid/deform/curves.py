"""Centre curves that follow a plume in any direction, and their correspondence.

A *centre curve* is a polyline of stations equally spaced in arc length from the
source, in view-plane cell units (x right, y up; cell ``i``'s centre at ``i + 0.5``),
with a width per station and a flag saying how it ends: ``"ended"`` where the smoke
thins out inside the grid, ``"leaving"`` where the plume crosses the grid's edge (its
true length is unknown; it is continued straight beyond the edge, not treated as the
smoke's end).

:func:`track` follows the smoke's ridge in the depth-integrated image from the source:
predict a step along the current direction, take the smoke's cross-section there
(perpendicular to the direction, sampled bilinearly), move to its density-weighted
centre and turn towards it. The cross-section also gives the plume's line density and
its width (standard deviation across the curve). Unlike a row centroid (one point per
height row), this follows a plume bent past horizontal or curling back, and it needs
no axis choice: the same tracker serves a rising plume and a trailing smoke.

:func:`correspond` resamples two curves at common *physical* arc-length stations from
the source, continuing the shorter (or leaving) one straight along its end tangent, so
the in-between curve ``(1 - t) P + t Q`` is as long as the blend of the two lengths
and never stops where the shorter input's curve happens to end.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from clfluid.deform.centre_line import CentreLineError, _smooth


@dataclass
class Curve:
    """A tracked centre curve: ``points`` (m, 2) at spacing ``step`` cells from the
    source, ``width`` (m,) cells, ``mass`` (m,) line density, and how it ``end``\\ s:
    ``"ended"`` or ``"leaving"``."""

    points: np.ndarray
    width: np.ndarray
    mass: np.ndarray
    end: str = "ended"
    step: float = 1.0
    info: dict = field(default_factory=dict)

    @property
    def length(self) -> float:
        return self.step * (len(self.points) - 1)

    def to_record(self) -> dict:
        return {"points": np.round(self.points, 4).tolist(), "width": np.round(self.width, 4).tolist(),
                "end": self.end, "length": self.length, "step": self.step}

    @classmethod
    def from_record(cls, rec) -> "Curve":
        """The curve :meth:`to_record` wrote (to 4 decimals; without its masses)."""
        pts = np.asarray(rec["points"], np.float64)
        return cls(pts, np.asarray(rec["width"], np.float64), np.zeros(len(pts)), rec["end"],
                   float(rec.get("step", 1.0)))


class _Sampler:
    """Bilinear samples of an image (ny, nx) at positions in cell units, outside reading
    0: the image is padded with ``pad`` rings of zeros once, and each cell's four
    bilinear coefficients are stored side by side, so a sample is one gather of a row
    of 4 and no bounds tests for positions within ``pad - 1`` cells of the image
    (further out, positions are clamped into the zero rings)."""

    def __init__(self, image, pad=1):
        self.ny, self.nx = image.shape
        self.pad = int(max(pad, 1))
        p = self.pad
        f = np.zeros((self.ny + 2 * p, self.nx + 2 * p))
        f[p:p + self.ny, p:p + self.nx] = image
        self.w = f.shape[1] - 1
        self.hi_x, self.hi_y = self.w - 1e-9, f.shape[0] - 1 - 1e-9
        # per cell (f00, f10 - f00, f01, f11 - f01): lo = f00 + (f10 - f00) fx, hi alike
        coef = np.empty((f.shape[0] - 1, self.w, 4))
        coef[..., 0] = f[:-1, :-1]
        np.subtract(f[:-1, 1:], f[:-1, :-1], out=coef[..., 1])
        coef[..., 2] = f[1:, :-1]
        np.subtract(f[1:, 1:], f[1:, :-1], out=coef[..., 3])
        self.coef = coef.reshape(-1, 4)
        self.shift = self.pad - 0.5

    def __call__(self, x, y):
        cx = np.minimum(np.maximum(np.asarray(x, np.float64) + self.shift, 0.0), self.hi_x)
        cy = np.minimum(np.maximum(np.asarray(y, np.float64) + self.shift, 0.0), self.hi_y)
        return self.unclamped(cx, cy)

    def unclamped(self, cx, cy):
        """Samples at padded positions ``cx, cy`` (position + ``pad - 0.5``) known to
        lie in ``[0, width)`` x ``[0, height)`` of the padded image."""
        i, j = cx.astype(np.intp), cy.astype(np.intp)
        fx = cx - i
        k = self.coef[j * self.w + i]
        lo = k[:, 0] + k[:, 1] * fx
        return lo + (k[:, 2] + k[:, 3] * fx - lo) * (cy - j)


def cross_section(image, centre, direction, offsets):
    """The smoke across a curve: ``image`` (an array, or a :class:`_Sampler` of one)
    sampled along the normal of unit ``direction`` through ``centre`` at signed
    ``offsets`` (cells, spacing 0.5). Returns ``(mass, mean offset, width, normal)``: the
    line density, the density-weighted offset, its standard deviation and the unit
    normal."""
    sample = image if isinstance(image, _Sampler) else _Sampler(image)
    n = np.array([-direction[1], direction[0]])
    vals = sample(centre[0] + offsets * n[0], centre[1] + offsets * n[1])
    m = vals.sum()
    if not m > 0:
        return 0.0, 0.0, 0.0, n
    mu = (vals * offsets).sum() / m
    var = max((vals * (offsets - mu) ** 2).sum() / m, 0.0)
    return m * 0.5, mu, np.sqrt(var), n


def measured(image, polyline, *, half_width, step=1.0, smooth=2.0) -> Curve:
    """A given polyline (by hand or key-framed) as a :class:`Curve`: stations at
    ``step`` from its first point, the width of the smoke of ``image`` across it at
    each station; it is ``"leaving"`` when the polyline's last point lies within a cell
    of the view plane's edge."""
    img = np.clip(np.asarray(image, np.float64), 0.0, None)
    ny, nx = img.shape
    pts = resample_stations(polyline, step)
    offsets = np.arange(-half_width, half_width + 1e-9, 0.5)
    tang = np.gradient(pts, axis=0)
    tang /= np.maximum(np.linalg.norm(tang, axis=1, keepdims=True), 1e-12)
    sec = [cross_section(img, c, d, offsets) for c, d in zip(pts, tang)]
    width = _smooth(np.array([w for _, _, w, _ in sec]), smooth)
    mass = np.array([m for m, _, _, _ in sec])
    x, y = np.asarray(polyline, np.float64)[-1]
    end = "leaving" if min(x, y, nx - x, ny - y) <= 1.0 else "ended"
    return Curve(pts, width, mass, end, step)


def _inside(p, nx, ny):
    return 0.0 <= p[0] <= nx and 0.0 <= p[1] <= ny


def _start_direction(image, start, radius):
    """Unit vector from ``start`` towards the density-weighted centre of the smoke in
    the ring of radii [radius, 2 radius] around it (straight up when there is none)."""
    ny, nx = image.shape
    r2 = int(np.ceil(2.0 * radius)) + 1
    j0, j1 = max(int(start[1]) - r2, 0), min(int(start[1]) + r2 + 1, ny)
    i0, i1 = max(int(start[0]) - r2, 0), min(int(start[0]) + r2 + 1, nx)
    yy, xx = np.mgrid[j0:j1, i0:i1] + 0.5
    d = np.hypot(xx - start[0], yy - start[1])
    w = np.where((d >= radius) & (d <= 2.0 * radius), image[j0:j1, i0:i1], 0.0)
    total = w.sum()
    if not total > 0:
        return np.array([0.0, 1.0])
    v = np.array([(w * xx).sum() / total - start[0], (w * yy).sum() / total - start[1]])
    n = np.hypot(*v)
    return v / n if n > 0 else np.array([0.0, 1.0])


def track(image, start, *, half_width, threshold=0.02, step=1.0, smooth=2.0, max_turn=0.12,
          direction=None, max_length=None, device=None) -> Curve:
    """Follow the plume in a depth-integrated ``image`` (ny, nx) from ``start`` (x, y).

    Parameters
    ----------
    image : (ny, nx) array, the density summed along the view axis (negative values
        count as 0)
    start : (x, y), cells: the source (where the curve begins)
    half_width : float, cells: how far across the curve a cross-section looks
    threshold : float: the curve ends where the cross-section's line density falls
        below this fraction of its largest value so far
    step : float, cells: station spacing
    smooth : float, stations: Gaussian smoothing of the stations after tracking
    max_turn : float, radians: the largest turn between two stations (0.12 per cell:
        a radius of curvature of at least 8 cells)
    direction : (dx, dy) or None: the initial direction (None: towards the smoke
        around the start)
    max_length : float or None, cells (None: twice the view plane's diagonal)
    device : :class:`clfluid.deform.track.DeviceTracker` or None: follow the ridge in
        ``kernels/track.cl`` (the same steps in double precision) instead of on the host

    Returns
    -------
    Curve
    """
    img, c, d, radius, max_length = _prepared(image, start, half_width, step, direction, max_length)
    kw = dict(half_width=float(half_width), threshold=float(threshold), step=float(step), max_turn=float(max_turn),
              max_length=max_length)
    if device is not None:      # the start direction too, where it is not given
        result = device.follow_many([(img, c, d, radius if d is None else 0.0)], **kw)[0]
    else:
        result = _follow(img, c, _start_direction(img, c, radius) if d is None else d, **kw)
    return _curve(c, step, smooth, result)


def track_many(images, starts, *, device, half_width, threshold=0.02, step=1.0, smooth=2.0, max_turn=0.12,
               max_length=None):
    """:func:`track` of each image of ``images`` from its start in ``starts``, with the
    same settings; on ``device`` (a :class:`clfluid.deform.track.DeviceTracker`) the
    steps of all curves run in one launch, side by side (images of different shapes:
    one launch each; None: on the host, one after the other)."""
    kw = dict(half_width=half_width, threshold=threshold, step=step, smooth=smooth, max_turn=max_turn,
              max_length=max_length)
    if device is None or len({np.shape(im) for im in images}) > 1:
        return [track(im, s, device=device, **kw) for im, s in zip(images, starts)]
    preps = [_prepared(im, s, half_width, step, None, max_length) for im, s in zip(images, starts)]
    results = device.follow_many([(img, c, None, radius) for img, c, _, radius, _ in preps],
                                 half_width=float(half_width), threshold=float(threshold), step=float(step),
                                 max_turn=float(max_turn), max_length=preps[0][4])
    return [_curve(p[1], step, smooth, r) for p, r in zip(preps, results)]


def _prepared(image, start, half_width, step, direction, max_length):
    """:func:`track`'s checked inputs: ``(image clipped at 0, start, unit direction or
    None, the start direction's radius, max_length)``."""
    img = np.clip(np.asarray(image, np.float64), 0.0, None)
    if img.ndim != 2:
        raise CentreLineError(f"image: expected a 2D depth-integrated image (ny, nx), got shape {img.shape}")
    ny, nx = img.shape
    if not half_width > 0 or not step > 0:
        raise CentreLineError(f"half_width and step: expected positive cell counts, got {half_width!r}, {step!r}")
    c = np.asarray(start, np.float64)
    if not _inside(c, nx, ny):
        raise CentreLineError(f"start: ({c[0]:.3g}, {c[1]:.3g}) lies outside the view plane [0, {nx}] x [0, {ny}]")
    d = None if direction is None else np.asarray(direction, np.float64) / np.hypot(*direction)
    max_length = 2.0 * np.hypot(nx, ny) if max_length is None else float(max_length)
    return img, c, d, max(2.0 * step, 0.5 * half_width), max_length


def _curve(c, step, smooth, result) -> Curve:
    """The :class:`Curve` of the tracker's steps ``result`` (:func:`_follow`'s tuple)
    from source ``c``: the stations smoothed and resampled at ``step``."""
    pts, widths, masses, end, last = result
    if len(pts) < 3:
        # a puff that has not risen yet (or no smoke at all): a stub along the last
        # direction, so the deformation stays defined; the deformation of a stub by a
        # stub is close to the identity
        stub = c + step * np.arange(3)[:, None] * last
        w = np.full(3, widths[0] if widths[0] > 0 else 1.0)
        return Curve(stub, w, np.full(3, masses[0]), "ended", step, {"stub": True})
    sm = np.stack([_smooth(pts[:, 0], smooth), _smooth(pts[:, 1], smooth)], axis=1)
    sm[0] = pts[0]
    stations = resample_stations(sm, step)

    def per_station(values):
        return np.interp(np.linspace(0.0, 1.0, len(stations)), np.linspace(0.0, 1.0, len(values)), values)

    return Curve(stations, per_station(_smooth(np.asarray(widths), smooth)), per_station(np.asarray(masses)), end,
                 step)


def track_capacity(max_length, step):
    """Stations a tracked curve can have at most (:func:`track`'s trail)."""
    return int(max_length / step) + 3


def _follow(img, c, d, *, half_width, threshold, step, max_turn, max_length):
    """The steps of :func:`track` on the host: predict along the direction, take the
    cross-section, turn towards its centre (at most ``max_turn``), until the smoke
    thins out, the curve leaves the plane or comes back to its earlier part. Returns
    ``(points (count, 2), widths, masses, end, last direction)``; the same steps run
    in ``kernels/track.cl: track_curve``."""
    ny, nx = img.shape
    offsets = np.arange(-half_width, half_width + 1e-9, 0.5)
    trail = np.empty((track_capacity(max_length, step), 2))    # the stations so far
    trail[0] = c
    ztrail = np.empty(len(trail), np.complex128)     # the same as x + iy: one distance op
    ztrail[0] = complex(c[0], c[1])
    back_gap = int(np.ceil(2.0 * half_width / step))
    near = 0.5 * half_width
    end = "ended"
    cos_max, sin_max = math.cos(max_turn), math.sin(max_turn)
    # every cross-section of the tracker lies within half_width of a point in the view
    # plane: zero rings that wide make its samples need no clamping
    sampler = _Sampler(img, pad=int(math.ceil(half_width)) + 2)
    shift = sampler.shift
    moments = np.stack([np.ones_like(offsets), offsets, offsets * offsets], axis=1)

    def section(x, y, dx, dy):
        """(line density, mean offset, width) across direction (dx, dy) at (x, y): the
        per-step work in scalars and a few vector operations on the samples."""
        vals = sampler.unclamped((x + shift) - offsets * dy, (y + shift) + offsets * dx)
        m, m1, m2 = (vals @ moments).tolist()
        if not m > 0:
            return 0.0, 0.0, 0.0
        mu = m1 / m
        return 0.5 * m, mu, math.sqrt(max(m2 / m - mu * mu, 0.0))

    def inside(x, y):
        return 0.0 <= x <= nx and 0.0 <= y <= ny

    px, py = float(c[0]), float(c[1])
    dx, dy = float(d[0]), float(d[1])
    m0, _, w0 = section(px, py, dx, dy)
    widths, masses = [w0], [m0]
    peak = m0
    count = 1
    while (count - 1) * step < max_length:
        gx, gy = px + step * dx, py + step * dy
        if not inside(gx, gy):
            end = "leaving"
            break
        m, mu, w = section(gx, gy, dx, dy)
        peak = max(peak, m)
        if m <= threshold * peak or m <= 0:
            break
        vx, vy = gx - mu * dy - px, gy + mu * dx - py        # towards the cross-section's centre
        norm = math.hypot(vx, vy) or 1e-12
        vx, vy = vx / norm, vy / norm
        # limit the turn: a cross-section hit by another branch must not swing the curve
        if vx * dx + vy * dy < cos_max:
            sgn = 1.0 if dx * vy - dy * vx >= 0 else -1.0
            vx, vy = cos_max * dx - sgn * sin_max * dy, sgn * sin_max * dx + cos_max * dy
        qx, qy = px + step * vx, py + step * vy
        if not inside(qx, qy):
            end = "leaving"
            break
        # a curve that comes back to its own earlier part (a curling cap) ends there
        back = count - back_gap
        if back > 0 and float(np.abs(ztrail[:back] - complex(qx, qy)).min()) < near:
            break
        trail[count] = (qx, qy)
        ztrail[count] = complex(qx, qy)
        count += 1
        widths.append(w)
        masses.append(m)
        px, py, dx, dy = qx, qy, vx, vy
    return trail[:count].copy(), widths, masses, end, np.array([dx, dy]) if count < 3 else np.asarray(d)


def resample_stations(points, step):
    """``points`` (m, D) resampled at arc-length spacing ``step`` from the first point
    (the last station at or before the end; at least 2)."""
    p = np.asarray(points, np.float64)
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        raise CentreLineError("curve: has zero length")
    target = np.arange(0.0, s[-1] + 1e-9, step)
    if target.size < 2:
        target = np.array([0.0, s[-1]])
    return np.stack([np.interp(target, s, p[:, k]) for k in range(p.shape[1])], axis=1)


def extend(points, n_total, *, tail=4):
    """Stations ``points`` (m, D) continued straight to ``n_total`` stations along the
    mean direction of the last ``tail`` segments, at the same spacing."""
    p = np.asarray(points, np.float64)
    m = len(p)
    if n_total <= m:
        return p[:n_total].copy()
    k = min(tail, m - 1)
    direc = (p[-1] - p[-1 - k]) / k
    extra = p[-1] + np.arange(1, n_total - m + 1)[:, None] * direc
    return np.concatenate([p, extra])


def extend_values(values, n_total):
    """Per-station values continued by holding the last one."""
    v = np.asarray(values, np.float64)
    return np.concatenate([v, np.full(max(n_total - len(v), 0), v[-1])])[:n_total]


def leaving_degree(c: Curve, nx, ny, reach) -> float:
    """How far ``c`` has reached the view plane's edge: 1 for a curve leaving the grid,
    else ``1 - d / reach`` for its end at distance ``d`` from the nearest edge (0 beyond
    ``reach`` cells), so the degree grows continuously as a plume approaches the edge."""
    if c.end == "leaving":
        return 1.0
    x, y = c.points[-1]
    d = min(x, y, nx - x, ny - y)
    return float(np.clip(1.0 - d / max(reach, 1e-9), 0.0, 1.0))


def _at_lengths(c: Curve, s):
    """Points and widths of curve ``c`` at arc lengths ``s`` from its source, continued
    straight (width held) beyond its last station."""
    n_needed = int(np.ceil(s[-1] / c.step)) + 2
    pts = extend(c.points, max(n_needed, len(c.points)))
    wid = extend_values(c.width, len(pts))
    idx = np.arange(len(pts)) * c.step
    return (np.stack([np.interp(s, idx, pts[:, k]) for k in range(pts.shape[1])], axis=1),
            np.interp(s, idx, wid))


def correspond(c1: Curve, c2: Curve, *, rule="fraction", step=None):
    """Both curves at corresponding stations: ``(p, q, w1, w2)``, ``(m, D)`` / ``(m,)``.

    ``rule="fraction"`` (default): station ``k`` lies at the same fraction of each
    curve's length, so the front of one plume meets the front of the other (the
    paper's equal arc-length fractions). Matching a curve that leaves the grid over the
    other's length instead (its smoke goes on beyond the edge) measured worse on both
    the wind and the locomotive (docs/validation.md). ``rule="arc"``: at the same
    physical arc length from the source, the shorter curve continued straight.
    Stations are ``step`` cells apart on the longer curve (default: the curves' own
    spacing).
    """
    if rule not in ("fraction", "arc"):
        raise CentreLineError(f"rule: expected 'fraction' or 'arc', got {rule!r}")
    step = c1.step if step is None else float(step)
    l1, l2 = c1.length, c2.length
    if rule == "arc":
        l1 = l2 = max(l1, l2)
    m = max(int(np.ceil(max(l1, l2) / step)), 1) + 1
    f = np.linspace(0.0, 1.0, m)
    p, w1 = _at_lengths(c1, f * l1)
    q, w2 = _at_lengths(c2, f * l2)
    return p, q, w1, w2
