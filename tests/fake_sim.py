"""A fake simulator for unit tests of the controller logic (never the only test of SUMO).

Vehicles other than the controlled one drive at constant speed along the centre of their lane
on a circle about the origin (counter-clockwise); the controlled vehicle is wherever the last
``move`` put it. Neighbour queries scan all vehicles, which is fine for a handful.
"""

from __future__ import annotations

import math

import numpy as np

from afep_sumo.sim.adapter import Collision, Neighbours, Simulator


class FakeRing(Simulator):
    def __init__(self, lane_radii: tuple[float, ...], dt: float,
                 vehicles: dict[str, tuple[int, float, float]], controlled: str) -> None:
        """``vehicles[id] = (lane index, polar angle [deg] of the centre, speed [m/s])``."""
        self.radii = lane_radii
        self.dt = dt
        self.controlled = controlled
        self._t = 0.0
        self._state: dict[str, list[float]] = {}
        self._lane: dict[str, int] = {}
        for vid, (lane, angle, speed) in vehicles.items():
            a = math.radians(angle)
            r = lane_radii[lane]
            self._state[vid] = [r * math.cos(a), r * math.sin(a), a + math.pi / 2, speed]
            self._lane[vid] = lane
        self.moves: list[tuple[float, str, float, float, float, float]] = []
        self.controlled_by_us = False

    @property
    def time(self) -> float:
        return self._t

    def vehicle_ids(self) -> tuple[str, ...]:
        return tuple(self._state)

    def dimensions(self, vid: str) -> tuple[float, float]:
        return 5.0, 1.8

    def snapshot(self) -> np.ndarray:
        return np.array([[*self._state[v], 0.0, self._lane_of(v)] for v in self._state])

    def _lane_of(self, vid: str) -> int:
        x, y = self._state[vid][:2]
        r = math.hypot(x, y)
        return min(range(len(self.radii)), key=lambda k: abs(self.radii[k] - r))

    def neighbours(self, vid: str, distance: float) -> Neighbours:
        x, y = self._state[vid][:2]
        a0 = math.atan2(y, x)
        best: dict[tuple[int, bool], tuple[float, str]] = {}
        lane = self._lane_of(vid)
        for other in self._state:
            if other == vid:
                continue
            ox, oy = self._state[other][:2]
            da = (math.atan2(oy, ox) - a0 + math.pi) % (2 * math.pi) - math.pi
            gap = abs(da) * self.radii[lane]
            if gap > distance:
                continue
            key = (self._lane_of(other) - lane, da >= 0)
            if key not in best or gap < best[key][0]:
                best[key] = (gap, other)
        leaders = {k: tuple(v for v in [best.get((k, True), (0, None))[1]] if v)
                   for k in (-1, 0, 1)}
        followers = {k: tuple(v for v in [best.get((k, False), (0, None))[1]] if v)
                     for k in (-1, 0, 1)}
        return Neighbours(leaders=leaders, followers=followers)

    def take_control(self, vid: str) -> None:
        assert vid == self.controlled
        self.controlled_by_us = True

    def move(self, vid: str, x: float, y: float, heading: float, speed: float) -> None:
        assert vid == self.controlled and self.controlled_by_us
        self.moves.append((self._t + self.dt, vid, x, y, heading, speed))
        self._pending = [x, y, heading, speed]

    def step(self) -> list[Collision]:
        for vid, st in self._state.items():
            if vid == self.controlled:
                continue
            x, y, h, v = st
            r = math.hypot(x, y)
            a = math.atan2(y, x) + v * self.dt / r
            st[:] = [r * math.cos(a), r * math.sin(a), a + math.pi / 2, v]
        if getattr(self, "_pending", None) is not None:
            self._state[self.controlled] = self._pending
            self._pending = None
        self._t = round(self._t + self.dt, 9)
        return []

    def close(self) -> None:
        pass
