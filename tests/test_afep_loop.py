"""The AFEP controller in the loop with real SUMO (libsumo): the paper's cases and safety."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from afep_sumo.app.cli import main
from afep_sumo.app.runner import load_road_for
from afep_sumo.scenario.config import load_scenario

REPO = Path(__file__).resolve().parents[1]
SCEN = REPO / "scenarios"

pytestmark = pytest.mark.sumo


def _run(tmp: Path, name: str, *args: str, controller: str = "afep") -> Path:
    out = tmp / f"{name}-{controller}"
    assert main(["run", str(SCEN / f"{name}.toml"), "--out", str(out), "--quiet",
                 "--controller", controller, *args]) == 0
    return out


def _summary(run: Path) -> pd.Series:
    return pd.read_csv(run / "summary.csv").iloc[0]


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("afep")
    return {name: _run(tmp, name) for name in ("case1", "case2", "case3")}


@pytest.mark.parametrize("name", ["case1", "case2", "case3"])
def test_cases_change_lanes_safely_within_limits(runs: dict[str, Path], name: str) -> None:
    s = _summary(runs[name])
    assert s.n_lane_changes == 1 and s.final_lane == 1
    assert not math.isnan(s.lane_change_end_s)
    assert s.collisions == 0 and s.collisions_sumo == 0
    assert s.limit_violations == 0
    assert s.max_abs_steer_manoeuvre_deg <= 2.0
    assert s.max_abs_lat_accel_mps2 <= 0.4 * 9.81
    assert s.min_gap_m > 2.0
    assert s.n_plans >= 1 and s.n_fallbacks == 0


def test_case2_changes_lanes_before_case1(runs: dict[str, Path]) -> None:
    assert _summary(runs["case2"]).lane_change_start_s < _summary(runs["case1"]).lane_change_start_s


@pytest.mark.parametrize("name", ["case1", "case2"])
def test_ego_motion_is_smooth(runs: dict[str, Path], name: str) -> None:
    trace = pd.read_csv(runs[name] / "trace.csv")
    ego = trace[trace.role == "ego"]
    dt = float(np.diff(ego.time_s.to_numpy())[0])
    # no step jumps: bounded jerk, steering rate and yaw acceleration (after the first second,
    # where the ego brakes from its start speed behind the PV)
    late = ego[ego.time_s > 1.0]
    assert np.max(np.abs(np.diff(late.accel_mps2))) / dt < 5.0  # jerk [m/s^3]
    assert np.max(np.abs(np.diff(late.speed_mps))) / dt <= 2.0 + 1e-6  # within accel limits
    # a brisk lane change (T near the shortest the 2 deg limit allows) starts its steering at
    # about 3 deg/s; no step jumps beyond that
    assert np.max(np.abs(np.diff(late.steer_manoeuvre_deg))) < 0.5  # [deg per step]
    assert np.max(np.abs(np.diff(late.yaw_rate_radps))) / dt < 0.2  # [rad/s^2]


def test_ego_is_where_the_plan_put_it(runs: dict[str, Path]) -> None:
    trace = pd.read_csv(runs["case1"] / "trace.csv")
    ego = trace[trace.role == "ego"].reset_index(drop=True)
    planned = ego[["planned_x_m", "planned_y_m"]].to_numpy()[:-1]
    actual = ego[["x_m", "y_m"]].to_numpy()[1:]
    error = np.hypot(*(planned - actual).T)
    assert error.max() < 0.05


def test_events_record_trigger_plan_and_lane_change(runs: dict[str, Path]) -> None:
    events = pd.read_csv(runs["case1"] / "events.csv")
    kinds = events.event.tolist()
    for kind in ("trigger", "plan", "manoeuvre_start", "manoeuvre_end", "lane_change_start",
                 "lane_change_end"):
        assert kind in kinds
    plans = events[events.event == "plan"]
    assert (plans.evaluations > 0).all() and plans.status.isin(
        ["converged", "max_iterations", "kept"]).all()
    assert plans.status.iloc[0] != "kept"  # the first plan is optimised
    assert (plans[plans.status == "kept"].iterations == 0).all()  # re-checked, not re-run


def test_rear_hdv_brakes_for_the_merging_ego(tmp_path: Path) -> None:
    run = _run(tmp_path, "merge_rear")
    s = _summary(run)
    assert s.n_lane_changes == 1 and s.collisions == 0 and s.collisions_sumo == 0
    trace = pd.read_csv(run / "trace.csv")
    ego = trace[trace.role == "ego"].set_index("time_s")
    rv = trace[trace.vehicle == "RV"].set_index("time_s")
    in_lane = ego.index[ego.lane == 1]
    after = rv.loc[rv.index >= in_lane.min()]
    assert after.accel_mps2.min() < -1.0  # it brakes ...
    assert after.speed_mps.min() < 0.8 * 8.0  # ... well below its desired 8 m/s
    assert (rv.loc[rv.index < in_lane.min() - 5.0].speed_mps > 7.9).all()  # not before


def test_phi_gates_the_trigger_when_the_gap_never_opens(tmp_path: Path) -> None:
    """A platoon closes the target lane: Phi > 1 all the time, so eq. 24 never fires."""
    run = _run(tmp_path, "blocked")
    s = _summary(run)
    assert s.n_plans == 0 and s.n_lane_changes == 0 and s.final_lane == 2
    assert s.collisions == 0 and s.collisions_sumo == 0 and s.min_gap_m > 1.0
    trace = pd.read_csv(run / "trace.csv")
    ego = trace[trace.role == "ego"]
    assert (ego.u_b > 2.0).any()  # the PV presses ...
    assert not (ego.cond_c.fillna(0) == 1).any()  # ... but the target lane is never "safe"


def test_fallback_keeps_the_ego_safe_when_the_gap_never_opens(tmp_path: Path) -> None:
    # without Phi's gap acceptance (phi_gain 0) the trigger fires; the planner's own safety
    # gaps then refuse every candidate
    run = _run(tmp_path, "blocked", "--set", "planner.phi_gain=0")
    s = _summary(run)
    assert s.n_plans > 5 and s.n_fallbacks == s.n_plans
    assert s.n_lane_changes == 0 and s.final_lane == 2
    assert s.collisions == 0 and s.collisions_sumo == 0 and s.min_gap_m > 1.0
    events = pd.read_csv(run / "events.csv")
    assert events[events.event == "fallback"].reason.str.contains("gap").all()


@pytest.mark.slow
def test_traffic_runs_without_collision(tmp_path: Path) -> None:
    s = _summary(_run(tmp_path, "traffic"))
    assert s.collisions == 0 and s.collisions_sumo == 0
    assert s.min_gap_m > 0.0


def test_sumo_baseline_reports_the_same_metrics(tmp_path: Path) -> None:
    run = _run(tmp_path, "case1", controller="sumo")
    s = _summary(run)
    assert s.controller == "sumo" and s.n_plans == 0 and s.n_fallbacks == 0
    trace = pd.read_csv(run / "trace.csv")
    ego = trace[trace.role == "ego"].reset_index(drop=True)
    # the summary says what the trace shows, computed again here from trace.csv
    assert s.sim_time_s == pytest.approx(ego.time_s.iloc[-1] - ego.time_s.iloc[0])
    assert s.real_time_factor == pytest.approx(s.sim_time_s / s.wall_time_s, rel=1e-5)
    assert s.mean_speed_mps == pytest.approx(ego.speed_mps.mean(), rel=1e-5)
    assert s.max_abs_lat_accel_mps2 == pytest.approx(ego.lat_accel_mps2.abs().max(), rel=1e-5)
    assert s.max_abs_steer_manoeuvre_deg == pytest.approx(
        ego.steer_manoeuvre_deg.abs().max(), rel=1e-5)
    # SUMO's own ego passes the slow PV: one lane change, into lane 1, no contact
    switches = int((ego.lane.diff().fillna(0) != 0).sum())
    assert s.n_lane_changes == switches == 1
    assert s.final_lane == ego.lane.iloc[-1] == 1
    assert s.collisions == 0 and s.collisions_sumo == 0
    # the smallest gap is no larger than the bumper gap to the PV while both share lane 2
    pv = trace[trace.vehicle == "PV"].reset_index(drop=True)
    same = (ego.lane == 2) & (pv.lane == 2)
    length = 5.0
    info = load_road_for(load_scenario(SCEN / "case1.toml")).info
    ring, r_ref = info.length, info.r1
    ds = (pv.s_m - ego.s_m + 0.5 * ring) % ring - 0.5 * ring
    gap_pv = (ds * (1.0 - 0.5 * (ego.d_m + pv.d_m) / r_ref) - length)[same]
    assert 0.0 < s.min_gap_m <= gap_pv.min() + 0.05


def test_the_arc_length_lateral_profile_drives_case1_within_the_limits(
        runs: dict[str, Path], tmp_path: Path) -> None:
    """``planner.lateral_profile = "arc"`` (experimental) in the closed loop on real SUMO: Case 1
    changes lanes within eq. 18, the ego where its plan put it; its change is no longer than
    the time form's (the same limits, the bend where the road is)."""
    out = _run(tmp_path, "case1", "--set", "planner.lateral_profile=arc", "--outputs", "trace")
    s = _summary(out)
    assert s.n_lane_changes == 1 and s.final_lane == 1
    assert s.collisions == 0 and s.collisions_sumo == 0 and s.limit_violations == 0
    assert s.max_abs_steer_manoeuvre_deg <= 2.0
    base = _summary(runs["case1"])
    assert s.lc_duration_planned_s <= base.lc_duration_planned_s
    trace = pd.read_csv(out / "trace.csv")
    ego = trace[(trace.role == "ego") & (trace["mode"] == "lane_change")]
    placed = np.hypot(ego.x_m.to_numpy()[1:] - ego.planned_x_m.to_numpy()[:-1],
                      ego.y_m.to_numpy()[1:] - ego.planned_y_m.to_numpy()[:-1])
    assert len(placed) > 50 and placed.max() < 0.05
