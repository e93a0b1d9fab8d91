"""Disk per run of ``afep-sumo batch``, and what a 1000-seed study would take.

Runs the real command (a subprocess, as a user would) on ``scenarios/random_traffic.toml``
(20-30 HDVs, 60 s) with both controllers for a few seeds, once with the batch default outputs
and once with ``--outputs all`` (every file, uncompressed: what ``afep-sumo run`` writes), and
measures every run directory: apparent bytes (the files' sizes) and allocated bytes (``du``:
whole file-system blocks). The extrapolation to ``--seeds 0:1000 --controller afep,sumo`` is
2000 x the mean per run, plus runs.csv (bytes per row x 2000). Goal: the default under 1 GB.

Run: ``.venv/bin/python benchmarks/bench_disk.py [--seeds 10]``; figures go to
``benchmarks/results/disk.json``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
STUDY_RUNS = 2000  # 1000 seeds x 2 controllers


def _sizes(run_dir: Path) -> tuple[int, int]:
    apparent = allocated = 0
    for path in run_dir.rglob("*"):
        if path.is_file():
            st = path.stat()
            apparent += st.st_size
            allocated += st.st_blocks * 512
    return apparent, allocated


def measure(seeds: int, outputs: str | None, work: Path) -> dict:
    out = work / (outputs or "default").replace(",", "_")
    cmd = [sys.executable, "-m", "afep_sumo.app.cli", "batch",
           str(REPO / "scenarios" / "random_traffic.toml"), "--seeds", f"0:{seeds}",
           "--controller", "afep,sumo", "--out", str(out), "--quiet"]
    if outputs:
        cmd += ["--outputs", outputs]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    subprocess.run(cmd, check=True, env=env)
    runs = sorted(p for p in (out / "runs").glob("*/*/seed_*") if p.is_dir())
    per = [_sizes(p) for p in runs]
    apparent = sum(a for a, _ in per) / len(per)
    allocated = sum(b for _, b in per) / len(per)
    rows = (out / "runs.csv").stat().st_size / len(runs)
    return {
        "outputs": outputs or "batch default",
        "runs": len(runs),
        "mean_run_bytes": apparent,
        "mean_run_allocated_bytes": allocated,
        "runs_csv_bytes_per_row": rows,
        "study_2000_runs_gb": (apparent + rows) * STUDY_RUNS / 1e9,
        "study_2000_runs_allocated_gb": (allocated + rows) * STUDY_RUNS / 1e9,
        "files_of_one_run": sorted(str(p.relative_to(runs[0])) for p in runs[0].rglob("*")
                                   if p.is_file()),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        results = [measure(args.seeds, None, Path(tmp)), measure(args.seeds, "all", Path(tmp))]
    record = {
        "benchmark": "disk",
        "date": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "machine": {"platform": platform.platform(), "python": platform.python_version()},
        "workload": f"scenarios/random_traffic.toml --seeds 0:{args.seeds} "
                    "--controller afep,sumo (60 s each)",
        "goal": "1000 seeds x 2 controllers under 1 GB with the batch default",
        "results": results,
    }
    path = REPO / "benchmarks" / "results" / "disk.json"
    path.write_text(json.dumps(record, indent=2) + "\n")
    for r in results:
        print(f"{r['outputs']:>14}: {r['mean_run_bytes'] / 1e3:7.1f} kB a run "
              f"({r['mean_run_allocated_bytes'] / 1e3:.1f} kB allocated); 2000 runs: "
              f"{r['study_2000_runs_gb']:.2f} GB ({r['study_2000_runs_allocated_gb']:.2f} GB "
              "allocated)")
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
