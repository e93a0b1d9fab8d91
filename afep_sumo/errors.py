"""Exceptions the command line turns into exit codes.

``ConfigError`` is bad input (exit code 2): it names the file, the key and the problem, and its
``str()`` is the one line printed on stderr. ``SimulationError`` is a run that failed (exit 1).
"""

from __future__ import annotations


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
