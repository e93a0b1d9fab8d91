"""The planner's fast cost on a road whose curvature varies: the eq. 18 rows it finds through
its curvature table (``LaneChangeProblem._set_curvature_table``, indexed by each sample's own
arc length) against the same candidate taken through the output trajectory, whose road
curvature comes from the reference path at every sample (``planner._profiles_to_trajectory``,
``dynamics.limit_margins``): an independent route to the same numbers."""

from __future__ import annotations

import numpy as np
import pytest

from afep_sumo.core import dynamics as dyn
from afep_sumo.core import quintic
from afep_sumo.core.planner import LaneChangeProblem, _profiles_to_trajectory
from tests.core.test_ipso_kernel import CIRCLE, ELLIPSE, P, agent, scene

CANDIDATES = ([6.0, 6.0, 0.0], [9.0, 4.0, 0.3], [4.0, 7.5, 0.55], [12.0, 3.0, 0.1])


def _trajectory_profile(prob: LaneChangeProblem, x: list[float]) -> dyn.DynamicsProfile:
    """The candidate ``x`` at the problem's sample times, through the output trajectory."""
    T, v_end, ramp = x
    tr = T * np.asarray(prob.basis.tau)
    lat = quintic.solve_coefficients(
        0.0, T, np.array([prob.d0, prob.lat_state[1], prob.lat_state[2], prob.d1, 0.0, 0.0]))
    lon = quintic.solve_coefficients(
        0.0, T, quintic.longitudinal_boundary(prob.s0, prob.v0, prob.a0, v_end, T, ramp)[0])
    d, dd, ddd, dddd = (v[0] for v in quintic.evaluate(lat, tr))
    s, sd, sdd, sddd = (v[0] for v in quintic.evaluate(lon, tr))
    return _profiles_to_trajectory(tr, s, sd, sdd, sddd, d, dd, ddd, dddd, prob.path, P)[1]


def _limit_rows_via_trajectory(prob: LaneChangeProblem, x: list[float]) -> np.ndarray:
    prof = _trajectory_profile(prob, x)
    return np.asarray(dyn.limit_margins(prof, P, v_floor_mps=prob.v_floor))


@pytest.mark.parametrize("path_name", ["ellipse", "circle"])
def test_the_fast_cost_sees_the_road_curvature_the_trajectory_has(path_name: str) -> None:
    path = {"ellipse": ELLIPSE, "circle": CIRCLE}[path_name]
    sc = scene(agent(1, 0.0, 6.0, "sv", accel=0.3), leaders={0: None}, followers={0: None})
    prob = LaneChangeProblem(sc, 0, path, P, limit_tightening=0.0)
    # the ellipse (80 x 55 m) takes the table; the circle the constant-curvature shortcut
    assert (prob._kr_const is None) == (path_name == "ellipse")
    kappa = path.curvature(prob.s0 + np.linspace(0.0, 80.0, 9))
    assert (np.ptp(kappa) > 0.002) == (path_name == "ellipse")
    for x in CANDIDATES:
        G = prob.cost(np.array([x]))[1][0]
        n_lim = len(dyn.LIMIT_NAMES)
        np.testing.assert_allclose(G[:n_lim], _limit_rows_via_trajectory(prob, x), atol=5e-6,
                                   err_msg=f"candidate {x}")
