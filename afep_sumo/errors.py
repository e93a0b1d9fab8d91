"""Exceptions the command line turns into exit codes.

``ConfigError`` is bad input (exit code 2): it names the file, the key and the problem, and its
``str()`` is the one line printed on stderr. ``SimulationError`` is a run that failed (exit 1).
"""

from __future__ import annotations

import difflib
from collections.abc import Sequence


class ConfigError(ValueError):
    """A scenario file or option that cannot be used: one line naming file, key and problem."""

    def __init__(self, source: str, key: str, problem: str) -> None:
        self.source = source
        self.key = key
        self.problem = problem
        where = f"{source}: {key}" if key else source
        super().__init__(f"{where}: {problem}")


class SimulationError(RuntimeError):
    """SUMO or the controller failed during a run."""


class Terminated(KeyboardInterrupt):
    """A termination signal (SIGTERM) turned into an exception, so that a run unwinds and
    cleans up exactly as on Ctrl-C. ``signum`` is the signal's number."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        super().__init__(f"terminated by signal {signum}")


def unknown_key(name: str, known: Sequence[str], *, list_known: bool = False) -> str:
    """"unknown key", with the nearest known key when one is close (difflib); else, with
    ``list_known``, the known keys."""
    keys = list(dict.fromkeys(known))
    close = difflib.get_close_matches(name, keys, n=1, cutoff=0.6)
    if close:
        return f"unknown key; did you mean {close[0]!r}?"
    return f"unknown key (known: {', '.join(keys)})" if list_known and keys else "unknown key"


def stray_key(name: str, present: Sequence[str], valid: Sequence[str]) -> str | None:
    """The present key that is not a ``valid`` one and is closest to ``name`` (difflib), when
    one is close: the likely misspelling of ``name``."""
    strays = [k for k in present if k not in valid]
    close = difflib.get_close_matches(name, strays, n=1, cutoff=0.6)
    return close[0] if close else None
