"""What placing the ego costs: ``moveToXY`` against ``moveTo`` + ``setLateralLanePosition``.

    .venv/bin/python benchmarks/bench_inject.py [--scenario scenarios/case1.toml] [--runs 3]

Runs the scenario with the AFEP controller and, at every step, times each way of placing the
ego, in an order that rotates from step to step (the first call after SUMO's step is the slower
one), before the controller's own ``moveToXY`` that the run uses: ``moveToXY`` as the run calls
it (``keepRoute=2``, ``matchThreshold=10``), with a smaller ``matchThreshold``, with the edge
and lane as a hint, without the angle; ``moveTo`` to the lane and position SUMO has the ego at
plus ``setLateralLanePosition`` (an O(1) placement that skips the map matching whose cost grows
with the lane shapes' points); and ``setSpeed``. The run itself is not changed: every variant's
placement is overwritten by the run's own ``moveToXY`` in the same step (Case 1's trace.csv and
events.csv came out byte-identical to a plain run's). Prints per variant the median over all
steps of all runs, and writes ``benchmarks/results/inject.json`` with the machine, the load and
the date.
"""

from __future__ import annotations

import argparse
import collections
import json
import math
import os
import platform
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from afep_sumo.app.cli import main  # noqa: E402
from afep_sumo.sim import sumo  # noqa: E402

OUT = REPO / "benchmarks" / "results" / "inject.json"


def _variants(v: Any, vid: str, xf: float, yf: float, angle: float,
              speed: float) -> list[tuple[str, Callable[[], object]]]:
    edge, index = v.getRoadID(vid), v.getLaneIndex(vid)
    lane, pos, lat = v.getLaneID(vid), v.getLanePosition(vid), v.getLateralLanePosition(vid)
    return [
        ("moveToXY (the run's call)",
         lambda: v.moveToXY(vid, "", -1, xf, yf, angle, keepRoute=2, matchThreshold=10.0)),
        ("moveToXY matchThreshold=1",
         lambda: v.moveToXY(vid, "", -1, xf, yf, angle, keepRoute=2, matchThreshold=1.0)),
        ("moveToXY with edge and lane",
         lambda: v.moveToXY(vid, edge, index, xf, yf, angle, keepRoute=2, matchThreshold=10.0)),
        ("moveToXY without the angle",
         lambda: v.moveToXY(vid, "", -1, xf, yf, -1073741824.0, keepRoute=2,
                            matchThreshold=10.0)),
        ("moveTo + setLateralLanePosition",
         lambda: (v.moveTo(vid, lane, pos), v.setLateralLanePosition(vid, lat))),
        ("setSpeed", lambda: v.setSpeed(vid, max(speed, 0.0))),
    ]


def main_bench(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", type=Path, default=REPO / "scenarios" / "case1.toml")
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args(argv)
    times: dict[str, list[float]] = collections.defaultdict(list)
    original = sumo.SumoSimulator.move
    step = [0]

    def timed_move(self: sumo.SumoSimulator, vid: str, x: float, y: float, heading: float,
                   speed: float) -> None:
        v = self._api().vehicle
        half = 0.5 * self._dims[vid][0]
        xf, yf = x + half * math.cos(heading), y + half * math.sin(heading)
        angle = (90.0 - math.degrees(heading)) % 360.0
        variants = _variants(v, vid, xf, yf, angle, speed)
        k = step[0] % len(variants)
        step[0] += 1
        for name, call in variants[k:] + variants[:k]:
            t0 = time.perf_counter()
            call()
            times[name].append(time.perf_counter() - t0)
        original(self, vid, x, y, heading, speed)

    load_before = os.getloadavg()
    sumo.SumoSimulator.move = timed_move  # type: ignore[method-assign]
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for r in range(args.runs):
                code = main(["run", str(args.scenario), "--out", str(Path(tmp) / f"r{r}"),
                             "--quiet"])
                if code != 0:
                    raise SystemExit(f"run of {args.scenario} failed with exit code {code}")
    finally:
        sumo.SumoSimulator.move = original  # type: ignore[method-assign]
    medians = {name: round(statistics.median(ts) * 1e6, 2) for name, ts in times.items()}
    report = {
        "what": "time per call of each way of placing the ego, median over every step [us] "
                "(benchmarks/bench_inject.py)",
        "scenario": str(args.scenario.relative_to(REPO) if args.scenario.is_absolute()
                        and REPO in args.scenario.parents else args.scenario),
        "runs": args.runs, "calls_per_variant": len(next(iter(times.values()))),
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                    "python": platform.python_version()},
        "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "load_average_before": [round(x, 2) for x in load_before],
        "load_average_after": [round(x, 2) for x in os.getloadavg()],
        "median_us": medians,
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    tmp_out = OUT.with_suffix(".json.tmp")
    tmp_out.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    tmp_out.replace(OUT)
    for name, us in medians.items():
        print(f"{name:34s} {us:7.2f} us")
    return report


if __name__ == "__main__":
    main_bench()
