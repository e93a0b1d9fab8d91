"""Closed-loop speed: real-time factor, the controller's own per-step cost, plan time, scaling.

    .venv/bin/python benchmarks/bench_loop.py [--repeats 5]

Runs, interleaved, Case 1 with the AFEP controller and with SUMO's own model (the baseline in
the same run), and the ring with 3 and with 50 background HDVs (AFEP). Every figure is a median
over the repeats of what the run's own summary.csv reports (``real_time_factor`` = simulated
time / wall time of the stepping loop; ``controller_step_median_us`` = scene building plus the
controller's decision per step, plans and SUMO calls excluded; ``plan_time_median_ms``).
Writes ``benchmarks/results/loop.json``.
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

from afep_sumo.app.cli import main  # noqa: E402

CASE1 = REPO / "scenarios" / "case1.toml"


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


def one(scenario: Path, controller: str, out: Path) -> pd.Series:
    code = main(["run", str(scenario), "--controller", controller, "--out", str(out), "--quiet"])
    if code != 0:
        raise SystemExit(f"run of {scenario} failed with exit code {code}")
    return pd.read_csv(out / "summary.csv").iloc[0]


def main_bench(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    cases = {"case1_afep": (CASE1, "afep"), "case1_sumo": (CASE1, "sumo")}
    results: dict[str, list[pd.Series]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmpd = Path(tmp)
        cases["ring3_afep"] = (ring_with(3, tmpd), "afep")
        cases["ring50_afep"] = (ring_with(50, tmpd), "afep")
        for name, (scenario, controller) in cases.items():  # warm-up
            one(scenario, controller, tmpd / f"warm_{name}")
        for r in range(args.repeats):
            for name, (scenario, controller) in cases.items():
                results.setdefault(name, []).append(one(scenario, controller, tmpd / f"{name}_{r}"))

    def med(name: str, column: str) -> float | None:
        values = [float(s[column]) for s in results[name] if str(s[column]) != "nan"]
        return statistics.median(values) if values else None

    figures = {name: {col: med(name, col) for col in (
        "real_time_factor", "controller_step_median_us", "plan_time_median_ms", "n_plans",
        "wall_time_s", "sim_time_s")} for name in results}
    figures["step_cost_ratio_50_vs_3"] = (figures["ring50_afep"]["controller_step_median_us"]
                                          / figures["ring3_afep"]["controller_step_median_us"])
    report = {
        "what": "closed-loop speed, medians over repeats (benchmarks/bench_loop.py)",
        "repeats": args.repeats,
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                    "python": platform.python_version()},
        "date": time.strftime("%Y-%m-%d"),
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
