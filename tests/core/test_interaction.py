"""Issue 10's interaction rules in the core: Phi gates eq. 24, every neighbour is a constraint,
a merging neighbour occupies both lanes, and a follower's yield is bounded."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from afep_sumo.core import quintic
from afep_sumo.core.fields import lane_change_risk
from afep_sumo.core.params import PlannerParams
from afep_sumo.core.planner import (
    LaneChangeProblem,
    expected_duration,
    plan_conflicts,
    plan_lane_change,
)
from afep_sumo.core.trigger import evaluate_trigger
from tests.core.test_planner import OFFSETS, PATH, R_REF, agent, scene
from tests.core.test_trigger import agent as ring_agent
from tests.core.test_trigger import scene as ring_scene

P = PlannerParams()


def test_phi_gates_the_trigger_whatever_the_ratio() -> None:
    """An IV alongside (follow gap < 0) with eq. 14's numerator near 0: U_c is tiny, Phi is
    not 1, and the target lane is not safe (issue 10, item 4)."""
    ego = ring_agent(30.0, 1, 5.0)
    front = ring_agent(33.0, 1, 2.0)  # presses: U_b over its threshold
    # v_ego - max(v_rear, v_adj) + xi dtheta = 0: the IV's speed cancels the numerator
    v_iv = 5.0 + P.xi_mps_per_rad * math.radians(P.delta_theta_deg)
    iv = ring_agent(29.0, 0, v_iv)  # centre 1 deg behind: alongside, bodies overlapping
    sc = ring_scene(ego, front=front, leaders={0: None}, followers={0: iv})
    risk = lane_change_risk(sc, 0, P)
    assert risk.follow_gap_m < 0 and risk.u_c < P.u_c_threshold and risk.phi > 1
    decision = evaluate_trigger(sc, P)
    assert decision.cond_b and not decision.cond_c and not decision.fire
    # the same scene with the IV far behind fires (the gate, not the scene, says no)
    far = ring_scene(ego, front=front, leaders={0: None},
                     followers={0: ring_agent(-30.0, 0, v_iv)})
    assert evaluate_trigger(far, P).fire


def test_a_vehicle_alongside_that_no_lane_slot_holds_is_still_a_constraint() -> None:
    """``scene.others``: the nearest leader/follower slots hold other vehicles, the one
    alongside is still checked (issue 10, item 1)."""
    ego = agent(1, 0.0, 5.0, "sv")
    lead = agent(0, math.degrees(30.0 / R_REF), 5.0, "lead")
    fol = agent(0, -math.degrees(30.0 / R_REF), 5.0, "fol")
    beside = agent(0, math.degrees(1.0 / R_REF), 5.0, "beside")
    named = scene(ego, leaders={0: lead}, followers={0: fol})
    with_all = replace(named, others=(lead, fol, beside))
    assert "gap[beside]" not in LaneChangeProblem(named, 0, PATH, P).constraint_names
    prob = LaneChangeProblem(with_all, 0, PATH, P)
    assert "gap[beside]" in prob.constraint_names
    plan = plan_lane_change(with_all, 0, PATH, P, np.random.default_rng(0))
    assert plan.fallback and "beside" in plan.reason


def test_a_merging_neighbour_occupies_both_lanes() -> None:
    """A vehicle changing into the target lane counts there from the moment it starts
    (issue 10, item 6): its lateral band spans both lane centres."""
    ego = agent(1, 0.0, 5.0, "sv")
    # in the ego's lane, 25 m behind: laterally out of the way once the ego has left
    rv = agent(1, -math.degrees(25.0 / R_REF), 8.0, "rv")
    keeping = scene(ego, rear=rv)
    merging = scene(ego, rear=replace(rv, merging_into=0))
    x = np.array([[6.0, 5.0, 0.0]])
    p = replace(P, follower_yield_decel_mps2=0.0)  # the band alone, no yield
    i = LaneChangeProblem(keeping, 0, PATH, p).constraint_names.index("gap[rv]")
    g_keep = LaneChangeProblem(keeping, 0, PATH, p).cost(x)[1][0, i]
    g_merge = LaneChangeProblem(merging, 0, PATH, p).cost(x)[1][0, i]
    # a faster vehicle behind closes in: while it stays in its lane the ego leaves in time,
    # when it follows the ego into the target lane the gap fails
    assert g_keep <= 0.0 < g_merge


def test_a_faster_follower_yields_down_to_the_ego_speed_at_most() -> None:
    ego = agent(1, 0.0, 5.0, "sv")
    fol = agent(0, -math.degrees(20.0 / R_REF), 9.0, "fol")
    sc = scene(ego, followers={0: fol})
    x = np.array([[8.0, 5.0, 0.0]])
    g = {b: LaneChangeProblem(sc, 0, PATH, replace(P, follower_yield_decel_mps2=b)).cost(x)[1]
         for b in (0.0, 1.0, 50.0)}
    assert g[1.0][0, -1] < g[0.0][0, -1]  # yielding opens the gap
    # the yield is capped by (v_fol - v_ego) / T_expected: a harder braking buys nothing more
    t_exp = expected_duration(3.0, ego.frenet.s_dot, P)
    assert t_exp == pytest.approx(36.6 / ego.frenet.s_dot, rel=0.01)
    cap = (fol.frenet.s_dot - ego.frenet.s_dot) / t_exp
    assert cap < 1.0
    np.testing.assert_allclose(
        g[50.0], LaneChangeProblem(sc, 0, PATH, replace(P, follower_yield_decel_mps2=cap))
        .cost(x)[1])


@pytest.mark.parametrize("speed", [3.0, 6.0, 9.0])
def test_lane_change_duration_is_sized_by_the_steering_limit(speed: float) -> None:
    """A free lane change at speed v takes about the time the 2 deg manoeuvre-steering limit
    needs for 3 m (about 37 m of travel), within 30 % (issue 10's goal ratio 1.3)."""
    ego = agent(1, 0.0, speed, "sv")
    params = replace(P, desired_speed_mps=speed)
    plan = plan_lane_change(scene(ego), 0, PATH, params, np.random.default_rng(1))
    assert plan.kind == "lane_change"
    travel = math.sqrt(5.7735 * abs(OFFSETS[0] - OFFSETS[1]) * P.wheelbase_m
                       / math.tan(math.radians(P.delta_max_deg)))
    assert plan.shortest_duration <= plan.duration <= 1.3 * plan.shortest_duration
    assert plan.duration == pytest.approx(travel / speed, rel=0.3)
    assert np.max(np.abs(plan.trajectory.steer_manoeuvre)) <= math.radians(P.delta_max_deg)


def test_a_recheck_finds_the_neighbour_that_now_blocks_the_plan() -> None:
    """``plan_conflicts`` re-checks a plan's own trajectory against new predictions (issue 11,
    item 2): nothing on a free road; a vehicle that appears ahead in the target lane, slower,
    is named; and it agrees with a rebuilt problem's verdict on the same plan."""
    ego = agent(1, 0.0, 5.0, "sv")
    free = scene(ego, leaders={0: None}, followers={0: None})
    plan = plan_lane_change(free, 0, PATH, P, np.random.default_rng(0))
    assert plan.kind == "lane_change"
    assert plan_conflicts(plan, free, P) == ()
    slow = agent(0, math.degrees(25.0 / R_REF), 1.0, "slow")
    blocked = scene(ego, leaders={0: slow}, followers={0: None})
    assert plan_conflicts(plan, blocked, P) == ("slow",)
    # the rebuilt problem refuses the same candidate because of the same vehicle
    prob = LaneChangeProblem(blocked, 0, PATH, P)
    g = prob.cost(prob.warm_start_for(plan)[None, :])[1][0]
    assert g[prob.constraint_names.index("gap[slow]")] > 0
    # far enough ahead it does not matter
    far = agent(0, math.degrees(120.0 / R_REF), 1.0, "far")
    assert plan_conflicts(plan, scene(ego, leaders={0: far}, followers={0: None}), P) == ()


def test_a_new_plan_keeps_the_planning_buffer_and_the_recheck_does_not() -> None:
    """``plan_gap_buffer_m`` + ``plan_gap_growth_mps`` t more gap for a new plan (issue 10:
    slack against prediction errors); ``plan_conflicts``, the re-check of a plan being
    followed, asks only for the required gap."""
    ego = agent(1, 0.0, 5.0, "sv")
    fol = agent(0, -math.degrees(9.0 / R_REF), 5.0, "fol")  # same speed: a constant gap
    sc = scene(ego, followers={0: fol})
    x = np.array([[8.0, 5.0, 0.0]])
    none = replace(P, plan_gap_buffer_m=0.0, plan_gap_growth_mps=0.0)

    def margin(params: PlannerParams) -> float:
        prob = LaneChangeProblem(sc, 0, PATH, params)
        return float(prob.cost(x)[1][0, prob.constraint_names.index("gap[fol]")])

    norm = P.safety_gap_m + P.safety_time_gap_s * 5.0
    # a constant buffer raises the margin by buffer / norm exactly
    assert margin(replace(none, plan_gap_buffer_m=1.0)) - margin(none) == pytest.approx(
        1.0 / norm, rel=1e-9)
    # the growth adds g t at the sample that decides, at most g T
    grow = margin(replace(none, plan_gap_growth_mps=0.5)) - margin(none)
    assert 0.0 < grow <= 0.5 * 8.0 / norm + 1e-12
    # the re-check of a plan is the same whatever the buffer
    free = scene(ego)
    plan = plan_lane_change(free, 0, PATH, none, np.random.default_rng(0))
    assert plan.kind == "lane_change"
    huge = replace(P, plan_gap_buffer_m=50.0, plan_gap_growth_mps=5.0)
    assert plan_conflicts(plan, free, none) == plan_conflicts(plan, free, huge) == ()
    fast = scene(ego, followers={0: agent(0, -math.degrees(10.0 / R_REF), 9.0, "fast")})
    assert plan_conflicts(plan, fast, none) == plan_conflicts(plan, fast, huge) == ("fast",)


def test_a_vehicle_behind_pulling_out_into_the_target_lane_is_predicted_to_accelerate() -> None:
    """The ego's rear vehicle signalling into the ego's target lane (``merging_into``) does
    not yield: it is predicted to accelerate at ``merging_accel_mps2`` (the collision of
    random_traffic seed 759 in the first safety study: it pulled out and passed the ego
    mid-change). The same vehicle signalling elsewhere, or not at all, is predicted as
    before."""
    ego = agent(1, 0.0, 3.0, "sv")
    rear = agent(1, -math.degrees(10.0 / R_REF), 3.0, "rv")
    x = np.array([[10.0, 3.0, 0.0]])

    def margin(rv, params=P, target=0) -> float:
        prob = LaneChangeProblem(scene(ego, rear=rv), target, PATH, params)
        return float(prob.cost(x)[1][0, prob.constraint_names.index("gap[rv]")])

    pulling = replace(rear, merging_into=0)
    calm = margin(rear)
    # the gap its acceleration may close is counted (beside its band over both lanes)
    assert margin(pulling) > margin(pulling, replace(P, merging_accel_mps2=0.0)) + 0.1
    assert margin(pulling, replace(P, merging_accel_mps2=0.0)) >= calm
    assert margin(replace(rear, merging_into=1)) == pytest.approx(calm)  # its own lane
    # the re-check predicts it the same way: a plan that holds against the calm rear
    # vehicle is in conflict with the one pulling out
    free = scene(ego)
    plan = plan_lane_change(free, 0, PATH, P, np.random.default_rng(0))
    assert plan.kind == "lane_change"
    assert plan_conflicts(plan, scene(ego, rear=rear), P) == ()
    assert plan_conflicts(plan, scene(ego, rear=pulling), P) == ("rv",)


def test_a_vehicle_pulling_out_into_the_lane_an_aborting_ego_still_reaches_into() -> None:
    """On the way back from an aborted change (target = the ego's own lane, its body still
    over the line), a rear vehicle pulling out into the other lane is predicted to accelerate
    too (safety_slow_target seed 25: it passed and clipped the returning ego); with the ego
    centred in its lane it is not."""
    x = np.array([[6.0, 3.0, 0.0]])

    def margin(ego, rv, params=P) -> float:
        prob = LaneChangeProblem(scene(ego, rear=rv), 1, PATH, params)
        return float(prob.cost(x)[1][0, prob.constraint_names.index("gap[rv]")])

    still = replace(P, merging_accel_mps2=0.0)
    rear = replace(agent(1, -math.degrees(9.0 / R_REF), 3.0, "rv"), merging_into=0)
    straddling = agent(1, 0.0, 3.0, "sv", d_off=-1.2)  # its right edge 0.6 m over the line
    assert margin(straddling, rear) > margin(straddling, rear, still) + 0.05
    centred = agent(1, 0.0, 3.0, "sv", d_off=-0.2)
    assert margin(centred, rear) == pytest.approx(margin(centred, rear, still))


def test_a_faster_follower_in_the_ego_lane_is_predicted_as_a_car_follower() -> None:
    """The ego's rear vehicle in its own lane follows the ego: it is predicted to brake to the
    ego's speed within the gap it has beyond the required one, ``dv^2 / (2 room)``, at most
    ``rear_follow_decel_mps2`` (it was held to the target-lane follower's slow yield, which
    blocked every change of a slow ego with a vehicle closing behind it). A follower in the
    target lane keeps the yield alone."""
    ego = agent(1, 0.0, 3.0, "sv")
    rear = agent(1, -math.degrees(20.0 / R_REF), 6.0, "rv")
    x = np.array([[12.0, 3.0, 0.0]])

    def margin(sc, vid, params=P) -> float:
        prob = LaneChangeProblem(sc, 0, PATH, params)
        return float(prob.cost(x)[1][0, prob.constraint_names.index(f"gap[{vid}]")])

    own = scene(ego, rear=rear)
    off = replace(P, rear_follow_decel_mps2=0.0)
    assert margin(own, "rv") < margin(own, "rv", off) - 0.05  # the follower's braking counts
    # by hand: the bumper gap along its lane, less the required gap, is the room
    f = 1.0 - OFFSETS[1] / R_REF
    room = 20.0 * f - 5.0 - P.safety_gap_m - P.safety_time_gap_s * 6.0
    dv = rear.frenet.s_dot - ego.frenet.s_dot
    b = dv * dv / (2.0 * room)
    assert 0.3 < b < P.rear_follow_decel_mps2
    assert b > dv / expected_duration(3.0, ego.frenet.s_dot, P)  # more than the yield
    # the cap stops mattering exactly at b
    assert margin(own, "rv", replace(P, rear_follow_decel_mps2=b)) == pytest.approx(
        margin(own, "rv", replace(P, rear_follow_decel_mps2=50.0)), abs=1e-12)
    assert margin(own, "rv", replace(P, rear_follow_decel_mps2=0.9 * b)) > margin(
        own, "rv", replace(P, rear_follow_decel_mps2=50.0)) + 1e-4
    # the same vehicle in the target lane: the yield alone, whatever the rule
    tgt = scene(ego, followers={0: agent(0, -math.degrees(20.0 / R_REF), 6.0, "tf")})
    assert margin(tgt, "tf") == pytest.approx(margin(tgt, "tf", off), abs=1e-12)


@pytest.mark.parametrize("x", [[8.0, 6.0, 0.2], [12.0, 4.0, 0.5], [5.0, 7.0, 0.0]])
def test_the_gap_margin_is_the_predicted_bumper_gap_against_the_required_one(x) -> None:
    """An oracle for the optimiser's gap constraint, written from the module docstring with
    the quintic module's own trajectory (not the problem's basis): a follower in the target
    lane, 16 m behind and 2 m/s faster, predicted to yield; at every sample the bumper gap
    along its lane against the required gap with the planning buffer and the between-samples
    term, over the margin's norm; the worst shared sample, clipped at -1."""
    ego = agent(1, 0.0, 5.0, "sv")
    fol = agent(0, -math.degrees(16.0 / R_REF), 7.0, "tf")
    sc = scene(ego, followers={0: fol})
    prob = LaneChangeProblem(sc, 0, PATH, P)
    got = float(prob.cost(np.array([x]))[1][0, prob.constraint_names.index("gap[tf]")])

    T, v_end, ramp = x
    e = ego.frenet
    lat = quintic.solve_coefficients(0.0, T, np.array([e.d, e.d_dot, e.d_ddot, OFFSETS[0],
                                                       0.0, 0.0]))
    lon = quintic.solve_coefficients(0.0, T, quintic.longitudinal_boundary(
        e.s, e.s_dot, e.s_ddot, v_end, T, ramp)[0])
    t = prob.basis.tau * T
    d, d_dot = (q[0] for q in quintic.evaluate(lat, t)[:2])
    s, s_dot = (q[0] for q in quintic.evaluate(lon, t)[:2])
    kappa = 1.0 / R_REF
    v = np.hypot(s_dot * (1.0 - kappa * d), d_dot)  # the ego's ground speed
    f = fol.frenet
    b = min(P.follower_yield_decel_mps2,
            (f.s_dot - e.s_dot) / expected_duration(3.0, e.s_dot, P))
    s_j = f.s + f.s_dot * t - 0.5 * b * t * t
    fj = 1.0 - kappa * OFFSETS[0]
    gap = (s - s_j) * fj - 5.0
    v_j = fol.state.speed
    required = (P.safety_gap_m + P.plan_gap_buffer_m + P.plan_gap_growth_mps * t
                + P.safety_time_gap_s * v_j + 0.5 / (t.size - 1) * T * np.abs(v - v_j))
    norm = P.safety_gap_m + P.safety_time_gap_s * max(ego.state.speed, v_j, 1.0)
    shared = np.abs(d - OFFSETS[0]) < 1.8 + 0.3
    assert shared.any() and not shared.all()
    want = max(float(np.max(((required - gap) / norm)[shared])), -1.0)
    assert got == pytest.approx(want, abs=1e-7)  # two evaluations of the same quintics
