"""SUMO behind the :class:`~afep_sumo.sim.adapter.Simulator` boundary (libsumo; traci: GUI).

This module owns SUMO's command line, the routes and vehicle types it is given, the insertion
of the scenario's vehicles at their paper lane and polar angle, the queries, the injection of
the controlled vehicle's pose and the shutdown (also on error). It hands back plain records.
"""

from __future__ import annotations

import importlib
import math
from pathlib import Path
from types import ModuleType
from xml.sax.saxutils import quoteattr

import numpy as np

from afep_sumo.config import Scenario, VehicleSpec
from afep_sumo.errors import SimulationError
from afep_sumo.network import find_sumo_binary
from afep_sumo.sim.adapter import Collision, Neighbours, Simulator
from afep_sumo.sim.road import RoadGeometry, angle_to_edge_pos, ring_route

#: Colours of the paper's figures: SV red, PV blue, IV purple, RV green; other HDVs grey.
ROLE_COLOURS = {"ego": "255,0,0", "PV": "0,0,255", "IV": "128,0,128", "RV": "0,160,0",
                "HDV": "160,160,160"}


def sumo_version() -> str:
    import libsumo

    return str(libsumo.getVersion()[1]) if hasattr(libsumo, "getVersion") else "unknown"


def ego_colour(role: str) -> str:
    return ROLE_COLOURS.get(role, ROLE_COLOURS["HDV"])


class SumoSimulator(Simulator):
    """One SUMO simulation of a scenario.

    Parameters
    ----------
    scenario : Scenario
        The checked scenario; its vehicles are inserted at time 0.
    road : RoadGeometry
        The network's geometry (for insertion positions and routes).
    outputs : Path
        Directory for SUMO's inputs and outputs of this run (routes, fcd, collisions, SSM, log).
    seed : int
        Passed to SUMO's ``--seed``.
    ego_controlled : bool
        True when the product drives the ego (moveToXY); False leaves it to SUMO's models.
    gui : bool
        Use sumo-gui through traci instead of libsumo.
    """

    def __init__(self, scenario: Scenario, road: RoadGeometry, outputs: Path, seed: int, *,
                 ego_controlled: bool, gui: bool = False) -> None:
        self.scenario = scenario
        self.road = road
        self.outputs = Path(outputs)
        self.seed = seed
        self.ego_controlled = ego_controlled
        self.gui = gui
        self._traci: ModuleType | None = None
        self._dims: dict[str, tuple[float, float]] = {}
        self._ids: tuple[str, ...] = ()
        self._time = 0.0
        self._specs = {v.id: v for v in scenario.vehicles}
        self._lengths = np.zeros(0)

    # -- lifecycle ------------------------------------------------------------------------
    def command_line(self) -> list[str]:
        sim = self.scenario.simulation
        out = self.outputs
        ego = self.scenario.ego.id
        cmd = [
            find_sumo_binary("sumo-gui") if self.gui else "sumo",
            "--net-file", str(self.scenario.network),
            "--route-files", str(out / "routes.rou.xml"),
            "--step-length", repr(sim.step_length_s),
            "--seed", str(self.seed),
            "--lateral-resolution", repr(sim.lateral_resolution_m),
            "--collision.action", "warn",
            "--collision.mingap-factor", repr(sim.collision_mingap_factor),
            "--collision.check-junctions", "true",
            "--collision-output", str(out / "collisions.xml"),
            "--fcd-output", str(out / "fcd.xml"),
            "--device.ssm.explicit", ego,
            "--device.ssm.file", str(out / "ssm.xml"),
            "--device.ssm.measures", "TTC DRAC PET",
            "--device.ssm.thresholds", "3.0 3.0 2.0",
            "--device.ssm.range", "50",
            "--time-to-teleport", "-1",
            "--no-step-log", "true",
            "--log", str(out / "sumo.log"),
            "--duration-log.disable", "true",
        ]
        if self.gui:
            cmd += ["--start", "--quit-on-end"]
        return cmd

    def start(self) -> None:
        """Write SUMO's route file, start SUMO and insert every vehicle (one step)."""
        self.outputs.mkdir(parents=True, exist_ok=True)
        (self.outputs / "routes.rou.xml").write_text(self._routes_xml(), encoding="utf-8")
        self._traci = importlib.import_module("traci" if self.gui else "libsumo")
        try:
            if self.gui:  # traci retries a dead sumo-gui forever unless told otherwise
                self._traci.start(self.command_line(), numRetries=10)
            else:
                self._traci.start(self.command_line())
        except Exception as exc:  # libsumo raises its own TraCIException / FatalTraCIError
            self._traci = None
            raise SimulationError(f"SUMO did not start: {exc}") from exc
        t = self._traci
        try:
            t.simulationStep()  # inserts the vehicles departing at 0
        except Exception as exc:  # SUMO refusing a departure raises FatalTraCIError
            raise SimulationError(f"SUMO could not insert the vehicles: {exc}") from exc
        self._time = self._state_time()
        ids = tuple(t.vehicle.getIDList())
        missing = [v.id for v in self.scenario.vehicles if v.id not in ids]
        if missing:
            raise SimulationError(f"SUMO did not insert {', '.join(missing)}")
        order = {v.id: i for i, v in enumerate(self.scenario.vehicles)}
        self._ids = tuple(sorted(ids, key=lambda v: order.get(v, len(order))))
        self._lengths = np.array([self.scenario.vtype_of(self._specs[i]).length_m
                                  for i in self._ids])
        for v in self.scenario.vehicles:
            vt = self.scenario.vtype_of(v)
            self._dims[v.id] = (vt.length_m, vt.width_m)
            if v.role == "ego":
                # SUMO's own model drives the baseline ego at the planner's desired speed; a
                # controlled ego may go as fast as its plans allow
                planner = self.scenario.planner
                desired = planner.max_speed_mps if self.ego_controlled else \
                    planner.desired_speed_mps
            else:
                desired = self._desired_speed(v)
            t.vehicle.setMaxSpeed(v.id, max(desired * self.centreline_units(v.lane_index), 0.01))
            if v.role != "ego" and not self.scenario.hdv.lane_change:
                t.vehicle.setLaneChangeMode(v.id, 0)

    def close(self) -> None:
        if self._traci is not None:
            try:
                self._traci.close()
            except Exception:  # already closed by SUMO itself
                pass
            self._traci = None

    # -- queries ----------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Time of the current state [s] (0 at insertion), as SUMO's outputs label it."""
        return self._time

    def vehicle_ids(self) -> tuple[str, ...]:
        return self._ids

    def dimensions(self, vid: str) -> tuple[float, float]:
        return self._dims[vid]

    def snapshot(self) -> np.ndarray:
        v = self._api().vehicle
        rows = np.empty((len(self._ids), 6))
        for i, vid in enumerate(self._ids):
            xf, yf = v.getPosition(vid)
            rows[i] = (xf, yf, v.getAngle(vid), v.getSpeed(vid), v.getAcceleration(vid),
                       v.getLaneIndex(vid))
        heading = np.radians(90.0 - rows[:, 2])
        half = 0.5 * self._lengths
        rows[:, 0] -= half * np.cos(heading)
        rows[:, 1] -= half * np.sin(heading)
        rows[:, 2] = heading
        return rows

    def neighbours(self, vid: str, distance: float) -> Neighbours:
        v = self._api().vehicle
        leader = v.getLeader(vid, distance)
        follower = v.getFollower(vid, distance)
        leaders: dict[int, str | None] = {0: leader[0] if leader else None}
        followers: dict[int, str | None] = {0: follower[0] if follower and follower[0] else None}
        for side, get_lead, get_follow in ((1, v.getLeftLeaders, v.getLeftFollowers),
                                           (-1, v.getRightLeaders, v.getRightFollowers)):
            leaders[side] = _nearest(get_lead(vid))
            followers[side] = _nearest(get_follow(vid))
        return Neighbours(leaders=leaders, followers=followers)

    # -- actions ----------------------------------------------------------------------------
    def take_control(self, vid: str) -> None:
        v = self._api().vehicle
        v.setSpeedMode(vid, 32)
        v.setLaneChangeMode(vid, 0)

    def move(self, vid: str, x: float, y: float, heading: float, speed: float) -> None:
        v = self._api().vehicle
        length = self._dims[vid][0]
        xf = x + 0.5 * length * math.cos(heading)
        yf = y + 0.5 * length * math.sin(heading)
        angle_nav = (90.0 - math.degrees(heading)) % 360.0
        v.moveToXY(vid, "", -1, xf, yf, angle_nav, keepRoute=2, matchThreshold=10.0)
        v.setSpeed(vid, max(speed, 0.0))

    def step(self) -> list[Collision]:
        t = self._api()
        t.simulationStep()
        self._time = self._state_time()
        collisions = [Collision(self._time, c.collider, c.victim, c.type)
                      for c in t.simulation.getCollisions()]
        if t.simulation.getMinExpectedNumber() < len(self._ids) and set(
                t.vehicle.getIDList()) != set(self._ids):
            gone = sorted(set(self._ids) - set(t.vehicle.getIDList()))
            raise SimulationError(f"vehicles left the simulation at t={self._time:.1f}s: {gone}")
        return collisions

    # -- helpers ----------------------------------------------------------------------------
    def _state_time(self) -> float:
        """Time of the state the vehicles are in: SUMO's clock has already moved on by one step
        (the state after the step at time t is labelled t in SUMO's own outputs)."""
        t = self._api()
        return round(t.simulation.getTime() - self.scenario.simulation.step_length_s, 9)

    def _api(self) -> ModuleType:
        if self._traci is None:
            raise SimulationError("the simulation is not running")
        return self._traci

    def centreline_units(self, lane_index: int) -> float:
        """SUMO speed per ground speed on a lane: lane positions are in centreline units."""
        radii = self.road.lane_radii_m
        return 0.5 * (radii[0] + radii[-1]) / radii[lane_index]

    def _desired_speed(self, v: VehicleSpec) -> float:
        if v.desired_speed_mps > 0.0:
            return v.desired_speed_mps
        if self.scenario.hdv.keep_initial_speed:
            return v.speed_mps
        return self.scenario.vtype_of(v).max_speed_mps

    def _routes_xml(self) -> str:
        s = self.scenario
        top_speed = max(t.max_speed_mps for t in s.vtypes.values())
        laps = math.ceil(s.simulation.duration_s * top_speed / self.road.reference_length_m) + 2
        cf = " ".join(f"{k}={quoteattr(repr(val))}" for k, val in s.hdv.car_following)
        lines = ['<?xml version="1.0" encoding="UTF-8"?>', "<routes>"]
        for name, vt in sorted(s.vtypes.items()):
            common = (f'length="{vt.length_m!r}" width="{vt.width_m!r}" minGap="{vt.min_gap_m!r}" '
                      f'maxSpeed="{vt.max_speed_mps!r}"')
            lines.append(f'  <vType id="hdv_{name}" vClass="passenger" '
                         f'carFollowModel="{s.hdv.car_following_model}" {common} {cf}/>')
            lines.append(f'  <vType id="ego_{name}" vClass="passenger" carFollowModel="Krauss" '
                         f'{common} sigma="0" speedDev="0" maxSpeedLat="1.0"/>')
        for edge in self.road.ring_edges:
            edges = " ".join(ring_route(self.road, laps, start_edge=edge))
            lines.append(f'  <route id="ring_from_{edge}" edges="{edges}"/>')
        for v in s.vehicles:
            vt = s.vtype_of(v)
            radius = self.road.lane_radii_m[v.lane_index]
            front_deg = v.angle_deg + math.degrees(0.5 * vt.length_m / radius)
            edge, pos = angle_to_edge_pos(self.road, v.lane_index, front_deg)
            kind = "ego" if v.role == "ego" else "hdv"
            lines.append(
                f'  <vehicle id={quoteattr(v.id)} type="{kind}_{v.vtype}" route="ring_from_{edge}" '
                f'depart="0" departLane="{v.lane_index}" departPos="{pos:.6f}" '
                f'departSpeed="{v.speed_mps * self.centreline_units(v.lane_index):.6f}" '
                f'insertionChecks="none" '
                f'color="{ego_colour(v.role)}"/>')
        lines.append("</routes>")
        return "\n".join(lines) + "\n"


def _nearest(pairs: object) -> str | None:
    best = None
    best_gap = math.inf
    for vid, gap in pairs or ():  # type: ignore[union-attr]
        if abs(gap) < best_gap:
            best, best_gap = vid, abs(gap)
    return best
