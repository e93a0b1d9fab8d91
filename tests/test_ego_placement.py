"""``simulation.ego_placement = "lane"``: while its body lies inside one lane the ego is placed
by its lane, its advance and its lateral offset (``moveTo`` / ``setSpeed`` /
``setLateralLanePosition``), over a line by ``moveToXY``; on real SUMO. In Case 1 (a lane change
into the outer lane and a junction crossing at 90 deg) it must drive the very run ``moveToXY``
drives, SUMO must hold the ego where it was commanded, a straddling body must stay in both
lanes for the HDVs, and they must read its speed in their lanes' units."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from afep_sumo.app.cli import main
from afep_sumo.app.runner import load_road_for
from afep_sumo.scenario.config import load_scenario
from afep_sumo.sim import sumo
from afep_sumo.sim.sumo import SumoSimulator

pytestmark = pytest.mark.sumo
CASE1 = Path(__file__).resolve().parents[1] / "scenarios" / "case1.toml"


def _run(out: Path, placement: str) -> Path:
    code = main(["run", str(CASE1), "--out", str(out), "--quiet",
                 "--set", f"simulation.ego_placement={placement}"])
    assert code == 0
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("placement")
    return {p: _run(base / p, p) for p in ("xy", "lane")}


def test_lane_placement_drives_the_run_moveToXY_drives(runs: dict[str, Path]) -> None:
    xy = pd.read_csv(runs["xy"] / "trace.csv")
    lane = pd.read_csv(runs["lane"] / "trace.csv")
    assert xy.shape == lane.shape
    numeric = [c for c in xy.columns if xy[c].dtype.kind in "fi"]
    np.testing.assert_allclose(lane[numeric].to_numpy(), xy[numeric].to_numpy(),
                               rtol=0.0, atol=1e-6)
    assert (runs["lane"] / "events.csv").read_text() == (runs["xy"] / "events.csv").read_text()
    ego = lane[lane.vehicle == "SV"]
    assert ego.sumo_lane_index.nunique() == 2  # the change into the other lane happened
    angles = np.degrees(np.arctan2(ego.y_m, ego.x_m)) % 360.0
    assert angles.max() > 90.5  # past the junction at 90 deg


def test_sumo_holds_the_ego_where_it_was_commanded(tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    """SUMO's own position of the ego (its getter, not the commanded pose the snapshot
    reports) after each step, against the front bumper commanded before it."""
    errors: list[float] = []
    original_step = sumo.SumoSimulator.step

    def step(self: sumo.SumoSimulator):  # type: ignore[no-untyped-def]
        wanted = dict(self._commanded)
        collisions = original_step(self)
        for vid, (xf, yf, *_rest) in wanted.items():
            x, y = self._api().vehicle.getPosition(vid)
            errors.append(math.hypot(x - xf, y - yf))
        return collisions

    monkeypatch.setattr(sumo.SumoSimulator, "step", step)
    _run(tmp_path / "lane", "lane")
    assert len(errors) > 300
    # a lateral offset on SUMO's polyline cannot reach every point beside a vertex: within
    # millimetres, and exact (to 0.1 mm) on most steps
    assert max(errors) < 0.005
    assert float(np.median(errors)) < 1e-4


CHASE = """
[scenario]
name = "chase"
network = "ring"
[simulation]
duration_s = 20.0
[hdv]
lane_change = false
keep_initial_speed = true
[[vehicles]]
id = "SV"
role = "ego"
lane = 2
angle_deg = 0.0
speed_mps = 3.0
[[vehicles]]
id = "F"
role = "HDV"
lane = 2
angle_deg = -25.0
speed_mps = 6.0
"""


def _chase(tmp_path: Path, placement: str) -> list[float]:
    """The ego driven by script at 3 m/s: 1 s in the inner lane's centre, then 3 s across to
    0.1 m beyond the line into the outer lane, held there; its body keeps 0.8 m over the line
    into the inner lane, where F comes up behind it at 6 m/s along that lane's centre (its
    body 0.6 m from the line: they overlap by 0.2 m). Returns, at each step the bodies
    overlap sideways, the gap along the road from F's front to the ego's rear [m]."""
    path = tmp_path / "chase.toml"
    path.write_text(CHASE, encoding="utf-8")
    scenario = load_scenario(path)
    scenario = replace(scenario, simulation=replace(scenario.simulation,
                                                    ego_placement=placement))
    road = load_road_for(scenario)
    geometry = road.geometry
    cx, cy = geometry.centre
    r_inner = min(geometry.lane_radii_m)
    line = 0.5 * (min(geometry.lane_radii_m) + max(geometry.lane_radii_m))
    sim = SumoSimulator(scenario.sim_setup(), geometry, tmp_path / "sumo", 0,
                        ego_controlled=True)
    gaps: list[float] = []
    dt, speed = scenario.simulation.step_length_s, 3.0
    with sim:
        sim.start()
        sim.take_control("SV")
        length, width = sim.dimensions("SV")
        xf, yf = sim._api().vehicle.getPosition("SV")
        theta = math.atan2(yf - cy, xf - cx) - 0.5 * length / r_inner  # the centre's angle
        for k in range(1, int(scenario.simulation.duration_s / dt)):
            t = k * dt
            radius = r_inner + (line + 0.1 - r_inner) * min(max(t - 1.0, 0.0) / 3.0, 1.0)
            theta += speed * dt / radius
            sim.move("SV", cx + radius * math.cos(theta), cy + radius * math.sin(theta),
                     theta + 0.5 * math.pi, speed)
            sim.step()
            if radius - 0.5 * width < r_inner + 0.5 * width - 0.1:  # F's side, 10 cm in
                fx, fy = sim._api().vehicle.getPosition("F")  # F's front bumper
                f_theta = math.atan2(fy - cy, fx - cx)
                rear = theta - 0.5 * length / radius
                gaps.append(((rear - f_theta + math.pi) % (2 * math.pi) - math.pi) * r_inner)
    return gaps


@pytest.mark.parametrize("placement", ["xy", "lane"])
def test_a_straddling_ego_is_still_followed_in_the_lane_it_leaves(
        tmp_path: Path, placement: str) -> None:
    """While the ego's body lies over the line, the HDV coming up behind it in the lane it
    leaves must brake for it and stay behind (placed on one lane only, SUMO stops counting
    the body in the other, and that follower drove on: 9 collision runs in the families'
    study, ``safety_sparse`` seed 13)."""
    gaps = _chase(tmp_path, placement)
    assert len(gaps) > 100
    assert gaps[-1] < 8.0  # F came up behind the ego and follows it
    assert min(gaps) > 0.0


def test_the_hdvs_read_the_ego_speed_in_their_lane_units(tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """Positions on the ring are in centreline units (x1.023 on the inner lane, x0.978 on the
    outer), and so are the HDVs' speeds. Whichever way the ego is placed, the speed SUMO has
    for it when the HDVs plan a step is its commanded speed in the units of its lane; after a
    step placed by moveToXY (over a line) it is that too. On its lane SUMO's own speed is the
    advance over the step: it lagged by half a step, jittered by 2 % beside the shape's
    vertices and jumped by 1 m/s at a junction (SUMO warned of an emergency braking)."""
    before_step: list[float] = []
    after_xy: list[float] = []
    placed_on_lane: list[bool] = []
    original_step = sumo.SumoSimulator.step
    original_place = sumo.SumoSimulator._place_on_lane

    def place(self: sumo.SumoSimulator, *args):  # type: ignore[no-untyped-def]
        placed_on_lane.append(True)
        return original_place(self, *args)

    def step(self: sumo.SumoSimulator):  # type: ignore[no-untyped-def]
        v = self._api().vehicle
        wanted = dict(self._commanded)
        previous = getattr(self, "_test_previous", None)
        if previous is not None and previous[3] > 0.5:
            units = self.centreline_units(self._nearest_lane(previous[0], previous[1]))
            before_step.append(v.getSpeed("SV") / (previous[3] * units))
        on_lane = bool(placed_on_lane)
        placed_on_lane.clear()
        collisions = original_step(self)
        cmd = wanted.get("SV")
        if cmd is not None and not on_lane and cmd[3] > 0.5:
            units = self.centreline_units(self._nearest_lane(cmd[0], cmd[1]))
            after_xy.append(v.getSpeed("SV") / (cmd[3] * units))
        self._test_previous = cmd
        return collisions

    monkeypatch.setattr(sumo.SumoSimulator, "step", step)
    monkeypatch.setattr(sumo.SumoSimulator, "_place_on_lane", place)
    _run(tmp_path / "lane", "lane")
    assert len(before_step) > 300
    assert len(after_xy) > 20  # the body was over the line for a while (moveToXY)
    np.testing.assert_allclose(before_step, 1.0, rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(after_xy, 1.0, rtol=0.0, atol=1e-9)


@pytest.mark.parametrize("seed,duration", [(18, 20.0), (4, 40.0)])
def test_lane_placement_drives_the_random_traffic_moveToXY_drives(
        tmp_path: Path, seed: int, duration: float) -> None:
    """In traffic too (25 HDVs; seed 18 changes lanes at 7.6 s, seed 4 aborts a change in an
    emergency return and changes again): the same events and trace either way. SUMO's own SSM
    TTC may differ: SUMO computes it from its speed of the ego after the step, which on its lane
    is the step's advance. So may the fields in a step or two: SUMO's lane-change model sets an
    HDV's blinker when a change it wants is blocked, and for one step it saw the ego's body
    differently (seed 4 at 11.9 s, rhdv019's right blinker on with moveToXY only: U_c 0.068
    against 0.041); the positions and speeds, and what the controller did, stay the same."""
    scenario = Path(__file__).resolve().parents[1] / "scenarios" / "random_traffic.toml"
    traces, events = [], []
    for placement in ("xy", "lane"):
        out = tmp_path / placement
        assert main(["run", str(scenario), "--out", str(out), "--quiet", "--seed", str(seed),
                     "--set", f"simulation.duration_s={duration}",
                     "--set", f"simulation.ego_placement={placement}"]) == 0
        traces.append(pd.read_csv(out / "trace.csv"))
        events.append((out / "events.csv").read_text())
    xy, lane = traces
    assert "lane_change_start" in events[1]
    assert events[0] == events[1]
    fields = ["u_a_current", "u_a_adjacent", "u_b", "u_c", "cond_b", "cond_c", "cond_a",
              "trigger", "candidate_lane"]
    numeric = [c for c in xy.columns if xy[c].dtype.kind in "fi" and c not in fields]
    np.testing.assert_allclose(lane[numeric].to_numpy(), xy[numeric].to_numpy(),
                               rtol=0.0, atol=1e-6)
    ego = (xy["vehicle"] == "SV").to_numpy()
    off = ~np.isclose(lane.loc[ego, fields].to_numpy(dtype=float),
                      xy.loc[ego, fields].to_numpy(dtype=float), rtol=0.0, atol=1e-6,
                      equal_nan=True)
    assert off.any(axis=1).sum() <= 2
