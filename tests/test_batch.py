"""``afep-sumo batch`` on real SUMO: tables, determinism, failures, interruption, resume, dask."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.stats import binomtest

from afep_sumo.app import batch
from afep_sumo.app.batch import aggregate, aggregate_columns, run_columns
from afep_sumo.app.cli import main
from afep_sumo.report.files import SUMMARY_COLUMNS, trace_path
from afep_sumo.report.stats import wilson_interval
from afep_sumo.scenario.config import load_scenario
from afep_sumo.scenario.randomize import sample_scenario
from afep_sumo.sim.road import load_road

REPO = Path(__file__).resolve().parents[1]
RANDOM_TRAFFIC = REPO / "scenarios" / "random_traffic.toml"
CASE1 = REPO / "scenarios" / "case1.toml"
#: Controllers the batch is tested with. Add "afep" here once the AFEP controller runs.
CONTROLLERS_UNDER_TEST = ("sumo", "afep")
#: Columns that measure time or memory, not the simulation: they differ between repeats.
TIMING = ("run_wall_s", "worker_peak_rss_mb", "wall_time_s", "real_time_factor",
          "plan_time_median_ms", "plan_time_max_ms", "controller_step_median_us")



def _scenario(tmp_path: Path, source: Path, duration_s: float) -> Path:
    """A copy of a shipped scenario with a short duration (tests stay fast)."""
    text = source.read_text().replace("duration_s = 60.0", f"duration_s = {duration_s}")
    text = text.replace("duration_s = 40.0", f"duration_s = {duration_s}")
    path = tmp_path / source.name
    path.write_text(text)
    return path


def _batch(*args: str) -> int:
    """A batch whose runs also write their traces (the batch default writes none)."""
    outputs = [] if "--outputs" in args else ["--outputs", "trace,ssm"]
    return main(["batch", *args, *outputs, "--quiet"])


def _stable(runs: pd.DataFrame) -> pd.DataFrame:
    return runs.drop(columns=list(TIMING))


@pytest.fixture(scope="module")
def two_workers(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp("batch")
    scenario = _scenario(tmp, RANDOM_TRAFFIC, 3.0)
    out = tmp / "two"
    assert _batch(str(scenario), "--seeds", "0:4", "--controller", "sumo", "--jobs", "2",
                  "--out", str(out)) == 0
    return scenario, out


@pytest.mark.sumo
def test_one_row_per_run_sorted_with_the_run_summaries(two_workers: tuple[Path, Path]) -> None:
    scenario_file, out = two_workers
    runs = pd.read_csv(out / "runs.csv", keep_default_na=False)
    assert list(runs.columns) == list(run_columns())
    assert set(SUMMARY_COLUMNS) <= set(runs.columns)
    assert list(runs.seed) == [0, 1, 2, 3]
    assert set(runs.status) == {"ok"} and set(runs.scenario) == {"random_traffic"}
    base = load_scenario(scenario_file)
    radii = tuple(load_road(base.network).lane_radii_m)
    for row in runs.itertuples():
        run_dir = out / row.run_dir
        assert run_dir == out / "runs" / "random_traffic" / "sumo" / f"seed_{row.seed}"
        summary = pd.read_csv(run_dir / "summary.csv", keep_default_na=False).iloc[0]
        for col in SUMMARY_COLUMNS:  # runs.csv carries the run's own summary, unchanged
            assert str(summary[col]) == str(getattr(row, col)), col
        # the run is the scenario sampled from its seed: same vehicles, same hash
        sampled = sample_scenario(base, row.seed, radii)
        trace = pd.read_csv(trace_path(run_dir))
        assert trace.vehicle.nunique() == len(sampled.vehicles)
        assert row.scenario_hash == sampled.digest()
        assert row.base_hash == base.digest()
    # the seeds drew different traffic
    assert len({len(pd.read_csv(trace_path(out / d))) for d in runs.run_dir}) > 1
    agg = pd.read_csv(out / "aggregate.csv")
    assert list(agg.columns) == list(aggregate_columns()) and len(agg) == 1
    assert agg.runs[0] == 4 and agg.ok[0] == 4


@pytest.mark.sumo
def test_one_worker_gives_the_same_results(two_workers: tuple[Path, Path],
                                           tmp_path: Path) -> None:
    scenario, two = two_workers
    one = tmp_path / "one"
    assert _batch(str(scenario), "--seeds", "0:4", "--controller", "sumo", "--jobs", "1",
                  "--out", str(one)) == 0
    a = pd.read_csv(one / "runs.csv", keep_default_na=False)
    b = pd.read_csv(two / "runs.csv", keep_default_na=False)
    pd.testing.assert_frame_equal(_stable(a), _stable(b))
    for d in a.run_dir:
        assert trace_path(one / d).read_bytes() == trace_path(two / d).read_bytes()
    assert (one / "aggregate.csv").read_bytes() == (two / "aggregate.csv").read_bytes()


def test_aggregate_rates_percentiles_and_wilson_interval() -> None:
    rows = []
    for seed in range(10):
        rows.append({"scenario": "s", "controller": "c", "seed": seed, "status": "ok",
                     "collisions": int(seed in (1, 2)), "collisions_sumo": int(seed == 3),
                     "n_lane_changes": int(seed < 6), "limit_violations": 3 * (seed % 2),
                     "min_gap_m": float(seed), "min_ttc_s": np.nan if seed < 5 else seed,
                     "max_abs_lat_accel_mps2": 1.0, "max_abs_lat_jerk_mps3": 2.0,
                     "mean_speed_mps": 5.0, "plan_time_median_ms": np.nan})
    rows.append({"scenario": "s", "controller": "c", "seed": 10, "status": "failed"})
    rows.append({"scenario": "s", "controller": "c", "seed": 11, "status": "timeout"})
    agg = aggregate(pd.DataFrame(rows)).iloc[0]
    assert (agg.runs, agg.ok, agg.failed, agg.timeout) == (12, 10, 1, 1)
    assert agg.collision_rate == pytest.approx(0.3)
    ci = binomtest(3, 10).proportion_ci(confidence_level=0.95, method="wilson")
    assert (agg.collision_rate_ci95_lo, agg.collision_rate_ci95_hi) == pytest.approx(
        (ci.low, ci.high), abs=1e-12)
    assert agg.lane_change_success_rate == pytest.approx(3 / 10)  # seeds 0, 4, 5
    assert agg.limit_violation_rate == pytest.approx(0.5)
    assert agg.min_gap_m_median == pytest.approx(4.5)
    assert agg.min_gap_m_p05 == pytest.approx(np.percentile(np.arange(10.0), 5))
    assert agg.min_ttc_s_median == pytest.approx(7.0)  # empty values ignored
    assert np.isnan(agg.plan_time_median_ms_p95)
    assert wilson_interval(0, 4)[1] == pytest.approx(
        binomtest(0, 4).proportion_ci(method="wilson").high)


@pytest.mark.slow
@pytest.mark.sumo
def test_failures_are_recorded_and_resume_reruns_only_them(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # The limit is wall time: 2 s with runs of 2 s simulated failed the good runs too at a
    # load of 10 on 2 cores (the flaky protocol, rounds 9 and 10 of 20). Runs of 0.5 s and a
    # 4 s limit: only the hanging run should reach it (the limit is also the test's cost).
    scenario = _scenario(tmp_path, CASE1, 0.5)
    out = tmp_path / "out"
    args = [str(scenario), "--seeds", "0:5", "--controller", "sumo", "--jobs", "2", "--out",
            str(out)]
    monkeypatch.setenv("AFEP_SUMO_BATCH_HOOK", "1:raise,2:crash,3:hang")
    assert _batch(*args, "--timeout", "4") == 1
    runs = pd.read_csv(out / "runs.csv", keep_default_na=False).set_index("seed")
    assert list(runs.status) == ["ok", "failed", "failed", "timeout", "ok"]
    assert "injected failure" in runs.error[1]
    assert "killed by SIGKILL" in runs.error[2]
    assert "time limit of 4 s" in runs.error[3]
    assert runs.run_dir[1] == "" and runs.collisions[1] == ""
    runs_dir = out / "runs" / "case1" / "sumo"
    assert sorted(p.name for p in runs_dir.iterdir()) == ["seed_0", "seed_4"]  # no leftovers
    agg = pd.read_csv(out / "aggregate.csv").iloc[0]
    assert (agg.runs, agg.ok, agg.failed, agg.timeout) == (5, 2, 2, 1)

    monkeypatch.delenv("AFEP_SUMO_BATCH_HOOK")
    before = {s: (runs_dir / f"seed_{s}" / "summary.csv").stat() for s in (0, 4)}
    assert _batch(*args, "--resume") == 0
    runs = pd.read_csv(out / "runs.csv", keep_default_na=False)
    assert list(runs.status) == ["ok"] * 5
    for s, st in before.items():
        now = (runs_dir / f"seed_{s}" / "summary.csv").stat()
        assert (now.st_ino, now.st_mtime_ns) == (st.st_ino, st.st_mtime_ns)


@pytest.mark.slow
@pytest.mark.sumo
def test_interrupt_keeps_finished_runs_and_resume_finishes(tmp_path: Path) -> None:
    scenario = _scenario(tmp_path, CASE1, 2.0)
    out = tmp_path / "out"
    args = ["batch", str(scenario), "--seeds", "0:6", "--controller", "sumo", "--jobs", "2",
            "--out", str(out)]
    # seed 0 finishes at once; the others wait 30 s first, so the batch is surely still running
    # when the test (which may itself be descheduled for seconds on a loaded machine) sees seed
    # 0 and presses Ctrl-C (with equal runs, the batch sometimes finished first: exit 0)
    env = dict(os.environ, AFEP_SUMO_BATCH_HOOK=",".join(f"{s}:sleep=30" for s in range(1, 6)))
    # SIGINT at its default in the child: a suite started in the background (`make test &`,
    # nohup) has it ignored, and the child would inherit that and never be interrupted
    proc = subprocess.Popen([sys.executable, "-m", "afep_sumo.app.cli", *args], env=env,
                            stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    first = out / "runs" / "case1" / "sumo" / "seed_0" / "batch.json"
    deadline = time.monotonic() + 60
    while not first.exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert first.exists() and proc.poll() is None, "the batch was meant to be running here"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err
    runs = pd.read_csv(out / "runs.csv", keep_default_na=False)
    assert len(runs) < 6 and set(runs.status) <= {"ok"}
    runs_dir = out / "runs" / "case1" / "sumo"
    finished = sorted(p.name for p in runs_dir.iterdir())
    assert "seed_0" in finished
    # every directory is a complete run (no staging left); a run that completed while the
    # batch was stopping may have its directory without its row yet: resume adopts it
    assert {f"seed_{s}" for s in runs.seed} <= set(finished)
    for d in finished:
        assert d.startswith("seed_") and (runs_dir / d / "batch.json").is_file()
        assert (runs_dir / d / "summary.csv").is_file()
    assert not [p for p in out.rglob("*.tmp")]
    before = {d: (runs_dir / d / "summary.csv").stat() for d in finished}

    assert main([*args, "--resume", "--quiet"]) == 0
    runs = pd.read_csv(out / "runs.csv", keep_default_na=False)
    assert list(runs.seed) == list(range(6)) and set(runs.status) == {"ok"}
    for d, st in before.items():
        now = (runs_dir / d / "summary.csv").stat()
        assert (now.st_ino, now.st_mtime_ns) == (st.st_ino, st.st_mtime_ns), d


@pytest.mark.slow
@pytest.mark.sumo
def test_dask_gives_the_same_results(two_workers: tuple[Path, Path], tmp_path: Path) -> None:
    pytest.importorskip("distributed")
    scenario, local = two_workers
    out = tmp_path / "dask"
    assert _batch(str(scenario), "--seeds", "0:4", "--controller", "sumo", "--jobs", "2",
                  "--executor", "dask", "--out", str(out)) == 0
    a = pd.read_csv(out / "runs.csv", keep_default_na=False)
    b = pd.read_csv(local / "runs.csv", keep_default_na=False)
    pd.testing.assert_frame_equal(_stable(a), _stable(b))
    for d in a.run_dir:
        assert (out / d / "trace.csv").read_bytes() == (local / d / "trace.csv").read_bytes()


@pytest.mark.sumo
@pytest.mark.parametrize("controller", CONTROLLERS_UNDER_TEST)
def test_controllers(controller: str, tmp_path: Path) -> None:
    scenario = _scenario(tmp_path, CASE1, 2.0)
    out = tmp_path / "out"
    assert _batch(str(scenario), "--seeds", "3:5", "--controller", f"{controller}",
                  "--jobs", "2", "--out", str(out)) == 0
    runs = pd.read_csv(out / "runs.csv", keep_default_na=False)
    assert list(runs.seed) == [3, 4] and set(runs.controller) == {controller}
    assert set(runs.status) == {"ok"} and (runs.sim_time_s == 2.0).all()


@pytest.mark.sumo
def test_progress_lines_on_a_non_tty(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scenario = _scenario(tmp_path, CASE1, 1.0)
    again = tmp_path / "." / scenario.name  # the same file named twice: its runs once
    assert main(["batch", str(scenario), str(again), "--seeds", "0:2", "--controller", "sumo",
                 "--jobs", "1", "--out", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err
    assert "\r" not in err
    assert "2/2 done, 0 failed, ETA" in err and "2 ok, 0 failed, 0 timeout of 2 runs" in err


BAD_OPTIONS = [
    (["--seeds", "5:2"], "--seeds"),
    (["--seeds", "a:b"], "--seeds"),
    (["--seeds", "7"], "--seeds"),
    (["--jobs", "0"], "--jobs"),
    (["--controller", "sumo,pilot"], "--controller"),
    (["--controller", " , "], "--controller"),
    (["--scheduler", "tcp://127.0.0.1:1"], "--scheduler"),
    (["--timeout", "0"], "--timeout"),
]


@pytest.mark.parametrize(("extra", "option"), BAD_OPTIONS, ids=[" ".join(b[0]) for b in
                                                                BAD_OPTIONS])
def test_bad_options_exit_2_and_write_nothing(extra: list[str], option: str, tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    args = {"--seeds": "0:2", "--controller": "sumo"}
    for key, value in zip(extra[::2], extra[1::2], strict=True):
        args[key] = value
    flat = [x for kv in args.items() for x in kv]
    out = tmp_path / "out"
    assert main(["batch", str(CASE1), *flat, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"afep-sumo: {option}"), err
    assert not out.exists()


def test_bad_scenarios_exit_2_and_write_nothing(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    assert main(["batch", str(tmp_path / "nope.toml"), "--seeds", "0:2", "--out",
                 str(out)]) == 2
    assert "nope.toml: no such file" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text(CASE1.read_text() + "\n[random.hdv]\ncount = 2\nspeed_mps = -1.0\n")
    assert main(["batch", str(bad), "--seeds", "0:2", "--out", str(out)]) == 2
    assert "bad.toml: random.hdv.speed_mps: values must lie in" in capsys.readouterr().err
    twin = tmp_path / "twin.toml"
    twin.write_text(CASE1.read_text())
    assert main(["batch", str(CASE1), str(twin), "--seeds", "0:2", "--out", str(out)]) == 2
    assert "scenario.name: 'case1' is also the name of" in capsys.readouterr().err
    assert not out.exists()


def test_dask_missing_is_bad_input(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    out = tmp_path / "out"
    assert main(["batch", str(CASE1), "--seeds", "0:2", "--executor", "dask", "--out",
                 str(out)]) == 2
    assert "--executor: dask: needs dask.distributed" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.slow
@pytest.mark.sumo
def test_dask_records_failures(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("distributed")
    scenario = _scenario(tmp_path, CASE1, 1.0)
    out = tmp_path / "out"
    monkeypatch.setenv("AFEP_SUMO_BATCH_HOOK", "1:raise,2:crash")
    assert _batch(str(scenario), "--seeds", "0:3", "--controller", "sumo", "--jobs", "2",
                  "--executor", "dask", "--out", str(out)) == 1
    runs = pd.read_csv(out / "runs.csv", keep_default_na=False)
    assert list(runs.status) == ["ok", "failed", "failed"]
    assert "injected failure" in runs.error[1] and "worker died" in runs.error[2]


def test_progress_eta_settles_on_a_smoothed_rate() -> None:
    """Two workers finish in bursts (0.2 s, then 1.8 s apart: 1 s a run on average) after a
    30 s start-up (a loaded cluster); the ETA is close to 1 s a run left from the start and
    does not swing with each burst (the elapsed time per run said 2 s at run 31)."""
    from io import StringIO

    from afep_sumo.app.batch import Progress

    now = [0.0]
    progress = Progress(200, stream=StringIO(), clock=lambda: now[0])
    counts = {"done": 0, "failed": 0, "timeout": 0}
    progress.update(counts, force=True)
    now[0] = 30.0
    etas = []
    for i in range(1, 101):
        now[0] += 0.2 if i % 2 else 1.8
        counts["done"] = i
        progress.update(counts, force=True)
        if i > 30:
            etas.append(progress.eta_s(now[0], i) / (200 - i))
    assert min(etas) > 0.8 and max(etas) < 1.25, (min(etas), max(etas))


@pytest.mark.slow
@pytest.mark.sumo
def test_dask_crash_takes_no_other_run_with_it(tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    # A run that kills its dask worker fails alone. Submitted all at once, 4 runs on 2 workers
    # are placed two per worker and the run queued behind the crash died with it.
    pytest.importorskip("distributed")
    scenario = _scenario(tmp_path, CASE1, 1.0)
    out = tmp_path / "out"
    monkeypatch.setenv("AFEP_SUMO_BATCH_HOOK", "0:crash")
    assert _batch(str(scenario), "--seeds", "0:4", "--controller", "sumo", "--jobs", "2",
                  "--executor", "dask", "--out", str(out)) == 1
    runs = pd.read_csv(out / "runs.csv", keep_default_na=False)
    assert list(runs.status) == ["failed", "ok", "ok", "ok"], list(runs.error)
    assert "worker died" in runs.error[0]
    runs_dir = out / "runs" / "case1" / "sumo"
    assert sorted(p.name for p in runs_dir.iterdir()) == ["seed_1", "seed_2", "seed_3"]


def _task(tmp_path: Path, seed: int = 0) -> batch.Task:
    scenario = load_scenario(_scenario(tmp_path, CASE1, 1.0))
    run_dir = tmp_path / "out" / "runs" / "case1" / "sumo" / f"seed_{seed}"
    return batch.Task(scenario, scenario.digest(), seed, "sumo", str(run_dir), 60.0, None,
                      ("afep-sumo", "batch"))


@pytest.mark.sumo
def test_a_run_directory_appears_with_its_batch_json(tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    # The runner's reports and the batch's batch.json appear in one rename: when the runner
    # has finished, the run directory is still not there; afterwards it is, complete.
    import afep_sumo.app.runner as runner

    task = _task(tmp_path)
    run_dir = Path(task.run_dir)
    real_run = runner.run
    seen = []

    def run(*args, **kwargs):
        result = real_run(*args, **kwargs)
        seen.append(run_dir.exists())
        return result

    monkeypatch.setattr(batch, "run", run)
    result = batch.execute(task)
    assert result["status"] == "ok", result
    assert seen == [False]
    assert {"batch.json", "summary.csv", "events.csv", "run.json"} <= {
        p.name for p in run_dir.iterdir()}
    assert [p.name for p in run_dir.parent.iterdir()] == ["seed_0"]  # nothing beside it


@pytest.mark.sumo
def test_a_run_stopped_after_the_runner_leaves_nothing(tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    # SIGTERM (the batch stopping its workers) between the runner's end and batch.json: the
    # worker unwinds with SystemExit; no run directory without batch.json may remain.
    import afep_sumo.app.runner as runner

    task = _task(tmp_path)
    real_run = runner.run

    def run(*args, **kwargs):
        real_run(*args, **kwargs)
        raise SystemExit(143)

    monkeypatch.setattr(batch, "run", run)
    with pytest.raises(SystemExit):
        batch.execute(task)
    assert list(Path(task.run_dir).parent.iterdir()) == []


@pytest.mark.sumo
def test_sigterm_while_publishing_waits_for_the_rename(tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    # A SIGTERM that arrives while the finished run is being renamed into place takes effect
    # after the rename: the directory is complete, and the worker then stops.
    import afep_sumo.report.files as reports

    task = _task(tmp_path)
    real_publish = reports.publish_dir

    def publish(staging, final):
        if Path(final) == Path(task.run_dir):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.05)  # the handler would run here, were it not deferred
        real_publish(staging, final)

    def on_sigterm(signum, frame):
        raise SystemExit(128 + signum)

    monkeypatch.setattr(batch, "publish_dir", publish)
    old = signal.signal(signal.SIGTERM, on_sigterm)
    try:
        with pytest.raises(SystemExit):
            batch.execute(task)
    finally:
        signal.signal(signal.SIGTERM, old)
    run_dir = Path(task.run_dir)
    assert (run_dir / "batch.json").is_file() and (run_dir / "summary.csv").is_file()
    assert [p.name for p in run_dir.parent.iterdir()] == ["seed_0"]


def test_ctrl_c_during_the_report_write_leaves_both_files_whole(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # Ctrl-C while runs.csv is being written: runs.csv and aggregate.csv are both written,
    # no temp file is left, and the KeyboardInterrupt comes right after.
    import afep_sumo.report.files as reports

    task = _task(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    book = batch.Book(out, [task])
    book.add(task, {"status": "failed", "error": "x"})
    real_write = reports.write_csv_atomic
    calls = []

    def write(path, frame):
        calls.append(Path(path).name)
        if len(calls) == 1:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
        real_write(path, frame)

    monkeypatch.setattr(batch, "write_csv_atomic", write)
    # Python's own Ctrl-C handler, whatever this process inherited (a suite started in the
    # background inherits SIGINT ignored, and Python then installs none)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            book.write(force=True)
    finally:
        signal.signal(signal.SIGINT, previous)
    assert calls == ["runs.csv", "aggregate.csv"]
    assert len(pd.read_csv(out / "runs.csv")) == 1 and len(pd.read_csv(out / "aggregate.csv")) == 1
    assert not list(out.glob("*.tmp"))


# --------------------------------------------------------------------------- pure parts (no SUMO)
def test_controllers_named_once_each() -> None:
    assert batch.parse_controllers("sumo, afep,sumo") == ("sumo", "afep")


@pytest.mark.parametrize("hook", ["3", "x:raise", "3:explode", "3:sleep=abc", "3:sleep=-1",
                                  "3:raise,oops"])
def test_a_bad_test_hook_is_bad_input(hook: str) -> None:
    with pytest.raises(batch.ConfigError, match=batch.HOOK_ENV):
        batch.parse_hook(hook)


def test_good_test_hooks() -> None:
    assert batch.parse_hook("3:raise, *:sleep=0.5,0:crash,1:hang") is not None
    assert batch.parse_hook("") is None and batch.parse_hook(None) is None


def _task(tmp_path: Path, seed: int = 0, controller: str = "sumo") -> batch.Task:
    scenario = load_scenario(CASE1)
    run_dir = tmp_path / "out" / "runs" / "case1" / controller / f"seed_{seed}"
    return batch.Task(scenario, scenario.digest(), seed, controller, str(run_dir), 60.0, None,
                      ("afep-sumo",))


def test_resume_takes_only_a_finished_run_of_the_same_task(tmp_path: Path) -> None:
    import json

    task = _task(tmp_path, seed=3)
    book = batch.Book(tmp_path / "out", [task])
    run_dir = Path(task.run_dir)
    assert not book.resume(task)  # no directory
    run_dir.mkdir(parents=True)
    (run_dir / batch.SIDECAR).write_text("{not json")
    assert not book.resume(task)
    good = {"base_hash": task.base_hash, "seed": 3, "controller": "sumo", "status": "ok",
            "summary": {"collisions": 0}}
    for change in ({"seed": 4}, {"controller": "afep"}, {"base_hash": "other"},
                   {"status": "failed"}):
        (run_dir / batch.SIDECAR).write_text(json.dumps({**good, **change}))
        assert not book.resume(task), change
    (run_dir / batch.SIDECAR).write_text(json.dumps(good))
    assert not book.resume(task)  # no summary.csv: not finished
    (run_dir / "summary.csv").write_text("collisions\n0\n")
    assert book.resume(task) and book.counts() == {"ok": 1, "failed": 0, "timeout": 0,
                                                   "done": 1}
    row = book.rows[task.key]
    assert row["run_dir"] == "runs/case1/sumo/seed_3" and row["error"] == batch.NO_ERROR
    assert row["collisions"] == 0


def test_leftovers_of_killed_runs_removed_finished_runs_kept(tmp_path: Path) -> None:
    task = _task(tmp_path, seed=0)
    parent = Path(task.run_dir).parent
    parent.mkdir(parents=True)
    left = [parent / ".seed_0.123.staging", parent / "..seed_0.123.staging.abc.staging",
            parent / ".seed_0.old-123"]
    for p in left:
        (p / "sumo").mkdir(parents=True)
    (parent / ".seed_1.timeout").write_text("timeout\n")
    (parent / "seed_0").mkdir()  # a finished run
    (parent / "seed_0" / "summary.csv").write_text("x\n")
    (parent / ".seed_2.note").write_text("")  # not one of the run's markers
    batch._clean_leftovers([task, _task(tmp_path / "missing", seed=1)])
    assert sorted(p.name for p in parent.iterdir()) == [".seed_2.note", "seed_0"]
    assert (parent / "seed_0" / "summary.csv").is_file()


def test_progress_on_a_terminal_redraws_in_place() -> None:
    import io

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    now = [0.0]
    stream = Tty()
    prog = batch.Progress(4, stream=stream, clock=lambda: now[0])
    counts = {"ok": 0, "failed": 0, "timeout": 0, "done": 0}
    prog.update(counts)
    assert stream.getvalue().startswith("\rbatch [") and "0/4 done" in stream.getvalue()
    now[0] = 0.05
    prog.update({**counts, "ok": 1, "done": 1})  # within 0.1 s of the last drawing: skipped
    assert "1/4" not in stream.getvalue()
    now[0] = 0.5
    prog.update({**counts, "ok": 1, "failed": 1, "done": 2})
    assert stream.getvalue().rsplit("\r", 1)[1].startswith(
        "batch [############............] 2/4 done, 1 failed, ETA ")
    now[0] = 0.52
    prog.update({**counts, "ok": 3, "timeout": 1, "done": 4})  # the last one always drawn
    assert "4/4 done, 1 failed" in stream.getvalue() and "\n" not in stream.getvalue()
    prog.close()
    assert stream.getvalue().endswith("\n")
    quiet = Tty()
    prog = batch.Progress(4, stream=quiet, quiet=True)
    prog.update(counts, force=True)
    prog.close()
    assert quiet.getvalue() == ""


def test_deferred_signals_arrive_once_after_the_block() -> None:
    got: list[int] = []
    old = signal.signal(signal.SIGUSR1, lambda n, _f: got.append(n))
    try:
        with batch._deferred(signal.SIGUSR1):
            os.kill(os.getpid(), signal.SIGUSR1)
            os.kill(os.getpid(), signal.SIGUSR1)
            time.sleep(0.01)
            assert got == []  # held
        assert got == [signal.SIGUSR1]  # delivered once, right after
        assert signal.getsignal(signal.SIGUSR1) is not None
        os.kill(os.getpid(), signal.SIGUSR1)
        time.sleep(0.01)
        assert got == [signal.SIGUSR1] * 2  # the handler back in place
    finally:
        signal.signal(signal.SIGUSR1, old)


def test_signal_guards_outside_the_main_thread() -> None:
    # signal.signal() raises ValueError outside the main thread: there the guards do nothing
    import threading

    errors: list[BaseException] = []

    def body() -> None:
        try:
            with batch._deferred(signal.SIGINT), batch._sigint_ignored():
                pass
        except BaseException as exc:  # noqa: BLE001 - reported to the test
            errors.append(exc)

    th = threading.Thread(target=body)
    th.start()
    th.join()
    assert errors == []


def test_error_lines_and_worker_deaths() -> None:
    long = RuntimeError("a\n  b " + "x" * 1000)
    line = batch._one_line(long)
    assert line.startswith("RuntimeError: a b x") and len(line) == batch.MAX_ERROR_CHARS
    assert line.endswith("...")
    assert batch._one_line(batch.ConfigError("--out", "/x", "bad")) == str(
        batch.ConfigError("--out", "/x", "bad"))

    class Proc:
        def __init__(self, code: int | None) -> None:
            self.exitcode = code

    assert batch._death(Proc(-9)).endswith("(killed by SIGKILL)")
    assert batch._death(Proc(3)).endswith("(exit code 3)")
    assert batch._death(Proc(-200)).endswith("(exit code -200)")  # no such signal
    assert batch._plain(np.float64(1.5)) == 1.5 and type(batch._plain(np.int64(2))) is int
    assert batch._plain(float("inf")) == "" and batch._plain("x") == "x"


@pytest.mark.sumo
def test_a_batch_over_an_earlier_ones_directory_says_what_runs_csv_leaves_out(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "b"
    short = ["--set", "simulation.duration_s=0.5", "--jobs", "1", "--out", str(out)]
    assert main(["batch", str(CASE1), "--seeds", "0:2", *short]) == 0
    assert "also holds" not in capsys.readouterr().err
    assert main(["batch", str(CASE1), "--seeds", "2:3", *short]) == 0
    note = capsys.readouterr().err.strip().splitlines()[-1]
    assert note == (f"batch: {out / 'runs'} also holds 2 run directories of earlier batches "
                    f"that runs.csv does not list (e.g. runs/case1/afep/seed_0); left as they "
                    f"are"), note
    assert pd.read_csv(out / "runs.csv")["seed"].tolist() == [2]
    assert sorted(p.name for p in (out / "runs" / "case1" / "afep").iterdir()) == [
        "seed_0", "seed_1", "seed_2"]
