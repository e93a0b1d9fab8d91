"""bench-optimizers: the protocol's pieces, every method on a convex problem, the command."""

from __future__ import annotations

import argparse
import math
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from afep_sumo.app import bench_optimizers as bo
from afep_sumo.core.params import PlannerParams

PROBLEMS = Path(__file__).resolve().parent.parent / "benchmarks" / "problems"
C = np.array([0.2, 0.3])
X_STAR = np.array([0.45, 0.55])  # projection of C onto x0 + x1 = 1
J_STAR = 0.125


def convex(X):
    """|x - C|^2 subject to 1 - x0 - x1 <= 0 and x0 - 0.9 <= 0 (inactive)."""
    J = ((X - C) ** 2).sum(axis=1)
    G = np.stack([1.0 - X[:, 0] - X[:, 1], X[:, 0] - 0.9], axis=1)
    return J, G


def convex_problem() -> bo.BenchProblem:
    return bo.BenchProblem("convex", convex, np.zeros(2), np.ones(2), PlannerParams(), J_STAR)


def test_outcome_counts_points_and_times_the_first_feasible_hit():
    """A scripted log: the infeasible low value never counts; the hit is the third call."""
    rec = bo.Recorder(lambda X: (X[:, 0].copy(), X[:, 1:].copy()))
    rec(np.array([[5.0, -1.0], [1.0, 2.0]]))         # feasible 5, infeasible 1 (ignored)
    rec(np.array([[3.0, -1.0], [2.0, -1.0], [0.0, 1.0]]))  # best feasible 2
    rec(np.array([[0.125, 0.0]]))                      # on the boundary: feasible, hits
    rec(np.array([[0.1, -1.0], [9.0, -1.0]]))          # better still, after the hit
    t0 = rec.t_ns[0] - 1000
    rec.t_ns[:] = [t0 + 1_000_000 * (k + 1) for k in range(4)]  # 1 ms per call
    out = bo.outcome(rec, t0, t0 + 5_000_000, target=0.125 * (1 + 1e-3))
    assert out.success
    assert out.evals_to_target == 6.0  # points, not calls: 2 + 3 + 1
    assert out.time_to_target_s == pytest.approx(3e-3)
    assert out.evals_total == 8 and out.calls == 4
    assert out.time_total_s == pytest.approx(5e-3)
    assert out.final_cost == 0.1
    miss = bo.outcome(rec, t0, t0 + 5_000_000, target=0.01)
    assert not miss.success
    assert math.isinf(miss.time_to_target_s) and math.isinf(miss.evals_to_target)
    assert miss.final_cost == 0.1


def test_target_tolerance_is_relative_with_a_floor():
    p = convex_problem()
    assert p.target_cost(1e-3) == pytest.approx(J_STAR * 1.001)
    zero = bo.BenchProblem("z", convex, np.zeros(2), np.ones(2), PlannerParams(), 0.0)
    assert zero.target_cost(1e-3) == pytest.approx(1e-12)


def test_quantiles_count_failures_as_infinite():
    assert bo._quantiles([1.0, 2.0, 3.0, math.inf]) == pytest.approx([1.75, 2.5, math.inf])
    assert bo._quantiles([math.inf] * 3) == [math.inf] * 3


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.floats(0.0, 4.99), st.floats(-5.0, 5.0), st.floats(-5.0, 5.0)),
                min_size=2, max_size=20))
def test_static_penalty_ranks_every_infeasible_point_below_every_feasible_one(rows):
    a = np.array(rows)
    J, G = a[:, 0], a[:, 1:]
    f = bo.static_penalty(J, G, PlannerParams())
    feas = np.all(G <= 0.0, axis=1)
    if feas.any() and (~feas).any():
        assert f[feas].max() < f[~feas].min()
    np.testing.assert_array_equal(f[feas], J[feas])


def interior(X):
    """A smooth convex bowl whose minimum (0.6, 0.7), J = 0.1, is strictly feasible."""
    J = ((X - np.array([0.6, 0.7])) ** 2).sum(axis=1) + 0.1
    return J, convex(X)[1]


@pytest.mark.parametrize("method", bo.METHODS)
def test_every_method_reaches_the_optimum_of_a_convex_problem(method):
    p = bo.BenchProblem("bowl", interior, np.zeros(2), np.ones(2), PlannerParams(), 0.1)
    for seed in range(3):
        out = bo.run_method(method, p, np.random.default_rng(seed))
        assert out.success, (method, seed)
        assert out.final_cost == pytest.approx(0.1, rel=1e-3)
        assert out.evals_to_target <= out.evals_total
        assert 0.0 < out.time_to_target_s <= out.time_total_s


@pytest.mark.parametrize("method", bo.METHODS)
def test_every_method_gets_near_a_constrained_optimum(method):
    """The minimum on the constraint x0 + x1 = 1: within 1 % for every method (within the
    benchmark's 1e-3 the penalty methods need luck: ga succeeds in about half the seeds)."""
    p = convex_problem()
    for seed in range(3):
        out = bo.run_method(method, p, np.random.default_rng(seed))
        assert J_STAR * (1 - 1e-9) <= out.final_cost <= J_STAR * 1.01, (method, seed)


def test_active_set_counts_its_finite_difference_points():
    """One SLSQP start: every point it evaluated went through the recorder, gradients in
    batches of n_dims (the log holds only 1-point and 2-point calls)."""
    p = convex_problem()
    rec = bo.Recorder(p.cost)
    bo._active_set(rec, p, np.random.default_rng(0), bo.BenchConfig(slsqp_starts=1))
    sizes = {J.shape[0] for J in rec.J}
    assert sizes <= {1, 2} and 2 in sizes


def test_reference_optimum_finds_the_known_optimum():
    class P:
        lower, upper, params = np.zeros(2), np.ones(2), PlannerParams()

        @staticmethod
        def cost(X):
            return convex(X)

    ref = bo.reference_optimum(P(), np.random.default_rng(0), grid=41, zoom_rounds=3)
    assert ref["feasible"]
    np.testing.assert_allclose(ref["x"], X_STAR, atol=1e-6)
    assert ref["cost"] == pytest.approx(J_STAR, rel=1e-9)
    assert ref["cost"] >= J_STAR - 1e-12  # never below the true optimum (feasible points only)


def test_summaries_have_one_row_per_method_and_problem():
    p = convex_problem()
    q = bo.BenchProblem("convex2", convex, np.zeros(2), np.ones(2), PlannerParams(), J_STAR)
    rows = bo.run_benchmark([p, q], ["ipso", "pso"], 3, bo.BenchConfig(), warmup=False)
    assert len(rows) == 2 * 2 * 3
    per, pooled = bo.summarise(rows, {"convex": J_STAR, "convex2": J_STAR})
    assert {(r["method"], r["problem"]) for r in per} == {
        (m, n) for m in ("ipso", "pso") for n in ("convex", "convex2")}
    assert all(r["repeats"] == 3 for r in per)
    assert [r["method"] for r in pooled] == ["ipso", "pso"]
    assert pooled[0]["ratio_to_ipso"] == 1.0
    # every method's ratio is its median time to target over IPSO's (not 1 by construction)
    ipso_ms = pooled[0]["time_to_target_median_ms"]
    assert pooled[1]["ratio_to_ipso"] == pytest.approx(
        pooled[1]["time_to_target_median_ms"] / ipso_ms, rel=1e-12)
    assert pooled[1]["time_to_target_median_ms"] != ipso_ms
    # the same seeds give the same points evaluated
    again = bo.run_benchmark([p, q], ["ipso", "pso"], 3, bo.BenchConfig(), warmup=False)
    assert [r.outcome.evals_total for r in rows] == [r.outcome.evals_total for r in again]


def _args(**kw) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    bo.add_arguments(parser)
    ns = parser.parse_args([])
    for k, v in kw.items():
        setattr(ns, k, v)
    return ns


def test_command_with_a_tiny_budget_writes_a_well_formed_csv(tmp_path, capsys):
    probs = tmp_path / "problems"
    probs.mkdir()
    shutil.copy(PROBLEMS / "case3.json", probs / "case3.json")
    out = tmp_path / "bench"
    docs = tmp_path / "optimizers.md"
    docs.write_text(f"# Optimisers\n\nbefore\n{bo.DOCS_BEGIN}\nstale table\n{bo.DOCS_END}\nafter\n")
    assert bo.command(_args(out=out, repeats=4, problems=probs, no_plot=True,
                            update_docs=docs)) == 0
    # the generated section replaces the one between the markers, the rest stays
    text = docs.read_text()
    assert "stale table" not in text and text.startswith("# Optimisers\n\nbefore\n")
    assert text.endswith("after\n") and text.count(bo.DOCS_BEGIN) == 1
    assert (out / "optimizers_section.md").read_text().strip() in text
    frame = pd.read_csv(out / "optimizers.csv")
    need = ["method", "problem", "repeats", "success_rate", "time_to_target_median_ms",
            "time_to_target_p75_ms", "final_cost_median", "evals_median"]
    assert list(frame.columns[:3]) == need[:3] and set(need) <= set(frame.columns)
    assert sorted(frame["method"]) == sorted(bo.METHODS)
    assert (frame["problem"] == "case3").all() and (frame["repeats"] == 4).all()
    assert frame["success_rate"].between(0.0, 1.0).all()
    ok = frame["success_rate"] > 0
    assert (frame.loc[ok, "time_to_target_median_ms"] > 0).all()
    assert (frame["final_cost_median"] >= frame["reference_cost"] - 1e-12).all()
    runs = pd.read_csv(out / "optimizers_runs.csv")
    assert len(runs) == 4 * len(bo.METHODS)
    summary = pd.read_csv(out / "optimizers_summary.csv")
    assert summary.loc[summary["method"] == "ipso", "ratio_to_ipso"].item() == 1.0
    ipso_ms = summary.loc[summary["method"] == "ipso", "time_to_target_median_ms"].item()
    others = summary[(summary["method"] != "ipso") & summary["time_to_target_median_ms"].notna()]
    assert len(others) >= 1
    np.testing.assert_allclose(others["ratio_to_ipso"],
                               others["time_to_target_median_ms"] / ipso_ms, rtol=1e-6)
    assert (out / "optimizers.json").is_file()


def test_command_refuses_bad_input(tmp_path, capsys):
    assert bo.command(_args(methods="ipso,simplex", problems=PROBLEMS)) == 2
    assert bo.command(_args(problems=tmp_path / "missing")) == 2
    assert bo.command(_args(problems=tmp_path)) == 2  # no problems in it
    err = capsys.readouterr().err
    assert all(line.startswith("afep-sumo: ") for line in err.splitlines()), err
    for bad, line in [({"repeats": 0}, "afep-sumo: --repeats must be >= 1, got 0"),
                      ({"tol": 0.0}, "afep-sumo: --tol must be > 0, got 0.0"),
                      ({"tol": float("nan")}, "afep-sumo: --tol must be > 0, got nan")]:
        assert bo.command(_args(problems=PROBLEMS, **bad)) == 2
        assert capsys.readouterr().err.splitlines() == [line]


def test_update_docs_appends_a_section_when_the_markers_are_missing(tmp_path):
    docs = tmp_path / "optimizers.md"
    docs.write_text("# Optimisers\n\n")
    bo.update_docs(docs, f"{bo.DOCS_BEGIN}\ntable\n{bo.DOCS_END}\n")
    assert docs.read_text() == f"# Optimisers\n\n{bo.DOCS_BEGIN}\ntable\n{bo.DOCS_END}\n"
    bo.update_docs(docs, f"{bo.DOCS_BEGIN}\nnew\n{bo.DOCS_END}\n")  # then replaces it
    assert docs.read_text() == f"# Optimisers\n\n{bo.DOCS_BEGIN}\nnew\n{bo.DOCS_END}\n"
    assert [p.name for p in tmp_path.iterdir()] == ["optimizers.md"]


def test_every_tuning_configuration_applies_to_the_benchmark():
    grid = bo.tuning_grid()
    assert {f for f, _, _ in grid} == {"ipso", "pso", "ga", "active_set",
                                       "differential_evolution"}
    for _family, method, changes in grid:
        cfg = bo.replace(bo.BenchConfig(), **changes)  # a misspelt field raises here
        assert method in bo._RUNNERS, method
        for key, value in changes.items():
            assert getattr(cfg, key) == value
    configs = [(f, repr(sorted(c.items()))) for f, _, c in grid]
    assert len(set(configs)) == len(configs)  # no configuration twice


def test_tune_picks_the_cheapest_among_the_most_successful(tmp_path, monkeypatch, capsys):
    """The pick rule of tune(): success within 0.01 of the family's best, then the lowest
    median evaluations (swarms) or time to target (the others)."""
    grid = [("ipso", "ipso_tuned", {"ipso_tuned": (0.9, 0.4, 2.5, 0.5, 0.5, 2.5)}),
            ("ipso", "ipso_tuned", {"ipso_tuned": (0.7, 0.3, 2.5, 0.5, 0.5, 2.5)}),
            ("ipso", "ipso_tuned", {"ipso_tuned": (0.6, 0.4, 2.5, 0.5, 0.5, 2.5)}),
            ("active_set", "active_set", {"slsqp_starts": 1}),
            ("active_set", "active_set", {"slsqp_starts": 2})]
    # (success out of 200, evaluations, time [s]) per configuration
    plan = {0.9: (200, 500, 1e-3), 0.7: (199, 300, 9e-3), 0.6: (196, 100, 1e-4),
            1: (200, 10, 5e-3), 2: (200, 1000, 3e-3)}
    calls: dict[object, int] = {}

    def fake_run(method, problem, rng, cfg):
        key = cfg.ipso_tuned[0] if method == "ipso_tuned" else cfg.slsqp_starts
        n_ok, evals, t = plan[key]
        k = calls[key] = calls.get(key, 0) + 1
        ok = k <= n_ok
        return bo.Outcome(ok, t if ok else math.inf, evals if ok else math.inf, evals, 1, t,
                          1.0)

    monkeypatch.setattr(bo, "tuning_grid", lambda: grid)
    monkeypatch.setattr(bo, "run_method", fake_run)
    rows = bo.tune(["p"], bo.BenchConfig(), seeds=200)
    assert [r["success_rate"] for r in rows] == [1.0, 0.995, 0.98, 1.0, 1.0]
    # ipso: 0.98 is out (more than 0.01 below 1.0), 0.995 in with fewer evaluations than 1.0;
    # active_set: the shorter time wins over fewer evaluations
    assert [r["chosen"] for r in rows] == [False, True, False, False, True]
    assert rows[3]["config"] == "slsqp_starts=1" and rows[1]["runs"] == 200

    # and through the command line: tuning.csv, its path on stdout
    from afep_sumo.app.cli import main

    probs = tmp_path / "problems"
    probs.mkdir()
    shutil.copy(PROBLEMS / "case3.json", probs / "case3.json")
    calls.clear()
    out = tmp_path / "tune"
    assert main(["bench-optimizers", "--tune", "--problems", str(probs), "--out", str(out),
                 "--kernel", "numpy"]) == 0
    frame = pd.read_csv(out / "tuning.csv")
    # 4 seeds per configuration: every ipso one succeeds in all 4, the fewest evaluations win
    assert list(frame["chosen"]) == [False, False, True, False, True]
    assert capsys.readouterr().out.strip().endswith("tuning.csv")
