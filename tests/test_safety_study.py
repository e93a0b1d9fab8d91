"""benchmarks/safety_study.py: aggregation on a synthetic runs.csv, and one small real study."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd
import pytest

from afep_sumo.report.stats import wilson_interval
from tests.benchmark_module import load_benchmark


def _load_study():
    return load_benchmark("safety_study")


study = _load_study()


def _run(scenario: str, seed: int, controller: str, **summary) -> dict:
    row = {"scenario": scenario, "seed": seed, "controller": controller, "status": "ok",
           "error": "", "run_dir": f"runs/{scenario}/{controller}/seed_{seed}",
           "collisions": 0, "collisions_sumo": 0, "n_lane_changes": 1,
           "lane_change_start_s": 10.0, "lane_change_end_s": 15.0, "limit_violations": 0,
           "mean_speed_mps": 5.0, "min_gap_m": 4.0, "min_ttc_s": 2.0}
    row.update(summary)
    return row


def _synthetic(new_columns: bool) -> pd.DataFrame:
    rows = []
    for seed in range(10):
        # family A: AFEP changes lanes in 8 of 10, collides once (seed 3, own check), is
        # slower; SUMO changes in all, exceeds a limit in all
        extra = {}
        if new_columns:
            extra = {"n_emergencies": 1 if seed == 5 else 0,
                     "limit_violations_outside_emergency": 4 if seed == 6 else 0,
                     "lc_duration_planned_s": 6.0 + seed, "lc_duration_shortest_s": 5.0,
                     # at the limit in seeds 2-7 (counted within), over it in 8, 9
                     "max_abs_steer_manoeuvre_deg": 2.0 if seed < 8 else 2.01}
        rows.append(_run("safety_a", seed, "afep", n_lane_changes=0 if seed in (0, 1) else 1,
                         collisions=1 if seed == 3 else 0, mean_speed_mps=4.8,
                         limit_violations=7 if seed in (5, 6) else 0, **extra))
        sumo_extra = ({"n_emergencies": 0, "limit_violations_outside_emergency": 3,
                       "max_abs_steer_manoeuvre_deg": 1.5 if seed == 4 else 12.0,
                       "lc_duration_planned_s": float("nan"),
                       "lc_duration_shortest_s": float("nan")} if new_columns else {})
        rows.append(_run("safety_a", seed, "sumo", limit_violations=3, mean_speed_mps=5.0,
                         lane_change_end_s=14.0, **sumo_extra))
        # family B: SUMO collides once (SUMO's check only); one AFEP run failed
        rows.append(_run("safety_b", seed, "afep", **({"n_emergencies": 0} if new_columns
                                                      else {})))
        rows.append(_run("safety_b", seed, "sumo", collisions_sumo=1 if seed == 2 else 0))
    for seed in range(4):
        rows.append(_run("random_traffic", seed, "afep"))
        rows.append(_run("random_traffic", seed, "sumo"))
    frame = pd.DataFrame(rows)
    bad = (frame["scenario"] == "safety_b") & (frame["controller"] == "afep") & (
        frame["seed"] == 9)
    frame.loc[bad, "status"] = "failed"
    frame.loc[bad, "error"] = "SimulationError: SUMO did not insert PV"
    return frame


def _is(value: object, expected: bool | None) -> bool:
    """A goal mark: None (n/a) or a boolean (numpy's or Python's)."""
    if expected is None or value is None:
        return value is expected
    return bool(value) is expected


def _row(agg: pd.DataFrame, scenario: str, controller: str) -> pd.Series:
    hit = agg[(agg["scenario"] == scenario) & (agg["controller"] == controller)]
    assert len(hit) == 1
    return hit.iloc[0]


@pytest.mark.parametrize("new_columns", [True, False], ids=["new-columns", "old-columns"])
def test_aggregate_rates_intervals_and_ratios(new_columns: bool) -> None:
    agg = study.aggregate(_synthetic(new_columns))
    assert list(agg.columns) == list(study.AGGREGATE_COLUMNS)
    a = _row(agg, "safety_a", "afep")
    assert (a["runs"], a["ok"], a["failed"], a["collision_runs"]) == (10, 10, 0, 1)
    lo, hi = wilson_interval(1, 10)
    assert a["collision_ci95_lo"] == pytest.approx(lo) and a["collision_ci95_hi"] == \
        pytest.approx(hi)
    # completion: a lane change and no collision (seeds 0, 1 none; seed 3 collided)
    assert a["lane_change_completion_rate"] == pytest.approx(0.7)
    assert a["limit_exceeded_share"] == pytest.approx(0.2)
    assert a["lc_duration_executed_median_s"] == pytest.approx(5.0)
    s = _row(agg, "safety_a", "sumo")
    assert s["lane_change_completion_rate"] == 1.0 and s["limit_exceeded_share"] == 1.0
    b = _row(agg, "safety_b", "afep")
    assert (b["runs"], b["ok"], b["failed"]) == (10, 9, 1)
    assert _row(agg, "safety_b", "sumo")["collision_runs"] == 1
    pooled = _row(agg, study.POOLED, "afep")
    assert (pooled["runs"], pooled["ok"], pooled["collision_runs"]) == (20, 19, 1)
    assert _row(agg, "random_traffic", "afep")["ok"] == 4  # not pooled with the families
    if new_columns:
        assert a["limit_exceeded_outside_emergency_share"] == pytest.approx(0.1)
        assert a["emergency_run_share"] == pytest.approx(0.1)
        # planned / shortest = (6 + seed) / 5 for seeds 0..9: median (10.5 / 5)
        assert a["lc_duration_ratio_median"] == pytest.approx(10.5 / 5.0)
        assert a["lc_duration_planned_median_s"] == pytest.approx(10.5)
        # completed (2, 4-9: seed 3 collided) and within 2 deg (not 8, 9): 2, 4, 5, 6, 7
        assert a["lane_change_within_steer_limit_rate"] == pytest.approx(0.5)
        assert s["lane_change_within_steer_limit_rate"] == pytest.approx(0.1)
        assert math.isnan(s["lc_duration_ratio_median"])
        # the figure is over the runs that have the column; n/a where none has it
        assert b["emergency_run_share"] == 0.0
        assert math.isnan(_row(agg, "safety_b", "sumo")["emergency_run_share"])
    else:
        for col in ("limit_exceeded_outside_emergency_share", "emergency_run_share",
                    "lane_change_within_steer_limit_rate",
                    "lc_duration_ratio_median", "lc_duration_planned_median_s"):
            assert math.isnan(a[col])

    goal = study.goals(agg).set_index("scenario")
    g = goal.loc["safety_a"]
    assert g["completion_ratio"] == pytest.approx(0.7) and _is(g["completion_ok"], False)
    assert g["speed_ratio"] == pytest.approx(0.96) and _is(g["speed_ok"], False)
    assert g["collision_runs"] == 1 and _is(g["collision_ok"], False)
    if new_columns:
        assert g["limit_share"] == pytest.approx(0.1) and _is(g["limit_ok"], False)
        assert g["duration_ratio"] == pytest.approx(2.1) and _is(g["duration_ok"], False)
    else:
        assert _is(g["limit_ok"], None) and _is(g["duration_ok"], None)
    gb = goal.loc["safety_b"]
    assert gb["completion_ratio"] == pytest.approx(1.0 / 0.9) and _is(gb["completion_ok"], True)
    assert _is(gb["speed_ok"], True) and _is(gb["collision_ok"], True)
    assert gb["collision_upper"] == pytest.approx(wilson_interval(0, 9)[1])


def test_completion_goal_only_where_sumo_changes_lanes() -> None:
    runs = pd.DataFrame([_run("safety_a", s, c, n_lane_changes=int(s < 2))
                         for s in range(10) for c in ("afep", "sumo")])
    goal = study.goals(study.aggregate(runs)).set_index("scenario")
    assert goal.loc["safety_a", "completion_ratio"] == pytest.approx(1.0)
    assert _is(goal.loc["safety_a", "completion_ok"], None)  # SUMO: 20 % < 50 %


def test_collision_list_reads_the_events(tmp_path: Path) -> None:
    runs = _synthetic(True)
    run_dir = tmp_path / "runs" / "safety_a" / "afep" / "seed_3"
    run_dir.mkdir(parents=True)
    (run_dir / "events.csv").write_text(
        "time_s,vehicle,event,other,target_lane,cost,iterations,evaluations,status,reason\n"
        "12.5,SV,plan,,1,3.2,50,1500,converged,\n"
        "20.3,SV,collision_own,rhdv007,,,,,,\n"
        "20.3,SV,collision_sumo,rhdv007,,,,,,\n")
    crashes = study.collision_list(runs, tmp_path)
    assert list(crashes.columns) == list(study.COLLISION_COLUMNS)
    own = crashes[crashes["check"] == "own"].iloc[0]
    assert (own["scenario"], own["seed"], own["controller"], own["time_s"], own["other"]) == (
        "safety_a", 3, "afep", 20.3, "rhdv007")
    assert len(crashes) == 3  # two events of safety_a seed 3, and safety_b's SUMO run
    missing = crashes[crashes["scenario"] == "safety_b"].iloc[0]
    assert missing["check"] == "" and math.isnan(missing["time_s"])  # no events.csv there


def test_markdown_block_and_its_replacement() -> None:
    runs = _synthetic(False)
    agg = study.aggregate(runs)
    block = study.markdown_block(agg, study.goals(agg), study.collision_list(runs, None), runs,
                                 label="Trial", command="benchmarks/safety_study.py x")
    assert block.startswith("*Trial*")
    assert "10 per family (2 families, 20 family seeds), 4 of `random_traffic`" in block
    assert "| `safety_a` | afep | 10 | 1 (" in block and "n/a" in block
    assert "SUMO did not insert PV" in block and "**all families**" in block
    doc = f"# T\n\nbefore\n{study.BEGIN}\nold\n{study.END}\nafter\n"
    once = study.replace_block(doc, block)
    assert once.startswith("# T\n\nbefore\n") and once.endswith(f"{study.END}\nafter\n")
    assert "old" not in once and study.replace_block(once, block) == once
    with pytest.raises(ValueError, match="one"):
        study.replace_block("no markers", block)


@pytest.mark.sumo
def test_small_study_end_to_end(tmp_path: Path) -> None:
    """Two seeds of one family and one of random traffic, both controllers, real SUMO; 10 s
    simulated instead of the scenarios' 60 (the study's plumbing is under test, not the runs)."""
    docs = tmp_path / "safety.md"
    docs.write_text(f"# S\n{study.BEGIN}\n{study.END}\n")
    out = tmp_path / "out"
    code = study.main(["--seeds-per-family", "2", "--random-traffic-seeds", "1", "--jobs", "1",
                       "--families", "safety_sparse", "--out", str(out), "--label", "test",
                       "--set", "simulation.duration_s=10",
                       "--aggregate-csv", str(tmp_path / "agg.csv"),
                       "--collisions-csv", str(tmp_path / "coll.csv"), "--docs", str(docs)])
    assert code == 0
    # the override reached every run of both batches
    for summary in out.glob("*/runs/*/*/seed_*/summary.csv"):
        assert pd.read_csv(summary)["sim_time_s"].tolist() == [10.0], summary
    assert len(list(out.glob("*/runs/*/*/seed_*/summary.csv"))) == 6
    agg = pd.read_csv(tmp_path / "agg.csv")
    assert set(zip(agg["scenario"], agg["controller"], strict=True)) == {
        (s, c) for s in ("safety_sparse", "random_traffic") for c in ("afep", "sumo")}
    assert (agg["ok"] == agg["runs"]).all()
    assert agg.loc[agg["scenario"] == "safety_sparse", "runs"].tolist() == [2, 2]
    text = docs.read_text()
    assert "*test*" in text and "| `safety_sparse` | afep | 2 |" in text
    assert (tmp_path / "coll.csv").is_file()


def test_bad_options_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert study.main(["--families", "safety_nope", "--no-run"]) == 2
    assert "no scenarios/safety_nope.toml" in capsys.readouterr().err
    assert study.main(["--jobs", "0", "--no-run"]) == 2


def test_runs_with_the_body_over_the_road_edge() -> None:
    """A run counts as off the road when its body went over the edge by more than the
    planner's tolerance (5 cm); the farthest excursion is kept; runs without the column give
    n/a."""
    rows = [_run("safety_a", seed, "afep", max_road_excursion_m=value)
            for seed, value in enumerate([0.0, 0.05, 0.051, 0.4])]
    rows += [_run("safety_a", seed, "sumo") for seed in range(4)]
    agg = study.aggregate(pd.DataFrame(rows))
    afep = _row(agg, "safety_a", "afep")
    assert afep["off_road_run_share"] == pytest.approx(0.5)
    assert afep["max_road_excursion_m"] == pytest.approx(0.4)
    sumo = _row(agg, "safety_a", "sumo")
    assert math.isnan(sumo["off_road_run_share"]) and math.isnan(sumo["max_road_excursion_m"])
