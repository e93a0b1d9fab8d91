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
    check_swarm_arguments(n, n_iter, rng)
    # Eq. 19 tabulated once: iteration k (1-based) uses t = k - 1 of T = max(n_iter - 1, 1).
    if adaptive:
        w_tab, c1_tab, c2_tab = (a.tolist() for a in ipso_schedule(
            np.arange(n_iter, dtype=float), float(max(n_iter - 1, 1)), params))
    swarm = Swarm(cost, lo, hi, params.v_clamp_frac * (hi - lo), params.penalty_scale,
                  rng.random((n, lo.size)), rng.random((n, lo.size)))  # positions, velocities
    stop = EarlyStop(params.early_stop_patience if early_stop else 0, params.early_stop_tol,
                     swarm.best_feasible_cost())
    status = OptimiseStatus.MAX_ITERATIONS
    it = 0
    if callback is not None and swarm.report(callback, 0):
        status = OptimiseStatus.CALLBACK
        n_iter = 0
    for it in range(1, n_iter + 1):
        if adaptive:
            w, c1, c2 = w_tab[it - 1], c1_tab[it - 1], c2_tab[it - 1]
        else:
            w, c1, c2 = constants.w, constants.c1, constants.c2
        swarm.move(w, c1, c2, rng.random((2, n, lo.size)))
        swarm.update_bests(*_evaluate(cost, swarm.X, n))
        if callback is not None and swarm.report(callback, it):
            status = OptimiseStatus.CALLBACK
            break
        if stop.stalled(swarm):
            status = OptimiseStatus.CONVERGED
            break
    else:
        it = n_iter
    return swarm.result(it, status, t_start)


def check_swarm_arguments(n: object, n_iter: object, rng: object) -> None:
    """ValueError unless ``n`` particles >= 1, ``n_iter`` iterations >= 0 (integers) and
    ``rng`` a numpy Generator (every swarm optimiser's arguments)."""
    if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 1:
        raise ValueError(f"n_particles must be an integer >= 1, got {n!r}")
    if not isinstance(n_iter, (int, np.integer)) or isinstance(n_iter, bool) or n_iter < 0:
        raise ValueError(f"n_iterations must be an integer >= 0, got {n_iter!r}")
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")


class Swarm:
    """The swarm of :func:`optimise` (and of the kernel's numpy twin): positions,
    velocities and the personal and global bests (Deb's rules with the eq. 23 weights).

    ``u_x`` and ``u_v`` (n, n_dims) are the uniforms of the initial positions and velocities;
    ``vmax`` the velocity clamp (eq. 21), ``scale`` the penalty scale of the history.
    """

    def __init__(self, cost: CostFunction, lo: FloatArray, hi: FloatArray, vmax: FloatArray,
                 scale: float, u_x: FloatArray, u_v: FloatArray) -> None:
        n, n_dims = u_x.shape
        span = hi - lo
        vmin = -vmax
        self.n = n
        self.scale = scale
        # Initial swarm, velocities, evaluation.
        self.X = lo + span * u_x
        self.V = vmin + 2.0 * vmax * u_v
        J, G = _evaluate(cost, self.X, n)
        m = G.shape[1]
        self.ones_m = np.ones(m)
        self.ones_n = np.ones(n)
        # Feasibility from the row sums of the violations (faster than .any on small arrays).
        viol = np.maximum(G, 0.0)
        feas = (viol @ self.ones_m) == 0.0
        L = adaptive_weights(G)
        key = np.where(feas, J, viol @ L)  # Deb: J if feasible, penalty (unscaled) if not
        # PB[0] = personal bests, PB[1] = global best (broadcast): one subtraction for both
        self.PB = np.empty((2, n, n_dims))
        self.PB[0] = self.X
        self.pJ, self.pG, self.pfeas, self.pkey = J.copy(), G.copy(), feas.copy(), key.copy()
        self.inf_n = np.full(n, np.inf)
        self.ones_b = np.ones(n, dtype=bool)
        self.n_pfeas = int(np.count_nonzero(self.pfeas))
        self.g = self.best_index()
        self.PB[1] = self.PB[0, self.g]
        #: the global best's penalised cost after the initial evaluation and each update
        self.history = [self.penalised(self.g)]
        # the bounds and clamps as full (n, n_dims) arrays: same-shape ufuncs take the fast path
        self.vmax_f = np.broadcast_to(vmax, (n, n_dims)).copy()
        self.vmin_f = -self.vmax_f
        self.hi_f = np.broadcast_to(hi, (n, n_dims)).copy()
        self.lo_f = np.broadcast_to(lo, (n, n_dims)).copy()

    def result(self, it: int, status: OptimiseStatus, t_start: float) -> OptimiseResult:
        """The global best after ``it`` iterations."""
        g = self.g
        return OptimiseResult(
            x=self.PB[0, g].copy(),
            cost=float(self.pJ[g]),
            feasible=bool(self.pfeas[g]),
            constraints=self.pG[g].copy(),
            iterations=it,
            evaluations=self.n * (it + 1),
            history=np.asarray(self.history),
            status=status,
            elapsed_s=time.perf_counter() - t_start,
        )

    def best_index(self) -> int:
        if self.n_pfeas == self.n:
            return int(self.pJ.argmin())
        if self.n_pfeas:
            return int(np.where(self.pfeas, self.pJ, self.inf_n).argmin())
        return int(self.pkey.argmin())

    def penalised(self, i: int) -> float:
        return float(self.pJ[i]) if self.pfeas[i] else float(self.pJ[i]
                                                            + self.scale * self.pkey[i])

    def best_feasible_cost(self) -> float:
        return float(self.pJ[self.g]) if self.pfeas[self.g] else math.inf

    def report(self, callback: Callable[[int, FloatArray, float, bool], bool | None],
               it: int) -> bool:
        """Call ``callback`` with the global best; True when it asks to stop."""
        g = self.g
        return bool(callback(it, self.PB[0, g].copy(), float(self.pJ[g]), bool(self.pfeas[g])))

    def move(self, w: float, c1: float, c2: float, R: FloatArray) -> None:
        """Eq. 20 with eq. 21's clamp, on the uniforms ``R`` (2, n, n_dims; scaled here, in
        place); then the absorbing walls."""
        X, V = self.X, self.V
        R[0] *= c1
        R[1] *= c2
        D = self.PB - X
        D *= R
        V *= w
        V += D[0]
        V += D[1]
        np.minimum(V, self.vmax_f, out=V)
        np.maximum(V, self.vmin_f, out=V)
        Xn = X + V
        np.minimum(Xn, self.hi_f, out=X)
        np.maximum(X, self.lo_f, out=X)
        V *= X == Xn

    def update_bests(self, J: FloatArray, G: FloatArray) -> None:
        """Eq. 23 weights from the current swarm; Deb's rules for the personal bests."""
        n = self.n
        pfeas, pJ = self.pfeas, self.pJ
        viol = np.maximum(G, 0.0)
        row = viol @ self.ones_m
        if float(self.ones_n @ row) > 0.0:
            feas = row == 0.0
            L = adaptive_weights(G)
            key = np.where(feas, J, viol @ L)
            if self.n_pfeas < n:
                self.pkey = np.where(pfeas, pJ, np.maximum(self.pG, 0.0) @ L)
            better = (feas > pfeas) | ((feas == pfeas) & (key < self.pkey))
        else:
            # the whole swarm is feasible: Deb's rules reduce to "J beats a feasible best"
            feas = self.ones_b
            key = J
            better = J < self.pkey
            if self.n_pfeas < n:
                better |= ~pfeas
        if np.count_nonzero(better):
            bcol = better[:, None]
            np.copyto(self.PB[0], self.X, where=bcol)
            np.copyto(self.pG, G, where=bcol)
            np.copyto(pJ, J, where=better)
            np.copyto(self.pkey, key, where=better)
            if self.n_pfeas < n:
                np.copyto(pfeas, feas, where=better)
                self.n_pfeas = int(np.count_nonzero(pfeas))
            self.g = self.best_index()
            self.PB[1] = self.PB[0, self.g]
        self.history.append(self.penalised(self.g))


class EarlyStop:
    """The early-stopping rule: ``patience`` iterations without a relative improvement of the
    feasible global best by more than ``tol`` (0 patience: never)."""

    def __init__(self, patience: int, tol: float, best: float) -> None:
        self.patience = patience
        self.tol = tol
        self.best = best
        self.stall = 0

    def stalled(self, swarm: Swarm) -> bool:
        g = swarm.g
        if not (self.patience > 0 and swarm.pfeas[g]):
            return False
        new = float(swarm.pJ[g])
        if self.best == math.inf or self.best - new > self.tol * max(abs(self.best), 1e-12):
            self.stall = 0
        else:
            self.stall += 1
        self.best = min(self.best, new)
        return self.stall >= self.patience
