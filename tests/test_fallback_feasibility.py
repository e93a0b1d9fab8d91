"""benchmarks/fallback_feasibility.py: the groups of constraints that bind alone."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from afep_sumo.core.planner import BASE_CONSTRAINTS
from tests.benchmark_module import load_benchmark


def _module():
    return load_benchmark("fallback_feasibility")


class _Problem:
    """One decision variable x in [0, 1] on the grid; the steering limit holds for x >= 0.5,
    the gap to the PV for x <= 0.2, the gap to the follower (two rows) for x <= 0.6."""

    lower = np.array([0.0])
    upper = np.array([1.0])
    v0 = 3.0

    def __init__(self) -> None:
        self.constraint_names = BASE_CONSTRAINTS + ("gap[PV]", "gap[F]", "gap[F2]")

    def cost(self, X):
        x = X[:, 0]
        G = np.full((len(x), len(self.constraint_names)), -1.0)
        G[:, BASE_CONSTRAINTS.index("steer")] = 0.5 - x
        G[:, -3] = x - 0.2
        G[:, -2] = G[:, -1] = x - 0.6
        return np.zeros(len(x)), G


def _scene():
    agent = SimpleNamespace  # only the ids and the roles are read
    return SimpleNamespace(time=1.0, front=agent(vid="PV"), rear=agent(vid="F"),
                           adjacent_leaders={}, adjacent_followers={1: agent(vid="F2")})


def test_a_group_binds_alone_when_dropping_it_leaves_a_feasible_point() -> None:
    m = _module()
    out = m.analyse(_Problem(), _scene(), 1, (11,))
    assert out["feasible_points"] == 0
    # without the PV's gap x in [0.5, 0.6] is feasible; without the steering limit x <= 0.2;
    # the followers' two rows are two roles, neither of which alone frees a point
    assert out["feasible_without"] == ["gap: PV (front)", "steer"]


def test_a_problem_that_needs_two_groups_dropped_binds_in_none() -> None:
    m = _module()

    class Tight(_Problem):
        def cost(self, X):
            J, G = super().cost(X)
            G[:, -1] = 0.7 - X[:, 0]  # the target lane's follower: only x >= 0.7
            return J, G

    out = m.analyse(Tight(), _scene(), 1, (21,))
    assert out["feasible_points"] == 0
    # x >= 0.7 (follower) and x >= 0.5 (steer) against x <= 0.2 (PV) and x <= 0.6 (own-lane
    # follower): each group dropped alone still leaves two that exclude each other
    assert out["feasible_without"] == []
