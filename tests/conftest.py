"""Suite-wide settings: Hypothesis profiles, and a check that the ``sumo`` marker is honest.

Hypothesis: profile ``ci`` (derandomized: the same examples on every run, no deadline, no
example database) is loaded when the environment has ``CI=true`` (or ``HYPOTHESIS_PROFILE=ci``);
``dev`` (random examples, no deadline) otherwise.

The ``sumo`` marker: every test is watched for SUMO starting, in the test or in a fixture it
uses: ``libsumo.start``/``traci.start``, a ``sumo``, ``sumo-gui`` or ``netconvert`` process, an
``afep-sumo`` command line in a subprocess, or a batch executor (whose workers start SUMO).
A test that starts SUMO without the marker fails, and so does a marked test that starts none,
so that ``-m "not sumo"`` really is the suite without SUMO, and nothing else.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import PurePath
from typing import Any

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile("ci", derandomize=True, deadline=None, database=None,
                          print_blob=True, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("dev", deadline=None)
_ci = os.environ.get("CI", "").lower() in ("1", "true", "yes")
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci" if _ci else "dev"))

_SUMO_PROGRAMS = {"sumo", "sumo-gui", "netconvert", "afep-sumo"}


class _Watch:
    starts = 0
    fixtures: list[str] = []
    sumo_fixtures: set[str] = set()

    @classmethod
    def started(cls) -> None:
        cls.starts += 1
        if cls.fixtures:
            cls.sumo_fixtures.add(cls.fixtures[-1])


def _is_sumo_command(args: Any) -> bool:
    words = [str(a) for a in args] if isinstance(args, list | tuple) else str(args).split()
    if not words:
        return False
    return PurePath(words[0]).name in _SUMO_PROGRAMS or any("afep_sumo.app.cli" in w for w in words)


class _WatchedPopen(subprocess.Popen):  # type: ignore[type-arg]
    def __init__(self, args: Any, *rest: Any, **kwargs: Any) -> None:
        if _is_sumo_command(args):
            _Watch.started()
        super().__init__(args, *rest, **kwargs)


def _watched(fn: Any) -> Any:
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        _Watch.started()
        return fn(*args, **kwargs)

    wrapper.__wrapped__ = fn  # type: ignore[attr-defined]
    return wrapper


def pytest_configure(config: pytest.Config) -> None:
    subprocess.Popen = _WatchedPopen  # type: ignore[misc]
    for name in ("libsumo", "traci"):
        try:
            module = __import__(name)
        except ImportError:
            continue
        module.start = _watched(module.start)
    from afep_sumo.app import batch

    batch.LocalExecutor.run = _watched(batch.LocalExecutor.run)  # type: ignore[method-assign]
    batch.DaskExecutor.run = _watched(batch.DaskExecutor.run)  # type: ignore[method-assign]


@pytest.hookimpl(wrapper=True)
def pytest_fixture_setup(fixturedef: pytest.FixtureDef[Any], request: Any) -> Any:
    _Watch.fixtures.append(fixturedef.argname)
    try:
        return (yield)
    finally:
        _Watch.fixtures.pop()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item: pytest.Item) -> Any:
    before = _Watch.starts
    result = yield  # a failing test raises here and is reported as it is
    started = _Watch.starts > before or bool(
        set(getattr(item, "fixturenames", ())) & _Watch.sumo_fixtures)
    marked = item.get_closest_marker("sumo") is not None
    if started and not marked:
        pytest.fail("this test starts SUMO (itself or through a fixture) but is not marked "
                    "@pytest.mark.sumo", pytrace=False)
    if marked and not started:
        pytest.fail("this test is marked @pytest.mark.sumo but starts no SUMO", pytrace=False)
    return result
