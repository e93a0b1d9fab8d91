"""Tests of the risk fields (eqs. 9-14, 25) on hand-built ring scenes with analytic answers."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from afep_sumo.core import fields as F
from afep_sumo.core.params import ParamError, PlannerParams
from afep_sumo.core.scene import Agent, FrenetState, RoadInfo, Scene, VehicleState

R1 = 67.0  # reference radius [m]; lane 0 (outer) at d = -1.5, lane 1 (inner) at d = +1.5
OFFSETS = (-1.5, 1.5)
RING = RoadInfo(
    length=2 * math.pi * R1, closed=True, r1=R1, lane_offsets=OFFSETS, lane_width=3.0,
    goal_s=2 * math.pi * R1,
)
DEG = math.pi / 180.0


def agent(angle_deg, lane, speed, *, d=None, accel=0.0, length=5.0, road=RING, vid=""):
    """A vehicle driving counter-clockwise along a circle at the lane's offset (or ``d``)."""
    d = road.lane_offsets[lane] if d is None else d
    phi = angle_deg * DEG
    rho = road.r1 - d
    metric = rho / road.r1
    state = VehicleState(
        x=rho * math.cos(phi), y=rho * math.sin(phi), heading=phi + math.pi / 2, speed=speed,
        accel=accel, curvature=1.0 / rho, yaw_rate=speed / rho, length=length,
    )
    frenet = FrenetState(
        s=road.r1 * phi, d=d, s_dot=speed / metric, d_dot=0.0, s_ddot=accel / metric
    )
    return Agent(state=state, frenet=frenet, lane=lane, vid=vid)


def scene(ego, front=None, rear=None, leaders=None, followers=None, road=RING):
    other = [k for k in range(len(road.lane_offsets)) if k != ego.lane]
    leaders = leaders or {}
    followers = followers or {}
    return Scene(
        time=0.0, ego=ego, front=front, rear=rear,
        adjacent_leaders={k: leaders.get(k) for k in other},
        adjacent_followers={k: followers.get(k) for k in other},
        road=road, ref_curvature=1.0 / road.r1,
    )


P = PlannerParams(
    alpha=0.1, beta=1.0, w_lat=0.25, w_speed=1.0, w_heading=10.0, desired_speed_mps=5.0,
    lane_horizon_m=60.0, gamma0=10.0, gamma_alpha=0.5, gamma_beta=0.5, v_safe_mps=5.0,
    sigma0_m=10.0, sigma_lambda=0.5, delta_theta_deg=5.0, min_gap_angle_deg=0.1,
    lambda_c=1.0, xi_mps_per_rad=20.0, min_denominator_mps=0.1, phi_gain=100.0,
    gap_min_m=2.0, lead_time_gap_s=0.5, follow_time_gap_s=1.0, follow_safe_decel_mps2=3.0,
    virtual_gap_m=100.0,
)


def circle_to_global(s, d):
    phi = np.asarray(s) / R1
    rho = R1 - np.asarray(d)
    return np.stack([rho * np.cos(phi), rho * np.sin(phi)], axis=-1)


# ------------------------------------------------------------------------------------ U_a


@pytest.mark.parametrize("angle", [0.0, 30.0, 200.0, 359.0])
@pytest.mark.parametrize("lane", [0, 1])
def test_attraction_on_ring_is_the_papers_goal_term(angle, lane):
    ego = agent(angle, lane, 3.0)
    u = F.attraction_for_lane(scene(ego), lane, P)
    R = R1 - OFFSETS[lane]
    theta = angle * DEG
    # free lane: v_ref = v_des; the speed term compares v_des with v_ref -> 0
    assert u == pytest.approx(P.alpha * (R / R1) ** 2 * (2 * math.pi - theta) ** 2, rel=1e-12)


def test_attraction_at_start_is_a_full_lap():
    ego = agent(0.0, 1, 5.0)
    R = R1 - OFFSETS[1]
    assert F.attraction_for_lane(scene(ego), 1, P) == pytest.approx(
        P.alpha * (R / R1) ** 2 * (2 * math.pi) ** 2
    )


def test_attraction_reference_speed_and_horizon():
    ego = agent(0.0, 1, 5.0)
    near = agent(10.0, 1, 2.0)  # ~11.7 m ahead, within 60 m
    far = agent(80.0, 1, 2.0)  # ~91 m ahead: beyond the horizon
    base = P.alpha * ((R1 - 1.5) / R1) ** 2 * (2 * math.pi) ** 2
    assert F.attraction_for_lane(scene(ego, front=near), 1, P) == pytest.approx(
        base + P.beta * P.w_speed * (5.0 - 2.0) ** 2
    )
    assert F.attraction_for_lane(scene(ego, front=far), 1, P) == pytest.approx(base)
    fast = agent(10.0, 1, 9.0)  # faster leader: v_ref capped at v_des
    assert F.attraction_for_lane(scene(ego, front=fast), 1, P) == pytest.approx(base)
    assert F.lane_reference(scene(ego, front=near), 1, P) == (1.5, 2.0)
    # the horizon is measured bumper to bumper: centres 63 m apart (58 m between the 5 m cars)
    # are within 60 m, 66 m (61 m) are not

    def at(metres: float, lane: int = 1) -> Agent:
        return agent(metres / R1 / DEG, lane, 2.0)

    assert F.lane_reference(scene(ego, front=at(63.0)), 1, P) == (1.5, 2.0)
    assert F.lane_reference(scene(ego, front=at(66.0)), 1, P) == (1.5, P.desired_speed_mps)
    # a target-lane leader level with the ego (centres at the same s) is its lane's leader
    assert F.lane_reference(scene(ego, leaders={0: at(0.0, 0)}), 0, P) == (-1.5, 2.0)


def test_attraction_adjacent_lane_same_state_against_its_reference():
    ego = agent(40.0, 1, 2.5, d=1.2)
    lead0 = agent(45.0, 0, 3.0)
    sc = scene(ego, leaders={0: lead0})
    theta = 40.0 * DEG
    rem = 2 * math.pi - theta
    # current lane: own offset d = 1.2 in the arc and in the lateral cost
    cur = P.alpha * ((R1 - 1.2) / R1) ** 2 * rem**2 + P.beta * P.w_lat * (1.2 - 1.5) ** 2
    # adjacent lane 0: its own arc (d_lane = -1.5), lateral cost to -1.5, v_ref = 3
    adj = (
        P.alpha * ((R1 + 1.5) / R1) ** 2 * rem**2
        + P.beta * (P.w_lat * (1.2 + 1.5) ** 2 + P.w_speed * (5.0 - 3.0) ** 2)
    )
    assert F.attraction_for_lane(sc, 1, P) == pytest.approx(cur, rel=1e-12)
    assert F.attraction_for_lane(sc, 0, P) == pytest.approx(adj, rel=1e-12)


def test_attraction_heading_term_from_frenet_rates():
    ego = agent(0.0, 1, 5.0)
    f = ego.frenet
    ego = replace(ego, frenet=replace(f, d_dot=0.5))
    psi = math.atan(0.5 / (f.s_dot * (1 - 1.5 / R1)))
    base = P.alpha * ((R1 - 1.5) / R1) ** 2 * (2 * math.pi) ** 2
    assert F.attraction_for_lane(scene(ego), 1, P) == pytest.approx(
        base + P.beta * P.w_heading * psi**2
    )


@pytest.mark.parametrize(
    ("s", "expected"),
    [(0.0, 1.0), (0.25, 0.75), (1.0, 1.0), (1.5, 0.5), (-0.25, 0.25), (7.75, 0.25),
     (1.0 - 1e-3, 1e-3)],  # just before the goal: a few decimetres left, not a lap more
)
def test_goal_is_the_next_pass_on_a_closed_road(s, expected):
    L = RING.length
    assert F.goal_arc_remaining(s * L, RING) == pytest.approx(expected * L)


def test_goal_on_an_open_road_is_a_plain_difference():
    road = replace(RING, closed=False, goal_s=100.0)
    assert F.goal_arc_remaining([20.0, 130.0], road) == pytest.approx([80.0, -30.0])


# ------------------------------------------------------------------------------------ U_b


def test_gamma_and_sigma_formulas():
    p = replace(P, gamma0=3.0, gamma_alpha=0.2, gamma_beta=0.7, v_safe_mps=4.0, sigma0_m=6.0,
                sigma_lambda=0.3)
    assert F.repulsion_gamma(5.0, 2.0, p) == pytest.approx(3.0 * (1 + 0.2 * 5 / 4 + 0.7 * 2 / 4))
    assert F.repulsion_sigma(5.0, 2.0, p) == pytest.approx(6.0 * (1 + 0.3 * 5 / 4))
    assert F.repulsion_sigma(1.0, 7.0, p) == pytest.approx(6.0 * (1 + 0.3 * 7 / 4))
    # negative speeds count as stopped: never below the baselines
    assert F.repulsion_gamma(-5.0, -2.0, p) == pytest.approx(3.0)
    assert F.repulsion_sigma(-5.0, -2.0, p) == pytest.approx(6.0)
    # below 1 m/s the speeds count as they are (only negative ones are clipped)
    assert F.repulsion_gamma(0.5, 0.25, p) == pytest.approx(
        3.0 * (1 + 0.2 * 0.5 / 4 + 0.7 * 0.25 / 4))
    assert F.repulsion_sigma(0.5, 0.25, p) == pytest.approx(6.0 * (1 + 0.3 * 0.5 / 4))


def test_repulsion_hand_computed():
    ego = agent(0.0, 1, 5.0)
    front = agent(10.0, 1, 2.0)
    rho = R1 - 1.5
    gamma = 10.0 * (1 + 0.5 * 5 / 5 + 0.5 * 2 / 5)
    sigma = 10.0 * (1 + 0.5 * 5 / 5)
    ratio = 5.0 / 10.0  # Delta_theta 5 deg over a 10 deg gap
    dist = 2 * rho * math.sin(5.0 * DEG)
    expected = gamma * ratio * math.exp(-(dist**2) / (2 * sigma**2))
    assert F.front_repulsion(scene(ego, front=front), P) == pytest.approx(expected, rel=1e-12)


def test_repulsion_without_front_is_zero():
    assert F.front_repulsion(scene(agent(0.0, 1, 5.0)), P) == 0.0
    assert np.all(F.repulsive_force(scene(agent(0.0, 1, 5.0)), P) == 0.0)


def test_repulsion_floors_gap_for_coincident_and_behind():
    ego = agent(0.0, 1, 5.0)
    gamma = 10.0 * (1 + 0.5 + 0.5 * 3 / 5)
    for front in (agent(0.0, 1, 3.0), agent(-3.0, 1, 3.0)):
        u = F.front_repulsion(scene(ego, front=front), P)
        assert math.isfinite(u)
    u0 = F.front_repulsion(scene(ego, front=agent(0.0, 1, 3.0)), P)
    assert u0 == pytest.approx(gamma * 5.0 / 0.1)


def test_repulsion_grows_as_front_closes_in():
    ego = agent(0.0, 1, 5.0)
    u = [F.front_repulsion(scene(ego, front=agent(a, 1, 2.0)), P)
         for a in (40.0, 20.0, 10.0, 5.0, 2.0, 1.0, 0.5)]
    assert all(b > a for a, b in itertools.pairwise(u))


def _u_b_at(x, y, front, v_ego, p=P):
    """U_b of an ego at (x, y) on the ring: s and d from the circle (the projection)."""
    phi = math.atan2(y, x)
    s = R1 * phi
    return F.repulsion((x - front.state.x) ** 2 + (y - front.state.y) ** 2,
                       front.frenet.s - s, v_ego, front.state.speed, r1=R1, params=p)


@pytest.mark.parametrize(
    ("ego_angle", "ego_d", "front_angle", "front_d"),
    [(0.0, 1.5, 10.0, 1.5), (3.0, 0.4, 6.0, -1.5), (-5.0, -1.5, 0.5, 1.5), (0.0, 1.5, 2.0, 1.5)],
)
def test_repulsion_gradient_matches_finite_differences(ego_angle, ego_d, front_angle, front_d):
    front = agent(front_angle, 1, 2.0, d=front_d)
    rho = R1 - ego_d
    phi = ego_angle * DEG
    x, y = rho * math.cos(phi), rho * math.sin(phi)
    t = (-math.sin(phi), math.cos(phi))
    grad = F.repulsion_gradient(x - front.state.x, y - front.state.y, front.frenet.s - R1 * phi,
                                4.0, 2.0, t, metric=rho / R1, r1=R1, params=P)
    h = 1e-5
    fd = [(_u_b_at(x + h, y, front, 4.0) - _u_b_at(x - h, y, front, 4.0)) / (2 * h),
          (_u_b_at(x, y + h, front, 4.0) - _u_b_at(x, y - h, front, 4.0)) / (2 * h)]
    np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-9)
    assert np.linalg.norm(grad) > 0.0


def test_repulsion_gradient_is_vectorised_and_force_is_its_negative():
    front = agent(10.0, 1, 2.0)
    ego = agent(0.0, 1, 5.0)
    sc = scene(ego, front=front)
    force = F.repulsive_force(sc, P)
    phis = np.array([0.0, 1.0, 2.0]) * DEG
    rho = R1 - 1.5
    xs, ys = rho * np.cos(phis), rho * np.sin(phis)
    tangents = np.stack([-np.sin(phis), np.cos(phis)], axis=-1)
    grads = F.repulsion_gradient(xs - front.state.x, ys - front.state.y,
                                 front.frenet.s - R1 * phis, 5.0, 2.0, tangents,
                                 metric=rho / R1, r1=R1, params=P)
    assert grads.shape == (3, 2)
    np.testing.assert_allclose(force, -grads[0], rtol=1e-12)
    # the front vehicle pushes the ego back: the force points against the tangent
    assert force @ tangents[0] < 0.0


# ------------------------------------------------------------------------------------ U_c


def test_lane_change_hand_computed_with_wide_gaps():
    ego = agent(0.0, 1, 5.0)
    lead = agent(60.0, 0, 6.0)
    fol = agent(-60.0, 0, 4.0)
    r = F.lane_change_risk(scene(ego, leaders={0: lead}, followers={0: fol}), 0, P)
    s2 = 120.0 * DEG
    num = 5.0 - max(4.0, 6.0) + 20.0 * 5.0 * DEG
    den = (6.0 - 4.0) + 20.0 * s2
    assert r.phi == 1.0
    assert r.numerator_mps == pytest.approx(num)
    assert r.denominator_mps == pytest.approx(den)
    assert r.u_c == pytest.approx(P.lambda_c * abs(num / den), rel=1e-12)
    assert r.lead_gap_m == pytest.approx(R1 * 60 * DEG - 5.0)
    assert r.lead_gap_required_m == pytest.approx(2.0 + 0.5 * 5.0)
    assert r.follow_gap_required_m == pytest.approx(2.0 + 1.0 * 4.0)


def test_phi_grows_with_a_vehicle_alongside():
    ego = agent(0.0, 1, 5.0)
    fol = agent(-0.5, 0, 7.0)  # centre 0.58 m behind: bodies overlap along s
    r = F.lane_change_risk(scene(ego, followers={0: fol}), 0, P)
    g_f = R1 * 0.5 * DEG - 5.0
    req = 2.0 + 1.0 * 7.0 + (7.0 - 5.0) ** 2 / (2 * 3.0)
    assert r.follow_gap_m == pytest.approx(g_f)
    assert r.follow_gap_required_m == pytest.approx(req)
    assert r.phi == pytest.approx(1.0 + 100.0 * (req - g_f) / req)
    assert r.phi > 100.0
    # the virtual leader: virtual_gap_m ahead at v_des
    assert r.lead_gap_m == pytest.approx(P.virtual_gap_m)
    # at a crawl the speeds count as they are (only negative ones are clipped at 0): a
    # follower at 0.6 m/s behind an ego at 0.2 m/s, and one reversing
    crawl = agent(0.0, 1, 0.2)
    r = F.lane_change_risk(scene(crawl, followers={0: agent(-20.0, 0, 0.6)}), 0, P)
    assert r.follow_gap_required_m == pytest.approx(2.0 + 1.0 * 0.6 + 0.4**2 / (2 * 3.0))
    assert r.lead_gap_required_m == pytest.approx(2.0 + 0.5 * 0.2)
    r = F.lane_change_risk(scene(crawl, followers={0: agent(-20.0, 0, -0.6)}), 0, P)
    assert r.follow_gap_required_m == pytest.approx(2.0)


def test_lane_change_virtual_neighbours():
    ego = agent(0.0, 1, 5.0)
    r = F.lane_change_risk(scene(ego), 0, P)
    le = 5.0
    s2 = 2 * (P.virtual_gap_m + le) / R1
    num = 5.0 - max(5.0, 5.0) + 20.0 * 5.0 * DEG
    assert r.denominator_mps == pytest.approx(0.0 + 20.0 * s2)
    assert r.u_c == pytest.approx(abs(num) / (20.0 * s2))
    assert r.phi == 1.0


def test_lane_change_denominator_floor():
    ego = agent(0.0, 1, 5.0)
    lead = agent(2.0, 0, 0.0)
    fol = agent(-2.0, 0, 30.0)  # gap closing far faster than xi * S2
    r = F.lane_change_risk(scene(ego, leaders={0: lead}, followers={0: fol}), 0, P)
    assert r.denominator_mps == P.min_denominator_mps
    assert r.ratio == pytest.approx(abs(5.0 - 30.0 + 20 * 5 * DEG) / 0.1)
    assert math.isfinite(r.u_c)
    # coincident vehicles: all floors, finite
    same = agent(0.0, 0, 5.0)
    r = F.lane_change_risk(scene(ego, leaders={0: same}, followers={0: same}), 0, P)
    assert math.isfinite(r.u_c) and r.denominator_mps == P.min_denominator_mps


def test_lane_change_risk_grows_as_follower_closes_in():
    ego = agent(0.0, 1, 5.0)
    lead = agent(30.0, 0, 5.0)
    u = [F.lane_change_risk(scene(ego, leaders={0: lead}, followers={0: agent(a, 0, 6.0)}),
                            0, P).u_c for a in (-40.0, -25.0, -15.0, -10.0, -6.0, -3.0, -1.0)]
    assert all(b > a for a, b in itertools.pairwise(u))


def test_lane_change_array_agrees_with_scene_path():
    rng = np.random.default_rng(3)
    for _ in range(20):
        v = rng.uniform(-2, 20, 3)
        a_lead, a_fol = rng.uniform(-5, 30), rng.uniform(-30, 5)
        ego = agent(0.0, 1, v[0], length=4.5)
        lead = agent(a_lead, 0, v[1], length=6.0)
        fol = agent(a_fol, 0, v[2], length=12.0)
        r = F.lane_change_risk(scene(ego, leaders={0: lead}, followers={0: fol}), 0, P)
        arr = F.lane_change_field(
            [v[0]], [v[1]], [v[2]], [lead.frenet.s], [-fol.frenet.s], [4.5], [6.0], [12.0],
            r1=R1, params=P,
        )
        assert arr.shape == (1,)
        assert arr[0] == pytest.approx(r.u_c, rel=1e-12)


# ------------------------------------------------------------------------- total and eq. 25


def test_total_field_sums_the_parts():
    ego = agent(0.0, 1, 5.0)
    sc = scene(ego, front=agent(10.0, 1, 2.0), leaders={0: agent(2.0, 0, 1.5)},
               followers={0: agent(-6.0, 0, 3.5)})
    total = F.total_field(sc, P, target_lane=0)
    parts = (F.attraction_for_lane(sc, 1, P) + F.front_repulsion(sc, P)
             + F.lane_change_risk(sc, 0, P).u_c)
    assert total == pytest.approx(parts, rel=1e-12)
    assert F.best_adjacent_lane(sc, P) == 0
    assert F.total_field(sc, P) == pytest.approx(total)
    single = replace(RING, lane_offsets=(0.0,))
    lone = scene(agent(0.0, 0, 5.0, road=single), road=single)
    assert F.best_adjacent_lane(lone, P) is None
    assert F.total_field(lone, P) == pytest.approx(F.attraction_for_lane(lone, 0, P))


def test_rate_of_attraction_alone_is_analytic():
    ego = agent(30.0, 1, 5.0)
    sc = scene(ego)
    # U = alpha (rem m / r1)^2 + const, rem' = -s_dot; U_c with virtual vehicles is constant
    m = 1 - 1.5 / R1
    rem = 2 * math.pi * R1 - ego.frenet.s
    expected = -2 * P.alpha * (rem * m / R1) * (m / R1) * ego.frenet.s_dot
    assert F.total_field_rate(sc, P) == pytest.approx(expected, rel=1e-6)


@pytest.mark.parametrize("to_global", [None, circle_to_global])
def test_rate_with_front_vehicle_matches_chain_rule(to_global):
    # away from the goal at angle 0 = 360 deg, where the goal term jumps by design
    ego = agent(30.0, 1, 5.0)
    front = agent(36.0, 1, 2.0)
    sc = scene(ego, front=front)
    rate = F.total_field_rate(sc, P, dt=1e-3, to_global=to_global)
    # chain rule by hand: U_a as above; U_b = G (dth / g) exp(-D / (2 sig^2))
    m = 1 - 1.5 / R1
    rem = 2 * math.pi * R1 - ego.frenet.s
    du_a = -2 * P.alpha * (rem * m / R1) * (m / R1) * ego.frenet.s_dot
    gap = (front.frenet.s - ego.frenet.s) / R1
    gap_dot = (front.frenet.s_dot - ego.frenet.s_dot) / R1
    rho = R1 - 1.5
    dphi = gap
    dist_sq = (2 * rho * math.sin(dphi / 2)) ** 2
    dist_sq_dot = 2 * rho**2 * math.sin(dphi) * gap_dot  # d/dt of 2 rho^2 (1 - cos dphi)
    G = F.repulsion_gamma(5.0, 2.0, P)
    sig = F.repulsion_sigma(5.0, 2.0, P)
    dth = 5 * DEG
    e = math.exp(-dist_sq / (2 * sig**2))
    du_b = G * e * (-dth / gap**2 * gap_dot - dth / gap * dist_sq_dot / (2 * sig**2))
    assert rate == pytest.approx(du_a + du_b, rel=1e-5)


def test_propagate_scene_moves_the_lateral_offset_with_its_rate():
    """d(tau) = d + d_dot tau + d_ddot tau^2 / 2, at a tau other than 1 (so that a rate
    divided by tau instead of multiplied shows)."""
    ego = agent(0.0, 1, 5.0)
    ego = replace(ego, frenet=replace(ego.frenet, d_dot=0.4, d_ddot=0.2))
    moved = F.propagate_scene(scene(ego), 0.5).ego.frenet
    assert moved.d == pytest.approx(1.5 + 0.4 * 0.5 + 0.5 * 0.2 * 0.25, abs=1e-12)
    assert moved.d_dot == pytest.approx(0.4 + 0.2 * 0.5, abs=1e-12)


def test_the_force_takes_the_road_tangent_from_the_heading_less_its_error():
    """Eq. 11's default tangent: the ego's heading minus its heading error against the road
    (eq. 7); an ego heading 5 deg off the road with a lateral rate that says so gets the
    road's own tangent, the same force as with the tangent given explicitly."""
    front = agent(10.0, 1, 2.0)
    ego = agent(0.0, 1, 5.0)
    err = 5.0 * DEG
    state = replace(ego.state, heading=ego.state.heading + err)
    # d_dot / (s_dot (1 - kappa d)) = tan(err): the Frenet rates agree with the heading
    f = ego.frenet
    fr = replace(f, d_dot=math.tan(err) * f.s_dot * (1.0 - f.d / R1))
    sc = scene(replace(ego, state=state, frenet=fr), front=front)
    road_tangent = np.array([-math.sin(0.0), math.cos(0.0)])  # the ring's tangent at 0 deg
    np.testing.assert_allclose(F.repulsive_force(sc, P),
                               F.repulsive_force(sc, P, tangent=road_tangent), atol=1e-12)


def test_propagate_scene_kinematics():
    ego = agent(0.0, 1, 5.0, accel=1.0)
    sc = F.propagate_scene(scene(ego), 0.5)
    f = ego.frenet
    assert sc.time == 0.5
    assert sc.ego.frenet.s == pytest.approx(f.s + f.s_dot * 0.5 + 0.5 * f.s_ddot * 0.25)
    assert sc.ego.state.speed == pytest.approx(5.5)
    rho = R1 - 1.5
    # the Taylor step leaves the circle at third order only (v a tau^3 / (2 rho))
    assert math.hypot(sc.ego.state.x, sc.ego.state.y) == pytest.approx(rho, abs=1e-2)
    small = F.propagate_scene(scene(ego), 0.05).ego.state
    assert math.hypot(small.x, small.y) == pytest.approx(rho, abs=1e-5)
    assert small.heading == pytest.approx(ego.state.heading + 0.05 * 5.0 / rho)


# ------------------------------------------------------------------------------- grid maps


def test_field_maps_agree_with_scene_path_at_the_ego():
    ego = agent(0.0, 1, 5.0)
    sc = scene(ego, front=agent(10.0, 1, 2.0), leaders={0: agent(2.0, 0, 1.5)},
               followers={0: agent(-6.0, 0, 3.5)})
    s_grid = np.linspace(-20.0, 30.0, 11)  # contains 0 = ego.s
    d_grid = np.array([-2.0, -1.5, 0.0, 1.5, 2.0])
    for to_global in (None, circle_to_global):
        maps = F.field_maps(sc, P, s_grid, d_grid, target_lane=0, to_global=to_global)
        i, j = 3, 4  # d = 1.5, s = 0
        assert maps["s"][i, j] == 0.0 and maps["d"][i, j] == 1.5
        assert maps["U_a"][i, j] == pytest.approx(F.attraction_for_lane(sc, 1, P), rel=1e-12)
        assert maps["U_b"][i, j] == pytest.approx(F.front_repulsion(sc, P), rel=1e-9)
        assert maps["U_c"][i, j] == pytest.approx(F.lane_change_risk(sc, 0, P).u_c, rel=1e-12)
        assert maps["U_total"][i, j] == pytest.approx(F.total_field(sc, P, 0), rel=1e-9)
        for key in ("U_a", "U_b", "U_c", "U_total", "lane"):
            assert maps[key].shape == (5, 11)
            assert np.all(np.isfinite(maps[key]))
    # at the outer lane centre the map's U_a is the scene's U_a for an ego there
    ego0 = agent(0.0, 0, 5.0)
    sc0 = scene(ego0, front=sc.adjacent_leaders[0], leaders={1: sc.front})
    assert maps["U_a"][1, 4] == pytest.approx(F.attraction_for_lane(sc0, 0, P), rel=1e-12)


def test_field_maps_chord_distance_matches_global_on_ring():
    ego = agent(0.0, 1, 5.0)
    sc = scene(ego, front=agent(10.0, 1, 2.0))
    s_grid = np.linspace(-30.0, 40.0, 15)
    d_grid = np.linspace(-3.0, 3.0, 7)
    chord = F.field_maps(sc, P, s_grid, d_grid)
    exact = F.field_maps(sc, P, s_grid, d_grid, to_global=circle_to_global)
    np.testing.assert_allclose(chord["U_b"], exact["U_b"], rtol=1e-9, atol=1e-12)
    # U_b peaks below the front vehicle: behind it, in its lane
    assert chord["U_b"][:, 0].max() < chord["U_b"][:, 10].max()


def test_field_maps_rejects_bad_grids():
    sc = scene(agent(0.0, 1, 5.0))
    with pytest.raises(ValueError, match="s_grid"):
        F.field_maps(sc, P, np.zeros((2, 2)), [0.0])
    with pytest.raises(ValueError, match="to_global"):
        F.field_maps(replace(sc, front=agent(5.0, 1, 1.0)), P, [0.0], [0.0],
                     to_global=lambda s, d: np.zeros((3, 3)))


# ------------------------------------------------------------------------------ validation


@pytest.mark.parametrize(
    ("name", "value"),
    [("v_safe_mps", 0.0), ("sigma0_m", 0.0), ("min_gap_angle_deg", 0.0),
     ("min_denominator_mps", -1.0), ("gap_min_m", 0.0), ("follow_safe_decel_mps2", 0.0),
     ("sigma_lambda", -0.1), ("lead_time_gap_s", -1.0), ("follow_time_gap_s", -1.0),
     ("virtual_gap_m", float("nan"))],
)
def test_bad_parameters_are_named(name, value):
    sc = scene(agent(0.0, 1, 5.0), front=agent(5.0, 1, 1.0))
    with pytest.raises(ValueError, match=name):
        F.front_repulsion(sc, replace(P, **{name: value}))
    with pytest.raises(ValueError, match="road.length"):
        F.front_repulsion(replace(sc, road=replace(RING, length=0.0)), P)


def test_bad_lanes_are_named():
    sc = scene(agent(0.0, 1, 5.0))
    with pytest.raises(ValueError, match="lane"):
        F.attraction_for_lane(sc, 2, P)
    with pytest.raises(ValueError, match="target_lane"):
        F.lane_change_risk(sc, 1, P)
    with pytest.raises(ValueError, match="r1"):
        F.front_repulsion(replace(sc, road=replace(RING, r1=0.0)), P)


# -------------------------------------------------------------------------------- property

finite = st.floats(allow_nan=False, allow_infinity=False)
angles = st.floats(-1e4, 1e4, allow_nan=False)
speeds = st.floats(-50.0, 1e3, allow_nan=False)
offsets = st.floats(-30.0, 30.0, allow_nan=False)


@st.composite
def vehicles(draw, lane):
    return agent(draw(angles), lane, draw(speeds), d=draw(offsets),
                 accel=draw(st.floats(-10, 10)), length=draw(st.floats(0.0, 20.0)))


@st.composite
def scenes(draw):
    ego = draw(vehicles(draw(st.sampled_from([0, 1]))))
    other = 1 - ego.lane

    def maybe(lane):
        return draw(st.one_of(st.none(), vehicles(lane)))

    sc = scene(ego, front=maybe(ego.lane), rear=maybe(ego.lane), leaders={other: maybe(other)},
               followers={other: maybe(other)})
    f = ego.frenet
    ego = replace(ego, frenet=replace(f, d_dot=draw(st.floats(-20, 20)), s_dot=draw(speeds)))
    return replace(sc, ego=ego)


@settings(max_examples=150, deadline=None)
@given(sc=scenes())
def test_every_field_is_finite_for_any_finite_scene(sc):
    values = [
        F.attraction_for_lane(sc, 0, P), F.attraction_for_lane(sc, 1, P),
        F.front_repulsion(sc, P), F.total_field(sc, P), F.total_field_rate(sc, P),
    ]
    r = F.lane_change_risk(sc, 1 - sc.ego.lane, P)
    values += [r.u_c, r.phi, r.ratio, r.denominator_mps]
    assert all(math.isfinite(v) for v in values)
    assert r.phi >= 1.0 and r.u_c >= 0.0
    assert np.all(np.isfinite(F.repulsive_force(sc, P)))
    s0 = sc.ego.frenet.s
    maps = F.field_maps(sc, P, s0 + np.linspace(-50, 50, 7), np.linspace(-5, 5, 4))
    assert all(np.all(np.isfinite(v)) for v in maps.values())


@settings(max_examples=100, deadline=None)
@given(dist_sq=st.floats(0.0, 1e200), gap=st.floats(-1e100, 1e100),
       v1=st.floats(-1e50, 1e50), v2=st.floats(-1e50, 1e50))
def test_repulsion_is_finite_over_huge_ranges(dist_sq, gap, v1, v2):
    u = F.repulsion(dist_sq, gap, v1, v2, r1=R1, params=P)
    assert np.isfinite(u) and u >= 0.0


@settings(max_examples=100, deadline=None)
@given(v=st.lists(st.floats(-1e50, 1e50), min_size=3, max_size=3),
       gaps=st.lists(st.floats(-1e50, 1e50), min_size=2, max_size=2),
       lengths=st.lists(st.floats(0.0, 1e3), min_size=3, max_size=3))
def test_lane_change_is_finite_over_huge_ranges(v, gaps, lengths):
    u = F.lane_change_field(*v, *gaps, *lengths, r1=R1, params=P)
    assert np.isfinite(u) and u >= 0.0


def test_public_field_functions_refuse_bad_arguments_by_name() -> None:
    ego = agent(0.0, 1, 5.0)
    sc = scene(ego, front=agent(10.0, 1, 2.0))
    one = np.ones(3)
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError, match="r1 must be > 0"):
            F.attraction(one, one, one, one, one, one, kappa_ref=0.0, r1=bad, params=P)
        with pytest.raises(ValueError, match="r1 must be > 0"):
            F.repulsion(one, one, one, one, r1=bad, params=P)
        with pytest.raises(ValueError, match="r1 must be > 0"):
            F.repulsion_gradient(one, one, one, one, one, np.ones((3, 2)), metric=one, r1=bad,
                                 params=P)
        with pytest.raises(ValueError, match="r1 must be > 0"):
            F.lane_change_field(one, one, one, one, one, one, one, one, r1=bad, params=P)
    with pytest.raises(ValueError, match="tangent must have shape"):
        F.repulsion_gradient(one, one, one, one, one, np.ones((3, 3)), metric=one, r1=R1,
                             params=P)
    with pytest.raises(ValueError, match="tau must be finite"):
        F.propagate_scene(sc, math.inf)
    for dt in (0.0, -0.1, math.nan):
        with pytest.raises(ValueError, match="dt must be finite and > 0"):
            F.total_field_rate(sc, P, dt=dt)
    with pytest.raises(ValueError, match="s_grid must be a non-empty 1-D array"):
        F.field_maps(sc, P, np.zeros((2, 2)), np.zeros(3))
    with pytest.raises(ValueError, match="d_grid must be a non-empty 1-D array"):
        F.field_maps(sc, P, np.zeros(3), np.zeros(0))


#: the fields' divisors, each refused at 0 by its declared range (the fields do not check them)
_POSITIVE = ("v_safe_mps", "sigma0_m", "min_gap_angle_deg", "min_denominator_mps", "gap_min_m",
             "follow_safe_decel_mps2")
#: the parameters the fields accept at 0
_NON_NEGATIVE = ("sigma_lambda", "lead_time_gap_s", "follow_time_gap_s", "virtual_gap_m")


def test_parameter_ranges_keep_every_field_finite_at_their_bounds() -> None:
    for name in _POSITIVE:
        with pytest.raises(ParamError, match=rf"planner\.{name}: must be in \(0,"):
            replace(P, **{name: 0.0})
        assert getattr(replace(P, **{name: 1e-9}), name) == 1e-9
    # at the lowest values the ranges allow, every field of a crowded scene stays finite:
    # an ego at rest, a stopped front vehicle touching it, an IV alongside in the target lane
    ego = agent(0.0, 1, 0.0)
    sc = scene(ego, front=agent(5.0 / R1 * 180.0 / math.pi, 1, 0.0),
               leaders={0: agent(0.0, 0, 0.0)}, followers={0: agent(-1.0, 0, 0.0)})
    floor = replace(P, **{name: 1e-9 for name in _POSITIVE}, **{n: 0.0 for n in _NON_NEGATIVE})
    for params in (floor, replace(P, **{n: 0.0 for n in _NON_NEGATIVE})):
        risk = F.lane_change_risk(sc, 0, params)
        values = (F.front_repulsion(sc, params), F.total_field(sc, params),
                  F.total_field(sc, params, target_lane=0), risk.u_c, risk.phi,
                  F.attraction_for_lane(sc, 0, params))
        assert all(math.isfinite(v) for v in values), values
    with pytest.raises(ParamError, match=r"planner\.sigma_lambda: must be in \[0,"):
        replace(P, sigma_lambda=-1e-9)


def test_heading_error_is_eq_7() -> None:
    # atan2(d_dot, |s_dot (1 - kappa d)|): the ground speed along the road at offset d
    kappa = 1.0 / R1
    got = F.heading_error([5.0, -5.0, 5.0], [1.0, 1.0, -0.5], kappa, [1.5, 1.5, -1.5])
    want = [math.atan2(1.0, 5.0 * (1 - 1.5 * kappa)), math.atan2(1.0, 5.0 * (1 - 1.5 * kappa)),
            math.atan2(-0.5, 5.0 * (1 + 1.5 * kappa))]
    np.testing.assert_allclose(got, want, rtol=1e-12)


def test_attraction_measures_the_arc_at_d_unless_told_otherwise() -> None:
    args = (np.array([100.0, 50.0]), np.array([1.5, -1.0]), np.array([4.0, 6.0]),
            np.array([0.01, -0.02]), np.array([1.5, 1.5]), np.array([5.0, 5.0]))
    kw = {"kappa_ref": 1.0 / R1, "r1": R1, "params": P}
    np.testing.assert_array_equal(F.attraction(*args, **kw),
                                  F.attraction(*args, **kw, d_arc=args[1]))
    assert not np.array_equal(F.attraction(*args, **kw),
                              F.attraction(*args, **kw, d_arc=np.zeros(2)))
