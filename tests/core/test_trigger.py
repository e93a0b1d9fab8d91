"""Tests of the lane-change trigger (eq. 24): truth table, lane choice, consistency."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from afep_sumo.core import fields as F
from afep_sumo.core.params import PlannerParams
from afep_sumo.core.scene import Agent, FrenetState, RoadInfo, Scene, VehicleState
from afep_sumo.core.trigger import evaluate_trigger

R1 = 67.0
RING = RoadInfo(length=2 * math.pi * R1, closed=True, r1=R1, lane_offsets=(-1.5, 1.5),
                lane_width=3.0, goal_s=2 * math.pi * R1)
DEG = math.pi / 180.0
P = PlannerParams()


def agent(angle_deg, lane, speed, *, road=RING, length=5.0):
    """A vehicle on the lane's circle (or, on a straight road, at s = r1 * angle)."""
    d = road.lane_offsets[lane]
    phi = angle_deg * DEG
    if road.closed:
        rho = road.r1 - d
        state = VehicleState(rho * math.cos(phi), rho * math.sin(phi), phi + math.pi / 2, speed,
                             0.0, 1.0 / rho, speed / rho, length=length)
        frenet = FrenetState(s=road.r1 * phi, d=d, s_dot=speed * road.r1 / rho, d_dot=0.0)
    else:
        s = road.r1 * phi
        state = VehicleState(s, d, 0.0, speed, 0.0, 0.0, 0.0, length=length)
        frenet = FrenetState(s=s, d=d, s_dot=speed, d_dot=0.0)
    return Agent(state=state, frenet=frenet, lane=lane)


def scene(ego, front=None, leaders=None, followers=None, road=RING):
    other = [k for k in range(len(road.lane_offsets)) if k != ego.lane]
    leaders = leaders or {}
    followers = followers or {}
    return Scene(
        time=0.0, ego=ego, front=front, rear=None,
        adjacent_leaders={k: leaders.get(k) for k in other},
        adjacent_followers={k: followers.get(k) for k in other},
        road=road, ref_curvature=(1.0 / road.r1) if road.closed else 0.0,
    )


def case1():
    """The paper's case 1: SV(2,0,5), PV(2,10,2), IV(1,2,1.5), RV(1,-6,3.5), at angle 30."""
    return scene(agent(30.0, 1, 5.0), front=agent(40.0, 1, 2.0),
                 leaders={0: agent(32.0, 0, 1.5)}, followers={0: agent(24.0, 0, 3.5)})


def open_gap_scene():
    """A slow front vehicle close ahead, a free adjacent lane."""
    return scene(agent(30.0, 1, 5.0), front=agent(33.0, 1, 2.0))


@pytest.mark.parametrize("want", list(itertools.product([False, True], repeat=3)))
def test_truth_table(want):
    want_b, want_c, want_a = want
    sc = open_gap_scene()
    base = evaluate_trigger(sc, P)
    # toggle each condition through its threshold or, for cond_a, through the lateral weight
    p = replace(
        P,
        u_b_threshold=base.u_b - 1.0 if want_b else base.u_b + 1.0,
        u_c_threshold=base.u_c + 1.0 if want_c else base.u_c - 1e-3,
        w_lat=0.0 if want_a else 100.0,
    )
    d = evaluate_trigger(sc, p)
    assert (d.cond_b, d.cond_c, d.cond_a) == want
    assert d.fire == all(want)
    assert d.target_lane == (0 if all(want) else None)
    assert d.candidate_lane == 0


def test_slow_adjacent_leader_blocks_attraction():
    sc = open_gap_scene()
    fired = evaluate_trigger(sc, replace(P, u_b_threshold=0.0, u_c_threshold=1e9))
    assert fired.fire and fired.cond_a
    slow = replace(sc, adjacent_leaders={0: agent(40.0, 0, 0.5)})
    d = evaluate_trigger(slow, replace(P, u_b_threshold=0.0, u_c_threshold=1e9))
    assert not d.cond_a and not d.fire
    assert d.u_a_adjacent > fired.u_a_adjacent


def test_follower_alongside_blocks_by_risk():
    sc = replace(open_gap_scene(), adjacent_followers={0: agent(29.5, 0, 8.0)})
    d = evaluate_trigger(sc, replace(P, u_b_threshold=0.0))
    assert d.cond_b and d.cond_a and not d.cond_c and not d.fire
    assert d.per_lane[0].risk.phi > 1.0


def test_phi_gates_a_gap_short_of_the_required_by_half_a_percent():
    # a target-lane follower at the ego's speed needs g_f* = 2 + 1.0 * 5 = 7 m (bumper to
    # bumper); 0.5 % short of it Phi is 1.5 and the lane is not safe whatever U_c is; 0.5 %
    # beyond it Phi is 1 and it is
    p = replace(P, u_b_threshold=0.0, u_c_threshold=1e9)
    for factor, safe in ((0.995, False), (1.005, True)):
        centre = 7.0 * factor + 5.0
        fol = agent(30.0 - centre / R1 / DEG, 0, 5.0)
        d = evaluate_trigger(replace(open_gap_scene(), adjacent_followers={0: fol}), p)
        lane = d.per_lane[0]
        assert lane.risk.follow_gap_required_m == pytest.approx(7.0)
        assert lane.risk.phi == pytest.approx(1.5 if not safe else 1.0)
        assert lane.cond_c is safe and d.fire is safe


def test_reported_terms_are_the_fields():
    sc = case1()
    d = evaluate_trigger(sc, P)
    lane = d.candidate_lane
    assert lane == 0
    assert d.u_a_current == pytest.approx(F.attraction_for_lane(sc, 1, P))
    assert d.u_a_adjacent == pytest.approx(F.attraction_for_lane(sc, 0, P))
    assert d.u_b == pytest.approx(F.front_repulsion(sc, P))
    assert d.u_c == pytest.approx(F.lane_change_risk(sc, 0, P).u_c)
    assert d.u_total == pytest.approx(F.total_field(sc, P, target_lane=lane))
    assert d.cond_b == (d.u_b > P.u_b_threshold)
    assert d.cond_c == (d.u_c < P.u_c_threshold)
    assert d.cond_a == (d.u_a_current > d.u_a_adjacent)
    assert d.fire == (d.cond_a and d.cond_b and d.cond_c)


def test_single_lane_never_fires():
    road = replace(RING, lane_offsets=(0.0,))
    sc = scene(agent(30.0, 0, 5.0, road=road), front=agent(31.0, 0, 0.0, road=road), road=road)
    d = evaluate_trigger(sc, replace(P, u_b_threshold=0.0, u_c_threshold=1e9))
    assert d.cond_b
    assert not d.fire and d.target_lane is None and d.candidate_lane is None
    assert d.per_lane == () and d.u_c == 0.0 and d.u_a_adjacent == d.u_a_current
    assert not d.cond_c and not d.cond_a
    assert d.u_total == pytest.approx(d.u_a_current + d.u_b) and d.u_b > 0.0


def test_thresholds_are_strict():
    # eq. 24's inequalities are strict: a field exactly at its threshold does not fire
    sc = open_gap_scene()
    base = evaluate_trigger(sc, replace(P, w_lat=0.0))
    at = evaluate_trigger(sc, replace(P, w_lat=0.0, u_b_threshold=base.u_b,
                                      u_c_threshold=base.u_c))
    assert not at.cond_b and not at.cond_c and not at.fire
    # on a straight road without a lateral weight and with no leaders, every lane attracts
    # equally: the adjacent lane does not attract "more"
    road = STRAIGHT3
    free = scene(agent(10.0, 1, 5.0, road=road), road=road)
    d = evaluate_trigger(free, replace(P, w_lat=0.0))
    assert all(a.u_a == d.u_a_current and not a.cond_a for a in d.per_lane)


def test_decisions_are_frozen():
    d = evaluate_trigger(case1(), P)
    with pytest.raises(AttributeError):
        d.fire = True  # type: ignore[misc]
    with pytest.raises(AttributeError):
        d.per_lane[0].fires = True  # type: ignore[misc]


STRAIGHT3 = RoadInfo(length=1000.0, closed=False, r1=100.0, lane_offsets=(-3.0, 0.0, 3.0),
                     lane_width=3.0, goal_s=1000.0)


def test_three_lanes_tie_goes_left_and_lowest_u_a_wins():
    ego = agent(10.0, 1, 5.0, road=STRAIGHT3)
    front = agent(11.0, 1, 1.0, road=STRAIGHT3)
    sc = scene(ego, front=front, road=STRAIGHT3)
    p = replace(P, u_b_threshold=0.0, u_c_threshold=1e9)
    d = evaluate_trigger(sc, p)
    assert [a.lane for a in d.per_lane] == [2, 0]
    assert d.per_lane[0].u_a == pytest.approx(d.per_lane[1].u_a)
    assert d.fire and d.target_lane == 2
    # a slower leader on the left: the right lane has the lower U_a
    slow_left = replace(sc, adjacent_leaders={0: None, 2: agent(12.0, 2, 3.0, road=STRAIGHT3)})
    d = evaluate_trigger(slow_left, p)
    assert d.fire and d.target_lane == 0


def test_candidate_without_firing_is_lowest_u_a_plus_u_c():
    ego = agent(10.0, 1, 5.0, road=STRAIGHT3)
    sc = scene(ego, road=STRAIGHT3,
               followers={0: agent(9.0, 0, 9.0, road=STRAIGHT3)})  # risky right lane
    d = evaluate_trigger(sc, P)  # no front vehicle: cond_b is False
    assert not d.fire and d.target_lane is None
    totals = {a.lane: a.u_a + a.u_c for a in d.per_lane}
    assert d.candidate_lane == min(totals, key=lambda k: (totals[k], -k)) == 2


@settings(max_examples=100, deadline=None)
@given(
    angles=st.lists(st.floats(-720.0, 720.0), min_size=4, max_size=4),
    speeds=st.lists(st.floats(-20.0, 100.0), min_size=5, max_size=5),
    present=st.lists(st.booleans(), min_size=3, max_size=3),
    ego_lane=st.sampled_from([0, 1]),
)
def test_trigger_is_finite_and_consistent(angles, speeds, present, ego_lane):
    other = 1 - ego_lane
    ego = agent(angles[0], ego_lane, speeds[0])
    front = agent(angles[1], ego_lane, speeds[1]) if present[0] else None
    lead = agent(angles[2], other, speeds[2]) if present[1] else None
    fol = agent(angles[3], other, speeds[3]) if present[2] else None
    d = evaluate_trigger(scene(ego, front, {other: lead}, {other: fol}), P)
    for v in (d.u_a_current, d.u_a_adjacent, d.u_b, d.u_c, d.u_total):
        assert math.isfinite(v)
    assert d.fire == (d.cond_a and d.cond_b and d.cond_c)
    assert d.target_lane in (None, other)


@pytest.mark.parametrize("mirror", [False, True])
def test_three_lanes_both_fire_lowest_u_a_wins_not_lowest_total(mirror):
    # Both adjacent lanes fire. One has no leader (U_a lowest) but a fast follower 35 m back
    # (U_c higher, below the threshold); the other a leader slightly slower than v_des (U_a a
    # little higher) and no follower. Eq. 24 ranks the lanes that fire by U_a alone, so the free
    # lane wins although its U_a + U_c is the larger; mirrored, so that neither "the left lane",
    # "the right lane", "the lowest U_a + U_c" nor "the highest U_a" can pass both cases.
    free, slowed = (2, 0) if mirror else (0, 2)
    ego = agent(10.0, 1, 5.0, road=STRAIGHT3)
    front = agent(11.0, 1, 1.0, road=STRAIGHT3)
    sc = scene(ego, front=front, road=STRAIGHT3,
               leaders={slowed: agent(30.0, slowed, 4.8, road=STRAIGHT3)},
               followers={free: agent(-10.0, free, 12.0, road=STRAIGHT3)})
    p = replace(P, u_b_threshold=0.0)
    d = evaluate_trigger(sc, p)
    lanes = {a.lane: a for a in d.per_lane}
    # the situation is the one described (checked with the public field functions)
    for k in (0, 2):
        assert lanes[k].fires
        assert lanes[k].u_a == pytest.approx(F.attraction_for_lane(sc, k, p))
        assert lanes[k].u_c == pytest.approx(F.lane_change_risk(sc, k, p).u_c)
    assert lanes[free].u_a < lanes[slowed].u_a
    assert lanes[free].u_c > lanes[slowed].u_c
    assert lanes[free].u_a + lanes[free].u_c > lanes[slowed].u_a + lanes[slowed].u_c
    # the decision
    assert d.fire and d.target_lane == d.candidate_lane == free
    assert d.u_a_adjacent == lanes[free].u_a and d.u_c == lanes[free].u_c
    assert d.u_total == pytest.approx(d.u_a_current + d.u_b + lanes[free].u_c)
