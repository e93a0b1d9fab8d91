"""The compiled IPSO kernel against its oracles: the swarm cost against
``LaneChangeProblem.cost``, the compiled loop against the numpy loop and ``ipso.optimise``
(same optimum, same iterations, same use of the generator), the fallback when numba is missing
or broken, and plants that the equality checks must catch."""

from __future__ import annotations

import inspect
import math
import re
import subprocess
import sys
import textwrap
import time
import types
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from afep_sumo.core import ipso_kernel as K
from afep_sumo.core.frenet import ReferencePath
from afep_sumo.core.ipso import optimise
from afep_sumo.core.params import PlannerParams
from afep_sumo.core.planner import LaneChangeProblem
from afep_sumo.core.scene import Agent, FrenetState, RoadInfo, Scene, VehicleState

numba = pytest.importorskip("numba")

P = PlannerParams()
R_REF = 67.0
OFFSETS = (-1.5, 1.5)
CIRCLE = ReferencePath.circle(R_REF, n_points=360)
_t = 2.0 * np.pi * np.arange(400) / 400
ELLIPSE = ReferencePath(np.column_stack([80.0 * np.cos(_t), 55.0 * np.sin(_t)]), closed=True)
PROBLEMS_DIR = Path(__file__).resolve().parents[2] / "benchmarks" / "problems"


def agent(lane: int, angle_deg: float, speed: float, vid: str, *, d_off: float = 0.0,
          d_dot: float = 0.0, accel: float = 0.0) -> Agent:
    d = OFFSETS[lane] + d_off
    phi = math.radians(angle_deg)
    r = R_REF - d
    st = VehicleState(x=r * math.cos(phi), y=r * math.sin(phi), heading=phi + math.pi / 2,
                      speed=speed, accel=accel, curvature=1.0 / r, yaw_rate=speed / r)
    fr = FrenetState(s=phi * R_REF, d=d, s_dot=speed / (1.0 - d / R_REF), d_dot=d_dot,
                     s_ddot=accel)
    return Agent(state=st, frenet=fr, lane=lane, vid=vid)


def scene(ego: Agent, front: Agent | None = None, rear: Agent | None = None,
          leaders: dict | None = None, followers: dict | None = None) -> Scene:
    length = 2.0 * math.pi * R_REF
    road = RoadInfo(length=length, closed=True, r1=R_REF, lane_offsets=OFFSETS, lane_width=3.0,
                    goal_s=length)
    return Scene(time=0.0, ego=ego, front=front, rear=rear, adjacent_leaders=leaders or {},
                 adjacent_followers=followers or {}, road=road, ref_curvature=1.0 / R_REF)


def synthetic_problems() -> dict[str, LaneChangeProblem]:
    """Constant and tabulated curvature, steering relative to the road and absolute, with no,
    one and four neighbours, braking and drifting egos, and an ego at rest."""
    crowded = scene(agent(1, 0.0, 6.0, "sv", d_off=0.2, d_dot=0.1, accel=-0.5),
                    front=agent(1, 25.0, 3.0, "pv"), rear=agent(1, -15.0, 7.0, "bv"),
                    leaders={0: agent(0, 12.0, 4.0, "lv")},
                    followers={0: agent(0, -8.0, 8.0, "fv")})
    lonely = scene(agent(1, 0.0, 5.0, "sv"), leaders={0: None}, followers={0: None})
    one = scene(agent(0, 0.0, 9.0, "sv", accel=0.8), followers={1: agent(1, -6.0, 3.0, "iv")})
    # from rest behind a standing vehicle: samples at rest take the road's curvature
    rest = scene(agent(1, 0.0, 0.0, "sv"), front=agent(1, 30.0, 0.0, "pv"),
                 leaders={0: None}, followers={0: None})
    absolute = replace(P, steer_reference="absolute")
    out = {}
    for pname, params in (("road", P), ("absolute", absolute)):
        for path_name, path in (("circle", CIRCLE), ("ellipse", ELLIPSE)):
            out[f"crowded-{path_name}-{pname}"] = LaneChangeProblem(crowded, 0, path, params)
            out[f"lonely-{path_name}-{pname}"] = LaneChangeProblem(lonely, 0, path, params)
            out[f"one-{path_name}-{pname}"] = LaneChangeProblem(one, 1, path, params)
            out[f"rest-{path_name}-{pname}"] = LaneChangeProblem(rest, 0, path, params)
    return out


@pytest.fixture(scope="module")
def synthetic() -> dict[str, LaneChangeProblem]:
    return synthetic_problems()


@pytest.fixture(scope="module")
def captured() -> dict[str, LaneChangeProblem]:
    from afep_sumo.app.problems import load_problems, reference_path_for

    paths: dict[str, ReferencePath] = {}
    out = {}
    for cp in load_problems(PROBLEMS_DIR):
        path = paths.get(cp.network)
        if path is None:
            path = paths[cp.network] = reference_path_for(cp.network)
        out[cp.name] = cp.build(path)
    assert out, "no captured problems"
    return out


def random_swarms(prob: LaneChangeProblem, seed: int) -> list[np.ndarray]:
    """Random swarms in the box (1, 7, 30 and 33 particles) plus the box's corners."""
    rng = np.random.default_rng(seed)
    swarms = [rng.uniform(prob.lower, prob.upper, (k, 3)) for k in (1, 7, 30, 33)]
    corners = np.array(np.meshgrid(*zip(prob.lower, prob.upper, strict=True))).reshape(3, -1).T
    return [*swarms, corners]


def cost_mismatch(cost, problems: dict[str, LaneChangeProblem]) -> float:
    """The largest relative difference between ``cost(X)`` and ``prob.cost(X)`` over random
    swarms of every problem (J and every column of G)."""
    worst = 0.0
    for i, prob in enumerate(problems.values()):
        f = cost(prob)
        for X in random_swarms(prob, i):
            J0, G0 = prob.cost(X)
            J1, G1 = f(X)
            assert J1.shape == J0.shape and G1.shape == G0.shape
            for a, b in ((J0, J1), (G0, G1)):
                worst = max(worst, float(np.max(np.abs(a - b) / (1.0 + np.abs(a)))))
    return worst


# ----------------------------------------------------------------------------- the cost
def test_synthetic_problems_cover_the_variants(synthetic):
    kinds = {(p._kr_const is None, p._steer_road, p.n_neighbours > 0) for p in synthetic.values()}
    assert kinds == {(t, s, j) for t in (False, True) for s in (False, True) for j in (False, True)}
    assert max(p.n_neighbours for p in synthetic.values()) >= 4


def test_kernel_cost_equals_the_problem_cost(synthetic, captured):
    assert K.resolve_kernel("numba") == "numba"
    assert cost_mismatch(lambda p: K.compiled_cost(p, "numba"), synthetic) < 1e-12
    assert cost_mismatch(lambda p: K.compiled_cost(p, "numba"), captured) < 1e-12


def test_kernel_cost_takes_two_columns_and_numpy_kernel_is_the_problem_cost(synthetic):
    prob = synthetic["crowded-ellipse-road"]
    X = np.random.default_rng(1).uniform(prob.lower, prob.upper, (9, 3))
    X[:, 2] = 0.0
    J0, G0 = prob.cost(X)
    J1, G1 = K.compiled_cost(prob, "numba")(X[:, :2])
    np.testing.assert_allclose(J1, J0, rtol=1e-13)
    np.testing.assert_allclose(G1, G0, rtol=1e-13, atol=1e-13)
    assert K.compiled_cost(prob, "numpy") == prob.cost
    with pytest.raises(ValueError, match="shape"):
        K.compiled_cost(prob, "numba")(X[:, :1])


PLANTS = {
    "sign of the curvature term in u_dot": ("u_dot = asdd[k] * om - krsd * w",
                                            "u_dot = asdd[k] * om + krsd * w"),
    "sign of a gap's speed term": ("qv = (lead * v + abs(", "qv = (lead * v - abs("),
    "duration weight": ("jk += fpar[14] * T", "jk -= fpar[14] * T"),
}


def _source(name: str) -> str:
    return textwrap.dedent(inspect.getsource(K._PY_FUNCS[name]))


def planted_cost(old: str, new: str):
    """A compiled cost with one line of the kernel's source changed (no cache): the line is in
    ``_swarm_cost`` or in one of the parts it calls; that part and ``_swarm_cost`` are compiled
    again, the part changed and ``_swarm_cost`` calling it."""
    # the kernel's other functions must be numba's dispatchers: load the kernel (the plants
    # failed when run without a test before them that had)
    assert K.resolve_kernel("numba") == "numba"
    top = _source("_swarm_cost")
    (part,) = [name for name in K._PY_FUNCS if old in _source(name)]
    assert part == "_swarm_cost" or re.search(rf"\b{part}\(", top)
    # names and a module of their own, so that their compiled symbols never meet the kernel's
    ns = {**vars(K), "__name__": "planted_ipso_kernel"}
    if part != "_swarm_cost":
        src = _source(part).replace(old, new).replace(f"def {part}(", f"def _planted{part}(")
        exec(compile(src, "<planted>", "exec"), ns)  # noqa: S102
        ns[f"_planted{part}"] = numba.njit(error_model="numpy")(ns[f"_planted{part}"])
        top = re.sub(rf"\b{part}\(", f"_planted{part}(", top)
    else:
        top = top.replace(old, new)
    top = top.replace("def _swarm_cost(", "def _planted_swarm_cost(")
    exec(compile(top, "<planted>", "exec"), ns)  # noqa: S102
    planted = numba.njit(error_model="numpy")(ns["_planted_swarm_cost"])

    def factory(prob):
        pp = K.pack_problem(prob)

        def cost(X):
            X = np.ascontiguousarray(X, dtype=float)
            n, nj = X.shape[0], pp.gmat.shape[0]
            Kp = max(8, (n + 7) // 8 * 8)
            J, G = np.empty(n), np.empty((n, 8 + nj))
            planted(X, pp.coef, pp.cols, pp.gmat, pp.ktab, pp.rows, pp.fpar,
                    np.empty((14, Kp)), np.empty((6 + 2 * nj, Kp)), np.empty((10 + nj, Kp)),
                    J, G)
            return J, G
        return cost
    return factory


@pytest.mark.parametrize("plant", sorted(PLANTS))
def test_a_planted_error_in_the_kernel_cost_is_caught(plant, synthetic):
    old, new = PLANTS[plant]
    assert cost_mismatch(planted_cost(old, new), synthetic) > 1e-6


def test_the_unplanted_source_through_the_planting_path_agrees(synthetic):
    # the control of the plants above: the same path with nothing changed (one compilation;
    # planted_cost(old, old) is the same source for every plant)
    old = PLANTS[sorted(PLANTS)[0]][0]
    assert cost_mismatch(planted_cost(old, old), synthetic) < 1e-12


# ----------------------------------------------------------------------------- the loop
def assert_same_run(a, b, tol: float = 1e-9) -> None:
    assert a.iterations == b.iterations
    assert a.status == b.status
    assert a.feasible == b.feasible
    assert a.evaluations == b.evaluations
    np.testing.assert_allclose(a.x, b.x, rtol=0.0, atol=tol)
    assert a.cost == pytest.approx(b.cost, rel=0.0, abs=tol)
    np.testing.assert_allclose(a.constraints, b.constraints, rtol=0.0, atol=tol)
    np.testing.assert_allclose(a.history, b.history, rtol=0.0, atol=tol)


def assert_same_outcome(a, b, tol: float = 1e-9) -> None:
    """assert_same_run, except that an infeasible best may sit elsewhere on a plateau of equal
    penalty (the kernels sum in different orders, and ties are then broken by rounding)."""
    if a.feasible or b.feasible:
        assert_same_run(a, b, tol)
        return
    assert a.iterations == b.iterations and a.status == b.status
    assert a.cost == pytest.approx(b.cost, rel=0.0, abs=tol)
    np.testing.assert_allclose(a.history, b.history, rtol=0.0, atol=tol)


def test_numba_and_numpy_kernels_agree_on_every_captured_problem(captured):
    runs = 0
    for i, prob in enumerate(captured.values()):
        for seed in range(5):
            for adaptive in (True, False):
                ra, rb = np.random.default_rng([seed, i]), np.random.default_rng([seed, i])
                a = K.optimise_problem(prob, ra, prob.params, adaptive=adaptive, kernel="numba")
                b = K.optimise_problem(prob, rb, prob.params, adaptive=adaptive, kernel="numpy")
                assert_same_run(a, b)
                assert ra.random() == rb.random()  # the generator was used identically
                runs += 1
    assert runs == 10 * len(captured)


def test_the_kernels_are_ipso_optimise(captured, synthetic):
    """The numpy kernel is ``optimise`` bit for bit; the numba kernel is too, to rounding, on
    the captured problems and on every feasible synthetic one (on the infeasible ones, with
    absolute steering, the penalty is flat and rounding picks among equal points)."""
    problems = {**dict(list(captured.items())[::3]), **synthetic}
    for i, (name, prob) in enumerate(problems.items()):
        for early_stop in (True, False):
            r0 = np.random.default_rng(100 + i)
            ref = optimise(prob.cost, prob.lower, prob.upper, r0, prob.params,
                           early_stop=early_stop)
            for kernel in ("numba", "numpy"):
                r1 = np.random.default_rng(100 + i)
                got = K.optimise_problem(prob, r1, prob.params, early_stop=early_stop,
                                         kernel=kernel)
                if kernel == "numpy":
                    assert_same_run(got, ref, tol=0.0)
                elif name in captured:
                    assert_same_run(got, ref)
                else:
                    assert_same_outcome(got, ref)
                assert r1.bit_generator.state == r0.bit_generator.state


def test_budget_overrides_stop_cost_and_standard_pso(synthetic):
    prob = synthetic["one-circle-road"]
    for kernel in ("numba", "numpy"):
        r = K.optimise_problem(prob, np.random.default_rng(3), P, n_particles=7,
                               n_iterations=0, kernel=kernel)
        assert r.iterations == 0 and r.evaluations == 7 and r.history.shape == (1,)
        r = K.optimise_problem(prob, np.random.default_rng(3), P, n_particles=5,
                               n_iterations=12, early_stop=False, kernel=kernel)
        assert r.iterations == 12 and r.status == "max_iterations"
        r = K.optimise_problem(prob, np.random.default_rng(3), P, stop_cost=1e9, kernel=kernel)
        assert r.status == "target" and r.iterations == 0 and r.feasible
    ref = optimise(prob.cost, prob.lower, prob.upper, np.random.default_rng(5), P,
                   adaptive=False, constants=K.PSOConstants(0.5, 1.8, 1.8), n_particles=11)
    for kernel in ("numba", "numpy"):
        got = K.optimise_problem(prob, np.random.default_rng(5), P, adaptive=False,
                                 constants=K.PSOConstants(0.5, 1.8, 1.8), n_particles=11,
                                 kernel=kernel)
        assert_same_run(got, ref)
    # the target stop: the first evaluation with a feasible J <= target, on both kernels
    full = K.optimise_problem(prob, np.random.default_rng(8), P, early_stop=False)
    target = float(full.history[len(full.history) // 2])
    hit = [K.optimise_problem(prob, np.random.default_rng(8), P, early_stop=False,
                              stop_cost=target, kernel=k) for k in ("numba", "numpy")]
    assert_same_run(*hit)
    assert hit[0].status == "target" and hit[0].cost <= target
    assert hit[0].iterations == int(np.argmax(full.history <= target))


@pytest.mark.parametrize("bit_generator", [np.random.PCG64, np.random.PCG64DXSM,
                                           np.random.MT19937, np.random.Philox, np.random.SFC64])
def test_the_generator_is_left_where_optimise_leaves_it(bit_generator, synthetic):
    prob = synthetic["one-circle-road"]
    r0 = np.random.Generator(bit_generator(11))
    r1 = np.random.Generator(bit_generator(11))
    ref = optimise(prob.cost, prob.lower, prob.upper, r0, P)
    got = K.optimise_problem(prob, r1, P)
    assert ref.iterations < P.n_iterations  # early stop: the kernel drew more than it used
    assert_same_run(got, ref)
    np.testing.assert_array_equal(r0.random(5), r1.random(5))


def test_bad_arguments(synthetic):
    prob = synthetic["one-circle-road"]
    with pytest.raises(ValueError, match="kernel must be one of"):
        K.optimise_problem(prob, np.random.default_rng(0), P, kernel="fortran")
    with pytest.raises(ValueError, match="n_particles"):
        K.optimise_problem(prob, np.random.default_rng(0), P, n_particles=0)
    with pytest.raises(ValueError, match="rng"):
        K.optimise_problem(prob, 0, P)  # type: ignore[arg-type]


def test_a_problem_of_another_layout_runs_on_numpy_with_a_warning(synthetic):
    prob = LaneChangeProblem(synthetic["one-circle-road"].scene, 1, CIRCLE, P)
    prob._Bx = prob._Bx.copy()
    prob._Bx[0, [0, 1, 5, 13]] = 1e-3  # the d block: more columns than the kernel reads
    with pytest.raises(K.KernelUnsupported, match="row block 0"):
        K.pack_problem(prob)
    K._unsupported_warned.clear()
    with pytest.warns(K.KernelFallbackWarning, match="cannot read this problem"):
        got = K.optimise_problem(prob, np.random.default_rng(2), P, kernel="numba")
    ref = optimise(prob.cost, prob.lower, prob.upper, np.random.default_rng(2), P)
    assert_same_run(got, ref)
    with pytest.raises(K.KernelUnsupported):
        K.pack_problem(object())


# ----------------------------------------------------------------------------- fallback
@pytest.fixture
def fresh_loader():
    """Forget the loaded kernel before and after the test (the next use loads it again)."""
    K._compiled.cache_clear()
    yield
    K._compiled.cache_clear()
    vars(K).update(K._PY_FUNCS)


def _one_fallback_warning(prob: LaneChangeProblem) -> list[warnings.WarningMessage]:
    ref = optimise(prob.cost, prob.lower, prob.upper, np.random.default_rng(4), P)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for kernel in ("auto", "numba", "auto"):
            assert K.resolve_kernel(kernel) == "numpy"
            got = K.optimise_problem(prob, np.random.default_rng(4), P, kernel=kernel)
            assert_same_run(got, ref)
        assert K.kernel_info()["kernel"] == "numpy"
    fallbacks = [w for w in caught if issubclass(w.category, K.KernelFallbackWarning)]
    assert len(fallbacks) == 1, [str(w.message) for w in caught]
    assert "\n" not in str(fallbacks[0].message)
    return fallbacks


def test_missing_numba_falls_back_with_one_warning(monkeypatch, fresh_loader, synthetic):
    monkeypatch.setitem(sys.modules, "numba", None)  # import numba raises ImportError
    (w,) = _one_fallback_warning(synthetic["crowded-ellipse-road"])
    assert "ImportError" in str(w.message) or "ModuleNotFoundError" in str(w.message)


def test_broken_numba_falls_back_with_one_warning(monkeypatch, fresh_loader, synthetic):
    broken = types.ModuleType("numba")
    broken.__version__ = "0.0"

    def njit(**_: object):
        def deco(fn):
            def call(*a, **k):
                raise RuntimeError("LLVM ERROR: Cannot select\nsecond line")
            return call
        return deco

    broken.njit = njit  # type: ignore[attr-defined]
    broken.config = types.SimpleNamespace(CACHE_DIR="")  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "numba", broken)
    (w,) = _one_fallback_warning(synthetic["crowded-ellipse-road"])
    assert "LLVM ERROR" in str(w.message) and "second line" not in str(w.message)
    # the fallback restored the plain functions: nothing of the broken module is left
    assert K._swarm_cost is K._PY_FUNCS["_swarm_cost"]


def test_unwritable_cache_goes_to_the_temporary_directory(monkeypatch, fresh_loader, tmp_path,
                                                          synthetic):
    real = numba
    # load the real kernel once first: numba imports parts of itself lazily on its first
    # compilation or cache load (``from numba import literal_unroll``), which must not meet
    # the fake module below (the test failed when run alone)
    assert K.resolve_kernel("numba") == "numba"
    K._compiled.cache_clear()
    fake = types.ModuleType("numba")
    fake.__version__ = real.__version__
    fake.config = types.SimpleNamespace(CACHE_DIR="")  # type: ignore[attr-defined]
    seen: list[str] = []

    def njit(**opts: object):
        if not fake.config.CACHE_DIR:
            raise RuntimeError("cannot cache function 'f': no locator available for file 'x'")
        seen.append(fake.config.CACHE_DIR)
        # the real numba caches where it always does (the suite has compiled the kernel by
        # now, so this loads it instead of compiling it again, seconds per run of the suite)
        return real.njit(**opts)

    fake.njit = njit  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "numba", fake)
    monkeypatch.setattr(K.tempfile, "gettempdir", lambda: str(tmp_path))
    assert K.resolve_kernel("auto") == "numba"
    assert seen and all(s.startswith(str(tmp_path)) for s in seen)
    prob = synthetic["one-ellipse-road"]
    ref = optimise(prob.cost, prob.lower, prob.upper, np.random.default_rng(6), P)
    assert_same_run(K.optimise_problem(prob, np.random.default_rng(6), P), ref)


def test_no_numba_and_no_sumo_in_a_fresh_process():
    """Importing the kernel imports neither numba nor SUMO; with numba blocked, a plan runs
    on numpy and prints exactly one warning line."""
    code = textwrap.dedent("""
        import sys
        for name in ("libsumo", "traci", "sumolib", "sumo", "numba"):
            sys.modules[name] = None
        import numpy as np
        from afep_sumo.core import ipso_kernel as K
        from afep_sumo.core.frenet import ReferencePath
        from afep_sumo.core.params import PlannerParams
        from afep_sumo.core.planner import LaneChangeProblem
        from afep_sumo.core.scene import Agent, FrenetState, RoadInfo, Scene, VehicleState
        path = ReferencePath.circle(67.0)
        ego = Agent(VehicleState(0.0, 65.5, np.pi, 5.0, 0.0, 0.0, 0.0),
                    FrenetState(0.0, 1.5, 5.0, 0.0), 1, "SV")
        road = RoadInfo(path.length, True, 67.0, (-1.5, 1.5), 3.0, path.length)
        sc = Scene(0.0, ego, None, None, {0: None}, {0: None}, road, 1 / 67.0)
        prob = LaneChangeProblem(sc, 0, path, PlannerParams())
        for _ in range(3):
            r = K.optimise_problem(prob, np.random.default_rng(0), PlannerParams())
        assert r.feasible
        print("ok", K.kernel_info()["kernel"])
    """)
    done = subprocess.run([sys.executable, "-W", "default", "-c", code], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "ok numpy"
    lines = [ln for ln in done.stderr.splitlines() if "KernelFallbackWarning" in ln]
    assert len(lines) == 1, done.stderr
    code2 = ("import sys; import afep_sumo.core.ipso_kernel, afep_sumo.core.planner; "
             "print('numba' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code2], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "False"


def test_kernel_info_and_warm_up():
    assert K.warm_up() == "numba"
    info = K.kernel_info()
    assert info["kernel"] == "numba" and info["numba"] == numba.__version__
    assert info["load_s"] >= 0.0
    assert K.kernel_info("numpy") == {"kernel": "numpy", "numba": None, "cache_dir": None,
                                      "load_s": None}


# ----------------------------------------------------------------------------- the comparison
def test_the_optimiser_comparison_counts_the_compiled_swarm_like_the_recorder(captured):
    """bench-optimizers on the compiled kernel: the fused IPSO run reports the points to the
    target and in total that the instrumented numpy run counts, seed for seed."""
    from afep_sumo.app import bench_optimizers as bo

    name = "case1"
    prob = captured[name]
    cfg = bo.BenchConfig()
    full = K.optimise_problem(prob, np.random.default_rng(0), replace(
        prob.params, early_stop_patience=cfg.stall_patience, early_stop_tol=cfg.stall_tol))
    ref = float(full.history[3])  # a target the swarm reaches after a few iterations
    common = dict(lower=prob.lower, upper=prob.upper, params=prob.params, reference_cost=ref,
                  problem=prob)
    fused = bo.BenchProblem(name, K.compiled_cost(prob, "numba"), kernel="numba", **common)
    plain = bo.BenchProblem(name, prob.cost, kernel="numpy", **common)
    for method in ("ipso", "pso", "ipso_tuned"):
        a = bo.run_method(method, fused, np.random.default_rng(1), cfg)
        b = bo.run_method(method, plain, np.random.default_rng(1), cfg)
        assert (a.success, a.evals_to_target, a.evals_total, a.calls) == (
            b.success, b.evals_to_target, b.evals_total, b.calls)
        assert a.final_cost == pytest.approx(b.final_cost, abs=1e-9)
    for method in ("ga", "differential_evolution"):  # the Recorder on both
        a = bo.run_method(method, fused, np.random.default_rng(2), cfg)
        b = bo.run_method(method, plain, np.random.default_rng(2), cfg)
        assert a.evals_total == b.evals_total and a.calls == b.calls
    # SLSQP's finite-difference gradients magnify the kernels' 1e-14 rounding differences, so
    # its path may differ (2360 vs 1381 evaluations were seen with one numba cache, 1:1 with
    # another): the same optimum to what SLSQP's stop rule resolves (it stops once a step
    # changes J by less than ftol = 1e-6, so two paths can stop tens of ftol apart: 1.7e-5 on
    # Case 1's problem rebuilt on a ring net with half the shape points), and each run's count
    # is its own recorder's
    a = bo.run_method("active_set", fused, np.random.default_rng(2), cfg)
    b = bo.run_method("active_set", plain, np.random.default_rng(2), cfg)
    assert a.final_cost == pytest.approx(b.final_cost, abs=100 * cfg.slsqp_ftol)
    assert a.evals_total >= a.calls > 0 and b.evals_total >= b.calls > 0


def test_the_generated_section_replaces_only_its_own_text(tmp_path):
    from afep_sumo.app import bench_optimizers as bo

    doc = tmp_path / "optimizers.md"
    doc.write_text("# Title\n\nhand-written\n")
    bo.update_docs(doc, f"{bo.DOCS_BEGIN}\nfirst\n{bo.DOCS_END}\n")
    bo.update_docs(doc, f"{bo.DOCS_BEGIN}\nsecond\n{bo.DOCS_END}\n")
    text = doc.read_text()
    assert text.startswith("# Title\n\nhand-written\n") and "first" not in text
    assert text.count(bo.DOCS_BEGIN) == 1 and "second" in text


def test_a_cost_with_nan_is_optimised_as_optimise_does():
    """NaN costs or constraints (a cost evaluated outside its domain) count as +inf in both
    the numpy kernel and ``optimise``: the same run, the optimum where the cost is defined."""
    def cost(X):
        X = np.atleast_2d(X)
        J = (X[:, 0] - 0.3) ** 2 + (X[:, 1] + 0.2) ** 2
        J = np.where(X[:, 0] > 0.6, np.nan, J)  # undefined there
        G = np.stack([X[:, 1] - 0.5, np.where(X[:, 1] < -0.8, np.nan, -1.0)], axis=1)
        return J, G

    prob = types.SimpleNamespace(cost=cost, lower=np.array([-1.0, -1.0]),
                                 upper=np.array([1.0, 1.0]), params=P)
    ref = optimise(cost, prob.lower, prob.upper, np.random.default_rng(5), P)
    got = K.optimise_problem(prob, np.random.default_rng(5), P, kernel="numpy")
    assert_same_run(got, ref, tol=0.0)
    assert np.isfinite(got.cost) and got.x[0] <= 0.6
    np.testing.assert_allclose(got.x, [0.3, -0.2], atol=0.05)


def test_a_signal_during_the_compiled_kernel_surfaces_as_the_interrupt_it_raised(captured):
    # Ctrl-C (KeyboardInterrupt) and the command line's SIGTERM (Terminated, a
    # KeyboardInterrupt) raise from a signal handler; when that runs inside numba's dispatcher,
    # CPython reports SystemError("... returned a result with an exception set") instead, and
    # the run loop read it as a failed run (exit 1; found by the flaky protocol, about 3 in 4
    # alarms here before the fix). Each alarm must come out as the handler's exception.
    # SIGVTALRM (process CPU time), not SIGALRM: pytest-timeout's own alarm stays in place; and
    # each wait is bounded, so an alarm that never comes cannot hang the suite.
    import signal

    class Alarm(KeyboardInterrupt):
        pass

    def handler(signum, frame):
        raise Alarm()

    prob = captured["case1"]
    assert K.resolve_kernel("numba") == "numba"
    cost = K.compiled_cost(prob, "numba")
    X = np.tile(0.5 * (prob.lower + prob.upper), (30, 1))
    K.optimise_problem(prob, np.random.default_rng(0), prob.params, kernel="numba")  # loaded
    old = signal.signal(signal.SIGVTALRM, handler)
    seen = []
    try:
        for k in range(40):
            deadline = time.monotonic() + 5.0
            signal.setitimer(signal.ITIMER_VIRTUAL, 0.0003 + 0.0001 * k)
            try:
                while time.monotonic() < deadline:
                    if k % 2:
                        cost(X)
                    else:
                        K.optimise_problem(prob, np.random.default_rng(k), prob.params,
                                           kernel="numba")
                seen.append("no alarm within 5 s")
            except Alarm:
                seen.append("interrupt")
            except SystemError as exc:
                seen.append(f"SystemError ({exc})")
            finally:
                signal.setitimer(signal.ITIMER_VIRTUAL, 0.0)
    finally:
        signal.signal(signal.SIGVTALRM, old)
    assert seen == ["interrupt"] * 40, [s for s in seen if s != "interrupt"][:3]
