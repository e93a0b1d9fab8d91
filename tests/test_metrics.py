"""The run metrics on hand-placed vehicles: every expected number is worked out in the test.

No SUMO: a :class:`RunRecord` is built from vehicles driven along their lane circles by hand
(the SUMO path of the same code is tested by ``test_collision.py`` and ``test_run.py``).
"""

from __future__ import annotations

import functools
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from afep_sumo.app.runner import load_road_for
from afep_sumo.control.controller import ControllerLog
from afep_sumo.report.metrics import RunRecord, build_reports, lane_changes, ssm_min_ttc
from afep_sumo.scenario.config import load_scenario
from afep_sumo.scenario.model import Scenario
from afep_sumo.sim.road import RingRoad

REPO = Path(__file__).resolve().parents[1]
CASE1 = REPO / "scenarios" / "case1.toml"
R_INNER, R_OUTER = 65.5, 68.5  # lane 2 (SUMO index 1) and lane 1 (index 0) centres [m]
DT = 0.1
N_STEPS = 11  # t = 0.0 ... 1.0


@functools.cache
def _case1() -> tuple[Scenario, RingRoad]:
    """Case 1's scenario and road, read once (frozen dataclasses that no test changes: records
    are derived with ``replace``; reading the net is most of a record's cost)."""
    scenario = load_scenario(CASE1)
    return scenario, load_road_for(scenario)


def _circle(theta0_deg: float, radius: float, speed: float, times: np.ndarray) -> np.ndarray:
    """x, y, heading of a vehicle driving counter-clockwise along a circle at ``speed``."""
    phi = math.radians(theta0_deg) + speed * times / radius
    return np.stack([radius * np.cos(phi), radius * np.sin(phi), phi + math.pi / 2], axis=-1)


def _record(tmp_path: Path, *, pv_deg: float = 20.0, ego_speed: float = 8.0,
            pv_speed: float = 2.0, log: ControllerLog | None = None,
            wall_time_s: float = 0.5) -> RunRecord:
    scenario, road = _case1()
    times = np.arange(N_STEPS) * DT
    # (angle at t = 0, lane radius, ground speed, SUMO lane index); SUMO reports the HDVs'
    # speeds in centreline units (x 67 / lane radius on this ring), the moved ego's as set
    vehicles = [(0.0, R_INNER, ego_speed, 1), (pv_deg, R_INNER, pv_speed, 1),
                (-90.0, R_OUTER, 1.0, 0), (-120.0, R_OUTER, 1.0, 0)]
    snaps = np.zeros((N_STEPS, 4, 6))
    for i, (deg, radius, speed, lane) in enumerate(vehicles):
        snaps[:, i, :3] = _circle(deg, radius, speed, times)
        snaps[:, i, 3] = speed if i == 0 else speed * 67.0 / radius
        snaps[:, i, 5] = lane
    snaps[0, 0, 3] *= 67.0 / R_INNER  # the inserted state is SUMO's (centreline units)
    return RunRecord(
        scenario=scenario, controller="afep", road=road.info, path=road.path,
        centreline_offset=road.centreline_offset, ids=("SV", "PV", "IV", "RV"),
        roles=("ego", "PV", "IV", "RV"), times=times, snapshots=snaps, sumo_collisions=[],
        log=log or ControllerLog(), wall_time_s=wall_time_s, sumo_dir=tmp_path / "sumo",
        sumo_command=[], ego_controlled=True)


def test_gap_and_ttc_to_the_vehicle_ahead(tmp_path: Path) -> None:
    # PV 20 deg ahead on the 65.5 m circle, 8 vs 2 m/s: bumper gap 65.5 * 20 deg - 5 m
    # = 17.864 m at t = 0, closing at 6 m/s; smallest at t = 1 s: 11.864 m, TTC 1.977 s.
    # The outer-lane vehicles are 3 m to the side: never counted.
    s = build_reports(_record(tmp_path)).summary
    gap_end = R_INNER * math.radians(20.0) - 5.0 - 6.0 * 1.0
    assert s["min_gap_m"] == pytest.approx(gap_end, abs=5e-3)  # lane centres: 65.49-65.51 m
    assert s["min_ttc_s"] == pytest.approx(gap_end / 6.0, rel=1e-3)
    assert s["collisions"] == 0 and s["collisions_sumo"] == 0


def test_no_ttc_when_the_gap_opens_and_when_alongside(tmp_path: Path) -> None:
    # the ego slower than the PV: the gap grows, no time to collision
    s = build_reports(_record(tmp_path, ego_speed=1.0, pv_speed=2.0)).summary
    assert s["min_ttc_s"] == ""
    assert s["min_gap_m"] == pytest.approx(R_INNER * math.radians(20.0) - 5.0, abs=5e-3)


def test_ego_dynamics_on_its_lane_circle(tmp_path: Path) -> None:
    # constant 8 m/s on the 65.5 m circle: a_y = v^2 / R, yaw rate v / R, no manoeuvre steering
    s = build_reports(_record(tmp_path)).summary
    assert s["mean_speed_mps"] == pytest.approx(8.0, rel=1e-4)
    assert s["max_abs_accel_mps2"] == pytest.approx(0.0, abs=1e-9)
    assert s["max_abs_lat_accel_mps2"] == pytest.approx(64.0 / R_INNER, rel=1e-2)
    assert s["max_abs_yaw_rate_radps"] == pytest.approx(8.0 / R_INNER, rel=1e-3)
    assert s["max_abs_steer_manoeuvre_deg"] < 0.05
    assert s["max_abs_steer_deg"] == pytest.approx(math.degrees(math.atan(2.7 / R_INNER)),
                                                   abs=0.05)
    assert s["limit_violations"] == 0
    assert s["n_lane_changes"] == 0 and s["final_lane"] == 2
    assert s["lane_change_start_s"] == "" and s["lane_change_end_s"] == ""


def test_timings_and_real_time_factor(tmp_path: Path) -> None:
    log = ControllerLog(plan_times_s=[0.002, 0.004, 0.009], step_times_s=[1e-6, 3e-6],
                        observe_times_s=[2e-6, 2e-6])
    s = build_reports(_record(tmp_path, log=log, wall_time_s=0.25)).summary
    assert s["sim_time_s"] == pytest.approx(1.0)
    assert s["real_time_factor"] == pytest.approx(4.0)  # 1 s simulated in 0.25 s
    assert s["n_plans"] == 3
    assert s["plan_time_median_ms"] == pytest.approx(4.0)
    assert s["plan_time_max_ms"] == pytest.approx(9.0)
    assert s["controller_step_median_us"] == pytest.approx(4.0)  # median of 3 and 5 us
    s = build_reports(_record(tmp_path, wall_time_s=0.0)).summary
    assert s["real_time_factor"] == "" and s["plan_time_median_ms"] == ""
    assert s["controller_step_median_us"] == ""


def test_lane_change_start_end_and_the_controllers_mark(tmp_path: Path) -> None:
    times = np.arange(12) * 0.1
    offsets = np.array([-1.5, 1.5])
    # the nearest lane switches at index 6; within 0.1 m of the old centre last at index 2
    # (0.2 m and 0.15 m off before the switch), of the new one first at index 7
    d = np.array([-1.5, -1.5, -1.5, -1.3, -1.35, -0.5, 0.5, 1.45, 1.5, 1.5, 1.5, 1.5])
    lane = np.argmin(np.abs(d[:, None] - offsets), axis=1)
    assert lane_changes(times, lane, d, offsets) == [(pytest.approx(0.2), pytest.approx(0.7),
                                                      0, 1)]
    assert lane_changes(times, np.zeros(12, dtype=int), d, offsets) == []
    # and back again
    back = np.r_[d, d[::-1]]
    t2 = np.arange(24) * 0.1
    lane2 = np.argmin(np.abs(back[:, None] - offsets), axis=1)
    assert lane_changes(t2, lane2, back, offsets) == [
        (pytest.approx(0.2), pytest.approx(0.7), 0, 1), (pytest.approx(1.6), pytest.approx(2.1),
                                                          1, 0)]
    # a controller's manoeuvre_start before the visible start moves the start to it
    rec = _record(tmp_path)
    e = 0
    snaps = rec.snapshots.copy()
    phi = np.arctan2(snaps[:, e, 1], snaps[:, e, 0])
    radius = np.r_[[R_INNER] * 4, np.linspace(R_INNER + 0.5, R_OUTER - 0.5, 3), [R_OUTER] * 4]
    snaps[:, e, 0], snaps[:, e, 1] = radius * np.cos(phi), radius * np.sin(phi)
    log = ControllerLog(events=[{"time_s": 0.1, "vehicle": "SV", "event": "manoeuvre_start"}])
    rep = build_reports(replace(rec, snapshots=snaps, log=log))
    s = rep.summary
    assert s["n_lane_changes"] == 1 and s["final_lane"] == 1
    assert s["lane_change_start_s"] == pytest.approx(0.1)
    assert s["lane_change_end_s"] == pytest.approx(0.7)
    starts = rep.events[rep.events.event == "lane_change_start"]
    assert list(starts.target_lane) == [1] and list(starts.reason) == ["from lane 2"]
    ends = rep.events[rep.events.event == "lane_change_end"]
    assert list(ends.target_lane) == [1] and list(ends.time_s) == [pytest.approx(0.7)]
    # a mark after the visible start is not the start
    late = ControllerLog(events=[{"time_s": 0.5, "vehicle": "SV", "event": "manoeuvre_start"}])
    assert build_reports(replace(rec, snapshots=snaps, log=late)).summary[
        "lane_change_start_s"] == pytest.approx(0.3)
    # ... but one a rounding error after it (the controller's clock against the trace's
    # times[3] = 0.30000000000000004) is: its own time is the start
    t_mark = rec.times[3] + 5e-10
    near = ControllerLog(events=[{"time_s": t_mark, "vehicle": "SV", "event": "manoeuvre_start"}])
    assert build_reports(replace(rec, snapshots=snaps, log=near)).summary[
        "lane_change_start_s"] == t_mark
    # beyond the 1e-9 s allowed for rounding, it is after the start again
    after = ControllerLog(events=[{"time_s": rec.times[3] + 1.5e-9, "vehicle": "SV",
                                   "event": "manoeuvre_start"}])
    assert build_reports(replace(rec, snapshots=snaps, log=after)).summary[
        "lane_change_start_s"] == rec.times[3]


def test_ssm_minimum_ttc(tmp_path: Path) -> None:
    assert ssm_min_ttc(tmp_path) == math.inf  # no file
    (tmp_path / "ssm.xml").write_text(
        '<SSMLog>\n<conflict begin="1"><minTTC time="1.5" value="2.5"/></conflict>\n'
        '<conflict begin="2"><minTTC time="2.0" value="NA"/></conflict>\n'
        '<conflict begin="3"><minTTC time="3.0" value="1.25"/><maxDRAC value="0.5"/>'
        '</conflict>\n</SSMLog>\n')
    assert ssm_min_ttc(tmp_path) == 1.25
    (tmp_path / "ssm.xml").write_text('<SSMLog>\n<conflict><minTTC value="3.5"/></conflict>\n<con')
    assert ssm_min_ttc(tmp_path) == 3.5  # a truncated file: what was read before the break


def _record_of(tmp_path: Path, vehicles: list[tuple[str, str, float, float, float, int, float]],
               t0: float = 0.0, dt: float = DT) -> RunRecord:
    """vehicles: (id, role, angle at t = 0 [deg], lane radius, ground speed, SUMO lane index,
    ground acceleration reported) in the order SUMO lists them; samples ``dt`` apart."""
    scenario, road = _case1()
    times = np.arange(N_STEPS) * dt
    snaps = np.zeros((N_STEPS, len(vehicles), 6))
    for i, (_, role, deg, radius, speed, lane, accel) in enumerate(vehicles):
        snaps[:, i, :3] = _circle(deg, radius, speed, times)
        snaps[:, i, 2] = np.angle(np.exp(1j * snaps[:, i, 2]))  # SUMO's headings wrap
        units = 1.0 if role == "ego" else 67.0 / radius  # SUMO's centreline units
        snaps[:, i, 3] = speed * units
        snaps[:, i, 4] = accel * units
        snaps[:, i, 5] = lane
        if role == "ego":  # the inserted state is SUMO's (centreline units)
            snaps[0, i, 3:5] *= 67.0 / radius
    return RunRecord(
        scenario=scenario, controller="afep", road=road.info, path=road.path,
        centreline_offset=road.centreline_offset, ids=tuple(v[0] for v in vehicles),
        roles=tuple(v[1] for v in vehicles), times=times + t0, snapshots=snaps,
        sumo_collisions=[], log=ControllerLog(), wall_time_s=1.0, sumo_dir=tmp_path / "sumo",
        sumo_command=[], ego_controlled=True)


def test_gap_and_ttc_behind_with_the_ego_not_listed_first(tmp_path: Path) -> None:
    # ego listed second; PV 20 deg ahead at 2 m/s; RV 15 deg behind in the ego's lane at
    # 14 m/s, closing at 6 m/s from behind: bumper gap 65.5 * 15 deg - 5 = 12.147 m at t = 0,
    # 6.147 m at t = 1 s, TTC 1.0245 s (smaller than the PV's 11.864 / 6 = 1.977 s)
    rec = _record_of(tmp_path, [
        ("PV", "PV", 20.0, R_INNER, 2.0, 1, 0.0), ("SV", "ego", 0.0, R_INNER, 8.0, 1, 0.0),
        ("IV", "IV", 3.0, R_OUTER, 8.0, 0, 0.0), ("RV", "RV", -15.0, R_INNER, 14.0, 1, 0.0)])
    s = build_reports(rec).summary
    gap_rv = R_INNER * math.radians(15.0) - 5.0 - 6.0
    assert s["min_gap_m"] == pytest.approx(gap_rv, abs=5e-3)
    assert s["min_ttc_s"] == pytest.approx(gap_rv / 6.0, rel=1e-3)
    assert s["collisions"] == 0  # the IV alongside, one lane over: no contact
    assert s["mean_speed_mps"] == pytest.approx(8.0, rel=1e-4)


def test_trace_kinematics_in_ground_units(tmp_path: Path) -> None:
    # SUMO-driven vehicles report centreline units: the trace gives ground speeds and
    # accelerations; curvature = yaw rate / speed, and the lane's curvature when standing
    rec = _record_of(tmp_path, [
        ("SV", "ego", 0.0, R_INNER, 8.0, 1, 0.0), ("PV", "PV", 20.0, R_INNER, 2.0, 1, 0.5),
        ("IV", "IV", 150.0, R_INNER, 0.0, 1, 0.0), ("RV", "RV", -40.0, R_OUTER, 6.0, 0, -1.0)])
    trace = build_reports(rec).trace
    by = {vid: trace[trace.vehicle == vid] for vid in ("SV", "PV", "IV", "RV")}
    for vid, speed, accel, radius, lane in (("SV", 8.0, None, R_INNER, 2),
                                            ("PV", 2.0, 0.5, R_INNER, 2),
                                            ("IV", 0.0, 0.0, R_INNER, 2),  # standing
                                            ("RV", 6.0, -1.0, R_OUTER, 1)):
        v = by[vid]
        np.testing.assert_allclose(v.speed_mps, speed, rtol=2e-3, atol=1e-9)
        if accel is not None:
            np.testing.assert_allclose(v.accel_mps2, accel, rtol=2e-3, atol=1e-9)
        np.testing.assert_allclose(v.yaw_rate_radps, speed / radius, rtol=1e-3, atol=1e-9)
        np.testing.assert_allclose(v.curvature_1pm, 1.0 / radius, rtol=2e-3)
        assert set(v.lane) == {lane} and set(v.sumo_lane_index) == {lane - 1}
        assert list(v.role)[0] == ("ego" if vid == "SV" else vid)
    np.testing.assert_allclose(by["PV"].angle_deg.to_numpy()[[0, -1]],
                               [20.0, 20.0 + math.degrees(2.0 * 1.0 / R_INNER)], atol=1e-6)
    assert list(trace.vehicle[:4]) == ["SV", "PV", "IV", "RV"]  # one row per vehicle per step
    assert len(trace) == 4 * N_STEPS


def test_limit_violations_lateral_acceleration_alone(tmp_path: Path) -> None:
    # 17 m/s on the 65.5 m circle: a_y = 4.41 m/s^2 > 0.4 g = 3.92 at every step, while the yaw
    # rate (0.26 < mu g / v = 0.46 rad/s), side slip (1.3 deg) and manoeuvre steering (0) hold
    rec = _record_of(tmp_path, [("SV", "ego", 0.0, R_INNER, 17.0, 1, 0.0),
                                ("PV", "PV", 90.0, R_INNER, 2.0, 1, 0.0)])
    s = build_reports(rec).summary
    assert s["max_abs_lat_accel_mps2"] == pytest.approx(17.0**2 / R_INNER, rel=1e-2)
    assert s["limit_violations"] == N_STEPS


def test_limit_violations_steering_alone(tmp_path: Path) -> None:
    # 4 m/s with a small lateral wiggle (d = 0.08 sin 2t): manoeuvre steering of about 3 deg
    # exceeds the 2 deg limit at some steps; a_y, yaw rate and slip stay far below theirs
    rec = _record_of(tmp_path, [("SV", "ego", 0.0, R_INNER, 4.0, 1, 0.0),
                                ("PV", "PV", 90.0, R_INNER, 2.0, 1, 0.0)])
    snaps = rec.snapshots.copy()
    phi = np.arctan2(snaps[:, 0, 1], snaps[:, 0, 0])
    radius = R_INNER - 0.08 * np.sin(2.0 * rec.times)
    snaps[:, 0, 0], snaps[:, 0, 1] = radius * np.cos(phi), radius * np.sin(phi)
    rep = build_reports(replace(rec, snapshots=snaps))
    ego = rep.trace[rep.trace.role == "ego"]
    over = int((ego.steer_manoeuvre_deg.abs() > 2.0).sum())
    assert 0 < over < N_STEPS
    assert ego.steer_manoeuvre_deg.abs().max() < 4.0
    assert ego.lat_accel_mps2.abs().max() < 0.5 * 0.4 * 9.81
    assert rep.summary["limit_violations"] == over


def test_seams_wrapped_angles_and_the_ego_rows(tmp_path: Path) -> None:
    # the ego listed third, crossing the seam of s at the ray to Exit 2 (angle 0); the PV's
    # heading crossing +-pi (at 90 deg); the IV's polar angle crossing 180 deg; a record that
    # starts at t = 5 s
    rec = _record_of(tmp_path, [
        ("PV", "PV", 89.8, R_INNER, 4.0, 1, 0.0), ("IV", "IV", 179.8, R_OUTER, 6.0, 0, 0.0),
        ("SV", "ego", -0.3, R_INNER, 8.0, 1, 0.0)], t0=5.0)
    rep = build_reports(rec)
    trace = rep.trace
    for vid, speed, radius in (("PV", 4.0, R_INNER), ("IV", 6.0, R_OUTER), ("SV", 8.0, R_INNER)):
        v = trace[trace.vehicle == vid]
        assert np.all(np.diff(v.s_m) > 0.0), vid  # s unwrapped over time, per vehicle
        assert np.all(np.diff(v.angle_deg) > 0.0), vid  # the polar angle too
        np.testing.assert_allclose(v.yaw_rate_radps, speed / radius, rtol=1e-3)
    ego = trace.role == "ego"
    assert trace.lat_accel_mps2[ego].notna().all() and trace.lat_accel_mps2[~ego].isna().all()
    assert rep.summary["sim_time_s"] == pytest.approx(1.0)
    assert rep.summary["max_abs_yaw_rate_radps"] == pytest.approx(8.0 / R_INNER, rel=1e-3)


def test_an_ego_alone(tmp_path: Path) -> None:
    rec = _record_of(tmp_path, [("SV", "ego", 0.0, R_INNER, 8.0, 1, 0.0)])
    s = build_reports(rec).summary
    assert s["collisions"] == 0 and s["min_gap_m"] == "" and s["min_ttc_s"] == ""


def test_records_are_frozen(tmp_path: Path) -> None:
    from afep_sumo.report import metrics as M

    rec = _record(tmp_path)
    kin = M.kinematics(rec)
    ego = M._ego(rec)
    # the intermediate records of build_reports too: each is computed once and only read
    for obj, name in ((rec, "times"), (kin, "speed"), (ego, "index"),
                      (M._Gaps(0, 1.0, 2.0), "contacts"),
                      (M._ego_dynamics(rec, kin, ego), "violated")):
        with pytest.raises(AttributeError):
            setattr(obj, name, None)


# --- emergencies, the first lane change's plan, SUMO's collisions, own contacts -----------------
def _fast_ego(tmp_path: Path, events: list[dict]) -> RunRecord:
    """17 m/s on the 65.5 m circle: a_y = 4.41 > 0.4 g at every one of the 11 steps."""
    rec = _record_of(tmp_path, [("SV", "ego", 0.0, R_INNER, 17.0, 1, 0.0),
                                ("PV", "PV", 90.0, R_INNER, 2.0, 1, 0.0)])
    return replace(rec, log=ControllerLog(events=events))


def _emergency(t: float, **kw: object) -> dict:
    return {"time_s": t, "vehicle": "SV", "event": "emergency", **kw}


def _emergency_end(t: float) -> dict:
    return {"time_s": t, "vehicle": "SV", "event": "emergency_end"}


@pytest.mark.parametrize(("events", "outside"), [
    # ends at the first emergency_end at or after its start (0.6, not the earlier 0.2 nor the
    # later 0.9), widened by 2 steps: 0.2 ... 0.8 s, 7 of the 11 steps
    ([_emergency_end(0.2), _emergency(0.4, duration_s=3.0), _emergency_end(0.6),
      _emergency_end(0.9)], 4),
    # no end after it (the one at 0.05 is earlier): the return was still under way when the
    # run ended, whatever its nominal duration (0.3 s): 0.1 s to the end, widened from
    # -0.1 s: all 11 steps (its duration alone: 7)
    ([_emergency_end(0.05), _emergency(0.1, duration_s=0.3)], 0),
    ([_emergency(0.5, duration_s="")], 3),  # 0.3 s to the end: 8 steps
    # two emergencies, each ended at its instant: 0.0 ... 0.2 (0.0 + 2 steps) and 0.8 ... 1.0:
    # 3 + 3 steps
    ([_emergency(0.0), _emergency_end(0.0), _emergency(1.0), _emergency_end(1.0)], 5),
    # an end at the very instant of the emergency ("at or after"): that one, not the later
    # 0.9; widened 0.3 ... 0.7 s, 5 steps (to 0.9: 0.3 ... 1.1, 8 steps)
    ([_emergency(0.5, duration_s=3.0), _emergency_end(0.5), _emergency_end(0.9)], 6),
    ([], 11),
])
def test_limit_violations_outside_an_emergency(tmp_path: Path, events: list[dict],
                                               outside: int) -> None:
    s = build_reports(_fast_ego(tmp_path, events)).summary
    assert s["limit_violations"] == N_STEPS
    assert s["n_emergencies"] == sum(ev["event"] == "emergency" for ev in events)
    assert s["limit_violations_outside_emergency"] == outside


def test_the_first_lane_changes_plan(tmp_path: Path) -> None:
    def plan(t: float, duration: object, shortest: object = "") -> dict:
        return {"time_s": t, "vehicle": "SV", "event": "plan", "duration_s": duration,
                "shortest_duration_s": shortest}

    start = {"time_s": 0.5, "vehicle": "SV", "event": "manoeuvre_start"}
    # a start before any plan is no lane change's plan; other events, a re-check (no
    # duration) and a plan without the key leave the last real plan in place; plans after the
    # start do not count
    events = [{**start, "time_s": 0.0}, plan(0.1, 12.5, 11.0),
              {"time_s": 0.15, "vehicle": "SV", "event": "trigger"}, plan(0.2, 13.0, 12.0),
              plan(0.3, ""), {"time_s": 0.35, "vehicle": "SV", "event": "plan"}, start,
              plan(0.6, 20.0, 19.0), {**start, "time_s": 0.7}]
    s = build_reports(_fast_ego(tmp_path, events)).summary
    assert (s["lc_duration_planned_s"], s["lc_duration_shortest_s"]) == (13.0, 12.0)
    s = build_reports(_fast_ego(tmp_path, [plan(0.1, 12.5, 11.0)])).summary
    assert s["lc_duration_planned_s"] == "" and s["lc_duration_shortest_s"] == ""


def test_sumo_collisions_of_the_ego_counted_once_per_contact(tmp_path: Path) -> None:
    from afep_sumo.sim.adapter import Collision

    reports = [
        # one contact SV -> PV reported in three consecutive steps (0.1 s apart): once; the
        # gap is measured from the last report, not the first (0.4 - 0.2 > 1.5 steps)
        Collision(0.2, "SV", "PV", "collision"), Collision(0.3, "SV", "PV", "collision"),
        Collision(0.4, "SV", "PV", "collision"),
        Collision(0.3, "IV", "RV", "collision"),  # not the ego's
        Collision(0.6, "SV", "PV", "frontal"),  # 0.2 s after the last report: a new contact
        Collision(0.6, "RV", "SV", "rear"),  # the ego as victim: another pair
        Collision(0.7, "PV", "SV", "side"),  # the pair reversed is a pair of its own
    ]
    rep = build_reports(replace(_record(tmp_path), sumo_collisions=reports))
    assert rep.summary["collisions_sumo"] == 4
    ev = rep.events[rep.events.event == "collision_sumo"]
    assert list(ev.time_s) == [0.2, 0.6, 0.6, 0.7]
    assert list(ev.other) == ["PV", "PV", "RV", "PV"]
    assert list(ev.reason) == ["collision", "frontal", "rear", "side"]
    assert set(ev.vehicle) == {"SV"}


def test_own_contacts_one_event_per_onset_with_the_other_vehicle(tmp_path: Path) -> None:
    # ego at 8 m/s; PV in its lane ahead at 2 m/s, centres 7.1 m apart along the lane (bumper
    # gap 2.1 m): closing at 6 m/s, in contact from the step at 0.4 s to the end; RV behind at
    # 14 m/s, 9.5 m back: in contact from 0.8 s; IV one lane over, alongside: never
    ahead = math.degrees(7.1 / R_INNER)
    behind = -math.degrees(9.5 / R_INNER)
    rec = _record_of(tmp_path, [
        ("SV", "ego", 0.0, R_INNER, 8.0, 1, 0.0), ("PV", "PV", ahead, R_INNER, 2.0, 1, 0.0),
        ("IV", "IV", 0.0, R_OUTER, 8.0, 0, 0.0), ("RV", "RV", behind, R_INNER, 14.0, 1, 0.0)])
    rep = build_reports(rec)
    assert rep.summary["collisions"] == 2
    ev = rep.events[rep.events.event == "collision_own"]
    assert list(ev.time_s) == [pytest.approx(0.4), pytest.approx(0.8)]
    assert list(ev.other) == ["PV", "RV"] and set(ev.vehicle) == {"SV"}
    assert rep.summary["min_gap_m"] < 0.0  # overlapping bumpers


def test_ttc_uses_the_speed_along_the_road(tmp_path: Path) -> None:
    # the PV's heading 0.6 rad off its lane (it still moves along it): its speed along the road
    # is 2 cos 0.6 = 1.651 m/s, closing 6.349 m/s; at t = 1 s gap 11.864 m, TTC 1.869 s
    rec = _record(tmp_path)
    snaps = rec.snapshots.copy()
    snaps[:, 1, 2] += 0.6
    s = build_reports(replace(rec, snapshots=snaps)).summary
    gap_end = R_INNER * math.radians(20.0) - 5.0 - 6.0 * 1.0
    assert s["min_ttc_s"] == pytest.approx(gap_end / (8.0 - 2.0 * math.cos(0.6)), rel=1e-3)


def test_two_lane_changes_each_with_its_own_mark(tmp_path: Path) -> None:
    # inner -> outer -> inner: radius per step; the first change starts (last within 0.1 m of
    # the old centre) at 0.1 s and ends at 0.4 s, the second runs 0.5 ... 0.8 s
    rec = _record(tmp_path)
    snaps = rec.snapshots.copy()
    phi = np.arctan2(snaps[:, 0, 1], snaps[:, 0, 0])
    i, o = R_INNER, R_OUTER
    radius = np.array([i, i, i + 1.0, o - 1.0, o, o, o - 1.0, i + 1.0, i, i, i])
    snaps[:, 0, 0], snaps[:, 0, 1] = radius * np.cos(phi), radius * np.sin(phi)

    def marks(*ts: float) -> ControllerLog:
        return ControllerLog(events=[{"time_s": t, "vehicle": "SV", "event": "manoeuvre_start"}
                                     for t in ts])

    # 0.0 marks the first change; 0.35 (during the first) and 0.4 (at its very end) belong to
    # no change: the second starts where it is seen, 0.5 s
    rep = build_reports(replace(rec, snapshots=snaps, log=marks(0.0, 0.35, 0.4)))
    starts = rep.events[rep.events.event == "lane_change_start"]
    ends = rep.events[rep.events.event == "lane_change_end"]
    assert list(starts.time_s) == [pytest.approx(0.0), pytest.approx(0.5)]
    assert list(ends.time_s) == [pytest.approx(0.4), pytest.approx(0.8)]
    assert list(starts.reason) == ["from lane 2", "from lane 1"]
    assert list(starts.target_lane) == [1, 2] and list(ends.target_lane) == [1, 2]
    s = rep.summary
    assert s["n_lane_changes"] == 2 and s["final_lane"] == 2
    assert (s["lane_change_start_s"], s["lane_change_end_s"]) == (pytest.approx(0.0),
                                                                 pytest.approx(0.4))
    # a mark after the first change's end marks the second
    rep = build_reports(replace(rec, snapshots=snaps, log=marks(0.0, 0.45)))
    starts = rep.events[rep.events.event == "lane_change_start"]
    assert list(starts.time_s) == [pytest.approx(0.0), pytest.approx(0.45)]
    # a switch at the very last step: the final lane is the new one
    radius = np.r_[[i] * (N_STEPS - 1), [o]]
    snaps[:, 0, 0], snaps[:, 0, 1] = radius * np.cos(phi), radius * np.sin(phi)
    s = build_reports(replace(rec, snapshots=snaps, log=ControllerLog())).summary
    assert s["final_lane"] == 1 and s["n_lane_changes"] == 1
    assert (s["lane_change_start_s"], s["lane_change_end_s"]) == (pytest.approx(0.9),
                                                                 pytest.approx(1.0))


def test_planned_headings_wrapped_and_missing_steps_empty(tmp_path: Path) -> None:
    # the controller's planned heading written in (-pi, pi] like SUMO's; a step the controller
    # did not log (here the last) leaves the ego's columns empty, as every other vehicle's
    headings = [4.0, None, -3.5, math.pi, -math.pi, 0.25, 7.0, None, 1.0, -1.0]
    log = ControllerLog(steps=[{"planned_heading_rad": h, "mode": "lane"} for h in headings])
    trace = build_reports(replace(_record(tmp_path), log=log)).trace
    ego = trace[trace.role == "ego"]
    want = [4.0 - 2 * math.pi, None, 2 * math.pi - 3.5, math.pi, math.pi, 0.25,
            7.0 - 2 * math.pi, None, 1.0, -1.0, None]
    got = list(ego.planned_heading_rad)
    assert [g is None for g in got] == [w is None for w in want]
    np.testing.assert_allclose([g for g in got if g is not None],
                               [w for w in want if w is not None], atol=1e-12)
    assert list(ego["mode"].iloc[:10]) == ["lane"] * 10 and pd.isna(ego["mode"].iloc[10])
    assert trace[trace.role != "ego"].planned_heading_rad.isna().all()
    assert (trace.heading_rad > -math.pi).all() and (trace.heading_rad <= math.pi).all()


def test_an_ego_left_to_sumo_reports_centreline_units(tmp_path: Path) -> None:
    # --controller sumo: the ego's speed and acceleration are SUMO's (centreline units) at every
    # step, as every HDV's; the trace gives ground units
    rec = _record_of(tmp_path, [("SV", "ego", 0.0, R_INNER, 8.0, 1, 0.0),
                                ("PV", "PV", 90.0, R_INNER, 2.0, 1, 0.0)])
    snaps = rec.snapshots.copy()
    snaps[:, 0, 3] = 8.0 * 67.0 / R_INNER
    snaps[:, 0, 4] = 0.3 * 67.0 / R_INNER
    rep = build_reports(replace(rec, snapshots=snaps, ego_controlled=False, controller="sumo"))
    ego = rep.trace[rep.trace.role == "ego"]
    np.testing.assert_allclose(ego.speed_mps, 8.0, rtol=2e-3)
    np.testing.assert_allclose(ego.accel_mps2, 0.3, rtol=2e-3)
    assert rep.summary["mean_speed_mps"] == pytest.approx(8.0, rel=2e-3)
    assert rep.summary["controller"] == "sumo"


def test_controller_step_time_pairs_the_last_steps(tmp_path: Path) -> None:
    # the observe times start one step late (the runner's first scene): the step times are
    # paired from the end, 1 + 2 and 3 + 2 us (the first 100 us of setup is not paired)
    log = ControllerLog(step_times_s=[100e-6, 1e-6, 3e-6], observe_times_s=[2e-6, 2e-6])
    s = build_reports(_record(tmp_path, log=log)).summary
    assert s["controller_step_median_us"] == pytest.approx(4.0)
    log = ControllerLog(step_times_s=[1e-6, 3e-6], observe_times_s=[])
    assert build_reports(_record(tmp_path, log=log)).summary["controller_step_median_us"] == ""


def test_ssm_minimum_ttc_compressed_and_broken_files(tmp_path: Path) -> None:
    import gzip

    body = b'<SSMLog>\n<conflict><minTTC value="2.75"/></conflict>\n</SSMLog>\n'
    with gzip.open(tmp_path / "ssm.xml.gz", "wb") as fh:
        fh.write(body)
    assert ssm_min_ttc(tmp_path) == 2.75
    (tmp_path / "ssm.xml").write_text('<SSMLog><conflict><minTTC value="4.5"/></conflict>'
                                      '</SSMLog>')
    assert ssm_min_ttc(tmp_path) == 4.5  # the uncompressed file first
    (tmp_path / "ssm.xml").unlink()
    (tmp_path / "ssm.xml.gz").write_bytes(b"not gzip at all")
    assert ssm_min_ttc(tmp_path) == math.inf  # unreadable: no TTC, no exception
    # a run killed while SUMO wrote: what was read before the cut counts
    rows = [f'<conflict><minTTC value="{v}"/></conflict>\n' for v in [2.75] + [9.0] * 20000]
    whole = gzip.compress(("<SSMLog>\n" + "".join(rows) + "</SSMLog>\n").encode())
    (tmp_path / "ssm.xml.gz").write_bytes(whole[: len(whole) // 2])
    assert ssm_min_ttc(tmp_path) == 2.75


def test_a_crawling_ego_steers_along_the_road(tmp_path: Path) -> None:
    # below 1 m/s no steering or slip is derived from the path (rounding noise over v^3): the
    # manoeuvre steering and the slip are 0, the absolute steering the lane's atan(L kappa)
    rec = _record_of(tmp_path, [("SV", "ego", 0.0, R_INNER, 0.5, 1, 0.0),
                                ("PV", "PV", 90.0, R_INNER, 2.0, 1, 0.0)])
    rep = build_reports(rec)
    s = rep.summary
    assert s["max_abs_steer_manoeuvre_deg"] == 0.0 and s["max_abs_slip_deg"] == 0.0
    assert s["max_abs_steer_deg"] == pytest.approx(math.degrees(math.atan(2.7 / R_INNER)),
                                                   rel=3e-3)
    ego = rep.trace[rep.trace.role == "ego"]
    assert (ego.steer_manoeuvre_deg == 0.0).all() and (ego.slip_deg == 0.0).all()
    assert s["limit_violations"] == 0


def test_wrap_angle_into_the_half_open_interval() -> None:
    from afep_sumo.report.metrics import wrap_angle

    a = np.array([-math.pi, math.pi, 3 * math.pi, -3 * math.pi, 0.5, -0.5, 4.0, -4.0, np.nan])
    want = [math.pi, math.pi, math.pi, math.pi, 0.5, -0.5, 4.0 - 2 * math.pi,
            2 * math.pi - 4.0, np.nan]
    np.testing.assert_allclose(wrap_angle(a), want, atol=1e-12)


def test_lane_change_tolerance_edges_and_an_unfinished_change() -> None:
    times = np.arange(6) * 0.1
    offsets = np.array([0.0, 3.0])
    # exactly 0.1 m (the tolerance, exact in binary here) from the old centre counts as on it
    # (the start), and from the new one too (the end)
    d = np.array([0.0, 0.1, 1.0, 2.0, 3.0, 3.0])
    lane = np.argmin(np.abs(d[:, None] - offsets), axis=1)
    assert lane_changes(times, lane, d, offsets) == [(pytest.approx(0.1), pytest.approx(0.4),
                                                      0, 1)]
    back = np.array([3.0, 3.0, 2.0, 1.0, 0.1, 0.0])
    lane = np.argmin(np.abs(back[:, None] - offsets), axis=1)
    assert lane_changes(times, lane, back, offsets) == [(pytest.approx(0.1), pytest.approx(0.4),
                                                         1, 0)]
    # a switch at the very first step, from lane 0 (not the final lane, lane[-1]); and two
    # switches one step apart, each from the lane just before it
    d = np.array([0.0, 3.0, 3.0, 3.0, 3.0, 3.0])
    lane = np.argmin(np.abs(d[:, None] - offsets), axis=1)
    assert lane_changes(times, lane, d, offsets) == [(0.0, pytest.approx(0.1), 0, 1)]
    d = np.array([0.0, 0.0, 3.0, 0.0, 0.0, 0.0])
    lane = np.argmin(np.abs(d[:, None] - offsets), axis=1)
    assert lane_changes(times, lane, d, offsets) == [
        (pytest.approx(0.1), pytest.approx(0.2), 0, 1),
        (pytest.approx(0.2), pytest.approx(0.3), 1, 0)]
    # never on the old centre before the switch: the start is the first step; never on the
    # new one: the end is the last step
    d = np.array([0.5, 1.0, 2.0, 2.5, 2.6, 2.7])
    lane = np.argmin(np.abs(d[:, None] - offsets), axis=1)
    assert lane_changes(times, lane, d, offsets) == [(pytest.approx(0.0), pytest.approx(0.5),
                                                      0, 1)]


def test_steering_from_the_path_from_1_mps_on(tmp_path: Path) -> None:
    # 1.5 m/s with a 2 cm lateral wiggle: its curvature (0.08 / 1.5^2 1/m) is steering the
    # path needs, several degrees of it; only below 1 m/s is it taken as road following
    rec = _record_of(tmp_path, [("SV", "ego", 0.0, R_INNER, 1.5, 1, 0.0),
                                ("PV", "PV", 90.0, R_INNER, 2.0, 1, 0.0)])
    snaps = rec.snapshots.copy()
    phi = np.arctan2(snaps[:, 0, 1], snaps[:, 0, 0])
    radius = R_INNER - 0.02 * np.sin(2.0 * rec.times)
    snaps[:, 0, 0], snaps[:, 0, 1] = radius * np.cos(phi), radius * np.sin(phi)
    s = build_reports(replace(rec, snapshots=snaps)).summary
    assert s["max_abs_steer_manoeuvre_deg"] > 1.0


def test_s_starts_within_half_a_lap_of_the_reference(tmp_path: Path) -> None:
    # the ego 0.3 deg before the ray to Exit 2 at t = 0: s is -0.3 / 360 of the reference's
    # lap, not a lap minus that; the PV 90 deg ahead: a quarter lap
    rec = _record_of(tmp_path, [("SV", "ego", -0.3, R_INNER, 8.0, 1, 0.0),
                                ("PV", "PV", 90.0, R_INNER, 2.0, 1, 0.0)])
    trace = build_reports(rec).trace
    first = trace[trace.time_s == 0.0].set_index("vehicle").s_m
    lap = rec.path.length
    assert first["SV"] == pytest.approx(-0.3 / 360.0 * lap, abs=0.02)
    assert first["PV"] == pytest.approx(lap / 4.0, abs=0.05)



G = 9.81  # PlannerParams.g_mps2


@pytest.mark.parametrize("limit", ["lat_accel", "yaw_rate", "slip", "steer"])
def test_each_eq18_limit_alone_at_and_just_below_the_run(tmp_path: Path, limit: str) -> None:
    # 8 m/s on the 65.5 m circle, every step alike: a_y = v^2 / R = 0.977 m/s^2 (0.1 g, below
    # 0.4 g), yaw rate x v the same (below mu g = 0.8 g), slip 1.2 deg (below 10), steering
    # atan(2.7 / 65.5) = 2.36 deg absolute, about 0 on top of the road's. One limit at a time
    # is set to the run's own largest value: reached, not exceeded, so no step counts; 1 %
    # lower, every one of the 11 steps exceeds it, and only it. The comparison allows 1e-9
    # relative for rounding, no more: 1.5e-9 lower, at least the largest step counts
    rec = _record_of(tmp_path, [("SV", "ego", 0.0, R_INNER, 8.0, 1, 0.0),
                                ("PV", "PV", 90.0, R_INNER, 2.0, 1, 0.0)])
    assert rec.scenario.planner.g_mps2 == G
    s0 = build_reports(rec).summary
    assert s0["limit_violations"] == 0
    assert s0["max_abs_lat_accel_mps2"] == pytest.approx(64.0 / R_INNER, rel=1e-3)
    assert s0["max_abs_steer_deg"] == pytest.approx(math.degrees(math.atan(2.7 / R_INNER)),
                                                    rel=2e-3)
    assert 1.0 < s0["max_abs_slip_deg"] < 1.5
    at = {"lat_accel": {"a_y_max_g": s0["max_abs_lat_accel_mps2"] / G},
          # yaw rate x v = v^2 kappa = a_y on the kinematic model
          "yaw_rate": {"mu": s0["max_abs_lat_accel_mps2"] / G},
          "slip": {"beta_max_deg": s0["max_abs_slip_deg"]},
          "steer": {"steer_reference": "absolute", "delta_max_deg": s0["max_abs_steer_deg"]},
          }[limit]
    for factor, expected in ((1.0, [0]), (0.99, [N_STEPS]),
                             (1.0 - 1.5e-9, range(1, N_STEPS + 1))):
        values = {k: v * factor if isinstance(v, float) else v for k, v in at.items()}
        planner = replace(rec.scenario.planner, **values)
        got = build_reports(replace(rec, scenario=replace(rec.scenario, planner=planner)))
        assert got.summary["limit_violations"] in expected, (limit, factor)


def test_the_yaw_rate_limit_of_a_crawling_ego_takes_0_1_mps(tmp_path: Path) -> None:
    # 0.05 m/s on the 65.5 m circle: yaw rate v / R = 7.63e-4 rad/s; below 0.1 m/s the check
    # |yaw rate| v_x <= mu g takes v_x = 0.1 m/s: 7.63e-5 m/s^2, under mu g = 1e-4 (no step
    # counts; a_y = v^2 / R = 3.8e-5 and the steering and slip, 0 below 1 m/s, hold), over
    # mu g = 5e-5 (every step)
    rec = _record_of(tmp_path, [("SV", "ego", 0.0, R_INNER, 0.05, 1, 0.0),
                                ("PV", "PV", 90.0, R_INNER, 2.0, 1, 0.0)])
    s = build_reports(rec).summary
    assert s["max_abs_yaw_rate_radps"] == pytest.approx(0.05 / R_INNER, rel=1e-3)
    for mu_g, expected in ((1e-4, 0), (5e-5, N_STEPS)):
        planner = replace(rec.scenario.planner, mu=mu_g / G)
        got = build_reports(replace(rec, scenario=replace(rec.scenario, planner=planner)))
        assert got.summary["limit_violations"] == expected, mu_g


def test_steering_from_the_path_at_exactly_1_mps(tmp_path: Path) -> None:
    # the ego straight along the tangent x = 65.5 m at exactly 1 m/s (0.25 m per 0.25 s, exact
    # in binary, so the finite-difference speed is exactly 1.0): from 1 m/s on the steering
    # is the path's, 0 on a straight line, and the manoeuvre steering is minus the road's,
    # atan(2.7 / 65.5) = 2.36 deg (below 1 m/s both would be road following: 2.36 and 0)
    rec = _record_of(tmp_path, [("SV", "ego", 0.0, R_INNER, 1.0, 1, 0.0),
                                ("PV", "PV", 90.0, R_INNER, 2.0, 1, 0.0)], dt=0.25)
    snaps = rec.snapshots.copy()
    snaps[:, 0, 0] = R_INNER
    snaps[:, 0, 1] = 0.25 * np.arange(N_STEPS)
    snaps[:, 0, 2] = math.pi / 2
    s = build_reports(replace(rec, snapshots=snaps)).summary
    assert s["max_abs_steer_deg"] == 0.0
    assert s["max_abs_steer_manoeuvre_deg"] == pytest.approx(
        math.degrees(math.atan(2.7 / R_INNER)), rel=3e-3)


def test_curvature_of_a_vehicle_standing_at_and_below_0_1_mps(tmp_path: Path) -> None:
    # the ego creeping with its heading fixed (yaw rate 0): at 0.1 m/s and below it counts as
    # standing, its curvature the lane's (1 / 65.5 1/m); at 0.15 m/s it moves, and its
    # curvature is yaw rate / speed = 0
    rec = _record_of(tmp_path, [("SV", "ego", 0.0, R_INNER, 0.1, 1, 0.0),
                                ("PV", "PV", 90.0, R_INNER, 2.0, 1, 0.0)])
    snaps = rec.snapshots.copy()
    speed = np.r_[0.0, [0.1] * 5, [0.15] * 5]  # the moved ego's speeds are as reported
    phi = np.r_[0.0, np.cumsum(speed[1:] * DT)] / R_INNER
    snaps[:, 0, 0], snaps[:, 0, 1] = R_INNER * np.cos(phi), R_INNER * np.sin(phi)
    snaps[:, 0, 2] = math.pi / 2
    snaps[:, 0, 3] = speed
    trace = build_reports(replace(rec, snapshots=snaps)).trace
    curvature = trace[trace.role == "ego"].curvature_1pm.to_numpy()
    np.testing.assert_allclose(curvature[:6], 1.0 / R_INNER, rtol=2e-3)
    np.testing.assert_allclose(curvature[6:], 0.0, atol=1e-12)  # rounding of the times


@pytest.mark.parametrize("radius,turn_deg,expected", [
    (R_INNER, 0.0, 0.0),  # on its lane's centre: 1.5 m - 0.9 m from either line, on the road
    (64.4, 0.0, 0.5),  # its side 0.9 m in from 64.4 m: 0.5 m inside the 64 m edge
    (69.6, 0.0, 0.5),  # 0.5 m beyond the 70 m edge
    # turned by 30 deg against the road on its lane's centre: a reach of
    # 0.5 (1.8 cos 30 + 5 sin 30) = 2.029 m from 65.5 m, 0.529 m inside the 64 m edge
    (R_INNER, 30.0, 0.5 * (1.8 * math.cos(math.radians(30.0)) + 5.0 * 0.5) - 1.5),
])
def test_how_far_the_body_went_over_the_road_edge(tmp_path: Path, radius: float,
                                                   turn_deg: float, expected: float) -> None:
    rec = _record(tmp_path)
    snaps = rec.snapshots.copy()
    snaps[:, 0, :3] = _circle(0.0, radius, 8.0, rec.times)
    snaps[:, 0, 2] += math.radians(turn_deg)
    s = build_reports(replace(rec, snapshots=snaps)).summary
    # the road's edges on Case 1's net are 64 and 70 m; the lanes' shapes are SUMO's polylines
    assert s["max_road_excursion_m"] == pytest.approx(expected, abs=2e-3)


def test_a_one_step_position_jump_of_a_sumo_driven_vehicle_is_dropped(tmp_path: Path) -> None:
    """SUMO can report a vehicle changing lanes a lane width sideways for one step (its own
    ego in random_traffic seed 640: d 2.05 -> 4.86 -> 1.87 m); the metrics take the midpoint
    of the steps around it. A jump that persists (a teleport) and the controlled ego's own
    commanded positions are kept."""
    from afep_sumo.report.metrics import drop_position_spikes, kinematics

    rec = _record(tmp_path)
    snaps = rec.snapshots.copy()
    clean = snaps.copy()
    snaps[5, 1, :2] *= (R_INNER - 2.8) / R_INNER  # the PV 2.8 m inwards at t = 0.5 s only
    snaps[6:, 2, :2] *= (R_OUTER + 3.0) / R_OUTER  # the IV from t = 0.6 s on: a teleport
    snaps[5, 0, :2] *= (R_INNER + 2.0) / R_INNER  # the controlled ego: commanded, kept
    kin = kinematics(replace(rec, snapshots=snaps))
    np.testing.assert_allclose(kin.x[5, 1], 0.5 * (clean[4, 1, 0] + clean[6, 1, 0]), atol=1e-12)
    np.testing.assert_allclose(kin.y[5, 1], 0.5 * (clean[4, 1, 1] + clean[6, 1, 1]), atol=1e-12)
    # the midpoint of a chord lies inside the PV's 65.5 m circle by r (1 - cos(v dt / 2r))
    assert abs(math.hypot(kin.x[5, 1], kin.y[5, 1]) - R_INNER) < 1e-3
    np.testing.assert_array_equal(kin.x[:, 2], snaps[:, 2, 0])  # the teleport
    np.testing.assert_array_equal(kin.x[:, 0], snaps[:, 0, 0])  # the ego
    # on plain arrays, a vehicle at 1 m a step (10 m/s): a jump of 1.5 m sideways for one step
    # is dropped though the steps around it lie 2 m apart; the first two steps and the last
    # have no course to be checked against and are kept
    x = np.array([[0.0], [1.0], [2.0], [3.0], [4.0]])
    y = np.array([[0.0], [0.0], [1.5], [0.0], [0.0]])
    on = np.ones((5, 1), dtype=bool)
    fx, fy = drop_position_spikes(x, y, on)
    assert fy[:, 0].tolist() == [0.0, 0.0, 0.0, 0.0, 0.0] and fx[:, 0].tolist() == x[:, 0].tolist()
    _, fy = drop_position_spikes(x, y, np.zeros((5, 1), dtype=bool))
    assert fy[:, 0].tolist() == y[:, 0].tolist()
    for k in (0, 1, 4):  # no course before, or no step after
        yk = np.zeros((5, 1))
        yk[k] = 1.5
        assert drop_position_spikes(x, yk, on)[1][:, 0].tolist() == yk[:, 0].tolist()
    # a sideways jump that persists at that speed is kept
    y = np.array([[0.0], [0.0], [3.0], [3.0], [3.0]])
    assert drop_position_spikes(x, y, on)[1][:, 0].tolist() == y[:, 0].tolist()
