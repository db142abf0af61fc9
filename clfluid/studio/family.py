"""The studio over a 1D family of simulations (``clfluid studio --family OUT[:NAME]``).

The page's t slider runs over the whole family, from its first member's value to its
last: a slider position is a parameter value ``p``, which lies between two neighbouring
members (or on one); the in-between shown is theirs, at ``t`` the fraction of the way from
the lower to the upper (:meth:`clfluid.experiment.family.Family.bracket`'s linear weight).
Each neighbouring pair has its own :class:`~clfluid.studio.session.Studio`, made on
first use, so moving along the family reads and tracks each pair once. The inputs shown
are that pair's members. "Save as run" saves that pair's config at that ``t`` (two
inputs: what ``clfluid interpolate`` of the saved YAML reproduces byte for byte).

A 2D family (four members around a point) and curve editing over a family are not in
this version: refused with a message.
"""

from __future__ import annotations

import dataclasses
import threading

from clfluid.errors import UsageError
from clfluid.experiment.family import Family, FamilyError, format_value
from clfluid.studio.session import Refused, Studio, View
from clfluid.studio.sources import with_overrides


class FamilyStudio:
    """A :class:`Studio` per pair of neighbouring members of a 1D family (see the module doc).

    Parameters
    ----------
    family : clfluid.experiment.family.Family
    rt : clfluid.cl.runtime.Runtime
    overrides : list of str
        ``--set`` overrides of the interpolation config every pair gets (the defaults:
        clfluid's tube deformation, the same simulated time).
    """

    def __init__(self, family: Family, rt, *, overrides=(), reference=None):
        if len(family.keys) != 1:
            raise UsageError(f"--family: a family over one key; {family.name} varies {', '.join(family.keys)} "
                             "(a 2D family's in-between is clfluid interpolate --family OUT --at X,Y)")
        if reference is not None:
            raise UsageError("--reference: not with --family (the reference depends on where t is)")
        self.family, self.rt, self.overrides = family, rt, list(overrides)
        self.key = family.keys[0]
        by_value = {v[self.key]: m for m, v in family.members.items()}
        self.values = list(family.values[0])
        if len(self.values) < 2:
            raise UsageError(f"--family: {family.name} has {len(self.values)} member; expected two or more")
        self.member_names = [by_value[v] for v in self.values]
        self.dirs = [family.member_dir(m) for m in self.member_names]
        self._pairs: dict = {}
        self._lock = threading.Lock()
        first = self.pair(0)
        self.n_frames, self.shape, self.h = first.n_frames, first.shape, first.h
        self.default_method = first.default_method
        self.reference = None

    # ------------------------------------------------------------ where t is
    def pair(self, i: int) -> Studio:
        """The studio of members ``i`` and ``i + 1``."""
        with self._lock:
            if i not in self._pairs:
                data = {"name": f"{self.family.name}_{self.member_names[i]}_{self.member_names[i + 1]}",
                        "inputs": {"first": str(self.dirs[i].resolve()), "second": str(self.dirs[i + 1].resolve())},
                        "t": {"kind": "constant", "value": 0.5}, "speed": {"mode": "none"}}
                cfg, src = with_overrides(data, self.overrides, f"--family {self.family.name}")
                studio = Studio(cfg, self.rt, src=src)
                if i and studio.n_frames != self.n_frames:
                    raise FamilyError(f"family {self.family.name}: {self.member_names[i]} and "
                                      f"{self.member_names[i + 1]} give {studio.n_frames} frames, the first pair "
                                      f"{self.n_frames}")
                self._pairs[i] = studio
            return self._pairs[i]

    def value(self, t: float) -> float:
        """The parameter value at slider position ``t`` (0: the first member, 1: the last)."""
        return self.values[0] + t * (self.values[-1] - self.values[0])

    def locate(self, t: float):
        """``(pair index, studio, t within the pair, parameter value)`` of slider position ``t``."""
        p = self.value(t)
        (lo, w_lo), *rest = self.family.bracket(p)
        i = self.dirs.index(lo)
        if not rest:                       # on a member: the pair it starts (or, the last, ends)
            return (i, self.pair(i), 0.0, p) if i + 1 < len(self.dirs) else (i - 1, self.pair(i - 1), 1.0, p)
        return i, self.pair(i), float(rest[0][1]), p

    def _inner(self, view: View):
        i, studio, w, _ = self.locate(view.t)
        return studio, dataclasses.replace(view, t=w)

    # ------------------------------------------------------------ what the app asks
    def image(self, view: View, what: str = "between"):
        studio, inner = self._inner(view)
        return studio.image(inner, what)

    def curves(self, view: View) -> dict:
        studio, inner = self._inner(view)
        return studio.curves(inner)

    def frame(self, k: int, t: float, method: str):
        studio, inner = self._inner(View(k, t, method))
        return studio.frame(k, inner.t, method)

    def export_settings(self, t: float, method: str) -> tuple:
        """``(config, t)`` that "Save as run" saves for slider position ``t``."""
        studio, inner = self._inner(View(0, t, method))
        return studio.config(method), inner.t

    def compare(self, view: View) -> dict:
        raise Refused("what", "expected between, first or second: a family studio has no reference")

    def edit(self, view: View, station: int, to, *, live=False) -> dict:
        raise Refused("method", "curve editing is for two inputs; over a family it is not in this version")

    def undo(self, method: str) -> dict:
        return self.edit_state(method)

    reset = undo

    def edit_state(self, method: str) -> dict:
        return {"method": method, "revision": 0, "edits": []}

    def describe(self) -> dict:
        """The first pair's description, with the family: its key, its members' values
        and names (the page labels the slider with the parameter)."""
        info = self.pair(0).describe()
        info.update(name=self.family.name, t=0.5, editable=[], edits={}, reference=None,
                    inputs=[{"name": f"{self.member_names[0]} ..", "frames": info["inputs"][0]["frames"]},
                            {"name": f".. {self.member_names[-1]}", "frames": info["inputs"][1]["frames"]}],
                    family={"key": self.key, "values": self.values, "members": self.member_names,
                            "labels": [format_value(v) for v in self.values]})
        return info

    @property
    def input_dirs(self):
        return tuple(str(d) for d in self.dirs)


def family_studio(spec: str, rt, *, overrides=(), reference=None) -> FamilyStudio:
    """``--family OUT[:NAME]``: the studio of that family."""
    out, _, name = spec.partition(":")
    return FamilyStudio(Family(out, name or None), rt, overrides=overrides, reference=reference)


__all__ = ["FamilyStudio", "family_studio"]
