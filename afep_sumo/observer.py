"""From the simulator's observations to the planner's scene (paper eqs. 1-2 and 5-6).

Each step the observer asks the simulator for the ego and the neighbours SUMO's own queries
return (leader and follower in the ego's lane and in the lanes beside it: no scan of every
vehicle), converts them to the paper's state X = [x, y, theta, v, a, kappa, psi_dot] and to the
road frame (s, d and their rates), unwraps arc lengths across the ring's seam relative to the
ego, and assembles a :class:`~afep_sumo.core.scene.Scene`.

SUMO reports the speed of the vehicles it drives in centreline units (all lanes of an edge share
the edge's length), so those speeds are scaled to ground speed with the lane's radius. Curvature
and yaw rate come from the change of heading between steps.
"""

from __future__ import annotations

import math

import numpy as np

from afep_sumo.core.frenet import ReferencePath, unwrap_s
from afep_sumo.core.scene import Agent, FrenetState, RoadInfo, Scene, VehicleState
from afep_sumo.sim.adapter import Observation, Simulator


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
        self._lane_offsets = np.asarray(road.lane_offsets)
        self._prev_heading: dict[str, tuple[float, float]] = {}
        self._ego_s: float | None = None

    def lane_of(self, d: float) -> int:
        """Index of the lane whose centre is nearest to offset d."""
        return int(np.argmin(np.abs(self._lane_offsets - d)))

    def scene(self, sim: Simulator) -> Scene:
        ego_obs = sim.observe(self.ego_id)
        nb = sim.neighbours(self.ego_id, self.sensing_range)
        ids = sorted(nb.ids())
        observations = [ego_obs] + [sim.observe(v) for v in ids]
        agents = self._agents(observations, sim.time)
        by_id = {a.vid: a for a in agents}
        ego = agents[0]
        lane = ego.lane
        n_lanes = len(self.road.lane_offsets)
        # SUMO's lane offsets (+1 left, -1 right) are relative to the lane SUMO has the ego in;
        # the scene's lanes are by the ego's own lateral offset. Map by the neighbours' lanes.
        leaders: dict[int, Agent | None] = {}
        followers: dict[int, Agent | None] = {}
        for k in range(n_lanes):
            if k == lane:
                continue
            leaders[k] = self._nearest(by_id, nb.leaders.values(), k, ego, ahead=True)
            followers[k] = self._nearest(by_id, nb.followers.values(), k, ego, ahead=False)
        front = self._nearest(by_id, (*nb.leaders.values(), *nb.followers.values()), lane, ego,
                              ahead=True)
        rear = self._nearest(by_id, (*nb.leaders.values(), *nb.followers.values()), lane, ego,
                             ahead=False)
        return Scene(
            time=sim.time, ego=ego, front=front, rear=rear,
            adjacent_leaders=leaders, adjacent_followers=followers, road=self.road,
            ref_curvature=float(self.path.curvature(ego.frenet.s % self.path.length)[0]),
        )

    # ------------------------------------------------------------------------------------
    def _agents(self, observations: list[Observation], time: float) -> list[Agent]:
        xy = np.array([[o.x, o.y] for o in observations])
        s, d = self.path.to_frenet(xy)
        ego_s = float(s[0])
        if self._ego_s is not None:
            ego_s = float(unwrap_s(ego_s, self._ego_s, self.path.length))
        self._ego_s = ego_s
        s = unwrap_s(s, ego_s, self.path.length)
        s[0] = ego_s
        psi = self.path.heading(s % self.path.length)
        kappa_r = self.path.curvature(s % self.path.length)
        agents = []
        for i, o in enumerate(observations):
            scale = 1.0 - kappa_r[i] * d[i]
            speed, accel = o.speed, o.accel
            if i > 0 or not self.ego_controlled:
                ratio = scale / (1.0 - kappa_r[i] * self.centreline_offset)
                speed, accel = speed * ratio, accel * ratio
            yaw_rate, curvature = self._turning(o.vid, o.heading, speed, time,
                                                kappa_r[i] / scale if scale > 1e-9 else 0.0)
            err = o.heading - psi[i]
            state = VehicleState(o.x, o.y, o.heading, speed, accel, curvature, yaw_rate,
                                 o.length, o.width)
            frenet = FrenetState(
                s=float(s[i]), d=float(d[i]),
                s_dot=speed * math.cos(err) / max(scale, 1e-9), d_dot=speed * math.sin(err),
                s_ddot=accel * math.cos(err) / max(scale, 1e-9), d_ddot=accel * math.sin(err),
            )
            agents.append(Agent(state=state, frenet=frenet, lane=self.lane_of(float(d[i])),
                                vid=o.vid))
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

    @staticmethod
    def _nearest(by_id: dict[str, Agent], candidates, lane: int, ego: Agent, *,
                 ahead: bool) -> Agent | None:
        best: Agent | None = None
        best_ds = math.inf
        for vid in candidates:
            if vid is None or vid not in by_id:
                continue
            a = by_id[vid]
            if a.lane != lane:
                continue
            ds = a.frenet.s - ego.frenet.s
            if (ds >= 0.0) != ahead:
                continue
            if abs(ds) < best_ds:
                best, best_ds = a, abs(ds)
        return best
