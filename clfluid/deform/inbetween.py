"""One in-between frame at a time: the interpolation of ``clfluid interpolate`` for a
notebook (and, later, the studio), without a run folder.

``Inbetween(config).frame(k, t)`` deforms and blends the inputs' frames of output frame
``k`` at ratio ``t``, with the config's centre lines and deformation, by the code the
batch run uses (its input sequences, :mod:`~clfluid.deform.schedules`, line sources and
:mod:`~clfluid.deform.deformers`), so a frame equals the batch run's frame ``k`` at that
``t`` bit for bit.
What a frame needs is kept: the last :data:`FIELDS_KEPT` input frames of each input on
the device, and every input frame's depth-integrated image and centre curve. Moving ``t`` at a fixed ``k`` reads no
file and tracks no curve again; only the maps, the warp and the blend run.

Two inputs (``inputs.first``, ``inputs.second``): :class:`Inbetween`. A point of a
family (``inputs.members``, two or more inputs with weights):
:class:`MemberInbetween`, whose :meth:`~MemberInbetween.frame` takes the weights, so
that moving the point among the same members reads and tracks nothing again either.
``speed.mode: interpolated`` (whose playback schedule depends on ``t``) and a guide
are refused with a message naming the key.
"""

from __future__ import annotations

import dataclasses
from collections import OrderedDict

import numpy as np
import pyopencl.array as cla

from clfluid.cl.checks import check_fraction
from clfluid.config.interpolation import WEIGHT_SUM_TOLERANCE, InterpolationConfig
from clfluid.config.loader import ConfigError
from clfluid.deform.centroids import FrameKernels
from clfluid.deform.line_sources import LineSource, line_source
from clfluid.deform.deformers import FoldRecord, MemberTubeFrames, MLSFrames, TubeFrames
from clfluid.deform.frame_loop import blend_analyses
from clfluid.deform.schedules import member_indices, schedule
from clfluid.deform.sequences import InputSequence, member_sequences

#: input frames kept on the device per input (least recently used out): a scrub back and
#: forth over a few frames reads nothing again; images and curves are kept for all
FIELDS_KEPT = 6


@dataclasses.dataclass(frozen=True)
class InbetweenFrame:
    """One in-between frame: ``density`` (nz, ny, nx) float32 on the host; ``t``; the
    input frame indices it was made from (fractional: blended); ``curves``: the first
    input's, the second's and the in-between's centre curve in view-plane cells (x, y)
    as (n, 2) arrays (the tube) or their control points (MLS). Of a family point
    (:class:`MemberInbetween`): ``t`` None, ``weights`` the members', and ``curves``
    every member's, then the in-between's."""

    k: int
    t: float | None
    source_index: tuple
    density: np.ndarray
    curves: tuple
    weights: tuple | None = None


class _CachedCurves(LineSource):
    """A line source that tracks each input frame once (``clfluid interpolate`` tracks
    per output frame; here ``t`` changes while the frame stays)."""

    def __init__(self, inner):
        super().__init__(inner.desc)
        self.inner, self.needs = inner, inner.needs
        self._curves, self._lines = {}, {}

    def curve(self, index, data):
        key = float(index)
        if key not in self._curves:
            self._curves[key] = self.inner.curve(index, data)
        return self._curves[key]

    def line(self, index, data):
        key = float(index)
        if key not in self._lines:
            self._lines[key] = self.inner.line(index, data)
        return self._lines[key]


class _InputFrames:
    """What both kinds of in-between keep of their inputs: the last input frames on the
    device, every frame's analysis (its image or profile) and curve, and the device
    buffers the deformers write into. A subclass sets ``seqs``, ``indices``, ``n_out``
    and the line ``sources``, then calls :meth:`_setup`."""

    def _refuse(self, config, src):
        if config.speed.mode == "interpolated":
            raise ConfigError(src, "speed.mode", "an Inbetween plays the inputs at a schedule that does not "
                                                 "depend on t: speed.mode none or paper, got interpolated")
        if config.inputs.guide is not None:
            raise ConfigError(src, "inputs.guide", "a guide is a simulation of one t, and an Inbetween moves t: "
                                                   "a guided run is made by clfluid interpolate")

    def _setup(self):
        self.shape = self.seqs[0].shape
        self.t_all = np.zeros(self.n_out)       # the deformers read t_all[k]; frame() sets it
        self.fk = FrameKernels(self.rt)
        _, ny, nx = self.shape
        self.axis = self.cfg.centre_lines.auto.axis
        self.n_lines = ny if self.axis == "y" else nx
        self.result = cla.empty(self.q, self.shape, np.float32)
        self.image = cla.empty(self.q, (ny, nx), np.float32)
        self._fields = OrderedDict()             # (input, frame) -> device field, most recent last
        self._data: dict = {}                    # (input, frame) -> its image or profile (host)
        self.reads = 0                           # input frames read from disk so far

    def __len__(self):
        return self.n_out

    def _field(self, j, i):
        key = (j, i)
        if key in self._fields:
            self._fields.move_to_end(key)
        else:
            self._fields[key] = cla.to_device(self.q, self.seqs[j].read(i))
            self.reads += 1
            if sum(1 for jj, _ in self._fields if jj == j) > FIELDS_KEPT:
                del self._fields[next(kk for kk in self._fields if kk[0] == j)]
        return self._fields[key]

    def _analysis_of(self, j, i):
        """Input ``j``'s frame ``i`` as its line source needs it, as the frame loop
        computes it (:meth:`clfluid.deform.frame_loop.FrameLoop._analyse`)."""
        key = (j, i)
        if key not in self._data:
            field, needs = self._field(j, i), self.sources[j].needs
            if needs == "profile":
                mass, cen = (cla.empty(self.q, (self.n_lines,), np.float32) for _ in range(2))
                self.fk.depth_integral(field, out=self.image)
                self.fk.line_centroids(self.image, self.axis, out=(mass, cen))
                self._data[key] = (mass.get(), cen.get())
            elif needs == "image":
                self._data[key] = (self.fk.depth_integral(field, out=self.image).get(),)
            else:
                self._data[key] = None
        return self._data[key]

    def _check_k(self, k):
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k < self.n_out:
            raise ValueError(f"k: expected an output frame 0 .. {self.n_out - 1}, got {k!r}")
        return int(k)

    def _field_at(self, j, k):
        """Input ``j`` at output frame ``k`` on the device (a fractional frame blended as
        the frame loop blends it)."""
        i0, w = self.seqs[j].split(self.indices[j][k])
        if w:
            return self.fk.frame_lerp(self._field(j, i0), self._field(j, i0 + 1), w)
        return self._field(j, i0)

    def _inputs_at(self, k):
        """The inputs at output frame ``k`` on the device and their analyses."""
        fields, data = [], []
        for j in range(len(self.seqs)):
            i0, w = self.seqs[j].split(self.indices[j][k])
            parts = [self._analysis_of(j, i) for i in ([i0, i0 + 1] if w else [i0])]
            fields.append(self._field_at(j, k))
            needs = self.sources[j].needs
            data.append(None if needs is None else blend_analyses(needs, parts, w))
        return fields, data

    def inputs(self, k) -> tuple:
        """The inputs' densities that output frame ``k`` blends, (nz, ny, nx) float32
        on the host (fractional frames blended): what a cross-fade mixes and what the
        studio shows beside the in-between."""
        k = self._check_k(k)
        return tuple(self._field_at(j, k).get() for j in range(len(self.seqs)))


class Inbetween(_InputFrames):
    """In-between frames of ``config``'s two inputs, one at a time (see the module doc).

    Parameters
    ----------
    config : InterpolationConfig
        As for ``clfluid interpolate`` (:func:`clfluid.config.interpolation.load_interpolation_config`);
        its ``t`` is replaced by the ``t`` given to :meth:`frame`, its output section unused.
    rt : clfluid.cl.runtime.Runtime
    src : str
        What messages name as the config (its file).
    """

    def __init__(self, config: InterpolationConfig, rt, *, src="<config>"):
        if config.inputs.members is not None:
            raise ConfigError(src, "inputs.members", "an Inbetween takes two inputs (inputs.first, inputs.second); "
                                                     "a family point is a MemberInbetween")
        self._refuse(config, src)
        self.cfg, self.rt, self.q = config, rt, rt.queue
        s1 = InputSequence(config.inputs.first, "first", src)
        s2 = InputSequence(config.inputs.second, "second", src)
        if s1.shape != s2.shape:
            raise ConfigError(src, "inputs", f"the two inputs' grids differ: {s1.dir} has (nz, ny, nx) = "
                                             f"{s1.shape}, {s2.dir} has {s2.shape}")
        v1 = config.speed.v1 if config.speed.v1 is not None else s1.mean_speed()
        v2 = config.speed.v2 if config.speed.v2 is not None else s2.mean_speed()
        _, index1, index2 = schedule(config, len(s1), len(s2), v1, v2,
                                     intervals=(s1.frame_interval(), s2.frame_interval()))
        if index1 is None or not len(index1):
            raise ConfigError(src, "frames", f"no output frame: the inputs have {len(s1)} and {len(s2)} frames")
        self.seqs = (s1, s2)
        self.indices = (np.asarray(index1, np.float64), np.asarray(index2, np.float64))
        self.n_out = len(index1)
        self._setup()
        self.sources = [line_source(config.centre_lines.first, s1, config, "first", src),
                        line_source(config.centre_lines.second, s2, config, "second", src)]
        if config.deformation.method == "tube":
            self.deformer = TubeFrames(self)     # (puts per-frame tracking on the device)
        else:
            self.deformer = MLSFrames(self)
            self.deformer.static = None          # its handles depend on t: made per frame
        self.sources = [_CachedCurves(s) for s in self.sources]

    def input_curve(self, j, i):
        """Input ``j``'s (0: first, 1: second) centre curve at its frame ``i``, as the
        in-betweens use it (the tube's :class:`~clfluid.deform.curves.Curve`; tracked once
        and kept): what the studio bakes into hand-given key frames."""
        if not isinstance(self.deformer, TubeFrames):
            raise ValueError("input_curve: the tube deformation's curves; this config's deformation.method is "
                             f"{self.cfg.deformation.method}")
        if j not in (0, 1) or isinstance(i, bool) or not isinstance(i, (int, np.integer)) \
                or not 0 <= i < len(self.seqs[j]):
            raise ValueError(f"input_curve: expected input 0 or 1 and one of its frames 0 .. "
                             f"{len(self.seqs[j if j in (0, 1) else 0]) - 1}, got ({j!r}, {i!r})")
        needs = self.sources[j].needs
        data = None if needs is None else blend_analyses(needs, [self._analysis_of(j, int(i))], 0.0)
        return self.sources[j].curve(float(i), data)

    def frame(self, k, t) -> InbetweenFrame:
        """Output frame ``k`` (0 .. len - 1) at ratio ``t`` in [0, 1]."""
        k = self._check_k(k)
        self.t_all[k] = check_fraction("t", t)
        fields, data = self._inputs_at(k)
        d = self.deformer
        d.deform(k, fields, (None, None), data)
        density = self.result.get()
        d.finish()
        if isinstance(d, TubeFrames):
            c1, c2, r = d.curves[-1]
            curves = (np.asarray(c1.points), np.asarray(c2.points), np.asarray(r))
            d.curves, d.stretch, d.unfold_steps = d.curves[-1:], d.stretch[-1:], d.unfold_steps[-1:]
            d.depth_curves = d.depth_curves[-1:]
        else:
            p, q = np.asarray(d.lines_p[-1]), np.asarray(d.lines_q[-1])
            curves = (p, q, (1.0 - t) * p + t * q)
            d.lines_p, d.lines_q = d.lines_p[-1:], d.lines_q[-1:]
        d.folds = FoldRecord()        # (the batch run's fold fractions: not kept here)
        return InbetweenFrame(k, float(t), (float(self.indices[0][k]), float(self.indices[1][k])), density, curves)


class MemberInbetween(_InputFrames):
    """In-between frames of a family point, ``config``'s ``inputs.members``, one at a
    time, with the weights given to :meth:`frame` (the config's by default): frame ``k``
    with the config's weights is ``clfluid interpolate``'s frame ``k`` bit for bit.

    Parameters
    ----------
    config : InterpolationConfig
        With ``inputs.members`` (the tube deformation, curves tracked per frame).
    rt : clfluid.cl.runtime.Runtime
    src : str
        What messages name as the config.
    """

    def __init__(self, config: InterpolationConfig, rt, *, src="<config>"):
        if config.inputs.members is None:
            raise ConfigError(src, "inputs.members", "a MemberInbetween takes a family point (inputs.members); "
                                                     "two inputs are an Inbetween")
        self._refuse(config, src)
        self.cfg, self.rt, self.q = config, rt, rt.queue
        members = config.inputs.members
        self.seqs, keys = member_sequences(config, src)
        self.indices = [np.asarray(i, np.float64) for i in member_indices(config, self.seqs, src)]
        self.n_out = len(self.indices[0])
        if not self.n_out:
            raise ConfigError(src, "frames", "no output frame: a member has no frame")
        self._setup()
        self.sources = [line_source("auto", seq, config, key, src) for key, seq in zip(keys, self.seqs)]
        self.weights = tuple(float(m.weight) for m in members)
        self.deformer = MemberTubeFrames(self)   # (puts per-frame tracking on the device)
        self.sources = [_CachedCurves(s) for s in self.sources]

    def check_weights(self, weights) -> tuple:
        """``weights`` as a tuple of floats, one per member in [0, 1] summing to 1."""
        n = len(self.seqs)
        try:
            w = tuple(float(x) for x in weights)
        except (TypeError, ValueError):
            w = None
        if w is None or len(w) != n or not all(0.0 <= x <= 1.0 for x in w) \
                or abs(sum(w) - 1.0) > WEIGHT_SUM_TOLERANCE:
            raise ValueError(f"weights: expected {n} numbers in [0, 1] summing to 1 (one per member), got {weights!r}")
        return w

    def frame(self, k, weights=None) -> InbetweenFrame:
        """Output frame ``k`` (0 .. len - 1) with ``weights`` (one per member; None: the
        config's)."""
        k = self._check_k(k)
        w = self.weights if weights is None else self.check_weights(weights)
        d = self.deformer
        d.use_weights(w)
        fields, data = self._inputs_at(k)
        d.deform(k, fields, (None,) * len(self.seqs), data)
        density = self.result.get()
        d.finish()
        cs, r = d.curves[-1]
        curves = tuple(np.asarray(c.points) for c in cs) + (np.asarray(r),)
        d.curves, d.stretch, d.unfold_steps = d.curves[-1:], d.stretch[-1:], d.unfold_steps[-1:]
        d.folds = FoldRecord()
        return InbetweenFrame(k, None, tuple(float(ix[k]) for ix in self.indices), density, curves, weights=w)


__all__ = ["Inbetween", "InbetweenFrame", "MemberInbetween"]
