"""The benchmarks' printed tables: a header, a rule, one line per row."""

from __future__ import annotations

import re

_WIDTH = re.compile(r"^[<>^=]?(\d+)")


def print_table(columns, rows):
    """Print ``rows`` (mappings) under ``columns``: ``(title, format spec, key)`` each, the
    spec a format spec with the column's width first (``">16"``, ``"8d"``, ``"7.2f"``),
    ``key`` a row key or a function of the row. Titles are right-aligned to the width."""
    widths = [int(_WIDTH.match(spec).group(1)) for _, spec, _ in columns]
    head = " ".join(f"{title:>{w}}" for (title, _, _), w in zip(columns, widths))
    print(head)
    print("-" * len(head))
    for r in rows:
        print(" ".join(format(key(r) if callable(key) else r[key], spec) for _, spec, key in columns))


def grid(r) -> str:
    """A row's grid ``(nx, ny, nz)`` as the tables show it."""
    return str(tuple(r["grid"]))
