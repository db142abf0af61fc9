"""In-betweens of more than two inputs: a point inside a parameter family.

Two inputs are blended with ratio t (:func:`clfluid.deform.tube.frame_geometry`). For
``n`` inputs with weights ``w_i`` (summing to 1; bilinear on a 2D family's cell, for
example) every input's centre curve is taken at common stations, the in-between curve
and width are the weighted blends ``r = sum w_i p_i``, ``w_r = sum w_i width_i``, and
every input is deformed to that one curve by its own tube map. The maps come in pairs
(:class:`~clfluid.deform.tube.TubeDeform` maps two inputs at once): pair ``(a, b)``
with total weight ``w_a + w_b`` blends its two inputs with ``t = w_b / (w_a + w_b)``
towards the common curve, and the pairs' results are summed with their totals. The
tube's blend weights are ``(1 - t) |det J_a|`` and ``t |det J_b|`` per column, not
normalised, so the sum is ``sum w_i |det J_i| D_i(phi_i)`` however the inputs are
paired, and with two inputs this is exactly the two-input in-between.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from clfluid.deform.curves import Curve, _at_lengths
from clfluid.deform.tube import TubeFrame, _length, geometry_towards


def correspond_all(cs: list[Curve], *, rule: str = "fraction"):
    """Every curve at common stations: ``(points (n, m, D), widths (n, m))``.

    ``fraction``: station ``k`` at the same fraction of each curve's own length (as
    :func:`clfluid.deform.curves.correspond` for two); ``arc``: at the same arc length
    from the source, shorter curves continued straight. Stations are the first curve's
    step apart on the longest."""
    if rule not in ("fraction", "arc"):
        raise ValueError(f"rule: expected 'fraction' or 'arc', got {rule!r}")
    if len(cs) < 2:
        raise ValueError(f"curves: expected at least 2, got {len(cs)}")
    lengths = np.array([c.length for c in cs])
    longest = float(lengths.max())
    m = max(int(np.ceil(longest / cs[0].step)), 1) + 1
    f = np.linspace(0.0, 1.0, m)
    pts, wid = [], []
    for c, length in zip(cs, lengths):
        p, w = _at_lengths(c, f * (longest if rule == "arc" else length))
        pts.append(p)
        wid.append(w)
    return np.stack(pts), np.stack(wid)


def pairs(weights) -> list[tuple[int, int, float, float]]:
    """The inputs in pairs ``(a, b, total weight, t of b)``: (0, 1), (2, 3), ...; an odd
    last input is paired with itself (t 0). Pairs of total weight 0 are left out."""
    w = np.asarray(weights, np.float64)
    out = []
    for a in range(0, len(w), 2):
        b = a + 1 if a + 1 < len(w) else a
        total = float(w[a] + (w[b] if b != a else 0.0))
        if total <= 0.0:
            continue
        out.append((a, b, total, float(w[b] / total) if b != a else 0.0))
    return out


@dataclass
class MemberGeometry:
    """One output frame's geometry for ``n`` inputs: the in-between curve ``r`` and width
    ``width``, every input's curve ``points[i]`` at the common stations, and per pair
    ``(a, b, total, t, TubeFrame)`` as :meth:`~clfluid.deform.tube.TubeDeform.frame`
    takes it."""

    r: np.ndarray
    width: np.ndarray
    points: np.ndarray
    pairs: list


def member_geometry(cs: list[Curve], weights, *, rule="fraction", width=True, falloff=(3.0, 6.0),
                    stretch=0.0) -> MemberGeometry:
    """The geometry of one frame of an in-between of ``len(cs)`` inputs with ``weights``
    (summing to 1): see the module docstring. ``stretch`` as in
    :func:`~clfluid.deform.tube.frame_geometry`: the blended curve scaled about its
    first station part of the way to the blend of the curves' lengths."""
    w = np.asarray(weights, np.float64)
    if w.shape != (len(cs),):
        raise ValueError(f"weights: expected {len(cs)} values, got shape {w.shape}")
    if np.any(w < 0) or abs(w.sum() - 1.0) > 1e-6:
        raise ValueError(f"weights: expected non-negative values summing to 1, got {w.tolist()}")
    pts, wid = correspond_all(cs, rule=rule)
    r = np.tensordot(w, pts, axes=1)
    if stretch > 0:
        lr = _length(r)
        if lr > 0:
            target = float(sum(wi * _length(p) for wi, p in zip(w, pts)))
            r = r[0] + (r - r[0]) * (1.0 + float(stretch) * (target / lr - 1.0))
    wr = w @ wid
    out = []
    for a, b, total, t in pairs(w):
        geo: TubeFrame = geometry_towards(r, wr, pts[a], pts[b], wid[a], wid[b], width=width, falloff=falloff)
        out.append((a, b, total, t, geo))
    return MemberGeometry(r, wr, pts, out)
