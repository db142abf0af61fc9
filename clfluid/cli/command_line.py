"""The command line a message tells the user to type: the one that ran, changed as needed.

A message that says how to go on (resume an interrupted run, replace a run folder) names
the whole command, rebuilt from the words the user typed, so it can be copied as it is.
"""

from __future__ import annotations

import shlex


def _is_option(word: str, options) -> bool:
    """Whether ``word`` is one of ``options`` as argparse reads it (also abbreviated)."""
    return len(word) > 2 and word.startswith("--") and any(o.startswith(word) for o in options)


def command_line(argv, *, drop=(), add=()) -> str:
    """``clfluid ARGV`` quoted for a POSIX shell and in backquotes, the flags ``drop`` and
    ``add`` left out and ``add`` appended (only flags that take no value)."""
    words = [w for w in map(str, argv) if not _is_option(w, (*drop, *add))]
    return f"`{shlex.join(['clfluid', *words, *add])}`"
