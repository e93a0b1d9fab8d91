"""benchmarks/steer_limited_duration.py: its shortest changes agree with the planner's own
steering-limited travel, and speeding up during a change shortens it less than the speed-up
alone would."""

from __future__ import annotations

import math

import pytest

from afep_sumo.core.params import PlannerParams
from afep_sumo.core.planner import shift_travel
from tests.benchmark_module import load_benchmark


def _module():
    return load_benchmark("steer_limited_duration")


def test_constant_speed_changes_travel_the_planners_steering_limited_distance() -> None:
    m = _module()
    p = PlannerParams()
    kappa_max = math.tan(math.radians(p.delta_max_deg)) / p.wheelbase_m
    travel = shift_travel(3.0, p)  # 36.6 m at 2 deg
    for v in (1.65, 2.5, 5.0):
        duration, dist = m.shortest_duration(v, v, 3.0, kappa_max)
        # the planner's X / v, to the search's 0.05 s step and 0.5 % (its small-angle reading
        # d''(s) of the curvature against the script's exact one, which is a little lower)
        assert abs(duration - travel / v) <= 0.005 * travel / v + 0.05
        assert dist == pytest.approx(v * duration, rel=1e-9)


def test_speeding_up_during_a_change_shortens_it_only_a_little() -> None:
    m = _module()
    p = PlannerParams()
    kappa_max = math.tan(math.radians(p.delta_max_deg)) / p.wheelbase_m
    slow, _ = m.shortest_duration(1.65, 1.65, 3.0, kappa_max)
    faster, travel = m.shortest_duration(1.65, 8.0, 3.0, kappa_max)
    assert slow == pytest.approx(22.2, abs=0.05)
    # at the mean speed of the faster change its travel would take far less time than it does
    assert 17.0 < faster < slow and travel / faster > 4.0
    # the shortest change is the one whose curvature peak just meets the limit
    kappa, _ = m.peak_curvature(1.65, 8.0, faster, 3.0)
    assert kappa == pytest.approx(kappa_max, rel=0.02)
