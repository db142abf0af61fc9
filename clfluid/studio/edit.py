"""Editing the in-between curve: a dragged point becomes hand-given key frames, the
interpolation config's own form (``centre_lines.first`` / ``second`` as ``[{frame,
line}, ...]``).

The tube's in-between curve is the blend, station by station at the same fractions of
their lengths, of the two inputs' curves; so a point of it moved by ``delta`` is both
inputs' curves moved by ``delta`` around that fraction of their lengths. An edit is
``(k, fraction, delta)``: output frame ``k``, the fraction of the in-between curve's
length where it was grabbed, the move in view-plane cells. The config of a list of edits
gives every frame of both inputs a key frame: its tracked curve (as the unedited
in-between uses it, :meth:`~clfluid.deform.inbetween.Inbetween.input_curve`) moved by each
edit, weighted by a Gaussian in arc-length fraction (:data:`ALONG`) and in frames from the
input frame that output frame ``k`` blends (:data:`FRAMES_AROUND`, so a drag carries into
the frames beside it and playback stays smooth). Frames no edit reaches keep their
tracked curve; no edits is the source's config itself (tracked, as before).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from clfluid.config.interpolation import interpolation_config_from_dict
from clfluid.config.loader import read_dict

#: the Gaussian of an edit along the curves, standard deviation in fractions of the length
ALONG = 0.12
#: ... and over the input frames, standard deviation in frames (cut at 3 of them)
FRAMES_AROUND = 2.0
#: how far inside the grid's edges an edited point is kept, cells
MARGIN = 0.5


@dataclasses.dataclass(frozen=True)
class CurveEdit:
    """Output frame ``k``'s in-between curve moved by ``delta`` (dx, dy) cells at
    ``fraction`` (0: the source, 1: the tip) of its length."""

    k: int
    fraction: float
    delta: tuple

    def to_dict(self) -> dict:
        return {"k": self.k, "fraction": round(self.fraction, 6), "delta": [round(v, 6) for v in self.delta]}


def arc_fractions(points) -> np.ndarray:
    """Each point's arc length from the first, as a fraction of the polyline's length."""
    p = np.asarray(points, np.float64)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    return s / s[-1] if s[-1] > 0 else np.zeros(len(p))


def moved_line(points, edits, index, indices, shape) -> np.ndarray:
    """``points`` (an input's curve at its frame ``index``) moved by ``edits``;
    ``indices[k]`` is the input frame output frame ``k`` blends; kept ``MARGIN`` inside
    the view plane of grid ``shape`` (nz, ny, nx)."""
    p = np.array(points, np.float64)
    f = arc_fractions(p)
    for e in edits:
        dt = (index - float(indices[e.k])) / FRAMES_AROUND
        if abs(dt) > 3.0:
            continue
        w = np.exp(-0.5 * dt * dt) * np.exp(-0.5 * ((f - e.fraction) / ALONG) ** 2)
        p += w[:, None] * np.asarray(e.delta, np.float64)[None, :]
    _, ny, nx = shape
    p[:, 0] = np.clip(p[:, 0], MARGIN, nx - MARGIN)
    p[:, 1] = np.clip(p[:, 1], MARGIN, ny - MARGIN)
    return p


def edited_config(tracked, edits, src="<studio>"):
    """The interpolation config of ``tracked`` (an :class:`~clfluid.deform.inbetween.Inbetween`
    of the tube, its curves tracked) with ``edits`` (a list of :class:`CurveEdit`) as
    key frames of both inputs; ``tracked.cfg`` itself without edits."""
    if not edits:
        return tracked.cfg
    data = read_dict(tracked.cfg)
    for j, name in enumerate(("first", "second")):
        keys = []
        for i in range(len(tracked.seqs[j])):
            points = np.asarray(tracked.input_curve(j, i).points, np.float64)
            if len(points) < 2:          # no smoke tracked yet: a short stub up from the source
                points = np.vstack([points[:1], points[:1] + [0.0, 1.0]])
            line = moved_line(points, edits, i, tracked.indices[j], tracked.shape)
            keys.append({"frame": i, "line": np.round(line, 4).tolist()})
        data["centre_lines"][name] = keys
    return interpolation_config_from_dict(data, src=src)


__all__ = ["ALONG", "FRAMES_AROUND", "CurveEdit", "arc_fractions", "edited_config", "moved_line"]
