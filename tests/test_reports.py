"""Report files: atomic writes that lose nothing on failure, staging directories of killed runs.

No SUMO: the writers and the staging clean-up on files made by hand.
"""

from __future__ import annotations

import errno
import gzip
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from afep_sumo import atomic
from afep_sumo.errors import ConfigError
from afep_sumo.report import files as reports
from afep_sumo.report.files import (
    publish_dir,
    remove_stale_staging,
    staging_dir,
    with_path,
    write_text_atomic,
)


def _leftovers(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir() if p.name.endswith(".tmp"))


def test_a_failed_write_names_the_file_and_leaves_no_temp_file(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    target = tmp_path / "summary.csv"
    target.write_text("old\n")

    def disk_full(fd: int, mode: int) -> None:  # what write() gives on a full disk: no name
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(atomic.os, "fchmod", disk_full)
    with pytest.raises(OSError) as info:
        write_text_atomic(target, "new\n")
    assert info.value.errno == errno.ENOSPC and info.value.filename == str(target)
    assert target.read_text() == "old\n"  # the old file whole
    assert _leftovers(tmp_path) == []


def test_an_interrupted_write_leaves_the_old_file_and_no_temp_file(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    target = tmp_path / "runs.csv"
    target.write_text("old\n")

    def interrupted(src: str, dst: str) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(atomic.os, "replace", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_text_atomic(target, "new\n")
    assert target.read_text() == "old\n" and _leftovers(tmp_path) == []


def test_a_write_onto_a_directory_keeps_its_own_names(tmp_path: Path) -> None:
    (tmp_path / "trace.csv").mkdir()
    (tmp_path / "trace.csv" / "x").write_text("")
    with pytest.raises(OSError) as info:
        write_text_atomic(tmp_path / "trace.csv", "a\n")
    assert info.value.filename2 == str(tmp_path / "trace.csv")  # os.replace's own names
    assert _leftovers(tmp_path) == []


def test_with_path() -> None:
    named = OSError(errno.EACCES, "Permission denied", "/a")
    assert with_path(named, "/b") is named
    bare = OSError("no errno")
    assert with_path(bare, "/b") is bare
    got = with_path(OSError(errno.ENOSPC, ""), "/b")
    assert (got.errno, got.strerror, got.filename) == (errno.ENOSPC, os.strerror(errno.ENOSPC),
                                                       "/b")


def test_compressed_reports_are_reproducible(tmp_path: Path) -> None:
    write_text_atomic(tmp_path / "a.csv.gz", "x,y\n1,2\n")
    data = (tmp_path / "a.csv.gz").read_bytes()
    assert data[4:8] == bytes(4)  # no time stamp in the gzip header: same text, same bytes
    assert gzip.decompress(data) == b"x,y\n1,2\n"
    assert (tmp_path / "a.csv.gz").stat().st_mode & 0o777 == 0o666 & ~atomic.current_umask()


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_stale_staging_directories_removed_live_ones_kept(tmp_path: Path) -> None:
    final = tmp_path / "seed_[3]"  # a glob character in the name is matched literally
    host = reports._host()
    dead, live = _dead_pid(), os.getpid()
    made = {
        "dead": tmp_path / f".{final.name}.{host}-{dead}.abc.staging",
        "live": tmp_path / f".{final.name}.{host}-{live}.def.staging",
        "old_dead": tmp_path / f".{final.name}.old-{dead}",
        "old_live": tmp_path / f".{final.name}.old-{live}",
        "other_host_old": tmp_path / f".{final.name}.elsewhere-{live}.ghi.staging",
        "other_host_new": tmp_path / f".{final.name}.elsewhere-{dead}.jkl.staging",
        "unnamed_old": tmp_path / f".{final.name}.xyz.staging",
        "not_staging": tmp_path / f".{final.name}.keep",
        "other_final": tmp_path / f".seed_4.{host}-{dead}.abc.staging",
    }
    for p in made.values():
        p.mkdir()
    (tmp_path / f".{final.name}.{host}-{dead}.file.staging").write_text("")  # not a directory
    day_ago = time.time() - reports.STALE_STAGING_S - 60
    for key in ("other_host_old", "unnamed_old"):
        os.utime(made[key], (day_ago, day_ago))
    removed = remove_stale_staging(final)
    gone = {"dead", "old_dead", "other_host_old", "unnamed_old"}
    assert sorted(removed) == sorted(made[k] for k in gone)
    for key, p in made.items():
        assert p.exists() == (key not in gone), key
    assert (tmp_path / f".{final.name}.{host}-{dead}.file.staging").is_file()
    assert remove_stale_staging(tmp_path / "missing" / "seed_0") == []


def test_a_staging_of_another_users_live_process_is_kept(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    final = tmp_path / "seed_0"
    staging = tmp_path / f".seed_0.{reports._host()}-12345.abc.staging"
    staging.mkdir()

    def not_ours(pid: int, sig: int) -> None:
        raise PermissionError(errno.EPERM, "Operation not permitted")

    monkeypatch.setattr(reports.os, "kill", not_ours)
    assert remove_stale_staging(final) == [] and staging.is_dir()


def test_publish_replaces_the_old_directory_whole(tmp_path: Path) -> None:
    final = tmp_path / "run"
    final.mkdir()
    (final / "old.csv").write_text("old")
    (final / "run.json").write_text("{}")  # a previous run's: only a run directory is replaced
    leftover = tmp_path / f".run.old-{os.getpid()}"  # of an earlier publish killed midway
    leftover.mkdir()
    (leftover / "x").write_text("")
    staging = staging_dir(final)
    assert staging.parent == tmp_path and staging.name.endswith(".staging")
    (staging / "summary.csv").write_text("new")
    publish_dir(staging, final)
    assert sorted(p.name for p in final.iterdir()) == ["summary.csv"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_publish_never_replaces_a_directory_that_is_not_a_runs(tmp_path: Path) -> None:
    """The mechanism itself refuses (whoever calls it): a run replaces only a run directory."""
    final = tmp_path / "mine"
    final.mkdir()
    (final / "thesis.tex").write_text("keep")
    staging = staging_dir(final)
    (staging / "summary.csv").write_text("new")
    with pytest.raises(ConfigError, match="not a run directory"):
        publish_dir(staging, final)
    assert [p.name for p in final.iterdir()] == ["thesis.tex"]
    assert (staging / "summary.csv").is_file()  # the caller's to discard
    empty = tmp_path / "empty"
    empty.mkdir()
    publish_dir(staging, empty)
    assert [p.name for p in empty.iterdir()] == ["summary.csv"]
