"""``afep-sumo bench-optimizers``: IPSO against PSO, a GA, SQP and DE on captured problems.

The paper's Fig. 6 compares the convergence time of IPSO (eqs. 19-23) with standard PSO, a
genetic algorithm and MATLAB's active-set method. This module repeats that comparison on the
planner's own lane-change problems captured from closed-loop runs
(``benchmarks/problems/*.json``, :mod:`afep_sumo.app.problems`), with one protocol for all methods
(``docs/optimizers.md`` has the reasoning and the results):

- **Same problem.** Every method minimises the same cost (objective ``J``, constraints
  ``G <= 0``) in the same box, through the same instrumented wrapper (:class:`Recorder`),
  which logs the time, the number of points and the values of every call. ``--kernel``
  chooses that cost: ``numpy`` is :meth:`LaneChangeProblem.cost`; ``numba`` (``auto``'s choice
  where numba works) is the compiled swarm cost of
  :func:`afep_sumo.core.ipso_kernel.compiled_cost` (the same values to about 1e-15), and the
  four swarm methods then run the compiled IPSO loop, cost and update in one call
  (:func:`afep_sumo.core.ipso_kernel.optimise_problem`, the same iterates as ``optimise``),
  timed as :func:`_fused_swarm` describes, since no wrapper can see inside that call.
- **Target.** ``J_target = J* + tol max(|J*|, 1e-9)`` with ``J*`` the problem's reference
  optimum (:func:`reference_optimum`, stored in the problem file; computed at load time, on a
  41-point grid per variable, when the stored one is for another number of variables) and
  ``tol = 1e-3``.
- **Time to target.** Wall time from the start of the method call (its own set-up included)
  to the return of the first cost call in which a *feasible* point with ``J <= J_target`` was
  evaluated; the number of points evaluated up to and including that call. A run that never
  gets there is a failure; its time to target counts as +inf in the medians and quartiles.
- **Each method runs to its own stopping rule** (stated per method below); the time to target
  does not stop it. ``final_cost`` is the best feasible ``J`` among all points it evaluated.
- **Repeats.** Each (problem, method) once untimed (warm-up), then ``repeats`` seeded runs;
  in each repeat every problem runs all methods in a freshly shuffled order (interleaved, so a
  slow drift of the machine hits every method alike).

Methods (:data:`METHODS`; budgets and parameters in :class:`BenchConfig`):

``ipso``
    The product: :func:`afep_sumo.core.ipso.optimise` with the planner's parameters (30
    particles, at most 50 iterations, the eq. 19 schedule ``w`` 0.9 -> 0.4, ``c1`` 2.5 -> 0.5,
    ``c2`` 0.5 -> 2.5, eq. 23 adaptive penalty with Deb's rules), stopping rule below.
``pso``
    The same code path with constant coefficients (``adaptive=False``): Clerc and Kennedy's
    constriction values ``w = 0.729, c1 = c2 = 1.49445``, the textbook standard PSO; same
    swarm, budget and stopping rule.
``ga``
    DEAP's real-coded GA: simulated binary crossover (``eta`` 10, probability 0.9) and
    polynomial mutation (``eta`` 10, per individual 0.8, per gene 0.5), both bounded,
    tournament selection of 3, :func:`deap.algorithms.varAnd`, one elite; population 50, at
    most 100 generations; the population evaluated in one call per generation; static penalty
    (:func:`static_penalty`); the stopping rule below on the best penalised fitness.
``active_set``
    scipy's SLSQP (the closest analogue of MATLAB's active-set SQP) on ``J`` with ``G <= 0`` as
    explicit inequality constraints and the box as bounds; gradients by forward finite
    differences (step ``sqrt(eps) max(1, |x_i|)``, inward at an upper bound), the ``n_dims``
    perturbed points of one gradient evaluated in one call; 8 starts drawn uniformly in the box,
    each run to SLSQP's own convergence (``ftol`` 1e-6, at most 100 iterations).
``differential_evolution``
    scipy's DE (``best1bin``, population 10 x n_dims = 20, Latin-hypercube start, mutation
    dithered in [0.5, 1], recombination 0.7, ``vectorized=True``, deferred updating, no
    polish, at most 100 generations) on the static penalty, stopped by scipy's population
    spread rule with ``tol`` 1e-3.
``ipso_tuned``, ``pso_tuned``
    IPSO and PSO with the coefficients picked by the same grid search (:func:`tuning_grid`,
    ``--tune``): schedule ``w`` 0.5 -> 0.3, ``c1`` 2.0 -> 1.0, ``c2`` 1.0 -> 2.0; constants
    ``w = 0.5, c1 = c2 = 1.8``. Everything else as ``ipso`` / ``pso``.

Stopping rule of ``ipso``, ``pso`` (both variants) and ``ga``: the rule of
:func:`~afep_sumo.core.ipso.optimise` - once the best is feasible, stop when it has not improved
by a relative 1e-6 for 20 consecutive iterations (generations) - or the budget. (The planner's
default patience is 10; with 10, every swarm method stops early too often, see the docs.)

The static penalty (GA, DE) is ``J + 1e3 sum_j max(0, g_j) + W [any g_j > 0]`` with ``W`` the
sum of the eq. 22 weights: every feasible ``J`` of the lane-change cost is below ``W`` (each
``J_i`` is in [0, 1] on the feasible set), so every infeasible point ranks below every
feasible one, and among infeasible points the smaller violation wins.

Outputs (``--out``, default ``results/bench_optimizers``): ``optimizers.csv`` (one row per
method and problem), ``optimizers_summary.csv`` (one row per method, pooled over problems, with
the ratio to IPSO), ``optimizers_runs.csv`` (every run), ``optimizers.json`` (configuration,
machine and load, kernel, reference sources, command), ``optimizers_section.md`` (the results
section of ``docs/optimizers.md``; ``--update-docs FILE`` writes it between the markers
:data:`DOCS_BEGIN` and :data:`DOCS_END` of FILE) and, with matplotlib, ``optimizers.png``
(Fig. 6). No paper equation is
implemented here.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import math
import os
import platform
import random
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import Bounds, differential_evolution, minimize

from afep_sumo.app.plots import plot_bench
from afep_sumo.app.problems import load_problems, reference_path_for
from afep_sumo.core.ipso import CLERC, CostFunction, OptimiseStatus, PSOConstants, optimise
from afep_sumo.core.ipso_kernel import compiled_cost, kernel_info, optimise_problem, resolve_kernel
from afep_sumo.core.params import Kernel, PlannerParams
from afep_sumo.report.files import (
    check_writable_dir,
    rows_frame,
    write_csv_atomic,
    write_json_atomic,
    write_text_atomic,
)

__all__ = [
    "METHODS",
    "BenchConfig",
    "BenchProblem",
    "Outcome",
    "Recorder",
    "add_arguments",
    "command",
    "outcome",
    "reference_optimum",
    "run_benchmark",
    "run_method",
    "static_penalty",
    "summarise",
]

FloatArray = NDArray[np.float64]

METHODS: tuple[str, ...] = ("ipso", "pso", "ga", "active_set", "differential_evolution",
                             "ipso_tuned", "pso_tuned")
ROOT = Path(__file__).resolve().parents[2]
DEFAULT_PROBLEMS = ROOT / "benchmarks" / "problems"
DEFAULT_OUT = Path("results") / "bench_optimizers"
_BIG = 1e300  # stands for +inf inside quantiles
#: The markers of the generated results section in docs/optimizers.md (``--update-docs``).
DOCS_BEGIN = "<!-- BEGIN bench-optimizers results (generated) -->"
DOCS_END = "<!-- END bench-optimizers results (generated) -->"


# ----------------------------------------------------------------------------- set-up
@dataclass(frozen=True)
class BenchConfig:
    """Budgets, parameters and stopping rules of the compared methods (see module docstring).

    IPSO uses the planner's :class:`PlannerParams` unchanged; PSO shares its swarm size,
    iteration budget and early-stopping rule and differs only in the coefficients.
    """

    tol_rel: float = 1e-3  # target: J* + tol_rel max(|J*|, 1e-9)
    # stopping rule of ipso, pso and ga: stop once feasible when the best has not improved by
    # stall_tol (relative) for stall_patience iterations / generations (ipso.optimise's rule)
    stall_patience: int = 20
    stall_tol: float = 1e-6
    pso_constants: PSOConstants = CLERC
    # tuned variants (grid searches in docs/optimizers.md, on seeds not used by the benchmark)
    ipso_tuned: tuple[float, float, float, float, float, float] = (0.5, 0.3, 2.0, 1.0, 1.0, 2.0)
    pso_tuned: PSOConstants = PSOConstants(w=0.5, c1=1.8, c2=1.8)
    ga_population: int = 50
    ga_generations: int = 100  # at most
    ga_cxpb: float = 0.9  # probability that a pair is crossed
    ga_mutpb: float = 0.8  # probability that an individual is mutated
    ga_indpb: float = 0.5  # per-gene mutation probability
    ga_eta_cx: float = 10.0  # SBX distribution index
    ga_eta_mut: float = 10.0  # polynomial-mutation distribution index
    ga_tournament: int = 3
    ga_elite: int = 1
    slsqp_starts: int = 8
    slsqp_maxiter: int = 100  # per start
    slsqp_ftol: float = 1e-6
    de_popsize: int = 10  # multiplier: population = de_popsize * n_dims
    de_maxiter: int = 100
    de_tol: float = 1e-3  # relative population-spread tolerance (scipy's default is 0.01)
    de_mutation: tuple[float, float] = (0.5, 1.0)  # dithering
    de_recombination: float = 0.7
    penalty_violation: float = 1e3  # static penalty per unit of constraint violation

    def describe(self) -> dict[str, Any]:
        out = asdict(self)
        out["pso_constants"] = asdict(self.pso_constants)
        out["pso_tuned"] = asdict(self.pso_tuned)
        return out


class _ProblemLike(Protocol):
    @property
    def lower(self) -> FloatArray: ...

    @property
    def upper(self) -> FloatArray: ...

    @property
    def params(self) -> PlannerParams: ...

    def cost(self, X: FloatArray) -> tuple[FloatArray, FloatArray]: ...


@dataclass(frozen=True)
class BenchProblem:
    """A problem as the methods see it: batch cost, box, the planner parameters, ``J*``.

    ``cost(X)`` takes ``X`` of shape (K, n_dims) and returns ``J`` (K,) and ``G`` (K, m),
    feasible where ``G <= 0``; it must return fresh arrays (the :class:`Recorder` keeps them).
    """

    name: str
    cost: CostFunction
    lower: FloatArray
    upper: FloatArray
    params: PlannerParams
    reference_cost: float
    setup_s: float = 0.0  # time to build the problem (shared by all methods, not counted)
    #: the LaneChangeProblem behind ``cost`` and the kernel ``cost`` runs on: with "numba",
    #: ``cost`` is the compiled swarm cost and the swarm methods run the compiled IPSO loop
    problem: Any = None
    kernel: str = "numpy"
    reference_source: str = "stored"

    def target_cost(self, tol_rel: float) -> float:
        """``J* + tol_rel max(|J*|, 1e-9)``."""
        return self.reference_cost + tol_rel * max(abs(self.reference_cost), 1e-9)


class Recorder:
    """The instrumented cost: forwards to ``cost`` and logs each call's time and values.

    The log is analysed after the run (:func:`outcome`), so the wrapper adds only a clock read
    and two list appends per call (well under a microsecond) to every method alike.
    """

    def __init__(self, cost: CostFunction) -> None:
        self._cost = cost
        self.t_ns: list[int] = []
        self.J: list[FloatArray] = []
        self.G: list[FloatArray] = []

    def __call__(self, X: FloatArray) -> tuple[FloatArray, FloatArray]:
        J, G = self._cost(X)
        self.t_ns.append(time.perf_counter_ns())
        self.J.append(J)
        self.G.append(G)
        return J, G


@dataclass(frozen=True)
class Outcome:
    """One run of one method on one problem.

    Attributes
    ----------
    success : bool
        A feasible point with ``J <= target`` was evaluated.
    time_to_target_s : float
        From the start of the run to the return of that call [s]; inf on failure.
    evals_to_target : float
        Points evaluated up to and including that call; inf on failure.
    evals_total : int
        Points evaluated in the whole run.
    calls : int
        Cost calls in the whole run.
    time_total_s : float
        Wall time of the whole run [s].
    final_cost : float
        Best feasible ``J`` over all evaluated points (inf if none was feasible).
    """

    success: bool
    time_to_target_s: float
    evals_to_target: float
    evals_total: int
    calls: int
    time_total_s: float
    final_cost: float


def outcome(rec: Recorder, t_start_ns: int, t_end_ns: int, target: float) -> Outcome:
    """Analyse a :class:`Recorder` log against ``target`` (the protocol's time to target)."""
    evals = 0
    hit_t = math.inf
    hit_e = math.inf
    best = math.inf
    for t, J, G in zip(rec.t_ns, rec.J, rec.G, strict=True):
        evals += J.shape[0]
        feas = np.all(G <= 0.0, axis=1) if G.shape[1] else np.ones(J.shape, bool)
        if np.any(feas):
            jb = float(np.min(J[feas]))
            best = min(best, jb)
            if jb <= target and hit_t == math.inf:
                hit_t = (t - t_start_ns) * 1e-9
                hit_e = float(evals)
    return Outcome(success=hit_t < math.inf, time_to_target_s=hit_t, evals_to_target=hit_e,
                   evals_total=evals, calls=len(rec.J), time_total_s=(t_end_ns - t_start_ns) * 1e-9,
                   final_cost=best)


def static_penalty(J: FloatArray, G: FloatArray, params: PlannerParams,
                   per_violation: float = 1e3) -> FloatArray:
    """GA / DE objective: ``J + per_violation sum max(0, g) + W [infeasible]``, shape (K,).

    ``W = cost_w1 + ... + cost_w5`` bounds every feasible ``J`` of the lane-change cost, so an
    infeasible point never ranks above a feasible one.
    """
    if G.shape[1] == 0:
        return J
    viol = np.maximum(G, 0.0).sum(axis=1)
    w = params.cost_w1 + params.cost_w2 + params.cost_w3 + params.cost_w4 + params.cost_w5
    return J + per_violation * viol + np.where(viol > 0.0, w, 0.0)


# ----------------------------------------------------------------------------- methods
def _swarm_params(p: BenchProblem, cfg: BenchConfig) -> PlannerParams:
    return replace(p.params, early_stop_patience=cfg.stall_patience,
                   early_stop_tol=cfg.stall_tol)


def _ipso(cost: CostFunction, p: BenchProblem, rng: np.random.Generator,
          cfg: BenchConfig) -> None:
    optimise(cost, p.lower, p.upper, rng, _swarm_params(p, cfg), adaptive=True)


def _swarm_setup(method: str, p: BenchProblem, cfg: BenchConfig
                 ) -> tuple[PlannerParams, bool, PSOConstants]:
    """Parameters, ``adaptive`` and constants of a swarm method (as its runner above)."""
    params = _swarm_params(p, cfg)
    if method == "ipso":
        return params, True, CLERC
    if method == "ipso_tuned":
        w_max, w_min, c1s, c1e, c2s, c2e = cfg.ipso_tuned
        return (replace(params, w_max=w_max, w_min=w_min, c1_start=c1s, c1_end=c1e,
                        c2_start=c2s, c2_end=c2e), True, CLERC)
    if method == "pso":
        return params, False, cfg.pso_constants
    return params, False, cfg.pso_tuned


def _fused_swarm(method: str, p: BenchProblem, rng: np.random.Generator,
                 cfg: BenchConfig) -> Outcome:
    """A swarm method on the compiled IPSO kernel (cost and loop in one call, so no
    :class:`Recorder` can see the evaluations). Two runs from the same generator state, each
    timed from the call to its return: one that stops after the first evaluation holding a
    feasible point with ``J <= target`` (time and points to target; its extra cost over the
    protocol is the return from the kernel, a few microseconds) and the complete run (total
    time, points, final cost). Both runs follow the same swarm up to the target."""

    params, adaptive, constants = _swarm_setup(method, p, cfg)
    target = p.target_cost(cfg.tol_rel)
    state = rng.bit_generator.state
    t0 = time.perf_counter_ns()
    hit = optimise_problem(p.problem, rng, params, adaptive=adaptive, constants=constants,
                           kernel="numba", stop_cost=target)
    t1 = time.perf_counter_ns()
    rng.bit_generator.state = state
    t2 = time.perf_counter_ns()
    full = optimise_problem(p.problem, rng, params, adaptive=adaptive, constants=constants,
                            kernel="numba")
    t3 = time.perf_counter_ns()
    ok = hit.status == OptimiseStatus.TARGET
    return Outcome(success=ok, time_to_target_s=(t1 - t0) * 1e-9 if ok else math.inf,
                   evals_to_target=float(hit.evaluations) if ok else math.inf,
                   evals_total=full.evaluations, calls=full.iterations + 1,
                   time_total_s=(t3 - t2) * 1e-9,
                   final_cost=full.cost if full.feasible else math.inf)


def _ipso_tuned(cost: CostFunction, p: BenchProblem, rng: np.random.Generator,
                cfg: BenchConfig) -> None:
    w_max, w_min, c1s, c1e, c2s, c2e = cfg.ipso_tuned
    params = replace(_swarm_params(p, cfg), w_max=w_max, w_min=w_min, c1_start=c1s,
                     c1_end=c1e, c2_start=c2s, c2_end=c2e)
    optimise(cost, p.lower, p.upper, rng, params, adaptive=True)


def _pso(cost: CostFunction, p: BenchProblem, rng: np.random.Generator,
         cfg: BenchConfig) -> None:
    optimise(cost, p.lower, p.upper, rng, _swarm_params(p, cfg), adaptive=False,
             constants=cfg.pso_constants)


def _pso_tuned(cost: CostFunction, p: BenchProblem, rng: np.random.Generator,
               cfg: BenchConfig) -> None:
    optimise(cost, p.lower, p.upper, rng, _swarm_params(p, cfg), adaptive=False,
             constants=cfg.pso_tuned)


def _deap_types() -> tuple[type, type]:
    from deap import base  # deferred: optional extra [ga]

    class Fitness(base.Fitness):
        weights = (-1.0,)

    class Individual(list):
        def __init__(self, values: Sequence[float]) -> None:
            super().__init__(values)
            self.fitness = Fitness()

    return Fitness, Individual


def _ga(cost: CostFunction, p: BenchProblem, rng: np.random.Generator,
        cfg: BenchConfig) -> None:
    from deap import algorithms, base, tools  # deferred: optional extra [ga]

    _, Individual = _deap_types()
    lo, hi = p.lower.tolist(), p.upper.tolist()
    # DEAP's operators draw from Python's `random` module: seed it from the passed generator.
    random.seed(int(rng.integers(2**63)))
    tb = base.Toolbox()
    tb.register("mate", tools.cxSimulatedBinaryBounded, eta=cfg.ga_eta_cx, low=lo, up=hi)
    tb.register("mutate", tools.mutPolynomialBounded, eta=cfg.ga_eta_mut, low=lo, up=hi,
                indpb=cfg.ga_indpb)
    tb.register("select", tools.selTournament, tournsize=cfg.ga_tournament)

    def evaluate(inds: list) -> None:
        if not inds:
            return
        J, G = cost(np.array(inds, dtype=float))
        f = static_penalty(J, G, p.params, cfg.penalty_violation)
        for ind, v in zip(inds, f.tolist(), strict=True):
            ind.fitness.values = (v,)

    n = cfg.ga_population
    X0 = p.lower + (p.upper - p.lower) * rng.random((n, p.lower.size))
    pop = [Individual(x) for x in X0.tolist()]
    evaluate(pop)
    w = p.params.cost_w1 + p.params.cost_w2 + p.params.cost_w3 + p.params.cost_w4 \
        + p.params.cost_w5
    best = min(ind.fitness.values[0] for ind in pop)
    stall = 0
    for _ in range(cfg.ga_generations):
        elite = tools.selBest(pop, cfg.ga_elite)
        offspring = algorithms.varAnd(tb.select(pop, n - cfg.ga_elite), tb, cfg.ga_cxpb,
                                      cfg.ga_mutpb)
        evaluate([ind for ind in offspring if not ind.fitness.valid])
        pop = elite + offspring
        new = min(ind.fitness.values[0] for ind in pop)
        # the IPSO rule: only once the best is feasible (penalised fitness below W)
        if new < w and not best - new > cfg.stall_tol * max(abs(best), 1e-12):
            stall += 1
            if stall >= cfg.stall_patience:
                break
        else:
            stall = 0
        best = min(best, new)


class _PointCache:
    """SLSQP's view of the batch cost: ``J``, ``-G`` and their forward-difference Jacobians
    at the last point, each point evaluated once, a gradient's perturbed points in one call."""

    def __init__(self, cost: CostFunction, lower: FloatArray, upper: FloatArray) -> None:
        self.cost = cost
        self.lo, self.hi = lower, upper
        self.x: FloatArray | None = None
        self.J = 0.0
        self.G = np.zeros(0)
        self.dx: FloatArray | None = None
        self.dJ = np.zeros(0)
        self.dG = np.zeros((0, 0))

    def _at(self, x: FloatArray) -> None:
        if self.x is not None and np.array_equal(x, self.x):
            return
        J, G = self.cost(np.array(x, dtype=float).reshape(1, -1))
        self.x = np.array(x, dtype=float)
        self.J, self.G = float(J[0]), G[0]
        self.dx = None

    def _grad(self, x: FloatArray) -> None:
        self._at(x)
        if self.dx is not None:
            return
        assert self.x is not None
        h = math.sqrt(np.finfo(float).eps) * np.maximum(1.0, np.abs(self.x))
        h = np.where(self.x + h > self.hi, -h, h)  # stay inside the box
        P = self.x + np.diag(h)
        J, G = self.cost(P)
        self.dJ = (J - self.J) / h
        self.dG = ((G - self.G) / h[:, None]).T  # (m, n_dims)
        self.dx = h

    def fun(self, x: FloatArray) -> float:
        self._at(x)
        return self.J

    def jac(self, x: FloatArray) -> FloatArray:
        self._grad(x)
        return self.dJ

    def ineq(self, x: FloatArray) -> FloatArray:
        self._at(x)
        return -self.G

    def ineq_jac(self, x: FloatArray) -> FloatArray:
        self._grad(x)
        return -self.dG


def _active_set(cost: CostFunction, p: BenchProblem, rng: np.random.Generator,
                cfg: BenchConfig) -> None:

    pc = _PointCache(cost, p.lower, p.upper)
    bounds = Bounds(p.lower, p.upper)
    starts = p.lower + (p.upper - p.lower) * rng.random((cfg.slsqp_starts, p.lower.size))
    cons = [{"type": "ineq", "fun": pc.ineq, "jac": pc.ineq_jac}]
    for x0 in starts:
        minimize(pc.fun, x0, jac=pc.jac, method="SLSQP", bounds=bounds, constraints=cons,
                 options={"maxiter": cfg.slsqp_maxiter, "ftol": cfg.slsqp_ftol})


def _de(cost: CostFunction, p: BenchProblem, rng: np.random.Generator,
        cfg: BenchConfig) -> None:

    def f(xt: FloatArray) -> FloatArray:
        J, G = cost(np.ascontiguousarray(xt.T))
        return static_penalty(J, G, p.params, cfg.penalty_violation)

    differential_evolution(f, list(zip(p.lower, p.upper, strict=True)), rng=rng,
                           popsize=cfg.de_popsize, maxiter=cfg.de_maxiter, tol=cfg.de_tol,
                           mutation=cfg.de_mutation, recombination=cfg.de_recombination,
                           init="latinhypercube", polish=False, vectorized=True,
                           updating="deferred")


_SWARM_METHODS = ("ipso", "pso", "ipso_tuned", "pso_tuned")
_RUNNERS: dict[str, Callable[[CostFunction, BenchProblem, np.random.Generator, BenchConfig],
                             None]] = {
    "ipso": _ipso, "pso": _pso, "ga": _ga, "active_set": _active_set,
    "differential_evolution": _de, "ipso_tuned": _ipso_tuned, "pso_tuned": _pso_tuned,
}


def run_method(method: str, problem: BenchProblem, rng: np.random.Generator,
               cfg: BenchConfig | None = None) -> Outcome:
    """Run one method once on ``problem`` through a fresh :class:`Recorder`.

    Parameters
    ----------
    method : str
        One of :data:`METHODS`.
    problem : BenchProblem
    rng : numpy.random.Generator
        The run's only randomness (DEAP's Python ``random`` is seeded from it).
    cfg : BenchConfig, optional

    Returns
    -------
    Outcome
    """
    if method not in _RUNNERS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    cfg = cfg or BenchConfig()
    if problem.kernel == "numba" and method in _SWARM_METHODS:
        return _fused_swarm(method, problem, rng, cfg)
    rec = Recorder(problem.cost)
    t0 = time.perf_counter_ns()
    _RUNNERS[method](rec, problem, rng, cfg)
    t1 = time.perf_counter_ns()
    return outcome(rec, t0, t1, problem.target_cost(cfg.tol_rel))


# ----------------------------------------------------------------------------- reference
def reference_optimum(problem: _ProblemLike, rng: np.random.Generator, *, grid: int = 201,
                      zoom_rounds: int = 5) -> dict[str, Any]:
    """The best known optimum of a problem, from several long searches.

    Sources, each recorded: a grid of ``grid`` points per variable over the box; DE
    (population 40 per variable, up to 1000 generations, tol 1e-12) and IPSO and PSO (100
    particles x 300 iterations, no early stop) on the problem; then, around the best feasible
    point so far, ``zoom_rounds`` grids of 41 points per variable, each ten times narrower, and
    SLSQP polishes from it. The answer is the lowest feasible ``J`` of
    every point evaluated.

    Returns
    -------
    dict
        ``x`` (list), ``cost``, ``feasible``, ``sources`` (best feasible J per source, None if
        none), ``evaluations``; ``x`` and ``cost`` are None when nothing feasible was found.
    """
    lo = np.asarray(problem.lower, dtype=float)
    hi = np.asarray(problem.upper, dtype=float)
    best = _BestFeasible(problem)
    # ``grid`` per variable in two dimensions; in more, as many points in all (201^2)
    k_grid = grid if lo.size <= 2 else max(21, round(grid ** (2.0 / lo.size)))
    best.batched("grid", _grid_points(lo, hi, k_grid))
    _long_searches(best, lo, hi, rng)
    if best.x is not None:
        _zoom_and_polish(best, lo, hi, zoom_rounds)
    return {
        "x": None if best.x is None else [float(v) for v in best.x],
        "cost": None if best.x is None else best.j,
        "feasible": best.x is not None,
        "sources": best.sources,
        "evaluations": best.n_eval,
        "rule": f"best feasible J of: grid {'x'.join([str(k_grid)] * lo.size)}, DE pop "
                f"{40 * lo.size} x 1000 gen, IPSO and PSO 100 x 300, {zoom_rounds} zoom grids "
                f"{'x'.join(['41'] * lo.size)}, SLSQP polish",
    }


class _BestFeasible:
    """The lowest feasible J of every point evaluated, and the best per source."""

    def __init__(self, problem: _ProblemLike) -> None:
        self.problem = problem
        self.sources: dict[str, float | None] = {}
        self.x: FloatArray | None = None
        self.j = math.inf
        self.n_eval = 0

    def track(self, name: str, X: FloatArray) -> None:
        J, G = self.problem.cost(X)
        self.n_eval += X.shape[0]
        feas = np.all(G <= 0.0, axis=1)
        if np.any(feas):
            i = int(np.argmin(np.where(feas, J, np.inf)))
            prev = self.sources.get(name)
            self.sources[name] = float(J[i]) if prev is None else min(prev, float(J[i]))
            if J[i] < self.j:
                self.j, self.x = float(J[i]), X[i].copy()
        else:
            self.sources.setdefault(name, None)

    def batched(self, name: str, X: FloatArray, chunk: int = 4096) -> None:
        for i in range(0, X.shape[0], chunk):
            self.track(name, X[i:i + chunk])

    def logged(self, name: str) -> CostFunction:
        """The problem's cost, every evaluation tracked under ``name``."""
        def f(X: FloatArray) -> tuple[FloatArray, FloatArray]:
            self.track(name, X)
            return self.problem.cost(X)
        return f


def _grid_points(a: FloatArray, b: FloatArray, k: int) -> FloatArray:
    axes = [np.linspace(a[i], b[i], k) for i in range(a.size)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, a.size)


def _long_searches(best: _BestFeasible, lo: FloatArray, hi: FloatArray,
                   rng: np.random.Generator) -> None:
    """DE (population 40 per variable, 1000 generations) and IPSO and PSO (100 x 300)."""
    params = best.problem.params
    de_cost = best.logged("de")

    def de_f(xt: FloatArray) -> FloatArray:
        J, G = de_cost(np.ascontiguousarray(xt.T))
        return static_penalty(J, G, params)

    if np.all(hi > lo):
        differential_evolution(de_f, list(zip(lo, hi, strict=True)), rng=rng, popsize=40,
                               maxiter=1000, tol=1e-12, atol=0.0, init="latinhypercube",
                               polish=False, vectorized=True, updating="deferred")
    for adaptive, name in ((True, "ipso_long"), (False, "pso_long")):
        optimise(best.logged(name), lo, hi, rng, params, adaptive=adaptive, n_particles=100,
                 n_iterations=300, early_stop=False)


def _zoom_and_polish(best: _BestFeasible, lo: FloatArray, hi: FloatArray,
                     zoom_rounds: int) -> None:
    """Grids of 41 points per variable around the best point, each ten times narrower, then
    SLSQP from it."""
    assert best.x is not None
    half = (hi - lo) / 20.0
    for _ in range(zoom_rounds):
        c = best.x.copy()
        best.batched("zoom", _grid_points(np.maximum(c - half, lo), np.minimum(c + half, hi), 41))
        half = half / 10.0
    pc = _PointCache(best.logged("slsqp"), lo, hi)
    cons = [{"type": "ineq", "fun": pc.ineq, "jac": pc.ineq_jac}]
    minimize(pc.fun, best.x.copy(), jac=pc.jac, method="SLSQP", bounds=Bounds(lo, hi),
             constraints=cons, options={"maxiter": 200, "ftol": 1e-12})


# ----------------------------------------------------------------------------- protocol
@dataclass
class RunRow:
    method: str
    problem: str
    repeat: int
    outcome: Outcome
    order: int = 0


def run_benchmark(problems: Sequence[BenchProblem], methods: Sequence[str], repeats: int,
                  cfg: BenchConfig, *, seed: int = 0, warmup: bool = True,
                  progress: Callable[[str], None] | None = None) -> list[RunRow]:
    """The protocol of the module docstring: warm-up, then interleaved seeded repeats.

    Run ``r`` of method ``k`` on problem ``i`` uses ``default_rng(SeedSequence([seed, r, i,
    k]))``; the order of the methods is shuffled per (repeat, problem) by a separate stream.
    """
    for m in methods:
        if m not in _RUNNERS:
            raise ValueError(f"method must be one of {METHODS}, got {m!r}")
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats!r}")
    order_rng = np.random.default_rng(np.random.SeedSequence([seed, 0xB1]))
    if warmup:
        for i, p in enumerate(problems):
            for k, m in enumerate(methods):
                run_method(m, p, np.random.default_rng([seed, 10**6, i, k]), cfg)
    rows: list[RunRow] = []
    t_start = time.perf_counter()
    for r in range(repeats):
        for i, p in enumerate(problems):
            ks = order_rng.permutation(len(methods))
            for pos, k in enumerate(ks):
                rng = np.random.default_rng(np.random.SeedSequence([seed, r, i, int(k)]))
                out = run_method(methods[k], p, rng, cfg)
                rows.append(RunRow(methods[k], p.name, r, out, pos))
        if progress is not None:
            el = time.perf_counter() - t_start
            progress(f"repeat {r + 1}/{repeats} done ({el:.0f} s, "
                     f"~{el / (r + 1) * (repeats - r - 1):.0f} s left)")
    return rows


def _quantiles(x: Sequence[float], qs: Sequence[float] = (25, 50, 75)) -> list[float]:
    a = np.asarray(x, dtype=float)
    a = np.where(np.isfinite(a), a, _BIG)
    out = np.percentile(a, qs)
    return [math.inf if v >= _BIG / 10 else float(v) for v in out]


RUN_COLUMNS = ("method", "problem", "repeat", "order", "success", "time_to_target_ms",
               "evals_to_target", "evals_total", "calls", "time_total_ms", "final_cost")
COLUMNS = (
    "method", "problem", "repeats", "success_rate", "time_to_target_median_ms",
    "time_to_target_p25_ms", "time_to_target_p75_ms", "time_total_median_ms",
    "final_cost_median", "final_cost_p75", "reference_cost", "evals_median", "evals_p25",
    "evals_p75", "evals_total_median", "calls_median",
)
SUMMARY_COLUMNS = (
    "method", "problems", "runs", "success_rate", "time_to_target_median_ms",
    "time_to_target_p25_ms", "time_to_target_p75_ms", "ratio_to_ipso", "time_total_median_ms",
    "evals_median", "evals_p75", "evals_total_median", "problems_all_success",
)


def _group(rows: Sequence[RunRow]) -> dict[tuple[str, str], list[Outcome]]:
    groups: dict[tuple[str, str], list[Outcome]] = {}
    for row in rows:
        groups.setdefault((row.method, row.problem), []).append(row.outcome)
    return groups


def summarise(rows: Sequence[RunRow], references: dict[str, float]
              ) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Per (method, problem) rows and per-method pooled rows (see :data:`COLUMNS`)."""
    per: list[dict[str, Any]] = []
    for (m, pname), outs in _group(rows).items():
        tt = _quantiles([o.time_to_target_s * 1e3 for o in outs])
        ev = _quantiles([o.evals_to_target for o in outs])
        fc = _quantiles([o.final_cost for o in outs])
        per.append({
            "method": m, "problem": pname, "repeats": len(outs),
            "success_rate": float(np.mean([o.success for o in outs])),
            "time_to_target_median_ms": tt[1], "time_to_target_p25_ms": tt[0],
            "time_to_target_p75_ms": tt[2],
            "time_total_median_ms": float(np.median([o.time_total_s * 1e3 for o in outs])),
            "final_cost_median": fc[1], "final_cost_p75": fc[2],
            "reference_cost": references.get(pname, math.nan),
            "evals_median": ev[1], "evals_p25": ev[0], "evals_p75": ev[2],
            "evals_total_median": float(np.median([o.evals_total for o in outs])),
            "calls_median": float(np.median([o.calls for o in outs])),
        })
    pooled: list[dict[str, Any]] = []
    by_m: dict[str, list[Outcome]] = {}
    for row in rows:
        by_m.setdefault(row.method, []).append(row.outcome)
    ipso_med = None
    for m, outs in by_m.items():
        tt = _quantiles([o.time_to_target_s * 1e3 for o in outs])
        ev = _quantiles([o.evals_to_target for o in outs])
        if m == "ipso":
            ipso_med = tt[1]
        pooled.append({
            "method": m, "problems": len({r.problem for r in rows if r.method == m}),
            "runs": len(outs), "success_rate": float(np.mean([o.success for o in outs])),
            "time_to_target_median_ms": tt[1], "time_to_target_p25_ms": tt[0],
            "time_to_target_p75_ms": tt[2],
            "time_total_median_ms": float(np.median([o.time_total_s * 1e3 for o in outs])),
            "evals_median": ev[1], "evals_p75": ev[2],
            "evals_total_median": float(np.median([o.evals_total for o in outs])),
            "problems_all_success": sum(
                1 for (mm, _), o in _group(rows).items() if mm == m and all(x.success for x in o)),
        })
    for entry in pooled:
        entry["ratio_to_ipso"] = (entry["time_to_target_median_ms"] / ipso_med
                                  if ipso_med and math.isfinite(ipso_med) else math.nan)
    order = {m: i for i, m in enumerate(METHODS)}
    pooled.sort(key=lambda r: order.get(r["method"], 99))
    per.sort(key=lambda r: (order.get(r["method"], 99), r["problem"]))
    return per, pooled


# ----------------------------------------------------------------------------- tuning
def tuning_grid() -> list[tuple[str, str, dict[str, Any]]]:
    """The tuning grids: ``(method family, method run, BenchConfig changes)``.

    IPSO: the eq. 19 schedule (``w_max -> w_min``, ``c1``, ``c2`` ranges) through
    ``ipso_tuned``; PSO: constant ``(w, c1 = c2)`` through ``pso_tuned``; GA: population,
    mutation rate and index; SLSQP: the number of starts; DE: population, tolerance,
    recombination.
    """
    grid: list[tuple[str, str, dict[str, Any]]] = []
    for w in ((0.9, 0.4), (0.7, 0.3), (0.6, 0.4), (0.5, 0.3), (0.45, 0.35), (0.4, 0.2)):
        for c in ((2.5, 0.5, 0.5, 2.5), (2.0, 1.0, 1.0, 2.0), (2.0, 1.6, 1.6, 2.0)):
            grid.append(("ipso", "ipso_tuned", {"ipso_tuned": (*w, *c)}))
    for inertia, pull in ((0.729, 1.49445), (0.6, 1.7), (0.5, 1.5), (0.5, 1.8), (0.4, 1.8),
                          (0.4, 2.0), (0.3, 1.8), (0.8, 1.4)):
        grid.append(("pso", "pso_tuned", {"pso_tuned": PSOConstants(inertia, pull, pull)}))
    for pop in (20, 30, 50):
        for mutpb, eta in ((0.5, 20.0), (0.8, 10.0)):
            grid.append(("ga", "ga", {"ga_population": pop, "ga_mutpb": mutpb,
                                      "ga_eta_mut": eta}))
    for k in (1, 2, 4, 8, 16):
        grid.append(("active_set", "active_set", {"slsqp_starts": k}))
    for ps in (5, 10, 15):
        for tol in (1e-2, 1e-3):
            grid.append(("differential_evolution", "differential_evolution",
                         {"de_popsize": ps, "de_tol": tol}))
    return grid


def tune(problems: Sequence[BenchProblem], cfg: BenchConfig, seeds: int = 4,
         seed: int = 10**4, progress: Callable[[str], None] | None = None
         ) -> list[dict[str, Any]]:
    """Run :func:`tuning_grid` on ``problems`` with seeds disjoint from the benchmark's.

    Returns one row per configuration: family, method, the changes, success rate, median and
    p75 evaluations and time to target (failures +inf). The documented choice per family is
    the lowest median evaluations to target (swarm methods, whose time is proportional to
    them) or time to target (the others) among configurations whose success rate is within
    0.01 of the family's best.
    """
    rows: list[dict[str, Any]] = []
    for g, (family, method, changes) in enumerate(tuning_grid()):
        c = replace(cfg, **changes)
        outs = [run_method(method, p, np.random.default_rng([seed, g, i, s]), c)
                for i, p in enumerate(problems) for s in range(seeds)]
        tt = _quantiles([o.time_to_target_s * 1e3 for o in outs])
        ev = _quantiles([o.evals_to_target for o in outs])
        rows.append({"family": family, "method": method,
                     "config": ";".join(f"{k}={v}" for k, v in changes.items()),
                     "runs": len(outs), "success_rate": float(np.mean([o.success for o in outs])),
                     "evals_median": ev[1], "evals_p75": ev[2],
                     "time_to_target_median_ms": tt[1], "time_to_target_p75_ms": tt[2]})
        if progress is not None:
            r = rows[-1]
            progress(f"{family:>22} {r['config']:<60} success {r['success_rate']:.3f} "
                     f"evals {r['evals_median']:.0f} ttt {r['time_to_target_median_ms']:.3g} ms")
    for family in dict.fromkeys(r["family"] for r in rows):
        fam = [r for r in rows if r["family"] == family]
        best = max(r["success_rate"] for r in fam)
        key = "evals_median" if family in ("ipso", "pso") else "time_to_target_median_ms"
        pick = min((r for r in fam if r["success_rate"] >= best - 0.01), key=lambda r: r[key])
        for r in fam:
            r["chosen"] = r is pick
    return rows


# ----------------------------------------------------------------------------- CLI
@dataclass(frozen=True)
class _CostView:
    """A problem as :func:`reference_optimum` reads it, with another cost function."""

    cost: CostFunction
    lower: FloatArray
    upper: FloatArray
    params: PlannerParams


def load_bench_problems(directory: Path, limit: int | None = None,
                        names: Sequence[str] | None = None, kernel: str = "numpy",
                        progress: Callable[[str], None] | None = None) -> list[BenchProblem]:
    """The captured problems of ``directory`` with a feasible reference, as BenchProblems.

    ``kernel``: ``"numpy"`` gives every method ``LaneChangeProblem.cost``; ``"numba"`` (or
    ``"auto"`` where numba works) the compiled swarm cost of
    :func:`afep_sumo.core.ipso_kernel.compiled_cost`, and the swarm methods the compiled IPSO
    loop. A stored reference for another number of decision variables than the problem has
    (files captured before a change of the planner) is replaced by a reference computed here,
    by :func:`reference_optimum` with a 41-point grid per variable (the source is recorded in
    :attr:`BenchProblem.reference_source`); a problem without a feasible point is dropped.
    """

    use = resolve_kernel(kernel)
    paths: dict[str, Any] = {}
    out: list[BenchProblem] = []
    for cp in load_problems(directory):
        if names and cp.name not in names:
            continue
        if not cp.reference or not cp.reference.get("feasible"):
            continue
        path = paths.get(cp.network)
        if path is None:
            path = paths[cp.network] = reference_path_for(cp.network)
        t0 = time.perf_counter()
        prob = cp.build(path)
        setup = time.perf_counter() - t0
        cost = compiled_cost(prob, use)
        ref_cost = float(cp.reference["cost"])
        source = "stored"
        if len(cp.reference.get("x") or ()) != prob.lower.size:
            ref = reference_optimum(_CostView(cost, prob.lower, prob.upper, prob.params),
                                    np.random.default_rng(np.random.SeedSequence([7, len(out)])),
                                    grid=41)
            if not ref["feasible"]:
                if progress is not None:
                    progress(f"{cp.name}: no feasible point, dropped")
                continue
            ref_cost = float(ref["cost"])
            source = (f"computed ({len(cp.reference['x'])}-variable reference stored): "
                      f"{ref['rule']}")
            if progress is not None:
                progress(f"{cp.name}: reference J* = {ref_cost:.10g} computed")
        out.append(BenchProblem(cp.name, cost, prob.lower, prob.upper, prob.params, ref_cost,
                                setup, problem=prob, kernel=use, reference_source=source))
        if limit is not None and len(out) >= limit:
            break
    return out


_LABELS = {"ipso": "`ipso`", "pso": "`pso` (Clerc)", "ga": "`ga` (DEAP)",
           "active_set": "`active_set` (SLSQP)",
           "differential_evolution": "`differential_evolution`", "ipso_tuned": "`ipso_tuned`",
           "pso_tuned": "`pso_tuned`"}


def results_markdown(pooled: Sequence[dict[str, Any]], meta: dict[str, Any]) -> str:
    """The results section of ``docs/optimizers.md``, between :data:`DOCS_BEGIN` and
    :data:`DOCS_END` (written to ``optimizers_section.md``; ``--update-docs`` splices it)."""
    k = meta["kernel"]
    cost = ("the compiled swarm cost (`ipso_kernel.compiled_cost`, numba "
            f"{k['numba']}); the swarm methods run the compiled IPSO loop "
            "(`ipso_kernel.optimise_problem`)" if k["kernel"] == "numba" else
            "`LaneChangeProblem.cost` (numpy)")
    computed = sum(1 for v in meta["reference_sources"].values() if v != "stored")
    m = meta["machine"]
    lines = [
        DOCS_BEGIN,
        "",
        "### Results on the compiled cost (generated)",
        "",
        "Regenerate: `afep-sumo bench-optimizers --repeats "
        f"{meta['repeats']} --update-docs docs/optimizers.md` "
        "(writes `results/bench_optimizers/` and this section).",
        "",
        f"- Date {meta['date']}; {len(meta['problems'])} problems x {meta['repeats']} repeats; "
        f"every method on {cost}; the protocol of [Protocol](#protocol) unchanged.",
        f"- Machine: {m['platform']}, {m['cpu_count']} cores, Python {m['python']}, numpy "
        f"{m['numpy']}; load average (1, 5, 15 min) before "
        f"{', '.join(f'{x:.1f}' for x in meta['load_avg_before'])}, after "
        f"{', '.join(f'{x:.1f}' for x in meta['load_avg_after'])} (shared: other jobs ran; "
        "the methods are interleaved, so the ratios hold better than the times).",
        f"- Reference optima: {len(meta['problems']) - computed} stored, {computed} computed "
        "in the run (the stored ones were for another number of decision variables; "
        "`optimizers.json` records the rule).",
        "",
        "| method | time to target median [ms] | p25 - p75 [ms] | success | ratio to IPSO "
        "| evals to target (median) | time of the whole run median [ms] |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in pooled:
        lines.append(
            f"| {_LABELS.get(r['method'], r['method'])} | {r['time_to_target_median_ms']:.3g} "
            f"| {r['time_to_target_p25_ms']:.3g} - {r['time_to_target_p75_ms']:.3g} "
            f"| {100 * r['success_rate']:.1f} % | {r['ratio_to_ipso']:.3g} "
            f"| {r['evals_median']:.0f} | {r['time_total_median_ms']:.3g} |")
    by = {r["method"]: r for r in pooled}
    if "ipso" in by:
        notes = []
        for mth, paper in (("ga", 9.5), ("active_set", 13.0)):
            if mth in by:
                notes.append(f"{_LABELS[mth]} {by[mth]['ratio_to_ipso']:.3g}x (paper {paper}x)")
        if notes:
            lines += ["", "Time to target relative to IPSO: " + "; ".join(notes) + "."]
    lines += ["", DOCS_END, ""]
    return "\n".join(lines)


def update_docs(path: Path, section: str) -> None:
    """Replace the text between the markers in ``path`` by ``section`` (append it if the
    markers are missing); the file is written atomically."""
    text = path.read_text() if path.exists() else ""
    if DOCS_BEGIN in text and DOCS_END in text:
        head, rest = text.split(DOCS_BEGIN, 1)
        tail = rest.split(DOCS_END, 1)[1]
        text = head + section.rstrip("\n") + tail
    else:
        text = text.rstrip("\n") + "\n\n" + section
    write_text_atomic(path, text)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Declare this subcommand's arguments on its subparser."""
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT,
                        help=f"output directory (default {DEFAULT_OUT})")
    parser.add_argument("--repeats", type=int, default=50, help="seeded runs per method and "
                        "problem (default 50)")
    parser.add_argument("--problems", type=Path, default=DEFAULT_PROBLEMS,
                        help="directory of captured problems (default benchmarks/problems)")
    parser.add_argument("--only", default="", metavar="NAMES",
                        help="comma-separated problem names (default: all)")
    parser.add_argument("--limit", type=int, default=None, help="use the first N problems")
    parser.add_argument("--methods", default=",".join(METHODS),
                        help=f"comma-separated subset of {','.join(METHODS)}")
    parser.add_argument("--tol", type=float, default=BenchConfig.tol_rel,
                        help="relative tolerance of the target (default 1e-3)")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the repeats' random generators (default 0)")
    parser.add_argument("--no-plot", action="store_true", help="do not draw optimizers.png")
    parser.add_argument("--tune", action="store_true",
                        help="run the tuning grids instead (writes tuning.csv)")
    parser.add_argument("--kernel", choices=tuple(Kernel), default=Kernel.AUTO,
                        help="cost of every method: the compiled one (numba; the swarm "
                        "methods then run the compiled IPSO loop) or LaneChangeProblem.cost "
                        "(numpy); auto: numba when installed (default)")
    parser.add_argument("--update-docs", type=Path, default=None, metavar="MARKDOWN",
                        help="also write the results section between the markers "
                        f"{DOCS_BEGIN!r} and {DOCS_END!r} of this file")


def _ms(value: float) -> str:
    """A time to target for the terminal: ``inf`` (target not reached) in words."""
    return f"{value:.3g} ms" if math.isfinite(value) else "target not reached"


def _ratio(value: float) -> str:
    return f"x{value:.3g} of IPSO" if math.isfinite(value) else "no ratio to IPSO"


class _BadOption(ValueError):
    """An option that cannot be used: the one line the command prints (exit code 2)."""


def command(args: argparse.Namespace) -> int:
    """Run the subcommand; return the exit code (0 ok, 1 failed, 2 bad input)."""
    try:
        methods, problems = _methods_and_problems(args)
    except _BadOption as exc:
        print(f"afep-sumo: {exc}", file=sys.stderr)
        return 2
    cfg = BenchConfig(tol_rel=float(args.tol))
    out = Path(args.out)
    check_writable_dir("--out", out)
    load_before = list(os.getloadavg())
    if args.tune:
        tuning_rows = tune(problems, cfg, progress=lambda s: print(s, file=sys.stderr))
        write_csv_atomic(out / "tuning.csv", rows_frame(tuning_rows, (
            "family", "method", "config", "runs", "success_rate", "evals_median", "evals_p75",
            "time_to_target_median_ms", "time_to_target_p75_ms", "chosen")))
        print(out / "tuning.csv")
        return 0
    print(f"bench-optimizers: {len(problems)} problems x {len(methods)} methods x "
          f"{args.repeats} repeats", file=sys.stderr)
    t0 = time.perf_counter()
    rows = run_benchmark(problems, methods, args.repeats, cfg, seed=args.seed,
                         progress=lambda s: print(s, file=sys.stderr))
    wall = time.perf_counter() - t0
    per, pooled = summarise(rows, {p.name: p.reference_cost for p in problems})
    _write_tables(out, rows, per, pooled)
    meta = {
        "command": list(sys.argv), "date": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "machine": {"platform": platform.platform(), "processor": platform.processor(),
                    "cpu_count": os.cpu_count(), "python": platform.python_version(),
                    "numpy": np.__version__},
        "load_avg_before": load_before, "load_avg_after": list(os.getloadavg()),
        "kernel": kernel_info(problems[0].kernel),
        "problems": [p.name for p in problems], "methods": methods, "repeats": args.repeats,
        "seed": args.seed, "config": cfg.describe(), "wall_s": wall,
        "problem_setup_ms_median": float(np.median([p.setup_s * 1e3 for p in problems])),
        "reference_sources": {p.name: p.reference_source for p in problems},
        "summary": pooled,
    }
    write_json_atomic(out / "optimizers.json", meta)
    section = results_markdown(pooled, meta)
    write_text_atomic(out / "optimizers_section.md", section)
    if args.update_docs is not None:
        update_docs(Path(args.update_docs), section)
    _print_pooled(pooled)
    if not args.no_plot:
        _plot(out)
    print(out / "optimizers.csv")
    return 0


def _methods_and_problems(args: argparse.Namespace) -> tuple[list[str], list[BenchProblem]]:
    """The checked ``--methods`` and the problems of ``--problems`` (_BadOption otherwise)."""
    methods = [m.strip() for m in str(args.methods).split(",") if m.strip()]
    bad = [m for m in methods if m not in METHODS]
    if bad or not methods:
        raise _BadOption(f"--methods must name some of {','.join(METHODS)}; got {bad}")
    if args.repeats < 1:
        raise _BadOption(f"--repeats must be >= 1, got {args.repeats}")
    if not args.tol > 0:
        raise _BadOption(f"--tol must be > 0, got {args.tol}")
    names = [n.strip() for n in str(args.only).split(",") if n.strip()] or None
    try:
        problems = load_bench_problems(Path(args.problems), args.limit, names,
                                       kernel=args.kernel,
                                       progress=lambda s: print(s, file=sys.stderr))
    except ValueError as exc:
        raise _BadOption(f"--problems: {exc}") from None
    if not problems:
        raise _BadOption(f"--problems: no problems with a reference optimum in {args.problems}")
    return methods, problems


def _write_tables(out: Path, rows: list[RunRow], per: list[dict[str, Any]],
                  pooled: list[dict[str, Any]]) -> None:
    write_csv_atomic(out / "optimizers.csv", rows_frame(per, COLUMNS))
    write_csv_atomic(out / "optimizers_summary.csv", rows_frame(pooled, SUMMARY_COLUMNS))
    write_csv_atomic(out / "optimizers_runs.csv", rows_frame(
        ({"method": r.method, "problem": r.problem, "repeat": r.repeat, "order": r.order,
          "success": r.outcome.success, "time_to_target_ms": r.outcome.time_to_target_s * 1e3,
          "evals_to_target": r.outcome.evals_to_target, "evals_total": r.outcome.evals_total,
          "calls": r.outcome.calls, "time_total_ms": r.outcome.time_total_s * 1e3,
          "final_cost": r.outcome.final_cost} for r in rows), RUN_COLUMNS))


def _print_pooled(pooled: list[dict[str, Any]]) -> None:
    for row in pooled:
        print(f"{row['method']:>24}: median {_ms(row['time_to_target_median_ms'])} "
              f"(p25 {_ms(row['time_to_target_p25_ms'])}, p75 {_ms(row['time_to_target_p75_ms'])}),"
              f" success {row['success_rate']:.1%}, {_ratio(row['ratio_to_ipso'])}, "
              f"evals {row['evals_median']:.0f}")


def _plot(out: Path) -> None:
    try:
        import matplotlib  # noqa: F401  deferred: optional extra [plot], only probed here
    except ImportError:
        print("afep-sumo: matplotlib not installed, no optimizers.png", file=sys.stderr)
    else:
        plot_bench(out)
