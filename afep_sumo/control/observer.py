"""From the simulator's observations to the planner's scene (paper eqs. 1-2 and 5-6).

Each step the observer takes the neighbours SUMO's own queries return (leaders and followers in
the ego's lane and in the lanes beside it) and every vehicle whose centre is within
``NEAR_RADIUS_M`` of the ego's in the step's snapshot (SUMO lists only the vehicle that blocks a
side, not one beside it), converts them to the paper's state X = [x, y, theta, v, a, kappa,
psi_dot] and to the road frame (s, d and their rates), marks the ones changing lanes (SUMO's
blinkers and lateral speed), unwraps arc lengths across the ring's seam relative to the ego,
and assembles a :class:`~afep_sumo.core.scene.Scene`.

SUMO reports the speed of the vehicles it drives in centreline units (all lanes of an edge share
the edge's length), so those speeds are scaled to ground speed with the lane's radius. Curvature
and yaw rate come from the change of heading between steps.
"""

from __future__ import annotations

import math

import numpy as np

from afep_sumo.core.frenet import ReferencePath
from afep_sumo.core.scene import (
    Agent,
    FrenetState,
    RoadInfo,
    Scene,
    VehicleState,
    assemble_scene,
    fast_replace,
)
from afep_sumo.sim.adapter import Simulator

#: Every vehicle whose centre is this close to the ego's is in the scene, listed by SUMO or not [m].
NEAR_RADIUS_M = 15.0
#: Snapshots of at most this many vehicles are scanned as plain floats, larger ones with numpy
#: (in the loop the plain scan measured 17 us against numpy's 25 us at 53 vehicles).
SMALL_SNAPSHOT = 64
#: A neighbour moving sideways faster than this is taken to be changing lanes [m/s].
MERGE_LAT_SPEED_MPS = 0.3


class Observer:
    """Builds one :class:`Scene` per step for one ego vehicle.

    Parameters
    ----------
    path : ReferencePath
        The road's reference path (closed on the ring).
    road : RoadInfo
        Lane offsets, reference radius and goal.
    centreline_offset : float
        Lateral offset d [m] of SUMO's edge centreline from the reference path; SUMO's
        centreline-unit speeds are scaled by (1 - kappa d) / (1 - kappa d_c).
    dt : float
        Step length [s].
    ego_id : str
    ego_controlled : bool
        True when the product drives the ego (its reported speed is then a ground speed).
    sensing_range : float
        Range of the neighbour queries [m].
    """

    def __init__(self, path: ReferencePath, road: RoadInfo, centreline_offset: float, dt: float,
                 ego_id: str, *, ego_controlled: bool, sensing_range: float = 100.0) -> None:
        self.path = path
        self.road = road
        self.centreline_offset = centreline_offset
        self.dt = dt
        self.ego_id = ego_id
        self.ego_controlled = ego_controlled
        self.sensing_range = sensing_range
        self._prev_heading: dict[str, tuple[float, float]] = {}
        self._last_s: dict[str, tuple[float, float]] = {}  # vid -> (s, s_dot) last step
        self._dims: dict[str, tuple[float, float]] = {}
        self._index: dict[str, int] | None = None
        self._ego_kappa = 0.0

    def lane_of(self, d: float) -> int:
        """Index of the lane whose centre is nearest to offset d (the first of a tie)."""
        offsets = self.road.lane_offsets
        best, best_dist = 0, abs(offsets[0] - d)
        for k in range(1, len(offsets)):
            dist = abs(offsets[k] - d)
            if dist < best_dist:
                best, best_dist = k, dist
        return best

    def scene(self, sim: Simulator, snapshot: np.ndarray | None = None) -> Scene:
        """The scene of the current step; ``snapshot`` is this step's
        :meth:`Simulator.snapshot` when the caller already has it."""
        if snapshot is None:
            snapshot = sim.snapshot()
        near = sim.neighbour_ids(self.ego_id, self.sensing_range)
        index = self._index
        ids_all = sim.vehicle_ids()
        if index is None or not near <= index.keys():
            # rows of the snapshot by id (rebuilt if a vehicle has entered since)
            index = self._index = {v: i for i, v in enumerate(ids_all)}
        # SUMO's side queries list the vehicle that blocks a side, not the ones beside it:
        # every vehicle within NEAR_RADIUS_M of the ego (alongside, or just ahead or behind in
        # any lane) is taken from the snapshot too
        e = index[self.ego_id]
        rows: list[list[float]] | dict[int, list[float]]
        if len(ids_all) <= SMALL_SNAPSHOT:  # plain floats: less time than numpy's calls
            all_rows: list[list[float]] = snapshot.tolist()
            rows = all_rows
            xe, ye = all_rows[e][0], all_rows[e][1]
            for i, row in enumerate(all_rows):
                # abs(complex) is C's hypot, as np.hypot (math.hypot can differ in the last bit)
                if i != e and abs(complex(row[0] - xe, row[1] - ye)) < NEAR_RADIUS_M:
                    near.add(ids_all[i])
        else:
            xy = snapshot[:, :2]
            rel = xy - xy[e]
            dist = np.hypot(rel[:, 0], rel[:, 1])
            near |= {ids_all[i] for i in np.flatnonzero(dist < NEAR_RADIUS_M).tolist() if i != e}
        ids = [self.ego_id, *sorted(near)]
        if len(ids_all) > SMALL_SNAPSHOT:  # the rows of the scene's vehicles only
            rows = {index[v]: snapshot[index[v]].tolist() for v in ids}
        agents = self._agents(sim, ids, rows, sim.time)
        if len(agents) > 1:
            agents[1:] = self._with_intent(sim, agents[1:])
        # SUMO's neighbour lists say which vehicles are near; which of them leads or follows
        # in which lane is decided by the scene's own lanes and arc lengths (SUMO can list a
        # vehicle exactly alongside as a follower while its centre is ahead). A vehicle
        # entering a lane (or reaching into it) counts in that lane too.
        return assemble_scene(sim.time, agents[0], agents[1:], self.road, self._ego_kappa)

    def _with_intent(self, sim: Simulator, agents: list[Agent]) -> list[Agent]:
        """Mark the neighbours that are entering another lane or reaching into it.

        A vehicle enters lane ``lane + side`` when it signals that side (SUMO's blinkers, which
        SUMO's lane-change models set for the whole manoeuvre) or moves towards that side at
        more than ``MERGE_LAT_SPEED_MPS`` with its body already over the line. A vehicle that
        only drifts over the line (SUMO's sublane model lets vans do so by up to 0.55 m) keeps
        its lane: the planner takes its real offset, lane keeping its side clearance.
        """
        lat = sim.lateral_rows([a.vid for a in agents])
        offsets = self.road.lane_offsets
        half_lane = 0.5 * self.road.lane_width
        n = len(offsets)
        out = []
        for a, (v_lat, side) in zip(agents, lat, strict=True):
            off = a.frenet.d - offsets[a.lane]
            if not side and abs(v_lat) > MERGE_LAT_SPEED_MPS and (v_lat > 0) == (off > 0) \
                    and abs(off) + a.lateral_reach() > half_lane:
                side = 1.0 if v_lat > 0 else -1.0  # moving over the line
            other = a.lane + int(side)
            if side and 0 <= other < n:
                a = fast_replace(a, merging_into=other)
            out.append(a)
        return out

    # ------------------------------------------------------------------------------------
    def _locate(self, vid: str, x: float, y: float,
                near_s: float | None) -> tuple[float, float, float, float]:
        """(s, d, psi, kappa) of a vehicle; s continuous over time for a tracked vehicle (its
        last s, advanced by its last speed, seeds the projection), else near ``near_s`` (the
        ego's s) across the seam."""
        length = self.path.length
        last = self._last_s.get(vid)
        if last is not None:
            s, d, psi, kappa = self.path.project_at(x, y, last[0] + last[1] * self.dt)
        else:
            s_a, d_a = self.path.to_frenet(np.array([[x, y]]))
            s, d = float(s_a[0]), float(d_a[0])
            if near_s is not None:
                s += length * round((near_s - s) / length)
            _, _, psi, kappa = self.path.frame_at(s)
        return s, d, psi, kappa

    def _agents(self, sim: Simulator, ids: list[str],
                rows: list[list[float]] | dict[int, list[float]],
                time: float) -> list[Agent]:
        """The agents of ``ids`` (the ego first) from the snapshot's rows as lists (``rows[i]``
        is row i: a list of all, or a dict of the scene's).

        :meth:`_locate` (its tracked case), :meth:`lane_of` and
        :func:`~afep_sumo.core.scene.road_frame_state` are inlined: the same operations."""
        index = self._index
        assert index is not None
        length = self.path.length
        project_at = self.path.project_at
        last_s, dims_of, dt = self._last_s, self._dims, self.dt
        offsets = self.road.lane_offsets
        n_lanes = len(offsets)
        cos, sin = math.cos, math.sin
        agents = []
        ego_s = 0.0
        for i, vid in enumerate(ids):
            x, y, heading, speed, accel, _ = rows[index[vid]]
            dims = dims_of.get(vid)
            if dims is None:
                dims = dims_of[vid] = sim.dimensions(vid)
            last = last_s.get(vid)
            if last is not None:
                s, d, psi, kappa_r = project_at(x, y, last[0] + last[1] * dt)
            else:
                s, d, psi, kappa_r = self._locate(vid, x, y, None if i == 0 else ego_s)
            tracked = s
            if i == 0:
                ego_s = s
                self._ego_kappa = kappa_r
            else:  # the arc length of a neighbour as seen from the ego (never across the seam)
                s += length * round((ego_s - s) / length)
            scale = 1.0 - kappa_r * d
            if i > 0 or not self.ego_controlled:
                ratio = scale / (1.0 - kappa_r * self.centreline_offset)
                speed, accel = speed * ratio, accel * ratio
            yaw_rate, curvature = self._turning(vid, heading, speed, time,
                                                kappa_r / scale if scale > 1e-9 else 0.0)
            state = VehicleState(x, y, heading, speed, accel, curvature, yaw_rate, *dims)
            # road_frame_state(s, d, speed, accel, heading, psi, kappa_r)
            floored = scale if not 1e-9 > scale else 1e-9
            err = heading - psi
            c_err, s_err = cos(err), sin(err)
            s_dot = speed * c_err / floored
            frenet = FrenetState(s, d, s_dot, speed * s_err, accel * c_err / floored,
                                 accel * s_err)
            last_s[vid] = (tracked, s_dot)
            lane, lane_dist = 0, abs(offsets[0] - d)  # lane_of(d)
            for k in range(1, n_lanes):
                dist = abs(offsets[k] - d)
                if dist < lane_dist:
                    lane, lane_dist = k, dist
            # lateral_half_extent(width, length, c_err, s_err), inlined
            half = 0.5 * (dims[1] * abs(c_err) + dims[0] * abs(s_err))
            agents.append(Agent(state=state, frenet=frenet, lane=lane, vid=vid, half_extent=half))
        for vid in last_s.keys() - ids:  # lost from sight: forget
            del last_s[vid]
        return agents

    def _turning(self, vid: str, heading: float, speed: float, time: float,
                 lane_curvature: float) -> tuple[float, float]:
        prev = self._prev_heading.get(vid)
        self._prev_heading[vid] = (time, heading)
        if prev is None or time - prev[0] <= 0.0 or time - prev[0] > 1.5 * self.dt:
            return speed * lane_curvature, lane_curvature
        dh = (heading - prev[1] + math.pi) % (2.0 * math.pi) - math.pi
        yaw_rate = dh / (time - prev[0])
        curvature = yaw_rate / speed if speed > 0.1 else lane_curvature
        return yaw_rate, curvature
