"""Interleaved A/B of the closed loop's speed: two checkouts, run by run, on the same machine.

    .venv/bin/python benchmarks/ab_loop.py --base-path /path/to/base --head-path . [--rounds 60]
        [--scenario scenarios/case1.toml] [--out benchmarks/results/loop_ab.json]

One worker process per checkout (``PYTHONPATH`` set to it, its own scenarios and networks),
both started and warmed up (a run with each controller) before the clock matters. Each round
asks the two workers, in a random order, for one run of the scenario with the AFEP controller
and one with SUMO's own model driving the ego, and reads the runs' ``real_time_factor`` and
``controller_step_median_us`` from their summary.csv. Reported per checkout: the medians over
the rounds, the median of AFEP's real-time factor over SUMO's in the same round (the ratio
``bench_loop.py`` reports), and head over base per round (paired). On a shared machine the
load drifts within minutes: only figures of the same run compare. The load (``os.getloadavg``)
before and after is recorded. Running one checkout as both sides (an A/A run) shows the bias of
the two processes (about 1 % when measured).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import random
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def worker() -> None:
    """Serve runs: each stdin line 'SCENARIO CONTROLLER' -> one JSON line on stdout."""
    import shutil

    import pandas as pd

    from afep_sumo.app.cli import main

    tmp = Path(tempfile.mkdtemp(prefix="ab-loop-"))
    try:
        for k, line in enumerate(sys.stdin):
            scenario, controller = line.split()
            out = tmp / f"run{k}"
            code = main(["run", scenario, "--controller", controller, "--out", str(out),
                         "--quiet"])
            if code != 0:
                raise SystemExit(f"run of {scenario} failed with exit code {code}")
            s = pd.read_csv(out / "summary.csv").iloc[0]
            step = s["controller_step_median_us"]
            print(json.dumps({"rtf": float(s["real_time_factor"]),
                              "step_us": None if pd.isna(step) else float(step)}), flush=True)
            shutil.rmtree(out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


class _Checkout:
    def __init__(self, tree: Path) -> None:
        self.tree = tree
        self.proc = subprocess.Popen(
            [sys.executable, str(Path(__file__).resolve()), "--worker"], cwd=tree,
            env={**os.environ, "PYTHONPATH": str(tree)}, stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, text=True)

    def run(self, scenario: str, controller: str) -> dict:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(f"{scenario} {controller}\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise SystemExit(f"the worker of {self.tree} stopped")
        return json.loads(line)

    def close(self) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.close()
        self.proc.wait()


def main_ab(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base-path", type=Path, required=True, help="the checkout measured against")
    ap.add_argument("--head-path", type=Path, required=True)
    ap.add_argument("--rounds", type=int, default=60)
    ap.add_argument("--scenario", default="scenarios/case1.toml",
                    help="relative to each checkout")
    ap.add_argument("--seed", type=int, default=0, help="of the random order of the workers")
    ap.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "loop_ab.json")
    args = ap.parse_args(argv)
    sides = {"base": _Checkout(args.base_path.resolve()),
             "head": _Checkout(args.head_path.resolve())}
    try:
        for side in sides.values():  # warm-up: numba's cache, SUMO's start
            side.run(args.scenario, "afep")
            side.run(args.scenario, "sumo")
        runs: dict[str, dict[str, list]] = {n: {"afep": [], "sumo": [], "step": []}
                                            for n in sides}
        load_before = os.getloadavg()
        started = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        order = random.Random(args.seed)
        for _ in range(args.rounds):
            names = list(sides)
            order.shuffle(names)
            for n in names:
                a = sides[n].run(args.scenario, "afep")
                s = sides[n].run(args.scenario, "sumo")
                runs[n]["afep"].append(a["rtf"])
                runs[n]["sumo"].append(s["rtf"])
                runs[n]["step"].append(a["step_us"])
        load_after = os.getloadavg()
    finally:
        for side in sides.values():
            side.close()
    med = statistics.median
    figures: dict = {}
    for n, r in runs.items():
        figures[n] = {
            "afep_real_time_factor": med(r["afep"]),
            "afep_us_per_sim_step": 1e6 * 0.1 / med(r["afep"]),  # 0.1 s steps
            "sumo_real_time_factor": med(r["sumo"]),
            "sumo_us_per_sim_step": 1e6 * 0.1 / med(r["sumo"]),
            "rtf_ratio_afep_vs_sumo": med(a / s for a, s in zip(r["afep"], r["sumo"],
                                                                  strict=True)),
            "controller_step_median_us": med(x for x in r["step"] if x is not None),
        }
    for c in ("afep", "sumo"):
        figures[f"paired_{c}_speedup_head_vs_base"] = med(
            h / b for h, b in zip(runs["head"][c], runs["base"][c], strict=True))
    report = {
        "what": "interleaved A/B of two checkouts' closed loop (benchmarks/ab_loop.py)",
        "scenario": args.scenario, "rounds": args.rounds,
        "base": str(args.base_path.resolve()), "head": str(args.head_path.resolve()),
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                    "python": platform.python_version()},
        "started": started, "ended": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "load_average_before": [round(x, 2) for x in load_before],
        "load_average_after": [round(x, 2) for x in load_after],
        "figures": figures,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + "\n")
    print(json.dumps(report, indent=2))
    return report


if __name__ == "__main__":
    if sys.argv[1:] == ["--worker"]:
        worker()
    else:
        main_ab()
