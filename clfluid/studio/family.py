"""The studio over a 1D family of simulations (``clfluid studio --family OUT[:NAME]``).

The page's t slider runs over the whole family, from its first member's value to its
last: a slider position is a parameter value ``p``, which lies between two neighbouring
members (or on one); the in-between shown is theirs, at ``t`` the fraction of the way from
the lower to the upper (:meth:`clfluid.experiment.family.Family.bracket`'s linear weight).
Each neighbouring pair has its own :class:`~clfluid.studio.session.Studio`, made on
first use, so moving along the family reads and tracks each pair once. The inputs shown
are that pair's members. "Save as run" saves that pair's config at that ``t`` (two
inputs: what ``clfluid interpolate`` of the saved YAML reproduces byte for byte).

Over a 2D family (:class:`PlaneStudio`) the page's point is ``(t, s)``, the positions
along the first and the second key's values; the in-between is that of the members
around the point with their bilinear weights (:meth:`Family.blend_at
<clfluid.experiment.family.Family.blend_at>`, as ``clfluid interpolate --family OUT --at
X,Y`` takes them), made by a :class:`~clfluid.deform.inbetween.MemberInbetween` per set
of members, so that moving the point inside a cell of the grid reads and tracks nothing
again. "Save as run" saves those members and weights. The inputs shown are those
members.

Curve editing and a reference over a family are not in this version: refused with a
message.
"""

from __future__ import annotations

import dataclasses
import threading
from collections import OrderedDict
from pathlib import Path

import numpy as np

from clfluid.deform.inbetween import MemberInbetween
from clfluid.errors import UsageError
from clfluid.experiment.family import Family, FamilyError, format_value
from clfluid.studio.session import (DEFAULT_SIZE, DENSITIES_KEPT, METHOD_LABELS, SIZE_MAX, SIZE_MIN, WHATS, Refused,
                                    RenderedViews, Studio, View, _Kept)
from clfluid.studio.sources import with_overrides

#: what a 2D family's images show: the in-between and the members around the point
MEMBER_WHATS = tuple(f"member{i}" for i in range(4))
#: a 2D family's methods: its in-betweens are the members' tube (inputs.members)
PLANE_METHODS = ("tube", "crossfade")
#: member sets (cells of the grid, with their MemberInbetween) kept
SETS_KEPT = 4


class _WithoutEdits:
    """What a studio over a family does not do in this version: edit the curve, or show a
    reference (both refused, naming why); ``showable`` is what its images can show."""

    showable = "between, first or second"

    def compare(self, view: View) -> dict:
        raise Refused("what", f"expected {self.showable}: a family studio has no reference")

    def edit(self, view: View, station: int, to, *, live=False) -> dict:
        raise Refused("method", "curve editing is for two inputs; over a family it is not in this version")

    def undo(self, method: str) -> dict:
        return self.edit_state(method)

    reset = undo

    def edit_state(self, method: str) -> dict:
        return {"method": method, "revision": 0, "edits": []}


class FamilyStudio(_WithoutEdits):
    """A :class:`Studio` per pair of neighbouring members of a 1D family (see the module doc).

    Parameters
    ----------
    family : clfluid.experiment.family.Family
    rt : clfluid.cl.runtime.Runtime
    overrides : list of str
        ``--set`` overrides of the interpolation config every pair gets (the defaults:
        clfluid's tube deformation, the same simulated time).
    """

    axes, whats = 1, WHATS

    def __init__(self, family: Family, rt, *, overrides=(), reference=None):
        if len(family.keys) != 1:
            raise UsageError(f"--family: a 1D family here; {family.name} varies {', '.join(family.keys)} "
                             "(clfluid.studio.family.PlaneStudio serves a 2D one)")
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


class PlaneStudio(_WithoutEdits, RenderedViews):
    """The studio over a 2D family: the members around a point ``(t, s)`` of its plane,
    with their bilinear weights (see the module doc).

    Parameters
    ----------
    family : clfluid.experiment.family.Family
        Over two keys, each with two or more values.
    rt : clfluid.cl.runtime.Runtime
    overrides : list of str
        ``--set`` overrides of the interpolation config every point gets.
    """

    axes, whats = 2, ("between",) + MEMBER_WHATS
    showable = "between or member0 .. member3"

    def __init__(self, family: Family, rt, *, overrides=(), reference=None, render=None):
        if len(family.keys) != 2:
            raise UsageError(f"--family: a 2D family here; {family.name} varies {', '.join(family.keys)}")
        if reference is not None:
            raise UsageError("--reference: not with --family (the reference depends on where the point is)")
        few = [k for k, v in zip(family.keys, family.values) if len(v) < 2]
        if few:
            raise UsageError(f"--family: {family.name} has one value of {few[0]}; a plane needs two or more of each key")
        self.family, self.rt, self.overrides = family, rt, list(overrides)
        self.keys, self.values = list(family.keys), [list(v) for v in family.values]
        self.lock = threading.RLock()
        self._sets: OrderedDict = OrderedDict()       # member dirs -> MemberInbetween, most recent last
        self._frames = _Kept(DENSITIES_KEPT)
        self._inputs = _Kept(DENSITIES_KEPT)
        first, _ = self.locate(0.0, 0.0)
        self.n_frames = len(first)
        self._init_views(rt, first.shape, first.seqs[0].voxel_size[0], render)
        self.default_method = "tube"
        self.reference = None
        self._names = {str(Path(family.member_dir(m))): m for m in family.members}

    # ------------------------------------------------------------ where the point is
    def value(self, t: float, s: float) -> tuple:
        """The parameter values at plane position ``(t, s)`` (0: each key's first value, 1: its last)."""
        return tuple(v[0] + x * (v[-1] - v[0]) for v, x in zip(self.values, (t, s)))

    def members_at(self, t: float, s: float) -> list:
        """``[(member dir, weight), ...]`` around ``(t, s)`` (:meth:`Family.blend_at`)."""
        return self.family.blend_at(list(self.value(t, s)))

    def config(self, members):
        """The interpolation config of ``members`` (``[(dir, weight), ...]``)."""
        data = {"name": f"{self.family.name}_point",
                "inputs": {"members": [{"run": str(Path(d).resolve()), "weight": float(w)} for d, w in members]},
                "speed": {"mode": "none"}}
        cfg, _ = with_overrides(data, self.overrides, f"--family {self.family.name}")
        return cfg

    def locate(self, t: float, s: float):
        """``(MemberInbetween of the members around (t, s), their weights)``; each set of
        members has its own, made on first use (the last :data:`SETS_KEPT` kept)."""
        members = self.members_at(t, s)
        key = tuple(str(Path(d)) for d, _ in members)
        with self.lock:
            if key in self._sets:
                self._sets.move_to_end(key)
            else:
                data = self.config(members)
                inb = MemberInbetween(data, self.rt, src=f"--family {self.family.name}")
                if self._sets and len(inb) != self.n_frames:
                    raise FamilyError(f"family {self.family.name}: the members {', '.join(self.name(d) for d in key)} "
                                      f"give {len(inb)} frames, the first set {self.n_frames}")
                self._sets[key] = inb
                while len(self._sets) > SETS_KEPT:
                    self._sets.popitem(last=False)
            return self._sets[key], tuple(float(w) for _, w in members)

    def name(self, member_dir) -> str:
        return self._names.get(str(Path(member_dir)), Path(member_dir).name)

    def _method(self, method: str) -> str:
        if method not in PLANE_METHODS:
            raise Refused("method", f"expected {' or '.join(PLANE_METHODS)}: a 2D family's in-betweens are the tube "
                                    f"deformation of its members (inputs.members), got {method!r}")
        return method

    # ------------------------------------------------------------ densities
    def inputs(self, k: int, t: float, s: float) -> tuple:
        """The densities of the members around ``(t, s)`` at output frame ``k``."""
        inb, _ = self.locate(t, s)
        key = (tuple(str(d) for d in inb.cfg.inputs.runs()), k)
        got = self._inputs.get(key)
        if got is None:
            with self.lock:
                got = self._inputs.put(key, inb.inputs(k))
        return got

    def frame(self, k: int, t: float, method: str, s: float):
        """``(density, curves)`` at frame ``k`` and point ``(t, s)``: curves are the
        members' centre curves, then the in-between's (None for the cross-fade, which is
        the weighted sum of the members)."""
        method = self._method(method)
        key = (k, t, s, method)
        got = self._frames.get(key)
        if got is None:
            inb, w = self.locate(t, s)
            if method == "crossfade":
                fields = self.inputs(k, t, s)
                density = sum(np.float32(wi) * f for wi, f in zip(w, fields)).astype(np.float32)
                _, curves = self.frame(k, t, "tube", s)
                got = (density, curves[:-1] + (None,))
            else:
                with self.lock:
                    f = inb.frame(k, w)
                got = (f.density, f.curves)
            self._frames.put(key, got)
        return got

    # ------------------------------------------------------------ what the app asks
    def image(self, view: View, what: str = "between"):
        self._method(view.method)
        if what == "between":
            return self._rendered((view, what), view, lambda: self.frame(view.k, view.t, view.method, view.s)[0])
        i = MEMBER_WHATS.index(what)
        inb, _ = self.locate(view.t, view.s)
        runs = inb.cfg.inputs.runs()
        if i >= len(runs):
            raise Refused("what", f"expected member0 .. member{len(runs) - 1}: the point lies among {len(runs)} members")
        shown = dataclasses.replace(view, t=0.0, s=0.0, method="")
        return self._rendered((shown, str(runs[i]), view.k), shown,
                              lambda: self.inputs(view.k, view.t, view.s)[i])

    def curves(self, view: View) -> dict:
        _, curves = self.frame(view.k, view.t, view.method, view.s)
        inb, w = self.locate(view.t, view.s)
        names = [f"member{i}" for i in range(len(curves) - 1)] + ["between"]
        out = self._curves_out(view, zip(names, curves))
        out["members"] = [{"name": self.name(d), "weight": wi} for d, wi in zip(inb.cfg.inputs.runs(), w)]
        return out

    def export_settings(self, t: float, method: str, s: float = None) -> tuple:
        """``(config, None)`` that "Save as run" saves at ``(t, s)``: the members around
        the point with their weights (a members config reads no t)."""
        if self._method(method) != "tube" or s is None:
            raise Refused("method" if s is not None else "s",
                          "expected tube: a 2D family's run is the tube deformation of its members"
                          if s is not None else "missing (required: the position along the second key)")
        return self.config(self.members_at(t, s)), None

    def describe(self) -> dict:
        """What the page needs: the frames, grid, methods and camera, and the plane: the
        two keys, their values and every member where it sits."""
        members = [{"name": m, "at": [v[k] for k in self.keys]} for m, v in self.family.members.items()]
        return {"frames": self.n_frames, "grid_zyx": list(self.shape), "voxel_size_m": self.h, "inputs": [],
                "name": self.family.name, "t": 0.5, "s": 0.5, "method": self.default_method,
                "methods": [{"id": m, "label": METHOD_LABELS[m]} for m in PLANE_METHODS], "speed_mode": "none",
                "size": {"default": DEFAULT_SIZE, "min": SIZE_MIN, "max": SIZE_MAX},
                "camera": {"yaw": self.render_cfg.camera.yaw, "elevation": self.render_cfg.camera.elevation},
                "editable": [], "edits": {}, "reference": None, "family": None,
                "plane": {"keys": self.keys, "values": self.values, "members": members,
                          "labels": [[format_value(x) for x in v] for v in self.values]}}

    @property
    def input_dirs(self):
        return tuple(str(self.family.member_dir(m)) for m in self.family.members)


def family_studio(spec: str, rt, *, overrides=(), reference=None):
    """``--family OUT[:NAME]``: the studio of that family (:class:`FamilyStudio` over one
    key, :class:`PlaneStudio` over two)."""
    out, _, name = spec.partition(":")
    family = Family(out, name or None)
    kind = PlaneStudio if len(family.keys) == 2 else FamilyStudio
    return kind(family, rt, overrides=overrides, reference=reference)


__all__ = ["FamilyStudio", "MEMBER_WHATS", "PlaneStudio", "family_studio"]
