"""Captured lane-change problems: exact JSON round trip, malformed files, the committed set."""

from __future__ import annotations

import json
import math
import struct
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from afep_sumo.app.problems import (
    CapturedProblem,
    load_problem,
    load_problems,
    problem_from_dict,
    problem_to_dict,
    reference_path_for,
    save_problem,
)
from afep_sumo.core.params import PlannerParams
from afep_sumo.core.scene import Agent, FrenetState, RoadInfo, Scene, VehicleState

PROBLEMS = Path(__file__).resolve().parent.parent / "benchmarks" / "problems"


def _agent(s: float, d: float, v: float, lane: int, vid: str, x: float = 1.0) -> Agent:
    return Agent(state=VehicleState(x=x, y=-x, heading=0.3, speed=v, accel=-0.2,
                                    curvature=1 / 67.0, yaw_rate=v / 67.0, length=7.0,
                                    width=2.1),
                 frenet=FrenetState(s=s, d=d, s_dot=v, d_dot=0.01, s_ddot=0.1, d_ddot=-0.02),
                 lane=lane, vid=vid)


def _problem(x: float = 0.1 + 0.2) -> CapturedProblem:
    road = RoadInfo(length=421.0, closed=True, r1=67.0, lane_offsets=(-1.6, 1.6),
                    lane_width=3.2, goal_s=421.0)
    scene = Scene(time=12.3, ego=_agent(x, 1.6, 5.0, 1, "SV", x),
                  front=_agent(20.0, 1.6, 2.0, 1, "PV"), rear=None, adjacent_leaders={0: None},
                  adjacent_followers={0: _agent(-8.0, -1.6, 3.5, 0, "RV")}, road=road,
                  ref_curvature=1 / 67.0)
    return CapturedProblem(name="t", scene=scene, target_lane=0,
                           params=replace(PlannerParams(), lc_duration_max_s=19.000000000000004),
                           network="ring.net.xml", source={"seed": 3},
                           reference={"x": [20.0, x], "cost": 1.25, "feasible": True})


def _bits(v: float) -> bytes:
    return struct.pack("<d", v)


def test_round_trip_is_exact(tmp_path):
    p = _problem()
    q = load_problem(save_problem(tmp_path / "t.json", p))
    assert q == p  # dataclass equality: every field, the nested scene and the params
    assert _bits(q.scene.ego.frenet.s) == _bits(0.1 + 0.2)
    assert q.params.lc_duration_max_s == 19.000000000000004
    assert isinstance(q.params.n_particles, int) and isinstance(q.params.alpha, float)
    assert list(q.scene.adjacent_followers) == [0]  # lane keys back to int


@settings(max_examples=100, deadline=None)
@given(st.floats(allow_nan=False, allow_infinity=False, width=64))
def test_any_finite_float_round_trips_bit_for_bit(x):
    p = _problem(x)
    q = problem_from_dict(json.loads(json.dumps(problem_to_dict(p))))
    assert _bits(q.scene.ego.frenet.s) == _bits(x)
    assert _bits(q.scene.ego.state.x) == _bits(x)
    assert _bits(q.reference["x"][1]) == _bits(x)


def test_malformed_files_are_refused(tmp_path):
    d = problem_to_dict(_problem())
    with pytest.raises(ValueError, match="format"):
        problem_from_dict({**d, "format": "other"})
    with pytest.raises(ValueError, match="version"):
        problem_from_dict({**d, "version": 99})
    bad = json.loads(json.dumps(d))
    bad["params"]["n_particle"] = 3
    with pytest.raises(ValueError, match="n_particle"):
        problem_from_dict(bad)
    bad = json.loads(json.dumps(d))
    del bad["scene"]["road"]
    with pytest.raises(ValueError, match="road"):
        problem_from_dict(bad)
    (tmp_path / "x.json").write_text("{not json", encoding="utf-8")
    with pytest.raises(ValueError, match="not JSON"):
        load_problem(tmp_path / "x.json")
    with pytest.raises(ValueError, match="finite"):
        save_problem(tmp_path / "y.json", replace(_problem(), reference={"cost": math.inf}))


def test_committed_problems_rebuild_and_match_their_reference():
    probs = load_problems(PROBLEMS)
    names = {p.name for p in probs}
    assert {"case1", "case2", "case3"} <= names
    assert sum(n.startswith("traffic") for n in names) >= 20
    paths = {net: reference_path_for(net) for net in {p.network for p in probs}}
    for p in probs:
        assert p.reference is not None and p.reference["feasible"], p.name
        prob = p.build(paths[p.network])
        # evaluated in a swarm of two, as the searches saw it: a candidate exactly on the
        # lateral-sharing boundary of a gap constraint (|d - d_j| / thr = 1) can fall either
        # side of it in the last bit, with the matrix product's rounding for K = 1 or K > 1
        J2, G2 = prob.cost(np.repeat(np.array(p.reference["x"])[None, :], 2, axis=0))
        J, G = float(J2[0]), G2[0]
        # the stored optimum is feasible and has the stored cost: the files fit the planner's
        # current cost (else: benchmarks/capture_problems.py --reference-only)
        assert np.all(G <= 1e-12), p.name
        assert J == pytest.approx(p.reference["cost"], rel=1e-9), p.name
        assert p.reference["cost"] <= min(v for v in p.reference["sources"].values()
                                          if v is not None) + 1e-12


@pytest.mark.parametrize(("edit", "words"), [
    (lambda d: d["scene"].update(ego=None), "scene.ego must not be null"),
    (lambda d: d["scene"].update(front=[1, 2]), "scene.front must be an agent object"),
    (lambda d: d["scene"]["ego"].update(colour="red"), "scene.ego must be an agent object"),
    (lambda d: d["scene"]["ego"].update(state=3), "scene.ego.state must be an object"),
    (lambda d: d["scene"]["ego"]["state"].update(wings=2), "unknown keys ['wings']"),
    (lambda d: d["scene"]["road"].pop("lane_offsets"), "missing key 'lane_offsets'"),
    (lambda d: d.pop("target_lane"), "missing key 'target_lane'"),
    (lambda d: d["params"].update(n_particle=30), "params: unknown keys ['n_particle']"),
])
def test_malformed_problem_parts_are_refused_naming_them(tmp_path, edit, words):
    raw = json.loads((PROBLEMS / "case3.json").read_text())
    edit(raw)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(raw))
    with pytest.raises(ValueError) as info:
        load_problem(path)
    assert str(info.value).startswith(f"{path}: ") and words in str(info.value)


def test_a_problem_on_a_network_that_is_not_there(tmp_path):
    raw = json.loads((PROBLEMS / "case3.json").read_text())
    raw["network"] = "nowhere.net.xml"
    problem = problem_from_dict(raw)
    with pytest.raises(ValueError, match="network 'nowhere.net.xml' not found"):
        problem.build()
    raw["network"] = "ring_wide"  # a name without the suffix finds the shipped net
    assert problem_from_dict(raw).build().lower.size > 0
