"""Issue 10's fixes on the SUMO path (real SUMO through libsumo): every neighbour SUMO lists is
kept, SUMO's one-step heading spikes do not move bodies, a standing ego has no steering
artefact, an emergency is counted apart from the comfort-limit violations, and a car that
signals for ever is not yielded to for ever."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from afep_sumo.app.cli import main
from afep_sumo.app.runner import load_road_for, run
from afep_sumo.control.observer import Observer
from afep_sumo.scenario.config import load_scenario
from afep_sumo.scenario.randomize import sample_scenario
from afep_sumo.sim.road import load_road
from afep_sumo.sim.sumo import SumoSimulator

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.sumo

ALONGSIDE = """
[scenario]
name = "alongside"
network = "ring"
[simulation]
duration_s = 2.0
[hdv]
lane_change = false
[[vehicles]]
id = "SV"
role = "ego"
lane = 2
angle_deg = 0.0
speed_mps = 3.0
[[vehicles]]
id = "A"
role = "HDV"
lane = 1
angle_deg = 0.5
speed_mps = 3.0
[[vehicles]]
id = "B"
role = "HDV"
lane = 1
angle_deg = 7.0
speed_mps = 3.0
[[vehicles]]
id = "C"
role = "HDV"
lane = 1
angle_deg = -6.0
speed_mps = 3.0
"""


def test_a_vehicle_alongside_is_not_dropped_for_one_ahead(tmp_path: Path) -> None:
    """A overlaps the ego along the road in the other lane, B is ahead of it and C behind:
    SUMO's side queries list only A (it blocks the others); the scene holds all three, the
    ones near the ego being taken from the snapshot too (issue 10, item 1)."""
    path = tmp_path / "alongside.toml"
    path.write_text(ALONGSIDE, encoding="utf-8")
    scenario = load_scenario(path)
    road = load_road_for(scenario)
    sim = SumoSimulator(scenario.sim_setup(), road.geometry, tmp_path / "sumo", 0,
                        ego_controlled=True)
    with sim:
        sim.start()
        assert "A" in sim.neighbours("SV", 100.0).ids()
        observer = Observer(road.path, road.info, road.centreline_offset, 0.1, "SV",
                            ego_controlled=True)
        scene = observer.scene(sim)
    assert {a.vid for a in scene.others} >= {"A", "B", "C"}
    beside = next(a for a in scene.others if a.vid == "A")
    assert abs(beside.frenet.s - scene.ego.frenet.s) < 2.5  # overlapping along the road


def _sampled(name: str, seed: int, **simulation: float):
    scenario = load_scenario(REPO / "scenarios" / f"{name}.toml").with_seed(seed)
    scenario = sample_scenario(scenario, seed, tuple(load_road(scenario.network).lane_radii_m))
    return replace(scenario, simulation=replace(scenario.simulation, **simulation))


def test_sumo_heading_spikes_do_not_move_the_body(tmp_path: Path) -> None:
    """random_traffic seed 0, SUMO driving the ego: SUMO reports a 25 deg heading spike for
    one step at t = 37.7 s during its lane change; the centre taken along it jumped by 1.2 m
    (d 1.38 -> 2.57 -> 1.57 m, a_y -52.7 m/s^2). The body now moves smoothly (item 10)."""
    result = run(_sampled("random_traffic", 0, duration_s=40.0), tmp_path / "run",
                 controller="sumo", progress=False)
    trace = pd.read_csv(result.run_dir / "trace.csv")
    ego = trace[trace.role == "ego"]
    assert ego.lane.nunique() == 2  # SUMO changed lanes in this window
    assert np.max(np.abs(np.diff(ego.d_m.to_numpy()))) < 0.3  # [m per 0.1 s step]
    assert ego.lat_accel_mps2.abs().max() < 10.0


STANDING = """
[scenario]
name = "standing"
network = "ring"
[simulation]
duration_s = 8.0
[hdv]
lane_change = false
keep_initial_speed = true
[[vehicles]]
id = "SV"
role = "ego"
lane = 2
angle_deg = 0.0
speed_mps = 0.0
[[vehicles]]
id = "PV"
role = "PV"
lane = 2
angle_deg = 7.0
speed_mps = 0.0
[planner]
u_b_threshold = 1e9
"""


def test_a_standing_ego_reports_no_steering_artefact(tmp_path: Path) -> None:
    """An ego that never moves (stopped PV ahead) has no path curvature: its manoeuvre
    steering and side slip are 0, not the 92 deg of dividing a wobble by v ~ 0 (item 11)."""
    path = tmp_path / "standing.toml"
    path.write_text(STANDING, encoding="utf-8")
    s = pd.read_csv(run(load_scenario(path), tmp_path / "run", progress=False).run_dir
                    / "summary.csv").iloc[0]
    assert s.mean_speed_mps < 0.5
    assert s.max_abs_steer_manoeuvre_deg < 0.5 and s.max_abs_slip_deg < 0.5
    assert s.limit_violations == 0


def test_an_emergency_is_counted_apart_from_comfort_violations(tmp_path: Path,
                                                              monkeypatch) -> None:
    """Case 1 with every plan after the lane change has begun refused and the re-check
    failing: the change aborts, no return within the limits exists (refused too), so the ego
    returns as an emergency. Its limit excursions are counted in limit_violations, not
    outside the emergency."""
    import afep_sumo.control.afep as afep_module
    from afep_sumo.core.planner import LaneChangeSearch

    scenario = load_scenario(REPO / "scenarios" / "case1.toml")
    refuse_after = []

    def conflicts(plan, scene, params, **kw):
        return ("refused (test)",) if refuse_after and scene.time > refuse_after[0] else ()

    monkeypatch.setattr(afep_module, "plan_conflicts", conflicts)

    def configure(ctl) -> None:
        plan = ctl._plan

        def refusing(scene, target, params=None, warm_start=None, reoptimise=True):
            got, elapsed = plan(scene, target, params, warm_start, reoptimise)
            begins = [e["time_s"] for e in ctl.log.events if e["event"] == "manoeuvre_start"]
            if begins and not refuse_after:
                refuse_after.append(begins[0] + 3.0)
            if refuse_after and scene.time > refuse_after[0]:
                got = LaneChangeSearch(None, got.optimiser, "refused (test)")
            return got, elapsed

        ctl._plan = refusing

    result = run(scenario, tmp_path / "run", configure=configure, progress=False)
    s = pd.read_csv(result.run_dir / "summary.csv").iloc[0]
    events = pd.read_csv(result.run_dir / "events.csv")
    assert s.n_emergencies == 1 and (events.event == "emergency").sum() == 1
    assert (events.event == "abort").sum() == 1
    assert s.limit_violations > 0  # the emergency return is sharper than the comfort limits
    assert s.limit_violations_outside_emergency == 0
    assert s.collisions == 0 and s.collisions_sumo == 0


def test_held_headings_do_not_feed_on_themselves(tmp_path: Path) -> None:
    """safety_vans seed 61: when SUMO starts a van's lane change its angle steps by 8 deg and
    stays. The first spike filter compared with its own held value and went into a 4-step
    cycle (heading +-0.17 rad, the van's centre +-0.6 m sideways every 0.2 s), which the own
    contact check read as 3 collisions with the ego. No path now kinks step after step."""
    scenario = load_scenario(REPO / "scenarios" / "safety_vans.toml").with_seed(61)
    scenario = sample_scenario(scenario, 61, tuple(load_road(scenario.network).lane_radii_m))
    scenario = replace(scenario, simulation=replace(scenario.simulation, duration_s=20.0))
    result = run(scenario, tmp_path / "run", progress=False)
    trace = pd.read_csv(result.run_dir / "trace.csv")
    for _, v in trace.groupby("vehicle"):
        d = v.d_m.to_numpy()
        # SUMO's own lane-change kinematics can kink a path for a step or two; the cycle
        # kinked it at every step for seconds
        assert np.count_nonzero(np.abs(d[2:] - 2 * d[1:-1] + d[:-2]) > 0.3) <= 3
    assert pd.read_csv(result.run_dir / "summary.csv").iloc[0].collisions == 0


def test_the_neighbour_id_set_is_the_one_of_the_ordered_neighbour_lists(tmp_path: Path) -> None:
    """``SumoSimulator.neighbour_ids`` (the observer's fast path: SUMO's getNeighbors modes
    called directly) lists exactly the vehicles of ``neighbours`` (getLeft/RightLeaders and
    Followers, ordered), at every step of dense traffic and at ranges that cut some off."""
    scenario = _sampled("random_traffic", 3, duration_s=8.0)
    road = load_road_for(scenario)
    sim = SumoSimulator(scenario.sim_setup(), road.geometry, tmp_path / "sumo", 0,
                        ego_controlled=False)
    sizes = set()
    with sim:
        sim.start()
        for _ in range(60):
            for distance in (8.0, 30.0, 100.0):
                ids = sim.neighbour_ids("SV", distance)
                assert ids == sim.neighbours("SV", distance).ids(), (sim.time, distance)
                sizes.add(len(ids))
            sim.step()
    assert len(sizes) > 2  # the ranges did cut: the sets were not all alike


def test_a_car_that_signals_and_never_changes_is_passed_after_the_courtesy(
        tmp_path: Path) -> None:
    """``random_traffic`` seed 779: from about 20 s on, an HDV ahead in the inner lane signals
    into the ego's lane and never changes (to SUMO's lane-change model the ego, 4 m behind its
    bumper, leaves it no gap). A courtesy without end held the ego at the HDV's 3.1 m/s for
    the rest of the run; after ``merge_yield_max_s`` the ego passes it. The run without a
    limit is the control: it shows the situation still arises in this seed (with IDM's own
    form of car following, the one it was found with; IDM+ drives this seed elsewhere)."""
    speeds = {}
    for limit in (2.0, 3600.0):
        out = tmp_path / f"limit_{limit:g}"
        assert main(["run", str(REPO / "scenarios" / "random_traffic.toml"), "--out", str(out),
                     "--quiet", "--seed", "779", "--outputs", "trace",
                     "--set", "simulation.duration_s=40", "--set", "planner.idm_form=idm",
                     "--set", f"planner.merge_yield_max_s={limit}"]) == 0
        trace = pd.read_csv(out / "trace.csv")
        ego = trace[(trace["vehicle"] == "SV") & (trace["time_s"] >= 25.0)]
        speeds[limit] = ego["speed_mps"].to_numpy()
        assert (pd.read_csv(out / "summary.csv")["collisions"] == 0).all()
    assert speeds[3600.0].max() < 3.2  # the control: held behind the signalling HDV
    assert speeds[2.0].mean() > 6.5 and speeds[2.0].min() > 5.5


def test_the_turned_rear_corner_of_a_pv_leaving_the_lane_is_not_hit(tmp_path: Path) -> None:
    """``safety_crowd`` seed 7: at 9-11 s the PV (0.9 m/s) changes out of the ego's lane;
    SUMO turns its body 15-23 deg, so its rear corner stays in the ego's lane after its centre
    has crossed the line. Lane keeping read its reach as half its width, stopped following it
    and accelerated into its corner (contact at 11.0 s; 40 contact runs in 300 of the family).
    Now the turned body counts (``Agent.half_extent``): no contact. The first assertions show
    the situation still arises in the seed: the PV leaves the lane turned by more than 10 deg
    while the ego is within 10 m behind it."""
    scenario = _sampled("safety_crowd", 7, duration_s=14.0)
    result = run(scenario, tmp_path / "run", progress=False)
    trace = pd.read_csv(result.run_dir / "trace.csv")
    ego = trace[trace.role == "ego"].set_index("time_s")
    pv = trace[trace.vehicle == "PV"].set_index("time_s")
    road_heading = np.arctan2(pv.y_m, pv.x_m) + np.pi / 2
    turn = np.degrees(np.abs((pv.heading_rad - road_heading + np.pi) % (2 * np.pi) - np.pi))
    circumference = 2 * np.pi * 67.0
    ahead = (pv.s_m - ego.s_m + circumference / 2) % circumference - circumference / 2
    leaving = (pv.lane != ego.lane) & (turn > 10.0) & (ahead > 0.0) & (ahead < 10.0)
    assert leaving.any()
    summary = pd.read_csv(result.run_dir / "summary.csv").iloc[0]
    assert summary.collisions == 0


def test_a_crawling_pv_is_stood_off_and_passed_from_a_crawl(tmp_path: Path) -> None:
    """``benchmarks/stress/stress_stopped.toml`` seed 27: the PV crawls at 0.5 m/s in the
    ego's lane. Within the 2 deg steering limit a change needs 37 m of road, so an ego that
    closes up to IDM's gap can never pull out (the family: 1 run in 300 changed lanes before
    the standoff). The ego stands off instead, and once the other lane is safe it pulls out
    from a crawl in the arc form (the time form has no speed to spread its path over), with
    no contact and within the limits."""
    path = REPO / "benchmarks" / "stress" / "stress_stopped.toml"
    base = load_scenario(path).with_seed(27)
    scenario = sample_scenario(base, 27, tuple(load_road(base.network).lane_radii_m))
    scenario = replace(scenario, simulation=replace(scenario.simulation, duration_s=26.0))
    result = run(scenario, tmp_path / "run", progress=False)
    events = pd.read_csv(result.run_dir / "events.csv")
    trace = pd.read_csv(result.run_dir / "trace.csv")
    pv = trace[trace.vehicle == "PV"]
    assert pv.speed_mps.max() < 1.0  # the situation: a crawling PV
    start = events[events.event == "manoeuvre_start"].iloc[0]
    trigger = events[(events.event == "trigger") & (events.time_s == start.time_s)].iloc[0]
    assert trigger.reason.startswith("standoff, ")
    assert start.reason.endswith("arc form")
    ego = trace[trace.role == "ego"].set_index("time_s")
    at = pv.set_index("time_s").loc[start.time_s]
    assert ego.loc[start.time_s].speed_mps < 1.0  # from a crawl
    assert at.s_m - ego.loc[start.time_s].s_m > 25.0  # stood off, centre to centre
    assert (events.event == "lane_change_end").any()
    summary = pd.read_csv(result.run_dir / "summary.csv").iloc[0]
    assert summary.collisions == 0 and summary.limit_violations_outside_emergency == 0
