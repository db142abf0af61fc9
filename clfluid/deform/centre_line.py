"""Centre lines of a plume in the view plane (x, y), in cell units.

A centre line is a polyline ``(m, 2)`` of ``(x, y)`` points (cell ``i``'s centre at
``x = i + 0.5``). For the MLS deformation it is resampled into ``n`` control points
equally spaced in arc length, so two lines correspond point by point by arc-length
fraction (METHOD.md section 4).

:func:`extract` finds the line from the data: the density is integrated along the
depth (view) axis, and for every height row with smoke the density-weighted x
position is taken, then smoothed along the height. This is preferred over a skeleton
(scikit-image ``skeletonize``) because a soft, wide plume skeletonises into branches
and spurs, while the weighted row centroid is one value per row, continuous in the
data and cheap; its limit is a plume that folds back over itself in height (two
branches on one row), which the paper's cases (rising plumes bent by wind, trailing
locomotive smoke) do not do. For smoke that trails mostly horizontally, the axes can
be swapped (``axis="x"``: per column, the weighted y position).
"""

from __future__ import annotations

import numpy as np

from clfluid.errors import ClfluidError


class CentreLineError(ClfluidError, ValueError):
    """A centre line is unusable (too few points, zero length, outside the grid...)."""


def as_polyline(points, name="centre line") -> np.ndarray:
    """Validate ``points`` as a polyline ``(m, 2)`` of finite floats, m >= 2, length > 0."""
    try:
        arr = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError):
        raise CentreLineError(f"{name}: expected a list of (x, y) points, got {points!r}") from None
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise CentreLineError(f"{name}: expected shape (m, 2) of (x, y) points, got shape {arr.shape}")
    if arr.shape[0] < 2:
        raise CentreLineError(f"{name}: expected at least 2 points, got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        raise CentreLineError(f"{name}: points must be finite numbers")
    if arc_length(arr)[-1] <= 0.0:
        raise CentreLineError(f"{name}: has zero length (all points coincide)")
    return arr


def arc_length(points) -> np.ndarray:
    """Cumulative arc length at each vertex (starts at 0)."""
    seg = np.hypot(*np.diff(np.asarray(points, dtype=np.float64), axis=0).T)
    return np.concatenate([[0.0], np.cumsum(seg)])


def resample(points, n: int, name="centre line") -> np.ndarray:
    """``n`` points equally spaced in arc length along the polyline, ends included.

    Returns
    -------
    ndarray, shape (n, 2), float64, cell units
    """
    if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 2:
        raise CentreLineError(f"{name}: number of control points n: expected an integer >= 2, got {n!r}")
    pts = as_polyline(points, name)
    s = arc_length(pts)
    target = np.linspace(0.0, s[-1], int(n))
    return np.stack([np.interp(target, s, pts[:, 0]), np.interp(target, s, pts[:, 1])], axis=1)


def check_inside(points, nx: int, ny: int, name="centre line") -> None:
    """Raise unless every point lies in the view plane ``[0, nx] x [0, ny]``."""
    pts = np.asarray(points, dtype=np.float64)
    bad = (pts[:, 0] < 0) | (pts[:, 0] > nx) | (pts[:, 1] < 0) | (pts[:, 1] > ny)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise CentreLineError(
            f"{name}: point {i} = ({pts[i, 0]:.3g}, {pts[i, 1]:.3g}) leaves the view plane "
            f"[0, {nx}] x [0, {ny}] (cell units)")


class KeyframedLine:
    """A centre line that drifts: polylines at key frames, linearly interpolated.

    Each key is resampled to ``n`` arc-length points first, so keys may have different
    vertex counts; before the first key and after the last the nearest key holds.
    """

    def __init__(self, keys, name="centre line"):
        if not keys:
            raise CentreLineError(f"{name}: expected at least one key frame")
        frames = [float(f) for f, _ in keys]
        if any(b <= a for a, b in zip(frames, frames[1:])):
            raise CentreLineError(f"{name}: key frames must increase strictly, got {frames}")
        self.name = name
        self.frames = np.array(frames)
        self.lines = [as_polyline(line, f"{name} (key frame {f:g})") for f, line in keys]

    def at(self, frame: float, n: int) -> np.ndarray:
        """Control points ``(n, 2)`` at (fractional) ``frame``."""
        pts = [resample(line, n, self.name) for line in self.lines]
        if len(pts) == 1 or frame <= self.frames[0]:
            return pts[0]
        if frame >= self.frames[-1]:
            return pts[-1]
        k = int(np.searchsorted(self.frames, frame, side="right")) - 1
        s = (frame - self.frames[k]) / (self.frames[k + 1] - self.frames[k])
        return (1.0 - s) * pts[k] + s * pts[k + 1]


def _smooth(values, sigma):
    """Gaussian smoothing along a 1D profile. The ends are padded by point reflection
    (``2 v[0] - v[k]``), so a straight line stays exactly straight up to its ends."""
    if sigma <= 0 or values.size < 3:
        return values
    radius = min(int(np.ceil(3 * sigma)), values.size - 1)
    x = np.arange(-radius, radius + 1)
    kernel = np.exp(-0.5 * (x / sigma) ** 2)
    kernel /= kernel.sum()
    head = 2 * values[0] - values[radius:0:-1]
    tail = 2 * values[-1] - values[-2:-radius - 2:-1]
    return np.convolve(np.concatenate([head, values, tail]), kernel, mode="valid")


def extract(density, *, threshold=0.02, smooth=2.0, axis="y") -> np.ndarray:
    """The centre line of a density volume, from its depth-integrated image.

    Parameters
    ----------
    density : ndarray, shape (nz, ny, nx)
        Smoke density (a host array; one frame or a time average).
    threshold : float
        A row takes part when its integrated density exceeds ``threshold`` times the
        densest row's; the longest contiguous run of such rows is used.
    smooth : float
        Gaussian smoothing of the centroid along the line, in rows (0: none).
    axis : {"y", "x"}
        ``"y"``: one point per height row (rising plumes); ``"x"``: one per column.

    Returns
    -------
    ndarray, shape (m, 2), float64
        ``(x, y)`` in cell units, ordered along increasing ``axis``.
    """
    d = np.asarray(density, dtype=np.float64)
    if d.ndim != 3:
        raise CentreLineError(f"density: expected a 3D array (nz, ny, nx), got shape {d.shape}")
    if axis not in ("x", "y"):
        raise CentreLineError(f"axis: expected 'x' or 'y', got {axis!r}")
    image = np.clip(d, 0.0, None).sum(axis=0)          # (ny, nx): integrated along the view axis
    if axis == "x":
        image = image.T                                  # rows are now columns
    mass = image.sum(axis=1)
    coord = np.arange(image.shape[1]) + 0.5
    with np.errstate(invalid="ignore", divide="ignore"):
        centroid = np.where(mass > 0, (image * coord).sum(axis=1) / np.where(mass > 0, mass, 1.0), 0.0)
    return line_from_profile(mass, centroid, threshold=threshold, smooth=smooth, axis=axis)


def line_from_profile(mass, centroid, *, threshold=0.02, smooth=2.0, axis="y") -> np.ndarray:
    """The centre line from per-row smoke ``mass`` and density-weighted ``centroid``
    (rows along ``axis``): the longest run of rows above ``threshold`` of the densest,
    smoothed. :func:`extract` computes the profile on the host; the interpolation
    runner computes it on the device (``kernels/centroids.cl``)."""
    mass = np.asarray(mass, dtype=np.float64)
    centroid = np.asarray(centroid, dtype=np.float64)
    if not mass.size or not mass.max() > 0.0:
        raise CentreLineError("density: the field holds no smoke, so it has no centre line")
    rows = mass > threshold * mass.max()
    edges = np.diff(np.concatenate([[0], rows.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    k = int(np.argmax(stops - starts))
    j0, j1 = int(starts[k]), int(stops[k])
    if j1 - j0 < 2:
        raise CentreLineError(f"density: smoke spans only {j1 - j0} row(s) above the threshold {threshold}")
    line = np.stack([_smooth(centroid[j0:j1], smooth), np.arange(j0, j1) + 0.5], axis=1)
    return line[:, ::-1].copy() if axis == "x" else line
