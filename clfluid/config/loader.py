"""Generic YAML -> frozen dataclass loading with validation at the boundary.

Every field of a config dataclass may carry ``metadata`` with

* ``doc``: what it is, with units (shown in error messages and the schema docs);
* ``min`` / ``max`` / ``exclusive_min``: numeric range;
* ``choices``: allowed string values;
* ``length``: exact length of a list/tuple field;
* ``path``: the string is a file or folder path. Written in a config file, a relative
  path is relative to that file's folder (:func:`read_config`); given on the command
  line (``--set``), relative to the working folder.

A config class whose keys depend on a kind or mode declares which keys each reads, in a
class attribute ``READS = {SELECTOR: {VALUE: (KEY, ...)}}`` (dotted paths relative to
the class; a key listed under no value is read whatever the selector says). A key that
the chosen kind does not read is refused (:func:`check_reads`), in files and ``--set``
alike, so that a value that would be ignored never is; ``--set SELECTOR=VALUE`` switches
the kind, dropping the keys the file gave for the old one (:func:`apply_overrides`);
:func:`read_dict` is the config with only the keys it reads.

Unknown keys, wrong types and out-of-range values raise :class:`ConfigError`, whose
message names the file, the dotted key, what was expected and what was found (a value is
quoted as a short excerpt, never in full); an unknown key comes with the closest known
ones.

YAML is read with bounded work (:func:`load_yaml_text`): files larger than
:data:`MAX_CONFIG_BYTES` are refused unread, and so are documents whose aliases would
expand to more than :data:`MAX_NODES` nodes (a "billion laughs" bomb), recursive
aliases, nesting deeper than :data:`MAX_DEPTH`, duplicate keys and non-text files.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import os
import re
import shlex
import types
import typing
from pathlib import Path

import yaml

from clfluid.errors import ClfluidError


#: a config file larger than this is refused without being parsed
MAX_CONFIG_BYTES = 1 << 20
#: nodes a document may hold once its aliases are expanded
MAX_NODES = 100_000
#: how deeply mappings and lists may nest
MAX_DEPTH = 64
#: characters of a value quoted in an error message
EXCERPT = 60

_YAML11_FLOAT = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+")


class ConfigError(ClfluidError, ValueError):
    """A config file or override is invalid. ``str(err)`` is meant for the user."""

    def __init__(self, source, key, message):
        self.source = str(source)
        self.key = key
        where = f"{self.source}: " + (f"key '{key}': " if key else "")
        super().__init__(where + message)


def excerpt(value, limit=EXCERPT) -> str:
    """``repr(value)`` cut to about ``limit`` characters, for error messages.

    Containers are summarised element by element, so a value that shares sub-lists
    many times over (a YAML alias bomb) is never expanded in full."""
    out, budget = [], [limit]

    def walk(v):
        if budget[0] <= 0:
            return
        if isinstance(v, (list, tuple, dict)):
            opened, closed = ("{", "}") if isinstance(v, dict) else ("[", "]")
            out.append(opened)
            budget[0] -= 1
            items = list(v.items()) if isinstance(v, dict) else list(v)
            for i, item in enumerate(items):
                if budget[0] <= 0:
                    break
                if i:
                    out.append(", ")
                    budget[0] -= 2
                if isinstance(v, dict):
                    walk(item[0])
                    out.append(": ")
                    budget[0] -= 2
                    walk(item[1])
                else:
                    walk(item)
            out.append(closed)
            return
        r = repr(v)
        out.append(r[:max(budget[0], 0)])
        budget[0] -= len(r)

    walk(value)
    text = "".join(out)
    return text if budget[0] >= 0 else text + "..."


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
            raise ConfigError(src, key, f"expected a mapping, got {type(value).__name__} {excerpt(value)}")
        return build_dataclass(tp, value, src, key)
    if origin in (typing.Union, types.UnionType):
        errors = []
        for alt in typing.get_args(tp):
            try:
                return _convert(alt, value, src, key, meta)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(src, key, f"got {excerpt(value)}, which matches none of the allowed forms")
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(src, key, f"expected a list, got {type(value).__name__} {excerpt(value)}")
        args = typing.get_args(tp)
        if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
            elem_types = [args[0]] * len(value)
        elif origin is tuple and args:
            elem_types = list(args)
            if len(elem_types) != len(value):
                raise ConfigError(src, key, f"expected a list of {len(elem_types)} values, got {len(value)}: {excerpt(value)}")
        else:
            elem_types = [args[0] if args else typing.Any] * len(value)
        if "length" in meta and len(value) != meta["length"]:
            raise ConfigError(src, key, f"expected a list of {meta['length']} values, got {len(value)}: {excerpt(value)}")
        sub_meta = {k: v for k, v in meta.items() if k in ("min", "max", "exclusive_min", "choices")}
        out = [_convert(t, v, src, f"{key}[{i}]", sub_meta) for i, (t, v) in enumerate(zip(elem_types, value))]
        return tuple(out)
    if tp is typing.Any:
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(src, key, f"expected true/false, got {excerpt(value)}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(src, key, f"expected an integer, got {type(value).__name__} {excerpt(value)}")
    elif tp is float:
        if isinstance(value, str) and _YAML11_FLOAT.fullmatch(value.strip()):
            value = float(value)  # PyYAML (YAML 1.1) reads 1e-3 as a string; it is a number
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(src, key, f"expected a number, got {type(value).__name__} {excerpt(value)}")
        value = float(value)
        if value != value or value in (float("inf"), float("-inf")):
            raise ConfigError(src, key, f"expected a finite number, got {excerpt(value)}")
    elif tp is str:
        if not isinstance(value, str):
            raise ConfigError(src, key, f"expected a string, got {type(value).__name__} {excerpt(value)}")
    if "choices" in meta and value not in meta["choices"]:
        raise ConfigError(src, key, f"expected one of {list(meta['choices'])}, got {excerpt(value)}")
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if "min" in meta and value < meta["min"]:
            raise ConfigError(src, key, f"expected a value >= {meta['min']}, got {excerpt(value)}")
        if "exclusive_min" in meta and value <= meta["exclusive_min"]:
            raise ConfigError(src, key, f"expected a value > {meta['exclusive_min']}, got {excerpt(value)}")
        if "max" in meta and value > meta["max"]:
            raise ConfigError(src, key, f"expected a value <= {meta['max']}, got {excerpt(value)}")
    return tp(value) if tp in (int, float, str) else value


def option(default, doc, **meta):
    """A config field: its default, its ``doc`` (with units) and validation ``meta``."""
    if isinstance(default, (list, dict)):
        return dataclasses.field(default_factory=lambda: default, metadata={"doc": doc, **meta})
    return dataclasses.field(default=default, metadata={"doc": doc, **meta})


def load_config(cls, path, overrides=()):
    """Read YAML ``path``, apply ``--set`` overrides, validate into dataclass ``cls``."""
    return build_dataclass(cls, apply_overrides(read_config(cls, path), overrides, schema=cls), src=path)


def read_config(cls, path) -> dict:
    """The mapping of config file ``path`` (schema ``cls``), its relative paths made
    relative to the file's folder (absolute, so that they mean the same from anywhere)."""
    return resolve_paths(cls, read_yaml(path), Path(path).parent)


def did_you_mean(word, options) -> str:
    """`` (did you mean 'x'?)`` for the options closest to ``word``, or ``""``."""
    close = difflib.get_close_matches(str(word), [str(o) for o in options], n=3, cutoff=0.6)
    return f" (did you mean {' or '.join(repr(c) for c in close)}?)" if close else ""


def build_dataclass(cls, data: dict, src="<config>", prefix=""):
    """Build dataclass ``cls`` from the mapping ``data``; refuse unknown keys and keys
    that the chosen kind or mode does not read (``READS``, see the module docstring)."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for k in data:
        if k not in fields:
            name = str(k) if len(str(k)) <= EXCERPT else excerpt(str(k))
            key = f"{prefix}.{name}" if prefix else name
            raise ConfigError(src, key, f"unknown key{did_you_mean(k, fields)} (allowed here: {', '.join(sorted(fields))})")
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
    check_reads(obj, data, src, prefix)      # after validate: its messages say more where both apply
    return obj


# --- keys that depend on a kind or mode (READS) --------------------------------------

def _reads(cls) -> dict:
    return getattr(cls, "READS", None) or {}


def _read_by(table: dict, value) -> tuple:
    """The keys that selector value ``value`` reads (none for a value not in ``table``)."""
    try:
        return tuple(table.get(value, ()))
    except TypeError:               # an unhashable value: refused by the schema anyway
        return ()


def _switched(table: dict) -> list:
    """Every key some value of the selector reads, in declaration order."""
    return list(dict.fromkeys(k for keys in table.values() for k in keys))


def _raw_at(data, parts):
    """(True, value) at ``parts`` of a raw mapping (list items by index), or (False, None)."""
    node = data
    for part in parts:
        if isinstance(node, dict) and part in node:
            node = node[part]
        elif isinstance(node, list) and str(part).isdigit() and int(part) < len(node):
            node = node[int(part)]
        else:
            return False, None
    return True, node


def _pop(data, dotted: str) -> None:
    """Remove dotted key ``dotted`` from the raw mapping ``data`` where it is there."""
    *parents, leaf = dotted.split(".")
    found, parent = _raw_at(data, parents)
    if found and isinstance(parent, dict):
        parent.pop(leaf, None)


def _attr_at(obj, dotted: str):
    for part in dotted.split("."):
        obj = getattr(obj, part)
    return obj


def _flow(value) -> str:
    """``value`` as one line of YAML (``{kind: constant, value: 0.25}``), or ``VALUE``
    where that would be long."""
    text = yaml.safe_dump(value, default_flow_style=True, width=1 << 16).strip()
    text = text.removesuffix("...").strip()
    return text if len(text) <= EXCERPT else "VALUE"


def _set_path(key: str) -> str:
    """A schema key (``sources[0].radius``) as a ``--set`` key (``sources.0.radius``)."""
    return re.sub(r"\[(\d+)\]", r".\1", key)


def _unread(cls, prefix, selector, chosen, key, value, table) -> str:
    """What to say about ``key``, which ``selector``'s value ``chosen`` does not read:
    the kind, and the form that works (the section whole where it holds nothing but the
    selector and its keys, else the selector set with the key)."""
    join = (lambda k: f"{prefix}.{k}" if prefix else k)
    readers = [v for v, keys in table.items() if key in keys]
    own = {f.name for f in dataclasses.fields(cls)}
    msg = f"{join(selector)}: {chosen} does not read {key}"
    if prefix and "." not in selector and "." not in key and own <= {selector, *_switched(table)}:
        read = _read_by(table, chosen)
        section = _flow({selector: readers[0], key: value})
        return (msg + (f" (it reads {', '.join(read)})" if read else "")
                + f"; {key} is read by {selector} {' or '.join(map(str, readers))}: write {prefix}: {section} "
                  f"(--set {shlex.quote(f'{_set_path(prefix)}={section}')})")
    return (msg + f"; {key} is read by {join(selector)} {' or '.join(map(str, readers))}: "
                  f"--set {_set_path(join(selector))}={_flow(readers[0])} "
                  f"--set {shlex.quote(f'{_set_path(join(key))}={_flow(value)}')}")


def check_reads(obj, data: dict, src, prefix="") -> None:
    """Refuse a key of the raw mapping ``data`` that the kind or mode chosen in the built
    config ``obj`` does not read (its class's ``READS``); the message names the key, the
    kind and the form that works."""
    cls = type(obj)
    for selector, table in _reads(cls).items():
        chosen = _attr_at(obj, selector)
        read = _read_by(table, chosen)
        for key in _switched(table):
            found, value = _raw_at(data, key.split("."))
            if found and key not in read:
                raise ConfigError(src, f"{prefix}.{key}" if prefix else key,
                                  _unread(cls, prefix, selector, chosen, key, value, table))


def read_dict(obj):
    """A config as plain data with only the keys its kinds and modes read and its paths
    absolute: what a run uses, as YAML that loads back to ``obj`` from any folder
    (``--print-config``)."""
    if isinstance(obj, (list, tuple)):
        return [read_dict(v) for v in obj]
    if not dataclasses.is_dataclass(obj):
        return obj
    out = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if f.metadata.get("path") and isinstance(value, str):
            value = os.path.realpath(value)
        out[f.name] = read_dict(value)
    for selector, table in _reads(type(obj)).items():
        read = _read_by(table, _attr_at(obj, selector))
        for key in _switched(table):
            if key not in read:
                _pop(out, key)
    return out


def drop_unread(cls, data):
    """A resolved config of dataclass ``cls`` as plain data (every key present, as
    ``run.json`` records it: :func:`to_dict`) without the keys its kinds and modes do not
    read: what :func:`build_dataclass` accepts again."""
    if not isinstance(data, dict):
        return data
    hints = typing.get_type_hints(cls)
    out = {name: _drop_unread_value(hints[name], value) if name in hints else value for name, value in data.items()}
    for selector, table in _reads(cls).items():
        found, value = _raw_at(out, selector.split("."))
        read = _read_by(table, value) if found else ()
        for key in _switched(table):
            if key not in read:
                _pop(out, key)
    return out


def _drop_unread_value(tp, value):
    _, tp = _is_optional(tp)
    if dataclasses.is_dataclass(tp):
        return drop_unread(tp, value)
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType) and isinstance(value, dict):
        for alt in typing.get_args(tp):
            if dataclasses.is_dataclass(alt):
                return drop_unread(alt, value)
    if origin in (tuple, list) and isinstance(value, list):
        args = [a for a in typing.get_args(tp) if a is not Ellipsis]
        if len(args) == 1:
            return [_drop_unread_value(args[0], v) for v in value]
        if len(args) == len(value):
            return [_drop_unread_value(a, v) for a, v in zip(args, value)]
    return value


def config_yaml(obj) -> str:
    """:func:`read_dict` of config ``obj`` as a YAML document, keys in schema order."""
    return yaml.safe_dump(read_dict(obj), sort_keys=False, default_flow_style=None, width=100)


def _classes_along(cls, parts) -> list:
    """``(depth, config class)`` of every section that dotted key ``parts`` (list
    indices included) passes through, from ``cls`` (depth 0) down."""
    out, tp, i = [(0, cls)], cls, 0
    while i < len(parts) and dataclasses.is_dataclass(tp):
        hints = typing.get_type_hints(tp)
        if parts[i] not in hints:
            break
        tp = _is_optional(hints[parts[i]])[1]
        i += 1
        if typing.get_origin(tp) in (tuple, list) and i < len(parts) and str(parts[i]).isdigit():
            args = typing.get_args(tp)
            tp = _is_optional(args[0] if args else typing.Any)[1]
            i += 1
        if dataclasses.is_dataclass(tp) and i < len(parts):
            out.append((i, tp))
    return out


def _switches(cls, parts) -> list:
    """The selectors (``(depth, class, selector, table)``) whose value an override of
    ``parts`` may change: the selector itself or a mapping holding it."""
    out = []
    for depth, node_cls in _classes_along(cls, parts):
        for selector, table in _reads(node_cls).items():
            full = list(parts[:depth]) + selector.split(".")
            if full[:len(parts)] == list(parts):
                out.append((depth, node_cls, selector, table))
    return out


def _chosen(data, parts, depth, node_cls, selector):
    """The selector's value in raw ``data`` (its default where the data leaves it out)."""
    found, node = _raw_at(data, parts[:depth])
    found, value = _raw_at(node, selector.split(".")) if found else (False, None)
    return value if found else _attr_at(node_cls(), selector)


def apply_overrides(data: dict, overrides, src="--set", schema=None) -> dict:
    """Apply ``--set`` overrides to the raw mapping (before validation).

    With the config class ``schema``, an override that changes a kind or mode (a
    selector of a ``READS``) drops the keys of that section which the new kind does not
    read, unless these overrides give them: ``--set t.kind=constant --set t.value=0.5``
    on a file whose t is a ramp means t: {kind: constant, value: 0.5}."""
    data = copy.deepcopy(data)
    given = []
    for text in overrides or ():
        path, value = parse_override(text, src)
        switches = _switches(schema, path) if schema is not None else []
        before = [_chosen(data, path, *s[:3]) for s in switches]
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
        given.append(path)
        for (depth, node_cls, selector, table), old in zip(switches, before):
            new = _chosen(data, path, depth, node_cls, selector)
            if new != old:
                _drop_unread(data, path[:depth], table, new, given)
    return data


def _drop_unread(data, at, table, chosen, given):
    """Remove the keys under ``at`` that ``chosen`` does not read and no override gave."""
    found, node = _raw_at(data, at)
    if not found:
        return
    read = _read_by(table, chosen)
    for key in _switched(table):
        full = list(at) + key.split(".")
        if key in read or any(full[:len(g)] == g or g[:len(full)] == full for g in given):
            continue
        _pop(node, key)


def resolve_paths(cls, data, base):
    """A copy of raw ``data`` (schema ``cls``) whose relative ``path`` fields are joined
    to folder ``base`` and made absolute."""
    if not (dataclasses.is_dataclass(cls) and isinstance(data, dict)):
        return data
    hints = typing.get_type_hints(cls)
    out = dict(data)
    for f in dataclasses.fields(cls):
        if f.name not in data:
            continue
        value = data[f.name]
        tp = _is_optional(hints[f.name])[1]
        if f.metadata.get("path") and isinstance(value, str):
            out[f.name] = value if os.path.isabs(value) else os.path.realpath(os.path.join(base, value))
        elif typing.get_origin(tp) in (tuple, list) and isinstance(value, list):
            args = typing.get_args(tp)
            elem = _is_optional(args[0])[1] if args else None
            out[f.name] = [resolve_paths(elem, v, base) for v in value]
        else:
            out[f.name] = resolve_paths(tp, value, base)
    return out


def to_dict(obj):
    """A config dataclass as plain YAML/JSON-able data (the *resolved* config)."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    return obj


_MISSING = object()


def value_at(data, key: str, default=_MISSING):
    """The value at dotted ``key`` of a resolved config mapping (list items by index,
    ``sources.0.radius``); ``KeyError`` naming the key, or ``default`` when given."""
    node = data
    for part in key.split("."):
        if isinstance(node, list) and part.isdigit() and int(part) < len(node):
            node = node[int(part)]
        elif isinstance(node, dict) and part in node:
            node = node[part]
        elif default is not _MISSING:
            return default
        else:
            raise KeyError(key)
    return node


def parse_override(text: str, src="--set"):
    """``"a.b.c=value"`` -> (["a","b","c"], value parsed as YAML)."""
    if "=" not in text:
        raise ConfigError(src, None, f"expected KEY=VALUE (e.g. time.steps=20), got {excerpt(text)}")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key or any(not part for part in key.split(".")):
        raise ConfigError(src, None, f"expected KEY=VALUE with a dotted key, got {excerpt(text)}")
    value = load_yaml_text(raw, src, key=key, what=f"value {excerpt(raw)}")
    return key.split("."), value


def _list_index(node: list, part: str, path, src) -> int:
    """``sources.0.radius``: a number after a list's key picks an existing element."""
    key = ".".join(path)
    if not part.lstrip("-").isdigit():
        raise ConfigError(src, key, f"{'.'.join(path[:-1])} is a list; expected an element index 0..{len(node) - 1}, got {excerpt(part)}")
    i = int(part)
    if not 0 <= i < len(node):
        raise ConfigError(src, key, f"index {i} is outside the list of {len(node)} element(s)")
    return i


class _BoundedLoader(yaml.SafeLoader):
    """PyYAML's safe loader, refusing duplicate keys (the last one would win silently)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                dup = key in seen
            except TypeError:          # unhashable: PyYAML refuses it below
                continue
            if dup:
                raise yaml.constructor.ConstructorError(
                    "while constructing a mapping", node.start_mark,
                    f"found duplicate key {excerpt(key)}", key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


def _expanded_size(node, src, key):
    """Nodes of the document with every alias expanded, counted without expanding them;
    refuses recursion, nesting deeper than MAX_DEPTH and more than MAX_NODES nodes."""
    sizes = {}
    active = set()

    def size(n, depth):
        if id(n) in sizes:
            return sizes[id(n)]
        if depth > MAX_DEPTH:
            raise ConfigError(src, key, f"nested more than {MAX_DEPTH} levels deep")
        if id(n) in active:
            raise ConfigError(src, key, "a YAML alias refers to a node that contains it (recursive alias)")
        active.add(id(n))
        total = 1
        if isinstance(n, yaml.SequenceNode):
            total += sum(size(c, depth + 1) for c in n.value)
        elif isinstance(n, yaml.MappingNode):
            total += sum(size(k, depth + 1) + size(v, depth + 1) for k, v in n.value)
        active.discard(id(n))
        sizes[id(n)] = total
        if total > MAX_NODES:
            raise ConfigError(src, key, f"expands to more than {MAX_NODES} values once its aliases are expanded "
                                        "(a YAML alias bomb?); write the values out or use fewer aliases")
        return total

    return size(node, 0)


def load_yaml_text(text: str, src, key=None, what="not valid YAML"):
    """Parse one YAML document with bounded work (see the module docstring)."""
    what = "not valid YAML" if what == "not valid YAML" else f"{what} is not valid YAML"
    if len(text) > MAX_CONFIG_BYTES:
        raise ConfigError(src, key, f"{len(text)} characters, more than the {MAX_CONFIG_BYTES} a config may hold")
    loader = _BoundedLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _expanded_size(node, src, key)
        return loader.construct_document(node)
    except ConfigError:
        raise
    except yaml.YAMLError as exc:
        raise ConfigError(src, key, f"{what}: {str(exc)[:400]}") from None
    except RecursionError:
        raise ConfigError(src, key, f"nested more than {MAX_DEPTH} levels deep") from None
    except ValueError as exc:     # e.g. an integer of more digits than Python converts
        raise ConfigError(src, key, f"{what}: {str(exc)[:200]}") from None
    finally:
        loader.dispose()


def read_yaml(path) -> dict:
    """Read a YAML mapping, with errors naming the file; bounded work (see the module docstring)."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError(path, None, "is a folder, expected a YAML file")
    if not path.is_file():
        raise ConfigError(path, None, "file not found")
    try:
        size = path.stat().st_size
        if size > MAX_CONFIG_BYTES:
            raise ConfigError(path, None, f"{size} bytes, more than the {MAX_CONFIG_BYTES} a config file may hold")
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(path, None, f"cannot read it ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(path, None, f"not a text file: byte {exc.start} (0x{raw[exc.start]:02x}) is not UTF-8; "
                                      "expected a YAML config") from None
    if "\x00" in text:
        raise ConfigError(path, None, f"not a text file: it holds a NUL byte at offset {text.index(chr(0))}; "
                                      "expected a YAML config")
    data = load_yaml_text(text, path)
    if data is None:
        raise ConfigError(path, None, "the file is empty (no YAML mapping); write the sections to set, "
                                      "or `{}` to run every default on purpose")
    if not isinstance(data, dict):
        raise ConfigError(path, None, f"expected a mapping at the top level, got {type(data).__name__} {excerpt(data)}")
    return data
