"""The lane-change planner on the paper's ring: limits, end state, safety, fallback, properties."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from afep_sumo.core import dynamics as dyn
from afep_sumo.core import quintic
from afep_sumo.core.frenet import ReferencePath
from afep_sumo.core.params import PlannerParams
from afep_sumo.core.planner import (
    BASE_CONSTRAINTS,
    ROAD_EDGE_TOLERANCE_M,
    LaneChangeProblem,
    keep_lane_plan,
    plan_lane_change,
    search_lane_change,
)
from afep_sumo.core.scene import Agent, FrenetState, RoadInfo, Scene, VehicleState

P = PlannerParams()
R_REF = 67.0  # reference path: the road centreline
OFFSETS = (-1.5, 1.5)  # lane 0: outer, 68.5 m (paper lane 1); lane 1: inner, 65.5 m (lane 2)
PATH = ReferencePath.circle(R_REF, n_points=360)


def agent(lane, angle_deg, speed, vid, *, d_off=0.0, d_dot=0.0, accel=0.0, d_ddot=0.0):
    """A vehicle on the ring at polar angle ``angle_deg`` in ``lane`` (geometric centre)."""
    d = OFFSETS[lane] + d_off
    phi = math.radians(angle_deg)
    r = R_REF - d
    state = VehicleState(x=r * math.cos(phi), y=r * math.sin(phi), heading=phi + math.pi / 2,
                         speed=speed, accel=accel, curvature=1.0 / r, yaw_rate=speed / r)
    fr = FrenetState(s=phi * R_REF, d=d, s_dot=speed / (1.0 - d / R_REF), d_dot=d_dot,
                     s_ddot=accel, d_ddot=d_ddot)
    return Agent(state=state, frenet=fr, lane=lane, vid=vid)


def scene(ego, front=None, rear=None, leaders=None, followers=None, time=0.0):
    length = 2.0 * math.pi * R_REF
    road = RoadInfo(length=length, closed=True, r1=R_REF, lane_offsets=OFFSETS, lane_width=3.0,
                    goal_s=length)
    return Scene(time=time, ego=ego, front=front, rear=rear,
                 adjacent_leaders=leaders or {}, adjacent_followers=followers or {}, road=road,
                 ref_curvature=1.0 / R_REF)


def case1_scene():
    """Paper Case 1 at the lane-change instant: SV in lane 2 (index 1) at 5 m/s behind PV
    (2 m/s); IV (1.5 m/s) and RV (3.5 m/s) in lane 1 (index 0) behind the target gap."""
    ego = agent(1, 0.0, 5.0, "sv")
    pv = agent(1, 30.0, 2.0, "pv")
    iv = agent(0, -20.0, 1.5, "iv")
    return scene(ego, front=pv, leaders={0: None}, followers={0: iv})


def check_plan_limits(plan, params=P, tol=1e-9):
    tr = plan.trajectory
    # Recompute the dynamics from the exact quintics on the dense grid.
    tr_rel = tr.t - plan.t0
    d = quintic.evaluate(plan.lat_coeffs, tr_rel)
    s = quintic.evaluate(plan.lon_coeffs, tr_rel)
    prof = dyn.frenet_dynamics(s[1][0], s[2][0], s[3][0], d[0][0], d[1][0], d[2][0], d[3][0],
                               PATH.curvature(s[0][0]), params)
    assert np.all(dyn.limit_margins(prof, params) <= tol)
    assert np.all(prof.accel <= params.accel_max_mps2 + tol)
    assert np.all(prof.accel >= params.accel_min_mps2 - tol)
    assert np.all(prof.speed <= params.max_speed_mps + tol)
    np.testing.assert_allclose(tr.lat_accel, prof.lat_accel, atol=1e-9)


def test_case1_lane_change_meets_the_limits_and_ends_in_the_target_lane():
    sc = case1_scene()
    plan = plan_lane_change(sc, 0, PATH, P, np.random.default_rng(0))
    assert plan.kind == "lane_change" and not plan.fallback and plan.reason == ""
    assert plan.optimiser is not None and plan.optimiser.feasible
    T = plan.duration
    assert P.lc_duration_min_s <= T <= P.lc_duration_max_s
    check_plan_limits(plan)
    tr = plan.trajectory
    assert tr.t[0] == sc.time and tr.t[-1] == pytest.approx(sc.time + T)
    assert tr.d[0] == pytest.approx(OFFSETS[1])
    assert tr.d[-1] == pytest.approx(OFFSETS[0], abs=1e-9)
    # The global samples, checked independently by finite differences on (x, y).
    kroad = dyn.offset_curvature(1.0 / R_REF, tr.d)
    g = dyn.global_trajectory_dynamics(tr.t, tr.x, tr.y, P, kappa_road=kroad)
    assert np.all(dyn.limit_margins(g.dynamics, P) <= 0.01)
    np.testing.assert_allclose(g.dynamics.speed, tr.speed, rtol=2e-3)
    # Radius of the samples: from the inner lane centre to the outer one.
    r = np.hypot(tr.x, tr.y)
    assert r[0] == pytest.approx(65.5, abs=1e-3) and r[-1] == pytest.approx(68.5, abs=1e-3)
    # pose_at: exact at the samples, between them on the same quintics, target lane centre
    # afterwards, s extrapolated at v_end.
    k = len(tr.t) // 2
    x, y, hd, v, a = plan.pose_at(float(tr.t[k]))
    assert (x, y, v) == pytest.approx((tr.x[k], tr.y[k], tr.speed[k]), abs=1e-9)
    x, y, hd, v, a = plan.pose_at(0.5 * float(tr.t[k] + tr.t[k + 1]))
    step = math.hypot(tr.x[k + 1] - tr.x[k], tr.y[k + 1] - tr.y[k])
    assert math.hypot(x - tr.x[k], y - tr.y[k]) == pytest.approx(0.5 * step, rel=0.02)
    assert math.hypot(x - tr.x[k + 1], y - tr.y[k + 1]) == pytest.approx(0.5 * step, rel=0.02)
    assert min(tr.speed[k], tr.speed[k + 1]) - 1e-9 <= v <= max(tr.speed[k], tr.speed[k + 1]) + 1e-9
    x, y, hd, v, a = plan.pose_at(sc.time + T + 4.0)
    s_end, d_end = PATH.to_frenet(np.array([x, y]))
    assert d_end[0] == pytest.approx(OFFSETS[0], abs=1e-3)
    assert v == pytest.approx(plan.end_speed * (1.0 - OFFSETS[0] / R_REF), rel=1e-6)
    assert a == pytest.approx(0.0, abs=1e-9)
    # Tangent to the lane circle (CCW) once the manoeuvre is over.
    assert math.cos(hd - math.atan2(y, x) - math.pi / 2) == pytest.approx(1.0, abs=1e-9)


def test_pose_at_matches_the_samples():
    plan = plan_lane_change(case1_scene(), 0, PATH, P, np.random.default_rng(1))
    tr = plan.trajectory
    for k in (0, 7, len(tr.t) // 2, len(tr.t) - 1):
        x, y, hd, v, a = plan.pose_at(float(tr.t[k]))
        assert (x, y, v, a) == pytest.approx((tr.x[k], tr.y[k], tr.speed[k], tr.accel[k]),
                                             abs=1e-9)
        assert math.cos(hd - tr.heading[k]) == pytest.approx(1.0, abs=1e-12)
    with pytest.raises(ValueError, match="t must"):
        plan.pose_at(plan.t0 - 1.0)


def test_state_at_is_pose_at_and_frenet_at_in_one():
    plan = plan_lane_change(case1_scene(), 0, PATH, P, np.random.default_rng(1))
    for t in (plan.t0, plan.t0 + 0.37, plan.t0 + 0.5 * plan.duration, plan.t0 + plan.duration,
              plan.t0 + plan.duration + 3.0):
        assert plan.state_at(t) == (plan.pose_at(t), plan.frenet_at(t))  # the same floats
    with pytest.raises(ValueError, match="t must"):
        plan.state_at(plan.t0 - 1.0)


@pytest.mark.parametrize("n_samples", [3, 25, 26, 185])
def test_a_resampled_problem_is_the_problem_built_on_that_grid(n_samples):
    """The dense check's problem (LaneChangeProblem.resampled) gives the very floats of a
    problem built anew with plan_samples = n_samples, gaps included (planted: the neighbours'
    grid left the coarse one's, or the fast path not rebuilt; both fail)."""
    sc = case1_scene()
    rv = agent(0, 12.0, 3.5, "rv")
    sc = replace(sc, adjacent_leaders={0: rv}, others=(sc.front, sc.adjacent_followers[0], rv))
    for target, tightening in ((0, 0.02), (1, 0.0)):
        prob = LaneChangeProblem(sc, target, PATH, P, limit_tightening=tightening)
        fresh = LaneChangeProblem(sc, target, PATH, replace(P, plan_samples=n_samples),
                                  limit_tightening=tightening)
        fine = prob.resampled(n_samples)
        assert fine.n_samples == fresh.n_samples == n_samples
        assert fine.n_neighbours == fresh.n_neighbours and fine.n_neighbours > 0
        assert fine.constraint_names == fresh.constraint_names
        X = np.random.default_rng(3).uniform(prob.lower, prob.upper, (40, 3))
        for a, b in zip(fine.cost(X), fresh.cost(X), strict=True):
            assert np.array_equal(a, b)
        assert prob.n_samples == P.plan_samples  # the coarse problem is left as it was
        assert np.array_equal(prob.cost(X)[1],
                              LaneChangeProblem(sc, target, PATH, P,
                                                limit_tightening=tightening).cost(X)[1])


def test_swarm_cost_equals_the_per_candidate_cost_and_the_dynamics_module():
    prob = LaneChangeProblem(case1_scene(), 0, PATH, P, limit_tightening=0.0)
    assert prob.lower.shape == prob.upper.shape == (3,)
    X = np.random.default_rng(0).uniform(prob.lower, prob.upper, (30, 3))
    J, G = prob.cost(X)
    assert J.shape == (30,) and G.shape == (30, len(prob.constraint_names))
    assert prob.constraint_names[: len(BASE_CONSTRAINTS)] == BASE_CONSTRAINTS
    for i in (0, 13, 29):
        j1, g1 = prob.cost_one(X[i])
        assert j1 == pytest.approx(J[i], rel=1e-12)
        np.testing.assert_allclose(g1, G[i], rtol=1e-12, atol=1e-12)
    # Oracle: quintic coefficients + frenet_dynamics + limit_margins on the same samples.
    fr = prob.scene.ego.frenet
    for i in (0, 5):
        T, v_end, ramp = X[i]
        lat = quintic.solve_coefficients(0.0, T, np.array([fr.d, fr.d_dot, fr.d_ddot,
                                                           OFFSETS[0], 0.0, 0.0]))
        lon = quintic.solve_coefficients(
            0.0, T, quintic.longitudinal_boundary(fr.s, fr.s_dot, fr.s_ddot, v_end, T,
                                                  ramp)[0])
        t = prob.basis.tau * T
        d = quintic.evaluate(lat, t)
        s = quintic.evaluate(lon, t)
        prof = dyn.frenet_dynamics(s[1][0], s[2][0], s[3][0], d[0][0], d[1][0], d[2][0],
                                   d[3][0], PATH.curvature(s[0][0]), P)
        # the problem treats the ring's curvature as its mean over the reachable range
        np.testing.assert_allclose(G[i, :4], dyn.limit_margins(prof, P), atol=1e-5)
        assert G[i, 4] == pytest.approx(prof.accel.max() / P.accel_max_mps2 - 1.0, abs=1e-6)
        assert G[i, 5] == pytest.approx(prof.accel.min() / P.accel_min_mps2 - 1.0, abs=1e-6)
        assert G[i, 6] == pytest.approx(prof.speed.max() / P.max_speed_mps - 1.0, abs=1e-6)
        # the end of the longitudinal quintic: the planned s(T) (with s_ddot0 T^2 / 12)
        assert s[0][0, -1] - fr.s == pytest.approx(
            0.5 * (fr.s_dot * (1 + ramp) + v_end * (1 - ramp)) * T + fr.s_ddot * T * T / 12)
        w = np.array([P.cost_w2, P.cost_w3, P.cost_w4, P.cost_w5])
        j_ref = (P.cost_w1 * abs(s[0][0, -1] - fr.s - prob.v_ref * T)
                 / (P.max_speed_mps * P.lc_duration_max_s)
                 + w @ (dyn.limit_margins(prof, P) + 1.0)
                 + P.cost_w_duration * T / P.lc_duration_scale_s
                 + P.cost_w_speed * abs(v_end - prob.v_ref) / max(prob.v_ref, 1.0))
        assert J[i] == pytest.approx(j_ref, abs=1e-5)


def test_a_plan_started_while_braking_is_scored_with_its_braking():
    """J1 scores the planned s(T), which includes s_ddot0 T^2 / 12 (issue 10, item 3)."""
    base = case1_scene()
    fr = base.ego.frenet
    braking = replace(base, ego=replace(base.ego, frenet=replace(fr, s_ddot=-2.0)))
    x = np.array([8.0, 4.0, 0.0])
    p0 = LaneChangeProblem(base, 0, PATH, P, limit_tightening=0.0)
    p1 = LaneChangeProblem(braking, 0, PATH, P, limit_tightening=0.0)
    j1_0 = P.cost_w1 * abs(0.5 * (fr.s_dot + 4.0) * 8.0 + fr.s_ddot * 64 / 12
                           - p0.v_ref * 8.0) / p0.x_te_max
    j1_1 = P.cost_w1 * abs(0.5 * (fr.s_dot + 4.0) * 8.0 - 2.0 * 64 / 12
                           - p1.v_ref * 8.0) / p1.x_te_max
    assert p1._objective(x[None])[0] - p0._objective(x[None])[0] == pytest.approx(
        j1_1 - j1_0, abs=1e-12)
    assert j1_1 != pytest.approx(j1_0)


def test_the_cost_wants_the_shortest_change_the_limits_allow():
    """Issue 10: T sits near the shortest duration the limits allow, not on the box bound."""
    plan = plan_lane_change(case1_scene(), 0, PATH, P, np.random.default_rng(3))
    assert plan.kind == "lane_change"
    assert plan.duration < P.lc_duration_max_s - 0.5
    assert plan.shortest_duration <= plan.duration <= 1.3 * plan.shortest_duration
    # with the duration term off the optimum runs to the long end (the literal eq. 22)
    slow = plan_lane_change(case1_scene(), 0, PATH, replace(P, cost_w_duration=0.0),
                            np.random.default_rng(3))
    assert slow.duration > 1.3 * plan.duration


def test_gap_constraint_against_a_hand_computation():
    # A stopped vehicle 20 m ahead in the target lane: the gap shrinks by the ego's travel.
    ego = agent(1, 0.0, 5.0, "sv")
    obst = agent(0, math.degrees(20.0 / R_REF), 0.0, "ob")
    # the required gap alone: no planning buffer (tests/core/test_interaction.py has it)
    bare = replace(P, plan_gap_buffer_m=0.0, plan_gap_growth_mps=0.0)
    prob = LaneChangeProblem(scene(ego, leaders={0: obst}, followers={0: None}), 0, PATH, bare,
                             limit_tightening=0.0)
    assert prob.constraint_names[-1] == "gap[ob]"
    X = np.array([[8.0, 5.0 / (1 - OFFSETS[1] / R_REF)]])
    J, G = prob.cost(X)
    T, v_end = X[0]
    fr = ego.frenet
    lat = quintic.solve_coefficients(0.0, T, np.array([fr.d, 0, 0, OFFSETS[0], 0, 0]))
    lon = quintic.solve_coefficients(
        0.0, T, quintic.longitudinal_boundary(fr.s, fr.s_dot, 0.0, v_end, T)[0])
    t = prob.basis.tau * T
    d = quintic.evaluate(lat, t)[0][0]
    s = quintic.evaluate(lon, t)[0][0]
    sd = quintic.evaluate(lon, t)[1][0]
    dd = quintic.evaluate(lat, t)[1][0]
    v = np.hypot(sd * (1 - d / R_REF), dd)
    shared = np.abs(d - OFFSETS[0]) < 1.8 + 0.3
    gap = (obst.frenet.s - s) * (1 - OFFSETS[0] / R_REF) - 5.0
    # plus the margin for what the gap may lose between two samples: |v - v_ob| dt / 2
    need = P.safety_gap_m + P.safety_time_gap_s * v + np.abs(v - 0.0) * T / (len(t) - 1) / 2
    norm = P.safety_gap_m + P.safety_time_gap_s * 5.0
    ref = max(-1.0, np.max(np.where(shared, (need - gap) / norm, -1.0)))
    assert G[0, -1] == pytest.approx(ref, abs=1e-6)
    assert G[0, -1] > 0  # the ego would run into it


def test_fallback_when_the_target_lane_is_blocked_alongside():
    ego = agent(1, 0.0, 5.0, "sv")
    iv = agent(0, 1.0, 5.0, "iv")  # alongside in the target lane
    sc = scene(ego, front=agent(1, 30.0, 2.0, "pv"), leaders={0: iv}, followers={0: None})
    plan = plan_lane_change(sc, 0, PATH, P, np.random.default_rng(0))
    assert plan.fallback and plan.kind == "fallback"
    assert "target gap closed" in plan.reason and "gap[iv]" in plan.reason
    assert plan.optimiser is not None and not plan.optimiser.feasible
    assert plan.target_lane == 1
    np.testing.assert_allclose(plan.trajectory.d, OFFSETS[1], atol=1e-12)
    assert np.all(np.isfinite(plan.trajectory.x))


def test_a_short_fallback_horizon_changes_only_the_fallback_samples():
    """fallback_horizon_s (the controller asks for one step): the same search, reason and
    optimiser result, and the fallback's samples the first ones of the full fallback."""
    ego = agent(1, 0.0, 5.0, "sv")
    sc = scene(ego, front=agent(1, 30.0, 2.0, "pv"), leaders={0: agent(0, 1.0, 5.0, "iv")},
               followers={0: None})
    full = plan_lane_change(sc, 0, PATH, P, np.random.default_rng(0))
    short = plan_lane_change(sc, 0, PATH, P, np.random.default_rng(0), fallback_horizon_s=0.1)
    assert full.fallback and short.fallback and short.reason == full.reason
    assert np.array_equal(short.optimiser.x, full.optimiser.x)
    assert short.optimiser.cost == full.optimiser.cost
    assert short.horizon == pytest.approx(0.1) and short.trajectory.t.size == 2
    for name in ("t", "s", "d", "x", "y", "speed"):
        np.testing.assert_array_equal(getattr(short.trajectory, name),
                                      getattr(full.trajectory, name)[:2])


def test_the_search_is_the_plan_without_its_fallback():
    """search_lane_change (the controller's): plan_lane_change's search and dense check, the
    same plan where one exists, and where none does the reason and the optimiser result
    without a fallback plan."""
    ego = agent(1, 0.0, 5.0, "sv")
    blocked = scene(ego, front=agent(1, 30.0, 2.0, "pv"),
                    leaders={0: agent(0, 1.0, 5.0, "iv")}, followers={0: None})
    full = plan_lane_change(blocked, 0, PATH, P, np.random.default_rng(0))
    found = search_lane_change(blocked, 0, PATH, P, np.random.default_rng(0))
    assert full.fallback and found.plan is None and found.reason == full.reason
    assert found.reason == "no candidate meets the limits: steer; target gap closed: gap[iv]"
    assert not found.optimiser.feasible
    assert np.array_equal(found.optimiser.x, full.optimiser.x)
    assert found.optimiser.cost == full.optimiser.cost
    free = scene(ego, front=agent(1, 30.0, 2.0, "pv"))
    plan = plan_lane_change(free, 0, PATH, P, np.random.default_rng(0))
    found = search_lane_change(free, 0, PATH, P, np.random.default_rng(0))
    assert not plan.fallback and found.plan is not None and found.reason == ""
    assert found.plan.duration == plan.duration
    np.testing.assert_array_equal(found.plan.trajectory.x, plan.trajectory.x)
    np.testing.assert_array_equal(found.optimiser.x, plan.optimiser.x)


def test_fallback_reason_names_the_limit():
    # At 1 m/s no lane change of 3 m within 8 s keeps the manoeuvre steering under 2 deg.
    sc = scene(agent(1, 0.0, 1.0, "sv"))
    plan = plan_lane_change(sc, 0, PATH, replace(P, lc_duration_max_s=8.0, desired_speed_mps=1.0),
                            np.random.default_rng(0))
    assert plan.fallback
    assert plan.reason.startswith("no candidate meets the limits:")
    assert "steer" in plan.reason


def test_keep_lane_plan_follows_the_front_vehicle():
    ego = agent(1, 0.0, 5.0, "sv", d_off=0.4, d_dot=-0.1)
    pv = agent(1, 15.0, 2.0, "pv")
    # the return to the lane centre takes lc_duration_max_s: 8 s fits the 10 s horizon
    plan = keep_lane_plan(scene(ego, front=pv), PATH, replace(P, lc_duration_max_s=8.0),
                          horizon_s=10.0, reason="test")
    tr = plan.trajectory
    assert plan.kind == "fallback" and plan.fallback and plan.reason == "test"
    assert tr.t[-1] == pytest.approx(10.0)
    assert tr.d[-1] == pytest.approx(OFFSETS[1], abs=1e-9)  # back at the lane centre
    assert tr.speed[-1] < 4.0  # slowed down towards the front vehicle's 2 m/s
    assert np.all(tr.accel >= P.accel_min_mps2 - 1e-9)
    assert np.all(tr.accel <= P.accel_max_mps2 + 1e-9)
    # bumper gap stays positive
    s_front = pv.frenet.s + pv.frenet.s_dot * (tr.t - tr.t[0])
    gap = (s_front - tr.s) * (1 - OFFSETS[1] / R_REF) - 5.0
    assert gap.min() > 0.5
    # pose_at at the samples and beyond the horizon
    for k in (0, 33, len(tr.t) - 1):
        x, y, _, v, _ = plan.pose_at(float(tr.t[k]))
        assert (x, y, v) == pytest.approx((tr.x[k], tr.y[k], tr.speed[k]), abs=1e-9)
    assert all(math.isfinite(q) for q in plan.pose_at(100.0))


def test_bad_arguments():
    sc = case1_scene()
    with pytest.raises(ValueError, match="target_lane"):
        LaneChangeProblem(sc, 2, PATH, P)
    with pytest.raises(ValueError, match="target_lane"):
        LaneChangeProblem(sc, -1, PATH, P)
    with pytest.raises(ValueError, match="steer_reference"):
        LaneChangeProblem(sc, 0, PATH, replace(P, steer_reference="x"))
    with pytest.raises(ValueError, match="sample_dt_s"):
        plan_lane_change(sc, 0, PATH, P, np.random.default_rng(0), sample_dt_s=0.0)


FAST = replace(P, n_iterations=25)


@st.composite
def scenes(draw):
    lane = draw(st.integers(0, 1))
    ego = agent(lane, 0.0, draw(st.floats(0.0, 15.0)), "sv",
                d_off=draw(st.floats(-0.5, 0.5)), d_dot=draw(st.floats(-0.5, 0.5)),
                accel=draw(st.floats(-3.0, 1.5)), d_ddot=draw(st.floats(-0.5, 0.5)))
    other = 1 - lane

    def maybe(lane_k, lo, hi, vid):
        if not draw(st.booleans()):
            return None
        return agent(lane_k, draw(st.floats(lo, hi)), draw(st.floats(0.0, 15.0)), vid)

    return scene(ego, front=maybe(lane, 6.0, 60.0, "f"), rear=maybe(lane, -60.0, -6.0, "r"),
                 leaders={other: maybe(other, 0.0, 60.0, "l")},
                 followers={other: maybe(other, -60.0, 0.0, "b")}), other


def _check_any_plan(sc, target, plan, params):
    tr = plan.trajectory
    for name in ("t", "s", "d", "x", "y", "heading", "speed", "accel", "curvature",
                 "yaw_rate", "slip", "steer_abs", "steer_manoeuvre", "lat_accel", "lat_jerk"):
        assert np.all(np.isfinite(getattr(tr, name))), name
    assert all(math.isfinite(q) for q in plan.pose_at(sc.time + 3.0))
    assert tr.t[0] == pytest.approx(sc.time) and np.all(np.diff(tr.t) > 0)
    assert plan.optimiser is not None
    if plan.fallback:
        # the keep-lane fallback: in the ego's own lane, with the reason and the search result
        assert plan.kind == "fallback" and plan.reason
        assert plan.target_lane == sc.ego.lane
        assert abs(tr.d[-1] - OFFSETS[sc.ego.lane]) < 0.5 * sc.road.lane_width
        if plan.reason.startswith(("no candidate", "target gap")):
            assert not plan.optimiser.feasible
    else:
        assert plan.kind == "lane_change" and plan.target_lane == target
        assert plan.optimiser.feasible
        check_plan_limits(plan, params)
        assert tr.d[-1] == pytest.approx(OFFSETS[target], abs=1e-9)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=scenes(), seed=st.integers(0, 2**16))
def test_planner_property(case, seed):
    sc, target = case
    plan = plan_lane_change(sc, target, PATH, FAST, np.random.default_rng(seed))
    _check_any_plan(sc, target, plan, FAST)


@st.composite
def open_scenes(draw):
    """An ego at a speed the limits allow a lane change at, in its lane, and nobody near:
    every such scene has feasible lane changes, so the planner must find one."""
    lane = draw(st.integers(0, 1))
    ego = agent(lane, 0.0, draw(st.floats(4.0, 12.0)), "sv",
                d_off=draw(st.floats(-0.2, 0.2)), d_dot=draw(st.floats(-0.1, 0.1)),
                accel=draw(st.floats(-0.5, 0.5)))
    other = 1 - lane
    return scene(ego, leaders={other: None}, followers={other: None}), other


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=open_scenes(), seed=st.integers(0, 2**16))
def test_planner_property_open_road_always_changes_lanes(case, seed):
    sc, target = case
    plan = plan_lane_change(sc, target, PATH, P, np.random.default_rng(seed))
    assert not plan.fallback, plan.reason
    _check_any_plan(sc, target, plan, P)


def test_a_plan_never_takes_the_body_off_the_road():
    """A change started while the ego still moves the other way (here 0.6 m/s towards the
    inner edge, as after an aborted change): the rest-to-rest quintic that the steering limit
    stretches over 10 s or more carries that lateral speed on first and overshoots. No plan
    may take the body over the road's edge (safety_fast seed 96 once drove 2 m off it)."""
    ego = agent(1, 0.0, 3.0, "sv", d_off=0.4, d_dot=0.6)
    sc = scene(ego, leaders={0: None}, followers={0: None})
    lo = min(OFFSETS) - 1.5 + 0.5 * ego.state.width
    hi = max(OFFSETS) + 1.5 - 0.5 * ego.state.width
    # the overshoot is real: the quintic of the shortest change the steering limit allows
    T = LaneChangeProblem(sc, 0, PATH, P).shortest_duration(np.array([10.0, 3.0, 0.0]))
    lat = quintic.solve_coefficients(0.0, T, np.array([1.9, 0.6, 0.0, OFFSETS[0], 0.0, 0.0]))
    assert quintic.evaluate(lat, np.linspace(0.0, T, 200))[0][0].max() > hi
    plan = plan_lane_change(sc, 0, PATH, P, np.random.default_rng(0))
    if not plan.fallback:
        tol = ROAD_EDGE_TOLERANCE_M
        assert lo - tol <= plan.trajectory.d.min() and plan.trajectory.d.max() <= hi + tol
    else:
        assert "leaves the road" in plan.reason
