"""Where a closed-loop step's time goes: ``perf_counter`` around the loop's parts, one run.

    .venv/bin/python benchmarks/profile_loop.py scenarios/case1.toml [--seed N]
        [--controller afep|sumo] [--repeats N]

Wraps the parts of the loop (SUMO's step, the snapshot, the ego's placement (``move``), the
neighbour queries, the observer's scene, the trigger, lane keeping) and of a plan (the problem,
the search, the dense check, the fallback's profile, the re-check) with a timer, runs the
scenario once untimed (warm-up: numba's cache, SUMO's start) and then ``--repeats`` times, and
prints per part the number of calls, the total and the median. The wrappers cost about 0.3 µs a
call. Nothing is written to the repository (the runs go to a temporary directory).
"""

from __future__ import annotations

import argparse
import collections
import functools
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import afep_sumo.control.afep as afep  # noqa: E402
import afep_sumo.control.observer as observer  # noqa: E402
import afep_sumo.core.planner as planner  # noqa: E402
from afep_sumo.app.cli import main  # noqa: E402
from afep_sumo.sim import sumo  # noqa: E402

TIMES: dict[str, list[float]] = collections.defaultdict(list)

#: (owner, attribute, label) of every timed part
PARTS: tuple[tuple[Any, str, str], ...] = (
    (sumo.SumoSimulator, "step", "sumo: simulationStep + collisions"),
    (sumo.SumoSimulator, "snapshot", "sumo: snapshot (5 getters a vehicle)"),
    (sumo.SumoSimulator, "move", "sumo: placing the ego (move)"),
    (sumo.SumoSimulator, "neighbour_ids", "sumo: 6 neighbour queries"),
    (sumo.SumoSimulator, "lateral_rows", "sumo: lateral intent getters"),
    (observer.Observer, "scene", "observer: scene (all)"),
    (observer.Observer, "_agents", "observer: road frame + records"),
    (afep.AfepController, "step", "controller: step (all, plans included)"),
    (afep, "evaluate_trigger", "controller: trigger (fields, eq. 24)"),
    (afep.AfepController, "_keep_lane", "controller: lane keeping"),
    (afep, "search_lane_change", "plan: search_lane_change (all)"),
    (planner.LaneChangeProblem, "__init__", "plan: problem build (dense check's too)"),
    (planner, "optimise_problem", "plan: IPSO search"),
    (planner, "_verified_plan", "plan: dense check + output trajectory"),
    (planner, "keep_lane_plan", "plan: fallback profile"),
    (afep, "plan_conflicts", "plan: re-check of the plan"),
)


def _timed(owner: Any, name: str, label: str) -> None:
    f = getattr(owner, name)

    @functools.wraps(f)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return f(*args, **kwargs)
        finally:
            TIMES[label].append(time.perf_counter() - t0)

    setattr(owner, name, wrapper)


def main_profile(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", type=Path)
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--controller", choices=("afep", "sumo"), default="afep")
    ap.add_argument("--repeats", type=int, default=1)
    args = ap.parse_args(argv)
    for owner, name, label in PARTS:
        _timed(owner, name, label)
    cmd = ["run", str(args.scenario), "--controller", args.controller, "--quiet"]
    if args.seed is not None:
        cmd += ["--seed", str(args.seed)]
    with tempfile.TemporaryDirectory() as tmp:
        main([*cmd, "--out", str(Path(tmp) / "warm")])
        TIMES.clear()
        for r in range(args.repeats):
            if main([*cmd, "--out", str(Path(tmp) / f"run{r}")]) != 0:
                raise SystemExit("the run failed")
    print(f"{args.scenario.name} seed={args.seed} controller={args.controller} "
          f"repeats={args.repeats} load={os.getloadavg()[0]:.2f} "
          f"{time.strftime('%Y-%m-%dT%H:%M:%S%z')}")
    for label, values in TIMES.items():
        print(f"  {label:42s} calls {len(values):6d}  total {sum(values) * 1e3:8.1f} ms  "
              f"median {statistics.median(values) * 1e6:8.1f} us")


if __name__ == "__main__":
    main_profile()
