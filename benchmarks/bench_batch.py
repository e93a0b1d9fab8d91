"""Batch throughput, overhead and memory: ``afep-sumo batch`` with 1 and 2 workers.

Runs the real command (a subprocess, as a user would) on Case 1 with the ``sumo`` controller,
for a small and a large number of seeds, with ``--jobs 1`` and ``--jobs 2``, several repeats
each (median and quartiles of the wall time). From them:

- end-to-end throughput [runs/s] of each batch, start-up included;
- marginal throughput: the extra runs of the large batch over its extra wall time, i.e. the
  rate once the workers are up (what a study of thousands of runs sees); the 2-worker / 1-worker
  ratio is the speed-up (target >= 1.8 on 2 cores);
- the batch's own overhead per run: (wall x jobs - sum of the runs' own wall times) / runs, both
  end to end and marginal, against the median Case 1 run time (target <= 5 %); and measured
  directly from the timestamps in each run's batch.json (a worker's time outside runner.run(),
  plus its wait for the next task), which the other processes on a shared machine disturb less;
- the workers' peak RSS (VmHWM);
- one timing of the study ``random_traffic.toml --seeds 0:20 --controller sumo --jobs 2``.

The naive baseline is one worker. Run: ``.venv/bin/python benchmarks/bench_batch.py``; figures go
to ``benchmarks/results/batch.json``. Timings on shared machines drift: the load average before
and after is recorded with them.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

REPO = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "afep_sumo.app.cli"]


def batch(out: Path, scenario: Path, seeds: str, jobs: int,
          *extra: str, controller: str = "sumo") -> tuple[float, pd.DataFrame]:
    """Wall time [s] of one ``afep-sumo batch`` and its runs.csv."""
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter_ns()
    subprocess.run([*CLI, "batch", str(scenario), "--seeds", seeds, "--controller", controller,
                    "--jobs", str(jobs), "--out", str(out), "--quiet", *extra], check=True)
    wall = (time.perf_counter_ns() - t0) * 1e-9
    runs = pd.read_csv(out / "runs.csv")
    assert (runs.status == "ok").all(), runs[runs.status != "ok"]
    return wall, runs


def direct_overhead(out: Path, runs: pd.DataFrame) -> tuple[list[float], list[float]]:
    """Per run, from each run's batch.json: the batch's own time and runner.run()'s time [s].

    The batch's own time of a run is everything its worker spends on it outside runner.run()
    (test-hook check, road cache, sampling, the overlap check, batch.json) plus the gap until
    the worker's next task arrives (result to the parent, its bookkeeping, the next task back).
    """
    meta = [json.loads((out / d / "batch.json").read_text()) for d in runs.run_dir]
    own, run = [], []
    for pid in {m["worker_pid"] for m in meta}:
        times = sorted(m["times_unix"] for m in meta if m["worker_pid"] == pid)
        for k, (t_start, t_run0, t_run1, t_end) in enumerate(times):
            run.append(t_run1 - t_run0)
            if k + 1 < len(times):  # the last run of a worker has no next task
                own.append((t_run0 - t_start) + (t_end - t_run1) + (times[k + 1][0] - t_end))
    return own, run


def quartiles(values: list[float]) -> dict[str, float]:
    q1, q2, q3 = np.percentile(values, [25, 50, 75])
    return {"median": float(q2), "q1": float(q1), "q3": float(q3), "n": len(values)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--small", type=int, default=8, help="runs in the small batch")
    ap.add_argument("--large", type=int, default=64, help="runs in the large batch")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "batch.json")
    args = ap.parse_args()
    scenario = REPO / "scenarios" / "case1.toml"
    load_before = os.getloadavg()
    tmp = Path(tempfile.mkdtemp(prefix="bench_batch."))
    walls: dict[tuple[int, int], list[float]] = {}
    run_sums: dict[tuple[int, int], list[float]] = {}
    run_times: list[float] = []
    rss: list[float] = []
    own_s: dict[int, list[float]] = {}
    runner_s: dict[int, list[float]] = {}
    try:
        for _ in range(args.repeats):
            for n in (args.small, args.large):
                for jobs in (1, 2):  # interleaved, so that drift hits both alike
                    wall, runs = batch(tmp / "b", scenario, f"0:{n}", jobs)
                    own, runner = direct_overhead(tmp / "b", runs)
                    own_s.setdefault(jobs, []).extend(own)
                    runner_s.setdefault(jobs, []).extend(runner)
                    walls.setdefault((jobs, n), []).append(wall)
                    run_sums.setdefault((jobs, n), []).append(float(runs.run_wall_s.sum()))
                    rss += runs.worker_peak_rss_mb.tolist()
                    if jobs == 1:
                        run_times += runs.run_wall_s.tolist()
        study_wall, study = batch(tmp / "study", REPO / "scenarios" / "random_traffic.toml",
                                  "0:20", 2)
        # an AFEP worker also holds numba, llvmlite and the compiled kernel
        _, afep_runs = batch(tmp / "afep", REPO / "scenarios" / "random_traffic.toml", "0:8",
                             2, controller="afep")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    load_after = os.getloadavg()

    case1_run_s = float(np.median(run_times))
    med = {k: float(np.median(v)) for k, v in walls.items()}
    sums = {k: float(np.median(v)) for k, v in run_sums.items()}
    res: dict[str, object] = {}
    for jobs in (1, 2):
        small, large = (jobs, args.small), (jobs, args.large)
        marginal_wall = med[large] - med[small]
        res[f"jobs{jobs}"] = {
            "wall_s_small": quartiles(walls[small]),
            "wall_s_large": quartiles(walls[large]),
            "throughput_runs_per_s_large": args.large / med[large],
            "throughput_runs_per_s_marginal": (args.large - args.small) / marginal_wall,
            "overhead_per_run_s_end_to_end_large":
                (med[large] * jobs - sums[large]) / args.large,
            "overhead_per_run_s_marginal":
                (marginal_wall * jobs - (sums[large] - sums[small])) / (args.large - args.small),
        }
    r1, r2 = res["jobs1"], res["jobs2"]
    figures = {
        "benchmark": "batch",
        "date": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "machine": {"platform": platform.platform(), "python": platform.python_version(),
                    "cpu_count": os.cpu_count(), "loadavg_before": load_before,
                    "loadavg_after": load_after},
        "workload": {"scenario": "scenarios/case1.toml (40 s simulated, 0.1 s steps)",
                     "controller": "sumo", "runs_small": args.small, "runs_large": args.large,
                     "repeats": args.repeats,
                     "command": "afep-sumo batch scenarios/case1.toml --seeds 0:N "
                                "--controller sumo --jobs J --quiet"},
        "case1_run_s_median": case1_run_s,
        **res,
        "speedup_2_vs_1_marginal": r2["throughput_runs_per_s_marginal"]
        / r1["throughput_runs_per_s_marginal"],
        "speedup_2_vs_1_end_to_end_large": r2["throughput_runs_per_s_large"]
        / r1["throughput_runs_per_s_large"],
        "overhead_marginal_fraction_of_case1_run": {
            "jobs1": r1["overhead_per_run_s_marginal"] / case1_run_s,
            "jobs2": r2["overhead_per_run_s_marginal"] / case1_run_s},
        "direct_overhead_per_run_s": {f"jobs{j}": quartiles(own_s[j]) for j in (1, 2)},
        "runner_run_s": {f"jobs{j}": quartiles(runner_s[j]) for j in (1, 2)},
        "direct_overhead_fraction_of_case1_run": {
            f"jobs{j}": float(np.median(own_s[j]) / np.median(runner_s[1])) for j in (1, 2)},
        "startup_s_estimate_jobs1": med[(1, args.small)] - sums[(1, args.small)]
        - args.small * r1["overhead_per_run_s_marginal"],
        "worker_peak_rss_mb": {"median": float(np.median(rss)), "max": float(np.max(rss))},
        "worker_peak_rss_mb_afep": {
            "command": "afep-sumo batch scenarios/random_traffic.toml --seeds 0:8 "
                       "--controller afep --jobs 2",
            "median": float(afep_runs.worker_peak_rss_mb.median()),
            "max": float(afep_runs.worker_peak_rss_mb.max())},
        "study_random_traffic_0_20_jobs2": {
            "command": "afep-sumo batch scenarios/random_traffic.toml --seeds 0:20 "
                       "--controller sumo --jobs 2",
            "wall_s": study_wall, "run_s_median": float(study.run_wall_s.median()),
            "runs_ok": int((study.status == "ok").sum()),
            "collisions": int((study.collisions > 0).sum() + (study.collisions_sumo > 0).sum()),
        },
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(figures, indent=2) + "\n")
    print(json.dumps(figures, indent=2))
    print(f"speed-up 2 vs 1 worker: marginal {figures['speedup_2_vs_1_marginal']:.2f}x, "
          f"end to end ({args.large} runs) {figures['speedup_2_vs_1_end_to_end_large']:.2f}x; "
          f"overhead per run (marginal) "
          f"{100 * figures['overhead_marginal_fraction_of_case1_run']['jobs1']:.1f} % (1 job), "
          f"{100 * figures['overhead_marginal_fraction_of_case1_run']['jobs2']:.1f} % (2 jobs) "
          f"of a {case1_run_s:.3f} s Case 1 run; direct overhead per run "
          f"{1e3 * np.median(own_s[1]):.2f} ms (1 job), {1e3 * np.median(own_s[2]):.2f} ms "
          f"(2 jobs) = {100 * figures['direct_overhead_fraction_of_case1_run']['jobs1']:.2f} % "
          f"of runner.run() {np.median(runner_s[1]):.3f} s")


if __name__ == "__main__":
    main()
