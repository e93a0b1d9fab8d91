"""IPSO (eqs. 19-23) and standard PSO: schedule, penalty weights, search, budgets, seeds."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from afep_sumo.core import ipso
from afep_sumo.core.params import PlannerParams

P = PlannerParams()
LO, HI = np.array([-5.0, -5.0]), np.array([5.0, 5.0])


def sphere(X):
    return ((X - np.array([1.5, -2.0])) ** 2).sum(axis=1), np.zeros((X.shape[0], 0))


def rosenbrock(X):
    x, y = X[:, 0], X[:, 1]
    return (1.0 - x) ** 2 + 100.0 * (y - x * x) ** 2, np.zeros((X.shape[0], 0))


def test_schedule_matches_eq19():
    T = 50.0
    w, c1, c2 = ipso.ipso_schedule(np.array([0.0, T / 2, T]), T, P)
    np.testing.assert_allclose(w, [P.w_max, P.w_max - 0.75 * (P.w_max - P.w_min), P.w_min])
    np.testing.assert_allclose(c1, [P.c1_start, 0.5 * (P.c1_start + P.c1_end), P.c1_end])
    np.testing.assert_allclose(c2, [P.c2_start, 0.5 * (P.c2_start + P.c2_end), P.c2_end])
    t = np.linspace(0, T, 11)
    w, _, _ = ipso.ipso_schedule(t, T, P)
    assert np.all(np.diff(w) < 0)
    with pytest.raises(ValueError, match="T must"):
        ipso.ipso_schedule(0.0, 0.0, P)


def test_adaptive_weights_sum_to_one_and_penalty():
    G = np.array([[0.5, -1.0, 2.0], [-0.1, -2.0, 1.0], [1.5, -0.5, -3.0]])
    L = ipso.adaptive_weights(G)
    np.testing.assert_allclose(L, np.array([2.0, 0.0, 3.0]) / 5.0)
    assert L.sum() == pytest.approx(1.0)
    pen = ipso.penalty(G, L, 100.0)
    np.testing.assert_allclose(pen, 100.0 * np.array([0.5 * 0.4 + 2.0 * 0.6, 0.6, 1.5 * 0.4]))
    np.testing.assert_array_equal(ipso.adaptive_weights(-np.abs(G)), np.zeros(3))


@pytest.mark.parametrize("adaptive", [True, False])
@pytest.mark.parametrize("fun,xstar", [(sphere, [1.5, -2.0]), (rosenbrock, [1.0, 1.0])])
def test_finds_the_minimum(fun, xstar, adaptive):
    res = ipso.optimise(fun, LO, HI, np.random.default_rng(7), P, adaptive=adaptive,
                        n_iterations=300, early_stop=False)
    np.testing.assert_allclose(res.x, xstar, atol=2e-2)
    assert res.feasible
    assert res.status == "max_iterations"
    assert res.iterations == 300
    assert res.evaluations == P.n_particles * 301
    assert res.history.shape == (301,)
    assert np.all(np.diff(res.history) <= 0)  # unconstrained: the best never gets worse


def test_constrained_optimum_on_the_boundary_is_feasible():
    # min (x-1.5)^2 + (y+2)^2 s.t. x + y >= 1: optimum (2.25, -1.25), J = 1.125.
    def fun(X):
        J, _ = sphere(X)
        return J, (1.0 - X[:, 0] - X[:, 1])[:, None]

    res = ipso.optimise(fun, LO, HI, np.random.default_rng(3), P, n_iterations=200,
                        early_stop=False)
    assert res.feasible
    assert res.constraints[0] <= 0
    assert res.cost == pytest.approx(1.125, abs=5e-3)
    np.testing.assert_allclose(res.x, [2.25, -1.25], atol=0.05)


def test_feasible_beats_infeasible_and_infeasible_everywhere():
    # The feasible region x >= 4 is far from the unconstrained minimum at 1.5.
    def fun(X):
        J, _ = sphere(X)
        return J, (4.0 - X[:, 0])[:, None]

    res = ipso.optimise(fun, LO, HI, np.random.default_rng(0), P)
    assert res.feasible and res.x[0] >= 4.0 - 1e-12

    def never(X):
        J, _ = sphere(X)
        return J, np.ones((X.shape[0], 2))

    res = ipso.optimise(never, LO, HI, np.random.default_rng(0), P)
    assert not res.feasible
    assert res.status == "max_iterations" and res.iterations == P.n_iterations


def test_seed_repeatability():
    a = ipso.optimise(rosenbrock, LO, HI, np.random.default_rng(11), P)
    b = ipso.optimise(rosenbrock, LO, HI, np.random.default_rng(11), P)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.history, b.history)
    assert a.iterations == b.iterations

    first = []

    def record(X):
        if not first:
            first.append(X.copy())
        return rosenbrock(X)

    ipso.optimise(record, LO, HI, np.random.default_rng(12), P)
    swarm12 = first.pop()
    ipso.optimise(record, LO, HI, np.random.default_rng(13), P)
    assert not np.array_equal(swarm12, first.pop())


def test_one_call_per_iteration_bounds_and_velocity_clamp():
    seen = []

    def fun(X):
        seen.append(X.copy())
        return rosenbrock(X)

    res = ipso.optimise(fun, LO, HI, np.random.default_rng(5), P, n_iterations=40,
                        early_stop=False)
    assert len(seen) == res.iterations + 1 == 41
    swarm = np.stack(seen)
    assert swarm.shape == (41, P.n_particles, 2)
    assert np.all(swarm >= LO) and np.all(swarm <= HI)
    steps = np.abs(np.diff(swarm, axis=0))
    assert np.all(steps <= P.v_clamp_frac * (HI - LO) + 1e-12)


def test_early_stopping_rule():
    flat = replace(P, early_stop_patience=7)

    def const(X):
        return np.ones(X.shape[0]), np.zeros((X.shape[0], 0))

    res = ipso.optimise(const, LO, HI, np.random.default_rng(0), flat)
    assert res.status == "converged"
    assert res.iterations == 7
    never = replace(P, early_stop_patience=0)
    res = ipso.optimise(const, LO, HI, np.random.default_rng(0), never)
    assert res.status == "max_iterations" and res.iterations == P.n_iterations
    res = ipso.optimise(const, LO, HI, np.random.default_rng(0), flat, early_stop=False)
    assert res.status == "max_iterations"


def test_callback_sees_every_iteration_and_can_stop():
    calls = []

    def cb(it, x, cost, feasible):
        calls.append((it, cost, feasible))
        return it == 5

    res = ipso.optimise(sphere, LO, HI, np.random.default_rng(0), P, callback=cb)
    assert [c[0] for c in calls] == list(range(6))
    assert res.status == "callback" and res.iterations == 5


def test_standard_pso_uses_the_given_constants():
    # With w = c1 = c2 = 0 and zero initial pull the particles never move after clamping.
    seen = []

    def fun(X):
        seen.append(X.copy())
        return sphere(X)

    ipso.optimise(fun, LO, HI, np.random.default_rng(0), P, adaptive=False,
                  constants=ipso.PSOConstants(0.0, 0.0, 0.0), n_iterations=3, early_stop=False)
    # x1 = x0 + v1 with v1 = 0: the swarm stays where it started.
    np.testing.assert_array_equal(seen[1], seen[0])
    np.testing.assert_array_equal(seen[3], seen[0])


def test_nan_costs_never_win():
    def fun(X):
        J, G = sphere(X)
        J = np.where(X[:, 0] > 0, np.nan, J)
        return J, G

    res = ipso.optimise(fun, LO, HI, np.random.default_rng(0), P)
    assert np.isfinite(res.cost) and res.x[0] <= 0


def test_bad_arguments():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="upper"):
        ipso.optimise(sphere, HI, LO, rng, P)
    with pytest.raises(ValueError, match="n_particles"):
        ipso.optimise(sphere, LO, HI, rng, P, n_particles=0)
    with pytest.raises(ValueError, match="rng"):
        ipso.optimise(sphere, LO, HI, 42, P)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="cost must return"):
        ipso.optimise(lambda X: (X, X), LO, HI, rng, P)


# ------------------------------------------------------------------ a literal reference of IPSO
# Eqs. 19-23 written out again here, plainly and with the numbers of REF_P typed in, so that the
# optimiser (which takes its schedule from ipso_schedule and its weights from adaptive_weights)
# is checked against something that does not share its code.
REF_P = PlannerParams(w_max=0.9, w_min=0.4, c1_start=2.5, c1_end=0.5, c2_start=0.5, c2_end=2.5,
                      v_clamp_frac=0.2, penalty_scale=100.0, n_particles=12, n_iterations=9,
                      early_stop_patience=0)


def test_schedule_literal_table():
    # T = 4: t/T = 0, .25, .5, .75, 1 and 2f - f^2 = 0, .4375, .75, .9375, 1
    w, c1, c2 = ipso.ipso_schedule(np.arange(5.0), 4.0, REF_P)
    np.testing.assert_allclose(w, [0.9, 0.68125, 0.525, 0.43125, 0.4], rtol=1e-15)
    np.testing.assert_allclose(c1, [2.5, 2.0, 1.5, 1.0, 0.5], rtol=1e-15)
    np.testing.assert_allclose(c2, [0.5, 1.0, 1.5, 2.0, 2.5], rtol=1e-15)


def reference_ipso(cost, lo, hi, rng, n, n_iter):
    """IPSO as the paper writes it, for REF_P; returns every swarm and the history."""
    d = lo.size
    span = hi - lo
    vmax = 0.2 * span  # eq. 21
    X = lo + span * rng.random((n, d))
    V = -vmax + 2.0 * vmax * rng.random((n, d))

    def weights(G):  # eq. 23: L_j = sum_i max(0, g_ij) / sum_k sum_i max(0, g_ik)
        viol = np.maximum(G, 0.0)
        total = viol.sum()
        return viol.sum(axis=0) / total if total > 0 else np.zeros(G.shape[1])

    def deb_key(J, G, L):  # feasible: J; infeasible: sum_j L_j max(0, g_j)
        feasible = np.all(G <= 0.0, axis=1)
        return feasible, np.where(feasible, J, np.maximum(G, 0.0) @ L)

    def best(pf, pJ, pk):
        if pf.any():
            return int(np.argmin(np.where(pf, pJ, np.inf)))
        return int(np.argmin(pk))

    J, G = cost(X)
    L = weights(G)
    pf, pk = deb_key(J, G, L)
    P_best, pJ, pG = X.copy(), J.copy(), G.copy()
    g = best(pf, pJ, pk)
    swarms = [X.copy()]
    history = [pJ[g] if pf[g] else pJ[g] + 100.0 * pk[g]]
    T = max(n_iter - 1, 1)  # a budget of one iteration uses t = 0 only
    for k in range(n_iter):
        f = k / T
        w = 0.9 - 0.5 * (2.0 * f - f * f)  # eq. 19, parabolic inertia
        c1 = 2.5 - 2.0 * f  # cognitive factor falls linearly
        c2 = 0.5 + 2.0 * f  # social factor rises linearly
        r = rng.random((2, n, d))
        V = w * V + c1 * r[0] * (P_best - X) + c2 * r[1] * (P_best[g] - X)  # eq. 20
        V = np.clip(V, -vmax, vmax)  # eq. 21
        Xn = X + V
        X = np.clip(Xn, lo, hi)
        V = np.where(X == Xn, V, 0.0)  # absorbing walls
        J, G = cost(X)
        L = weights(G)
        f_now, k_now = deb_key(J, G, L)
        _, pk = deb_key(pJ, pG, L)  # the stored bests re-scored with this iteration's L
        better = (f_now & ~pf) | ((f_now == pf) & (k_now < pk))
        P_best[better], pJ[better], pG[better] = X[better], J[better], G[better]
        pf[better], pk[better] = f_now[better], k_now[better]
        g = best(pf, pJ, pk)
        swarms.append(X.copy())
        history.append(pJ[g] if pf[g] else pJ[g] + 100.0 * pk[g])
    return np.stack(swarms), np.asarray(history), P_best[g]


def lopsided(X):
    """Three constraints on scales 1000 : 1 : 0.01, feasible only in a corner of the box."""
    J = ((X - np.array([-1.0, 2.0, 0.5])) ** 2).sum(axis=1)
    G = np.stack([1000.0 * (3.0 - X[:, 0]), X[:, 1] + 3.0 - X[:, 2],
                  0.01 * (X[:, 2] + X[:, 0] - 6.0) ** 2 - 0.01], axis=1)
    return J, G


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("fun", [lopsided, rosenbrock])
def test_optimise_follows_the_literal_reference(fun, seed):
    lo, hi = np.array([-5.0, -5.0, -5.0]), np.array([5.0, 5.0, 5.0])
    if fun is rosenbrock:
        lo, hi = lo[:2], hi[:2]
    seen = []

    def record(X):
        seen.append(X.copy())
        return fun(X)

    res = ipso.optimise(record, lo, hi, np.random.default_rng(seed), REF_P, early_stop=False)
    swarms, history, x_best = reference_ipso(fun, lo, hi, np.random.default_rng(seed),
                                             REF_P.n_particles, REF_P.n_iterations)
    np.testing.assert_allclose(np.stack(seen), swarms, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(res.history, history, rtol=1e-12)
    np.testing.assert_allclose(res.x, x_best, rtol=1e-12)


def test_the_lopsided_problem_exercises_the_adaptive_weights():
    # The reference above is only a check of eq. 23 if uniform weights choose other bests here.
    X = np.random.default_rng(0).uniform(-5.0, 5.0, (200, 3))
    J, G = lopsided(X)
    viol = np.maximum(G, 0.0)
    L = ipso.adaptive_weights(G)
    assert np.all(viol.any(axis=0)) and L.max() > 0.9 and L.min() < 1e-3
    adaptive_rank = np.argsort(viol @ L)
    uniform_rank = np.argsort(viol @ np.full(3, 1.0 / 3.0))
    assert not np.array_equal(adaptive_rank, uniform_rank)


def flat(X):
    """J = 0 everywhere: every comparison is a tie (a tie never replaces a best)."""
    return np.zeros(X.shape[0]), np.zeros((X.shape[0], 0))


def half_flat(X):
    """J = 0; feasible where x0 <= 0: ties among feasible points while others are infeasible
    (Deb's rules on the general path)."""
    return np.zeros(X.shape[0]), X[:, :1].copy()


@pytest.mark.parametrize("n_iter", [1, 2, 5])
@pytest.mark.parametrize("fun", [flat, half_flat, lopsided])
def test_short_and_flat_runs_follow_the_literal_reference(fun, n_iter):
    lo, hi = np.full(3, -5.0), np.full(3, 5.0)
    seen = []

    def record(X):
        seen.append(X.copy())
        return fun(X)

    p = replace(REF_P, n_iterations=n_iter)
    ipso.optimise(record, lo, hi, np.random.default_rng(4), p, early_stop=False)
    swarms, _, _ = reference_ipso(fun, lo, hi, np.random.default_rng(4), p.n_particles, n_iter)
    np.testing.assert_allclose(np.stack(seen), swarms, rtol=1e-12, atol=1e-12)


def test_schedule_short_budgets_and_small_violations():
    w, c1, c2 = ipso.ipso_schedule(np.array([0.0, 0.5]), 0.5, REF_P)  # any T > 0
    np.testing.assert_allclose(w, [0.9, 0.4])
    np.testing.assert_allclose(c1, [2.5, 0.5])
    # violations summing to less than 1 still give weights summing to 1
    np.testing.assert_allclose(ipso.adaptive_weights(np.array([[0.02, -1.0], [0.0, 0.03]])),
                               [0.4, 0.6])


def test_constants_and_results_are_frozen():
    assert (ipso.CLERC.w, ipso.CLERC.c1, ipso.CLERC.c2) == (0.729, 1.49445, 1.49445)
    res = ipso.optimise(sphere, LO, HI, np.random.default_rng(0), P, n_iterations=2)
    for obj, name in ((ipso.CLERC, "w"), (res, "cost")):
        with pytest.raises(AttributeError):
            setattr(obj, name, 0.0)
    assert 0.0 <= res.elapsed_s < 60.0


def test_budget_edges():
    rng = np.random.default_rng(0)
    one = ipso.optimise(sphere, LO, HI, rng, P, n_particles=1, n_iterations=3, early_stop=False)
    assert one.evaluations == 4 and one.iterations == 3
    zero = ipso.optimise(sphere, LO, HI, rng, P, n_iterations=0)
    assert zero.iterations == 0 and zero.evaluations == P.n_particles
    assert zero.history.shape == (1,) and zero.status == "max_iterations"
    # a box with a degenerate dimension (lower == upper) pins it
    pinned = ipso.optimise(sphere, LO, np.array([LO[0], 5.0]), rng, P, n_iterations=5)
    assert pinned.x[0] == LO[0]
    for bad in (-1, 2.5, True):
        with pytest.raises(ValueError, match="n_iterations"):
            ipso.optimise(sphere, LO, HI, rng, P, n_iterations=bad)
    with pytest.raises(ValueError, match="one shape"):
        ipso.optimise(sphere, LO, np.array([5.0, 5.0, 5.0]), rng, P)
    with pytest.raises(ValueError, match="finite"):
        ipso.optimise(sphere, LO, np.array([5.0, np.inf]), rng, P)


def test_callback_stopping_at_the_initial_evaluation():
    calls = []

    def stop_now(it, x, cost, feasible):
        calls.append(it)
        return True

    res = ipso.optimise(sphere, LO, HI, np.random.default_rng(0), P, callback=stop_now)
    assert calls == [0]
    assert res.status == "callback" and res.iterations == 0
    assert res.evaluations == P.n_particles


def _scripted(costs, feasible_from=0):
    """A cost whose value (the same for every particle) follows ``costs`` call by call;
    infeasible before call ``feasible_from``."""
    calls = [0]

    def fun(X):
        k = min(calls[0], len(costs) - 1)
        calls[0] += 1
        g = 1.0 if k < feasible_from else -1.0
        return np.full(X.shape[0], float(costs[k])), np.full((X.shape[0], 1), g)

    return fun


@pytest.mark.parametrize("costs,feasible_from,patience,want", [
    # improving by 10 until call 5, then flat: the stall count restarts at each improvement
    ([1000.0 - 10.0 * min(k, 5) for k in range(60)], 0, 3, 8),
    # improving by 1e-4 at J = 1000: below tol * |J| = 1e-3, so no progress at all
    ([1000.0 - 1e-4 * k for k in range(60)], 0, 3, 3),
    # patience 1: the first iteration without progress stops
    ([5.0] * 60, 0, 1, 1),
    # infeasible for the first three evaluations: counting starts at the first feasible best
    ([5.0] * 60, 3, 2, 5),
])
def test_early_stopping_counts_exactly(costs, feasible_from, patience, want):
    p = replace(P, early_stop_patience=patience, early_stop_tol=1e-6)
    res = ipso.optimise(_scripted(costs, feasible_from), LO, HI, np.random.default_rng(0), p)
    assert res.status == "converged" and res.iterations == want
