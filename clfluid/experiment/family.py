"""Families: one simulate stage over a list (1D) or a grid (2D) of parameter values.

In an experiment file a simulate stage with ``family`` stands for one stage per value
(or per pair of values, every combination of two keys)::

    wind:
      kind: simulate
      config: simulations/wind_quick.yaml
      set: {wind.strength: {kind: constant, value: 0.0}}
      family:
        over: {wind.strength.value: [0, 0.15, 0.3, 0.45, 0.6]}
        labels: {wind.strength.value: s}

expands into the simulate stages ``wind_s0``, ``wind_s0.15``, ... ``wind_s0.6`` (two keys:
``wind_s0.3_v2``): each is the stage entry with the member's values added to its
``set``, so it is hashed, skipped and resumed exactly as the same stage written out by
hand. Other stages name a member by its name, or the whole family by the family's name
(a list of every member, in order); ``--set FAMILY.KEY=VALUE`` and ``--stages FAMILY``
reach every member. ``OUT/experiment.json`` records each family (its keys, values and
members), and :class:`Family` reads it back to find the members that bracket a
parameter value, with their weights.
"""

from __future__ import annotations

import bisect
import dataclasses
import itertools
import math
import re
from dataclasses import dataclass
from pathlib import Path

from clfluid.config.loader import ConfigError, value_at
from clfluid.errors import ExperimentError
from clfluid.io.run_folder import EXPERIMENT_JSON, read_json

_LABEL = re.compile(r"[A-Za-z0-9_-]*")
_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z0-9_]+)*")
MAX_KEYS = 2
#: what a message about an entry that names a family adds
FAMILY_NAME_NOTE = " (a family's name stands for all its members)"


class FamilyError(ExperimentError):
    """A family cannot answer what was asked (a value outside it, a member not simulated)."""


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def format_value(v) -> str:
    """A parameter value as it appears in a member's name: ``0``, ``0.15``, ``-2``, ``1e-05``."""
    return str(v) if isinstance(v, int) else repr(float(v))


def default_label(key: str) -> str:
    """The last part of ``key`` that says what it is: ``wind.strength.value`` -> ``strength``."""
    parts = [p for p in key.split(".") if p != "value" and not p.isdigit()]
    return parts[-1] if parts else ""


@dataclass(frozen=True)
class FamilySpec:
    """A family as the experiment file gives it, expanded."""

    name: str
    keys: tuple                 # the dotted keys varied, in the file's order
    values: tuple               # per key, the values in the file's order
    labels: tuple               # per key, the label in the member names
    members: dict               # member stage name -> {key: value}, in grid order (last key fastest)

    def record(self) -> dict:
        """What ``experiment.json`` keeps of the family (read back by :class:`Family`)."""
        return {"keys": list(self.keys), "values": [list(v) for v in self.values], "labels": list(self.labels),
                "members": {n: dict(v) for n, v in self.members.items()}}


def parse_family(name: str, family, src) -> FamilySpec:
    """Check stage ``name``'s ``family`` entry and expand it into member names and values."""
    where = f"stages.{name}.family"
    if not isinstance(family, dict):
        raise ConfigError(src, where, f"expected a mapping {{over: {{KEY: [values]}}}}, got {type(family).__name__}")
    unknown = sorted(set(family) - {"over", "labels"})
    if unknown:
        raise ConfigError(src, f"{where}.{unknown[0]}", "unknown key (allowed here: labels, over)")
    over = family.get("over")
    if not isinstance(over, dict) or not over:
        raise ConfigError(src, f"{where}.over", f"expected a mapping of 1 or {MAX_KEYS} dotted keys to lists of "
                                                f"values, got {over!r}")
    if len(over) > MAX_KEYS:
        raise ConfigError(src, f"{where}.over", f"a family varies 1 or {MAX_KEYS} keys (a list or a grid), "
                                                f"got {len(over)}: {list(over)}")
    labels = family.get("labels") or {}
    if not isinstance(labels, dict):
        raise ConfigError(src, f"{where}.labels", f"expected a mapping of KEY -> short label, got {labels!r}")
    for key in labels:
        if key not in over:
            raise ConfigError(src, f"{where}.labels.{key}", f"is not a key of over ({', '.join(map(str, over))})")
    keys, values, labs = [], [], []
    for key, vals in over.items():
        kwhere = f"{where}.over.{key}"
        if not isinstance(key, str) or not _KEY.fullmatch(key):
            raise ConfigError(src, kwhere, "expected a dotted key of the stage's config, e.g. wind.strength.value")
        if not isinstance(vals, list) or not vals:
            raise ConfigError(src, kwhere, f"expected a non-empty list of numbers, got {vals!r}")
        bad = [v for v in vals if not _number(v)]
        if bad:
            raise ConfigError(src, kwhere, f"expected finite numbers, got {bad[0]!r}")
        dup = [v for i, v in enumerate(vals) if float(v) in map(float, vals[:i])]
        if dup:
            raise ConfigError(src, kwhere, f"lists the value {dup[0]} twice (each member must differ)")
        label = labels.get(key, default_label(key))
        if not isinstance(label, str) or not _LABEL.fullmatch(label):
            raise ConfigError(src, f"{where}.labels.{key}", f"expected letters, digits, '_' or '-', got {label!r}")
        keys.append(key)
        values.append(tuple(vals))
        labs.append(label)
    if len(set(labs)) < len(labs):
        raise ConfigError(src, f"{where}.labels", f"two keys share the label {labs[0]!r}: the member names would "
                                                  "not say which value is which")
    members = {}
    for combo in itertools.product(*values):
        member = name + "_" + "_".join(f"{lab}{format_value(v)}" for lab, v in zip(labs, combo))
        members[member] = dict(zip(keys, combo))
    return FamilySpec(name=name, keys=tuple(keys), values=tuple(values), labels=tuple(labs), members=members)


def expand_families(stages: dict, raw_stages: dict, src):
    """Replace every family stage by its members and references to a family by its member list.

    Returns ``(stages, raw_entries, families)``: the stage entries (``StageConfig``) by
    name, their raw mappings (for ``STAGE.stage.KEY`` overrides) and the
    :class:`FamilySpec` of each family by name. An entry whose inputs named a family is
    checked again here as the schema checks it; the plan checks it again for its kind.
    """
    families = {name: parse_family(name, spec.family, src) for name, spec in stages.items()
                if spec.family is not None}
    if not families:
        return stages, dict(raw_stages), {}
    out, raw_out = {}, {}
    for name, spec in stages.items():
        fam = families.get(name)
        if fam is None:
            out[name], raw_out[name] = spec, raw_stages[name]
            continue
        for member, vals in fam.members.items():
            if member in stages or member in out:
                raise ConfigError(src, f"stages.{name}.family", f"expands into the stage {member!r}, which "
                                                                 "already exists: rename one of them")
            entry = {k: v for k, v in raw_stages[name].items() if k != "family"}
            entry["set"] = {**(spec.set or {}), **vals}
            raw_out[member] = entry
            out[member] = dataclasses.replace(spec, family=None, set=entry["set"])
    for name, spec in list(out.items()):        # a family's name in inputs: all its members
        if not spec.inputs or not any(ref in families for _, ref in spec.input_names()):
            continue
        inputs = {}
        for role, ref in spec.inputs.items():
            names = []
            for n in (ref if isinstance(ref, list) else [ref]):
                names += list(families[n].members) if n in families else [n]
            inputs[role] = names[0] if len(names) == 1 and not isinstance(ref, list) else names
        new = dataclasses.replace(spec, inputs=inputs)
        try:
            new.validate()
        except ValueError as exc:
            key, msg = exc.args[0]
            raise ConfigError(src, f"stages.{name}.{key}", msg + FAMILY_NAME_NOTE) from None
        out[name] = new
    return out, raw_out, families


def check_family_keys(src, fam: FamilySpec, base: dict) -> None:
    """Each varied key exists in the stage's resolved config (``base``, with defaults, only
    the keys its kinds read: :func:`clfluid.config.loader.read_dict`) and holds a number."""
    for key in fam.keys:
        try:
            node = value_at(base, key)
        except KeyError:
            raise ConfigError(src, f"stages.{fam.name}.family.over.{key}",
                              f"unknown key, or one its kind does not read: the stage's config has no {key} "
                              "(set it in the stage's set or config first, e.g. a constant wind strength for "
                              "wind.strength.value)") from None
        if not _number(node):
            raise ConfigError(src, f"stages.{fam.name}.family.over.{key}",
                              f"is {node!r} in the stage's config; a family varies numbers")


class Family:
    """A family of simulations as an experiment run recorded it (``OUT/experiment.json``).

    Parameters
    ----------
    out : path
        The experiment's output folder.
    name : str, optional
        Which family; may be left out when the experiment has exactly one.
    """

    def __init__(self, out, name: str | None = None):
        self.out = Path(out)
        path = self.out / EXPERIMENT_JSON
        if not path.is_file():
            raise FamilyError(f"{self.out}: no {EXPERIMENT_JSON}; expected the output folder of `clfluid run`")
        rec = read_json(path)
        families = rec.get("families") or {}
        if name is None:
            if len(families) != 1:
                raise FamilyError(f"{path}: {'no family' if not families else 'several families'} "
                                  f"({', '.join(families) or 'none'}); name one")
            name = next(iter(families))
        if name not in families:
            raise FamilyError(f"{path}: no family {name!r} (families: {', '.join(families) or 'none'})")
        fam = families[name]
        self.name = name
        self.keys = tuple(fam["keys"])
        self.values = tuple(tuple(sorted(v)) for v in fam["values"])
        self.members = {m: dict(v) for m, v in fam["members"].items()}
        self._by_values = {tuple(v[k] for k in self.keys): m for m, v in self.members.items()}
        self._folders = {m: self.out / rec["stages"][m]["folder"] for m in self.members}
        self._runs = rec.get("runs") or {}
        self._hashes = {m: rec["stages"][m]["hash"] for m in self.members}

    @classmethod
    def load(cls, out, name: str | None = None) -> "Family":
        """The family ``name`` of the experiment output folder ``out``."""
        return cls(out, name)

    def member_dir(self, member: str) -> Path:
        return self._folders[member]

    def _axis(self, k: int, x) -> list[tuple[int, float]]:
        """Indices into ``values[k]`` and their linear weights for coordinate ``x``."""
        vals = self.values[k]
        if not _number(x):
            raise FamilyError(f"family {self.name}: {self.keys[k]}: expected a finite number, got {x!r}")
        if not vals[0] <= x <= vals[-1]:
            raise FamilyError(f"family {self.name}: {self.keys[k]} = {x} is outside the family's values "
                              f"{vals[0]} .. {vals[-1]}")
        i = bisect.bisect_left(vals, x)
        if vals[i] == x:
            return [(i, 1.0)]
        t = (x - vals[i - 1]) / (vals[i] - vals[i - 1])
        return [(i - 1, 1.0 - t), (i, t)]

    def bracket(self, point) -> list[tuple[Path, float]]:
        """The members around ``point`` and their weights: ``[(member_dir, weight), ...]``.

        ``point`` is a number for a 1D family, a pair (in the order of :attr:`keys`) for
        a 2D one. Weights are linear in 1D (two members, one on a member's value) and
        bilinear on the 2D grid (up to four); they are positive and sum to 1. A member
        needed but not simulated to completion is a :class:`FamilyError`.
        """
        coords = [point] if len(self.keys) == 1 and not isinstance(point, (list, tuple)) else list(point)
        if len(coords) != len(self.keys):
            raise FamilyError(f"family {self.name}: expected a point of {len(self.keys)} values "
                              f"({', '.join(self.keys)}), got {point!r}")
        out = []
        for combo in itertools.product(*(self._axis(k, x) for k, x in enumerate(coords))):
            weight = math.prod(w for _, w in combo)
            member = self._by_values[tuple(self.values[k][i] for k, (i, _) in enumerate(combo))]
            run = self._runs.get(member, {})
            if run.get("status") != "complete" or run.get("hash") != self._hashes[member]:
                raise FamilyError(f"family {self.name}: member {member} is not simulated yet (status "
                                  f"{run.get('status', 'never run')}); run `clfluid run EXPERIMENT --stages {member}`")
            out.append((self._folders[member], weight))
        return out

    def blend_at(self, point) -> list[tuple[Path, float]]:
        """:meth:`bracket`, as an interpolation's ``inputs.members`` takes it: on a member
        (one entry) that member twice, the second with weight 0 (members come two or more)."""
        members = self.bracket(point)
        return members + [(members[0][0], 0.0)] if len(members) == 1 else members


__all__ = ["Family", "FamilyError", "FamilySpec", "check_family_keys", "expand_families", "format_value",
           "parse_family"]
