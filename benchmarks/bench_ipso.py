"""Benchmark: one IPSO lane-change plan of the paper's Case 1 (30 particles x 50 iterations).

Measures, in one run on the same problem:

- one swarm evaluation ``LaneChangeProblem.cost(X)`` (30 particles x ``plan_samples``);
- the same 30 candidates evaluated one at a time (a Python loop over ``cost_one``);
- ``optimise`` on the problem with early stopping and with the full 50 iterations;
- the naive baseline: the same optimiser with the per-particle Python loop as its cost;
- the whole ``plan_lane_change`` (problem set-up + IPSO + dense output trajectory).

Prints median and quartiles [ms or us] and the speed-ups, and writes
``benchmarks/results/ipso.json``. Run: ``.venv/bin/python benchmarks/bench_ipso.py``.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import platform
import time
from pathlib import Path

import numpy as np

from afep_sumo.core.frenet import ReferencePath
from afep_sumo.core.ipso import optimise
from afep_sumo.core.params import PlannerParams
from afep_sumo.core.planner import LaneChangeProblem, plan_lane_change
from afep_sumo.core.scene import Agent, FrenetState, RoadInfo, Scene, VehicleState

R_REF = 67.0
OFFSETS = (-1.5, 1.5)  # lane 0 outer (68.5 m, paper lane 1), lane 1 inner (65.5 m, lane 2)


def _agent(lane: int, angle_deg: float, speed: float, vid: str) -> Agent:
    d = OFFSETS[lane]
    phi = math.radians(angle_deg)
    r = R_REF - d
    st = VehicleState(x=r * math.cos(phi), y=r * math.sin(phi), heading=phi + math.pi / 2,
                      speed=speed, accel=0.0, curvature=1.0 / r, yaw_rate=speed / r)
    fr = FrenetState(s=phi * R_REF, d=d, s_dot=speed / (1.0 - d / R_REF), d_dot=0.0)
    return Agent(state=st, frenet=fr, lane=lane, vid=vid)


def case1_scene() -> Scene:
    """Case 1 at the lane-change instant: SV (lane 2, 5 m/s) behind PV (2 m/s); IV (1.5 m/s)
    in lane 1 behind the target gap (positions chosen so that the gap is open)."""
    length = 2.0 * math.pi * R_REF
    road = RoadInfo(length=length, closed=True, r1=R_REF, lane_offsets=OFFSETS, lane_width=3.0,
                    goal_s=length)
    return Scene(time=0.0, ego=_agent(1, 0.0, 5.0, "sv"), front=_agent(1, 30.0, 2.0, "pv"),
                 rear=None, adjacent_leaders={0: None},
                 adjacent_followers={0: _agent(0, -20.0, 1.5, "iv")}, road=road,
                 ref_curvature=1.0 / R_REF)


def _time(fn, repeats: int, inner: int = 1) -> np.ndarray:
    """Per-call times [s] of ``repeats`` samples, each the mean of ``inner`` calls."""
    out = np.empty(repeats)
    for i in range(repeats):
        t0 = time.perf_counter_ns()
        for _ in range(inner):
            fn(i)
        out[i] = (time.perf_counter_ns() - t0) / inner * 1e-9
    return out


def _stats(x: np.ndarray, unit: float) -> dict[str, float]:
    q1, med, q3 = np.percentile(x, [25, 50, 75])
    return {"median": med * unit, "q1": q1 * unit, "q3": q3 * unit, "n": int(x.size)}


def main() -> dict:
    params = PlannerParams()
    path = ReferencePath.circle(R_REF, n_points=360)
    sc = case1_scene()
    prob = LaneChangeProblem(sc, 0, path, params)
    X = np.random.default_rng(0).uniform(prob.lower, prob.upper, (params.n_particles, 2))

    def loop_cost(Xs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rows = [prob.cost_one(x) for x in Xs]
        return np.array([r[0] for r in rows]), np.array([r[1] for r in rows])

    # warm-up
    for _ in range(200):
        prob.cost(X)
    optimise(prob.cost, prob.lower, prob.upper, np.random.default_rng(0), params)

    res: dict = {}
    t_swarm = _time(lambda i: prob.cost(X), 400, inner=50)
    t_loop_eval = _time(lambda i: loop_cost(X), 100, inner=5)
    res["swarm_eval_us"] = _stats(t_swarm, 1e6)
    res["per_particle_loop_eval_us"] = _stats(t_loop_eval, 1e6)

    iters = {}

    def run(early: bool, vectorised: bool = True):
        cost = prob.cost if vectorised else loop_cost

        def f(i):
            r = optimise(cost, prob.lower, prob.upper, np.random.default_rng(i), params,
                         early_stop=early)
            iters.setdefault((early, vectorised), []).append(r.iterations)
        return f

    t_es = _time(run(True), 400)
    t_full = _time(run(False), 300)
    t_base_es = _time(run(True, False), 20)
    t_base_full = _time(run(False, False), 15)
    t_plan = _time(lambda i: plan_lane_change(sc, 0, path, params, np.random.default_rng(i)),
                   200)
    res["ipso_early_stop_ms"] = _stats(t_es, 1e3)
    res["ipso_early_stop_iterations_median"] = float(np.median(iters[(True, True)]))
    res["ipso_full_50_ms"] = _stats(t_full, 1e3)
    res["baseline_loop_early_stop_ms"] = _stats(t_base_es, 1e3)
    res["baseline_loop_full_50_ms"] = _stats(t_base_full, 1e3)
    res["plan_lane_change_ms"] = _stats(t_plan, 1e3)
    res["speedup_swarm_eval"] = float(np.median(t_loop_eval) / np.median(t_swarm))
    res["speedup_early_stop"] = float(np.median(t_base_es) / np.median(t_es))
    res["speedup_full_50"] = float(np.median(t_base_full) / np.median(t_full))
    res["target_ms"] = 1.0
    res["problem"] = {
        "case": "paper Case 1 geometry at the lane-change instant (see case1_scene)",
        "n_particles": params.n_particles, "n_iterations": params.n_iterations,
        "plan_samples": params.plan_samples, "n_constraints": len(prob.constraint_names),
    }
    res["machine"] = {"platform": platform.platform(), "cpu_count": os.cpu_count(),
                      "python": platform.python_version(), "numpy": np.__version__}
    res["date"] = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")

    print(f"swarm evaluation (30 x {params.plan_samples}): "
          f"{res['swarm_eval_us']['median']:.1f} us "
          f"[{res['swarm_eval_us']['q1']:.1f}, {res['swarm_eval_us']['q3']:.1f}]")
    print(f"per-particle loop evaluation:   {res['per_particle_loop_eval_us']['median']:.1f} us"
          f"  -> speed-up {res['speedup_swarm_eval']:.1f}x")
    for key, label in (("ipso_early_stop_ms", "IPSO, early stop"),
                       ("ipso_full_50_ms", "IPSO, full 50 iterations"),
                       ("baseline_loop_early_stop_ms", "baseline loop, early stop"),
                       ("baseline_loop_full_50_ms", "baseline loop, full 50"),
                       ("plan_lane_change_ms", "plan_lane_change (all)")):
        s = res[key]
        print(f"{label:28s} {s['median']:8.3f} ms  [{s['q1']:.3f}, {s['q3']:.3f}]")
    print(f"early stop after {res['ipso_early_stop_iterations_median']:.0f} iterations (median)")
    print(f"speed-up vs per-particle loop: early stop {res['speedup_early_stop']:.1f}x, "
          f"full {res['speedup_full_50']:.1f}x; target <= 1 ms median")

    out = Path(__file__).resolve().parent / "results" / "ipso.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(res, indent=2) + "\n")
    tmp.replace(out)
    return res


if __name__ == "__main__":
    main()
