"""Headless runs on real SUMO through libsumo: reports, start positions, determinism."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from afep_sumo.app.cli import main
from afep_sumo.report.files import EVENT_COLUMNS, SUMMARY_COLUMNS
from afep_sumo.report.metrics import TRACE_COLUMNS
from afep_sumo.scenario.config import load_scenario
from afep_sumo.sim.road import load_road

REPO = Path(__file__).resolve().parents[1]
CASE1 = REPO / "scenarios" / "case1.toml"



@pytest.fixture(scope="module")
def case1_sumo(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "case1"
    code = main(["run", str(CASE1), "--controller", "sumo", "--out", str(out), "--quiet",
                 "--set", "simulation.duration_s=3"])
    assert code == 0
    return out


@pytest.mark.sumo
def test_run_writes_every_report(case1_sumo: Path) -> None:
    names = {p.name for p in case1_sumo.iterdir()}
    assert {"trace.csv", "summary.csv", "events.csv", "run.json", "sumo"} <= names
    sumo_files = {p.name for p in (case1_sumo / "sumo").iterdir()}
    assert {"collisions.xml", "ssm.xml"} <= sumo_files
    assert "fcd.xml" not in sumo_files  # the trace has it; --outputs all or fcd = true
    summary = pd.read_csv(case1_sumo / "summary.csv")
    assert list(summary.columns) == list(SUMMARY_COLUMNS)
    assert len(summary) == 1
    row = summary.iloc[0]
    assert row["scenario"] == "case1" and row["controller"] == "sumo"
    assert row["sim_time_s"] == pytest.approx(3.0)
    assert row["collisions"] == 0 and row["collisions_sumo"] == 0
    assert row["real_time_factor"] > 0
    trace = pd.read_csv(case1_sumo / "trace.csv")
    assert list(trace.columns) == list(TRACE_COLUMNS)
    assert len(trace) == 4 * 31  # four vehicles, t = 0.0 ... 3.0
    assert list(pd.read_csv(case1_sumo / "events.csv").columns) == list(EVENT_COLUMNS)
    meta = json.loads((case1_sumo / "run.json").read_text())
    assert meta["seed"] == 0 and len(meta["scenario_hash"]) == 64
    assert meta["versions"]["sumo"].startswith("SUMO 1.28")
    assert meta["sumo_command"] == ["sumo", "-c", "sumo/live.sumocfg"]
    assert '<seed value="0"/>' in (case1_sumo / "sumo" / "live.sumocfg").read_text()


@pytest.mark.sumo
def test_vehicles_start_where_the_scenario_puts_them(case1_sumo: Path) -> None:
    scenario = load_scenario(CASE1)
    road = load_road(scenario.network)
    trace = pd.read_csv(case1_sumo / "trace.csv")
    first = trace[trace.time_s == trace.time_s.min()].set_index("vehicle")
    assert first.time_s.iloc[0] == pytest.approx(0.0)
    for v in scenario.vehicles:
        row = first.loc[v.id]
        radius = road.lane_radii_m[v.lane_index]
        want = radius * np.array([math.cos(math.radians(v.angle_deg)),
                                  math.sin(math.radians(v.angle_deg))])
        # the vehicle's body is a chord of its lane: its centre lies a sagitta inside
        assert math.hypot(row.x_m - want[0], row.y_m - want[1]) < 0.5, v.id
        assert row.lane == v.lane
        assert row.sumo_lane_index == v.lane_index
        assert row.angle_deg == pytest.approx(v.angle_deg, abs=math.degrees(0.5 / radius))
        assert row.speed_mps == pytest.approx(v.speed_mps, rel=0.01)


@pytest.mark.sumo
def test_same_seed_same_trace(case1_sumo: Path, tmp_path: Path,
                              capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "again"
    assert main(["run", str(CASE1), "--controller", "sumo", "--out", str(out),
                 "--set", "simulation.duration_s=3"]) == 0
    assert (out / "trace.csv").read_bytes() == (case1_sumo / "trace.csv").read_bytes()
    assert (out / "events.csv").read_bytes() == (case1_sumo / "events.csv").read_bytes()
    # without --quiet: the summary table on stdout, the values of summary.csv
    lines = capsys.readouterr().out.splitlines()
    summary = pd.read_csv(out / "summary.csv", keep_default_na=False).iloc[0]
    assert lines[0] == f"case1 (seed {summary['seed']})"
    assert lines[-1] == f"reports written to {out}/"
    table = {row.split("|")[1].strip(): row.split("|")[2].strip() for row in lines[2:-2]}
    assert table["controller"] == "sumo" and table["plans"] == "0"
    assert table["collisions (own check)"] == str(summary["collisions"])
    assert table["min gap [m]"] == f"{summary['min_gap_m']:.3f}"
    assert table["plan time median [ms]"] == "-"  # no plans: empty in the CSV


def test_summary_table_formats() -> None:
    from afep_sumo.app.cli import format_summary

    text = format_summary({"controller": "afep", "min_gap_m": 1.23456, "n_plans": 3,
                           "real_time_factor": 123456.7, "min_ttc_s": ""}, "t")
    rows = text.splitlines()
    assert rows[0] == "t" and rows[1] == rows[-1] and set(rows[1]) == {"+", "-"}
    table = {r.split("|")[1].strip(): r.split("|")[2].strip() for r in rows[2:-1]}
    assert table["controller"] == "afep" and table["min gap [m]"] == "1.235"
    assert table["plans"] == "3" and table["real-time factor"] == "1.23e+05"
    assert table["min TTC [s]"] == "-" and table["lane changes"] == "-"  # empty and missing
    assert len({len(r) for r in rows[1:]}) == 1  # one width


def test_failed_run_leaves_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scenario = tmp_path / "s.toml"
    scenario.write_text(CASE1.read_text())
    out = tmp_path / "out"
    # a vehicle placed on a lane the network lacks is refused before SUMO starts
    code = main(["run", str(scenario), "--out", str(out), "--quiet", "--set",
                 "vehicles.PV.lane=5"])
    assert code == 2
    assert "vehicles.PV.lane" in capsys.readouterr().err
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


@pytest.mark.sumo
def test_run_draws_a_random_scenario_from_its_seed(tmp_path: Path) -> None:
    random_traffic = REPO / "scenarios" / "random_traffic.toml"
    listed = len(load_scenario(random_traffic).vehicles)
    traces = []
    for seed, name in ((3, "a"), (3, "b"), (4, "c")):
        out = tmp_path / name
        assert main(["run", str(random_traffic), "--seed", str(seed), "--out", str(out),
                     "--quiet", "--controller", "sumo", "--set", "simulation.duration_s=1"]) == 0
        traces.append((out / "trace.csv").read_bytes())
        drawn = load_scenario(out / "scenario.toml")
        assert len(drawn.vehicles) > listed and not drawn.random
    assert traces[0] == traces[1] and traces[0] != traces[2]


@pytest.mark.sumo
def test_trace_conventions(case1_sumo: Path, tmp_path: Path) -> None:
    """Issue 13 item 4: one heading range, s continuous and starting near 0, ground speeds."""
    out = tmp_path / "afep"
    assert main(["run", str(CASE1), "--out", str(out), "--quiet",
                 "--set", "simulation.duration_s=3"]) == 0
    scenario = load_scenario(CASE1)
    length = 2 * math.pi * 67.0
    for run in (case1_sumo, out):
        trace = pd.read_csv(run / "trace.csv")
        for col in ("heading_rad", "planned_heading_rad"):
            values = trace[col].dropna()
            assert ((values > -math.pi) & (values <= math.pi)).all(), col
        first = trace[trace.time_s == 0].set_index("vehicle")
        assert (first.s_m.abs() < 0.5 * length).all()
        gap = first.s_m["PV"] - first.s_m["SV"]  # 10 deg apart, along the reference path
        assert math.radians(10.0) * 65.5 - 0.1 < gap < math.radians(10.0) * 68.5 + 0.1
        for v in scenario.vehicles:  # ground speed, not SUMO's lane units (2.2 % off)
            assert first.speed_mps[v.id] == pytest.approx(v.speed_mps, rel=2e-3), v.id
        for _, g in trace.groupby("vehicle"):
            assert (np.diff(g.s_m.to_numpy()) > -0.01).all()  # continuous, forward
    ego = pd.read_csv(out / "trace.csv").query("role == 'ego'")
    jump = (ego.planned_heading_rad.to_numpy()[:-1] - ego.heading_rad.to_numpy()[1:])
    assert np.abs(jump).max() < 0.1  # a naive difference never jumps by 2 pi


@pytest.mark.sumo
def test_the_shortest_run_two_steps(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # the reports need 3 samples (the dynamics are central differences): 2 steps run and
    # report, one step is refused as bad input before SUMO starts (it was a traceback)
    out = tmp_path / "two"
    assert main(["run", str(CASE1), "--controller", "sumo", "--out", str(out), "--quiet",
                 "--set", "simulation.duration_s=0.2"]) == 0
    summary = pd.read_csv(out / "summary.csv").iloc[0]
    assert summary["sim_time_s"] == pytest.approx(0.2)
    assert len(pd.read_csv(out / "trace.csv")) == 3 * 4  # 3 samples of the 4 vehicles
    assert main(["run", str(CASE1), "--out", str(tmp_path / "one"), "--quiet",
                 "--set", "simulation.duration_s=0.1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "simulation.duration_s" in err and "at least 2 steps" in err and "\n" not in err
    assert not (tmp_path / "one").exists()
