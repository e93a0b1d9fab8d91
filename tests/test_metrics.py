"""The run metrics on hand-placed vehicles: every expected number is worked out in the test.

No SUMO: a :class:`RunRecord` is built from vehicles driven along their lane circles by hand
(the SUMO path of the same code is tested by ``test_collision.py`` and ``test_run.py``).
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from afep_sumo.app.runner import load_road_for
from afep_sumo.control.controller import ControllerLog
from afep_sumo.report.metrics import RunRecord, build_reports, lane_changes, ssm_min_ttc
from afep_sumo.scenario.config import load_scenario

REPO = Path(__file__).resolve().parents[1]
CASE1 = REPO / "scenarios" / "case1.toml"
R_INNER, R_OUTER = 65.5, 68.5  # lane 2 (SUMO index 1) and lane 1 (index 0) centres [m]
DT = 0.1
N_STEPS = 11  # t = 0.0 ... 1.0


def _circle(theta0_deg: float, radius: float, speed: float, times: np.ndarray) -> np.ndarray:
    """x, y, heading of a vehicle driving counter-clockwise along a circle at ``speed``."""
    phi = math.radians(theta0_deg) + speed * times / radius
    return np.stack([radius * np.cos(phi), radius * np.sin(phi), phi + math.pi / 2], axis=-1)


def _record(tmp_path: Path, *, pv_deg: float = 20.0, ego_speed: float = 8.0,
            pv_speed: float = 2.0, log: ControllerLog | None = None,
            wall_time_s: float = 0.5) -> RunRecord:
    scenario = load_scenario(CASE1)
    road = load_road_for(scenario)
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
               t0: float = 0.0) -> RunRecord:
    """vehicles: (id, role, angle at t = 0 [deg], lane radius, ground speed, SUMO lane index,
    ground acceleration reported) in the order SUMO lists them."""
    scenario = load_scenario(CASE1)
    road = load_road_for(scenario)
    times = np.arange(N_STEPS) * DT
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
    from afep_sumo.report.metrics import kinematics

    rec = _record(tmp_path)
    for obj, name in ((rec, "times"), (kinematics(rec), "speed")):
        with pytest.raises(AttributeError):
            setattr(obj, name, None)
