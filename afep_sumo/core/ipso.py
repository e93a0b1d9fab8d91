"""Improved particle swarm optimisation, IPSO (paper eqs. 19-23), and standard PSO.

- eq. 19, :func:`ipso_schedule`: the inertia weight falls along a parabola,
  ``w(t) = w_max - (w_max - w_min)(2t/T - t^2/T^2)``, while the cognitive factor ``c1``
  falls and the social factor ``c2`` rises linearly. Iteration ``k`` (0-based) of a budget of
  ``N`` iterations uses ``t = k``, ``T = max(N - 1, 1)``, so the first update uses
  ``(w_max, c1_start, c2_start)`` and the last ``(w_min, c1_end, c2_end)``.
- eq. 20, the particle update ``v <- w v + c1 r1 (p_best - x) + c2 r2 (g_best - x)``,
  ``x <- x + v`` with ``r1, r2 ~ U[0, 1]`` drawn per particle and per dimension.
- eq. 21, the velocity clamp ``|v| <= v_clamp_frac (upper - lower)`` per dimension. Positions
  are then clipped to the bounds and the velocity component that pushed a particle through a
  wall is zeroed (an absorbing wall).
- eq. 23, the penalty: ``L_j = sum_i max(0, g_ij) / sum_k sum_i max(0, g_ik)`` (0 when nothing
  is violated), recomputed every iteration from the current swarm, and the per-particle
  penalty ``P_i = penalty_scale sum_j L_j max(0, g_ij)``. The paper's ``phi_j`` is the swarm
  total of one constraint; spreading it back over the particles that cause it gives ``P_i``
  (``sum_i P_i = penalty_scale sum_j phi_j``).

Selection of the personal and global bests: Deb's feasibility rules, not the raw penalised
cost. A feasible point (all ``g_j <= 0``) beats any infeasible one; two feasible points compare
by the objective ``J``; two infeasible points compare by the eq. 23 penalty ``P`` evaluated with
the current iteration's weights ``L_j`` (the stored personal bests are re-scored with the same
``L_j``, so the comparison is fair although the weights move). With the raw penalised cost
``J + P`` a slightly infeasible point with a small ``J`` could win over every feasible one, and
the stored bests would carry penalties computed with stale weights.
The reported ``history`` is the global best's penalised cost ``J + P`` (just ``J`` once it is
feasible).

Early stopping (``early_stop=True`` and ``early_stop_patience > 0``): once the global best is
feasible, stop when its cost ``J`` has not dropped by more than
``early_stop_tol * max(|J|, 1e-12)`` for ``early_stop_patience`` consecutive iterations. While
the best is infeasible the swarm keeps searching for the whole budget.

Standard PSO is the same code with constant coefficients (``adaptive=False``): by default
Clerc and Kennedy's constriction values ``w = 0.729, c1 = c2 = 1.49445`` (:data:`CLERC`), or
any :class:`PSOConstants`.

Speed: the cost is called once per iteration with the whole swarm; the loop works in place on
preallocated arrays, tabulates eq. 19 once per run with :func:`ipso_schedule` and takes eq. 23's
weights from :func:`adaptive_weights` (the only implementations of the two equations), and,
when the whole swarm and every personal best are feasible, reduces Deb's rules to one
comparison of ``J``. For a given generator the results are bit-identical to the plain
implementation.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from afep_sumo.core.params import PlannerParams

__all__ = [
    "CLERC",
    "CostFunction",
    "OptimiseResult",
    "PSOConstants",
    "adaptive_weights",
    "ipso_schedule",
    "optimise",
    "penalty",
]

FloatArray = NDArray[np.float64]
CostFunction = Callable[[FloatArray], tuple[FloatArray, FloatArray]]


@dataclass(frozen=True)
class PSOConstants:
    """Constant coefficients of standard PSO: inertia ``w`` and learning factors ``c1, c2``."""

    w: float
    c1: float
    c2: float


CLERC = PSOConstants(w=0.729, c1=1.49445, c2=1.49445)


class OptimiseStatus(StrEnum):
    """Why a search stopped (events.csv's ``status`` of a plan)."""

    MAX_ITERATIONS = "max_iterations"  # the iteration budget is spent
    CONVERGED = "converged"  # early stop: no progress for the patience
    CALLBACK = "callback"  # stopped by its callback
    TARGET = "target"  # a feasible point reached the requested cost (the benchmark)
    KEPT = "kept"  # no search: the re-checked plan still holds (the planner)


@dataclass(frozen=True)
class OptimiseResult:
    """Outcome of :func:`optimise`.

    Attributes
    ----------
    x : ndarray of shape (n_dims,)
        The global best position.
    cost : float
        Its objective ``J`` (without penalty).
    feasible : bool
        All its constraint values are <= 0.
    constraints : ndarray of shape (m,)
        Its constraint values ``g_j``.
    iterations : int
        Update iterations performed (excluding the initial evaluation).
    evaluations : int
        Points evaluated: ``n_particles * (iterations + 1)``.
    history : ndarray of shape (iterations + 1,)
        The global best's penalised cost after the initial evaluation and each iteration.
    status : OptimiseStatus
        Why the search stopped.
    elapsed_s : float
        Wall time [s].
    """

    x: FloatArray
    cost: float
    feasible: bool
    constraints: FloatArray
    iterations: int
    evaluations: int
    history: FloatArray
    status: OptimiseStatus
    elapsed_s: float


def ipso_schedule(
    t: ArrayLike, T: float, params: PlannerParams
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Eq. 19: inertia weight and learning factors at iteration ``t`` of ``T``.

    Parameters
    ----------
    t : float or ndarray
        Iteration index (0..T).
    T : float
        Total number of iterations, > 0.
    params : PlannerParams
        ``w_max, w_min, c1_start, c1_end, c2_start, c2_end``.

    Returns
    -------
    w, c1, c2 : ndarray of the shape of ``t``
    """
    if not (math.isfinite(T) and T > 0):
        raise ValueError(f"T must be a finite number > 0, got {T!r}")
    f = np.asarray(t, dtype=float) / T
    w = params.w_max - (params.w_max - params.w_min) * (2.0 * f - f * f)
    c1 = params.c1_start + (params.c1_end - params.c1_start) * f
    c2 = params.c2_start + (params.c2_end - params.c2_start) * f
    return w, c1, c2


def adaptive_weights(G: ArrayLike) -> FloatArray:
    """Eq. 23: ``L_j = sum_i max(0, g_ij) / sum_k sum_i max(0, g_ik)``; zeros if none violated.

    Parameters
    ----------
    G : ndarray of shape (n_particles, m)
        Constraint values of the swarm (feasible where <= 0).

    Returns
    -------
    ndarray of shape (m,)
        Non-negative weights summing to 1 (or all 0).
    """
    viol = np.maximum(np.asarray(G, dtype=float), 0.0)
    col = np.ones(viol.shape[0]) @ viol
    tot = float(col.sum())
    return col / tot if tot > 0.0 else np.zeros_like(col)


def penalty(G: ArrayLike, L: ArrayLike, scale: float) -> FloatArray:
    """Eq. 23 per particle: ``P_i = scale * sum_j L_j max(0, g_ij)``; shape (n_particles,)."""
    return scale * (np.maximum(np.asarray(G, dtype=float), 0.0) @ np.asarray(L, dtype=float))


def _check_bounds(lower: ArrayLike, upper: ArrayLike) -> tuple[FloatArray, FloatArray]:
    lo = np.atleast_1d(np.asarray(lower, dtype=float))
    hi = np.atleast_1d(np.asarray(upper, dtype=float))
    if lo.ndim != 1 or lo.shape != hi.shape:
        raise ValueError(f"lower and upper must be 1-D of one shape, got {lo.shape}, {hi.shape}")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValueError("lower and upper must be finite")
    if not np.all(hi >= lo):
        raise ValueError("upper must be >= lower in every dimension")
    return lo, hi


def _evaluate(cost: CostFunction, X: FloatArray, n: int) -> tuple[FloatArray, FloatArray]:
    J, G = cost(X)
    if J.shape != (n,) or G.ndim != 2 or G.shape[0] != n:
        raise ValueError(
            f"cost must return J of shape ({n},) and G of shape ({n}, m); "
            f"got {np.shape(J)} and {np.shape(G)}"
        )
    if not math.isfinite(float(J.sum() + G.sum())):
        # NaN never wins a comparison: make it the worst value instead.
        J = np.where(np.isnan(J), np.inf, J)
        G = np.where(np.isnan(G), np.inf, G)
    return J, G


def optimise(
    cost: CostFunction,
    lower: ArrayLike,
    upper: ArrayLike,
    rng: np.random.Generator,
    params: PlannerParams,
    *,
    adaptive: bool = True,
    constants: PSOConstants = CLERC,
    n_particles: int | None = None,
    n_iterations: int | None = None,
    early_stop: bool = True,
    callback: Callable[[int, FloatArray, float, bool], bool | None] | None = None,
) -> OptimiseResult:
    """Minimise ``cost`` in the box ``[lower, upper]`` by IPSO (or standard PSO).

    Parameters
    ----------
    cost : callable
        ``cost(X) -> (J, G)`` for the whole swarm ``X`` of shape (n_particles, n_dims):
        objective ``J`` of shape (n_particles,) and constraint values ``G`` of shape
        (n_particles, m), feasible where <= 0 (m may be 0). Called once per iteration.
    lower, upper : ndarray of shape (n_dims,)
        Box bounds.
    rng : numpy.random.Generator
        The only source of randomness (initial swarm, velocities, r1, r2).
    params : PlannerParams
        Eq. 19 schedule, ``v_clamp_frac``, ``penalty_scale``, ``early_stop_*``,
        ``n_particles``, ``n_iterations``.
    adaptive : bool
        True: IPSO (eq. 19 schedule). False: standard PSO with ``constants``.
    constants : PSOConstants
        Coefficients of standard PSO (Clerc's constriction values by default).
    n_particles, n_iterations : int, optional
        Override ``params.n_particles`` / ``params.n_iterations``.
    early_stop : bool
        Apply the early-stopping rule of the module docstring.
    callback : callable, optional
        ``callback(iteration, x_best, cost_best, feasible_best)`` after the initial
        evaluation (iteration 0) and every iteration; returning True stops the run.

    Returns
    -------
    OptimiseResult
    """
    t_start = time.perf_counter()
    lo, hi = _check_bounds(lower, upper)
    n = params.n_particles if n_particles is None else n_particles
    n_iter = params.n_iterations if n_iterations is None else n_iterations
    if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 1:
        raise ValueError(f"n_particles must be an integer >= 1, got {n!r}")
    if not isinstance(n_iter, (int, np.integer)) or isinstance(n_iter, bool) or n_iter < 0:
        raise ValueError(f"n_iterations must be an integer >= 0, got {n_iter!r}")
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    n_dims = lo.size
    span = hi - lo
    vmax = params.v_clamp_frac * span
    vmin = -vmax
    scale = params.penalty_scale
    patience = params.early_stop_patience if early_stop else 0
    tol = params.early_stop_tol

    # Eq. 19 tabulated once: iteration k (1-based) uses t = k - 1 of T = max(n_iter - 1, 1).
    if adaptive:
        w_tab, c1_tab, c2_tab = (a.tolist() for a in ipso_schedule(
            np.arange(n_iter, dtype=float), float(max(n_iter - 1, 1)), params))

    # Initial swarm, velocities, evaluation.
    X = lo + span * rng.random((n, n_dims))
    V = vmin + 2.0 * vmax * rng.random((n, n_dims))
    J, G = _evaluate(cost, X, n)
    m = G.shape[1]
    ones_m = np.ones(m)
    ones_n = np.ones(n)
    # Feasibility from the row sums of the violations (faster than .any on small arrays).
    viol = np.maximum(G, 0.0)
    feas = (viol @ ones_m) == 0.0
    L = adaptive_weights(G)
    key = np.where(feas, J, viol @ L)  # Deb: J if feasible, penalty (unscaled) if not

    # PB[0] = personal bests, PB[1] = global best (broadcast): one subtraction for both pulls.
    PB = np.empty((2, n, n_dims))
    PB[0] = X
    pJ, pG, pfeas, pkey = J.copy(), G.copy(), feas.copy(), key.copy()
    inf_n = np.full(n, np.inf)
    ones_b = np.ones(n, dtype=bool)

    n_pfeas = int(np.count_nonzero(pfeas))

    def best_index() -> int:
        if n_pfeas == n:
            return int(pJ.argmin())
        if n_pfeas:
            return int(np.where(pfeas, pJ, inf_n).argmin())
        return int(pkey.argmin())

    g = best_index()
    PB[1] = PB[0, g]

    def penalised(i: int) -> float:
        return float(pJ[i]) if pfeas[i] else float(pJ[i] + scale * pkey[i])

    history = [penalised(g)]
    status = OptimiseStatus.MAX_ITERATIONS
    stall = 0
    best_feasible_cost = float(pJ[g]) if pfeas[g] else math.inf
    it = 0
    if callback is not None and callback(0, PB[0, g].copy(), float(pJ[g]), bool(pfeas[g])):
        status = OptimiseStatus.CALLBACK
        n_iter = 0
    # the bounds and clamps as full (n, n_dims) arrays: same-shape ufuncs take the fast path
    vmax_f = np.broadcast_to(vmax, (n, n_dims)).copy()
    vmin_f = -vmax_f
    hi_f = np.broadcast_to(hi, (n, n_dims)).copy()
    lo_f = np.broadcast_to(lo, (n, n_dims)).copy()
    for it in range(1, n_iter + 1):
        if adaptive:
            w, c1, c2 = w_tab[it - 1], c1_tab[it - 1], c2_tab[it - 1]
        else:
            w, c1, c2 = constants.w, constants.c1, constants.c2
        # Eq. 20 with eq. 21's clamp; then the absorbing walls.
        R = rng.random((2, n, n_dims))
        R[0] *= c1
        R[1] *= c2
        D = PB - X
        D *= R
        V *= w
        V += D[0]
        V += D[1]
        np.minimum(V, vmax_f, out=V)
        np.maximum(V, vmin_f, out=V)
        Xn = X + V
        np.minimum(Xn, hi_f, out=X)
        np.maximum(X, lo_f, out=X)
        V *= X == Xn
        J, G = _evaluate(cost, X, n)
        # Eq. 23 weights from the current swarm; Deb's rules for the personal bests.
        viol = np.maximum(G, 0.0)
        row = viol @ ones_m
        if float(ones_n @ row) > 0.0:
            feas = row == 0.0
            L = adaptive_weights(G)
            key = np.where(feas, J, viol @ L)
            if n_pfeas < n:
                pkey = np.where(pfeas, pJ, np.maximum(pG, 0.0) @ L)
            better = (feas > pfeas) | ((feas == pfeas) & (key < pkey))
        else:
            # the whole swarm is feasible: Deb's rules reduce to "J beats a feasible best"
            feas = ones_b
            key = J
            better = J < pkey
            if n_pfeas < n:
                better |= ~pfeas
        if np.count_nonzero(better):
            bcol = better[:, None]
            np.copyto(PB[0], X, where=bcol)
            np.copyto(pG, G, where=bcol)
            np.copyto(pJ, J, where=better)
            np.copyto(pkey, key, where=better)
            if n_pfeas < n:
                np.copyto(pfeas, feas, where=better)
                n_pfeas = int(np.count_nonzero(pfeas))
            g = best_index()
            PB[1] = PB[0, g]
        history.append(penalised(g))
        if callback is not None and callback(it, PB[0, g].copy(), float(pJ[g]), bool(pfeas[g])):
            status = OptimiseStatus.CALLBACK
            break
        if patience > 0 and pfeas[g]:
            new = float(pJ[g])
            if best_feasible_cost == math.inf or (
                best_feasible_cost - new > tol * max(abs(best_feasible_cost), 1e-12)
            ):
                stall = 0
            else:
                stall += 1
            best_feasible_cost = min(best_feasible_cost, new)
            if stall >= patience:
                status = OptimiseStatus.CONVERGED
                break
    else:
        it = n_iter
    return OptimiseResult(
        x=PB[0, g].copy(),
        cost=float(pJ[g]),
        feasible=bool(pfeas[g]),
        constraints=pG[g].copy(),
        iterations=it,
        evaluations=n * (it + 1),
        history=np.asarray(history),
        status=status,
        elapsed_s=time.perf_counter() - t_start,
    )
