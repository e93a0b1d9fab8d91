"""Quintic trajectories (eqs. 15-17): boundary matrix, closed-form solve, fast basis path."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from afep_sumo.core import quintic


def _random_problems(rng: np.random.Generator, k: int):
    ts = rng.uniform(-1.0, 3.0, k)
    te = ts + rng.uniform(0.5, 8.0, k)
    b = rng.normal(scale=[3.0, 2.0, 1.0, 3.0, 2.0, 1.0], size=(k, 6))
    return ts, te, b


def test_boundary_matrix_rows_match_eq17():
    m = quintic.boundary_matrix(0.5, 2.0)
    t = 2.0
    assert m.shape == (6, 6)
    np.testing.assert_allclose(m[3], [1, t, t**2, t**3, t**4, t**5])
    np.testing.assert_allclose(m[4], [0, 1, 2 * t, 3 * t**2, 4 * t**3, 5 * t**4])
    np.testing.assert_allclose(m[5], [0, 0, 2, 6 * t, 12 * t**2, 20 * t**3])
    batch = quintic.boundary_matrix(np.array([0.5, 1.0]), np.array([2.0, 3.0]))
    assert batch.shape == (2, 6, 6)
    np.testing.assert_allclose(batch[0], m)


def test_hermite_coefficients_are_the_inverse_of_m01():
    np.testing.assert_allclose(quintic.HERMITE_COEFFS,
                               np.linalg.inv(quintic.boundary_matrix(0.0, 1.0)), atol=1e-12)


def test_solve_matches_linalg_solve_and_satisfies_the_boundary_conditions():
    rng = np.random.default_rng(1)
    ts, te, b = _random_problems(rng, 200)
    a = quintic.solve_coefficients(ts, te, b)
    m = quintic.boundary_matrix(ts, te)
    ref = np.linalg.solve(m, b[..., None])[..., 0]
    np.testing.assert_allclose(a, ref, rtol=1e-7, atol=1e-7)
    # Boundary conditions through the evaluation (not through M).
    for t, cols in ((ts, slice(0, 3)), (te, slice(3, 6))):
        pos, vel, acc, _ = quintic.evaluate(a, t[:, None])
        got = np.stack([pos[:, 0], vel[:, 0], acc[:, 0]], axis=1)
        np.testing.assert_allclose(got, b[:, cols], atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(
    dur=st.floats(0.2, 20.0),
    b=st.lists(st.floats(-50.0, 50.0), min_size=6, max_size=6),
)
def test_boundary_conditions_hold_from_zero(dur, b):
    a = quintic.solve_coefficients(0.0, dur, np.array(b))
    assert a.shape == (6,)
    pos, vel, acc, _ = quintic.evaluate(a, np.array([0.0, dur]))
    got = np.array([pos[0, 0], vel[0, 0], acc[0, 0], pos[0, 1], vel[0, 1], acc[0, 1]])
    scale = 1.0 + np.abs(b).max()
    np.testing.assert_allclose(got, b, atol=1e-9 * scale)


def test_evaluate_derivatives_against_finite_differences():
    rng = np.random.default_rng(2)
    a = rng.normal(size=(3, 6))
    t = np.linspace(0.0, 2.0, 2001)
    pos, vel, acc, jerk = quintic.evaluate(a, t)
    for f, df in ((pos, vel), (vel, acc), (acc, jerk)):
        np.testing.assert_allclose(np.gradient(f, t, axis=1)[:, 1:-1], df[:, 1:-1],
                                   rtol=1e-4, atol=1e-4)


def test_basis_fast_path_equals_direct_evaluation():
    rng = np.random.default_rng(3)
    _, te, b = _random_problems(rng, 40)
    dur = te  # t_s = 0
    basis = quintic.QuinticBasis.on_grid(25)
    prof = basis.profiles(b, dur)
    a = quintic.solve_coefficients(0.0, dur, b)
    direct = quintic.evaluate(a, basis.times(dur))
    assert prof.shape == (4, 40, 25)
    for r in range(4):
        np.testing.assert_allclose(prof[r], direct[r], rtol=1e-9, atol=1e-9)


def test_longitudinal_boundary_end_position():
    b = quintic.longitudinal_boundary(10.0, 5.0, 0.5, 3.0, 4.0)
    end = 10.0 + 4.0 * 4.0 + 0.5 * 16.0 / 12.0
    np.testing.assert_allclose(b, [[10.0, 5.0, 0.5, end, 3.0, 0.0]])
    a = quintic.solve_coefficients(0.0, 4.0, b)
    assert a[0, 5] == pytest.approx(0.0, abs=1e-12)  # the quartic through the other five
    pos, vel, acc, _ = quintic.evaluate(a, np.array([4.0]))
    assert pos[0, 0] == pytest.approx(end)
    assert vel[0, 0] == pytest.approx(3.0)
    assert acc[0, 0] == pytest.approx(0.0, abs=1e-12)


def test_longitudinal_profile_is_consistent_under_replanning():
    # the rest of a profile, replanned from one of its own states, is the same curve
    a = quintic.solve_coefficients(0.0, 6.0, quintic.longitudinal_boundary(0.0, 2.0, 0.4, 5.0, 6.0))
    s, v, acc, _ = (x[0, 0] for x in quintic.evaluate(a, np.array([2.5])))
    b = quintic.solve_coefficients(0.0, 3.5, quintic.longitudinal_boundary(s, v, acc, 5.0, 3.5))
    t = np.linspace(0.0, 3.5, 8)
    np.testing.assert_allclose(quintic.evaluate(b, t)[0], quintic.evaluate(a, t + 2.5)[0],
                               atol=1e-9)


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="t_e"):
        quintic.solve_coefficients(1.0, 1.0, np.zeros(6))
    with pytest.raises(ValueError, match="b must"):
        quintic.solve_coefficients(0.0, 1.0, np.zeros(5))
    with pytest.raises(ValueError, match="n_samples"):
        quintic.QuinticBasis.on_grid(1)
    with pytest.raises(ValueError, match="duration"):
        quintic.QuinticBasis.on_grid(5).profiles(np.zeros(6), 0.0)


def test_shapes_and_orders_refused_by_name():
    from afep_sumo.core.quintic import QuinticBasis, evaluate

    a = np.zeros(6)
    with pytest.raises(ValueError, match=r"a must have shape \(K, 6\)"):
        evaluate(np.zeros(5), np.linspace(0.0, 1.0, 3))
    with pytest.raises(ValueError, match=r"t must have shape \(T,\) or \(K, T\)"):
        evaluate(a, np.zeros((1, 2, 3)))
    with pytest.raises(ValueError, match="tau must be a non-empty 1-D array"):
        QuinticBasis.at(np.zeros(0))
    basis = QuinticBasis.on_grid(5)
    with pytest.raises(ValueError, match="order must be 0, 1, 2 or 3"):
        basis.profiles(a, 2.0, order=4)
    with pytest.raises(ValueError, match=r"b must have shape \(K, 6\)"):
        basis.profiles(np.zeros(5), 2.0)


def test_basis_at_given_times_matches_the_polynomial():
    # profiles at arbitrary normalised times: position, speed, acceleration and jerk of
    # x(t) = 1 + 2 t + 3 t^2 + 0.5 t^3 - 0.2 t^4 + 0.01 t^5 over T = 4 s, from its boundary
    # values (x, x', x'') at 0 and T (eq. 17)
    from afep_sumo.core.quintic import QuinticBasis

    P = np.polynomial.Polynomial([1.0, 2.0, 3.0, 0.5, -0.2, 0.01])
    T = 4.0
    tau = np.array([0.0, 0.13, 0.5, 0.97, 1.0])
    t = tau * T
    b = [P(0.0), P.deriv(1)(0.0), P.deriv(2)(0.0), P(T), P.deriv(1)(T), P.deriv(2)(T)]
    out = QuinticBasis.at(tau).profiles(b, T)
    for r in range(4):
        np.testing.assert_allclose(out[r, 0], P.deriv(r)(t) if r else P(t), rtol=1e-10,
                                   atol=1e-10)


def test_unbatched_start_at_zero_is_the_batched_result_bit_for_bit():
    """The t_s = 0 shortcut of solve_coefficients gives the doubles of the general path."""
    rng = np.random.default_rng(3)
    for _ in range(500):
        T = float(rng.uniform(0.05, 40.0))
        b = rng.normal(0.0, float(rng.choice([1e-3, 1.0, 1e3])), 6)
        b[rng.integers(0, 6)] = -0.0
        fast = quintic.solve_coefficients(0.0, T, b)
        general = quintic.solve_coefficients(0.0, T, b[None, :])[0]
        assert fast.tobytes() == general.tobytes()


def test_unbatched_start_elsewhere_meets_its_boundary_conditions():
    """An unbatched quintic that starts at t_s != 0 (t_s = 1 s included) takes the general
    path: it meets y, y', y'' at both ends in absolute time."""
    rng = np.random.default_rng(11)
    for t_s in (1.0, 2.5, -0.5):
        t_e = t_s + float(rng.uniform(1.0, 20.0))
        b = rng.normal(0.0, 2.0, 6)
        a = quintic.solve_coefficients(t_s, t_e, b)
        for t, want in ((t_s, b[:3]), (t_e, b[3:])):
            np.testing.assert_allclose(quintic.evaluate_at(a, t), want, rtol=1e-9, atol=1e-9)


def test_evaluate_at_is_evaluate_at_one_time():
    """The scalar evaluate_at gives evaluate's position, velocity and acceleration."""
    rng = np.random.default_rng(12)
    for _ in range(50):
        a = rng.normal(0.0, 1.0, 6)
        t = float(rng.uniform(-3.0, 30.0))
        vec = quintic.evaluate(a, np.array([t]))
        np.testing.assert_allclose(quintic.evaluate_at(a, t),
                                   [vec[0][0, 0], vec[1][0, 0], vec[2][0, 0]], rtol=1e-12,
                                   atol=1e-9)
        np.testing.assert_allclose(quintic.evaluate_at(tuple(a.tolist()), t),
                                   quintic.evaluate_at(a, t), rtol=0, atol=0)


def test_a_grid_basis_is_shared_and_cannot_be_changed():
    # every problem on a grid shares one basis (built once): neither its attributes nor its
    # arrays can be changed by one problem under the others
    import dataclasses

    from afep_sumo.core.quintic import QuinticBasis

    basis = QuinticBasis.on_grid(7)
    assert QuinticBasis.on_grid(7) is basis
    with pytest.raises(dataclasses.FrozenInstanceError):
        basis.tau = np.linspace(0.0, 2.0, 7)  # type: ignore[misc]
    with pytest.raises(ValueError, match="read-only"):
        basis.table[0, 0, 0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        basis.tau[0] = 1.0
