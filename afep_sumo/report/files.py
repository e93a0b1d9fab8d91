"""Report files with a fixed schema, written atomically.

Every file is written to a temporary name in its directory and renamed into place, and a run
directory is assembled in a staging directory that replaces the old one only when complete, so
an interrupted run never leaves a half-written CSV. Floats use one fixed format.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
import tempfile
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from afep_sumo.atomic import current_umask, with_path, write_text_atomic
from afep_sumo.errors import ConfigError

__all__ = ["with_path", "write_text_atomic"]  # re-exported: the report writers' names

SCHEMA_VERSION = 1
FLOAT_FORMAT = "%.7g"

#: summary.csv columns (the product brief's, then the product's additions), in order.
SUMMARY_COLUMNS: tuple[str, ...] = (
    "scenario", "seed", "controller", "collisions", "lane_change_start_s", "n_lane_changes",
    "min_gap_m", "min_ttc_s", "max_abs_lat_accel_mps2", "max_abs_lat_jerk_mps3",
    "max_abs_yaw_rate_radps", "max_abs_slip_deg", "max_abs_steer_deg",
    "max_abs_steer_manoeuvre_deg", "limit_violations", "mean_speed_mps", "n_plans",
    "n_fallbacks", "plan_time_median_ms", "plan_time_max_ms", "sim_time_s", "wall_time_s",
    "real_time_factor",
    # additions
    "lane_change_end_s", "collisions_sumo", "min_ttc_ssm_s", "max_abs_accel_mps2",
    "final_lane", "controller_step_median_us", "scenario_hash", "schema_version",
    # issue 10: emergencies apart from comfort-limit violations; the first lane change's
    # planned duration beside the shortest the limits allow
    "n_emergencies", "limit_violations_outside_emergency", "lc_duration_planned_s",
    "lc_duration_shortest_s",
    # how far the ego's body went over the road's edge (0: never)
    "max_road_excursion_m",
)

#: events.csv columns.
EVENT_COLUMNS: tuple[str, ...] = (
    "time_s", "vehicle", "event", "other", "target_lane", "cost", "iterations", "evaluations",
    "status", "reason", "duration_s", "shortest_duration_s", "end_speed_mps", "ramp_delay",
    "on_bound",
)


def csv_text(frame: pd.DataFrame) -> str:
    return frame.to_csv(index=False, float_format=FLOAT_FORMAT, lineterminator="\n")


def write_csv_atomic(path: Path, frame: pd.DataFrame) -> None:
    write_text_atomic(path, csv_text(frame))


def write_json_atomic(path: Path, data: Mapping[str, Any]) -> None:
    write_text_atomic(path, json.dumps(data, indent=2, sort_keys=True, default=str) + "\n")


def trace_path(run_dir: Path) -> Path:
    """A run's trace: ``trace.csv`` or ``trace.csv.gz`` (``[output] compress``); the plain
    name when neither exists."""
    run_dir = Path(run_dir)
    gz = run_dir / "trace.csv.gz"
    return gz if gz.is_file() and not (run_dir / "trace.csv").is_file() else run_dir / "trace.csv"


def rows_frame(rows: Iterable[Mapping[str, Any]], columns: Sequence[str]) -> pd.DataFrame:
    """A frame with exactly these columns (missing values empty), from dict rows."""
    frame = pd.DataFrame(list(rows), columns=list(columns))
    return frame


#: A staging directory is named ``.<final>.<host>-<pid>.<random>.staging``.
_STAGING_RE = re.compile(r"^\.(?P<final>.+)\.(?P<host>[^.]*)-(?P<pid>\d+)\.[^.]+\.staging$")
#: Staging directories without a known live owner are removed once older than this [s].
STALE_STAGING_S = 24 * 3600.0


def _host() -> str:
    return re.sub(r"[^A-Za-z0-9_-]", "_", socket.gethostname())[:40] or "host"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_staging(final: Path) -> list[Path]:
    """Remove the staging (and ``.old-``) directories of ``final`` left by killed runs.

    One is stale when its owner process (named in it) is gone from this host; one of another
    host, or of the old unnamed form, when it is older than :data:`STALE_STAGING_S`. A live
    run's staging directory is never touched. Returns what was removed.
    """
    final = Path(final)
    parent = final.parent
    removed: list[Path] = []
    if not parent.is_dir():
        return removed
    host = _host()
    now = time.time()
    for p in parent.glob(f".{glob_escape(final.name)}.*"):
        name = p.name
        if not p.is_dir() or not (name.endswith(".staging") or f".{final.name}.old-" in name):
            continue
        m = _STAGING_RE.match(name)
        if m is not None and m["final"] == final.name and m["host"] == host:
            stale = not _alive(int(m["pid"]))
        elif ".old-" in name and name.rsplit("-", 1)[-1].isdigit():
            stale = not _alive(int(name.rsplit("-", 1)[-1]))
        else:
            try:
                stale = now - p.stat().st_mtime > STALE_STAGING_S
            except OSError:
                continue
        if stale:
            shutil.rmtree(p, ignore_errors=True)
            removed.append(p)
    return removed


def glob_escape(name: str) -> str:
    return re.sub(r"([*?\[])", r"[\1]", name)


def staging_dir(final: Path) -> Path:
    """A fresh staging directory beside ``final`` (same filesystem, so the swap is a rename).

    Staging directories that killed runs left beside ``final`` are removed first.
    """
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_staging(final)
    staging = Path(tempfile.mkdtemp(prefix=f".{final.name}.{_host()}-{os.getpid()}.",
                                    suffix=".staging", dir=final.parent))
    staging.chmod(0o777 & ~current_umask())
    return staging


#: The file that marks a directory as a run directory (:func:`check_run_dir`).
RUN_MARKER = "run.json"


def publish_dir(staging: Path, final: Path) -> None:
    """Replace ``final`` by the complete ``staging`` directory (old contents removed).

    Only a run directory is ever replaced: ConfigError (:func:`check_replaceable`) for any other
    ``final``, whoever the caller; the command line refuses the same up front."""
    final = Path(final)
    check_replaceable("out_dir", final)
    old = None
    if final.exists():
        old = final.parent / f".{final.name}.old-{os.getpid()}"
        if old.exists():
            shutil.rmtree(old)
        os.replace(final, old)
    os.replace(staging, final)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def check_run_dir(option: str, out: Path) -> None:
    """Refuse (ConfigError, exit 2), before a run starts, a run directory that cannot be
    written (:func:`check_writable_dir`) or must not be replaced (:func:`check_replaceable`)."""
    check_writable_dir(option, out)
    check_replaceable(option, out)


def check_replaceable(option: str, out: Path) -> None:
    """Refuse (ConfigError) a directory that a run must not replace.

    A run replaces its whole directory (:func:`publish_dir`), so ``out`` must be new, an empty
    directory or a previous run directory (one holding :data:`RUN_MARKER`); never the working
    directory or one that contains it.
    """
    out = Path(out)
    here = Path.cwd().resolve()
    where = out.resolve()
    if where == here or where in here.parents:
        raise ConfigError(option, str(out), "is the working directory or contains it; a run "
                                            "replaces its whole directory: name a new one")
    if out.is_dir() and not (out / RUN_MARKER).is_file() and any(out.iterdir()):
        raise ConfigError(option, str(out), f"exists and is not a run directory (no "
                                            f"{RUN_MARKER}); a run replaces its whole "
                                            f"directory: name a new one or empty it")


def discard_dir(staging: Path) -> None:
    shutil.rmtree(staging, ignore_errors=True)


def check_writable_dir(option: str, out: Path) -> None:
    """Refuse (ConfigError, exit 2) an output directory that cannot be created or written.

    Creates nothing that stays: the directories it had to make to try are removed again.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(option, str(out), "exists and is not a directory")
    probe = out if out.is_dir() else next((p for p in out.parents if p.exists()), Path("."))
    if not probe.is_dir():
        raise ConfigError(option, str(out), f"{probe} is not a directory")
    try:  # a real write: os.access says "denied" for a read-only mount, "allowed" for root
        fd, name = tempfile.mkstemp(prefix=".afep-sumo-probe.", dir=probe)
        os.close(fd)
        os.unlink(name)
    except OSError as exc:
        raise ConfigError(option, str(out), f"cannot write in {probe}: "
                          f"{exc.strerror or exc}") from None
