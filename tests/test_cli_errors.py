"""The command line's answers to a newcomer's mistakes and to the operating system's failures.

Every one is tested in-process through ``main(argv)`` (exit code, one line on stderr, what was
written) except the signals, which need a process of their own. Unwritable and full file systems
are real where the machine allows (a read-only or tiny tmpfs mount, an immutable directory,
``chmod`` for a non-root user); each such case is skipped where it cannot be made.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pandas as pd
import pytest

from afep_sumo import __version__
from afep_sumo.app.cli import main
from afep_sumo.report.files import _host, remove_stale_staging, staging_dir

REPO = Path(__file__).resolve().parents[1]
CASE1 = REPO / "scenarios" / "case1.toml"
SHORT = ["--set", "simulation.duration_s=1", "--quiet"]


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def test_no_command_prints_usage_and_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: afep-sumo") and "run" in err and "batch" in err


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"afep-sumo {__version__}"


def test_bench_optimizers_help_explains_every_option(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench-optimizers", "--help"]) == 0
    out = capsys.readouterr().out
    for option in ("--seed", "--only", "--limit", "--repeats", "--problems", "--tol"):
        line = next(ln for ln in out.splitlines() if ln.strip().startswith(option))
        rest = out.split(line, 1)[1].splitlines()[0] if line.strip() == option else line
        assert len(rest.split()) > 1 or option in rest, (option, out)
    assert "seed of the repeats" in out


def test_bench_optimizers_prints_no_inf() -> None:
    from afep_sumo.app.bench_optimizers import _ms, _ratio

    assert _ms(float("inf")) == "target not reached" and _ms(1.234) == "1.23 ms"
    assert "inf" not in _ratio(float("inf")) and "nan" not in _ratio(float("nan"))


def test_plot_errors_carry_the_prefix(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plot", str(tmp_path)]) == 2
    assert _one_line(capsys.readouterr().err).startswith("afep-sumo: ")


@pytest.mark.parametrize("jobs", ["0", "100000"])
def test_jobs_bounded(jobs: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "b"
    assert main(["batch", str(CASE1), "--seeds", "0:1", "--jobs", jobs, "--out", str(out),
                 "--quiet"]) == 2
    line = _one_line(capsys.readouterr().err)
    assert "--jobs" in line and "must be in [1," in line
    assert not out.exists()


# --------------------------------------------------------------------------- unwritable --out


@contextlib.contextmanager
def _mounted(target: Path, options: str) -> Iterator[Path]:
    target.mkdir(parents=True, exist_ok=True)
    if shutil.which("mount") is None or subprocess.run(
            ["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(target)],
            capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here")
    try:
        yield target
    finally:
        subprocess.run(["umount", "-l", str(target)], capture_output=True)


@contextlib.contextmanager
def _unwritable(kind: str, tmp_path: Path) -> Iterator[Path]:
    """A directory nothing can be written in, of the given kind."""
    if kind == "read-only mount":
        with _mounted(tmp_path / "ro", "ro,size=1m") as d:
            yield d
    elif kind == "immutable":
        d = tmp_path / "immutable"
        d.mkdir()
        if shutil.which("chattr") is None or subprocess.run(
                ["chattr", "+i", str(d)], capture_output=True).returncode != 0:
            pytest.skip("chattr +i not possible here")
        try:
            yield d
        finally:
            subprocess.run(["chattr", "-i", str(d)], capture_output=True)
    else:  # permission denied for an ordinary user
        if os.geteuid() == 0:
            pytest.skip("root ignores directory permissions")
        d = tmp_path / "locked"
        d.mkdir()
        d.chmod(0o555)
        try:
            yield d
        finally:
            d.chmod(0o755)


KINDS = ["read-only mount", "immutable", "permission denied"]


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("command", ["run", "batch"])
def test_unwritable_out_is_one_line_exit_2(kind: str, command: str, tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    with _unwritable(kind, tmp_path) as locked:
        out = locked / "results" / "x"
        argv = (["run", str(CASE1), "--out", str(out), *SHORT] if command == "run" else
                ["batch", str(CASE1), "--seeds", "0:1", "--out", str(out), "--quiet"])
        assert main(argv) == 2
        line = _one_line(capsys.readouterr().err)
        assert line.startswith("afep-sumo: --out: ") and str(out) in line, line
        assert "cannot write" in line and ("Read-only" in line or "ermission" in line or
                                           "not permitted" in line), line
        assert not any(locked.iterdir())


def test_out_under_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "f").write_text("x")
    out = tmp_path / "f" / "run"
    assert main(["run", str(CASE1), "--out", str(out), *SHORT]) == 2
    line = _one_line(capsys.readouterr().err)
    assert "--out" in line and "is not a directory" in line


@pytest.mark.sumo
def test_disk_full_during_a_run_is_one_line_exit_1(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    with _mounted(tmp_path / "tiny", "size=512k") as disk:
        # fill the file system but for room for SUMO's inputs (the network copy, 58 kB, and the
        # routes): SUMO starts, and its outputs and the reports do not fit
        filler = disk / "filler"
        st = os.statvfs(disk)
        filler.write_bytes(b"\0" * (st.f_bavail * st.f_frsize - 96 * 1024))
        out = disk / "run"
        assert main(["run", str(CASE1), "--out", str(out), *SHORT]) == 1
        line = _one_line(capsys.readouterr().err)
        assert line.startswith("afep-sumo: ") and "No space left on device" in line, line
        assert str(disk) in line
        assert sorted(p.name for p in disk.iterdir()) == ["filler"]  # no staging left


# --------------------------------------------------------------------------- signals


def _cli(*args: str, env: dict[str, str] | None = None) -> subprocess.Popen[str]:
    full_env = {**os.environ, "PYTHONPATH": str(REPO), **(env or {})}
    return subprocess.Popen([sys.executable, "-m", "afep_sumo.app.cli", *args], env=full_env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for(pred: object, timeout: float = 60.0) -> None:
    t0 = time.monotonic()
    while not pred():  # type: ignore[operator]
        if time.monotonic() - t0 > timeout:
            raise AssertionError("timed out")
        time.sleep(0.05)


@pytest.mark.sumo
def test_sigterm_on_run_cleans_up_like_ctrl_c(tmp_path: Path) -> None:
    out = tmp_path / "case1"
    proc = _cli("run", str(CASE1), "--out", str(out), "--quiet",
                "--set", "simulation.duration_s=80000")
    _wait_for(lambda: any(p.name.endswith(".staging") for p in tmp_path.iterdir())
              and any(tmp_path.glob(".case1.*.staging/sumo/routes.rou.xml")))
    time.sleep(0.5)  # in the stepping loop
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert _one_line(err) == "afep-sumo: terminated by SIGTERM"
    assert list(tmp_path.iterdir()) == []


@pytest.mark.sumo
def test_sigterm_on_batch_keeps_finished_runs_and_leaves_no_staging(tmp_path: Path) -> None:
    out = tmp_path / "batch"
    proc = _cli("batch", str(CASE1), "--seeds", "0:4", "--jobs", "1", "--out", str(out),
                "--quiet", "--controller", "sumo", "--set", "simulation.duration_s=1",
                env={"AFEP_SUMO_BATCH_HOOK": "1:sleep=1000"})
    _wait_for(lambda: (out / "runs" / "case1" / "sumo" / "seed_0" / "batch.json").is_file())
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert err.strip().splitlines()[-1] == "afep-sumo: terminated by SIGTERM"
    runs = pd.read_csv(out / "runs.csv")
    assert runs.seed.tolist() == [0] and runs.status.tolist() == ["ok"]
    assert not list(out.rglob("*.staging"))


def test_stale_staging_of_a_killed_run_is_removed_by_the_next(tmp_path: Path) -> None:
    final = tmp_path / "case1"
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".case1.{_host()}-{dead.pid}.abc123.staging"
    (stale / "sumo").mkdir(parents=True)
    live = tmp_path / f".case1.{_host()}-{os.getpid()}.def456.staging"
    live.mkdir()
    other = tmp_path / ".case10.nohost-1.x.staging"  # another run directory's: not ours
    other.mkdir()
    fresh = staging_dir(final)
    assert not stale.exists() and live.exists() and other.exists() and fresh.exists()
    assert remove_stale_staging(final) == []


@pytest.mark.sumo
def test_a_run_removes_the_staging_a_killed_run_left(tmp_path: Path) -> None:
    out = tmp_path / "case1"
    proc = _cli("run", str(CASE1), "--out", str(out), "--quiet",
                "--set", "simulation.duration_s=80000")
    _wait_for(lambda: any(tmp_path.glob(".case1.*.staging/sumo/routes.rou.xml")))
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=60)
    assert len(list(tmp_path.glob(".case1.*.staging"))) == 1
    assert main(["run", str(CASE1), "--out", str(out), *SHORT]) == 0
    assert [p.name for p in tmp_path.iterdir()] == ["case1"]


# --------------------------------------------------------------------------- small contracts


@pytest.mark.sumo
def test_runs_csv_error_column_loads_as_strings(tmp_path: Path) -> None:
    out = tmp_path / "b"
    assert main(["batch", str(CASE1), "--seeds", "0:1", "--jobs", "1", "--out", str(out),
                 "--quiet", "--controller", "sumo", "--set", "simulation.duration_s=1"]) == 0
    runs = pd.read_csv(out / "runs.csv")
    assert pd.api.types.is_string_dtype(runs["error"]) and runs["error"].tolist() == ["none"]
    assert runs["status"].tolist() == ["ok"]


def test_relative_out_is_made_absolute_before_work_ships(tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    import argparse

    from afep_sumo.app import batch

    monkeypatch.chdir(tmp_path)
    parser = argparse.ArgumentParser()
    batch.add_arguments(parser)
    args = parser.parse_args([str(CASE1), "--seeds", "0:2", "--out", "rel/out"])
    tasks = batch.plan(args)
    assert args.out == tmp_path / "rel" / "out"
    assert all(Path(t.run_dir).is_absolute() and Path(t.run_dir).is_relative_to(args.out)
               for t in tasks)
    assert not (tmp_path / "rel").exists()  # planning writes nothing


def test_event_names_one_set() -> None:
    """The controller's manoeuvre events and the observed lane switch have distinct names,
    and the controller uses no other synonym."""
    from afep_sumo.report.metrics import MANOEUVRE_END, MANOEUVRE_START
    from tests.test_controller import _loop

    assert {MANOEUVRE_START, MANOEUVRE_END}.isdisjoint({"lane_change_start", "lane_change_end"})
    _, ctl, _ = _loop({"SV": (1, 0.0, 5.0), "PV": (1, 12.0, 2.0)}, 30.0)
    kinds = {e["event"] for e in ctl.log.events}
    assert {MANOEUVRE_START, MANOEUVRE_END} <= kinds
    assert kinds <= {"trigger", "plan", "fallback", MANOEUVRE_START, MANOEUVRE_END, "abort",
                     "emergency", "emergency_end"}


def test_plot_into_a_read_only_run_directory(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("matplotlib")
    with _mounted(tmp_path / "ro", "size=1m") as disk:
        run = disk / "run"
        run.mkdir()
        (run / "trace.csv").write_text("time_s\n0\n")
        (run / "summary.csv").write_text("scenario\ncase1\n")
        if subprocess.run(["mount", "-o", "remount,ro", str(disk)],
                          capture_output=True).returncode != 0:
            pytest.skip("cannot remount read-only")
        assert main(["plot", str(run)]) == 2
        line = _one_line(capsys.readouterr().err)
        assert line == f"afep-sumo: plot: {run}: cannot write in {run}: Read-only file system"
        assert sorted(p.name for p in run.iterdir()) == ["summary.csv", "trace.csv"]


def test_out_that_is_a_file_is_bad_input(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "results"
    target.write_text("not a directory")
    assert main(["run", str(CASE1), "--out", str(target), *SHORT]) == 2
    line = _one_line(capsys.readouterr().err)
    assert "--out" in line and str(target) in line and "exists and is not a directory" in line
    assert target.read_text() == "not a directory"


def test_gui_without_a_display_is_bad_input(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    if not sys.platform.startswith("linux"):
        pytest.skip("the display check is for Linux")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["run", str(CASE1), "--gui", "--out", str(tmp_path / "o"), *SHORT]) == 2
    assert "--gui" in _one_line(capsys.readouterr().err)
    assert not (tmp_path / "o").exists()


def test_a_random_scenario_that_cannot_be_placed_is_bad_input(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # 400 HDVs do not fit on the 2 x 420 m of the ring: refused before SUMO starts
    f = tmp_path / "crowd.toml"
    f.write_text(CASE1.read_text() + "\n[random.hdv]\ncount = 400\nspeed_mps = 3.0\n")
    assert main(["run", str(f), "--out", str(tmp_path / "o"), *SHORT]) == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith(f"afep-sumo: {f}: random: ") and "no free place" in line
    assert not (tmp_path / "o").exists()


def test_main_from_a_thread_other_than_the_main_one(tmp_path: Path) -> None:
    # a tool calling main() from a worker thread: no SIGTERM handler (signal.signal would
    # raise there), the command runs
    import json
    import threading

    codes: list[object] = []
    out = tmp_path / "schema.json"
    th = threading.Thread(target=lambda: codes.append(main(["schema", "--out", str(out)])))
    th.start()
    th.join()
    assert codes == [0]
    assert json.loads(out.read_text())["type"] == "object"


def test_run_out_that_holds_other_files_is_refused(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    """A run replaces its whole directory: one that is not a previous run's (a user's data, the
    repository's results/ with its reference CSVs) is refused, nothing touched."""
    out = tmp_path / "mine"
    (out / "data").mkdir(parents=True)
    (out / "data" / "thesis.tex").write_text("keep me")
    assert main(["run", str(CASE1), "--out", str(out), *SHORT]) == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith(f"afep-sumo: --out: {out}: exists and is not a run directory"), line
    assert [p.name for p in out.rglob("*")] == ["data", "thesis.tex"]
    assert (out / "data" / "thesis.tex").read_text() == "keep me"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine"]  # no staging left


@pytest.mark.sumo
def test_run_out_replaces_a_previous_run_or_fills_an_empty_directory(tmp_path: Path) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["run", str(CASE1), "--out", str(empty), *SHORT]) == 0
    assert (empty / "run.json").is_file()
    (empty / "note.txt").write_text("a file inside a run directory goes with the run")
    assert main(["run", str(CASE1), "--out", str(empty), *SHORT]) == 0
    assert (empty / "run.json").is_file() and not (empty / "note.txt").exists()


@pytest.mark.parametrize("out", [".", "", "..", "{cwd}"])
def test_run_out_that_is_the_working_directory_is_refused(
        out: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    here = tmp_path / "work"
    here.mkdir()
    (here / "run.json").write_text("{}")  # even one that looks like a run directory
    monkeypatch.chdir(here)
    out = out.format(cwd=here)
    assert main(["run", str(CASE1), "--out", out, *SHORT]) == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith("afep-sumo: --out: ") and "is the working directory" in line, line
    assert sorted(p.name for p in here.iterdir()) == ["run.json"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["work"]


@pytest.mark.sumo
def test_the_run_api_refuses_a_directory_it_would_wipe(tmp_path: Path) -> None:
    from afep_sumo.app.runner import run
    from afep_sumo.errors import ConfigError
    from afep_sumo.scenario.config import load_scenario

    out = tmp_path / "mine"
    out.mkdir()
    (out / "keep.csv").write_text("1\n")
    with pytest.raises(ConfigError, match="out_dir: .*not a run directory"):
        run(load_scenario(CASE1, ["simulation.duration_s=1"]), out)
    assert (out / "keep.csv").read_text() == "1\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine"]  # its staging removed


def test_schema_out_that_is_a_directory_is_bad_input(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    d = tmp_path / "emptyd"
    d.mkdir()
    assert main(["schema", "--out", str(d)]) == 2
    line = _one_line(capsys.readouterr().err)
    assert line == f"afep-sumo: --out: {d}: is a directory; name the file to write", line
    assert not any(d.iterdir()) and sorted(p.name for p in tmp_path.iterdir()) == ["emptyd"]


def test_build_net_out_that_is_a_file_is_bad_input(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "afile"
    f.write_text("x")
    assert main(["build-net", "--out", str(f)]) == 2
    line = _one_line(capsys.readouterr().err)
    assert line == f"afep-sumo: --out: {f}: exists and is not a directory", line
    assert f.read_text() == "x"


@pytest.mark.parametrize("dump", [True, False])
def test_a_set_value_the_road_refuses_is_named_after_the_set(
        dump: bool, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """What needs the road (a lane that exists) is checked before --dump-config prints the
    scenario, and the problem is named after the --set that gave the value."""
    out = tmp_path / "r"
    argv = ["run", str(CASE1), "--set", "vehicles.PV.lane=3", "--out", str(out), *SHORT]
    assert main(argv + (["--dump-config"] if dump else [])) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert _one_line(captured.err) == (
        "afep-sumo: --set: vehicles.PV.lane=3: lane 3 does not exist (the network has lanes 1-2)")
    assert not out.exists()
    # the same problem in the file itself is the file's
    bad = tmp_path / "bad.toml"
    bad.write_text(CASE1.read_text().replace("lane = 2", "lane = 3", 1))
    assert main(["run", str(bad), "--dump-config"]) == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith(f"afep-sumo: {bad}: vehicles.") and "lane 3 does not exist" in line


def test_a_batch_names_the_set_the_road_refuses(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "b"
    assert main(["batch", str(CASE1), "--seeds", "0:1", "--set", "vehicles.PV.lane=3",
                 "--out", str(out), "--quiet"]) == 2
    assert _one_line(capsys.readouterr().err) == (
        "afep-sumo: --set: vehicles.PV.lane=3: lane 3 does not exist (the network has lanes 1-2)")
    assert not out.exists()
