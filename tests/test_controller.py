"""Controller logic (observer + AFEP controller) against a fake simulator, no SUMO."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from afep_sumo.control.afep import AfepController
from afep_sumo.control.controller import SumoController
from afep_sumo.control.loop import AutomatedVehicle, run_loop
from afep_sumo.control.observer import Observer
from afep_sumo.core.frenet import ReferencePath
from afep_sumo.core.params import PlannerParams
from afep_sumo.core.scene import RoadInfo
from tests.fake_sim import FakeRing

R_OUT, R_IN = 68.5, 65.5
DT = 0.1
PATH = ReferencePath.circle(R_OUT, n_points=720)
ROAD = RoadInfo(length=PATH.length, closed=True, r1=R_OUT, lane_offsets=(0.0, 3.0),
                lane_width=3.0, goal_s=PATH.length)


class _Recording(AfepController):
    """The AFEP controller, keeping every scene it was given."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.scenes: list = []

    def step(self, scene, sim) -> None:
        self.scenes.append(scene)
        super().step(scene, sim)


def _loop(vehicles: dict[str, tuple[int, float, float]], seconds: float,
          params: PlannerParams | None = None) -> tuple[FakeRing, AfepController, list]:
    """The product's own loop (:func:`run_loop`) on the fake ring."""
    sim = FakeRing((R_OUT, R_IN), DT, vehicles, controlled="SV")
    params = params or PlannerParams()
    ctl = _Recording(params, path=PATH, rng=np.random.default_rng(0), dt=DT)
    obs = Observer(PATH, ROAD, 1.5, DT, "SV", ego_controlled=True)
    record = run_loop(sim, [AutomatedVehicle(obs, ctl)], int(round(seconds / DT)))
    assert record.snapshots.shape == (int(round(seconds / DT)) + 1, len(vehicles), 6)
    return sim, ctl, ctl.scenes


def _gap_to(sim: FakeRing, ego: tuple[float, float], other: str, radius: float) -> float:
    x, y = sim._state[other][:2]
    da = (math.atan2(y, x) - math.atan2(ego[1], ego[0]) + math.pi) % (2 * math.pi) - math.pi
    return da * radius - 5.0


def test_takes_control_and_follows_a_slow_leader_safely() -> None:
    # no adjacent lane traffic but the outer lane is made unattractive: keep the lane
    params = PlannerParams(u_b_threshold=1e9)  # never trigger
    sim, ctl, scenes = _loop({"SV": (1, 0.0, 5.0), "PV": (1, 12.0, 2.0)}, 30.0, params)
    assert sim.controlled_by_us
    assert ctl.log.plan_times_s == []
    gaps = [s.front.frenet.s - s.ego.frenet.s for s in scenes if s.front is not None]
    assert min(gaps) * (1 - 3.0 / R_OUT) - 5.0 > 2.0  # the IDM keeps its minimum gap
    assert scenes[-1].ego.state.speed == pytest.approx(2.0, abs=0.05)  # settled behind it
    assert all(abs(s.ego.frenet.d - 3.0) < 0.06 for s in scenes)  # in the lane centre


def test_changes_lanes_when_the_trigger_fires() -> None:
    sim, ctl, scenes = _loop({"SV": (1, 0.0, 5.0), "PV": (1, 12.0, 2.0)}, 30.0)
    kinds = [e["event"] for e in ctl.log.events]
    assert "trigger" in kinds and "manoeuvre_start" in kinds and "manoeuvre_end" in kinds
    assert ctl.mode == "keep_lane" and ctl.lane == 0
    assert scenes[-1].ego.frenet.d == pytest.approx(0.0, abs=1e-6)
    # the first triggers, while the ego still closes in fast, may fall back; then it goes
    begin = next(e["time_s"] for e in ctl.log.events if e["event"] == "manoeuvre_start")
    assert all(e["time_s"] <= begin for e in ctl.log.events if e["event"] == "fallback")


def test_injected_poses_are_continuous() -> None:
    sim, _, _ = _loop({"SV": (1, 0.0, 5.0), "PV": (1, 12.0, 2.0)}, 30.0)
    xy = np.array([(m[2], m[3]) for m in sim.moves])
    speeds = np.array([m[5] for m in sim.moves])
    steps = np.hypot(*np.diff(xy, axis=0).T)
    # each step moves by about the speed times dt, never jumps
    assert np.all(steps <= np.maximum(speeds[1:], speeds[:-1]) * DT * 1.05 + 1e-6)
    heading = np.unwrap([m[4] for m in sim.moves])
    assert np.max(np.abs(np.diff(heading))) < 0.05  # [rad per step]


def test_does_not_change_into_a_closed_gap() -> None:
    # a platoon alongside in the target lane at the PV's speed: no lane change, no contact
    platoon = {f"P{k}": (0, -20.0 + 6.0 * k, 2.0) for k in range(8)}
    sim, ctl, scenes = _loop({"SV": (1, 0.0, 3.0), "PV": (1, 10.0, 2.0), **platoon}, 20.0)
    assert "manoeuvre_start" not in [e["event"] for e in ctl.log.events]
    assert all(abs(s.ego.frenet.d - 3.0) < 0.06 for s in scenes)


def test_sumo_controller_only_records() -> None:
    sim = FakeRing((R_OUT, R_IN), DT, {"SV": (1, 0.0, 5.0), "PV": (1, 12.0, 2.0)}, "SV")
    obs = Observer(PATH, ROAD, 1.5, DT, "SV", ego_controlled=False)
    ctl = SumoController(PlannerParams())
    scene = obs.scene(sim)
    ctl.setup(sim, scene)
    ctl.step(scene, sim)
    assert not sim.controlled_by_us and sim.moves == []
    assert ctl.log.steps[0]["mode"] == "sumo" and ctl.log.steps[0]["u_b"] > 0


def test_abort_returns_without_swinging_across_the_line() -> None:
    """A vehicle appearing in the target lane mid-change forces an abort; the way back turns
    the body at most abort_heading_max_deg against the lane, even while the ego brakes."""
    params = PlannerParams()
    sim = FakeRing((R_OUT, R_IN), DT, {"SV": (1, 0.0, 5.0), "PV": (1, 12.0, 2.0)}, "SV")
    ctl = AfepController(params, path=PATH, rng=np.random.default_rng(0), dt=DT)
    obs = Observer(PATH, ROAD, 1.5, DT, "SV", ego_controlled=True)
    scene = obs.scene(sim)
    ctl.setup(sim, scene)
    intruder_placed = False
    deviations = []
    for _ in range(400):
        scene = obs.scene(sim)
        if ctl.mode == "lane_change" and not intruder_placed and scene.ego.frenet.d < 2.0:
            # an HDV cuts into the target lane right beside the ego
            a = math.atan2(scene.ego.state.y, scene.ego.state.x) + 1.0 / R_OUT
            sim._state["X"] = [R_OUT * math.cos(a), R_OUT * math.sin(a), a + math.pi / 2, 2.0]
            sim._lane["X"] = 0
            intruder_placed = True
        ctl.step(scene, sim)
        sim.step()
        if intruder_placed:
            _, _, psi, _ = PATH.frame_at(scene.ego.frenet.s)
            deviations.append(abs((scene.ego.state.heading - psi + math.pi) % (2 * math.pi)
                                  - math.pi))
    events = [e["event"] for e in ctl.log.events]
    assert intruder_placed and "abort" in events
    # bounded near the cap: the cap is on d_dot / v (tan), the heading is asin of it, one step late
    assert max(deviations) < math.radians(params.abort_heading_max_deg + 1.5)


def test_the_loop_drives_several_automated_vehicles_on_one_snapshot() -> None:
    # the seam for more than one automated vehicle: each has its own observer and controller,
    # and every scene of a step is built before any controller acts (two-phase loop)
    sim = FakeRing((R_OUT, R_IN), DT, {"SV": (1, 0.0, 5.0), "PV": (1, 12.0, 2.0)},
                   controlled="SV")
    seen: list[tuple[str, float, float]] = []
    rears: list = []

    class Watching(SumoController):
        def __init__(self, params: PlannerParams, vid: str) -> None:
            super().__init__(params)
            self.vid = vid

        def step(self, scene, sim) -> None:
            seen.append((self.vid, scene.time, sim.time))
            rears.append(scene.rear)
            super().step(scene, sim)

    ctl = _Recording(PlannerParams(), path=PATH, rng=np.random.default_rng(0), dt=DT)
    watch = Watching(PlannerParams(), "PV")
    vehicles = [AutomatedVehicle(Observer(PATH, ROAD, 1.5, DT, "SV", ego_controlled=True), ctl),
                AutomatedVehicle(Observer(PATH, ROAD, 1.5, DT, "PV", ego_controlled=False),
                                 watch)]
    record = run_loop(sim, vehicles, 20)
    assert record.ids == ("SV", "PV") and record.times[-1] == pytest.approx(2.0)
    assert len(ctl.log.steps) == len(watch.log.steps) == 20
    assert [s.time for s in ctl.scenes] == [t for _, t, _ in seen]  # the same instants
    assert all(t_scene == pytest.approx(t_sim) for _, t_scene, t_sim in seen)
    assert all(s.ego.vid == "SV" for s in ctl.scenes)
    assert len(ctl.log.observe_times_s) == len(watch.log.observe_times_s) == 19
    # the PV's scene shows the SV where the step's snapshot has it, before the SV's own move
    for k in range(1, 20):
        assert rears[k] is not None and rears[k].vid == "SV"
        assert rears[k].state.x == record.snapshots[k, 0, 0]


def test_an_unknown_controller_is_refused_by_name() -> None:
    from afep_sumo.app.runner import run
    from afep_sumo.control.registry import make_controller
    from afep_sumo.scenario.config import load_scenario

    with pytest.raises(ValueError, match="unknown controller 'magic'"):
        make_controller("magic", PlannerParams())
    scenario = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / "case1.toml")
    with pytest.raises(ValueError, match="unknown controller 'magic'"):
        run(scenario, Path("/nonexistent/never-written"), controller="magic")


def test_the_near_vehicle_scan_is_the_same_with_numpy_and_plain_floats(monkeypatch) -> None:
    # the observer scans small snapshots as plain floats and large ones with numpy
    # (SMALL_SNAPSHOT): both give the very same scenes, every field of every vehicle
    import afep_sumo.control.observer as observer

    vehicles = {"SV": (1, 0.0, 5.0), "PV": (1, 14.0, 2.0), "IV": (0, 3.0, 1.5),
                "RV": (0, -7.0, 3.5), "FAR": (0, 120.0, 2.0), "NEAR": (0, 11.5, 2.5)}
    scenes = {}
    for small in (0, len(vehicles)):
        monkeypatch.setattr(observer, "SMALL_SNAPSHOT", small)
        scenes[small] = _loop(vehicles, 8.0)[2]
    assert len(scenes[0]) == 80
    # NEAR, behind IV in the other lane, is only found by the scan (SUMO's queries list IV)
    assert any(a.vid == "NEAR" for sc in scenes[0] for a in sc.others)
    assert scenes[0] == scenes[len(vehicles)]
