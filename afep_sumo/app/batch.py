"""``afep-sumo batch``: every scenario x seed x controller, one SUMO per worker process, one table.

Each run is a pure function of (scenario file, seed, controller): the worker samples the
scenario's ``[random]`` table from the seed (:mod:`afep_sumo.scenario.randomize`), runs it with
:func:`afep_sumo.app.runner.run` into a private directory beside
``OUT/runs/<scenario>/<controller>/seed_<N>/``, adds a ``batch.json`` to the reports (the base
scenario's hash, the seed, the controller and the summary), which is what ``--resume`` matches,
and renames the whole directory into place: a run directory is visible complete, ``batch.json``
included, or not at all. The parent only schedules and
writes ``runs.csv`` and ``aggregate.csv`` (atomically, sorted by scenario, controller, seed), so
the results do not depend on the number of workers or on the order in which runs finish.

Executors:

- ``local``: long-lived worker processes (``forkserver``, preloaded with the runner and libsumo,
  or ``spawn``), one run at a time each; a run that exceeds ``--timeout`` or kills its worker is
  recorded (``timeout`` / ``failed``) and the worker replaced.
- ``dask``: the same task function on ``dask.distributed`` workers (one thread each), on a
  loopback ``LocalCluster`` or the ``--scheduler`` given. Time limit: best effort (a watchdog
  thread kills its worker process).

Test hook (for the project's tests only): the environment variable ``AFEP_SUMO_BATCH_HOOK`` holds
comma-separated ``SEED:ACTION`` items (``SEED`` an integer or ``*``; ``ACTION`` one of
``raise``, ``crash`` (SIGKILL of the worker), ``hang``, ``sleep=SECONDS``); the action happens in
the worker before that seed's run. It is read by the parent and sent with each task.

No paper equation is implemented here.
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import json
import logging
import math
import multiprocessing as mp
import os
import resource
import shutil
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from afep_sumo.app.runner import run
from afep_sumo.errors import ConfigError, SimulationError
from afep_sumo.report.files import (
    SUMMARY_COLUMNS,
    check_writable_dir,
    discard_dir,
    publish_dir,
    rows_frame,
    write_csv_atomic,
    write_json_atomic,
)
from afep_sumo.report.stats import wilson_interval
from afep_sumo.scenario.config import Scenario, check_against_road, load_scenario, parse_outputs
from afep_sumo.scenario.randomize import sample_scenario
from afep_sumo.sim.road import RingRoad, load_ring_road, load_road

DEFAULT_OUT = Path("results") / "batch"
CONTROLLERS = ("afep", "sumo")
HOOK_ENV = "AFEP_SUMO_BATCH_HOOK"
SIDECAR = "batch.json"
#: The local workers' stdout and stderr, in --out.
WORKER_LOG = "workers.log"
STATUSES = ("ok", "failed", "timeout")
#: Longest error message kept in runs.csv [characters].
MAX_ERROR_CHARS = 400
#: ``error`` of a run that did not fail (a word, so that pandas reads the column as strings).
NO_ERROR = "none"
#: Local worker processes allowed per CPU (``--jobs``).
MAX_JOBS_PER_CPU = 4

#: runs.csv: the run's identity and outcome, then the run's summary.csv columns.
RUN_COLUMNS_HEAD = ("scenario", "seed", "controller", "status", "error", "run_dir", "base_hash",
                    "run_wall_s", "worker_peak_rss_mb")
#: aggregate.csv percentiles (5th, median, 95th) are given for these summary columns.
AGGREGATE_METRICS = ("min_gap_m", "min_ttc_s", "max_abs_lat_accel_mps2", "max_abs_lat_jerk_mps3",
                     "mean_speed_mps", "plan_time_median_ms")


def run_columns() -> tuple[str, ...]:

    return RUN_COLUMNS_HEAD + tuple(c for c in SUMMARY_COLUMNS if c not in RUN_COLUMNS_HEAD)


def aggregate_columns() -> tuple[str, ...]:
    head = ("scenario", "controller", "runs", "ok", "failed", "timeout", "collision_rate",
            "collision_rate_ci95_lo", "collision_rate_ci95_hi", "lane_change_success_rate",
            "limit_violation_rate")
    return head + tuple(f"{m}_{q}" for m in AGGREGATE_METRICS for q in ("p05", "median", "p95"))


# ---------------------------------------------------------------------------------------------
# the command line


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Declare this subcommand's arguments on its subparser."""
    parser.add_argument("scenarios", nargs="+", type=Path, metavar="SCENARIO.toml",
                        help="scenario files (a [random] table is sampled from each run's seed)")
    parser.add_argument("--seeds", required=True, metavar="A:B",
                        help="seeds A to B-1 (half-open, as in Python)")
    parser.add_argument("--jobs", type=int, default=None, metavar="N",
                        help="worker processes, 1 to 4 x the number of CPUs (default: the "
                             "number of CPUs; with --scheduler, at most 4096 tasks in flight)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT,
                        help=f"batch directory (default {DEFAULT_OUT})")
    parser.add_argument("--resume", action="store_true",
                        help="skip runs already finished in --out, rerun failed ones")
    parser.add_argument("--controller", default="afep", metavar="LIST",
                        help="comma-separated controllers: afep, sumo (default afep)")
    parser.add_argument("--executor", choices=("local", "dask"), default="local",
                        help="local worker processes (default) or dask.distributed")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="dask scheduler address (default: a local cluster on loopback)")
    parser.add_argument("--timeout", type=float, default=600.0, metavar="SECONDS",
                        help="per-run time limit (default 600; best effort on dask)")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE", help="override a value in every scenario "
                                                  "(repeatable), e.g. simulation.duration_s=5")
    parser.add_argument("--outputs", default=None, metavar="LIST",
                        help="files each run writes: comma-separated trace, fcd, ssm, gz "
                             "(compressed), or none / all (default: the scenario's [output], "
                             "else ssm,gz; see docs/scenarios.md)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def parse_seeds(text: str) -> range:
    """``"A:B"`` -> ``range(A, B)``; ConfigError on ``--seeds`` otherwise."""
    parts = text.split(":")
    if len(parts) != 2:
        raise ConfigError("--seeds", text, "expected A:B (seeds A to B-1), e.g. 0:100")
    try:
        a, b = (int(p) for p in parts)
    except ValueError:
        raise ConfigError("--seeds", text, "A and B must be integers, e.g. 0:100") from None
    if not 0 <= a < b <= 2**31:
        raise ConfigError("--seeds", text, "needs 0 <= A < B <= 2^31 (A:B is half-open)")
    return range(a, b)


def parse_controllers(text: str) -> tuple[str, ...]:
    names = [c.strip() for c in text.split(",") if c.strip()]
    if not names:
        raise ConfigError("--controller", text, f"name at least one of {', '.join(CONTROLLERS)}")
    for name in names:
        if name not in CONTROLLERS:
            raise ConfigError("--controller", text,
                              f"unknown controller {name!r} (known: {', '.join(CONTROLLERS)})")
    return tuple(dict.fromkeys(names))


def parse_hook(text: str | None) -> str | None:
    """Check the test hook ``SEED:ACTION,...``; ConfigError naming the variable."""
    if not text:
        return None
    for item in text.split(","):
        seed, sep, action = item.strip().partition(":")
        ok_seed = seed == "*" or seed.isdigit()
        ok_action = action in ("raise", "crash", "hang") or (
            action.startswith("sleep=") and _is_float(action[6:]))
        if not (sep and ok_seed and ok_action):
            raise ConfigError(HOOK_ENV, item, "expected SEED:ACTION with ACTION raise, crash, "
                                              "hang or sleep=SECONDS")
    return text


def _is_float(text: str) -> bool:
    try:
        return float(text) >= 0.0
    except ValueError:
        return False


@dataclass(frozen=True)
class Task:
    """One run: everything a worker needs, picklable."""

    scenario: Scenario  # the loaded base scenario ([random] not yet sampled)
    base_hash: str
    seed: int
    controller: str
    run_dir: str
    timeout_s: float
    hook: str | None
    command: tuple[str, ...]

    @property
    def key(self) -> tuple[str, str, int]:
        return (self.scenario.name, self.controller, self.seed)


def plan(args: argparse.Namespace) -> list[Task]:
    """Check every option and scenario; the runs to do. Raises ConfigError, writes nothing."""
    seeds = parse_seeds(args.seeds)
    controllers = parse_controllers(args.controller)
    max_jobs = MAX_JOBS_PER_CPU * (os.cpu_count() or 1) if args.scheduler is None else 4096
    if args.jobs is not None and not 1 <= args.jobs <= max_jobs:
        where = "with --scheduler" if args.scheduler is not None else \
            f"{os.cpu_count() or 1} CPUs here; each worker runs one SUMO"
        raise ConfigError("--jobs", str(args.jobs), f"must be in [1, {max_jobs}] ({where})")
    if not (math.isfinite(args.timeout) and args.timeout > 0):
        raise ConfigError("--timeout", str(args.timeout), "must be a positive number of seconds")
    if args.scheduler is not None and args.executor != "dask":
        raise ConfigError("--scheduler", args.scheduler, "only with --executor dask")
    if args.executor == "dask":
        try:
            import distributed  # noqa: F401
        except ImportError:
            raise ConfigError("--executor", "dask", "needs dask.distributed: "
                                                    "pip install 'afep-sumo[dask]'") from None

    # absolute before any work ships: a dask worker's working directory is not the client's
    args.out = Path(os.path.abspath(args.out))
    check_writable_dir("--out", args.out)
    hook = parse_hook(os.environ.get(HOOK_ENV))

    outputs = parse_outputs(args.outputs) if args.outputs is not None else None


    scenarios: list[Scenario] = []
    seen: dict[str, Path] = {}
    files: dict[str, Path] = {}
    for path in args.scenarios:
        resolved = path.resolve()
        if resolved in seen.values():
            continue
        scenario = load_scenario(path, args.overrides)
        if outputs is not None:
            scenario = scenario.with_output(outputs)
        if scenario.name in seen:
            raise ConfigError(str(path), "scenario.name", f"{scenario.name!r} is also the name of "
                                                          f"{seen[scenario.name]}: run "
                                                          "directories would clash")
        radii = load_road(scenario.network).lane_radii_m
        check_against_road(scenario, radii, args.overrides)
        seen[scenario.name] = resolved
        files[scenario.name] = path
        scenarios.append(scenario)

    sets = [x for item in args.overrides for x in ("--set", item)]
    if args.outputs is not None:
        sets += ["--outputs", args.outputs]
    tasks = []
    for scenario in scenarios:
        base_hash = scenario.digest()
        for controller in controllers:
            for seed in seeds:
                run_dir = args.out / "runs" / scenario.name / controller / f"seed_{seed}"
                command = ("afep-sumo", "batch", str(files[scenario.name]), "--seeds",
                           f"{seed}:{seed + 1}", "--controller", controller, *sets)
                tasks.append(Task(scenario, base_hash, seed, controller, str(run_dir),
                                  float(args.timeout), hook, command))
    tasks.sort(key=lambda t: t.key)
    return tasks


def command(args: argparse.Namespace) -> int:
    """Run the subcommand; return the exit code (0 ok, 1 failed, 2 bad input)."""
    tasks = plan(args)
    jobs = min(args.jobs or os.cpu_count() or 1, len(tasks))
    out: Path = args.out
    book = Book(out, tasks)
    todo = tasks
    if args.resume:
        todo = [t for t in tasks if not book.resume(t)]
    executor = _make_executor(args.executor, jobs, args.scheduler, out) if todo else None
    try:
        out.mkdir(parents=True, exist_ok=True)
        return _execute(out, tasks, book, executor, todo, quiet=args.quiet)
    finally:
        if executor is not None:
            executor.close()


def _execute(out: Path, tasks: list[Task], book: Book, executor: Any, todo: list[Task], *,
             quiet: bool) -> int:
    with _lock(out):
        _clean_leftovers(tasks)
        _clean_report_temps(out)
        progress = Progress(len(tasks), quiet=quiet)
        progress.update(book.counts(), force=True)

        def on_result(task: Task, result: dict[str, Any]) -> None:
            book.add(task, result)
            book.write(force=False)
            progress.update(book.counts())

        try:
            if executor is not None:
                executor.run(todo, on_result)
        finally:
            with _sigint_ignored():
                book.write(force=True)
                _clean_leftovers(tasks)
                progress.close()
        counts = book.counts()
        if not quiet:
            print(f"batch: {counts['ok']} ok, {counts['failed']} failed, {counts['timeout']} "
                  f"timeout of {len(tasks)} runs; {out / 'runs.csv'}", file=sys.stderr)
            others = unlisted_runs(out, tasks)
            if others:
                print(f"batch: {out / 'runs'} also holds {len(others)} run "
                      f"director{'y' if len(others) == 1 else 'ies'} of earlier batches that "
                      f"runs.csv does not list (e.g. {others[0].relative_to(out)}); left as "
                      f"they are", file=sys.stderr)
    return 1 if counts["failed"] or counts["timeout"] else 0


def unlisted_runs(out: Path, tasks: list[Task]) -> list[Path]:
    """The run directories under ``out/runs`` that none of ``tasks`` writes (an earlier batch's
    other seeds, scenarios or controllers), sorted."""
    listed = {Path(t.run_dir) for t in tasks}
    return sorted(p for p in (out / "runs").glob("*/*/seed_*") if p.is_dir() and p not in listed)


@contextlib.contextmanager
def _sigint_ignored() -> Any:
    """Finish writing the reports even if Ctrl-C is pressed again (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


@contextlib.contextmanager
def _deferred(*signums: int) -> Any:
    """Hold these signals until the block has finished, then act on them (main thread only).

    For the few steps that must not be cut in two (writing the pair of report files, renaming
    a finished run into place): a Ctrl-C or SIGTERM arriving meanwhile takes effect right after.
    A Python-level handler, not a signal mask, so that it works whichever thread the signal
    is delivered to.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    old = {n: signal.signal(n, lambda num, _frame: caught.append(num)) for n in signums}
    try:
        yield
    finally:
        for n, handler in old.items():
            signal.signal(n, handler)
        for n in dict.fromkeys(caught):
            handler = old[n]
            if callable(handler):
                handler(n, None)
            elif handler == signal.SIG_DFL:
                signal.raise_signal(n)


@contextlib.contextmanager
def _lock(out: Path) -> Any:

    with open(out / ".batch.lock", "w") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise ConfigError("--out", str(out), "another batch is writing to it") from None
        yield


def _clean_leftovers(tasks: Sequence[Task]) -> None:
    """Remove staging directories and markers of runs that were killed (never a finished run).

    ``.seed_N.<pid>.staging`` is a run's private directory (:func:`execute`),
    ``..seed_N.<pid>.staging.<random>.staging`` the runner's staging inside it and
    ``.seed_N.old-<pid>`` a replaced run being removed.
    """
    for parent in sorted({Path(t.run_dir).parent for t in tasks}):
        if not parent.is_dir():
            continue
        for p in (*parent.glob(".seed_*"), *parent.glob("..seed_*")):
            if p.name.endswith(".staging") or ".old-" in p.name:
                shutil.rmtree(p, ignore_errors=True)
            elif p.name.endswith(".timeout"):
                p.unlink(missing_ok=True)


def _clean_report_temps(out: Path) -> None:
    """Remove temp files of runs.csv / aggregate.csv left by a killed batch (under the lock)."""
    for name in ("runs.csv", "aggregate.csv"):
        for p in out.glob(f".{name}.*.tmp"):
            p.unlink(missing_ok=True)


# ---------------------------------------------------------------------------------------------
# the book: results so far, and the two report files


class Book:
    """Rows of finished runs, keyed by (scenario, controller, seed); writes the report files."""

    def __init__(self, out: Path, tasks: Sequence[Task]) -> None:
        self.out = out
        self.tasks = {t.key: t for t in tasks}
        self.rows: dict[tuple[str, str, int], dict[str, Any]] = {}
        self._last_write = -math.inf
        self._write_cost = 0.0

    def resume(self, task: Task) -> bool:
        """Take the run from its directory if it finished there; True when it did."""
        run_dir = Path(task.run_dir)
        try:
            meta = json.loads((run_dir / SIDECAR).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return False
        same = (meta.get("base_hash") == task.base_hash and meta.get("seed") == task.seed
                and meta.get("controller") == task.controller and meta.get("status") == "ok")
        if not same or not (run_dir / "summary.csv").is_file():
            return False
        self.add(task, meta)
        return True

    def add(self, task: Task, result: dict[str, Any]) -> None:
        row = dict(result.get("summary") or {})
        row.update(scenario=task.scenario.name, seed=task.seed, controller=task.controller,
                   status=result["status"], error=result.get("error") or NO_ERROR,
                   run_dir=(os.path.relpath(task.run_dir, self.out)
                            if result["status"] == "ok" else ""), base_hash=task.base_hash,
                   run_wall_s=result.get("run_wall_s"),
                   worker_peak_rss_mb=result.get("worker_peak_rss_mb"))
        self.rows[task.key] = row

    def counts(self) -> dict[str, int]:
        statuses = [r["status"] for r in self.rows.values()]
        return {s: statuses.count(s) for s in STATUSES} | {"done": len(statuses)}

    def frame(self) -> Any:

        rows = [self.rows[k] for k in sorted(self.rows)]
        return _numeric(rows_frame(rows, run_columns()))

    def write(self, *, force: bool) -> None:
        """Rewrite runs.csv and aggregate.csv (atomically); throttled unless ``force``.

        Between forced writes the files are rewritten at most every max(1 s, 20 x the cost of a
        write), so that the batch's own cost stays small for thousands of runs.
        """
        now = time.monotonic()
        if not force and now - self._last_write < max(1.0, 20.0 * self._write_cost):
            return

        runs = self.frame()
        agg = aggregate(runs)
        with _deferred(signal.SIGINT):  # both files, each complete (no temp file left)
            write_csv_atomic(self.out / "runs.csv", runs)
            write_csv_atomic(self.out / "aggregate.csv", agg)
        self._last_write = time.monotonic()
        self._write_cost = self._last_write - now


def _numeric(frame: Any) -> Any:
    """Columns whose values are all numbers (or empty) become numeric (empty -> NaN)."""

    for col in frame.columns:
        values = [v for v in frame[col].tolist() if v is not None and v == v and v != ""]
        if values and all(isinstance(v, int | float | np.number) and not isinstance(v, bool)
                          for v in values):
            frame[col] = pd.to_numeric(frame[col].replace("", np.nan))
    return frame


def aggregate(runs: Any) -> Any:
    """aggregate.csv from runs.csv's frame: one row per (scenario, controller).

    Rates and percentiles are over the runs with status ``ok``. A collision is
    ``collisions > 0 or collisions_sumo > 0``; a lane-change success is ``n_lane_changes >= 1``
    without collision; a limit violation is ``limit_violations > 0``. Percentiles (linear
    interpolation) ignore empty values; empty when there is none.
    """

    rows = []
    for (scenario, controller), group in runs.groupby(["scenario", "controller"], sort=True):
        ok = group[group["status"] == "ok"]
        n = len(ok)
        collided = (pd.to_numeric(ok["collisions"]).fillna(0) > 0) | (
            pd.to_numeric(ok["collisions_sumo"]).fillna(0) > 0)
        changed = pd.to_numeric(ok["n_lane_changes"]).fillna(0) >= 1
        violated = pd.to_numeric(ok["limit_violations"]).fillna(0) > 0
        k = int(collided.sum())
        lo, hi = wilson_interval(k, n)
        row: dict[str, Any] = {
            "scenario": scenario, "controller": controller, "runs": len(group), "ok": n,
            "failed": int((group["status"] == "failed").sum()),
            "timeout": int((group["status"] == "timeout").sum()),
            "collision_rate": k / n if n else math.nan,
            "collision_rate_ci95_lo": lo, "collision_rate_ci95_hi": hi,
            "lane_change_success_rate": float((changed & ~collided).mean()) if n else math.nan,
            "limit_violation_rate": float(violated.mean()) if n else math.nan,
        }
        for metric in AGGREGATE_METRICS:
            values = pd.to_numeric(ok[metric], errors="coerce").to_numpy(dtype=float)
            values = values[np.isfinite(values)]
            qs = np.percentile(values, [5, 50, 95]) if values.size else [math.nan] * 3
            for name, q in zip(("p05", "median", "p95"), qs, strict=True):
                row[f"{metric}_{name}"] = float(q)
        rows.append(row)
    return pd.DataFrame(rows, columns=list(aggregate_columns()))


# ---------------------------------------------------------------------------------------------
# progress on stderr


class Progress:
    """``done/total, failed, ETA`` on stderr: redrawn in place on a TTY, else a line per 10 %.

    The ETA is the runs left times a smoothed wall time per finished run (an exponential moving
    average over completions, :attr:`ALPHA` per run), so it settles instead of following each
    burst of completions, and the workers' start-up does not inflate it.
    """

    #: Weight of each finished run in the smoothed time per run (exponential moving average).
    ALPHA = 0.1

    def __init__(self, total: int, *, quiet: bool = False, stream: Any = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.total = total
        self.quiet = quiet
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.clock = clock
        self.t0 = clock()
        self.done0: int | None = None
        self._prev: tuple[float, int] | None = None  # (time, done) of the last completion
        self.interval_s: float | None = None  # smoothed wall time per finished run
        self._decile = -1
        self._last = -math.inf
        self._drawn = False

    def update(self, counts: dict[str, int], *, force: bool = False) -> None:
        if self.quiet:
            return
        done = counts["done"]
        if self.done0 is None:
            self.done0 = done  # runs taken over by --resume do not count for the ETA
        now = self.clock()
        self._observe(now, done)
        decile = (10 * done) // max(self.total, 1)
        if self.tty:
            if not force and now - self._last < 0.1 and done < self.total:
                return
        elif not force and decile == self._decile:
            return
        self._decile, self._last = decile, now
        bad = counts["failed"] + counts["timeout"]
        eta = "--:--:--"
        seconds = self.eta_s(now, done)
        if seconds is not None:
            eta = _hms(seconds)
        width = 24
        fill = round(width * done / max(self.total, 1))
        line = (f"batch [{'#' * fill}{'.' * (width - fill)}] {done}/{self.total} done, "
                f"{bad} failed, ETA {eta}")
        if self.tty:
            self.stream.write("\r" + line)
            self._drawn = True
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def _observe(self, now: float, done: int) -> None:
        """Fold the runs finished since the last completion into the smoothed time per run
        (the start-up before the first completion does not count)."""
        if self._prev is None:
            if done > (self.done0 or 0):
                self._prev = (now, done)
            return
        t_prev, d_prev = self._prev
        if done <= d_prev:
            return
        k = done - d_prev
        per_run = (now - t_prev) / k
        weight = 1.0 - (1.0 - self.ALPHA) ** k
        self.interval_s = per_run if self.interval_s is None else (
            self.interval_s + weight * (per_run - self.interval_s))
        self._prev = (now, done)

    def eta_s(self, now: float, done: int) -> float | None:
        """Seconds left: the smoothed time per run x the runs left (until two completions:
        the elapsed time per finished run); None before the first completion."""
        left = self.total - done
        if self.interval_s is not None:
            return self.interval_s * left
        finished = done - (self.done0 or 0)
        return (now - self.t0) / finished * left if finished > 0 else None

    def close(self) -> None:
        if self._drawn:
            self.stream.write("\n")
            self.stream.flush()


def _hms(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


# ---------------------------------------------------------------------------------------------
# one run, in a worker process


_ROADS: dict[str, RingRoad] = {}


def _road(scenario: Scenario) -> RingRoad:
    """The road of a scenario's network, loaded once per worker process (the run sets the
    scenario's goal on it)."""
    key = str(scenario.network)
    if key not in _ROADS:
        _ROADS[key] = load_ring_road(scenario.network)
    return _ROADS[key]


def _apply_hook(hook: str | None, seed: int) -> None:
    for item in (hook or "").split(","):
        target, _, action = item.strip().partition(":")
        if not action or (target != "*" and int(target) != seed):
            continue
        if action == "raise":
            raise RuntimeError(f"injected failure (test hook {HOOK_ENV}) in seed {seed}")
        if action == "crash":
            os.kill(os.getpid(), signal.SIGKILL)
        if action == "hang":
            time.sleep(10**6)
        if action.startswith("sleep="):
            time.sleep(float(action[6:]))


def _peak_rss_mb() -> float:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _plain(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return ""
    return value


def _one_line(exc: BaseException) -> str:
    text = f"{type(exc).__name__}: {exc}" if not isinstance(exc, ConfigError | SimulationError) \
        else str(exc)
    text = " ".join(text.split())
    return text if len(text) <= MAX_ERROR_CHARS else text[:MAX_ERROR_CHARS - 3] + "..."


def execute(task: Task) -> dict[str, Any]:
    """Run one task in this process; a result dict (status ok or failed), never raises Exception.

    On success the run directory holds the runner's reports and ``batch.json``.
    """

    t0 = time.perf_counter()
    t_start = time.time()
    run_dir = Path(task.run_dir)
    private = run_dir.parent / f".{run_dir.name}.{os.getpid()}.staging"
    try:
        _apply_hook(task.hook, task.seed)
        road = _road(task.scenario)
        radii = road.lane_radii_m
        scenario = sample_scenario(task.scenario, task.seed, radii)
        check_against_road(scenario, radii)
        t_run0 = time.time()
        result = run(scenario, private, controller=task.controller, road=road,
                     command=list(task.command), batch=True)
        t_run1 = time.time()
        summary = {k: _plain(v) for k, v in result.summary.items()}
        out = {"status": "ok", "error": "", "summary": summary,
               "run_wall_s": time.perf_counter() - t0, "worker_peak_rss_mb": _peak_rss_mb()}
        sidecar = {"scenario": task.scenario.name, "base_hash": task.base_hash,
                   "seed": task.seed, "controller": task.controller, **out,
                   "worker_pid": os.getpid()}
        # unix times [s]: task received, runner.run() start and end, this file written
        sidecar["times_unix"] = [t_start, t_run0, t_run1, time.time()]
        write_json_atomic(private / SIDECAR, sidecar)
        with _deferred(signal.SIGTERM, signal.SIGINT):
            publish_dir(private, run_dir)
        return out
    except Exception as exc:  # recorded in runs.csv; the batch goes on
        return {"status": "failed", "error": _one_line(exc),
                "run_wall_s": time.perf_counter() - t0, "worker_peak_rss_mb": _peak_rss_mb()}
    finally:
        discard_dir(private)  # gone already when the run was published


def _on_sigterm(signum: int, frame: Any) -> None:
    raise SystemExit(128 + signum)  # unwinds the runner, which removes its staging directory


def _worker_main(conn: Connection, log: str) -> None:
    """A long-lived worker: runs tasks from ``conn`` one after another until told to stop.

    Its stdout and stderr (SUMO's warnings, which are also in each run's ``sumo/sumo.log``)
    go to ``log`` so that the progress bar stays readable.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and stops us
    fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    signal.signal(signal.SIGTERM, _on_sigterm)

    conn.send(("ready", os.getpid()))
    while True:
        try:
            task = conn.recv()
        except EOFError:
            return
        if task is None:
            return
        conn.send(execute(task))


# ---------------------------------------------------------------------------------------------
# executors

OnResult = Callable[[Task, dict[str, Any]], None]


def _make_executor(name: str, jobs: int, scheduler: str | None, out: Path) -> Any:
    if name == "dask":
        return DaskExecutor(jobs, scheduler)
    return LocalExecutor(jobs, out / WORKER_LOG)


def _failed(error: str, status: str = "failed") -> dict[str, Any]:
    return {"status": status, "error": error}


def _discard_staging(task: Task) -> None:
    run_dir = Path(task.run_dir)
    for pattern in (f".{run_dir.name}.*.staging", f"..{run_dir.name}.*.staging"):
        for p in run_dir.parent.glob(pattern):
            shutil.rmtree(p, ignore_errors=True)


class _Worker:
    def __init__(self, ctx: Any, log: Path) -> None:
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker_main, args=(child, str(log)), daemon=True,
                                name="afep-sumo-batch-worker")
        self.proc.start()
        child.close()
        self.ready = False
        self.task: Task | None = None
        self.started = 0.0

    def assign(self, task: Task) -> None:
        self.task = task
        self.started = time.monotonic()
        self.conn.send(task)

    def stop(self, grace_s: float) -> None:
        """Idle: ask to quit; busy: SIGTERM (the run unwinds); then SIGKILL after ``grace_s``."""
        if self.proc.is_alive():
            try:
                if self.task is None and self.ready:
                    self.conn.send(None)
                else:
                    self.proc.terminate()
            except OSError:
                self.proc.terminate()
        self.proc.join(grace_s)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join()
        self.conn.close()


def _context() -> Any:
    if "forkserver" in mp.get_all_start_methods():
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(["afep_sumo.app.batch", "afep_sumo.app.runner", "libsumo"])
        return ctx
    return mp.get_context("spawn")


def _death(proc: Any) -> str:
    code = proc.exitcode
    if code is not None and code < 0:
        with contextlib.suppress(ValueError):
            return f"worker process died during the run (killed by {signal.Signals(-code).name})"
    return f"worker process died during the run (exit code {code})"


class LocalExecutor:
    """Long-lived worker processes on this machine, one run at a time each."""

    def __init__(self, jobs: int, log: Path) -> None:
        self.jobs = jobs
        self.log = log

    def close(self) -> None:
        """Nothing to release: the workers end with :meth:`run`."""

    def run(self, tasks: Iterable[Task], on_result: OnResult) -> None:
        queue = deque(tasks)
        ctx = _context()
        workers = [_Worker(ctx, self.log) for _ in range(min(self.jobs, len(queue)))]
        news: deque[tuple[Task, dict[str, Any]]] = deque()  # results not yet handed on

        def assign() -> None:
            for w in workers:
                if w.ready and w.task is None and queue:
                    w.assign(queue.popleft())

        try:
            while queue or any(w.task is not None for w in workers):
                assign()
                now = time.monotonic()
                deadlines = [w.started + w.task.timeout_s for w in workers if w.task is not None]
                timeout = min([1.0] + [max(0.0, d - now) for d in deadlines])
                ready = set(wait([w.conn for w in workers] + [w.proc.sentinel for w in workers],
                                 timeout=timeout))
                alive = []
                for w in workers:
                    if not self._service(w, ready, lambda t, r: news.append((t, r))):
                        alive.append(w)
                    elif queue:  # gone (crashed or timed out): replace it while work remains
                        alive.append(_Worker(ctx, self.log))
                workers = alive
                assign()  # workers first, then the parent's bookkeeping (CSV writes)
                while news:
                    on_result(*news.popleft())
        finally:
            with _sigint_ignored():
                while news:
                    on_result(*news.popleft())
                for w in workers:  # results already sent are kept (after Ctrl-C, say)
                    if w.task is not None and w.conn.poll():
                        with contextlib.suppress(EOFError, OSError):
                            msg = w.conn.recv()
                            if isinstance(msg, dict):
                                task, w.task = w.task, None
                                on_result(task, msg)
                in_flight = [w.task for w in workers if w.task is not None]
                for w in workers:
                    w.stop(grace_s=3.0)
                for task in in_flight:
                    _discard_staging(task)

    @staticmethod
    def _service(w: _Worker, ready: set[Any], on_result: OnResult) -> bool:
        """Handle one worker's news; True when it is gone and must be replaced."""
        if w.conn in ready:
            try:
                msg = w.conn.recv()
            except (EOFError, OSError):
                msg = None
            if isinstance(msg, tuple) and msg and msg[0] == "ready":
                w.ready = True
                return False
            if isinstance(msg, dict) and w.task is not None:
                task, w.task = w.task, None
                on_result(task, msg)
                return False
        if w.proc.sentinel in ready or not w.proc.is_alive():
            w.proc.join()
            if w.task is None and not w.ready:
                raise SimulationError(f"a batch worker failed to start (exit code "
                                      f"{w.proc.exitcode})")
            if w.task is not None:
                task, w.task = w.task, None
                _discard_staging(task)
                on_result(task, _failed(_death(w.proc)))
            w.conn.close()
            return True
        if w.task is not None and time.monotonic() - w.started > w.task.timeout_s:
            task, w.task = w.task, None
            w.proc.kill()
            w.proc.join()
            w.conn.close()
            _discard_staging(task)
            on_result(task, _failed(f"exceeded the time limit of {task.timeout_s:g} s",
                                    "timeout"))
            return True
        return False


def _timeout_marker(task: Task) -> Path:
    run_dir = Path(task.run_dir)
    return run_dir.parent / f".{run_dir.name}.timeout"


def _expire(marker: Path) -> None:
    with contextlib.suppress(OSError):
        marker.parent.mkdir(parents=True, exist_ok=True)
        marker.write_text("timeout\n")
    os.kill(os.getpid(), signal.SIGKILL)


def dask_execute(task: Task) -> dict[str, Any]:
    """The dask task: :func:`execute` with a watchdog that kills the worker on timeout."""
    timer = threading.Timer(task.timeout_s, _expire, (_timeout_marker(task),))
    timer.daemon = True
    timer.start()
    try:
        return execute(task)
    finally:
        timer.cancel()


class DaskExecutor:
    """The same runs through dask.distributed (a loopback LocalCluster, or ``scheduler``)."""

    def __init__(self, jobs: int, scheduler: str | None) -> None:

        import dask  # deferred: optional extra [dask], heavy
        import distributed  # deferred: optional extra [dask], heavy

        self.cluster = None
        # a run that kills its worker is not retried elsewhere (recorded as failed instead)
        with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
            try:
                if scheduler is None:
                    self.cluster = distributed.LocalCluster(
                        n_workers=jobs, threads_per_worker=1, processes=True, host="127.0.0.1",
                        dashboard_address=None, silence_logs=logging.CRITICAL)
                    self.client = distributed.Client(self.cluster)
                else:
                    # dask's distributed.comm.timeouts.connect (30 s unless configured)
                    self.client = distributed.Client(scheduler)
            except (OSError, TimeoutError) as exc:
                raise ConfigError("--scheduler", scheduler or "local",
                                  f"cannot connect: {exc}") from None

    def run(self, tasks: Iterable[Task], on_result: OnResult) -> None:
        """Submit the runs a few at a time: never more in flight than worker threads.

        With ``allowed-failures = 0`` every task the scheduler has placed on a worker fails
        with it when it dies, also those only queued there behind the run that killed it. Small
        task groups are not queued on the scheduler (they are not "root-ish"), so submitting
        everything at once can put two runs on one worker; a run that crashes its worker then
        takes an innocent one with it (seen under load in ``test_dask_records_failures``).
        """
        import distributed  # deferred: optional extra [dask], heavy

        pending = deque(tasks)
        futures: dict[Any, Task] = {}
        completed = distributed.as_completed()

        def fill() -> None:
            slots = max(1, sum(self.client.nthreads().values()))
            while pending and len(futures) < slots:
                task = pending.popleft()
                future = self.client.submit(dask_execute, task, pure=False)
                futures[future] = task
                completed.add(future)

        try:
            fill()
            while futures:
                future = next(completed)
                task = futures.pop(future)
                try:
                    result = future.result()
                except distributed.KilledWorker:
                    marker = _timeout_marker(task)
                    if marker.exists():
                        marker.unlink(missing_ok=True)
                        result = _failed(f"exceeded the time limit of {task.timeout_s:g} s",
                                         "timeout")
                    else:
                        result = _failed("dask worker died during the run")
                    _discard_staging(task)
                except Exception as exc:
                    result = _failed(_one_line(exc))
                on_result(task, result)
                future.release()
                fill()
        finally:
            with _sigint_ignored(), contextlib.suppress(Exception):
                self.client.cancel(list(futures))

    def close(self) -> None:
        with _sigint_ignored():
            with contextlib.suppress(Exception):
                self.client.close()
            if self.cluster is not None:
                with contextlib.suppress(Exception):
                    self.cluster.close()
