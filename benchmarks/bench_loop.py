"""Closed-loop speed: real-time factor, the controller's own per-step cost, plan time, scaling.

    .venv/bin/python benchmarks/bench_loop.py [--repeats 5]

Runs, interleaved, Case 1 with the AFEP controller and with SUMO's own model (the baseline in
the same run), ``random_traffic`` seeds (``--traffic-seeds``, both controllers, the batch's
outputs: no trace, no fcd, compressed), and the ring with 3 and with 50 background HDVs (AFEP).
Every figure is a median over the repeats (and seeds) of what the run's own summary.csv reports
(``real_time_factor`` = simulated time / wall time of the stepping loop;
``controller_step_median_us`` = scene building plus the controller's decision per step, plans
and SUMO calls excluded; ``plan_time_median_ms``); ``rtf_ratio_afep_vs_sumo`` is the median
over repeats (and seeds) of AFEP's real-time factor over SUMO's in the same repeat (and seed).
The load (``os.getloadavg``) before and after is recorded. Writes
``benchmarks/results/loop.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from afep_sumo.cli import main  # noqa: E402

CASE1 = REPO / "scenarios" / "case1.toml"
TRAFFIC = REPO / "scenarios" / "random_traffic.toml"
#: random_traffic runs with the batch's outputs (as a study runs them)
BATCH_OUTPUTS = ["--outputs", "ssm,gz"]


def ring_with(n_hdv: int, directory: Path) -> Path:
    """The paper's ring with the ego, a slow PV and ``n_hdv`` HDVs spread over both lanes."""
    lines = [
        f'[scenario]\nname = "ring_{n_hdv}"\nnetwork = "ring"\n',
        "[simulation]\nduration_s = 40.0\n",
        "[hdv]\nlane_change = false\n",
        '[[vehicles]]\nid = "SV"\nrole = "ego"\nlane = 2\nangle_deg = 0.0\nspeed_mps = 5.0\n',
        '[[vehicles]]\nid = "PV"\nrole = "PV"\nlane = 2\nangle_deg = 10.0\nspeed_mps = 2.0\n',
    ]
    per_lane = [n_hdv - n_hdv // 2, n_hdv // 2]
    for lane, count in zip((1, 2), per_lane, strict=True):
        start, span = (20.0, 330.0) if lane == 2 else (15.0, 340.0)
        for k in range(count):
            angle = start + span * k / max(count, 1)
            lines.append(f'[[vehicles]]\nid = "h{lane}_{k}"\nrole = "HDV"\nlane = {lane}\n'
                         f'angle_deg = {angle:.3f}\nspeed_mps = 2.0\n')
    path = directory / f"ring_{n_hdv}.toml"
    path.write_text("\n".join(lines))
    return path


def one(scenario: Path, controller: str, out: Path, extra: list[str] | None = None) -> pd.Series:
    code = main(["run", str(scenario), "--controller", controller, "--out", str(out), "--quiet",
                 *(extra or [])])
    if code != 0:
        raise SystemExit(f"run of {scenario} failed with exit code {code}")
    return pd.read_csv(out / "summary.csv").iloc[0]


def main_bench(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--traffic-seeds", default="0:5", metavar="A:B",
                    help="random_traffic seeds A to B-1 (both controllers); '0:0' for none")
    args = ap.parse_args(argv)
    lo, hi = (int(x) for x in args.traffic_seeds.split(":"))
    cases: dict[str, tuple[Path, str, list[str]]] = {
        "case1_afep": (CASE1, "afep", []), "case1_sumo": (CASE1, "sumo", [])}
    for seed in range(lo, hi):
        for controller in ("afep", "sumo"):
            cases[f"traffic{seed}_{controller}"] = (TRAFFIC, controller,
                                                    ["--seed", str(seed), *BATCH_OUTPUTS])
    results: dict[str, list[pd.Series]] = {}
    load_before = os.getloadavg()
    started = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    with tempfile.TemporaryDirectory() as tmp:
        tmpd = Path(tmp)
        cases["ring3_afep"] = (ring_with(3, tmpd), "afep", [])
        cases["ring50_afep"] = (ring_with(50, tmpd), "afep", [])
        for name, (scenario, controller, extra) in cases.items():  # warm-up
            one(scenario, controller, tmpd / f"warm_{name}", extra)
        for r in range(args.repeats):
            for name, (scenario, controller, extra) in cases.items():
                results.setdefault(name, []).append(
                    one(scenario, controller, tmpd / f"{name}_{r}", extra))
    load_after = os.getloadavg()

    def med(name: str, column: str) -> float | None:
        values = [float(s[column]) for s in results[name] if str(s[column]) != "nan"]
        return statistics.median(values) if values else None

    columns = ("real_time_factor", "controller_step_median_us", "plan_time_median_ms",
               "n_plans", "wall_time_s", "sim_time_s")
    figures: dict = {name: {col: med(name, col) for col in columns}
                     for name in results if not name.startswith("traffic")}
    figures["case1_rtf_ratio_afep_vs_sumo"] = statistics.median(
        float(a["real_time_factor"]) / float(b["real_time_factor"])
        for a, b in zip(results["case1_afep"], results["case1_sumo"], strict=True))
    if hi > lo:
        pooled = {c: [s for seed in range(lo, hi) for s in results[f"traffic{seed}_{c}"]]
                  for c in ("afep", "sumo")}

        def pooled_med(controller: str, column: str) -> float | None:
            values = [float(s[column]) for s in pooled[controller] if str(s[column]) != "nan"]
            return statistics.median(values) if values else None

        for c in ("afep", "sumo"):
            figures[f"traffic_{c}"] = {col: pooled_med(c, col) for col in columns}
            figures[f"traffic_{c}"]["seeds"] = f"{lo}:{hi}"
        figures["traffic_rtf_ratio_afep_vs_sumo"] = statistics.median(
            float(a["real_time_factor"]) / float(b["real_time_factor"])
            for a, b in zip(pooled["afep"], pooled["sumo"], strict=True))
    figures["step_cost_ratio_50_vs_3"] = (figures["ring50_afep"]["controller_step_median_us"]
                                          / figures["ring3_afep"]["controller_step_median_us"])
    report = {
        "what": "closed-loop speed, medians over repeats (benchmarks/bench_loop.py)",
        "repeats": args.repeats,
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                    "python": platform.python_version()},
        "date": time.strftime("%Y-%m-%d"),
        "started": started,
        "load_average_before": [round(x, 2) for x in load_before],
        "load_average_after": [round(x, 2) for x in load_after],
        "figures": figures,
    }
    out = REPO / "benchmarks" / "results" / "loop.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2) + "\n")
    for name, f in figures.items():
        print(name, f)
    return report


if __name__ == "__main__":
    main_bench()
