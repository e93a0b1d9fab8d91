"""Survivors of the sampled mutation run over ``core/planner.py`` (docs/testing.md), each with
a test: the optimiser's acceleration rows against the output trajectory with the default 2 %
tightening, the plan's lateral state after its end, and the re-check's lateral sharing."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import afep_sumo.core.planner as planner
from afep_sumo.core.planner import (
    BASE_CONSTRAINTS,
    LaneChangeProblem,
    plan_conflicts,
    plan_lane_change,
)
from afep_sumo.core.scene import Agent, FrenetState, RoadInfo, Scene, VehicleState
from tests.core.test_curvature_table import _trajectory_profile
from tests.core.test_ipso_kernel import CIRCLE, P, agent, scene

LONELY = scene(agent(1, 0.0, 6.0, "sv", accel=0.3), leaders={0: None}, followers={0: None})


def test_the_acceleration_rows_are_the_trajectory_s_extremes_over_the_tightened_limits() -> None:
    prob = LaneChangeProblem(LONELY, 0, CIRCLE, P)  # the default tightening: 2 %
    row = {name: k for k, name in enumerate(BASE_CONSTRAINTS)}
    for x in ([6.0, 8.0, 0.0], [4.0, 3.5, 0.4], [9.0, 7.0, 0.55]):
        G = prob.cost(np.array([x]))[1][0]
        prof = _trajectory_profile(prob, x)
        assert G[row["accel_max"]] == pytest.approx(
            prof.accel.max() / (P.accel_max_mps2 * 0.98) - 1.0, abs=1e-5)
        assert G[row["accel_min"]] == pytest.approx(
            prof.accel.min() / (P.accel_min_mps2 * 0.98) - 1.0, abs=1e-5)


def test_after_its_end_a_plan_holds_the_target_offset_at_rest() -> None:
    plan = plan_lane_change(LONELY, 0, CIRCLE, P, np.random.default_rng(0))
    assert not plan.fallback
    d, d_dot, d_ddot = plan.lateral_at(plan.t0 + plan.duration + 2.0)
    assert d == pytest.approx(LONELY.road.lane_offsets[0], abs=1e-9)
    assert (d_dot, d_ddot) == (0.0, 0.0)


def test_the_re_check_reports_a_front_vehicle_too_close_in_the_ego_lane() -> None:
    # a plan made on a free road; then a faster vehicle (9 m/s) appears 6 m ahead in the ego's
    # lane (centre to centre: 1 m bumper gap, 5 m required): too close at the plan's start,
    # where the ego is still in that lane, and pulling away, clear within about 1.5 s
    plan = plan_lane_change(LONELY, 0, CIRCLE, P, np.random.default_rng(0))
    close = scene(LONELY.ego, front=agent(1, np.degrees(6.0 / 67.0), 9.0, "pv"),
                  leaders={0: None}, followers={0: None})
    assert plan_conflicts(plan, close, P) == ("pv",)
    # the same vehicle 60 m ahead: no conflict
    far = scene(LONELY.ego, front=agent(1, np.degrees(60.0 / 67.0), 9.0, "pv"),
                leaders={0: None}, followers={0: None})
    assert plan_conflicts(plan, far, P) == ()


def test_a_plan_is_chosen_on_the_limits_tightened_by_2_percent() -> None:
    # plan_lane_change's optimiser sees the problem with its default 2 % tightening: the chosen
    # candidate's constraints are those of LaneChangeProblem's default, not of another
    plan = plan_lane_change(LONELY, 0, CIRCLE, P, np.random.default_rng(0))
    res = plan.optimiser
    assert res is not None and res.feasible
    expected = LaneChangeProblem(LONELY, 0, CIRCLE, P, limit_tightening=0.02).cost(
        np.asarray(res.x)[None, :])[1][0]
    np.testing.assert_allclose(res.constraints, expected, atol=1e-12)


def test_a_swarm_candidate_failing_between_samples_gives_way_to_the_plan_being_replaced(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # a replan warm-started from the plan being followed: the swarm's best is rejected by the
    # dense check (forced here: the first candidate verified fails), and the plan being
    # replaced, still feasible, is verified and taken instead of a fallback
    plan = plan_lane_change(LONELY, 0, CIRCLE, P, np.random.default_rng(0))
    kept_x = LaneChangeProblem(LONELY, 0, CIRCLE, P).warm_start_for(plan)
    real = planner._verified_plan
    checked: list[np.ndarray] = []

    def first_fails(*args, **kwargs):
        res = args[5]
        checked.append(np.array(res.x))
        return "limits violated between samples: steer" if len(checked) == 1 else real(
            *args, **kwargs)

    monkeypatch.setattr(planner, "_verified_plan", first_fails)
    again = plan_lane_change(LONELY, 0, CIRCLE, P, np.random.default_rng(1), warm_start=plan)
    assert len(checked) == 2
    assert not again.fallback
    np.testing.assert_allclose(again.optimiser.x, kept_x)
    np.testing.assert_allclose(checked[1], kept_x)


def test_a_plan_made_later_is_read_from_its_own_start() -> None:
    # a plan made at t = 5 s: its lateral profile at t0 + tau is the quintic at tau (and the
    # same as its Frenet state there), not at t0 + tau past its start
    later = dataclasses.replace(LONELY, time=5.0)
    plan = plan_lane_change(later, 0, CIRCLE, P, np.random.default_rng(0))
    assert not plan.fallback and plan.t0 == 5.0 and plan.duration > 2.0
    for tau in (0.0, 1.0, 0.5 * plan.duration):
        lat = plan.lateral_at(plan.t0 + tau)
        np.testing.assert_allclose(lat, plan.frenet_at(plan.t0 + tau)[3:], atol=1e-12)
    assert plan.lateral_at(plan.t0)[0] == pytest.approx(later.ego.frenet.d, abs=1e-9)


def test_the_continuation_of_a_plan_at_its_own_start_is_the_plan() -> None:
    # the warm start of a replan at the instant the plan was made: the same T, v_end and ramp
    # delay (six boundary values fix a quintic), for plans that change speed, one with the
    # ramp delay inside its bounds
    p = dataclasses.replace(P, desired_speed_mps=8.0)
    interior = 0
    for ego in (agent(1, 0.0, 6.0, "sv", accel=0.3), agent(1, 0.0, 9.0, "sv", accel=-0.4)):
        lone = scene(ego, leaders={0: None}, followers={0: None})
        plan = plan_lane_change(lone, 0, CIRCLE, p, np.random.default_rng(2))
        assert not plan.fallback
        x = plan.optimiser.x
        assert abs(x[1] - ego.frenet.s_dot) > 0.5  # v_end differs from v0: r matters
        interior += 0.0 < x[2] < p.lc_speed_delay_max
        prob = LaneChangeProblem(lone, 0, CIRCLE, p)
        np.testing.assert_allclose(prob.warm_start_for(plan), x, atol=1e-9)
    assert interior == 1


def _three_lane_scene(van_d: float) -> Scene:
    """The ego in lane 2 (d = +3) changing into lane 1 (d = 0) on a three-lane ring about
    the 67 m reference; a 2.5 m wide van 6 m ahead in lane 0 (d = -3) at offset ``van_d``."""
    offsets = (-3.0, 0.0, 3.0)

    def at(lane: int, d: float, angle_deg: float, speed: float, vid: str,
           width: float = 1.8) -> Agent:
        phi, r = math.radians(angle_deg), 67.0 - d
        st = VehicleState(x=r * math.cos(phi), y=r * math.sin(phi), heading=phi + math.pi / 2,
                          speed=speed, accel=0.0, curvature=1.0 / r, yaw_rate=speed / r,
                          width=width)
        fr = FrenetState(s=phi * 67.0, d=d, s_dot=speed / (1.0 - d / 67.0), d_dot=0.0,
                         s_ddot=0.0)
        return Agent(state=st, frenet=fr, lane=lane, vid=vid)

    ego = at(2, offsets[2], 0.0, 6.0, "sv")
    van = at(0, van_d, math.degrees(6.0 / 67.0), 6.0, "van", width=2.5)
    length = 2.0 * math.pi * 67.0
    road = RoadInfo(length=length, closed=True, r1=67.0, lane_offsets=offsets, lane_width=3.0,
                    goal_s=length)
    return Scene(time=0.0, ego=ego, front=None, rear=None, adjacent_leaders={1: None},
                 adjacent_followers={1: None}, road=road, ref_curvature=1.0 / 67.0,
                 others=(van,))


def test_a_van_two_lanes_over_drifting_towards_the_target_lane_is_a_constraint() -> None:
    # the van's band, its own offset (-2.4) to its lane's centre (-3), and the half widths and
    # side clearance: laterally shared with the ego on the target lane's centre (|0 + 2.7| <
    # 2.75), so the planner keeps a gap to it (its margin is not the -1 of a vehicle never
    # shared); a van on its lane's centre is never shared (margin -1)
    x = np.array([[6.0, 6.0, 0.0]])
    for van_d, shared in ((-2.4, True), (-3.0, False)):
        prob = LaneChangeProblem(_three_lane_scene(van_d), 1, CIRCLE, P)
        assert "gap[van]" in prob.constraint_names
        g = prob.cost(x)[1][0][prob.constraint_names.index("gap[van]")]
        assert bool(g > -1.0) is shared


def test_a_pinned_decision_variable_is_not_reported_on_its_bound() -> None:
    # events.csv logs the plans that sit on a bound of the box (a sign that the box, not the
    # cost, chose); a variable the box pins (min = max) cannot be chosen and is never listed
    pinned = dataclasses.replace(P, lc_duration_min_s=12.0, lc_duration_max_s=12.0)
    plan = plan_lane_change(LONELY, 0, CIRCLE, pinned, np.random.default_rng(0))
    assert not plan.fallback and plan.duration == pytest.approx(12.0)
    assert not any(entry.startswith("T_lc=") for entry in plan.on_bound), plan.on_bound
    # the free box: the entries are those of the chosen point's distances to its bounds
    free = plan_lane_change(LONELY, 0, CIRCLE, P, np.random.default_rng(0))
    prob = LaneChangeProblem(LONELY, 0, CIRCLE, P)
    x = np.asarray(free.optimiser.x)
    want = tuple(
        f"{name}={'min' if x[k] - prob.lower[k] <= 1e-6 * max(hi - lo, 1.0) else 'max'}"
        for k, (name, lo, hi) in enumerate(zip(planner.DECISION_VARIABLES, prob.lower,
                                               prob.upper, strict=True))
        if min(x[k] - lo, hi - x[k]) <= 1e-6 * max(hi - lo, 1.0))
    assert free.on_bound == want
