"""The planner's dense re-check: a chosen plan that meets the limits only at the optimiser's
samples is refused. The situation is built here (a free lane, the optimiser replaced by one
that returns a chosen candidate), so the test does not depend on the planner's cost."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import afep_sumo.core.planner as planner
from afep_sumo.core import dynamics as dyn
from afep_sumo.core.ipso import OptimiseResult
from afep_sumo.core.planner import plan_lane_change
from tests.core.test_planner import PATH, agent, check_plan_limits, scene

P3 = replace(planner.PlannerParams(), plan_samples=3)  # the swarm sees t = 0, T/2, T only


def force(monkeypatch, pick):
    """Make the planner's optimiser return ``pick(lower, upper)``, scored by the real cost."""
    seen = {}

    def fake_optimise(prob, rng, params, **kwargs):
        x = np.asarray(pick(np.asarray(prob.lower, float), np.asarray(prob.upper, float)),
                       dtype=float)
        x = np.append(x, np.zeros(3 - x.size))  # no speed-ramp delay
        J, G = prob.cost(x[None, :])
        seen["G"] = G[0]
        return OptimiseResult(x=x, cost=float(J[0]), feasible=bool(np.all(G[0] <= 0.0)),
                              constraints=G[0], iterations=0, evaluations=1, history=J.copy(),
                              status="max_iterations", elapsed_s=0.0)

    monkeypatch.setattr(planner, "optimise_problem", fake_optimise)
    return seen


def free_lane_scene():
    return scene(agent(1, 0.0, 5.0, "sv"), leaders={0: None}, followers={0: None})


def test_a_plan_feasible_only_at_the_samples_is_refused(monkeypatch):
    # The quickest candidate at constant speed (shortest duration, end speed = start speed): a
    # 3 m lateral quintic over 2 s peaks at 5.77 * 3 / 2^2 = 4.3 m/s^2 of lateral acceleration
    # between the samples, where the three samples see none of it (at t = 0, T/2 and T the
    # quintic's d'' is 0 and, at constant speed, the path curves with the road only).
    sc = free_lane_scene()
    seen = force(monkeypatch, lambda lo, hi: np.array([lo[0], sc.ego.frenet.s_dot]))
    plan = plan_lane_change(sc, 0, PATH, P3, np.random.default_rng(0))
    assert np.all(seen["G"] <= 0.0), "the sampled check was meant to pass this candidate"
    assert plan.fallback and plan.kind == "fallback"
    assert plan.optimiser is not None and plan.optimiser.feasible
    # the candidate really breaks a limit on a dense grid: a quintic of 3 m in T seconds
    T = float(plan.optimiser.x[0])
    assert T == pytest.approx(P3.lc_duration_min_s)
    tau = np.linspace(0.0, 1.0, 401)
    lat = 3.0 / T**2 * (60 * tau - 180 * tau**2 + 120 * tau**3)  # d'' of 3 (10t^3 - 15t^4 + 6t^5)
    assert np.all(np.abs(lat[[0, 200, 400]]) < 1e-9)  # nothing at the three samples
    assert np.max(np.abs(lat)) > dyn.limits(P3).lat_accel


def test_the_same_check_accepts_a_plan_that_holds_everywhere(monkeypatch):
    # The slowest candidate (longest duration, highest end speed) meets every limit densely:
    # it is kept, and its dense trajectory holds the limits.
    seen = force(monkeypatch, lambda lo, hi: np.array([hi[0], hi[1]]))
    plan = plan_lane_change(free_lane_scene(), 0, PATH, P3, np.random.default_rng(0))
    assert np.all(seen["G"] <= 0.0)
    assert plan.kind == "lane_change" and not plan.fallback
    assert plan.duration == pytest.approx(P3.lc_duration_max_s)
    check_plan_limits(plan, P3)
