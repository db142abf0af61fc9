"""Generic YAML -> frozen dataclass loading with validation at the boundary.

Every field of a config dataclass may carry ``metadata`` with

* ``doc``: what it is, with units (shown in error messages and the schema docs);
* ``min`` / ``max`` / ``exclusive_min``: numeric range;
* ``choices``: allowed string values;
* ``length``: exact length of a list/tuple field.

Unknown keys, wrong types and out-of-range values raise :class:`ConfigError`, whose
message names the file, the dotted key, what was expected and what was found.
"""

from __future__ import annotations

import dataclasses
import re
import types
import typing
from pathlib import Path

import yaml


_YAML11_FLOAT = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+")


class ConfigError(ValueError):
    """A config file or override is invalid. ``str(err)`` is meant for the user."""

    def __init__(self, source, key, message):
        self.source = str(source)
        self.key = key
        where = f"{self.source}: " + (f"key '{key}': " if key else "")
        super().__init__(where + message)


def _type_name(tp) -> str:
    if tp is float:
        return "a number"
    if tp is int:
        return "an integer"
    if tp is str:
        return "a string"
    if tp is bool:
        return "true/false"
    origin = typing.get_origin(tp)
    if origin in (tuple, list):
        return "a list"
    if dataclasses.is_dataclass(tp):
        return "a mapping"
    return str(tp)


def _is_optional(tp):
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) < len(typing.get_args(tp)):
            return True, (args[0] if len(args) == 1 else typing.Union[tuple(args)])
    return False, tp


def _convert(tp, value, src, key, meta):
    optional, inner = _is_optional(tp)
    if value is None:
        if optional:
            return None
        raise ConfigError(src, key, f"expected {_type_name(inner)}, got null")
    tp = inner
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(src, key, f"expected a mapping, got {type(value).__name__} {value!r}")
        return build_dataclass(tp, value, src, key)
    if origin in (typing.Union, types.UnionType):
        errors = []
        for alt in typing.get_args(tp):
            try:
                return _convert(alt, value, src, key, meta)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(src, key, f"got {value!r}, which matches none of the allowed forms")
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(src, key, f"expected a list, got {type(value).__name__} {value!r}")
        args = typing.get_args(tp)
        if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
            elem_types = [args[0]] * len(value)
        elif origin is tuple and args:
            elem_types = list(args)
            if len(elem_types) != len(value):
                raise ConfigError(src, key, f"expected a list of {len(elem_types)} values, got {len(value)}: {value!r}")
        else:
            elem_types = [args[0] if args else typing.Any] * len(value)
        if "length" in meta and len(value) != meta["length"]:
            raise ConfigError(src, key, f"expected a list of {meta['length']} values, got {len(value)}: {value!r}")
        sub_meta = {k: v for k, v in meta.items() if k in ("min", "max", "exclusive_min", "choices")}
        out = [_convert(t, v, src, f"{key}[{i}]", sub_meta) for i, (t, v) in enumerate(zip(elem_types, value))]
        return tuple(out)
    if tp is typing.Any:
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(src, key, f"expected true/false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(src, key, f"expected an integer, got {type(value).__name__} {value!r}")
    elif tp is float:
        if isinstance(value, str) and _YAML11_FLOAT.fullmatch(value.strip()):
            value = float(value)  # PyYAML (YAML 1.1) reads 1e-3 as a string; it is a number
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(src, key, f"expected a number, got {type(value).__name__} {value!r}")
        value = float(value)
        if value != value or value in (float("inf"), float("-inf")):
            raise ConfigError(src, key, f"expected a finite number, got {value!r}")
    elif tp is str:
        if not isinstance(value, str):
            raise ConfigError(src, key, f"expected a string, got {type(value).__name__} {value!r}")
    if "choices" in meta and value not in meta["choices"]:
        raise ConfigError(src, key, f"expected one of {list(meta['choices'])}, got {value!r}")
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if "min" in meta and value < meta["min"]:
            raise ConfigError(src, key, f"expected a value >= {meta['min']}, got {value!r}")
        if "exclusive_min" in meta and value <= meta["exclusive_min"]:
            raise ConfigError(src, key, f"expected a value > {meta['exclusive_min']}, got {value!r}")
        if "max" in meta and value > meta["max"]:
            raise ConfigError(src, key, f"expected a value <= {meta['max']}, got {value!r}")
    return tp(value) if tp in (int, float, str) else value


def option(default, doc, **meta):
    """A config field: its default, its ``doc`` (with units) and validation ``meta``."""
    if isinstance(default, (list, dict)):
        return dataclasses.field(default_factory=lambda: default, metadata={"doc": doc, **meta})
    return dataclasses.field(default=default, metadata={"doc": doc, **meta})


def load_config(cls, path, overrides=()):
    """Read YAML ``path``, apply ``--set`` overrides, validate into dataclass ``cls``."""
    return build_dataclass(cls, apply_overrides(read_yaml(path), overrides), src=path)


def build_dataclass(cls, data: dict, src="<config>", prefix=""):
    """Build dataclass ``cls`` from the mapping ``data``; refuse unknown keys."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for k in data:
        if k not in fields:
            key = f"{prefix}.{k}" if prefix else str(k)
            raise ConfigError(src, key, f"unknown key (allowed here: {', '.join(sorted(fields))})")
    kwargs = {}
    for name, f in fields.items():
        key = f"{prefix}.{name}" if prefix else name
        if name in data:
            kwargs[name] = _convert(hints[name], data[name], src, key, dict(f.metadata))
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(src, key, f"missing required key ({f.metadata.get('doc', _type_name(hints[name]))})")
    try:
        obj = cls(**kwargs)
    except (ValueError, TypeError) as exc:
        raise ConfigError(src, prefix, str(exc)) from None
    check = getattr(obj, "validate", None)
    if check is not None:
        try:
            check()
        except ValueError as exc:
            msg = str(exc)
            if isinstance(exc.args[0] if exc.args else None, tuple):
                sub, msg = exc.args[0]
                raise ConfigError(src, f"{prefix}.{sub}" if prefix else sub, msg) from None
            raise ConfigError(src, prefix, msg) from None
    return obj


def to_dict(obj):
    """A config dataclass as plain YAML/JSON-able data (the *resolved* config)."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    return obj


def parse_override(text: str, src="--set"):
    """``"a.b.c=value"`` -> (["a","b","c"], value parsed as YAML)."""
    if "=" not in text:
        raise ConfigError(src, None, f"expected KEY=VALUE (e.g. time.steps=20), got {text!r}")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key or any(not part for part in key.split(".")):
        raise ConfigError(src, None, f"expected KEY=VALUE with a dotted key, got {text!r}")
    try:
        value = yaml.safe_load(raw)
    except yaml.YAMLError as exc:
        raise ConfigError(src, key, f"value {raw!r} is not valid YAML: {exc}") from None
    return key.split("."), value


def apply_overrides(data: dict, overrides, src="--set") -> dict:
    """Apply ``--set`` overrides to the raw mapping (before validation)."""
    import copy

    data = copy.deepcopy(data)
    for text in overrides or ():
        path, value = parse_override(text, src)
        node = data
        for i, part in enumerate(path[:-1]):
            if isinstance(node, list):
                node = node[_list_index(node, part, path[: i + 1], src)]
                continue
            nxt = node.get(part)
            if nxt is None:
                nxt = {}
                node[part] = nxt
            if not isinstance(nxt, (dict, list)):
                raise ConfigError(src, ".".join(path[: i + 1]), f"is not a mapping, cannot set {'.'.join(path)}")
            node = nxt
        if isinstance(node, list):
            node[_list_index(node, path[-1], path, src)] = value
        else:
            node[path[-1]] = value
    return data


def _list_index(node: list, part: str, path, src) -> int:
    """``sources.0.radius``: a number after a list's key picks an existing element."""
    key = ".".join(path)
    if not part.lstrip("-").isdigit():
        raise ConfigError(src, key, f"{'.'.join(path[:-1])} is a list; expected an element index 0..{len(node) - 1}, got {part!r}")
    i = int(part)
    if not 0 <= i < len(node):
        raise ConfigError(src, key, f"index {i} is outside the list of {len(node)} element(s)")
    return i


def read_yaml(path) -> dict:
    """Read a YAML mapping, with errors naming the file."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(path, None, "file not found")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(path, None, f"not valid YAML: {exc}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(path, None, f"expected a mapping at the top level, got {type(data).__name__}")
    return data
