"""Speed matching of two frame sequences (paper section 6.2, METHOD.md 4).

Each simulation records a mean speed ``v`` at a probe near the fluid's centre (the
``probe`` section of ``run.json``). Blending two flows that move at different speeds
shows the mismatch, so the sequences are played back at fractional frame indices:

* ``mode="paper"``: D2 at its own speed, D1 at ``p1 = v2 / v1`` times its speed —
  output frame ``k`` reads D1 at ``k * p1`` and D2 at ``k``;
* ``mode="interpolated"``: both at the in-between speed ``v_t = (1 - t) v1 + t v2``
  (``t`` constant or one value per output frame) — D1 advances ``v_t / v1`` frames per
  output frame and D2 ``v_t / v2``, accumulated from 0. At ``t = 0`` this is D1 at its
  own speed, at ``t = 1`` D2 at its own speed.

A fractional index is played back as the linear interpolation of its two neighbouring
frames (:func:`sample`). Host-side only, no kernels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from clfluid.cl.checks import check_fraction, check_scalar

MODES = ("paper", "interpolated")
#: an index within this many frames beyond the last frame counts as the last frame
#: (``k * p1`` may land 1 ulp past it when it is mathematically equal)
INDEX_TOLERANCE = 1e-9


@dataclass(frozen=True)
class Playback:
    """A playback schedule: which (fractional) source frame each output frame shows.

    Attributes
    ----------
    index1, index2 : numpy.ndarray, (n_out,) float64, frames
        Source frame index in D1 and D2 of each output frame; ``0 <= index <= last``.
    n_out : int
        Number of output frames.
    rate1, rate2 : numpy.ndarray, (n_out,) float64
        Source frames advanced per output frame from output frame ``k`` to ``k + 1``
        (``rate1 = v2 / v1`` and ``rate2 = 1`` in paper mode).
    t : numpy.ndarray, (n_out,) float64, or None
        The ``t`` of each output frame (interpolated mode); ``None`` in paper mode.
    limited_by : str
        What ended the schedule: ``"D1"`` or ``"D2"`` (the next frame would read past
        its last frame), ``"n_out"`` (the requested length) or ``"t"`` (the end of a
        per-frame ``t``).
    mode : str
    """

    index1: np.ndarray
    index2: np.ndarray
    n_out: int
    rate1: np.ndarray
    rate2: np.ndarray
    t: np.ndarray | None
    limited_by: str
    mode: str


def _check_count(name, value, *, allow_none=False):
    if allow_none and value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name}: expected an int, got {value!r}")
    if value < 1:
        raise ValueError(f"{name}: expected >= 1, got {value}")
    return int(value)


def _check_speed(name, value):
    v = check_scalar(name, value)
    if v <= 0:
        raise ValueError(f"{name}: expected a speed > 0, got {value!r}")
    return v


def _check_t_schedule(t):
    """``t`` as a float (constant) or a 1D float64 array in [0, 1]."""
    if t is None:
        raise ValueError("t: expected a number or an array of t per output frame for "
                         "mode='interpolated', got None")
    if np.ndim(t) == 0:
        return check_fraction("t", t)
    a = np.asarray(t)
    if a.ndim != 1 or a.size < 1:
        raise ValueError(f"t: expected a number or a 1D array with at least 1 value, got shape {a.shape}")
    if not np.issubdtype(a.dtype, np.number) or np.iscomplexobj(a) or a.dtype == np.bool_:
        raise TypeError(f"t: expected real numbers, got dtype {a.dtype}")
    a = a.astype(np.float64)
    if not np.all(np.isfinite(a)) or a.min() < 0.0 or a.max() > 1.0:
        raise ValueError(f"t: expected finite values in [0, 1], got min {a.min()!r}, max {a.max()!r}")
    return a


def _fits(index, n_frames):
    return index <= (n_frames - 1) + INDEX_TOLERANCE


def playback_indices(n_frames_1, n_frames_2, v1, v2, *, mode="paper", t=None, n_out=None):
    """Fractional source-frame indices that match the playback speeds of two sequences.

    Parameters
    ----------
    n_frames_1, n_frames_2 : int >= 1
        Number of frames of D1 and D2 (frames ``0 .. n - 1``).
    v1, v2 : float > 0
        Mean speeds recorded for D1 and D2 (any one unit, e.g. m/s; only the ratio and
        the in-between speed matter).
    mode : {"paper", "interpolated"}
        ``"paper"``: D1 at ``v2 / v1`` times its speed, D2 unchanged (section 6.2).
        ``"interpolated"``: both at ``v_t = (1 - t) v1 + t v2``.
    t : float in [0, 1] or array_like (m,), only for ``mode="interpolated"``
        The blend parameter, constant or of each output frame (then at most ``m``
        output frames). The step from output frame ``k`` to ``k + 1`` uses ``t[k]``.
    n_out : int >= 1, optional
        At most this many output frames; by default as many as both sequences supply.

    Returns
    -------
    Playback
        ``index1``/``index2`` start at 0 and the schedule is maximal: it ends just
        before the first output frame that would read past either sequence's last
        frame (or at ``n_out`` / the end of ``t``); ``limited_by`` says which.
        Indices within ``INDEX_TOLERANCE`` of the last frame are set to it.
    """
    n1 = _check_count("n_frames_1", n_frames_1)
    n2 = _check_count("n_frames_2", n_frames_2)
    v1 = _check_speed("v1", v1)
    v2 = _check_speed("v2", v2)
    cap = _check_count("n_out", n_out, allow_none=True)
    if mode not in MODES:
        raise ValueError(f"mode: expected one of {list(MODES)}, got {mode!r}")

    if mode == "paper":
        if t is not None:
            raise ValueError("t: only used with mode='interpolated' (paper mode plays D2 at "
                             f"its own speed), got {t!r}")
        p1 = v2 / v1
        # the last k with k * p1 <= n1 - 1, then corrected for the rounding of the division
        k1 = math.floor((n1 - 1) / p1) + 1
        while k1 > 1 and not _fits((k1 - 1) * p1, n1):
            k1 -= 1
        while _fits(k1 * p1, n1):
            k1 += 1
        length, limited_by = min((k1, "D1"), (n2, "D2"), key=lambda c: c[0])
        if cap is not None and cap < length:
            length, limited_by = cap, "n_out"
        k = np.arange(length, dtype=np.float64)
        index1 = np.minimum(k * p1, n1 - 1)
        index2 = k
        rate1 = np.full(length, p1)
        rate2 = np.ones(length)
        t_out = None
    else:
        ts = _check_t_schedule(t)
        if isinstance(ts, float):
            rate1_c = ((1.0 - ts) * v1 + ts * v2) / v1
            rate2_c = ((1.0 - ts) * v1 + ts * v2) / v2
            # an upper bound on the length (v_t lies between v1 and v2, so one rate is
            # >= 1 and the bound <= max(n1, n2) + 2); the exact end is found below
            bound = min(math.ceil((n1 - 1) / rate1_c), math.ceil((n2 - 1) / rate2_c)) + 2
            length = bound if cap is None else min(cap, bound)
            ts = np.full(length, ts)
            end_reason = "n_out"
        else:
            end_reason = "t"
            if cap is not None and cap < ts.size:
                ts, end_reason = ts[:cap], "n_out"
        vt = (1.0 - ts) * v1 + ts * v2
        r1, r2 = vt / v1, vt / v2
        # index[k] = sum of the rates of the output frames before k, from 0
        i1 = np.concatenate([[0.0], np.cumsum(r1[:-1])])
        i2 = np.concatenate([[0.0], np.cumsum(r2[:-1])])
        over1 = np.flatnonzero(~_fits(i1, n1))
        over2 = np.flatnonzero(~_fits(i2, n2))
        length, limited_by = ts.size, end_reason
        if over1.size and over1[0] < length:
            length, limited_by = int(over1[0]), "D1"
        if over2.size and over2[0] < length:
            length, limited_by = int(over2[0]), "D2"
        index1 = np.minimum(i1[:length], n1 - 1)
        index2 = np.minimum(i2[:length], n2 - 1)
        rate1, rate2, t_out = r1[:length], r2[:length], ts[:length]

    return Playback(index1=index1, index2=index2, n_out=int(length), rate1=rate1,
                    rate2=rate2, t=t_out, limited_by=limited_by, mode=mode)


def sample(frames_getter, index, *, n_frames=None):
    """The frame at a fractional index: linear interpolation of its two neighbours.

    Parameters
    ----------
    frames_getter : callable ``i -> frame`` or a sequence of frames
        Frame ``i`` as a NumPy or pyopencl array (all frames the same shape and dtype).
    index : float >= 0, frames
    n_frames : int, optional
        Number of frames, to clamp at the last one; taken from ``len(frames_getter)``
        for a sequence. Without it, ``floor(index) + 1`` must exist whenever ``index``
        is not an integer.

    Returns
    -------
    numpy.ndarray or pyopencl.array.Array
        At an integer index, the frame itself as returned by ``frames_getter`` (no
        arithmetic); otherwise ``(1 - f) F[i] + f F[i + 1]`` with ``i = floor(index)``,
        ``f = index - i``, computed in the frames' dtype (a new array). An index past
        the last frame gives the last frame.
    """
    x = check_scalar("index", index, min_value=0.0)
    if callable(frames_getter):
        get = frames_getter
        if n_frames is None and hasattr(frames_getter, "__len__"):
            n_frames = len(frames_getter)
    elif hasattr(frames_getter, "__getitem__") and hasattr(frames_getter, "__len__"):
        get = frames_getter.__getitem__
        if n_frames is None:
            n_frames = len(frames_getter)
    else:
        raise TypeError("frames_getter: expected a callable i -> frame or a sequence of "
                        f"frames, got {type(frames_getter).__name__}")
    if n_frames is not None:
        n_frames = _check_count("n_frames", n_frames)
        x = min(x, float(n_frames - 1))
    i = math.floor(x)
    f = x - i
    if f == 0.0:
        return get(i)
    a, b = get(i), get(i + 1)
    if a.shape != b.shape or a.dtype != b.dtype:
        raise ValueError(f"frames_getter: frames {i} and {i + 1} differ in shape/dtype "
                         f"({a.shape} {a.dtype} vs {b.shape} {b.dtype})")
    if isinstance(a, np.ndarray):
        w = a.dtype.type if np.issubdtype(a.dtype, np.floating) else np.float64
        return w(1.0 - f) * a + w(f) * b
    # pyopencl arrays: one elementwise pass, the factors cast to the array's dtype
    return a.mul_add(1.0 - f, b, f)
