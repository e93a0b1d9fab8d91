"""Tests of afep_sumo.core.frenet (paper eqs. 3-8).

Oracles: polar coordinates on a circle (s = R * angle, d = R - r, and the polar kinematics of
a vehicle changing radius), the arc length of a sine curve by scipy.integrate.quad, brute-force
nearest points, and finite differences of trajectories.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad
from scipy.interpolate import splev, splprep
from scipy.spatial import cKDTree

from afep_sumo.core.frenet import ReferencePath, unwrap_s

R = 67.0
AMP, WAVE = 5.0, 50.0  # sine path y = AMP sin(2 pi x / WAVE), 0 <= x <= 100 [m]


def _ring_points(radius: float = R, step_deg: float = 1.0) -> np.ndarray:
    a = np.deg2rad(np.arange(0.0, 360.0, step_deg))
    return np.column_stack([radius * np.cos(a), radius * np.sin(a)])


@pytest.fixture(scope="module")
def ring() -> ReferencePath:
    return ReferencePath(_ring_points(), closed=True)


@pytest.fixture(scope="module")
def sine() -> ReferencePath:
    x = np.arange(0.0, 101.0)
    return ReferencePath(np.column_stack([x, AMP * np.sin(2 * np.pi * x / WAVE)]))


def _polar(rng: np.random.Generator, n: int, d_max: float = 4.0):
    theta = rng.uniform(0.0, 2 * np.pi, n)
    d = rng.uniform(-d_max, d_max, n)
    r = R - d
    return np.column_stack([r * np.cos(theta), r * np.sin(theta)]), theta, d


def _angle_diff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.angle(np.exp(1j * (np.asarray(a) - np.asarray(b))))


# ----------------------------------------------------------------------------- the ring
def test_ring_length_curvature_heading(ring: ReferencePath) -> None:
    assert ring.closed
    assert ring.length == pytest.approx(2 * np.pi * R, rel=1e-4)
    s = np.linspace(0.0, ring.length, 2000, endpoint=False)
    np.testing.assert_allclose(ring.curvature(s), 1.0 / R, rtol=5e-3)
    np.testing.assert_allclose(_angle_diff(ring.heading(s), s / R + np.pi / 2), 0.0, atol=1e-6)
    a = s / R
    np.testing.assert_allclose(ring.position(s), np.column_stack([R * np.cos(a), R * np.sin(a)]),
                               atol=1e-5)


def test_ring_to_frenet_matches_polar(ring: ReferencePath) -> None:
    xy, theta, d = _polar(np.random.default_rng(3), 500)
    s_f, d_f = ring.to_frenet(xy)
    assert s_f.shape == d_f.shape == (500,)
    assert np.all((s_f >= 0) & (s_f < ring.length))
    np.testing.assert_allclose(_angle_diff(s_f / R, theta), 0.0, atol=1e-8)
    np.testing.assert_allclose(d_f, d, atol=1e-6)  # positive towards the centre (left of CCW)
    assert np.abs(ring.to_global(s_f, d_f) - xy).max() < 1e-3
    assert np.abs(ring.to_global(s_f, d_f) - xy).max() < 1e-7  # actually far better


def test_ring_far_points_use_the_slow_path(ring: ReferencePath) -> None:
    xy, theta, d = _polar(np.random.default_rng(4), 50, d_max=40.0)
    s_f, d_f = ring.to_frenet(xy)
    # the spline's normals are off by ~5e-8 rad: far points see it magnified by d / R
    np.testing.assert_allclose(_angle_diff(s_f / R, theta), 0.0, atol=2e-7)
    np.testing.assert_allclose(d_f, d, atol=1e-6)


def test_ring_seam_is_continuous(ring: ReferencePath) -> None:
    eps = np.array([-1e-6, -1e-9, 0.0, 1e-9, 1e-6])  # polar angles around 0 [rad]
    for r in (R - 3.0, R, R + 3.0):
        xy = np.column_stack([r * np.cos(eps), r * np.sin(eps)])
        s, d = ring.to_frenet(xy)
        assert np.all((s >= 0) & (s < ring.length))
        assert s[0] > ring.length - 1e-3 and s[-1] < 1e-3
        np.testing.assert_allclose(unwrap_s(s, 0.0, ring.length), R * eps, atol=1e-6)
        np.testing.assert_allclose(d, R - r, atol=1e-6)
        np.testing.assert_allclose(ring.to_global(s, d), xy, atol=1e-7)
    # to_global is continuous across the seam and periodic in s
    s = np.array([-1e-7, 0.0, 1e-7, ring.length - 1e-7, ring.length, ring.length + 1e-7])
    p = ring.to_global(s, 2.0)
    assert np.abs(np.diff(p[:3], axis=0)).max() < 1e-6
    np.testing.assert_allclose(p[3:], p[[0, 1, 2]], atol=1e-9)


def test_circle_helper_start_angle() -> None:
    path = ReferencePath.circle(R, n_points=720, start_angle=np.pi / 2)
    np.testing.assert_allclose(path.position(0.0), [[0.0, R]], atol=1e-7)
    assert path.heading(0.0)[0] == pytest.approx(np.pi, abs=1e-7)
    s, d = path.to_frenet([R, 0.0])  # polar angle 0 = 3/4 of the lap from pi/2
    assert s[0] == pytest.approx(0.75 * path.length, abs=1e-6)
    assert d[0] == pytest.approx(0.0, abs=1e-7)


def test_closing_point_duplicate_is_dropped(ring: ReferencePath) -> None:
    pts = _ring_points()
    dup = ReferencePath(np.vstack([pts, pts[:1]]), closed=True)
    assert dup.length == pytest.approx(ring.length, rel=1e-12)


def test_scalar_and_single_point_shapes(ring: ReferencePath) -> None:
    assert ring.position(1.0).shape == (1, 2)
    assert ring.heading(1.0).shape == (1,)
    assert ring.curvature(np.array([1.0, 2.0])).shape == (2,)
    s, d = ring.to_frenet(np.array([R + 1.0, 0.0]))
    assert s.shape == d.shape == (1,)
    assert ring.to_global(np.array([1.0, 2.0, 3.0]), 0.5).shape == (3, 2)


# ----------------------------------------------------------------------------- open paths
def test_sine_length_and_shape(sine: ReferencePath) -> None:
    k = 2 * np.pi / WAVE
    exact, _ = quad(lambda x: np.sqrt(1 + (AMP * k * np.cos(k * x)) ** 2), 0, 100, limit=200)
    assert not sine.closed
    assert sine.length == pytest.approx(exact, rel=1e-6)
    p = sine.position(np.linspace(0.0, sine.length, 1000))
    np.testing.assert_allclose(p[:, 1], AMP * np.sin(k * p[:, 0]), atol=1e-4)
    # curvature of y = f(x): f'' / (1 + f'^2)^1.5, positive for a left turn
    s = np.linspace(5.0, sine.length - 5.0, 300)
    x = sine.position(s)[:, 0]
    f1, f2 = AMP * k * np.cos(k * x), -AMP * k * k * np.sin(k * x)
    kappa_max = AMP * k * k  # spline through points 1 m apart: curvature within 0.6 %
    np.testing.assert_allclose(sine.curvature(s), f2 / (1 + f1**2) ** 1.5, atol=6e-3 * kappa_max)


@pytest.mark.slow
def test_sine_round_trip_and_foot_points(sine: ReferencePath) -> None:
    rng = np.random.default_rng(5)
    s = rng.uniform(0.0, sine.length, 400)
    d = rng.uniform(-3.0, 3.0, 400)  # radius of curvature >= 12.7 m
    xy = sine.to_global(s, d)
    s_f, d_f = sine.to_frenet(xy)
    np.testing.assert_allclose(s_f, s, atol=1e-5)
    np.testing.assert_allclose(d_f, d, atol=1e-6)
    assert np.abs(sine.to_global(s_f, d_f) - xy).max() < 1e-3
    # brute-force oracle: |d| is the distance to the nearest of many points of the path
    dense = sine.position(np.linspace(0.0, sine.length, 200_001))[::4]
    # (x and y apart: one (400, 50001) temporary less at a time, 10x faster than (..., 2))
    dist = np.sqrt(np.min((xy[:, 0, None] - dense[None, :, 0]) ** 2
                          + (xy[:, 1, None] - dense[None, :, 1]) ** 2, axis=1))
    assert np.all(np.abs(d_f) <= dist + 1e-9)
    assert np.all(np.abs(d_f) >= dist - 1e-3)


def test_open_path_straight_continuation(sine: ReferencePath) -> None:
    for s_end in (0.0, sine.length):
        p = sine.position(s_end)[0]
        psi = sine.heading(s_end)[0]
        t, n = np.array([np.cos(psi), np.sin(psi)]), np.array([-np.sin(psi), np.cos(psi)])
        sign = -1.0 if s_end == 0.0 else 1.0
        for ahead, lat in ((3.0, 1.0), (20.0, -2.0)):
            xy = p + sign * ahead * t + lat * n
            s, d = sine.to_frenet(xy)
            assert s[0] == pytest.approx(s_end + sign * ahead, abs=1e-7)
            assert d[0] == pytest.approx(lat, abs=1e-7)
            np.testing.assert_allclose(sine.to_global(s, d)[0], xy, atol=1e-7)
            assert sine.curvature(s)[0] == 0.0


def test_closed_ellipse_round_trip() -> None:
    a = np.linspace(0.0, 2 * np.pi, 200, endpoint=False)
    path = ReferencePath(np.column_stack([80 * np.cos(a), 50 * np.sin(a)]), closed=True)
    rng = np.random.default_rng(6)
    s = rng.uniform(0.0, path.length, 300)
    d = rng.uniform(-4.0, 4.0, 300)  # smallest radius of curvature 50^2 / 80 = 31 m
    xy = path.to_global(s, d)
    s_f, d_f = path.to_frenet(xy)
    np.testing.assert_allclose(unwrap_s(s_f, s, path.length), s, atol=1e-5)
    np.testing.assert_allclose(d_f, d, atol=1e-6)
    np.testing.assert_allclose(path.to_global(s_f, d_f), xy, atol=1e-3)
    # curvature of the ellipse at its vertices: a / b^2 and b / a^2
    s_ends = path.to_frenet(np.array([[80.0, 0.0], [0.0, 50.0]]))[0]
    np.testing.assert_allclose(path.curvature(s_ends), [80 / 50**2, 50 / 80**2], rtol=1e-3)


def test_sparse_and_dense_lookup_grids_agree(monkeypatch: pytest.MonkeyPatch,
                                             ring: ReferencePath) -> None:
    """Large roads keep the look-up grid sparse (binary search): same answers."""
    import afep_sumo.core.frenet as frenet

    monkeypatch.setattr(frenet, "_DENSE_GRID_MAX_CELLS", 0)
    sparse = ReferencePath(_ring_points(), closed=True)
    assert sparse._g_table is None and ring._g_table is not None
    xy, _, _ = _polar(np.random.default_rng(9), 300, d_max=12.0)  # some beyond the band
    for got, want in zip(sparse.to_frenet(xy), ring.to_frenet(xy), strict=True):
        np.testing.assert_allclose(got, want, atol=1e-9)


# ----------------------------------------------------------------------------- dynamic states
def _radius_changing_vehicle(t: np.ndarray):
    """Global trajectory on the ring: polar radius rho(t), angle phi(t), with derivatives."""
    rho = R - 2.0 * np.sin(0.3 * t)
    rho_d, rho_dd = -0.6 * np.cos(0.3 * t), 0.18 * np.sin(0.3 * t)
    phi = 0.05 * t + 0.002 * t**2
    phi_d, phi_dd = 0.05 + 0.004 * t, 0.004 + 0.0 * t
    e_r = np.exp(1j * phi)
    z = rho * e_r
    v = rho_d * e_r + rho * phi_d * 1j * e_r
    a = (rho_dd - rho * phi_d**2) * e_r + (rho * phi_dd + 2 * rho_d * phi_d) * 1j * e_r
    frenet = (R * phi, R - rho, R * phi_d, -rho_d, R * phi_dd, -rho_dd)
    return [np.column_stack([w.real, w.imag]) for w in (z, v, a)], frenet


def test_global_to_frenet_state_matches_polar_kinematics(ring: ReferencePath) -> None:
    t = np.linspace(0.0, 30.0, 80)
    (xy, v, a), (s, d, s_dot, d_dot, s_ddot, d_ddot) = _radius_changing_vehicle(t)
    out = ring.global_to_frenet_state(xy, v, a)
    np.testing.assert_allclose(unwrap_s(out[0], s, ring.length), s, atol=1e-5)
    np.testing.assert_allclose(out[1], d, atol=1e-6)
    np.testing.assert_allclose(out[2], s_dot, atol=1e-4)
    np.testing.assert_allclose(out[3], d_dot, atol=1e-5)
    np.testing.assert_allclose(out[4], s_ddot, atol=2e-3)  # kappa' of the spline: ~1e-6 /m^2
    np.testing.assert_allclose(out[5], d_ddot, atol=2e-4)
    # the paper's eq. 6 puts kappa s_dot^2 / (1 - kappa d) into s_ddot: 1 m/s^2 off here
    paper_s_ddot = s_ddot + (s_dot**2 / R) / (1 - d / R)
    assert np.abs(out[4] - paper_s_ddot).max() > 0.5


def test_global_to_frenet_state_against_finite_differences(ring: ReferencePath) -> None:
    t = np.linspace(1.0, 25.0, 40)
    h = 1e-3
    (xy, v, a), _ = _radius_changing_vehicle(t)
    s, _, s_dot, d_dot, s_ddot, d_ddot = ring.global_to_frenet_state(xy, v, a)
    sd = [ring.to_frenet(_radius_changing_vehicle(t + k * h)[0][0]) for k in (-1, 0, 1)]
    s_m, s_0, s_p = (unwrap_s(x[0], s, ring.length) for x in sd)
    d_m, d_0, d_p = (x[1] for x in sd)
    np.testing.assert_allclose(s_dot, (s_p - s_m) / (2 * h), atol=1e-4)
    np.testing.assert_allclose(d_dot, (d_p - d_m) / (2 * h), atol=1e-5)
    np.testing.assert_allclose(s_ddot, (s_p - 2 * s_0 + s_m) / h**2, atol=5e-3)
    np.testing.assert_allclose(d_ddot, (d_p - 2 * d_0 + d_m) / h**2, atol=5e-3)


def test_frenet_to_global_state_against_finite_differences(sine: ReferencePath) -> None:
    """On the sine path kappa and kappa' both matter (|kappa'| up to 0.008 1/m^2)."""

    def frenet(t: np.ndarray):
        return (10 + 8 * t + 0.3 * t**2, 1.5 * np.sin(0.7 * t), 8 + 0.6 * t,
                1.05 * np.cos(0.7 * t), 0.6 + 0 * t, -0.735 * np.sin(0.7 * t))

    t = np.linspace(0.0, 9.0, 60)
    h = 1e-3
    xy, v, a = sine.frenet_to_global_state(*frenet(t))
    pos = [sine.to_global(*frenet(t + k * h)[:2]) for k in (-1, 0, 1)]
    np.testing.assert_allclose(xy, pos[1], atol=1e-12)
    np.testing.assert_allclose(v, (pos[2] - pos[0]) / (2 * h), atol=1e-4)
    # tolerance: the spline's kappa' jumps at its knots and |p'| = 1 +- 2e-7 (the dropped
    # terms -kappa' d s_dot^2 and -2 kappa s_dot d_dot are up to ~1 m/s^2 here)
    np.testing.assert_allclose(a, (pos[2] - 2 * pos[1] + pos[0]) / h**2, atol=3e-2)
    heading = sine.frenet_heading_to_global(*frenet(t)[:4])
    np.testing.assert_allclose(_angle_diff(heading, np.arctan2(v[:, 1], v[:, 0])), 0, atol=1e-12)


def test_dynamic_round_trips(ring: ReferencePath, sine: ReferencePath) -> None:
    rng = np.random.default_rng(8)
    n = 200
    for path in (ring, sine):
        state = (rng.uniform(0.0, path.length, n), rng.uniform(-3.0, 3.0, n),
                 rng.uniform(-20, 20, n), rng.uniform(-3, 3, n),
                 rng.uniform(-5, 5, n), rng.uniform(-2, 2, n))
        back = path.global_to_frenet_state(*path.frenet_to_global_state(*state))
        np.testing.assert_allclose(unwrap_s(back[0], state[0], path.length) if path.closed
                                   else back[0], state[0], atol=1e-5)
        for got, want in zip(back[1:], state[1:], strict=True):
            np.testing.assert_allclose(got, want, atol=1e-5)
        xy, v, a = (rng.uniform(-1, 1, (n, 2)) for _ in range(3))
        xy = path.to_global(state[0], state[1])
        v, a = 10 * v, 3 * a
        again = path.frenet_to_global_state(*path.global_to_frenet_state(xy, v, a))
        for got, want in zip(again, (xy, v, a), strict=True):
            np.testing.assert_allclose(got, want, atol=1e-5)


def test_heading_formula_matches_paper_for_forward_motion(ring: ReferencePath) -> None:
    s, d = np.array([10.0, 200.0]), np.array([1.5, -1.5])
    s_dot, d_dot = np.array([5.0, 8.0]), np.array([0.4, -0.3])
    psi = ring.heading(s)
    paper = psi + np.arctan(d_dot / (s_dot * (1 - ring.curvature(s) * d)))
    np.testing.assert_allclose(_angle_diff(ring.frenet_heading_to_global(s, d, s_dot, d_dot),
                                           paper), 0, atol=1e-12)
    # reversing points backwards, at standstill along the path
    back = ring.frenet_heading_to_global(s, d, -s_dot, 0.0)
    np.testing.assert_allclose(_angle_diff(back, psi + np.pi), 0, atol=1e-12)
    np.testing.assert_allclose(_angle_diff(ring.frenet_heading_to_global(s, d, 0, 0), psi), 0,
                               atol=1e-12)


# ----------------------------------------------------------------------------- unwrap_s
def test_unwrap_s() -> None:
    L = 100.0
    np.testing.assert_allclose(unwrap_s([99.0, 1.0, 50.0, 150.0, -60.0], 0.0, L),
                               [-1.0, 1.0, 50.0, 50.0, 40.0])
    assert unwrap_s(-50.0, 0.0, L) == pytest.approx(50.0)  # interval is half-open on the left
    np.testing.assert_allclose(unwrap_s(2.0, np.array([0.0, 95.0, 400.0]), L), [2, 102, 402])
    with pytest.raises(ValueError, match="length"):
        unwrap_s(1.0, 0.0, 0.0)


@settings(max_examples=100, deadline=None)
@given(st.floats(-1e4, 1e4), st.floats(-1e4, 1e4), st.floats(1.0, 1e3))
def test_unwrap_s_property(s: float, s_ref: float, length: float) -> None:
    u = float(unwrap_s(s, s_ref, length))
    k = (u - s) / length
    assert abs(k - round(k)) < 1e-6
    assert s_ref - length / 2 - 1e-9 <= u <= s_ref + length / 2 + 1e-9


# ----------------------------------------------------------------------------- properties
_RING = ReferencePath(_ring_points(), closed=True)
_X = np.arange(0.0, 101.0)
_SINE = ReferencePath(np.column_stack([_X, AMP * np.sin(2 * np.pi * _X / WAVE)]))
_rate = st.floats(-50.0, 50.0)


@settings(max_examples=150, deadline=None)
@given(st.sampled_from(["ring", "sine"]), st.floats(-1000.0, 1000.0), st.floats(-0.95, 0.95),
       _rate, _rate, _rate, _rate)
def test_outputs_finite_in_the_valid_band(name: str, s: float, frac: float, s_dot: float,
                                          d_dot: float, s_ddot: float, d_ddot: float) -> None:
    path = _RING if name == "ring" else _SINE
    kappa = abs(float(path.curvature(s)[0]))
    d = frac / kappa if kappa > 1e-9 else 100.0 * frac  # |d| < 1 / |kappa|
    xy, v, a = path.frenet_to_global_state(s, d, s_dot, d_dot, s_ddot, d_ddot)
    assert np.all(np.isfinite(xy)) and np.all(np.isfinite(v)) and np.all(np.isfinite(a))
    np.testing.assert_allclose(path.to_global(s, d), xy, atol=1e-9)
    out = path.global_to_frenet_state(xy, v, a)
    assert all(np.all(np.isfinite(x)) for x in out)
    assert np.all(np.isfinite(path.frenet_heading_to_global(s, d, s_dot, d_dot)))
    s_f, d_f = path.to_frenet(xy)
    assert np.all(np.isfinite(s_f)) and np.all(np.isfinite(d_f))
    np.testing.assert_allclose(path.to_global(s_f, d_f), xy, atol=1e-3)  # some foot point
    if name == "ring":  # one foot point only: the round trip is exact
        np.testing.assert_allclose(d_f, d, atol=1e-6)
        assert 0.0 <= s_f[0] < path.length


# ----------------------------------------------------------------------------- bad inputs
@pytest.mark.parametrize(
    ("points", "kwargs", "match"),
    [
        ([[0.0, 0.0], [1.0, 0.0]], {}, "points"),
        ([[0.0, 0.0], [1.0, np.nan], [2.0, 0.0]], {}, "points"),
        ([[0.0, 0.0], [1.0, np.inf], [2.0, 0.0]], {}, "points"),
        ([[1.0, 2.0]] * 5, {}, "points.*zero length"),
        ([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 0.0]], {"closed": True}, "points"),
        ([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]], {"closed": True}, "points.*cusp"),
        ([0.0, 1.0, 2.0], {}, "points"),
        ([[0.0, 0.0, 0.0]] * 3, {}, "points"),
        ([[0.0, 0.0], [1.0, 0.0], [2.0, 1.0]], {"closed": 1}, "closed"),
        ([[0.0, 0.0], [1.0, 0.0], [2.0, 1.0]], {"sample_spacing": 0.0}, "sample_spacing"),
        ([[0.0, 0.0], [1.0, 0.0], [2.0, 1.0]], {"lookup_margin": np.nan}, "lookup_margin"),
    ],
)
def test_bad_paths_raise(points, kwargs, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        ReferencePath(points, **kwargs)


def test_bad_queries_raise(ring: ReferencePath) -> None:
    with pytest.raises(ValueError, match="xy"):
        ring.to_frenet([[np.nan, 0.0]])
    with pytest.raises(ValueError, match="xy"):
        ring.to_frenet(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="s"):
        ring.position(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="vel_xy"):
        ring.global_to_frenet_state(np.zeros((2, 2)) + R, np.zeros((3, 2)), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="radius"):
        ReferencePath.circle(-1.0)
    with pytest.raises(ValueError, match="n_points"):
        ReferencePath.circle(10.0, n_points=2)


def test_fast_frame_of_an_open_path_continues_straight_beyond_its_ends() -> None:
    # a quarter circle of radius 50: frame_at agrees with the array methods inside, and
    # beyond the ends the frame moves straight along the end tangent with kappa 0
    a = np.linspace(0.0, 0.5 * math.pi, 60)
    path = ReferencePath(np.column_stack([50.0 * np.cos(a), 50.0 * np.sin(a)]))
    L = path.length
    for s in (0.3 * L, 0.8 * L):
        x, y, psi, kappa = path.frame_at(s)
        np.testing.assert_allclose([x, y], path.position([s])[0], atol=1e-9)
        assert psi == pytest.approx(path.heading([s])[0], abs=1e-9)
        assert kappa == pytest.approx(path.curvature([s])[0], rel=1e-6)
    x1, y1, psi1, _ = path.frame_at(L)
    x, y, psi, kappa = path.frame_at(L + 5.0)
    np.testing.assert_allclose([x, y], [x1 + 5.0 * math.cos(psi1), y1 + 5.0 * math.sin(psi1)],
                               atol=1e-9)
    assert (psi, kappa) == (pytest.approx(psi1, abs=1e-12), 0.0)
    x0, y0, psi0, _ = path.frame_at(0.0)
    x, y, _, kappa = path.frame_at(-3.0)
    np.testing.assert_allclose([x, y], [x0 - 3.0 * math.cos(psi0), y0 - 3.0 * math.sin(psi0)],
                               atol=1e-9)
    assert kappa == 0.0


def test_project_at_falls_back_from_a_poor_hint() -> None:
    # the hint a quarter lap away: Newton does not converge in 4 steps; the answer is the
    # global projection's, with s continued near the hint across the seam
    path = ReferencePath.circle(40.0, n_points=200)
    phi = 0.3
    x, y = 41.0 * math.cos(phi), 41.0 * math.sin(phi)
    s, d, psi, kappa = path.project_at(x, y, s_hint=40.0 * (phi + 0.5 * math.pi) + path.length)
    assert s == pytest.approx(40.0 * phi + path.length, abs=1e-3)
    assert d == pytest.approx(-1.0, abs=1e-3)  # outside the counter-clockwise circle: right
    assert psi == pytest.approx(phi + 0.5 * math.pi, abs=1e-3)
    assert kappa == pytest.approx(1.0 / 40.0, rel=1e-3)


@pytest.mark.parametrize("angle_deg", [10.0, 100.0, 215.0])
def test_pose_at_on_the_ring_is_the_polar_point_and_heading(ring: ReferencePath,
                                                            angle_deg: float) -> None:
    """The scalar eq. 7 the controller injects SUMO's poses with: (s, d) -> the point at radius
    R - d and polar angle s / R, heading the tangent turned by atan(d_dot / ((1 - kappa d)
    s_dot))."""
    a = math.radians(angle_deg)
    s, d = R * a, 1.5
    x, y, theta = ring.pose_at(s, d, 5.0, 0.0)
    assert x == pytest.approx((R - d) * math.cos(a), abs=1e-4)
    assert y == pytest.approx((R - d) * math.sin(a), abs=1e-4)
    assert _angle_diff(np.array([theta]), np.array([a + math.pi / 2]))[0] == pytest.approx(
        0.0, abs=1e-5)
    x, y, theta = ring.pose_at(s, -1.5, 5.0, 0.3)  # outside the path, moving back in (d grows)
    assert math.hypot(x, y) == pytest.approx(R + 1.5, abs=1e-4)
    along = (1.0 + 1.5 / R) * 5.0
    assert _angle_diff(np.array([theta]), np.array([a + math.pi / 2 + math.atan2(0.3, along)]))[
        0] == pytest.approx(0.0, abs=1e-4)
    # pose_in_frame: pose_at from the frame the caller already has, the same floats
    for args in ((s, d, 5.0, 0.0), (s, -1.5, 5.0, 0.3), (s + 1.0, 0.2, 0.0, 0.0)):
        assert ring.pose_in_frame(ring.frame_at(args[0]), *args[1:]) == ring.pose_at(*args)


def test_a_smoothed_path_is_fitpack_s_cubic_smoothing_spline_of_its_points() -> None:
    # noisy points of a 67 m arc: with smoothing > 0 the path is FITPACK's smoothing *cubic*
    # spline through them by chord length, residual N * smoothing^2 (the documented reading);
    # a quartic (k = 4) of the same residual lies up to about 9 mm away
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 1.2, 60)
    pts = np.c_[67.0 * np.sin(t), 67.0 * (1.0 - np.cos(t))] + rng.normal(0.0, 0.05, (60, 2))
    path = ReferencePath(pts, smoothing=0.05)
    u = np.r_[0.0, np.cumsum(np.hypot(*np.diff(pts, axis=0).T))]
    tck, _ = splprep([pts[:, 0], pts[:, 1]], u=u, k=3, s=60 * 0.05**2, quiet=2)
    oracle = cKDTree(np.stack(splev(np.linspace(u[0], u[-1], 400_001), tck), axis=-1))
    dist, _ = oracle.query(path.position(np.linspace(0.0, path.length, 300)))
    assert dist.max() < 5e-4  # the oracle's own spacing is 0.2 mm


@pytest.mark.parametrize("dense", [True, False], ids=["dense-table", "sparse-keys"])
def test_the_grid_serves_every_point_within_the_lookup_margin(
        monkeypatch: pytest.MonkeyPatch, dense: bool) -> None:
    """The look-up grid's contract (``to_frenet``'s notes): a point within ``lookup_margin``
    (10 m) of the path gets its first guess from the grid, never from the k-d tree, and that
    guess is a few mm off, so one Newton step lands on the foot point to 1e-7 m."""
    import afep_sumo.core.frenet as frenet

    if not dense:
        monkeypatch.setattr(frenet, "_DENSE_GRID_MAX_CELLS", 0)
    x = np.arange(0.0, 101.0)
    paths = {"ring": ReferencePath(_ring_points(), closed=True),
             "sine": ReferencePath(np.column_stack([x, AMP * np.sin(2 * np.pi * x / WAVE)]))}
    rng = np.random.default_rng(4)
    cases = []
    for name, path in paths.items():
        s = rng.uniform(0.0, path.length, 2000)
        d = rng.uniform(-9.9, 9.9, 2000)
        if name == "sine":
            d = np.clip(d, -3.5, 3.5)  # inside its tightest turn's radius (5.6 m)
        xy = path.to_global(s, d)
        if name == "sine":
            # and beyond both ends, on the straight continuations of the open path (s < 0
            # and s > length), within the margin of its end points
            for end, sign in ((0.0, -1.0), (path.length, 1.0)):
                z, dz = path._local(np.array([end]), 1)
                along = rng.uniform(0.05, 9.95, 400)
                off = rng.uniform(-1.0, 1.0, 400) * np.sqrt(9.98**2 - along**2)
                q = z + (sign * along + 1j * off) * dz / np.abs(dz)
                xy = np.vstack([xy, np.column_stack([q.real, q.imag])])
        cases.append((name, path, xy, path._project_slow(xy @ np.array([1.0, 1j]))))

    def no_tree(self, q):
        raise AssertionError(f"{q.size} points within the margin went to the k-d tree")

    monkeypatch.setattr(frenet.ReferencePath, "_project_slow", no_tree)
    for name, path, xy, exact in cases:
        got = path.to_frenet(xy)
        np.testing.assert_allclose(got[0], exact[0], atol=1e-7, err_msg=name)
        np.testing.assert_allclose(got[1], exact[1], atol=1e-7, err_msg=name)


def test_an_open_path_ends_along_its_points_tangents_at_unit_speed(sine: ReferencePath) -> None:
    """The clamped ends of an open path: the heading there is the sine's own slope (the chord
    spline's end tangents), and s stays arc length up to the ends (|dp/ds| = 1)."""
    ends = np.array([0.0, sine.length])
    slope = AMP * 2 * np.pi / WAVE * np.cos(2 * np.pi * np.array([0.0, 100.0]) / WAVE)
    np.testing.assert_allclose(sine.heading(ends), np.arctan(slope), atol=np.radians(0.01))
    h = 1e-4
    for a, b in ((0.0, h), (sine.length - h, sine.length)):
        pa, pb = sine.position(np.array([a, b]))
        assert np.hypot(*(pb - pa)) / h == pytest.approx(1.0, abs=2e-6)
