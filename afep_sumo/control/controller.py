"""Controllers of an automated vehicle: what the loop calls between observing and stepping.

One controller object per automated vehicle. ``sumo`` (:class:`SumoController`) leaves the
vehicle to SUMO's own car-following and lane-change models (the baseline) and only logs what
the AFEP trigger would say; ``afep`` (:mod:`afep_sumo.control.afep`) drives it. The names are
registered in :mod:`afep_sumo.control.registry`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, ClassVar

import numpy as np

from afep_sumo.core.frenet import ReferencePath
from afep_sumo.core.lanes import paper_lane
from afep_sumo.core.params import PlannerParams
from afep_sumo.core.scene import Scene
from afep_sumo.core.trigger import evaluate_trigger
from afep_sumo.sim.adapter import Simulator


class Mode(StrEnum):
    """What drives the vehicle this step (trace.csv's ``mode``)."""

    KEEP_LANE = "keep_lane"  # the AFEP controller keeps (or returns to) its lane
    LANE_CHANGE = "lane_change"  # the AFEP controller follows a lane-change plan
    SUMO = "sumo"  # SUMO's own models drive it (the baseline)


#: Per-step ego columns a controller fills in trace.csv.
EGO_COLUMNS: tuple[str, ...] = (
    "u_a_current", "u_a_adjacent", "u_b", "u_c", "cond_b", "cond_c", "cond_a", "trigger",
    "candidate_lane", "mode", "target_lane", "planned_x_m", "planned_y_m", "planned_heading_rad",
    "planned_speed_mps",
)


@dataclass
class ControllerLog:
    """What a controller reports: one dict per step, events, and plan timings."""

    steps: list[dict[str, Any]] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)
    plan_times_s: list[float] = field(default_factory=list)
    #: the controller's own work per step [s]: deciding, without plans and SUMO calls
    step_times_s: list[float] = field(default_factory=list)
    #: building the scene per step [s] (neighbour queries, road frame), filled by the runner
    observe_times_s: list[float] = field(default_factory=list)
    n_fallbacks: int = 0


class Controller(ABC):
    """One automated vehicle's controller.

    Subclasses set :attr:`name` (the ``--controller`` word) and :attr:`drives_vehicle` (True
    when the product drives the vehicle through the simulator, False when SUMO's own models
    drive it). They are built by :func:`afep_sumo.control.registry.make_controller` with the
    keyword arguments of :meth:`create`.
    """

    name: ClassVar[str] = ""
    drives_vehicle: ClassVar[bool] = False

    def __init__(self, params: PlannerParams) -> None:
        self.params = params
        self.log = ControllerLog()

    @classmethod
    def create(cls, params: PlannerParams, *, path: ReferencePath, rng: np.random.Generator,
               dt: float) -> Controller:
        """The controller of one vehicle: planner parameters, the road's reference path, the
        run's random generator and the step length [s] (default: ``cls(params)``)."""
        return cls(params)

    def setup(self, sim: Simulator, scene: Scene) -> None:  # noqa: B027 (optional hook)
        """Called once after insertion, before the first step (default: nothing)."""

    @abstractmethod
    def step(self, scene: Scene, sim: Simulator) -> None:
        """Decide on this step's scene and apply the decision to the simulator."""

    @staticmethod
    def trigger_columns(decision: Any) -> dict[str, Any]:
        return {
            "u_a_current": decision.u_a_current, "u_a_adjacent": decision.u_a_adjacent,
            "u_b": decision.u_b, "u_c": decision.u_c, "cond_b": int(decision.cond_b),
            "cond_c": int(decision.cond_c), "cond_a": int(decision.cond_a),
            "trigger": int(decision.fire),
            "candidate_lane": ("" if decision.candidate_lane is None
                               else paper_lane(decision.candidate_lane)),
        }


class SumoController(Controller):
    """SUMO drives the ego; the AFEP fields are evaluated for the record only."""

    name = "sumo"

    def step(self, scene: Scene, sim: Simulator) -> None:
        decision = evaluate_trigger(scene, self.params)
        row = self.trigger_columns(decision)
        row["mode"] = Mode.SUMO
        self.log.steps.append(row)
