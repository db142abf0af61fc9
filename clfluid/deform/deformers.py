"""The deformers of an interpolation's frame loop, one per kind of deformation: the
paper's MLS maps (:class:`MLSFrames`), the tube of two inputs in the view plane or the
volume (:class:`TubeFrames`) and the tube of two or more members with weights
(:class:`MemberTubeFrames`); and the fold fraction record they share
(:class:`FoldRecord`).

Each is made from its loop (:class:`clfluid.deform.frame_loop.FrameLoop`, or the
studio's :class:`clfluid.deform.inbetween.Inbetween`, which offers the same attributes:
``cfg``, ``rt``, ``q``, ``shape``, ``sources``, ``indices``, ``t_all``, ``result`` ...)
and offers ``deform(k, fields, occupied, data)``, ``after_readback``, ``finish`` and
``record``.
"""

from __future__ import annotations

import numpy as np
import pyopencl as cl
import pyopencl.array as cla

from clfluid.deform import curves
from clfluid.deform.depth_curve import DepthCurve
from clfluid.deform.interpolate import Interpolator, frame_handles
from clfluid.deform.line_sources import TrackPerFrame, curves_at
from clfluid.deform.members import member_geometry, pairs
from clfluid.deform.track import device_tracker
from clfluid.deform.tube import MapWeights, TubeDeform, blended_curve, fold_fraction, frame_geometry
from clfluid.deform.tube_volume import VolumeTubeDeform


def _pair(occupied, a, b):
    """The row occupancy of inputs ``a`` and ``b`` for a warp, or None (column order)."""
    return None if occupied[a] is None else (occupied[a], occupied[b])


class FoldRecord:
    """The fold fraction of every output frame (:func:`clfluid.deform.tube.fold_fraction`)
    from its fold mask, resolved with the frame itself only when some column folded,
    and only before the next frame's read-back is issued, so the writer cannot have
    handed the frame's host buffer out again."""

    def __init__(self):
        self.values = []          # per output frame: [fold mask, its read-back event or None], then the fraction
        self._pending = None      # (k, host frame, its read-back event)

    def add(self, fold, event=None):
        self.values.append([fold, event])

    def add_value(self, fraction):
        """A frame whose fold fraction is known already (the volume deformation counts it)."""
        self.values.append(float(fraction))

    def read_back(self, k, host, event):
        self._pending = (k, host, event)

    def resolve(self):
        if self._pending is None:
            return
        k, host, event = self._pending
        self._pending = None
        if isinstance(self.values[k], float):
            return
        fold, ev = self.values[k]
        if ev is not None:
            ev.wait()
        if fold.any():
            event.wait()
            self.values[k] = fold_fraction(host, fold)
        else:
            self.values[k] = 0.0

    def record(self):
        folds = [float(f) for f in self.values]
        return {"fold_fraction": folds, "max_fold_fraction": max(folds) if folds else 0.0}


class MLSFrames:
    """The paper's deformation: rigid (or similarity, affine) MLS maps of the control
    points, both maps in one pass, the fused warp and blend (:class:`Interpolator`).
    When both lines are known before the loop, every frame's handles go to the device
    in one upload."""

    def __init__(self, loop):
        cfg = loop.cfg
        self.loop = loop
        self.n = cfg.centre_lines.control_points
        self.interp = Interpolator(loop.rt, loop.shape, variant=cfg.deformation.variant, alpha=cfg.deformation.alpha)
        self.lines_p, self.lines_q = [], []
        self.static = None
        self.folds = FoldRecord()
        self.weights = MapWeights(loop.rt, loop.shape)
        if all(src.needs is None for src in loop.sources):
            self.lines_p = [np.asarray(loop.sources[0].line(loop.indices[0][k], None)) for k in range(loop.n_out)]
            self.lines_q = [np.asarray(loop.sources[1].line(loop.indices[1][k], None)) for k in range(loop.n_out)]
            self.static = cla.to_device(loop.q, np.concatenate(
                [frame_handles(self.lines_p[k], self.lines_q[k], float(loop.t_all[k])) for k in range(loop.n_out)]))

    def deform(self, k, fields, occupied, data):
        loop = self.loop
        t = float(loop.t_all[k])
        if self.static is not None:
            self.folds.resolve()      # the previous frame's, now that its device work had time
            self.interp.frame_device(fields[0], fields[1], self.static, 3 * self.n * k, self.n, t, out=loop.result,
                                     occupied=_pair(occupied, 0, 1))
        else:
            p = np.asarray(loop.sources[0].line(loop.indices[0][k], data[0]))
            q = np.asarray(loop.sources[1].line(loop.indices[1][k], data[1]))
            self.folds.resolve()
            self.interp.frame(fields[0], fields[1], p, q, t, out=loop.result, occupied=_pair(occupied, 0, 1))
            self.lines_p.append(p)
            self.lines_q.append(q)
        # the MLS maps' folds (their weights are not used: the paper's blend is (1 - t), t)
        _, _, fold_d = self.weights(self.interp.map1, self.interp.map2, t, conserve_mass=False)
        fold = np.empty(fold_d.shape, np.uint8)
        self.folds.add(fold, cl.enqueue_copy(loop.q, fold, fold_d.data, is_blocking=False))

    def after_readback(self, k, host, event):
        self.folds.read_back(k, host, event)

    def finish(self):
        self.folds.resolve()

    def record(self):
        t_all = self.loop.t_all
        lines_p = [np.asarray(x).tolist() for x in self.lines_p]
        lines_q = [np.asarray(x).tolist() for x in self.lines_q]
        return {"control_points_first": lines_p, "control_points_second": lines_q,
                "intermediate": [((1 - t) * np.asarray(p) + t * np.asarray(qq)).tolist()
                                 for t, p, qq in zip(t_all, lines_p, lines_q)]}, self.folds.record()


def _track_on_device(loop):
    """Per-frame curve tracking on the device (kernels/track.cl) where it can."""
    per_frame = [src for src in loop.sources if isinstance(src, TrackPerFrame)]
    if per_frame:
        tracker = device_tracker(loop.rt)
        for src in per_frame:
            src.tracking.on_device(tracker)


class TubeFrames:
    """The tube deformation (:mod:`clfluid.deform.tube`): per output frame the two
    inputs' centre curves, matched station by station, the in-between curve and
    widths, both maps over an MLS far field, the |det J| weights and the weighted
    warp and blend; the fold fraction of every frame."""

    def __init__(self, loop):
        self.loop = loop
        self.cfg = loop.cfg
        self.td = self.volume = None
        if self.cfg.deformation.space == "volume":
            self.volume = (VolumeTubeDeform(loop.rt, loop.shape), DepthCurve(loop.rt))
        else:
            self.td = TubeDeform(loop.rt, loop.shape)
        _track_on_device(loop)
        self.curves = []          # per output frame: (curve first, curve second, in-between r)
        self.folds = FoldRecord()  # the fold masks left after unfolding
        self.unfold_steps = []    # per output frame: unfolding steps taken
        self.stretch = []         # per output frame: how far the in-between curve was stretched (0..1)
        self.depth_curves = []    # space volume, per output frame: the 3D curves (first, second, in-between)

    def deform(self, k, fields, occupied, data):
        loop, cfg = self.loop, self.cfg
        t = float(loop.t_all[k])
        c1, c2 = curves_at(loop.sources, (loop.indices[0][k], loop.indices[1][k]), data)   # one launch
        p, q, w1, w2 = curves.correspond(c1, c2, rule=cfg.centre_lines.correspondence)
        stretch = 0.0
        if cfg.centre_lines.stretch_leaving:     # as far as a curve has reached the grid's edge
            _, ny, nx = loop.shape
            reach = cfg.centre_lines.auto.half_width * max(nx, ny)
            stretch = max(curves.leaving_degree(c, nx, ny, reach) for c in (c1, c2))
        geo = frame_geometry(p, q, w1, w2, t, width=cfg.deformation.width, falloff=cfg.deformation.falloff,
                             stretch=stretch)
        self.folds.resolve()      # the previous frame's, now that its device work had time
        self.curves.append((c1, c2, geo.r))
        self.stretch.append(stretch)
        if self.volume is not None:
            self._deform_volume(fields, geo, t, stretch)
            return
        self.td.frame(fields[0], fields[1], geo, t, conserve_mass=cfg.deformation.conserve_mass, out=loop.result,
                      wait=False, occupied=_pair(occupied, 0, 1))     # the fold flags and steps come back behind the warp
        self.folds.add(self.td.fold_host, self.td.fold_event)
        self.unfold_steps.append(self.td.unfold_steps)

    def _deform_volume(self, fields, geo, t, stretch):
        """``deformation.space: volume``: the view-plane curves lifted to 3D by the smoke's
        depth along them (:class:`~clfluid.deform.depth_curve.DepthCurve`), the volume
        tube map (:class:`~clfluid.deform.tube_volume.VolumeTubeDeform`) with the view
        plane's width scales and fall-off, the |det J| weighted trilinear blend."""
        vt, dc = self.volume
        p3 = dc.lift(fields[0], geo.p)
        q3 = dc.lift(fields[1], geo.q)
        r3 = blended_curve(p3, q3, t, stretch)
        st = geo.stations.astype(np.float64)
        _, fraction = vt.frame(fields[0], fields[1], r3, p3, q3, t, scale_p=st[:, 12], scale_q=st[:, 13],
                               inner=st[:, 14], outer=st[:, 15], conserve_mass=self.cfg.deformation.conserve_mass,
                               out=self.loop.result)
        self.folds.add_value(fraction)
        self.unfold_steps.append(0)
        self.depth_curves.append((p3, q3, r3))

    def after_readback(self, k, host, event):
        self.folds.read_back(k, host, event)

    def finish(self):
        self.folds.resolve()

    def record(self):
        rec = {"curves_first": [c1.to_record() for c1, _, _ in self.curves],
               "curves_second": [c2.to_record() for _, c2, _ in self.curves],
               "intermediate": [np.round(r, 4).tolist() for _, _, r in self.curves],
               "stretch": [round(float(g), 6) for g in self.stretch]}
        if self.depth_curves:
            rec["curves_3d"] = [{"first": np.round(a, 4).tolist(), "second": np.round(b, 4).tolist(),
                                 "intermediate": np.round(c, 4).tolist()} for a, b, c in self.depth_curves]
        return rec, {**self.folds.record(), "unfold_steps": [int(s) for s in self.unfold_steps]}


class MemberTubeFrames:
    """The tube deformation of two or more inputs with weights (``inputs.members``, a
    point inside a parameter family: :mod:`clfluid.deform.members`): per output frame
    every member's tracked curve at common stations, the weighted in-between curve and
    width, the members deformed to it in pairs and the pairs' results summed with
    their total weights; the fold fraction of every frame (any pair's folds)."""

    def __init__(self, loop):
        self.loop = loop
        self.cfg = loop.cfg
        self.weights = np.array([m.weight for m in self.cfg.inputs.members], np.float64)
        self.pairs = pairs(self.weights)
        self.tds = [TubeDeform(loop.rt, loop.shape) for _ in self.pairs]
        self.part = cla.empty(loop.q, loop.shape, np.float32) if len(self.pairs) > 1 else None
        _track_on_device(loop)
        self.curves = []          # per output frame: every member's curve, then the in-between r
        self.folds = FoldRecord()
        self.unfold_steps = []
        self.stretch = []

    def use_weights(self, weights) -> None:
        """Blend with ``weights`` (one per member, summing to 1) from the next frame on:
        the studio moves a point among the same members without tracking them again."""
        self.weights = np.asarray(weights, np.float64)
        self.pairs = pairs(self.weights)
        while len(self.tds) < len(self.pairs):
            self.tds.append(TubeDeform(self.loop.rt, self.loop.shape))
        if len(self.pairs) > 1 and self.part is None:
            self.part = cla.empty(self.loop.q, self.loop.shape, np.float32)

    def deform(self, k, fields, occupied, data):
        loop, cfg = self.loop, self.cfg
        cs = curves_at(loop.sources, [loop.indices[j][k] for j in range(len(loop.seqs))], data)   # one launch
        stretch = 0.0
        if cfg.centre_lines.stretch_leaving:
            _, ny, nx = loop.shape
            reach = cfg.centre_lines.auto.half_width * max(nx, ny)
            stretch = max(curves.leaving_degree(c, nx, ny, reach) for c in cs)
        geo = member_geometry(cs, self.weights, rule=cfg.centre_lines.correspondence, width=cfg.deformation.width,
                              falloff=cfg.deformation.falloff, stretch=stretch)
        self.folds.resolve()
        self.curves.append((cs, geo.r))
        self.stretch.append(stretch)
        fold, steps = None, 0
        for n, ((a, b, total, t, g), td) in enumerate(zip(geo.pairs, self.tds)):
            target = loop.result if n == 0 else self.part
            td.frame(fields[a], fields[b], g, t, conserve_mass=cfg.deformation.conserve_mass, out=target,
                     occupied=_pair(occupied, a, b))
            if len(geo.pairs) > 1:      # sum the pairs with their total weights
                if n == 0:
                    loop.result *= np.float32(total)
                else:
                    loop.result += np.float32(total) * self.part
            fold = td.fold_host if fold is None else (fold | td.fold_host)
            steps = max(steps, td.unfold_steps)
        self.folds.add(fold)
        self.unfold_steps.append(steps)

    def after_readback(self, k, host, event):
        self.folds.read_back(k, host, event)

    def finish(self):
        self.folds.resolve()

    def record(self):
        rec = {"curves_members": [[c.to_record() for c in cs] for cs, _ in self.curves],
               "intermediate": [np.round(r, 4).tolist() for _, r in self.curves],
               "stretch": [round(float(g), 6) for g in self.stretch],
               "pairs": [{"members": [a, b], "weight": total, "t": t} for a, b, total, t in self.pairs]}
        return rec, {**self.folds.record(), "unfold_steps": self.unfold_steps}
