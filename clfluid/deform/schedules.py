"""The output frames' times and source indices of an interpolation.

:func:`schedule` gives every output frame's ``t`` (:func:`t_values`) and the inputs'
(fractional) frame indices it is made from: frames of the same simulated time
(:func:`same_time_indices`), or the inputs played at a ratio of their speeds
(:mod:`clfluid.deform.speed`); :func:`member_indices` the same for the members of a
family point. :func:`frame_times` gives the simulated time each output
frame stands for (:func:`output_times`), :func:`time_alignment` what run.json records of
how the inputs were aligned. The batch run (:mod:`clfluid.deform.runner`) and the
studio's in-betweens (:mod:`clfluid.deform.inbetween`) both schedule with these.
"""

from __future__ import annotations

import numpy as np

from clfluid.config.interpolation import InterpolationConfig
from clfluid.config.loader import ConfigError
from clfluid.deform import speed as speed_mod


def t_values(cfg: InterpolationConfig, n: int) -> np.ndarray:
    t = cfg.t
    k = np.arange(n, dtype=np.float64)
    if t.kind == "constant":
        return np.full(n, t.value)
    if t.kind == "ramp":
        return np.full(n, t.start) if n == 1 else t.start + (t.end - t.start) * k / (n - 1)
    frames = np.array([f for f, _ in t.keys])
    values = np.array([v for _, v in t.keys])
    return np.interp(k, frames, values)


def same_time_indices(intervals, lengths, frames=None):
    """The inputs' (fractional) frame indices at the same simulated times, for inputs
    whose frames are ``intervals`` seconds apart (``lengths`` frames each; frame ``i``
    of input ``j`` is at ``(i + 1) * intervals[j]``): output frame ``k`` is at
    ``(k + 1) * max(intervals)``, the coarsest input's frames, so no index is below 0.
    Returns ``(indices per input, output interval)``, ``frames`` output frames (None:
    as many as every input covers); None where every interval is the same or one is
    not known: then frame ``k`` of each is frame ``k`` of the output."""
    if any(d is None for d in intervals) or max(intervals) <= min(intervals) * (1.0 + 1e-9):
        return None
    step = max(intervals)
    n = min(int(np.floor(length * d / step + 1e-9)) for length, d in zip(lengths, intervals))
    n = n if frames is None else int(frames)
    k = np.arange(n, dtype=np.float64)
    indices = []
    for d in intervals:
        idx = (k + 1.0) * step / d - 1.0
        near = np.rint(idx)
        indices.append(np.where(np.abs(idx - near) <= speed_mod.INDEX_TOLERANCE, near, idx))
    return indices, step


def _clock(times, index):
    """The time at (fractional) frame ``index`` of frames at ``times``: linear between
    two frames, and past the last one at the last frame interval."""
    index = np.asarray(index, np.float64)
    last = len(times) - 1
    inside = np.interp(np.minimum(index, last), np.arange(len(times)), times)
    step = times[-1] - times[-2] if len(times) > 1 else 0.0
    return np.where(index > last, times[-1] + (index - last) * step, inside)


def output_times(clocks, at, weights):
    """The simulated time, s, that each output frame stands for.

    ``clocks``: per input the times of its frames
    (:meth:`~clfluid.deform.sequences.InputSequence.frame_times`); ``at``: per input the (fractional) frame index of every output frame; ``weights``:
    per input and output frame its weight (``(1 - t, t)``, or the members' weights).
    Where the inputs' times agree (to 1e-9 relative) that time, otherwise their
    weighted mean; None when any input's times are not known.
    """
    if any(c is None for c in clocks):
        return None
    per = np.stack([_clock(c, x) for c, x in zip(clocks, at)])
    blend = np.sum(np.asarray(weights, np.float64) * per, axis=0)
    agree = np.all(np.isclose(per, per[0], rtol=1e-9, atol=0.0), axis=0)
    return np.where(agree, per[0], blend)


def member_indices(cfg, seqs, src="<config>") -> list:
    """The (fractional) frame index of every member (``inputs.members``) at each output
    frame: frames of the same simulated time (:func:`same_time_indices`), or frame ``k``
    of each where every member saves at the same interval; ``cfg.frames`` of them (None:
    as many as every member covers)."""
    aligned = same_time_indices([seq.frame_interval() for seq in seqs], [len(seq) for seq in seqs])
    available = min(len(seq) for seq in seqs) if aligned is None else len(aligned[0][0])
    n = available if cfg.frames is None else cfg.frames
    if n > available:
        raise ConfigError(src, "frames", f"{n} output frames: the inputs cover {available} frames "
                                         "(the shortest input, at the coarsest input's frame interval)")
    k = np.arange(n, dtype=np.float64)
    return [k] * len(seqs) if aligned is None else [idx[:n] for idx in aligned[0]]


def frame_times(cfg, seqs, t_all, indices, weights=None):
    """``(time of every output frame, where it came from)`` for run.json and the frames.

    With ``speed.mode: none`` (and for members) output frame ``k`` is made from input
    frames of the same simulated time, which is its time. The speed modes play the
    inputs at other rates: output frame ``k`` then stands for the inputs' frame ``k``
    (the output advances one input frame interval per frame). Where an input's record
    gives no frame times (an interpolation written before clfluid recorded them), the
    frame index, as the frames are then paired."""
    n = len(t_all)
    at = indices if cfg.speed.mode == "none" else [np.arange(n, dtype=np.float64)] * len(seqs)
    if weights is None:
        weights = np.stack([1.0 - np.asarray(t_all, np.float64), np.asarray(t_all, np.float64)])
    else:
        weights = np.broadcast_to(np.asarray(weights, np.float64)[:, None], (len(seqs), n))
    times = output_times([seq.frame_times() for seq in seqs], at, weights)
    if times is None:
        return np.arange(n, dtype=np.float64), "frame index (an input's run.json gives no frame times)"
    return times, "the inputs' simulated time"


def schedule(cfg, n1, n2, v1, v2, intervals=(None, None)):
    """(t, index1, index2) per output frame."""
    mode = cfg.speed.mode
    if mode == "none":
        aligned = same_time_indices(intervals, (n1, n2), cfg.frames)
        if aligned is not None:
            (i1, i2), _ = aligned
            return t_values(cfg, len(i1)), i1, i2
        n = min(n1, n2) if cfg.frames is None else cfg.frames
        k = np.arange(n, dtype=np.float64)
        return t_values(cfg, n), k, k
    if mode == "paper":
        sched = speed_mod.playback_indices(n1, n2, v1, v2, mode="paper")
        n = sched.n_out if cfg.frames is None else cfg.frames
        return t_values(cfg, n), sched.index1[:n] if n <= sched.n_out else None, sched.index2[:n] if n <= sched.n_out else None
    # interpolated: the output length depends on t, and a ramp of t on the length
    n = min(n1, n2) if cfg.frames is None else cfg.frames
    for _ in range(50):
        t = t_values(cfg, n)
        sched = speed_mod.playback_indices(n1, n2, v1, v2, mode="interpolated", t=t, n_out=n)
        if sched.n_out == n or cfg.frames is not None:
            return t, sched.index1, sched.index2
        n = sched.n_out
    return t, sched.index1, sched.index2


def time_alignment(cfg, seqs):
    """What run.json records of how ``speed.mode: none`` aligned the inputs in time."""
    intervals = [seq.frame_interval() for seq in seqs]
    if cfg.speed.mode != "none":
        return {}
    aligned = same_time_indices(intervals, [len(seq) for seq in seqs])
    return {"aligned_by": "simulated time" if aligned is not None else "frame index",
            "input_frame_interval_s": intervals,
            "frame_interval_s": aligned[1] if aligned is not None else intervals[0]}
