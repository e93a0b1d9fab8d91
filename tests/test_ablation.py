"""benchmarks/ablation.py: the per-variant figures from the runs' summaries."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from tests.benchmark_module import load_benchmark


def _module():
    return load_benchmark("ablation")


def test_summarise_counts_collisions_completions_and_emergencies(tmp_path: Path) -> None:
    rows = [  # collisions, SUMO's collisions, lane changes, emergencies, mean speed
        (0, 0, 1, 0, 4.0),  # completed
        (1, 0, 1, 1, 3.0),  # collided: not a completion
        (0, 1, 0, 0, 2.0),  # SUMO's check only: a collision run too
        (0, 0, 0, 2, 5.0),  # nothing completed, two emergencies
    ]
    for k, (c, cs, n, e, v) in enumerate(rows):
        d = tmp_path / "runs" / "random_traffic" / "afep" / f"seed_{k}"
        d.mkdir(parents=True)
        pd.DataFrame([{"collisions": c, "collisions_sumo": cs, "n_lane_changes": n,
                       "n_emergencies": e, "mean_speed_mps": v}]).to_csv(d / "summary.csv")
    sumo = tmp_path / "runs" / "random_traffic" / "sumo" / "seed_0"  # not counted
    sumo.mkdir(parents=True)
    pd.DataFrame([{"collisions": 5, "collisions_sumo": 0, "n_lane_changes": 0,
                   "n_emergencies": 0, "mean_speed_mps": 9.0}]).to_csv(sumo / "summary.csv")
    r = _module().summarise(tmp_path)
    assert r == {"runs": 4, "collision runs": 2, "completed": 0.25, "emergency runs": 0.5,
                 "mean speed [m/s]": 3.5}


def test_summarise_reads_the_named_controller(tmp_path: Path) -> None:
    for controller, v in (("afep", 4.0), ("sumo", 6.0)):
        d = tmp_path / "runs" / "random_traffic" / controller / "seed_0"
        d.mkdir(parents=True)
        pd.DataFrame([{"collisions": 0, "collisions_sumo": 0, "n_lane_changes": 1,
                       "n_emergencies": 0, "mean_speed_mps": v}]).to_csv(d / "summary.csv")
    m = _module()
    assert m.summarise(tmp_path)["mean speed [m/s]"] == 4.0
    assert m.summarise(tmp_path, "sumo")["mean speed [m/s]"] == 6.0


def test_summarise_pools_several_scenarios(tmp_path: Path) -> None:
    # --scenario a,b pools the variant's batches: every run of both counts once
    for scenario, speeds in (("a", (2.0, 4.0)), ("b", (6.0,))):
        for k, v in enumerate(speeds):
            d = tmp_path / scenario / "runs" / scenario / "afep" / f"seed_{k}"
            d.mkdir(parents=True)
            pd.DataFrame([{"collisions": 0, "collisions_sumo": 0, "n_lane_changes": k,
                           "n_emergencies": 0, "mean_speed_mps": v}]).to_csv(d / "summary.csv")
    r = _module().summarise([tmp_path / "a", tmp_path / "b"])
    assert r["runs"] == 3 and r["mean speed [m/s]"] == 4.0
    assert r["completed"] == 1 / 3
