"""The arc-length lateral profile (``planner.lateral_profile = "arc"``, experimental): the lane
change's lateral quintic in the share of the road travelled, ``sigma = (s - s0) / S``."""

from __future__ import annotations

import math
import warnings
from dataclasses import replace

import numpy as np
import pytest

from afep_sumo.core import dynamics as dyn
from afep_sumo.core import ipso_kernel, quintic
from afep_sumo.core.params import PlannerParams
from afep_sumo.core.planner import (
    ARC_V_MIN_MPS,
    LaneChangeProblem,
    plan_lane_change,
    search_lane_change,
)
from tests.core.test_planner import OFFSETS, PATH, agent, case1_scene, scene

ARC = PlannerParams(lateral_profile="arc", kernel="numpy")
TIME = PlannerParams(kernel="numpy")


def moving_scene():
    """Case 1's scene with the ego already moving sideways and braking (a replan's start)."""
    sc = case1_scene()
    ego = agent(1, 0.0, 4.0, "sv", d_off=-0.2, d_dot=-0.15, accel=-0.4, d_ddot=-0.02)
    return scene(ego, front=sc.front, leaders=sc.adjacent_leaders,
                 followers=sc.adjacent_followers)


def oracle_lateral(fr, d1, T, v_end, ramp, t):
    """d and its first three time derivatives of the arc form, computed independently: the
    longitudinal quintic, sigma from it, the quintic in sigma with the start rates converted,
    and the chain rule by finite differences of d(t) on a fine grid."""
    lon = quintic.solve_coefficients(
        0.0, T, quintic.longitudinal_boundary(fr.s, fr.s_dot, fr.s_ddot, v_end, T, ramp)[0])
    span = float(quintic.evaluate(lon, np.array([T]))[0][0, 0]) - fr.s
    v = fr.s_dot
    b = np.array([fr.d, fr.d_dot * span / v, (fr.d_ddot - fr.d_dot * fr.s_ddot / v)
                  * (span / v) ** 2, d1, 0.0, 0.0])
    c = quintic.solve_coefficients(0.0, 1.0, b)

    def d_of_t(tt):
        s = quintic.evaluate(lon, tt)[0][0]
        return quintic.evaluate(c, (s - fr.s) / span)[0][0]

    h = 1e-3
    d = d_of_t(t)
    dp, dm = d_of_t(t + h), d_of_t(t - h)
    d1_t = (dp - dm) / (2 * h)
    d2_t = (dp - 2 * d + dm) / (h * h)
    return d, d1_t, d2_t, lon


def test_the_cost_is_the_dynamics_of_the_arc_form_computed_independently():
    sc = moving_scene()
    prob = LaneChangeProblem(sc, 0, PATH, ARC, limit_tightening=0.0)
    X = np.array([[9.0, 3.0, 0.0], [14.0, 6.0, 0.4], [6.5, 4.5, 0.2]])
    J, G = prob.cost(X)
    prof6 = prob.profiles(X)
    fr = sc.ego.frenet
    for i, (T, v_end, ramp) in enumerate(X):
        t = prob.basis.tau * T
        inner = t[1:-1]  # central differences need both neighbours inside [0, T]
        d, dd, ddd, lon = oracle_lateral(fr, OFFSETS[0], T, v_end, ramp, inner)
        np.testing.assert_allclose(prof6[0, 1:-1, i], d, atol=1e-9)
        np.testing.assert_allclose(prof6[1, 1:-1, i], dd, atol=1e-6)
        np.testing.assert_allclose(prof6[2, 1:-1, i], ddd, atol=1e-4)
        # the limit rows from the problem's own profiles through the dynamics module
        s = quintic.evaluate(lon, t)
        lat_j = np.gradient(prof6[2, :, i], t)  # jerk does not enter the eq. 18 rows
        prof = dyn.frenet_dynamics(s[1][0], s[2][0], s[3][0], prof6[0, :, i], prof6[1, :, i],
                                   prof6[2, :, i], lat_j, PATH.curvature(s[0][0]), ARC)
        np.testing.assert_allclose(G[i, :4], dyn.limit_margins(prof, ARC), atol=1e-5)


def test_an_arc_plan_starts_in_the_ego_state_and_its_samples_are_its_own_pose():
    sc = moving_scene()
    plan = plan_lane_change(sc, 0, PATH, ARC, np.random.default_rng(3))
    assert plan.kind == "lane_change" and math.isfinite(plan.lat_span)
    fr = sc.ego.frenet
    s, sd, sdd, d, dd, ddd = plan.frenet_at(plan.t0)
    assert (s, sd, sdd) == pytest.approx((fr.s, fr.s_dot, fr.s_ddot), abs=1e-9)
    assert (d, dd, ddd) == pytest.approx((fr.d, fr.d_dot, fr.d_ddot), abs=1e-9)
    assert plan.lateral_at(plan.t0 + 0.3) == pytest.approx(plan.frenet_at(plan.t0 + 0.3)[3:])
    end = plan.frenet_at(plan.t0 + plan.duration + 2.0)
    assert end[3:] == pytest.approx((OFFSETS[0], 0.0, 0.0), abs=1e-9)
    tr = plan.trajectory
    for k in (0, len(tr.t) // 3, len(tr.t) - 1):
        x, y, _, v, _ = plan.pose_at(float(tr.t[k]))
        assert (x, y, v) == pytest.approx((tr.x[k], tr.y[k], tr.speed[k]), abs=1e-9)
    # the dense samples: d is the quintic in the share of the road travelled
    sig = (tr.s - tr.s[0]) / plan.lat_span
    np.testing.assert_allclose(tr.d, quintic.evaluate(plan.lat_coeffs, sig)[0][0], atol=1e-9)
    assert sig[-1] == pytest.approx(1.0)


def test_a_change_that_speeds_up_is_shorter_in_the_arc_form():
    """From a crawl (1.65 m/s) into a free lane: d(t) puts the path's sharpest bend where the
    ego is still slow, d(sigma) keeps the bend where the road is; the same limits, a shorter
    change."""
    ego = agent(1, 0.0, 1.65, "sv")
    sc = scene(ego, leaders={0: None}, followers={0: None})
    rng = np.random.default_rng(0)
    t_time = plan_lane_change(sc, 0, PATH, TIME, rng).duration
    arc = plan_lane_change(sc, 0, PATH, ARC, np.random.default_rng(0))
    assert arc.kind == "lane_change"
    assert arc.duration < 0.75 * t_time
    # the figures docs/paper_mapping.md and the README quote (18.2 s over 61 m, 11.2 s over
    # 37.5 m)
    assert t_time == pytest.approx(18.2, abs=0.1) and arc.duration == pytest.approx(11.2, abs=0.1)
    assert arc.trajectory.s[-1] - arc.trajectory.s[0] == pytest.approx(37.5, abs=0.2)
    tr = arc.trajectory
    assert np.max(np.abs(tr.steer_manoeuvre)) <= math.radians(ARC.delta_max_deg) + 1e-9


def test_the_compiled_kernel_refuses_the_arc_form_and_the_search_runs_on_numpy():
    if not ipso_kernel.numba_available():
        pytest.skip("numba is not installed")
    sc = case1_scene()
    prob = LaneChangeProblem(sc, 0, PATH, ARC)
    with pytest.raises(ipso_kernel.KernelUnsupported, match="arc"):
        ipso_kernel.pack_problem(prob)
    ipso_kernel._unsupported_warned.clear()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        on_numba = search_lane_change(sc, 0, PATH, PlannerParams(lateral_profile="arc",
                                                                 kernel="numba"),
                                      np.random.default_rng(5))
    assert any(issubclass(w.category, ipso_kernel.KernelFallbackWarning) for w in caught)
    on_numpy = search_lane_change(sc, 0, PATH, ARC, np.random.default_rng(5))
    np.testing.assert_array_equal(on_numba.optimiser.x, on_numpy.optimiser.x)


def test_a_slow_start_uses_the_floor_speed_for_the_start_rates():
    """At a standstill the start's d_dot / s_dot has no value: the conversion uses
    ``ARC_V_MIN_MPS`` and the plan still starts at the ego's offset."""
    ego = agent(1, 0.0, 0.0, "sv", d_dot=0.0)
    sc = scene(ego, leaders={0: None}, followers={0: None})
    prob = LaneChangeProblem(sc, 0, PATH, ARC)
    J, G = prob.cost(np.array([[20.0, 4.0, 0.0]]))
    assert np.all(np.isfinite(J)) and np.all(np.isfinite(G))
    assert prob.profiles(np.array([[20.0, 4.0, 0.0]]))[0, 0, 0] == pytest.approx(OFFSETS[1])
    assert ARC_V_MIN_MPS == 0.5  # the value docs/paper_mapping.md gives


def test_a_change_from_rest_is_planned_within_the_steering_limit():
    """From rest the first sample has no speed: its path curvature is the road's (not a
    straight path's, which read the whole 2.36 deg of road-following steering as manoeuvre
    steering and refused every change from rest, however long and gentle)."""
    ego = agent(1, 0.0, 0.0, "sv")
    sc = scene(ego, leaders={0: None}, followers={0: None})
    prob = LaneChangeProblem(sc, 0, PATH, ARC)
    steer = prob.constraint_names.index("steer")
    _, G = prob.cost(np.array([[20.0, 7.0, 0.0]]))  # 70 m of road for the 3 m
    assert G[0, steer] < -0.3
    found = search_lane_change(sc, 0, PATH, ARC, np.random.default_rng(3))
    assert found.plan is not None, found.reason
    t = np.linspace(found.plan.t0, found.plan.t0 + found.plan.duration, 200)
    man = np.array([dyn.frenet_dynamics(*_rates(found.plan, ti), PATH.curvature(
        found.plan.frenet_at(ti)[0]), ARC).steer_manoeuvre for ti in t])
    assert np.max(np.abs(man)) <= math.radians(ARC.delta_max_deg) + 1e-9


def _rates(plan, t):
    s, s_dot, s_ddot, d, d_dot, d_ddot = plan.frenet_at(t)
    return s_dot, s_ddot, 0.0, d, d_dot, d_ddot, 0.0


def test_a_change_that_barely_travels_is_refused():
    """A stopped ego and ``v_end = 0``: the arc form's sigma would stay near 0 at every sample,
    so no limit would see the sideways motion and the plan's end would put the ego in the
    other lane at once. Such candidates are refused."""
    ego = agent(1, 0.0, 0.0, "sv")
    sc = scene(ego, leaders={0: None}, followers={0: None})
    prob = LaneChangeProblem(sc, 0, PATH, ARC)
    X = np.array([[10.0, 0.0, 0.0], [10.0, 4.0, 0.0]])
    J, G = prob.cost(X)
    assert G[0, 3] >= 1e3  # barely moving: refused (the steering column)
    assert np.all(np.isfinite(G[1]))  # 20 m of road: evaluated as usual
    found = search_lane_change(sc, 0, PATH, replace(ARC, lc_end_speed_delta_mps=3.0,
                                                    desired_speed_mps=0.05, max_speed_mps=0.05),
                               np.random.default_rng(0))
    assert found.plan is None
