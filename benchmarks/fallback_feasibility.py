"""Why lane changes are not planned: is a failed plan the optimiser's fault or the problem's?

Runs seeds of a scenario with the AFEP controller, captures every lane-change problem whose
plan was a fallback (through the controller's ``on_plan`` hook), and searches each one's whole
decision box ``[T_lc, v_end, r]`` on a grid (``--grid``, 61 x 41 x 13 points by default) with
the planner's own cost (:meth:`afep_sumo.core.planner.LaneChangeProblem.cost`). A problem with
no feasible grid point has no lane change within the limits and the gaps that IPSO could have
found; for each, the constraints still violated at its least-violating grid point are counted,
the gap constraints by the neighbour's role in the scene (the PV = the ego's front vehicle, the
ego's own-lane follower, the target lane's leader and follower, any other), and so are the
groups that bind alone: dropped on their own (the steering limit, or the gaps to one role),
they would leave a feasible grid point (a problem that needs two groups dropped counts under
"no single group").

Run: ``.venv/bin/python benchmarks/fallback_feasibility.py [--scenario random_traffic]
[--seeds 0:20]``. Prints the counts and writes them, with the machine and the date, to
``benchmarks/results/fallback_feasibility.json``.
"""

from __future__ import annotations

import argparse
import collections
import datetime as _dt
import json
import platform
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from afep_sumo.app.runner import load_road_for, run  # noqa: E402
from afep_sumo.core.planner import BASE_CONSTRAINTS, LaneChangeProblem  # noqa: E402
from afep_sumo.core.scene import Scene  # noqa: E402
from afep_sumo.scenario.config import load_scenario  # noqa: E402
from afep_sumo.scenario.randomize import sample_scenario  # noqa: E402

OUT = ROOT / "benchmarks" / "results" / "fallback_feasibility.json"


def _roles(scene: Scene, target: int) -> dict[str, str]:
    """Neighbour id -> its role in the lane change (the first that applies)."""
    named = (("PV (front)", scene.front), ("own-lane follower", scene.rear),
             ("target-lane leader", scene.adjacent_leaders.get(target)),
             ("target-lane follower", scene.adjacent_followers.get(target)))
    roles: dict[str, str] = {}
    for role, a in named:
        if a is not None and a.vid and a.vid not in roles:
            roles[a.vid] = role
    return roles


def _grid(prob: LaneChangeProblem, shape: tuple[int, ...]) -> np.ndarray:
    lo, hi = np.asarray(prob.lower, dtype=float), np.asarray(prob.upper, dtype=float)
    axes = [np.linspace(lo[i], hi[i], n) for i, n in zip(range(lo.size), shape, strict=False)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, lo.size)


def analyse(prob: LaneChangeProblem, scene: Scene, target: int,
            shape: tuple[int, ...]) -> dict[str, Any]:
    """Feasible grid points of one problem, and what its least-violating point violates."""
    X = _grid(prob, shape)
    g_max = np.empty(len(X))
    G_rows = []
    for k in range(0, len(X), 4096):
        _, G = prob.cost(X[k:k + 4096])
        g_max[k:k + 4096] = G.max(axis=1)
        G_rows.append(G)
    G_all = np.concatenate(G_rows)
    best = int(np.argmin(g_max))
    roles = _roles(scene, target)
    groups = [_group(name, roles) for name in prob.constraint_names]
    violated = {group for group, g in zip(groups, G_all[best], strict=True) if g > 0.0}
    # which single group of constraints, dropped, would leave a feasible grid point: the
    # groups that bind alone (a problem that needs two groups dropped is in none)
    feasible_without = []
    for group in sorted(set(groups)):
        keep = np.array([g != group for g in groups])
        if not keep.any() or bool((G_all[:, keep].max(axis=1) <= 0.0).any()):
            feasible_without.append(group)
    return {"time_s": float(scene.time), "v0": float(prob.v0),
            "feasible_points": int((g_max <= 0.0).sum()), "points": len(X),
            "least_violation": float(g_max[best]), "x": [float(v) for v in X[best]],
            "violated": sorted(violated), "feasible_without": feasible_without}


def _group(name: str, roles: dict[str, str]) -> str:
    """The constraint group of a constraint name: a base constraint by its name, a gap by the
    neighbour's role."""
    if name in BASE_CONSTRAINTS:
        return name
    return "gap: " + roles.get(name[len("gap["):-1], "other vehicle")


def _capture_fallbacks(scenario: Any, road: Any) -> list[tuple[Scene, int, Any]]:
    """(scene, target lane, params) of every plan of one AFEP run that was a fallback."""
    captured: list[tuple[Scene, int, Any]] = []

    def sink(scene: Scene, target: int, params: Any, found: Any) -> None:
        if found.plan is None:
            captured.append((scene, target, params))

    with tempfile.TemporaryDirectory() as tmp:
        run(scenario, Path(tmp) / "run", controller="afep", road=road,
            command=["fallback_feasibility"], configure=lambda c: setattr(c, "on_plan", sink))
    return captured


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="random_traffic")
    ap.add_argument("--seeds", default="0:20", help="A:B")
    ap.add_argument("--grid", default="61,41,13", help="points per decision variable")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    a, b = (int(v) for v in args.seeds.split(":"))
    shape = tuple(int(v) for v in args.grid.split(","))
    base = load_scenario(ROOT / "scenarios" / f"{args.scenario}.toml")
    radii = load_road_for(base).lane_radii_m
    problems: list[dict[str, Any]] = []
    for seed in range(a, b):
        scenario = sample_scenario(base, seed, radii)
        road = load_road_for(scenario)
        captured = _capture_fallbacks(scenario, road)
        path = road.reference_path
        for scene, target, params in captured:
            prob = LaneChangeProblem(scene, target, path, params)
            problems.append({"seed": seed, **analyse(prob, scene, target, shape)})
        print(f"seed {seed}: {len(captured)} fallback problems", file=sys.stderr)
    n = len(problems)
    infeasible = [p for p in problems if p["feasible_points"] == 0]
    counts = collections.Counter(v for p in infeasible for v in p["violated"])
    alone = collections.Counter(v for p in infeasible for v in p["feasible_without"])
    none_alone = sum(1 for p in infeasible if not p["feasible_without"])
    summary = {
        "command": [sys.executable, *sys.argv], "scenario": args.scenario,
        "seeds": args.seeds, "grid": list(shape), "machine": platform.platform(),
        "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "fallback_problems": n, "without_feasible_grid_point": len(infeasible),
        "violated_at_least_violating_point": dict(counts.most_common()),
        "feasible_with_this_group_dropped": dict(alone.most_common()),
        "feasible_with_no_single_group_dropped": none_alone,
        "problems": problems,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp_out = args.out.with_suffix(".json.tmp")
    tmp_out.write_text(json.dumps(summary, indent=1) + "\n", encoding="utf-8")
    tmp_out.replace(args.out)
    share = len(infeasible) / n if n else float("nan")
    print(f"{args.scenario} seeds {args.seeds}: {n} fallback problems, {len(infeasible)} "
          f"({share:.0%}) without any feasible point on the {'x'.join(map(str, shape))} grid")
    print("| violated at the least-violating point (infeasible problems) | problems |")
    print("|---|---|")
    for name, k in counts.most_common():
        print(f"| {name} | {k} ({k / max(len(infeasible), 1):.0%}) |")
    print("| dropped alone, leaves a feasible point (infeasible problems) | problems |")
    print("|---|---|")
    for name, k in alone.most_common():
        print(f"| {name} | {k} ({k / max(len(infeasible), 1):.0%}) |")
    print(f"| no single group | {none_alone} ({none_alone / max(len(infeasible), 1):.0%}) |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
