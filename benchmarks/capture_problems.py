"""Capture the planner's lane-change optimisation problems from closed-loop SUMO runs.

Runs the paper's Cases 1-3 and randomised traffic (``scenarios/random_traffic.toml`` when it
exists, else ``scenarios/traffic.toml`` with different seeds) with the AFEP controller, records
every plan through the controller's ``on_plan`` hook, selects problems by a fixed rule, finds
each one's best known optimum (:func:`afep_sumo.app.bench_optimizers.reference_optimum`) and writes
one JSON file per problem (:mod:`afep_sumo.app.problems`) into ``--out``.

Selection (deterministic):

- Case k: the first plan (the lane-change problem of the case) as ``casek``, and the replans at
  one third and two thirds of the change as ``casek_replan1`` / ``casek_replan2``.
- Traffic, per seed: the first plans of lane-change attempts (plans with the scenario's full
  duration bounds) at least ``--min-spacing`` s apart, at most ``--per-run`` of them, plus the
  middle replan of the run if there is one; seeds 0, 1, ... until ``--traffic`` problems with a
  feasible optimum are kept.

A problem without any feasible point (the reference search finds none) has no target for a
time-to-target benchmark; it is dropped and listed in the log. The log, with every run and
every plan seen, goes to ``--log`` (default ``benchmarks/results/capture_problems.json`` with the
default ``--out``, else ``OUT_log.json`` beside ``--out``, so that a capture elsewhere leaves the
committed log alone).

Run: ``.venv/bin/python benchmarks/capture_problems.py [--out benchmarks/problems]``
(``--reference-only`` recomputes the optima of the files already in ``--out``).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from afep_sumo.app.bench_optimizers import reference_optimum
from afep_sumo.app.problems import CapturedProblem, load_problems, reference_path_for, save_problem
from afep_sumo.app.runner import load_road_for, run
from afep_sumo.core.params import PlannerParams
from afep_sumo.core.planner import LaneChangeSearch
from afep_sumo.core.scene import Scene
from afep_sumo.scenario.config import load_scenario
from afep_sumo.scenario.randomize import sample_scenario

ROOT = Path(__file__).resolve().parent.parent
LOG = ROOT / "benchmarks" / "results" / "capture_problems.json"
DEFAULT_OUT = ROOT / "benchmarks" / "problems"


def _capture_run(scenario: Any, road: Any
                 ) -> list[tuple[Scene, int, PlannerParams, LaneChangeSearch]]:
    plans: list[tuple[Scene, int, PlannerParams, LaneChangeSearch]] = []

    def sink(scene: Scene, target: int, params: PlannerParams,
             found: LaneChangeSearch) -> None:
        plans.append((scene, target, params, found))

    with tempfile.TemporaryDirectory() as tmp:
        run(scenario, Path(tmp) / "run", controller="afep", road=road,
            command=["capture_problems"], configure=lambda c: setattr(c, "on_plan", sink))
    return plans


def _problem(name: str, item: tuple[Scene, int, PlannerParams, LaneChangeSearch],
             network: str, source: dict[str, Any]) -> CapturedProblem:
    scene, target, params, found = item
    opt = found.optimiser
    src = dict(source, time_s=float(scene.time),
               product_plan={"fallback": found.plan is None, "reason": found.reason,
                             "cost": None if opt is None else float(opt.cost),
                             "feasible": None if opt is None else bool(opt.feasible),
                             "x": None if opt is None else [float(v) for v in opt.x]})
    return CapturedProblem(name=name, scene=scene, target_lane=int(target), params=params,
                           network=network, source=src)


def _select_case(name: str, plans: list) -> list[tuple[str, Any, str]]:
    out = [(name, plans[0], "first")]
    n = len(plans)
    picks = sorted({n // 3, (2 * n) // 3} - {0})
    for k, i in enumerate(picks, start=1):
        out.append((f"{name}_replan{k}", plans[i], f"replan {i}"))
    return out


def _select_traffic(stem: str, plans: list, full_t_max: float, per_run: int,
                    spacing: float) -> list[tuple[str, Any, str]]:
    out: list[tuple[str, Any, str]] = []
    last = -np.inf
    firsts = [p for p in plans if p[2].lc_duration_max_s == full_t_max]
    replans = [i for i, p in enumerate(plans) if p[2].lc_duration_max_s != full_t_max]
    for p in firsts:
        if len(out) >= per_run:
            break
        if p[0].time - last >= spacing:
            out.append((f"{stem}_p{len(out)}", p, "first"))
            last = p[0].time
    if replans:
        i = replans[len(replans) // 2]
        out.append((f"{stem}_r", plans[i], f"replan {i}"))
    return out


def _finish(problem: CapturedProblem, path: Any, seed: int) -> tuple[CapturedProblem, float]:
    t0 = time.perf_counter()
    ref = reference_optimum(problem.build(path), np.random.default_rng(seed))
    return CapturedProblem(**{**problem.__dict__, "reference": ref}), time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    ap.add_argument("--traffic", type=int, default=24, help="traffic problems to keep")
    ap.add_argument("--per-run", type=int, default=2, help="first plans per traffic run")
    ap.add_argument("--min-spacing", type=float, default=5.0, help="between them [s]")
    ap.add_argument("--max-seeds", type=int, default=60)
    ap.add_argument("--reference-only", action="store_true")
    ap.add_argument("--log", type=Path, default=None,
                    help="the capture's log (default: see the module docstring)")
    args = ap.parse_args(argv)
    out: Path = args.out
    log_path: Path = args.log or (LOG if out.resolve() == DEFAULT_OUT.resolve()
                                  else out.with_name(out.name + "_log.json"))
    out.mkdir(parents=True, exist_ok=True)
    log: dict[str, Any] = {"command": [sys.executable, *sys.argv], "runs": [], "kept": [],
                           "dropped": [], "machine": platform.platform(),
                           "cpu_count": os.cpu_count(),
                           "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")}
    if args.reference_only:
        paths: dict[str, Any] = {}
        for i, p in enumerate(load_problems(out)):
            path = paths.setdefault(p.network, reference_path_for(p.network))
            q, dt = _finish(p, path, i)
            save_problem(out / f"{p.name}.json", q)
            print(f"{p.name}: J* = {q.reference['cost']!r} ({dt:.1f} s)")
        return 0

    for old in out.glob("*.json"):
        old.unlink()
    seed_ref = 0

    def keep(name: str, item: Any, network: str, source: dict[str, Any], path: Any) -> bool:
        nonlocal seed_ref
        prob = _problem(name, item, network, source)
        prob, dt = _finish(prob, path, seed_ref)
        seed_ref += 1
        entry = {"name": name, "time_s": prob.source["time_s"],
                 "reference_cost": prob.reference["cost"] if prob.reference else None,
                 "reference_s": dt}
        if not prob.reference or not prob.reference["feasible"]:
            log["dropped"].append(entry)
            print(f"  {name}: no feasible point, dropped")
            return False
        save_problem(out / f"{name}.json", prob)
        log["kept"].append(entry)
        print(f"  {name}: t={prob.source['time_s']:.1f} s J*={prob.reference['cost']:.6g}")
        return True

    for case in ("case1", "case2", "case3"):
        file = ROOT / "scenarios" / f"{case}.toml"
        scn = load_scenario(file)
        road = load_road_for(scn)
        plans = _capture_run(scn, road)
        log["runs"].append({"scenario": str(file.relative_to(ROOT)), "seed": scn.simulation.seed,
                            "plans": len(plans)})
        print(f"{case}: {len(plans)} plans")
        for name, item, kind in _select_case(case, plans):
            keep(name, item, scn.network.name, {"scenario": str(file.relative_to(ROOT)),
                                                "seed": scn.simulation.seed, "kind": kind},
                 road.path)

    file = ROOT / "scenarios" / "random_traffic.toml"
    if not file.is_file():
        file = ROOT / "scenarios" / "traffic.toml"
    base = load_scenario(file)
    road = load_road_for(base)
    radii = tuple(float(r) for r in road.geometry.lane_radii_m)
    n_kept = 0
    for seed in range(args.max_seeds):
        if n_kept >= args.traffic:
            break
        scn = sample_scenario(base, seed, radii)
        plans = _capture_run(scn, road)
        log["runs"].append({"scenario": str(file.relative_to(ROOT)), "seed": seed,
                            "plans": len(plans)})
        print(f"{file.stem} seed {seed}: {len(plans)} plans")
        picks = _select_traffic(f"traffic_s{seed:02d}", plans, scn.planner.lc_duration_max_s,
                                args.per_run, args.min_spacing)
        for name, item, kind in picks:
            if n_kept >= args.traffic:
                break
            n_kept += keep(name, item, scn.network.name,
                           {"scenario": str(file.relative_to(ROOT)), "seed": seed,
                            "kind": kind}, road.path)
    log_path.parent.mkdir(parents=True, exist_ok=True)
    log_path.write_text(json.dumps(log, indent=1) + "\n", encoding="utf-8")
    print(f"kept {len(log['kept'])}, dropped {len(log['dropped'])}; log {log_path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
