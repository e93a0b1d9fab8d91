"""Benchmark: the compiled IPSO kernel (numba) against the numpy kernel, in the same run.

Measures, interleaved (every repeat runs the variants in a freshly shuffled order, so a drift
of the shared machine hits them alike) and reported as medians with quartiles:

- one IPSO plan of 30 particles x 50 iterations (no early stop) and one with the planner's
  early stopping, on Case 1 at the lane-change instant (the scene of ``bench_ipso.py``) and on
  every captured problem (``benchmarks/problems``): ``optimise_problem(kernel="numba")``,
  ``optimise_problem(kernel="numpy")`` and ``ipso.optimise(prob.cost, ...)`` (today's path);
- one swarm evaluation (30 candidates): the compiled cost and ``LaneChangeProblem.cost``;
- the kernel's per-plan overhead: packing the problem's arrays, drawing the uniforms;
- in fresh processes: a cold compile (empty ``NUMBA_CACHE_DIR``), a cached load (``import
  numba`` and the load of the compiled kernel, separately), and the start of a process that
  runs ``afep-sumo run scenarios/case1.toml`` with the kernel loaded at start
  (``ipso_kernel.warm_up()``, as a batch worker would) against the same run without it.

Writes ``benchmarks/results/kernel.json`` with the machine and its load (``os.getloadavg``
before and after). Run: ``.venv/bin/python benchmarks/bench_kernel.py [--quick]``.
Goals (issue 11): one 30 x 50 plan <= 0.6 ms and >= 8x faster than numpy.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from afep_sumo.core import ipso_kernel as K
from afep_sumo.core.frenet import ReferencePath
from afep_sumo.core.ipso import optimise
from afep_sumo.core.params import PlannerParams
from afep_sumo.core.planner import LaneChangeProblem

ROOT = Path(__file__).resolve().parent.parent
# Case 1's scene is bench_ipso's (this script runs with benchmarks/ on sys.path)
from bench_ipso import R_REF, case1_scene  # noqa: E402


def _stats(x: list[float] | np.ndarray, unit: float) -> dict[str, float]:
    a = np.asarray(x, dtype=float) * unit
    q1, med, q3 = np.percentile(a, [25, 50, 75])
    return {"median": float(med), "q1": float(q1), "q3": float(q3), "n": int(a.size)}


def _machine() -> dict:
    cpu = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import numba

    return {"platform": platform.platform(), "cpu": cpu, "cpu_count": os.cpu_count(),
            "python": platform.python_version(), "numpy": np.__version__,
            "numba": numba.__version__}


def interleaved(variants: dict, repeats: int, inner: int, seed: int = 0) -> dict[str, list]:
    """Per-call times [s] of each variant: ``repeats`` samples (each the mean of ``inner``
    calls), the variants in a new random order in every repeat."""
    order_rng = np.random.default_rng(seed)
    names = list(variants)
    out: dict[str, list] = {k: [] for k in names}
    for r in range(repeats):
        for k in order_rng.permutation(len(names)):
            name = names[k]
            fn = variants[name]
            t0 = time.perf_counter_ns()
            for i in range(inner):
                fn(r * inner + i)
            out[name].append((time.perf_counter_ns() - t0) / inner * 1e-9)
    return out


def plan_variants(prob: LaneChangeProblem, params: PlannerParams, early: bool) -> dict:
    def numba_(i: int) -> None:
        K.optimise_problem(prob, np.random.default_rng(i), params, early_stop=early,
                           kernel="numba")

    def numpy_(i: int) -> None:
        K.optimise_problem(prob, np.random.default_rng(i), params, early_stop=early,
                           kernel="numpy")

    def today(i: int) -> None:
        optimise(prob.cost, prob.lower, prob.upper, np.random.default_rng(i), params,
                 early_stop=early)

    return {"numba": numba_, "numpy": numpy_, "optimise": today}


def _subprocess_s(code: str, env: dict | None = None) -> dict:
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={**os.environ, **(env or {})}, timeout=600, check=True)
    wall = time.perf_counter() - t0
    out = json.loads(done.stdout.strip().splitlines()[-1])
    out["process_s"] = wall
    return out


_LOAD = """
import json, time
t0 = time.perf_counter()
import numba
t1 = time.perf_counter()
from afep_sumo.core import ipso_kernel as K
assert K.warm_up() == "numba"
t2 = time.perf_counter()
print(json.dumps({"import_numba_s": t1 - t0, "load_kernel_s": t2 - t1}))
"""

_RUN = """
import json, sys, time
t0 = time.perf_counter()
if {warm}:
    from afep_sumo.core import ipso_kernel as K
    K.warm_up()
t1 = time.perf_counter()
from afep_sumo.app.cli import main
rc = main(["run", "scenarios/case1.toml", "--out", {out!r}])
print(json.dumps({{"warm_up_s": t1 - t0, "run_s": time.perf_counter() - t1, "rc": rc}}))
"""


def process_figures(quick: bool) -> dict:
    env = {"PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    res: dict = {}
    cold = []
    for _ in range(1 if quick else 3):
        with tempfile.TemporaryDirectory() as d:
            cold.append(_subprocess_s(_LOAD, {**env, "NUMBA_CACHE_DIR": d}))
            if not res.get("cached_load"):
                res["cached_load"] = [_subprocess_s(_LOAD, {**env, "NUMBA_CACHE_DIR": d})
                                      for _ in range(3 if quick else 7)]
    res["cold_compile"] = cold
    with tempfile.TemporaryDirectory() as d:
        _subprocess_s(_LOAD, {**env, "NUMBA_CACHE_DIR": d})  # fill the cache
        runs: dict[str, list] = {"with_numba": [], "without_numba": []}
        order = np.random.default_rng(1)
        for r in range(2 if quick else 5):
            for k in order.permutation(2):
                key = ("with_numba", "without_numba")[k]
                code = _RUN.format(warm=key == "with_numba", out=f"{d}/run{r}_{key}")
                runs[key].append(_subprocess_s(code, {**env, "NUMBA_CACHE_DIR": d}))
    res["afep_sumo_run_case1"] = runs
    summary = {
        "cold_compile_s": _stats([c["load_kernel_s"] for c in cold], 1.0),
        "import_numba_s": _stats([c["import_numba_s"] for c in res["cached_load"]], 1.0),
        "cached_load_kernel_s": _stats([c["load_kernel_s"] for c in res["cached_load"]], 1.0),
        "import_numba_plus_cached_load_s": _stats(
            [c["import_numba_s"] + c["load_kernel_s"] for c in res["cached_load"]], 1.0),
        "run_process_with_numba_s": _stats([c["process_s"] for c in runs["with_numba"]], 1.0),
        "run_process_without_numba_s": _stats([c["process_s"] for c in runs["without_numba"]],
                                              1.0),
    }
    summary["run_process_start_increase_s"] = (summary["run_process_with_numba_s"]["median"]
                                               - summary["run_process_without_numba_s"]["median"])
    res["summary"] = summary
    return res


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats (a smoke run)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "kernel.json")
    args = ap.parse_args(argv)
    quick = args.quick
    load_before = os.getloadavg()
    t_start = time.perf_counter()
    params = PlannerParams()
    path = ReferencePath.circle(R_REF, n_points=360)
    prob = LaneChangeProblem(case1_scene(), 0, path, params)
    assert K.warm_up() == "numba", "numba is not usable here"
    res: dict = {"machine": _machine(), "load_avg_before": load_before}

    # --- Case 1: one swarm evaluation and one plan (30 x 50 and with early stopping)
    X = np.random.default_rng(0).uniform(prob.lower, prob.upper, (params.n_particles, 3))
    ccost = K.compiled_cost(prob, "numba")
    for _ in range(200):
        ccost(X)
        prob.cost(X)
    ev = interleaved({"numba": lambda i: ccost(X), "numpy": lambda i: prob.cost(X)},
                     60 if quick else 300, 50)
    res["case1_swarm_eval_us"] = {k: _stats(v, 1e6) for k, v in ev.items()}
    pp = K.pack_problem(prob)
    rng = np.random.default_rng(0)
    ov = interleaved({"pack_problem": lambda i: K.pack_problem(prob),
                      "draw_uniforms": lambda i: rng.random(2 * 30 * 3 * 51)},
                     40 if quick else 200, 50)
    res["per_plan_overhead_us"] = {k: _stats(v, 1e6) for k, v in ov.items()}
    del pp
    for early, key in ((False, "case1_plan_30x50_ms"), (True, "case1_plan_early_stop_ms")):
        t = interleaved(plan_variants(prob, params, early), 30 if quick else 150, 4)
        res[key] = {k: _stats(v, 1e3) for k, v in t.items()}
        res[key]["speedup_numba_vs_numpy"] = (res[key]["numpy"]["median"]
                                              / res[key]["numba"]["median"])
        res[key]["speedup_numba_vs_optimise"] = (res[key]["optimise"]["median"]
                                                 / res[key]["numba"]["median"])
    its = [K.optimise_problem(prob, np.random.default_rng(i), params).iterations
           for i in range(50)]
    res["case1_early_stop_iterations_median"] = float(np.median(its))

    # --- every captured problem: the plan 30 x 50, medians per problem and pooled
    from afep_sumo.app.problems import load_problems, reference_path_for

    paths: dict = {}
    per: dict = {}
    pooled: dict[str, list] = {"numba": [], "numpy": [], "optimise": []}
    ratios = []
    for cp in load_problems(ROOT / "benchmarks" / "problems"):
        pth = paths.get(cp.network) or paths.setdefault(cp.network,
                                                        reference_path_for(cp.network))
        pr = cp.build(pth)
        t = interleaved(plan_variants(pr, pr.params, False), 3 if quick else 12, 2)
        per[cp.name] = {k: float(np.median(v) * 1e3) for k, v in t.items()}
        per[cp.name]["n_neighbours"] = pr.n_neighbours
        for k in pooled:
            pooled[k] += t[k]
        ratios.append(np.median(t["numpy"]) / np.median(t["numba"]))
    res["captured_plan_30x50_ms"] = {k: _stats(v, 1e3) for k, v in pooled.items()}
    res["captured_plan_30x50_ms"]["speedup_numba_vs_numpy_median_of_problems"] = float(
        np.median(ratios))
    res["captured_plan_30x50_ms_per_problem"] = per

    # --- fresh processes: compile, cached load, afep-sumo run start
    res["process"] = process_figures(quick)
    res["load_avg_after"] = os.getloadavg()
    res["wall_s"] = time.perf_counter() - t_start
    res["goals"] = {"plan_30x50_ms": 0.6, "speedup_vs_numpy": 8.0,
                    "process_start_increase_s": 1.5}
    res["date"] = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    res["command"] = [sys.executable, *sys.argv]

    def line(label: str, d: dict, unit: str) -> None:
        print(f"{label:34s} numba {d['numba']['median']:8.3f} {unit}  numpy "
              f"{d['numpy']['median']:8.3f} {unit}"
              + (f"  optimise {d['optimise']['median']:8.3f} {unit}" if "optimise" in d else ""))

    line("swarm evaluation (Case 1, 30)", res["case1_swarm_eval_us"], "us")
    line("plan 30 x 50 (Case 1)", res["case1_plan_30x50_ms"], "ms")
    line("plan, early stop (Case 1)", res["case1_plan_early_stop_ms"], "ms")
    line("plan 30 x 50 (captured, pooled)", res["captured_plan_30x50_ms"], "ms")
    s = res["process"]["summary"]
    print(f"speed-up 30 x 50 Case 1: {res['case1_plan_30x50_ms']['speedup_numba_vs_numpy']:.1f}x"
          f" vs numpy kernel, {res['case1_plan_30x50_ms']['speedup_numba_vs_optimise']:.1f}x vs "
          f"optimise; captured (median of problems) "
          f"{res['captured_plan_30x50_ms']['speedup_numba_vs_numpy_median_of_problems']:.1f}x")
    print(f"cold compile {s['cold_compile_s']['median']:.2f} s; import numba "
          f"{s['import_numba_s']['median']:.2f} s + cached load "
          f"{s['cached_load_kernel_s']['median']:.2f} s; afep-sumo run process "
          f"{s['run_process_with_numba_s']['median']:.2f} s with numba vs "
          f"{s['run_process_without_numba_s']['median']:.2f} s without "
          f"(+{s['run_process_start_increase_s']:.2f} s)")
    print(f"load average before {load_before}, after {res['load_avg_after']}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(res, indent=2) + "\n")
    tmp.replace(args.out)
    return res


if __name__ == "__main__":
    main()
