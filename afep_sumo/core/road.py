"""The road as the controllers and the planner see it: a reference path and lanes.

:class:`Road` is the interface; the paper's ring (:class:`afep_sumo.sim.road.RingRoad`, read
from a SUMO network) implements it. Nothing here knows polar angles or SUMO: the planner works
in the road frame of :attr:`Road.path` (arc length s, lateral offset d [m]) with the lanes of
:attr:`Road.info`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

from afep_sumo.core.frenet import ReferencePath
from afep_sumo.core.scene import RoadInfo


class Road(ABC):
    """A road: its reference path, its lanes and the goal of the ego along it."""

    @property
    @abstractmethod
    def path(self) -> ReferencePath:
        """The reference path of the road frame (s, d)."""

    @property
    @abstractmethod
    def info(self) -> RoadInfo:
        """Lane offsets and width, length, closedness and the goal's arc length."""

    @abstractmethod
    def with_goal(self, goal_angle_deg: float) -> Road:
        """This road with the goal ``goal_angle_deg`` of a lap along the reference (the
        paper's theta_goal; on an open road the fraction of its length, 360 = the end)."""

    @property
    def centreline_offset(self) -> float:
        """Offset d [m] of the road's middle (SUMO's edge centreline, spreadType center)."""
        offsets = self.info.lane_offsets
        return 0.5 * (offsets[0] + offsets[-1])
