"""Which frames of a run a command takes (``--frames`` of ``clfluid render`` and
``clfluid export``, the ``frames`` of render stages): parsing and checking the selection
against the frames a run folder holds."""

from __future__ import annotations

from clfluid.errors import ClfluidError


class FrameSelectionError(ClfluidError, ValueError):
    """A frame selection that does not parse or picks frames the run does not have."""


def parse_frames(text):
    """``"a:b:step"`` (any part may be empty, like a Python slice), ``"a,b,c"`` or ``"n"``
    -> a slice or a list of frame indices."""
    text = str(text).strip()
    try:
        if ":" in text:
            parts = text.split(":")
            if len(parts) > 3:
                raise ValueError
            vals = [int(p) if p.strip() else None for p in parts]
            s = slice(*vals)
            if s.step == 0:
                raise ValueError
            return s
        return [int(p) for p in text.split(",")]
    except ValueError:
        raise FrameSelectionError(f"--frames: expected a:b:step (a slice of the frames, e.g. 0:90:10) or a list "
                          f"of frame indices (e.g. 0,45,89), got {text!r}") from None


def select_frames(available, frames):
    """The frame indices to take (render, export): ``frames`` None (all), a slice over the available
    frames in order, or a list of frame indices (each must exist)."""
    idx = list(available)
    if frames is None:
        chosen = idx
    elif isinstance(frames, slice):
        # a slice reaching past the run would be cut short in silence: refuse it instead
        beyond = [v for v in (frames.start, frames.stop) if v is not None and v > len(idx)]
        if beyond:
            text = ":".join("" if v is None else str(v) for v in (frames.start, frames.stop, frames.step))
            step = "" if frames.step is None else frames.step
            raise FrameSelectionError(f"frames: the slice {text} reaches past the run's {len(idx)} frames (positions "
                              f"0..{len(idx) - 1}) and would take only {len(idx[frames])} of them; use a stop "
                              f"<= {len(idx)} (e.g. {frames.start or 0}:{len(idx)}:{step}) or leave it empty")
        chosen = idx[frames]
    else:
        try:
            chosen = [int(f) for f in frames]
        except (TypeError, ValueError):
            raise FrameSelectionError(f"frames: expected None, a slice or a list of frame indices, got {frames!r}") from None
        missing = [f for f in chosen if f not in set(idx)]
        if missing:
            raise FrameSelectionError(f"frames: {missing[:5]} not in the run folder (it has frames "
                              f"{idx[0]}..{idx[-1]}, {len(idx)} in all)")
    if not chosen:
        raise FrameSelectionError(f"frames: the selection {frames!r} picks none of the {len(idx)} frames")
    return chosen
