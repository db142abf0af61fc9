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

Over a 1D family the curve is edited per pair of neighbouring members (each pair's
:class:`Studio` keeps its key frames, and "Save as run" saves them with the pair), and a
member between two others can be held out (``held_out=1`` at its slider position): the
in-between of its neighbours at its value, with the member as the reference, its
difference image and image L1, as the family study scores it. Over a 2D family curve
editing and a reference are not in this version: refused with a message.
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
from clfluid.studio.session import (DEFAULT_SIZE, DENSITIES_KEPT, EDITABLE, METHOD_LABELS, SIZE_MAX, SIZE_MIN, WHATS,
                                    Refused, RenderedViews, Studio, View, _Kept)
from clfluid.studio.sources import with_overrides

#: what a 2D family's images show: the in-between and the members around the point
MEMBER_WHATS = tuple(f"member{i}" for i in range(4))
#: a 2D family's methods: its in-betweens are the members' tube (inputs.members)
PLANE_METHODS = ("tube", "crossfade")
#: member sets (cells of the grid, with their MemberInbetween) kept
SETS_KEPT = 4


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

    axes, whats, holds_out = 1, WHATS, True

    def __init__(self, family: Family, rt, *, overrides=(), reference=None):
        if len(family.keys) != 1:
            raise UsageError(f"--family: a 1D family here; {family.name} varies {', '.join(family.keys)} "
                             "(clfluid.studio.family.PlaneStudio serves a 2D one)")
        if reference is not None:
            raise UsageError("--reference: not with --family (a family's reference is a member held out: the "
                             "page's reference toggle)")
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
        self._edited = None              # the pair studio edited last (undo and reset go there)
        first = self.pair(0)
        self.n_frames, self.shape, self.h = first.n_frames, first.shape, first.h
        self.default_method = first.default_method
        self.reference = None

    # ------------------------------------------------------------ where t is
    def pair(self, i: int, j: int | None = None, held_out: int | None = None) -> Studio:
        """The studio of members ``i`` and ``j`` (default ``i + 1``); with ``held_out``,
        that member (between them) is its reference."""
        j = i + 1 if j is None else j
        with self._lock:
            if (i, j) not in self._pairs:
                data = {"name": f"{self.family.name}_{self.member_names[i]}_{self.member_names[j]}",
                        "inputs": {"first": str(self.dirs[i].resolve()), "second": str(self.dirs[j].resolve())},
                        "t": {"kind": "constant", "value": 0.5}, "speed": {"mode": "none"}}
                cfg, src = with_overrides(data, self.overrides, f"--family {self.family.name}")
                studio = Studio(cfg, self.rt, src=src, reference=None if held_out is None else self.dirs[held_out])
                if (i, j) != (0, 1) and studio.n_frames != self.n_frames:
                    raise FamilyError(f"family {self.family.name}: {self.member_names[i]} and "
                                      f"{self.member_names[j]} give {studio.n_frames} frames, the first pair "
                                      f"{self.n_frames}")
                self._pairs[i, j] = studio
            return self._pairs[i, j]

    def value(self, t: float) -> float:
        """The parameter value at slider position ``t`` (0: the first member, 1: the last)."""
        return self.values[0] + t * (self.values[-1] - self.values[0])

    def position(self, i: int) -> float:
        """The slider position of member ``i``."""
        return (self.values[i] - self.values[0]) / (self.values[-1] - self.values[0])

    def held_out(self) -> list:
        """The members that can be held out (every one but the ends): ``[(index, slider
        position), ...]``."""
        return [(i, self.position(i)) for i in range(1, len(self.values) - 1)]

    def locate(self, t: float):
        """``(pair index, studio, t within the pair, parameter value)`` of slider position ``t``."""
        p = self.value(t)
        (lo, w_lo), *rest = self.family.bracket(p)
        i = self.dirs.index(lo)
        if not rest:                       # on a member: the pair it starts (or, the last, ends)
            return (i, self.pair(i), 0.0, p) if i + 1 < len(self.dirs) else (i - 1, self.pair(i - 1), 1.0, p)
        return i, self.pair(i), float(rest[0][1]), p

    def _held_out_at(self, t: float) -> int:
        for i, pos in self.held_out():
            if abs(t - pos) <= 1e-6:
                return i
        where = ", ".join(f"{pos:.6g} ({self.member_names[i]})" for i, pos in self.held_out()) or "none: the family " \
            "has no member between two others"
        raise Refused("t", f"expected the position of a member to hold out with held_out=1: {where}; got {t:g}")

    def _inner(self, view: View):
        """The pair studio of ``view`` and the view it takes: with ``held_out``, member
        ``i`` at ``t`` held out, the in-between of its neighbours at its value with it as
        the reference; else the two members around ``t``."""
        if view.held_out:
            i = self._held_out_at(view.t)
            v = self.values
            inner = (v[i] - v[i - 1]) / (v[i + 1] - v[i - 1])
            return self.pair(i - 1, i + 1, held_out=i), dataclasses.replace(view, t=inner, held_out=False)
        i, studio, w, _ = self.locate(view.t)
        return studio, dataclasses.replace(view, t=w)

    def _needs_held_out(self, view: View, what: str):
        if not view.held_out and what in ("reference", "difference"):
            raise Refused("held_out", "a family's reference is one of its members held out: ask with held_out=1 at "
                                      "that member's position")

    # ------------------------------------------------------------ what the app asks
    def image(self, view: View, what: str = "between"):
        self._needs_held_out(view, what)
        studio, inner = self._inner(view)
        return studio.image(inner, what)

    def curves(self, view: View) -> dict:
        studio, inner = self._inner(view)
        out = studio.curves(inner)
        if inner.method in EDITABLE:           # that pair's edits: the page shows them as it moves along
            out["edits"] = studio.edit_state(inner.method)
        return out

    def compare(self, view: View) -> dict:
        self._needs_held_out(view, "reference")
        studio, inner = self._inner(view)
        return {**studio.compare(inner), "t": view.t, "held_out": self.member_names[self._held_out_at(view.t)]}

    def frame(self, k: int, t: float, method: str):
        studio, inner = self._inner(View(k, t, method))
        return studio.frame(k, inner.t, method)

    def export_settings(self, t: float, method: str) -> tuple:
        """``(config, t)`` that "Save as run" saves for slider position ``t``: the pair
        around it at its own ratio, with that pair's curve edits."""
        studio, inner = self._inner(View(0, t, method))
        return studio.config(method), inner.t

    # ------------------------------------------------------------ curve edits, per pair
    def edit(self, view: View, station: int, to, *, live=False) -> dict:
        """A curve edit of the pair at ``view`` (:meth:`Studio.edit`): each pair of
        neighbouring members has its own key frames."""
        studio, inner = self._inner(view)
        got = studio.edit(inner, station, to, live=live)
        self._edited = studio
        return got

    def undo(self, method: str) -> dict:
        """Take back the last edit of the pair edited last."""
        return (self._edited or self.pair(0)).undo(method)

    def reset(self, method: str) -> dict:
        """Back to the tracked curves of the pair edited last."""
        return (self._edited or self.pair(0)).reset(method)

    def edit_state(self, method: str) -> dict:
        return (self._edited or self.pair(0)).edit_state(method)

    def describe(self) -> dict:
        """The first pair's description, with the family: its key, its members' values
        and names (the page labels the slider with the parameter), and the members that
        can be held out as the reference."""
        info = self.pair(0).describe()
        held = [{"t": pos, "name": self.member_names[i], "value": self.values[i]} for i, pos in self.held_out()]
        info.update(name=self.family.name, t=0.5,
                    reference={"name": "a member held out", "frames": self.n_frames, "held_out": held} if held else None,
                    inputs=[{"name": f"{self.member_names[0]} ..", "frames": info["inputs"][0]["frames"]},
                            {"name": f".. {self.member_names[-1]}", "frames": info["inputs"][1]["frames"]}],
                    family={"key": self.key, "values": self.values, "members": self.member_names,
                            "labels": [format_value(v) for v in self.values]})
        return info

    @property
    def input_dirs(self):
        return tuple(str(d) for d in self.dirs)


class PlaneStudio(RenderedViews):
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

    axes, whats, holds_out = 2, ("between",) + MEMBER_WHATS, False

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
        if s is None:
            raise Refused("s", "missing (required: the position along the second key)")
        if self._method(method) != "tube":
            raise Refused("method", "expected tube: a 2D family's run is the tube deformation of its members")
        return self.config(self.members_at(t, s)), None

    # ------------------------------------------------------------ not over a 2D family (yet)
    def compare(self, view: View) -> dict:
        raise Refused("what", "expected between or member0 .. member3: a family studio has no reference")

    def edit(self, view: View, station: int, to, *, live=False) -> dict:
        raise Refused("method", "curve editing is for two inputs or a 1D family; over a 2D family it is not in "
                                "this version")

    def undo(self, method: str) -> dict:
        return self.edit_state(method)

    reset = undo

    def edit_state(self, method: str) -> dict:
        return {"method": method, "revision": 0, "edits": []}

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
