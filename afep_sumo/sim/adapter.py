"""The simulator boundary: plain records in and out, no TraCI objects.

The loop talks to a :class:`Simulator`; :mod:`afep_sumo.sim.sumo` implements it on libsumo
(or traci for the GUI) and tests may implement it with a fake. Positions crossing this
boundary are vehicle *centres* and headings are mathematical (radians, counter-clockwise from
+x); the SUMO side converts from front bumpers and navigational degrees.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Self

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class Neighbours:
    """Ids of the vehicles around one vehicle, by SUMO's own neighbour queries.

    ``leaders[k]`` / ``followers[k]`` hold every leader / follower id SUMO lists in the lane at
    offset k from the vehicle's lane (k = 0 own lane, -1 right, +1 left), nearest first. SUMO
    can list several per lane, some with a negative gap (alongside the vehicle): all are kept.
    """

    leaders: dict[int, tuple[str, ...]]
    followers: dict[int, tuple[str, ...]]

    def ids(self) -> set[str]:
        return {v for group in (*self.leaders.values(), *self.followers.values())
                for v in group}


@dataclass(frozen=True)
class Collision:
    """A collision SUMO reported in one step."""

    time: float
    collider: str
    victim: str
    kind: str


class Simulator(ABC):
    """What the loop needs of a traffic simulator."""

    @property
    @abstractmethod
    def time(self) -> float:
        """Simulated time [s]."""

    @abstractmethod
    def vehicle_ids(self) -> tuple[str, ...]:
        """Ids of the vehicles in the network, in a stable order."""

    @abstractmethod
    def dimensions(self, vid: str) -> tuple[float, float]:
        """Length and width of a vehicle [m]."""

    @abstractmethod
    def snapshot(self) -> NDArray[np.float64]:
        """Every vehicle of :meth:`vehicle_ids`, one row each: centre x, centre y [m], heading
        [rad], speed [m/s], acceleration [m/s^2], SUMO lane index (shape (n, 6))."""

    @abstractmethod
    def neighbours(self, vid: str, distance: float) -> Neighbours:
        """Leaders and followers of one vehicle in its lane and the lanes beside it."""

    def neighbour_ids(self, vid: str, distance: float) -> set[str]:
        """The ids of :meth:`neighbours` (every lane, leaders and followers), as a new set."""
        return self.neighbours(vid, distance).ids()

    def lateral_state(self, vids: list[str]) -> NDArray[np.float64]:
        """Lateral intent of SUMO-driven vehicles, one row each: lateral speed [m/s] (positive
        to the left) and the side of a lane change under way or signalled (+1 left, -1 right,
        0 none; from the blinkers and SUMO's lane-change state), shape (len(vids), 2).
        A simulator that knows nothing of it returns zeros."""
        return np.zeros((len(vids), 2))

    def lateral_rows(self, vids: list[str]) -> list[tuple[float, float]]:
        """:meth:`lateral_state` as plain rows ``(lateral speed, side)``, one per vehicle."""
        return [(v_lat, side) for v_lat, side in self.lateral_state(vids).tolist()]

    @abstractmethod
    def take_control(self, vid: str) -> None:
        """Switch off SUMO's own speed and lane-change control of a vehicle."""

    @abstractmethod
    def move(self, vid: str, x: float, y: float, heading: float, speed: float) -> None:
        """Place a controlled vehicle's centre at (x, y) with a heading and speed, this step."""

    @abstractmethod
    def step(self) -> list[Collision]:
        """Advance one step; return the collisions SUMO detected in it."""

    @abstractmethod
    def close(self) -> None:
        """Stop the simulation (safe to call twice)."""

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
