"""Vehicle dynamics and the eq. 18 limits: analytic circles and Frenet vs global trajectories."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from afep_sumo.core import dynamics as dyn
from afep_sumo.core import quintic
from afep_sumo.core.params import ParamError, PlannerParams

P = PlannerParams()


def _circle_profile(R: float, d: float, v: float, n: int = 5) -> dyn.DynamicsProfile:
    """Constant offset d on a CCW reference circle of radius R, ground speed v."""
    s_dot = v / (1.0 - d / R)
    z = np.zeros(n)
    return dyn.frenet_dynamics(z + s_dot, z, z, z + d, z, z, z, 1.0 / R, P)


@pytest.mark.parametrize("d", [-1.5, 0.0, 1.5])
def test_circle_at_constant_offset(d):
    R, v = 67.0, 5.0
    prof = _circle_profile(R, d, v)
    r = R - d  # d > 0 is towards the centre of a left curve
    np.testing.assert_allclose(prof.curvature, 1.0 / r, rtol=1e-12)
    np.testing.assert_allclose(prof.speed, v, rtol=1e-12)
    np.testing.assert_allclose(prof.yaw_rate, v / r, rtol=1e-12)
    np.testing.assert_allclose(prof.lat_accel, v * v / r, rtol=1e-12)
    np.testing.assert_allclose(prof.accel, 0.0, atol=1e-12)
    np.testing.assert_allclose(prof.lat_jerk, 0.0, atol=1e-12)
    np.testing.assert_allclose(prof.steer_abs, math.atan(P.wheelbase_m / r), rtol=1e-12)
    np.testing.assert_allclose(prof.steer_manoeuvre, 0.0, atol=1e-14)
    np.testing.assert_allclose(prof.slip, math.atan(P.lr_m / r), rtol=1e-12)


@pytest.mark.parametrize("d", [-1.5, 0.0, 1.5])
def test_a_sample_at_rest_follows_the_road(d):
    """At rest the rates give 0 / 0 for the path's curvature; it is the road's at the offset,
    so the manoeuvre steering is 0 (read as a straight path, it was the whole road-following
    steering: 2.36 deg on the 65.5 m lane, and a plan from rest failed its limit)."""
    R = 65.5
    prof = _circle_profile(R, d, 0.0)
    np.testing.assert_allclose(prof.curvature, 1.0 / (R - d), rtol=1e-12)
    np.testing.assert_allclose(prof.steer_manoeuvre, 0.0, atol=1e-14)
    np.testing.assert_allclose(prof.steer_abs, math.atan(P.wheelbase_m / (R - d)), rtol=1e-12)
    # just above the threshold the rates decide, and give the same
    slow = _circle_profile(R, d, 10.0 * dyn.STANDSTILL_MPS)
    np.testing.assert_allclose(slow.curvature, 1.0 / (R - d), rtol=1e-9)


def test_limit_margins_on_a_circle_and_the_steering_reference():
    R, d, v = 65.5, 0.0, 10.0
    prof = _circle_profile(R, d, v)
    g = dyn.limit_margins(prof, P)
    assert g.shape == (4,)
    ay = v * v / R
    assert g[0] == pytest.approx(ay / (P.a_y_max_g * P.g_mps2) - 1.0)
    assert g[1] == pytest.approx((v / R) * v / (P.mu * P.g_mps2) - 1.0)
    assert g[2] == pytest.approx(math.atan(P.lr_m / R) / math.radians(P.beta_max_deg) - 1.0)
    assert g[3] == pytest.approx(-1.0)  # no manoeuvre steering
    g_abs = dyn.limit_margins(prof, replace(P, steer_reference="absolute"))
    # Following the 65.5 m lane needs atan(2.7 / 65.5) = 2.36 deg > 2 deg (BRIEF).
    assert math.degrees(math.atan(P.wheelbase_m / R)) == pytest.approx(2.36, abs=0.01)
    assert g_abs[3] == pytest.approx(math.atan(P.wheelbase_m / R) / math.radians(2.0) - 1.0)
    assert g_abs[3] > 0
    with pytest.raises(ValueError, match="steer_reference"):
        dyn.limit_margins(prof, replace(P, steer_reference="wheel"))


def test_yaw_rate_limit_uses_the_speed_floor():
    z = np.zeros(3)
    # Nearly at rest on a tight curve: the limit mu g / max(v, eps) uses eps.
    prof = dyn.frenet_dynamics(z + 0.01, z, z, z, z, z, z, 0.5, P)
    g = dyn.limit_margins(prof, P, v_floor_mps=0.1)
    assert g[1] == pytest.approx(0.01 * 0.5 * 0.1 / (P.mu * P.g_mps2) - 1.0)


def _lane_change_on_circle(R: float, dt: float):
    """A lane change (3 m outwards in 6 s) with a speed change, in Frenet and global form."""
    t = np.arange(0.0, 6.0 + dt / 2, dt)
    lat = quintic.solve_coefficients(0.0, 6.0, np.array([1.5, 0.0, 0.0, -1.5, 0.0, 0.0]))
    lon = quintic.solve_coefficients(
        0.0, 6.0, quintic.longitudinal_boundary(0.0, 5.0, 0.3, 6.0, 6.0)[0])
    d = quintic.evaluate(lat, t)
    s = quintic.evaluate(lon, t)
    phi = s[0][0] / R
    r = R - d[0][0]
    return t, s, d, r * np.cos(phi), r * np.sin(phi)


def test_frenet_dynamics_match_the_global_finite_differences():
    R = 67.0
    t, s, d, x, y = _lane_change_on_circle(R, 0.005)
    prof = dyn.frenet_dynamics(s[1][0], s[2][0], s[3][0], d[0][0], d[1][0], d[2][0], d[3][0],
                               1.0 / R, P)
    kroad = dyn.offset_curvature(1.0 / R, d[0][0])
    tr = dyn.global_trajectory_dynamics(t, x, y, P, kappa_road=kroad)
    g = tr.dynamics
    inner = slice(5, -5)
    for name, rel in (("speed", 1e-6), ("accel", 1e-4), ("curvature", 1e-4),
                      ("lat_accel", 1e-4), ("yaw_rate", 1e-4), ("steer_abs", 1e-4),
                      ("steer_manoeuvre", 1e-4), ("slip", 1e-4), ("lat_jerk", 1e-3)):
        ref = getattr(prof, name)[inner]
        np.testing.assert_allclose(getattr(g, name)[inner], ref,
                                   atol=rel * np.abs(ref).max(), err_msg=name)
    # Heading: tangent of the circle plus the Frenet heading offset.
    psi = s[0][0] / R + np.pi / 2 + np.arctan2(d[1][0], s[1][0] * (1.0 - d[0][0] / R))
    np.testing.assert_allclose(tr.heading, psi, atol=1e-5)
    np.testing.assert_allclose(dyn.limit_margins(g, P)[:3], dyn.limit_margins(prof, P)[:3],
                               atol=1e-5)
    # The manoeuvre is outwards (a right turn relative to the road): negative manoeuvre steer.
    assert prof.steer_manoeuvre.min() < 0


def test_global_dynamics_without_road_curvature():
    t = np.linspace(0.0, 2.0, 201)
    x, y = 10.0 * t, np.zeros_like(t)
    g = dyn.global_trajectory_dynamics(t, x, y, P).dynamics
    np.testing.assert_allclose(g.speed, 10.0)
    np.testing.assert_allclose(g.curvature, 0.0, atol=1e-12)
    np.testing.assert_allclose(g.steer_manoeuvre, g.steer_abs)
    with pytest.raises(ValueError, match="increasing"):
        dyn.global_trajectory_dynamics(t[::-1], x, y, P)
    with pytest.raises(ValueError, match="shape"):
        dyn.global_trajectory_dynamics(t, x[:-1], y, P)


@settings(max_examples=100, deadline=None)
@given(
    s_dot=st.floats(0.0, 20.0), d=st.floats(-3.0, 3.0), d_dot=st.floats(-2.0, 2.0),
    s_ddot=st.floats(-5.0, 5.0), d_ddot=st.floats(-3.0, 3.0), kr=st.floats(-0.05, 0.05),
)
def test_frenet_dynamics_are_finite(s_dot, d, d_dot, s_ddot, d_ddot, kr):
    a = np.array([1.0])
    prof = dyn.frenet_dynamics(a * s_dot, a * s_ddot, a * 0.1, a * d, a * d_dot, a * d_ddot,
                               a * 0.1, kr, P)
    for name in ("speed", "accel", "curvature", "lat_accel", "lat_jerk", "yaw_rate", "slip",
                 "steer_abs", "steer_manoeuvre"):
        assert np.all(np.isfinite(getattr(prof, name))), name
    assert np.all(np.isfinite(dyn.limit_margins(prof, P)))


def test_lateral_jerk_is_the_derivative_of_the_lateral_acceleration():
    # a changing offset on a curved reference, with s accelerating and its jerk non-zero:
    # every term of the analytic jerk (s''' (1 - kappa d), 2 kappa s'' d', kappa s' d'') matters
    t = np.linspace(0.0, 4.0, 4001)
    kr = 1.0 / 67.0
    s_dot, s_ddot, s_dddot = 5.0 + 0.6 * t + 0.15 * t**2, 0.6 + 0.3 * t, np.full_like(t, 0.3)
    d = 1.5 * np.sin(0.8 * t)
    d1, d2, d3 = 1.2 * np.cos(0.8 * t), -0.96 * np.sin(0.8 * t), -0.768 * np.cos(0.8 * t)
    prof = dyn.frenet_dynamics(s_dot, s_ddot, s_dddot, d, d1, d2, d3, kr, P)
    numeric = np.gradient(prof.lat_accel, t, edge_order=2)
    np.testing.assert_allclose(prof.lat_jerk[5:-5], numeric[5:-5], rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(prof.accel[5:-5], np.gradient(prof.speed, t)[5:-5], rtol=1e-4,
                               atol=1e-6)


def test_records_are_frozen():
    prof = _circle_profile(67.0, 0.0, 5.0)
    g = dyn.global_trajectory_dynamics(np.arange(5.0), np.arange(5.0), np.zeros(5), P)
    for obj, name in ((prof, "speed"), (dyn.limits(P), "slip"), (g, "t")):
        with pytest.raises(AttributeError):
            setattr(obj, name, 0.0)


def test_yaw_limit_uses_a_speed_floor_of_0_1_mps_by_default():
    # at 0.05 m/s the yaw-rate limit mu g / max(v, 0.1): margin = 1 rad/s * 0.1 / (mu g) - 1
    z = np.zeros(3)
    prof = dyn.DynamicsProfile(speed=z + 0.05, accel=z, curvature=z, lat_accel=z, lat_jerk=z,
                               yaw_rate=z + 1.0, slip=z, steer_abs=z, steer_road=z,
                               steer_manoeuvre=z)
    g = dyn.limit_margins(prof, P)
    assert g[1] == pytest.approx(0.1 / (P.mu * P.g_mps2) - 1.0)
    assert dyn.limit_margins(prof, P, v_floor_mps=0.05)[1] == pytest.approx(
        0.05 / (P.mu * P.g_mps2) - 1.0)
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="v_floor_mps"):
            dyn.limit_margins(prof, P, v_floor_mps=bad)


def test_bad_inputs_are_refused():
    t, x = np.arange(5.0), np.arange(5.0)
    for tt, xx, yy, what in (
        (t[:2], x[:2], x[:2], "at least 3"),
        (t[:3], x[:3], x[:3] * 0, None),  # 3 samples are enough
        (np.stack([t, t]), np.stack([x, x]), np.stack([x, x]), "1-D"),
        (np.array([0.0, 1.0, 1.0, 2.0, 3.0]), x, x, "strictly increasing"),
        (t, x, np.array([0.0, 1.0, np.nan, 3.0, 4.0]), "finite"),
        (np.array([0.0, 1.0, 2.0, 3.0, np.inf]), x, x, "finite"),
    ):
        if what is None:
            dyn.global_trajectory_dynamics(tt, xx, yy, P)
        else:
            with pytest.raises(ValueError, match=what):
                dyn.global_trajectory_dynamics(tt, xx, yy, P)
    # a limit that is not a finite number > 0 never reaches limits(): the parameters refuse it
    for name, bad in (("mu", 0.0), ("mu", math.inf), ("a_y_max_g", -0.1), ("g_mps2", math.nan),
                      ("beta_max_deg", 0.0), ("delta_max_deg", 0.0), ("steer_reference", "x")):
        with pytest.raises(ParamError, match=rf"planner\.{name}: must be"):
            replace(P, **{name: bad})
