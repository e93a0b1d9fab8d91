"""Benchmark of the risk fields (eqs. 9-14) and the trigger (eq. 24) for one scene.

The scene: the ego and four neighbours (front, rear, target-lane leader and follower) on the
ring of the paper (case 1). Timed:

- ``fields``: U_a for both lanes, U_b and U_c through the scene API (the float kernels);
- ``trigger``: :func:`evaluate_trigger` as a whole;
- ``baseline``: the same four fields through the vectorised API on 1-element numpy arrays
  (the same kernels run by numpy), inputs taken from the same scene.

Run: ``.venv/bin/python benchmarks/bench_fields.py [--repeats N]``. Writes
``benchmarks/results/fields.json``. Target: ``fields`` median <= 20 us.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import math
import os
import platform
import statistics
import time
from pathlib import Path

import numpy as np

from afep_sumo.core import fields as F
from afep_sumo.core.params import PlannerParams
from afep_sumo.core.scene import Agent, FrenetState, RoadInfo, Scene, VehicleState
from afep_sumo.core.trigger import evaluate_trigger

R1 = 67.0
ROAD = RoadInfo(length=2 * math.pi * R1, closed=True, r1=R1, lane_offsets=(-1.5, 1.5),
                lane_width=3.0, goal_s=2 * math.pi * R1)


def _agent(angle_deg: float, lane: int, speed: float) -> Agent:
    d = ROAD.lane_offsets[lane]
    phi = math.radians(angle_deg)
    rho = R1 - d
    return Agent(
        VehicleState(rho * math.cos(phi), rho * math.sin(phi), phi + math.pi / 2, speed, 0.0,
                     1.0 / rho, speed / rho),
        FrenetState(s=R1 * phi, d=d, s_dot=speed * R1 / rho, d_dot=0.0),
        lane,
    )


def make_scene() -> Scene:
    return Scene(
        time=0.0, ego=_agent(30.0, 1, 5.0), front=_agent(40.0, 1, 2.0), rear=_agent(20.0, 1, 4.0),
        adjacent_leaders={0: _agent(32.0, 0, 1.5)}, adjacent_followers={0: _agent(24.0, 0, 3.5)},
        road=ROAD, ref_curvature=1.0 / R1,
    )


def fields_scalar(sc: Scene, p: PlannerParams) -> float:
    return (
        F.attraction_for_lane(sc, 1, p) + F.attraction_for_lane(sc, 0, p)
        + F.front_repulsion(sc, p) + F.lane_change_risk(sc, 0, p).u_c
    )


def fields_numpy(sc: Scene, p: PlannerParams) -> float:
    """The same fields via the array API on 1-element arrays."""
    ego, front, lead, fol = sc.ego, sc.front, sc.adjacent_leaders[0], sc.adjacent_followers[0]
    road = sc.road
    a = np.array
    rem = F.goal_arc_remaining(a([ego.frenet.s]), road)
    psi = F.heading_error(a([ego.frenet.s_dot]), a([ego.frenet.d_dot]), sc.ref_curvature,
                          a([ego.frenet.d]))
    d = a([ego.frenet.d])
    u = 0.0
    for lane, leader in ((1, front), (0, lead)):
        cg = leader.frenet.s - ego.frenet.s
        within = cg >= 0 and cg - 0.5 * (leader.state.length + ego.state.length) <= p.lane_horizon_m
        v_ref = min(p.desired_speed_mps, leader.state.speed) if within else p.desired_speed_mps
        d_arc = d if lane == ego.lane else a([road.lane_offsets[lane]])
        u += float(F.attraction(rem, d, a([p.desired_speed_mps]), psi,
                                a([road.lane_offsets[lane]]), a([v_ref]),
                                kappa_ref=sc.ref_curvature, r1=road.r1, params=p,
                                d_arc=d_arc)[0])
    dx = ego.state.x - front.state.x
    dy = ego.state.y - front.state.y
    u += float(F.repulsion(a([dx * dx + dy * dy]), a([front.frenet.s - ego.frenet.s]),
                           a([ego.state.speed]), a([front.state.speed]), r1=road.r1,
                           params=p)[0])
    u += float(F.lane_change_field(
        a([ego.state.speed]), a([lead.state.speed]), a([fol.state.speed]),
        a([lead.frenet.s - ego.frenet.s]), a([ego.frenet.s - fol.frenet.s]),
        a([ego.state.length]), a([lead.state.length]), a([fol.state.length]),
        r1=road.r1, params=p)[0])
    return u


def time_call(fn, args, repeats: int, inner: int) -> dict[str, float]:
    """Per-call times [us]: median and quartiles over ``repeats`` batches of ``inner`` calls."""
    for _ in range(inner):
        fn(*args)
    per_call = []
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        for _ in range(inner):
            fn(*args)
        per_call.append((time.perf_counter_ns() - t0) / inner / 1e3)
    q1, med, q3 = statistics.quantiles(per_call, n=4)
    return {"median_us": med, "q1_us": q1, "q3_us": q3, "repeats": repeats, "inner": inner}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=200)
    ap.add_argument("--inner", type=int, default=200)
    ap.add_argument("--out", type=Path,
                    default=Path(__file__).resolve().parent / "results" / "fields.json")
    ns = ap.parse_args(argv)
    sc, p = make_scene(), PlannerParams()
    a, b = fields_scalar(sc, p), fields_numpy(sc, p)
    if not math.isclose(a, b, rel_tol=1e-12):
        raise SystemExit(f"scalar and numpy paths disagree: {a} != {b}")
    res = {
        "fields": time_call(fields_scalar, (sc, p), ns.repeats, ns.inner),
        "trigger": time_call(evaluate_trigger, (sc, p), ns.repeats, ns.inner),
        "baseline_numpy_1elem": time_call(fields_numpy, (sc, p), ns.repeats, ns.inner // 4 or 1),
    }
    speedup = res["baseline_numpy_1elem"]["median_us"] / res["fields"]["median_us"]
    out = {
        "benchmark": "fields",
        "date": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "machine": {"platform": platform.platform(), "python": platform.python_version(),
                    "cpu_count": os.cpu_count()},
        "target_fields_median_us": 20.0,
        "results": res,
        "speedup_fields_vs_baseline": speedup,
    }
    for k, v in res.items():
        print(f"{k:22s} median {v['median_us']:8.2f} us  "
              f"(q1 {v['q1_us']:.2f}, q3 {v['q3_us']:.2f})")
    print(f"speed-up of the scalar fields over the numpy 1-element baseline: {speedup:.1f}x")
    ns.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = ns.out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(out, indent=2) + "\n")
    tmp.replace(ns.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
