"""SUMO behind the :class:`~afep_sumo.sim.adapter.Simulator` boundary (libsumo; traci: GUI).

This module owns SUMO's command line, the routes and vehicle types it is given, the insertion
of the scenario's vehicles at their paper lane and polar angle, the queries, the injection of
the controlled vehicle's pose and the shutdown (also on error). It hands back plain records.
"""

from __future__ import annotations

import bisect
import contextlib
import importlib
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np

from afep_sumo.core.safety import lateral_half_extent
from afep_sumo.errors import SimulationError
from afep_sumo.sim import replay
from afep_sumo.sim.adapter import Collision, Neighbours, Simulator
from afep_sumo.sim.network import find_sumo_binary
from afep_sumo.sim.road import LaneSegment, RoadGeometry, angle_to_edge_pos, ring_route
from afep_sumo.sim.setup import RUN_OUTPUTS, OutputOptions, SimSetup, VehicleSpec, VehicleType

#: Colours of the paper's figures: SV red, PV blue, IV purple, RV green; other HDVs grey.
ROLE_COLOURS = {"ego": "255,0,0", "PV": "0,0,255", "IV": "128,0,128", "RV": "0,160,0",
                "HDV": "160,160,160"}


#: A one-step change of a SUMO-reported heading by more than this is held for a step: it may be
#: an artefact of SUMO's angle output, not a turn [rad].
HEADING_JUMP_RAD = math.radians(5.0)
#: ego_placement "lane": the body is placed on its lane only with this much room to the lines
#: on either side [m]; nearer to or over a line it is placed by moveToXY
PLACEMENT_MARGIN_M = 0.05
#: np.radians's factor (the same product, on plain floats)
_DEG_TO_RAD = math.pi / 180.0


def sumo_version() -> str:
    import libsumo  # deferred: SUMO opened by a run only

    return str(libsumo.getVersion()[1]) if hasattr(libsumo, "getVersion") else "unknown"


def ego_colour(role: str) -> str:
    return ROLE_COLOURS.get(role, ROLE_COLOURS["HDV"])


class SumoSimulator(Simulator):
    """One SUMO simulation of a scenario.

    Parameters
    ----------
    setup : SimSetup
        What SUMO is given (a checked scenario's ``sim_setup()``); its vehicles are inserted
        at time 0.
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
    output : OutputOptions, optional
        Which of SUMO's outputs to write, compressed or not (default: ``RUN_OUTPUTS``).
    """

    def __init__(self, setup: SimSetup, road: RoadGeometry, outputs: Path, seed: int, *,
                 ego_controlled: bool, gui: bool = False,
                 output: OutputOptions | None = None) -> None:
        self.setup = setup
        self.road = road
        self.outputs = Path(outputs)
        self.seed = seed
        self.ego_controlled = ego_controlled
        self.gui = gui
        self.output = (output or RUN_OUTPUTS).resolved(batch=False)
        self._traci: ModuleType | None = None
        self._dims: dict[str, tuple[float, float]] = {}
        self._ids: tuple[str, ...] = ()
        self._time = 0.0
        self._specs = {v.id: v for v in setup.vehicles}
        self._lengths = np.zeros(0)
        self._prev_heading: np.ndarray | None = None
        #: SUMO's headings of the step before (its raw angles in radians), plain floats
        self._prev_raw_list: list[float] | None = None
        self._prev_turn = np.zeros(0)
        self._held = np.zeros(0, dtype=bool)
        self._none_held = self._held  # the all-False ``_held`` of a step that held nothing
        #: the last step's angle change when it held nothing (its turn not yet clipped)
        self._prev_jump: np.ndarray | list[float] | None = None
        self._half_lengths = np.zeros(0)
        self._sumo_driven = np.zeros(0, dtype=bool)
        self._baseline_lane = -1  # the SUMO-driven ego's lane at its last maximum speed
        #: ego_placement "lane": per lane index the lane loop on SUMO's shapes, and the pose
        #: (front bumper x, y, SUMO angle, ground speed, its change per second) last commanded
        self._loops: list[_LaneLoop] = []
        self._commanded: dict[str, tuple[float, float, float, float, float]] = {}
        self._units_sent: dict[str, float] = {}  # the units its last speed was given in

    # -- lifecycle ------------------------------------------------------------------------
    def files(self) -> dict[str, str]:
        """Names (relative to :attr:`outputs`) of SUMO's inputs and outputs of this run."""
        o = self.output
        gz = bool(o.compress)
        return {
            "net": Path(self.setup.network).name + (".gz" if gz else ""),
            "collisions": replay.output_name("collisions.xml", gz),
            "fcd": replay.output_name("fcd.xml", gz) if o.fcd else "",
            # the ego, controlled or SUMO-driven, is replayed from its recorded trajectory
            "ego_fcd": "ego.fcd.xml" if not o.fcd else "",
            "ego_replay": replay.output_name("ego.replay.xml", gz),
            "ssm": replay.output_name("ssm.xml", gz) if o.ssm else "",
        }

    def _options(self, *, live: bool) -> list[tuple[str, str]]:
        """SUMO's options of the live run or of the replay, paths relative to :attr:`outputs`."""
        sim = self.setup.simulation
        f = self.files()
        ego = self.setup.ego.id
        prefix = "" if live else "replay."
        routes = replay.ROUTES + (f",{replay.EGO_ROUTES}" if live else "")
        opts = [
            ("net-file", f["net"]),
            ("additional-files", replay.VTYPES),
            ("route-files", routes),
            ("step-length", repr(sim.step_length_s)),
            ("seed", str(self.seed)),
            ("lateral-resolution", repr(sim.lateral_resolution_m)),
            ("collision.action", "warn"),
            ("collision.mingap-factor", repr(sim.collision_mingap_factor)),
            ("collision.check-junctions", "true"),
            ("collision-output", prefix + f["collisions"]),
        ]
        if live:
            if f["fcd"]:
                opts.append(("fcd-output", f["fcd"]))
            elif f["ego_fcd"]:  # the ego's trajectory alone, for the replay
                opts += [("fcd-output", f["ego_fcd"]), ("device.fcd.explicit", ego)]
        else:
            opts.append(("fcd-output", "replay." + replay.output_name("fcd.xml",
                                                                      bool(self.output.compress))))
            opts.append(("device.fcd-replay.file", f["ego_replay"]))
            opts.append(("end", repr(round(sim.duration_s + 2 * sim.step_length_s, 9))))
        if f["ssm"]:
            opts += [
                ("device.ssm.explicit", ego),
                ("device.ssm.file", prefix + f["ssm"]),
                ("device.ssm.measures", "TTC DRAC PET"),
                ("device.ssm.thresholds", "3.0 3.0 2.0"),
                ("device.ssm.range", "50"),
            ]
        opts += [
            ("time-to-teleport", "-1"),
            ("no-step-log", "true"),
            ("log", prefix + "sumo.log"),
            ("duration-log.disable", "true"),
        ]
        return opts

    def command_line(self, *, relative: bool = False) -> list[str]:
        """The live run's command line: SUMO with ``live.sumocfg``, started in :attr:`outputs`
        (so that SUMO writes the relative paths into its outputs' headers); ``relative``: as
        from the run directory, which is how run.json records it."""
        cfg = str(Path("sumo") / replay.LIVE_CFG) if relative else replay.LIVE_CFG
        binary = "sumo-gui" if self.gui else "sumo"
        if self.gui and not relative:
            binary = find_sumo_binary("sumo-gui")
        cmd = [binary, "-c", cfg]
        if self.gui:
            cmd += ["--start", "--quit-on-end"]
        return cmd

    def replay_command(self) -> list[str]:
        """Replays the run without Python, from the run directory."""
        return ["sumo", "-c", str(Path("sumo") / replay.REPLAY_CFG)]

    def _write_inputs(self) -> None:
        out = self.outputs
        out.mkdir(parents=True, exist_ok=True)
        replay.copy_net(self.setup.network, out, bool(self.output.compress))
        vtypes, routes, ego = self._routes_xml()
        (out / replay.VTYPES).write_text(vtypes, encoding="utf-8")
        (out / replay.ROUTES).write_text(routes, encoding="utf-8")
        (out / replay.EGO_ROUTES).write_text(ego, encoding="utf-8")
        note = "paths are relative to this file's directory"
        (out / replay.LIVE_CFG).write_text(replay.sumocfg(
            self._options(live=True), f"the live run (driven through TraCI); {note}"),
            encoding="utf-8")
        (out / replay.REPLAY_CFG).write_text(replay.sumocfg(
            self._options(live=False), "replay of the run without Python: sumo -c "
            f"{replay.REPLAY_CFG} (or sumo-gui); {note}"), encoding="utf-8")

    def finish_outputs(self) -> None:
        """After the run (SUMO closed): the ego's recorded trajectory for the replay."""
        f = self.files()
        source = self.outputs / (f["fcd"] or f["ego_fcd"])
        if not source.is_file():
            return
        ego = self.setup.ego
        replay.extract_vehicle_fcd(source, ego.id, self.outputs / f["ego_replay"],
                                   vtype=self._type_id(ego))
        if f["ego_fcd"]:
            source.unlink()

    def start(self) -> None:
        """Write SUMO's inputs (and the replay's), start SUMO, insert every vehicle (one step)."""
        self._write_inputs()
        self._traci = importlib.import_module("traci" if self.gui else "libsumo")
        try:
            # SUMO resolves the configuration's relative paths against the working directory
            # and opens every output at the start: run it from the run's sumo/ directory
            with contextlib.chdir(self.outputs):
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
        missing = [v.id for v in self.setup.vehicles if v.id not in ids]
        if missing:
            raise SimulationError(f"SUMO did not insert {', '.join(missing)}")
        order = {v.id: i for i, v in enumerate(self.setup.vehicles)}
        self._ids = tuple(sorted(ids, key=lambda v: order.get(v, len(order))))
        self._lengths = np.array([self.setup.vtype_of(self._specs[i]).length_m
                                  for i in self._ids])
        self._half_lengths = 0.5 * self._lengths
        ego = self.setup.ego.id
        self._sumo_driven = np.array([not (self.ego_controlled and i == ego)
                                      for i in self._ids])
        for v in self.setup.vehicles:
            vt = self.setup.vtype_of(v)
            self._dims[v.id] = (vt.length_m, vt.width_m)
            # the vehicle's own vType carries its maximum speed (so that the replay needs no
            # TraCI); it differs only when the start speed exceeds it, and SUMO needs that
            # at the departure
            wanted, typed = self._max_speeds(v)
            if abs(wanted - typed) > 1e-9:
                t.vehicle.setMaxSpeed(v.id, wanted)
            if v.role != "ego" and not self.setup.hdv.lane_change:
                t.vehicle.setLaneChangeMode(v.id, 0)
        self._baseline_lane = self.setup.ego.lane_index  # its maximum speed is in these units
        if self.setup.simulation.ego_placement == "lane":
            self._loops = [_LaneLoop.of(segs) for segs in self.road.segments]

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
        position, angle, speed, accel, lane = (v.getPosition, v.getAngle, v.getSpeed,
                                               v.getAcceleration, v.getLaneIndex)
        # plain tuples (libsumo's subscriptions were measured no faster than these getters and
        # add 15-60 us to a step), worked on as plain floats where numpy's calls would cost
        # more than its arithmetic: the same operations, the same doubles; one array at the end
        # the controlled ego is reported by its commanded pose, ground speed and its change
        # (SUMO is asked for its lane only): SUMO has its speed in lane units (``move``), and
        # placed on its lane it has the pose within millimetres (a lateral offset on its
        # polyline cannot reach every point beside a vertex) at the lane's angle (it knows no
        # lateral speed)
        cmd = self._commanded
        table = [(*cmd[vid], lane(vid)) if vid in cmd
                 else (*position(vid), angle(vid), speed(vid), accel(vid), lane(vid))
                 for vid in self._ids]
        raw_list = [(90.0 - row[2]) * _DEG_TO_RAD for row in table]  # np.radians(90 - angle)
        raw = heading = np.array(raw_list, dtype=float)
        prev_list = self._prev_raw_list
        if prev_list is not None and len(prev_list) == len(raw_list):
            # SUMO's reported angle of a vehicle it drives can spike for a single step (25 deg
            # during a sublane lane change in random_traffic seed 0); converted to a centre
            # along that angle the body jumps sideways by a metre and back. A step in which the
            # reported angle moves by more than HEADING_JUMP_RAD from the step before is held
            # (the last heading carried on by the last turn), for one step only: the next step
            # takes SUMO's angle again, whatever it is (so a jump that persists, as when SUMO
            # starts a lane change, costs one step of lag and nothing else). The comparison is
            # between SUMO's own angles, never with a held value, so holding cannot feed on
            # itself. The controlled ego's angle is the one the controller set, and is kept.
            # Most steps hold nothing, which the angle changes show on plain floats (the same
            # operations as numpy's on the arrays, the same doubles, fewer calls); the turn,
            # np.clip(jump, -HEADING_JUMP_RAD, HEADING_JUMP_RAD), is then only computed when
            # a later step needs it.
            two_pi, pi = 2.0 * math.pi, math.pi
            jump = [(r - q + pi) % two_pi - pi for r, q in zip(raw_list, prev_list, strict=True)]
            if any(abs(j) > HEADING_JUMP_RAD for j in jump):
                heading = self._hold_spikes(raw, np.array(jump))
            else:
                self._prev_jump = jump
                self._held = self._none_held
        else:
            self._prev_turn = np.zeros_like(heading)
            self._prev_jump = None
            self._none_held = self._held = np.zeros(len(raw_list), dtype=bool)
        self._prev_raw_list = raw_list
        self._prev_heading = heading
        # the centre: the front bumper SUMO reports moved back by half the length
        cos, sin = np.cos(heading).tolist(), np.sin(heading).tolist()
        rows = [(x - h * c, y - h * s, th, sp, ac, ln) for (x, y, _, sp, ac, ln), h, c, s, th
                in zip(table, self._half_lengths.tolist(), cos, sin,
                       raw_list if heading is raw else heading.tolist(), strict=True)]
        return np.array(rows, dtype=float).reshape(len(rows), 6)

    def _hold_spikes(self, raw: np.ndarray, jump: np.ndarray) -> np.ndarray:
        """The headings of a step in which some reported angle moved by more than
        ``HEADING_JUMP_RAD`` (``jump``: the changes from SUMO's angles of the step before):
        SUMO-driven vehicles not held the step before are held (see :meth:`snapshot`)."""
        over = np.abs(jump) > HEADING_JUMP_RAD
        spike = over & self._sumo_driven & ~self._held
        heading = raw
        if spike.any():
            last_turn = self._last_turn()
            heading = np.where(spike, self._prev_heading + last_turn, raw)
            self._prev_turn = np.where(spike, last_turn, _clipped_turn(jump))
            self._prev_jump = None
        else:
            self._prev_jump = jump
        self._held = spike
        return heading

    def _last_turn(self) -> np.ndarray:
        """The turn of the step before, by which a held heading is carried on."""
        if self._prev_jump is not None:
            return _clipped_turn(np.asarray(self._prev_jump))
        return self._prev_turn

    def neighbours(self, vid: str, distance: float) -> Neighbours:
        v = self._api().vehicle
        leader = v.getLeader(vid, distance)
        follower = v.getFollower(vid, distance)
        leaders: dict[int, tuple[str, ...]] = {0: (leader[0],) if leader else ()}
        followers: dict[int, tuple[str, ...]] = {
            0: (follower[0],) if follower and follower[0] else ()}
        for side, get_lead, get_follow in ((1, v.getLeftLeaders, v.getLeftFollowers),
                                           (-1, v.getRightLeaders, v.getRightFollowers)):
            leaders[side] = _all_within(get_lead(vid), distance)
            followers[side] = _all_within(get_follow(vid), distance)
        return Neighbours(leaders=leaders, followers=followers)

    def neighbour_ids(self, vid: str, distance: float) -> set[str]:
        """:meth:`neighbours` as one set of ids, without the ordering: SUMO's neighbour query
        (``getNeighbors`` with the modes of getLeft/RightLeaders/Followers) called directly."""
        v = self._api().vehicle
        leader = v.getLeader(vid, distance)
        follower = v.getFollower(vid, distance)
        found = {leader[0]} if leader else set()
        if follower and follower[0]:
            found.add(follower[0])
        get = v.getNeighbors
        for mode in (2, 0, 3, 1):  # left leaders, left followers, right leaders, right followers
            for other, gap in get(vid, mode) or ():
                if other and abs(gap) <= distance:
                    found.add(other)
        return found

    def lateral_state(self, vids: list[str]) -> np.ndarray:
        return np.array(self.lateral_rows(vids), dtype=float).reshape(len(vids), 2)

    def lateral_rows(self, vids: list[str]) -> list[tuple[float, float]]:
        v = self._api().vehicle
        get_signals, get_lateral_speed = v.getSignals, v.getLateralSpeed
        rows = []
        for vid in vids:
            signals = get_signals(vid)
            side = 0.0
            if signals & 2:  # VEH_SIGNAL_BLINKER_LEFT
                side = 1.0
            elif signals & 1:  # VEH_SIGNAL_BLINKER_RIGHT
                side = -1.0
            rows.append((float(get_lateral_speed(vid)), side))
        return rows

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
        v_new = max(speed, 0.0)
        # positions on the ring are in centreline units, and so are the HDVs' speeds: the ego's
        # speed reaches SUMO in the units of the lane whose centre is nearest its front bumper
        # (the lane moveToXY matches), so that the HDVs read it as they read their own
        lane = self._nearest_lane(xf, yf)
        units = self.centreline_units(lane)
        before = self._commanded.get(vid)
        if before is None:
            v_old = float(v.getSpeed(vid)) / self.centreline_units(int(v.getLaneIndex(vid)))
        else:
            v_old = before[3]
            if self._loops:
                # the speed the HDVs read in this step's planning, as after moveToXY: on its
                # lane SUMO had its advance over the last step, which lags by half a step,
                # jitters by 2 % beside the shape's vertices and steps up by 1 m/s for the step
                # a junction's 0.1 m internal lane is crossed (SUMO warned of an emergency
                # braking)
                v.setPreviousSpeed(vid, v_old * self._units_sent[vid])
        if self._loops and self._within_a_lane(vid, x, y, heading):
            self._place_on_lane(v, vid, xf, yf, lane)
        else:
            # ego_placement "xy", or a body over a line: moveToXY, which keeps a straddling body
            # in both lanes' occupancy (placed on one lane, SUMO no longer counts it in the
            # other, and the vehicle behind it there stops braking for it)
            v.moveToXY(vid, "", -1, xf, yf, angle_nav, keepRoute=2, matchThreshold=10.0)
            v.setSpeed(vid, v_new * units)
        # what the snapshot reports of it: the commanded pose, ground speed and its change
        self._commanded[vid] = (xf, yf, angle_nav, v_new,
                                (v_new - v_old) / self.setup.simulation.step_length_s)
        self._units_sent[vid] = units

    def _within_a_lane(self, vid: str, x: float, y: float, heading: float) -> bool:
        """Whether the body with its centre at (x, y) lies inside one lane, with
        ``PLACEMENT_MARGIN_M`` to spare on either side (the ring's lanes are circles)."""
        cx, cy = self.road.centre
        radius = math.hypot(x - cx, y - cy)
        lane = self._lane_at_radius(radius)
        along = math.atan2(y - cy, x - cx) + 0.5 * math.pi  # the lane's direction there
        length, width = self._dims[vid]
        rel = heading - along
        reach = lateral_half_extent(width, length, math.cos(rel), math.sin(rel))
        return (abs(self.road.lane_radii_m[lane] - radius) + reach
                <= 0.5 * self.road.lane_width_m - PLACEMENT_MARGIN_M)

    def _nearest_lane(self, x: float, y: float) -> int:
        """The index of the lane whose centre line is nearest to a point (the first of two
        as near)."""
        cx, cy = self.road.centre
        return self._lane_at_radius(math.hypot(x - cx, y - cy))

    def _lane_at_radius(self, radius: float) -> int:
        """:meth:`_nearest_lane` of a point at this distance from the ring's centre [m]."""
        best, best_off = 0, math.inf
        for k, r in enumerate(self.road.lane_radii_m):
            off = abs(r - radius)
            if off < best_off:
                best, best_off = k, off
        return best

    def _place_on_lane(self, v: Any, vid: str, xf: float, yf: float, lane: int) -> None:
        """ego_placement "lane": the front bumper at (xf, yf) after SUMO's next step. The
        lateral offset is set now (``setLateralLanePosition``), on lane index ``lane`` (the
        one whose centre is nearest; ``moveTo`` the same position on it when that changes); the
        advance along the lane is the step's speed (``setSpeed``), which SUMO integrates in its
        step. Both are measured on SUMO's own lane polylines, in its lane units, so the vehicle
        ends where ``moveToXY`` would have put it."""
        loops = self._loops
        cx, cy = self.road.centre
        xc, yc = v.getPosition(vid)
        if lane != v.getLaneIndex(vid):
            lane_id, pos = loops[lane].lane_position(xc, yc, cx, cy)
            v.moveTo(vid, lane_id, pos)
        loop = loops[lane]
        along_t, lateral = loop.locate(xf, yf, cx, cy)
        along_c, _ = loop.locate(xc, yc, cx, cy)
        advance = (along_t - along_c) % loop.length
        if advance > 0.5 * loop.length:
            advance -= loop.length
        v.setSpeed(vid, max(advance / self.setup.simulation.step_length_s, 0.0))
        v.setLateralLanePosition(vid, lateral)

    def step(self) -> list[Collision]:
        t = self._api()
        t.simulationStep()
        self._time = self._state_time()
        collisions = [Collision(self._time, c.collider, c.victim, c.type)
                      for c in t.simulation.getCollisions()]
        if not self.ego_controlled:
            self._keep_baseline_speed()
        if t.simulation.getMinExpectedNumber() < len(self._ids) and set(
                t.vehicle.getIDList()) != set(self._ids):
            gone = sorted(set(self._ids) - set(t.vehicle.getIDList()))
            raise SimulationError(f"vehicles left the simulation at t={self._time:.1f}s: {gone}")
        return collisions

    # -- helpers ----------------------------------------------------------------------------
    def _keep_baseline_speed(self) -> None:
        """SUMO's own model drives the baseline ego at the planner's desired *ground* speed:
        lane positions on the ring are in centreline units, so its maximum speed is set again
        in the units of the lane it has changed into (the replay needs no TraCI: it replays the
        ego's recorded trajectory)."""
        ego = self.setup.ego
        lane = self._api().vehicle.getLaneIndex(ego.id)
        if lane == self._baseline_lane or lane < 0:
            return
        self._baseline_lane = lane
        speed = max(self.setup.ego_desired_speed_mps * self.centreline_units(lane), 0.01)
        self._api().vehicle.setMaxSpeed(ego.id, speed)

    def _state_time(self) -> float:
        """Time of the state the vehicles are in: SUMO's clock has already moved on by one step
        (the state after the step at time t is labelled t in SUMO's own outputs)."""
        t = self._api()
        return round(t.simulation.getTime() - self.setup.simulation.step_length_s, 9)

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
        if self.setup.hdv.keep_initial_speed:
            return v.speed_mps
        return self.setup.vtype_of(v).max_speed_mps

    def _type_id(self, v: VehicleSpec) -> str:
        return f"{'ego' if v.role == 'ego' else 'hdv'}_{v.vtype}@{v.id}"

    def _max_speeds(self, v: VehicleSpec) -> tuple[float, float]:
        """(the vehicle's maximum speed, the maxSpeed of its own vType) in SUMO's units."""
        units = self.centreline_units(v.lane_index)
        if v.role == "ego":
            # SUMO's own model drives the baseline ego at the planner's desired speed; a
            # controlled ego may go as fast as its plans allow, in whichever lane's units
            # (its speed is given to SUMO in those of the lane it is on)
            desired = (self.setup.ego_max_speed_mps if self.ego_controlled
                       else self.setup.ego_desired_speed_mps)
            if self.ego_controlled:
                units = max(self.centreline_units(k)
                            for k in range(len(self.road.lane_radii_m)))
        else:
            desired = self._desired_speed(v)
        wanted = max(desired * units, 0.01)
        return wanted, max(wanted, v.speed_mps * units)

    def _routes_xml(self) -> tuple[str, str, str]:
        """SUMO's inputs: (the vType additional file, the routes with the SUMO-driven
        vehicles, the controlled ego's route file)."""
        s = self.setup
        top_speed = max(t.max_speed_mps for t in s.vtypes.values())
        laps = math.ceil(s.simulation.duration_s * top_speed / self.road.reference_length_m) + 2
        cf = " ".join(f"{k}={quoteattr(repr(val))}" for k, val in s.hdv.car_following)
        keep_lane = " ".join(f'{k}="{v}"' for k, v in replay.KEEP_LANE_ATTRS.items())

        def vtype(type_id: str, kind: str, vt: VehicleType, max_speed: float,
                  extra: str = "") -> str:
            common = (f'length="{vt.length_m!r}" width="{vt.width_m!r}" '
                      f'minGap="{vt.min_gap_m!r}" maxSpeed="{max_speed!r}"')
            if kind == "hdv":
                body = f'carFollowModel="{s.hdv.car_following_model}" {common} {cf}'
            else:
                body = f'carFollowModel="Krauss" {common} sigma="0" speedDev="0" maxSpeedLat="1.0"'
            return (f'  <vType id={quoteattr(type_id)} vClass="passenger" {body}'
                    f'{" " + extra if extra else ""}/>')

        types = ['<?xml version="1.0" encoding="UTF-8"?>', "<additional>"]
        for name, vt in sorted(s.vtypes.items()):
            types.append(vtype(f"hdv_{name}", "hdv", vt, vt.max_speed_mps))
            types.append(vtype(f"ego_{name}", "ego", vt, vt.max_speed_mps))
        routes = ['<?xml version="1.0" encoding="UTF-8"?>', "<routes>"]
        for edge in self.road.ring_edges:
            edges = " ".join(ring_route(self.road, laps, start_edge=edge))
            routes.append(f'  <route id="ring_from_{edge}" edges="{edges}"/>')
        ego_routes = ['<?xml version="1.0" encoding="UTF-8"?>', "<routes>"]
        for v in s.vehicles:
            vt = s.vtype_of(v)
            kind = "ego" if v.role == "ego" else "hdv"
            extra = keep_lane if kind == "hdv" and not s.hdv.lane_change else ""
            types.append(vtype(self._type_id(v), kind, vt, self._max_speeds(v)[1], extra))
            radius = self.road.lane_radii_m[v.lane_index]
            front_deg = v.angle_deg + math.degrees(0.5 * vt.length_m / radius)
            edge, pos = angle_to_edge_pos(self.road, v.lane_index, front_deg)
            line = (
                f'  <vehicle id={quoteattr(v.id)} type={quoteattr(self._type_id(v))} '
                f'route="ring_from_{edge}" '
                f'depart="0" departLane="{v.lane_index}" departPos="{pos:.6f}" '
                f'departSpeed="{v.speed_mps * self.centreline_units(v.lane_index):.6f}" '
                f'insertionChecks="none" '
                f'color="{ego_colour(v.role)}"/>')
            (ego_routes if v.role == "ego" else routes).append(line)
        types.append("</additional>")
        routes.append("</routes>")
        ego_routes.append("</routes>")
        return ("\n".join(types) + "\n", "\n".join(routes) + "\n", "\n".join(ego_routes) + "\n")


def _clipped_turn(jump: np.ndarray) -> np.ndarray:
    """np.clip(jump, -HEADING_JUMP_RAD, HEADING_JUMP_RAD) (the same values, the ufuncs)."""
    return np.minimum(np.maximum(jump, -HEADING_JUMP_RAD), HEADING_JUMP_RAD)


def _all_within(pairs: Iterable[tuple[str, float]] | None,
                distance: float) -> tuple[str, ...]:
    """Every (id, gap) pair SUMO listed within ``distance``, nearest (smallest |gap|) first.
    Negative gaps (a vehicle overlapping along the road, alongside) are kept."""
    found = sorted(((abs(gap), vid) for vid, gap in pairs or ()
                    if vid and abs(gap) <= distance))
    return tuple(vid for _, vid in found)


@dataclass(frozen=True)
class _LaneLoop:
    """One lane index around the ring on SUMO's own polylines (ego_placement "lane"): each
    shape point's polar angle, position and SUMO distance along the loop, and which lane (id,
    start distance) it belongs to."""

    angles: tuple[float, ...]
    xs: tuple[float, ...]
    ys: tuple[float, ...]
    along: tuple[float, ...]
    lane_ids: tuple[str, ...]
    lane_starts: tuple[float, ...]
    length: float

    @classmethod
    def of(cls, segments: Sequence[LaneSegment]) -> _LaneLoop:
        angles: list[float] = []
        xs: list[float] = []
        ys: list[float] = []
        along: list[float] = []
        ids: list[str] = []
        starts: list[float] = []
        total = 0.0
        for seg in segments:
            scale = seg.sumo_length_m / max(seg.shape_length_m, 1e-12)
            for a, o, (px, py) in zip(seg.angles_deg.tolist(), seg.offsets_m.tolist(),
                                      seg.shape.tolist(), strict=True):
                angles.append(a)
                xs.append(px)
                ys.append(py)
                along.append(total + o * scale)
                ids.append(seg.lane_id)
                starts.append(total)
            total += seg.sumo_length_m
        return cls(tuple(angles), tuple(xs), tuple(ys), tuple(along), tuple(ids), tuple(starts),
                   total)

    def _chord(self, x: float, y: float, cx: float, cy: float) -> int:
        """Index i of the chord (points i - 1, i) that the point's polar angle falls in."""
        angles = self.angles
        a0 = angles[0]
        a = (math.degrees(math.atan2(y - cy, x - cx)) - a0) % 360.0 + a0
        return min(max(bisect.bisect_right(angles, a), 1), len(angles) - 1)

    def locate(self, x: float, y: float, cx: float, cy: float) -> tuple[float, float]:
        """(SUMO distance along the loop, offset to the left of it) of a point, on the chord
        of the polyline its polar angle falls in, as SUMO places a lateral offset."""
        return self._locate(x, y, cx, cy)[1:]

    def _locate(self, x: float, y: float, cx: float, cy: float) -> tuple[int, float, float]:
        """:meth:`locate`, with the index of the chord the point was placed on first."""
        i = self._chord(x, y, cx, cy)
        t, lateral = self._project(i, x, y)
        if t > 1.0 and i < len(self.angles) - 1:
            t_next, lat_next = self._project(i + 1, x, y)
            if t_next >= 0.0:
                i, t, lateral = i + 1, t_next, lat_next
            else:  # between the two chords' perpendiculars: SUMO's nearest is the vertex
                t = 1.0
        elif t < 0.0 and i > 1:
            t_prev, lat_prev = self._project(i - 1, x, y)
            if t_prev <= 1.0:
                i, t, lateral = i - 1, t_prev, lat_prev
            else:
                t = 0.0
        return i, self.along[i - 1] + t * (self.along[i] - self.along[i - 1]), lateral

    def _project(self, i: int, x: float, y: float) -> tuple[float, float]:
        """(fraction along, offset to the left) of a point against chord i (points i - 1, i);
        a chord of zero length (a junction's internal lane) gives (0, 0)."""
        ax, ay = self.xs[i - 1], self.ys[i - 1]
        ux, uy = self.xs[i] - ax, self.ys[i] - ay
        n = math.hypot(ux, uy)
        if n < 1e-12:
            return 0.0, 0.0
        ux, uy = ux / n, uy / n
        px, py = x - ax, y - ay
        return (px * ux + py * uy) / n, ux * py - uy * px

    def lane_position(self, x: float, y: float, cx: float, cy: float) -> tuple[str, float]:
        """The lane of this loop at a point and SUMO's position on it: the lane of the chord
        the point is placed on (not of the one its polar angle guessed)."""
        i, along, _ = self._locate(x, y, cx, cy)
        lane_id = self.lane_ids[i]
        return lane_id, max(along - self.lane_starts[i], 0.0)
